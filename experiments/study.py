"""``aimem study --out DIR``: the package's study, a sweep spec shipped with it, and its report.

The spec is ``experiments/specs/study.toml`` (package data; ``--spec`` runs another with a
``[report]`` table). Its ``cell`` axis says what controls the team (joint team, per-robot with
independent or common seeding, shared or private memory, coupling on, random and oracle
references); every other axis (``scenario``, ``env.obs_noise``) says where, and together they
form the study's **scenarios**. Each trial is one seed of one cell in one scenario: a
sequence of K episodes, the primary response then secondary ones with the memory carried
(:mod:`experiments.sweep`).

The report (``DIR/REPORT.md``, ``DIR/study.json``, ``DIR/pairs.csv`` and two figures) uses
:mod:`experiments.aggregate` for every figure:

* per cell and scenario, the pooled success with its 95% bootstrap interval over seeds;
* per cell over the pooled scenarios (``[report] pool``; by default all), the IQM of each
  measure with a bootstrap that resamples whole seeds (a seed's scores in every scenario
  together: a trial's controller and starts are seeded by its seed alone, so a seed's
  scenarios are not independent; ``aligned`` in :mod:`experiments.stats`), and the mean
  success beside it;
* for each named pair ``[A, B]`` of ``[report] pairs``: the probability that A improves on B
  (rliable's, each cell's seeds resampled whole) with its interval, the difference of mean
  per-seed scores with a paired interval (seed ``s`` of A and of B start alike: resampled
  together, in every scenario at once) and the smallest difference that many seeds can
  detect (two-sided 5%, power 80%, Welch's t,
  :func:`experiments.stats.minimum_detectable_difference`);
* ``success_by_episode.png`` (success rate at each episode index per cell, one panel per
  scenario) and ``intervals.png`` (the IQMs with their intervals).
"""

from __future__ import annotations

import argparse
import importlib.resources
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.aggregate import HIGHER_IS_BETTER, cell_figures, score_matrix
from experiments.common import (
    atomic_write_text,
    counted,
    save_figure,
    updated_folder,
    write_csv,
    write_json,
)
from experiments.stats import (
    interval_estimate,
    mean,
    minimum_detectable_difference,
    probability_of_improvement,
)
from experiments.sweep import (
    MAX_SEEDS,
    Spec,
    Trial,
    add_backend_arguments,
    check_run_arguments,
    describe,
    parse_spec,
    read_spec_text,
    run_folder_lock,
    run_sweep,
    trial_rows,
    write_cells,
)

HELP = "Run the study (joint vs per-robot, shared vs private memory, ...) and write its report."

CELL_AXIS = "cell"
# The measures the report tabulates over all scenarios, with their column titles.
REPORTED: tuple[tuple[str, str, int], ...] = (
    ("success", "success", 2),
    ("steps_to_target", "steps to target", 1),
    ("path_efficiency", "path efficiency", 2),
    ("rod_drops", "rod drops / episode", 2),
    ("memory_episodes", "episodes until memory stops growing", 1),
    ("secondary_monotone", "secondary monotone fraction", 2),
)
PAIR_MEASURES: tuple[str, ...] = ("success", "path_efficiency")
# The most bootstrap replicates (as ``aimem compare --reps``).
MAX_REPS = 10_000_000
# P(A better)'s bootstrap replicates at most (its stratified bootstrap is the slow one).
POI_REPS = 5_000
# The files the report writes in the run folder (besides the sweep's).
REPORT_FILES = (
    "REPORT.md",
    "study.json",
    "pairs.csv",
    "success_by_episode.png",
    "intervals.png",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, required=True, help="the run folder")
    parser.add_argument(
        "--seeds", type=int, default=None, help="seeds per cell (default: the spec's, 20)"
    )
    parser.add_argument(
        "--spec", type=Path, default=None, help="another study spec (default: the shipped one)"
    )
    parser.add_argument("--reps", type=int, default=10_000, help="bootstrap replicates")
    add_backend_arguments(parser)


# The shipped spec's source name and its report's title.
SHIPPED_SOURCE = "experiments/specs/study.toml"
SHIPPED_TITLE = "Study: joint vs per-robot control, shared vs private memory"


def shipped_spec_text() -> str:
    """The text of the study spec shipped in the package."""
    return importlib.resources.files("experiments").joinpath("specs/study.toml").read_text("utf-8")


def load_study(text: str, source: str) -> tuple[Spec, list[list[str]], list[str] | None]:
    """The sweep spec, the report's pairs and the scenarios its figures over scenarios pool
    (``[report] pool``; None: every scenario) of a study spec's text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{source}: not valid TOML ({error})") from error
    report = data.get("report", {})
    if not isinstance(report, dict):
        raise ValueError(f"{source}: report: expected a [report] table, got {report!r}")
    unknown = sorted(set(report) - {"pairs", "pool"})
    if unknown:
        raise ValueError(f"{source}: [report]: unknown key(s) {unknown}; known: ['pairs', 'pool']")
    spec = parse_spec(data, source)
    if not any(axis.name == CELL_AXIS for axis in spec.axes):
        raise ValueError(f"{source}: a study needs a [[grid.{CELL_AXIS}]] axis of named cells")
    cells = next(a for a in spec.axes if a.name == CELL_AXIS)
    names = [label for label, _ in cells.choices()]
    pairs = report.get("pairs", [])
    if not isinstance(pairs, list):
        raise ValueError(f"{source}: [report] pairs: expected a list of [A, B], got {pairs!r}")
    for index, pair in enumerate(pairs):
        if not (isinstance(pair, list) and len(pair) == 2 and all(p in names for p in pair)):
            raise ValueError(f"{source}: [report] pairs: {pair!r} is not two cells of {names}")
        if pair[0] == pair[1]:
            raise ValueError(f"{source}: [report] pairs: {pair!r} compares a cell with itself")
        if pair in pairs[:index]:
            raise ValueError(f"{source}: [report] pairs: {pair!r} is listed twice")
    pool = report.get("pool")
    if pool is not None:
        scenarios = list(dict.fromkeys(scenario_of(trial, spec) for trial in spec.trials()))
        if not (
            isinstance(pool, list)
            and pool
            and all(isinstance(name, str) and name in scenarios for name in pool)
            and len(set(pool)) == len(pool)
        ):
            raise ValueError(
                f"{source}: [report] pool: expected a list of distinct scenarios of "
                f"{scenarios}, got {pool!r}"
            )
        pool = [name for name in scenarios if name in pool]  # in the spec's order
    return spec, pairs, pool


# ===================================================================== layout
def scenario_of(trial: Trial, spec: Spec) -> str:
    """A trial's scenario: its labels other than the cell's (``cardinal, obs_noise=0.1``)."""
    bundles = {axis.name for axis in spec.axes if axis.bundles}
    parts = [
        v if k in bundles else f"{k.partition('.')[2] or k}={v}"
        for k, v in trial.labels.items()
        if k != CELL_AXIS
    ]
    return ", ".join(parts) or "all"


def layout(
    out: Path, spec: Spec, trials: Sequence[Trial]
) -> tuple[list[str], list[str], dict[tuple[str, str], dict[int, list[dict[str, Any]]]]]:
    """Cells, scenarios and ``(cell, scenario) -> {seed: episode rows}`` of a finished sweep."""
    cells: list[str] = []
    scenarios: list[str] = []
    runs: dict[tuple[str, str], dict[int, list[dict[str, Any]]]] = {}
    for trial in trials:
        cell, scenario = trial.labels[CELL_AXIS], scenario_of(trial, spec)
        if cell not in cells:
            cells.append(cell)
        if scenario not in scenarios:
            scenarios.append(scenario)
        runs.setdefault((cell, scenario), {})[int(trial.fields["seed"])] = trial_rows(out, trial)
    return cells, scenarios, runs


# ===================================================================== analysis
def analyse(
    out: Path, spec: Spec, pairs: list[list[str]], reps: int, pool: list[str] | None = None
) -> dict[str, Any]:
    """Every figure of the report, as plain data (``study.json``); the figures over
    scenarios (``overall``, ``pairs``) pool ``pool`` (None: every scenario)."""
    trials = spec.trials()
    cells, scenarios, runs = layout(out, spec, trials)
    pooled = scenarios if pool is None else [s for s in scenarios if s in pool]
    by_scenario = {}
    for cell in cells:
        for scenario in scenarios:
            figures = cell_figures(list(runs[cell, scenario].values()), reps=reps)
            by_scenario[cell, scenario] = {m: f.as_dict() for m, f in figures.items()}
    overall: dict[str, dict[str, Any]] = {}
    for cell in cells:
        overall[cell] = {}
        for measure, _, _ in REPORTED:
            matrix, seeds = score_matrix([runs[cell, s] for s in pooled], measure)
            est = interval_estimate(matrix, reps=reps, aligned=True) if len(seeds) else None
            overall[cell][measure] = {
                "iqm": None if est is None else est.as_dict(),
                "seeds": len(seeds),
            }
            if measure == "success":
                # Beside the IQM, which trims a zero-inflated cell's failing quarter away.
                est = (
                    interval_estimate(matrix, mean, reps=reps, aligned=True) if len(seeds) else None
                )
                overall[cell][measure]["mean"] = None if est is None else est.as_dict()
    compared = []
    for a, b in pairs:
        entry: dict[str, Any] = {"a": a, "b": b}
        for measure in PAIR_MEASURES:
            xa, _ = score_matrix([runs[a, s] for s in pooled], measure)
            xb, _ = score_matrix([runs[b, s] for s in pooled], measure)
            if not (xa.size and xb.size):
                entry[measure] = None
                continue
            sign = 1.0 if HIGHER_IS_BETTER[measure] else -1.0
            poi = probability_of_improvement(
                sign * xa, sign * xb, reps=min(reps, POI_REPS), aligned=True
            )
            ma, mb = xa.mean(axis=1), xb.mean(axis=1)
            entry[measure] = {
                "probability_of_improvement": poi.as_dict(),
                "difference": float(ma.mean() - mb.mean()),
                "paired_difference": paired_difference(runs, a, b, pooled, measure, reps),
                "minimum_detectable_difference": minimum_detectable_difference(ma, mb),
                "seeds": [int(ma.size), int(mb.size)],
            }
        compared.append(entry)
    from experiments.evaluate import still_counts

    # Per cell and scenario, over its seeds: [never left the start, failed, episodes].
    still = {
        f"{cell} | {scenario}": still_counts([row for rows in seeds.values() for row in rows])
        for (cell, scenario), seeds in runs.items()
    }
    by_episode = {}
    for (cell, scenario), seeds in runs.items():
        length = max(len(rows) for rows in seeds.values())
        by_episode[f"{cell} | {scenario}"] = [
            float(np.mean([rows[k]["success"] for rows in seeds.values() if len(rows) > k]))
            for k in range(length)
        ]
    return {
        "cells": cells,
        "scenarios": scenarios,
        "pooled": pooled,
        "seeds": len(spec.seeds),
        "episodes": sorted({int(t.fields["episodes"]) for t in trials}),
        "trials": len(trials),
        "reps": reps,
        "by_scenario": {f"{c} | {s}": v for (c, s), v in by_scenario.items()},
        "overall": overall,
        "pairs": compared,
        "success_by_episode": by_episode,
        "still": still,
    }


def paired_difference(
    runs: dict[tuple[str, str], dict[int, Any]],
    a: str,
    b: str,
    scenarios: Sequence[str],
    measure: str,
    reps: int,
) -> dict[str, Any] | None:
    """A's mean score minus B's, seed by seed, with a paired 95% bootstrap interval.

    A trial's episodes are seeded by its seed alone (:func:`experiments.sweep.run_trial`), so
    seed ``s`` of A and seed ``s`` of B start from the same places: the interval resamples
    the seeds of the ``(seeds, scenarios)`` matrix of differences whole (a seed's
    differences in every scenario together, as the IQMs over scenarios), A and B together.
    Only seeds that both cells scored in every scenario count (``seeds`` says how many);
    None where none is left.
    """
    matrix, seeds = score_matrix(
        [runs[a, s] for s in scenarios] + [runs[b, s] for s in scenarios], measure
    )
    if not seeds:
        return None
    half = len(scenarios)
    est = interval_estimate(matrix[:, :half] - matrix[:, half:], mean, reps=reps, aligned=True)
    return {**est.as_dict(), "seeds": len(seeds)}


# ===================================================================== figures
def plot_success_by_episode(path: Path, analysis: dict[str, Any]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = analysis["scenarios"]
    columns = min(3, len(scenarios))
    rows = math.ceil(len(scenarios) / columns)
    fig, axes = plt.subplots(
        rows, columns, figsize=(4.6 * columns, 3.4 * rows), squeeze=False, sharey=True
    )
    for index, scenario in enumerate(scenarios):
        ax = axes[index // columns][index % columns]
        for j, cell in enumerate(analysis["cells"]):
            curve = analysis["success_by_episode"][f"{cell} | {scenario}"]
            ax.plot(range(len(curve)), curve, marker="o", ms=3, lw=1.2, color=f"C{j}", label=cell)
        ax.set_title(scenario, fontsize=9)
        if index // columns == rows - 1 or index + columns >= len(scenarios):
            ax.set_xlabel("episode (0 = primary response)")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    for index in range(len(scenarios), rows * columns):
        axes[index // columns][index % columns].axis("off")
    for row in axes:
        row[0].set_ylabel("success rate over seeds")
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Success by episode ({analysis['seeds']} seeds per cell)")
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return save_figure(fig, path)


def plot_intervals(path: Path, analysis: dict[str, Any]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = REPORTED[:4]
    cells = analysis["cells"]
    fig, axes = plt.subplots(1, len(shown), figsize=(3.6 * len(shown), 0.5 * len(cells) + 1.6))
    for ax, (measure, title, _) in zip(axes, shown, strict=True):
        for y, cell in enumerate(cells):
            est = analysis["overall"][cell][measure]["iqm"]
            if est is None:
                ax.text(0.5, y, "n/a", transform=ax.get_yaxis_transform(), ha="center")
                continue
            ax.plot([est["ci_low"], est["ci_high"]], [y, y], lw=6, alpha=0.35, color=f"C{y}")
            ax.plot([est["point"]], [y], "o", color=f"C{y}")
        ax.set_yticks(range(len(cells)), cells if ax is axes[0] else [""] * len(cells))
        ax.invert_yaxis()
        ax.set_title(title + " (IQM)", fontsize=9)
        ax.grid(alpha=0.3, axis="x")
    pooled = analysis.get("pooled", analysis["scenarios"])
    strata = "all scenarios" if pooled == analysis["scenarios"] else ", ".join(pooled)
    fig.suptitle(f"IQM over seeds, {strata}, 95% bootstrap intervals (whole seeds resampled)")
    return save_figure(fig, path)


# ===================================================================== report
def report(
    analysis: dict[str, Any],
    spec: Spec,
    wall_s: float | None,
    workers: int,
    seeds_flag: int | None = None,
) -> str:
    """REPORT.md; ``seeds_flag``: the run's ``--seeds``, which its command repeats."""
    cells, scenarios = analysis["cells"], analysis["scenarios"]
    bound = _all_seeds_bound(analysis["seeds"])
    pooled = analysis.get("pooled", scenarios)
    if pooled == scenarios:
        over, over_title = "over scenarios", "over all scenarios"
        pool_note = []
    else:
        over = over_title = "over " + ", ".join(pooled)
        left = [s for s in scenarios if s not in pooled]
        pool_note = [
            "",
            f"The figures over scenarios pool {', '.join(pooled)} (the spec's `[report] pool`); "
            f"{', '.join(left)} appear{'s' if len(left) == 1 else ''} in the table per "
            "scenario only.",
        ]
    episodes = ", ".join(str(k) for k in analysis["episodes"])
    if spec.source == SHIPPED_SOURCE:
        title, command = SHIPPED_TITLE, "aimem study --out DIR"
    else:
        title = f"Study `{spec.name}`" + (f": {spec.description}" if spec.description else "")
        command = f"aimem study --spec {spec.source} --out DIR"
    if seeds_flag is not None:
        command += f" --seeds {seeds_flag}"
    lines = [
        f"# {title}",
        "",
        f"{len(cells)} cells x {len(scenarios)} scenarios x {analysis['seeds']} seeds = "
        f"{analysis['trials']} trials; each seed plays {episodes} episodes in order (episode 0 "
        "the primary response, the rest secondary responses with the memory carried). "
        f"Regenerate with `{command}` (spec: `{spec.source}`).",
    ]
    if wall_s is not None:
        cpu = analysis.get("cpu_s")
        lines.append(
            f"Its trials took {wall_s / 60:.1f} min of wall time with {workers} worker(s)"
            + (f" and {cpu / 60:.1f} min of CPU time over all processes" if cpu is not None else "")
            + " (trials already in the folder are not rerun and not counted)."
        )
    lines += [
        "",
        "Every figure is defined once in `experiments/aggregate.py`: a seed is one run; "
        "*pooled* means count every episode once; *IQM* is the interquartile mean of the "
        f"seeds' scores; intervals are 95% percentile bootstrap intervals over seeds "
        f"({analysis['reps']} replicates; P(A better)'s {min(analysis['reps'], POI_REPS)}), "
        "where scenarios are pooled, each seed's scores in every scenario resampled together "
        "(a seed plays the same random stream in each scenario, so its scenarios rise and fall "
        "together; rliable's stratified bootstrap, which resamples each scenario apart, would "
        "leave that out and come out narrower; `experiments/stats.py`, `aligned`). A cell "
        "whose every seed scores the same (every episode a success, or none) has an interval "
        "of no width: the bootstrap sees no spread, not certainty; the exact 95% bound over "
        f"its seeds as units is then [{bound:.2f}, 1] (or [0, {1 - bound:.2f}]) at "
        f"{analysis['seeds']} seeds.",
        "",
        "## Success per scenario (pooled over episodes, 95% CI over seeds)",
        "",
    ]
    lines += _scenario_table(
        analysis,
        lambda key: _fmt_dict(analysis["by_scenario"][key]["success"]["pooled"], 2),
    )
    lines += pool_note
    lines += [
        "",
        f"## Every measure {over_title} (IQM over seeds, whole seeds resampled)",
        "",
        "| cell | success (mean) | " + " | ".join(title for _, title, _ in REPORTED) + " |",
        "| --- | --- |" + " --- |" * len(REPORTED),
    ]
    for cell in cells:
        row = [cell, _fmt_dict(analysis["overall"][cell]["success"].get("mean"), 2)]
        for measure, _, digits in REPORTED:
            entry = analysis["overall"][cell][measure]
            text = _fmt_dict(entry["iqm"], digits)  # one seed left: says so itself
            iqm = entry["iqm"]
            if iqm is not None and not iqm["degenerate"] and entry["seeds"] < analysis["seeds"]:
                text += f" ({entry['seeds']} seeds)"
            row.append(text)
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "Success (mean): the mean of the seeds' success rates, the same bootstrap "
        "interval; beside the IQM, which leaves out each cell's lowest and highest quarter "
        "of seed-scenario scores (a cell that fails in most seeds can have an IQM of 0 and a "
        "mean above it). "
        "Steps to target: successful episodes only; a seed without a success in some "
        "scenario is left out (the count says how many remain). Path efficiency: oracle "
        "steps / steps on the same start, 0 for a failure, undefined where the oracle fails. "
        "Episodes until the memory stops growing: one plus the last episode after which the "
        f"memory held more associations (a lower bound when that is the last, "
        f"{analysis['episodes'][-1]}); n/a for controllers without a memory. Secondary "
        "monotone fraction: secondary episodes in which the distance to the target never rose.",
        "",
        "## Pairs",
        "",
        "| A vs B | P(A better on success) [CI] | success A - B [paired CI] | smallest "
        "detectable | P(A better on path efficiency) [CI] | efficiency A - B [paired CI] "
        "| smallest detectable |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for pair in analysis["pairs"]:
        row = [f"{pair['a']} vs {pair['b']}"]
        for measure in PAIR_MEASURES:
            entry = pair[measure]
            if entry is None:
                row += ["n/a"] * 3
                continue
            mdd = entry["minimum_detectable_difference"]
            row += [
                _fmt_dict(entry["probability_of_improvement"], 2),
                format_paired(entry),
                # Both measures are rates in [0, 1]: no difference of one is >= 1.
                "n/a" if mdd is None else f"{mdd:.2f}" if mdd < 1 else ">= 1 (none detectable)",
            ]
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        "P(A better): rliable's probability of improvement, the chance that a seed of A "
        "scores above a seed of B in the same scenario (ties count one half), averaged "
        f"{over}, with a bootstrap 95% interval (each cell's seeds resampled whole, A's and "
        "B's apart); 0.5 is no difference. "
        f"A - B: difference of the mean per-seed scores averaged {over}, with a paired "
        "95% bootstrap interval: the episodes of a seed start from the same places in every "
        "cell, so seed s of A and seed s of B are resampled together, in every scenario at "
        "once (a point after the interval, `(... over N seeds)`, is over the N seeds both "
        "cells scored, where fewer than all). Smallest "
        "detectable: the difference a two-sided test at 5% would find with 80% power at "
        "this many seeds, from the seeds' spread (Welch's t): that test cannot "
        "tell a smaller difference from none, while the paired interval, narrower, can (one "
        "that excludes 0 shows a difference at 95%, uncorrected). A difference printed as "
        "±0.00 is under 0.005, not shown to be none: its interval says how large it could "
        "be. The pairs are not corrected for their "
        f"number ({len(analysis['pairs'])} pairs x {len(PAIR_MEASURES)} measures); a P whose "
        "interval only just excludes 0.5 is weak evidence among them. P's bootstrap (rliable's, "
        "for independent runs) resamples the two cells' seeds independently, and the smallest "
        "detectable difference treats them as independent samples: both ignore the pairing, "
        "which makes them wider than a paired figure; the paired interval uses it (and, a "
        "percentile bootstrap over this many seeds, runs slightly narrow).",
    ]
    if analysis.get("still"):
        from experiments.evaluate import STILL_MEANING

        lines += [
            "",
            "## Failed episodes that never leave their start",
            "",
        ]
        lines += _scenario_table(
            analysis,
            lambda key: "{} of {} ({})".format(*analysis["still"][key]),
        )
        lines += [
            "",
            f"Episodes, over all seeds, that {STILL_MEANING}, of the failed episodes (all "
            "episodes). Counts, not estimates: the failures' split, not a rate over worlds.",
        ]
    lines += [
        "",
        "What this does not show: every scenario here is one arena, one target and two "
        "robots; intervals are over seeds of these scenarios, not over worlds.",
        "",
        "![success by episode](success_by_episode.png)",
        "",
        "![intervals](intervals.png)",
        "",
    ]
    return "\n".join(lines)


def _all_seeds_bound(seeds: int) -> float:
    """The exact (Clopper-Pearson) 95% lower bound of a rate that every one of ``seeds``
    seeds reached (the seeds as units): what a zero-width bootstrap interval leaves out."""
    from experiments.stats import clopper_pearson

    return clopper_pearson(seeds, seeds)[0]


def _scenario_table(analysis: dict[str, Any], cell_text: Callable[[str], str]) -> list[str]:
    """A table of a row per cell and a column per scenario, each entry ``cell_text`` of its
    ``"cell | scenario"`` key."""
    scenarios = analysis["scenarios"]
    lines = ["| cell | " + " | ".join(scenarios) + " |", "| --- |" + " --- |" * len(scenarios)]
    for cell in analysis["cells"]:
        entries = [cell_text(f"{cell} | {scenario}") for scenario in scenarios]
        lines.append("| " + " | ".join([cell, *entries]) + " |")
    return lines


def format_paired(entry: dict[str, Any]) -> str:
    """``+0.44 [+0.35, +0.53]``: A - B with its paired interval (and the paired point over
    the seeds both scored, where fewer than all)."""
    text = f"{entry['difference']:+.2f}"
    paired = entry.get("paired_difference")
    if paired is None:
        return text + " [n/a]"
    text += f" [{paired['ci_low']:+.2f}, {paired['ci_high']:+.2f}]"
    if paired["seeds"] < max(entry["seeds"]):
        text += f" ({paired['point']:+.2f} over {paired['seeds']} seeds)"
    return text


def _fmt_dict(est: dict[str, Any] | None, digits: int) -> str:
    if est is None:
        return "n/a"
    text = f"{est['point']:.{digits}f} [{est['ci_low']:.{digits}f}, {est['ci_high']:.{digits}f}]"
    return text + (" (1 seed: degenerate)" if est.get("degenerate") else "")


def write_report(
    out: Path,
    spec: Spec,
    pairs: list[list[str]],
    reps: int,
    pool: list[str] | None = None,
    **timing: Any,
) -> dict:
    """Analyse a finished study folder and write its report files, with the sweep's
    ``cells.json`` and ``cells.csv``, as one set (:func:`~experiments.common.updated_folder`);
    returns the analysis."""
    analysis = analyse(out, spec, pairs, reps, pool)
    analysis["wall_s"] = timing.get("wall_s")
    analysis["cpu_s"] = timing.get("cpu_s")
    analysis["workers"] = timing.get("workers")
    with updated_folder(out) as folder:
        write_cells(out, spec.trials(), into=folder)
        _write_report_files(folder, analysis, spec, timing)
    return analysis


def _write_report_files(
    out: Path, analysis: dict[str, Any], spec: Spec, timing: dict[str, Any]
) -> None:
    write_json(out / "study.json", analysis)
    rows = []
    for pair in analysis["pairs"]:
        for measure in PAIR_MEASURES:
            entry = pair[measure]
            if entry is None:
                continue
            poi = entry["probability_of_improvement"]
            paired = entry.get("paired_difference")
            rows.append(
                {
                    "a": pair["a"],
                    "b": pair["b"],
                    "measure": measure,
                    "probability_of_improvement": poi["point"],
                    "ci_low": poi["ci_low"],
                    "ci_high": poi["ci_high"],
                    "difference": entry["difference"],
                    "paired_ci_low": None if paired is None else paired["ci_low"],
                    "paired_ci_high": None if paired is None else paired["ci_high"],
                    "paired_seeds": None if paired is None else paired["seeds"],
                    "minimum_detectable_difference": entry["minimum_detectable_difference"],
                    "seeds_a": entry["seeds"][0],
                    "seeds_b": entry["seeds"][1],
                }
            )
    write_csv(out / "pairs.csv", rows, list(rows[0]) if rows else ["a", "b"])
    plot_success_by_episode(out / "success_by_episode.png", analysis)
    plot_intervals(out / "intervals.png", analysis)
    text = report(
        analysis, spec, timing.get("wall_s"), timing.get("workers") or 0, timing.get("seeds_flag")
    )
    atomic_write_text(out / "REPORT.md", text)


def _cpu_seconds() -> float:
    """CPU time of this process and its finished children (the local pool's workers)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main(args: argparse.Namespace) -> int:
    import os

    if args.spec is not None:
        if args.spec.is_dir():
            raise ValueError(f"--spec {args.spec}: a folder; expected a TOML spec file")
        if not args.spec.is_file():
            raise FileNotFoundError(f"--spec: not found: {args.spec}")
        text, source = read_spec_text(args.spec), str(args.spec)
    else:
        text, source = shipped_spec_text(), SHIPPED_SOURCE
    if not 1 <= args.reps <= MAX_REPS:  # checked before the trials run, not after
        raise ValueError(f"--reps: expected an integer in [1, {MAX_REPS}], got {args.reps}")
    spec, pairs, pool = load_study(text, source)
    if args.seeds is not None:
        if not 1 <= args.seeds <= MAX_SEEDS:
            raise ValueError(f"--seeds: expected an integer in [1, {MAX_SEEDS}], got {args.seeds}")
        listed = list(spec.seeds)
        if listed == list(range(len(listed))):
            spec = spec.with_seeds(args.seeds)
        elif args.seeds <= len(listed):
            # A spec that lists its seeds (the tuning set's are reserved): the first N of them.
            spec = spec.with_seeds(listed[: args.seeds])
        else:
            raise ValueError(
                f"--seeds {args.seeds}: {source} lists {len(listed)} seeds ({listed[0]}, ..., "
                f"{listed[-1]}); give at most {len(listed)}, or list more in the spec"
            )
    check_run_arguments(spec, args.out, args.workers, files=REPORT_FILES, backend=args.backend)
    if args.dry_run:
        print(describe(spec, args.out))
        return 0
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    begin, cpu_begin = time.perf_counter(), _cpu_seconds()
    with run_folder_lock(args.out):  # the trials and the report: one study at a time
        run_sweep(
            spec, args.out, args.backend, workers, text, progress=not args.no_progress,
            report=False,
        )  # fmt: skip
        wall, cpu = time.perf_counter() - begin, _cpu_seconds() - cpu_begin
        write_report(
            args.out,
            spec,
            pairs,
            args.reps,
            pool,
            wall_s=wall,
            cpu_s=cpu,
            workers=workers,
            seeds_flag=args.seeds,
        )
    total = time.perf_counter() - begin
    print(
        f"study: {counted(len(spec.trials()), 'trial')} in {wall / 60:.1f} min wall "
        f"({cpu / 60:.1f} min CPU), "
        f"report {(total - wall) / 60:.1f} min; wrote {args.out}/REPORT.md"
    )
    return 0
