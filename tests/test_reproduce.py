"""``aimem reproduce``: the paper's section 6 regenerated into a run folder."""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import fig7, reproduce
from experiments.stats import clopper_pearson

ROOT = Path(__file__).resolve().parents[1]

EXPECTED_FILES = (
    "metrics.json",
    "REPORT.md",
    "fig7_distance.png",
    "fig8_binary.png",
    "fig9_bipolar.png",
    "rules.csv",
    "episodes.csv",
    "traces.csv",
    "episode_primary.gif",
    "episode_secondary.gif",
)


def _run_quick(out: Path, seed: int = 0) -> dict:
    parser = argparse.ArgumentParser()
    reproduce.add_arguments(parser)
    # network.k5=0.1 is the default: recorded in config.json, the results unchanged.
    args = parser.parse_args(
        ["--out", str(out), "--quick", "--seed", str(seed), "--immune", "network.k5=0.1"]
    )
    assert reproduce.main(args) == 0
    return json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("reproduce")
    return out, _run_quick(out)


def _all_rates(block: dict) -> list[float]:
    return [r for protocol in ("paper_protocol", "exhaustive") for r in block[protocol].values()]


def test_quick_run_writes_every_file_of_the_run_folder(quick_run: tuple[Path, dict]) -> None:
    out, _ = quick_run
    for name in EXPECTED_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for png in ("fig7_distance.png", "fig8_binary.png", "fig9_bipolar.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for gif in ("episode_primary.gif", "episode_secondary.gif"):
        assert (out / gif).read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    report = (out / "REPORT.md").read_text()
    for figure in ("fig7_distance.png", "fig8_binary.png", "fig9_bipolar.png"):
        assert f"]({figure})" in report
    for topic in ("Eq. 7", "Sample size", "Undefined geometry", "Undefined rules and patterns"):
        assert topic in report


def test_metrics_follow_the_documented_schema(quick_run: tuple[Path, dict]) -> None:
    _, metrics = quick_run
    assert {"fig7", "recognition", "paper", "config"} <= set(metrics)
    assert {"primary", "secondary"} <= set(metrics["fig7"])
    for response in ("primary", "secondary"):
        block = metrics["fig7"][response]
        for metric in ("steps", "distance_increases", "path_length"):
            assert {"mean", "ci_low", "ci_high", "n"} <= set(block[metric])
            assert block[metric]["ci_low"] <= block[metric]["mean"] <= block[metric]["ci_high"]
        assert 0.0 <= block["success"]["rate"] <= 1.0
    for rep in ("binary", "bipolar"):
        for protocol in ("paper_protocol", "exhaustive"):
            assert set(metrics["recognition"][rep][protocol]) == {"0", "1", "2"}
        for k in ("0", "1", "2"):
            entry = metrics["paper"][rep][k]
            assert isinstance(entry["consistent"], bool)
            assert 0.0 <= entry["binomial_p"] <= 1.0
            assert entry["consistent"] == (entry["binomial_p"] >= 0.05)
            assert entry["paper_count"] == round(16 * entry["paper_rate"])
            # An enumeration is an exact rate: no interval on it.
            assert entry["exhaustive"]["ci_low"] is None and entry["exhaustive"]["exact"]
    assert metrics["paper"]["bipolar"]["2"]["paper_rate"] == pytest.approx(0.6875)
    assert metrics["config"]["seeds"] == reproduce.QUICK_SEEDS
    assert metrics["config"]["quick"] is True


def test_fig7_intervals_are_t_intervals_over_the_seeds_means_of_episodes_csv(
    quick_run: tuple[Path, dict],
) -> None:
    # Each figure's interval recomputed from the episodes it reports: the t interval over the
    # seeds, each seed the mean of its four starts (not over episodes, not a wider band).
    from collections import defaultdict

    from experiments.stats import t_interval

    out, metrics = quick_run
    with open(out / "episodes.csv", newline="") as handle:
        episodes = list(csv.DictReader(handle))
    for response in ("primary", "secondary"):
        for metric in ("steps", "distance_increases", "path_length"):
            by_seed: dict[int, list[float]] = defaultdict(list)
            for row in episodes:
                if row["response"] == response:
                    by_seed[int(row["seed_index"])].append(float(row[metric]))
            means = [sum(v) / len(v) for _, v in sorted(by_seed.items())]
            expected = t_interval(means)
            block = metrics["fig7"][response][metric]
            assert block["n"] == len(means) == reproduce.QUICK_SEEDS
            for key in ("mean", "ci_low", "ci_high"):
                assert block[key] == pytest.approx(expected[key], rel=1e-12), (response, metric)


def test_every_rate_is_a_fraction_in_the_unit_interval(quick_run: tuple[Path, dict]) -> None:
    _, metrics = quick_run
    rec = metrics["recognition"]
    blocks = [rec["binary"], rec["bipolar"], *rec["variants"].values(), *rec["learned"].values()]
    rates = [r for block in blocks for r in _all_rates(block)]
    rates += [
        r for sweep in rec["theta_sweep"].values() for lv in sweep.values() for r in lv.values()
    ]
    assert rates and all(0.0 <= r <= 1.0 for r in rates)
    for block in blocks:
        for protocol in ("paper_protocol", "exhaustive"):
            for d in block["detail"][protocol].values():
                assert d["correct"] + d["wrong"] + d["undecodable"] == pytest.approx(d["n"])
                if protocol == "exhaustive":
                    assert d["exact"] and d["ci_low"] is None and d["ci_high"] is None
                else:
                    assert 0.0 <= d["ci_low"] <= d["rate"] <= d["ci_high"] <= 1.0
                    # A sample of 16 trials: its exact (Clopper-Pearson) interval; a count
                    # with a tie's expectation in it takes it rounded down, then up.
                    low = clopper_pearson(math.floor(d["correct"]), d["n"])[0]
                    high = clopper_pearson(math.ceil(d["correct"]), d["n"])[1]
                    assert (d["ci_low"], d["ci_high"]) == pytest.approx((low, high), rel=1e-12)


def test_clean_input_recognition_is_complete(quick_run: tuple[Path, dict]) -> None:
    _, metrics = quick_run
    for rep in ("binary", "bipolar"):
        assert metrics["recognition"][rep]["paper_protocol"]["0"] == 1.0
        assert metrics["recognition"][rep]["exhaustive"]["0"] == 1.0
        assert metrics["paper"][rep]["0"]["binomial_p"] == 1.0


def test_secondary_response_rises_less_often_than_the_primary(
    quick_run: tuple[Path, dict],
) -> None:
    _, metrics = quick_run
    primary = metrics["fig7"]["primary"]["distance_increases"]["mean"]
    secondary = metrics["fig7"]["secondary"]["distance_increases"]["mean"]
    assert secondary < primary
    assert metrics["fig7"]["difference"]["distance_increases"]["mean"] < 0


def test_csv_files_hold_one_row_per_episode_and_rule(quick_run: tuple[Path, dict]) -> None:
    out, metrics = quick_run
    with open(out / "episodes.csv", newline="") as handle:
        episodes = list(csv.DictReader(handle))
    assert len(episodes) == 2 * 4 * reproduce.QUICK_SEEDS
    assert {row["response"] for row in episodes} == {"primary", "secondary"}
    with open(out / "rules.csv", newline="") as handle:
        rules = list(csv.DictReader(handle))
    assert len(rules) == len(metrics["rules"]) > 0
    assert {row["behaviour"] for row in rules} <= {"A1", "A2", "A3", "A4"}


def test_same_seed_gives_byte_identical_metrics_in_a_new_process_and_another_seed_others(
    quick_run: tuple[Path, dict], tmp_path: Path
) -> None:
    """The same --seed in a new process (another hash seed, one worker instead of the
    fixture's default) gives the same bytes; --seed 1 gives other results."""
    out, metrics = quick_run
    again = tmp_path / "again"
    command = [sys.executable, "-c", "from experiments.cli import main; raise SystemExit(main())"]
    command += ["reproduce", "--out", str(again), "--quick", "--seed", "0", "--workers", "1"]
    command += ["--immune", "network.k5=0.1"]
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    subprocess.run(command, cwd=ROOT, env=env, check=True, capture_output=True)
    assert (again / "metrics.json").read_bytes() == (out / "metrics.json").read_bytes()
    other = _run_quick(tmp_path / "seed1", seed=1)
    assert other["fig7"] != metrics["fig7"]
    assert other["sensitivity"] != metrics["sensitivity"]
    # The 16-trial protocol draws its probes from the seed; the exhaustive rates do not.
    assert other["recognition"]["bipolar"] != metrics["recognition"]["bipolar"]


# --- the pieces --------------------------------------------------------------------------


def test_episode_seeds_are_distinct_across_starts_and_seeds() -> None:
    seeds = {fig7.episode_seed(3, k, i) for k in range(250) for i in range(4)}
    assert len(seeds) == 1000
    assert fig7.episode_seed(0, 0, 0) == 0 and fig7.episode_seed(1, 2, 3) == 1011
    with pytest.raises(ValueError, match="seed_index"):
        fig7.episode_seed(0, 250, 0)


def test_held_out_pairs_keep_their_starts_and_take_their_seeds_from_the_base_seed() -> None:
    from experiments import ablations

    heldout = ablations.SCENARIOS["heldout"]
    zero = ablations.scenario_pairs(heldout, 20, base_seed=0)
    one = ablations.scenario_pairs(heldout, 20, base_seed=1)
    assert [p[3] for p in zero] == [p[3] for p in one] == ablations.heldout_poses()
    assert [p[2] for p in zero] == list(range(500_000, 500_020))
    assert [p[2] for p in one] == list(range(500_020, 500_040))
    with pytest.raises(ValueError, match="n_heldout"):
        ablations.scenario_pairs(heldout, 20, base_seed=0, n_heldout=21)


def test_t_interval_covers_the_mean_and_clips_at_the_lower_bound() -> None:
    block = fig7.t_interval([1.0, 2.0, 3.0])
    assert block["mean"] == 2.0 and block["n"] == 3
    assert block["ci_low"] == pytest.approx(2.0 - 4.302653 / math.sqrt(3), rel=1e-6)
    assert fig7.t_interval([0.0, 0.0, 1.0], lower=0.0)["ci_low"] == 0.0
    assert fig7.t_interval([5.0])["ci_low"] is None


def test_most_learned_patterns_keep_one_behaviour_per_antigen() -> None:
    from experiments.common import EpisodeResult
    from experiments.recognition import PatternPair

    dummy = EpisodeResult(True, False, False, 1, 0.0, 0.0, 0, 0.0, "N")
    rules = [
        [PatternPair(0, 1, 0), PatternPair(1, 0, 2)],
        [PatternPair(0, 1, 0), PatternPair(1, 0, 1)],
        [PatternPair(0, 1, 0), PatternPair(1, 0, 2), PatternPair(2, 2, 3)],
    ]
    pairs = [fig7.ResponsePair(k, "N", k, dummy, dummy, r) for k, r in enumerate(rules)]
    learned = fig7.most_learned_patterns(pairs, p=4)
    assert learned == [PatternPair(0, 1, 0), PatternPair(1, 0, 2), PatternPair(2, 2, 3)]
    assert len({(p.team, p.target) for p in learned}) == len(learned)


def test_quick_run_writes_the_study_rises_and_config(quick_run: tuple[Path, dict]) -> None:
    out, metrics = quick_run
    for table, scenarios in (
        ("sensitivity", {"cardinal"}),
        ("ablations", {"cardinal", "heldout", "obstacles"}),
        ("channel", {"cardinal", "noisy"}),
    ):
        rows = metrics[table]
        first = "joint (reference)" if table == "channel" else "default"
        assert list(rows)[:1] == [first] and len(rows) == reproduce.QUICK_STUDY_ROWS
        for row in rows.values():
            assert set(row) == scenarios
            for cell in row.values():
                assert cell["n_pairs"] == reproduce.QUICK_STUDY_SEEDS
                assert 0.0 <= cell["primary_success"]["rate"] <= 1.0
    assert metrics["ablations"]["default"]["cardinal"]["same_primary_as_default"] == 2
    rises = metrics["fig7"]["primary"]["rises"]
    assert set(rises) == {"1", "5", "10"}
    assert rises["1"]["total"] >= rises["5"]["total"] >= rises["10"]["total"]
    assert sum(rises["1"]["by_behaviour"].values()) == rises["1"]["total"]
    config = json.loads((out / "config.json").read_text())
    assert config["kind"] == "reproduce" and config["immune_overrides"] == {"network.k5": 0.1}
    assert metrics["config"]["immune_overrides"] == {"network.k5": 0.1}
    report = (out / "REPORT.md").read_text()
    for heading in ("## 6. Sensitivity", "## 7. Ablations", "## 8. What the robots'", "held-out"):
        assert heading in report
    # 2 pairs a row: the cardinal headings say which starts they cover, here and not in the
    # full run's report.
    headings = [line for line in report.splitlines() if line.startswith("### the ")]
    assert len(headings) == 4
    assert all(line.endswith("; this run: 2 pairs, from N, E only") for line in headings)
    full = (ROOT / "docs" / "reproduce" / "REPORT.md").read_text()
    assert "### the four cardinal starts (the paper's)\n" in full and "this run:" not in full
    assert report.split("\n## ")[-1].startswith("What this does not show\n")


def test_what_the_report_does_not_show_is_counted_from_its_metrics() -> None:
    from experiments import reproduce_report

    metrics = json.loads((ROOT / "docs" / "reproduce" / "metrics.json").read_text())
    text = "\n".join(reproduce_report.limits_section(metrics))
    assert text.startswith("## What this does not show\n")
    # Sections 6-8 print one McNemar p per response for every row but a table's first.
    printed = 0
    for section in (
        reproduce_report.sensitivity_section,
        reproduce_report.ablations_section,
        reproduce_report.channel_section,
    ):
        printed += "\n".join(section(metrics)).count(", p ")
    assert f" {printed} paired McNemar tests in all" in text
    env = metrics["config"]["env"]
    assert f"a {env['rod_length']:g} m rod" in text
    assert f"({metrics['fig7']['n_seeds']} a start for Fig. 7" in text


def test_the_readme_fig7_table_is_docs_reproduce() -> None:
    """The README's primary-vs-secondary table quotes docs/reproduce/metrics.json."""
    import json

    root = Path(__file__).resolve().parents[1]
    fig7 = json.loads((root / "docs" / "reproduce" / "metrics.json").read_text())["fig7"]
    readme = (root / "README.md").read_text()

    def interval(cell: dict) -> str:
        text = f"{cell['mean']:.2f} [{cell['ci_low']:.2f}, {cell['ci_high']:.2f}]"
        return text.replace("-", "\N{MINUS SIGN}")

    def percent(value: float) -> str:
        return f"{100 * value:.1f}".rstrip("0").rstrip(".")

    def rate(cell: dict) -> str:
        low, high = percent(cell["ci_low"]), percent(cell["ci_high"])
        return f"{percent(cell['rate'])}% [{low}, {high}]"

    import readme_tables

    primary, secondary, difference = fig7["primary"], fig7["secondary"], fig7["difference"]
    rows = {
        "steps to target": "steps",
        "steps on which D rose > 1 mm": "distance_increases",
        "path length (m)": "path_length",
    }
    expected = [
        f"| {label} | {interval(primary[key])} | {interval(secondary[key])} | "
        f"{interval(difference[key])} |"
        for label, key in rows.items()
    ]

    def count(cell: dict) -> str:
        return f"{cell['successes']}/{cell['n']} = {readme_tables.rate(cell)}"

    expected += [
        f"| success | {count(primary['success'])} | {count(secondary['success'])} | |",
        f"| episodes on which D never rose | {rate(primary['monotone'])} | "
        f"{rate(secondary['monotone'])} | |",
    ]
    missing = [row for row in expected if row not in readme]
    assert not missing, missing


def test_the_readme_rises_paragraph_is_docs_reproduce() -> None:
    """The counts under Fig. 7 (rises of D by size and behaviour) are metrics.json's."""
    import json

    root = Path(__file__).resolve().parents[1]
    fig7 = json.loads((root / "docs" / "reproduce" / "metrics.json").read_text())["fig7"]
    readme = " ".join((root / "README.md").read_text().split())
    primary, secondary = fig7["primary"]["rises"], fig7["secondary"]["rises"]
    one, five, ten = primary["1"], primary["5"], primary["10"]

    def turns(rises):
        return rises["by_behaviour"]["A1"] + rises["by_behaviour"]["A2"]

    late = secondary["1"]
    assert turns(ten) == 0  # "none 1 cm"
    expected = (
        f"of its {one['total']} rises above 1 mm, {one['total'] - five['total']} are 1–5 mm and "
        f"{ten['total']} exceed 1 cm, and {one['by_behaviour']['A3']} of the {one['total']} come "
        f"on a forward step (A3), {one['by_behaviour']['A4']} backing up (A4), {turns(one)} "
        "turning in place (A1/A2: the kinematic model leaves D unchanged by a turn in place, "
        f"the physics does not: {turns(five)} of these {turns(one)} rises exceed 5 mm, none 1 "
        f"cm). The secondary response rises {late['total']} times in "
        f"{late['n_episodes']} episodes ({late['by_behaviour']['A3']} of them forward), in "
        f"{late['episodes_with_rise']} episodes; the other "
        f"{late['n_episodes'] - late['episodes_with_rise']} are monotone."
    )
    assert expected in readme


def test_the_readme_network_against_table_is_docs_reproduce() -> None:
    """The README's network / table rows (three scenarios) are metrics.json's ablations, every
    rate and mean with its interval."""
    import json

    from readme_tables import mean, rate

    root = Path(__file__).resolve().parents[1]
    ablations = json.loads((root / "docs" / "reproduce" / "metrics.json").read_text())["ablations"]
    readme = (root / "README.md").read_text()
    network, table = ablations["default"], ablations["table (no network)"]

    def pair(key: str, scenario: str, show) -> str:
        return f"{show(network[scenario][key])} / {show(table[scenario][key])}"

    rows = {
        "primary success": ("primary_success", rate),
        "primary steps": ("primary_steps", mean),
        "primary rises > 1 mm": ("primary_rises_1mm", mean),
        "secondary steps": ("secondary_steps", mean),
        "secondary monotone": ("secondary_monotone", rate),
    }
    for label, (key, show) in rows.items():
        cells = [pair(key, s, show) for s in ("cardinal", "heldout", "obstacles")]
        line = f"| {label} | " + " | ".join(cells) + " |"
        assert line in readme, line


def test_the_readme_heuristics_table_is_docs_reproduce() -> None:
    """The README's table of the ablation rows is metrics.json's, as tests/readme_tables.py
    prints it (regenerate it from there when the results change)."""
    import json

    from readme_tables import heuristics_table

    root = Path(__file__).resolve().parents[1]
    ablations = json.loads((root / "docs" / "reproduce" / "metrics.json").read_text())["ablations"]
    readme = (root / "README.md").read_text()
    table = "\n".join(heuristics_table(ablations))
    assert table in readme


def test_the_readme_recognition_table_is_docs_reproduce() -> None:
    """The README's recognition table (Figs. 8-9) quotes metrics.json: counts, exact rates,
    the test's verdict, and each p-value to the digits shown."""
    import json

    root = Path(__file__).resolve().parents[1]
    from readme_tables import rate as rate_with_interval

    paper = json.loads((root / "docs" / "reproduce" / "metrics.json").read_text())["paper"]
    lines = (root / "README.md").read_text().splitlines()
    start = lines.index(
        "| memory | flipped bits | paper (of 16) | ours, exact | binomial p "
        "| paper consistent with ours? | ours, 16 trials [95% CI] |"
    )
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[start + 2 :][:6]]
    assert [row[0].split(" ")[0] for row in rows[::3]] == ["binary", "bipolar"]
    for k, row in enumerate(rows):
        cell = paper[("binary", "bipolar")[k // 3]][str(k % 3)]
        ours = cell["exhaustive"]
        rate = "100%" if ours["rate"] == 1 else f"{100 * ours['rate']:.1f}%"
        assert row[1:4] == [
            str(k % 3),
            f"{cell['paper_count']}/{cell['paper_trials']}",
            f"{ours['correct']}/{ours['n']} = {rate}",
        ], row
        trials = cell["paper_protocol"]
        assert row[5:] == [
            "yes" if cell["consistent"] else "no",
            f"{trials['correct']}/{trials['n']} = {rate_with_interval(trials)}",
        ], row
        shown = row[4]
        if shown in ("0", "1"):  # an exact p (a count the memory can never or always give)
            assert cell["binomial_p"] == float(shown), row
            continue
        digits = shown.split("e")[0].split(".")[-1]
        exponent = int(shown.split("e")[1]) if "e" in shown else 0
        assert abs(float(shown) - cell["binomial_p"]) <= 0.5 * 10.0 ** (exponent - len(digits))


def test_the_readme_counts_docs_reproduces_rows_and_cells() -> None:
    """The README's "N rows ..., M row-scenario cells" and wall time are the committed run's."""
    import json

    root = Path(__file__).resolve().parents[1]
    docs = root / "docs" / "reproduce"
    metrics = json.loads((docs / "metrics.json").read_text())
    tables = [metrics[name] for name in ("sensitivity", "ablations", "channel")]
    rows = sum(len(table) for table in tables)
    cells = sum(len(row) for table in tables for row in table.values())
    from readme_tables import readme_figures, readme_prose

    readme = readme_prose()
    quoted = readme_figures(
        r"then (\d+) rows of sensitivity, ablations and channel study, (\d+) row-scenario cells"
    )
    assert tuple(map(int, quoted)) == (rows, cells)
    timing = json.loads((docs / "timing.json").read_text())
    assert f"The committed run took {timing['wall_time_s']:.1f} s wall" in readme
    words = {1: "one worker process", 2: "two worker processes"}
    assert f"{cells} row-scenario cells of 20 pairs each, in {words[timing['workers']]}" in readme


def test_the_readme_recognition_caveats_are_computed_from_docs_reproduce() -> None:
    """The 16-trial test's power, its rejection region and the 32-trial reading the README
    quotes, from metrics.json's exact rates and experiments.stats.binomial_test; and the
    count of distinct secondary traces, from traces.csv."""
    from fractions import Fraction

    from readme_tables import readme_prose
    from scipy.stats import binom

    from experiments.stats import binomial_test

    root = Path(__file__).resolve().parents[1]
    readme = readme_prose()
    ours_1, ours_2 = Fraction(24, 32), Fraction(48, 112)  # bipolar, 1 and 2 bits (exact)
    rejected = [k for k in range(17) if binomial_test(k, 16, float(ours_1)) < 0.05]
    assert rejected == [*range(9), 16]
    power = [sum(binom.pmf(k, 16, p) for k in rejected) for p in (0.90, 0.95)]
    assert (
        f"the test rejects only counts of 0–8 or 16, so it would miss a true rate of 90% four "
        f"times in five (power {power[0]:.2f}; {power[1]:.2f} at 95%" in readme
    )
    # Read as 32 trials: the paper's 68.7% is 22 of them, against ours and against one half.
    p_two = binomial_test(22, 32, float(ours_2))
    p_half = binomial_test(22, 32, 0.5)
    assert (
        f"read as 32 trials, the bipolar 2-bit count gives p = {p_two:.2g} and the one-half "
        f"reading below p = {p_half:.3f}" in readme
    )
    traces: dict[tuple[str, str], list[str]] = {}
    with open(root / "docs" / "reproduce" / "traces.csv", newline="") as handle:
        for row in csv.DictReader(handle):
            if row["response"] == "secondary":
                traces.setdefault((row["seed_index"], row["start"]), []).append(row["distance"])
    counts = sorted(
        (list(map(tuple, traces.values())).count(t) for t in set(map(tuple, traces.values()))),
        reverse=True,
    )
    assert (
        f"The {len(traces)} secondary episodes hold {len(counts)} distinct distance traces (one "
        f"of them {counts[0]} times" in readme
    )
