"""REPORT.md text of ``aimem reproduce``'s primary-response sections.

Fig. 7 (primary vs secondary, with distance rises at three thresholds), the association
rules (Fig. 6), the sensitivity of the primary response to the network's constants, and
the ablation of the "no network" table and of every heuristic, on the cardinal starts,
held-out random starts and an obstacle layout (:mod:`experiments.ablations`). Every
sentence with a number is generated from ``metrics.json``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from experiments import ablations, fig7
from experiments.common import counted


def pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}%"


def ci(block: Mapping[str, Any], digits: int = 2, percent: bool = False) -> str:
    """``mean [lo, hi]`` of a t-interval or proportion block."""
    if percent:
        return f"{pct(block['rate'])} [{pct(block['ci_low'])}, {pct(block['ci_high'])}]"
    mean = block["mean"]
    if block["ci_low"] is None:
        return f"{mean:.{digits}f} (one value: no interval)"
    return f"{mean:.{digits}f} [{block['ci_low']:.{digits}f}, {block['ci_high']:.{digits}f}]"


def _size(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.1f}"


def fig7_section(metrics: Mapping[str, Any]) -> list[str]:
    f7 = metrics["fig7"]
    p, s, d = f7["primary"], f7["secondary"], f7["difference"]
    n_seeds, n_eps = f7["n_seeds"], f7["n_episodes_per_response"]
    recorded = metrics["config"]["recorded_pair"]
    lines = [
        "## 1. Primary vs secondary response (paper Fig. 7)",
        "",
        "![distance to target](fig7_distance.png)",
        "",
        f"The joint team controller from each cardinal start: a primary episode with an empty "
        f"memory, then a secondary episode with the memory it built; {n_seeds} seeds x 4 starts "
        f"= {n_eps} pairs. Means over episodes; 95% intervals: Student t over seeds (a seed's "
        f"value is its mean over the four starts), Clopper-Pearson for proportions. "
        f"GIFs: [primary](episode_primary.gif), [secondary](episode_secondary.gif) "
        f"(seed index {recorded['seed_index']}, start {recorded['start']}). The top row of "
        f"the figure is D per control step (mean, min-max band, one episode dotted); the "
        f"bottom row is the histogram of the per-step change of D over every step of every "
        f"episode, with lines at the 1 mm, 5 mm and 1 cm thresholds below (log counts). The "
        f"primary response consults "
        f"the memory as soon as it holds a rule (the algorithm's step 2), so "
        f'"primary" means "started from an empty memory".',
        "",
        "| metric | primary | secondary | secondary - primary |",
        "| --- | --- | --- | --- |",
    ]
    names = {
        "steps": "steps to target (or to the limit)",
        "distance_increases": "steps on which D rose by > 1 mm",
        "path_length": "path length of the rod centre (m)",
        "final_distance": "final distance D (m)",
    }
    for metric, label in names.items():
        lines.append(f"| {label} | {ci(p[metric])} | {ci(s[metric])} | {ci(d[metric])} |")
    lines.append(
        f"| success rate | {ci(p['success'], percent=True)} | {ci(s['success'], percent=True)} | |"
    )
    lines.append(
        f"| episodes on which D never rose (> 1 mm) | {ci(p['monotone'], percent=True)} | "
        f"{ci(s['monotone'], percent=True)} | |"
    )
    lines.append(
        f"| decisions taken from memory | {ci(p['memory_decisions'], 1)} | "
        f"{ci(s['memory_decisions'], 1)} | |"
    )
    lines += [
        "",
        "Distance rises at three thresholds (a rise = one control step on which D grew by "
        "more than the threshold; rises per episode: mean with a 95% Student t interval over "
        "the episodes, not over seeds as above, so narrower; sizes in mm over all such steps):",
        "",
        "| threshold | response | rises per episode | total | episodes with a rise | "
        "size mean / median / max (mm) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for key in p["rises"]:
        for response, block in (("primary", p), ("secondary", s)):
            r = block["rises"][key]
            lines.append(
                f"| > {r['threshold_mm']:g} mm | {response} | {ci(r['per_episode'])} | "
                f"{r['total']} | {r['episodes_with_rise']}/{r['n_episodes']} | "
                f"{_size(r['size_mean_mm'])} / {_size(r['size_median_mm'])} / "
                f"{_size(r['size_max_mm'])} |"
            )
    one, five, ten = (p["rises"][k] for k in ("1", "5", "10"))
    small = one["total"] - five["total"]

    def after(block: Mapping[str, Any]) -> str:
        counts = block["by_behaviour"]
        return ", ".join(f"{n} after {b}" for b, n in counts.items() if n) or "none"

    lines += [
        "",
        f"Of the primary response's {one['total']} rises above 1 mm, {small} are 1-5 mm "
        f"and {ten['total']} exceed 1 cm. By the behaviour of the step on which D rose: "
        f"above 1 mm {after(one)}; above 1 cm {after(ten)} (A1/A2 turn in place, A3 forward, "
        f"A4 backward). The secondary response has {s['rises']['1']['total']}, "
        f"{s['rises']['5']['total']} and {s['rises']['10']['total']} rises at the three "
        f"thresholds (above 1 mm {after(s['rises']['1'])}).",
        "",
        "By start (means over seeds):",
        "",
        "| start | steps (primary / secondary) | D rose (primary / secondary) | success (p / s) |",
        "| --- | --- | --- | --- |",
    ]
    for start in fig7.STARTS:
        if start not in p["by_start"]:
            continue
        bp, bs = p["by_start"][start], s["by_start"][start]
        lines.append(
            f"| {start} | {bp['steps']['mean']:.1f} / {bs['steps']['mean']:.1f} | "
            f"{bp['distance_increases']['mean']:.2f} / {bs['distance_increases']['mean']:.2f} | "
            f"{bp['success']['successes']}/{bp['success']['n']} / "
            f"{bs['success']['successes']}/{bs['success']['n']} |"
        )
    return lines + [""]


def rules_section(metrics: Mapping[str, Any]) -> list[str]:
    rules = metrics["rules"]
    n = rules[0]["episodes"] if rules else 0
    lines = [
        "## 2. The association rules (paper Fig. 6)",
        "",
        f"Every (antigen -> behaviour) association held by the memory at the end of a primary "
        f"episode, with the number of the {n} primary episodes that learned it "
        f"([rules.csv](rules.csv)). Team status = the team's heading (N/E/S/W); target status = "
        f"the sector of the target in the team's frame (Q1 front, Q2 left, Q3 rear, Q4 right).",
        "",
        "| team status | target status | behaviour | learned in | starts |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in rules:
        lines.append(
            f"| {r['team_status']} | {r['target_status']} ({r['target_meaning']}) | "
            f"{r['behaviour']} {r['behaviour_name']} | {r['count']}/{r['episodes']} "
            f"({pct(r['fraction'])}) | {r['starts']} |"
        )
    return lines + [""]


# --- the study -------------------------------------------------------------------------------


_COLUMNS = (
    "| setting | primary success | primary steps | primary rises > 1 mm | secondary success | "
    "secondary steps | secondary monotone | primary as default | success against the first "
    "row, paired: primary / secondary |",
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
)


def _paired(row: Mapping[str, Any], name: str, first: str) -> str:
    test = row.get("paired_vs_default")
    if test is None or name == first:
        return "n/a"
    return " / ".join(
        f"{test[r]['only_row']}:{test[r]['only_default']}, p {test[r]['p']:.2g}"
        for r in ("primary", "secondary")
    )


def _row(name: str, row: Mapping[str, Any], first: str = "default") -> str:
    same = row["same_primary_as_default"]
    same_text = "n/a" if same is None else f"{same}/{row['n_pairs']}"
    return (
        f"| {name} | {ci(row['primary_success'], percent=True)} | {ci(row['primary_steps'], 1)} "
        f"| {ci(row['primary_rises_1mm'], 1)} | {ci(row['secondary_success'], percent=True)} | "
        f"{ci(row['secondary_steps'], 1)} | {ci(row['secondary_monotone'], percent=True)} | "
        f"{same_text} | {_paired(row, name, first)} |"
    )


def _title(scenario: Any, pairs: Mapping[str, int]) -> str:
    """A scenario's heading, with the run's number of held-out starts, and the cardinal
    starts a run of fewer than four pairs covers (pair k from start k mod 4)."""
    if scenario.starts == "heldout":
        return (
            f"{pairs['heldout']} held-out random starts (seed {ablations.HELDOUT_SEED}, "
            "fixed in code)"
        )
    n = pairs.get(scenario.name, pairs["cardinal"])
    if n < len(fig7.STARTS):
        starts = ", ".join(fig7.STARTS[:n])
        return f"{scenario.description}; this run: {counted(n, 'pair')}, from {starts} only"
    return scenario.description


def _per_start(pairs: int) -> str:
    """How ``pairs`` cardinal pairs fall on the four starts (pair k from start k mod 4)."""
    if pairs % 4 == 0:
        return f"{pairs // 4} per start"
    return "the starts N, E, S, W taken in turn"


def _study_intro(study_config: Mapping[str, Any]) -> str:
    pairs = study_config["pairs_per_row"]
    return (
        f"Each row: the joint controller's primary episode (empty memory) then its secondary "
        f"episode, on {pairs['cardinal']} cardinal pairs (each its own seed, "
        f"{_per_start(pairs['cardinal'])}), {pairs['heldout']} held-out random starts "
        f"(`experiments.ablations.heldout_poses`, seed {study_config['heldout']['seed']}, fixed "
        f"in code and never used to choose a default) or {pairs['obstacles']} cardinal pairs "
        f"with the obstacle layout (`experiments.ablations.OBSTACLES`). 95% intervals: "
        f"Student t over pairs, Clopper-Pearson for rates. *Primary as default*: primary "
        f"episodes whose distance trace is identical, step for step, to the default's on the "
        f"same seed. *Paired*: on the same pairs as the table's first row, the pairs that "
        f"only this row's episode won : the pairs only the first row's won, and the two-sided "
        f"exact McNemar p of that split (`experiments.stats.mcnemar_exact`); one row against "
        f"the first, not corrected for the table's many rows."
    )


def sensitivity_section(metrics: Mapping[str, Any]) -> list[str]:
    table = metrics["sensitivity"]
    rows = {name: scenarios["cardinal"] for name, scenarios in table.items()}
    lines = [
        "## 6. Sensitivity of the primary response to the network's constants",
        "",
        _study_intro(metrics["config"]["study"]) + " Cardinal starts only.",
        "",
        *_COLUMNS,
    ]
    lines += [_row(name, row) for name, row in rows.items()]
    n = rows["default"]["n_pairs"]
    inert = [
        name
        for name, row in rows.items()
        if name != "default" and row["same_primary_as_default"] == n
    ]
    active = [
        name
        for name, row in rows.items()
        if name != "default" and row["same_primary_as_default"] != n
    ]
    lines += [
        "",
        f"Settings that changed the primary response on at least one pair: "
        f"{', '.join(active) or 'none'}. Settings that changed nothing on any of the {n} "
        f"pairs: {', '.join(inert) or 'none'}"
        + (
            " (eq. 7 with m_ij = 0 is eq. 8 term for term, so the full mode can differ only "
            "through a non-zero m_ij: random or learned)."
            if "full, m_ij=0" in inert
            else "."
        )
        + " Constants not in the table act only where they can: k3 through a non-zero m_ij "
        "(the rows with a random m_ij vary it), the roulette's temperature under roulette "
        "selection, the m_ij learning rate when m_ij is learned; the number of antibodies is "
        "Table I's four (`tests/test_primary_network.py` pins that each constant changes a "
        "seeded primary episode where it acts). With the table (`primary=table`) no constant "
        "of the network takes part.",
        "",
    ]
    return lines


def _verdict(default: Mapping[str, Any], other: Mapping[str, Any]) -> str:
    return (
        f"success {pct(default['primary_success']['rate'])} vs "
        f"{pct(other['primary_success']['rate'])}, {default['primary_steps']['mean']:.1f} vs "
        f"{other['primary_steps']['mean']:.1f} steps, secondary monotone "
        f"{pct(default['secondary_monotone']['rate'])} vs "
        f"{pct(other['secondary_monotone']['rate'])}"
    )


def ablations_section(metrics: Mapping[str, Any]) -> list[str]:
    table = metrics["ablations"]
    lines = [
        "## 7. Ablations: the network against a table, and every heuristic",
        "",
        _study_intro(metrics["config"]["study"]),
        "",
    ]
    scenarios_run = [ablations.SCENARIOS[name] for name in ablations.ABLATION_SCENARIOS]
    pairs = metrics["config"]["study"]["pairs_per_row"]
    for scenario in scenarios_run:
        lines += [f"### {_title(scenario, pairs)}", "", *_COLUMNS]
        for name, scenarios in table.items():
            if scenario.name in scenarios:
                lines.append(_row(name, scenarios[scenario.name]))
        lines.append("")
    lines += ["Settings:", ""]
    for name, scenarios in table.items():
        row = next(iter(scenarios.values()))
        overrides = ", ".join(f"`{k}={v}`" for k, v in row["overrides"].items()) or "none"
        env = ", ".join(f"`env.{k}={v}`" for k, v in (row.get("env") or {}).items())
        lines.append(
            f"- **{name}**: {row['description']} ({overrides}{'; ' + env if env else ''})."
        )
    lines += ["", "What the idiotypic network adds over the table (default vs table):", ""]
    for scenario in scenarios_run:
        default = table["default"].get(scenario.name)
        plain = table.get("table (no network)", {}).get(scenario.name)
        if default is None or plain is None:
            continue
        lines.append(f"- {_title(scenario, pairs)}: network vs table, {_verdict(default, plain)}.")
    return lines + [""]


def channel_section(metrics: Mapping[str, Any]) -> list[str]:
    table = metrics["channel"]
    run_pairs = metrics["config"]["study"]["pairs_per_row"]
    pairs = run_pairs["cardinal"]
    lines = [
        "## 8. What the robots' channel is worth (per-robot controllers)",
        "",
        f"One B-cell per robot, each deciding and learning from its own observation only "
        f"(`controllers.observation.robot_view`, noised when `obs_noise > 0`), on {pairs} "
        f"cardinal pairs without and with observation noise 0.01. The memory is the channel: "
        f"shared (one store: instant and noiseless), lossy (own stores; each write reaches "
        f"the partner with probability p, seeded), or private (none). The joint controller "
        f"is the reference; *primary as default* and *paired* compare with it. It reads the "
        f"env's infos, "
        f"computed from the true poses, so observation noise does not reach it; the "
        f"per-robot controllers see only their noised observations.",
        "",
    ]
    for name in ablations.CHANNEL_SCENARIOS:
        scenario = ablations.SCENARIOS[name]
        lines += [f"### {_title(scenario, run_pairs)}", "", *_COLUMNS]
        for setting, scenarios in table.items():
            if name in scenarios:
                lines.append(_row(setting, scenarios[name], first=next(iter(table))))
        lines.append("")
    lines += ["Settings:", ""]
    for setting, scenarios in table.items():
        row = next(iter(scenarios.values()))
        options = ", ".join(f"`{k}={v}`" for k, v in row["options"].items()) or "no options"
        lines.append(f"- **{setting}**: {row['description']} (`{row['controller']}`, {options}).")
    return lines + [""]


def _paired_tests(metrics: Mapping[str, Any]) -> int:
    """The paired McNemar tests sections 6-8 print: one per response (primary, secondary) of
    every row but a table's first, in every scenario."""
    count = 0
    for table, first in (
        ("sensitivity", "default"),
        ("ablations", "default"),
        ("channel", next(iter(metrics["channel"]), None)),
    ):
        for name, scenarios in metrics[table].items():
            if name == first:
                continue
            tested = [row for row in scenarios.values() if row.get("paired_vs_default")]
            count += 2 * len(tested)
    return count


def limits_section(metrics: Mapping[str, Any]) -> list[str]:
    """What the report does not show, from the run's own configuration."""
    config = metrics["config"]
    env, f7 = config["env"], metrics["fig7"]
    pairs = config["study"]["pairs_per_row"]
    sizes = sorted(set(pairs.values()))
    pair_text = (
        f"{sizes[0]} pairs a scenario"
        if len(sizes) == 1
        else ", ".join(f"{n} {name}" for name, n in pairs.items()) + " pairs"
    )
    tests = _paired_tests(metrics)
    # Env fields that rows of sections 6-8 set over their scenario's (ablations.Setting.env).
    row_env: dict[str, set[str]] = {}
    for table in ("sensitivity", "ablations", "channel"):
        for scenarios in metrics[table].values():
            for row in scenarios.values():
                for key, value in (row.get("env") or {}).items():
                    row_env.setdefault(key, set()).add(f"{value:g}" if key == "max_cycles" else "")
    limit = f"at most {env['max_cycles']} control steps"
    if "max_cycles" in row_env:
        limit += f" ({', '.join(sorted(row_env.pop('max_cycles')))} in the rows that set it)"
    others = (
        f" Rows that set other env fields ({', '.join(f'`{k}`' for k in sorted(row_env))}) "
        "run with them."
        if row_env
        else ""
    )
    return [
        "## What this does not show",
        "",
        f"- **Other worlds.** Every episode is in one geometry, this project's (the paper gives "
        f"none): a {env['arena_size']:g} m square arena, a target of radius "
        f"{env['target_radius']:g} m at its centre, a {env['rod_length']:g} m rod, the "
        f"cardinal starts {env['start_distance']:g} m from the target, {limit}.{others} The "
        f"four cardinal starts are one task in four orientations; the held-out starts and the "
        f"boxes of section 7 are other starts and obstacles in the same arena. The intervals "
        f"are over seeds ({f7['n_seeds']} a start for Fig. 7, {pair_text} in sections 6-8), "
        f"not over worlds.",
        "- **The paper's numbers for Figs. 6 and 7.** The paper gives Fig. 7 as traces "
        "without numbers and does not list Fig. 6's rules, so section 1 reproduces Fig. 7's "
        "shape (an oscillating primary response, a nearly monotone secondary one), not its "
        "values (the step counts and path lengths are this geometry's), and section 2's rules "
        "have none of the paper's to be set against.",
        "- **The paper's memory.** The exhaustive rates of sections 3-4 are exact for our "
        "memories on this project's discretisation (headings quantised to N/E/S/W, 90-degree "
        "target sectors centred on the team's axes: the paper does not say how its quadrants "
        "lie) and on pattern sets we chose (`PAPER_PATTERNS`) or our runs learned; the "
        f"paper's counts of {config['recognition']['paper_trials']} trials are inferred from "
        "its percentages.",
        f"- **Many tests, one setting at a time.** Each row of sections 6-8 is tested against "
        f"its table's first row only, {tests} paired McNemar tests in all, not corrected for "
        f"multiplicity: if no setting mattered, up to about {tests * 0.05:.0f} of them would "
        f"still fall below p = 0.05 by chance. Most rows change one setting, the others at "
        f"their defaults, so how settings interact is measured only where a row changes "
        f"several (the *paper literal* rows, the full-mode rows of section 6).",
        "",
    ]
