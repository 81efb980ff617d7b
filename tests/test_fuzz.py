"""Fuzzing (hypothesis): random actions, configs and command lines end in a clear error or a
valid result, never a traceback, a hang or a broken world."""

from __future__ import annotations

import dataclasses
import math
import os
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import aimem_marl
from aimem_marl.config import RodBearingConfig
from aimem_marl.vector import RodBearingVecEnv
from experiments import cli

# Examples a test draws: its count here, times the loaded profile's share of hypothesis's
# default 100 (conftest.py: 1 in the suite, 25 under `make fuzz`).
FUZZ_SCALE = settings.default.max_examples // 100

FAST = settings(
    max_examples=40 * FUZZ_SCALE,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)

junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(string.printable, max_size=4),
    st.lists(st.floats(-2, 2), max_size=3),
)
behaviour_like = st.one_of(st.integers(-2, 6), junk, st.just(np.int64(2)), st.just(np.array(1)))
speeds_like = st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=3).map(np.array),
    junk,
)


def _is_behaviour(action) -> bool:
    """Whether the single env's discrete action space holds ``action`` (an integer 0..3, a
    numpy integer or a 0-d integer array; not a bool)."""
    if isinstance(action, np.ndarray):
        if action.shape != () or not np.issubdtype(action.dtype, np.integer):
            return False
        action = int(action)
    return (
        isinstance(action, int | np.integer) and not isinstance(action, bool) and 0 <= action <= 3
    )


def _is_speeds(action, v_max: float = 0.5) -> bool:
    """Whether ``action`` is two real, finite wheel speeds within ``v_max``."""
    value = np.asarray(action)
    if value.shape != (2,) or value.dtype.kind not in "iuf":
        return False
    value = value.astype(np.float64)
    return bool(np.isfinite(value).all() and np.abs(value).max() <= v_max * (1 + 1e-6))


def _is_valid_step(env, observations, rewards) -> None:
    for agent, obs in observations.items():
        assert env.observation_space(agent).contains(obs), (agent, obs)
    assert all(math.isfinite(r) for r in rewards.values())


@FAST
@given(st.lists(st.tuples(behaviour_like, behaviour_like), min_size=1, max_size=12))
def test_random_discrete_actions_step_or_raise_value_error(actions):
    env = aimem_marl.parallel_env(start="random", max_cycles=8)
    env.reset(seed=0)
    for a, b in actions:
        if not env.agents:
            env.reset()
        before = env.state().copy()
        try:
            observations, rewards, *_ = env.step({"robot_0": a, "robot_1": b})
        except ValueError as error:
            assert "actions" in str(error)
            assert not (_is_behaviour(a) and _is_behaviour(b)), (a, b)  # refused: a bad one
            np.testing.assert_array_equal(env.state(), before)  # nothing moved
            continue
        assert _is_behaviour(a) and _is_behaviour(b), (a, b)  # taken: both in the space
        _is_valid_step(env, observations, rewards)


@FAST
@given(st.lists(st.tuples(speeds_like, speeds_like), min_size=1, max_size=12))
def test_random_continuous_actions_step_or_raise_value_error(actions):
    env = aimem_marl.parallel_env(start="random", max_cycles=8, action_type="continuous")
    env.reset(seed=1)
    for a, b in actions:
        if not env.agents:
            env.reset()
        v_max = env.config.max_wheel_speed
        try:
            observations, rewards, *_ = env.step({"robot_0": a, "robot_1": b})
        except ValueError as error:
            assert "actions" in str(error)
            assert not (_is_speeds(a, v_max) and _is_speeds(b, v_max)), (a, b)
            continue
        assert _is_speeds(a, v_max) and _is_speeds(b, v_max), (a, b)
        _is_valid_step(env, observations, rewards)


@FAST
@given(
    st.lists(st.integers(-3, 7), min_size=6, max_size=6),
    st.integers(0, 5),
)
def test_random_batched_actions_step_every_world_or_none(flat, seed):
    vec = RodBearingVecEnv(3, max_cycles=5)
    vec.reset(seed=seed)
    before = vec.state().copy()
    actions = np.array(flat).reshape(3, 2)
    try:
        vec.step(actions)
    except ValueError as error:
        assert "no world was stepped" in str(error)
        np.testing.assert_array_equal(vec.state(), before)
    else:
        assert ((actions >= 0) & (actions <= 3)).all()


# Config fields with values around and beyond their valid ranges.
NUMBERS = st.one_of(
    st.floats(-1, 8, allow_nan=False),
    st.sampled_from([0.0, -0.0, math.nan, math.inf, 1e-9, 1e9]),
    st.integers(-2, 1200),
)
DEFAULTS = RodBearingConfig()


def around(name: str) -> st.SearchStrategy:
    """Mostly plausible values near the default, sometimes anything."""
    default = getattr(DEFAULTS, name)
    return st.one_of(
        st.floats(0.5 * default, 1.5 * default), st.floats(0.5 * default, 2 * default), NUMBERS
    )


FIELD_VALUES = {
    "arena_size": around("arena_size"),
    "robot_radius": around("robot_radius"),
    "rod_length": around("rod_length"),
    "max_wheel_speed": around("max_wheel_speed"),
    "drive_speed": around("drive_speed"),
    "control_dt": st.one_of(around("control_dt"), st.floats(0.01, 1.0)),
    "substeps": st.one_of(st.integers(1, 60), st.integers(-1, 60), st.just(2000), st.just(2.5)),
    "max_cycles": st.integers(-1, 30),
    "start": st.sampled_from(["N", "E", "S", "W", "cardinal", "random", "NE", ""]),
    "start_distance": around("start_distance"),
    "target": st.tuples(st.floats(-4, 4), st.floats(-4, 4)),
    "hazards": st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-0.5, 3))).map(
        tuple
    ),
    "obstacles": st.lists(
        st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-0.1, 2), st.floats(-0.1, 2)),
        max_size=3,
    ).map(tuple),
    "action_type": st.sampled_from(["discrete", "continuous", "hybrid"]),
    "obs_noise": st.floats(-0.1, 0.5),
    "grip_time": around("grip_time"),
    "unknown_field": junk,
}
configs = st.dictionaries(st.sampled_from(sorted(FIELD_VALUES)), st.none(), max_size=5).flatmap(
    lambda keys: st.fixed_dictionaries({k: FIELD_VALUES[k] for k in keys})
)


@settings(max_examples=150 * FUZZ_SCALE, deadline=None)
@given(configs, st.integers(0, 3))
def test_random_configs_are_refused_clearly_or_run_inside_the_arena(kwargs, seed):
    try:
        env = aimem_marl.parallel_env(**kwargs)
        env.reset(seed=seed)
    except ValueError as error:
        event("refused")
        assert kwargs, "the default config was refused"
        message = str(error)
        assert "\n" not in message
        # It names a field (the class's name alone would say nothing of which).
        fields = [f.name for f in dataclasses.fields(RodBearingConfig)] + ["options"]
        assert any(name in message for name in fields), message
        return
    event("ran")
    rng = np.random.default_rng(seed)
    space = env.action_space("robot_0")
    space.seed(seed)
    for _ in range(30):  # debug mode: a body outside the arena raises PhysicsInvariantError
        if not env.agents:
            env.reset()
        shared = space.sample()
        actions = {a: shared if rng.random() < 0.7 else space.sample() for a in env.agents}
        observations, rewards, *_ = env.step(actions)
        _is_valid_step(env, observations, rewards)


def test_every_config_field_is_fuzzed_or_a_plain_positive_number():
    fuzzed = set(FIELD_VALUES)
    for f in dataclasses.fields(RodBearingConfig):
        assert f.name in fuzzed or isinstance(f.default, int | float), f.name


# Command lines built from the real flags and values around their valid ranges.
def _cli_args(tmp: Path):
    out = st.sampled_from([str(tmp / "a"), str(tmp / "file"), str(tmp / "file" / "x")])
    env_item = st.tuples(
        st.sampled_from(["max_cycles", "start", "substeps", "hazards", "nope", ""]),
        st.sampled_from(["5", "N", "random", "0", "[[0, 0, 10]]", "{bad", "-1", "1e9"]),
    ).map(lambda kv: f"{kv[0]}={kv[1]}")
    evaluate = st.tuples(
        st.sampled_from(["random", "oracle", "mappo", "nobody"]),
        st.integers(-1, 2),
        st.integers(-1, 3),
        out,
        st.lists(env_item, max_size=2),
        st.sampled_from([[], ["--checkpoint", str(tmp / "missing.pt")], ["--stochastic"]]),
    ).map(
        lambda t: (
            ["evaluate", "--controller", t[0], "--episodes", str(t[1]), "--seed", str(t[2])]
            + ["--out", t[3]]
            + [x for item in t[4] for x in ("--env", item)]
            + t[5]
        )
    )
    bench = st.tuples(
        st.sampled_from(["env", "soak", "nothing"]), st.integers(-1, 40), st.integers(-1, 1)
    ).map(lambda t: ["bench", t[0], "--steps", str(t[1]), "--repeats", str(t[2])])
    compare = st.lists(
        st.sampled_from([str(tmp), str(tmp / "file"), str(tmp / "a")]), max_size=2
    ).map(lambda runs: ["compare", *runs, "--out", str(tmp / "cmp"), "--reps", "10"])
    return st.one_of(evaluate, bench, compare)


@pytest.fixture(scope="module")
def cli_tmp(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("fuzz_cli")
    (tmp / "file").write_text("a file, not a folder")
    return tmp


@pytest.mark.slow
def test_random_command_lines_end_in_exit_0_or_one_error_line(cli_tmp, capsys):
    @settings(max_examples=60 * FUZZ_SCALE, deadline=None)
    @given(_cli_args(cli_tmp))
    def check(argv):
        capsys.readouterr()
        try:
            code = cli.main(argv)
        except SystemExit as exit_:  # argparse: a usage line and exit 2
            assert exit_.code == 2, argv
            event("usage error")
            return
        event(f"{argv[0]} exit {code}")
        err = capsys.readouterr().err
        errors = [line for line in err.splitlines() if line.startswith("aimem ")]
        assert code in (0, 2), (argv, code, err)
        if code == 2:
            assert len(errors) == 1, (argv, err)
        else:
            assert not errors, (argv, err)

    check()


def test_the_suite_draws_the_same_examples_every_run_unless_exploring():
    """The profile conftest.py loads: derandomised, no example database and the counts as
    written in the suite; under AIMEM_FUZZ=explore fresh examples, 25 times as many."""
    if os.environ.get("AIMEM_FUZZ") == "explore":
        assert not settings.default.derandomize and FUZZ_SCALE == 25
    else:
        assert settings.default.derandomize and settings.default.database is None
        assert FUZZ_SCALE == 1
