"""`aimem traces`: several traced runs pooled, each run's figures, and the gap across runs."""

import csv
import itertools
import json
import shutil

import pytest

from experiments import cli
from experiments.stats import t_interval

BASE = [
    "evaluate",
    "--controller",
    "joint-immune-nomemory",
    "--episodes",
    "6",
    "--frozen",
    "2",
    "--trace",
]


@pytest.fixture(scope="module")
def traced(tmp_path_factory):
    """Three traced runs of one learner (seeds 5, 3, 4) and one of another."""
    root = tmp_path_factory.mktemp("traced")
    for seed in (5, 3, 4):
        out = root / f"s{seed}"
        assert cli.main([*BASE, "--seed", str(seed), "--out", str(out)]) == 0
    other = ["--immune", "network.persistence=antigen", "--label", "restarted"]
    assert cli.main([*BASE, *other, "--seed", "3", "--out", str(root / "restarted")]) == 0
    return root


def _passes(path):
    """(passes, passes with forward) over a trace.csv's learner's own episodes, counted here
    from the rows: runs of a cell's decisions where forward's stimulation is highest alone."""
    with open(path, newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if r["phase"] in ("primary", "secondary")]
    passes = taken = 0
    key = lambda r: (r["episode"], r["cell"])  # noqa: E731
    for _, decisions in itertools.groupby(sorted(rows, key=key), key):
        flags = []
        for r in sorted(decisions, key=lambda r: int(r["step"])):
            m = [float(r[f"stimulation_{i}"]) for i in range(4)]
            flags.append((m[2] > max(m[0], m[1], m[3]), r["behaviour"] == "2"))
        for favoured, run in itertools.groupby(flags, lambda f: f[0]):
            if favoured:
                passes += 1
                taken += any(chosen for _, chosen in run)
    return passes, taken


def test_traces_pools_the_runs_and_sets_them_side_by_side(traced, tmp_path, capsys):
    from experiments.traces import across, pool, report, run_row

    runs = [traced / f"s{seed}" for seed in (5, 3, 4)]
    out = tmp_path / "pooled"
    assert cli.main(["traces", *map(str, runs), "--out", str(out)]) == 0
    assert "3 runs of joint-immune-nomemory" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["runs"]
    assert [r["seed"] for r in rows] == [3, 4, 5]  # in seed order, whatever the order given
    for row in rows:
        run = traced / f"s{row['seed']}"
        own = json.loads((run / "summary.json").read_text())["trace"]
        assert row["trace"] == own
        assert (row["passes"], row["passes_taken"]) == _passes(run / "trace.csv")
        assert row["episodes"] == 6
    # Pooled counts are the runs' added up, group by group.
    for entry in summary["pooled"]:
        parts = [
            e
            for r in rows
            for e in r["trace"]
            if (e["episodes"], e["outcome"]) == (entry["episodes"], entry["outcome"])
        ]
        assert entry["count"] == sum(e["count"] for e in parts)
        assert entry["forward_passes"] == sum(e["forward_passes"] for e in parts)
        assert sum(entry["forward_taken_at"].values()) == entry["forward_passes_taken"]
        assert sum(map(sum, entry["forward_gap_bins"].values())) == entry["forward_passes"]
    # Everything the folder holds follows from the runs' own summaries.
    recomputed = [run_row(dict(r, run=r["run"])) for r in rows]
    assert json.loads(json.dumps(recomputed)) == rows
    assert summary["pooled"] == json.loads(json.dumps(pool([r["trace"] for r in rows])))
    both = [r for r in rows if r["gap_taken"] is not None and r["gap_missed"] is not None]
    gap = summary["across"]
    assert gap == json.loads(json.dumps(across(rows)))
    assert gap["runs"] == len(both) == 3  # these seeds have passes of both kinds
    expected = t_interval([r["gap_missed"] - r["gap_taken"] for r in both])
    assert gap["difference"]["mean"] == pytest.approx(expected["mean"])
    assert gap["difference"]["ci_low"] == pytest.approx(expected["ci_low"])
    text = (out / "REPORT.md").read_text()
    assert text == report(summary["label"], rows, summary["pooled"], gap)
    assert "| 3 | 6 |" in text and "## Pooled over the runs" in text
    assert (out / "gaps.png").stat().st_size > 0


def test_merge_adds_counts_and_merges_histograms(traced):
    from experiments.traces import merge

    # The fields of an entry as aimem evaluate --trace writes them, every count set to 1.
    written = json.loads((traced / "s3" / "summary.json").read_text())["trace"][0]
    counts = {k: 1 for k, v in written.items() if isinstance(v, int | float)}

    def entry(outcome, passes, taken, bins):
        return {
            **written,
            **counts,
            "outcome": outcome,
            "forward_passes": passes,
            "forward_passes_taken": taken,
            "forward_taken_at": {str(k): 1 for k in range(1, taken + 1)},
            "forward_missed": {"4": passes - taken},
            "forward_gap_bins": bins,
        }

    merged = merge(
        [entry("still", 3, 0, {"7": [3, 0]}), entry("success", 4, 2, {"3": [0, 2], "10": [2, 0]})]
    )
    assert merged["outcome"] == "still" and merged["count"] == 2
    assert (merged["forward_passes"], merged["forward_passes_taken"]) == (7, 2)
    assert merged["forward_taken_at"] == {"1": 1, "2": 1}
    assert merged["forward_missed"] == {"4": 5}
    assert merged["forward_gap_bins"] == {"3": [0, 2], "7": [3, 0], "10": [2, 0]}
    assert list(merged["forward_gap_bins"]) == ["3", "7", "10"]  # numeric order


@pytest.mark.parametrize(
    "case, expected",
    [
        ("untraced", "holds no decision trace"),
        ("two learners", "expected runs of one learner, got 'joint-immune-nomemory', 'restarted'"),
        ("seed twice", "two runs of seed 3"),
        ("out in a run", "lies in the run"),
        ("not a folder", "is not a folder"),
        ("a count not a number", "trace entry 0: decisions must be a number >= 0, got 'x'"),
        ("a histogram's counts", "trace entry 0: forward_gap_bins must map integers to"),
        ("summary not JSON", "summary.json"),
    ],
)
def test_traces_refuses_bad_runs_in_one_line(traced, tmp_path, capsys, case, expected):
    out = tmp_path / "pooled"
    runs = [traced / "s3", traced / "s4"]
    if case == "untraced":
        plain = tmp_path / "plain"
        argv = [a for a in BASE if a != "--trace"]
        assert cli.main([*argv, "--seed", "1", "--out", str(plain)]) == 0
        capsys.readouterr()
        runs.append(plain)
    elif case == "two learners":
        runs = [traced / "s4", traced / "restarted"]
    elif case == "seed twice":
        shutil.copytree(traced / "s3", tmp_path / "copy")
        runs = [traced / "s3", tmp_path / "copy"]
    elif case == "out in a run":
        out = traced / "s3" / "pooled"
    elif case == "not a folder":
        runs.append(tmp_path / "absent")
    else:
        broken = tmp_path / "broken"
        shutil.copytree(traced / "s5", broken)
        summary = json.loads((broken / "summary.json").read_text())
        if case == "a count not a number":
            summary["trace"][0]["decisions"] = "x"
        elif case == "a histogram's counts":
            summary["trace"][0]["forward_gap_bins"] = {"3": [1]}
        text = json.dumps(summary) if case != "summary not JSON" else "{not json"
        (broken / "summary.json").write_text(text)
        runs.append(broken)
    assert cli.main(["traces", *map(str, runs), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err
    assert not out.exists()
