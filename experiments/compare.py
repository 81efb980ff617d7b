"""``aimem compare RUN_DIR... --out DIR``: controllers side by side, with intervals over seeds.

Takes evaluation folders (``aimem evaluate``) and training folders (``aimem train``) in any
mix. Evaluations are grouped by controller, one folder per seed. For each controller:

* success rate and steps to target, as the **interquartile mean over seeds with a 95%
  stratified bootstrap interval** (:mod:`experiments.stats`, rliable's method). The score
  matrix is ``(seeds, starts)``: one cell per seed and start (N/E/S/W), the starts being the
  strata, when every seed of the controller met every start; else one column. Steps to
  target count successful episodes only; a seed with a start never reached is left out of
  the steps estimate (the table says how many seeds remain);
* path efficiency (IQM and interval the same way), rod drops, hazard entries and distance
  increases per episode;
* **sample cost**: env steps spent learning. For the immune controllers, the steps of their
  primary responses (episode 0 of each evaluation); for IPPO/MAPPO, the training budget.

Training folders give the learning curves: success rate against env steps, per seed and their
mean, with the immune controllers' sample cost marked on the same axis (log scale).

Writes ``comparison.json``, ``comparison.csv``, ``intervals.png``, ``learning_curves.png`` and
``REPORT.md`` to ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from experiments.common import (
    add_overwrite_argument,
    atomic_write_text,
    read_json,
    save_figure,
    staged_run_folder,
    write_json,
)
from experiments.stats import IntervalEstimate, interval_estimate, iqm, mean

HELP = "Compare evaluated controllers (IQM + 95% stratified bootstrap CIs) and learning curves."

IMMUNE_NAMES = ("joint-immune", "per-robot-shared", "per-robot-private")
STARTS = ("N", "E", "S", "W")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", type=Path, help="evaluation and/or training folders")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--reps", type=int, default=50_000, help="bootstrap replicates")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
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
    value = _config_value(config, path, *keys)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{path}: {'.'.join(keys)} is {value!r}, expected an integer")
    return value


def _summary(path: Path) -> dict[str, Any]:
    if not path.is_file():
        return {}
    summary = read_json(path)
    if not isinstance(summary, dict):
        raise ValueError(f"{path}: expected a JSON object, got a {type(summary).__name__}")
    return summary


def load_runs(paths: list[Path]) -> tuple[list[Evaluation], list[Training]]:
    """Read every folder; a folder that is neither kind, or whose files are incomplete or
    malformed, raises naming the file."""
    from experiments.evaluate import read_episodes_csv
    from experiments.train import read_curve_csv

    evaluations: list[Evaluation] = []
    trainings: list[Training] = []
    for path in paths:
        config_path = path / "config.json"
        if not config_path.is_file():
            raise FileNotFoundError(f"{path}: no config.json (not an evaluate or train run folder)")
        config = read_json(config_path)
        if not isinstance(config, dict):
            raise ValueError(
                f"{config_path}: expected a JSON object, got a {type(config).__name__}"
            )
        kind = config.get("kind")
        if kind == "evaluation":
            controller = _config_value(config, config_path, "controller")
            name = config.get("label") or controller
            name += " (stochastic)" if config.get("stochastic") else ""
            episodes = _seed(config, config_path, "episodes")
            rows = read_episodes_csv(path / "episodes.csv", expected=episodes)
            evaluations.append(
                Evaluation(
                    name,
                    _seed(config, config_path, "seed"),
                    rows,
                    path,
                    config.get("checkpoint"),
                    _summary(path / "summary.json"),
                    controller,
                )
            )
        elif kind == "training":
            algo = _config_value(config, config_path, "algo")
            seed = _seed(config, config_path, "args", "seed")
            curriculum = _config_value(config, config_path, "args").get("curriculum_steps")
            curve = read_curve_csv(path / "curve.csv")
            label = (config.get("label") or algo.upper()) + (
                "" if curriculum else " (no curriculum)"
            )
            trainings.append(
                Training(algo, label, seed, curve, path, _summary(path / "summary.json"))
            )
        else:
            raise ValueError(f"{config_path}: kind {kind!r} is neither 'evaluation' nor 'training'")
    return evaluations, trainings


# ------------------------------------------------------------------- scores
def score_matrices(runs: list[Evaluation]) -> dict[str, Any]:
    """Per-(seed, start) success and steps matrices of one controller's evaluations."""
    per_run_starts = [{r["start"] for r in run.rows} for run in runs]
    common = set.intersection(*per_run_starts)
    stratified = all(s == common for s in per_run_starts) and len(common) > 1
    tasks = (
        sorted(common, key=lambda s: STARTS.index(s) if s in STARTS else 99)
        if stratified
        else ["all"]
    )

    def cells(run: Evaluation, key: str) -> list[float]:
        out = []
        for task in tasks:
            rows = [r for r in run.rows if task == "all" or r["start"] == task]
            if key == "steps_to_target":
                values = [r["steps_to_target"] for r in rows if r["success"]]
            elif key == "success":
                values = [float(r["success"]) for r in rows]
            else:
                values = [r[key] for r in rows if r[key] is not None and not math.isnan(r[key])]
            out.append(float(np.mean(values)) if values else math.nan)
        return out

    success = np.array([cells(run, "success") for run in runs])
    steps = np.array([cells(run, "steps_to_target") for run in runs])
    efficiency = np.array([cells(run, "path_efficiency") for run in runs])
    return {"tasks": tasks, "success": success, "steps": steps, "efficiency": efficiency}


def _estimate(
    matrix: np.ndarray, reps: int, seed: int, statistic: Any = iqm
) -> IntervalEstimate | None:
    complete = matrix[np.isfinite(matrix).all(axis=1)] if matrix.size else matrix
    if complete.shape[0] == 0:
        return None
    return interval_estimate(complete, statistic, reps=reps, seed=seed)


def summarise_controller(
    name: str, runs: list[Evaluation], reps: int, seed: int, trainings: list[Training]
) -> dict[str, Any]:
    matrices = score_matrices(runs)
    episodes = [r for run in runs for r in run.rows]
    n = len(episodes)
    kind = runs[0].kind or name
    if len({run.kind for run in runs}) > 1:
        raise ValueError(f"{name}: evaluations of different controllers share one label")
    if kind in IMMUNE_NAMES:
        costs = [run.rows[0]["steps"] for run in runs]
        cost, cost_kind = float(np.mean(costs)), "primary-response env steps (mean over seeds)"
    elif kind in ("ippo", "mappo"):
        # The checkpoint's own count (evaluate's summary), else the training run's curve.
        budgets = [
            float(run.summary["sample_cost"]) for run in runs if "sample_cost" in run.summary
        ] or _training_budgets(runs, trainings)
        cost = float(np.mean(budgets)) if budgets else None
        cost_kind = "training env steps" if budgets else "training env steps (unknown)"
    else:
        cost, cost_kind = 0.0, "none (scripted or random)"
    return {
        "controller": name,
        "kind": kind,
        "seeds": sorted(run.seed for run in runs),
        "episodes": n,
        "tasks": matrices["tasks"],
        "success": _estimate(matrices["success"], reps, seed),
        # The IQM drops the worst quarter of cells: a start that one seed never solves can
        # vanish from it. The mean, with the same bootstrap, keeps it.
        "success_mean": _estimate(matrices["success"], reps, seed, statistic=mean),
        "steps_to_target": _estimate(matrices["steps"], reps, seed),
        "steps_seeds": int(np.isfinite(matrices["steps"]).all(axis=1).sum()),
        "path_efficiency": _estimate(matrices["efficiency"], reps, seed),
        "success_rate_pooled": float(np.mean([r["success"] for r in episodes])),
        "rod_drops_per_episode": float(np.mean([r["rod_dropped"] for r in episodes])),
        "hazard_entries_per_episode": float(np.mean([r["hazard"] for r in episodes])),
        "distance_increases_per_episode": float(
            np.mean([r["distance_increases"] for r in episodes])
        ),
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
    path: Path, trainings: list[Training], table: list[dict[str, Any]]
) -> Path:
    import matplotlib

    from experiments.train import smooth_curve

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    by_label: dict[str, list[Training]] = {}
    for training in trainings:
        by_label.setdefault(training.label, []).append(training)
    for i, (label, runs) in enumerate(sorted(by_label.items())):
        grid = None
        smoothed = []
        for run in runs:
            steps, values = smooth_curve(run.curve, "success_rate", max(1, len(run.curve) // 40))
            ax.plot(steps, values, color=f"C{i}", lw=0.8, alpha=0.35)
            grid = steps if grid is None or len(steps) < len(grid) else grid
            smoothed.append((steps, values))
        average = np.mean([np.interp(grid, s, np.nan_to_num(v)) for s, v in smoothed], axis=0)
        ax.plot(grid, average, color=f"C{i}", lw=2, label=f"{label} ({len(runs)} seeds)")
    # Where each curriculum ended: the last env step trained in the forgiving world.
    ends = [
        max(r["env_steps"] for r in t.curve if r.get("phase") == "curriculum")
        for t in trainings
        if any(r.get("phase") == "curriculum" for r in t.curve)
    ]
    if ends:
        # Success there is in the forgiving world, not the default one.
        ax.axvspan(1, max(ends), color="grey", alpha=0.12, label="curriculum: rod never dropped")
    for j, row in enumerate(r for r in table if r["kind"] in IMMUNE_NAMES):
        cost = row["sample_cost"]
        ax.axvline(cost, color=f"C{j + 3}", ls="--", lw=1.2)
        ax.plot(
            [cost],
            [row["success"].point if row["success"] else 0],
            "s",
            color=f"C{j + 3}",
            label=f"{row['controller']}: {cost:.0f} primary steps, success IQM",
        )
    ax.set_xscale("log")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("env steps spent learning (log)")
    ax.set_ylabel("success rate")
    ax.set_title("IPPO/MAPPO learning curves (training episodes) and immune sample cost")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="best")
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
                "rod_drops_per_episode": f"{row['rod_drops_per_episode']:.2f}",
                "hazard_entries_per_episode": f"{row['hazard_entries_per_episode']:.2f}",
                "distance_increases_per_episode": f"{row['distance_increases_per_episode']:.1f}",
                "sample_cost": "n/a" if row["sample_cost"] is None else f"{row['sample_cost']:.0f}",
            }
        )
    return out


def report(table: list[dict[str, Any]], trainings: list[Training]) -> str:
    rows = table_rows(table)
    header = (
        "controller",
        "seeds",
        "episodes",
        "success IQM [95% CI]",
        "success mean [CI]",
        "steps to target IQM [CI]",
        "path efficiency IQM [CI]",
        "drops/ep",
        "hazards/ep",
        "D increases/ep",
        "sample cost (env steps)",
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
        "sample_cost",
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
        "IQM: interquartile mean over (seed, start) cells (it drops the worst quarter of cells, "
        "so a start one seed never solves can vanish from it: the mean column keeps it); "
        "intervals: 95% percentile stratified "
        "bootstrap over seeds within each start (rliable's method, `experiments/stats.py`). "
        "Steps to target: successful episodes only. Path efficiency: oracle steps / steps on "
        "the same start, 0 for a failure. Sample cost: immune controllers, env steps of the "
        "primary response (episode 0); IPPO/MAPPO, the training budget.",
        "",
    ]
    for row in table:
        kind = row["sample_cost_kind"]
        lines.append(
            f"- {row['controller']}: strata {', '.join(row['tasks'])}; "
            f"steps estimate over {row['steps_seeds']} seed(s); sample cost = {kind}"
        )
    lines += ["", "![intervals](intervals.png)", ""]
    if trainings:
        lines += [
            "## Learning curves",
            "",
            "| training | seed | env steps | wall time (min) | frames/s "
            "| final training success | greedy success |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for t in sorted(trainings, key=lambda t: (t.label, t.seed)):
            s = t.summary
            final = (s.get("final_training") or {}).get("success_rate")
            greedy = (s.get("greedy_evaluation") or {}).get("success_rate")
            minutes = s.get("wall_time_s", math.nan) / 60
            lines.append(
                f"| {t.label} | {t.seed} | {s.get('env_steps', t.curve[-1]['env_steps']):.0f} | "
                f"{minutes:.1f} | {s.get('frames_per_s', math.nan):.0f} | "
                f"{'n/a' if final is None else f'{final:.1%}'} | "
                f"{'n/a' if greedy is None else f'{greedy:.1%}'} |"
            )
        lines += ["", "![learning curves](learning_curves.png)", ""]
    return "\n".join(lines)


def _jsonable_table(table: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for row in table:
        item = dict(row)
        for key in ("success", "success_mean", "steps_to_target", "path_efficiency"):
            est = row[key]
            item[key] = (
                None
                if est is None
                else {
                    "iqm": est.point,
                    "ci_low": est.low,
                    "ci_high": est.high,
                    "runs": est.runs,
                    "tasks": est.tasks,
                }
            )
        out.append(item)
    return out


def compare(
    paths: list[Path], out: Path, reps: int = 50_000, seed: int = 0
) -> list[dict[str, Any]]:
    """Everything ``aimem compare`` writes; returns the table (one dict per controller)."""
    evaluations, trainings = load_runs(paths)
    groups: dict[str, list[Evaluation]] = {}
    for evaluation in evaluations:
        groups.setdefault(evaluation.controller, []).append(evaluation)
    table = [
        summarise_controller(name, runs, reps, seed, trainings) for name, runs in groups.items()
    ]
    write_json(
        out / "comparison.json",
        {"controllers": _jsonable_table(table), "runs": [str(p) for p in paths]},
    )
    buffer = io.StringIO()
    rows = table_rows(table)
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    atomic_write_text(out / "comparison.csv", buffer.getvalue())
    if table:
        plot_intervals(out / "intervals.png", table)
    if trainings:
        plot_learning_curves(out / "learning_curves.png", trainings, table)
    atomic_write_text(out / "REPORT.md", report(table, trainings))
    return table


def main(args: argparse.Namespace) -> int:
    config = {
        "kind": "comparison",
        "runs": [str(p) for p in args.runs],
        "reps": args.reps,
        "seed": args.seed,
    }
    with staged_run_folder(args.out, "comparison", config, args.overwrite) as folder:
        write_json(folder / "config.json", config)
        table = compare(args.runs, folder, reps=args.reps, seed=args.seed)
    for row in table_rows(table):
        print(
            f"{row['controller']:>20}: success IQM {row['success_iqm_ci']} "
            f"mean {row['success_mean_ci']}, steps "
            f"{row['steps_to_target_iqm_ci']}, efficiency {row['path_efficiency_iqm_ci']}, "
            f"sample cost {row['sample_cost']}"
        )
    print(f"wrote {args.out}/")
    return 0
