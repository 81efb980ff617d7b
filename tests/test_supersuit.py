"""The single env works with SuperSuit's vector wrappers (SB3-style autoreset)."""

import numpy as np
import pytest

import aimem_marl
from aimem_marl.rod_bearing import AGENTS, OBS_DIM

ss = pytest.importorskip("supersuit")


def test_supersuit_vector_wrappers_step_and_autoreset_the_single_env():
    env = aimem_marl.parallel_env(max_cycles=6, grip_time=1e9)
    vec = ss.pettingzoo_env_to_vec_env_v1(env)
    vec = ss.concat_vec_envs_v1(vec, 2, num_cpus=0, base_class="gymnasium")
    # One row per (copy, agent): 2 copies x 2 robots.
    assert vec.num_envs == 4
    obs, infos = vec.reset(seed=0)
    assert obs.shape == (4, OBS_DIM)
    # The first copy is the single env reset with the same seed.
    single, _ = aimem_marl.parallel_env(max_cycles=6, grip_time=1e9).reset(seed=0)
    assert np.allclose(obs[:2], np.stack([single[a] for a in AGENTS]))
    forward = np.full(4, 2)
    for step in range(1, 7):
        obs, rewards, terminations, truncations, infos = vec.step(forward)
        assert rewards.shape == (4,)
        if step < 6:
            assert not truncations.any()
    # Truncated after max_cycles; SuperSuit resets and keeps the last observation in the info.
    assert truncations.all() and not terminations.any()
    for info in infos:
        assert info["step"] == 0  # the infos are the new episode's
        assert info["terminal_observation"].shape == (OBS_DIM,)
        assert info["terminal_observation"][14] == pytest.approx(1.0)
    assert (obs[:, 14] == 0).all()  # the new episodes' first observations
    vec.close()
