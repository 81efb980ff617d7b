"""PettingZoo's own tests, for both action types."""

import types

import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import aimem_marl

ACTION_TYPES = ["discrete", "continuous"]


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_parallel_api(action_type):
    parallel_api_test(aimem_marl.parallel_env(action_type=action_type), num_cycles=200)


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_aec_api(action_type):
    api_test(aimem_marl.env(action_type=action_type), num_cycles=200)


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_seed(action_type):
    seed_test(lambda **kw: aimem_marl.env(action_type=action_type, **kw), num_cycles=100)
    parallel_seed_test(lambda **kw: aimem_marl.parallel_env(action_type=action_type, **kw))


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_max_cycles(action_type):
    # A rod that cannot be dropped, so that random actions run into the truncation.
    module = types.SimpleNamespace(
        env=lambda **kw: aimem_marl.env(action_type=action_type, grip_time=1e9, **kw),
        parallel_env=lambda **kw: aimem_marl.parallel_env(
            action_type=action_type, grip_time=1e9, **kw
        ),
    )
    max_cycles_test(module)


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_render(action_type):
    render_test(lambda **kw: aimem_marl.env(action_type=action_type, **kw))


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_state(action_type):
    state_test(
        aimem_marl.env(action_type=action_type), aimem_marl.parallel_env(action_type=action_type)
    )


def test_registered_with_pettingzoo():
    import pettingzoo

    par = pettingzoo.make("parallel", aimem_marl.ENV_ID, max_cycles=7)
    assert isinstance(par, aimem_marl.RodBearingEnv) and par.config.max_cycles == 7
    aec = pettingzoo.make("aec", aimem_marl.ENV_ID)
    assert aec.possible_agents == ["robot_0", "robot_1"]
