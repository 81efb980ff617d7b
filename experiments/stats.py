"""Every interval and test of the experiments, in one module.

* :func:`clopper_pearson`, :func:`proportion`: the exact interval of a success ratio ``k / n``
  (recognition rates, fig. 7's success and monotone fractions);
* :func:`t_interval`: a mean over seeds with its Student-t interval (fig. 7's per-seed means);
* the rliable estimators below: IQM with a stratified-bootstrap interval
  (:func:`interval_estimate`), the episode-weighted mean of unequal runs with a bootstrap over
  runs (:func:`weighted_mean_estimate`), the probability of improvement
  (:func:`probability_of_improvement`); and :func:`minimum_detectable_difference`, the
  smallest difference of means a comparison of that many seeds can detect.

Aggregate scores over seeds the rliable way (Agarwal et al., NeurIPS 2021), in numpy.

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

Where a row is one seed in every task and a seed plays the same random stream in each (the
study's scenarios: a trial's controller and starts are seeded by its seed alone), the tasks'
scores of a seed are not independent, and resampling each task's runs apart would leave
their covariance out (too narrow an interval where they rise and fall together). With
``aligned=True`` a replicate resamples whole rows instead: ``scores[I_b, :]``, one draw per
row shared by every task (a departure from rliable, which treats tasks as independent).

The random stream differs from rliable's (``numpy.random.default_rng(seed)`` here), so
intervals agree with rliable's to Monte Carlo error, not digit for digit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as scipy_stats
from scipy.stats import beta
from scipy.stats import t as student_t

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
    num_runs: int, num_tasks: int, reps: int, rng: np.random.Generator, aligned: bool = False
) -> np.ndarray:
    """Run indices ``(reps, num_runs, num_tasks)``: each cell drawn independently, per task;
    ``aligned``: one draw per row, the same in every task (whole seeds resampled)."""
    if aligned:
        rows = rng.integers(0, num_runs, size=(reps, num_runs, 1))
        return np.broadcast_to(rows, (reps, num_runs, num_tasks))
    return rng.integers(0, num_runs, size=(reps, num_runs, num_tasks))


def stratified_bootstrap(
    scores: np.ndarray,
    statistic: Statistic = iqm,
    reps: int = 50_000,
    seed: int = 0,
    chunk: int = 5_000,
    aligned: bool = False,
) -> np.ndarray:
    """The statistic of ``reps`` stratified bootstrap replicates of ``scores`` (``aligned``:
    whole rows resampled, see the module docstring)."""
    scores = as_matrix(scores)
    runs, tasks = scores.shape
    rng = np.random.default_rng(seed)
    task_index = np.arange(tasks)[None, None, :]
    out = np.empty(reps, dtype=np.float64)
    for begin in range(0, reps, chunk):
        size = min(chunk, reps - begin)
        idx = stratified_resample_indices(runs, tasks, size, rng, aligned)
        out[begin : begin + size] = statistic(scores[idx, task_index])
    return out


@dataclass(frozen=True)
class IntervalEstimate:
    """A point estimate with its bootstrap confidence interval.

    ``degenerate``: the interval was resampled from a single run, so it is the point itself
    and says nothing about the spread over seeds.
    """

    point: float
    low: float
    high: float
    runs: int
    tasks: int

    @property
    def degenerate(self) -> bool:
        return self.runs < 2

    def format(self, digits: int = 2) -> str:
        text = f"{self.point:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"
        return text + (" (1 seed: degenerate interval)" if self.degenerate else "")

    def as_dict(self) -> dict[str, Any]:
        return {
            "point": self.point,
            "ci_low": self.low,
            "ci_high": self.high,
            "runs": self.runs,
            "tasks": self.tasks,
            "degenerate": self.degenerate,
        }


def interval_estimate(
    scores: np.ndarray,
    statistic: Statistic = iqm,
    reps: int = 50_000,
    confidence: float = 0.95,
    seed: int = 0,
    aligned: bool = False,
) -> IntervalEstimate:
    """Point estimate and percentile stratified-bootstrap interval (rliable's defaults;
    ``aligned``: rows are seeds whose tasks' scores are resampled together)."""
    _check_confidence(confidence, reps)
    scores = as_matrix(scores)
    replicates = stratified_bootstrap(scores, statistic, reps=reps, seed=seed, aligned=aligned)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.percentile(replicates, [100 * alpha, 100 * (1 - alpha)])
    point = float(statistic(scores))
    return IntervalEstimate(point, float(low), float(high), scores.shape[0], scores.shape[1])


def _check_confidence(confidence: float, reps: int) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: expected a number in (0, 1), got {confidence!r}")
    if reps < 1:
        raise ValueError(f"reps: expected an integer >= 1, got {reps!r}")


def weighted_mean_estimate(
    totals: Sequence[float],
    counts: Sequence[float],
    reps: int = 50_000,
    confidence: float = 0.95,
    seed: int = 0,
) -> IntervalEstimate:
    """The pooled mean ``sum(totals) / sum(counts)`` of runs of unequal size, bootstrapped.

    Run ``r`` contributes ``totals[r]`` (e.g. its successes) over ``counts[r]`` items (its
    episodes), so every item counts once however the runs differ in size; the interval
    resamples whole runs (seeds are the unit of replication), percentile method.
    """
    _check_confidence(confidence, reps)
    totals_a = np.asarray(totals, dtype=np.float64)
    counts_a = np.asarray(counts, dtype=np.float64)
    if totals_a.ndim != 1 or totals_a.shape != counts_a.shape or totals_a.size < 1:
        raise ValueError("weighted_mean_estimate: expected two equal, non-empty 1-d sequences")
    if (counts_a <= 0).any() or not np.isfinite(totals_a).all():
        raise ValueError("weighted_mean_estimate: every count must be > 0, every total finite")
    rng = np.random.default_rng(seed)
    n = totals_a.size
    idx = rng.integers(0, n, size=(reps, n))
    replicates = totals_a[idx].sum(axis=1) / counts_a[idx].sum(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.percentile(replicates, [100 * alpha, 100 * (1 - alpha)])
    point = float(totals_a.sum() / counts_a.sum())
    return IntervalEstimate(point, float(low), float(high), n, 1)


def _improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mean over tasks of P(X > Y) + P(X = Y) / 2; ``x`` is ``(..., n, tasks)``, ``y`` alike."""
    greater = (x[..., :, None, :] > y[..., None, :, :]).mean(axis=(-3, -2))
    equal = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (greater + 0.5 * equal).mean(axis=-1)


def probability_of_improvement(
    x: np.ndarray,
    y: np.ndarray,
    reps: int = 10_000,
    confidence: float = 0.95,
    seed: int = 0,
    chunk: int = 1_000,
    aligned: bool = False,
) -> IntervalEstimate:
    """rliable's probability of improvement of X over Y, with a stratified-bootstrap interval.

    ``x`` ``(n, tasks)`` and ``y`` ``(m, tasks)`` are per-run scores on the same tasks. Per
    task, ``P(X > Y)`` is the Mann-Whitney statistic ``U / (n m)`` (ties count one half); the
    estimate is its mean over tasks (rliable's ``probability_of_improvement``). The interval
    resamples the runs of X and of Y independently (X's and Y's draws apart), within each
    task, or with ``aligned`` X's rows whole and Y's rows whole (each a seed in every task).
    """
    _check_confidence(confidence, reps)
    x, y = as_matrix(x), as_matrix(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"probability_of_improvement: tasks differ ({x.shape[1]} vs {y.shape[1]})")
    rng = np.random.default_rng(seed)
    tasks = np.arange(x.shape[1])[None, None, :]
    out = np.empty(reps, dtype=np.float64)
    for begin in range(0, reps, chunk):
        size = min(chunk, reps - begin)
        ix = stratified_resample_indices(x.shape[0], x.shape[1], size, rng, aligned)
        iy = stratified_resample_indices(y.shape[0], y.shape[1], size, rng, aligned)
        out[begin : begin + size] = _improvement(x[ix, tasks], y[iy, tasks])
    alpha = (1.0 - confidence) / 2.0
    low, high = np.percentile(out, [100 * alpha, 100 * (1 - alpha)])
    runs = min(x.shape[0], y.shape[0])
    return IntervalEstimate(float(_improvement(x, y)), float(low), float(high), runs, x.shape[1])


def minimum_detectable_difference(
    x: Sequence[float], y: Sequence[float], alpha: float = 0.05, power: float = 0.8
) -> float | None:
    """The smallest difference of means a two-sided test at ``alpha`` detects with ``power``.

    Welch's t approximation for two independent samples of per-seed scores:
    ``(t_{1-alpha/2, df} + t_{power, df}) * sqrt(s_x^2 / n_x + s_y^2 / n_y)`` with the sample
    standard deviations and the Welch-Satterthwaite degrees of freedom ``df``. None with
    fewer than 2 seeds on a side (no spread to estimate). Where both samples are constant it
    is 0: the seeds show no spread, not that any difference is real.
    """
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if xa.size < 2 or ya.size < 2:
        return None
    if not (0.0 < alpha < 1.0 and 0.0 < power < 1.0):
        raise ValueError(f"alpha, power: expected numbers in (0, 1), got {alpha!r}, {power!r}")
    vx, vy = xa.var(ddof=1) / xa.size, ya.var(ddof=1) / ya.size
    if vx + vy == 0.0:
        return 0.0
    df = (vx + vy) ** 2 / (vx**2 / (xa.size - 1) + vy**2 / (ya.size - 1))
    t = student_t.ppf(1.0 - alpha / 2.0, df) + student_t.ppf(power, df)
    return float(t * np.sqrt(vx + vy))


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) confidence interval of a success ratio ``k / n``."""
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"clopper_pearson: expected 0 <= k <= n and n >= 1, got k={k}, n={n}")
    if not 0 < confidence < 1:
        raise ValueError(f"clopper_pearson: confidence must lie in (0, 1), got {confidence}")
    tail = (1.0 - confidence) / 2.0
    lo = 0.0 if k == 0 else float(beta.ppf(tail, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - tail, k + 1, n - k))
    return lo, hi


def proportion(successes: int, n: int) -> dict[str, Any]:
    """A success ratio with its Clopper-Pearson 95% interval."""
    lo, hi = clopper_pearson(successes, n)
    return {"rate": successes / n, "successes": successes, "n": n, "ci_low": lo, "ci_high": hi}


def t_interval(
    values: Sequence[float], confidence: float = 0.95, lower: float | None = None
) -> dict[str, Any]:
    """Mean of ``values`` with its Student-t confidence interval (None when n < 2).

    ``lower`` clips the interval at a bound the quantity cannot cross (0 for a count).
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"t_interval: expected a non-empty 1-d sequence, got shape {x.shape}")
    mean_ = float(x.mean())
    if x.size < 2:
        return {"mean": mean_, "ci_low": None, "ci_high": None, "n": int(x.size)}
    half = float(student_t.ppf(0.5 + confidence / 2, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size))
    low = mean_ - half if lower is None else max(lower, mean_ - half)
    return {"mean": mean_, "ci_low": low, "ci_high": mean_ + half, "n": int(x.size)}


# --- exact tests -----------------------------------------------------------------------------


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar test of paired successes: ``only_a`` pairs where A alone
    succeeded, ``only_b`` where B alone did; the pairs where both or neither did carry no
    information. The binomial test of ``only_a`` of the discordant pairs against 1/2; 1.0
    when there are none."""
    for name, value in (("only_a", only_a), ("only_b", only_b)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
            raise ValueError(f"mcnemar_exact: {name} must be an integer >= 0, got {value!r}")
    if only_a + only_b == 0:
        return 1.0
    return binomial_test(only_a, only_a + only_b, 0.5)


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
