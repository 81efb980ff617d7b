"""Every decision of an immune controller's B-cells, step by step (``aimem evaluate --trace``).

A :class:`DecisionTrace` sets each B-cell's ``tracer`` (:class:`controllers.teams.BCell`) for
one episode at a time and records, per decision: who decided (the memory or the network), the
behaviour, the antigen's most stimulated behaviour (its learned ``m_i``), ``D`` and the
bearing before the step, the antigen (its elements, space-separated), and the cell's
stimulations ``m_i`` and concentrations ``a_i`` (eqs. 7-8) as the decision left them. It
reads the cell and changes nothing: a traced run's episodes are the untraced run's, byte for
byte (tested). It writes each episode's decisions to ``trace.csv`` when the episode ends and
keeps no more than two episodes' in memory, so a trace is as long as the run allows.

:meth:`DecisionTrace.summary` groups the decisions by how their episode ended (success, never left
the start, other failure): how many, how many the network made, how many were turns, and how
many chose a behaviour other than the antigen's most stimulated one, the concentrations' lag
behind the stimulations (and of those, the turns where forward has the highest stimulation,
alone or tied); and how each B-cell's episode opens (a turn or not) and how it
passes through the antigens that favour forward: a *pass* is a run of a cell's consecutive
decisions in which forward (A3) has the antigen's highest stimulation alone, and the summary
counts the passes, those in which forward was chosen, their lengths, and how far forward's
concentration lay behind the highest at each pass's first decision. :func:`plot_trace` draws
one episode's concentrations.
"""

from __future__ import annotations

import copy
import csv
import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from aimem_marl.behaviours import BEHAVIOUR_LABELS, FORWARD, N_BEHAVIOURS, TURN_LEFT, TURN_RIGHT

TRACE_FIELDS: tuple[str, ...] = (
    "phase",
    "episode",
    "step",
    "cell",
    "source",
    "behaviour",
    "most_stimulated",
    "distance",
    "bearing",
    "antigen",
    *(f"stimulation_{i}" for i in range(N_BEHAVIOURS)),
    *(f"concentration_{i}" for i in range(N_BEHAVIOURS)),
)
# Width of the bins of forward's concentration gap at a pass's start (the summary's
# forward_gap_bins: bin -> [passes without forward, passes with it]; bin k holds gaps in
# [k, k + 1) times this width).
GAP_BIN = 0.05
# A summary entry's fields besides its group and outcome, each with its start, in the order
# summary.json writes them: counters (sums over episodes; the gap sums floats), histograms
# (value -> count) and histograms of [passes without forward, passes with it].
_SUMMARY_START: dict[str, Any] = {
    **dict.fromkeys(
        (
            "count",
            "decisions",
            "by_network",
            "turns",
            "not_most_stimulated",
            "turns_forward_most_stimulated",
            "turns_forward_tied",
            "openings",
            "opening_turns",
            "forward_passes",
            "forward_passes_taken",
        ),
        0,
    ),
    "forward_taken_at": {},
    "forward_missed": {},
    "forward_gap_taken": 0.0,
    "forward_gap_missed": 0.0,
    "forward_gap_bins": {},
}
SUMMARY_HISTOGRAMS: tuple[str, ...] = ("forward_taken_at", "forward_missed")
SUMMARY_PAIRS: tuple[str, ...] = ("forward_gap_bins",)
SUMMARY_COUNTS: tuple[str, ...] = tuple(
    name for name, start in _SUMMARY_START.items() if not isinstance(start, dict)
)
# Episode outcomes the summary groups decisions by, in its order.
OUTCOMES: tuple[str, ...] = ("success", "still", "other failure")


class DecisionTrace:
    """The decisions of the B-cells of the controllers it is attached to, written to ``path``
    (CSV, :data:`TRACE_FIELDS`) an episode at a time and summarised by how each episode ended.

    Memory stays that of two episodes however long the run: the current one, and the one
    :func:`plot_trace` will draw (:attr:`drawn`: the first episode of the learner's own that
    never left its start, else its last). A context manager: the file is closed on exit."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._handle = open(path, "w", newline="")  # noqa: SIM115 (closed by close())
        self._writer = csv.DictWriter(self._handle, TRACE_FIELDS, lineterminator="\n")
        self._writer.writeheader()
        self._episode: list[dict[str, Any]] = []
        self._summary: dict[tuple[str, str], dict[str, Any]] = {}
        self.drawn: list[dict[str, Any]] = []
        self._drawn_still = False

    def __enter__(self) -> DecisionTrace:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._handle.close()

    def attach(self, controller: Any, phase: str, episode: int) -> None:
        """Record ``controller``'s decisions as episode ``episode`` of ``phase`` until
        :meth:`finish`; a controller without B-cells raises a ValueError."""
        cells = getattr(controller, "cells", None)
        if not cells:
            raise ValueError(
                f"--trace: {type(controller).__name__} has no B-cells to trace "
                "(immune controllers only)"
            )
        self._episode = []
        for index, cell in enumerate(cells):
            cell.tracer = self._recorder(phase, episode, index)

    def finish(self, controller: Any, row: dict[str, Any] | None) -> None:
        """Stop recording ``controller`` (its B-cells' tracers unset); with the episode's row
        (None: the episode did not finish), write its decisions and count them."""
        for cell in controller.cells:
            cell.tracer = None
        decisions, self._episode = self._episode, []
        if row is None:
            return
        self._writer.writerows(decisions)
        group, ended = group_of(row["phase"]), outcome(row)
        _add(self._summary, group, ended, decisions)
        if group == "episodes" and not self._drawn_still:
            self.drawn, self._drawn_still = decisions, ended == "still"

    def summary(self) -> list[dict[str, Any]]:
        """Per group (``episodes`` for the learner's own, ``frozen``, ``heldout_learning``)
        and outcome (:data:`OUTCOMES`), in the order they came: the episodes, their
        decisions, those the network made, the turns (A1, A2), the network's decisions of a
        behaviour whose stimulation is below the antigen's highest, and of these the turns
        where forward (A3) has the antigen's highest stimulation alone."""
        return _ordered(self._summary)

    def _recorder(self, phase: str, episode: int, index: int) -> Callable[[Any, Any, float], None]:
        steps = itertools.count()

        def record(cell: Any, decision: Any, bearing: float) -> None:
            network = cell.network
            stimulation = np.asarray(network.stimulation(decision.antigen), dtype=float)
            concentration = np.asarray(network.concentration, dtype=float)
            row = {
                "phase": phase,
                "episode": episode,
                "step": next(steps),
                "cell": index,
                "source": decision.source,
                "behaviour": int(decision.behaviour),
                "most_stimulated": int(np.argmax(stimulation)),
                "distance": float(decision.distance_before),
                "bearing": float(bearing),
                "antigen": " ".join(str(int(v)) for v in np.asarray(decision.antigen).ravel()),
            }
            row.update({f"stimulation_{i}": float(v) for i, v in enumerate(stimulation)})
            row.update({f"concentration_{i}": float(v) for i, v in enumerate(concentration)})
            self._episode.append(row)

        return record


def group_of(phase: str) -> str:
    """The summary's group of an episode's phase: ``episodes`` for the learner's own (primary,
    secondary), else the phase (``frozen``, ``heldout_learning``)."""
    return "episodes" if phase in ("primary", "secondary") else phase


def outcome(row: dict[str, Any]) -> str:
    """An episode row's outcome of :data:`OUTCOMES`."""
    from experiments.evaluate import is_still

    if row["success"]:
        return "success"
    return "still" if is_still(row) else "other failure"


def _most_stimulated(decision: dict[str, Any], behaviour: int, alone: bool = False) -> bool:
    """Whether ``behaviour``'s stimulation is the antigen's highest in ``decision`` (``alone``:
    higher than every other's)."""
    own = decision[f"stimulation_{behaviour}"]
    others = [decision[f"stimulation_{i}"] for i in range(N_BEHAVIOURS) if i != behaviour]
    return own > max(others) if alone else own >= max(others)


def _add(
    summary: dict[tuple[str, str], dict[str, Any]],
    group: str,
    ended: str,
    decisions: list[dict[str, Any]],
) -> None:
    """Count one episode (of ``group``, ended ``ended``) and its ``decisions`` into
    ``summary``."""
    entry = summary.setdefault(
        (group, ended),
        {
            "episodes": group,
            "outcome": ended,
            **{name: copy.copy(start) for name, start in _SUMMARY_START.items()},
        },
    )
    network = [d for d in decisions if d["source"] == "network"]
    lagging = [d for d in network if not _most_stimulated(d, d["behaviour"])]
    entry["count"] += 1
    entry["decisions"] += len(decisions)
    entry["by_network"] += len(network)
    entry["turns"] += sum(d["behaviour"] in (TURN_LEFT, TURN_RIGHT) for d in decisions)
    entry["not_most_stimulated"] += len(lagging)
    turns = [d for d in lagging if d["behaviour"] in (TURN_LEFT, TURN_RIGHT)]
    entry["turns_forward_most_stimulated"] += sum(_most_stimulated(d, FORWARD, True) for d in turns)
    entry["turns_forward_tied"] += sum(
        _most_stimulated(d, FORWARD) and not _most_stimulated(d, FORWARD, True) for d in turns
    )
    for cell in sorted({d["cell"] for d in decisions}):
        own = [d for d in decisions if d["cell"] == cell]
        entry["openings"] += 1
        entry["opening_turns"] += own[0]["behaviour"] in (TURN_LEFT, TURN_RIGHT)
        for favoured, run in itertools.groupby(own, lambda d: _most_stimulated(d, FORWARD, True)):
            if not favoured:
                continue
            run = list(run)
            taken_at = next((k for k, d in enumerate(run, 1) if d["behaviour"] == FORWARD), 0)
            key, length = (
                ("forward_taken_at", taken_at) if taken_at else ("forward_missed", len(run))
            )
            entry[key][str(length)] = entry[key].get(str(length), 0) + 1
            entry["forward_passes"] += 1
            entry["forward_passes_taken"] += bool(taken_at)
            gap = _gap(run[0])
            entry["forward_gap_taken" if taken_at else "forward_gap_missed"] += gap
            bins = entry["forward_gap_bins"].setdefault(str(int(gap // GAP_BIN)), [0, 0])
            bins[bool(taken_at)] += 1
    for key in (*SUMMARY_HISTOGRAMS, *SUMMARY_PAIRS):
        entry[key] = dict(sorted(entry[key].items(), key=lambda item: int(item[0])))


def _gap(decision: dict[str, Any]) -> float:
    """How far forward's concentration lies below the highest in ``decision`` (0 where it is
    the highest)."""
    highest = max(decision[f"concentration_{i}"] for i in range(N_BEHAVIOURS))
    return highest - decision[f"concentration_{FORWARD}"]


def median_of(counts: dict[str, int]) -> float | None:
    """The median of a histogram ``counts`` (value -> how many); None where it is empty."""
    values = [int(value) for value, n in counts.items() for _ in range(n)]
    return float(np.median(values)) if values else None


def _ordered(summary: dict[tuple[str, str], dict[str, Any]]) -> list[dict[str, Any]]:
    """The entries by group, in the order the groups came, then by :data:`OUTCOMES`."""
    groups = list(dict.fromkeys(group for group, _ in summary))
    return [summary[g, o] for g in groups for o in OUTCOMES if (g, o) in summary]


def trace_report(summary: list[dict[str, Any]]) -> list[str]:
    """The REPORT.md section of :meth:`DecisionTrace.summary`."""
    from experiments.evaluate import STILL_MEANING

    lines = [
        "",
        "## Decisions (`trace.csv`, `--trace`)",
        "",
        "| episodes | ended | how many | decisions | by the network | turns (A1, A2) "
        "| network decisions not of the most stimulated behaviour | turns where forward is the "
        "most stimulated | turns where forward ties for the highest |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in summary:
        network = row["by_network"]
        lag = row["not_most_stimulated"]
        share = f"{lag} ({lag / network:.1%})" if network else "0"
        lines.append(
            f"| {row['episodes']} | {row['outcome']} | {row['count']} | {row['decisions']} | "
            f"{network} | {row['turns']} | {share} | {row['turns_forward_most_stimulated']} | "
            f"{row['turns_forward_tied']} |"
        )
    lines += [
        "",
        f"*still*: an episode that {STILL_MEANING}. A decision of the network is *not of "
        "the most stimulated behaviour* where its behaviour's stimulation `m_i` for the "
        "antigen is below the antigen's highest: the concentrations (eqs. 7-8) chose against "
        "the stimulations; *turns where forward is the most stimulated*: of those, a "
        "turn chosen where forward's stimulation is the antigen's highest alone; *where "
        "forward ties*: where it is the highest together with another's. Counts over "
        "the run's decisions, of every B-cell (`trace.png`: one episode's concentrations).",
        "",
        "| episodes | ended | B-cell episodes | opened with a turn | forward's passes | "
        "forward chosen in | forward first chosen at the pass's decision (median) | "
        "length of a pass without forward (median) | "
        "forward's concentration behind the highest at a pass's start, with forward / "
        "without (mean) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in summary:
        passes, with_forward = row["forward_passes"], row["forward_passes_taken"]
        taken, missed = median_of(row["forward_taken_at"]), median_of(row["forward_missed"])
        gaps = [
            f"{row[key] / n:.3f}" if n else "-"
            for key, n in (
                ("forward_gap_taken", with_forward),
                ("forward_gap_missed", passes - with_forward),
            )
        ]
        lines.append(
            f"| {row['episodes']} | {row['outcome']} | {row['openings']} | "
            f"{row['opening_turns']} | {passes} | {with_forward} | "
            f"{_length(taken)} | {_length(missed)} | {' / '.join(gaps)} |"
        )
    lines += [
        "",
        "A *pass* is a run of one B-cell's consecutive decisions in which forward (A3) has "
        "the antigen's highest stimulation alone: the team crossing the antigens that "
        "favour forward. *Forward chosen in*: the passes with a forward decision in them, "
        "and at which of its decisions forward came first (1: at once; `summary.json`'s "
        "`forward_taken_at`: decision -> passes); a pass without forward lasts as long as "
        "the team takes to turn through those antigens (`forward_missed`: length -> "
        "passes); the gap is the highest concentration less forward's at the pass's first "
        f"decision (`forward_gap_bins`: bins of {GAP_BIN:g} -> [passes without forward, "
        "passes with it]).",
    ]
    return lines


def _length(value: float | None) -> str:
    return "-" if value is None else f"{value:g}"


def plot_trace(path: Path, decisions: list[dict[str, Any]], title: str) -> Path:
    """One episode's ``decisions``: each behaviour's concentration per step (B-cell 0), the
    behaviour chosen, and D and the bearing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.common import save_figure

    rows = [d for d in decisions if d["cell"] == 0]
    phase, episode = rows[0]["phase"], rows[0]["episode"]  # an episode has a step at least
    steps = [d["step"] for d in rows]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for i, label in enumerate(BEHAVIOUR_LABELS):
        top.plot(steps, [d[f"concentration_{i}"] for d in rows], lw=1, label=f"a ({label})")
    chosen = [d["behaviour"] for d in rows]
    top.scatter(
        steps,
        [rows[k][f"concentration_{b}"] for k, b in enumerate(chosen)],
        s=6,
        color="black",
        zorder=3,
        label="chosen",
    )
    top.set_ylabel("concentration")
    top.legend(fontsize=7, ncol=5, loc="upper right")
    top.grid(alpha=0.3)
    bottom.plot(steps, [d["distance"] for d in rows], color="tab:blue", lw=1, label="D (m)")
    bottom.plot(steps, [d["bearing"] for d in rows], color="tab:orange", lw=1, label="bearing")
    bottom.set_xlabel("control step")
    bottom.legend(fontsize=7, loc="upper right")
    bottom.grid(alpha=0.3)
    cells = {d["cell"] for d in decisions}
    of = f", B-cell 0 of {len(cells)}" if len(cells) > 1 else ""
    top.set_title(f"{title}: {phase} episode {episode}{of}")
    return save_figure(fig, path)
