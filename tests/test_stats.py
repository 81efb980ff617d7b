"""IQM and the stratified bootstrap, checked against scipy and against rliable's own definitions."""

import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from experiments.stats import (
    as_matrix,
    interval_estimate,
    iqm,
    mean,
    median,
    stratified_bootstrap,
    stratified_resample_indices,
)

# rliable's library_test fixture: 5 runs x 16 tasks.
RLIABLE_X = np.arange(5 * 16).reshape(5, 16)


def test_iqm_is_the_mean_of_the_middle_half_pooled_over_runs_and_tasks():
    assert iqm(np.arange(1, 9)[:, None]) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm(RLIABLE_X) == pytest.approx(39.5)  # the middle 40 of 0..79
    rng = np.random.default_rng(0)
    scores = rng.normal(size=(7, 3))
    # rliable's aggregate_iqm is scipy's 25% trimmed mean over all scores.
    assert iqm(scores) == pytest.approx(scipy_stats.trim_mean(scores, 0.25, axis=None))
    assert mean(scores) == pytest.approx(scores.mean())
    assert median(scores) == pytest.approx(np.median(scores))


def test_iqm_ignores_outliers_that_move_the_mean():
    scores = np.array([0.9, 0.9, 0.95, 1.0, 1.0, 1.0, 0.0, 0.0])[:, None]
    scores[-1] = -100.0
    assert iqm(scores) == pytest.approx(np.mean([0.9, 0.9, 0.95, 1.0]))
    assert mean(scores) < 0


def test_statistics_apply_to_a_stack_of_replicates():
    rng = np.random.default_rng(1)
    stack = rng.normal(size=(4, 6, 2))
    assert np.allclose(iqm(stack), [iqm(m) for m in stack])


def test_stratified_resampling_draws_runs_within_each_task():
    rng = np.random.default_rng(2)
    # Task j's scores all lie in [10 j, 10 j + 1): a draw across tasks would show.
    scores = np.array([[10 * j + 0.1 * i for j in range(4)] for i in range(6)])
    idx = stratified_resample_indices(6, 4, 200, rng)
    resampled = scores[idx, np.arange(4)[None, None, :]]
    assert resampled.shape == (200, 6, 4)
    for j in range(4):
        assert np.isin(resampled[:, :, j], scores[:, j]).all()
    # Cells are independent: some replicate repeats a run within a task.
    assert any(len(set(idx[b, :, 0])) < 6 for b in range(200))


def test_interval_contains_the_point_estimate_as_in_rliable_library_test():
    for statistic in (iqm, mean, median):
        estimate = interval_estimate(RLIABLE_X, statistic, reps=100, seed=0)
        assert estimate.low < estimate.point < estimate.high
        assert (estimate.runs, estimate.tasks) == (5, 16)


def test_one_task_percentile_interval_matches_scipy_bootstrap():
    rng = np.random.default_rng(3)
    scores = rng.normal(10.0, 2.0, size=30)
    ours = interval_estimate(scores, mean, reps=20_000, seed=4)
    theirs = scipy_stats.bootstrap(
        (scores,), np.mean, n_resamples=20_000, method="percentile", confidence_level=0.95, rng=5
    ).confidence_interval
    # Monte Carlo error of a 2.5% percentile with 20k replicates is well under 0.05 here.
    assert ours.low == pytest.approx(theirs.low, abs=0.05)
    assert ours.high == pytest.approx(theirs.high, abs=0.05)


def test_identical_runs_give_a_zero_width_interval():
    estimate = interval_estimate(np.full((5, 4), 0.75), iqm, reps=500)
    assert (estimate.point, estimate.low, estimate.high) == (0.75, 0.75, 0.75)


def test_the_bootstrap_is_reproducible_from_its_seed():
    scores = np.random.default_rng(6).random((5, 3))
    a = stratified_bootstrap(scores, iqm, reps=1000, seed=7)
    b = stratified_bootstrap(scores, iqm, reps=1000, seed=7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, stratified_bootstrap(scores, iqm, reps=1000, seed=8))


def test_bad_scores_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="finite"):
        as_matrix([1.0, np.nan])
    with pytest.raises(ValueError, match="matrix"):
        as_matrix(np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="confidence"):
        interval_estimate([1.0, 2.0], confidence=1.5)


def test_probability_of_improvement_is_the_mann_whitney_fraction_averaged_over_tasks():
    from experiments.stats import probability_of_improvement

    x = np.array([[1.0], [3.0]])
    y = np.array([[0.0], [2.0]])
    est = probability_of_improvement(x, y, reps=2000)
    assert est.point == pytest.approx(0.75)  # 1>0, 3>0, 3>2 of four pairs
    assert est.low <= est.point <= est.high
    same = np.array([[0.5, 1.0], [0.5, 1.0]])
    assert probability_of_improvement(same, same, reps=100).point == pytest.approx(0.5)
    # Two tasks: one always better, one always worse: even.
    a, b = np.array([[1.0, 0.0]] * 3), np.array([[0.0, 1.0]] * 3)
    assert probability_of_improvement(a, b, reps=100).point == pytest.approx(0.5)
    with pytest.raises(ValueError, match="tasks"):
        probability_of_improvement(a, b[:, :1])


def test_minimum_detectable_difference_follows_welchs_power_formula():
    from experiments.stats import minimum_detectable_difference

    x, y = [0.0, 1.0, 0.0, 1.0], [1.0, 1.0, 0.0, 0.0, 1.0, 1.0]
    vx, vy = np.var(x, ddof=1) / 4, np.var(y, ddof=1) / 6
    df = (vx + vy) ** 2 / (vx**2 / 3 + vy**2 / 5)  # Welch-Satterthwaite
    t = scipy_stats.t.ppf(0.975, df) + scipy_stats.t.ppf(0.8, df)
    expected = t * np.sqrt(vx + vy)
    assert minimum_detectable_difference(x, y) == pytest.approx(expected)
    # Wider than the normal approximation at few seeds; more seeds detect smaller differences.
    z = scipy_stats.norm.ppf(0.975) + scipy_stats.norm.ppf(0.8)
    assert expected > z * np.sqrt(vx + vy)
    assert minimum_detectable_difference(x * 4, y * 4) < expected
    assert minimum_detectable_difference([1.0], y) is None
    assert minimum_detectable_difference([1.0, 1.0], [0.5, 0.5]) == 0.0


def test_an_aligned_bootstrap_resamples_whole_rows():
    from experiments.stats import interval_estimate, probability_of_improvement

    rng = np.random.default_rng(0)
    seeds = rng.normal(size=(20, 1))
    # Three tasks that rise and fall together by seed (a seed's stream is the same in each).
    together = seeds + 0.1 * rng.normal(size=(20, 3))
    # Rows whole: the mean over tasks of a resample is the mean of its rows' means, so the
    # interval is that of the row means as one task (the same draws from the same seed).
    aligned = interval_estimate(together, mean, reps=2000, seed=3, aligned=True)
    rows = interval_estimate(together.mean(axis=1, keepdims=True), mean, reps=2000, seed=3)
    assert (aligned.low, aligned.high) == pytest.approx((rows.low, rows.high))
    # Each task apart drops the covariance: an interval about 1/sqrt(3) as wide.
    apart = interval_estimate(together, mean, reps=2000, seed=3)
    ratio = (aligned.high - aligned.low) / (apart.high - apart.low)
    assert 1.4 < ratio < 2.0, ratio
    # One task: the two resamplings are the same draws.
    one = together[:, :1]
    assert interval_estimate(one, reps=500, aligned=True) == interval_estimate(one, reps=500)
    x, y = together, together - 0.3
    wide = probability_of_improvement(x, y, reps=500, aligned=True)
    narrow = probability_of_improvement(x, y, reps=500)
    assert wide.point == narrow.point
    assert wide.high - wide.low > narrow.high - narrow.low


def test_weighted_mean_counts_every_item_once_and_resamples_whole_runs():
    from experiments.stats import weighted_mean_estimate

    est = weighted_mean_estimate([2, 0], [2, 6], reps=2000)
    # Resamples of the two runs: 1 (the first twice), 0 (the second twice) or 2/8, a quarter
    # of the time each of the first two: the 95% interval spans both.
    assert est.point == pytest.approx(0.25) and est.low == 0.0 and est.high == 1.0
    assert est.runs == 2 and not est.degenerate
    single = weighted_mean_estimate([3], [4], reps=100)
    assert single.degenerate and single.low == single.high == pytest.approx(0.75)
    with pytest.raises(ValueError, match="count"):
        weighted_mean_estimate([1], [0])


def test_every_interval_lives_in_stats_and_the_old_homes_reexport_it():
    from experiments import fig7, recognition, stats

    assert recognition.clopper_pearson is stats.clopper_pearson
    assert fig7.t_interval is stats.t_interval and fig7.proportion is stats.proportion
    np.testing.assert_allclose(stats.clopper_pearson(14, 16), (0.617, 0.984), atol=5e-4)


def test_the_exact_mcnemar_test_reads_only_the_discordant_pairs():
    from experiments.stats import mcnemar_exact

    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 6) == pytest.approx(2 * 0.5**6)  # all six discordant one way
    assert mcnemar_exact(6, 0) == mcnemar_exact(0, 6)
    assert mcnemar_exact(np.int64(6), np.sum([False])) == mcnemar_exact(6, 0)  # numpy counts
    assert mcnemar_exact(3, 3) == pytest.approx(1.0)
    assert mcnemar_exact(1, 9) == pytest.approx(2 * 11 / 2**10)  # P(X <= 1) twice, n = 10
    with pytest.raises(ValueError, match="only_a"):
        mcnemar_exact(-1, 2)


def test_a_row_is_tested_against_the_first_row_on_the_same_pairs():
    from experiments.ablations import paired_test

    reference = {"pair_success": {"primary": [True] * 6 + [False], "secondary": [True] * 7}}
    row = {"pair_success": {"primary": [False] * 6 + [True], "secondary": [True] * 7}}
    test = paired_test(row, reference)
    assert (test["primary"]["only_row"], test["primary"]["only_default"]) == (1, 6)
    assert test["primary"]["p"] == pytest.approx(2 * 8 / 2**7)
    assert test["secondary"] == {"only_row": 0, "only_default": 0, "p": 1.0}


def test_t_interval_upper_bound_is_the_mean_plus_the_half_width():
    from experiments.stats import t_interval

    high = t_interval([1.0, 2.0, 3.0])["ci_high"]
    assert high == pytest.approx(2.0 + 4.302653 / math.sqrt(3), rel=1e-6)


def test_weighted_bootstrap_replicates_are_ratios_of_sums():
    # Replicates: both runs the first -> 1, both the second -> 0, one each -> 2/8 (half the
    # time): the 30% interval around the median is 2/8 alone, not a mean of ratios (0.5).
    from experiments.stats import weighted_mean_estimate

    est = weighted_mean_estimate([2, 0], [2, 6], reps=2000, confidence=0.3)
    assert est.low == est.high == pytest.approx(0.25)


def test_probability_of_improvement_is_degenerate_when_either_side_has_one_run():
    from experiments.stats import probability_of_improvement

    assert probability_of_improvement([[1.0]], [[0.0], [1.0], [2.0]], reps=100).degenerate
