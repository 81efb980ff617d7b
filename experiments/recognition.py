"""Recognition of noisy antigens by the hetero-associative memory: the paper's Figs. 8-9.

The paper (section 6) stores ``p = 4`` pairs (eq. 10), flips 0, 1 or 2 of the 8 input bits
and reports the success ratio of recall: binary 100 / 87.5 / 50 %, bipolar 100 / 87.5 /
68.7 % (:data:`PAPER_RATES`). Those numbers fit 16 noisy trials per noise level (14/16, 8/16,
11/16), so this module offers two protocols on the same memory:

* :func:`recognition_exhaustive`: every stored pattern with every combination of
  ``n_flips`` flipped positions (4 x C(8, 2) = 112 probes at 2 bits). That is the whole
  population of probes, so its rate is **exact**: it carries no interval and is not tested
  as if it were a sample;
* :func:`recognition_paper_protocol`: 16 seeded random probes, patterns cycled through,
  flip positions drawn without replacement: the paper's sample size, with its spread and a
  Clopper-Pearson interval.

:func:`compare_with_paper` tests each of the paper's 16-trial counts against our exact rate
with a two-sided exact binomial test (:func:`experiments.stats.binomial_test`): a small
p-value says the paper's count is unlikely from a memory that recognises as ours does.
:func:`noise_readings` puts the paper's other reading of its noise ("25% / 50% noise" of a
4-element input: flips inside one half, one flip in each half) beside the 8-bit reading,
and :func:`capacity` places the 100% of clean recall on the orthogonal
:data:`PAPER_PATTERNS` beside random associations at ``p = 4, 8, 16``.
:func:`nearest_neighbour_rate` gives the best any decoder can do on the same probes
(Hamming nearest neighbour). The functions are pure; :func:`plot_recognition` and
:func:`plot_recognition_protocols` draw figures in the style of the paper's.

**The tie policy.** Eqs. (13)-(14) say ``y_j = 1 if y_net_j >= theta``: a net input exactly
at ``theta`` is on (``tie_policy="high"``). The memories of the recognition tables
(:data:`MEMORIES`) read it as off (``"low"``), a departure from the paper: with one-hot
outputs the units of the other behaviours often sit exactly at 0, and the literal reading
switches them on, so that most noisy recalls decode to no behaviour (the ``*_literal``
variants of :data:`VARIANTS` report its effect).
"""

from __future__ import annotations

import itertools
import math
import os
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from aimem_marl.behaviours import BEHAVIOUR_LABELS
from aimem_marl.encoding import (
    DEFAULT_CODE,
    TARGET_STATUS_NAMES,
    TEAM_STATUS_NAMES,
    AntigenCode,
    Representation,
)
from aimem_marl.io import atomic_open
from controllers.memory import HeteroAssociativeMemory, MemoryConfig
from experiments.common import save_figure
from experiments.stats import (
    IntervalEstimate,
    binomial_test,
    clopper_pearson,
    interval_estimate,
    mean,
)

# The paper's success ratios (section 6, Figs. 8-9) by representation and flipped bits.
PAPER_RATES: dict[str, dict[int, float]] = {
    "binary": {0: 1.0, 1: 0.875, 2: 0.5},
    "bipolar": {0: 1.0, 1: 0.875, 2: 0.6875},
}
PAPER_TRIALS = 16
NOISE_LEVELS: tuple[int, ...] = (0, 1, 2)
CAPACITY_SIZES: tuple[int, ...] = (4, 8, 16)
CAPACITY_MEMORIES = 200

Protocol = Literal["exhaustive", "paper"]
CONSISTENCY_LEVEL = 0.05
"""A paper count whose two-sided binomial p-value is at least this is called consistent."""
TieRule = Literal["fail", "share"]


class PatternPair(NamedTuple):
    """One association of the memory: (team status, target status) -> behaviour index."""

    team: int
    target: int
    behaviour: int


PAPER_PATTERNS: tuple[PatternPair, ...] = (
    PatternPair(team=0, target=0, behaviour=2),  # N, target in front (Q1) -> A3 forward
    PatternPair(team=1, target=1, behaviour=0),  # E, target to the left (Q2) -> A1 turn left
    PatternPair(team=2, target=3, behaviour=1),  # S, target to the right (Q4) -> A2 turn right
    PatternPair(team=3, target=2, behaviour=3),  # W, target behind (Q3) -> A4 backward
)
"""The ``p = 4`` pairs (eq. 10) used for the recognition experiment.

The paper does not list its pairs; it shows "some association rules" found by the primary
response (Fig. 6) and feeds the memory a team status and a target status (Fig. 5). These
four are the rod-bearing task's natural rules in the team's own frame (target ahead: go
forward; left: turn left; right: turn right; behind: back up), each seen from a different
heading, so that the two one-hot halves are paired one-to-one: every team status and every
target status appears once, every behaviour once. Any two antigens then differ in 4 of 8
bits (minimum Hamming distance 4), the best an 8-bit one-hot code allows for 4 patterns, and
their bipolar versions are orthogonal, so noise-free recall is exact for every storage rule
except plain 0/1 Hebbian storage read by eq. (14) literally at ``theta = 0`` (every unit on).
Encoded with :data:`aimem_marl.encoding.DEFAULT_CODE` by :func:`pattern_arrays`.
"""


def pattern_arrays(
    pairs: Sequence[PatternPair] = PAPER_PATTERNS,
    representation: Representation = "bipolar",
    code: AntigenCode = DEFAULT_CODE,
) -> tuple[np.ndarray, np.ndarray]:
    """The antigens ``X`` (p, n_bits, int8) and behaviours (p,) of a pattern set."""
    X = np.array([code.encode(p.team, p.target, representation) for p in pairs], dtype=np.int8)  # noqa: N806
    behaviours = np.array([p.behaviour for p in pairs], dtype=np.int64)
    return X, behaviours


def build_memory(
    config: MemoryConfig,
    pairs: Sequence[PatternPair] = PAPER_PATTERNS,
    code: AntigenCode = DEFAULT_CODE,
) -> tuple[HeteroAssociativeMemory, np.ndarray, np.ndarray]:
    """A memory of ``config`` holding ``pairs``; also returns their ``X`` and behaviours."""
    X, behaviours = pattern_arrays(pairs, config.representation, code)  # noqa: N806
    memory = HeteroAssociativeMemory(config)
    for x, behaviour in zip(X, behaviours, strict=True):
        memory.memorize(x, int(behaviour))
    return memory, X, behaviours


@dataclass(frozen=True)
class RecognitionResult:
    """Outcome of recalling ``n`` noisy probes with ``n_flips`` flipped bits each.

    ``correct + wrong + undecodable == n`` (undecodable: no suitable response). For a
    nearest-neighbour reference with shared ties, ``correct`` may be fractional (an
    expectation); ``ci_low``/``ci_high`` then use it rounded down/up. ``exact``: the probes
    are every probe there is (an enumeration), so ``rate`` is the exact rate and
    ``ci_low``/``ci_high`` are None; else a sample with its Clopper-Pearson interval.
    """

    n_flips: int
    n: int
    correct: float
    wrong: float
    undecodable: float
    rate: float
    ci_low: float | None
    ci_high: float | None
    exact: bool = False

    def as_dict(self) -> dict[str, Any]:
        """The result as a plain dict (for JSON / CSV)."""
        return asdict(self)


def score(
    recalled: np.ndarray,
    expected: np.ndarray,
    n_flips: int,
    confidence: float = 0.95,
    exact: bool = False,
) -> RecognitionResult:
    """Count correct / wrong / undecodable (-1) recalls against the expected behaviours;
    ``exact``: the probes are an enumeration (no interval), else a sample (Clopper-Pearson)."""
    recalled = np.asarray(recalled)
    expected = np.asarray(expected)
    if recalled.shape != expected.shape or recalled.ndim != 1 or recalled.size == 0:
        raise ValueError(
            f"score: recalled and expected must be equal non-empty 1-d arrays, "
            f"got {recalled.shape} and {expected.shape}"
        )
    n = int(recalled.size)
    correct = int(np.count_nonzero(recalled == expected))
    undecodable = int(np.count_nonzero(recalled < 0))
    lo, hi = (None, None) if exact else clopper_pearson(correct, n, confidence)
    return RecognitionResult(
        n_flips, n, correct, n - correct - undecodable, undecodable, correct / n, lo, hi, exact
    )


# --- probes --------------------------------------------------------------------------------


def flip_bits(
    pattern: np.ndarray, positions: Sequence[int], representation: Representation
) -> np.ndarray:
    """A copy of ``pattern`` with the bits at ``positions`` flipped (0<->1 or -1<->+1)."""
    probe = np.array(pattern, dtype=np.int8)
    idx = list(positions)
    probe[idx] = 1 - probe[idx] if representation == "binary" else -probe[idx]
    return probe


def exhaustive_probes(
    patterns: np.ndarray, n_flips: int, representation: Representation
) -> tuple[np.ndarray, np.ndarray]:
    """Every pattern with every combination of ``n_flips`` flipped positions.

    Returns the probes ``(p * C(n_bits, n_flips), n_bits)`` and the index of each probe's
    source pattern.
    """
    patterns = _check_patterns(patterns, n_flips)
    combos = list(itertools.combinations(range(patterns.shape[1]), n_flips))
    return probes_at(patterns, combos, representation)


def random_probes(
    patterns: np.ndarray,
    n_flips: int,
    representation: Representation,
    trials: int = PAPER_TRIALS,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """``trials`` probes: trial ``t`` flips ``n_flips`` distinct random positions of pattern
    ``t mod p``, drawn by ``numpy.random.default_rng(seed)``.

    Returns the probes ``(trials, n_bits)`` and the index of each probe's source pattern.
    """
    patterns = _check_patterns(patterns, n_flips)
    if trials < 1:
        raise ValueError(f"trials: expected >= 1, got {trials}")
    rng = np.random.default_rng(seed)
    source = np.arange(trials) % len(patterns)
    probes = [
        flip_bits(
            patterns[s], rng.choice(patterns.shape[1], n_flips, replace=False), representation
        )
        for s in source
    ]
    return np.array(probes, dtype=np.int8), source


def _check_patterns(patterns: np.ndarray, n_flips: int) -> np.ndarray:
    patterns = np.asarray(patterns)
    if patterns.ndim != 2 or patterns.shape[0] == 0:
        raise ValueError(f"patterns: expected shape (p, n_bits) with p >= 1, got {patterns.shape}")
    if not 0 <= n_flips <= patterns.shape[1]:
        raise ValueError(f"n_flips: expected 0..{patterns.shape[1]}, got {n_flips}")
    return patterns


# --- recognition rates ---------------------------------------------------------------------


def recognition_exhaustive(
    memory: HeteroAssociativeMemory,
    patterns: np.ndarray,
    behaviours: np.ndarray,
    n_flips: int,
) -> RecognitionResult:
    """The memory's recognition of every ``n_flips``-bit corruption of every pattern: the
    exact rate (no interval)."""
    probes, source = exhaustive_probes(patterns, n_flips, memory.config.representation)
    return score(memory.recall_batch(probes), np.asarray(behaviours)[source], n_flips, exact=True)


def recognition_paper_protocol(
    memory: HeteroAssociativeMemory,
    patterns: np.ndarray,
    behaviours: np.ndarray,
    n_flips: int,
    trials: int = PAPER_TRIALS,
    seed: int = 0,
) -> RecognitionResult:
    """The memory's recognition of ``trials`` seeded random ``n_flips``-bit probes
    (:func:`random_probes`): the paper's protocol, 16 trials per noise level."""
    probes, source = random_probes(patterns, n_flips, memory.config.representation, trials, seed)
    return score(memory.recall_batch(probes), np.asarray(behaviours)[source], n_flips)


def nearest_neighbour_recall(
    patterns: np.ndarray, behaviours: np.ndarray, probes: np.ndarray
) -> np.ndarray:
    """Hamming nearest-neighbour decoding: the behaviour of the closest stored pattern,
    -1 where two or more patterns are equally close (a tie is a failure)."""
    patterns = np.asarray(patterns)
    distance = (np.asarray(probes)[:, None, :] != patterns[None, :, :]).sum(axis=2)
    nearest = distance == distance.min(axis=1, keepdims=True)
    unique = nearest.sum(axis=1) == 1
    return np.where(unique, np.asarray(behaviours)[distance.argmin(axis=1)], -1)


def nearest_neighbour_rate(
    patterns: np.ndarray,
    behaviours: np.ndarray,
    n_flips: int,
    representation: Representation,
    protocol: Protocol = "exhaustive",
    trials: int = PAPER_TRIALS,
    seed: int = 0,
    ties: TieRule = "fail",
) -> RecognitionResult:
    """The best-possible reference: Hamming nearest neighbour on the same probes as
    :func:`recognition_exhaustive` (``protocol="exhaustive"``) or
    :func:`recognition_paper_protocol` (``"paper"``, same ``trials`` and ``seed``).

    ``ties="fail"`` counts a tie among the nearest patterns as undecodable; ``"share"``
    credits ``1/t`` of a success for a ``t``-way tie that holds the right behaviour: the
    expected rate of breaking ties uniformly at random (fractional counts).
    """
    if protocol == "exhaustive":
        probes, source = exhaustive_probes(patterns, n_flips, representation)
    elif protocol == "paper":
        probes, source = random_probes(patterns, n_flips, representation, trials, seed)
    else:
        raise ValueError(f"protocol: expected 'exhaustive' or 'paper', got {protocol!r}")
    return nearest_neighbour_score(
        patterns, behaviours, probes, source, n_flips, ties, exact=protocol == "exhaustive"
    )


def nearest_neighbour_score(
    patterns: np.ndarray,
    behaviours: np.ndarray,
    probes: np.ndarray,
    source: np.ndarray,
    n_flips: int,
    ties: TieRule = "fail",
    exact: bool = True,
) -> RecognitionResult:
    """Nearest-neighbour decoding of given probes (see :func:`nearest_neighbour_rate`)."""
    behaviours = np.asarray(behaviours)
    expected = behaviours[source]
    if ties == "fail":
        recalled = nearest_neighbour_recall(patterns, behaviours, probes)
        return score(recalled, expected, n_flips, exact=exact)
    if ties != "share":
        raise ValueError(f"ties: expected 'fail' or 'share', got {ties!r}")
    distance = (probes[:, None, :] != np.asarray(patterns)[None, :, :]).sum(axis=2)
    nearest = distance == distance.min(axis=1, keepdims=True)
    hits = (nearest & (behaviours[None, :] == expected[:, None])).sum(axis=1)
    correct = float((hits / nearest.sum(axis=1)).sum())
    n = len(probes)
    lo = hi = None
    if not exact:
        lo = clopper_pearson(int(np.floor(correct)), n)[0]
        hi = clopper_pearson(int(np.ceil(correct)), n)[1]
    return RecognitionResult(n_flips, n, correct, n - correct, 0.0, correct / n, lo, hi, exact)


def recognition_by_level(
    config: MemoryConfig,
    protocol: Protocol = "exhaustive",
    levels: Sequence[int] = NOISE_LEVELS,
    pairs: Sequence[PatternPair] = PAPER_PATTERNS,
    trials: int = PAPER_TRIALS,
    seed: int = 0,
) -> dict[int, RecognitionResult]:
    """Recognition of a memory of ``config`` holding ``pairs``, at each noise level.

    With the paper protocol, level ``k`` draws its probes with ``seed + k``, so the levels
    are independent samples and each is reproducible on its own.
    """
    memory, X, behaviours = build_memory(config, pairs)  # noqa: N806
    results: dict[int, RecognitionResult] = {}
    for k in levels:
        if protocol == "exhaustive":
            results[k] = recognition_exhaustive(memory, X, behaviours, k)
        elif protocol == "paper":
            results[k] = recognition_paper_protocol(memory, X, behaviours, k, trials, seed + k)
        else:
            raise ValueError(f"protocol: expected 'exhaustive' or 'paper', got {protocol!r}")
    return results


# --- the recognition experiment of aimem reproduce --------------------------------------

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


def count_distribution(
    memory: HeteroAssociativeMemory,
    patterns: np.ndarray,
    behaviours: np.ndarray,
    n_flips: int,
    trials: int = PAPER_TRIALS,
) -> np.ndarray:
    """Exact distribution of the paper protocol's success count (index 0..trials).

    Trial ``t`` corrupts pattern ``t mod p`` at ``n_flips`` uniformly drawn positions
    (:func:`random_probes`), so the count is a sum of independent
    binomials, one per pattern, whose success probability is that pattern's exhaustive rate.
    Computed in exact rational arithmetic, each probability then rounded once to the nearest
    float: the same bits on every CPU (numpy's vector ``power`` and ``convolve``, whose sums
    go to a BLAS kernel chosen by the CPU, gave other last bits on another CPU).
    """
    probes, source = exhaustive_probes(patterns, n_flips, memory.config.representation)
    hits = memory.recall_batch(probes) == np.asarray(behaviours)[source]
    distribution = [Fraction(1)]
    for s in range(len(patterns)):
        n_s = len(range(s, trials, len(patterns)))
        mine = source == s
        p_s = Fraction(int(hits[mine].sum()), int(mine.sum()))
        binomial = [math.comb(n_s, j) * p_s**j * (1 - p_s) ** (n_s - j) for j in range(n_s + 1)]
        convolved = [Fraction(0)] * (len(distribution) + n_s)
        for i, a in enumerate(distribution):
            for j, b in enumerate(binomial):
                convolved[i + j] += a * b
        distribution = convolved
    return np.array([float(p) for p in distribution])


def _rates(results: Mapping[int, RecognitionResult]) -> dict[str, float]:
    return {str(k): r.rate for k, r in results.items()}


def _details(results: Mapping[int, RecognitionResult]) -> dict[str, dict[str, Any]]:
    return {str(k): r.as_dict() for k, r in results.items()}


def recognition_block(
    config: MemoryConfig, pairs: Sequence[PatternPair], probe_seed: int
) -> dict[str, Any]:
    """Both protocols for a memory of ``config`` holding ``pairs``, every noise level.

    The paper protocol's level ``k`` draws its probes with ``probe_seed + k``
    (as :func:`recognition_by_level`).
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
    """Exhaustive recognition pooled over many memories (one per primary episode): the exact
    rate over these memories' probes."""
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
        # Every probe of every one of these memories: exact for them, no interval.
        pooled[str(k)] = RecognitionResult(
            k, n, correct, wrong, undecodable, correct / n, None, None, True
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
    capacity_memories: int = CAPACITY_MEMORIES,
) -> dict[str, Any]:
    """Every recognition result of the run (the ``"recognition"`` block of metrics.json):
    the paper's two memories and the alternatives, the threshold sweep, the learned rules,
    the memories of the primary episodes, the noise readings (``noise_readings``) and the
    capacity table (``capacity``, ``capacity_memories`` random memories per size)."""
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
    out["noise_readings"] = noise_readings(PAPER_PATTERNS)
    out["capacity"] = capacity(seed=probe_seed, memories=capacity_memories)
    return out


def compare_with_paper(recognition: Mapping[str, Any]) -> dict[str, Any]:
    """The paper's table (Figs. 8-9) beside ours, entry by entry.

    ``recognition`` maps "binary" and "bipolar" to :func:`recognition_block` results.

    For each representation and noise level: the paper's rate as a count of 16 trials, with
    the Clopper-Pearson interval of that sample; our exact (exhaustive) rate, with no
    interval; the two-sided exact binomial test of the paper's count against our exact rate
    (``binomial_p``; ``consistent`` when it is at least :data:`CONSISTENCY_LEVEL`); our own
    16-trial sample by the paper's protocol with its interval; and the tails of the count
    that protocol gives on our memory (``p_at_least_paper_count``, ``p_at_most_paper_count``,
    computed exactly from the per-pattern rates, :func:`count_distribution`).
    """
    table: dict[str, Any] = {}
    for rep, rates in PAPER_RATES.items():
        table[rep] = {}
        for k, paper_rate in rates.items():
            paper_count = round(paper_rate * PAPER_TRIALS)
            block = recognition[rep]
            exhaustive = block["detail"]["exhaustive"][str(k)]
            distribution = np.asarray(block["paper_protocol_count_distribution"][str(k)])
            p_value = binomial_test(paper_count, PAPER_TRIALS, float(exhaustive["rate"]))
            table[rep][str(k)] = {
                "paper_rate": paper_rate,
                "paper_count": paper_count,
                "paper_trials": PAPER_TRIALS,
                "paper_ci": list(clopper_pearson(paper_count, PAPER_TRIALS)),
                "exhaustive": exhaustive,
                "binomial_p": p_value,
                "consistent": bool(p_value >= CONSISTENCY_LEVEL),
                "paper_protocol": block["detail"]["paper_protocol"][str(k)],
                # Correctly rounded sums: the same bits on every CPU.
                "p_at_least_paper_count": math.fsum(distribution[paper_count:]),
                "p_at_most_paper_count": math.fsum(distribution[: paper_count + 1]),
            }
    return table


# --- the paper's other reading of its noise ---------------------------------------------------

NOISE_READINGS: dict[str, str] = {
    "any": "k of the 8 input bits (12.5% per bit)",
    "one_half": "k bits inside one 4-element half (25% / 50% noise of one input vector)",
    "each_half": "one bit in each 4-element half (25% noise of each input vector)",
}
"""How "one bit" / "two bits" ("25% / 50% noise") of the paper can be read. The 1-bit probes
are the same under "any" and "one_half"; "each_half" exists at 2 bits only."""


def flip_positions(reading: str, n_flips: int, halves: Sequence[Sequence[int]]) -> list[tuple]:
    """Every set of ``n_flips`` positions a ``reading`` (:data:`NOISE_READINGS`) allows."""
    n_bits = sum(len(h) for h in halves)
    if reading == "any":
        return list(itertools.combinations(range(n_bits), n_flips))
    if reading == "one_half":
        return [c for half in halves for c in itertools.combinations(half, n_flips)]
    if reading == "each_half":
        if n_flips != len(halves):
            raise ValueError(f"reading 'each_half': flips one bit per half ({len(halves)} bits)")
        return list(itertools.product(*halves))
    raise ValueError(f"reading: expected one of {tuple(NOISE_READINGS)}, got {reading!r}")


def probes_at(
    patterns: np.ndarray, positions: Sequence[Sequence[int]], representation: Representation
) -> tuple[np.ndarray, np.ndarray]:
    """Every pattern flipped at every set of ``positions`` (pattern-major, as :func:`flip_bits`
    would give them one by one); returns the probes and each probe's source pattern."""
    patterns = np.asarray(patterns, dtype=np.int8)
    mask = np.zeros((len(positions), patterns.shape[1]), dtype=bool)
    for row, combo in enumerate(positions):
        mask[row, list(combo)] = True
    x = patterns[:, None, :]
    flipped = 1 - x if representation == "binary" else -x
    probes = np.where(mask[None, :, :], flipped, x).reshape(-1, patterns.shape[1])
    source = np.repeat(np.arange(len(patterns)), len(positions))
    return probes.astype(np.int8), source


def _halves(code: AntigenCode = DEFAULT_CODE) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The team half and the target half of the one-hot code (4 + 4 bits)."""
    n = code.n_bits // 2
    return tuple(range(n)), tuple(range(n, code.n_bits))


def noise_readings(pairs: Sequence[PatternPair] = PAPER_PATTERNS) -> dict[str, Any]:
    """Exact recognition of :data:`MEMORIES` and nearest neighbour under every noise reading,
    and each paper count tested against our exact rate (two-sided exact binomial)."""
    halves = _halves()
    levels = {"any": (1, 2), "one_half": (1, 2), "each_half": (2,)}
    out: dict[str, Any] = {"readings": dict(NOISE_READINGS), "rates": {}, "binomial": {}}
    for name, config in [*MEMORIES.items(), ("nearest_neighbour", None)]:
        representation = config.representation if config is not None else "bipolar"
        X, behaviours = pattern_arrays(pairs, representation)  # noqa: N806
        memory = build_memory(config, pairs)[0] if config is not None else None
        out["rates"][name] = {}
        for reading, ks in levels.items():
            out["rates"][name][reading] = {}
            for k in ks:
                probes, source = probes_at(X, flip_positions(reading, k, halves), representation)
                if memory is None:
                    result = nearest_neighbour_score(X, behaviours, probes, source, k)
                else:
                    result = score(memory.recall_batch(probes), behaviours[source], k, exact=True)
                out["rates"][name][reading][str(k)] = result.as_dict()
    for rep, rates in PAPER_RATES.items():
        out["binomial"][rep] = {}
        for reading, ks in levels.items():
            out["binomial"][rep][reading] = {}
            for k in ks:
                count = round(rates[k] * PAPER_TRIALS)
                ours = out["rates"][rep][reading][str(k)]["rate"]
                p_value = binomial_test(count, PAPER_TRIALS, ours)
                out["binomial"][rep][reading][str(k)] = {
                    "paper_count": count,
                    "paper_trials": PAPER_TRIALS,
                    "exact_rate": ours,
                    "binomial_p": p_value,
                    "consistent": bool(p_value >= CONSISTENCY_LEVEL),
                }
    return out


# --- memory capacity -----------------------------------------------------------------------

CAPACITY_KINDS: dict[str, str] = {
    "code": "p distinct antigens of the 16 one-hot codes, each with a uniformly drawn behaviour",
    "random": "p distinct uniformly random 8-bit vectors, each with a uniformly drawn behaviour",
}


def random_pairs(
    kind: str, p: int, rng: np.random.Generator, representation: Representation
) -> tuple[np.ndarray, np.ndarray]:
    """``p`` random associations (:data:`CAPACITY_KINDS`): antigens ``(p, 8)`` and behaviours."""
    if kind == "code":
        antigens = DEFAULT_CODE.all_antigens("binary")[rng.choice(16, p, replace=False)]
    elif kind == "random":
        index = rng.choice(2**DEFAULT_CODE.n_bits, p, replace=False)
        antigens = (index[:, None] >> np.arange(DEFAULT_CODE.n_bits)[None, :]) & 1
    else:
        raise ValueError(f"kind: expected one of {tuple(CAPACITY_KINDS)}, got {kind!r}")
    antigens = np.asarray(antigens, dtype=np.int8)
    if representation == "bipolar":
        antigens = (2 * antigens - 1).astype(np.int8)
    return antigens, rng.integers(0, 4, size=p)


def _interval(values: Sequence[float], seed: int, reps: int) -> dict[str, float]:
    estimate: IntervalEstimate = interval_estimate(
        np.asarray(values, dtype=float), mean, reps=reps, seed=seed
    )
    return {"mean": estimate.point, "ci_low": estimate.low, "ci_high": estimate.high}


def capacity(
    seed: int = 0,
    sizes: Sequence[int] = CAPACITY_SIZES,
    memories: int = CAPACITY_MEMORIES,
    reps: int = 2_000,
) -> dict[str, Any]:
    """Recall of random associations at each ``p`` beside :data:`PAPER_PATTERNS`.

    For each kind of random pattern set (:data:`CAPACITY_KINDS`) and size ``p``, ``memories``
    seeded memories of each of :data:`MEMORIES` (and nearest neighbour, ties broken at random):
    the share of every stored pattern recalled correctly clean (0 flipped bits) and under
    every 1- and 2-bit flip (exhaustive within a memory). Random memories are a sample, so
    each rate is a mean over memories with a 95% percentile bootstrap interval over them;
    the PAPER_PATTERNS rates are exact.
    """
    out: dict[str, Any] = {
        "sizes": list(sizes),
        "memories": memories,
        "kinds": dict(CAPACITY_KINDS),
        "paper_patterns": {},
    }
    decoders = [*MEMORIES.items(), ("nearest_neighbour", None)]
    for name, config in decoders:
        representation = config.representation if config is not None else "bipolar"
        X, behaviours = pattern_arrays(PAPER_PATTERNS, representation)  # noqa: N806
        memory = build_memory(config, PAPER_PATTERNS)[0] if config is not None else None
        out["paper_patterns"][name] = {
            str(k): _recall_rate(memory, X, behaviours, k, representation) for k in NOISE_LEVELS
        }
    for kind_index, kind in enumerate(CAPACITY_KINDS):
        out[kind] = {}
        for p in sizes:
            rates: dict[str, dict[int, list[float]]] = {
                name: {k: [] for k in NOISE_LEVELS} for name, _ in decoders
            }
            for m in range(memories):
                rng = np.random.default_rng([seed, kind_index, p, m])
                binary_x, behaviours = random_pairs(kind, p, rng, "binary")
                for name, config in decoders:
                    representation = config.representation if config is not None else "binary"
                    X = binary_x if representation == "binary" else 2 * binary_x - 1  # noqa: N806
                    memory = None
                    if config is not None:
                        memory = HeteroAssociativeMemory(config)
                        for x, b in zip(X, behaviours, strict=True):
                            memory.memorize(x.astype(np.int8), int(b))
                    for k in NOISE_LEVELS:
                        rates[name][k].append(
                            _recall_rate(memory, X.astype(np.int8), behaviours, k, representation)
                        )
            out[kind][str(p)] = {
                name: {
                    str(k): _interval(values, seed + 7919 * p + k, reps)
                    for k, values in by_level.items()
                }
                for name, by_level in rates.items()
            }
    return out


def _recall_rate(
    memory: HeteroAssociativeMemory | None,
    X: np.ndarray,  # noqa: N803
    behaviours: np.ndarray,
    n_flips: int,
    representation: Representation,
) -> float:
    """Exhaustive recognition rate of a memory (None: nearest neighbour, ties shared)."""
    probes, source = exhaustive_probes(X, n_flips, representation)
    if memory is None:
        return nearest_neighbour_score(X, behaviours, probes, source, n_flips, "share").rate
    return float(np.mean(memory.recall_batch(probes) == np.asarray(behaviours)[source]))


# --- plotting ------------------------------------------------------------------------------


def plot_recognition(
    results_by_level: Mapping[int, RecognitionResult],
    path: str | os.PathLike[str],
    title: str,
    paper_rates: Mapping[int, float] | None = None,
) -> Path:
    """Bar chart of the success ratio against flipped bits, with Clopper-Pearson error bars
    and the paper's values (``paper_rates``, e.g. ``PAPER_RATES["binary"]``) as markers.

    Written atomically: the figure goes to a temp file in the same folder, then replaces
    ``path``. Returns the path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    levels = sorted(results_by_level)
    rates = np.array([results_by_level[k].rate for k in levels])
    # An exact rate has no interval: no error bar.
    lows = np.array([_or(results_by_level[k].ci_low, results_by_level[k].rate) for k in levels])
    highs = np.array([_or(results_by_level[k].ci_high, results_by_level[k].rate) for k in levels])
    fig, ax = plt.subplots(figsize=(5, 3.5))
    try:
        ax.bar(
            levels,
            rates,
            width=0.6,
            color="tab:blue",
            yerr=np.vstack([rates - lows, highs - rates]),
            capsize=4,
            label="measured (samples: 95% Clopper-Pearson; enumerations exact)",
        )
        if paper_rates:
            shown = [k for k in levels if k in paper_rates]
            ax.plot(
                shown,
                [paper_rates[k] for k in shown],
                "D",
                color="tab:red",
                markersize=7,
                label="paper",
            )
        for k in levels:  # the counts, at the foot of each bar
            result = results_by_level[k]
            ax.text(k, 0.02, f"{result.correct:g}/{result.n}", ha="center", fontsize=8)
        ax.set_xticks(levels)
        ax.set_xlabel("noise (flipped bits of 8)")
        ax.set_ylabel("success ratio")
        ax.set_ylim(0, 1.25)
        ax.set_title(title)
        ax.legend(loc="upper right", fontsize=8, ncol=2)
        fig.tight_layout()
        fmt = path.suffix.lstrip(".") or "png"
        with atomic_open(path) as handle:
            fig.savefig(handle, format=fmt, dpi=120)
    finally:
        plt.close(fig)
    return path


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


def plot_recognition_protocols(
    block: Mapping[str, Any], path: Path, title: str, paper_rates: Mapping[int, float]
) -> None:
    """Success ratio against flipped bits: both protocols (bars with counts; the 16-trial
    sample with its Clopper-Pearson error bars, the exact enumeration without) and the
    paper's values (diamonds). Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    levels = np.array(NOISE_LEVELS)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    protocols = (
        ("exhaustive", "exhaustive (every flip pattern: exact)", "tab:blue", -0.18),
        ("paper_protocol", f"paper protocol ({PAPER_TRIALS} trials)", "tab:cyan", 0.18),
    )
    for key, label, colour, offset in protocols:
        detail = [block["detail"][key][str(k)] for k in levels]
        rates = np.array([d["rate"] for d in detail])
        errors = np.array(
            [
                [r - _or(d["ci_low"], r), _or(d["ci_high"], r) - r]
                for r, d in zip(rates, detail, strict=True)
            ]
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
