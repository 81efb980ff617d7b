"""Determinism, physics and bad input of RodBearing-v0."""

import math
import re
import subprocess
import sys

import numpy as np
import pytest

import aimem_marl
from aimem_marl import physics
from aimem_marl.behaviours import BACKWARD, FORWARD, TURN_LEFT
from aimem_marl.config import RodBearingConfig
from aimem_marl.rod_bearing import INFO_FIELDS, OBS_DIM, START_NAMES, STATE_DIM

BOTH = ("robot_0", "robot_1")


def rollout(seed, steps=500, instance=None, action_type="discrete"):
    """Seeded random team actions (both robots the same behaviour, so episodes last)."""
    env = instance or aimem_marl.parallel_env(
        action_type=action_type, start="random", max_cycles=10**6
    )
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    trace = [np.concatenate([obs[a] for a in BOTH]).tobytes()]
    for _ in range(steps):
        if action_type == "discrete":
            a = int(rng.integers(4))
            actions = dict.fromkeys(BOTH, a)
        else:
            actions = {agent: rng.uniform(-0.5, 0.5, 2).astype(np.float32) for agent in BOTH}
        obs, rewards, terms, truncs, infos = env.step(actions)
        trace.append(np.concatenate([obs[a] for a in env.possible_agents if a in obs]).tobytes())
        trace.append(repr(sorted(rewards.items())).encode())
        info = infos["robot_0"]
        trace.append(
            repr(
                (
                    info["distance"],
                    info["rod_tension"],
                    info["path_length"],
                    info["antigen_bipolar"].tolist(),
                    info["robot_antigen_binary"].tolist(),
                )
            ).encode()
        )
        if not env.agents:
            obs, infos = env.reset()
    return b"".join(trace), env


def test_same_seed_gives_bit_identical_500_steps_and_after_second_reset():
    first, env = rollout(3)
    second, _ = rollout(3)
    assert first == second
    third, _ = rollout(3, instance=env)  # same instance, reset again with the seed
    assert third == first
    assert rollout(4)[0] != first


def test_same_seed_is_bit_identical_in_a_fresh_process():
    code = (
        "import sys, hashlib; sys.path.insert(0, 'tests');"
        "from test_env_behaviour import rollout;"
        "print(hashlib.sha256(rollout(5, steps=300)[0]).hexdigest())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    import hashlib

    assert out.stdout.strip() == hashlib.sha256(rollout(5, steps=300)[0]).hexdigest()


def test_continuous_actions_are_deterministic_too():
    assert (
        rollout(1, steps=200, action_type="continuous")[0]
        == rollout(1, steps=200, action_type="continuous")[0]
    )


def _wheel_rollout(steps=300):
    """Observations and rewards under random wheel speeds, zeros of either sign among them."""
    env = aimem_marl.parallel_env(start="random", action_type="continuous")
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    v = env.config.max_wheel_speed
    pairs = [rng.choice([-v, 0.5 * v, v], 2) for _ in range(6)] + [np.zeros(2), -np.zeros(2)]
    out = []
    for _ in range(steps):
        if not env.agents:
            env.reset()
        actions = {a: pairs[rng.integers(len(pairs))] for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        out.append((obs["robot_0"].tobytes(), obs["robot_1"].tobytes(), rewards["robot_0"]))
    return out, env.world


def test_kept_arcs_give_the_numbers_of_arcs_computed_afresh(monkeypatch):
    kept, world = _wheel_rollout()
    # A pair of zeros is never kept: 0.0 == -0.0 would give both signs one result.
    assert 0 < len(world._arcs) <= physics._ARCS_KEPT
    assert all(left != 0.0 or right != 0.0 for left, right in world._arcs)
    monkeypatch.setattr(physics, "_ARCS_KEPT", 0)
    fresh, world = _wheel_rollout()
    assert not world._arcs
    assert kept == fresh


def test_commands_from_the_env_s_poses_give_the_numbers_of_poses_read_afresh(monkeypatch):
    # The env hands drive() the poses it read after the last step; a world that reads them
    # from chipmunk itself must give the same episodes, rod drops and resets included.
    handed, _ = _wheel_rollout(600)
    drive = physics.RodBearingWorld.drive
    monkeypatch.setattr(
        physics.RodBearingWorld, "drive", lambda self, speeds, poses=None: drive(self, speeds)
    )
    read, _ = _wheel_rollout(600)
    assert handed == read


def make(**kwargs):
    env = aimem_marl.parallel_env(**{"start": "N", **kwargs})
    env.reset(seed=0)
    return env


def poses(env):
    return [(b.position.x, b.position.y, b.angle) for b in env.world.robots]


def test_equal_wheel_speeds_drive_straight():
    env = make(action_type="continuous")
    before = poses(env)
    for _ in range(5):
        env.step(dict.fromkeys(BOTH, np.array([0.4, 0.4], dtype=np.float32)))
    after = poses(env)
    heading = before[0][2]
    for (x0, y0, t0), (x1, y1, t1) in zip(before, after, strict=True):
        assert t1 == pytest.approx(t0, abs=1e-6)
        # Displacement along the heading, none across it.
        dx, dy = x1 - x0, y1 - y0
        along = dx * math.cos(heading) + dy * math.sin(heading)
        across = -dx * math.sin(heading) + dy * math.cos(heading)
        assert along == pytest.approx(0.4 * 5 * env.config.control_dt, rel=0.05)
        assert abs(across) < 1e-6


def test_opposite_wheel_speeds_turn_in_place_by_the_expected_angle():
    env = make()
    before = poses(env)
    env.step(dict.fromkeys(BOTH, TURN_LEFT))
    # pymunk integrates a substep's turn rate at the next substep: a zero command in a
    # continuous env finishes the turn exactly.
    cont = make(action_type="continuous")
    start = poses(cont)
    omega = env.config.turn_angle / env.config.control_dt
    w = omega * env.config.wheel_base / 2
    cont.step(dict.fromkeys(BOTH, np.array([-w, w], dtype=np.float32)))
    cont.step(dict.fromkeys(BOTH, np.array([0.0, 0.0], dtype=np.float32)))
    for (x0, y0, t0), (x1, y1, t1) in zip(start, poses(cont), strict=True):
        assert math.hypot(x1 - x0, y1 - y0) < 1e-6
        assert t1 - t0 == pytest.approx(env.config.turn_angle, rel=1e-6)
    turned = [t1 - t0 for (_, _, t0), (_, _, t1) in zip(before, poses(env), strict=True)]
    assert all(0.8 * env.config.turn_angle < t <= env.config.turn_angle + 1e-9 for t in turned)


def test_both_forward_translates_the_rod_without_rotating_it():
    env = make()
    angle = env.world.rod.angle
    centre = env.world.rod.position
    for _ in range(10):
        env.step(dict.fromkeys(BOTH, FORWARD))
    assert env.world.rod.angle == pytest.approx(angle, abs=1e-6)
    moved = env.world.rod.position - centre
    assert moved.length == pytest.approx(
        10 * env.config.drive_speed * env.config.control_dt, rel=0.05
    )


def robot_gap(env):
    a, b = env.world.robots
    return (a.position - b.position).length


def test_rod_length_stays_within_one_percent_under_10000_random_steps():
    env = aimem_marl.parallel_env(start="random", max_cycles=10**6)
    env.reset(seed=11)
    rng = np.random.default_rng(11)
    length = env.config.rod_length
    worst = 0.0
    for _ in range(10_000):
        actions = {a: int(rng.integers(4)) for a in BOTH}
        env.step(actions)
        if env.world.rod_attached:
            worst = max(worst, abs(robot_gap(env) - length) / length)
        if not env.agents:
            env.reset()
    assert worst < 0.01


def test_robots_pulling_apart_drop_the_rod():
    env = make()
    # Face the robots away from each other (robot_0 is on the team's left), then drive.
    for _ in range(5):
        env.step({"robot_0": TURN_LEFT, "robot_1": 1})
        if not env.agents:
            break
    for _ in range(20):
        if not env.agents:
            break
        _, _, terms, _, infos = env.step(dict.fromkeys(BOTH, FORWARD))
    assert infos["robot_0"]["rod_dropped"] and terms["robot_0"]
    assert not env.agents


def test_disagreeing_for_one_step_slips_but_holds_the_rod():
    env = make()
    _, _, terms, _, infos = env.step({"robot_0": FORWARD, "robot_1": BACKWARD})
    assert not terms["robot_0"] and infos["robot_0"]["rod_tension"] > env.config.tension_limit
    for _ in range(3):
        if not env.agents:
            break
        _, _, terms, _, infos = env.step({"robot_0": FORWARD, "robot_1": BACKWARD})
    assert infos["robot_0"]["rod_dropped"]


def test_100000_random_steps_never_nan_and_never_leave_the_arena():
    env = aimem_marl.parallel_env(start="random", max_cycles=500, action_type="continuous")
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(2)
    half = env.config.arena_size / 2
    for i in range(100_000):
        if i % 3:
            a = rng.uniform(-0.5, 0.5, 2).astype(np.float32)
            actions = dict.fromkeys(BOTH, a)
        else:
            actions = {agent: rng.uniform(-0.5, 0.5, 2).astype(np.float32) for agent in BOTH}
        obs, _, _, _, _ = env.step(actions)
        for body in (*env.world.robots, env.world.rod):
            x, y = body.position
            assert abs(x) < half and abs(y) < half, f"left the arena at step {i}"
        for o in obs.values():
            assert np.isfinite(o).all()
        if not env.agents:
            obs, _ = env.reset()


def test_driving_into_a_wall_is_a_contact_not_a_teleport():
    env = aimem_marl.parallel_env(action_type="discrete", max_cycles=200)
    env.reset(seed=0, options={"pose": (2.0, 0.0, 0.0)})
    half = env.config.arena_size / 2
    for _ in range(60):
        env.step(dict.fromkeys(BOTH, FORWARD))
        if not env.agents:
            break
        for body in env.world.robots:
            assert body.position.x < half - env.config.robot_radius + 0.05


def test_success_terminates_with_bonus_and_agents_leave():
    env = aimem_marl.parallel_env(max_cycles=100)
    env.reset(seed=0, options={"pose": (0.0, 0.40, -math.pi / 2)})
    _, rewards, terms, truncs, infos = env.step(dict.fromkeys(BOTH, FORWARD))
    assert infos["robot_0"]["success"] and terms == {"robot_0": True, "robot_1": True}
    assert rewards["robot_0"] > env.config.success_reward
    assert env.agents == [] and not any(truncs.values())


def test_a_drop_on_the_step_that_reaches_the_target_is_a_failure(monkeypatch):
    # DESIGN: a dropped rod is a failure; reaching the target on the same step does not
    # make it a success (no success flag, no success bonus).
    env = aimem_marl.parallel_env(max_cycles=100)
    env.reset(seed=0, options={"pose": (0.0, 0.40, -math.pi / 2)})
    drive = env.world.drive
    monkeypatch.setattr(env.world, "drive", lambda *a, **k: drive(*a, **k) or True)
    _, rewards, terms, _, infos = env.step(dict.fromkeys(BOTH, FORWARD))
    info = infos["robot_0"]
    assert info["distance"] <= env.config.target_radius and info["rod_dropped"]
    assert not info["success"] and terms == {"robot_0": True, "robot_1": True}
    assert rewards["robot_0"] < 0 < rewards["robot_0"] + env.config.drop_penalty


def test_entering_a_hazard_terminates_as_failure():
    env = aimem_marl.parallel_env(hazards=((0.0, 1.0, 0.3),), max_cycles=100)
    env.reset(seed=0, options={"pose": (0.0, 1.6, -math.pi / 2)})
    for _ in range(10):
        _, rewards, terms, _, infos = env.step(dict.fromkeys(BOTH, FORWARD))
        if not env.agents:
            break
    assert infos["robot_0"]["hazard"] and not infos["robot_0"]["success"]
    assert rewards["robot_0"] < 0


def test_observations_match_spaces_and_do_not_depend_on_render_mode():
    plain = aimem_marl.parallel_env(start="E")
    drawn = aimem_marl.parallel_env(start="E", render_mode="rgb_array")
    a, _ = plain.reset(seed=1)
    b, _ = drawn.reset(seed=1)
    for _ in range(5):
        frame = drawn.render()
        assert frame.dtype == np.uint8 and frame.shape[2] == 3
        for agent in BOTH:
            assert plain.observation_space(agent).contains(a[agent])
            assert a[agent].shape == (OBS_DIM,)
            np.testing.assert_array_equal(a[agent], b[agent])
        a, *_ = plain.step(dict.fromkeys(BOTH, FORWARD))
        b, *_ = drawn.step(dict.fromkeys(BOTH, FORWARD))
    assert plain.state().shape == (STATE_DIM,) and plain.state_space.contains(plain.state())


def test_cardinal_starts_put_the_target_on_the_left():
    for start, team in zip("NESW", (3, 0, 1, 2), strict=True):
        env = aimem_marl.parallel_env(start=start)
        _, infos = env.reset(seed=0)
        info = infos["robot_0"]
        assert START_NAMES[info["start"]] == start
        assert info["distance"] == pytest.approx(env.config.start_distance)
        assert info["target_status"] == 1 and info["team_status"] == team


@pytest.mark.parametrize(
    "actions, match",
    [
        ({"robot_0": 2}, "missing an action for agent 'robot_1'"),
        ({"robot_0": 2, "robot_1": 2, "robot_9": 1}, "robot_9"),
        ({"robot_0": 4, "robot_1": 2}, r"actions\['robot_0'\].*0..3"),
        ({"robot_0": 1.5, "robot_1": 2}, "robot_0"),
        ({"robot_0": True, "robot_1": 2}, "robot_0"),
        ([2, 2], "dict"),
    ],
)
def test_bad_discrete_actions_raise_naming_the_agent(actions, match):
    env = make()
    with pytest.raises(ValueError, match=match):
        env.step(actions)


@pytest.mark.parametrize(
    "value, match",
    [
        (np.array([0.1, np.nan]), "finite"),
        (np.array([0.9, 0.0]), r"\[-0.5, 0.5\]"),
        (np.array([0.1, 0.1, 0.1]), "shape"),
    ],
)
def test_bad_continuous_actions_raise_naming_the_agent(value, match):
    env = make(action_type="continuous")
    with pytest.raises(ValueError, match=match):
        env.step({"robot_0": np.zeros(2), "robot_1": value})


@pytest.mark.parametrize(
    "field, value",
    [
        ("arena_size", -1.0),
        ("wheel_base", float("nan")),
        ("substeps", 0),
        ("max_cycles", 2.5),
        ("start", "NE"),
        ("action_type", "hybrid"),
        ("target", (10.0, 0.0)),
        ("hazards", ((0.0, 0.0, -1.0),)),
        ("obstacles", ((0.0, 0.0, 1.0),)),
        ("drive_speed", 0.9),
        ("turn_angle", 3.0),
        ("obs_noise", -0.1),
        ("start_distance", 5.0),
        ("rod_length", 0.2),
    ],
)
def test_bad_config_fields_raise_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"RodBearingConfig\.{field}"):
        RodBearingConfig.from_kwargs(**{field: value})


def test_unknown_keyword_is_named():
    # The unknown key itself, not the known 'max_cycles' the message lists after it.
    with pytest.raises(ValueError, match=re.escape("unknown argument(s) ['max_cycle']")):
        aimem_marl.parallel_env(max_cycle=3)


def test_an_obstacle_is_a_contact_not_a_teleport():
    # The obstacle (its face at x = -0.2) stands between the team and the target, so the
    # robots drive into it for the whole episode.
    env = aimem_marl.parallel_env(
        obstacles=((0.0, 0.0, 0.4, 2.0),),
        target=(1.2, 0.0),
        start_distance=1.0,
        start="E",
        max_cycles=200,
    )
    env.reset(seed=0, options={"pose": (-1.5, 0.0, 0.0)})
    stop = -0.2 - env.config.robot_radius  # a robot's centre against the face
    nearest = -math.inf
    for _ in range(40):
        env.step(dict.fromkeys(BOTH, FORWARD))
        assert env.agents, "the episode ended before the team pushed on the obstacle"
        for body in (*env.world.robots, env.world.rod):
            assert body.position.x <= stop + 1e-3, "passed into the obstacle"
        nearest = max(nearest, *(robot.position.x for robot in env.world.robots))
    assert nearest > stop - 1e-3  # the robots reached the face and pushed against it


def test_observation_noise_is_seeded_and_leaves_state_and_infos_clean():
    noisy = aimem_marl.parallel_env(start="S", obs_noise=0.05)
    clean = aimem_marl.parallel_env(start="S")
    a, info_a = noisy.reset(seed=4)
    b, info_b = clean.reset(seed=4)
    assert not np.array_equal(a["robot_0"], b["robot_0"])
    assert info_a["robot_0"]["distance"] == info_b["robot_0"]["distance"]
    np.testing.assert_array_equal(noisy.state(), clean.state())
    again, _ = noisy.reset(seed=4)
    np.testing.assert_array_equal(again["robot_0"], a["robot_0"])


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"action_type": "continuous"},
        {"start": "random", "obs_noise": 0.05},
        {"hazards": ((1.5, 1.5, 0.3),), "obstacles": ((-1.0, 1.0, 0.3, 0.3),)},
    ],
)
def test_infos_are_flat_with_the_same_keys_at_reset_and_every_step(kwargs):
    env = aimem_marl.parallel_env(**kwargs)
    _, infos = env.reset(seed=3)
    keys = {a: tuple(info) for a, info in infos.items()}
    assert all(k == INFO_FIELDS for k in keys.values())
    env.action_space(env.possible_agents[0]).seed(0)
    env.action_space(env.possible_agents[1]).seed(1)
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        _, _, _, _, infos = env.step(actions)
        assert {a: tuple(info) for a, info in infos.items()} == keys
        for info in infos.values():
            assert 0 <= info["start"] < len(START_NAMES)


def test_torch_can_tensorise_every_info_leaf():
    torch = pytest.importorskip("torch")
    env = aimem_marl.parallel_env()
    _, infos = env.reset(seed=0)
    for info in infos.values():
        for key, value in info.items():
            tensor = torch.as_tensor(np.array(value), dtype=torch.float32)
            assert tensor.numel() in (1, 8), key


def _holds(space):
    return len(space.bodies) + len(space.shapes) + len(space.constraints)


def test_a_replaced_or_closed_world_leaves_its_space_empty():
    # pymunk frees a space by walking what it holds; a garbage collection in the middle of
    # that walk can free one of those objects first (a segfault on reset, seen once). The
    # world empties its space as the env lets go of it. Only the space is held here.
    env = aimem_marl.parallel_env(start="random")
    env.reset(seed=0)
    old = env.world.space
    assert _holds(old) > 0
    env.step({"robot_0": FORWARD, "robot_1": FORWARD})
    env.reset()
    assert _holds(old) == 0 and _holds(env.world.space) > 0
    current = env.world.space
    env.close()
    assert env.world is None and env.agents == [] and _holds(current) == 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"robot_0": FORWARD, "robot_1": FORWARD})
    env.reset(seed=1)  # a closed env starts a new episode on reset
    assert _holds(env.world.space) > 0


def test_a_deleted_world_empties_only_a_space_of_its_own():
    from aimem_marl.physics import RodBearingWorld, WorldBatch

    config = RodBearingConfig()
    own = RodBearingWorld(config)
    space = own.space
    del own
    assert _holds(space) == 0
    batch = WorldBatch(config, 2)
    shared = batch.spaces[0]
    held = _holds(shared)
    batch.worlds.pop()  # a world of the batch let go of: the shared space keeps its objects
    assert _holds(shared) == held
    batch.release()
    assert _holds(shared) == 0


def test_every_step_rewards_progress_less_the_step_and_drop_penalties():
    # The reward defaults pinned: progress in D, -0.01 a step, -10 for the drop that ends it.
    config = RodBearingConfig()
    assert config.drop_penalty == 10.0 and config.step_penalty == 0.01
    env = aimem_marl.parallel_env()
    _, infos = env.reset(seed=0)
    distance = infos["robot_0"]["distance"]
    for _ in range(40):
        _, rewards, terminated, _, infos = env.step({"robot_0": 2, "robot_1": 3})
        new = infos["robot_0"]["distance"]
        expected = (distance - new) - 0.01 - 10.0 * infos["robot_0"]["rod_dropped"]
        assert rewards["robot_0"] == pytest.approx(expected)
        distance = new
        if terminated["robot_0"]:
            break
    assert infos["robot_0"]["rod_dropped"]


def test_the_infos_antigen_fields_are_the_encoding_modules_bit_for_bit():
    """team_infos writes aimem_marl.encoding's functions out inline (it runs at every step):
    along random episodes from random starts, every field is what the module computes from
    the same poses (the team's circular-mean heading, the rod's centre, the robots' headings
    and their midpoint), the antigens its codewords."""
    from aimem_marl import encoding

    env = aimem_marl.parallel_env(start="random", max_cycles=40, grip_time=1e9)  # no drops
    space = env.action_space("robot_0")
    space.seed(3)
    checked = 0
    for seed in range(6):
        _, infos = env.reset(seed=seed)
        while True:
            poses = env.unwrapped._poses_now
            (x0, y0, a), (x1, y1, b), (cx, cy, _) = poses
            target = env.config.target
            heading = math.atan2(math.sin(a) + math.sin(b), math.cos(a) + math.cos(b))
            bearing = encoding.target_bearing(heading, (cx, cy), target)
            midpoint = ((x0 + x1) / 2.0, (y0 + y1) / 2.0)
            for agent, theta in zip(env.possible_agents, (a, b), strict=True):
                info = infos[agent]
                assert (info["heading"], info["bearing"]) == (heading, bearing)
                assert info["team_status"] == encoding.team_status(heading)
                assert info["target_status"] == encoding.target_status(bearing)
                team, own = info["robot_team_status"], info["robot_target_status"]
                assert team == encoding.team_status(theta)
                assert info["robot_bearing"] == encoding.target_bearing(theta, midpoint, target)
                assert own == encoding.target_status(info["robot_bearing"])
                code = encoding.DEFAULT_CODE
                for field, t, q in (
                    ("antigen", info["team_status"], info["target_status"]),
                    ("robot_antigen", team, own),
                ):
                    assert np.array_equal(info[f"{field}_binary"], code.encode(t, q, "binary"))
                    assert np.array_equal(info[f"{field}_bipolar"], code.encode(t, q))
                checked += 1
            if not env.agents:
                break
            _, _, _, _, infos = env.step({agent: space.sample() for agent in env.agents})
    assert checked > 200
