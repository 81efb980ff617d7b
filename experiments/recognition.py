"""Recognition of noisy antigens by the hetero-associative memory: the paper's Figs. 8-9.

The paper (section 6) stores ``p = 4`` pairs (eq. 10), flips 0, 1 or 2 of the 8 input bits
and reports the success ratio of recall: binary 100 / 87.5 / 50 %, bipolar 100 / 87.5 /
68.7 % (:data:`PAPER_RATES`). Those numbers fit 16 noisy trials per noise level (14/16, 8/16,
11/16), so this module offers two protocols on the same memory:

* :func:`recognition_exhaustive`: every stored pattern with every combination of
  ``n_flips`` flipped positions (4 x C(8, 2) = 112 probes at 2 bits): the exact rate;
* :func:`recognition_paper_protocol`: 16 seeded random probes, patterns cycled through,
  flip positions drawn without replacement: the paper's sample size, with its spread.

Each result carries a Clopper-Pearson interval, and :func:`nearest_neighbour_rate` gives the
best any decoder can do on the same probes (Hamming nearest neighbour). The functions are
pure; :func:`plot_recognition` draws a figure in the style of the paper's.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from aimem_marl.encoding import DEFAULT_CODE, AntigenCode, Representation
from aimem_marl.io import atomic_open
from controllers.memory import HeteroAssociativeMemory, MemoryConfig
from experiments.stats import clopper_pearson

# The paper's success ratios (section 6, Figs. 8-9) by representation and flipped bits.
PAPER_RATES: dict[str, dict[int, float]] = {
    "binary": {0: 1.0, 1: 0.875, 2: 0.5},
    "bipolar": {0: 1.0, 1: 0.875, 2: 0.6875},
}
PAPER_TRIALS = 16
NOISE_LEVELS: tuple[int, ...] = (0, 1, 2)

Protocol = Literal["exhaustive", "paper"]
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
    expectation); ``ci_low``/``ci_high`` then use it rounded down/up.
    """

    n_flips: int
    n: int
    correct: float
    wrong: float
    undecodable: float
    rate: float
    ci_low: float
    ci_high: float

    def as_dict(self) -> dict[str, Any]:
        """The result as a plain dict (for JSON / CSV)."""
        return asdict(self)


def score(
    recalled: np.ndarray, expected: np.ndarray, n_flips: int, confidence: float = 0.95
) -> RecognitionResult:
    """Count correct / wrong / undecodable (-1) recalls against the expected behaviours."""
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
    lo, hi = clopper_pearson(correct, n, confidence)
    return RecognitionResult(
        n_flips, n, correct, n - correct - undecodable, undecodable, correct / n, lo, hi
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
    probes = [flip_bits(x, c, representation) for x in patterns for c in combos]
    source = np.repeat(np.arange(len(patterns)), len(combos))
    return np.array(probes, dtype=np.int8), source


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
    """The memory's recognition of every ``n_flips``-bit corruption of every pattern."""
    probes, source = exhaustive_probes(patterns, n_flips, memory.config.representation)
    return score(memory.recall_batch(probes), np.asarray(behaviours)[source], n_flips)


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
    behaviours = np.asarray(behaviours)
    expected = behaviours[source]
    if ties == "fail":
        return score(nearest_neighbour_recall(patterns, behaviours, probes), expected, n_flips)
    if ties != "share":
        raise ValueError(f"ties: expected 'fail' or 'share', got {ties!r}")
    distance = (probes[:, None, :] != np.asarray(patterns)[None, :, :]).sum(axis=2)
    nearest = distance == distance.min(axis=1, keepdims=True)
    hits = (nearest & (behaviours[None, :] == expected[:, None])).sum(axis=1)
    correct = float((hits / nearest.sum(axis=1)).sum())
    n = len(probes)
    lo = clopper_pearson(int(np.floor(correct)), n)[0]
    hi = clopper_pearson(int(np.ceil(correct)), n)[1]
    return RecognitionResult(n_flips, n, correct, n - correct, 0.0, correct / n, lo, hi)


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
    lows = np.array([results_by_level[k].ci_low for k in levels])
    highs = np.array([results_by_level[k].ci_high for k in levels])
    fig, ax = plt.subplots(figsize=(5, 3.5))
    try:
        ax.bar(
            levels,
            rates,
            width=0.6,
            color="tab:blue",
            yerr=np.vstack([rates - lows, highs - rates]),
            capsize=4,
            label="measured (95% Clopper-Pearson)",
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
