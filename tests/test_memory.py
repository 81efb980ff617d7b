"""The secondary response: the hetero-associative memory (eqs. 10-14), its read-outs and files."""

from __future__ import annotations

import dataclasses
import zipfile
from pathlib import Path

import numpy as np
import pytest

from aimem_marl.encoding import DEFAULT_CODE, to_bipolar
from controllers.memory import (
    HeteroAssociativeMemory,
    MemoryConfig,
    _row_codes,
    binary_threshold,
    bipolar_threshold,
    connection_matrix,
    correlation_matrix,
    net_input,
)
from experiments.recognition import PAPER_PATTERNS, PatternPair, build_memory

BIPOLAR = MemoryConfig(representation="bipolar", storage="hebbian")
BINARY_HYBRID = MemoryConfig(representation="binary", storage="hybrid")
BINARY_HEBBIAN = MemoryConfig(representation="binary", storage="hebbian")


def filled(config: MemoryConfig) -> HeteroAssociativeMemory:
    return build_memory(config)[0]


# --- eqs. (10)-(14) --------------------------------------------------------------------------


def test_equation_functions_match_their_definitions() -> None:
    x = np.array([1, -1, 1])
    y = np.array([-1, 1])
    np.testing.assert_array_equal(correlation_matrix(x, y), [[-1, 1], [1, -1], [-1, 1]])
    W = connection_matrix([(x, y), (x, -y)], alpha=2.0)  # noqa: N806
    np.testing.assert_array_equal(W, np.zeros((3, 2)))
    W = connection_matrix([(x, y)], alpha=0.5)  # noqa: N806
    np.testing.assert_array_equal(net_input(x, W), [-1.5, 1.5])
    np.testing.assert_array_equal(bipolar_threshold(np.array([-1.0, 0.0, 2.0]), 0.0), [-1, 1, 1])
    np.testing.assert_array_equal(
        bipolar_threshold(np.array([-1.0, 0.0, 2.0]), 0.0, "low"), [-1, -1, 1]
    )
    np.testing.assert_array_equal(binary_threshold(np.array([-1.0, 0.0, 2.0]), 0.0), [0, 1, 1])
    np.testing.assert_array_equal(
        binary_threshold(np.array([-1.0, 0.0, 2.0]), 0.0, "low"), [0, 0, 1]
    )


@pytest.mark.parametrize("config", [BIPOLAR, BINARY_HYBRID, BINARY_HEBBIAN])
def test_W_equals_alpha_times_the_sum_of_outer_products(config: MemoryConfig) -> None:  # noqa: N802
    config = dataclasses.replace(config, alpha=0.3)
    rng = np.random.default_rng(0)
    memory = HeteroAssociativeMemory(config)
    low = config.low_value
    expected = np.zeros((8, 4))
    stored: dict[bytes, tuple[np.ndarray, int]] = {}
    for _ in range(12):
        x = np.where(rng.random(8) < 0.5, 1, low).astype(np.int8)
        behaviour = int(rng.integers(4))
        memory.memorize(x, behaviour)
        stored[x.tobytes()] = (x, behaviour)
    for x, behaviour in stored.values():
        y = np.full(4, low)
        y[behaviour] = 1
        if config.storage == "hybrid":
            x, y = 2 * x - 1, 2 * y - 1
        expected += np.outer(x, y)
    np.testing.assert_allclose(memory.W, 0.3 * expected, rtol=0, atol=1e-12)
    assert len(memory) == len(stored)


@pytest.mark.parametrize(
    "config",
    [
        MemoryConfig(representation="bipolar", readout="threshold"),
        MemoryConfig(representation="binary", storage="hybrid", readout="threshold"),
        MemoryConfig(representation="bipolar", readout="argmax"),
        MemoryConfig(representation="binary", storage="hybrid", readout="argmax"),
        MemoryConfig(representation="binary", storage="hebbian", readout="argmax"),
    ],
)
def test_every_paper_pattern_is_recalled_exactly(config: MemoryConfig) -> None:
    memory = filled(config)
    for pair in PAPER_PATTERNS:
        x = DEFAULT_CODE.encode(pair.team, pair.target, config.representation)
        assert memory.recall(x) == pair.behaviour
        np.testing.assert_array_equal(
            memory.recall_output(x), memory.behaviour_vector(pair.behaviour)
        )


def test_literal_binary_hebbian_storage_switches_every_output_on_at_theta_0() -> None:
    # NOTES.md: with 0/1 vectors W >= 0 and x >= 0, so every net input is >= 0 = theta and
    # eq. (14) read literally turns every output unit on: nothing can be recalled.
    memory = filled(MemoryConfig(representation="binary", storage="hebbian", tie_policy="high"))
    assert (memory.W >= 0).all()
    for x, _ in memory.pairs:
        np.testing.assert_array_equal(memory.recall_output(x), [1, 1, 1, 1])
        assert memory.recall(x) is None


def test_literal_binary_hebbian_crosstalk_breaks_recall_where_bipolar_does_not() -> None:
    # Four rules seen from N and E: antigens share bits, and 0/1 crosstalk only ever adds.
    pairs = (PatternPair(0, 0, 2), PatternPair(0, 1, 0), PatternPair(1, 0, 2), PatternPair(1, 3, 1))
    for tie_policy in ("high", "low"):
        hebbian = MemoryConfig(representation="binary", storage="hebbian", tie_policy=tie_policy)
        memory, X, behaviours = build_memory(hebbian, pairs)  # noqa: N806
        assert (memory.recall_batch(X) == -1).all()
    memory, X, behaviours = build_memory(MemoryConfig(representation="bipolar"), pairs)  # noqa: N806
    np.testing.assert_array_equal(memory.recall_batch(X), behaviours)


def test_tie_policy_decides_bipolar_recall_under_one_bit_of_noise() -> None:
    # One flipped bit puts a unit's net input exactly at theta = 0: the correct unit when the
    # flip switches one of the pattern's bits off, another unit when it switches a bit on.
    x = to_bipolar(DEFAULT_CODE.encode(0, 0, "binary"))  # N / Q1 -> A3 forward (index 2)
    low = filled(MemoryConfig(representation="bipolar", tie_policy="low"))
    high = filled(MemoryConfig(representation="bipolar", tie_policy="high"))
    switched_off, switched_on = x.copy(), x.copy()
    switched_off[0] = -1  # the N bit
    switched_on[1] = 1  # the E bit
    np.testing.assert_array_equal(low.recall_net(switched_off), [-8, -8, 0, -8])
    np.testing.assert_array_equal(low.recall_net(switched_on), [0, -8, 8, -8])
    assert (low.recall(switched_off), high.recall(switched_off)) == (None, 2)
    assert (low.recall(switched_on), high.recall(switched_on)) == (2, None)


def test_argmax_readout_reports_a_tied_maximum_as_no_response() -> None:
    memory = HeteroAssociativeMemory(MemoryConfig(readout="argmax"))
    x = DEFAULT_CODE.encode(0, 0, "bipolar")
    assert memory.recall(x) is None  # empty memory: all net inputs 0
    np.testing.assert_array_equal(memory.recall_output(x), [-1, -1, -1, -1])
    memory.memorize(x, 3)
    assert memory.recall(x) == 3


@pytest.mark.parametrize(
    "config",
    [
        BIPOLAR,
        BINARY_HYBRID,
        BINARY_HEBBIAN,
        MemoryConfig(readout="argmax"),
        MemoryConfig(representation="binary", storage="hybrid", readout="argmax"),
        MemoryConfig(tie_policy="high"),
    ],
)
def test_recall_batch_equals_per_probe_recall(config: MemoryConfig) -> None:
    memory = filled(config)
    low = config.low_value
    rng = np.random.default_rng(5)
    X = np.where(rng.random((300, 8)) < 0.5, 1, low).astype(np.int8)  # noqa: N806
    batch = memory.recall_batch(X)
    single = [memory.recall(x) for x in X]
    np.testing.assert_array_equal(batch, [-1 if r is None else r for r in single])
    assert batch.dtype == np.int64


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5, 8, 12, 16])
def test_row_codes_are_each_rows_on_units_as_bits_for_every_row(k: int) -> None:
    rows = (np.arange(1 << k)[:, None] >> np.arange(k) & 1).astype(bool)
    np.testing.assert_array_equal(_row_codes(rows), np.arange(1 << k))


@pytest.mark.parametrize("k", [1, 2, 3, 8, 17])
@pytest.mark.parametrize("readout", ["threshold", "argmax"])
def test_recall_batch_equals_per_probe_recall_for_any_behaviour_count(k, readout) -> None:
    memory = HeteroAssociativeMemory(MemoryConfig(n_behaviours=k, readout=readout))
    rng = np.random.default_rng(k)
    for behaviour in range(k):
        memory.memorize(rng.choice(np.array([-1, 1], dtype=np.int8), 8), behaviour)
    X = rng.choice(np.array([-1, 1], dtype=np.int8), (400, 8))  # noqa: N806
    single = [memory.recall(x) for x in X]
    batch = memory.recall_batch(X)
    np.testing.assert_array_equal(batch, [-1 if r is None else r for r in single])
    assert (batch >= 0).any()


def test_memorizing_a_stored_antigen_with_another_behaviour_replaces_it() -> None:
    memory = HeteroAssociativeMemory(BIPOLAR)
    x = DEFAULT_CODE.encode(2, 1, "bipolar")
    assert memory.memorize(x, 0) is None
    assert memory.memorize(x, 0) is None  # the same pair again: no change, no double weight
    np.testing.assert_array_equal(memory.W, correlation_matrix(x, memory.behaviour_vector(0)))
    assert memory.memorize(x, 2) == 0
    assert len(memory) == 1
    assert memory.recall(x) == 2
    np.testing.assert_array_equal(memory.W, correlation_matrix(x, memory.behaviour_vector(2)))
    [(stored, behaviour)] = memory.pairs
    np.testing.assert_array_equal(stored, x)
    assert behaviour == 2


def test_eq_10_over_every_pair_keeps_each_behaviour_of_an_antigen(tmp_path: Path) -> None:
    literal = MemoryConfig(one_per_antigen=False)
    memory = HeteroAssociativeMemory(literal)
    x, other = DEFAULT_CODE.encode(2, 1, "bipolar"), DEFAULT_CODE.encode(0, 3, "bipolar")
    assert memory.memorize(x, 0) is None
    assert memory.memorize(x, 2) is None  # kept beside the first, not replacing it
    assert memory.memorize(x, 2) is None  # a stored pair again: no double weight
    memory.memorize(other, 1)
    assert [b for _, b in memory.pairs] == [0, 2, 1]
    y = memory.behaviour_vector
    np.testing.assert_array_equal(
        memory.W,
        correlation_matrix(x, y(0)) + correlation_matrix(x, y(2)) + correlation_matrix(other, y(1)),
    )
    np.testing.assert_array_equal(
        memory.W, connection_matrix([(x, y(0)), (x, y(2)), (other, y(1))], alpha=1.0)
    )
    assert memory.recall(x) is None  # its two behaviours tie: no suitable response
    path = tmp_path / "literal.npz"
    memory.save(path)
    loaded = HeteroAssociativeMemory.load(path)
    assert loaded.config == literal and len(loaded) == 3
    np.testing.assert_array_equal(loaded.W, memory.W)
    # The same file read as one association per antigen is refused, naming the rule.
    rewrite(path, tmp_path / "one.npz", **{"config.one_per_antigen": np.array(True)})
    with pytest.raises(ValueError, match="same antigen twice"):
        HeteroAssociativeMemory.load(tmp_path / "one.npz")


def test_a_file_without_one_per_antigen_reads_as_one_association_per_antigen(
    tmp_path: Path,
) -> None:
    memory = filled(BIPOLAR)
    memory.save(tmp_path / "new.npz")
    rewrite(tmp_path / "new.npz", tmp_path / "old.npz", **{"config.one_per_antigen": None})
    loaded = HeteroAssociativeMemory.load(tmp_path / "old.npz")
    assert loaded.config.one_per_antigen is True
    np.testing.assert_array_equal(loaded.W, memory.W)
    with pytest.raises(ValueError, match="MemoryConfig.one_per_antigen"):
        MemoryConfig(one_per_antigen="no")  # type: ignore[arg-type]


def test_a_memory_with_a_capacity_forgets_its_oldest_pair(tmp_path: Path) -> None:
    memory = HeteroAssociativeMemory(MemoryConfig(capacity=2))
    a, b, c, d = (DEFAULT_CODE.encode(team, 1, "bipolar") for team in range(4))
    memory.memorize(a, 0)
    memory.memorize(b, 1)
    memory.memorize(a, 0)  # memorised again: a is now the newest, b the oldest
    memory.memorize(c, 2)  # full: b goes
    assert [(x.tobytes(), k) for x, k in memory.pairs] == [(a.tobytes(), 0), (c.tobytes(), 2)]
    assert memory.recall(b) is None and memory.recall(a) == 0 and memory.recall(c) == 2
    y = memory.behaviour_vector
    np.testing.assert_array_equal(memory.W, connection_matrix([(a, y(0)), (c, y(2))], 1.0))
    assert memory.memorize(a, 3) == 0  # replaced: the newest again, so c is the oldest
    memory.memorize(d, 1)
    assert [k for _, k in memory.pairs] == [3, 1] and memory.recall(c) is None
    # The capacity travels with the file; a file holding more pairs than it is refused.
    memory.save(tmp_path / "two.npz")
    loaded = HeteroAssociativeMemory.load(tmp_path / "two.npz")
    assert loaded.config.capacity == 2 and [k for _, k in loaded.pairs] == [3, 1]
    rewrite(tmp_path / "two.npz", tmp_path / "one.npz", **{"config.capacity": np.array(1)})
    with pytest.raises(ValueError, match="more than the config's capacity 1"):
        HeteroAssociativeMemory.load(tmp_path / "one.npz")
    # A file written before the field existed has no limit.
    rewrite(tmp_path / "two.npz", tmp_path / "old.npz", **{"config.capacity": None})
    assert HeteroAssociativeMemory.load(tmp_path / "old.npz").config.capacity == 0


def test_without_a_capacity_pairs_keep_the_order_first_stored() -> None:
    memory = HeteroAssociativeMemory(BIPOLAR)
    a, b = DEFAULT_CODE.encode(0, 1, "bipolar"), DEFAULT_CODE.encode(1, 1, "bipolar")
    memory.memorize(a, 0)
    memory.memorize(b, 1)
    memory.memorize(a, 2)  # replaced in place
    assert [k for _, k in memory.pairs] == [2, 1]


def test_pairs_and_W_are_copies_and_clear_forgets() -> None:  # noqa: N802
    memory = filled(BIPOLAR)
    W = memory.W  # noqa: N806
    with pytest.raises(ValueError, match="read-only"):
        W[0, 0] = 99.0
    kept = [(x.copy(), b) for x, b in memory.pairs]
    memory.pairs[0][0][:] = 0  # a copy: the memory's own pair is unchanged
    assert all(
        np.array_equal(x, kx) and b == kb
        for (x, b), (kx, kb) in zip(memory.pairs, kept, strict=True)
    )
    np.testing.assert_array_equal(memory.W, W)
    memory.clear()
    assert len(memory) == 0
    assert not memory.W.any()


# --- input validation ------------------------------------------------------------------------


def test_bad_inputs_raise_errors_naming_the_argument() -> None:
    memory = HeteroAssociativeMemory(BIPOLAR)
    good = DEFAULT_CODE.encode(0, 0, "bipolar")
    with pytest.raises(ValueError, match=r"x: expected shape \(8,\)"):
        memory.memorize(good[:4], 0)
    with pytest.raises(ValueError, match=r"x: expected only values \{-1, 1\}"):
        memory.memorize(DEFAULT_CODE.encode(0, 0, "binary"), 0)
    with pytest.raises(ValueError, match=r"behaviour: expected an index in \[0, 3\]"):
        memory.memorize(good, 4)
    with pytest.raises(ValueError, match="behaviour: expected an integer"):
        memory.memorize(good, 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"X: expected shape \(n_probes, 8\)"):
        memory.recall_batch(good)
    binary = HeteroAssociativeMemory(BINARY_HYBRID)
    with pytest.raises(ValueError, match=r"x: expected only values \{0, 1\}"):
        binary.recall(good)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("representation", "ternary"),
        ("storage", "oja"),
        ("alpha", 0.0),
        ("theta", float("inf")),
        ("readout", "softmax"),
        ("tie_policy", "random"),
        ("n_behaviours", 0),
        ("n_inputs", 2.5),
        ("capacity", -1),
        ("capacity", 2.0),
        ("capacity", True),
    ],
)
def test_config_rejects_out_of_range_fields_naming_them(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"MemoryConfig.{field}"):
        MemoryConfig(**{field: value})


def test_hybrid_storage_needs_the_binary_representation() -> None:
    with pytest.raises(ValueError, match="MemoryConfig.storage"):
        MemoryConfig(representation="bipolar", storage="hybrid")


# --- persistence -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "config", [BIPOLAR, BINARY_HYBRID, MemoryConfig(readout="argmax", alpha=0.7)]
)
def test_save_load_round_trip_is_exact(tmp_path: Path, config: MemoryConfig) -> None:
    memory = filled(config)
    path = tmp_path / "memory.npz"
    memory.save(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["memory.npz"]  # no temp file left
    loaded = HeteroAssociativeMemory.load(path)
    assert loaded.config == config
    np.testing.assert_array_equal(loaded.W, memory.W)
    assert [(x.tolist(), b) for x, b in loaded.pairs] == [(x.tolist(), b) for x, b in memory.pairs]
    other = HeteroAssociativeMemory(config)
    other.load_state(path)
    np.testing.assert_array_equal(other.W, memory.W)


def test_empty_memory_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "empty.npz"
    HeteroAssociativeMemory(BIPOLAR).save(path)
    loaded = HeteroAssociativeMemory.load(path)
    assert len(loaded) == 0
    assert not loaded.W.any()


def rewrite(source: Path, target: Path, **changes: np.ndarray | None) -> None:
    """Copy a saved memory file, replacing (or, with None, dropping) some arrays."""
    with np.load(source, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    for name, value in changes.items():
        if value is None:
            arrays.pop(name)
        else:
            arrays[name] = value
    np.savez(target, **arrays)


def test_corrupted_truncated_and_inconsistent_files_raise_and_leave_state_unchanged(
    tmp_path: Path,
) -> None:
    memory = filled(BIPOLAR)
    good = tmp_path / "good.npz"
    memory.save(good)
    raw = good.read_bytes()
    X = np.array([x for x, _ in memory.pairs])  # noqa: N806
    bad_files = {
        "truncated.npz": ("not a readable memory file", raw[: len(raw) // 2]),
        "garbage.npz": ("not a readable memory file", b"\x00garbage" * 50),
    }
    for name, (_, content) in bad_files.items():
        (tmp_path / name).write_bytes(content)
    tampered_W = memory.W.copy()  # noqa: N806
    tampered_W[0, 0] += 1.0
    rewrites = {
        "wrong_shape_X.npz": ("X has shape", {"X": X[:, :6]}),
        "wrong_shape_W.npz": ("W has shape", {"W": np.zeros((8, 3))}),
        "wrong_rows_Y.npz": ("Y has shape", {"Y": np.ones((3, 4), dtype=np.int8)}),
        "tampered_W.npz": ("W does not equal", {"W": tampered_W}),
        "float_X.npz": ("X has dtype", {"X": X.astype(np.float64)}),
        "values_X.npz": ("X holds values", {"X": np.zeros_like(X)}),
        "version.npz": ("version", {"version": np.array(99)}),
        "format.npz": ("format", {"format": np.array("something.else")}),
        "missing_W.npz": ("missing array 'W'", {"W": None}),
        "bad_config.npz": ("invalid config", {"config.alpha": np.array(-1.0)}),
    }
    for name, (_, changes) in rewrites.items():
        rewrite(good, tmp_path / name, **changes)
    expected = {**{k: v[0] for k, v in bad_files.items()}, **{k: v[0] for k, v in rewrites.items()}}
    before_W, before_pairs = memory.W, memory.pairs  # noqa: N806
    for name, message in expected.items():
        path = tmp_path / name
        with pytest.raises(ValueError, match=message) as info:
            memory.load_state(path)
        assert name in str(info.value)
        with pytest.raises(ValueError, match=message):
            HeteroAssociativeMemory.load(path)
        np.testing.assert_array_equal(memory.W, before_W)
        assert [(x.tolist(), b) for x, b in memory.pairs] == [
            (x.tolist(), b) for x, b in before_pairs
        ]


def test_load_state_rejects_a_file_of_another_config(tmp_path: Path) -> None:
    path = tmp_path / "binary.npz"
    filled(BINARY_HYBRID).save(path)
    memory = filled(BIPOLAR)
    with pytest.raises(ValueError, match="config differs.*representation='binary'"):
        memory.load_state(path)
    assert len(memory) == 4


def test_saved_file_is_a_plain_npz_without_pickles(tmp_path: Path) -> None:
    path = tmp_path / "memory.npz"
    filled(BINARY_HYBRID).save(path)
    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
    assert {"format.npy", "version.npy", "X.npy", "Y.npy", "W.npy"} <= names
    with np.load(path, allow_pickle=False) as data:
        assert str(data["format"]) == "aimem_marl.hetero_associative_memory"
        assert str(data["config.storage"]) == "hybrid"
        assert data["X"].dtype == np.int8
    with pytest.raises(FileNotFoundError, match="absent.npz"):
        HeteroAssociativeMemory.load(tmp_path / "absent.npz")
