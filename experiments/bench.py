"""``aimem bench env``: how fast the env, the batched env, training and the controllers run.

``aimem bench learning RUN...``: whether training on the batched env learns as well as on the
loop of single envs (``aimem train`` folders that differ only in ``--vector``).

``aimem bench report DIR``: ``REPORT.md`` and ``LEARNING.md`` written again from the
``bench.json`` and ``learning.json`` in ``DIR``, without measuring anything. ``aimem bench
ranges DIR...``: each figure of several such folders, lowest to highest (``RANGES.md``).
``aimem bench soak``: a long random run counting broken physics invariants
(:mod:`experiments.soak`; ``--out`` gets its ``REPORT.md`` and ``soak.json``).

All figures are measured in this one process, one after the other, so their ratios compare
like with like on whatever machine runs it (on a shared machine, the ratios hold better than
the absolute rates: report those). ``--out DIR`` (``docs/bench`` in the README) gets ``bench.json``
(every figure), ``batched.png`` (env-steps/s against N) and ``REPORT.md``.

What each figure is:

* **single env vs floor**: parallel-API steps/s of RodBearing-v0 against the same pymunk scene
  with its control bodies set and stepped and nothing else (the floor), stepped through the
  call the world uses (chipmunk's ``cpSpaceStep``); the floor through pymunk's ``Space.step``
  wrapper is printed too; and the env against its own physics alone (:func:`env_physics_rate`:
  the env's run with only its ``cpSpaceStep`` calls timed).
* **batched env**: env-steps/s of :class:`aimem_marl.vector.RodBearingVecEnv` (default layout)
  for N worlds, both robots of a world on the same random behaviour, autoreset; and, as its
  ceiling, the physics of its spaces alone at N = 64 (the same worlds and actions, only
  chipmunk's steps timed), in one process and in one per core at once (:func:`ceiling`: their
  sum against one alone in the same round, times one alone against the single env); and what
  a step of N = 64 may take at the target (:data:`BATCHED_TARGET` times the single env), less
  that physics in one process per core: the time left for everything else; and that physics
  with the commands and the bulk read every step makes (:func:`least_step`), against it.
* **the machine's load**: the spread of the single env's rate over the rounds of the batched
  rows, and the floor once more at the end of the run against the first; and whether the run
  may be reported (:func:`load_checks`: the processes at once got the cores, and the load held
  still over the batched rows).
* **training**: MAPPO frames/s (rollout and update) over a short run of ``aimem train`` with the
  same arguments, ``--vector loop``, ``--vector batched --workers 1`` and ``--vector batched``
  (one process per core), each with the share of its time spent stepping the worlds, and the
  ratio to the loop that the batched run would reach with an env that cost nothing; and, for
  reference, the default batched run with the update in one thread (``--update-threads 1``:
  the critic's epochs after the actor's, the same numbers) and the one-process batched run
  with one torch thread per core (not the default: a run's numbers depend on its thread
  count).
* **immune controller**: team decisions/s of ``joint-immune`` (both robots' behaviours per call),
  timed around the controller's calls only, in episodes of the default scenario.
* **memory recall**: probes/s of ``HeteroAssociativeMemory.recall_batch`` on 1e6 random probes
  against the bare matmul of eq. (12) (``float64 probes @ W``).
* **references**: mpe2 ``simple_spread_v3`` (steps/s of one env: it has no batched mode, N copies
  in a loop step at the same rate) and VMAS ``balance`` on CPU at the same N, where installed.

Each target is an entry of :data:`BENCHES`.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import multiprocessing
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

import aimem_marl
from aimem_marl import kinematics, libm
from aimem_marl.behaviours import behaviour_wheel_speeds
from aimem_marl.physics import WORLDS_PER_SPACE, RodBearingWorld
from aimem_marl.shards import available_cores, shard_ranges

HELP = "Benchmark the env, the batched env, training, controllers and memory (ratios, one run)."

BATCH_SIZES: tuple[int, ...] = (1, 2, 4, 8, 16, 32, 64, 128, 256)
# The N at which the batched env is compared with the references and its targets are set.
REFERENCE_N = 64
# The batched env's target at REFERENCE_N: this many times the single env's steps/s.
BATCHED_TARGET = 4.5
# A run's ratios are reported (docs/bench, the README) only where the cores were free and the
# load held still (:func:`load_checks`): the slowest of the processes at once at this much of
# one alone or more, and the single env's rates over the batched rows' rounds within this
# spread (highest against lowest).
KEEP_SLOWEST = 0.9
KEEP_SPREAD = 1.10
RECALL_PROBES = 1_000_000
# mpe2 steps ~10x slower than our env: fewer steps keep the run short.
MPE2_STEPS = 2000
# Team decisions the joint-immune controller's rate is timed over (one run).
IMMUNE_DECISIONS = 5000
INSTALL_BENCH = "pip install -c constraints.txt '.[bench]'"
# Upper bounds of the counts that drive a bench's work or memory, checked before anything is
# measured: generous (the README's runs use --steps 10000, --repeats 5), low enough that a
# typo is refused instead of running for days or running out of memory (``--steps`` sizes
# arrays of that many actions). The trainer's bounds (controllers.baselines.ppo.MAX_*) apply
# to the training rows on top; ``bench soak --steps`` has its own (experiments.soak).
MAX_STEPS = 10**7
MAX_REPEATS = 100
MAX_TRAIN_FRAMES = 10**8
# The rollout length of the training rows (training_run).
TRAIN_NUM_STEPS = 64
# The flags every target shares, at their defaults; a target refuses a value other than the
# default for one it does not use (``bench report DIR --out X`` would write into DIR anyway).
DEFAULTS: dict[str, Any] = {
    "steps": 10000,
    "seed": 0,
    "repeats": 3,
    "train_frames": None,
    "train_envs": REFERENCE_N,
    "out": None,
}
USES: dict[str, tuple[str, ...]] = {
    "env": ("steps", "seed", "repeats", "train_frames", "train_envs", "out"),
    "learning": ("out",),
    "soak": ("steps", "seed", "out"),
    "equivalence": ("seed", "out"),
    "report": (),
    "ranges": ("out",),
}


class _Given(argparse.Action):
    """Stores the flag's value and notes that it was given (``args.given``), so that a flag a
    target does not use is refused even when typed at its default."""

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: Any,
        option_string: str | None = None,
    ) -> None:
        setattr(namespace, self.dest, values)
        namespace.given = {*getattr(namespace, "given", ()), self.dest}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "target",
        choices=tuple(BENCHES),
        # Named as the usage line shows it, so that "required" names what to give.
        metavar="{" + ",".join(BENCHES) + "}",
        help="env: rates and ratios; learning: loop vs batched training runs; "
        "soak: a long random run counting broken physics invariants; "
        "equivalence: the batched env's first episodes against the single env's; "
        "report: REPORT.md and LEARNING.md again from a bench folder's JSON; "
        "ranges: each figure's lowest and highest over several bench folders",
    )
    parser.add_argument(
        "--steps",
        type=int,
        action=_Given,
        default=DEFAULTS["steps"],
        help="env steps per measurement",
    )
    parser.add_argument("--seed", type=int, action=_Given, default=DEFAULTS["seed"])
    parser.add_argument(
        "--repeats",
        type=int,
        action=_Given,
        default=DEFAULTS["repeats"],
        help="best of this many runs",
    )
    parser.add_argument(
        "--train-frames",
        type=int,
        action=_Given,
        default=DEFAULTS["train_frames"],
        help="frames per training measurement (default: twice --steps, whole iterations)",
    )
    parser.add_argument(
        "--train-envs",
        type=int,
        action=_Given,
        default=DEFAULTS["train_envs"],
        help="--envs of training",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULTS["out"],
        action=_Given,
        help="results folder, e.g. docs/bench (without --out: print only)",
    )
    parser.add_argument(
        "runs",
        nargs="*",
        type=Path,
        default=[],  # none: not listed as required where the target takes none
        metavar="FOLDER",
        help="learning: the `aimem train` folders to compare; report: the bench folder; "
        "ranges: the bench folders",
    )


def _best(fn: Callable[[], float], repeats: int) -> float:
    return max(fn() for _ in range(repeats))


def _interleaved(fns: list[Callable[[], Any]], repeats: int) -> list[Any]:
    """The best of ``repeats`` rounds of each of ``fns``, run in turn within each round.

    A function may return a tuple: its round with the largest first element is kept whole.
    """
    rounds = [[fn() for fn in fns] for _ in range(repeats)]
    return [max(column) for column in zip(*rounds, strict=True)]


# ------------------------------------------------------------------ the envs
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


def raw_pymunk_rate(steps: int, seed: int, wrapper: bool = False) -> float:
    """The floor: the same pymunk scene, its control bodies set and stepped, no env around it.

    Stepped as the world steps (``cpSpaceStep``), or with ``wrapper`` through ``Space.step``.
    """
    from pymunk._chipmunk_cffi import lib

    env = aimem_marl.parallel_env(start="random")
    env.reset(seed=seed)
    world = RodBearingWorld(env.config)
    world.place_team(0.5, 0.5, 0.0)
    wheel_base = env.config.wheel_base
    commands = [  # each behaviour's (velocity, omega): eqs. (3)-(4), as the env keeps them
        (
            (kinematics.linear_velocity(v_left, v_right), 0.0),
            kinematics.angular_velocity(v_left, v_right, wheel_base),
        )
        for v_left, v_right in behaviour_wheel_speeds(env.config)
    ]
    actions = np.random.default_rng(seed).integers(0, 4, steps)
    controls, pivots = world.controls, world.drive_pivots
    dt, substeps, space = env.config.substep_dt, env.config.substeps, world.space
    handle = space._space
    start = time.perf_counter()
    for a in actions:
        velocity, omega = commands[int(a)]
        for control, pivot in zip(controls, pivots, strict=True):
            control.velocity = velocity
            control.angular_velocity = omega
            pivot.anchor_a = (0.0, 0.0)
        if wrapper:
            for _ in range(substeps):
                space.step(dt)
        else:
            for _ in range(substeps):
                lib.cpSpaceStep(handle, dt)
    return steps / (time.perf_counter() - start)


class _TimedChipmunk:
    """Chipmunk's library with ``cpSpaceStep`` timed: every other name is the library's own.

    ``seconds``: the time spent inside ``cpSpaceStep`` calls, less the clock's own cost of an
    empty interval (:func:`_clock_cost`) for each call.
    """

    def __init__(self, lib: Any) -> None:
        self._lib, self.seconds, self.calls = lib, 0.0, 0
        step, clock = lib.cpSpaceStep, time.perf_counter

        def timed_step(handle: Any, dt: float) -> None:
            start = clock()
            step(handle, dt)
            self.seconds += clock() - start
            self.calls += 1

        self.cpSpaceStep = timed_step

    def __getattr__(self, name: str) -> Any:
        return getattr(self._lib, name)

    def physics_seconds(self) -> float:
        return self.seconds - self.calls * _clock_cost()


def _clock_cost(samples: int = 100_000) -> float:
    """Seconds an empty ``start = clock(); clock() - start`` interval measures (the least of
    five rounds)."""
    clock = time.perf_counter
    rounds = []
    for _ in range(5):
        total = 0.0
        for _ in range(samples):
            start = clock()
            total += clock() - start
        rounds.append(total / samples)
    return min(rounds)


@contextmanager
def timed_physics() -> Iterator[_TimedChipmunk]:
    """Every world built or stepped inside steps through a :class:`_TimedChipmunk`; the
    physics module's own library again on the way out, whatever happens inside."""
    from aimem_marl import physics

    real = physics._lib
    timed = _TimedChipmunk(real)
    physics._lib = timed
    try:
        yield timed
    finally:
        physics._lib = real


def env_physics_rate(steps: int, seed: int) -> float:
    """Steps/s of the single env's physics alone: :func:`env_rate`'s run, the same episodes
    and resets, with only chipmunk's steps of its space on the clock (no commands, tension
    reads, observations, rewards or infos): the floor of what that env steps. The floor of
    :func:`raw_pymunk_rate` times the setting of its control bodies too (through pymunk's
    properties), and steps a scene that is never reset, its control bodies moving along x
    whatever the robots' headings."""
    with timed_physics() as timed:
        env_rate(steps, seed)
    return steps / timed.physics_seconds()


def vector_env_rate(steps: int, seed: int, num_envs: int, workers: int = 1) -> float:
    """env-steps/s of the batched env (:mod:`aimem_marl.vector`), ``num_envs`` worlds, autoreset.

    Both robots of a world run the same random behaviour, as in :func:`env_rate`; every world
    step counts (``steps`` in all, rounded to whole batches). ``workers`` processes step the
    worlds (:mod:`aimem_marl.shards`; started before the clock starts).
    """
    from aimem_marl.vector import vector_env

    vec = vector_env(num_envs, workers=workers, start="random", max_cycles=10**9)
    try:
        vec.reset(seed=seed)
        batches = max(1, steps // num_envs)
        shape = (batches, num_envs, 1)
        actions = np.random.default_rng(seed).integers(0, 4, shape).repeat(2, axis=2)
        start = time.perf_counter()
        for batch in actions:
            vec.step(batch)
        return batches * num_envs / (time.perf_counter() - start)
    finally:
        vec.close()


def batched_physics_rate(
    steps: int, seed: int, num_envs: int, barrier: Any = None, with_io: bool = False
) -> float:
    """env-steps/s of the batched env's physics alone: its spaces' steps, nothing else timed.

    The ceiling of the batched env on this machine: the worlds of :func:`vector_env_rate`
    with its seed, started as it starts them and commanded with its actions at every control
    step, but only chipmunk's stepping of the spaces on the clock (no tension check, no
    observations, no rewards; the commands and the bulk read that the next command needs run
    off it, and no world is reset). ``barrier`` (a multiprocessing one): waited on just
    before the first step.

    ``with_io``: the commands (eqs. 3-5 and the bulk write of the control bodies and drive
    pivots, ``WorldBatch._command``) and the bulk read of the bodies after the last substep
    on the clock too: what every step of the batched env does besides the stepping, with no
    tension check, observations, rewards, resets or step call around it.
    """
    from pymunk._chipmunk_cffi import lib

    from aimem_marl.vector import vector_env

    vec = vector_env(num_envs, workers=1, start="random", max_cycles=10**9)
    try:
        vec.reset(seed=seed)
        batch = vec.worlds
        speeds = np.array(behaviour_wheel_speeds(vec.config), dtype=np.float64)
        batches = max(1, steps // num_envs)
        shape = (batches, num_envs, 1)
        actions = np.random.default_rng(seed).integers(0, 4, shape).repeat(2, axis=2)
        handles = [space._space for space in batch.spaces]
        dt, substeps = vec.config.substep_dt, vec.config.substeps
        clock, elapsed = time.perf_counter, 0.0
        if barrier is not None:
            barrier.wait(timeout=600)
        for step_actions in actions:
            if with_io:
                start = clock()
                batch._command(speeds[step_actions])
            else:
                batch._command(speeds[step_actions])
                start = clock()
            for _ in range(substeps):
                for handle in handles:
                    lib.cpSpaceStep(handle, dt)
            if with_io:
                batch.read()
                elapsed += clock() - start
            else:
                elapsed += clock() - start
                batch.read()
        return batches * num_envs / elapsed
    finally:
        vec.close()


def own_work(batched: float, physics: float, num_envs: int) -> tuple[float, float]:
    """``(ms, share)``: what the batched env does besides chipmunk's stepping, per step of
    ``num_envs`` worlds, from its rate and its physics' alone (env-steps/s), and that time's
    share of its step."""
    step, stepping = num_envs / batched, num_envs / physics
    return 1e3 * (step - stepping), 1.0 - stepping / step


def ceiling(physics: dict[str, float], concurrent: dict[str, Any]) -> float:
    """The batched physics alone in one process per core at once, against the single env:
    their sum against one process alone in the same round, times one process alone against
    the single env in its own rounds (each ratio from rounds run together, so a load that
    changes between the rounds does not enter it)."""
    together = sum(concurrent["together"]) / concurrent["alone"]
    return together * physics["rate"] / physics["single"]


def budget_at(
    ratio: float, single: float, physics_ratio: float, batched: float, num_envs: int
) -> dict[str, float]:
    """What a step of ``num_envs`` worlds may take (ms) for the batched env to run ``ratio``
    times the ``single`` env's steps/s, against the physics alone of one process per core at
    once (``physics_ratio`` times the single env's rate, :func:`ceiling`) and the batched env's
    step now (``batched`` env-steps/s): ``step_ms``, ``physics_ms``, ``left_ms`` (the first less
    the second: all the time there is for everything but chipmunk's stepping) and ``now_ms``
    (what everything but chipmunk's stepping takes now)."""
    step = 1e3 * num_envs / (ratio * single)
    physics = 1e3 * num_envs / (physics_ratio * single)
    now = 1e3 * num_envs / batched - physics
    return {
        "ratio": ratio,
        "step_ms": step,
        "physics_ms": physics,
        "left_ms": step - physics,
        "now_ms": now,
    }


def least_step(budget: dict[str, float], physics: dict[str, float]) -> dict[str, float]:
    """The least a step of this batched env takes in one process per core at once: the physics
    alone of :func:`budget_at`'s ``budget`` times what the commands and the bulk read add to
    it in one process (``physics["rate"]`` against ``physics["with_io"]`` in the same rounds,
    :func:`batched_physics_rate`): ``io_factor``, ``least_ms``, ``over_ms`` (``least_ms``
    less the target's ``step_ms``; over 0, the target is missed with nothing else in the
    step) and ``ratio`` (the single env's rate that such a step would run at: the most any
    step with these commands and reads could reach)."""
    factor = physics["rate"] / physics["with_io"]
    least = budget["physics_ms"] * factor
    return {
        "io_factor": factor,
        "least_ms": least,
        "over_ms": least - budget["step_ms"],
        "ratio": budget["ratio"] * budget["step_ms"] / least,
    }


def load_checks(r: dict[str, Any]) -> dict[str, Any]:
    """Whether a run's ratios may be reported, from the results of :func:`env_main` (or its
    bench.json): ``slowest`` (the slowest of the processes at once against one alone; None
    where one core ran), ``spread`` (the single env's rates over the batched rows' rounds,
    highest against lowest) and ``failed`` (each rule of :data:`KEEP_SLOWEST` and
    :data:`KEEP_SPREAD` the run breaks, in words; empty for a run to keep)."""
    rates = _by_n(r["batched_single"]).values()
    spread = max(rates) / min(rates)
    failed = []
    slowest = None
    if "concurrent_physics" in r:
        c = r["concurrent_physics"]
        slowest = min(c["together"]) / c["alone"]
        if slowest < KEEP_SLOWEST:
            failed.append(
                f"the slowest process at once ran at {slowest:.2f}x one alone "
                f"(below {KEEP_SLOWEST:g}x: a core was busy)"
            )
    if spread > KEEP_SPREAD:
        failed.append(
            f"the single env's rate spread {spread:.2f}x over the batched rows' rounds "
            f"(above {KEEP_SPREAD:.2f}x: the load changed)"
        )
    return {"slowest": slowest, "spread": spread, "failed": failed}


def _load_verdict(checks: dict[str, Any]) -> str:
    """:func:`load_checks` in words: "kept: ..." (the figures against the rules) or "not to
    be reported: ..." (each rule broken)."""
    if checks["failed"]:
        return "not to be reported: " + "; ".join(checks["failed"])
    parts = []
    if checks["slowest"] is not None:
        parts.append(
            f"the slowest process {checks['slowest']:.2f}x one alone (>= {KEEP_SLOWEST:g}x)"
        )
    parts.append(f"the single env's spread {checks['spread']:.2f}x (<= {KEEP_SPREAD:.2f}x)")
    return "kept: " + ", ".join(parts)


def _physics_worker(steps: int, seed: int, num_envs: int, barrier: Any, queue: Any) -> None:
    """:func:`concurrent_physics_rates`'s other processes: build, wait for all, time."""
    queue.put(batched_physics_rate(steps, seed, num_envs, barrier))


def concurrent_physics_rates(steps: int, seed: int, num_envs: int, processes: int) -> list[float]:
    """env-steps/s of :func:`batched_physics_rate` in ``processes`` processes at once (this
    one first), each timing from the same moment: how much of every core a process gets.

    A machine whose cores are free gives each process its rate alone; a virtual machine
    whose second core is shared with other work gives less, and the sharded rows with it.
    """
    methods = multiprocessing.get_all_start_methods()
    context = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
    barrier = context.Barrier(processes)
    queue = context.Queue()
    others = [
        context.Process(target=_physics_worker, args=(steps, seed, num_envs, barrier, queue))
        for _ in range(processes - 1)
    ]
    for process in others:
        process.start()
    try:
        mine = batched_physics_rate(steps, seed, num_envs, barrier)
        theirs = [queue.get(timeout=600) for _ in others]
    finally:
        for process in others:
            process.join(timeout=60)
    return [mine, *theirs]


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


def vmas_rate(steps: int, seed: int, num_envs: int) -> float | None:
    """env-steps/s of VMAS ``balance`` on CPU with ``num_envs`` worlds, or None without vmas.

    10 to 50 batches (VMAS steps one world at ~20 env-steps/s on 2 cores).
    """
    if importlib.util.find_spec("vmas") is None:
        return None
    import torch
    import vmas

    env = vmas.make_env("balance", num_envs=num_envs, device="cpu", seed=seed)
    env.reset()
    generator = torch.Generator().manual_seed(seed)
    batches = max(10, min(50, steps // num_envs))
    actions = [
        [torch.rand((num_envs, 2), generator=generator) * 2 - 1 for _ in env.agents]
        for _ in range(batches)
    ]
    start = time.perf_counter()
    for joint in actions:
        env.step(joint)
    return batches * num_envs / (time.perf_counter() - start)


# ------------------------------------------------------- training, controllers
def training_run(
    frames: int, num_envs: int, vector: str, seed: int, **threads: int
) -> tuple[float, float]:
    """``(frames/s, env share)`` of a short MAPPO run of :func:`training_args` (``threads``:
    its ``workers``, ``torch_threads``, ``update_threads``): the share of its wall time that
    went to stepping the worlds (the rest is the policy, the update and the bookkeeping)."""
    from controllers.baselines.ppo import train

    args = training_args(frames, num_envs, vector, seed, **threads)
    result = train(args, out_dir=None, progress=False)
    return result.frames_per_s, result.env_time_s / result.wall_time_s


def training_args(
    frames: int,
    num_envs: int,
    vector: str,
    seed: int,
    workers: int = 0,
    torch_threads: int = 1,
    update_threads: int = 2,
) -> Any:
    """The :class:`controllers.baselines.ppo.Args` of :func:`training_run` (its checks are
    the trainer's)."""
    from controllers.baselines.ppo import Args

    num_steps = TRAIN_NUM_STEPS
    iterations = max(1, math.ceil(frames / (num_envs * num_steps)))
    return Args(
        algo="mappo",
        seed=seed,
        total_steps=iterations * num_envs * num_steps,
        num_envs=num_envs,
        num_steps=num_steps,
        vector=vector,
        workers=workers,
        curriculum_steps=0,
        checkpoint_every=0,
        torch_threads=torch_threads,
        update_threads=update_threads,
    )


def immune_decision_rate(steps: int, seed: int) -> float:
    """Team decisions/s of the ``joint-immune`` controller, timed around its calls only."""
    from controllers import make_controller

    env = aimem_marl.parallel_env()
    controller = make_controller("joint-immune", env, seed=seed)
    observations, infos = env.reset(seed=seed)
    controller.reset()
    spent = 0.0
    for _ in range(steps):
        start = time.perf_counter()
        actions = controller(observations, infos)
        spent += time.perf_counter() - start
        observations, rewards, _, _, infos = env.step(actions)
        if hasattr(controller, "observe"):
            controller.observe(actions, rewards, infos)
        if not env.agents:
            observations, infos = env.reset()
            controller.reset()
    return steps / spent


def recall_rates(probes: int, seed: int) -> tuple[float, float]:
    """``(recall_batch probes/s, bare matmul probes/s)`` on ``probes`` random bipolar probes."""
    from controllers.memory import HeteroAssociativeMemory

    memory = HeteroAssociativeMemory()
    rng = np.random.default_rng(seed)
    n = memory.config.n_inputs
    for behaviour in range(memory.config.n_behaviours):
        memory.memorize(rng.choice(np.array([-1, 1], dtype=np.int8), n), behaviour)
    probes_x = rng.choice(np.array([-1, 1], dtype=np.int8), (probes, n))
    weights = memory._W
    start = time.perf_counter()
    memory.recall_batch(probes_x)
    recall = probes / (time.perf_counter() - start)
    start = time.perf_counter()
    np.asarray(probes_x, dtype=np.float64) @ weights
    bare = probes / (time.perf_counter() - start)
    return recall, bare


# ---------------------------------------------------------------------- main
def plot_batched(path: Path, r: dict[str, Any]) -> Path:
    """``batched.png``: env-steps/s against N from the results of :func:`env_main` (or its
    bench.json), with the single env, the target at :data:`REFERENCE_N` and, where measured,
    the physics alone there in one process per core at once; and, where that was measured, a
    second panel of what a step of :data:`REFERENCE_N` worlds takes against the target's
    step: the physics alone of every process, with the commands and the bulk read
    (:func:`least_step`), and the batched env's whole step now."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.common import save_figure

    rates, sharded, vmas = (
        _by_n(r["batched"]),
        _by_n(r["batched_sharded"]),
        _by_n(r["vmas_balance"]),
    )
    cores = r["cores"]
    physics = r["batched_physics"]
    budget = "concurrent_physics" in r and "with_io" in physics
    if budget:
        fig, (ax, bars) = plt.subplots(
            1, 2, figsize=(11.6, 4.2), gridspec_kw={"width_ratios": [1.35, 1.0]}
        )
    else:
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ns = sorted(rates)
    ax.plot(ns, [rates[n] for n in ns], "o-", label="RodBearingVecEnv (batched, one process)")
    if sharded:
        ms = sorted(sharded)
        label = f"batched, up to {cores} processes (shards)"
        ax.plot(ms, [sharded[n] for n in ms], "^-", label=label)
    ax.axhline(r["env"], color="grey", ls="--", label="single env")
    if vmas:
        ax.plot(sorted(vmas), [vmas[n] for n in sorted(vmas)], "s:", label="VMAS balance (CPU)")
    n = REFERENCE_N
    single = _by_n(r["batched_single"])[n]
    target = BATCHED_TARGET * single
    ax.plot(
        [n],
        [target],
        "*",
        color="crimson",
        ms=12,
        label=f"target: {BATCHED_TARGET:g}x the single env",
    )
    if "concurrent_physics" in r:
        c = r["concurrent_physics"]
        label = f"physics alone, {c['processes']} processes at once"
        top = ceiling(physics, c) * single
        ax.plot([n], [top], "x", color="black", ms=9, mew=2, label=label)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("worlds N")
    ax.set_ylabel("env-steps/s")
    ax.set_title(f"Env-steps/s against N ({cores} cores, this machine)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    if budget:
        c = r["concurrent_physics"]
        now = sharded.get(n, rates[n])
        b = budget_at(BATCHED_TARGET, single, ceiling(physics, c), now, n)
        least = least_step(b, physics)
        rows = [
            (f"the batched env's step now ({now / single:.2f}x)", b["physics_ms"] + b["now_ms"]),
            (
                f"physics + commands + bulk read ({least['ratio']:.2f}x)",
                least["least_ms"],
            ),
            (f"physics alone ({ceiling(physics, c):.2f}x)", b["physics_ms"]),
        ]
        y = range(len(rows))
        colours = ["tab:orange", "dimgrey", "black"]
        bars.barh(list(y), [ms for _, ms in rows], height=0.45, color=colours)
        bars.set_yticks([])
        bars.set_ylim(-0.5, len(rows) - 0.2)
        bars.axvline(b["step_ms"], color="crimson", ls="--", label="the target's step")
        for k, (name, ms) in enumerate(rows):
            clear = {"facecolor": "white", "edgecolor": "none", "pad": 1.0}
            bars.text(ms, k, f" {ms:.3f}", va="center", fontsize=8, bbox=clear)
            bars.text(0.0, k + 0.27, name, va="bottom", fontsize=8, bbox=clear)
        bars.set_xlim(0, 1.18 * max(ms for _, ms in rows))
        bars.set_xlabel(f"ms a step of N = {n}, {c['processes']} processes at once")
        bars.set_title(f"Against {BATCHED_TARGET:g}x the single env ({b['step_ms']:.3f} ms)")
        bars.legend(fontsize=8, loc="lower right")
        bars.grid(alpha=0.3, axis="x")
    return save_figure(fig, path)


# The files that mark a folder as one a bench wrote, by the benches whose files can sit
# beside each other (`bench env`, `bench learning` and `bench ranges` write REPORT.md,
# LEARNING.md and RANGES.md; `bench soak`'s REPORT.md would replace `bench env`'s).
BENCH_MARKERS = ("bench.json", "learning.json", "RANGES.md")
SOAK_MARKERS = ("soak.json",)
EQUIVALENCE_MARKERS = ("equivalence.json",)


def check_bench_out(out: Path | None, written: tuple[str, ...]) -> None:
    """Refuse, before any measurement, an ``--out`` that cannot take the bench's files or
    that holds files but none of ``written`` (the markers of a folder this bench may write
    into: another run's folder, which they would mix into or overwrite)."""
    from experiments.common import check_writable_folder

    if out is None:
        return
    check_writable_folder(out, staged=True)  # written through a copy (updated_folder)
    if out.is_dir() and any(out.iterdir()) and not any((out / n).is_file() for n in written):
        raise ValueError(
            f"--out {out}: holds files but no {' or '.join(written)} (not a bench folder); "
            "expected an empty or new folder, or one a bench wrote"
        )


def env_main(args: argparse.Namespace) -> int:
    from experiments.common import atomic_write_text, updated_folder, write_json

    check_bench_out(args.out, BENCH_MARKERS)
    steps, seed, repeats = args.steps, args.seed, args.repeats
    print(
        f"benchmark: {steps} steps per measurement, 10 physics substeps each, no render, "
        f"best of {repeats}; figures from one process, one after the other"
    )
    results: dict[str, Any] = {"steps": steps, "repeats": repeats, "seed": seed}
    results["cpu"] = cpu_facts()
    env, raw, wrapped, own_physics = _interleaved(
        [
            lambda: env_rate(steps, seed),
            lambda: raw_pymunk_rate(steps, seed),
            lambda: raw_pymunk_rate(steps, seed, wrapper=True),
            lambda: env_physics_rate(steps, seed),
        ],
        repeats,
    )
    results.update(env=env, floor=raw, floor_space_step=wrapped, env_physics=own_physics)
    print(f"RodBearing-v0 parallel step  : {env:10.0f} steps/s  ({1e6 / env:6.1f} us/step)")
    print(f"floor (cpSpaceStep)          : {raw:10.0f} steps/s  ({1e6 / raw:6.1f} us/step)")
    print(f"floor (pymunk Space.step)    : {wrapped:10.0f} steps/s  ({1e6 / wrapped:6.1f} us/step)")
    print(
        f"the env's own physics alone  : {own_physics:10.0f} steps/s  "
        f"({1e6 / own_physics:6.1f} us/step)"
    )
    print(f"env step time / floor        : {raw / env:10.2f} x   (target <= 2)")
    print(f"env step time / Space.step floor: {wrapped / env:7.2f} x")
    print(f"env step time / its own physics : {own_physics / env:7.2f} x")

    # Each N against the single env measured in the same rounds (the load of a shared
    # machine drifts over a run of minutes); in one process, and where N fills more than one
    # space, in one process per core (aimem_marl.shards: the same worlds, bit for bit).
    cores = available_cores()
    batched: dict[int, float] = {}
    sharded: dict[int, float] = {}
    single: dict[int, float] = {}
    for n in BATCH_SIZES:
        fns = [
            lambda: env_rate(max(1, steps // 2), seed),
            lambda n=n: vector_env_rate(max(steps, 20 * n), seed, n),
        ]
        shards = len(shard_ranges(n, cores, WORLDS_PER_SPACE))
        if shards > 1:
            fns.append(lambda n=n: vector_env_rate(max(steps, 20 * n), seed, n, workers=cores))
        rates = _interleaved(fns, repeats)
        single[n], batched[n] = rates[:2]
        line = (
            f"batched env, N={n:<4d}          : {batched[n]:10.0f} env-steps/s "
            f"({batched[n] / single[n]:5.2f} x the single env at {single[n]:.0f})"
        )
        if shards > 1:
            sharded[n] = rates[2]
            line += f"; {shards} processes {sharded[n]:8.0f} ({sharded[n] / single[n]:5.2f} x)"
        print(line)
    low, high = min(single.values()), max(single.values())
    print(
        f"the single env in those rounds: {low:.0f} to {high:.0f} steps/s ({high / low:4.2f} x "
        "apart: how the machine's load changed)"
    )
    results["cores"] = cores
    results["batched"] = batched
    results["batched_sharded"] = sharded
    results["batched_single"] = single
    single_ref, physics, with_io = _interleaved(
        [
            lambda: env_rate(max(1, steps // 2), seed),
            lambda: batched_physics_rate(steps, seed, REFERENCE_N),
            lambda: batched_physics_rate(steps, seed, REFERENCE_N, with_io=True),
        ],
        repeats,
    )
    results["batched_physics"] = {
        "envs": REFERENCE_N,
        "rate": physics,
        "single": single_ref,
        "with_io": with_io,
    }
    print(
        f"batched physics only, N={REFERENCE_N}  : {physics:10.0f} env-steps/s "
        f"({physics / single_ref:5.2f} x the single env: one process's ceiling)"
    )
    print(
        f"  with its commands and bulk read: {with_io:10.0f} env-steps/s "
        f"({physics / with_io:4.2f} x the physics alone's time)"
    )
    own_ms, own_share = own_work(batched[REFERENCE_N], physics, REFERENCE_N)
    print(
        f"the batched env's own work  : {own_ms:10.2f} ms a step at N={REFERENCE_N}, one process "
        f"({own_share:.0%} of its step)"
    )
    if cores > 1:
        # The round whose slowest process was fastest, with the physics alone just before it.
        pairs = [
            (batched_physics_rate(steps, seed, REFERENCE_N),
             concurrent_physics_rates(steps, seed, REFERENCE_N, cores))
            for _ in range(repeats)
        ]  # fmt: skip
        alone, together = max(pairs, key=lambda pair: min(pair[1]))
        results["concurrent_physics"] = {
            "envs": REFERENCE_N,
            "processes": cores,
            "alone": alone,
            "together": together,
        }
        print(
            f"the same in {cores} processes at once: "
            + " / ".join(f"{rate:.0f}" for rate in together)
            + f" env-steps/s ({min(together) / alone:4.2f} x one alone at {alone:.0f}, "
            f"the slowest: how free the cores were; together {sum(together) / alone:4.2f} x one "
            f"alone, {ceiling(results['batched_physics'], results['concurrent_physics']):.2f} x "
            "the single env)"
        )
    ref = sharded.get(REFERENCE_N, batched[REFERENCE_N])
    print(
        f"batched N={REFERENCE_N} / single env     : {ref / single[REFERENCE_N]:10.2f} x   "
        f"(target >= {BATCHED_TARGET:g}; {ref:.0f} env-steps/s, target >= 30k)"
    )
    if "concurrent_physics" in results:
        top = ceiling(results["batched_physics"], results["concurrent_physics"])
        budget = budget_at(BATCHED_TARGET, single[REFERENCE_N], top, ref, REFERENCE_N)
        results["target_budget"] = budget
        print(
            f"  at {BATCHED_TARGET:g} x a step of N={REFERENCE_N} may take "
            f"{budget['step_ms']:.3f} ms; the physics alone in {cores} processes at once takes "
            f"{budget['physics_ms']:.3f} ms: {budget['left_ms']:.3f} ms left for everything else "
            f"(it takes {budget['now_ms']:.3f} ms now)"
        )
        least = least_step(budget, results["batched_physics"])
        results["least_step"] = least
        print(
            f"  with its commands and bulk read ({least['io_factor']:.2f} x): "
            f"{least['least_ms']:.3f} ms, {least['over_ms']:+.3f} ms against the target's step "
            f"(at most {least['ratio']:.2f} x the single env)"
        )

    frames = args.train_frames if args.train_frames is not None else 2 * steps
    envs = args.train_envs
    # Each path's fastest round, with the env's share of that round's wall time.
    rounds = _interleaved(
        [
            lambda: training_run(frames, envs, "loop", seed),
            lambda: training_run(frames, envs, "batched", seed, workers=1),
            lambda: training_run(frames, envs, "batched", seed),
            # The update in one thread, the critic's epochs after the actor's (same numbers).
            lambda: training_run(frames, envs, "batched", seed, update_threads=1),
            # Torch's threads take the other cores: one process steps the worlds.
            lambda: training_run(
                frames, envs, "batched", seed, workers=1, torch_threads=cores, update_threads=1
            ),
        ],
        repeats,
    )
    (loop, loop_env), (one, one_env), (fast, fast_env), (serial, _), (threaded, _) = rounds
    # With an env that cost nothing, the batched run would take its non-env time.
    bound = (1.0 / loop) / ((1.0 - fast_env) / fast)
    results["training"] = {
        "envs": envs,
        "frames": frames,
        "loop": loop,
        "batched_one_process": one,
        "batched": fast,
        "workers": len(shard_ranges(envs, cores, WORLDS_PER_SPACE)),
        "env_share": {"loop": loop_env, "batched_one_process": one_env, "batched": fast_env},
        "ratio_bound": bound,
        "batched_serial_update": serial,
        "batched_torch_threads": {"threads": cores, "rate": threaded},
    }
    print(
        f"MAPPO training, --envs {envs} --vector loop    : {loop:8.0f} frames/s "
        f"(env {loop_env:.0%} of the time)"
    )
    print(
        f"MAPPO training, --envs {envs} --vector batched --workers 1 : {one:8.0f} frames/s "
        f"({one / loop:4.2f} x; env {one_env:.0%})"
    )
    print(
        f"MAPPO training, --envs {envs} --vector batched : {fast:8.0f} frames/s "
        f"({fast / loop:4.2f} x; env {fast_env:.0%}; target >= 3)"
    )
    print(f"  the same with an env that cost nothing: at most {bound:4.2f} x the loop")
    print(
        f"  --update-threads 1 (the critic's epochs after the actor's) : {serial:8.0f} frames/s "
        f"({serial / loop:4.2f} x)"
    )
    print(
        f"  --workers 1 --torch-threads {cores} --update-threads 1 (other numbers) : "
        f"{threaded:8.0f} frames/s ({threaded / loop:4.2f} x the 1-thread loop)"
    )

    decisions = immune_decision_rate(min(steps, IMMUNE_DECISIONS), seed)
    results["immune_decisions"] = decisions
    print(f"joint-immune controller      : {decisions:10.0f} team decisions/s")
    recall, bare = _best_pair(lambda: recall_rates(RECALL_PROBES, seed), repeats)
    results["recall"] = {"probes": RECALL_PROBES, "recall_batch": recall, "bare_matmul": bare}
    print(f"memory recall_batch, 1e6     : {recall:10.0f} probes/s")
    print(
        f"bare matmul (eq. 12), 1e6    : {bare:10.0f} probes/s  (recall = {bare / recall:.2f} x "
        f"its time; target <= 2)"
    )

    mpe_steps = min(steps, MPE2_STEPS)
    mpe = mpe2_rate(mpe_steps, seed)
    if mpe is not None:
        mpe = max([mpe] + [mpe2_rate(mpe_steps, seed) or 0.0 for _ in range(repeats - 1)])
        print(f"mpe2 simple_spread_v3        : {mpe:10.0f} steps/s (one env; no batched mode)")
        print(f"RodBearing-v0 / simple_spread: {env / mpe:10.2f} x")
    else:
        print(f"mpe2 simple_spread_v3        :  not installed ({INSTALL_BENCH})")
    results["mpe2_simple_spread"] = mpe
    vmas: dict[int, float] = {}
    if importlib.util.find_spec("vmas") is not None:
        for n in (1, 16, REFERENCE_N, 256):
            vmas[n] = _best(lambda n=n: vmas_rate(steps, seed, n) or 0.0, repeats)
            print(
                f"VMAS balance (CPU), N={n:<4d}   : {vmas[n]:10.0f} env-steps/s "
                f"(batched RodBearing {batched[n] / vmas[n]:5.2f} x)"
            )
    else:
        print(f"VMAS balance                 :  not installed ({INSTALL_BENCH})")
    results["vmas_balance"] = vmas or None
    # The floor once more: a machine whose load changed during the run shows it here, and
    # then the figures measured apart (own work, the budget) compare unlike rounds.
    floor_end = _best(lambda: raw_pymunk_rate(steps, seed), repeats)
    results["floor_end"] = floor_end
    print(
        f"floor (cpSpaceStep) at the end: {floor_end:10.0f} steps/s ({floor_end / raw:4.2f} x the "
        f"first: how the machine's load changed over the run)"
    )
    print(f"the machine's load           : {_load_verdict(load_checks(results))}")

    out: Path | None = args.out
    if out is not None:
        with updated_folder(out) as folder:  # the three files as one set
            write_json(folder / "bench.json", results)
            plot_batched(folder / "batched.png", results)
            atomic_write_text(folder / "REPORT.md", report(results))
        print(f"wrote {out}/")
    return 0


def _best_pair(fn: Callable[[], tuple[float, float]], repeats: int) -> tuple[float, float]:
    pairs = [fn() for _ in range(repeats)]
    return max(p[0] for p in pairs), max(p[1] for p in pairs)


def cpu_facts() -> dict[str, Any]:
    """What of the CPU the figures (and some numbers) depend on: its instruction set as torch
    and numpy see it, and whether the batched env's sin/cos are numpy's (:mod:`aimem_marl.libm`)."""
    import torch

    return {
        "torch_capability": torch.backends.cpu.get_cpu_capability(),
        "avx512f": libm.cpu_has_avx512(),
        "numpy_trig_is_libm": libm.NUMPY_TRIG_IS_LIBM,
    }


def _by_n(rates: dict[Any, float] | None) -> dict[int, float]:
    """``{N: rate}`` in increasing N, from the results or from bench.json (string keys)."""
    return {int(n): rate for n, rate in sorted((rates or {}).items(), key=lambda kv: int(kv[0]))}


def _round_sizes(r: dict[str, Any]) -> str:
    """The measurements that are not rounds of ``--steps`` env steps (as env_main runs them)."""
    sizes = [
        f"the single env beside each batched row: {max(1, r['steps'] // 2):,} steps",
        f"training: {r['training']['frames']:,} frames",
        f"recall: {r['recall']['probes']:,} probes",
        f"the joint-immune controller: one run of {min(r['steps'], IMMUNE_DECISIONS):,} decisions",
    ]
    if r.get("mpe2_simple_spread") is not None:
        sizes.append(f"mpe2: {min(r['steps'], MPE2_STEPS):,} steps")
    return "; ".join(sizes)


def report(r: dict[str, Any]) -> str:
    """REPORT.md from the results of :func:`env_main`, or from the bench.json it wrote."""
    by_n = ("batched", "batched_sharded", "batched_single", "vmas_balance")
    r = {**r, **{key: _by_n(r[key]) for key in by_n}}
    env = r["env"]
    cpu = r["cpu"]
    trig = "numpy's (libm's here)" if cpu["numpy_trig_is_libm"] else "libm's, one by one"
    avx512 = {True: "yes", False: "no", None: "unknown"}[cpu["avx512f"]]
    machine = [
        f"CPU: torch's capability {cpu['torch_capability']}, AVX-512 {avx512}; the "
        f"batched env's sin and cos {trig} (`aimem_marl.libm`).",
        "",
    ]
    lines = [
        "# Benchmark",
        "",
        "`aimem bench env` (experiments/bench.py): every figure from one run, one measurement "
        "after another (the rows of several processes: those processes at once), each rate "
        f"the best of {r['repeats']} rounds of {r['steps']} env steps, except: "
        f"{_round_sizes(r)}. On "
        "a shared machine the ratios hold better than the absolute rates.",
        "",
        *machine,
        "| what | rate | ratio |",
        "| --- | --- | --- |",
        f"| RodBearing-v0 parallel step | {env:,.0f} steps/s | {r['floor'] / env:.2f}x its floor "
        "(target <= 2) |",
        f"| floor: same scene, `cpSpaceStep` | {r['floor']:,.0f} steps/s | |",
        f"| floor through pymunk `Space.step` | {r['floor_space_step']:,.0f} steps/s | env = "
        f"{r['floor_space_step'] / env:.2f}x |",
    ]
    if "env_physics" in r:  # runs before it was measured lack it
        lines.append(
            f"| the env's own physics alone (its run's `cpSpaceStep` calls, timed in the run) | "
            f"{r['env_physics']:,.0f} steps/s | env = {r['env_physics'] / env:.2f}x |"
        )
    for n, rate in r["batched"].items():
        single = r["batched_single"][n]
        lines.append(
            f"| batched env, N = {n} | {rate:,.0f} env-steps/s | {rate / single:.2f}x the single "
            f"env's {single:,.0f} in the same rounds |"
        )
        if n in r["batched_sharded"]:
            rate = r["batched_sharded"][n]
            shards = len(shard_ranges(n, r["cores"], WORLDS_PER_SPACE))
            lines.append(
                f"| batched env, N = {n}, {shards} processes | {rate:,.0f} env-steps/s | "
                f"{rate / single:.2f}x |"
            )
    checks = load_checks(r)
    low, high = min(r["batched_single"].values()), max(r["batched_single"].values())
    lines.append(
        f"| the single env in the rounds of those rows | {low:,.0f} to {high:,.0f} steps/s | "
        f"{checks['spread']:.2f}x apart: how the machine's load changed |"
    )
    p = r["batched_physics"]
    own_ms, own_share = own_work(r["batched"][p["envs"]], p["rate"], p["envs"])
    lines += [
        f"| batched physics alone, N = {p['envs']} | {p['rate']:,.0f} env-steps/s | "
        f"{p['rate'] / p['single']:.2f}x single (the ceiling) |",
        f"| the batched env's own work, N = {p['envs']}, one process | {own_ms:.2f} ms a step | "
        f"{own_share:.0%} of its step |",
    ]
    if "concurrent_physics" in r:
        c = r["concurrent_physics"]
        lines.append(
            f"| the same physics in {c['processes']} processes at once | "
            + " / ".join(f"{rate:,.0f}" for rate in c["together"])
            + f" env-steps/s | the slowest {checks['slowest']:.2f}x one alone "
            f"({c['alone']:,.0f}): how free the cores were; together "
            f"{sum(c['together']) / c['alone']:.2f}x one alone, {ceiling(p, c):.2f}x single |"
        )
        n = p["envs"]
        now = r["batched_sharded"].get(n, r["batched"][n])
        b = budget_at(BATCHED_TARGET, r["batched_single"][n], ceiling(p, c), now, n)
        lines.append(
            f"| a step of N = {n} at {b['ratio']:g}x the single env | {b['step_ms']:.3f} ms | "
            f"the physics alone in {c['processes']} processes at once {b['physics_ms']:.3f} ms: "
            f"{b['left_ms']:.3f} ms left for everything else, which takes {b['now_ms']:.3f} ms "
            "now |"
        )
        if "with_io" in p:
            least = least_step(b, p)
            lines.append(
                f"| the same physics with its commands and bulk read, {c['processes']} processes "
                f"at once | {least['least_ms']:.3f} ms | {least['io_factor']:.2f}x the physics "
                f"alone (one process, N = {n}): {least['over_ms']:+.3f} ms against the "
                f"target's step, at most {least['ratio']:.2f}x single with no tension check, "
                "observations, rewards or resets |"
            )
    t = r["training"]
    lines += [
        f"| MAPPO training, --envs {t['envs']}, loop | {t['loop']:,.0f} frames/s | "
        f"env {t['env_share']['loop']:.0%} of the time |",
        f"| MAPPO training, --envs {t['envs']}, batched, one process | "
        f"{t['batched_one_process']:,.0f} frames/s | {t['batched_one_process'] / t['loop']:.2f}x "
        f"loop; env {t['env_share']['batched_one_process']:.0%} |",
        f"| MAPPO training, --envs {t['envs']}, batched, {t['workers']} processes (default) | "
        f"{t['batched']:,.0f} frames/s | {t['batched'] / t['loop']:.2f}x loop (target >= 3); "
        f"env {t['env_share']['batched']:.0%}; at most {t['ratio_bound']:.2f}x with a free env |",
        f"| MAPPO training, --envs {t['envs']}, batched, {t['workers']} processes, "
        "--update-threads 1 (the same numbers) | "
        f"{t['batched_serial_update']:,.0f} frames/s | "
        f"{t['batched_serial_update'] / t['loop']:.2f}x loop |",
        f"| MAPPO training, --envs {t['envs']}, batched, one process, --torch-threads "
        f"{t['batched_torch_threads']['threads']} --update-threads 1 (not the default: other "
        "numbers) | "
        f"{t['batched_torch_threads']['rate']:,.0f} frames/s | "
        f"{t['batched_torch_threads']['rate'] / t['loop']:.2f}x the 1-thread loop |",
        f"| joint-immune controller | {r['immune_decisions']:,.0f} team decisions/s | |",
        f"| memory recall_batch, 1e6 probes | {r['recall']['recall_batch']:,.0f} probes/s | "
        f"{r['recall']['bare_matmul'] / r['recall']['recall_batch']:.2f}x the bare matmul's "
        "time (target <= 2) |",
        f"| bare matmul x @ W | {r['recall']['bare_matmul']:,.0f} probes/s | |",
    ]
    if r["mpe2_simple_spread"]:
        lines.append(
            f"| mpe2 simple_spread_v3 (one env) | {r['mpe2_simple_spread']:,.0f} steps/s | "
            f"single RodBearing {env / r['mpe2_simple_spread']:.2f}x |"
        )
    for n, rate in r["vmas_balance"].items():
        lines.append(
            f"| VMAS balance (CPU), N = {n} | {rate:,.0f} env-steps/s | batched "
            f"RodBearing {r['batched'][n] / rate:.2f}x |"
        )
    if "floor_end" in r:
        lines.append(
            f"| floor again, at the end of the run | {r['floor_end']:,.0f} steps/s | "
            f"{r['floor_end'] / r['floor']:.2f}x the first: how the machine's load changed |"
        )
    verdict = _load_verdict(checks)
    lines.append(f"| the machine's load, by the rules for a reported run | | {verdict} |")
    lines += ["", "![env-steps/s against N](batched.png)", "", *_report_limits(r)]
    return "\n".join(lines)


def _report_limits(r: dict[str, Any]) -> list[str]:
    """REPORT.md's "What this does not show", from the run's own figures."""
    t = r["training"]
    lines = [
        "## What this does not show",
        "",
        f"- **Other machines, other runs.** One run on one {r['cores']}-core machine (the CPU "
        f"above), each rate the best of {r['repeats']} rounds of {r['steps']} env steps "
        f"(except: {_round_sizes(r)}): another machine, or this one under another load, "
        "gives other absolute rates; the ratios move less, most of them from rates measured "
        "in the same rounds (mpe2's, VMAS's and the concurrent physics' against the single "
        "env's rate of earlier rounds).",
        "- **Every load.** *Kept* says "
        + ("the processes at once got the cores and " if "concurrent_physics" in r else "")
        + "the single env's rate held still over the batched rows' rounds; a load that slows "
        "the whole run alike passes and shows only in the absolute rates.",
        f"- **Learning, or longer runs.** The training rows time the first {t['frames']:,} "
        f"frames (to whole iterations) of MAPPO runs from scratch in the default world, "
        f"`--envs {t['envs']}`: their frames/s, not what they learn (`aimem bench learning`), "
        "and not a longer run's rate.",
    ]
    others = [name for name, key in REFERENCES if r.get(key)]
    if others:
        lines.append(
            f"- **Other tasks.** {' and '.join(others)} "
            + ("is another world" if len(others) == 1 else "are other worlds")
            + " with other physics: the rows compare the cost of a step, not of a task"
            + ("; VMAS ran on the CPU, and on a GPU is not measured." if r["vmas_balance"] else ".")
        )
    return lines + [""]


# The reference envs of REPORT.md: their names and bench.json keys.
REFERENCES = (("mpe2's simple_spread", "mpe2_simple_spread"), ("VMAS's balance", "vmas_balance"))


# ------------------------------------------------------------------ learning
def _training_facts(run: Path) -> tuple[str, int, float]:
    """``(vector, seed, frames/s)`` of an ``aimem train`` run folder; a folder that is not
    one, or whose config.json or summary.json lacks them, raises naming the file."""
    from experiments.common import read_json

    config_path, summary_path = run / "config.json", run / "summary.json"
    if not config_path.is_file():
        raise FileNotFoundError(f"{run}: no config.json (not an aimem train run folder)")
    config = read_json(config_path)
    if not isinstance(config, dict) or config.get("kind") != "training":
        found = config.get("kind") if isinstance(config, dict) else None
        raise ValueError(
            f"{config_path}: a run of kind {found!r}; expected an aimem train run's config "
            "(kind 'training')"
        )
    args = config.get("args")
    if not isinstance(args, dict) or not isinstance(args.get("seed"), int):
        raise ValueError(f"{config_path}: expected args with an integer seed")
    summary = read_json(summary_path)
    frames_per_s = summary.get("frames_per_s") if isinstance(summary, dict) else None
    if not isinstance(frames_per_s, int | float) or isinstance(frames_per_s, bool):
        raise ValueError(f"{summary_path}: expected a number frames_per_s")
    return str(args.get("vector", "loop")), args["seed"], float(frames_per_s)


def learning_table(runs: list[Path], points: int = 8) -> dict[str, Any]:
    """Success of ``--vector loop`` and ``batched`` training runs at the same frame counts.

    At each of ``points`` frame counts (equal shares of the shortest run), the training
    episodes that ended in the last eighth of the frames before it, pooled over each path's
    seeds, with a 95% Clopper-Pearson interval; and each path's mean frames/s.
    """
    from scipy.stats import binomtest

    from experiments.train import read_curve_csv

    paths: dict[str, list[tuple[int, list[dict[str, Any]], float]]] = {}
    for run in runs:
        vector, seed, frames_per_s = _training_facts(run)
        curve = read_curve_csv(run / "curve.csv")
        paths.setdefault(vector, []).append((seed, curve, frames_per_s))
    if set(paths) != {"loop", "batched"}:
        raise ValueError(
            f"bench learning: expected runs of both --vector loop and batched, got {sorted(paths)}"
        )
    budget = min(curve[-1]["env_steps"] for runs_ in paths.values() for _, curve, _ in runs_)
    window = budget / (2 * points)
    table: dict[str, Any] = {"frames": [], "window": window}
    for vector, runs_ in paths.items():
        table[vector] = {
            "seeds": sorted(s for s, _, _ in runs_),
            "frames_per_s": float(np.mean([f for *_, f in runs_])),
            "success": [],
        }
    for k in range(1, points + 1):
        frames = budget * k / points
        table["frames"].append(frames)
        for vector, runs_ in paths.items():
            wins = total = 0.0
            for _, curve, _ in runs_:
                for row in curve:
                    if frames - window < row["env_steps"] <= frames and row["episodes"] > 0:
                        total += row["episodes"]
                        wins += row["episodes"] * row["success_rate"]
            wins, total = round(wins), round(total)
            low, high = (
                binomtest(wins, total).proportion_ci(method="exact")
                if total
                else (math.nan, math.nan)
            )
            table[vector]["success"].append(
                {
                    "episodes": total,
                    "rate": wins / total if total else math.nan,
                    "low": float(low),
                    "high": float(high),
                }
            )
    return table


def learning_report(table: dict[str, Any]) -> str:
    """LEARNING.md from :func:`learning_table`'s table, or from the learning.json it wrote."""
    lines = [
        "# Training on the two vector envs",
        "",
        "`aimem bench learning RUN...`: `aimem train` runs that differ only in `--vector`; at each",
        "frame count, the success of the training episodes that ended in the "
        f"{table['window']:,.0f} frames before it, pooled over seeds, with a 95% Clopper-Pearson",
        "interval.",
        "",
        f"| frames | loop (seeds {table['loop']['seeds']}) "
        f"| batched (seeds {table['batched']['seeds']}) |",
        "| --- | --- | --- |",
    ]
    for k, frames in enumerate(table["frames"]):
        cells = []
        for vector in ("loop", "batched"):
            cell = table[vector]["success"][k]
            if not cell["episodes"]:  # no rate (NaN, null in learning.json)
                cells.append("n/a of 0")
                continue
            cells.append(
                f"{cell['rate']:.1%} [{cell['low']:.1%}, {cell['high']:.1%}] of {cell['episodes']}"
            )
        lines.append(f"| {frames:,.0f} | {cells[0]} | {cells[1]} |")
    loop, fast = table["loop"]["frames_per_s"], table["batched"]["frames_per_s"]
    lines += [
        f"| frames/s (mean over seeds) | {loop:,.0f} | {fast:,.0f} ({fast / loop:.2f}x) |",
        "",
        *_learning_limits(table),
    ]
    return "\n".join(lines)


def _learning_limits(table: dict[str, Any]) -> list[str]:
    """LEARNING.md's "What this does not show", from the table's own figures."""
    loop, fast = table["loop"], table["batched"]
    if loop["seeds"] == fast["seeds"]:
        seeds = f"{len(loop['seeds'])} seeds a path ({loop['seeds']})"
    else:
        seeds = f"{len(loop['seeds'])} seeds on the loop path, {len(fast['seeds'])} batched"
    apart = max(
        abs(a["episodes"] - b["episodes"])
        for a, b in zip(loop["success"], fast["success"], strict=True)
    )
    top = len(table["frames"])
    while top and all(path["success"][top - 1]["rate"] == 1.0 for path in (loop, fast)):
        top -= 1
    lines = [
        "## What this does not show",
        "",
        f"- **More seeds, other budgets.** {seeds}, one run each, to {table['frames'][-1]:,.0f} "
        "frames: whether the paths learn alike at longer budgets, in other worlds or with "
        "other settings (the runs' config.json, not kept here) is not measured.",
        "- **A held-out test.** The rates are of the training episodes themselves (the actions "
        "the runs sampled while learning), pooled over seeds, not of a greedy evaluation on "
        "held-out starts.",
        f"- **The same runs.** The paths' episode counts differ by up to {apart} at a frame "
        "count: they play other episodes, and like success rates do not make them the same "
        "runs."
        if apart
        else "- **The same runs.** The paths' episode counts agree at every frame count; the "
        "table compares counts and rates, not trajectories.",
    ]
    if top < len(table["frames"]):
        lines.append(
            f"- **A difference at the top.** From {table['frames'][top]:,.0f} frames on both "
            "paths succeed in every episode: those rows cannot tell them apart."
        )
    lines += [
        "- **A speed comparison.** Each run's frames/s is its own, timed apart from the "
        "others and not in the same rounds, so the machine's load when each ran is in the "
        "ratio (`aimem bench env` times its training rows in interleaved rounds).",
        "",
    ]
    return lines


def learning_main(args: argparse.Namespace) -> int:
    from experiments.common import atomic_write_text, repeated, updated_folder, write_json

    twice = repeated(list(args.runs))
    if twice is not None:
        raise ValueError(f"bench learning: {twice} given twice; expected each run folder once")
    check_bench_out(args.out, BENCH_MARKERS)
    table = learning_table(list(args.runs))
    text = learning_report(table)
    print(text)
    if args.out is not None:
        with updated_folder(args.out) as folder:
            write_json(folder / "learning.json", table)
            atomic_write_text(folder / "LEARNING.md", text)
        print(f"wrote {args.out}/")
    return 0


@contextmanager
def _bench_json(where: Any) -> Iterator[None]:
    """A bench.json or learning.json that lacks what the renderers read raises one ValueError
    naming ``where`` (a file, or the files of a command), not a traceback."""
    try:
        yield
    except (KeyError, TypeError, IndexError, AttributeError, ZeroDivisionError) as error:
        raise ValueError(
            f"{where}: not what the bench writes ({type(error).__name__}: {error})"
        ) from error


def _check_numbers(data: Any, path: Path) -> Any:
    """``data`` (a bench.json or learning.json read from ``path``) if every value in it is a
    number or null, its ``cpu`` facts aside (the only strings and bools the bench writes);
    else a ValueError naming the file and the field (``batched.1``), not a format error of
    the renderer's."""

    def walk(where: list[str], value: Any) -> None:
        if isinstance(value, dict):
            for key, item in value.items():
                if not where and key == "cpu":
                    continue
                walk([*where, str(key)], item)
        elif isinstance(value, list):
            for index, item in enumerate(value):
                walk([*where, str(index)], item)
        elif value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            field = ".".join(where) or "(top level)"
            raise ValueError(f"{path}: {field}: expected a number, got {value!r}")

    walk([], data)
    return data


def _render(render: Callable[[Any], str], path: Path) -> str:
    """``render`` of the JSON file ``path`` (:func:`_check_numbers`' and :func:`_bench_json`'s
    errors)."""
    from experiments.common import read_json

    data = _check_numbers(read_json(path), path)
    with _bench_json(path):
        return render(data)


def report_main(args: argparse.Namespace) -> int:
    """``aimem bench report DIR``: DIR/REPORT.md again from DIR/bench.json, and
    DIR/LEARNING.md from DIR/learning.json where there is one; measures nothing."""
    from experiments.common import atomic_write_text, check_writable_folder, updated_folder

    if len(args.runs) != 1:
        raise ValueError(f"bench report: expected one folder (DIR), got {len(args.runs)}")
    folder = args.runs[0]
    if not (folder / "bench.json").is_file():
        raise FileNotFoundError(f"{folder}: no bench.json (not an `aimem bench env` folder)")
    check_writable_folder(folder, "bench report", staged=True)  # rewritten through a copy
    texts = {"REPORT.md": _render(report, folder / "bench.json")}
    if (folder / "learning.json").is_file():
        texts["LEARNING.md"] = _render(learning_report, folder / "learning.json")
    with updated_folder(folder) as staged:  # both rendered before either is written
        for name, text in texts.items():
            atomic_write_text(staged / name, text)
    print("wrote " + ", ".join(str(folder / name) for name in texts))
    return 0


def run_figures(r: dict[str, Any]) -> dict[str, tuple[float, str]]:
    """The figures of one bench run that its REPORT.md states, the README's speed prose
    quotes and :func:`ranges_report` sets side by side over runs: ``{label: (value,
    format)}``."""
    by_n = ("batched", "batched_sharded", "batched_single", "vmas_balance")
    r = {**r, **{key: _by_n(r[key]) for key in by_n}}
    p, t, n = r["batched_physics"], r["training"], r["batched_physics"]["envs"]
    single = r["batched_single"][n]
    own_ms, own_share = own_work(r["batched"][n], p["rate"], n)
    figures: dict[str, tuple[float, str]] = {
        "single env against its floor": (r["floor"] / r["env"], "{:.2f}x"),
        **(
            {"single env against its own physics alone": (r["env_physics"] / r["env"], "{:.2f}x")}
            if "env_physics" in r
            else {}
        ),
        f"batched env, N = {n}, one process": (r["batched"][n], "{:,.0f} env-steps/s"),
        f"batched env, N = {n}, one process, against the single env": (
            r["batched"][n] / single,
            "{:.2f}x",
        ),
        f"physics alone, N = {n}, against the single env": (p["rate"] / p["single"], "{:.2f}x"),
        f"the batched env's own work, N = {n}": (own_ms, "{:.2f} ms"),
        f"its share of the step, N = {n}": (100 * own_share, "{:.0f}%"),
    }
    if n in r["batched_sharded"]:
        sharded = r["batched_sharded"][n]
        figures[f"batched env, N = {n}, {r['cores']} processes"] = (
            sharded,
            "{:,.0f} env-steps/s",
        )
        figures["the same, against the single env"] = (sharded / single, "{:.2f}x")
        figures[f"{r['cores']} processes against one, N = {n}"] = (
            sharded / r["batched"][n],
            "{:.2f}x",
        )
    for big in sorted(r["batched_sharded"]):
        if big > n and big in r["batched"]:
            figures[f"{r['cores']} processes against one, N = {big}"] = (
                r["batched_sharded"][big] / r["batched"][big],
                "{:.2f}x",
            )
    if "concurrent_physics" in r:
        c = r["concurrent_physics"]
        figures["the slowest process at once against one alone"] = (
            min(c["together"]) / c["alone"],
            "{:.2f}x",
        )
        figures["the processes together against one alone"] = (
            sum(c["together"]) / c["alone"],
            "{:.2f}x",
        )
        figures["their physics together against the single env"] = (ceiling(p, c), "{:.2f}x")
        now = r["batched_sharded"].get(n, r["batched"][n])
        b = budget_at(BATCHED_TARGET, single, ceiling(p, c), now, n)
        figures[f"time left at {BATCHED_TARGET:g}x for all but the physics"] = (
            b["left_ms"],
            "{:.3f} ms",
        )
        figures["what all but the physics takes"] = (b["now_ms"], "{:.3f} ms")
        if "with_io" in p:
            least = least_step(b, p)
            figures["the physics with its commands and bulk read, against it alone"] = (
                least["io_factor"],
                "{:.2f}x",
            )
            figures["that step, all processes at once"] = (least["least_ms"], "{:.3f} ms")
            figures["over the target's step"] = (least["over_ms"], "{:.3f} ms")
            figures["at most, against the single env"] = (least["ratio"], "{:.2f}x")
    figures.update(
        {
            "MAPPO training, batched against loop": (t["batched"] / t["loop"], "{:.2f}x"),
            "the same, --update-threads 1, against loop": (
                t["batched_serial_update"] / t["loop"],
                "{:.2f}x",
            ),
            "two update threads against one": (
                t["batched"] / t["batched_serial_update"],
                "{:.2f}x",
            ),
            "the env's share of the batched run": (100 * t["env_share"]["batched"], "{:.0f}%"),
            "at most, with an env that cost nothing": (t["ratio_bound"], "{:.2f}x"),
            "--torch-threads 2 in one process against loop": (
                t["batched_torch_threads"]["rate"] / t["loop"],
                "{:.2f}x",
            ),
            "memory recall against the bare matmul (time)": (
                r["recall"]["bare_matmul"] / r["recall"]["recall_batch"],
                "{:.2f}x",
            ),
        }
    )
    figures["the single env's spread over the batched rows' rounds"] = (
        load_checks(r)["spread"],
        "{:.2f}x",
    )
    if "floor_end" in r:
        figures["the floor at the end against the first"] = (
            r["floor_end"] / r["floor"],
            "{:.2f}x",
        )
    return figures


def ranges_report(runs: list[tuple[str, dict[str, Any]]]) -> str:
    """RANGES.md: each figure of :func:`run_figures` from the lowest to the highest over the
    kept ``runs`` (``(name, bench.json)``); a run the load rules reject is listed, not used."""
    from experiments.common import counted

    kept = [(name, r) for name, r in runs if not load_checks(r)["failed"]]
    left = [name for name, r in runs if load_checks(r)["failed"]]
    if not kept:
        raise ValueError("bench ranges: every run breaks the load rules; none to report")
    figures = [run_figures(r) for _, r in kept]
    lines = [
        "# Benchmark ranges",
        "",
        f"`aimem bench ranges`: each figure of `aimem bench env`'s report, lowest to highest "
        f"over {counted(len(kept), 'run')} of it "
        f"({', '.join(f'`{name}`' for name, _ in kept)}), each "
        "kept by the load rules.",
        "",
    ]
    if left:
        lines += [f"Left out by the load rules: {', '.join(f'`{n}`' for n in left)}.", ""]
    lines += ["| figure | lowest | highest |", "| --- | --- | --- |"]
    # Every figure any kept run has, in report order (a run from before a figure existed
    # lacks it: the row then says over how many runs it is).
    labels = list(dict.fromkeys(label for f in figures for label in f))
    for label in labels:
        having = [f[label] for f in figures if label in f]
        values, shape = [value for value, _ in having], having[0][1]
        over = "" if len(having) == len(figures) else f" ({len(having)} of {len(figures)} runs)"
        lines.append(
            f"| {label}{over} | {shape.format(min(values))} | {shape.format(max(values))} |"
        )
    return "\n".join(lines + [""])


def ranges_main(args: argparse.Namespace) -> int:
    """``aimem bench ranges DIR... [--out DIR]``: the figures of several bench folders, each
    from its bench.json, lowest to highest (``RANGES.md`` in ``--out``); measures nothing."""
    from experiments.common import atomic_write_text, read_json, repeated

    if len(args.runs) < 2:
        raise ValueError(f"bench ranges: expected two or more bench folders, got {len(args.runs)}")
    twice = repeated(list(args.runs))
    if twice is not None:
        raise ValueError(f"bench ranges: {twice} given twice; expected each folder once")
    runs = []
    for folder in args.runs:
        path = folder / "bench.json"
        if not path.is_file():
            raise FileNotFoundError(f"{folder}: no bench.json (not an `aimem bench env` folder)")
        runs.append((str(folder), _check_numbers(read_json(path), path)))
    with _bench_json(f"bench ranges: one of {', '.join(str(f) for f in args.runs)}"):
        text = ranges_report(runs)
    print(text)
    if args.out is not None:
        check_bench_out(args.out, BENCH_MARKERS)
        atomic_write_text(args.out / "RANGES.md", text)
        print(f"wrote {args.out}/RANGES.md")
    return 0


def soak_main(args: argparse.Namespace) -> int:
    from experiments import soak

    check_bench_out(args.out, SOAK_MARKERS)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    return soak.main(args.steps, args.seed, args.out)


def equivalence_main(args: argparse.Namespace) -> int:
    from experiments import equivalence

    check_bench_out(args.out, EQUIVALENCE_MARKERS)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    return equivalence.main(args.seed, args.out)


# Each bench target: ``aimem bench TARGET`` runs ``BENCHES[TARGET](args)``.
BENCHES: dict[str, Callable[[argparse.Namespace], int]] = {
    "env": env_main,
    "learning": learning_main,
    "soak": soak_main,
    "equivalence": equivalence_main,
    "report": report_main,
    "ranges": ranges_main,
}


def check_flags(args: argparse.Namespace) -> None:
    """Refuse, before anything runs, a flag the target does not use (given, or set to other
    than its default) and a count out of its range, one line naming the flag."""
    from experiments import soak
    from experiments.common import flag_of

    target = args.target
    uses = USES[target]
    given = getattr(args, "given", set())
    for name, default in DEFAULTS.items():
        value = getattr(args, name)
        if name not in uses and (name in given or value != default):
            takes = ", ".join(flag_of(n) for n in uses) or "no flags: it writes into its DIR"
            raise ValueError(
                f"{flag_of(name)} {value}: not used by bench {target} (it takes {takes}); "
                "expected it left out"
            )

    def count(name: str, value: int, high: int, low: int = 1) -> None:
        if not low <= value <= high:
            raise ValueError(
                f"{flag_of(name)}: expected an integer in [{low}, {high}], got {value}"
            )

    if "steps" in uses:
        count("steps", args.steps, soak.MAX_STEPS if target == "soak" else MAX_STEPS)
    if "seed" in uses:
        count("seed", args.seed, soak.MAX_SEED, low=0)
    if "repeats" in uses:
        count("repeats", args.repeats, MAX_REPEATS)
    if "train_frames" in uses and args.train_frames is not None:
        count("train_frames", args.train_frames, MAX_TRAIN_FRAMES)
    if "train_envs" in uses:
        from controllers.baselines.ppo import MAX_NUM_ENVS, MAX_ROLLOUT_FRAMES

        most = min(MAX_NUM_ENVS, MAX_ROLLOUT_FRAMES // TRAIN_NUM_STEPS)
        count("train_envs", args.train_envs, most)
        frames = args.train_frames if args.train_frames is not None else 2 * args.steps
        # The trainer's own checks, as the training rows will meet them.
        training_args(frames, args.train_envs, "batched", args.seed)
    if target in ("env", "soak", "equivalence") and args.runs:
        raise ValueError(
            f"bench {target}: takes no folders, got {args.runs[0]}; expected --out DIR "
            "for its results"
        )


def main(args: argparse.Namespace) -> int:
    check_flags(args)
    return BENCHES[args.target](args)
