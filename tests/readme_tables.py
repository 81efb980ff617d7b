"""The README's tables of docs/reproduce/metrics.json, as the README prints them (the tests
compare the README with these; a table that changes is regenerated from them)."""

from collections.abc import Mapping
from typing import Any

# The ablation rows of the README's heuristics table, in its order.
HEURISTIC_ROWS = (
    "default",
    "table (no network)",
    "bearing term off",
    "failure proportional",
    "failed recall retried",
    "memory does not train",
    "priming off",
    "eq. 10 over every pair",
    "update after selection",
    "fulfil: any fall",
    "memorise any fulfilling",
    "memorize_threshold=0.3",
    "memorize_threshold=0.6",
    "network kept",
    "paper literal",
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
