"""Learning curves and sample cost, measured one way for every controller.

**Learning steps** are env steps on which the controller learns anything, counted over all
its episodes: every step an online learner plays (the immune controllers and tabular
Q-learning learn on every step they act, in every episode, not only in the first), and every
training frame of IPPO/MAPPO/joint PPO (curriculum included).

**Success** is measured on episodes from seeded held-out starts: start seeds drawn from a
stream no training or tuning run draws from.

* An online learner's own episodes are those episodes (``aimem evaluate`` draws them from
  ``SeedSequence([seed, 2024])``); its success after episode ``i`` is the success rate of
  the 20 episodes ending at ``i`` (:data:`WINDOW`), and every step of them is a learning
  step, so the window's own steps are counted.
* A trained policy is evaluated greedily at each saved checkpoint on :data:`WINDOW`
  held-out episodes (:func:`heldout_curve`; seeds ``SeedSequence([HELDOUT_SEED + seed,
  2024])``, the same episodes at every checkpoint of a run); those episodes train nothing and
  are not counted.

**Sample cost** (:func:`sample_cost`): the learning steps at the first point where success
over a window of 20 episodes is at least 90% (18 of 20). A run that never gets there is
censored: its cost is at least its whole budget, and is reported as that lower bound. For an
online learner the window's own 20 episodes are part of that cost (it learns in them), so
:func:`steps_before_window` also gives the steps spent before the window began, the
measure that matches a trained policy's free evaluation.
**AUC** (:func:`auc`): the area under success against learning steps, normalised by the
horizon, on a linear axis over ``[0, H]`` and on a log axis over ``[LOG_FLOOR, H]``, from the
full windows alone (as the sample cost), success held at 0 before the first one and at its
last value after the last one. A curve's first full window bounds its AUC
(:func:`auc_ceiling`): on the log axis a trained policy's first checkpoint (10,240 frames)
caps it at about 0.5 over a 1M-step horizon, where an online learner's first 20 episodes
(~700 steps) cap it near 0.8, so log AUCs of learners measured from different first points
are read against their ceilings, not against each other.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from experiments.common import atomic_write_text, read_csv_rows

WINDOW = 20
"""Episodes per success window."""
THRESHOLD = 0.9
"""Success rate (over a window) that counts as learned."""
HELDOUT_SEED = 1_000_003
"""Offset of the held-out evaluation seeds of a training run (``HELDOUT_SEED + seed``)."""
LOG_FLOOR = 100.0
"""Left end of the log-axis AUC (env steps)."""
HELDOUT_FILE = "heldout.csv"
HELDOUT_FIELDS = ("env_steps", "checkpoint", "episodes", "successes", "success_rate", "seed")


@dataclass(frozen=True)
class Curve:
    """Success against learning steps of one run (one seed of one controller)."""

    steps: np.ndarray
    """Learning env steps at each point (increasing)."""
    success: np.ndarray
    """Success rate over the window that ends at each point."""
    full: np.ndarray
    """Whether the point's window holds :data:`WINDOW` episodes."""
    budget: float
    """All the learning steps the run spent."""
    window_learns: bool = False
    """Whether the window's own episodes are learning episodes (online learners)."""


def online_curve(rows: list[dict[str, Any]], window: int = WINDOW) -> Curve:
    """The curve of an online learner from its episodes in order (``episodes.csv`` rows)."""
    if not rows:
        raise ValueError("online_curve: no episodes")
    steps = np.cumsum([float(r["steps"]) for r in rows])
    wins = np.array([float(r["success"]) for r in rows])
    cumulative = np.concatenate([[0.0], np.cumsum(wins)])
    index = np.arange(1, len(rows) + 1)
    start = np.maximum(0, index - window)
    success = (cumulative[index] - cumulative[start]) / (index - start)
    return Curve(steps, success, index >= window, float(steps[-1]), window_learns=True)


def trained_curve(points: list[dict[str, Any]], budget: float) -> Curve:
    """The curve of a trained policy from its held-out evaluations (:func:`heldout_curve`)."""
    if not points:
        raise ValueError("trained_curve: no held-out evaluations")
    points = sorted(points, key=lambda p: p["env_steps"])
    steps = np.array([float(p["env_steps"]) for p in points])
    success = np.array([float(p["success_rate"]) for p in points])
    full = np.array([int(p["episodes"]) >= WINDOW for p in points])
    return Curve(steps, success, full, max(float(budget), float(steps[-1])))


def sample_cost(curve: Curve, threshold: float = THRESHOLD) -> tuple[float, bool]:
    """``(cost, reached)``: learning steps at the first full window with success >=
    ``threshold``; ``(budget, False)`` (a lower bound) when no window gets there."""
    hit = np.flatnonzero(curve.full & (curve.success >= threshold - 1e-12))
    if hit.size:
        return float(curve.steps[hit[0]]), True
    return curve.budget, False


def steps_before_window(curve: Curve, window: int = WINDOW) -> float:
    """Learning steps spent before the window that first reaches the threshold began: the
    sample cost without the window's own episodes. The same as :func:`sample_cost` for a
    trained policy, whose evaluation episodes learn nothing; the budget when never reached."""
    cost, reached = sample_cost(curve)
    if not (reached and curve.window_learns):
        return cost
    hit = int(np.searchsorted(curve.steps, cost))
    return float(curve.steps[hit - window]) if hit >= window else 0.0


def step_function(curve: Curve, grid: np.ndarray) -> np.ndarray:
    """Success at each grid point: 0 before the first point, the latest point's value after
    (0 everywhere for a curve of no points)."""
    if not curve.steps.size:
        return np.zeros(len(grid))
    index = np.searchsorted(curve.steps, grid, side="right") - 1
    return np.where(index >= 0, curve.success[np.clip(index, 0, None)], 0.0)


def full_windows(curve: Curve) -> Curve:
    """``curve`` at its full windows alone (:attr:`Curve.full`): what its AUC reads."""
    full = np.asarray(curve.full, dtype=bool)
    return Curve(
        curve.steps[full], curve.success[full], full[full], curve.budget, curve.window_learns
    )


def auc(curve: Curve, horizon: float, log: bool = False, points: int = 4001) -> float:
    """Normalised area under success vs learning steps over ``[0, horizon]`` (``log``: over
    ``log10`` steps from :data:`LOG_FLOOR` to ``horizon``), from the curve's full windows
    (:func:`full_windows`; 0 where it has none); in [0, 1]."""
    if not horizon > (LOG_FLOOR if log else 0.0):
        raise ValueError(f"auc: horizon must exceed {LOG_FLOOR if log else 0}, got {horizon}")
    if log:
        grid = np.logspace(math.log10(LOG_FLOOR), math.log10(horizon), points)
        x = np.log10(grid)
    else:
        grid = np.linspace(0.0, horizon, points)
        x = grid
    y = step_function(full_windows(curve), grid)
    return float(np.trapezoid(y, x) / (x[-1] - x[0]))


def auc_ceiling(curve: Curve, horizon: float, log: bool = False, points: int = 4001) -> float:
    """The most :func:`auc` can give ``curve``'s learner: its AUC had every full window been
    at 100% success, so the area before its first full window is all it misses."""
    full = np.asarray(curve.full, dtype=bool)
    perfect = Curve(curve.steps, np.ones(len(curve.steps)), full, curve.budget)
    return auc(perfect, horizon, log, points)


# ----------------------------------------------------------- trained policies
CURVE_PHASES = ("curriculum", "main")
"""The ``phase`` of a ``curve.csv`` row (:mod:`controllers.baselines.ppo`, BenchMARL's
``CurveLogger``)."""


def check_curve(path: Path, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` of the ``curve.csv`` at ``path`` (as :func:`experiments.train.read_curve_csv`
    reads them), refused unless a training run could have written them: ``iteration`` and
    ``episodes`` whole and >= 0, ``phase`` one of :data:`CURVE_PHASES`, ``env_steps`` whole,
    >= 0 and never falling, ``success_rate`` in [0, 1] (nan: an iteration that ended no
    episode), ``episode_length`` >= 0 or nan. A ValueError names the file, line and column
    (line ``i + 2`` for row ``i``: one header line, one line a row)."""
    previous = 0.0
    for index, row in enumerate(rows):

        def refuse(column: str, expected: str, row: dict[str, Any] = row, line: int = index + 2):
            raise ValueError(
                f"{path}: line {line}, column {column}: {row[column]!r}, expected {expected}"
            )

        for column in ("iteration", "episodes", "env_steps"):
            value = row[column]
            if not (math.isfinite(value) and value >= 0 and value == int(value)):
                refuse(column, "a whole number >= 0")
        if row["phase"] not in CURVE_PHASES:
            refuse("phase", f"one of {list(CURVE_PHASES)}")
        if row["env_steps"] < previous:
            refuse("env_steps", f">= the previous row's {previous:.0f} (frames never fall)")
        previous = row["env_steps"]
        rate = row["success_rate"]
        if not (math.isnan(rate) or 0.0 <= rate <= 1.0):
            refuse("success_rate", "a rate in [0, 1] (nan where no episode ended)")
        length = row["episode_length"]
        if not (math.isnan(length) or (math.isfinite(length) and length >= 0)):
            refuse("episode_length", "a length >= 0 (nan where no episode ended)")
        if math.isinf(row["episode_return"]):
            refuse("episode_return", "a finite return (nan where no episode ended)")
    return rows


def heldout_seeds(seed: int, episodes: int = WINDOW) -> list[int]:
    """The held-out start seeds of a training run of ``seed``."""
    from experiments.evaluate import episode_seeds

    return episode_seeds(HELDOUT_SEED + int(seed), episodes)


def read_heldout(path: Path) -> list[dict[str, Any]]:
    """The rows of a ``heldout.csv``; a missing column, a cell that is not a number, a count
    that is not whole or outside ``[0, episodes]``, or a ``success_rate`` that is not
    ``successes / episodes`` raises a ValueError naming the file and line."""
    rows = []
    # Its columns, UTF-8, rows cut short and CSV errors checked as for every CSV we write.
    for line, raw in read_csv_rows(path, HELDOUT_FIELDS, exact=False):
        try:
            row = {k: (v if k == "checkpoint" else float(v)) for k, v in raw.items()}
        except (TypeError, ValueError) as error:
            raise ValueError(f"{path}: line {line}: not a number ({error})") from error
        if not (
            all(math.isfinite(row[k]) for k in HELDOUT_FIELDS if k != "checkpoint")
            and row["episodes"] >= 1
            and row["episodes"] == int(row["episodes"])
            and row["successes"] == int(row["successes"])
            and 0 <= row["successes"] <= row["episodes"]
            and abs(row["success_rate"] - row["successes"] / row["episodes"]) <= 1e-9
            and row["env_steps"] >= 0
        ):
            raise ValueError(
                f"{path}: line {line}: expected env_steps >= 0, whole counts "
                f"0 <= successes <= episodes and success_rate = successes / episodes, "
                f"got {raw}"
            )
        rows.append(row)
    return rows


def heldout_curve(
    run: Path, episodes: int = WINDOW, progress: bool = False
) -> list[dict[str, Any]]:
    """Greedy success of every checkpoint of training run ``run`` on held-out starts.

    Cached in ``run/heldout.csv`` (written atomically); a cache made with other episodes,
    seeds or checkpoints is recomputed.
    """
    from tqdm import tqdm

    from controllers.baselines.ppo import load_checkpoint, load_policy
    from experiments.evaluate import evaluate

    config = json.loads((run / "config.json").read_text())
    seed = int(config["args"]["seed"])
    checkpoints = sorted((run / "checkpoints").glob("step_*.pt"))
    final = run / "checkpoints" / "final.pt"
    if final.is_file():
        checkpoints.append(final)
    names = [c.name for c in checkpoints]
    cache = run / HELDOUT_FILE
    if cache.exists() and not cache.is_file():  # found before any checkpoint is evaluated
        raise ValueError(f"{cache}: not a file (the held-out evaluations' cache goes there)")
    if cache.is_file():
        rows = read_heldout(cache)
        # A folder shipped without its checkpoints keeps its cache.
        same = not names or [r["checkpoint"] for r in rows] == names
        if same and all(int(r["episodes"]) == episodes and int(r["seed"]) == seed for r in rows):
            return rows
    if not checkpoints:
        raise FileNotFoundError(f"{run}: no checkpoints/*.pt to evaluate and no {HELDOUT_FILE}")
    seeds = heldout_seeds(seed, episodes)
    rows = []
    for checkpoint in tqdm(checkpoints, desc=f"held-out {run.name}", disable=not progress):
        args, _, env_steps = load_checkpoint(checkpoint)
        results, _ = evaluate(load_policy(checkpoint), args.env_config(), seeds)
        wins = sum(bool(r["success"]) for r in results)
        rows.append(
            {
                "env_steps": env_steps,
                "checkpoint": checkpoint.name,
                "episodes": episodes,
                "successes": wins,
                "success_rate": wins / episodes,
                "seed": seed,
            }
        )
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=HELDOUT_FIELDS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(cache, buffer.getvalue())
    return [{k: (v if k == "checkpoint" else float(v)) for k, v in r.items()} for r in rows]
