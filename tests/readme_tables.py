"""The README's tables of docs/reproduce/metrics.json, as the README prints them (the tests
compare the README with these; a table that changes is regenerated from them)."""

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_prose() -> str:
    """The README with every run of whitespace one space (its sentences across line breaks)."""
    return " ".join(README.read_text().split())


def readme_figures(pattern: str) -> tuple[str, ...]:
    """The groups of ``pattern``'s first match in :func:`readme_prose` (the sentence must be
    there: a reworded one fails its test rather than checking nothing)."""
    found = re.search(pattern, readme_prose())
    assert found is not None, pattern
    return found.groups()


# The ablation rows of the README's heuristics table, in its order.
HEURISTIC_ROWS = (
    "default",
    "table (no network)",
    "eq. 9 on c",
    "bearing term off",
    "bearing weight 0.1",
    "bearing weight 0.4",
    "failure proportional",
    "failed recall retried",
    "memory does not train",
    "priming off",
    "eq. 10 over every pair",
    "update after selection",
    "fulfil: any fall",
    "fulfil: D may rise",
    "gains unclipped",
    "memorise any fulfilling",
    "memorize_threshold=0.3",
    "memorize_threshold=0.6",
    "network kept",
    "episode limit 600",
    "memory of 4 pairs",
    "tie at theta on",
    "antigen from location",
    "m_i from D",
    "m_i from J",
    "paper literal",
    "paper literal, eq. 9 on c",
    "paper literal, m_i from D",
    "paper literal, limit 600",
    "table, paper literal",
)


def rate(cell: Mapping[str, Any]) -> str:
    """``35% [15, 59]``: a rate and its 95% Clopper-Pearson interval, in whole percent."""
    low, high = 100 * cell["ci_low"], 100 * cell["ci_high"]
    return f"{100 * cell['rate']:.0f}% [{low:.0f}, {high:.0f}]"


def mean(cell: Mapping[str, Any]) -> str:
    """``118.2 [98.7, 137.7]``: a mean and its 95% t interval."""
    return f"{cell['mean']:.1f} [{cell['ci_low']:.1f}, {cell['ci_high']:.1f}]"


def paired(row: Mapping[str, Any], response: str = "primary") -> str:
    """``0:13, p = 0.00024``: the pairs only the row won : only the default won, and the
    exact McNemar p; an em dash where there is no test."""
    test = row.get("paired_vs_default")
    if test is None:
        return "\N{EM DASH}"
    t = test[response]
    return f"{t['only_row']}:{t['only_default']}, p = {t['p']:.2g}"


def heuristics_table(ablations: Mapping[str, Any]) -> list[str]:
    """The README's table of the primary response's ablation rows."""
    lines = [
        "| row | primary success, cardinal | paired | held out | paired | obstacles | paired "
        "| secondary steps, cardinal | held out |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in HEURISTIC_ROWS:
        row = ablations[name]
        c, h, o = row["cardinal"], row["heldout"], row["obstacles"]
        if name == "default":  # the reference: nothing to test against
            c, h, o = ({k: v for k, v in s.items() if k != "paired_vs_default"} for s in (c, h, o))
        lines.append(
            f"| {name} | {rate(c['primary_success'])} | {paired(c)} | "
            f"{rate(h['primary_success'])} | {paired(h)} | {rate(o['primary_success'])} | "
            f"{paired(o)} | {mean(c['secondary_steps'])} | {mean(h['secondary_steps'])} |"
        )
    return lines


# The README's tuning table: per alternative cell of experiments/specs/tuning.toml, the
# default it checks and the alternative, in words, in the order of the spec's pairs.
TUNING_ROWS = {
    "joint, literal": ("stimuli re-centred (`network.normalise`), joint", "the literal eqs. 7–8"),
    "per-robot, literal": ("the same, per-robot shared memory", "the literal eqs. 7–8"),
    "joint, stimuli reset per antigen": (
        "stimuli persist over the episode (`network.persistence`)",
        "reset per antigen",
    ),
    "per-robot, stimuli reset per antigen": (
        "the same, per-robot shared memory",
        "reset per antigen",
    ),
    "joint, memory off, stimuli reset per antigen": (
        "the same, joint, memory off, network kept",
        "reset per antigen",
    ),
    "joint, dt 1": (
        "the Euler step `network.dt = 0.5` (one unit of time a control step)",
        "`dt = 1` (two units)",
    ),
    "per-robot, dt 1": ("the same, per-robot shared memory", "`dt = 1` (two units)"),
    "joint, memory off, dt 1": (
        "the same, joint, memory off, network kept",
        "`dt = 1` (two units)",
    ),
    "joint, failure proportional": (
        "a failure teaches −1 (`failure_reinforcement`)",
        "in proportion to the loss",
    ),
    "joint, failed recall retried": (
        "a failed recall is unsuitable (`failed_recall_unsuitable`)",
        "it is retried",
    ),
    "joint, memory does not train": (
        "memory responses train (`learn_from_memory`)",
        "they end the step",
    ),
    "joint, priming off": ("priming from the memory (`prime_from_memory`)", "no priming"),
    "joint, fulfil: any fall": ("`fulfil_threshold = 0.05`", "0: any fall fulfils"),
    "joint, update after selection": (
        "update before the selection (`update_order`)",
        "after it (the paper's step 12)",
    ),
    "joint, eq. 10 over every pair": (
        "one association per antigen (`memory.one_per_antigen`)",
        "eq. 10 over every pair",
    ),
    "joint, bearing term off": ("the bearing term in `J` (`bearing_weight`)", "`D` alone"),
    "joint, memorise any fulfilling": (
        "only the network's best memorised (`memorize_only_best`)",
        "every fulfilling behaviour",
    ),
    "joint, network kept": (
        "the network forgotten between episodes (`keep_network`)",
        "kept",
    ),
    "joint, eq. 9 on c": (
        "eq. 9 on a separate stimulus (`network.squash_feedback`)",
        "on the concentration itself, `c ← squash(c)`",
    ),
    "joint, fulfil: D may rise": (
        "`D` must not rise in a fulfilment (`fulfil_needs_distance`)",
        "a fall of `J` alone",
    ),
    "joint, gains unclipped": (
        "gains clipped to [−1, 1] (`network.clip_reinforcement`)",
        "unclipped",
    ),
    "joint, memory of 4 pairs": (
        "a memory of every antigen met (`memory.capacity = 0`)",
        "its 4 latest pairs (eqs. 10/12's `p = 4`)",
    ),
    "joint, tie at theta on": (
        "a unit at θ is off (`memory.tie_policy`)",
        "on (eq. 13's `≥ θ`)",
    ),
    "joint, antigen from location": (
        "the antigen of heading and sector (`situation`)",
        "of places: where the team and the target lie",
    ),
}


def _interval(cell: Mapping[str, Any]) -> str:
    return f"{cell['point']:.2f} [{cell['ci_low']:.2f}, {cell['ci_high']:.2f}]"


def _signed(value: float) -> str:
    return f"{value:+.2f}".replace("-", "\N{MINUS SIGN}")


def tuning_verdict(pair: Mapping[str, Any]) -> str:
    """Whether a default holds against its alternative on the tuning set: its seeds beat the
    alternative's on success (P's interval above 1/2), else it loses on success (P's interval
    below 1/2), else it is not shown different on success, and then worse or better on path
    efficiency by the same rule there; where the success's paired interval lies off 0 as P's
    does not, the verdict says which way (uncorrected)."""
    success, efficiency = pair["success"], pair["path_efficiency"]
    if success["probability_of_improvement"]["ci_low"] > 0.5:
        return "yes"
    if success["probability_of_improvement"]["ci_high"] < 0.5:
        return "**no**: worse on success"
    verdict = "**no**: not shown different on success"
    if efficiency["probability_of_improvement"]["ci_high"] < 0.5:
        verdict += ", worse on path efficiency"
    elif efficiency["probability_of_improvement"]["ci_low"] > 0.5:
        verdict += ", better on path efficiency"
    paired = success["paired_difference"]
    if paired["ci_low"] > 0:
        verdict += " (paired: the default better)"
    elif paired["ci_high"] < 0:
        verdict += " (paired: the alternative better)"
    return verdict


def tuning_table(study: Mapping[str, Any]) -> list[str]:
    """The README's table of docs/tuning/study.json: every default against its alternative."""
    lines = [
        "| default | alternative | success, default | success, alternative "
        "| P(default better) | difference [paired 95% CI] (detectable) "
        "| holds on the tuning set |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    scenario = study["scenarios"][0]
    for pair in study["pairs"]:
        default, alternative = TUNING_ROWS[pair["b"]]
        success = pair["success"]
        paired = success["paired_difference"]
        cells = [
            _interval(study["by_scenario"][f"{pair[k]} | {scenario}"]["success"]["pooled"])
            for k in ("a", "b")
        ]
        lines.append(
            f"| {default} | {alternative} | {cells[0]} | {cells[1]} | "
            f"{_interval(success['probability_of_improvement'])} | "
            f"{_signed(success['difference'])} [{_signed(paired['ci_low'])}, "
            f"{_signed(paired['ci_high'])}] "
            f"({success['minimum_detectable_difference']:.2f}) | {tuning_verdict(pair)} |"
        )
    return lines
