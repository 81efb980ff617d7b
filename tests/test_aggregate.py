"""One aggregate definition: evaluate, compare and sweep give the same numbers for the same runs."""

import json
from pathlib import Path

import pytest

from experiments import cli
from experiments.aggregate import cell_figures, memory_episodes, run_parts, run_scores
from experiments.compare import compare
from experiments.evaluate import read_episodes_csv, summarise


def episode(success, steps=30, efficiency=None, drop=False, increases=0, memory=None):
    return {
        "success": success,
        "steps": steps,
        "path_efficiency": (0.8 if success else 0.0) if efficiency is None else efficiency,
        "rod_dropped": drop,
        "hazard": False,
        "distance_increases": increases,
        "memory_size": memory,
    }


def test_unequal_runs_pool_every_episode_once():
    short = [episode(True), episode(True)]
    long = [episode(False, drop=True)] * 6
    figures = cell_figures([short, long], reps=500)
    assert figures["success"].pooled.point == pytest.approx(2 / 8)  # not (1 + 0) / 2
    assert figures["success"].iqm.point == pytest.approx(0.5)  # the seeds' scores 1 and 0
    assert figures["rod_drops"].pooled.point == pytest.approx(6 / 8)
    assert figures["steps_to_target"].runs == 1  # the long run has no success


def test_a_single_run_says_its_intervals_are_degenerate():
    figures = cell_figures([[episode(True), episode(False)]], reps=200)
    est = figures["success"].pooled
    assert est.degenerate and (est.low, est.point, est.high) == (0.5, 0.5, 0.5)
    assert "degenerate" in est.format()
    assert not cell_figures([[episode(True)], [episode(False)]], reps=200)["success"].iqm.degenerate


def test_memory_stops_growing_after_its_last_growth_and_is_none_without_a_memory():
    sizes = [2, 3, 3, 4, 4, 4]
    assert memory_episodes([episode(True, memory=s) for s in sizes]) == 4
    assert memory_episodes([episode(True, memory=0)] * 3) == 0
    assert memory_episodes([episode(True)] * 3) is None
    assert run_parts([episode(True)] * 3)["memory_episodes"] == (0.0, 0)


def test_secondary_monotone_counts_secondary_episodes_without_a_rise():
    rows = [episode(True, increases=3), episode(True, increases=0), episode(False, increases=2)]
    assert run_scores(rows)["secondary_monotone"] == pytest.approx(0.5)


def test_evaluate_and_compare_give_the_same_numbers_for_the_same_folders(tmp_path):
    folders = []
    for seed in (0, 1):
        out = tmp_path / f"shared_{seed}"
        argv = f"evaluate --controller per-robot-shared --episodes 12 --seed {seed} --out {out}"
        assert cli.main(argv.split()) == 0
        folders.append(out)
    for folder in folders:  # one folder: compare's pooled figures are evaluate's summary
        summary = json.loads((folder / "summary.json").read_text())
        row = compare([folder], tmp_path / f"cmp_{folder.name}", reps=500)[0][0]
        assert row["success_rate_pooled"] == pytest.approx(summary["success_rate"])
        assert row["success"].point == pytest.approx(summary["success_rate"])
        assert row["steps_to_target_pooled"] == pytest.approx(summary["steps_to_target"])
        assert row["path_efficiency_pooled"] == pytest.approx(summary["path_efficiency"])
        assert row["rod_drops_per_episode"] == pytest.approx(summary["rod_drop_rate"])
        drops = row["rod_drops"]  # the same mean, with its interval over seeds
        assert drops.point == pytest.approx(summary["rod_drop_rate"])
        assert drops.low <= drops.point <= drops.high
        report = (tmp_path / f"cmp_{folder.name}" / "REPORT.md").read_text()
        assert "one seed, so its intervals are degenerate" in report
    both = compare(folders, tmp_path / "cmp_both", reps=500)[0][0]
    rows = [r for f in folders for r in read_episodes_csv(f / "episodes.csv")]
    assert both["success_rate_pooled"] == pytest.approx(summarise(rows)["success_rate"])
    drops = [summarise(read_episodes_csv(f / "episodes.csv"))["rod_drop_rate"] for f in folders]
    assert both["rod_drops"].low <= min(drops) + 1e-12  # resamples of the two seeds
    assert both["rod_drops"].high >= max(drops) - 1e-12
    assert not both["degenerate"]


def test_compare_on_sweep_trial_folders_gives_the_sweep_cells_figures(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('seeds = 3\n[fixed]\nepisodes = 4\ncontroller = "per-robot-shared"\n')
    out = tmp_path / "sweep"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "1"]) == 0
    cell = json.loads((out / "cells.json").read_text())["cells"][0]["figures"]
    row = compare(sorted((out / "trials").iterdir()), tmp_path / "cmp", reps=500)[0][0]
    assert row["success_rate_pooled"] == pytest.approx(cell["success"]["pooled"]["point"])
    assert row["success"].point == pytest.approx(cell["success"]["iqm"]["point"])


def _scored_episode(success, steps, efficiency, increases=0):
    return {
        "success": success,
        "steps": steps,
        "path_efficiency": efficiency,
        "rod_dropped": False,
        "hazard": False,
        "distance_increases": increases,
        "memory_size": None,
    }


def test_run_scores_take_each_measure_over_its_own_episodes():
    # steps to target over successes; path efficiency over the starts the oracle solves (a
    # NaN one is left out, a failed one counts 0); distance increases per episode.
    from experiments.aggregate import run_scores

    rows = [
        _scored_episode(True, 30, 0.8, 3),
        _scored_episode(False, 300, float("nan"), 2),
        _scored_episode(False, 300, 0.0, 0),
    ]
    scores = run_scores(rows)
    assert scores["steps_to_target"] == 30
    assert scores["path_efficiency"] == pytest.approx(0.4)
    assert scores["distance_increases"] == pytest.approx(5 / 3)


def test_the_success_column_is_the_iqm_over_seeds_and_success_mean_the_pooled_rate():
    from experiments.compare import Evaluation, summarise_controller
    from experiments.stats import iqm

    rates = [[False] * 8, [True] * 2, [True, False], [True] * 4, [True] * 3 + [False]]
    runs = [
        Evaluation("x", s, [_scored_episode(v, 30, 0.5) for v in r], Path("."))
        for s, r in enumerate(rates)
    ]
    row = summarise_controller("x", runs, reps=200, seed=0, trainings=[])
    scores = [sum(r) / len(r) for r in rates]
    pooled = sum(map(sum, rates)) / sum(map(len, rates))
    assert row["success"].point == pytest.approx(float(iqm([[s] for s in scores])))
    assert row["success_mean"].point == pytest.approx(pooled)
    assert abs(row["success"].point - pooled) > 0.05
