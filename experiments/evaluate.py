"""``aimem evaluate``: one harness for every controller, on one seeded list of start states.

Every controller is driven through the same loop (:func:`experiments.common.run_episode`):
``reset()`` at each episode start, ``controller(observations, infos) -> actions`` each step and,
where it has one, ``observe(actions, rewards, infos)`` after it. A controller is built once per
evaluation and plays the episodes in order, so the immune controllers are evaluated as they
are used: episode 0 is their *primary* response (they learn), episodes 1.. are *secondary*
responses with the memory carried over. The others have no memory; the order does not matter
to them.

Episodes: ``--seed S`` and ``--episodes K`` fix K env reset seeds
(:func:`episode_seeds`); with the default scenario (``start="cardinal"``) each reset seed
draws one of the N/E/S/W starts. Every controller evaluated with the same S, K and scenario
sees the same starts in the same order.

Per episode: success, steps, steps to target (steps of a successful episode), path length of
the rod's centre, path efficiency, rod drops, hazard entries, distance increases, return and
the memory's size after the episode (controllers with a memory). The summary's figures are
the run's scores as :mod:`experiments.aggregate` defines them, so ``aimem compare`` on this
folder gives the same numbers.
**Path efficiency** is the oracle's steps on the same start over this controller's steps for a
successful episode, 0 for a failed one (success-weighted, as SPL is): the oracle scores 1.0.

**Frozen** (``--frozen N``, online learners only): after its episodes, the learner plays
``N`` more from the held-out starts a training run of the same seed is evaluated on
(:func:`experiments.learning.heldout_seeds`), each from a copy of the state its learning
left, learning nothing: a fixed policy, as a trained policy's checkpoint is. Q-learning
plays greedily from its table (``epsilon`` 0, no update); an immune controller reinforces no
stimulation and memorises nothing (its memory recalls, primes and is left as it was, its
network's dynamics run on the stimulations it holds). They are scored like a trained
policy's final checkpoint (``frozen.csv``, ``summary.json``'s ``frozen``) and are not
counted as learning steps. The same ``N`` starts are then played once more, each from its own
copy of that state, *learning on* as in its episodes (``heldout_learning.csv``,
``summary.json``'s ``heldout_learning``): the frozen success against it is what freezing
changes, and it against the last learning episodes' success is what the starts change.

Writes to ``--out``: ``config.json``, ``episodes.csv``, ``summary.json``, ``distances.png`` (D
per step of every episode), ``REPORT.md``, with ``--frozen``, ``frozen.csv`` and
``heldout_learning.csv``, and with ``--trace`` (immune controllers), ``trace.csv`` (every
B-cell decision of every episode: :mod:`experiments.decisions`), its summary in
``summary.json``'s ``trace`` and ``REPORT.md``, and ``trace.png`` (the first episode that never
left its start, else the last episode).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import itertools
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from aimem_marl.config import RodBearingConfig
from aimem_marl.rod_bearing import START_NAMES, RodBearingEnv
from controllers import REGISTRY, controller_names, finisher, observer
from controllers import make_controller as registry_make
from experiments.aggregate import run_scores
from experiments.common import (
    add_immune_argument,
    add_overwrite_argument,
    atomic_write_text,
    check_label,
    check_seed,
    file_sha256,
    immune_config,
    or_na,
    parse_overrides,
    read_csv_rows,
    run_episode,
    save_figure,
    staged_run_folder,
    write_csv,
    write_json,
)
from experiments.decisions import DecisionTrace, plot_trace, trace_report

HELP = (
    "Evaluate a controller (random, oracle, immune, IPPO, MAPPO, BenchMARL) on seeded start states."
)

CONTROLLERS: tuple[str, ...] = controller_names()
IMMUNE: tuple[str, ...] = controller_names("immune")
LEARNERS: tuple[str, ...] = tuple(
    n for n in controller_names("learner") if "checkpoint" in REGISTRY[n].options
)
# The name of the held-out episodes played learning on: their rows' phase, their file's stem
# and their key in summary.json.
HELDOUT_LEARNING = "heldout_learning"
# An episode that runs out of time with its rod centre's path under this (m) never left its
# start (a joint forward or backward step moves the centre by about drive_speed * control_dt
# = 0.1 m): is_still.
STILL_PATH = 0.01
# What is_still means, for the reports that count such episodes.
STILL_MEANING = (
    f"ran out of time with the rod centre's path under {STILL_PATH * 100:g} cm (no success, "
    "no drop, no hazard: the rod ended where it started, turned about its centre at most)"
)
EPISODE_FIELDS: tuple[str, ...] = (
    "episode",
    "phase",
    "episode_seed",
    "start",
    "success",
    "steps",
    "steps_to_target",
    "oracle_steps",
    "path_efficiency",
    "path_length",
    "rod_dropped",
    "hazard",
    "distance_increases",
    "final_distance",
    "episode_return",
    "memory_size",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", required=True, choices=CONTROLLERS)
    parser.add_argument(
        "--checkpoint",
        type=Path,
        help="IPPO/MAPPO: a checkpoint (.pt) or a training run folder (uses checkpoints/final.pt); "
        "benchmarl: an `aimem train --trainer benchmarl` run folder",
    )
    parser.add_argument("--episodes", type=int, default=20, help="episodes (primary + secondary)")
    parser.add_argument(
        "--frozen",
        type=int,
        default=0,
        metavar="N",
        help="online learners: then N episodes from the held-out starts, each from what the "
        "learning left, learning nothing (a fixed policy), in frozen.csv; and the same N "
        "starts each from its own copy, learning on, in heldout_learning.csv",
    )
    parser.add_argument(
        "--trace",
        action="store_true",
        help="immune controllers: every B-cell decision of every episode, with its "
        "stimulations and concentrations, in trace.csv (summary in REPORT.md, one episode "
        "drawn in trace.png); the episodes are the same as without",
    )
    parser.add_argument("--seed", type=int, default=0, help="seeds the start states and controller")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a RodBearingConfig field to change from the default scenario (repeatable)",
    )
    add_immune_argument(parser)
    parser.add_argument(
        "--stochastic", action="store_true", help="IPPO/MAPPO: sample actions, not the mode"
    )
    parser.add_argument(
        "--label", help="the name `aimem compare` shows (default: the controller's name)"
    )
    add_overwrite_argument(parser)


# ------------------------------------------------------------------- episodes
def episode_seeds(seed: int, episodes: int) -> list[int]:
    """The env reset seeds of an evaluation: a function of ``seed`` alone, prefix-stable."""
    if episodes < 1:
        raise ValueError(f"episodes: expected an integer >= 1, got {episodes!r}")
    return [int(s) for s in np.random.SeedSequence([seed, 2024]).generate_state(episodes)]


def parse_env_overrides(items: list[str]) -> dict[str, Any]:
    """``["max_cycles=200", "start=N"]`` -> ``{"max_cycles": 200, "start": "N"}`` (JSON values)."""
    return parse_overrides(items, "--env")


# ---------------------------------------------------------------- controllers
def resolve_checkpoint(path: Path) -> Path:
    """A ``.pt`` file as given, or a training run folder's ``checkpoints/final.pt`` (a
    ``--trainer benchmarl`` run's: ``checkpoints/policy.pt``)."""
    from controllers.baselines.benchmarl import POLICY_FILE, run_folder

    path = Path(path)
    folder = path if path.is_dir() else None
    if folder is not None:
        path = folder / (POLICY_FILE if run_folder(folder) else Path("checkpoints") / "final.pt")
    if not path.is_file():
        where = ""
        if folder is not None:
            config = "its config.json does not name the benchmarl trainer"
            if not (folder / "config.json").is_file():
                config = "has no config.json"
            where = f" ({folder} is no `aimem train` run with it, and {config})"
        raise FileNotFoundError(f"checkpoint not found: {path}{where}")
    return path


def learner_config(checkpoint: Path) -> RodBearingConfig:
    """The world a checkpoint was trained for (after any curriculum)."""
    from controllers.baselines.benchmarl import run_args, run_folder
    from controllers.baselines.ppo import load_checkpoint

    folder = run_folder(checkpoint)
    if folder is not None:
        return run_args(folder).env_config()
    args, _, _ = load_checkpoint(checkpoint)
    return args.env_config()


def make_controller(
    name: str,
    env: RodBearingEnv,
    seed: int,
    checkpoint: Path | None = None,
    stochastic: bool = False,
    immune: Any = None,
) -> Any:
    """Build controller ``name`` for ``env`` through the registry (:mod:`controllers`)."""
    if name not in REGISTRY:
        raise ValueError(f"controller: expected one of {CONTROLLERS}, got {name!r}")
    options: dict[str, Any] = {}
    if name in LEARNERS:
        if checkpoint is None:
            raise ValueError(
                f"--controller {name}: needs --checkpoint (a .pt file or a run folder)"
            )
        options = {"checkpoint": resolve_checkpoint(checkpoint)}
        if "stochastic" in REGISTRY[name].options:
            options["stochastic"] = stochastic
    return registry_make(name, env, seed=seed, immune=immune, **options)


# ------------------------------------------------------------------ the loop
# The oracle's steps per (scenario, episode seed): deterministic, so computed once a process.
_ORACLE_STEPS: dict[tuple[RodBearingConfig, int], int | None] = {}


def oracle_steps(config: RodBearingConfig, seeds: list[int]) -> list[int | None]:
    """The oracle's steps to the target from each start (None where it fails)."""
    from controllers.reference import OracleController

    env = RodBearingEnv(config=config)
    oracle = OracleController(env)
    for seed in seeds:
        if (config, seed) not in _ORACLE_STEPS:
            oracle.reset()
            result, _ = run_episode(env, oracle, seed=seed)
            _ORACLE_STEPS[config, seed] = result.steps if result.success else None
    return [_ORACLE_STEPS[config, seed] for seed in seeds]


def is_still(row: dict[str, Any]) -> bool:
    """An episode row that ran out of time without moving the rod: no success, no drop, no
    hazard, and a rod-centre path shorter than :data:`STILL_PATH`."""
    ended = row["success"] or row["rod_dropped"] or row["hazard"]
    return not ended and row["path_length"] < STILL_PATH


def still_counts(rows: list[dict[str, Any]]) -> list[int]:
    """``[still, failed, episodes]`` of episode ``rows``: how many never left their start
    (:func:`is_still`), how many failed (no success), and how many there are."""
    return [sum(map(is_still, rows)), sum(not row["success"] for row in rows), len(rows)]


def memory_size(controller: Any) -> int | None:
    """Associations the controller's memory holds now (None for a controller without one)."""
    size = getattr(controller, "memory_size", None)
    return int(size()) if callable(size) else None


def evaluate(
    controller: Any,
    config: RodBearingConfig,
    seeds: list[int],
    progress: bool = False,
    desc: str = "evaluate",
    trace: DecisionTrace | None = None,
) -> tuple[list[dict[str, Any]], list[list[float]]]:
    """Play ``controller`` on the episodes of ``seeds`` in order; ``(rows, distance traces)``.
    ``trace``: its decisions are recorded there (:mod:`experiments.decisions`)."""
    phases = ["primary" if index == 0 else "secondary" for index in range(len(seeds))]
    return _play(itertools.repeat(controller), config, seeds, phases, progress, desc, trace)


def frozen_copy(controller: Any) -> Any:
    """A copy of an online learner as its learning left it that learns nothing: its own
    ``frozen()`` (Q-learning: greedy, its table fixed; the immune controllers: nothing
    reinforced or memorised)."""
    frozen = getattr(controller, "frozen", None)
    if not callable(frozen):
        raise ValueError(f"{type(controller).__name__}: has no frozen() (learns nothing online?)")
    return frozen()


def evaluate_frozen(
    controller: Any,
    config: RodBearingConfig,
    seeds: list[int],
    progress: bool = False,
    desc: str = "frozen",
    trace: DecisionTrace | None = None,
) -> list[dict[str, Any]]:
    """Play each episode of ``seeds`` from a fresh copy of :func:`frozen_copy` of
    ``controller`` (which is left as it is): nothing one episode learns reaches another."""
    return _play_copies(frozen_copy(controller), config, seeds, "frozen", progress, desc, trace)


def evaluate_learning_copies(
    controller: Any,
    config: RodBearingConfig,
    seeds: list[int],
    progress: bool = False,
    desc: str = "held-out, learning",
    trace: DecisionTrace | None = None,
) -> list[dict[str, Any]]:
    """Play each episode of ``seeds`` from its own copy of ``controller`` as it is (which is
    left so), learning on: what :func:`evaluate_frozen`'s episodes give when the learner
    goes on learning within each, and nothing one episode learns reaches another."""
    return _play_copies(controller, config, seeds, HELDOUT_LEARNING, progress, desc, trace)


def _play_copies(
    controller: Any,
    config: RodBearingConfig,
    seeds: list[int],
    phase: str,
    progress: bool,
    desc: str,
    trace: DecisionTrace | None,
) -> list[dict[str, Any]]:
    """Each episode of ``seeds`` (phase ``phase``) from its own deep copy of ``controller``,
    which is left as it is."""
    players = (copy.deepcopy(controller) for _ in seeds)
    return _play(players, config, seeds, [phase] * len(seeds), progress, desc, trace)[0]


def _play(
    players: Iterable[Any],
    config: RodBearingConfig,
    seeds: list[int],
    phases: list[str],
    progress: bool,
    desc: str,
    trace: DecisionTrace | None = None,
) -> tuple[list[dict[str, Any]], list[list[float]]]:
    """Episode ``i`` of ``seeds``, played by the ``i``-th of ``players`` (one controller
    repeated, or a fresh one each): its row (phase ``phases[i]``) and distance trace; its
    decisions recorded in ``trace``, where given."""
    env = RodBearingEnv(config=config)
    reference = oracle_steps(config, seeds)
    rows: list[dict[str, Any]] = []
    traces: list[list[float]] = []
    episodes = tqdm(seeds, desc=desc, unit="episode", disable=not progress)
    # players may be endless (itertools.repeat): the seeds bound the loop.
    for index, (seed, player) in enumerate(zip(episodes, players, strict=False)):
        if hasattr(player, "reset"):
            player.reset()
        if trace is not None:
            trace.attach(player, phases[index], index)
        row = None
        try:
            result, _ = run_episode(
                env, player, seed=seed, on_step=observer(player), on_end=finisher(player)
            )
            row = _episode_row(index, phases[index], seed, result, reference[index], player)
        finally:
            if trace is not None:
                trace.finish(player, row)
        rows.append(row)
        traces.append(result.distances)
    return rows, traces


def _episode_row(
    index: int, phase: str, seed: int, result: Any, best: int | None, controller: Any
) -> dict[str, Any]:
    efficiency = (best / result.steps if best is not None else math.nan) if result.success else 0.0
    return {
        "episode": index,
        "phase": phase,
        "episode_seed": seed,
        "start": result.start,
        "success": bool(result.success),
        "steps": result.steps,
        "steps_to_target": result.steps if result.success else None,
        "oracle_steps": best,
        "path_efficiency": efficiency,
        "path_length": result.path_length,
        "rod_dropped": bool(result.rod_dropped),
        "hazard": bool(result.hazard),
        "distance_increases": result.distance_increases,
        "final_distance": result.final_distance,
        "episode_return": result.episode_return,
        "memory_size": memory_size(controller),
    }


def frozen_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The frozen (or held-out, learning on) episodes' figures (:mod:`experiments.aggregate`'s
    run scores)."""
    scores = run_scores(rows)
    return {
        "episodes": len(rows),
        "success_rate": scores["success"],
        "steps_to_target": scores["steps_to_target"],
        "path_efficiency": scores["path_efficiency"],
        "rod_drop_rate": scores["rod_drops"],
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Figures of one evaluation, as :mod:`experiments.aggregate` defines a run's scores.

    ``rod_drops`` and ``hazard_entries`` are counts; ``primary_steps`` = env steps of episode 0.
    """
    scores = run_scores(rows)
    successes = [r for r in rows if r["success"]]
    path_lengths = [r["path_length"] for r in successes]
    return {
        "episodes": len(rows),
        "success_rate": scores["success"],
        "secondary_success_rate": run_scores(rows[1:])["success"] if len(rows) > 1 else None,
        "steps_to_target": scores["steps_to_target"],
        "path_efficiency": scores["path_efficiency"],
        "path_length": float(np.mean(path_lengths)) if path_lengths else None,
        "rod_drops": int(sum(r["rod_dropped"] for r in rows)),
        "rod_drop_rate": scores["rod_drops"],
        "hazard_entries": int(sum(r["hazard"] for r in rows)),
        "distance_increases": scores["distance_increases"],
        "secondary_monotone": scores["secondary_monotone"],
        "memory_episodes": scores["memory_episodes"],
        "episode_return": float(np.mean([r["episode_return"] for r in rows])),
        "primary_steps": int(rows[0]["steps"]),
    }


def sample_cost(name: str, rows: list[dict[str, Any]], checkpoint: Path | None) -> tuple[int, str]:
    """Env steps a controller spent learning, and what they are.

    Controllers that learn online (the immune controllers, Q-learning): the env steps of
    every episode of the evaluation, since they learn on each (the same count as
    ``aimem compare``'s learning steps; its sample cost to 90% success is in
    :mod:`experiments.learning`). IPPO/MAPPO: the env steps their checkpoint was trained
    for; a BenchMARL policy: those of its run (its ``summary.json``). Random and oracle learn
    nothing.
    """
    if name in REGISTRY and REGISTRY[name].learns_online:
        return int(sum(r["steps"] for r in rows)), "env steps of every episode (online learner)"
    if name in LEARNERS and checkpoint is not None:
        from controllers.baselines.benchmarl import run_env_steps, run_folder
        from controllers.baselines.ppo import load_checkpoint

        folder = run_folder(checkpoint)
        if folder is not None:
            return run_env_steps(folder), "training env steps of the run"
        return load_checkpoint(checkpoint)[2], "training env steps of the checkpoint"
    return 0, "none (scripted or random)"


# ------------------------------------------------------------------- outputs
def write_episodes_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    return write_csv(path, rows, EPISODE_FIELDS)


def _check_episode_row(
    path: Path, line: int, index: int, row: dict[str, Any], phase: str | None = None
) -> None:
    """Refuse a typed ``episodes.csv`` row that :func:`evaluate` could not have written (the
    ``index``-th row): its episode index, phase, start, and the figures derived from its
    steps and success (``phase``: a row of a file whose every row has it, ``frozen.csv``'s
    ``frozen`` or ``heldout_learning.csv``'s). A ValueError names the file, the line and the
    column."""

    def refuse(column: str, expected: str) -> None:
        raise ValueError(
            f"{path}: line {line}, column {column}: {row[column]!r}, expected {expected}"
        )

    if row["episode"] != index:
        refuse("episode", f"{index} (episodes 0, 1, 2, ... in order, each once)")
    if phase is not None:
        if row["phase"] != phase:
            refuse("phase", f"{phase!r} (every row of {path.name})")
    elif row["phase"] != ("primary" if index == 0 else "secondary"):
        refuse("phase", "'primary' for episode 0, 'secondary' for the others")
    if row["start"] not in START_NAMES:
        refuse("start", f"one of {list(START_NAMES)}")
    success, steps, best = row["success"], row["steps"], row["oracle_steps"]
    if row["steps_to_target"] != (steps if success else None):
        refuse("steps_to_target", "the steps of a success, empty for a failure")
    efficiency = row["path_efficiency"]
    if efficiency is None or math.isnan(efficiency):
        ok = success and best is None  # a success from a start the oracle does not solve
    elif not success:
        ok = efficiency == 0.0
    else:
        want = best / steps if best is not None and steps > 0 else math.nan
        ok = math.isfinite(want) and abs(efficiency - want) <= 1e-9 * max(1.0, want)
    if not ok:
        refuse(
            "path_efficiency",
            "oracle_steps / steps for a success (nan where the oracle fails), 0 for a failure",
        )


def read_episodes_csv(
    path: Path, expected: int | None = None, phase: str | None = None
) -> list[dict[str, Any]]:
    """Rows of an ``episodes.csv`` with their types back (empty cells: None).

    The header must be :data:`EPISODE_FIELDS` (``memory_size`` may be missing), every row
    whole and every cell of its column's type, and there must be ``expected`` rows (when
    given; at least one always); each row must be one :func:`evaluate` writes
    (:func:`_check_episode_row`: episodes ``0, 1, ...`` in order, phase ``primary`` then
    ``secondary``, a start of :data:`~aimem_marl.rod_bearing.START_NAMES`, path efficiency
    ``oracle_steps / steps`` or 0): anything else raises a ValueError naming the file, and
    the line. ``phase``: every row's phase is this one instead (``"frozen"`` for a
    ``frozen.csv``, :data:`HELDOUT_LEARNING` for a ``heldout_learning.csv``).
    """
    ints = {
        "episode",
        "episode_seed",
        "steps",
        "steps_to_target",
        "oracle_steps",
        "distance_increases",
        "memory_size",
    }
    bools = {"success", "rod_dropped", "hazard"}
    floats = {"path_efficiency", "path_length", "final_distance", "episode_return"}
    optional = {"steps_to_target", "oracle_steps", "path_efficiency", "memory_size"}
    rows = []
    # ``memory_size`` may be absent (folders written before it existed).
    required = tuple(f for f in EPISODE_FIELDS if f != "memory_size")
    for line, cells in read_csv_rows(path, required, exact=False):
        row: dict[str, Any] = {}
        for key, value in cells.items():
            try:
                if value == "" and key in optional:
                    row[key] = None
                elif key in ints:
                    row[key] = int(value)
                elif key in bools:
                    row[key] = {"True": True, "False": False}[value]
                elif key in floats:
                    row[key] = float(value)
                else:
                    row[key] = value
            except (KeyError, ValueError):
                raise ValueError(
                    f"{path}: line {line}, column {key}: {value!r} is not a valid value"
                ) from None
            # A success whose start the oracle cannot solve has no path efficiency: nan, as
            # evaluate writes it.
            undefined = key == "path_efficiency" and row[key] is not None and math.isnan(row[key])
            bad = (key in ints and row[key] is not None and row[key] < 0) or (
                key in floats - {"episode_return"}
                and row[key] is not None
                and not undefined
                and not (math.isfinite(row[key]) and row[key] >= 0)
            )
            if bad or (key == "episode_return" and not math.isfinite(row[key])):
                raise ValueError(
                    f"{path}: line {line}, column {key}: {value!r} is out of range "
                    "(counts and lengths are finite and >= 0)"
                )
        _check_episode_row(path, line, len(rows), row, phase)
        rows.append(row)
    if expected is not None and len(rows) != expected:
        raise ValueError(
            f"{path}: {len(rows)} episodes, but its config.json says {expected} (truncated?)"
        )
    return rows


def plot_distances(
    path: Path, traces: list[list[float]], rows: list[dict[str, Any]], title: str
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for trace, row in zip(traces, rows, strict=True):
        colour = "tab:red" if row["phase"] == "primary" else "tab:blue"
        ax.plot(trace, color=colour, alpha=0.9 if row["phase"] == "primary" else 0.35, lw=1)
    ax.set_xlabel("control step")
    ax.set_ylabel("D, rod centre to target (m)")
    ax.set_title(title + "  (red: episode 0 / primary)")
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def report(name: str, summary: dict[str, Any], config: dict[str, Any]) -> str:
    def fmt(value: Any) -> str:
        if value is None:
            return "n/a"
        return f"{value:.3f}" if isinstance(value, float) else str(value)

    lines = [
        f"# Evaluation: {name}",
        "",
        f"{summary['episodes']} episodes from seed {config['seed']} "
        f"(start `{config['env']['start']}`, max_cycles {config['env']['max_cycles']}, "
        f"{config['env']['action_type']} actions).",
        "",
        "| metric | value |",
        "| --- | --- |",
    ]
    for key, value in summary.items():
        if key not in ("frozen", HELDOUT_LEARNING, "trace"):
            lines.append(f"| {key} | {fmt(value)} |")
    frozen = summary.get("frozen")
    if frozen:
        lines += [
            "",
            f"Frozen (`frozen.csv`): {frozen['episodes']} episodes from the held-out starts of "
            "seed "
            f"{config['seed']}, each from what the learning left, learning nothing (a fixed "
            "policy).",
            "",
            "| metric | value |",
            "| --- | --- |",
        ]
        lines += [f"| {key} | {fmt(value)} |" for key, value in frozen.items()]
    heldout = summary.get(HELDOUT_LEARNING)
    if heldout:
        lines += [
            "",
            f"Held-out, learning on (`heldout_learning.csv`): the same {heldout['episodes']} "
            "starts, each from its own copy of what the learning left, learning as in its "
            "episodes: against the frozen figures, what freezing changes.",
            "",
            "| metric | value |",
            "| --- | --- |",
        ]
        lines += [f"| {key} | {fmt(value)} |" for key, value in heldout.items()]
    if summary.get("trace"):
        lines += trace_report(summary["trace"])
    online = REGISTRY[config["controller"]].learns_online
    lines += [
        "",
        "Path efficiency: oracle steps / steps on the same start, 0 for a failed episode.",
        (
            "Episode 0 is the primary response (the controller learns there and in every "
            "episode after it); "
            if online
            else "The controller learns nothing while it is evaluated; "
        )
        + "`sample_cost` is what the controller spent learning, in env steps "
        f"({summary['sample_cost_kind']}).",
        "",
        "![distance per step](distances.png)",
        "",
    ]
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    check_label(args.label)
    if not 1 <= args.episodes <= 1_000_000:
        raise ValueError(f"--episodes: expected an integer in [1, 1000000], got {args.episodes}")
    check_seed(args.seed)
    if not 0 <= args.frozen <= 1_000_000:
        raise ValueError(f"--frozen: expected an integer in [0, 1000000], got {args.frozen}")
    if args.frozen and not REGISTRY[args.controller].learns_online:
        online = ", ".join(n for n, spec in REGISTRY.items() if spec.learns_online)
        raise ValueError(
            f"--frozen: controller {args.controller!r} does not learn online (a trained "
            f"policy's final checkpoint is its frozen evaluation); online learners: {online}"
        )
    overrides = parse_env_overrides(args.env)
    if args.checkpoint is not None and args.controller not in LEARNERS:
        raise ValueError(
            f"--checkpoint: controller {args.controller!r} takes no checkpoint "
            f"(only {', '.join(LEARNERS)} do)"
        )
    if args.trace and args.controller not in IMMUNE:
        raise ValueError(
            f"--trace: controller {args.controller!r} has no B-cells to trace; immune "
            f"controllers: {', '.join(IMMUNE)}"
        )
    if args.stochastic and "stochastic" not in REGISTRY[args.controller].options:
        raise ValueError(f"--stochastic: controller {args.controller!r} has no stochastic mode")
    checkpoint = resolve_checkpoint(args.checkpoint) if args.checkpoint is not None else None
    if args.controller in LEARNERS and checkpoint is not None:
        # Evaluate in the default scenario, with the checkpoint's action type.
        overrides.setdefault("action_type", learner_config(checkpoint).action_type)
    try:
        config = RodBearingConfig.from_kwargs(**overrides)
    except ValueError as error:
        raise ValueError(f"--env: {error}") from error
    seeds = episode_seeds(args.seed, args.episodes)
    env = RodBearingEnv(config=config)
    label = args.label or args.controller
    immune = immune_config(args.immune) if args.immune else None
    if immune is not None and args.controller not in IMMUNE:
        raise ValueError(f"--immune: --controller {args.controller} is not an immune controller")
    controller = make_controller(
        args.controller, env, args.seed, checkpoint, args.stochastic, immune=immune
    )
    run_config = {
        "kind": "evaluation",
        "controller": args.controller,
        "label": label,
        "checkpoint": str(checkpoint) if checkpoint is not None else None,
        # A checkpoint's bytes: a policy retrained at the same path is another run.
        **({"checkpoint_sha256": file_sha256(checkpoint)} if checkpoint is not None else {}),
        "stochastic": bool(args.stochastic),
        "episodes": args.episodes,
        "seed": args.seed,
        "episode_seeds": seeds,
        "env": config.to_dict(),
        "immune_overrides": parse_overrides(args.immune, "--immune"),
        "immune": dataclasses.asdict(immune) if immune is not None else None,
    }
    if args.trace:
        run_config["trace"] = True
    if args.frozen:
        from experiments.learning import heldout_seeds

        run_config["frozen"] = args.frozen
        run_config["frozen_seeds"] = heldout_seeds(args.seed, args.frozen)
    out: Path = args.out
    # The folder is checked (and refused) before any episode runs, and appears whole.
    with (
        staged_run_folder(out, "evaluation", run_config, args.overwrite) as folder,
        DecisionTrace(folder / "trace.csv")
        if args.trace
        else contextlib.nullcontext() as decisions,
    ):
        rows, traces = evaluate(
            controller, config, seeds, progress=True, desc=label, trace=decisions
        )
        summary = summarise(rows)
        summary["sample_cost"], summary["sample_cost_kind"] = sample_cost(
            args.controller, rows, checkpoint
        )
        if args.frozen:
            frozen = evaluate_frozen(
                controller,
                config,
                run_config["frozen_seeds"],
                progress=True,
                desc="frozen",
                trace=decisions,
            )
            summary["frozen"] = frozen_summary(frozen)
            write_episodes_csv(folder / "frozen.csv", frozen)
            heldout = evaluate_learning_copies(
                controller, config, run_config["frozen_seeds"], progress=True, trace=decisions
            )
            summary[HELDOUT_LEARNING] = frozen_summary(heldout)
            write_episodes_csv(folder / f"{HELDOUT_LEARNING}.csv", heldout)
        if decisions is not None:
            summary["trace"] = decisions.summary()
        write_json(folder / "config.json", run_config)
        write_episodes_csv(folder / "episodes.csv", rows)
        write_json(
            folder / "summary.json", {"controller": args.controller, "seed": args.seed, **summary}
        )
        plot_distances(folder / "distances.png", traces, rows, label)
        if decisions is not None:
            # The first episode that never left its start, else the last one.
            plot_trace(folder / "trace.png", decisions.drawn, label)
        atomic_write_text(folder / "REPORT.md", report(label, summary, run_config))
    print(
        f"{label}: success {summary['success_rate']:.2%}, steps to target "
        f"{or_na(summary['steps_to_target'], '.1f')}, "
        f"path efficiency {or_na(summary['path_efficiency'], '.3f')}, "
        f"rod drops {summary['rod_drops']}, "
        f"sample cost {summary['sample_cost']} steps"
        + (
            f"; frozen, {args.frozen} held-out starts: success "
            f"{summary['frozen']['success_rate']:.2%} (learning on: "
            f"{summary[HELDOUT_LEARNING]['success_rate']:.2%})"
            if args.frozen
            else ""
        )
    )
    print(f"wrote {out}/")
    return 0
