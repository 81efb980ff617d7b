"""The immune controllers on the environment: primary then secondary response, team wiring."""

import math

import numpy as np
import pytest

import aimem_marl
from aimem_marl.behaviours import FORWARD, TURN_LEFT
from aimem_marl.encoding import DEFAULT_CODE, location_statuses
from controllers.idiotypic import coupling_rate
from controllers.observation import robot_view
from controllers.teams import (
    DISTANCE_JITTER,
    ImmuneConfig,
    JointTeamController,
    PerRobotController,
    default_bearing_weight,
    objective,
    predicted_gains,
)
from experiments.common import run_episode


def primary_then_secondary(controller, env, seed):
    controller.reset()
    primary, _ = run_episode(env, controller, seed=seed, on_step=controller.observe)
    rules = controller.memory_size()
    controller.reset()
    secondary, _ = run_episode(env, controller, seed=seed, on_step=controller.observe)
    return primary, rules, secondary


@pytest.mark.parametrize("seed, start", list(enumerate("NESW")))
def test_joint_secondary_response_is_faster_and_rises_less(seed, start):
    env = aimem_marl.parallel_env(start=start, max_cycles=300)
    controller = JointTeamController(env, seed=seed)
    primary, rules, secondary = primary_then_secondary(controller, env, seed)
    assert primary.success and primary.steps < env.config.max_cycles
    assert rules > 0
    assert secondary.success and secondary.steps < primary.steps
    assert primary.distance_increases > secondary.distance_increases


@pytest.mark.parametrize("seed, start", list(enumerate("NESW")))
def test_table_secondary_response_is_faster_and_monotone(seed, start):
    env = aimem_marl.parallel_env(start=start, max_cycles=300)
    controller = JointTeamController(env, ImmuneConfig(primary="table"), seed=seed)
    primary, rules, secondary = primary_then_secondary(controller, env, seed)
    assert primary.success and rules > 0
    assert secondary.success and secondary.steps < primary.steps
    rises = np.diff(secondary.distances)
    assert rises.max() <= DISTANCE_JITTER, f"D rose by {rises.max():.4f} m in the secondary"
    assert primary.distance_increases > secondary.distance_increases == 0


def test_joint_controller_gives_both_robots_the_team_behaviour_and_keeps_memory():
    env = aimem_marl.parallel_env(start="E")
    controller = JointTeamController(env, seed=3)
    observations, infos = env.reset(seed=3)
    actions = controller(observations, infos)
    assert actions["robot_0"] == actions["robot_1"]
    controller.reset()
    run_episode(env, controller, seed=3, on_step=controller.observe)
    stored = controller.memory.pairs
    controller.reset()  # a new episode: the memory persists
    assert len(controller.memory) == len(stored) > 0
    assert controller.cells[0].network.n_antigens == 0  # the network starts afresh


def test_without_memory_every_episode_is_a_primary_response():
    env = aimem_marl.parallel_env(start="N")
    controller = JointTeamController(env, seed=0, config=ImmuneConfig(use_memory=False))
    first, _, second = primary_then_secondary(controller, env, 0)
    assert controller.counts()["memory"] == 0
    assert second.distance_increases > 0


def _teach_robot_0(controller, env):
    """Feed robot_0's B-cell one turn towards a target on its left: a fulfilled objective."""
    antigen = DEFAULT_CODE.encode(0, 1, "bipolar")  # heading N, target on the left
    cell = controller.cells[0]
    cell.respond(antigen, distance=2.0, bearing=1.2)
    cell.decision.behaviour = TURN_LEFT  # the behaviour the network happened to run
    cell.network.reinforce(antigen, TURN_LEFT, 0.0)
    cell.learn(distance=2.0, bearing=1.2 - env.config.turn_angle)
    return antigen


def test_shared_memory_recalls_robot_0s_rule_for_robot_1():
    env = aimem_marl.parallel_env()
    controller = PerRobotController(env, seed=0, memory="shared")
    antigen = _teach_robot_0(controller, env)
    assert controller.memory_size() == 1
    decision = controller.cells[1].respond(antigen, distance=2.0, bearing=1.2)
    assert (decision.source, decision.behaviour) == ("memory", TURN_LEFT)


def test_private_memory_keeps_robot_0s_rule_from_robot_1():
    env = aimem_marl.parallel_env()
    controller = PerRobotController(env, seed=0, memory="private")
    antigen = _teach_robot_0(controller, env)
    assert [len(m) for m in controller.memories] == [1, 0]
    decision = controller.cells[1].respond(antigen, distance=2.0, bearing=1.2)
    assert decision.source == "network"


def test_per_robot_shared_memory_learns_the_task_and_repeats_it():
    env = aimem_marl.parallel_env(start="N", max_cycles=300)
    controller = PerRobotController(env, seed=1, memory="shared")
    primary, _, secondary = primary_then_secondary(controller, env, 1)
    assert primary.success and secondary.success
    assert secondary.steps < primary.steps and secondary.distance_increases == 0


def test_a_recalled_response_that_fails_is_not_suitable_again_this_episode():
    env = aimem_marl.parallel_env()
    controller = JointTeamController(env, seed=0)
    cell = controller.cells[0]
    antigen = DEFAULT_CODE.encode(1, 0, "bipolar")
    controller.memory.memorize(antigen, FORWARD)
    assert cell.respond(antigen, 2.0, 0.0).source == "memory"
    cell.learn(distance=2.05, bearing=0.0)  # D rose: the recalled response failed
    assert cell.respond(antigen, 2.05, 0.0).source == "network"
    cell.reset()
    assert cell.respond(antigen, 2.05, 0.0).source == "memory"


def test_objective_weights_a_turn_like_a_forward_step_at_45_degrees():
    cfg = aimem_marl.RodBearingConfig()
    kappa = default_bearing_weight(cfg)
    drive_step = cfg.drive_speed * cfg.control_dt
    assert kappa * cfg.turn_angle == pytest.approx(drive_step * math.cos(math.pi / 4))
    assert objective(2.0, -0.5, kappa) == pytest.approx(2.0 + 0.5 * kappa)


def test_coupling_rate_is_eq7_between_b_cells():
    a = np.array([0.6, 0.5, 0.4, 0.3])
    b = np.array([0.7, 0.2, 0.1, 0.2])
    m = np.array([[0.0, 0.5, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]])
    # Antibody 0 of the partner stimulates antibody 1 here (m_01 = 0.5): +0.5 * a_1 * b_0;
    # antibody 0 here is suppressed by the partner's antibody 1: -k3 * 0.5 * a_0 * b_1.
    expected = np.array([-2.0 * 0.5 * 0.6 * 0.2, 0.5 * 0.5 * 0.7, 0.0, 0.0])
    np.testing.assert_allclose(coupling_rate(a, b, m, k3=2.0), expected)


def test_coupling_pulls_the_robots_towards_the_same_behaviour():
    env = aimem_marl.parallel_env(start="N")
    controller = PerRobotController(env, seed=0, config=ImmuneConfig(coupling=1.0))
    first, second = (cell.network for cell in controller.cells)
    first.add_stimulus(np.array([0.0, 0.0, 2.0, 0.0]))  # robot_0 leans forward
    before = second.stimulus
    controller._couple()
    change = second.stimulus - before
    assert change.argmax() == FORWARD and change[FORWARD] > 0


def test_immune_controllers_need_discrete_actions_and_valid_config():
    with pytest.raises(ValueError, match="action_type='discrete'"):
        JointTeamController(aimem_marl.parallel_env(action_type="continuous"))
    with pytest.raises(ValueError, match="memory"):
        PerRobotController(aimem_marl.parallel_env(), memory="pooled")
    with pytest.raises(ValueError, match="ImmuneConfig.bearing_weight"):
        ImmuneConfig(bearing_weight=-1.0)
    with pytest.raises(ValueError, match="ImmuneConfig.coupling"):
        ImmuneConfig(coupling=float("nan"))


def test_same_seed_same_decisions():
    def trace(seed, episode_seed=5):
        env = aimem_marl.parallel_env(start="cardinal")
        controller = PerRobotController(env, seed=seed, memory="private")
        out = []
        for episode in range(2):
            controller.reset()
            result, _ = run_episode(
                env, controller, seed=episode_seed + episode, on_step=controller.observe
            )
            out.append((result.steps, tuple(result.distances)))
        return out

    assert trace(5) == trace(5)
    assert trace(6) != trace(5)  # the same episodes, decided by another controller seed


def test_algorithm_loop_matches_the_episode_runner():
    env = aimem_marl.parallel_env(start="W")
    from controllers.teams import primary_immune_memory_response

    a = JointTeamController(env, seed=2)
    trace = primary_immune_memory_response(env, a, seed=2)
    b = JointTeamController(env, seed=2)
    b.reset()
    result, _ = run_episode(env, b, seed=2, on_step=b.observe)
    assert [info["distance"] for info in trace] == result.distances
    assert trace[-1]["success"] and len(a.memory) == len(b.memory) > 0


def test_common_seeding_makes_identical_robots_agree_and_independent_ones_diverge():
    env = aimem_marl.parallel_env(start="N")
    common = PerRobotController(env, seed=0, memory="private", seeding="common")
    common.reset()
    disagreements = []

    def record(actions, rewards, infos):
        disagreements.append(actions["robot_0"] != actions["robot_1"])
        common.observe(actions, rewards, infos)

    result, _ = run_episode(env, common, seed=0, on_step=record)
    assert result.success and not any(disagreements)
    independent = PerRobotController(env, seed=0, memory="private")
    independent.reset()
    result, _ = run_episode(env, independent, seed=0, on_step=independent.observe)
    assert result.rod_dropped
    with pytest.raises(ValueError, match="seeding"):
        PerRobotController(env, seeding="shared")


def test_cli_reports_bad_input_in_one_line(capsys, tmp_path):
    from experiments.cli import main

    code = main(
        [
            "evaluate",
            "--controller",
            "mappo",
            "--checkpoint",
            str(tmp_path / "none.pt"),
            "--episodes",
            "1",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("aimem ")]
    assert len(lines) == 1 and lines[0].startswith("aimem evaluate: error:"), lines
    assert "none.pt" in lines[0], lines


def test_with_overrides_replaces_nested_fields_and_names_unknown_ones():
    from controllers.teams import ImmuneConfig, with_overrides

    config = with_overrides(
        ImmuneConfig(), {"network.k4": 2.0, "memory.theta": 0.5, "use_memory": False}
    )
    assert config.network.k4 == 2.0 and config.memory.theta == 0.5 and not config.use_memory
    assert ImmuneConfig().network.k4 == 1.0  # the original is untouched
    with pytest.raises(ValueError, match="network.k9"):
        with_overrides(ImmuneConfig(), {"network.k9": 1})
    with pytest.raises(ValueError, match="bogus"):
        with_overrides(ImmuneConfig(), {"bogus": 1})
    with pytest.raises(ValueError, match="k4"):
        with_overrides(ImmuneConfig(), {"network.k4": -1.0})


def test_per_robot_robots_learn_the_episodes_last_step_only_with_learn_last_step():
    """A robot learns a step at its next decision; the step that ends an episode has none, and
    only ``learn_last_step`` learns it, in ``finish``, from the final observations."""
    from controllers.teams import primary_immune_memory_response
    from experiments.evaluate import evaluate

    env = aimem_marl.parallel_env(start="random")
    traces, controllers = [], []
    for learn in (False, True):
        controller = PerRobotController(env, ImmuneConfig(learn_last_step=learn), seed=4)
        traces.append(primary_immune_memory_response(env, controller, seed=4))
        controllers.append(controller)
    # The same episode (the last step is learned after it), then an unlearned last decision
    # without the option and none left with it.
    assert traces[0] == traces[1]
    assert all(cell.decision is not None for cell in controllers[0].cells)
    assert all(cell.decision is None for cell in controllers[1].cells)
    # evaluate (run_episode's on_end) calls finish too; the learned last steps change what
    # later episodes do.
    rows = []
    for learn in (False, True):
        controller = PerRobotController(env, ImmuneConfig(learn_last_step=learn), seed=0)
        episodes, _ = evaluate(controller, env.config, list(range(100, 112)))
        assert all(cell.decision is None for cell in controller.cells) == learn
        rows.append([(r["steps"], r["success"]) for r in episodes])
    assert rows[0][0] == rows[1][0] and rows[0] != rows[1]
    with pytest.raises(ValueError, match="learn_last_step: expected a bool"):
        ImmuneConfig(learn_last_step=1)


# --- the antigen read as places (ImmuneConfig.situation) -----------------------------------


def test_the_location_reading_of_a_cardinal_start_names_the_start_and_the_way_to_the_target():
    for team, start in enumerate("NESW"):
        env = aimem_marl.parallel_env(start=start)
        observations, infos = env.reset(seed=0)
        info = infos["robot_0"]
        # Seen from the target the team lies at its start; the target lies the other way
        # (N -> Q4, south; E -> Q3, west; S -> Q2, north; W -> Q1, east).
        assert location_statuses(info["heading"] + info["bearing"]) == (team, (3, 2, 1, 0)[team])
        # Each robot's own reading, from its observation, agrees with the team's.
        for agent in env.agents:
            view = robot_view(observations[agent])
            assert location_statuses(view.heading + view.bearing) == (team, (3, 2, 1, 0)[team])


def test_a_location_antigen_is_blind_to_the_heading_a_heading_antigen_is_not():
    env = aimem_marl.parallel_env(start="N")
    antigens = {"heading": set(), "location": set()}
    for heading in (0.0, 0.5 * math.pi, math.pi, -0.5 * math.pi):
        observations, infos = env.reset(seed=0, options={"pose": (0.0, 2.0, heading)})
        for situation, seen in antigens.items():
            controller = JointTeamController(env, ImmuneConfig(situation=situation), seed=0)
            controller(observations, infos)
            team = controller.cells[0].decision.antigen.tobytes()
            seen.add(team)
            # Each robot, from its own observation, reads the team's antigen (the robots
            # are aligned at a start pose, and their midpoint is the rod's centre).
            robots = PerRobotController(env, ImmuneConfig(situation=situation), seed=0)
            robots(observations, {agent: {} for agent in infos})
            assert {cell.decision.antigen.tobytes() for cell in robots.cells} == {team}
    assert len(antigens["location"]) == 1 and len(antigens["heading"]) == 4
    with pytest.raises(ValueError, match="ImmuneConfig.situation"):
        ImmuneConfig(situation="place")


def test_predicted_gains_by_hand():
    """m computed from D (or J): the fall each behaviour gives in one step, in forward steps."""
    step, turn = 0.1, math.radians(20)
    # Target straight ahead at 2 m: forward gains one step, backward loses one, a turn in
    # place leaves D (weight 0) as it is and, with the bearing term, loses kappa * turn.
    assert predicted_gains(2.0, 0.0, step, turn, 0.0).tolist() == [0.0, 0.0, 1.0, -1.0]
    kappa = 0.2
    loss = -kappa * turn / step
    np.testing.assert_allclose(predicted_gains(2.0, 0.0, step, turn, kappa), [loss, loss, 1, -1])
    # Target 90 degrees to the left: forward and backward both move away (D' = sqrt(D^2 +
    # s^2)); with the bearing term, turning left gains kappa * turn, right loses as much.
    away = (2.0 - math.hypot(2.0, step)) / step
    np.testing.assert_allclose(
        predicted_gains(2.0, math.pi / 2, step, turn, 0.0), [0, 0, away, away], atol=1e-12
    )
    gains = predicted_gains(2.0, math.pi / 2, step, turn, kappa)
    assert gains[0] == pytest.approx(kappa * turn / step)
    assert gains[1] == pytest.approx(-kappa * turn / step)
    # Forward also turns the bearing: atan2(2, -0.1) - pi/2 more of it.
    forward_bearing = math.atan2(2.0, -step)
    assert gains[2] == pytest.approx(
        (2.0 + kappa * math.pi / 2 - math.hypot(2.0, step) - kappa * forward_bearing) / step
    )
    # Clipped to [-1, 1]: a large kappa would make a turn worth more than a step.
    assert predicted_gains(2.0, math.pi / 2, step, turn, 10.0).max() == 1.0


def test_the_predicted_fall_of_d_is_what_the_physics_gives():
    """The kinematic model the computed m reads, against a step of the env (both robots
    execute the behaviour), after three steps of each behaviour from two poses: exact where
    the behaviour goes on, within a quarter of a step where it changes (the model leaves out
    acceleration: from rest a step falls ~10% short, a reversal ~20%), never of the wrong
    sign where it predicts a quarter of a step or more."""
    env = aimem_marl.parallel_env(start="N")
    step = env.config.drive_speed * env.config.control_dt
    for pose in ((0.0, 2.2, -1.0), (1.0, 1.5, 2.5)):
        for before_it in range(4):
            for behaviour in range(4):
                observations, infos = env.reset(seed=0, options={"pose": pose})
                for _ in range(3):
                    _, _, _, _, infos = env.step(dict.fromkeys(env.agents, before_it))
                before = infos["robot_0"]
                gains = predicted_gains(
                    before["distance"], before["bearing"], step, env.config.turn_angle, 0.0
                )
                _, _, _, _, infos = env.step(dict.fromkeys(env.agents, behaviour))
                measured = (before["distance"] - infos["robot_0"]["distance"]) / step
                error = abs(measured - gains[behaviour])
                case = (pose, before_it, behaviour, measured, gains[behaviour])
                assert error < (1e-3 if behaviour == before_it else 0.25), case
                if abs(gains[behaviour]) >= 0.25:
                    assert measured * gains[behaviour] > 0, case


@pytest.mark.parametrize("stimulation", ["distance", "objective"])
def test_a_computed_stimulation_is_the_prediction_and_learns_nothing(stimulation):
    env = aimem_marl.parallel_env(start="E")
    config = ImmuneConfig(stimulation=stimulation)
    controller = JointTeamController(env, config, seed=0)
    network = controller.cells[0].network
    observations, infos = env.reset(seed=0)
    weight = default_bearing_weight(env.config) if stimulation == "objective" else 0.0
    step = env.config.drive_speed * env.config.control_dt
    for _ in range(20):
        info = infos["robot_0"]
        actions = controller(observations, infos)
        antigen = controller.cells[0].decision.antigen
        expected = predicted_gains(
            info["distance"], info["bearing"], step, env.config.turn_angle, weight
        )
        assert network.stimulation(antigen).tolist() == expected.tolist()
        observations, _, _, _, infos = env.step(actions)
        controller.observe(actions, {}, infos)
        # learn() reinforced nothing: m is still the prediction made at the decision.
        assert network.stimulation(antigen).tolist() == expected.tolist()
    with pytest.raises(ValueError, match="ImmuneConfig.stimulation: expected one of"):
        ImmuneConfig(stimulation="D")
    # A field that acts only on a learned m is refused off its default, not left unused.
    with pytest.raises(ValueError, match="ImmuneConfig.prime_from_memory: acts on a learned m"):
        ImmuneConfig(stimulation=stimulation, prime_from_memory=False)
