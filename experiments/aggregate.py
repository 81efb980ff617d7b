"""One definition of a cell's figures, shared by ``evaluate``, ``compare``, ``sweep``, ``study``.

A **run** is one seed of one controller in one scenario: its episodes in the order played
(episode 0 the primary response, the rest secondary responses with the memory carried). A
**cell** is a set of runs of the same controller and scenario, one per seed. Seeds are the
unit of replication: episodes of one run share a memory and are not independent.

Each measure is a ratio ``total / count`` over a run's episodes (:func:`run_parts`):

==================== ========================================= ===============================
measure              total                                     count
==================== ========================================= ===============================
success              successful episodes                       episodes
steps_to_target      steps of the successful episodes          successful episodes
path_efficiency      oracle steps / steps (0 for a failure)    episodes whose start the
                                                               oracle solves
rod_drops            episodes that dropped the rod             episodes
hazard               episodes that entered a hazard            episodes
distance_increases   steps on which D rose                     episodes
secondary_monotone   secondary episodes with no rise of D      secondary episodes (1..)
memory_episodes      episodes until the memory stops growing   1 (controllers with a memory)
==================== ========================================= ===============================

``memory_episodes`` is one plus the index of the last episode after which the memory held
more associations than before it (0 if it never grew); a memory still growing in the last
episode gives K, a lower bound (:func:`memory_episodes`).

A run's **score** is its ratio (None where the count is 0: steps to target of a run without
a success). A cell's figures (:func:`cell_figures`) are, for every measure:

* ``pooled``: ``sum(totals) / sum(counts)`` over the cell's runs, so every episode counts once
  however the runs differ in length (unequal cells pool correctly), with a 95% percentile
  bootstrap interval over runs (:func:`experiments.stats.weighted_mean_estimate`). For one run
  it is the run's score, which is what ``aimem evaluate`` prints for that folder;
* ``iqm``: the interquartile mean of the runs' scores with rliable's 95% stratified-bootstrap
  interval (:func:`experiments.stats.interval_estimate`); runs without a score are left out
  and ``runs`` says how many remain.

With one run both intervals are degenerate (they collapse to the point), and the figures say
so (``IntervalEstimate.degenerate``). Across scenarios, :func:`score_matrix` lays the runs'
scores out as ``(seeds, scenarios)`` with the scenarios as the bootstrap's strata.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiments.stats import IntervalEstimate, interval_estimate, weighted_mean_estimate

Row = Mapping[str, Any]

MEASURES: tuple[str, ...] = (
    "success",
    "steps_to_target",
    "path_efficiency",
    "rod_drops",
    "hazard",
    "distance_increases",
    "secondary_monotone",
    "memory_episodes",
)
# Measures where a larger value is better (the others: smaller is better).
HIGHER_IS_BETTER: dict[str, bool] = {
    "success": True,
    "steps_to_target": False,
    "path_efficiency": True,
    "rod_drops": False,
    "hazard": False,
    "distance_increases": False,
    "secondary_monotone": True,
    "memory_episodes": False,
}


def _defined(value: Any) -> bool:
    return value is not None and not (isinstance(value, float) and math.isnan(value))


def memory_episodes(rows: Sequence[Row]) -> int | None:
    """Episodes until the memory stops growing (None for a controller without a memory)."""
    sizes = [row.get("memory_size") for row in rows]
    if not sizes or not all(_defined(s) for s in sizes):
        return None
    last, previous = 0, 0
    for index, size in enumerate(sizes):
        if int(size) > previous:
            last = index + 1
        previous = int(size)
    return last


def run_parts(rows: Sequence[Row]) -> dict[str, tuple[float, int]]:
    """``measure -> (total, count)`` of one run (see the module docstring's table)."""
    if not rows:
        raise ValueError("a run needs at least one episode")
    successes = [r for r in rows if r["success"]]
    efficiency = [float(r["path_efficiency"]) for r in rows if _defined(r["path_efficiency"])]
    secondary = list(rows[1:])
    parts: dict[str, tuple[float, int]] = {
        "success": (float(len(successes)), len(rows)),
        "steps_to_target": (float(sum(r["steps"] for r in successes)), len(successes)),
        "path_efficiency": (float(sum(efficiency)), len(efficiency)),
        "rod_drops": (float(sum(bool(r["rod_dropped"]) for r in rows)), len(rows)),
        "hazard": (float(sum(bool(r["hazard"]) for r in rows)), len(rows)),
        "distance_increases": (float(sum(r["distance_increases"] for r in rows)), len(rows)),
        "secondary_monotone": (
            float(sum(r["distance_increases"] == 0 for r in secondary)),
            len(secondary),
        ),
    }
    grown = memory_episodes(rows)
    parts["memory_episodes"] = (float(grown), 1) if grown is not None else (0.0, 0)
    return parts


def run_scores(rows: Sequence[Row]) -> dict[str, float | None]:
    """``measure -> total / count`` of one run (None where the count is 0)."""
    return {m: (t / c if c else None) for m, (t, c) in run_parts(rows).items()}


@dataclass(frozen=True)
class Figure:
    """A cell's figures for one measure (see the module docstring)."""

    measure: str
    pooled: IntervalEstimate | None
    iqm: IntervalEstimate | None
    runs: int
    """Runs with a score (the IQM's sample size)."""
    scores: tuple[float, ...]
    """The runs' scores, in run order, runs without a score left out."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "pooled": None if self.pooled is None else self.pooled.as_dict(),
            "iqm": None if self.iqm is None else self.iqm.as_dict(),
            "runs": self.runs,
            "scores": list(self.scores),
        }


def cell_figures(
    runs: Sequence[Sequence[Row]], reps: int = 50_000, seed: int = 0
) -> dict[str, Figure]:
    """Every measure's :class:`Figure` for a cell of ``runs`` (each a run's episode rows)."""
    if not runs:
        raise ValueError("a cell needs at least one run")
    parts = [run_parts(rows) for rows in runs]
    figures = {}
    for measure in MEASURES:
        scored = [p[measure] for p in parts if p[measure][1] > 0]
        if not scored:
            figures[measure] = Figure(measure, None, None, 0, ())
            continue
        totals = [t for t, _ in scored]
        counts = [c for _, c in scored]
        scores = np.array([t / c for t, c in scored])
        figures[measure] = Figure(
            measure,
            weighted_mean_estimate(totals, counts, reps=reps, seed=seed),
            interval_estimate(scores[:, None], reps=reps, seed=seed),
            len(scored),
            tuple(float(s) for s in scores),
        )
    return figures


def score_matrix(
    cells: Sequence[Mapping[int, Sequence[Row]]], measure: str
) -> tuple[np.ndarray, list[int]]:
    """``(seeds, tasks)`` scores of one measure: ``cells[j]`` maps a seed to its run in task j.

    Only seeds that ran, and have a score, in every task are kept (rliable's matrices are
    rectangular); returns the matrix and those seeds.
    """
    if measure not in MEASURES:
        raise ValueError(f"measure: expected one of {MEASURES}, got {measure!r}")
    seeds = sorted(set.intersection(*(set(c) for c in cells))) if cells else []
    matrix, kept = [], []
    for seed in seeds:
        scores = [run_scores(c[seed])[measure] for c in cells]
        if all(s is not None for s in scores):
            matrix.append(scores)
            kept.append(seed)
    return np.array(matrix, dtype=np.float64).reshape(len(kept), len(cells)), kept
