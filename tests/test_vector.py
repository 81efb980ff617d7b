"""The vector envs: each world is the single env with its seed, step for step, with autoreset.

The loop env and the batched env's ``overlap`` layout are bit-identical to the single env;
the batched env's default ``apart`` layout agrees with it to a tolerance over whole episodes
and succeeds as often with a fixed controller.
"""

import functools
import math

import numpy as np
import pytest

import aimem_marl
from aimem_marl import physics
from aimem_marl.behaviours import FORWARD
from aimem_marl.physics import WorldBatch
from aimem_marl.rod_bearing import AGENTS, OBS_DIM, STATE_DIM, _point_box_distance
from aimem_marl.vector import (
    BATCHED_INFO_FIELDS,
    RodBearingLoopVecEnv,
    RodBearingVecEnv,
    vector_env,
)

EXACT = {
    "loop": RodBearingLoopVecEnv,
    "batched-overlap": functools.partial(RodBearingVecEnv, layout="overlap"),
}
# The apart layout's tolerance: world coordinates carry offsets of ~10 m, so positions round
# differently from a lone world's; over the whole episodes of these tests observations (and
# states) stay within this of the single env's, and every episode ends on the same step.
APART_TOLERANCE = 1e-6


def team_actions(rng, n, discrete=True):
    """Mostly the same behaviour for both robots (episodes last), sometimes not (rods drop)."""
    if not discrete:
        same = rng.uniform(-0.5, 0.5, (n, 1, 2)).repeat(2, axis=1)
        other = rng.uniform(-0.5, 0.5, (n, 2, 2))
        pick = rng.random(n) < 0.1
        return np.where(pick[:, None, None], other, same).astype(np.float32)
    same = rng.integers(0, 4, (n, 1)).repeat(2, axis=1)
    other = rng.integers(0, 4, (n, 2))
    return np.where((rng.random(n) < 0.15)[:, None], other, same)


def single_step(env, action, discrete):
    actions = {a: (int(action[j]) if discrete else action[j]) for j, a in enumerate(AGENTS)}
    return env.step(actions)


@pytest.mark.parametrize("kind", sorted(EXACT))
@pytest.mark.parametrize(
    "env_kwargs",
    [
        {"action_type": "discrete"},
        {"action_type": "continuous"},
        {"start": "random", "obs_noise": 0.02, "hazards": ((1.0, 1.0, 0.4),)},
        # A wall across the arena that random walks meet (9 robot-steps against it here).
        {"start": "random", "obstacles": ((0.0, 1.2, 3.0, 0.4),)},
    ],
    ids=["discrete", "continuous", "noise-hazard", "obstacle"],
)
def test_each_world_follows_the_single_env_with_its_seed_step_for_step(kind, env_kwargs):
    seeds = [11, 12, 13]
    kwargs = {"max_cycles": 25, **env_kwargs}
    action_type = kwargs.get("action_type", "discrete")
    vec = EXACT[kind](len(seeds), **kwargs)
    singles = [aimem_marl.parallel_env(**kwargs) for _ in seeds]
    obs, infos = vec.reset(seed=seeds)
    for i, (env, seed) in enumerate(zip(singles, seeds, strict=True)):
        single_obs, single_infos = env.reset(seed=seed)
        assert np.array_equal(obs[i], np.stack([single_obs[a] for a in AGENTS]))
        assert np.array_equal(vec.state()[i], env.state())
    rng = np.random.default_rng(0)
    discrete = action_type == "discrete"
    seen = {"terminated": 0, "truncated": 0, "hazard": 0, "contact": 0}
    radius = singles[0].config.robot_radius
    for _ in range(300):
        actions = team_actions(rng, len(seeds), discrete)
        obs, rewards, terminated, truncated, infos = vec.step(actions)
        states = vec.state()
        for i, env in enumerate(singles):
            s_obs, s_rew, s_term, s_trunc, s_infos = single_step(env, actions[i], discrete)
            info = s_infos["robot_0"]
            assert rewards[i].tolist() == [s_rew[a] for a in AGENTS]
            assert terminated[i] == s_term["robot_0"] and truncated[i] == s_trunc["robot_0"]
            for name in BATCHED_INFO_FIELDS:
                if terminated[i] or truncated[i]:
                    assert infos["final_info"][i][name] == info[name]
                else:
                    assert infos[name][i] == info[name]
            final = np.stack([s_obs[a] for a in AGENTS])
            seen["hazard"] += bool(info["hazard"])
            seen["contact"] += any(
                _point_box_distance(*robot.position, (x - w / 2, y - h / 2, x + w / 2, y + h / 2))
                <= radius + 1e-3
                for robot in env.world.robots
                for x, y, w, h in env.config.obstacles
            )
            if terminated[i] or truncated[i]:
                seen["terminated" if terminated[i] else "truncated"] += 1
                assert infos["_final"][i]
                assert np.array_equal(infos["final_observation"][i], final)
                assert np.array_equal(infos["final_state"][i], env.state())
                s_obs, _ = env.reset()
            else:
                assert not infos["_final"][i] and infos["final_info"][i] is None
            assert np.array_equal(obs[i], np.stack([s_obs[a] for a in AGENTS]))
            assert np.array_equal(states[i], env.state())
    assert seen["terminated"] >= 3 and seen["truncated"] >= 3, seen
    # The case's named path was taken: a hazard ended an episode, a robot met the obstacle.
    assert seen["hazard"] >= (1 if "hazards" in env_kwargs else 0), seen
    assert seen["contact"] >= (1 if "obstacles" in env_kwargs else 0), seen


def test_autoreset_hands_back_the_finished_episode_and_starts_the_next():
    vec = vector_env(2, max_cycles=5, grip_time=1e9)
    vec.reset(seed=0)
    forward = np.full((2, 2), 2)
    for _ in range(4):
        obs, rewards, terminated, truncated, infos = vec.step(forward)
        assert not infos["_final"].any()
    returns_before = infos["episode_return"].copy()
    obs, rewards, terminated, truncated, infos = vec.step(forward)
    assert truncated.all() and not terminated.any()
    assert infos["_final"].all()
    for i in range(2):
        final = infos["final_info"][i]
        assert final["step"] == 5
        assert final["episode_return"] == pytest.approx(returns_before[i] + rewards[i, 0])
        assert infos["final_observation"][i, 0, 14] == pytest.approx(1.0)  # time fraction 5/5
    # The returned observations are the next episode's first: step 0, time fraction 0.
    assert (infos["step"] == 0).all() and (obs[:, :, 14] == 0).all()
    assert (infos["episode_return"] == 0).all()


def test_truncation_and_termination_are_never_both_true():
    vec = vector_env(4, max_cycles=8)
    vec.reset(seed=3)
    rng = np.random.default_rng(1)
    kinds = set()
    for _ in range(200):
        _, _, terminated, truncated, infos = vec.step(team_actions(rng, 4))
        assert not (terminated & truncated).any()
        for i in np.flatnonzero(terminated):
            info = infos["final_info"][i]
            assert info["success"] or info["rod_dropped"] or info["hazard"]
            kinds.add("terminated")
        for i in np.flatnonzero(truncated):
            assert infos["final_info"][i]["step"] == 8
            kinds.add("truncated")
    assert kinds == {"terminated", "truncated"}


def test_int_seed_seeds_world_i_with_seed_plus_i():
    vec = vector_env(3, layout="overlap")
    obs, _ = vec.reset(seed=40)
    again, _ = vector_env(3, layout="overlap").reset(seed=[40, 41, 42])
    assert np.array_equal(obs, again)
    single, _ = aimem_marl.parallel_env().reset(seed=42)
    assert np.array_equal(obs[2], np.stack([single[a] for a in AGENTS]))
    apart, _ = vector_env(3).reset(seed=40)
    assert np.abs(apart - obs).max() <= APART_TOLERANCE


def test_shapes_and_dtypes_are_as_documented():
    vec = vector_env(5)
    obs, infos = vec.reset(seed=0)
    assert obs.shape == (5, 2, OBS_DIM) and obs.dtype == np.float32
    assert vec.state().shape == (5, STATE_DIM) and vec.state().dtype == np.float32
    obs, rewards, terminated, truncated, infos = vec.step(np.zeros((5, 2), dtype=np.int64))
    assert rewards.shape == (5, 2) and rewards.dtype == np.float64
    assert terminated.shape == truncated.shape == (5,) and terminated.dtype == bool
    assert infos["final_observation"].shape == (5, 2, OBS_DIM)
    assert infos["final_state"].shape == (5, STATE_DIM)
    assert len(infos["final_info"]) == 5


def test_bad_actions_and_seeds_raise_with_the_expected_shape():
    vec = vector_env(2)
    with pytest.raises(RuntimeError, match="before reset"):
        vec.step(np.zeros((2, 2), dtype=int))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        vec.step(np.zeros(2, dtype=int))
    with pytest.raises(ValueError, match="integer behaviours"):
        vec.step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="2 ints"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="num_envs"):
        vector_env(0)
    cont = vector_env(2, action_type="continuous")
    cont.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 2, 2\)"):
        cont.step(np.zeros((2, 2), dtype=np.float32))


def test_the_apart_layout_keeps_to_the_single_env_within_its_tolerance_over_whole_episodes():
    kwargs = {"max_cycles": 40, "start": "random", "hazards": ((1.0, 1.0, 0.4),)}
    n = 6
    vec = RodBearingVecEnv(n, **kwargs)
    loop = RodBearingLoopVecEnv(n, **kwargs)
    a, _ = vec.reset(seed=21)
    b, _ = loop.reset(seed=21)
    assert np.abs(a - b).max() <= APART_TOLERANCE
    rng = np.random.default_rng(2)
    ends = 0
    worst = 0.0
    for _ in range(250):
        actions = team_actions(rng, n)
        oa, ra, ta, ua, ia = vec.step(actions)
        ob, rb, tb, ub, ib = loop.step(actions)
        assert np.array_equal(ta, tb) and np.array_equal(ua, ub)
        assert np.array_equal(ia["_final"], ib["_final"])
        worst = max(worst, np.abs(oa - ob).max(), np.abs(vec.state() - loop.state()).max())
        assert np.abs(ra - rb).max() <= APART_TOLERANCE
        for i in np.flatnonzero(ia["_final"]):
            ends += 1
            assert ia["final_info"][i]["success"] == ib["final_info"][i]["success"]
            assert ia["final_info"][i]["start"] == ib["final_info"][i]["start"]
    assert worst <= APART_TOLERANCE, worst
    assert worst > 0.0  # the layout really is not bit-identical (else the test says nothing)
    assert ends >= 20


@pytest.mark.slow
def test_the_apart_layout_succeeds_as_often_as_the_single_env_over_200_seeded_episodes():
    """``aimem bench equivalence``'s comparison (experiments.equivalence), as it must hold on
    any CPU: the same successes, at most 1% of the episodes apart in outcome or length."""
    from experiments import equivalence

    result = equivalence.measure(seed=1000)
    assert result["episodes"] == equivalence.EPISODES == 200
    # A real mix of outcomes, or the comparison says nothing.
    assert 0.2 < result["successes"]["single"] / 200 < 0.9, result["successes"]
    assert result["successes"]["batched"] == result["successes"]["single"]
    assert result["same_outcome"] >= 198 and result["same_length"] >= 198
    assert equivalence.agrees(result)
    assert not equivalence.agrees({**result, "same_length": 197})


def test_world_batch_rejects_bad_layouts():
    config = aimem_marl.parallel_env().config
    with pytest.raises(ValueError, match="layout"):
        WorldBatch(config, 2, layout="stacked")
    with pytest.raises(ValueError, match="worlds_per_space"):
        WorldBatch(config, 40, layout="overlap", worlds_per_space=33)
    with pytest.raises(ValueError, match="vector"):
        vector_env(2, vector="threads")


def test_bad_behaviours_and_wheel_speeds_name_the_world_and_the_robot():
    vec = vector_env(3)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions\[1, 0\] \(robot_0 of world 1\).*0\.\.3"):
        vec.step(np.array([[0, 0], [4, 0], [0, 0]]))
    cont = vector_env(2, action_type="continuous")
    cont.reset(seed=0)
    speeds = np.zeros((2, 2, 2), dtype=np.float32)
    speeds[0, 1, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions\[0, 1\] \(robot_1 of world 0\)"):
        cont.step(speeds)


def test_ten_worlds_in_one_space_stay_exact_through_many_drops_and_resets():
    # Drops move rod joints around chipmunk's array and resets zero the joints' impulses in
    # place (WorldBatch._drop, _restart); each world must still be the single env, bit for bit.
    seeds = list(range(30, 40))
    vec = RodBearingVecEnv(len(seeds), layout="overlap", max_cycles=15)
    singles = [aimem_marl.parallel_env(max_cycles=15) for _ in seeds]
    obs, _ = vec.reset(seed=seeds)
    for env, seed in zip(singles, seeds, strict=True):
        env.reset(seed=seed)
    rng = np.random.default_rng(5)
    drops = resets = 0
    for _ in range(120):
        actions = rng.integers(0, 4, (len(seeds), 2))
        obs, _, terminated, truncated, infos = vec.step(actions)
        # A drop ends its episode: it shows in the finished episode's final info.
        drops += sum(f is not None and f["rod_dropped"] for f in infos["final_info"])
        for i, env in enumerate(singles):
            s_obs, *_ = single_step(env, actions[i], True)
            if terminated[i] or truncated[i]:
                resets += 1
                s_obs, _ = env.reset()
            assert np.array_equal(obs[i], np.stack([s_obs[a] for a in AGENTS])), i
    assert drops >= 20 and resets >= 40, (drops, resets)


def test_both_paths_of_the_grip_rule_give_the_single_envs_numbers(monkeypatch):
    # WorldBatch.drive checks after every substep only the rods that can drop in the step
    # (_GripRule); the others' grip rule runs after the last substep (_grip_rule_after), on
    # rods under the limit throughout or over it for some substeps. Each must give the
    # single env's tension, rewards and observations bit for bit, and each must have run.
    seen = {"checked": 0, "after_under": 0, "after_over": 0}
    checked_init, after = physics._GripRule.__init__, WorldBatch._grip_rule_after

    def counting_init(self, *args):
        seen["checked"] += 1
        checked_init(self, *args)

    def counting_after(self, impulses, overload):
        over = impulses.max() / self.config.substep_dt > self.config.tension_limit
        seen["after_over" if over else "after_under"] += 1
        return after(self, impulses, overload)

    monkeypatch.setattr(physics._GripRule, "__init__", counting_init)
    monkeypatch.setattr(WorldBatch, "_grip_rule_after", counting_after)
    seeds = list(range(50, 62))
    kwargs = {"max_cycles": 40}
    vec = RodBearingVecEnv(len(seeds), layout="overlap", **kwargs)
    singles = [aimem_marl.parallel_env(**kwargs) for _ in seeds]
    vec.reset(seed=seeds)
    for env, seed in zip(singles, seeds, strict=True):
        env.reset(seed=seed)
    rng = np.random.default_rng(9)
    drops = 0
    for _ in range(150):
        actions = team_actions(rng, len(seeds))
        obs, reward, terminated, truncated, infos = vec.step(actions)
        drops += sum(f is not None and f["rod_dropped"] for f in infos["final_info"])
        for i, env in enumerate(singles):
            s_obs, s_reward, *_, s_infos = single_step(env, actions[i], True)
            if not (terminated[i] or truncated[i]):
                assert infos["rod_tension"][i] == s_infos["robot_0"]["rod_tension"], i
            assert reward[i, 0] == s_reward["robot_0"], i
            if terminated[i] or truncated[i]:
                s_obs, _ = env.reset()
            assert np.array_equal(obs[i], np.stack([s_obs[a] for a in AGENTS])), i
    assert drops >= 10 and min(seen.values()) >= 10, (drops, seen)


def test_the_joint_memory_layout_is_found_here_and_a_wrong_one_is_refused(monkeypatch):
    # The pinned pymunk has the layout WorldBatch reads, so the batched env takes that path.
    assert physics.joint_memory_layout() == (
        physics._PIVOT_JACC,
        physics._GEAR_JACC,
        physics._PIVOT_ANCHOR_A,
    )
    assert RodBearingVecEnv(2).worlds._memory is not None
    wrong_offsets = (
        ("_PIVOT_JACC", 184),
        ("_GEAR_JACC", 136),
        ("_PIVOT_ANCHOR_A", 120),
        ("_HEADER_USER_DATA", 88),
    )
    for name, wrong in wrong_offsets:
        with monkeypatch.context() as patch:
            patch.setattr(physics, name, wrong)
            physics.joint_memory_layout.cache_clear()
            assert physics.joint_memory_layout() is None, name
    physics.joint_memory_layout.cache_clear()
    assert physics.joint_memory_layout() is not None


def test_chipmunks_api_alone_gives_the_joint_memory_paths_results(monkeypatch):
    # Where the layout is not found, WorldBatch re-initialises joints through chipmunk's API:
    # the same numbers, through many drops and resets, for both layouts and both action
    # types (continuous actions drive arcs, whose drive pivots' anchors move every step).
    def run(layout, action_type):
        vec = RodBearingVecEnv(20, layout=layout, max_cycles=12, action_type=action_type)
        obs, _ = vec.reset(seed=7)
        rng = np.random.default_rng(8)
        out = [obs]
        finished = 0
        for _ in range(60):
            if action_type == "discrete":
                actions = rng.integers(0, 4, (20, 2))
            else:
                actions = rng.uniform(-0.5, 0.5, (20, 2, 2)).astype(np.float32)
            obs, reward, terminated, truncated, infos = vec.step(actions)
            out += [obs, reward, infos["rod_tension"], vec.state()]
            finished += int((terminated | truncated).sum())
        return vec.worlds._memory is None, out, finished

    for layout in ("apart", "overlap"):
        for action_type in ("discrete", "continuous"):
            fast_api, fast, finished = run(layout, action_type)
            with monkeypatch.context() as patch:
                patch.setattr(physics, "joint_memory_layout", lambda: None)
                slow_api, slow, _ = run(layout, action_type)
            assert (fast_api, slow_api) == (False, True)
            assert finished >= 60, finished
            same = all(np.array_equal(a, b) for a, b in zip(fast, slow, strict=True))
            assert same, (layout, action_type)


def test_close_empties_the_spaces_and_refuses_to_step_or_reset():
    vec = RodBearingVecEnv(4, start="random")
    vec.reset(seed=0)
    vec.step(np.zeros((4, 2), dtype=np.int64))
    spaces = vec.worlds.spaces
    assert all(len(space.bodies) > 0 for space in spaces)
    vec.close()
    vec.close()  # idempotent
    assert all(not space.bodies and not space.shapes and not space.constraints for space in spaces)
    with pytest.raises(RuntimeError, match="after close"):
        vec.step(np.zeros((4, 2), dtype=np.int64))
    with pytest.raises(RuntimeError, match="after close"):
        vec.reset(seed=0)


def test_the_loop_env_restarts_the_episode_return_at_an_autoreset():
    from aimem_marl.vector import RodBearingLoopVecEnv

    vec = RodBearingLoopVecEnv(2, max_cycles=5, grip_time=1e9)
    vec.reset(seed=0)
    for _ in range(5):
        _, rewards, _, truncated, infos = vec.step(np.full((2, 2), 2))
    assert truncated.all() and (infos["episode_return"] == 0).all()
    _, rewards, _, _, infos = vec.step(np.full((2, 2), 2))
    np.testing.assert_allclose(infos["episode_return"], rewards[:, 0])


def test_a_drop_on_the_step_that_reaches_the_target_is_a_failure_in_the_batch(monkeypatch):
    # As the single env: the world that drops its rod as it reaches the target fails; the
    # other, the same step without the drop, succeeds.
    vec = RodBearingVecEnv(2, max_cycles=100)
    vec.reset(seed=[0, 1], options={"pose": (0.0, 0.40, -math.pi / 2)})
    drive = vec.worlds.drive
    monkeypatch.setattr(vec.worlds, "drive", lambda *a: drive(*a) | np.array([True, False]))
    _, rewards, terminated, _, infos = vec.step(np.full((2, 2), FORWARD))
    assert terminated.tolist() == [True, True]
    assert [i["success"] for i in infos["final_info"]] == [False, True]
    assert [i["rod_dropped"] for i in infos["final_info"]] == [True, False]
    assert rewards[0, 0] < 0 < rewards[1, 0] - vec.config.success_reward
    vec.close()
