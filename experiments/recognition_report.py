"""The recognition sections of ``aimem reproduce``'s REPORT.md (the paper's Figs. 8-9).

Text only: every number comes from the ``recognition``, ``paper`` and ``paper_learned``
blocks of metrics.json (:mod:`experiments.recognition`). An exhaustive enumeration is an
exact rate and is printed without an interval; a 16-trial sample (the paper's, or ours by
the paper's protocol) carries its Clopper-Pearson interval; a paper count is set against
our exact rate by a two-sided exact binomial test.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from experiments.recognition import (
    CONSISTENCY_LEVEL,
    MEMORIES,
    NOISE_LEVELS,
    NOISE_READINGS,
    PAPER_RATES,
    PAPER_TRIALS,
    THETA_SWEEP,
)


def pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}%"


def count(d: Mapping[str, Any]) -> str:
    """``k/n = rate``, with ``[lo, hi]`` for a sample and "(exact)" for an enumeration."""
    text = f"{d['correct']:g}/{d['n']} = {pct(d['rate'])}"
    if d.get("ci_low") is None:
        return f"{text} (exact)"
    return f"{text} [{pct(d['ci_low'])}, {pct(d['ci_high'])}]"


def rates_cell(rates: Mapping[str, float]) -> str:
    return " / ".join(pct(rates[str(k)]) for k in NOISE_LEVELS)


def _p(value: float) -> str:
    return f"{value:.3g}"


def recognition_table(block: Mapping[str, Any]) -> list[str]:
    lines = [
        "| flipped bits | protocol | correct / n = rate | wrong | undecodable |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k in NOISE_LEVELS:
        for key, label in (
            ("paper_protocol", f"paper ({PAPER_TRIALS} trials) [95% CI]"),
            ("exhaustive", "exhaustive (exact)"),
        ):
            d = block["detail"][key][str(k)]
            lines.append(f"| {k} | {label} | {count(d)} | {d['wrong']:g} | {d['undecodable']:g} |")
    return lines


def _noise_readings_lines(readings: Mapping[str, Any]) -> list[str]:
    lines = [
        "### The paper's other reading of its noise",
        "",
        'Section 6 speaks of one- and two-bit noise; the conclusion calls the same numbers "25% '
        'noise" and "50% noise", which is 1 and 2 bits of a 4-element input vector. Three '
        "readings, every probe enumerated (exact rates), with the paper's count tested against "
        "each (two-sided exact binomial p):",
        "",
    ]
    for key, text in NOISE_READINGS.items():
        lines.append(f"- *{key}*: {text}")
    lines += [
        "",
        "| memory | reading | 1 bit | 2 bits | paper 1 bit: p | paper 2 bits: p |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, by_reading in readings["rates"].items():
        for reading, levels in by_reading.items():
            cells = [pct(levels[k]["rate"]) if k in levels else "-" for k in ("1", "2")]
            tests = readings["binomial"].get(name, {}).get(reading, {})
            p_cells = [
                f"{_p(tests[k]['binomial_p'])}{'' if tests[k]['consistent'] else ' (no)'}"
                if k in tests
                else "-"
                for k in ("1", "2")
            ]
            lines.append(f"| {name} | {reading} | {' | '.join(cells)} | {' | '.join(p_cells)} |")
    lines += [
        "",
        f"(no): the paper's count is not consistent with our exact rate (p < "
        f"{CONSISTENCY_LEVEL:g}). Nearest neighbour is a reference decoder, not the paper's "
        "memory, and has no paper counts to test.",
        "",
    ]
    return lines


def _binary_below_bipolar(rec: Mapping[str, Any]) -> str:
    """Where binary recognition is below bipolar with noise, ours (exhaustive) and the paper's
    (and where the paper's is equal or above)."""

    def relation(binary: Mapping[int, float], bipolar: Mapping[int, float]) -> dict[str, list]:
        found: dict[str, list[int]] = {"below": [], "equal": [], "above": []}
        for k in [level for level in NOISE_LEVELS if level]:  # the noisy ones
            how = (
                "below"
                if binary[k] < bipolar[k]
                else "equal"
                if binary[k] == bipolar[k]
                else "above"
            )
            found[how].append(k)
        return found

    def levels(found: list[int]) -> str:
        return " and ".join(map(str, found)) + " flipped bit" + ("s" if found != [1] else "")

    ours = relation(
        {k: rec["binary"]["exhaustive"][str(k)] for k in NOISE_LEVELS},
        {k: rec["bipolar"]["exhaustive"][str(k)] for k in NOISE_LEVELS},
    )["below"]
    paper = relation(PAPER_RATES["binary"], PAPER_RATES["bipolar"])
    said = f"Binary recognition is below bipolar at {levels(ours) if ours else 'no noise level'}"
    said += f" here; the paper's at {levels(paper['below']) if paper['below'] else 'none'}"
    others = [f"{how} at {levels(paper[how])}" for how in ("equal", "above") if paper[how]]
    return said + (f" ({'; '.join(others)})" if others else "") + "."


def _capacity_lines(cap: Mapping[str, Any]) -> list[str]:
    names = list(cap["paper_patterns"])
    lines = [
        "### Memory capacity: PAPER_PATTERNS in context",
        "",
        "PAPER_PATTERNS are orthogonal (bipolar) and four bits apart. Beside them, random "
        f"associations at p = {', '.join(map(str, cap['sizes']))}: "
        f"{cap['memories']} seeded memories per size and kind, each pattern recalled clean and "
        "under every 1- and 2-bit flip (exhaustive within a memory). Random memories are a "
        "sample of memories, so each entry is the mean over them with a 95% percentile "
        "bootstrap interval; the PAPER_PATTERNS rows are exact. Nearest neighbour breaks ties "
        "at random (expected rate).",
        "",
    ]
    for kind, text in cap["kinds"].items():
        lines.append(f"- *{kind}*: {text}")
    lines += [
        "",
        "| patterns | p | decoder | clean | 1 bit | 2 bits |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name in names:
        rates = cap["paper_patterns"][name]
        lines.append(
            f"| PAPER_PATTERNS | 4 | {name} | "
            + " | ".join(f"{pct(rates[str(k)])} (exact)" for k in NOISE_LEVELS)
            + " |"
        )
    for kind in cap["kinds"]:
        for p in cap["sizes"]:
            for name in names:
                block = cap[kind][str(p)][name]
                cells = [
                    f"{pct(block[str(k)]['mean'])} [{pct(block[str(k)]['ci_low'])}, "
                    f"{pct(block[str(k)]['ci_high'])}]"
                    for k in NOISE_LEVELS
                ]
                lines.append(f"| {kind} | {p} | {name} | {' | '.join(cells)} |")
    return lines + [""]


def recognition_section(metrics: Mapping[str, Any]) -> list[str]:
    """Section 3 of the report: recognition under noise (Figs. 8-9) and its context."""
    rec = metrics["recognition"]
    learned = rec["pattern_sets"]["learned"]
    learned_names = ", ".join(
        f"{p['team_status']}/{p['target_status']} -> {p['behaviour']}" for p in learned["pairs"]
    )
    paper_names = ", ".join(
        f"{p['team_status']}/{p['target_status']} -> {p['behaviour']}"
        for p in rec["pattern_sets"]["paper"]["pairs"]
    )
    lines = [
        "## 3. Recognition under noise (paper Figs. 8 and 9)",
        "",
        "![binary](fig8_binary.png) ![bipolar](fig9_bipolar.png)",
        "",
        f"The hetero-associative memory holds p = 4 pairs (eq. 10). Probes flip 0, 1 or 2 of "
        f"the 8 input bits. *Paper protocol*: {PAPER_TRIALS} seeded random trials per level "
        f"(trial t corrupts pattern t mod 4), the sample size the paper's percentages fit, with "
        f"Clopper-Pearson 95% intervals. *Exhaustive*: every flip pattern of every stored "
        f"pattern (4, 32, 112 probes): the whole population of probes, so an exact rate, with "
        f"no interval. *Undecodable*: the output is not exactly one active unit (no suitable "
        f"response; the algorithm falls back to the primary response).",
        "",
        f"**Pattern set.** The paper does not list its pairs. The tables use the fixed set "
        f"`PAPER_PATTERNS` ({paper_names}): each team status, target status and behaviour "
        f"once, so the antigens are 4 bits apart (minimum distance "
        f"{rec['pattern_sets']['paper']['minimum_distance']}) and their bipolar forms are "
        f"orthogonal: the best-separated set an 8-bit one-hot code allows, with four distinct "
        f"behaviours, so every confusion between two patterns is an error. It does not depend "
        f"on the seeds. The rules our primary responses learned are reported below as a "
        f"second set, and random sets under *Memory capacity*.",
        "",
        "**Memories.** *Binary*: Fausett's hybrid rule (bipolar storage, 0/1 recall), eq. 14 at "
        "theta = 0. *Bipolar*: the paper's Hebbian rule, eq. 13 at theta = 0. Eqs. 13-14 state "
        "the tie policy: a net input >= theta is on. Both memories here depart from it and read "
        'a net input exactly at theta as off (tie policy "low"): with one-hot outputs the '
        "units of the other behaviours often sit exactly at 0, and the literal reading makes "
        "nearly every noisy recall undecodable (the `literal` rows of the alternatives give "
        "its effect).",
        "",
        "### Binary (Fig. 8)",
        "",
        *recognition_table(rec["binary"]),
        "",
        "### Bipolar (Fig. 9)",
        "",
        *recognition_table(rec["bipolar"]),
        "",
        "### Alternatives (PAPER_PATTERNS; rates at 0 / 1 / 2 flipped bits)",
        "",
        "| memory | exhaustive (exact) | paper protocol (16 trials) |",
        "| --- | --- | --- |",
        f"| binary (the table above) | {rates_cell(rec['binary']['exhaustive'])} | "
        f"{rates_cell(rec['binary']['paper_protocol'])} |",
        f"| bipolar (the table above) | {rates_cell(rec['bipolar']['exhaustive'])} | "
        f"{rates_cell(rec['bipolar']['paper_protocol'])} |",
    ]
    for variant in rec["variants"].values():
        lines.append(
            f"| {variant['description']} | {rates_cell(variant['exhaustive'])} | "
            f"{rates_cell(variant['paper_protocol'])} |"
        )
    best = {
        name: max(sweep.values(), key=lambda r: (r["1"], r["2"], r["0"]))
        for name, sweep in rec["theta_sweep"].items()
    }
    lines += [
        "",
        f"Threshold sweep (theta from {THETA_SWEEP[0]:g} to {THETA_SWEEP[-1]:g}, both tie "
        f"policies, exhaustive): the best binary memory reaches {rates_cell(best['binary'])}, "
        f"the best bipolar {rates_cell(best['bipolar'])}; no threshold does better "
        f"(metrics.json, `recognition.theta_sweep`).",
        "",
        *_noise_readings_lines(rec["noise_readings"]),
        *_capacity_lines(rec["capacity"]),
        "### On the rules the primary response learned",
        "",
        f"The four associations learned most often (one per antigen, ties broken by team, "
        f"target and behaviour order; section 2): "
        f"{learned_names} (minimum distance {learned['minimum_distance']}; the commonest "
        f"behaviour is {pct(learned['majority_behaviour_fraction'])} of the set).",
        "",
        "| memory | exhaustive (exact) | paper protocol (16 trials) |",
        "| --- | --- | --- |",
    ]
    for name, label in (
        ("binary", "binary"),
        ("bipolar", "bipolar"),
        ("nearest_neighbour", "nearest neighbour, ties broken at random"),
    ):
        block = rec["learned"][name]
        lines.append(
            f"| {label} | {rates_cell(block['exhaustive'])} | "
            f"{rates_cell(block['paper_protocol'])} |"
        )
    pooled = rec["episode_memories"]
    lines += [
        "",
        f"And pooled over the memory of every primary episode ({pooled['bipolar']['memories']} "
        f"memories of {min(pooled['bipolar']['patterns_per_memory'])} to "
        f"{max(pooled['bipolar']['patterns_per_memory'])} pairs: what the secondary responses "
        f"actually recalled from), exhaustive (exact for these memories): binary "
        f"{rates_cell(pooled['binary']['exhaustive'])}, bipolar "
        f"{rates_cell(pooled['bipolar']['exhaustive'])}.",
        "",
    ]
    return lines


def paper_table(table: Mapping[str, Any]) -> list[str]:
    lines = [
        "| memory | bits | paper [95% CI] | ours, exhaustive (exact) | binomial p | consistent? "
        "| ours, paper protocol [95% CI] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for rep, levels in table.items():
        for k, e in levels.items():
            lo, hi = e["paper_ci"]
            lines.append(
                f"| {rep} | {k} | {e['paper_count']}/{e['paper_trials']} = "
                f"{pct(e['paper_rate'])} [{pct(lo)}, {pct(hi)}] | {count(e['exhaustive'])} | "
                f"{_p(e['binomial_p'])} | {'yes' if e['consistent'] else 'no'} | "
                f"{count(e['paper_protocol'])} |"
            )
    return lines


def consistent_entries(table: Mapping[str, Any], consistent: bool) -> list[str]:
    """``"bipolar 1 bit (paper 14/16, ours 75.0%, p = 0.387)"`` for each matching entry."""
    return [
        f"{rep} {k} bit{'' if k == '1' else 's'} (paper {e['paper_count']}/{e['paper_trials']}, "
        f"ours {pct(e['exhaustive']['rate'])}, p = {_p(e['binomial_p'])})"
        for rep, levels in table.items()
        for k, e in levels.items()
        if e["consistent"] == consistent
    ]


def paper_section(metrics: Mapping[str, Any]) -> list[str]:
    """Section 4 of the report: the paper's table beside ours."""
    majority = metrics["recognition"]["pattern_sets"]["learned"]["majority_behaviour_fraction"]
    paper = metrics["paper"]
    return [
        "## 4. The paper's table beside ours",
        "",
        "The paper's rates as counts of 16 trials, with the Clopper-Pearson 95% interval of "
        "that sample; ours with the memories above: the exact rate of the enumeration (no "
        "interval) and our own 16-trial sample by the paper's protocol (with its interval). "
        "*Binomial p*: the two-sided exact binomial test of the paper's count of 16 against our "
        "exact rate; *consistent*: p >= "
        f"{CONSISTENCY_LEVEL:g}, that is, a memory recognising as ours does would give the "
        "paper's count or a less likely one at least that often.",
        "",
        "On PAPER_PATTERNS (the headline comparison):",
        "",
        *paper_table(paper),
        "",
        f"Consistent with our memory: {'; '.join(consistent_entries(paper, True)) or 'none'}. "
        f"Not consistent: {'; '.join(consistent_entries(paper, False)) or 'none'}.",
        "",
        "On the four rules learned most often (section 3). Their commonest behaviour covers "
        f"{pct(majority)} of the set, so a memory that always answered it would score "
        f"{pct(majority)}: read these rates against that, not against 0.",
        "",
        *paper_table(metrics["paper_learned"]),
        "",
    ]


def differences(metrics: Mapping[str, Any]) -> list[str]:
    """The recognition bullets of the report's "where and why we differ" section."""
    rec = metrics["recognition"]
    paper = metrics["paper"]
    widths = [e["paper_ci"][1] - e["paper_ci"][0] for lv in paper.values() for e in lv.values()]
    bip1 = paper["bipolar"]["1"]
    failures = {
        kind: sum(
            rec[rep]["detail"]["exhaustive"][str(k)][kind] for rep in MEMORIES for k in NOISE_LEVELS
        )
        for kind in ("wrong", "undecodable")
    }
    nn_ties = rec["variants"]["nearest_neighbour"]["detail"]["exhaustive"]["2"]
    sweep_best = {
        name: max(sweep.items(), key=lambda kv: (kv[1]["1"], kv[1]["2"], kv[1]["0"]))
        for name, sweep in rec["theta_sweep"].items()
    }
    readings = rec["noise_readings"]["binomial"]
    half = readings["bipolar"]["one_half"]["2"]
    each = readings["bipolar"]["each_half"]["2"]
    learned_ok = consistent_entries(metrics["paper_learned"], True)
    return [
        f"- **Sample size.** The paper's rates fit 16 trials per level (16/16, 14/16, 8/16, "
        f"11/16); their own 95% intervals are {100 * min(widths):.0f} to "
        f"{100 * max(widths):.0f} points wide. One 16-trial sample of our memory moves as "
        f"much: with the bipolar memory at 1 bit (exact rate "
        f"{pct(bip1['exhaustive']['rate'])}) the paper's protocol gives at least the paper's "
        f"14/16 with probability {bip1['p_at_least_paper_count']:.3f}. The exhaustive rates "
        f"are exact for our memory (no interval); the paper protocol shows the spread a "
        f"16-trial experiment has.",
        "- **The tie policy (a departure).** Eqs. 13-14 state it: a net input >= theta is on. "
        "Read that way, eq. 10 on 0/1 vectors at theta = 0 switches every unit on "
        f"({rates_cell(rec['variants']['binary_hebbian_literal']['exhaustive'])}), and the "
        "bipolar memory loses most noisy recalls "
        f"({rates_cell(rec['variants']['bipolar_literal']['exhaustive'])}; binary, hybrid rule: "
        f"{rates_cell(rec['variants']['binary_hybrid_literal']['exhaustive'])}). Our tables "
        "read a net input exactly at theta as off, which gives "
        f"{rates_cell(rec['bipolar']['exhaustive'])} (bipolar) and "
        f"{rates_cell(rec['binary']['exhaustive'])} (binary): the departure is what lifts the "
        f"noisy rates. {_binary_below_bipolar(rec)} Tuning the threshold closes the gap "
        "rather than reproducing it: the "
        f"best binary setting of the sweep ({sweep_best['binary'][0]}) reaches "
        f"{rates_cell(sweep_best['binary'][1])}, the best bipolar ({sweep_best['bipolar'][0]}) "
        f"{rates_cell(sweep_best['bipolar'][1])}.",
        "- **Noise percentages.** Section 6 speaks of one- and two-bit noise, the conclusion of "
        '"25% noise" and "50% noise" for the same numbers. We flip bits of the whole 8-bit '
        "input (Fig. 5 feeds team and target together). Read as 2 flips inside one 4-element "
        f"half, the bipolar memory's exact 2-bit rate is {pct(half['exact_rate'])} (paper "
        f"{half['paper_count']}/16: p = {_p(half['binomial_p'])}); as one flip in each half, "
        f"{pct(each['exact_rate'])} (p = {_p(each['binomial_p'])}). The 1-bit probes are the "
        "same under every reading.",
        f"- **The numbers themselves.** On PAPER_PATTERNS the paper's count is consistent with "
        f"our exact rate (two-sided exact binomial p >= {CONSISTENCY_LEVEL:g}) for "
        f"{'; '.join(consistent_entries(paper, True)) or 'no entry'}, and not for "
        f"{'; '.join(consistent_entries(paper, False)) or 'no entry'}. Our threshold memories' "
        f"failures there are {failures['undecodable']:g} undecodable recalls and "
        f"{failures['wrong']:g} wrong behaviours: they fail by ties, not by confusion. A "
        f"winner-take-all read-out removes the 1-bit losses "
        f"({rates_cell(rec['variants']['bipolar_argmax']['exhaustive'])}); at 2 bits "
        f"{nn_ties['undecodable']:g} of {nn_ties['n']} probes are equidistant from two stored "
        f"patterns, so a read-out that gives no response there cannot exceed "
        f"{pct(rec['variants']['nearest_neighbour']['exhaustive']['2'])}. Guessing among the "
        f"tied patterns reaches "
        f"{pct(rec['variants']['nearest_neighbour_share']['exhaustive']['2'])} on average, but "
        f"that is a different decoder (nearest neighbour with random tie-breaking), not the "
        f"paper's memory. On the learned rules (where confusing two antigens with the same "
        f"behaviour costs nothing) the paper's count is consistent with ours for "
        f"{'; '.join(learned_ok) or 'no entry'}.",
    ]


def summary_lines(metrics: Mapping[str, Any]) -> list[str]:
    """The recognition lines of ``aimem reproduce``'s terminal summary."""
    lines = ["Recognition, paper vs ours (exact rate | binomial p | paper protocol k/16):"]
    for rep, levels in metrics["paper"].items():
        for k, e in levels.items():
            ex, pp = e["exhaustive"], e["paper_protocol"]
            verdict = "consistent" if e["consistent"] else "NOT consistent"
            lines.append(
                f"  {rep:7s} {k} bit  paper {pct(e['paper_rate']):>6s}  ours "
                f"{ex['correct']:g}/{ex['n']} = {pct(ex['rate'])} | p = {_p(e['binomial_p'])} "
                f"{verdict} | {pp['correct']:g}/{pp['n']}"
            )
    return lines
