"""Aggregate scores over seeds the rliable way (Agarwal et al., NeurIPS 2021), in numpy.

rliable itself does not import next to pandas 3 (NOTES.md §5), so this module re-implements
what :func:`rliable.library.get_interval_estimates` does with its defaults:

* scores are a matrix ``(num_runs, num_tasks)``: one row per seed, one column per task;
* the **interquartile mean** (IQM) is the mean of the middle 50% of all scores pooled,
  ``scipy.stats.trim_mean(scores, 0.25, axis=None)`` (rliable's ``aggregate_iqm``);
* the **stratified bootstrap** resamples runs with replacement *within each task*: replicate
  ``b`` is ``scores[I_b, j]`` with ``I_b[i, j]`` drawn uniformly from ``0..num_runs-1``
  independently for every cell (rliable's ``StratifiedBootstrap.update_indices``);
* the interval is the **percentile** interval of the statistic over the replicates
  (``method="percentile"``, 95%, 50,000 replicates).

The random stream differs from rliable's (``numpy.random.default_rng(seed)`` here), so
intervals agree with rliable's to Monte Carlo error, not digit for digit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats as scipy_stats

Statistic = Callable[[np.ndarray], np.ndarray]


def _pooled(scores: np.ndarray) -> np.ndarray:
    """``(..., runs, tasks)`` -> ``(..., runs * tasks)``."""
    scores = np.asarray(scores, dtype=np.float64)
    return scores.reshape(*scores.shape[:-2], -1)


def iqm(scores: np.ndarray) -> np.ndarray:
    """Interquartile mean of a ``(runs, tasks)`` matrix (or a stack ``(..., runs, tasks)``)."""
    return np.asarray(scipy_stats.trim_mean(_pooled(scores), 0.25, axis=-1))


def mean(scores: np.ndarray) -> np.ndarray:
    """Mean over runs and tasks (rliable's ``aggregate_mean`` pools the same way)."""
    return _pooled(scores).mean(axis=-1)


def median(scores: np.ndarray) -> np.ndarray:
    """Median of all scores pooled."""
    return np.median(_pooled(scores), axis=-1)


STATISTICS: dict[str, Statistic] = {"iqm": iqm, "mean": mean, "median": median}


def as_matrix(scores: np.ndarray) -> np.ndarray:
    """A ``(runs, tasks)`` float matrix; a 1-D array is one task of several runs."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim == 1:
        scores = scores[:, None]
    if scores.ndim != 2 or scores.shape[0] < 1 or scores.shape[1] < 1:
        raise ValueError(f"scores: expected a (runs, tasks) matrix, got shape {scores.shape}")
    if not np.isfinite(scores).all():
        raise ValueError("scores: every entry must be finite (drop runs without a score first)")
    return scores


def stratified_resample_indices(
    num_runs: int, num_tasks: int, reps: int, rng: np.random.Generator
) -> np.ndarray:
    """Run indices ``(reps, num_runs, num_tasks)``: each cell drawn independently, per task."""
    return rng.integers(0, num_runs, size=(reps, num_runs, num_tasks))


def stratified_bootstrap(
    scores: np.ndarray,
    statistic: Statistic = iqm,
    reps: int = 50_000,
    seed: int = 0,
    chunk: int = 5_000,
) -> np.ndarray:
    """The statistic of ``reps`` stratified bootstrap replicates of ``scores``."""
    scores = as_matrix(scores)
    runs, tasks = scores.shape
    rng = np.random.default_rng(seed)
    task_index = np.arange(tasks)[None, None, :]
    out = np.empty(reps, dtype=np.float64)
    for begin in range(0, reps, chunk):
        size = min(chunk, reps - begin)
        idx = stratified_resample_indices(runs, tasks, size, rng)
        out[begin : begin + size] = statistic(scores[idx, task_index])
    return out


@dataclass(frozen=True)
class IntervalEstimate:
    """A point estimate with its bootstrap confidence interval."""

    point: float
    low: float
    high: float
    runs: int
    tasks: int

    def format(self, digits: int = 2) -> str:
        return f"{self.point:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def interval_estimate(
    scores: np.ndarray,
    statistic: Statistic = iqm,
    reps: int = 50_000,
    confidence: float = 0.95,
    seed: int = 0,
) -> IntervalEstimate:
    """Point estimate and percentile stratified-bootstrap interval (rliable's defaults)."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")
    if reps < 1:
        raise ValueError(f"reps: expected an integer >= 1, got {reps!r}")
    scores = as_matrix(scores)
    replicates = stratified_bootstrap(scores, statistic, reps=reps, seed=seed)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.percentile(replicates, [100 * alpha, 100 * (1 - alpha)])
    point = float(statistic(scores))
    return IntervalEstimate(point, float(low), float(high), scores.shape[0], scores.shape[1])


# --- exact tests -----------------------------------------------------------------------------


def binomial_test(successes: int, trials: int, rate: float) -> float:
    """Two-sided exact binomial test of ``successes`` of ``trials`` against a known ``rate``.

    The p-value sums the probabilities of every count no more likely than the one observed
    (scipy's ``binomtest``, the usual two-sided exact test); a rate of 0 or 1 gives 1.0 for
    the only possible count and 0.0 for any other. Use it to ask whether a sample (the
    paper's 16 trials) is consistent with an exactly known rate (an exhaustive enumeration):
    the enumeration has no interval, the sample's count is what varies.
    """
    from scipy.stats import binomtest

    if not (isinstance(trials, int | np.integer) and trials >= 1):
        raise ValueError(f"trials: expected an integer >= 1, got {trials!r}")
    if not (isinstance(successes, int | np.integer) and 0 <= successes <= trials):
        raise ValueError(f"successes: expected an integer in [0, {trials}], got {successes!r}")
    if not (np.isfinite(rate) and 0.0 <= rate <= 1.0):
        raise ValueError(f"rate: expected a probability in [0, 1], got {rate!r}")
    if rate in (0.0, 1.0):
        return 1.0 if successes == round(rate * trials) else 0.0
    return float(binomtest(int(successes), int(trials), float(rate)).pvalue)
