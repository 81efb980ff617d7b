"""The batched env: each world is the single env with its seed, step for step, with autoreset."""

import numpy as np
import pytest

import aimem_marl
from aimem_marl.rod_bearing import AGENTS, OBS_DIM, STATE_DIM
from aimem_marl.vector import INFO_FIELDS, RodBearingVecEnv, vector_env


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


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_each_world_follows_the_single_env_with_its_seed_step_for_step(action_type):
    seeds = [11, 12, 13]
    kwargs = {"action_type": action_type, "max_cycles": 25}
    vec = RodBearingVecEnv(len(seeds), **kwargs)
    singles = [aimem_marl.parallel_env(**kwargs) for _ in seeds]
    obs, infos = vec.reset(seed=seeds)
    for i, (env, seed) in enumerate(zip(singles, seeds, strict=True)):
        single_obs, single_infos = env.reset(seed=seed)
        assert np.array_equal(obs[i], np.stack([single_obs[a] for a in AGENTS]))
        assert np.array_equal(vec.state()[i], env.state())
    rng = np.random.default_rng(0)
    discrete = action_type == "discrete"
    seen = {"terminated": 0, "truncated": 0}
    for _ in range(300):
        actions = team_actions(rng, len(seeds), discrete)
        obs, rewards, terminated, truncated, infos = vec.step(actions)
        states = vec.state()
        for i, env in enumerate(singles):
            s_obs, s_rew, s_term, s_trunc, s_infos = single_step(env, actions[i], discrete)
            info = s_infos["robot_0"]
            assert rewards[i].tolist() == [s_rew[a] for a in AGENTS]
            assert terminated[i] == s_term["robot_0"] and truncated[i] == s_trunc["robot_0"]
            for name in INFO_FIELDS:
                if terminated[i] or truncated[i]:
                    assert infos["final_info"][i][name] == info[name]
                else:
                    assert infos[name][i] == info[name]
            final = np.stack([s_obs[a] for a in AGENTS])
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
    vec = vector_env(3)
    obs, _ = vec.reset(seed=40)
    again, _ = vector_env(3).reset(seed=[40, 41, 42])
    assert np.array_equal(obs, again)
    single, _ = aimem_marl.parallel_env().reset(seed=42)
    assert np.array_equal(obs[2], np.stack([single[a] for a in AGENTS]))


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
