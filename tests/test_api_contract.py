"""The Python API's contract where a caller gets it wrong: one clear error naming what was
wrong, and the env left as it was (the single env, its AEC view and the vector envs)."""

import warnings

import numpy as np
import pytest

import aimem_marl
from aimem_marl.config import RodBearingConfig
from aimem_marl.vector import RodBearingLoopVecEnv, RodBearingVecEnv, vector_env
from controllers.teams import JointTeamController, PerRobotController


def _starts(env, resets: int = 6) -> list[int]:
    return [int(env.reset()[1]["robot_0"]["start"]) for _ in range(resets)]


def test_the_aec_env_refuses_a_bad_action_at_its_agent_s_turn_and_goes_on():
    aec = aimem_marl.env(start="N")
    aec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions\['robot_0'\]: expected a behaviour in 0..3"):
        aec.step(7)
    assert aec.agent_selection == "robot_0"  # still to act: nothing was kept
    aec.step(2)
    aec.step(2)
    assert aec.agent_selection == "robot_0" and aec.unwrapped._steps == 1


def test_a_refused_reset_leaves_the_random_stream_as_it_was():
    env = aimem_marl.parallel_env()
    env.reset(seed=1)
    expected = _starts(env)
    env.reset(seed=1)
    with pytest.raises(ValueError, match=r"options\['start'\]"):
        env.reset(seed=2, options={"start": "bogus"})
    assert _starts(env) == expected
    batched = RodBearingVecEnv(3)
    batched.reset(seed=1)
    first = [batched.reset()[0] for _ in range(3)]
    batched.reset(seed=1)
    with pytest.raises(ValueError, match=r"options\['start'\]"):
        batched.reset(seed=2, options={"start": "bogus"})
    assert all(np.array_equal(a, batched.reset()[0]) for a in first)


def test_reset_options_are_a_dict_of_start_or_pose():
    env = aimem_marl.parallel_env()
    with pytest.raises(ValueError, match="options: expected a dict"):
        env.reset(seed=0, options=["N"])
    with pytest.raises(ValueError, match="'start' and 'pose' both given"):
        env.reset(seed=0, options={"start": "N", "pose": (1.0, 1.0, 0.0)})
    with pytest.warns(UserWarning, match="'strat' ignored"):
        env.reset(seed=0, options={"strat": "E"})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.reset(seed=0, options={"start": "E"})


def test_continuous_actions_must_be_two_real_numbers():
    env = aimem_marl.parallel_env(action_type="continuous")
    env.reset(seed=0)
    for bad in (["0.1", "0.1"], np.array([0.1 + 1j, 0.1]), [True, False], "ab"):
        with pytest.raises(ValueError, match=r"actions\['robot_0'\]: expected two real"):
            env.step({"robot_0": bad, "robot_1": [0.1, 0.1]})
    env.step({"robot_0": [0.1, 0.1], "robot_1": np.array([0, 0])})  # ints are real speeds
    vec = RodBearingLoopVecEnv(2, action_type="continuous")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"RodBearingLoopVecEnv.step: expected real wheel"):
        vec.step(np.full((2, 2, 2), "x"))


def test_step_before_reset_says_so():
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        aimem_marl.parallel_env().step({"robot_0": 0, "robot_1": 0})


@pytest.mark.parametrize("make", [RodBearingVecEnv, RodBearingLoopVecEnv])
def test_the_vector_envs_refuse_calls_out_of_order(make):
    env = make(2)
    name = make.__name__
    with pytest.raises(RuntimeError, match=rf"{name}.state\(\) called before reset\(\)"):
        env.state()
    env.reset(seed=0)
    env.step_async(np.zeros((2, 2), dtype=np.int64))
    for call in (lambda: env.reset(seed=0), env.state, lambda: env.step(np.zeros((2, 2), int))):
        with pytest.raises(RuntimeError, match="between step_async"):
            call()
    env.step_wait()
    env.close()
    env.close()  # idempotent
    for call in (lambda: env.reset(seed=0), env.state):
        with pytest.raises(RuntimeError, match=r"called after close\(\)"):
            call()


@pytest.mark.parametrize("seed", [1.5, -1, "7", [0, -2], [0]])
def test_a_vector_env_s_seed_must_be_an_int_or_one_per_world(seed):
    with pytest.raises(ValueError, match=r"RodBearingVecEnv.reset\(seed=...\): expected None"):
        RodBearingVecEnv(2).reset(seed=seed)


def test_vector_env_checks_its_arguments():
    with pytest.raises(ValueError, match="worlds_per_space: expected an integer >= 1"):
        vector_env(4, worlds_per_space=0)
    with pytest.raises(ValueError, match="worlds_per_space"):
        RodBearingVecEnv(4, worlds_per_space=True)
    with pytest.raises(ValueError, match="workers: the loop env"):
        vector_env(4, vector="loop", workers=5)
    with pytest.raises(ValueError, match="num_envs: expected an integer >= 1"):
        vector_env("4")
    assert vector_env(np.int64(2)).num_envs == 2


def test_numpy_scalars_are_plain_numbers_in_the_config():
    config = RodBearingConfig(grip_time=np.float32(0.5), max_cycles=np.int64(5))
    assert config == RodBearingConfig(grip_time=0.5, max_cycles=5)
    assert type(config.max_cycles) is int


def test_controller_arguments_are_checked_even_where_unused():
    env = aimem_marl.parallel_env()
    for p in (7, -3, True, float("nan")):
        with pytest.raises(ValueError, match="channel_p: expected a probability"):
            PerRobotController(env, memory="private", channel_p=p)
    PerRobotController(env, memory="lossy", channel_p=np.float32(0.25))
    for seed in (1.7, "a", -1):
        with pytest.raises(ValueError, match="seed: expected an integer >= 0"):
            JointTeamController(env, seed=seed)
