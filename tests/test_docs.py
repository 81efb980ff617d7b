"""The README's result tables quote the committed result files (docs/), cell for cell."""

import csv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _rows(path: Path) -> dict[str, dict[str, str]]:
    with open(path, newline="") as handle:
        return {row["controller"]: row for row in csv.DictReader(handle)}


def _readme_rows(header: str) -> dict[str, list[str]]:
    """The README table under the header line ``header``: its cells by first-column name."""
    lines = (ROOT / "README.md").read_text().splitlines()
    start = lines.index(header) + 2
    rows = {}
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        rows[cells[0].strip("`")] = cells
    return rows


def _at_least(text: str) -> str:
    return text.replace(">=", "\N{GREATER-THAN OR EQUAL TO}")


def _log_auc(controller: str) -> str:
    """A learner's log AUC as the README quotes it: two decimals of comparison.json's IQM,
    interval and ceiling (not of the report's three-decimal text, which would round twice)."""
    import json

    comparison = json.loads((ROOT / "docs" / "comparison" / "comparison.json").read_text())
    [row] = [r for r in comparison["sample_cost"] if r["controller"] == controller]
    auc = row["auc_log"]
    return (
        f"{auc['iqm']:.2f} [{auc['ci_low']:.2f}, {auc['ci_high']:.2f}] "
        f"({row['auc_log_ceiling']:.2f})"
    )


# Per README table of the comparison: its header line, the docs/comparison CSV it quotes, and
# a row's expected cells after the first (None: a column the CSV does not hold).
COMPARISON_TABLES = {
    "sample cost": (
        "| learner | what it learns from | seeds | reached 90% | sample cost (env steps) "
        "| learning steps before that window | log AUC (its ceiling) "
        "| last success (mean [95% CI]) | frozen success, held-out starts (mean [95% CI]) |",
        "sample_cost.csv",
        lambda row: [
            None,
            row["seeds"],
            row["reached_90"],
            _at_least(row["sample_cost_iqm_ci"]),
            _at_least(row["before_window_iqm_ci"]),
            _log_auc(row["controller"]),
            row["final_success"],
            row["frozen_success"],
        ],
    ),
    "final performance": (
        "| controller | seeds | success (mean [95% CI]) | steps to target (IQM [95% CI]) "
        "| path efficiency (IQM [95% CI]) | rod drops / episode (mean [95% CI]) |",
        "comparison.csv",
        lambda row: [
            row["seeds"],
            row["success_mean_ci"],
            row["steps_to_target_iqm_ci"],
            row["path_efficiency_iqm_ci"],
            row["rod_drops_per_episode"],
        ],
    ),
}


@pytest.mark.parametrize("table", list(COMPARISON_TABLES))
def test_the_readme_comparison_tables_are_docs_comparison(table):
    header, name, expected_cells = COMPARISON_TABLES[table]
    readme = _readme_rows(header)
    committed = _rows(ROOT / "docs" / "comparison" / name)
    assert set(readme) == set(committed)
    for controller, cells in readme.items():
        expected = expected_cells(committed[controller])
        quoted = [c for c, e in zip(cells[1:], expected, strict=True) if e is not None]
        assert quoted == [e for e in expected if e is not None], controller


def test_the_readme_study_tables_are_docs_study():
    import json

    study = json.loads((ROOT / "docs" / "study" / "study.json").read_text())

    def interval(cell: dict, digits: int = 2) -> str:
        point, low, high = (f"{cell[key]:.{digits}f}" for key in ("point", "ci_low", "ci_high"))
        return f"{point} [{low}, {high}]"

    header = (
        "| cell | cardinal | held-out random | obstacle | held-out random, noisy "
        "| success over the three (mean) | path efficiency over the three (IQM) "
        "| episodes until memory stops growing (IQM) |"
    )
    readme = _readme_rows(header)
    assert list(readme) == study["cells"]
    assert study["scenarios"] == [
        "cardinal",
        "held-out random",
        "obstacle",
        "held-out random, noisy",
    ]
    # The figures over scenarios pool the three in which every cell reads the same
    # information (the joint cells read noise-free infos in the noisy one).
    assert study["pooled"] == study["scenarios"][:3]
    for name, cells in readme.items():
        overall = study["overall"][name]
        memory = overall.get("memory_episodes", {}).get("iqm")
        expected = [
            interval(study["by_scenario"][f"{name} | {scenario}"]["success"]["pooled"])
            for scenario in study["scenarios"]
        ]
        expected += [
            interval(overall["success"]["mean"]),
            interval(overall["path_efficiency"]["iqm"]),
            interval(memory, 1) if memory else "n/a",
        ]
        assert cells[1:] == expected, name

    pairs = _readme_rows(
        "| A vs B | P(A better on success) [95% CI] | success A - B [paired 95% CI] "
        "| smallest detectable difference |"
    )
    committed = {f"{p['a']} vs {p['b']}": p["success"] for p in study["pairs"]}
    assert set(pairs) == set(committed)
    for name, cells in pairs.items():
        success = committed[name]
        paired = success["paired_difference"]
        assert paired["seeds"] == min(success["seeds"])  # every seed scored: one point
        expected = [
            interval(success["probability_of_improvement"]),
            f"{success['difference']:+.2f} [{paired['ci_low']:+.2f}, {paired['ci_high']:+.2f}]",
            f"{success['minimum_detectable_difference']:.2f}",
        ]
        assert cells[1:] == expected, name


def test_the_readme_learning_table_is_docs_bench_learning():
    learning = (ROOT / "docs" / "bench" / "LEARNING.md").read_text().splitlines()
    rows = [line for line in learning if line.startswith("| ") and not line.startswith("| ---")]
    assert len(rows) == 10  # the header, 8 frame counts, frames/s
    readme = (ROOT / "README.md").read_text().splitlines()
    start = readme.index(rows[0])
    assert readme[start + 2 : start + 2 + len(rows) - 1] == rows[1:]


def _does_not_show(text: str) -> list[str]:
    """The bullets of a report's last section, which must be "What this does not show"."""
    lines = text.splitlines()
    last = max(i for i, line in enumerate(lines) if line.startswith("## "))
    assert lines[last] == "## What this does not show"
    body = [line for line in lines[last + 1 :] if line.strip()]
    assert all(line.startswith("- **") for line in body), body
    return body


def _reproduce_report(tmp_path: Path) -> str:
    """docs/reproduce's REPORT.md as this code writes it from the committed metrics.json."""
    import json

    from experiments import reproduce

    metrics = json.loads((ROOT / "docs" / "reproduce" / "metrics.json").read_text())
    reproduce.write_report(tmp_path / "REPORT.md", metrics)
    return (tmp_path / "REPORT.md").read_text()


@pytest.mark.parametrize(
    "report",
    [
        "reproduce/REPORT.md",
        "comparison/REPORT.md",
        "bench/REPORT.md",
        "bench/LEARNING.md",
        "equivalence/REPORT.md",
    ],
)
def test_every_report_ends_with_what_it_does_not_show(report, tmp_path):
    """Each report's last section says what it does not show, in 3 to 6 bullets. The bench's
    and the comparison's committed copies are their generators' output (tests/test_bench.py,
    `aimem compare`); docs/reproduce is checked as its generator writes it from metrics.json."""
    if report.startswith("reproduce/"):
        text = _reproduce_report(tmp_path)
    else:
        text = (ROOT / "docs" / report).read_text()
    assert 3 <= len(_does_not_show(text)) <= 6


def test_the_readme_tuning_table_is_docs_tuning():
    import json

    from readme_tables import tuning_table

    study = json.loads((ROOT / "docs" / "tuning" / "study.json").read_text())
    assert "\n".join(tuning_table(study)) in (ROOT / "README.md").read_text()


def test_the_readme_benchmarl_speed_is_docs_benchmarl_speed():
    import json

    rates = [
        json.loads((ROOT / "docs" / "benchmarl-speed" / name / "summary.json").read_text())[
            "frames_per_s"
        ]
        for name in ("aimem", "benchmarl")
    ]
    readme = " ".join((ROOT / "README.md").read_text().split())
    expected = (
        f"printed {rates[0]:,.0f} frames/s for ours and {rates[1]:,.0f} frames/s for BenchMARL "
        f"({rates[0] / rates[1]:.1f}× slower"
    )
    assert expected in readme


def test_the_readme_summary_quotes_figures_the_sections_below_give():
    """Every interval of "What it finds" appears again further down the README, in the
    tables and text the other tests check against docs/ (a summary that drifts fails)."""
    import re

    readme = (ROOT / "README.md").read_text()
    start = readme.index("## What it finds")
    end = readme.index("\n## ", start + 1)
    summary, rest = readme[start:end], readme[end:]
    figures = re.findall(
        r"[-+]?[\d,.]+%? \[[-+]?[\d,.]+, [-+]?[\d,.]+\]", " ".join(summary.split())
    )
    assert len(figures) >= 10
    flat = " ".join(rest.split())
    missing = [f for f in figures if f not in flat]
    assert not missing, missing


def test_the_readme_frozen_counts_are_docs_comparison():
    """The README's count of how Q-learning's frozen episodes ended is the comparison
    report's (``aimem compare``'s table of them)."""
    from readme_tables import readme_figures

    episodes, success, timeout, dropped = readme_figures(
        r"of its (\d+) frozen episodes (\d+) succeed, (\d+) run out of time and (\d+) drop "
        r"the rod"
    )
    report = (ROOT / "docs" / "comparison" / "REPORT.md").read_text()
    assert f"| q-learning | 20 | {episodes} | {success} | {timeout} | {dropped} | 0 |" in report


def test_the_readme_learning_on_figures_are_docs_comparison():
    """The README's held-out-starts-learning-on figures are the comparison's, and what it
    says of them holds there: the rows it does not quote within 0.01 of their last success,
    every learning-on interval overlapping the last success's, and none of the quoted four
    overlapping its frozen one."""
    import json

    from readme_tables import readme_figures

    quoted = {
        "q-learning": "Q-learning",
        "q-learning-distance": "`q-learning-distance`",
        "joint-immune-transient": "`joint-immune-transient`",
        "joint-immune-nomemory": "`joint-immune-nomemory`",
    }
    pattern = r"once more with learning on, .*?report's table \"The online learners on the " + (
        r"held-out starts\"\): (.*?), every other row within 0\.01 of its last success"
    )
    (passage,) = readme_figures(pattern)
    comparison = json.loads((ROOT / "docs" / "comparison" / "comparison.json").read_text())
    rows = {row["controller"]: row for row in comparison["sample_cost"]}
    on_rows = {name: row for name, row in rows.items() if row["heldout_learning_success"]}
    assert set(quoted) < set(on_rows)

    def interval(est):
        return f"{est['mean']:.2f} [{est['ci_low']:.2f}, {est['ci_high']:.2f}]"

    def overlap(a, b):
        return a["ci_low"] <= b["ci_high"] and b["ci_low"] <= a["ci_high"]

    for name, row in on_rows.items():
        on, last, frozen = (
            row["heldout_learning_success"],
            row["final_success"],
            row["frozen_success"],
        )
        assert overlap(on, last), name
        if name in quoted:
            assert f"{quoted[name]} {interval(on)}" in passage, name
            assert not overlap(on, frozen), name
        else:
            assert abs(on["mean"] - last["mean"]) <= 0.01, name


def test_the_readme_still_counts_are_docs_comparison():
    """The README's counts of failed episodes that never leave their start are the
    comparison's."""
    import json
    import re

    from readme_tables import readme_figures

    comparison = json.loads((ROOT / "docs" / "comparison" / "comparison.json").read_text())
    rows = {row["controller"]: row for row in comparison["sample_cost"]}
    for name, label in (
        ("joint-immune-nomemory", "of `joint-immune-nomemory`'s failed episodes,"),
        ("per-robot-shared", "of `per-robot-shared`'s,"),
        ("q-learning", "of Q-learning's,"),
    ):
        found = readme_figures(
            "episodes that never leave their start.*?"
            + label
            + r" (\d+) of (\d+)(?: of its own)?, (\d+) of (\d+)(?: held-out learning on)? "
            r"and (\d+) of (\d+)"
        )
        still = rows[name]["still_episodes"]
        expected = [still[p][:2] for p in ("own", "heldout_learning", "frozen")]
        assert [int(f) for f in found] == [n for pair in expected for n in pair], name
        if name != "q-learning":  # "most of" their failures
            assert 2 * still["own"][0] > still["own"][1], name
    (others,) = readme_figures(r"own failures are mostly of other kinds: (.*?)\. Traced")
    quoted = re.findall(r"`([a-z-]+)` (\d+) of (\d+)", others)
    assert len(quoted) == 3
    for name, still, failed in quoted:
        own = rows[name]["still_episodes"]["own"]
        assert [int(still), int(failed)] == own[:2] and 2 * own[0] < own[1], name


def test_docs_trace_is_what_its_readme_commands_write(tmp_path):
    """Each docs/trace folder is regenerated by the README's command, and the README quotes
    them."""
    import json
    import shlex

    from readme_tables import readme_figures

    from experiments import cli

    readme = (ROOT / "README.md").read_text()
    lines = [ln for ln in readme.splitlines() if "--out docs/trace/" in ln and " evaluate " in ln]
    assert len(lines) == 2
    groups = {}
    for line in lines:
        argv = shlex.split(line)[1:]
        name = Path(argv[argv.index("--out") + 1]).name
        argv[argv.index("--out") + 1] = str(tmp_path / name)
        argv.remove("--overwrite")
        assert cli.main(argv) == 0
        for file in ("config.json", "summary.json", "episodes.csv", "frozen.csv"):
            written = (tmp_path / name / file).read_bytes()
            assert written == (ROOT / "docs" / "trace" / name / file).read_bytes(), (name, file)
        summary = json.loads((ROOT / "docs" / "trace" / name / "summary.json").read_text())
        groups[name] = {(g["episodes"], g["outcome"]): g for g in summary["trace"]}
    count, decisions, forward, share = readme_figures(
        r"`joint-immune-nomemory`, seed 0: its (\d+) still episodes of its own are (\d+) "
        r"decisions, every one the network's and a turn, and in (\d+) of them \(([\d.]+)%\) "
        r"forward"
    )
    still = groups["joint-immune-nomemory_s0"]["episodes", "still"]
    assert [int(count), int(decisions), int(forward)] == [
        still["count"],
        still["decisions"],
        still["turns_forward_most_stimulated"],
    ]
    assert still["decisions"] == still["by_network"] == still["turns"]
    assert share == f"{100 * still['turns_forward_most_stimulated'] / still['decisions']:.1f}"
    lagging, made, percent = readme_figures(
        r"successful episodes also choose against the highest stimulation \((\d+) of (\d+) "
        r"decisions, ([\d.]+)%\)"
    )
    success = groups["joint-immune-nomemory_s0"]["episodes", "success"]
    assert [int(lagging), int(made)] == [success["not_most_stimulated"], success["by_network"]]
    assert percent == f"{100 * success['not_most_stimulated'] / success['by_network']:.1f}"
    count, decisions, recalled = readme_figures(
        r"`per-robot-shared`, seed 17 \(.*?\): its (\d+) still episodes of its own are (\d+) "
        r"decisions of the two B-cells, all turns, (\d+) recalled from the shared memory, and "
        r"none of the network's turns is chosen where forward is the most stimulated"
    )
    still = groups["per-robot-shared_s17"]["episodes", "still"]
    assert [int(count), int(decisions), int(recalled)] == [
        still["count"],
        still["decisions"],
        still["decisions"] - still["by_network"],
    ]
    assert still["turns"] == still["decisions"] and still["turns_forward_most_stimulated"] == 0
    lagging, made, percent, tied = readme_figures(
        r"most stimulated alone; but (\d+) of the network's (\d+) decisions\s+\(([\d.]+)%\) go "
        r"against the highest stimulation, and in (\d+) of those turns forward ties"
    )
    assert [int(lagging), int(made), int(tied)] == [
        still["not_most_stimulated"],
        still["by_network"],
        still["turns_forward_tied"],
    ]
    assert percent == f"{100 * still['not_most_stimulated'] / still['by_network']:.1f}"


def test_the_readme_study_still_counts_are_docs_study():
    """The README's counts of the study's failed episodes that never leave their start."""
    import json

    from readme_tables import readme_figures

    still = json.loads((ROOT / "docs" / "study" / "study.json").read_text())["still"]
    count, failed = readme_figures(
        r"where the joint team fails it moves \((\d+) of its (\d+) failed"
    )
    joint = [v for key, v in still.items() if key.startswith("joint | ")]
    assert len(joint) == 4
    assert [int(count), int(failed)] == [sum(v[0] for v in joint), sum(v[1] for v in joint)]
    for cell, scenario, pattern in (
        (
            "per-robot coupled",
            "cardinal",
            r"coupled networks' failures \(cardinal (\d+) of (\d+)\)",
        ),
        (
            "per-robot",
            "cardinal",
            r"shared-memory cell's on the cardinal starts \((\d+) of (\d+)\)",
        ),
        ("per-robot", "held-out random", r"few of its held-out ones \((\d+) of (\d+)\)"),
        ("per-robot private", "cardinal", r"private memories' \(cardinal (\d+) of (\d+)\)"),
        ("per-robot", "held-out random, noisy", r"almost none \(per-robot (\d+) of (\d+)\)"),
        (
            "per-robot antigen-restart",
            "cardinal",
            r"staying put \((\d+) of (\d+) on the cardinal starts, against \d+ of \d+\)",
        ),
        (
            "per-robot dt1",
            "cardinal",
            r"with (\d+) of its (\d+) failed episodes on the cardinal starts staying put",
        ),
        (
            "per-robot",
            "cardinal",
            r"on the cardinal starts staying put\s+\(against (\d+) of (\d+)\)",
        ),
    ):
        found = readme_figures(pattern)
        assert [int(f) for f in found] == still[f"{cell} | {scenario}"][:2], (cell, scenario)


def test_the_readme_study_findings_quote_docs_study():
    """Every interval of the README's "What it shows" of the study is in its report."""
    import re

    readme = (ROOT / "README.md").read_text()
    start = readme.index("What it shows (every number from [`docs/study/REPORT.md`]")
    end = readme.index("Every figure is defined once, in [`experiments/aggregate.py`]", start)
    figures = re.findall(
        r"[-+]?[\d,.]+ \[[-+]?[\d,.]+, [-+]?[\d,.]+\]", " ".join(readme[start:end].split())
    )
    assert len(figures) >= 40
    report = " ".join((ROOT / "docs" / "study" / "REPORT.md").read_text().split())
    missing = [figure for figure in figures if figure not in report]
    assert not missing, missing


def test_the_readme_persistence_figures_are_docs_comparison():
    """The README's memory-off network with its stimuli restarted at each antigen: its cost,
    episodes and steps, and the memory's, are the comparison's rows."""
    import json

    from readme_tables import readme_figures

    costs = _rows(ROOT / "docs" / "comparison" / "sample_cost.csv")
    final = _rows(ROOT / "docs" / "comparison" / "comparison.csv")
    off_cost, seeds, episodes, off_steps, on_cost, on_steps = readme_figures(
        r"the network with the memory off costs ([\d,]+ \[[\d,]+, [\d,]+\]) env steps "
        r"\((\d+)/\d+ seeds\) and succeeds in every one of its (\d+) episodes \(steps to "
        r"target ([\d.]+ \[[\d.]+, [\d.]+\])\), the joint controller with its memory "
        r"([\d,]+ \[[\d,]+, [\d,]+\]) \(([\d.]+ \[[\d.]+, [\d.]+\])\)"
    )
    off, on = "joint-immune-nomemory-antigen", "joint-immune-antigen"
    assert (
        off_cost == costs[off]["sample_cost_iqm_ci"] and on_cost == costs[on]["sample_cost_iqm_ci"]
    )
    assert seeds == costs[off]["seeds"] and costs[off]["reached_90"] == f"{seeds}/{seeds}"
    assert off_steps == final[off]["steps_to_target_iqm_ci"]
    assert on_steps == final[on]["steps_to_target_iqm_ci"]
    comparison = json.loads((ROOT / "docs" / "comparison" / "comparison.json").read_text())
    (row,) = [r for r in comparison["sample_cost"] if r["controller"] == off]
    assert row["still_episodes"]["own"][1:] == [0, int(episodes)]  # none failed
    assert final[off]["episodes"] == episodes
    restarted, cost, failed, default_still, default_failed, drops = readme_figures(
        r"\(`per-robot-shared-antigen`\) they cost ([\d,]+ \[[\d,]+, [\d,]+\]) env steps "
        r"\(20/20 seeds\) against ≥ ([\d,]+ \[[\d,]+, [\d,]+\]) \(14/20\), and none of "
        r"their (\d+) failed episodes stays put \((\d+) of (\d+) by default\); their "
        r"failures are rod drops \(([\d.]+ \[[\d.]+, [\d.]+\]) an episode\)"
    )
    shared = "per-robot-shared"
    assert restarted == costs[f"{shared}-antigen"]["sample_cost_iqm_ci"]
    assert ">= " + cost == costs[shared]["sample_cost_iqm_ci"]
    assert costs[f"{shared}-antigen"]["reached_90"] == "20/20"
    assert costs[shared]["reached_90"] == "14/20"
    still = {
        r["controller"]: r["still_episodes"]["own"]
        for r in comparison["sample_cost"]
        if r["still_episodes"]
    }
    assert still[f"{shared}-antigen"][:2] == [0, int(failed)]
    assert still[shared][:2] == [int(default_still), int(default_failed)]
    assert drops == final[f"{shared}-antigen"]["rod_drops_per_episode"]


def test_the_readme_equivalence_figures_are_docs_equivalence():
    import json

    from readme_tables import readme_figures

    result = json.loads((ROOT / "docs" / "equivalence" / "equivalence.json").read_text())
    agree, successes, rate = readme_figures(
        r"finds every one of the (\d+) episodes the same in outcome and length, with (\d+) "
        r"successes in both, ([\d.]+)%"
    )
    n = result["episodes"]
    assert int(agree) == n == result["same_outcome"] == result["same_length"]
    assert int(successes) == result["successes"]["batched"] == result["successes"]["single"]
    assert rate == f"{100 * int(successes) / n:.1f}"
    assert result["seeds"][0] == 1000  # the README's --seed


def test_docs_trace_pooled_follows_from_its_runs_and_the_readme_quotes_it():
    """docs/trace/joint-immune-nomemory{,-antigen} and per-robot-shared: each folder follows
    from the per-seed traces it holds (pooled counts, per-seed rows, the t intervals,
    REPORT.md); each traced
    run played the comparison run of its seed (episodes.csv's SHA-256), seed 0's trace is
    docs/trace/joint-immune-nomemory_s0's, and the README quotes the figures."""
    import hashlib
    import json

    from readme_tables import readme_figures

    from experiments.decisions import median_of
    from experiments.traces import across, merge, pool, report, run_row

    readme = (ROOT / "README.md").read_text()
    folders = {}
    compared = (
        "joint-immune-nomemory",
        "joint-immune-nomemory-antigen",
        "joint-immune-nomemory-dt1",
        "per-robot-shared",
    )
    timescales = ("joint-immune-nomemory-dt0.25",)
    for label in (*compared, *timescales):
        assert f"aimem traces runs/trace/{label}_s* --out docs/trace/{label} " in readme
        folder = ROOT / "docs" / "trace" / label
        summary = json.loads((folder / "summary.json").read_text())
        rows = summary["runs"]
        assert summary["label"] == label and [r["seed"] for r in rows] == list(range(20))
        assert rows == json.loads(json.dumps([run_row(r) for r in rows]))
        assert summary["pooled"] == json.loads(json.dumps(pool([r["trace"] for r in rows])))
        assert summary["across"] == json.loads(json.dumps(across(rows)))
        text = report(label, rows, summary["pooled"], summary["across"])
        assert (folder / "REPORT.md").read_text() == text
        for row in rows if label in compared else []:
            played = ROOT / "docs" / "comparison-runs" / "eval" / f"{label}_s{row['seed']}"
            digest = hashlib.sha256((played / "episodes.csv").read_bytes()).hexdigest()
            assert row["episodes_sha256"] == digest, row["seed"]
        own = merge([e for e in summary["pooled"] if e["episodes"] == "episodes"])
        folders[label] = summary, own
    single = json.loads((ROOT / "docs/trace/joint-immune-nomemory_s0/summary.json").read_text())
    summary, own = folders["joint-immune-nomemory"]
    assert summary["runs"][0]["trace"] == single["trace"]

    by_outcome = {e["outcome"]: e for e in summary["pooled"] if e["episodes"] == "episodes"}
    opened, successes, still_opened, still = readme_figures(
        r"every\s+episode opens with a turn, the successful ones too \((\d+) of (\d+) and "
        r"(\d+) of (\d+) still"
    )
    assert [int(opened), int(successes)] == [
        by_outcome["success"]["opening_turns"],
        by_outcome["success"]["openings"],
    ]
    assert int(still_opened) == int(still) == by_outcome["still"]["opening_turns"]
    assert int(still) == by_outcome["still"]["openings"]
    missed_length, taken_at = readme_figures(
        r"A pass that forward does not take\s+lasts (\d+) decisions \(median.*?comes at the "
        r"pass's (\d+)th decision \(median\)"
    )
    assert float(missed_length) == median_of(own["forward_missed"])
    assert float(taken_at) == median_of(own["forward_taken_at"])
    gap = summary["across"]
    quoted = readme_figures(
        r"enters ([\d.]+) \[([\d.]+), ([\d.]+)\] behind the highest\s+concentration, not in "
        r"those it enters ([\d.]+) \[([\d.]+), ([\d.]+)\] behind.*?difference ([\d.]+) "
        r"\[([\d.]+), ([\d.]+)\]"
    )
    expected = [
        f"{gap[key][part]:.3f}"
        for key in ("gap_taken", "gap_missed", "difference")
        for part in ("mean", "ci_low", "ci_high")
    ]
    assert list(quoted) == expected and gap["runs"] == 20
    lie, passes = readme_figures(r"from 0.30 to 0.65, where (\d+) of the (\d+) passes")
    bins = own["forward_gap_bins"]
    shares = {int(k): t / (m + t) for k, (m, t) in bins.items()}
    assert int(passes) == own["forward_passes"]
    assert int(lie) == sum(sum(bins[str(k)]) for k in range(6, 13))
    assert all(shares[k] < 0.10 for k in range(6, 13))
    assert 0.81 <= min(shares[k] for k in range(4)) and max(shares[k] for k in range(4)) < 0.965
    assert round(shares[4], 2) == 0.80 and round(shares[5], 2) == 0.50
    taken, total = readme_figures(r"forward is taken in (\d+) of their (\d+) passes")
    assert [int(taken), int(total)] == [gap["still_passes_taken"], gap["still_passes"]]
    assert int(total) == by_outcome["still"]["forward_passes"]
    _, restarted = folders["joint-immune-nomemory-antigen"]
    taken, total = readme_figures(
        r"forward is taken in (\d+) of (\d+) passes, at the pass's first\s+decision \(median\)"
    )
    assert [int(taken), int(total)] == [
        restarted["forward_passes_taken"],
        restarted["forward_passes"],
    ]
    assert median_of(restarted["forward_taken_at"]) == 1.0
    summary, _ = folders["per-robot-shared"]
    pooled = {e["outcome"]: e for e in summary["pooled"] if e["episodes"] == "episodes"}
    still, seeds, taken, total = readme_figures(
        r"most stimulated behaviour alone in no decision of its (\d+) still\s+episodes "
        r"\(0\s+passes, in the (\d+) seeds that have any\), and ties .*? while in its\s+"
        r"successful episodes forward is chosen in (\d+) of (\d+) passes, at the pass's first\s+"
        r"decision \(median\)"
    )
    assert int(still) == pooled["still"]["count"] and pooled["still"]["forward_passes"] == 0
    tied, lagging, made = readme_figures(
        r"and ties for it in (\d+) of the network's turns\s+there \((\d+) of its (\d+) "
        r"decisions there go against the highest stimulation\)"
    )
    assert [int(tied), int(lagging), int(made)] == [
        pooled["still"]["turns_forward_tied"],
        pooled["still"]["not_most_stimulated"],
        pooled["still"]["by_network"],
    ]
    assert int(seeds) == summary["across"]["runs_with_still"]
    assert [int(taken), int(total)] == [
        pooled["success"]["forward_passes_taken"],
        pooled["success"]["forward_passes"],
    ]
    assert median_of(pooled["success"]["forward_taken_at"]) == 1.0
    quoted = readme_figures(
        r"the kept network\s+stays put in (\d+) of its (\d+) episodes and succeeds in "
        r"([\d.]+) \[([\d.]+), ([\d.]+)\] of them; at\s+0.25, in (\d+), succeeding in "
        r"([\d.]+) \[([\d.]+), ([\d.]+)\]; at the default, in (\d+), succeeding in\s+"
        r"([\d.]+) \[([\d.]+), ([\d.]+)\]"
    )
    expected = []
    for label in ("joint-immune-nomemory-dt1", "joint-immune-nomemory-dt0.25"):
        summary, _ = folders[label]
        rows, success = summary["runs"], summary["across"]["success"]
        expected += [str(sum(r["still"] for r in rows))]
        if label.endswith("dt1"):
            expected += [str(sum(r["episodes"] for r in rows))]
        expected += [f"{success[k]:.3f}" for k in ("mean", "ci_low", "ci_high")]
    summary, _ = folders["joint-immune-nomemory"]
    success = summary["across"]["success"]
    expected += [str(sum(r["still"] for r in summary["runs"]))]
    expected += [f"{success[k]:.3f}" for k in ("mean", "ci_low", "ci_high")]
    assert list(quoted) == expected
    assert expected[-4] == "708"  # the comparison's count of the same episodes


def test_the_readme_timescale_figures_are_docs_comparison():
    """The README's rows with the network's Euler step doubled: success, steps, path
    efficiency and sample cost of the network alone and with its memory, as the comparison
    gives them, and the still count as the comparison's table of them."""
    import json

    from readme_tables import readme_figures

    costs = _rows(ROOT / "docs" / "comparison" / "sample_cost.csv")
    final = _rows(ROOT / "docs" / "comparison" / "comparison.csv")
    success, still, episodes, off_steps, off_path, on_steps, on_path, off_cost, on_cost = (
        readme_figures(
            r"network with the memory off succeeds in ([\d.]+ \[[\d.]+, [\d.]+\]) of its "
            r"episodes \((\d+) of (\d+)\s+stay put, the traces below\) but slowly and "
            r"crookedly, steps to target ([\d.]+ \[[\d.]+, [\d.]+\])\s+at path efficiency "
            r"([\d.]+ \[[\d.]+, [\d.]+\]), where the controller with its memory takes "
            r"([\d.]+\s+\[[\d.]+, [\d.]+\]) steps at ([\d.]+ \[[\d.]+, [\d.]+\]):.*?"
            r"both sample costs \(([\d,]+ \[[\d,]+,\s+[\d,]+\]) against "
            r"([\d,]+ \[[\d,]+, [\d,]+\])\)"
        )
    )
    off, on = "joint-immune-nomemory-dt1", "joint-immune-dt1"
    assert success == final[off]["success_mean_ci"]
    assert [off_steps, off_path] == [
        final[off]["steps_to_target_iqm_ci"],
        final[off]["path_efficiency_iqm_ci"],
    ]
    assert " ".join(on_steps.split()) == final[on]["steps_to_target_iqm_ci"]
    assert on_path == final[on]["path_efficiency_iqm_ci"]
    assert " ".join(off_cost.split()) == costs[off]["sample_cost_iqm_ci"]
    assert on_cost == costs[on]["sample_cost_iqm_ci"]
    assert costs[off]["before_window_iqm_ci"] == costs[on]["before_window_iqm_ci"] == "0 [0, 0]"
    comparison = json.loads((ROOT / "docs" / "comparison" / "comparison.json").read_text())
    (row,) = [r for r in comparison["sample_cost"] if r["controller"] == off]
    assert row["still_episodes"]["own"][0] == int(still)
    assert row["still_episodes"]["own"][2] == int(episodes)
    cost, seeds, still, failed, drops = readme_figures(
        r"\(`per-robot-shared-dt1`\), ([\d,]+ \[[\d,]+, [\d,]+\]) \((\d+)/20 seeds\), "
        r"(\d+) of their (\d+) failed episodes\s+staying put and ([\d.]+ \[[\d.]+, "
        r"[\d.]+\]) rod drops an episode"
    )
    shared = "per-robot-shared-dt1"
    assert cost == costs[shared]["sample_cost_iqm_ci"]
    assert costs[shared]["reached_90"] == f"{seeds}/20"
    (row,) = [r for r in comparison["sample_cost"] if r["controller"] == shared]
    assert row["still_episodes"]["own"][:2] == [int(still), int(failed)]
    assert drops == final[shared]["rod_drops_per_episode"]
