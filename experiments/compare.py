"""``aimem compare RUN_DIR... --out DIR``: controllers side by side, with intervals over seeds.

Takes evaluation folders (``aimem evaluate``) and training folders (``aimem train``) in any
mix. Evaluations are grouped by controller, one folder per seed. For each controller:

* every figure of :mod:`experiments.aggregate` (the one definition ``evaluate``, ``sweep``
  and ``study`` share): the **pooled mean** over episodes (what ``aimem evaluate`` prints for
  a single folder) and the **interquartile mean over seeds with a 95% stratified bootstrap
  interval** (:mod:`experiments.stats`, rliable's method), one seed being one run. With one
  seed the intervals are degenerate and the report says so.

**Sample cost**, one measure for every learner (:mod:`experiments.learning`): the env steps
on which any learning happens, counted over all episodes, until success over a window of 20
episodes from seeded held-out starts first reaches 90%, and the area under success against
learning steps (AUC, linear and log axis, over one horizon for all). Online learners (the
immune controllers and Q-learning, which learn on every step they play) are measured on
their own evaluation episodes, all of which count; trained policies (IPPO, MAPPO, joint PPO)
on a greedy evaluation of every saved checkpoint on 20 held-out starts (cached as
``heldout.csv`` in the training folder, computed when absent). Both measures are IQMs over
seeds with 95% bootstrap intervals; a seed that never reaches 90% counts with its whole
budget, a lower bound (the table says how many seeds reached it).

The learning curves plot every learner on one axis: success against learning env steps (log),
the mean over seeds, with the 90% line.

Writes ``comparison.json``, ``comparison.csv``, ``sample_cost.csv``, ``intervals.png``,
``learning_curves.png`` and ``REPORT.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from controllers import REGISTRY
from experiments import learning
from experiments.aggregate import cell_figures
from experiments.common import (
    SEED_LIMIT,
    add_overwrite_argument,
    atomic_write_text,
    check_label,
    check_seed,
    check_workers,
    or_na,
    process_pool,
    read_json,
    repeated,
    save_figure,
    staged_run_folder,
    write_csv,
    write_json,
)
from experiments.stats import IntervalEstimate, interval_estimate, iqm, mean

MAX_HELDOUT_EPISODES = 10_000
"""The most ``--heldout-episodes`` (held-out episodes per checkpoint of a training run): far
above the :data:`experiments.learning.WINDOW` a success window needs, and small enough that
the evaluation it starts stays in memory and stops at once on SIGTERM."""

HELP = (
    "Compare controllers: IQM + 95% stratified bootstrap CIs, sample cost to 90% success "
    "and AUC for every learner, learning curves on one axis."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", type=Path, help="evaluation and/or training folders")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--reps", type=int, default=50_000, help="bootstrap replicates")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    parser.add_argument(
        "--heldout-episodes",
        type=int,
        default=learning.WINDOW,
        help="held-out episodes per checkpoint of a training run (cached in heldout.csv; "
        f"1 to {MAX_HELDOUT_EPISODES:,})",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes evaluating the training runs' checkpoints not yet in their "
        "heldout.csv, one run each at a time; the results do not depend on it",
    )
    add_overwrite_argument(parser)


# ------------------------------------------------------------------ loading
@dataclass
class Evaluation:
    controller: str
    """The label the table shows: ``--label`` of the evaluation, else the controller's name."""
    seed: int
    rows: list[dict[str, Any]]
    path: Path
    checkpoint: str | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    kind: str = ""
    """The controller's name in :data:`experiments.evaluate.CONTROLLERS`."""
    env: Any = None
    """The world the evaluation played (its ``config.json``'s ``env``)."""
    setting: Any = None
    """What played it: the world, the controller, the immune fields it set and whether it
    sampled (the runs of one row agree on all of it)."""
    frozen: list[dict[str, Any]] | None = None
    """Its ``frozen.csv`` rows (``aimem evaluate --frozen``), None where it has none."""
    heldout_learning: list[dict[str, Any]] | None = None
    """Its ``heldout_learning.csv`` rows (the frozen episodes' starts played learning on),
    None where it has none (no ``--frozen``, or a folder written before the file existed)."""


@dataclass
class Training:
    algo: str
    label: str
    seed: int
    curve: list[dict[str, Any]]
    path: Path
    summary: dict[str, Any] = field(default_factory=dict)


def _config_value(config: dict[str, Any], path: Path, *keys: str) -> Any:
    """``config[k0][k1]...``, or a ValueError naming the file and the missing key."""
    value: Any = config
    for depth, key in enumerate(keys):
        if not isinstance(value, dict) or key not in value:
            dotted = ".".join(keys[: depth + 1])
            raise ValueError(f"{path}: lacks {dotted!r}")
        value = value[key]
    return value


def _seed(config: dict[str, Any], path: Path, *keys: str) -> int:
    """``config[keys...]``: a seed or a count, an integer in [0, 2**63) (every command's
    seed range), else a ValueError naming the file and the field."""
    value = _config_value(config, path, *keys)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < SEED_LIMIT:
        raise ValueError(
            f"{path}: {'.'.join(keys)} is {value!r}, expected an integer in [0, 2**63)"
        )
    return value


def _text(config: dict[str, Any], path: Path, key: str, required: bool = True) -> str | None:
    """``config[key]`` as a string (None where optional and absent), else a ValueError."""
    value = config.get(key)
    if value is None and not required:
        return None
    if not isinstance(value, str) or not value:
        raise ValueError(f"{path}: {key} is {value!r}, expected a non-empty string")
    return value


def _label(config: dict[str, Any], path: Path) -> str | None:
    """``config["label"]`` (None where absent), refused where ``--label`` would be."""
    label = _text(config, path, "label", required=False)
    try:
        check_label(label)
    except ValueError:
        raise ValueError(
            f"{path}: label is {label!r}, expected a name without '|' or line breaks (as "
            "--label takes)"
        ) from None
    return label


def _number(value: Any) -> bool:
    """A finite real number (JSON's ``Infinity`` and ``NaN`` are not)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _check_evaluation_config(config: dict[str, Any], path: Path) -> None:
    """Refuse an evaluation's ``config.json`` whose fields compare reads are of the wrong
    type: ``env`` (an object of ``RodBearingConfig`` fields, valid together), ``stochastic``
    (a boolean), ``immune_overrides`` (an object), ``checkpoint`` (a path or null)."""
    from aimem_marl.config import RodBearingConfig

    env = config.get("env")
    if env is not None:  # absent: a folder that did not record its world
        if not isinstance(env, dict):
            raise ValueError(
                f"{path}: env is {env!r}, expected a JSON object (the world it played)"
            )
        # Fields this version does not know (a later version's) are left to the check that
        # the runs of one row agree.
        known = set(RodBearingConfig.__dataclass_fields__)
        try:
            RodBearingConfig.from_kwargs(**{k: v for k, v in env.items() if k in known})
        except (TypeError, ValueError) as error:
            raise ValueError(f"{path}: env: {error}") from None
    for key, types, expected in (
        ("stochastic", (bool,), "true or false"),
        ("immune_overrides", (dict,), "a JSON object"),
        ("checkpoint", (str,), "a path"),
        ("checkpoint_sha256", (str,), "a SHA-256 digest"),
    ):
        value = config.get(key)
        if value is not None and not isinstance(value, types):
            raise ValueError(f"{path}: {key} is {value!r}, expected {expected} or null")


def _summary(path: Path, numbers: tuple[str, ...] = (), rates: tuple[str, ...] = ()) -> dict:
    """A run's ``summary.json`` ({} where absent); the ``numbers`` compare reads must be
    numbers >= 0 and the ``rates`` (objects) hold a ``success_rate`` in [0, 1] or null."""
    if not path.exists():
        return {}
    summary = read_json(path)  # a folder there is refused, naming it
    if not isinstance(summary, dict):
        raise ValueError(f"{path}: expected a JSON object, got a {type(summary).__name__}")
    for key in numbers:
        value = summary.get(key)
        if value is not None and not (_number(value) and value >= 0):
            raise ValueError(f"{path}: {key} is {value!r}, expected a number >= 0")
    for key in rates:
        value = summary.get(key)
        if value is None:
            continue
        rate = value.get("success_rate") if isinstance(value, dict) else None
        if not isinstance(value, dict) or not (rate is None or (_number(rate) and 0 <= rate <= 1)):
            raise ValueError(
                f"{path}: {key} is {value!r}, expected an object with a success_rate in [0, 1]"
            )
    return summary


def load_runs(paths: list[Path]) -> tuple[list[Evaluation], list[Training]]:
    """Read every folder; a folder that is neither kind, or whose files are incomplete or
    malformed, raises naming the file."""
    from experiments.evaluate import HELDOUT_LEARNING, read_episodes_csv
    from experiments.train import read_curve_csv

    evaluations: list[Evaluation] = []
    trainings: list[Training] = []
    for path in paths:
        config_path = path / "config.json"
        if not path.exists():
            raise FileNotFoundError(
                f"{path}: does not exist (expected an evaluate or train run folder)"
            )
        if not config_path.is_file():
            raise FileNotFoundError(f"{path}: no config.json (not an evaluate or train run folder)")
        config = read_json(config_path)
        if not isinstance(config, dict):
            raise ValueError(
                f"{config_path}: expected a JSON object, got a {type(config).__name__}"
            )
        kind = config.get("kind")
        if kind == "evaluation":
            _config_value(config, config_path, "controller")
            controller = _text(config, config_path, "controller")
            if controller not in REGISTRY:
                raise ValueError(
                    f"{config_path}: controller {controller!r} is not one of the registry's"
                )
            name = _label(config, config_path) or controller
            _check_evaluation_config(config, config_path)
            name += " (stochastic)" if config.get("stochastic") else ""
            episodes = _seed(config, config_path, "episodes")
            if episodes < 1:
                raise ValueError(f"{config_path}: episodes is {episodes}, expected >= 1")
            seed = _seed(config, config_path, "seed")
            if seed < 0:
                raise ValueError(f"{config_path}: seed is {seed}, expected >= 0")
            rows = read_episodes_csv(path / "episodes.csv", expected=episodes)
            frozen = heldout = None
            if config.get("frozen"):
                count = _seed(config, config_path, "frozen")
                frozen = read_episodes_csv(path / "frozen.csv", expected=count, phase="frozen")
                heldout_path = path / f"{HELDOUT_LEARNING}.csv"
                if heldout_path.exists():
                    heldout = read_episodes_csv(
                        heldout_path, expected=count, phase=HELDOUT_LEARNING
                    )
            evaluations.append(
                Evaluation(
                    name,
                    seed,
                    rows,
                    path,
                    config.get("checkpoint"),
                    _summary(path / "summary.json", numbers=("sample_cost",)),
                    controller,
                    config.get("env"),
                    # What a row's seeds must share. The immune fields the run set, not its
                    # full config, which also holds its version's defaults (later versions
                    # add fields).
                    {
                        "env": config.get("env"),
                        "controller": config.get("controller"),
                        "immune_overrides": config.get("immune_overrides") or {},
                        "stochastic": bool(config.get("stochastic")),
                    },
                    frozen,
                    heldout,
                )
            )
        elif kind == "training":
            if not (path / "summary.json").is_file():
                from controllers.baselines import TRAIN_STATE_FILE

                again = (
                    f"`aimem train --resume {path}` continues it"
                    if (path / TRAIN_STATE_FILE).is_file()
                    else "it saved no training state to resume: train it again with --overwrite"
                )
                raise ValueError(
                    f"{path}: an unfinished training run (no summary.json, which a run writes "
                    f"when it ends); expected a finished one ({again})"
                )
            _config_value(config, config_path, "algo")
            algo = _text(config, config_path, "algo")
            seed = _seed(config, config_path, "args", "seed")
            args = _config_value(config, config_path, "args")
            if not isinstance(args, dict):
                raise ValueError(f"{config_path}: args is {args!r}, expected a JSON object")
            _config_value(config, config_path, "args", "algo")
            _text(args, config_path, "algo")
            curve = read_curve_csv(path / "curve.csv")
            # A --label given to aimem train names the run; the default (the algorithm in
            # capitals) gives way to the algorithm and its options, as evaluations are named.
            label = _label(config, config_path)
            if not label or label == str(algo).upper():
                label = training_label(args)
            summary = _summary(
                path / "summary.json",
                numbers=("env_steps", "wall_time_s", "frames_per_s"),
                rates=("final_training", "greedy_evaluation"),
            )
            trainings.append(Training(algo, label, seed, curve, path, summary))
        else:
            raise ValueError(f"{config_path}: kind {kind!r} is neither 'evaluation' nor 'training'")
    return evaluations, trainings


def training_label(args: dict[str, Any]) -> str:
    """``mappo``, ``joint-ppo-antigen-J``, ``ippo-nocurriculum``, ...: the algorithm and its
    non-default options, as the evaluations of its checkpoints are labelled."""
    label = args["algo"]
    label += "-antigen" if args.get("antigen") else ""
    label += "-J" if args.get("reward", "env") == "objective" else ""
    label += "-product" if args.get("joint_action", "shared") == "product" else ""
    label += "" if args.get("curriculum_steps", 1) else "-nocurriculum"
    return label


def learns_online(kind: str) -> bool:
    """Whether controller ``kind`` learns on every step it plays (registry)."""
    spec = REGISTRY.get(kind)
    return bool(spec and spec.learns_online)


# ------------------------------------------------------------------- scores
def summarise_controller(
    name: str, runs: list[Evaluation], reps: int, seed: int, trainings: list[Training]
) -> dict[str, Any]:
    """One controller's figures over its evaluations (a run per seed, :mod:`.aggregate`)."""
    figures = cell_figures([run.rows for run in runs], reps=reps, seed=seed)
    kind = runs[0].kind or name
    if len({run.kind for run in runs}) > 1:
        raise ValueError(f"{name}: evaluations of different controllers share one label")
    if learns_online(kind):
        budgets = [float(sum(r["steps"] for r in run.rows)) for run in runs]
        cost = float(np.mean(budgets))
        cost_kind = "env steps of every episode (it learns on each; mean over seeds)"
    elif REGISTRY.get(kind) is not None and REGISTRY[kind].kind == "learner":
        # The checkpoint's own count (evaluate's summary), else the training run's curve.
        budgets = [
            float(run.summary["sample_cost"])
            for run in runs
            if run.summary.get("sample_cost") is not None
        ] or _training_budgets(runs, trainings)
        cost = float(np.mean(budgets)) if budgets else None
        cost_kind = "training env steps" if budgets else "training env steps (unknown)"
    else:
        cost, cost_kind = 0.0, "none (scripted or random)"

    def pooled(measure: str) -> float | None:
        est = figures[measure].pooled
        return None if est is None else est.point

    return {
        "controller": name,
        "kind": kind,
        "seeds": sorted(run.seed for run in runs),
        "episodes": sum(len(run.rows) for run in runs),
        "figures": figures,
        "success": figures["success"].iqm,
        # The IQM over seeds drops the lowest and the highest quarter of seeds; the pooled
        # mean counts every episode once.
        "success_mean": figures["success"].pooled,
        "steps_to_target": figures["steps_to_target"].iqm,
        "steps_seeds": figures["steps_to_target"].runs,
        "path_efficiency": figures["path_efficiency"].iqm,
        "success_rate_pooled": pooled("success"),
        "steps_to_target_pooled": pooled("steps_to_target"),
        "path_efficiency_pooled": pooled("path_efficiency"),
        "rod_drops_per_episode": pooled("rod_drops"),
        "hazard_entries_per_episode": pooled("hazard"),
        "distance_increases_per_episode": pooled("distance_increases"),
        # The same per-episode means with their intervals over seeds.
        "rod_drops": figures["rod_drops"].pooled,
        "hazard_entries": figures["hazard"].pooled,
        "distance_increases": figures["distance_increases"].pooled,
        "degenerate": len(runs) < 2,
        "sample_cost": cost,
        "sample_cost_kind": cost_kind,
    }


def _training_budgets(runs: list[Evaluation], trainings: list[Training]) -> list[float]:
    """The env steps of the training runs whose checkpoints were evaluated."""
    budgets = []
    for run in runs:
        if run.checkpoint is None:
            continue
        checkpoint = Path(run.checkpoint).resolve()
        for training in trainings:
            if training.path.resolve() in checkpoint.parents and training.curve:
                budgets.append(float(training.curve[-1]["env_steps"]))
    return budgets


# -------------------------------------------------------------- sample cost
@dataclass
class Learner:
    """One learner's curves over seeds (:mod:`experiments.learning`)."""

    name: str
    source: str
    """``online`` (its own evaluation episodes) or ``trained`` (held-out checkpoints)."""
    curves: dict[int, learning.Curve]
    frozen: dict[int, float] | None = None
    """Per seed, success frozen on held-out starts: an online learner's ``frozen.csv`` (None
    unless every seed has one), a trained policy's final checkpoint."""
    frozen_outcomes: dict[str, int] | None = None
    """An online learner's frozen episodes over all its seeds, by how they ended
    (:func:`frozen_outcomes`); None for trained policies and where a seed has none."""
    heldout_learning: dict[int, float] | None = None
    """Per seed, an online learner's success on the frozen episodes' starts played learning
    on (``heldout_learning.csv``; None unless every seed has one)."""
    still: dict[str, list[int]] | None = None
    """An online learner's episodes that ran out of time without the rod moving
    (:func:`experiments.evaluate.still_counts`: ``[still, failed, episodes]``) over all its
    seeds, for its own episodes (``own``) and, where every seed has them,
    ``heldout_learning`` and ``frozen``; None for trained policies."""


def frozen_outcomes(rows: list[dict[str, Any]]) -> dict[str, int]:
    """How ``frozen.csv`` rows ended: ``episodes``, ``success``, ``rod_dropped`` (the rod
    dropped, no success), ``hazard`` (a hazard entered, neither) and ``timeout`` (the
    episode limit reached with none of them)."""
    success = sum(bool(r["success"]) for r in rows)
    dropped = sum(bool(r["rod_dropped"]) and not r["success"] for r in rows)
    hazard = sum(bool(r["hazard"]) and not (r["success"] or r["rod_dropped"]) for r in rows)
    return {
        "episodes": len(rows),
        "success": success,
        "rod_dropped": dropped,
        "hazard": hazard,
        "timeout": len(rows) - success - dropped - hazard,
    }


def _heldout_curve(job: tuple[Path, int]) -> None:
    """A pool worker's part of :func:`evaluate_checkpoints`: one training run's held-out
    curve into its cache, on one torch thread."""
    import torch

    torch.set_num_threads(1)
    learning.heldout_curve(*job)


def evaluate_checkpoints(
    trainings: list[Training], heldout_episodes: int, workers: int, progress: bool = False
) -> None:
    """Every training run's held-out curve computed into its ``heldout.csv`` (a cache that
    is current is read, not recomputed), ``workers`` runs at a time in their own processes.
    Each run's evaluations are seeded by the run alone, so the caches are the same for any
    ``workers``; :func:`learners` then reads them."""
    from tqdm import tqdm

    jobs = [(training.path, heldout_episodes) for training in trainings]
    with process_pool(workers) as pool:
        done = pool.map(_heldout_curve, jobs)
        for _ in tqdm(done, total=len(jobs), desc="held-out checkpoints", disable=not progress):
            pass


def learners(
    groups: dict[str, list[Evaluation]],
    trainings: list[Training],
    heldout_episodes: int = learning.WINDOW,
    progress: bool = False,
    workers: int = 1,
) -> list[Learner]:
    """Every learner's curves: online learners from their evaluations, trained policies from
    their training runs' held-out checkpoints (evaluated ``workers`` runs at a time where
    ``workers > 1``: :func:`evaluate_checkpoints`)."""
    from experiments.evaluate import HELDOUT_LEARNING, still_counts

    if workers > 1 and len(trainings) > 1:
        evaluate_checkpoints(trainings, heldout_episodes, workers, progress)

    out = []
    for name, runs in groups.items():
        if learns_online(runs[0].kind):
            curves = {run.seed: learning.online_curve(run.rows) for run in runs}
            frozen, outcomes, heldout = None, None, None
            ordered = sorted(runs, key=lambda run: run.seed)
            if all(run.frozen for run in runs):
                frozen = {
                    run.seed: float(np.mean([r["success"] for r in run.frozen or []]))
                    for run in ordered
                }
                outcomes = frozen_outcomes([r for run in runs for r in run.frozen or []])
            if all(run.heldout_learning for run in runs):
                heldout = {
                    run.seed: float(np.mean([r["success"] for r in run.heldout_learning or []]))
                    for run in ordered
                }
            phases = {"own": [r for run in runs for r in run.rows]}
            if heldout is not None:
                phases[HELDOUT_LEARNING] = [r for run in runs for r in run.heldout_learning or []]
            if frozen is not None:
                phases["frozen"] = [r for run in runs for r in run.frozen or []]
            still = {phase: still_counts(rows) for phase, rows in phases.items()}
            out.append(
                Learner(
                    name, "online", dict(sorted(curves.items())), frozen, outcomes, heldout, still
                )
            )
    by_label: dict[str, dict[int, learning.Curve]] = {}
    for training in trainings:
        points = learning.heldout_curve(training.path, heldout_episodes, progress=progress)
        budget = training.curve[-1]["env_steps"] if training.curve else 0.0
        by_label.setdefault(training.label, {})[training.seed] = learning.trained_curve(
            points, budget
        )
    for label, curves in sorted(by_label.items()):
        finals = {seed: float(curve.success[-1]) for seed, curve in sorted(curves.items())}
        out.append(Learner(label, "trained", dict(sorted(curves.items())), finals))
    return out


def sample_cost_rows(
    found: list[Learner], reps: int, seed: int, horizon: float | None = None
) -> tuple[list[dict[str, Any]], float]:
    """Per learner: sample cost to 90% and AUCs, IQM over seeds with 95% intervals."""
    if not found:
        return [], 0.0
    if horizon is None:
        horizon = max(c.budget for learner in found for c in learner.curves.values())
    rows = []
    for learner in found:
        curves = list(learner.curves.values())
        costs = [learning.sample_cost(c) for c in curves]
        values = np.array([c for c, _ in costs])
        reached = sum(ok for _, ok in costs)
        before = np.array([learning.steps_before_window(c) for c in curves])
        auc = np.array([learning.auc(c, horizon) for c in curves])
        auc_log = np.array([learning.auc(c, horizon, log=True) for c in curves])
        ceiling = np.array([learning.auc_ceiling(c, horizon, log=True) for c in curves])
        last = np.array([c.success[-1] for c in curves])
        frozen, heldout = (
            None
            if per_seed is None
            else interval_estimate(np.array(list(per_seed.values())), mean, reps=reps, seed=seed)
            for per_seed in (learner.frozen, learner.heldout_learning)
        )
        rows.append(
            {
                "controller": learner.name,
                "source": learner.source,
                "seeds": len(curves),
                "reached": reached,
                "sample_cost": interval_estimate(values, iqm, reps=reps, seed=seed),
                "sample_cost_median": float(np.median(values)),
                "before_window": interval_estimate(before, iqm, reps=reps, seed=seed),
                "sample_cost_per_seed": {
                    s: [c, ok] for s, (c, ok) in zip(learner.curves, costs, strict=True)
                },
                "auc": interval_estimate(auc, iqm, reps=reps, seed=seed),
                "auc_log": interval_estimate(auc_log, iqm, reps=reps, seed=seed),
                "auc_log_ceiling": float(iqm(ceiling)),
                "budget": float(np.mean([c.budget for c in curves])),
                "final_success": interval_estimate(last, mean, reps=reps, seed=seed),
                "frozen_success": frozen,
                "frozen_outcomes": learner.frozen_outcomes,
                "heldout_learning_success": heldout,
                "still_episodes": learner.still,
            }
        )
    return rows, float(horizon)


def _cost_cells(row: dict[str, Any]) -> dict[str, str]:
    est = row["sample_cost"]
    bound = "" if row["reached"] == row["seeds"] else ">= "
    return {
        "controller": row["controller"],
        "measured_on": "its own episodes"
        if row["source"] == "online"
        else "greedy, held-out checkpoints",
        "seeds": str(row["seeds"]),
        "reached_90": f"{row['reached']}/{row['seeds']}",
        "sample_cost_iqm_ci": f"{bound}{est.point:,.0f} [{est.low:,.0f}, {est.high:,.0f}]",
        "sample_cost_median": f"{bound}{row['sample_cost_median']:,.0f}",
        "before_window_iqm_ci": (
            f"{bound}{row['before_window'].point:,.0f} [{row['before_window'].low:,.0f}, "
            f"{row['before_window'].high:,.0f}]"
        ),
        "auc_ci": row["auc"].format(3),
        "auc_log_ci": row["auc_log"].format(3),
        "auc_log_ceiling": f"{row['auc_log_ceiling']:.3f}",
        "budget": f"{row['budget']:,.0f}",
        "final_success": row["final_success"].format(2),
        "frozen_success": _fmt(row.get("frozen_success")),
    }


# ------------------------------------------------------------------ figures
def plot_intervals(path: Path, table: list[dict[str, Any]]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = (
        ("success", "success rate (IQM)"),
        ("steps_to_target", "steps to target (IQM)"),
        ("path_efficiency", "path efficiency (IQM)"),
    )
    fig, axes = plt.subplots(1, 3, figsize=(13, 0.6 * len(table) + 1.6), sharey=True)
    labels = [row["controller"] for row in table]
    for ax, (key, title) in zip(axes, metrics, strict=True):
        for y, row in enumerate(table):
            est = row[key]
            if est is None:
                ax.text(0.5, y, "n/a", transform=ax.get_yaxis_transform(), ha="center", va="center")
                continue
            ax.plot([est.low, est.high], [y, y], lw=6, alpha=0.35, color=f"C{y}")
            ax.plot([est.point], [y], "o", color=f"C{y}")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, axis="x")
    axes[0].set_yticks(range(len(labels)), labels)
    axes[0].invert_yaxis()
    fig.suptitle("IQM over seeds with 95% stratified bootstrap intervals")
    return save_figure(fig, path)


def plot_learning_curves(
    path: Path, found: list[Learner], cost_rows: list[dict[str, Any]], horizon: float
) -> Path:
    """Success against learning env steps for every learner on one (log) axis: the mean over
    seeds of each seed's step curve, per-seed curves faint, the 90% line, and each learner's
    median sample cost marked where it reaches it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 5.2))
    grid = np.logspace(1, math.log10(max(horizon, 100.0)), 600)
    costs = {row["controller"]: row for row in cost_rows}
    palette = plt.get_cmap("tab20")
    for i, learner in enumerate(found):
        colour = palette(i % 20)
        style = "-" if learner.source == "online" else "--"
        curves = [learning.step_function(c, grid) for c in learner.curves.values()]
        for c in learner.curves.values():
            ax.step(c.steps, c.success, where="post", color=colour, lw=0.5, alpha=0.15)
        ax.plot(
            grid,
            np.mean(curves, axis=0),
            style,
            color=colour,
            lw=1.8,
            label=f"{learner.name} ({len(curves)} seeds)",
        )
        row = costs.get(learner.name)
        if row is not None and row["reached"] * 2 > row["seeds"]:
            ax.plot([row["sample_cost_median"]], [learning.THRESHOLD], "o", color=colour, ms=6)
    ax.axhline(learning.THRESHOLD, color="black", lw=0.8, ls=":")
    ax.set_xscale("log")
    ax.set_xlim(10, grid[-1])
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("env steps on which the controller learned (log)")
    ax.set_ylabel(f"success over {learning.WINDOW} held-out episodes")
    ax.set_title(
        "Learning curves of every learner (solid: online learners, their own episodes; "
        "dashed: greedy checkpoints)\ndots: median sample cost to 90% (where most seeds reach it)",
        fontsize=9,
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.tight_layout()
    return save_figure(fig, path)


# ------------------------------------------------------------------- report
def _fmt(est: IntervalEstimate | None, digits: int = 2) -> str:
    return est.format(digits) if est is not None else "n/a"


def table_rows(table: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for row in table:
        out.append(
            {
                "controller": row["controller"],
                "seeds": len(row["seeds"]),
                "episodes": row["episodes"],
                "success_iqm_ci": _fmt(row["success"]),
                "success_mean_ci": _fmt(row["success_mean"]),
                "steps_to_target_iqm_ci": _fmt(row["steps_to_target"], 1),
                "steps_seeds": row["steps_seeds"],
                "path_efficiency_iqm_ci": _fmt(row["path_efficiency"]),
                "rod_drops_per_episode": _fmt(row["rod_drops"]),
                "hazard_entries_per_episode": _fmt(row["hazard_entries"]),
                "distance_increases_per_episode": _fmt(row["distance_increases"], 1),
                "learning_steps": "n/a"
                if row["sample_cost"] is None
                else f"{row['sample_cost']:.0f}",
            }
        )
    return out


COST_HEADER = {
    "controller": "learner",
    "measured_on": "success measured on",
    "seeds": "seeds",
    "reached_90": "seeds reaching 90%",
    "sample_cost_iqm_ci": "sample cost to 90%, IQM [95% CI] (env steps)",
    "sample_cost_median": "median",
    "before_window_iqm_ci": "learning steps before that window, IQM [CI]",
    "auc_ci": "AUC, linear [CI]",
    "auc_log_ci": "AUC, log [CI]",
    "auc_log_ceiling": "its ceiling (IQM)",
    "budget": "learning steps run (mean)",
    "final_success": "last success, mean [CI]",
    "frozen_success": "frozen success, held-out starts, mean [CI]",
}


def cost_report(
    cost_rows: list[dict[str, Any]], horizon: float, heldout_episodes: int = learning.WINDOW
) -> list[str]:
    """The sample-cost section of REPORT.md."""
    if not cost_rows:
        return []
    cells = [_cost_cells(row) for row in cost_rows]
    lines = [
        "## Sample cost: learning steps to 90% success, and AUC",
        "",
        "| " + " | ".join(COST_HEADER.values()) + " |",
        "|" + " --- |" * len(COST_HEADER),
    ]
    lines += ["| " + " | ".join(c[k] for k in COST_HEADER) + " |" for c in cells]
    lines += [
        "",
        f"Learning steps: env steps on which the controller learned anything, over all its "
        f"episodes (online learners: every step they played; trained policies: every training "
        f"frame, curriculum included). Sample cost: the learning steps at the first window of "
        f"{learning.WINDOW} episodes from seeded held-out starts with at least "
        f"{learning.THRESHOLD:.0%} success (online learners: their own last "
        f"{learning.WINDOW} episodes, whose steps count; trained policies: a greedy "
        f"evaluation of the checkpoint on {heldout_episodes} held-out starts, which trains "
        f"nothing). *Before that window*: the learning steps spent before the window began "
        f"(for online learners the cost without the window's own 20 episodes, in which they "
        f"also learn; for trained policies the same as the cost). "
        f"A seed that never got there counts with its whole budget (a lower bound, "
        f"marked >=). AUC: area under success against learning steps over [0, "
        f"{horizon:,.0f}] (linear) and over [{learning.LOG_FLOOR:g}, {horizon:,.0f}] in log10 "
        f"steps, normalised to [0, 1], from the full windows alone (as the sample cost); "
        f"success is 0 before a curve's first full window and keeps its last value after its "
        f"last one. So a curve's first full window caps its AUC: *its ceiling* is the log "
        f"AUC it would have at 100% success from that window on (a trained policy's first "
        f"checkpoint, an online learner's 20th episode). Log AUCs of learners with different "
        f"ceilings are not comparable with each other; read each against its ceiling, and "
        f"the sample cost for which learns sooner. Last success: the success of a curve's "
        f"last point (online learners: their last {learning.WINDOW} episodes), mean over seeds. "
        f"Frozen success: every learner on the same held-out starts of its seed, learning "
        f"frozen (trained policies: the final checkpoint's greedy evaluation, its last "
        f"point; online learners: `aimem evaluate --frozen`, each episode from what their "
        f"learning left, learning nothing: Q-learning greedy from its table, an immune "
        f"controller reinforcing and memorising nothing; n/a where "
        f"a run has none). "
        f"Intervals: IQM over seeds (last and frozen success: the mean), 95% percentile "
        f"bootstrap.",
        "",
        "![learning curves](learning_curves.png)",
        "",
    ]
    return lines + frozen_report(cost_rows)


def frozen_report(cost_rows: list[dict[str, Any]]) -> list[str]:
    """The online learners' held-out starts played learning on and frozen, and how their
    frozen episodes ended (none: no section)."""
    from experiments.evaluate import STILL_MEANING

    counted = [row for row in cost_rows if row.get("frozen_outcomes")]
    if not counted:
        return []
    lines = [
        "### The online learners on the held-out starts: learning on, then frozen",
        "",
        "| learner | seeds | last success, its own episodes | held-out starts, learning on "
        "| held-out starts, frozen |",
        "| --- | --- | --- | --- | --- |",
    ]
    lines += [
        f"| {row['controller']} | {row['seeds']} | {row['final_success'].format(2)} | "
        f"{_fmt(row.get('heldout_learning_success'))} | {_fmt(row.get('frozen_success'))} |"
        for row in counted
    ]
    lines += [
        "",
        "*Learning on*: the frozen episodes' starts, each played from its own copy of what "
        "the learner's episodes left, learning as it did in them (`heldout_learning.csv` of "
        "`aimem evaluate --frozen`; n/a where a run has none); nothing one episode learns "
        "reaches another, as in the frozen ones. Against the last success it shows what the "
        "held-out starts change; the frozen success against it shows what freezing changes. "
        "Mean over seeds [95% percentile bootstrap].",
        "",
        "### The online learners' episodes that never leave their start",
        "",
        "| learner | seeds | its own episodes | held-out starts, learning on "
        "| held-out starts, frozen |",
        "| --- | --- | --- | --- | --- |",
    ]

    def still(row: dict[str, Any], phase: str) -> str:
        count = (row.get("still_episodes") or {}).get(phase)
        return "n/a" if count is None else f"{count[0]} of {count[1]} failed ({count[2]})"

    lines += [
        f"| {row['controller']} | {row['seeds']} | {still(row, 'own')} | "
        f"{still(row, 'heldout_learning')} | {still(row, 'frozen')} |"
        for row in counted
    ]
    lines += [
        "",
        f"Episodes, over all seeds, that {STILL_MEANING}; a joint forward or backward step "
        "moves the centre by about 0.1 m. A cell: such episodes of the failed ones (all "
        "episodes). "
        "*Its own episodes*: every episode of `episodes.csv`, the first included.",
        "",
        "### How the online learners' frozen episodes ended",
        "",
        "| learner | seeds | frozen episodes | succeed | run out of time | drop the rod "
        "| enter a hazard |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in counted:
        n = row["frozen_outcomes"]
        lines.append(
            f"| {row['controller']} | {row['seeds']} | {n['episodes']} | {n['success']} | "
            f"{n['timeout']} | {n['rod_dropped']} | {n['hazard']} |"
        )
    lines += [
        "",
        "Counts over all seeds' `frozen.csv` episodes, each episode once: *drop the rod* "
        "or *enter a hazard* without reaching the target, *run out of time* at the episode "
        "limit with none of these.",
        "",
    ]
    return lines


def _either(items: list[str]) -> str:
    """``a``, ``a or b``, ``a, b or c``."""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " or " + items[-1]


def limits_report(
    table: list[dict[str, Any]],
    trainings: list[Training],
    cost_rows: list[dict[str, Any]],
    envs: list[Any] | None,
) -> list[str]:
    """The "What this does not show" section of REPORT.md, from the runs compared."""
    lines = ["## What this does not show", ""]
    if envs:
        worlds = {json.dumps(env, sort_keys=True) for env in envs}
        if len(worlds) == 1:
            start = (envs[0] or {}).get("start", "not recorded")
            lines.append(
                f"- **Other tasks.** All {len(envs)} evaluations ran in one world (the `env` "
                f"of their config.json, starts `{start}`): held-out episodes draw new start "
                "seeds, not new geometry, and no row says how its learner does elsewhere."
            )
        else:
            lines.append(
                f"- **Other tasks.** The evaluations ran in {len(worlds)} worlds, each row in "
                "one (a row mixing them is refused): no row says how its learner does in "
                "another's world."
            )
    online = sorted(
        {row["episodes"] // len(row["seeds"]) for row in table if learns_online(row["kind"])}
    )
    frames = sorted({t.curve[-1]["env_steps"] for t in trainings if t.curve})
    budgets = []
    if frames:
        budgets.append(f"trained policies: {_either([f'{f:,.0f}' for f in frames])} frames a seed")
    if online:
        budgets.append(f"online learners: {_either([str(e) for e in online])} episodes a seed")
    if cost_rows:
        short = sum(row["reached"] < row["seeds"] for row in cost_rows)
        lines.append(
            f"- **Longer budgets.** Each learner ran one budget, what could be run, not what it "
            f"needs ({'; '.join(budgets) or 'as in its runs'}): {short} of {len(cost_rows)} "
            f"learners did not reach {learning.THRESHOLD:.0%} on every seed, and their costs "
            "(>=) are lower bounds that more steps could move."
        )
    seeds = sorted({len(row["seeds"]) for row in table})
    if seeds:
        counts = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]} to {seeds[-1]}"
        lines.append(
            f"- **More seeds, or a test.** {counts} seeds a row; the intervals are over those "
            "seeds, and no two rows are tested against each other here: separate or "
            "overlapping intervals are not a test of a difference."
        )
    floor = [
        row["controller"]
        for row in cost_rows
        if row["source"] == "online" and row["before_window"].high == 0
    ]
    if floor:
        lines.append(
            f"- **A ranking at the floor.** {', '.join(floor)}: learning steps before the "
            f"window 0 [0, 0] (IQM), typically at {learning.THRESHOLD:.0%} within their first "
            f"{learning.WINDOW} episodes, so their cost is those episodes' length, not how fast "
            "they learned, and it does not rank them against each other."
        )
    if trainings:
        lines.append(
            "- **Other machines.** The trained rows depend on the CPU torch ran on as well as "
            "on their seeds (other kernels give other curves of the same seeds), and the "
            "training table's wall times and frames/s are each run's machine and load: they "
            "time the runs, they do not rank the learners."
        )
    return lines + [""]


def report(
    table: list[dict[str, Any]],
    trainings: list[Training],
    cost_rows: list[dict[str, Any]] | None = None,
    horizon: float = 0.0,
    envs: list[Any] | None = None,
    heldout_episodes: int = learning.WINDOW,
) -> str:
    """REPORT.md; ``envs``: the world of each evaluation (their config.json's ``env``)."""
    rows = table_rows(table)
    header = (
        "controller",
        "seeds",
        "episodes",
        "success IQM [95% CI]",
        "success mean [CI]",
        "steps to target IQM [CI]",
        "path efficiency IQM [CI]",
        "drops/ep, mean [CI]",
        "hazards/ep, mean [CI]",
        "D increases/ep, mean [CI]",
        "learning steps (env steps)",
    )
    keys = (
        "controller",
        "seeds",
        "episodes",
        "success_iqm_ci",
        "success_mean_ci",
        "steps_to_target_iqm_ci",
        "path_efficiency_iqm_ci",
        "rod_drops_per_episode",
        "hazard_entries_per_episode",
        "distance_increases_per_episode",
        "learning_steps",
    )
    lines = [
        "# Controller comparison",
        "",
        "| " + " | ".join(header) + " |",
        "|" + " --- |" * len(header),
    ]
    for row in rows:
        lines.append("| " + " | ".join(str(row[k]) for k in keys) + " |")
    lines += [
        "",
        "Figures as `experiments/aggregate.py` defines them: a seed is one run; IQM: "
        "interquartile mean of the seeds' scores (it drops the lowest and the highest "
        "quarter of seeds: the mean column keeps every one); mean: pooled over episodes, "
        "every episode once; intervals: 95% percentile bootstrap over seeds (rliable's "
        "method, `experiments/stats.py`). Steps to target: successful episodes only. Path "
        "efficiency: oracle steps / steps on the same start, 0 for a failure. Learning "
        "steps: online learners, the env steps of every episode of the evaluation (they "
        "learn on each); trained policies, the training frames of the checkpoint. The "
        "sample cost to 90% is in the next section.",
        "",
    ]
    for row in table:
        if row["degenerate"]:
            lines.append(
                f"- **{row['controller']}: one seed, so its intervals are degenerate** "
                "(they collapse to the point and say nothing about the spread over seeds)."
            )
    for row in table:
        kind = row["sample_cost_kind"]
        lines.append(
            f"- {row['controller']}: steps estimate over {row['steps_seeds']} seed(s); "
            f"learning steps = {kind}"
        )
    lines += ["", "![intervals](intervals.png)", ""]
    lines += cost_report(cost_rows or [], horizon, heldout_episodes)
    if trainings:
        lines += training_lines(trainings)
    lines += limits_report(table, trainings, cost_rows or [], envs)
    return "\n".join(lines)


def training_lines(trainings: list[Training]) -> list[str]:
    """The "Training runs" section: one row per run; the greedy success of ``aimem train``'s
    own final evaluation only where some run has one (``--eval-episodes 0`` gives none)."""
    ordered = sorted(trainings, key=lambda t: (t.label, t.seed))

    def greedy_of(t: Training) -> float | None:
        return (t.summary.get("greedy_evaluation") or {}).get("success_rate")

    greedy = any(greedy_of(t) is not None for t in ordered)
    header = "| training | seed | env steps | wall time (min) | frames/s | final training success |"
    lines = ["## Training runs", "", header + (" greedy success |" if greedy else "")]
    lines.append("|" + " --- |" * (7 if greedy else 6))
    for t in ordered:
        s = t.summary
        final = (s.get("final_training") or {}).get("success_rate")
        seconds, env_steps = s.get("wall_time_s"), s.get("env_steps")
        env_steps = t.curve[-1]["env_steps"] if env_steps is None else env_steps
        minutes = None if seconds is None else seconds / 60
        row = (
            f"| {t.label} | {t.seed} | {env_steps:.0f} | {or_na(minutes, '.1f')} | "
            f"{or_na(s.get('frames_per_s'), '.0f')} | {or_na(final, '.1%')} |"
        )
        if greedy:
            value = greedy_of(t)
            row += f" {'n/a' if value is None else f'{value:.1%}'} |"
        lines.append(row)
    if not greedy:
        lines += [
            "",
            "No run has `aimem train`'s own greedy evaluation (`--eval-episodes 0`): the "
            "held-out checkpoint evaluations of the sample-cost section score them.",
        ]
    return lines + [""]


def _jsonable_table(table: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for row in table:
        item = {k: v for k, v in row.items() if k != "figures"}
        for key in (
            "success",
            "success_mean",
            "steps_to_target",
            "path_efficiency",
            "rod_drops",
            "hazard_entries",
            "distance_increases",
        ):
            est = row[key]
            item[key] = None if est is None else est.as_dict()
        item["figures"] = {m: f.as_dict() for m, f in row["figures"].items()}
        out.append(item)
    return out


def _jsonable_costs(cost_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for row in cost_rows:
        item = dict(row)
        for key in ("sample_cost", "before_window", "auc", "auc_log"):
            est = row[key]
            item[key] = {"iqm": est.point, "ci_low": est.low, "ci_high": est.high}
        for key in ("final_success", "frozen_success", "heldout_learning_success"):
            est = row[key]
            item[key] = (
                None if est is None else {"mean": est.point, "ci_low": est.low, "ci_high": est.high}
            )
        out.append(item)
    return out


def _check_one_run_per_seed(label: str, runs: list[tuple[int, Path]]) -> None:
    """A row's seeds are its replicates: two runs of one seed under one label are refused
    (they would count as two seeds)."""
    first: dict[int, Path] = {}
    for seed, path in runs:
        if seed in first:
            raise ValueError(
                f"{path}: seed {seed} of {label!r} again ({first[seed]} is that seed too); "
                "give each seed of a label once"
            )
        first[seed] = path


def compare(
    paths: list[Path],
    out: Path,
    reps: int = 50_000,
    seed: int = 0,
    heldout_episodes: int = learning.WINDOW,
    workers: int = 1,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Everything ``aimem compare`` writes; returns the table (one dict per controller) and
    the sample-cost rows (one per learner). ``workers``: see :func:`learners`."""
    evaluations, trainings = load_runs(paths)
    for training in trainings:
        config = read_json(training.path / "config.json")
        if config.get("trainer") == "benchmarl":
            raise ValueError(
                f"{training.path}: a BenchMARL training run, which keeps only its final "
                "policy (compare evaluates a run's checkpoints along it); evaluate the policy "
                f"with `aimem evaluate --controller benchmarl --checkpoint {training.path}` and "
                "compare that evaluation"
            )
    groups: dict[str, list[Evaluation]] = {}
    for evaluation in evaluations:
        groups.setdefault(evaluation.controller, []).append(evaluation)
    for name, runs in groups.items():
        # A row pools seeds of one setting: runs of other worlds or settings are other rows.
        other = next((run for run in runs if run.setting != runs[0].setting), None)
        if other is not None:
            differs = [k for k in runs[0].setting if runs[0].setting[k] != other.setting[k]]
            raise ValueError(
                f"{other.path}: its {', '.join(differs)} differs from {runs[0].path}'s under "
                f"the one label {name!r}; give each world or setting its own --label"
            )
        _check_one_run_per_seed(name, [(run.seed, run.path) for run in runs])
    by_label: dict[str, list[tuple[int, Path]]] = {}
    for training in trainings:
        by_label.setdefault(training.label, []).append((training.seed, training.path))
    for label, seeds in by_label.items():
        _check_one_run_per_seed(label, seeds)
    table = [
        summarise_controller(name, runs, reps, seed, trainings) for name, runs in groups.items()
    ]
    found = learners(groups, trainings, heldout_episodes, progress=True, workers=workers)
    cost_rows, horizon = sample_cost_rows(found, reps, seed)
    write_json(
        out / "comparison.json",
        {
            "controllers": _jsonable_table(table),
            "sample_cost": _jsonable_costs(cost_rows),
            "horizon": horizon,
            "runs": [str(p) for p in paths],
        },
    )
    rows = table_rows(table)
    write_csv(out / "comparison.csv", rows, list(rows[0]) if rows else ["controller"])
    write_csv(out / "sample_cost.csv", [_cost_cells(row) for row in cost_rows], list(COST_HEADER))
    if table:
        plot_intervals(out / "intervals.png", table)
    if found:
        plot_learning_curves(out / "learning_curves.png", found, cost_rows, horizon)
    envs = [evaluation.env for evaluation in evaluations]
    atomic_write_text(
        out / "REPORT.md",
        report(table, trainings, cost_rows, horizon, envs, heldout_episodes),
    )
    return table, cost_rows


def main(args: argparse.Namespace) -> int:
    if not 1 <= args.heldout_episodes <= MAX_HELDOUT_EPISODES:
        raise ValueError(
            f"--heldout-episodes: expected an integer in [1, {MAX_HELDOUT_EPISODES}], "
            f"got {args.heldout_episodes}"
        )
    if not 1 <= args.reps <= 10_000_000:
        raise ValueError(f"--reps: expected an integer in [1, 10000000], got {args.reps}")
    check_seed(args.seed)
    check_workers(args.workers)
    # The same folder under two spellings (r, ./r/, /abs/r, a link to it) is one run.
    twice = repeated(args.runs)
    if twice is not None:
        raise ValueError(f"runs: {twice} is given twice (each run is one seed)")
    resolved = [p.resolve() for p in args.runs]
    # --overwrite replaces --out whole: never a run being compared, nor a folder holding one.
    out = args.out.resolve()
    inside = next(
        (p for p, r in zip(args.runs, resolved, strict=True) if out in (r, *r.parents)), None
    )
    if inside is not None:
        raise ValueError(
            f"--out {args.out}: is or holds the run {inside}, which the comparison reads; "
            "expected a folder outside every run"
        )
    within = next((p for p, r in zip(args.runs, resolved, strict=True) if r in out.parents), None)
    if within is not None:
        raise ValueError(
            f"--out {args.out}: lies inside the run {within}, which the comparison reads; "
            "expected a folder outside every run"
        )
    config = {
        "kind": "comparison",
        "runs": [str(p) for p in args.runs],
        "reps": args.reps,
        "seed": args.seed,
        "heldout_episodes": args.heldout_episodes,
    }
    with staged_run_folder(args.out, "comparison", config, args.overwrite) as folder:
        write_json(folder / "config.json", config)
        table, cost_rows = compare(
            args.runs,
            folder,
            reps=args.reps,
            seed=args.seed,
            heldout_episodes=args.heldout_episodes,
            workers=args.workers,
        )
    for row in table_rows(table):
        print(
            f"{row['controller']:>24}: success IQM {row['success_iqm_ci']} "
            f"mean {row['success_mean_ci']}, steps "
            f"{row['steps_to_target_iqm_ci']}, efficiency {row['path_efficiency_iqm_ci']}, "
            f"learning steps {row['learning_steps']}"
        )
    print(
        f"sample cost to {learning.THRESHOLD:.0%} success (IQM [95% CI]; checkpoints over "
        f"{args.heldout_episodes} held-out episodes) and AUC:"
    )
    for row in cost_rows:
        cells = _cost_cells(row)
        print(
            f"{cells['controller']:>24}: {cells['sample_cost_iqm_ci']} env steps "
            f"({cells['reached_90']} seeds reached), AUC {cells['auc_ci']}, "
            f"log AUC {cells['auc_log_ci']} (ceiling {cells['auc_log_ceiling']})"
        )
    print(f"wrote {args.out}/")
    return 0
