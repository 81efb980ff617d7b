"""``aimem reproduce``: the paper's section 6 (Figs. 6-9), regenerated and set beside the paper.

One command runs every result of the paper's section 6 on our implementation and writes a
run folder (``--out``):

1. **Primary vs secondary response (Fig. 7)**: the joint team controller from the four
   cardinal starts, a primary episode with an empty memory and then a secondary episode with
   the memory it built, over ``--seeds`` seeds (:mod:`experiments.fig7`); steps, distance
   increases (the oscillation), path length and success with 95% intervals over seeds.
2. **The association rules (Fig. 6)**: what the primary responses memorised, and how often.
3. **Recognition under noise (Figs. 8-9)**: the hetero-associative memory on ``p = 4`` pairs,
   binary and bipolar, 0/1/2 flipped bits of 8, by the paper's protocol (16 seeded random
   trials per level) and by exhaustive enumeration, with Clopper-Pearson intervals; on the
   fixed :data:`~experiments.recognition.PAPER_PATTERNS` and on the rules the primary
   responses learned; and the alternatives (literal tie policy, plain 0/1 Hebbian storage,
   argmax read-out, nearest neighbour, a threshold sweep).
4. **The paper's table beside ours**, with whether each paper value lies in our interval.
5. **What the primary response rests on** (:mod:`experiments.ablations`): the sensitivity
   of the primary response to the network's constants (``metrics.json["sensitivity"]``),
   the "no network" table and every heuristic at the paper's choice on the cardinal
   starts, held-out random starts and an obstacle layout (``["ablations"]``), and the
   per-robot controllers' memory channel (``["channel"]``), in ``--workers`` processes.

``--immune FIELD=VALUE`` changes the Fig. 7 controller's ``ImmuneConfig`` (the study's
rows keep their own settings); ``config.json`` records it with the rest of the run's
configuration.

Files: ``metrics.json`` (deterministic: the same ``--seed`` gives the same bytes),
``config.json``,
``episodes.csv`` and ``traces.csv`` (raw data), ``rules.csv``, ``fig7_distance.png``,
``fig8_binary.png``, ``fig9_bipolar.png``, ``episode_primary.gif``,
``episode_secondary.gif``, ``REPORT.md``, and ``timing.json`` (wall time: the one
non-deterministic file).

The memories the recognition tables call "binary" and "bipolar" (:data:`MEMORIES`) keep the
paper's threshold read-out (eqs. 13-14) at ``theta = 0`` with a net input exactly at
``theta`` read as off (``tie_policy="low"``). Bipolar is the paper's Hebbian rule (eq. 10);
binary is the textbook binary hetero-associative memory (Fausett's hybrid rule: bipolar
storage, 0/1 recall), because the paper's rule on 0/1 vectors has only non-negative
crosstalk (``shared/NOTES.md`` section 1). The alternatives are reported beside them.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import fisher_exact
from tqdm import tqdm

import aimem_marl
from aimem_marl.behaviours import BEHAVIOUR_LABELS
from aimem_marl.encoding import TARGET_STATUS_NAMES, TEAM_STATUS_NAMES
from controllers.memory import HeteroAssociativeMemory, MemoryConfig
from controllers.teams import default_bearing_weight
from experiments import ablations, fig7, reproduce_report
from experiments.common import (
    add_overwrite_argument,
    atomic_write_text,
    immune_config,
    parse_overrides,
    save_figure,
    staged_run_folder,
    write_gif,
    write_json,
)
from experiments.recognition import (
    NOISE_LEVELS,
    PAPER_PATTERNS,
    PAPER_RATES,
    PAPER_TRIALS,
    PatternPair,
    RecognitionResult,
    build_memory,
    clopper_pearson,
    exhaustive_probes,
    nearest_neighbour_rate,
    pattern_arrays,
    recognition_exhaustive,
    recognition_paper_protocol,
)

HELP = "Regenerate the paper's section 6 (Figs. 6-9) on our implementation, beside the paper's."

DEFAULT_SEEDS = 10
QUICK_SEEDS = 2
QUICK_STUDY_SEEDS = 2  # --quick: pairs per sensitivity / ablation row and held-out starts
QUICK_STUDY_ROWS = 2  # --quick: rows per table
RECORDED_PAIR = (0, "N")  # (seed index, start) of the episodes written as GIFs

MEMORIES: dict[str, MemoryConfig] = {
    "binary": MemoryConfig(
        representation="binary", storage="hybrid", theta=0.0, readout="threshold", tie_policy="low"
    ),
    "bipolar": MemoryConfig(
        representation="bipolar",
        storage="hebbian",
        theta=0.0,
        readout="threshold",
        tie_policy="low",
    ),
}
"""The memories of the recognition tables: eqs. (13)/(14) at theta = 0, a tie read as off."""
MEMORY_LABELS: dict[str, str] = {
    "binary": "hybrid storage, eq. 14, theta = 0, a tie is off",
    "bipolar": "Hebbian storage, eq. 13, theta = 0, a tie is off",
}

# The alternatives reported beside MEMORIES: (description, memory; None = nearest neighbour).
VARIANTS: dict[str, tuple[str, MemoryConfig | None]] = {
    "binary_hebbian": (
        "binary, the paper's rule on 0/1 vectors (eq. 10 literally), threshold, tie off",
        MemoryConfig(representation="binary", storage="hebbian", tie_policy="low"),
    ),
    "binary_hebbian_literal": (
        "binary, eq. 10 on 0/1 vectors, eq. 14 literally (net >= theta is on)",
        MemoryConfig(representation="binary", storage="hebbian", tie_policy="high"),
    ),
    "binary_hybrid_literal": (
        "binary, hybrid storage, eq. 14 literally (net >= theta is on)",
        MemoryConfig(representation="binary", storage="hybrid", tie_policy="high"),
    ),
    "bipolar_literal": (
        "bipolar, eq. 13 literally (net >= theta is on)",
        MemoryConfig(representation="bipolar", storage="hebbian", tie_policy="high"),
    ),
    "binary_argmax": (
        "binary, hybrid storage, winner-take-all read-out (a tied maximum is no response)",
        MemoryConfig(representation="binary", storage="hybrid", readout="argmax"),
    ),
    "bipolar_argmax": (
        "bipolar, winner-take-all read-out (a tied maximum is no response)",
        MemoryConfig(representation="bipolar", storage="hebbian", readout="argmax"),
    ),
    "nearest_neighbour": ("Hamming nearest neighbour, a tie is a failure (best decoder)", None),
    "nearest_neighbour_share": (
        "Hamming nearest neighbour, ties broken at random (expected rate)",
        None,
    ),
}
THETA_SWEEP: tuple[float, ...] = (-4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0)


# --- recognition --------------------------------------------------------------------------


def count_distribution(
    memory: HeteroAssociativeMemory,
    patterns: np.ndarray,
    behaviours: np.ndarray,
    n_flips: int,
    trials: int = PAPER_TRIALS,
) -> np.ndarray:
    """Exact distribution of the paper protocol's success count (index 0..trials).

    Trial ``t`` corrupts pattern ``t mod p`` at ``n_flips`` uniformly drawn positions
    (:func:`~experiments.recognition.random_probes`), so the count is a sum of independent
    binomials, one per pattern, whose success probability is that pattern's exhaustive rate.
    """
    probes, source = exhaustive_probes(patterns, n_flips, memory.config.representation)
    hits = memory.recall_batch(probes) == np.asarray(behaviours)[source]
    distribution = np.ones(1)
    for s in range(len(patterns)):
        n_s = len(range(s, trials, len(patterns)))
        p_s = float(hits[source == s].mean())
        k = np.arange(n_s + 1)
        binomial = np.array([math.comb(n_s, j) for j in k]) * p_s**k * (1 - p_s) ** (n_s - k)
        distribution = np.convolve(distribution, binomial)
    return distribution


def _rates(results: Mapping[int, RecognitionResult]) -> dict[str, float]:
    return {str(k): r.rate for k, r in results.items()}


def _details(results: Mapping[int, RecognitionResult]) -> dict[str, dict[str, Any]]:
    return {str(k): r.as_dict() for k, r in results.items()}


def recognition_block(
    config: MemoryConfig, pairs: Sequence[PatternPair], probe_seed: int
) -> dict[str, Any]:
    """Both protocols for a memory of ``config`` holding ``pairs``, every noise level.

    The paper protocol's level ``k`` draws its probes with ``probe_seed + k``
    (as :func:`~experiments.recognition.recognition_by_level`).
    """
    memory, X, behaviours = build_memory(config, pairs)  # noqa: N806
    exhaustive = {k: recognition_exhaustive(memory, X, behaviours, k) for k in NOISE_LEVELS}
    paper = {
        k: recognition_paper_protocol(memory, X, behaviours, k, PAPER_TRIALS, probe_seed + k)
        for k in NOISE_LEVELS
    }
    return {
        "memory": asdict(config),
        "exhaustive": _rates(exhaustive),
        "paper_protocol": _rates(paper),
        "detail": {"exhaustive": _details(exhaustive), "paper_protocol": _details(paper)},
        "paper_protocol_count_distribution": {
            str(k): count_distribution(memory, X, behaviours, k).tolist() for k in NOISE_LEVELS
        },
    }


def nearest_neighbour_block(
    pairs: Sequence[PatternPair], probe_seed: int, ties: str
) -> dict[str, Any]:
    """Nearest-neighbour decoding on the same probes as :func:`recognition_block`."""
    X, behaviours = pattern_arrays(pairs, "bipolar")  # noqa: N806 - Hamming: either form
    exhaustive = {
        k: nearest_neighbour_rate(X, behaviours, k, "bipolar", "exhaustive", ties=ties)
        for k in NOISE_LEVELS
    }
    paper = {
        k: nearest_neighbour_rate(
            X, behaviours, k, "bipolar", "paper", PAPER_TRIALS, probe_seed + k, ties
        )
        for k in NOISE_LEVELS
    }
    return {
        "memory": None,
        "exhaustive": _rates(exhaustive),
        "paper_protocol": _rates(paper),
        "detail": {"exhaustive": _details(exhaustive), "paper_protocol": _details(paper)},
    }


def minimum_distance(pairs: Sequence[PatternPair]) -> int | None:
    """Least Hamming distance between two antigens of a pattern set (None for p < 2)."""
    X, _ = pattern_arrays(pairs, "binary")  # noqa: N806
    if len(X) < 2:
        return None
    return int(min((X[i] != X[j]).sum() for i in range(len(X)) for j in range(i + 1, len(X))))


def pooled_memory_recognition(
    config: MemoryConfig, pattern_sets: Sequence[Sequence[PatternPair]]
) -> dict[str, Any]:
    """Exhaustive recognition pooled over many memories (one per primary episode)."""
    pooled: dict[str, dict[str, Any]] = {}
    for k in NOISE_LEVELS:
        correct = wrong = undecodable = n = 0
        for pairs in pattern_sets:
            memory, X, behaviours = build_memory(config, pairs)  # noqa: N806
            result = recognition_exhaustive(memory, X, behaviours, k)
            correct += int(result.correct)
            wrong += int(result.wrong)
            undecodable += int(result.undecodable)
            n += result.n
        lo, hi = clopper_pearson(correct, n)
        pooled[str(k)] = RecognitionResult(
            k, n, correct, wrong, undecodable, correct / n, lo, hi
        ).as_dict()
    return {
        "memory": asdict(config),
        "exhaustive": {k: v["rate"] for k, v in pooled.items()},
        "detail": {"exhaustive": pooled},
        "memories": len(pattern_sets),
        "patterns_per_memory": [len(p) for p in pattern_sets],
    }


def theta_sweep(config: MemoryConfig) -> dict[str, dict[str, float]]:
    """Exhaustive rates on PAPER_PATTERNS for each threshold and tie policy."""
    sweep: dict[str, dict[str, float]] = {}
    for theta in THETA_SWEEP:
        for tie in ("low", "high"):
            swept = MemoryConfig(**{**asdict(config), "theta": theta, "tie_policy": tie})
            memory, X, behaviours = build_memory(swept, PAPER_PATTERNS)  # noqa: N806
            sweep[f"theta={theta:g},tie={tie}"] = {
                str(k): recognition_exhaustive(memory, X, behaviours, k).rate for k in NOISE_LEVELS
            }
    return sweep


def _patterns_json(pairs: Sequence[PatternPair]) -> list[dict[str, Any]]:
    return [
        {
            "team_status": TEAM_STATUS_NAMES[p.team],
            "target_status": TARGET_STATUS_NAMES[p.target],
            "behaviour": BEHAVIOUR_LABELS[p.behaviour],
        }
        for p in pairs
    ]


def run_recognition(
    learned: Sequence[PatternPair],
    episode_memories: Sequence[Sequence[PatternPair]],
    probe_seed: int,
) -> dict[str, Any]:
    """Every recognition result of the run (the ``"recognition"`` block of metrics.json)."""
    out: dict[str, Any] = {
        name: {"patterns": "paper", **recognition_block(config, PAPER_PATTERNS, probe_seed)}
        for name, config in MEMORIES.items()
    }
    out["variants"] = {}
    for name, (description, config) in VARIANTS.items():
        if config is None:
            ties = "share" if name.endswith("share") else "fail"
            block = nearest_neighbour_block(PAPER_PATTERNS, probe_seed, ties)
        else:
            block = recognition_block(config, PAPER_PATTERNS, probe_seed)
        out["variants"][name] = {"description": description, "patterns": "paper", **block}
    out["theta_sweep"] = {name: theta_sweep(config) for name, config in MEMORIES.items()}
    out["pattern_sets"] = {
        name: {
            "pairs": _patterns_json(pairs),
            "minimum_distance": minimum_distance(pairs),
            # What a memory that always answered the commonest behaviour would score.
            "majority_behaviour_fraction": max(Counter(p.behaviour for p in pairs).values())
            / len(pairs),
        }
        for name, pairs in (("paper", PAPER_PATTERNS), ("learned", learned))
    }
    out["learned"] = {
        name: {"patterns": "learned", **recognition_block(config, learned, probe_seed)}
        for name, config in MEMORIES.items()
    }
    # Ties broken at random: several learned antigens share a behaviour, and a tie between
    # them is no error, which ties="fail" would count as one.
    out["learned"]["nearest_neighbour"] = {
        "patterns": "learned",
        **nearest_neighbour_block(learned, probe_seed, "share"),
    }
    out["episode_memories"] = {
        name: pooled_memory_recognition(config, episode_memories)
        for name, config in MEMORIES.items()
    }
    return out


def compare_with_paper(recognition: Mapping[str, Any]) -> dict[str, Any]:
    """The paper's table (Figs. 8-9) beside ours, entry by entry.

    ``recognition`` maps "binary" and "bipolar" to :func:`recognition_block` results.

    For each representation and noise level: the paper's rate as a count of 16 with its
    Clopper-Pearson interval; ours by both protocols with intervals and whether the paper's
    value lies inside; Fisher's exact test of the paper's count against our exhaustive
    count; and the probability that the paper's protocol run on our memory gives the paper's
    count exactly, or at least / at most it.
    """
    table: dict[str, Any] = {}
    for rep, rates in PAPER_RATES.items():
        table[rep] = {}
        for k, paper_rate in rates.items():
            paper_count = round(paper_rate * PAPER_TRIALS)
            block = recognition[rep]
            exhaustive = block["detail"]["exhaustive"][str(k)]
            paper = block["detail"]["paper_protocol"][str(k)]
            distribution = np.asarray(block["paper_protocol_count_distribution"][str(k)])
            contingency = [
                [paper_count, PAPER_TRIALS - paper_count],
                [int(exhaustive["correct"]), int(exhaustive["n"] - exhaustive["correct"])],
            ]
            table[rep][str(k)] = {
                "paper_rate": paper_rate,
                "paper_count": paper_count,
                "paper_trials": PAPER_TRIALS,
                "paper_ci": list(clopper_pearson(paper_count, PAPER_TRIALS)),
                "exhaustive": exhaustive,
                "paper_inside_exhaustive_ci": bool(
                    exhaustive["ci_low"] <= paper_rate <= exhaustive["ci_high"]
                ),
                "paper_protocol": paper,
                "paper_inside_paper_protocol_ci": bool(
                    paper["ci_low"] <= paper_rate <= paper["ci_high"]
                ),
                "fisher_p": float(fisher_exact(contingency).pvalue),
                "p_paper_count": float(distribution[paper_count]),
                "p_at_least_paper_count": float(distribution[paper_count:].sum()),
                "p_at_most_paper_count": float(distribution[: paper_count + 1].sum()),
            }
    return table


# --- figures and files ----------------------------------------------------------------------


def plot_recognition_protocols(
    block: Mapping[str, Any], path: Path, title: str, paper_rates: Mapping[int, float]
) -> None:
    """Success ratio against flipped bits: both protocols (bars with Clopper-Pearson error
    bars and counts) and the paper's values (diamonds). Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = np.array(NOISE_LEVELS)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    protocols = (
        ("exhaustive", "exhaustive (every flip pattern)", "tab:blue", -0.18),
        ("paper_protocol", f"paper protocol ({PAPER_TRIALS} trials)", "tab:cyan", 0.18),
    )
    for key, label, colour, offset in protocols:
        detail = [block["detail"][key][str(k)] for k in levels]
        rates = np.array([d["rate"] for d in detail])
        errors = np.array(
            [[r - d["ci_low"], d["ci_high"] - r] for r, d in zip(rates, detail, strict=True)]
        ).T
        ax.bar(
            levels + offset, rates, width=0.34, color=colour, yerr=errors, capsize=3, label=label
        )
        for x, d in zip(levels + offset, detail, strict=True):
            ax.text(x, 0.02, f"{d['correct']:g}/{d['n']}", ha="center", fontsize=7)
    ax.plot(
        levels, [paper_rates[k] for k in levels], "D", color="tab:red", markersize=7, label="paper"
    )
    ax.set_xticks(levels)
    ax.set_xlabel("noise (flipped bits of 8)")
    ax.set_ylabel("success ratio")
    ax.set_ylim(0, 1.3)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    fig.tight_layout()
    save_figure(fig, path)


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> None:
    """Rows as CSV, written atomically."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: row[c] for c in columns})
    atomic_write_text(path, buffer.getvalue())


EPISODE_COLUMNS = (
    "seed_index",
    "start",
    "seed",
    "response",
    "success",
    "steps",
    "distance_increases",
    "path_length",
    "final_distance",
    "memory_decisions",
    "network_decisions",
    "memorized",
    "memory_size",
    "decisions_Q1",
    "decisions_Q2",
    "decisions_Q3",
    "decisions_Q4",
    "rod_dropped",
    "hazard",
)
RULE_COLUMNS = (
    "team_status",
    "target_status",
    "target_meaning",
    "behaviour",
    "behaviour_name",
    "count",
    "episodes",
    "fraction",
    "starts",
)


def episode_rows(pairs: Sequence[fig7.ResponsePair]) -> list[dict[str, Any]]:
    """One row per episode (the raw data of Fig. 7's metrics)."""
    rows = []
    for pair in pairs:
        for response in fig7.RESPONSES:
            result = getattr(pair, response)
            rows.append(
                {
                    "seed_index": pair.seed_index,
                    "start": pair.start,
                    "seed": pair.seed,
                    "response": response,
                    **{c: result.summary()[c] for c in EPISODE_COLUMNS[4:]},
                }
            )
    return rows


def trace_rows(pairs: Sequence[fig7.ResponsePair]) -> list[dict[str, Any]]:
    """One row per control step of every episode: the distance traces of Fig. 7."""
    return [
        {
            "seed_index": p.seed_index,
            "start": p.start,
            "response": r,
            "step": i,
            "distance": d,
        }
        for p in pairs
        for r in fig7.RESPONSES
        for i, d in enumerate(getattr(p, r).distances)
    ]


# --- the report -----------------------------------------------------------------------------


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}%"


def _ci(block: Mapping[str, Any], digits: int = 2, pct: bool = False) -> str:
    """``mean [lo, hi]`` of a t-interval or proportion block."""
    if pct:
        return f"{_pct(block['rate'])} [{_pct(block['ci_low'])}, {_pct(block['ci_high'])}]"
    mean = block["mean"]
    if block["ci_low"] is None:
        return f"{mean:.{digits}f} (one seed: no interval)"
    return f"{mean:.{digits}f} [{block['ci_low']:.{digits}f}, {block['ci_high']:.{digits}f}]"


def _count(d: Mapping[str, Any]) -> str:
    return (
        f"{d['correct']:g}/{d['n']} = {_pct(d['rate'])} [{_pct(d['ci_low'])}, {_pct(d['ci_high'])}]"
    )


def _recognition_table(block: Mapping[str, Any]) -> list[str]:
    lines = [
        "| flipped bits | protocol | correct / n = rate [95% CI] | wrong | undecodable |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k in NOISE_LEVELS:
        for key, label in (
            ("paper_protocol", f"paper ({PAPER_TRIALS} trials)"),
            ("exhaustive", "exhaustive"),
        ):
            d = block["detail"][key][str(k)]
            lines.append(f"| {k} | {label} | {_count(d)} | {d['wrong']:g} | {d['undecodable']:g} |")
    return lines


def _rates_cell(rates: Mapping[str, float]) -> str:
    return " / ".join(_pct(rates[str(k)]) for k in NOISE_LEVELS)


def _recognition_section(metrics: Mapping[str, Any]) -> list[str]:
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
        f"(trial t corrupts pattern t mod 4), the sample size the paper's percentages fit. "
        f"*Exhaustive*: every flip pattern of every stored pattern (4, 32, 112 probes), the "
        f"exact rate. *Undecodable*: the output is not exactly one active unit (no suitable "
        f"response; the algorithm falls back to the primary response). Intervals are "
        f"Clopper-Pearson 95%.",
        "",
        f"**Pattern set.** The paper does not list its pairs. The tables use the fixed set "
        f"`PAPER_PATTERNS` ({paper_names}): each team status, target status and behaviour "
        f"once, so the antigens are 4 bits apart (minimum distance "
        f"{rec['pattern_sets']['paper']['minimum_distance']}) and their bipolar forms are "
        f"orthogonal: the best-separated set an 8-bit one-hot code allows, with four distinct "
        f"behaviours, so every confusion between two patterns is an error. It does not depend "
        f"on the seeds. The rules our primary responses learned are reported below as a "
        f"second set.",
        "",
        "**Memories.** *Binary*: Fausett's hybrid rule (bipolar storage, 0/1 recall), eq. 14 at "
        "theta = 0. *Bipolar*: the paper's Hebbian rule, eq. 13 at theta = 0. Both read a net "
        'input exactly at theta as off (tie policy "low"): with one-hot outputs the units of '
        "the other behaviours often sit exactly at 0, and reading them as on (eq. 13/14 "
        "literally) makes nearly every recall undecodable (see the alternatives).",
        "",
        "### Binary (Fig. 8)",
        "",
        *_recognition_table(rec["binary"]),
        "",
        "### Bipolar (Fig. 9)",
        "",
        *_recognition_table(rec["bipolar"]),
        "",
        "### Alternatives (PAPER_PATTERNS; rates at 0 / 1 / 2 flipped bits)",
        "",
        "| memory | exhaustive | paper protocol |",
        "| --- | --- | --- |",
        f"| binary (the table above) | {_rates_cell(rec['binary']['exhaustive'])} | "
        f"{_rates_cell(rec['binary']['paper_protocol'])} |",
        f"| bipolar (the table above) | {_rates_cell(rec['bipolar']['exhaustive'])} | "
        f"{_rates_cell(rec['bipolar']['paper_protocol'])} |",
    ]
    for variant in rec["variants"].values():
        lines.append(
            f"| {variant['description']} | {_rates_cell(variant['exhaustive'])} | "
            f"{_rates_cell(variant['paper_protocol'])} |"
        )
    best = {
        name: max(sweep.values(), key=lambda r: (r["1"], r["2"], r["0"]))
        for name, sweep in rec["theta_sweep"].items()
    }
    lines += [
        "",
        f"Threshold sweep (theta from {THETA_SWEEP[0]:g} to {THETA_SWEEP[-1]:g}, both tie "
        f"policies, exhaustive): the best binary memory reaches {_rates_cell(best['binary'])}, "
        f"the best bipolar {_rates_cell(best['bipolar'])}; no threshold does better "
        f"(metrics.json, `recognition.theta_sweep`).",
        "",
        "### On the rules the primary response learned",
        "",
        f"The four associations learned most often (one per antigen; section 2): "
        f"{learned_names} (minimum distance {learned['minimum_distance']}; the commonest "
        f"behaviour is {_pct(learned['majority_behaviour_fraction'])} of the set).",
        "",
        "| memory | exhaustive | paper protocol |",
        "| --- | --- | --- |",
    ]
    for name, label in (
        ("binary", "binary"),
        ("bipolar", "bipolar"),
        ("nearest_neighbour", "nearest neighbour, ties broken at random"),
    ):
        block = rec["learned"][name]
        lines.append(
            f"| {label} | {_rates_cell(block['exhaustive'])} | "
            f"{_rates_cell(block['paper_protocol'])} |"
        )
    pooled = rec["episode_memories"]
    lines += [
        "",
        f"And pooled over the memory of every primary episode ({pooled['bipolar']['memories']} "
        f"memories of {min(pooled['bipolar']['patterns_per_memory'])} to "
        f"{max(pooled['bipolar']['patterns_per_memory'])} pairs: what the secondary responses "
        f"actually recalled from), exhaustive: binary "
        f"{_rates_cell(pooled['binary']['exhaustive'])}, bipolar "
        f"{_rates_cell(pooled['bipolar']['exhaustive'])}.",
        "",
    ]
    return lines


def _paper_table(table: Mapping[str, Any]) -> list[str]:
    lines = [
        "| memory | bits | paper | ours, exhaustive | in CI | ours, paper protocol | in CI | "
        "Fisher p | P(paper's count) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for rep, levels in table.items():
        for k, e in levels.items():
            lo, hi = e["paper_ci"]
            lines.append(
                f"| {rep} | {k} | {e['paper_count']}/{e['paper_trials']} = "
                f"{_pct(e['paper_rate'])} [{_pct(lo)}, {_pct(hi)}] | {_count(e['exhaustive'])} | "
                f"{'yes' if e['paper_inside_exhaustive_ci'] else 'no'} | "
                f"{_count(e['paper_protocol'])} | "
                f"{'yes' if e['paper_inside_paper_protocol_ci'] else 'no'} | "
                f"{e['fisher_p']:.3g} | {e['p_paper_count']:.3g} |"
            )
    return lines


def _paper_section(metrics: Mapping[str, Any]) -> list[str]:
    majority = metrics["recognition"]["pattern_sets"]["learned"]["majority_behaviour_fraction"]
    return [
        "## 4. The paper's table beside ours",
        "",
        "The paper's rates as counts of 16 trials, with their Clopper-Pearson 95% intervals; "
        "ours with the memories above. *In CI*: whether the paper's value lies in our 95% "
        "Clopper-Pearson interval. *Fisher p*: exact test of the paper's count against our "
        "exhaustive count. *P(paper's count)*: the probability that the paper's protocol "
        f"({PAPER_TRIALS} random trials) run on our memory gives exactly the paper's count "
        "(computed exactly from the per-pattern rates).",
        "",
        "On PAPER_PATTERNS (the headline comparison):",
        "",
        *_paper_table(metrics["paper"]),
        "",
        "On the four rules learned most often (section 3). Their commonest behaviour covers "
        f"{_pct(majority)} of the set, so a memory that always answered it would score "
        f"{_pct(majority)}: read these rates against that, not against 0.",
        "",
        *_paper_table(metrics["paper_learned"]),
        "",
    ]


def _differences_section(metrics: Mapping[str, Any]) -> list[str]:
    f7 = metrics["fig7"]
    p, s = f7["primary"], f7["secondary"]
    rec = metrics["recognition"]
    paper = metrics["paper"]
    env = metrics["config"]["env"]

    def where(table: Mapping[str, Any], inside: bool) -> list[str]:
        return [
            f"{rep} {k} bit{'' if k == '1' else 's'} (paper {_pct(e['paper_rate'])}, ours "
            f"{e['exhaustive']['correct']:g}/{e['exhaustive']['n']} = "
            f"{_pct(e['exhaustive']['rate'])} [{_pct(e['exhaustive']['ci_low'])}, "
            f"{_pct(e['exhaustive']['ci_high'])}])"
            for rep, levels in table.items()
            for k, e in levels.items()
            if e["paper_inside_exhaustive_ci"] == inside
        ]

    holds = (
        s["distance_increases"]["mean"] < p["distance_increases"]["mean"]
        and s["steps"]["mean"] < p["steps"]["mean"]
    )
    fig7_claim = (
        f"The paper's claim {'holds' if holds else 'does not hold'}: the primary response "
        f"oscillates (D rose on {p['distance_increases']['mean']:.2f} steps per episode; D "
        f"never rose in {_pct(p['monotone']['rate'])} of episodes), the secondary response "
        f"{'is close to monotone' if holds else 'is not clearly better'} "
        f"({s['distance_increases']['mean']:.2f} rises per episode; monotone in "
        f"{_pct(s['monotone']['rate'])}) and takes {s['steps']['mean']:.1f} steps against "
        f"{p['steps']['mean']:.1f}."
    )
    behaviours = sorted({r["behaviour"] for r in metrics["rules"]})
    never = [b for b in BEHAVIOUR_LABELS if b not in behaviours]
    sectors = p["decisions_by_target_status"]
    rear = (
        f" ({', '.join(never)} never: the four starts put the target to the team's left and "
        f"the target was behind the team, where backing up would pay, on {sectors['Q3']} of "
        f"{sum(sectors.values())} primary-response decisions)"
        if never
        else ""
    )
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
    learned_inside = where(metrics["paper_learned"], True)
    return [
        "## 5. Where and why we differ from the paper",
        "",
        f"- **Undefined geometry.** The paper gives no arena, robot, rod or target sizes and "
        f"no numbers for Fig. 7, only the shape of two traces. Ours are `RodBearingConfig`'s "
        f"(start {env['start_distance']} m from the target, target radius "
        f"{env['target_radius']} m, rod {env['rod_length']} m, at most {env['max_cycles']} "
        f"control steps), so step counts and path lengths are ours and the comparison with "
        f"Fig. 7 is of its shape. {fig7_claim}",
        "- **The objective.** The paper's affinity is the distance D alone, but a turn in place "
        "leaves D unchanged, so no turn could ever fulfil the objective and be memorised. We "
        "reinforce J = D + kappa |bearing| (`controllers/teams.py`), with kappa = "
        f"{metrics['config']['bearing_weight']:.4f} m/rad (a turn is worth a forward step at "
        "45 degrees bearing); section 7's *bearing term off* row is the paper's D alone.",
        f"- **Undefined rules and patterns.** The text we have does not list the rules of "
        f"Fig. 6 nor the p = 4 pairs of the recognition experiment, so no rule-by-rule "
        f"comparison is possible. `PAPER_PATTERNS` is the most favourable one-hot set "
        f"(minimum distance {rec['pattern_sets']['paper']['minimum_distance']}). The rules our "
        f"primary responses learned form a crowded set (minimum distance "
        f"{rec['pattern_sets']['learned']['minimum_distance']}; its commonest behaviour "
        f"covers {_pct(rec['pattern_sets']['learned']['majority_behaviour_fraction'])} of it) "
        f"and use only {', '.join(behaviours)}{rear}.",
        "- **Eq. 7's typo.** The paper's stimulation term `m_ji c_j c_j` is Farmer's "
        "`m_ji c_i c_j`; our full mode uses Farmer's. The paper ran the simplified eq. 8; "
        f'Fig. 7 here runs mode "{metrics["config"]["controller"]["network"]["mode"]}" '
        "(`controllers.idiotypic`), and the sensitivity rows with a random or learned m_ij "
        "(section 6) run eq. 7 with Farmer's term. Eq. 9 applied to c itself erases the "
        "network's state; we keep the stimulus and the concentration apart, as Ishiguro's "
        "networks do, and re-centre the stimuli after each Euler step (section 6 shows the "
        "literal, un-normalised equations beside them).",
        f"- **Sample size.** The paper's rates fit 16 trials per level (16/16, 14/16, 8/16, "
        f"11/16); their own 95% intervals are {100 * min(widths):.0f} to "
        f"{100 * max(widths):.0f} points wide. One 16-trial sample of our memory moves as "
        f"much: with the bipolar memory at 1 bit (exact rate "
        f"{_pct(bip1['exhaustive']['rate'])}) the paper's protocol gives the paper's 14/16 with "
        f"probability {bip1['p_paper_count']:.3f} and at least 14/16 with probability "
        f"{bip1['p_at_least_paper_count']:.3f}. The exhaustive rates are exact for our "
        f"memory; the paper protocol shows the spread a 16-trial experiment has.",
        "- **Binary storage and the tie policy.** Eq. 10 on 0/1 vectors with eq. 14 read "
        "literally at theta = 0 switches every unit on "
        f"({_rates_cell(rec['variants']['binary_hebbian_literal']['exhaustive'])}); read "
        "literally, eq. 13 also cripples the bipolar memory "
        f"({_rates_cell(rec['variants']['bipolar_literal']['exhaustive'])}). So the tie policy "
        "must be stated, and the paper does not state it. With our binary memory (hybrid rule, "
        "theta = 0) binary recognition is below bipolar, as the paper found, but much further "
        f"below ({_rates_cell(rec['binary']['exhaustive'])} vs "
        f"{_rates_cell(rec['bipolar']['exhaustive'])}). Tuning the threshold closes the gap "
        f"rather than reproducing it: the best binary setting of the sweep "
        f"({sweep_best['binary'][0]}) reaches {_rates_cell(sweep_best['binary'][1])}, the best "
        f"bipolar ({sweep_best['bipolar'][0]}) {_rates_cell(sweep_best['bipolar'][1])}.",
        "- **Noise percentages.** Section 6 speaks of one- and two-bit noise, the conclusion of "
        '"25% noise" and "50% noise" for the same numbers: 1 and 2 bits of a 4-bit vector. '
        "Fig. 5 feeds 8 bits (team and target), so we flip bits of the whole 8-bit input "
        "(1 bit = 12.5%).",
        f"- **The numbers themselves.** On PAPER_PATTERNS the paper's value lies inside our "
        f"exhaustive 95% interval for {'; '.join(where(paper, True)) or 'no entry'}, and "
        f"outside for {'; '.join(where(paper, False)) or 'no entry'}. Our threshold memories' "
        f"failures there are {failures['undecodable']:g} undecodable recalls and "
        f"{failures['wrong']:g} wrong behaviours: they fail by ties, not by confusion. A "
        f"winner-take-all read-out removes the 1-bit losses "
        f"({_rates_cell(rec['variants']['bipolar_argmax']['exhaustive'])}); at 2 bits "
        f"{nn_ties['undecodable']:g} of {nn_ties['n']} probes are equidistant from two stored "
        f"patterns. A read-out that gives no response there cannot exceed "
        f"{_pct(rec['variants']['nearest_neighbour']['exhaustive']['2'])}; guessing among the "
        f"tied patterns gives "
        f"{_pct(rec['variants']['nearest_neighbour_share']['exhaustive']['2'])} on average, "
        f"close to the paper's bipolar 2-bit rate. On the learned rules (where confusing two "
        f"antigens with the same behaviour costs nothing) the paper's value lies inside our "
        f"interval for {'; '.join(learned_inside) or 'no entry'}.",
        "",
    ]


def write_report(path: Path, metrics: Mapping[str, Any]) -> None:
    """REPORT.md: figures, tables, the side-by-side comparison and the differences."""
    config = metrics["config"]
    lines = [
        "# Reproduction of the paper's section 6",
        "",
        f"`aimem reproduce --seeds {config['seeds']} --seed {config['seed']}"
        f"{' --quick' if config['quick'] else ''}`. All numbers are in "
        "[metrics.json](metrics.json) (deterministic for a given `--seed`); raw data in "
        "[episodes.csv](episodes.csv) and [traces.csv](traces.csv).",
        "",
        *reproduce_report.fig7_section(metrics),
        *reproduce_report.rules_section(metrics),
        *_recognition_section(metrics),
        *_paper_section(metrics),
        *_differences_section(metrics),
        *reproduce_report.sensitivity_section(metrics),
        *reproduce_report.ablations_section(metrics),
        *reproduce_report.channel_section(metrics),
    ]
    atomic_write_text(path, "\n".join(lines))


# --- the command ----------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("runs/reproduce"), help="run folder")
    parser.add_argument(
        "--seeds",
        type=int,
        default=None,
        help=f"seeds per start for Fig. 7 (default {DEFAULT_SEEDS}; {QUICK_SEEDS} with --quick)",
    )
    parser.add_argument("--seed", type=int, default=0, help="base seed of every random choice")
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_SEEDS} seeds: a smoke run")
    parser.add_argument(
        "--immune",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="an ImmuneConfig field for Fig. 7 and the rules, dotted for nested ones "
        "(network.k4=2, memory.theta=0.5; repeatable); the sensitivity and ablation rows "
        "keep their own settings",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="processes for the sensitivity and ablation rows (results do not depend on it)",
    )
    add_overwrite_argument(parser)


def run(
    out: Path,
    seeds: int,
    seed: int,
    quick: bool = False,
    immune: list[str] | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """Run everything into ``out``; returns the metrics (as written to metrics.json)."""
    if not 1 <= seeds <= fig7.SEEDS_PER_BASE // len(fig7.STARTS):
        raise ValueError(f"--seeds: expected 1..{fig7.SEEDS_PER_BASE // 4}, got {seeds}")
    if seed < 0:
        raise ValueError(f"--seed: expected >= 0, got {seed}")
    if workers < 1:
        raise ValueError(f"--workers: expected >= 1, got {workers}")
    immune = list(immune or [])
    controller_config = immune_config(immune)
    study_seeds = QUICK_STUDY_SEEDS if quick else ablations.DEFAULT_SEEDS
    n_heldout = QUICK_STUDY_SEEDS if quick else ablations.N_HELDOUT
    # --quick: the first QUICK_STUDY_ROWS rows of each table (default first), a smoke run.
    rows = QUICK_STUDY_ROWS if quick else None
    tasks = ablations.tasks_for(
        "sensitivity", ablations.SENSITIVITY[:rows], ["cardinal"], study_seeds, seed, n_heldout
    )
    tasks += ablations.tasks_for(
        "ablations",
        ablations.ABLATIONS[:rows],
        ablations.ABLATION_SCENARIOS,
        study_seeds,
        seed,
        n_heldout,
    )
    tasks += ablations.tasks_for(
        "channel", ablations.CHANNEL[:rows], ablations.CHANNEL_SCENARIOS, study_seeds, seed, 0
    )
    out.mkdir(parents=True, exist_ok=True)
    n_pairs = seeds * len(fig7.STARTS)
    bar = tqdm(total=n_pairs + len(tasks) + 3, desc="reproduce", unit="task")
    try:
        env = aimem_marl.parallel_env(render_mode="rgb_array", start="N")
        bar.set_postfix_str("Fig. 7: primary/secondary pairs")
        pairs, frames = fig7.run_responses(
            env, seeds, seed, controller_config, RECORDED_PAIR, on_pair=lambda _: bar.update()
        )
        fps = env.metadata["render_fps"]
        target_radius = env.config.target_radius
        env_config = env.config.to_dict()
        bearing_weight = default_bearing_weight(env.config)
        env.close()

        bar.set_postfix_str("Figs. 8-9: recognition")
        probe_seed = seed * fig7.SEEDS_PER_BASE
        learned = fig7.most_learned_patterns(pairs)
        recognition = run_recognition(learned, [p.rules for p in pairs if p.rules], probe_seed)
        bar.update()

        bar.set_postfix_str("sensitivity and ablations")
        study = ablations.run_study(tasks, workers=workers, on_task=lambda _: bar.update())

        metrics: dict[str, Any] = {
            "fig7": fig7.summarise_responses(pairs),
            "rules": fig7.rule_table(pairs),
            "recognition": recognition,
            "paper": compare_with_paper(recognition),
            "paper_learned": compare_with_paper(recognition["learned"]),
            "sensitivity": study["sensitivity"],
            "ablations": study["ablations"],
            "channel": study["channel"],
            "config": {
                "seed": seed,
                "seeds": seeds,
                "quick": quick,
                "starts": list(fig7.STARTS),
                "episode_seed": "seed * 1000 + 4 * seed_index + start_index",
                "recorded_pair": {"seed_index": RECORDED_PAIR[0], "start": RECORDED_PAIR[1]},
                "env": env_config,
                "controller": asdict(controller_config),
                "immune_overrides": parse_overrides(immune, "--immune"),
                "study": ablations.study_config(study_seeds, seed, n_heldout),
                "bearing_weight": bearing_weight,
                "recognition": {
                    "memories": {name: asdict(c) for name, c in MEMORIES.items()},
                    "noise_levels": list(NOISE_LEVELS),
                    "paper_trials": PAPER_TRIALS,
                    "probe_seed": f"{probe_seed} + flipped bits",
                },
            },
        }
        bar.set_postfix_str("figures and files")
        write_json(out / "metrics.json", metrics)
        write_csv(out / "episodes.csv", episode_rows(pairs), EPISODE_COLUMNS)
        write_csv(
            out / "traces.csv",
            trace_rows(pairs),
            ("seed_index", "start", "response", "step", "distance"),
        )
        write_csv(out / "rules.csv", metrics["rules"], RULE_COLUMNS)
        fig7.plot_distance(pairs, out / "fig7_distance.png", target_radius)
        for name, filename, fig in (
            ("binary", "fig8_binary.png", 8),
            ("bipolar", "fig9_bipolar.png", 9),
        ):
            plot_recognition_protocols(
                recognition[name],
                out / filename,
                f"Recognition, {name} inputs (cf. paper Fig. {fig})\n{MEMORY_LABELS[name]}",
                PAPER_RATES[name],
            )
        for response in fig7.RESPONSES:
            write_gif(out / f"episode_{response}.gif", frames[response], fps=fps)
        bar.update()
        bar.set_postfix_str("report")
        write_report(out / "REPORT.md", metrics)
        bar.update()
    finally:
        bar.close()
    return metrics


def print_summary(metrics: Mapping[str, Any], out: Path) -> None:
    """The main numbers, for the terminal."""
    f7 = metrics["fig7"]
    print(f"Fig. 7 ({f7['n_seeds']} seeds x 4 starts; mean [95% CI]):")
    for metric in ("steps", "distance_increases", "path_length"):
        print(
            f"  {metric:20s} primary {_ci(f7['primary'][metric])}  "
            f"secondary {_ci(f7['secondary'][metric])}"
        )
    print(
        f"  {'success':20s} primary {_ci(f7['primary']['success'], pct=True)}  "
        f"secondary {_ci(f7['secondary']['success'], pct=True)}"
    )
    print("Recognition, paper vs ours (exhaustive [95% CI] | paper protocol k/16):")
    for rep, levels in metrics["paper"].items():
        for k, e in levels.items():
            ex, pp = e["exhaustive"], e["paper_protocol"]
            verdict = "inside" if e["paper_inside_exhaustive_ci"] else "OUTSIDE"
            print(
                f"  {rep:7s} {k} bit  paper {_pct(e['paper_rate']):>6s}  ours "
                f"{ex['correct']:g}/{ex['n']} = {_pct(ex['rate'])} [{_pct(ex['ci_low'])}, "
                f"{_pct(ex['ci_high'])}] {verdict}"
                f" | {pp['correct']:g}/{pp['n']}"
            )
    print(f"wrote {out}/REPORT.md, metrics.json and figures")


def main(args: argparse.Namespace) -> int:
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else DEFAULT_SEEDS)
    start = time.perf_counter()
    run_config = {
        "kind": "reproduce",
        "seed": args.seed,
        "seeds": seeds,
        "quick": args.quick,
        "immune_overrides": parse_overrides(args.immune, "--immune"),
    }
    # Written beside --out and renamed into place: the folder is whole or absent.
    with staged_run_folder(args.out, "reproduce", run_config, args.overwrite) as folder:
        write_json(folder / "config.json", run_config)
        metrics = run(folder, seeds, args.seed, args.quick, args.immune, args.workers)
        wall = time.perf_counter() - start
        # Wall time stays out of metrics.json, which must be byte-identical for a given --seed.
        atomic_write_text(
            folder / "timing.json", json.dumps({"wall_time_s": round(wall, 2)}, indent=2) + "\n"
        )
    print_summary(metrics, args.out)
    print(f"wall time {wall:.1f} s")
    return 0
