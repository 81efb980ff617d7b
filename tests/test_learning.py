"""Sample cost and learning curves (experiments.learning) and the baselines on the immune
controllers' footing (Q-learning, joint PPO, memory-off immune controllers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aimem_marl.config import RodBearingConfig
from aimem_marl.rod_bearing import AGENTS, RodBearingEnv
from controllers import REGISTRY, make_controller
from experiments import learning
from experiments.common import run_episode


def _rows(successes: list[bool], steps: int = 10) -> list[dict]:
    return [{"steps": steps, "success": s} for s in successes]


def test_online_sample_cost_counts_every_step_up_to_the_first_full_window_at_90_percent():
    # 2 failures, then successes: the first window of 20 with >= 18 successes ends at
    # episode 20 (episodes 1..20 hold 2 failures), after 20 episodes of 10 steps.
    curve = learning.online_curve(_rows([False, False] + [True] * 30))
    assert learning.sample_cost(curve) == (200.0, True)
    # 3 failures in the first 20: the window must slide past the first one.
    curve = learning.online_curve(_rows([False, False, False] + [True] * 30))
    assert learning.sample_cost(curve) == (210.0, True)
    # Never 18 of 20: censored at the whole budget.
    never = learning.online_curve(_rows([True, False] * 20))
    assert learning.sample_cost(never) == (400.0, False)
    # Fewer than 20 episodes: no full window, however good.
    assert learning.sample_cost(learning.online_curve(_rows([True] * 19))) == (190.0, False)


def test_auc_is_the_normalised_area_under_the_step_curve():
    curve = learning.Curve(
        np.array([100.0, 200.0]), np.array([0.5, 1.0]), np.array([True, True]), 200.0
    )
    # 0 on [0, 100), 0.5 on [100, 200), 1 from 200 on; horizon 400: (50 + 200) / 400.
    assert learning.auc(curve, 400.0) == pytest.approx(250 / 400, abs=1e-3)
    # Log axis from 100 to 10^4: 0.5 over one half-decade... log10(2) of 2 decades, then 1.
    expected = (0.5 * math.log10(2) + (2 - math.log10(2))) / 2
    assert learning.auc(curve, 1e4, log=True) == pytest.approx(expected, abs=1e-3)
    with pytest.raises(ValueError, match="horizon"):
        learning.auc(curve, 50.0, log=True)


def test_auc_reads_full_windows_alone_and_its_ceiling_is_the_area_after_the_first():
    # An online learner that wins from its first episode: its windows of 1..19 episodes are
    # at 100% too, but only the full ones (from the 20th episode, step 200) count.
    curve = learning.online_curve(_rows([True] * 30))
    assert curve.success[0] == 1.0 and not curve.full[0]
    assert learning.auc(curve, 400.0) == pytest.approx(200 / 400, abs=1e-3)
    assert learning.auc_ceiling(curve, 400.0) == pytest.approx(200 / 400, abs=1e-3)
    expected = (math.log10(1e4) - math.log10(200)) / 2  # log axis, 100 to 10^4
    assert learning.auc(curve, 1e4, log=True) == pytest.approx(expected, abs=1e-3)
    # A checkpointed curve first evaluated at 10^3 of a 10^4 horizon: at most half.
    trained = learning.Curve(
        np.array([1e3, 2e3]), np.array([0.0, 0.5]), np.array([True, True]), 2e3
    )
    assert learning.auc_ceiling(trained, 1e4, log=True) == pytest.approx(0.5, abs=1e-3)
    assert learning.auc(trained, 1e4, log=True) < learning.auc_ceiling(trained, 1e4, log=True)
    # No full window: nothing to read.
    assert learning.auc(learning.online_curve(_rows([True] * 19)), 400.0) == 0.0


def test_trained_curve_takes_the_run_budget_and_sorts_its_points():
    points = [
        {"env_steps": 2048, "episodes": 20, "success_rate": 0.95},
        {"env_steps": 1024, "episodes": 20, "success_rate": 0.5},
    ]
    curve = learning.trained_curve(points, budget=4096)
    assert list(curve.steps) == [1024, 2048] and curve.budget == 4096
    assert learning.sample_cost(curve) == (2048.0, True)


def test_heldout_seeds_are_disjoint_from_the_evaluation_seeds_of_the_same_seed(in_new_process):
    from experiments.evaluate import episode_seeds

    assert not set(learning.heldout_seeds(0)) & set(episode_seeds(0, 100))
    # The same in a new process, whatever its hash seed.
    code = "from experiments import learning; print(learning.heldout_seeds(3))"
    assert in_new_process(code) == repr(learning.heldout_seeds(3))


# --- the baselines ---------------------------------------------------------------------------


def test_q_learning_learns_a_table_over_the_antigen_and_is_deterministic_for_a_seed():
    env = RodBearingEnv(config=RodBearingConfig(start="N"))
    results = []
    for _ in range(2):
        controller = make_controller("q-learning", env, seed=4)
        steps = []
        for episode in range(3):
            controller.reset()
            result, _ = run_episode(env, controller, seed=episode, on_step=controller.observe)
            steps.append(result.steps)
        results.append((steps, {k: v.tolist() for k, v in controller.table.items()}))
    assert results[0] == results[1]
    table = results[0][1]
    # At most the 16 antigens, 4 behaviours each, and something was learned.
    assert 0 < len(table) <= 16 and all(len(v) == 4 for v in table.values())
    assert any(abs(q) > 0 for v in table.values() for q in v)


def test_q_learning_rewards_the_fall_of_the_immune_objective():
    from controllers.baselines.qlearning import QLearningConfig, QLearningController
    from controllers.teams import default_bearing_weight

    env = RodBearingEnv(config=RodBearingConfig(start="N"))
    controller = QLearningController(env, QLearningConfig(alpha=1.0, gamma=0.0, epsilon=0.0))
    assert controller.bearing_weight == default_bearing_weight(env.config)
    observations, infos = env.reset(seed=0)
    before = infos[AGENTS[0]]
    actions = controller(observations, infos)
    observations, rewards, _, _, infos = env.step(actions)
    controller.observe(actions, rewards, infos)
    after = infos[AGENTS[0]]
    kappa = controller.bearing_weight
    gain = (
        before["distance"]
        + kappa * abs(before["bearing"])
        - after["distance"]
        - kappa * abs(after["bearing"])
    ) / controller.drive_step
    row = controller.values(before["antigen_bipolar"])
    assert row[actions[AGENTS[0]]] == pytest.approx(gain)
    with pytest.raises(ValueError, match="action_type"):
        QLearningController(RodBearingConfig(action_type="continuous"))
    with pytest.raises(ValueError, match="QLearningConfig.gamma"):
        QLearningConfig(gamma=1.0)


def test_memory_off_immune_controllers_never_consult_their_memory():
    env = RodBearingEnv(config=RodBearingConfig(start="N"))
    for name in ("joint-immune-nomemory", "joint-immune-transient", "per-robot-nomemory"):
        controller = make_controller(name, env, seed=0)
        assert not controller.config.use_memory and not controller.config.memorize
        for episode in range(2):
            controller.reset()
            run_episode(env, controller, seed=episode, on_step=controller.observe)
            assert controller.counts()["memory"] == 0 and controller.memory_size() == 0
    assert make_controller("joint-immune-nomemory", env).config.keep_network
    assert not make_controller("joint-immune-transient", env).config.keep_network
    assert make_controller("joint-immune-distance", env).bearing_weight == 0.0
    for name in ("q-learning", "joint-immune-nomemory", "joint-ppo"):
        assert name in REGISTRY


def test_joint_ppo_drives_both_robots_from_one_policy():
    from controllers.baselines.ppo import (
        Args,
        build_networks,
        policy_input_dim,
        policy_inputs,
        robot_actions,
    )

    shared = Args(algo="joint-ppo")
    product = Args(algo="joint-ppo", joint_action="product", antigen=True)
    np.testing.assert_array_equal(robot_actions(shared, np.array([[2], [0]])), [[2, 2], [0, 0]])
    np.testing.assert_array_equal(robot_actions(product, np.array([[6], [15]])), [[1, 2], [3, 3]])
    observations = np.zeros((3, 2, 15), dtype=np.float32)
    observations[..., 2] = 1.0  # heading east, target ahead
    assert policy_inputs(shared, observations).shape == (3, 1, 30)
    assert (
        policy_inputs(product, observations).shape
        == (3, 1, 38)
        == (3, 1, policy_input_dim(product))
    )
    nets = build_networks(product)
    assert nets.actor.head.out_features == 16
    with pytest.raises(ValueError, match="joint-ppo"):
        Args(algo="joint-ppo", env={"action_type": "continuous"})
    with pytest.raises(ValueError, match="Args.reward"):
        Args(reward="bearing")


def test_team_situation_from_observations_matches_the_env_infos():
    from controllers.baselines.ppo import Args, objective_shaping, team_situation
    from controllers.teams import default_bearing_weight

    env = RodBearingEnv()
    observations, infos = env.reset(seed=3)
    previous = None
    for t in range(25):
        robots = np.stack([observations[a] for a in AGENTS])
        bearing, antigen = team_situation(robots)
        info = infos[AGENTS[0]]
        assert bearing == pytest.approx(info["bearing"], abs=1e-3)
        np.testing.assert_array_equal(antigen, info["antigen_bipolar"])
        if previous is not None:
            shaping = objective_shaping(Args(reward="objective"), previous, bearing)
            kappa = default_bearing_weight(env.config)
            assert shaping == pytest.approx(kappa * (abs(previous) - abs(bearing)), abs=1e-9)
            assert objective_shaping(Args(), previous, bearing) == 0.0
            # In proportion to the env's progress_reward, as the env's D term is.
            scaled = Args(reward="objective", env={"progress_reward": 2.5})
            assert objective_shaping(scaled, previous, bearing) == pytest.approx(
                2.5 * kappa * (abs(previous) - abs(bearing)), abs=1e-9
            )
        previous = bearing
        observations, _, _, _, infos = env.step(dict.fromkeys(AGENTS, t % 3))
        if not env.agents:
            break


def test_joint_ppo_with_the_antigen_and_objective_trains_and_acts(tmp_path):
    from controllers.baselines.ppo import Args, load_policy, train

    args = Args(
        algo="joint-ppo",
        antigen=True,
        reward="objective",
        total_steps=64,
        num_envs=2,
        num_steps=32,
        update_epochs=1,
        env={"max_cycles": 20},
    )
    result = train(args, out_dir=tmp_path, progress=False)
    controller = load_policy(result.checkpoint)
    env = RodBearingEnv(config=args.env_config())
    observations, infos = env.reset(seed=0)
    actions = controller(observations, infos)
    assert set(actions) == set(AGENTS) and actions[AGENTS[0]] == actions[AGENTS[1]]


def test_steps_before_the_window_leave_out_the_window_of_an_online_learner_only():
    # 3 failures first: the first window at 90% covers episodes 2..21 (steps 20..210).
    curve = learning.online_curve(_rows([False, False, False] + [True] * 30))
    assert learning.sample_cost(curve) == (210.0, True)
    assert learning.steps_before_window(curve) == 10.0
    assert learning.steps_before_window(learning.online_curve(_rows([True] * 25))) == 0.0
    trained = learning.trained_curve(
        [{"env_steps": 2048, "episodes": 20, "success_rate": 1.0}], budget=4096
    )
    assert learning.steps_before_window(trained) == 2048.0
