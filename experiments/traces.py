"""``aimem traces``: the decision traces of several ``aimem evaluate --trace`` runs, pooled.

Each run's ``summary.json`` holds its trace summary (:meth:`experiments.decisions.
DecisionTrace.summary`); this pools them by episode group and outcome (counts added, pass
histograms merged), lists each run's figures, and sets the runs against each other on the
question one seed cannot answer: whether forward is chosen in a pass (a run of decisions
where forward has the antigen's highest stimulation) according to how far its concentration
lies behind the highest as the pass begins. Per run, over the learner's own episodes, the
mean gap of the passes in which forward was chosen and of those in which it was not; the
difference of the two, with a Student-t interval over the runs (each run a seed: the runs
are independent, the passes within a run are not, so no interval is put on pooled passes).

It reads the runs' files and writes ``summary.json`` and ``REPORT.md`` into ``--out``
(whole or absent); ``episodes.csv``'s SHA-256 per run ties each traced run to the untraced
run of the same seed, whose episodes it plays byte for byte.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from experiments.common import (
    add_overwrite_argument,
    atomic_write_text,
    counted,
    file_sha256,
    read_json,
    repeated,
    staged_run_folder,
    write_json,
)
from experiments.decisions import (
    GAP_BIN,
    OUTCOMES,
    SUMMARY_COUNTS,
    SUMMARY_HISTOGRAMS,
    SUMMARY_PAIRS,
    median_of,
    trace_report,
)
from experiments.stats import t_interval

HELP = (
    "Pool the decision traces of several 'aimem evaluate --trace' runs: by outcome, per run, "
    "and forward's concentration gap at its passes across the runs (a t interval)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "runs", nargs="+", type=Path, help="folders of 'aimem evaluate --trace' runs"
    )
    parser.add_argument("--out", type=Path, required=True)
    add_overwrite_argument(parser)


def load_run(path: Path) -> dict[str, Any]:
    """A traced run's label, seed, trace summary and episodes.csv digest; a ValueError names
    the run and what it lacks."""
    if not path.is_dir():
        raise ValueError(f"runs: {path} is not a folder")
    config, summary = path / "config.json", path / "summary.json"
    for file in (config, summary, path / "episodes.csv"):
        if not file.is_file():
            raise ValueError(f"runs: {path} has no {file.name} (not an evaluation run)")
    run_config, run_summary = read_json(config), read_json(summary)
    if not isinstance(run_config, dict) or run_config.get("kind") != "evaluation":
        raise ValueError(f"runs: {config} is not an evaluation run's config")
    trace = run_summary.get("trace") if isinstance(run_summary, dict) else None
    if not run_config.get("trace") or not isinstance(trace, list) or not trace:
        raise ValueError(
            f"runs: {path} holds no decision trace (expected a run of 'aimem evaluate --trace')"
        )
    for index, entry in enumerate(trace):
        _check_entry(entry, f"runs: {summary}'s trace entry {index}")
    digest = file_sha256(path / "episodes.csv")
    seed = run_config.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"runs: {config}'s seed must be an integer, got {seed!r}")
    return {
        "run": str(path),
        "label": str(run_config.get("label") or run_config.get("controller")),
        "seed": seed,
        "trace": trace,
        "episodes_sha256": digest,
    }


def _count(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and value >= 0


def _histogram(value: Any, width: int) -> bool:
    """Whether ``value`` is a histogram: integer keys (as strings) to counts (``width`` 1) or
    to pairs of counts (2)."""
    if not isinstance(value, dict):
        return False
    for key, n in value.items():
        if not (isinstance(key, str) and key.lstrip("-").isdigit()):
            return False
        counts = [n] if width == 1 else n
        if not isinstance(counts, list) or len(counts) != width:
            return False
        if not all(_count(c) and float(c).is_integer() for c in counts):
            return False
    return True


def _check_entry(entry: Any, where: str) -> None:
    """A ValueError naming ``where`` and the field, unless ``entry`` is a trace summary's
    entry of this version (:meth:`experiments.decisions.DecisionTrace.summary`)."""
    if not isinstance(entry, dict):
        raise ValueError(f"{where}: expected an object, got {type(entry).__name__}")
    missing = [
        key
        for key in ("episodes", "outcome", *SUMMARY_COUNTS, *SUMMARY_HISTOGRAMS, *SUMMARY_PAIRS)
        if key not in entry
    ]
    if missing:
        raise ValueError(
            f"{where} lacks {', '.join(missing)} (written by an older aimem evaluate "
            "--trace: run it again)"
        )
    if entry["outcome"] not in OUTCOMES or not isinstance(entry["episodes"], str):
        raise ValueError(
            f"{where}: expected a group name and an outcome of {', '.join(OUTCOMES)}, got "
            f"{entry['episodes']!r}, {entry['outcome']!r}"
        )
    for key in SUMMARY_COUNTS:
        if not _count(entry[key]):
            raise ValueError(f"{where}: {key} must be a number >= 0, got {entry[key]!r}")
    for key in SUMMARY_HISTOGRAMS:
        if not _histogram(entry[key], 1):
            raise ValueError(f"{where}: {key} must map integers to counts, got {entry[key]!r}")
    for key in SUMMARY_PAIRS:
        if not _histogram(entry[key], 2):
            raise ValueError(
                f"{where}: {key} must map integers to [count, count], got {entry[key]!r}"
            )


def merge(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Trace-summary entries added into one: counters summed, histograms merged (keys in
    numeric order); its group and outcome are the first entry's."""
    into: dict[str, Any] = {
        "episodes": entries[0]["episodes"],
        "outcome": entries[0]["outcome"],
        **dict.fromkeys(SUMMARY_COUNTS, 0),
    }
    for name in SUMMARY_HISTOGRAMS:
        merged: dict[str, int] = {}
        for entry in entries:
            for value, n in entry[name].items():
                merged[value] = merged.get(value, 0) + n
        into[name] = dict(sorted(merged.items(), key=lambda item: int(item[0])))
    for name in SUMMARY_PAIRS:
        pairs: dict[str, list[int]] = {}
        for entry in entries:
            for value, (missed, taken) in entry[name].items():
                both = pairs.setdefault(value, [0, 0])
                both[0] += missed
                both[1] += taken
        into[name] = dict(sorted(pairs.items(), key=lambda item: int(item[0])))
    for name in SUMMARY_COUNTS:
        into[name] = sum(entry[name] for entry in entries)
    return into


def pool(traces: list[list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """The entries of several trace summaries merged per (group, outcome), the groups in
    the order they first came, the outcomes in :data:`OUTCOMES`' order."""
    keyed: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for trace in traces:
        for entry in trace:
            keyed.setdefault((entry["episodes"], entry["outcome"]), []).append(entry)
    groups = list(dict.fromkeys(group for group, _ in keyed))
    return [merge(keyed[g, o]) for g in groups for o in OUTCOMES if (g, o) in keyed]


def run_row(run: dict[str, Any]) -> dict[str, Any]:
    """One run's figures over its own episodes (group ``episodes``): how many, how many
    succeeded, how many stayed still and their passes, all passes, and the mean gap of the
    passes with and without forward."""
    own = [entry for entry in run["trace"] if entry["episodes"] == "episodes"]
    if not own:
        raise ValueError(f"runs: {run['run']}'s trace has none of the learner's own episodes")
    total = merge(own)
    still = next((e for e in own if e["outcome"] == "still"), None)
    success = next((e for e in own if e["outcome"] == "success"), None)
    taken = total["forward_passes_taken"]
    missed = total["forward_passes"] - taken
    return {
        "run": run["run"],
        "seed": run["seed"],
        "episodes": total["count"],
        "success": success["count"] if success else 0,
        "still": still["count"] if still else 0,
        "still_passes": still["forward_passes"] if still else 0,
        "still_passes_taken": still["forward_passes_taken"] if still else 0,
        "passes": total["forward_passes"],
        "passes_taken": taken,
        "gap_taken": total["forward_gap_taken"] / taken if taken else None,
        "gap_missed": total["forward_gap_missed"] / missed if missed else None,
        "missed_length_median": median_of(total["forward_missed"]),
        "episodes_sha256": run["episodes_sha256"],
        "trace": run["trace"],
    }


def _share(values: list[float]) -> dict[str, Any]:
    """The mean of per-run shares with its 95% Student-t interval, clipped to [0, 1]."""
    estimate = t_interval(values, lower=0.0)
    if estimate["ci_high"] is not None:
        estimate["ci_high"] = min(1.0, estimate["ci_high"])
    return estimate


def across(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Over the runs: their own episodes' success and still shares, and, over the runs with
    passes of both kinds, the mean gap with forward, without, and their difference per run
    (without less with); each a mean with its 95% Student-t interval."""
    both = [r for r in rows if r["gap_taken"] is not None and r["gap_missed"] is not None]
    shares = {
        "success": _share([r["success"] / r["episodes"] for r in rows]),
        "still_share": _share([r["still"] / r["episodes"] for r in rows]),
        "still_passes": sum(r["still_passes"] for r in rows),
        "still_passes_taken": sum(r["still_passes_taken"] for r in rows),
        "runs_with_still": sum(r["still"] > 0 for r in rows),
    }
    if not both:
        return {"runs": 0, **shares}
    return {
        "runs": len(both),
        "gap_taken": t_interval([r["gap_taken"] for r in both]),
        "gap_missed": t_interval([r["gap_missed"] for r in both]),
        "difference": t_interval([r["gap_missed"] - r["gap_taken"] for r in both]),
        **shares,
    }


def _ci(estimate: dict[str, Any]) -> str:
    if estimate.get("ci_low") is None:
        return f"{estimate['mean']:.3f}"
    return f"{estimate['mean']:.3f} [{estimate['ci_low']:.3f}, {estimate['ci_high']:.3f}]"


def _value(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def report(
    label: str, rows: list[dict[str, Any]], pooled: list[dict[str, Any]], gap: dict[str, Any]
) -> str:
    """REPORT.md of a pooled trace."""
    seeds = ", ".join(str(r["seed"]) for r in rows)
    lines = [
        f"# Decision traces: {label}, {len(rows)} runs",
        "",
        f"Seeds {seeds} (`aimem evaluate --trace`, one run each; `aimem traces` pooled them).",
        "",
        "## Across the runs",
        "",
    ]
    own = [entry for entry in pooled if entry["episodes"] == "episodes"]
    total = merge(own) if own else None
    episodes = sum(r["episodes"] for r in rows)
    lines += [
        f"Of the learner's own {episodes} episodes, {sum(r['success'] for r in rows)} "
        f"succeed and {sum(r['still'] for r in rows)} never leave their start: success "
        f"{_ci(gap['success'])}, never leaving {_ci(gap['still_share'])} a run (mean over "
        "runs [95% t interval, clipped to [0, 1]]).",
        "",
    ]
    if total and total["forward_passes"]:
        first = median_of(total["forward_taken_at"])
        at = f", first at the pass's decision {first:g} (median)" if first is not None else ""
        lines.append(
            f"Over the learner's own episodes of all {len(rows)} runs, forward is chosen in "
            f"{total['forward_passes_taken']} of {total['forward_passes']} passes{at}."
        )
    if gap["runs"]:
        lines += [
            "",
            f"In the {counted(gap['runs'], 'run')} with passes of both kinds, forward's "
            "concentration "
            "lies behind the highest at a pass's start by "
            f"{_ci(gap['gap_taken'])} in passes where forward is then chosen and by "
            f"{_ci(gap['gap_missed'])} in passes where it is not (mean over runs [95% t "
            f"interval]); the difference per run, without less with: "
            f"{_ci(gap['difference'])}.",
        ]
    else:
        lines += ["", "No run has passes both with forward and without it."]
    if gap.get("runs_with_still"):
        lines += [
            "",
            f"In the still episodes of the {counted(gap['runs_with_still'], 'run')} that have "
            "any, "
            f"forward is chosen in {gap['still_passes_taken']} of their "
            f"{gap['still_passes']} passes.",
        ]
    else:
        lines += ["", "No run has still episodes of its own."]
    if total and total["forward_passes"]:
        lines += ["", "![passes by gap](gaps.png)"]
    lines += [
        "",
        "| seed | own episodes | success | still | passes in still episodes (forward chosen in) | "
        "passes (forward chosen in) | gap at the start, with forward / without (mean) | "
        "length of a pass without forward (median) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['seed']} | {r['episodes']} | {r['success']} | {r['still']} | "
            f"{r['still_passes']} "
            f"({r['still_passes_taken']}) | {r['passes']} ({r['passes_taken']}) | "
            f"{_value(r['gap_taken'])} / {_value(r['gap_missed'])} | "
            f"{_value(r['missed_length_median'], 1)} |"
        )
    lines += ["", "## Pooled over the runs"]
    lines += trace_report(pooled)[2:]
    lines += [
        "",
        "What this does not show: the passes of one run are not independent (a cell's passes "
        "follow each other within an episode, and its stimulations carry over between "
        "episodes), so the pooled counts carry no interval; the runs are, and the t "
        "intervals are over them. The gap is read after the pass's first decision, as the "
        "trace records the concentrations.",
        "",
    ]
    return "\n".join(lines)


def plot_gaps(path: Path, own: dict[str, Any], label: str) -> Path:
    """The passes of the learner's own episodes (``own``: their merged entry) by forward's
    gap at their start: the share in which forward was chosen, and how many there are."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from experiments.common import save_figure

    bins = own["forward_gap_bins"]
    starts = [int(k) * GAP_BIN for k in bins]
    missed = [bins[k][0] for k in bins]
    taken = [bins[k][1] for k in bins]
    centres = [x + GAP_BIN / 2 for x in starts]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    top.plot(centres, [t / (t + m) for t, m in zip(taken, missed, strict=True)], "o-", ms=3, lw=1)
    top.set_ylabel("share with forward chosen")
    top.set_ylim(-0.03, 1.03)
    top.grid(alpha=0.3)
    top.set_title(f"{label}: forward's passes by its concentration gap at their start")
    bottom.bar(starts, missed, width=GAP_BIN, align="edge", label="forward not chosen")
    bottom.bar(starts, taken, width=GAP_BIN, align="edge", bottom=missed, label="forward chosen")
    bottom.set_xlabel("highest concentration less forward's, at the pass's first decision")
    bottom.set_ylabel("passes")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    return save_figure(fig, path)


def main(args: argparse.Namespace) -> int:
    twice = repeated(args.runs)
    if twice is not None:
        raise ValueError(f"runs: {twice} is given twice")
    out = args.out.resolve()
    for path in args.runs:
        resolved = path.resolve()
        if out == resolved or out in resolved.parents or resolved in out.parents:
            raise ValueError(
                f"--out {args.out}: is, holds or lies in the run {path}, which it reads; "
                "expected a folder outside every run"
            )
    runs = sorted((load_run(path) for path in args.runs), key=lambda run: run["seed"])
    labels = sorted({run["label"] for run in runs})
    if len(labels) > 1:
        raise ValueError(f"runs: expected runs of one learner, got {', '.join(map(repr, labels))}")
    seeds = [run["seed"] for run in runs]
    twin = next((a for a, b in zip(seeds, seeds[1:], strict=False) if a == b), None)
    if twin is not None:
        raise ValueError(f"runs: two runs of seed {twin} (expected one run a seed)")
    rows = [run_row(run) for run in runs]
    pooled = pool([run["trace"] for run in runs])
    gap = across(rows)
    config = {"kind": "traces", "runs": [str(p) for p in args.runs]}
    with staged_run_folder(args.out, "traces", config, args.overwrite) as folder:
        write_json(folder / "config.json", config)
        write_json(
            folder / "summary.json",
            {"label": labels[0], "runs": rows, "pooled": pooled, "across": gap},
        )
        atomic_write_text(folder / "REPORT.md", report(labels[0], rows, pooled, gap))
        own = [entry for entry in pooled if entry["episodes"] == "episodes"]
        total = merge(own) if own else None
        if total and total["forward_passes"]:
            plot_gaps(folder / "gaps.png", total, labels[0])
    print(f"wrote {args.out}/ ({len(runs)} runs of {labels[0]})")
    return 0
