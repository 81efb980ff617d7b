"""Every decision of an immune controller's B-cells, step by step (``aimem evaluate --trace``).

A :class:`DecisionTrace` sets each B-cell's ``tracer`` (:class:`controllers.teams.BCell`) for
one episode at a time and records, per decision: who decided (the memory or the network), the
behaviour, the antigen's most stimulated behaviour (its learned ``m_i``), ``D`` and the
bearing before the step, the antigen (its elements, space-separated), and the cell's
stimulations ``m_i`` and concentrations ``a_i`` (eqs. 7-8) as the decision left them. It
reads the cell and changes nothing: a traced run's episodes are the untraced run's, byte for
byte (tested).

:func:`trace_summary` groups the decisions by how their episode ended (success, never left
the start, other failure): how many, how many the network made, how many were turns, and how
many chose a behaviour other than the antigen's most stimulated one, the concentrations' lag
behind the stimulations. :func:`plot_trace` draws one episode's concentrations.
"""

from __future__ import annotations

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
# Episode outcomes the summary groups decisions by, in its order.
OUTCOMES: tuple[str, ...] = ("success", "still", "other failure")


class DecisionTrace:
    """The decisions of the B-cells of the controllers it is attached to, in order."""

    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []

    def attach(self, controller: Any, phase: str, episode: int) -> None:
        """Record ``controller``'s decisions as episode ``episode`` of ``phase`` until
        :meth:`detach`; a controller without B-cells raises a ValueError."""
        cells = getattr(controller, "cells", None)
        if not cells:
            raise ValueError(
                f"--trace: {type(controller).__name__} has no B-cells to trace "
                "(immune controllers only)"
            )
        for index, cell in enumerate(cells):
            cell.tracer = self._recorder(phase, episode, index)

    @staticmethod
    def detach(controller: Any) -> None:
        for cell in controller.cells:
            cell.tracer = None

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
            self.rows.append(row)

        return record


def write_trace_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    from experiments.common import write_csv

    return write_csv(path, rows, TRACE_FIELDS)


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


def trace_summary(
    decisions: list[dict[str, Any]], episodes: dict[str, list[dict[str, Any]]]
) -> list[dict[str, Any]]:
    """Per group of ``episodes`` (a name to episode rows, e.g. ``episodes``, ``frozen``) and
    outcome (:data:`OUTCOMES`), the decisions of its episodes (matched by phase and episode):
    how many, made by the network, turns (A1, A2), network decisions of a behaviour whose
    stimulation is below the antigen's highest, and of these the turns where forward (A3)
    has the antigen's highest stimulation alone."""
    out = []
    for group, rows in episodes.items():
        ended = {(row["phase"], row["episode"]): outcome(row) for row in rows}
        for kind in OUTCOMES:
            count = sum(end == kind for end in ended.values())
            picked = [d for d in decisions if ended.get((d["phase"], d["episode"])) == kind]
            if not count:
                continue
            network = [d for d in picked if d["source"] == "network"]
            lagging = [d for d in network if not _most_stimulated(d, d["behaviour"])]
            against_forward = sum(
                d["behaviour"] in (TURN_LEFT, TURN_RIGHT) and _most_stimulated(d, FORWARD, True)
                for d in lagging
            )
            out.append(
                {
                    "episodes": group,
                    "outcome": kind,
                    "count": count,
                    "decisions": len(picked),
                    "by_network": len(network),
                    "turns": sum(d["behaviour"] in (TURN_LEFT, TURN_RIGHT) for d in picked),
                    "not_most_stimulated": len(lagging),
                    "turns_forward_most_stimulated": against_forward,
                }
            )
    return out


def trace_report(summary: list[dict[str, Any]]) -> list[str]:
    """The REPORT.md section of :func:`trace_summary`."""
    lines = [
        "",
        "## Decisions (`trace.csv`, `--trace`)",
        "",
        "| episodes | ended | how many | decisions | by the network | turns (A1, A2) "
        "| network decisions not of the most stimulated behaviour | turns where forward is the "
        "most stimulated |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in summary:
        network = row["by_network"]
        lag = row["not_most_stimulated"]
        share = f"{lag} ({lag / network:.1%})" if network else "0"
        lines.append(
            f"| {row['episodes']} | {row['outcome']} | {row['count']} | {row['decisions']} | "
            f"{network} | {row['turns']} | {share} | {row['turns_forward_most_stimulated']} |"
        )
    lines += [
        "",
        "*still*: out of time with the rod centre's path under 1 cm. A decision of the network "
        "is *not of the most stimulated behaviour* where its behaviour's stimulation `m_i` for "
        "the antigen is below the antigen's highest: the concentrations (eqs. 7-8) chose "
        "against the stimulations; *turns where forward is the most stimulated*: of those, a "
        "turn chosen where forward's stimulation is the antigen's highest alone. Counts over "
        "the run's decisions, of every B-cell (`trace.png`: one episode's concentrations).",
    ]
    return lines


def plot_trace(
    path: Path, decisions: list[dict[str, Any]], phase: str, episode: int, title: str
) -> Path:
    """Episode ``episode`` of ``phase``: each behaviour's concentration per step (B-cell 0),
    the behaviour chosen, and D and the bearing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.common import save_figure

    rows = [
        d for d in decisions if d["phase"] == phase and d["episode"] == episode and d["cell"] == 0
    ]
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
