"""Recognition of noisy antigens (the paper's Figs. 8-9): statistics, probes, pinned rates."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from aimem_marl.encoding import DEFAULT_CODE, hamming_distance
from controllers.memory import MemoryConfig
from experiments.recognition import (
    PAPER_PATTERNS,
    PAPER_RATES,
    build_memory,
    clopper_pearson,
    exhaustive_probes,
    nearest_neighbour_rate,
    pattern_arrays,
    plot_recognition,
    random_probes,
    recognition_by_level,
    recognition_exhaustive,
    recognition_paper_protocol,
)

BIPOLAR = MemoryConfig(representation="bipolar")
BINARY_HYBRID = MemoryConfig(representation="binary", storage="hybrid")
BINARY_HEBBIAN = MemoryConfig(representation="binary", storage="hebbian")


def counts(results: dict) -> list[tuple[int, int]]:
    return [(results[k].correct, results[k].n) for k in sorted(results)]


# --- statistics --------------------------------------------------------------------------


def test_clopper_pearson_matches_the_paper_rates_intervals() -> None:
    # NOTES.md: 14/16 -> [61.7, 98.4] %, 8/16 -> [24.7, 75.3] %, 11/16 -> [41.3, 89.0] %.
    np.testing.assert_allclose(clopper_pearson(14, 16), (0.617, 0.984), atol=5e-4)
    np.testing.assert_allclose(clopper_pearson(8, 16), (0.247, 0.753), atol=5e-4)
    np.testing.assert_allclose(clopper_pearson(11, 16), (0.413, 0.890), atol=5e-4)
    assert clopper_pearson(16, 16)[1] == 1.0
    assert clopper_pearson(0, 16)[0] == 0.0
    with pytest.raises(ValueError, match="clopper_pearson"):
        clopper_pearson(5, 4)


# --- the pattern set and the probes -------------------------------------------------------


def test_paper_patterns_pair_the_halves_one_to_one() -> None:
    assert len(PAPER_PATTERNS) == 4  # p = 4, eq. (10)
    assert sorted(p.team for p in PAPER_PATTERNS) == [0, 1, 2, 3]
    assert sorted(p.target for p in PAPER_PATTERNS) == [0, 1, 2, 3]
    assert sorted(p.behaviour for p in PAPER_PATTERNS) == [0, 1, 2, 3]
    X, _ = pattern_arrays(representation="binary")  # noqa: N806
    distances = {hamming_distance(X[i], X[j]) for i in range(4) for j in range(i + 1, 4)}
    assert distances == {4}
    np.testing.assert_array_equal(X[0], DEFAULT_CODE.encode(0, 0, "binary"))
    bipolar, _ = pattern_arrays(representation="bipolar")
    np.testing.assert_array_equal(bipolar @ bipolar.T, 8 * np.eye(4))  # orthogonal


@pytest.mark.parametrize("representation", ["binary", "bipolar"])
def test_exhaustive_probes_flip_every_combination_of_bits(representation: str) -> None:
    X, _ = pattern_arrays(representation=representation)  # noqa: N806
    for n_flips, per_pattern in ((0, 1), (1, 8), (2, 28)):
        probes, source = exhaustive_probes(X, n_flips, representation)
        assert probes.shape == (4 * per_pattern, 8)
        for s in range(4):  # distinct per pattern (two patterns can share a probe)
            assert len({p.tobytes() for p in probes[source == s]}) == per_pattern
        assert all(
            hamming_distance(p, X[s]) == n_flips for p, s in zip(probes, source, strict=True)
        )
        assert set(np.unique(probes)) <= ({0, 1} if representation == "binary" else {-1, 1})


def test_random_probes_cycle_patterns_and_flip_distinct_bits() -> None:
    X, _ = pattern_arrays(representation="bipolar")  # noqa: N806
    probes, source = random_probes(X, 2, "bipolar", trials=16, seed=3)
    np.testing.assert_array_equal(source, np.arange(16) % 4)
    assert all(hamming_distance(p, X[s]) == 2 for p, s in zip(probes, source, strict=True))
    again, _ = random_probes(X, 2, "bipolar", trials=16, seed=3)
    np.testing.assert_array_equal(probes, again)


# --- recognition ---------------------------------------------------------------------------


def test_exhaustive_recognition_counts_every_probe() -> None:
    memory, X, behaviours = build_memory(BIPOLAR)  # noqa: N806
    result = recognition_exhaustive(memory, X, behaviours, 2)
    assert result.n == 4 * math.comb(8, 2) == 112
    assert result.correct + result.wrong + result.undecodable == 112
    assert result.rate == result.correct / 112
    # An enumeration is the whole population: an exact rate, no interval.
    assert result.exact and result.ci_low is None and result.ci_high is None


def test_paper_protocol_is_deterministic_for_a_seed() -> None:
    memory, X, behaviours = build_memory(BIPOLAR)  # noqa: N806
    first = recognition_paper_protocol(memory, X, behaviours, 2, trials=16, seed=5)
    assert first == recognition_paper_protocol(memory, X, behaviours, 2, trials=16, seed=5)
    assert first.n == 16
    rates = {recognition_paper_protocol(memory, X, behaviours, 2, seed=s).rate for s in range(20)}
    assert len(rates) > 1  # the 16-trial sample really varies with the seed


# Measured on PAPER_PATTERNS, every probe enumerated: (correct, n) at 0 / 1 / 2 flipped bits.
# Every failure is undecodable (no suitable response), none a wrong behaviour.
MEASURED_EXHAUSTIVE = {
    "bipolar threshold, tie low": (BIPOLAR, [(4, 4), (24, 32), (48, 112)]),
    "bipolar threshold, eq. 13 literal": (
        MemoryConfig(tie_policy="high"),
        [(4, 4), (8, 32), (0, 112)],
    ),
    "bipolar argmax": (MemoryConfig(readout="argmax"), [(4, 4), (32, 32), (48, 112)]),
    "binary hybrid threshold": (BINARY_HYBRID, [(4, 4), (8, 32), (0, 112)]),
    "binary hybrid argmax": (
        MemoryConfig(representation="binary", storage="hybrid", readout="argmax"),
        [(4, 4), (32, 32), (48, 112)],
    ),
    "binary hebbian threshold 0, tie low": (BINARY_HEBBIAN, [(4, 4), (8, 32), (0, 112)]),
    "binary hebbian threshold 0, eq. 14 literal": (
        MemoryConfig(representation="binary", tie_policy="high"),
        [(0, 4), (0, 32), (0, 112)],
    ),
    "binary hebbian threshold 1, tie low": (
        MemoryConfig(representation="binary", theta=1.0),
        [(4, 4), (24, 32), (48, 112)],
    ),
    "binary hebbian argmax": (
        MemoryConfig(representation="binary", readout="argmax"),
        [(4, 4), (32, 32), (48, 112)],
    ),
}


@pytest.mark.parametrize("name", list(MEASURED_EXHAUSTIVE))
def test_exhaustive_recognition_rates_of_paper_patterns_are_pinned(name: str) -> None:
    config, expected = MEASURED_EXHAUSTIVE[name]
    results = recognition_by_level(config, "exhaustive")
    assert counts(results) == expected
    assert all(r.wrong == 0 for r in results.values())


def test_paper_protocol_rates_of_paper_patterns_are_pinned_for_seed_0() -> None:
    # Level k draws with seed 0 + k; the 16-trial rates of the threshold memories.
    assert counts(recognition_by_level(BIPOLAR, "paper", seed=0)) == [(16, 16), (11, 16), (7, 16)]
    assert counts(recognition_by_level(BINARY_HYBRID, "paper", seed=0)) == [
        (16, 16),
        (5, 16),
        (0, 16),
    ]
    argmax = MemoryConfig(readout="argmax")
    assert counts(recognition_by_level(argmax, "paper", seed=0)) == [(16, 16), (16, 16), (7, 16)]


def test_argmax_readout_equals_nearest_neighbour_on_the_same_probes() -> None:
    for representation, storage in (("bipolar", "hebbian"), ("binary", "hybrid")):
        config = MemoryConfig(representation=representation, storage=storage, readout="argmax")
        memory, X, behaviours = build_memory(config)  # noqa: N806
        for n_flips in (0, 1, 2):
            nn = nearest_neighbour_rate(X, behaviours, n_flips, representation)
            assert nn == recognition_exhaustive(memory, X, behaviours, n_flips)
            nn = nearest_neighbour_rate(X, behaviours, n_flips, representation, "paper", seed=9)
            assert nn == recognition_paper_protocol(memory, X, behaviours, n_flips, seed=9)


def test_nearest_neighbour_rates_on_one_to_one_pairs() -> None:
    # At 2 bits, 16 of each pattern's 28 probes are equally close to two or more patterns.
    # Ties counted as failures: 100 / 100 / 42.9 %; ties broken at random (expected rate):
    # 100 / 100 / 70.5 % (79/112), the figure in NOTES.md.
    X, behaviours = pattern_arrays(representation="bipolar")  # noqa: N806
    fail = [nearest_neighbour_rate(X, behaviours, k, "bipolar").rate for k in (0, 1, 2)]
    np.testing.assert_allclose(fail, [1.0, 1.0, 48 / 112])
    share = [
        nearest_neighbour_rate(X, behaviours, k, "bipolar", ties="share").rate for k in (0, 1, 2)
    ]
    np.testing.assert_allclose(share, [1.0, 1.0, 79 / 112])
    assert share[2] == pytest.approx(0.705, abs=5e-4)


def test_paper_rates_are_the_published_values() -> None:
    assert PAPER_RATES["binary"] == {0: 1.0, 1: 14 / 16, 2: 8 / 16}
    assert PAPER_RATES["bipolar"] == {0: 1.0, 1: 14 / 16, 2: 11 / 16}


def test_plot_recognition_writes_a_png_atomically(tmp_path: Path) -> None:
    results = recognition_by_level(BIPOLAR, "paper", seed=0)
    path = plot_recognition(results, tmp_path / "fig9.png", "bipolar", PAPER_RATES["bipolar"])
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["fig9.png"]


# --- the paper's table, noise readings and capacity -------------------------------------------


def test_count_distribution_is_a_probability_distribution_matching_the_exact_rate() -> None:
    from experiments.recognition import count_distribution

    memory, X, behaviours = build_memory(MemoryConfig(), PAPER_PATTERNS)  # noqa: N806
    distribution = count_distribution(memory, X, behaviours, n_flips=1)
    assert distribution.shape == (17,)
    assert distribution.sum() == pytest.approx(1.0)
    # Mean count = 16 x the exhaustive rate (bipolar, 1 bit: 24/32).
    assert (np.arange(17) * distribution).sum() == pytest.approx(16 * 0.75)


def test_binomial_test_is_two_sided_exact_and_degenerate_at_certain_rates() -> None:
    from scipy.stats import binom

    from experiments.stats import binomial_test

    # Two-sided: the probability of every count no more likely than 14 of 16 at p = 0.75.
    pmf = binom.pmf(np.arange(17), 16, 0.75)
    expected = pmf[pmf <= pmf[14] * (1 + 1e-7)].sum()
    assert binomial_test(14, 16, 0.75) == pytest.approx(expected)
    assert binomial_test(16, 16, 1.0) == 1.0 and binomial_test(15, 16, 1.0) == 0.0
    assert binomial_test(8, 16, 0.0) == 0.0 and binomial_test(0, 16, 0.0) == 1.0
    with pytest.raises(ValueError, match="successes"):
        binomial_test(17, 16, 0.5)
    with pytest.raises(ValueError, match="rate"):
        binomial_test(3, 16, 1.5)


def test_paper_counts_are_tested_against_our_exact_rate() -> None:
    from experiments.recognition import MEMORIES, compare_with_paper, recognition_block

    recognition = {name: recognition_block(c, PAPER_PATTERNS, 0) for name, c in MEMORIES.items()}
    table = compare_with_paper(recognition)
    bipolar_1 = table["bipolar"]["1"]
    # 14/16 against the exact 24/32 = 75%: consistent; 8/16 against an exact 0%: impossible.
    assert bipolar_1["exhaustive"]["rate"] == 0.75 and bipolar_1["consistent"]
    assert table["binary"]["2"]["exhaustive"]["rate"] == 0.0
    assert table["binary"]["2"]["binomial_p"] == 0.0 and not table["binary"]["2"]["consistent"]
    assert table["bipolar"]["0"]["binomial_p"] == 1.0
    for levels in table.values():
        for entry in levels.values():
            assert "fisher_p" not in entry and entry["exhaustive"]["ci_low"] is None


def test_noise_readings_enumerate_the_right_flip_sets() -> None:
    from experiments.recognition import flip_positions, noise_readings

    halves = ((0, 1, 2, 3), (4, 5, 6, 7))
    assert len(flip_positions("any", 2, halves)) == math.comb(8, 2)
    inside = flip_positions("one_half", 2, halves)
    assert len(inside) == 2 * math.comb(4, 2) and all((a < 4) == (b < 4) for a, b in inside)
    each = flip_positions("each_half", 2, halves)
    assert len(each) == 16 and all(a < 4 <= b for a, b in each)
    # One flip of eight always lies inside one half: the 1-bit probes are the same set.
    assert sorted(flip_positions("one_half", 1, halves)) == flip_positions("any", 1, halves)
    readings = noise_readings()
    any_2, half_2, each_2 = (
        readings["rates"]["bipolar"][r]["2"] for r in readings["rates"]["bipolar"]
    )
    assert (any_2["n"], half_2["n"], each_2["n"]) == (112, 48, 64)
    # 28 pairs = 12 inside a half + 16 across: the 8-bit rate is their weighted mean.
    assert any_2["correct"] == half_2["correct"] + each_2["correct"]
    assert readings["rates"]["bipolar"]["one_half"]["1"] == readings["rates"]["bipolar"]["any"]["1"]


def test_capacity_places_the_orthogonal_patterns_among_random_memories() -> None:
    from experiments.recognition import capacity

    cap = capacity(seed=0, sizes=(4, 16), memories=12, reps=200)
    assert cap["paper_patterns"]["bipolar"]["0"] == 1.0
    for kind in ("code", "random"):
        for p in ("4", "16"):
            for name, block in cap[kind][p].items():
                for k in ("0", "1", "2"):
                    e = block[k]
                    assert 0.0 <= e["ci_low"] <= e["mean"] <= e["ci_high"] <= 1.0, (kind, p, name)
        # Crosstalk: more stored pairs, worse clean recall for the Hebbian memory.
        assert cap[kind]["16"]["bipolar"]["0"]["mean"] < cap[kind]["4"]["bipolar"]["0"]["mean"]
        assert cap[kind]["4"]["nearest_neighbour"]["0"]["mean"] == 1.0
    assert capacity(seed=0, sizes=(4,), memories=5, reps=50) == capacity(
        seed=0, sizes=(4,), memories=5, reps=50
    )


def test_capacity_entries_are_the_bootstrap_of_each_memorys_own_recall_rate() -> None:
    """One capacity cell recomputed without the module's probe and rate helpers: each seeded
    memory of random pairs stores its p pairs, every one-bit flip of each stored antigen is
    recalled one probe at a time, and the cell is the mean of those per-memory rates with
    the percentile bootstrap over memories."""
    from controllers.memory import HeteroAssociativeMemory
    from experiments.recognition import MEMORIES, capacity
    from experiments.stats import interval_estimate, mean

    seed, p, memories, reps = 3, 16, 6, 300
    cap = capacity(seed=seed, sizes=(p,), memories=memories, reps=reps)
    rates = []
    for m in range(memories):
        rng = np.random.default_rng([seed, 1, p, m])  # kind 1: "random"
        index = rng.choice(256, p, replace=False)
        antigens = ((index[:, None] >> np.arange(8)[None, :]) & 1).astype(np.int8)
        behaviours = rng.integers(0, 4, size=p)
        memory = HeteroAssociativeMemory(MEMORIES["binary"])
        for x, b in zip(antigens, behaviours, strict=True):
            memory.memorize(x, int(b))
        hits = 0
        for x, b in zip(antigens, behaviours, strict=True):
            for bit in range(8):
                probe = x.copy()
                probe[bit] ^= 1
                hits += memory.recall(probe) == b
        rates.append(hits / (8 * p))
    cell = cap["random"][str(p)]["binary"]["1"]
    assert len(set(rates)) > 1  # the memories differ, so the interval has width
    estimate = interval_estimate(np.array(rates), mean, reps=reps, seed=seed + 7919 * p + 1)
    assert cell == {"mean": estimate.point, "ci_low": estimate.low, "ci_high": estimate.high}
    assert cell["mean"] == pytest.approx(sum(rates) / memories, abs=1e-15)
    assert cell["ci_low"] < cell["mean"] < cell["ci_high"]


def test_the_report_says_where_binary_is_below_bipolar_ours_and_the_papers(monkeypatch):
    from experiments import recognition_report

    def rec(binary, bipolar):
        rates = lambda r: {str(k): v for k, v in enumerate(r)}  # noqa: E731
        return {"binary": {"exhaustive": rates(binary)}, "bipolar": {"exhaustive": rates(bipolar)}}

    said = recognition_report._binary_below_bipolar(rec((1, 0.25, 0), (1, 0.75, 0.43)))
    assert said.startswith("Binary recognition is below bipolar at 1 and 2 flipped bits here;")
    assert "the paper's at 2 flipped bits (equal at 1 flipped bit)" in said
    papers = {"binary": {0: 1.0, 1: 0.9, 2: 0.5}, "bipolar": {0: 1.0, 1: 0.875, 2: 0.5}}
    monkeypatch.setattr(recognition_report, "PAPER_RATES", papers)
    said = recognition_report._binary_below_bipolar(rec((1, 0.8, 0.5), (1, 0.75, 0.5)))
    assert "below bipolar at no noise level here" in said
    assert "the paper's at none (equal at 2 flipped bits; above at 1 flipped bit)" in said
