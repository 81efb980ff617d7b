"""``aimem study``: the shipped spec, and a small study's report end to end."""

import json
from pathlib import Path

import numpy as np
import pytest

from experiments import cli
from experiments.stats import interval_estimate, mean
from experiments.study import load_study, shipped_spec_text

SMALL = """
name = "small study"
seeds = 3
[fixed]
episodes = 3
[[grid.cell]]
name = "joint"
controller = "joint-immune"
[[grid.cell]]
name = "private"
controller = "per-robot-private"
[[grid.cell]]
name = "oracle"
controller = "oracle"
[[grid.scenario]]
name = "cardinal"
env.start = "cardinal"
[[grid.scenario]]
name = "random"
env.start = "random"
[report]
pairs = [["joint", "private"], ["oracle", "joint"]]
"""


def test_the_shipped_study_has_every_cell_scenario_and_at_least_20_seeds():
    spec, pairs, _ = load_study(shipped_spec_text(), "study.toml")
    cells = {label for label, _ in next(a for a in spec.axes if a.name == "cell").choices()}
    assert {"joint", "per-robot", "per-robot common-seed", "per-robot private"} <= cells
    assert {"per-robot coupled", "per-robot lossy", "joint no-network", "random", "oracle"} <= cells
    assert "per-robot last-step" in cells
    assert len(spec.seeds) >= 20
    trials = spec.trials()
    assert {t.fields.get("env.start") for t in trials} == {"cardinal", "random"}
    assert {t.fields.get("env.obs_noise", 0.0) for t in trials} == {0.0, 0.1}
    assert any("env.obstacles" in t.fields for t in trials)
    assert all(a in cells and b in cells for a, b in pairs)


def test_the_study_refuses_a_pair_of_unknown_cells():
    with pytest.raises(ValueError, match="pairs"):
        load_study(SMALL.replace('["oracle", "joint"]', '["oracle", "nobody"]'), "x.toml")


def test_a_small_study_writes_its_report_from_the_aggregate(tmp_path):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL)
    out = tmp_path / "study"
    argv = ["study", "--spec", str(spec), "--out", str(out), "--workers", "1", "--reps", "500"]
    assert cli.main(argv) == 0
    for name in (
        "REPORT.md",
        "study.json",
        "pairs.csv",
        "cells.csv",
        "results.jsonl",
        "success_by_episode.png",
        "intervals.png",
    ):
        assert (out / name).is_file(), name
    analysis = json.loads((out / "study.json").read_text())
    assert analysis["cells"] == ["joint", "private", "oracle"]
    assert analysis["scenarios"] == ["cardinal", "random"]
    oracle = analysis["overall"]["oracle"]["success"]["iqm"]
    assert oracle["point"] == 1.0 and oracle["tasks"] == 2 and oracle["runs"] == 3
    joint_vs_private = analysis["pairs"][0]["success"]
    # P(joint > private) over the 3 x 3 pairs of runs of each of the 2 tasks: 31 of 36.
    improvement = joint_vs_private["probability_of_improvement"]
    assert improvement["point"] == pytest.approx(31 / 36) and improvement["runs"] == 3
    # A - B's interval pairs seed s of A with seed s of B (their episodes start alike),
    # resampled whole (a seed's scenarios together): recomputed from the trials' own scores.
    scores = {}
    for line in (out / "results.jsonl").read_text().splitlines():
        result = json.loads(line)
        key = (result["labels"]["cell"], result["labels"]["scenario"], result["fields"]["seed"])
        scores[key] = result["scores"]["success"]
    differences = np.array(
        [
            [scores["joint", c, s] - scores["private", c, s] for c in ("cardinal", "random")]
            for s in range(3)
        ]
    )
    paired = joint_vs_private["paired_difference"]
    expected = interval_estimate(differences, mean, reps=500, aligned=True)
    assert paired["point"] == pytest.approx(joint_vs_private["difference"])
    assert (paired["point"], paired["ci_low"], paired["ci_high"]) == pytest.approx(
        (expected.point, expected.low, expected.high)
    )
    assert paired["seeds"] == 3
    report = (out / "REPORT.md").read_text()
    assert "| oracle | 1.00 [1.00, 1.00] | 1.00 [1.00, 1.00] |" in report
    assert f"{paired['point']:+.2f} [{paired['ci_low']:+.2f}, {paired['ci_high']:+.2f}]" in report
    assert "joint vs private" in report
    # The report names its own spec, not the shipped study's.
    assert report.startswith("# Study `small study`\n")
    assert f"`aimem study --spec {spec} --out DIR` (spec: `{spec}`)" in report
    # The failed episodes that never left their start, per cell and scenario, from the
    # trials' own episodes.
    from experiments.evaluate import is_still, read_episodes_csv

    counts = {}
    for line in (out / "results.jsonl").read_text().splitlines():
        result = json.loads(line)
        rows = read_episodes_csv(out / "trials" / result["key"] / "episodes.csv")
        key = f"{result['labels']['cell']} | {result['labels']['scenario']}"
        count = counts.setdefault(key, [0, 0, 0])
        count[0] += sum(map(is_still, rows))
        count[1] += sum(not r["success"] for r in rows)
        count[2] += len(rows)
    assert analysis["still"] == counts and len(counts) == 6
    still, failed, played = counts["private | cardinal"]
    assert f"| private | {still} of {failed} ({played}) |" in report
    # A second run finds every trial done and rewrites the same figures.
    assert cli.main(argv) == 0
    again = json.loads((out / "study.json").read_text())
    assert again["overall"] == analysis["overall"] and again["pairs"] == analysis["pairs"]


def test_the_report_pools_only_the_scenarios_its_pool_names(tmp_path):
    """``[report] pool``: the figures over scenarios (IQMs, means, pairs) take the named
    scenarios alone; the per-scenario table keeps every scenario."""
    from experiments.aggregate import score_matrix
    from experiments.study import analyse, layout

    spec_file = tmp_path / "pool.toml"
    spec_file.write_text(SMALL.replace("[report]\n", '[report]\npool = ["random"]\n'))
    out = tmp_path / "study"
    argv = ["study", "--spec", str(spec_file), "--out", str(out), "--workers", "1"]
    assert cli.main([*argv, "--reps", "200"]) == 0
    analysis = json.loads((out / "study.json").read_text())
    assert analysis["scenarios"] == ["cardinal", "random"] and analysis["pooled"] == ["random"]
    spec, pairs, pool = load_study(spec_file.read_text(), "pool.toml")
    assert pool == ["random"]
    _, _, runs = layout(out, spec, spec.trials())
    for cell in analysis["cells"]:
        matrix, _ = score_matrix([runs[cell, "random"]], "success")
        entry = analysis["overall"][cell]["success"]
        assert entry["mean"]["point"] == pytest.approx(matrix.mean()) and entry["iqm"]["tasks"] == 1
    everything = analyse(out, spec, pairs, 200)
    assert everything["pooled"] == ["cardinal", "random"]
    assert everything["overall"]["joint"]["success"]["iqm"]["tasks"] == 2
    report = (out / "REPORT.md").read_text()
    assert "## Every measure over random (IQM" in report
    assert "cardinal appears in the table per scenario only" in report


@pytest.mark.parametrize("pool", ['["nowhere"]', "[]", '["random", "random"]', '"random"', "[1]"])
def test_a_pool_of_other_than_distinct_scenarios_is_refused_naming_it(pool):
    text = SMALL.replace("[report]\n", f"[report]\npool = {pool}\n")
    with pytest.raises(ValueError, match=r"\[report\] pool: expected a list of distinct scen"):
        load_study(text, "x.toml")


def test_the_tuning_set_shares_no_episode_with_any_reported_result():
    """experiments/specs/tuning.toml, where a default is checked, against the study's
    episodes, the reproduction's (base seed 0: Fig. 7 and the cardinal rows draw from
    0..999, the held-out rows are seeded 500,000 + k) and the comparison's."""
    from importlib.resources import files

    from experiments import ablations, fig7, learning
    from experiments.evaluate import episode_seeds

    def seeds_of(spec):
        # Every trial of every cell: its own seed and the reset seeds of its episodes.
        trials = spec.trials()
        trial_seeds = {t.fields["seed"] for t in trials}
        resets = {
            s
            for t in trials
            for s in episode_seeds(t.fields["seed"], t.fields.get("episodes") or 1)
        }
        return trial_seeds, resets

    tuning_text = files("experiments").joinpath("specs/tuning.toml").read_text("utf-8")
    tuning, pairs, _ = load_study(tuning_text, "tuning.toml")
    # Each pair is a default cell against that cell with one default switched, and every
    # alternative cell is in a pair.
    cells = dict(next(a for a in tuning.axes if a.name == "cell").choices())
    assert {"joint", "per-robot"} <= set(cells)
    assert all(not any(k.startswith("immune.") for k in cells[a]) for a, _ in pairs)
    for default, alternative in pairs:
        switched = {k for k in cells[alternative] if k.startswith("immune.")}
        assert cells[alternative]["controller"] == cells[default]["controller"]
        assert len(switched) == 1, (alternative, switched)
    defaults = {a for a, _ in pairs}
    assert defaults == {"joint", "per-robot", "joint, memory off"}
    assert {b for _, b in pairs} == set(cells) - defaults
    study, _, _ = load_study(shipped_spec_text(), "study.toml")
    tuning_trials, tuning_resets = seeds_of(tuning)
    study_trials, study_resets = seeds_of(study)
    reproduction = set(range(fig7.SEEDS_PER_BASE))
    reproduction |= {ablations.HELDOUT_PAIR_SEED + k for k in range(ablations.N_HELDOUT)}
    # docs/comparison: every shipped evaluation's episode seeds, as its config.json lists
    # them (and as its seed and episode count draw them), and the learners' held-out starts.
    root = Path(__file__).resolve().parents[1] / "docs" / "comparison-runs" / "eval"
    comparison = set()
    for path in sorted(root.glob("*/config.json")):
        run = json.loads(path.read_text())
        assert run["episode_seeds"] == episode_seeds(run["seed"], run["episodes"]), path
        comparison |= set(run["episode_seeds"])
    assert len(comparison) >= 20 * 100  # joint-immune: 20 seeds of 100 episodes
    comparison |= {s for seed in range(20) for s in learning.heldout_seeds(seed)}
    used = study_trials | study_resets | reproduction | comparison
    assert len(tuning_resets) == len(tuning.seeds) * tuning.fixed["episodes"]
    assert not (tuning_trials | tuning_resets) & used


def test_a_measure_left_with_one_seed_says_so_once():
    """The overall table names how many seeds a measure kept, once: "(k seeds)" where some
    were left out, or "(1 seed: degenerate)" where one was, not both."""
    from pathlib import Path

    from experiments.study import report

    docs = Path(__file__).resolve().parents[1] / "docs" / "study"
    analysis = json.loads((docs / "study.json").read_text())
    spec, _, _ = load_study(shipped_spec_text(), "study.toml")
    steps = {cell: analysis["overall"][cell]["steps_to_target"] for cell in analysis["cells"]}
    one = [cell for cell, entry in steps.items() if entry["seeds"] == 1]
    some = [cell for cell, entry in steps.items() if 1 < entry["seeds"] < analysis["seeds"]]
    assert one and some  # the shipped study has both kinds
    rows = {  # cell -> its steps to target (after success (mean) and success)
        line.split(" | ")[0][2:]: line.split(" | ")[3]
        for line in report(analysis, spec, None, 2).split("\n## Pairs")[0].splitlines()
        if line.startswith("| ") and " | " in line
    }
    for cell in one:
        assert rows[cell].endswith("] (1 seed: degenerate)"), rows[cell]
    for cell in some:
        assert rows[cell].endswith(f"] ({steps[cell]['seeds']} seeds)"), rows[cell]
    # A run of fewer seeds than the spec's says how to regenerate it: with its --seeds.
    assert " --out DIR` (spec" in report(analysis, spec, None, 2)
    assert " --out DIR --seeds 3` (spec" in report(analysis, spec, None, 2, seeds_flag=3)


def test_seeds_of_a_spec_that_lists_them_are_its_first_n(tmp_path, capsys):
    """--seeds N keeps a listed spec's seeds (the tuning set's are reserved): the first N."""
    spec = "experiments/specs/tuning.toml"
    out = tmp_path / "t"
    assert cli.main(["study", "--spec", spec, "--seeds", "2", "--out", str(out), "--dry-run"]) == 0
    listed = capsys.readouterr().out
    assert "seed=1000" in listed and "seed=1001" in listed and "seed=0 " not in listed
    assert "seed=1002" not in listed
    assert cli.main(["study", "--spec", spec, "--seeds", "21", "--out", str(out)]) == 2
    assert "lists 20 seeds" in capsys.readouterr().err
    assert not out.exists()


def _refused(argv, capsys, named):
    code = cli.main(argv)
    error = capsys.readouterr().err
    assert code == 2, error
    assert error.count("\n") == 1 and named in error and "Traceback" not in error, error


def test_a_pair_listed_twice_is_refused_naming_it(tmp_path, capsys):
    spec = tmp_path / "twice.toml"
    spec.write_text(
        SMALL.replace('["oracle", "joint"]]', '["oracle", "joint"], ["joint", "private"]]')
    )
    out = tmp_path / "study"
    _refused(["study", "--spec", str(spec), "--out", str(out), "--dry-run"], capsys, "listed twice")
    with pytest.raises(ValueError, match=r"\['joint', 'private'\] is listed twice"):
        load_study(spec.read_text(), "x.toml")
    assert not out.exists()


@pytest.mark.parametrize("reps", ["0", "10000001", "1000000000000000"])
def test_reps_beyond_the_bound_of_compare_are_refused_before_anything_runs(tmp_path, capsys, reps):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL)
    out = tmp_path / "study"
    for extra in (["--dry-run"], ["--workers", "1", "--no-progress"]):
        argv = ["study", "--spec", str(spec), "--out", str(out), "--reps", reps, *extra]
        _refused(argv, capsys, "--reps: expected an integer in [1, 10000000]")
    assert not out.exists()


def test_a_controller_of_the_wrong_type_is_refused_by_a_dry_run(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text(SMALL.replace('controller = "oracle"', 'controller = ["oracle"]'))
    out = tmp_path / "study"
    named = "bad.toml: grid.cell[2].controller: expected a registry name (a string)"
    _refused(["study", "--spec", str(spec), "--out", str(out), "--dry-run"], capsys, named)
    assert not out.exists()


def test_a_folder_in_the_place_of_a_report_file_is_refused_before_the_trials_run(tmp_path, capsys):
    spec = tmp_path / "small.toml"
    spec.write_text(SMALL.replace("seeds = 3", "seeds = 1").replace("episodes = 3", "episodes = 1"))
    out = tmp_path / "study"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    (out / "pairs.csv").mkdir()
    results = (out / "results.jsonl").read_bytes()
    argv = ["study", "--spec", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]
    _refused(argv, capsys, "pairs.csv: not a file")
    assert (out / "results.jsonl").read_bytes() == results and not (out / "study.json").exists()


def test_a_paired_difference_over_fewer_seeds_than_either_cell_says_so():
    from experiments.study import format_paired

    paired = {"point": 0.25, "ci_low": 0.1, "ci_high": 0.4, "seeds": 18}
    entry = {"difference": 0.3, "paired_difference": paired, "seeds": [18, 20]}
    assert format_paired(entry) == "+0.30 [+0.10, +0.40] (+0.25 over 18 seeds)"
    entry = {"difference": 0.3, "paired_difference": {**paired, "seeds": 20}, "seeds": [20, 20]}
    assert format_paired(entry) == "+0.30 [+0.10, +0.40]"
    assert format_paired({**entry, "paired_difference": None}) == "+0.30 [n/a]"
