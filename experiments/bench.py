"""``aimem bench env``: step rates of the env, of its raw pymunk floor, and of reference envs.

All figures are measured in this one process, one after the other, so their ratios compare
like with like on whatever machine runs it.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import time
from collections.abc import Callable

import numpy as np

import aimem_marl
from aimem_marl.behaviours import behaviour_wheel_speeds
from aimem_marl.physics import RodBearingWorld

HELP = "Benchmark the environment: steps/s of the env, raw pymunk and (if installed) mpe2."

# Extra rate functions registered by other modules (e.g. the batched env): name -> fn(steps).
EXTRA_BENCHMARKS: dict[str, Callable[[int, int], float]] = {}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "target",
        choices=("env", "soak"),
        help="env: step rates; soak: a long random run counting broken physics invariants",
    )
    parser.add_argument("--steps", type=int, default=20000, help="control steps per measurement")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")


def _best(fn: Callable[[], float], repeats: int) -> float:
    return max(fn() for _ in range(repeats))


def env_rate(steps: int, seed: int) -> float:
    """Parallel-API steps/s of RodBearing-v0, both robots running the same random behaviour."""
    env = aimem_marl.parallel_env(start="random", max_cycles=10**9)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(0, 4, steps)
    start = time.perf_counter()
    for a in actions:
        behaviour = int(a)
        env.step({"robot_0": behaviour, "robot_1": behaviour})
        if not env.agents:
            env.reset()
    return steps / (time.perf_counter() - start)


def raw_pymunk_rate(steps: int, seed: int) -> float:
    """The floor: the same pymunk scene, its control bodies set and stepped, no env around it."""
    env = aimem_marl.parallel_env(start="random")
    env.reset(seed=seed)
    world = RodBearingWorld(env.config)
    world.place_team(0.5, 0.5, 0.0)
    speeds = behaviour_wheel_speeds(env.config)
    actions = np.random.default_rng(seed).integers(0, 4, steps)
    controls, pivots = world.controls, world.drive_pivots
    dt, substeps, space = env.config.substep_dt, env.config.substeps, world.space
    start = time.perf_counter()
    for a in actions:
        v_left, v_right = speeds[int(a)]
        for control, pivot in zip(controls, pivots, strict=True):
            control.velocity = (0.5 * (v_left + v_right), 0.0)
            control.angular_velocity = (v_right - v_left) / env.config.wheel_base
            pivot.anchor_a = (0.0, 0.0)
        for _ in range(substeps):
            space.step(dt)
    return steps / (time.perf_counter() - start)


def vector_env_rate(steps: int, seed: int, num_envs: int) -> float:
    """env-steps/s of the batched env (:mod:`aimem_marl.vector`), ``num_envs`` worlds, autoreset.

    Both robots of a world run the same random behaviour, as in :func:`env_rate`; every world
    step counts (``steps`` in all, rounded to whole batches).
    """
    from aimem_marl.vector import RodBearingVecEnv

    vec = RodBearingVecEnv(num_envs, start="random", max_cycles=10**9)
    vec.reset(seed=seed)
    batches = max(1, steps // num_envs)
    actions = np.random.default_rng(seed).integers(0, 4, (batches, num_envs, 1)).repeat(2, axis=2)
    start = time.perf_counter()
    for batch in actions:
        vec.step(batch)
    return batches * num_envs / (time.perf_counter() - start)


for _n in (1, 16, 64):
    EXTRA_BENCHMARKS[f"batched env, N={_n}"] = functools.partial(vector_env_rate, num_envs=_n)


def mpe2_rate(steps: int, seed: int) -> float | None:
    """steps/s of mpe2's simple_spread_v3 (3 agents), or None where mpe2 is not installed."""
    if importlib.util.find_spec("mpe2") is None:
        return None
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(max_cycles=10**9)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    for _ in range(steps):
        env.step({a: int(rng.integers(5)) for a in env.agents})
        if not env.agents:
            env.reset()
    return steps / (time.perf_counter() - start)


def main(args: argparse.Namespace) -> int:
    if args.steps < 1:
        raise ValueError(f"--steps: expected an integer >= 1, got {args.steps}")
    if args.target == "soak":
        from experiments import soak

        return soak.main(args.steps, args.seed)
    if args.repeats < 1:
        raise ValueError(f"--repeats: expected an integer >= 1, got {args.repeats}")
    print(
        f"benchmark: {args.steps} control steps, 10 physics substeps each, no render, "
        f"best of {args.repeats}"
    )
    env = _best(lambda: env_rate(args.steps, args.seed), args.repeats)
    raw = _best(lambda: raw_pymunk_rate(args.steps, args.seed), args.repeats)
    print(f"RodBearing-v0 parallel step : {env:10.0f} steps/s  ({1e6 / env:6.1f} us/step)")
    print(f"raw pymunk floor            : {raw:10.0f} steps/s  ({1e6 / raw:6.1f} us/step)")
    print(f"env step time / floor       : {raw / env:10.2f} x   (target <= 4)")
    mpe = mpe2_rate(args.steps, args.seed)
    if mpe is None:
        print(
            "mpe2 simple_spread_v3       :  not installed "
            "(pip install -c constraints.txt '.[bench]')"
        )
    else:
        mpe = max(
            [mpe] + [mpe2_rate(args.steps, args.seed) or 0.0 for _ in range(args.repeats - 1)]
        )
        print(f"mpe2 simple_spread_v3       : {mpe:10.0f} steps/s")
        print(f"RodBearing-v0 / simple_spread: {env / mpe:9.2f} x   (target >= 1.5)")
    for name, fn in EXTRA_BENCHMARKS.items():
        rate = _best(lambda fn=fn: fn(args.steps, args.seed), args.repeats)
        print(f"{name:28s}: {rate:10.0f} env-steps/s ({rate / env:4.2f} x the single env)")
    return 0
