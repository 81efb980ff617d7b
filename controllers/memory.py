"""The secondary immune response: a hetero-associative memory (the paper's eqs. 10-14).

The memory maps an antigen ``x`` (the 8-element team status + target status code of
:mod:`aimem_marl.encoding`) to a behaviour, stored as a one-hot output vector ``y`` of
``n_behaviours`` elements (+1 at the behaviour, -1 or 0 elsewhere). Memorisation builds the
connection matrix (eqs. 10-11)::

    W = alpha * sum_k x_k^T y_k

and recall thresholds the net input ``y_net = x W`` (eq. 12) with the bipolar (eq. 13) or
binary (eq. 14) threshold. A recall that does not decode to exactly one behaviour is "no
suitable response" (:data:`None`), and the primary response takes over (the paper's
algorithm, step 3).

What the paper leaves open or where we depart from it, and the choices offered by
:class:`MemoryConfig` (``shared/NOTES.md`` section 1 has the measurements behind them):

* **Storage of binary patterns.** The paper's literal rule on 0/1 vectors (``storage="hebbian"``)
  has only non-negative crosstalk: output units switch on falsely and, at ``theta = 0`` with
  eq. 14 read literally, every unit is always on. The textbook "binary" hetero-associative
  memory (Fausett, *Fundamentals of Neural Networks*, 1994, section 3.3) stores the bipolar
  versions, ``W = alpha * sum (2x - 1)^T (2y - 1)``, and reads 0/1 outputs from 0/1 inputs
  (``storage="hybrid"``): for binary patterns a departure from eq. (11)'s ``x_i y_j``.
* **Capacity.** Eqs. (10) and (12) sum over ``p = 4`` pairs; the memory holds one pair for
  each antigen met unless ``capacity`` limits it (then the oldest pair is forgotten first).
* **Read-out.** With one-hot targets a fixed threshold acts as an input-dependent one;
  ``readout="argmax"`` (winner-take-all over ``y_net``, a tied maximum = no response)
  avoids that and equals Hamming nearest-neighbour decoding when the stored behaviours are
  distinct.
* **Ties.** A net input exactly equal to ``theta`` is common (integer crosstalk that cancels
  to 0); ``tie_policy`` states how it is read: ``"high"`` (eq. 13/14 literally,
  ``y_net >= theta`` is on) or ``"low"`` (on only when ``y_net > theta``).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Literal

import numpy as np

from aimem_marl.encoding import ANTIGEN_SIZE, N_STATUS, REPRESENTATIONS, Representation
from aimem_marl.io import atomic_open

Storage = Literal["hebbian", "hybrid"]
Readout = Literal["threshold", "argmax"]
TiePolicy = Literal["high", "low"]

STORAGES: tuple[str, ...] = ("hebbian", "hybrid")
READOUTS: tuple[str, ...] = ("threshold", "argmax")
TIE_POLICIES: tuple[str, ...] = ("high", "low")

FILE_FORMAT = "aimem_marl.hetero_associative_memory"
FILE_VERSION = 1
# Config fields a version-1 file may lack (written before they existed): read as the default.
_ADDED_FIELDS = frozenset({"one_per_antigen", "capacity"})
# The most bytes any one array of a memory file may declare: far above a real memory (W is
# n_inputs x n_behaviours, X at most one row per antigen), far below a memory bomb.
MAX_FILE_ARRAY_BYTES = 16 * 2**20


@dataclass(frozen=True)
class MemoryConfig:
    """Configuration of a :class:`HeteroAssociativeMemory`.

    Attributes:
        representation: ``"bipolar"`` (-1/+1) or ``"binary"`` (0/1), for both the antigens
            ``x`` and the behaviour vectors ``y``. Default bipolar: the paper found it the
            better of the two, and its crosstalk has both signs.
        storage: ``"hebbian"``, the paper's literal ``W = alpha sum x^T y`` in the chosen
            representation, or ``"hybrid"`` (Fausett's rule, binary only): store
            ``(2x-1)^T (2y-1)``, recall from 0/1 inputs, read 0/1 outputs.
        alpha: the proportionality constant of eq. (10), > 0. It scales every net input,
            so it matters only relative to ``theta``; default 1.
        theta: the threshold of eqs. (13)/(14). Default 0: the natural zero of bipolar
            crosstalk and of the hybrid rule.
        readout: ``"threshold"`` (eqs. 13/14, exactly one active output unit decodes to a
            behaviour) or ``"argmax"`` (winner-take-all over ``y_net``; a tie for the
            maximum is no response; ``theta`` and ``tie_policy`` are then unused).
        tie_policy: how a net input exactly equal to ``theta`` is read: ``"high"`` (eq. 13
            literally: on) or ``"low"`` (off). Default ``"low"``: with one-hot targets the
            units of the other behaviours often sit exactly at ``theta = 0`` (their crosstalk
            cancels), and reading them as on makes every stored pattern of the hybrid memory
            undecodable; the literal reading is one switch away.
        n_behaviours: number of output units (the paper's Table I: 4).
        n_inputs: length of an antigen (the paper's Fig. 5: 4 + 4 = 8).
        one_per_antigen: one association per antigen, True (default): memorising an
            antigen already stored with another behaviour replaces the old pair. False is
            eq. (10) read literally: ``W`` sums every distinct pair memorised, so an antigen
            may hold several behaviours, whose outputs then compete in the recall.
        capacity: the most pairs the memory holds; 0 (default) for no limit. With a limit,
            memorising a pair into a full memory forgets the oldest one, and a pair
            memorised again (or replaced) counts as the newest. The paper's eqs. (10) and
            (12) sum over ``p = 4`` pairs; it does not say what a fifth rule does, and the
            controller meets up to 16 antigens (the ablation row *memory of 4 pairs*).
    """

    representation: Representation = "bipolar"
    storage: Storage = "hebbian"
    alpha: float = 1.0
    theta: float = 0.0
    readout: Readout = "threshold"
    tie_policy: TiePolicy = "low"
    n_behaviours: int = N_STATUS
    n_inputs: int = ANTIGEN_SIZE
    one_per_antigen: bool = True
    capacity: int = 0

    def __post_init__(self) -> None:
        if self.representation not in REPRESENTATIONS:
            raise ValueError(
                f"MemoryConfig.representation: expected one of {REPRESENTATIONS}, "
                f"got {self.representation!r}"
            )
        if self.storage not in STORAGES:
            raise ValueError(
                f"MemoryConfig.storage: expected one of {STORAGES}, got {self.storage!r}"
            )
        if self.storage == "hybrid" and self.representation != "binary":
            raise ValueError(
                "MemoryConfig.storage: 'hybrid' stores bipolar versions of binary patterns and "
                "needs representation='binary' (for bipolar patterns it is the 'hebbian' rule)"
            )
        for name in ("alpha", "theta"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(f"MemoryConfig.{name}: expected a number, got {value!r}")
        if not (np.isfinite(self.alpha) and self.alpha > 0):
            raise ValueError(f"MemoryConfig.alpha: expected a finite value > 0, got {self.alpha}")
        if not np.isfinite(self.theta):
            raise ValueError(f"MemoryConfig.theta: expected a finite value, got {self.theta}")
        if self.readout not in READOUTS:
            raise ValueError(
                f"MemoryConfig.readout: expected one of {READOUTS}, got {self.readout!r}"
            )
        if self.tie_policy not in TIE_POLICIES:
            raise ValueError(
                f"MemoryConfig.tie_policy: expected one of {TIE_POLICIES}, got {self.tie_policy!r}"
            )
        for name in ("n_behaviours", "n_inputs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"MemoryConfig.{name}: expected an integer >= 1, got {value!r}")
        if not isinstance(self.one_per_antigen, bool | np.bool_):
            raise ValueError(
                "MemoryConfig.one_per_antigen: expected True or False, "
                f"got {self.one_per_antigen!r}"
            )
        capacity = self.capacity
        if isinstance(capacity, bool) or not isinstance(capacity, int | np.integer) or capacity < 0:
            raise ValueError(
                f"MemoryConfig.capacity: expected an integer >= 0 (0: no limit), got {capacity!r}"
            )

    @property
    def low_value(self) -> int:
        """The "off" value of the representation: -1 (bipolar) or 0 (binary)."""
        return -1 if self.representation == "bipolar" else 0


# --- The paper's equations, one function each -------------------------------------------


def correlation_matrix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Eq. (11): the correlation matrix of one pair, ``(w_ij)_k = (x_i)_k (y_j)_k``.

    ``x`` has shape ``(n_inputs,)``, ``y`` shape ``(n_outputs,)``; the result
    ``(n_inputs, n_outputs)``, as float64.
    """
    return np.outer(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))


def connection_matrix(
    pairs: Iterable[tuple[np.ndarray, np.ndarray]],
    alpha: float,
    shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """Eq. (10): the connection matrix ``W = alpha * sum_k W_k`` of the stored pairs.

    ``pairs`` yields ``(x_k, y_k)`` in the form they are stored (for the hybrid rule, their
    bipolar versions). ``shape`` gives the result's shape when there are no pairs.
    """
    total: np.ndarray | None = None
    for x, y in pairs:
        term = correlation_matrix(x, y)
        total = term if total is None else total + term
    if total is None:
        if shape is None:
            raise ValueError("connection_matrix: no pairs and no shape given")
        total = np.zeros(shape, dtype=np.float64)
    return alpha * total


def net_input(x: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Eq. (12): the net input ``y_net = x W``; ``x`` may be one probe or a batch of rows."""
    return np.asarray(x, dtype=np.float64) @ W


def bipolar_threshold(
    y_net: np.ndarray, theta: float, tie_policy: TiePolicy = "high"
) -> np.ndarray:
    """Eq. (13): ``+1`` where ``y_net >= theta``, ``-1`` elsewhere (int8).

    ``tie_policy="low"`` reads ``y_net == theta`` as -1 (on only where ``y_net > theta``).
    """
    on = threshold_on(y_net, theta, tie_policy)
    return np.where(on, 1, -1).astype(np.int8)


def binary_threshold(y_net: np.ndarray, theta: float, tie_policy: TiePolicy = "high") -> np.ndarray:
    """Eq. (14): ``1`` where ``y_net >= theta``, ``0`` elsewhere (int8).

    ``tie_policy="low"`` reads ``y_net == theta`` as 0 (on only where ``y_net > theta``).
    """
    return threshold_on(y_net, theta, tie_policy).astype(np.int8)


def threshold_on(y_net: np.ndarray, theta: float, tie_policy: TiePolicy = "high") -> np.ndarray:
    """Eqs. (13)-(14)'s condition: where an output unit is on, ``y_net >= theta`` (booleans).

    The one comparison both thresholds make; they differ only in the value written for
    "off" (-1 or 0). ``tie_policy="low"`` reads ``y_net == theta`` as off. The batch recall
    (:meth:`HeteroAssociativeMemory.recall_batch`) decodes these booleans directly.
    """
    y_net = np.asarray(y_net)
    if tie_policy == "high":
        return y_net >= theta
    if tie_policy == "low":
        return y_net > theta
    raise ValueError(f"tie_policy: expected one of {TIE_POLICIES}, got {tie_policy!r}")


# recall_batch reads a row's on units as the bits of one code up to this many behaviours.
_PACKED_MAX = 16


# A row of k booleans, for these k, is one little-endian word of k bytes (byte b: unit b);
# times the word's magic number, bit 0 of every byte lands in the top byte, in order:
# ``sum(b_i 2**(8 i)) * sum(2**i 2**(8 (k-1-i)))`` holds ``sum(b_i 2**i)`` at bit
# ``8 (k-1)``, with nothing carried into it from below (``tests/test_memory.py`` checks
# every row of each k against the plain sum).
_ROW_WORDS: dict[int, tuple[np.dtype, int]] = {
    k: (np.dtype(f"<u{k}"), sum(1 << (i + 8 * (k - 1 - i)) for i in range(k))) for k in (1, 2, 4, 8)
}


def _row_codes(active: np.ndarray) -> np.ndarray:
    """Each row of a boolean ``(n, k)`` array as one integer, bit ``b`` set where unit ``b`` is on.

    One multiply per row where a row is one machine word (k = 1, 2, 4, 8), else a product
    with the powers of two.
    """
    k = active.shape[1]
    if k in _ROW_WORDS:
        dtype, magic = _ROW_WORDS[k]
        words = np.ascontiguousarray(active).view(dtype)[:, 0]
        return (words * dtype.type(magic)) >> dtype.type(8 * (k - 1))
    return active.view(np.uint8) @ (1 << np.arange(k, dtype=np.uint16))


@functools.cache
def _decode_table(k: int) -> np.ndarray:
    """Behaviour index of each of the ``2**k`` on-unit codes: ``b`` for ``1 << b``, else -1."""
    table = np.full(1 << k, -1, dtype=np.int64)
    table[1 << np.arange(k)] = np.arange(k)
    table.setflags(write=False)
    return table


# --- The memory --------------------------------------------------------------------------


class HeteroAssociativeMemory:
    """A hetero-associative memory of (antigen, behaviour) pairs (eqs. 10-14).

    One association per antigen (``MemoryConfig.one_per_antigen``, the default): memorising
    an antigen that is already stored with another behaviour replaces the old association,
    and memorising a stored pair again changes nothing. The immune memory should hold the
    latest behaviour that fulfilled the objective in a situation, not a vote among all that
    ever did. With ``one_per_antigen=False`` every distinct pair is kept (eq. 10 literally).

    ``W`` is :func:`connection_matrix` (eq. 10) of the stored pairs, each term
    :func:`correlation_matrix` (eq. 11), computed again whenever the pairs change.
    """

    def __init__(self, config: MemoryConfig | None = None) -> None:
        self.config = config if config is not None else MemoryConfig()
        # key -> (antigen int8 copy, behaviour index); insertion-ordered. The key is the
        # antigen's bytes, or with one_per_antigen=False the antigen's bytes and behaviour.
        self._store: dict[bytes | tuple[bytes, int], tuple[np.ndarray, int]] = {}
        self._W = np.zeros((self.config.n_inputs, self.config.n_behaviours), dtype=np.float64)

    # --- encoding of patterns ------------------------------------------------------------

    def behaviour_vector(self, behaviour: int) -> np.ndarray:
        """The one-hot output vector ``y`` of a behaviour, in the memory's representation."""
        behaviour = self._check_behaviour(behaviour)
        y = np.full(self.config.n_behaviours, self.config.low_value, dtype=np.int8)
        y[behaviour] = 1
        return y

    def _stored_form(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pair as it enters ``W``: bipolarised for the hybrid rule, as given otherwise."""
        if self.config.storage == "hybrid":
            return 2 * x.astype(np.int64) - 1, 2 * y.astype(np.int64) - 1
        return x.astype(np.int64), y.astype(np.int64)

    def _check_antigens(self, x: np.ndarray, name: str, batch: bool) -> np.ndarray:
        arr = np.asarray(x)
        n = self.config.n_inputs
        if batch:
            if arr.ndim != 2 or arr.shape[1] != n:
                raise ValueError(f"{name}: expected shape (n_probes, {n}), got {arr.shape}")
        elif arr.shape != (n,):
            raise ValueError(f"{name}: expected shape ({n},), got {arr.shape}")
        low = self.config.low_value
        if not ((arr == low) | (arr == 1)).all():
            raise ValueError(
                f"{name}: expected only values {{{low}, 1}} ({self.config.representation} "
                f"representation), got {np.unique(arr).tolist()}"
            )
        return arr.astype(np.int8)

    def _check_behaviour(self, behaviour: int) -> int:
        if isinstance(behaviour, bool) or not isinstance(behaviour, int | np.integer):
            raise ValueError(f"behaviour: expected an integer index, got {behaviour!r}")
        if not 0 <= behaviour < self.config.n_behaviours:
            raise ValueError(
                f"behaviour: expected an index in [0, {self.config.n_behaviours - 1}], "
                f"got {behaviour}"
            )
        return int(behaviour)

    # --- memorisation (eqs. 10-11) -------------------------------------------------------

    def memorize(self, x: np.ndarray, behaviour: int) -> int | None:
        """Store the association antigen ``x`` -> ``behaviour`` (eqs. 10-11 give the new ``W``).

        Returns the behaviour it replaced, or None when ``x`` was not stored with another one
        (always None with ``one_per_antigen=False``, which keeps both).
        """
        changed, replaced = self._store_pair(x, behaviour)
        if changed:
            self._W = self._connection()
        return replaced

    def _store_pair(self, x: np.ndarray, behaviour: int) -> tuple[bool, int | None]:
        """Add the pair to the store: whether the store changed, and the behaviour replaced."""
        x = self._check_antigens(x, "x", batch=False)
        behaviour = self._check_behaviour(behaviour)
        key: bytes | tuple[bytes, int] = x.tobytes()
        if not self.config.one_per_antigen:
            key = (x.tobytes(), behaviour)
        previous = self._store.get(key)
        capacity = self.config.capacity
        if previous is not None and previous[1] == behaviour:
            if capacity:  # memorised again: now the newest pair
                self._store[key] = self._store.pop(key)
            return False, None
        if capacity:
            if previous is not None:
                del self._store[key]  # replaced: its new pair is the newest
            elif len(self._store) >= capacity:
                del self._store[next(iter(self._store))]  # full: the oldest pair goes
        self._store[key] = (x, behaviour)
        return True, None if previous is None else previous[1]

    def _connection(self) -> np.ndarray:
        """Eq. (10) of the stored pairs, in the form they enter ``W``."""
        pairs = (self._stored_form(x, self.behaviour_vector(b)) for x, b in self._store.values())
        return connection_matrix(pairs, self.config.alpha, self._W.shape)

    def clear(self) -> None:
        """Forget every association."""
        self._store.clear()
        self._W = np.zeros(self._W.shape, dtype=np.float64)

    def __len__(self) -> int:
        return len(self._store)

    @property
    def pairs(self) -> list[tuple[np.ndarray, int]]:
        """Copies of the stored ``(antigen, behaviour)`` pairs, in the order first stored
        (with a ``capacity``: oldest first, a pair memorised again counting as new)."""
        return [(x.copy(), b) for x, b in self._store.values()]

    @property
    def W(self) -> np.ndarray:  # noqa: N802 - the paper's name
        """A read-only copy of the connection matrix, shape ``(n_inputs, n_behaviours)``."""
        W = self._W.copy()
        W.setflags(write=False)
        return W

    # --- recall (eqs. 12-14) ---------------------------------------------------------------

    def recall_net(self, x: np.ndarray) -> np.ndarray:
        """The net input ``y_net`` (eq. 12) of one antigen, shape ``(n_behaviours,)``."""
        return net_input(self._check_antigens(x, "x", batch=False), self._W)

    def _threshold(self, y_net: np.ndarray) -> np.ndarray:
        c = self.config
        if c.representation == "bipolar":
            return bipolar_threshold(y_net, c.theta, c.tie_policy)
        return binary_threshold(y_net, c.theta, c.tie_policy)

    def _output(self, y_net: np.ndarray) -> np.ndarray:
        """Thresholded (or winner-take-all) outputs of net inputs, shape ``(..., n_behaviours)``."""
        if self.config.readout == "threshold":
            return self._threshold(y_net)
        return np.where(self._winners(y_net), 1, self.config.low_value).astype(np.int8)

    @staticmethod
    def _winners(y_net: np.ndarray) -> np.ndarray:
        """The argmax read-out's on units: the unique maximum of ``y_net``, none where tied."""
        is_max = y_net == y_net.max(axis=-1, keepdims=True)
        unique = is_max.sum(axis=-1, keepdims=True) == 1
        return is_max & unique

    def _active(self, y_net: np.ndarray) -> np.ndarray:
        """Where :meth:`_output` is +1, as booleans (eq. 13 or 14's on-set for the threshold)."""
        c = self.config
        if c.readout == "threshold":
            return threshold_on(y_net, c.theta, c.tie_policy)
        return self._winners(y_net)

    def recall_output(self, x: np.ndarray) -> np.ndarray:
        """The output vector ``y_out`` of one antigen (int8).

        Threshold read-out: eq. (13) or (14) applied to ``y_net``. Argmax read-out: the
        winner-take-all vector, on at the unique maximum of ``y_net`` and off everywhere when
        the maximum is tied.
        """
        return self._output(self.recall_net(x))

    def recall(self, x: np.ndarray) -> int | None:
        """The behaviour recalled for antigen ``x``, or None: no suitable response.

        A behaviour is recalled only when the output has exactly one active unit.
        """
        y_out = self.recall_output(x)
        active = np.flatnonzero(y_out == 1)
        return int(active[0]) if active.size == 1 else None

    def recall_batch(self, X: np.ndarray) -> np.ndarray:  # noqa: N803
        """:meth:`recall` of many antigens (rows of ``X``) in one matrix product.

        Returns an int64 array of behaviour indices, -1 where there is no suitable response.
        """
        X = self._check_antigens(X, "X", batch=True)  # noqa: N806
        active = self._active(net_input(X, self._W))
        k = self.config.n_behaviours
        if k > _PACKED_MAX:
            decoded = active.sum(axis=1) == 1
            return np.where(decoded, active.argmax(axis=1), -1).astype(np.int64)
        # Each row's on units as the bits of one integer: a row decodes where exactly one bit
        # is set, to that bit's index (a table of the 2**k codes).
        return np.take(_decode_table(k), _row_codes(active))

    # --- persistence -------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the memory to an ``.npz`` file, atomically (a temp file, then a rename).

        The file holds the format name and version, every config field, the stored
        antigens ``X`` (p, n_inputs), their behaviour vectors ``Y`` (p, n_behaviours), both
        int8 in the memory's representation, and ``W`` (float64).
        """
        path = Path(path)
        stored = list(self._store.values())
        X = np.array([x for x, _ in stored], dtype=np.int8).reshape(-1, self.config.n_inputs)  # noqa: N806
        Y = np.array(  # noqa: N806
            [self.behaviour_vector(b) for _, b in stored], dtype=np.int8
        ).reshape(-1, self.config.n_behaviours)
        arrays: dict[str, np.ndarray] = {
            "format": np.array(FILE_FORMAT),
            "version": np.array(FILE_VERSION, dtype=np.int64),
            "X": X,
            "Y": Y,
            "W": self._W,
        }
        for field in dataclasses.fields(MemoryConfig):
            arrays[f"config.{field.name}"] = np.array(getattr(self.config, field.name))
        with atomic_open(path) as handle:
            np.savez(handle, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> HeteroAssociativeMemory:
        """A new memory read from a file written by :meth:`save` (config from the file)."""
        config, pairs = _read_memory_file(Path(path))
        memory = cls(config)
        memory._set_pairs(pairs)
        return memory

    def load_state(self, path: str | os.PathLike[str]) -> None:
        """Replace this memory's associations with those of a file written by :meth:`save`.

        The file's config must equal this memory's. Nothing changes unless the whole file
        validates; otherwise a ValueError names the file and the problem.
        """
        config, pairs = _read_memory_file(Path(path))
        if config != self.config:
            diff = [
                f"{name}={getattr(config, name)!r} (this memory: {getattr(self.config, name)!r})"
                for name in (f.name for f in dataclasses.fields(MemoryConfig))
                if getattr(config, name) != getattr(self.config, name)
            ]
            raise ValueError(f"{path}: config differs from this memory's: {', '.join(diff)}")
        self._set_pairs(pairs)

    def _set_pairs(self, pairs: Sequence[tuple[np.ndarray, int]]) -> None:
        self.clear()
        for x, behaviour in pairs:
            self._store_pair(x, behaviour)
        self._W = self._connection()


def _read_npz_arrays(path: Path, names: Sequence[str]) -> dict[str, np.ndarray]:
    """The arrays ``names`` of an ``.npz`` file (those present), read without pickle.

    Only these members are decompressed; each one's ``.npy`` header is read first and a
    declared size above :data:`MAX_FILE_ARRAY_BYTES` is refused before anything is allocated.
    """
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as archive:
            members = {info.filename: info for info in archive.infolist()}
            for name in names:
                info = members.get(f"{name}.npy")
                if info is None:
                    continue
                if info.file_size > MAX_FILE_ARRAY_BYTES + 4096:
                    raise ValueError(
                        f"array {name!r} declares {info.file_size} bytes, more than the "
                        f"{MAX_FILE_ARRAY_BYTES} a memory file may hold"
                    )
                with archive.open(info) as handle:
                    arrays[name] = _read_npy(handle, name)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile) as error:
        raise ValueError(f"{path}: not a readable memory file ({error})") from error
    return arrays


def _read_npy(handle: BinaryIO, name: str) -> np.ndarray:
    """One ``.npy`` stream: header checked (no objects, bounded size), then exactly its data."""
    version = np.lib.format.read_magic(handle)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle)
    elif version in ((2, 0), (3, 0)):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle)
    else:
        raise ValueError(f"array {name!r}: unknown .npy version {version}")
    if dtype.hasobject:
        raise ValueError(f"array {name!r}: object arrays are refused")
    count = int(np.prod(shape, dtype=np.int64)) if shape else 1
    size = count * dtype.itemsize
    if size > MAX_FILE_ARRAY_BYTES:
        raise ValueError(
            f"array {name!r} declares shape {shape} of {dtype} ({size} bytes), more than the "
            f"{MAX_FILE_ARRAY_BYTES} a memory file may hold"
        )
    data = handle.read(size)
    if len(data) != size:
        raise ValueError(f"array {name!r} is truncated ({len(data)} of {size} bytes)")
    array = np.frombuffer(data, dtype=dtype, count=count).copy()
    return array.reshape(shape, order="F" if fortran else "C")


def _read_memory_file(path: Path) -> tuple[MemoryConfig, list[tuple[np.ndarray, int]]]:
    """Read and fully validate a memory file; raise ValueError naming it on any problem."""
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such memory file")
    names = ["format", "version", "X", "Y", "W"]
    names += [f"config.{field.name}" for field in dataclasses.fields(MemoryConfig)]
    arrays = _read_npz_arrays(path, names)

    def need(name: str) -> np.ndarray:
        if name not in arrays:
            raise ValueError(f"{path}: missing array {name!r}")
        return arrays[name]

    fmt = need("format")
    if fmt.dtype.kind != "U" or fmt.shape != () or str(fmt) != FILE_FORMAT:
        raise ValueError(f"{path}: format is {fmt!r}, expected {FILE_FORMAT!r}")
    version = need("version")
    if version.dtype.kind not in "iu" or version.shape != () or int(version) != FILE_VERSION:
        raise ValueError(f"{path}: version is {version!r}, expected {FILE_VERSION}")

    fields: dict[str, object] = {}
    for field in dataclasses.fields(MemoryConfig):
        if field.name in _ADDED_FIELDS and f"config.{field.name}" not in arrays:
            continue  # a file written before the field existed: its default
        value = need(f"config.{field.name}")
        if value.shape != ():
            raise ValueError(f"{path}: config.{field.name} must be a scalar, got {value.shape}")
        kind = value.dtype.kind
        if field.name in ("n_behaviours", "n_inputs", "capacity"):
            if kind not in "iu":
                raise ValueError(f"{path}: config.{field.name} must be an integer")
            fields[field.name] = int(value)
        elif field.name in ("alpha", "theta"):
            if kind not in "fiu":
                raise ValueError(f"{path}: config.{field.name} must be a number")
            fields[field.name] = float(value)
        elif field.name == "one_per_antigen":
            if kind != "b":
                raise ValueError(f"{path}: config.{field.name} must be a boolean")
            fields[field.name] = bool(value)
        else:
            if kind != "U":
                raise ValueError(f"{path}: config.{field.name} must be a string")
            fields[field.name] = str(value)
    try:
        config = MemoryConfig(**fields)  # type: ignore[arg-type]
    except ValueError as error:
        raise ValueError(f"{path}: invalid config: {error}") from error

    X, Y, W = need("X"), need("Y"), need("W")  # noqa: N806
    for name, arr, kinds in (("X", X, "i"), ("Y", Y, "i"), ("W", W, "f")):
        if arr.dtype.kind not in kinds:
            raise ValueError(f"{path}: {name} has dtype {arr.dtype}, expected kind {kinds!r}")
    if X.ndim != 2 or X.shape[1] != config.n_inputs:
        raise ValueError(f"{path}: X has shape {X.shape}, expected (p, {config.n_inputs})")
    if Y.shape != (X.shape[0], config.n_behaviours):
        raise ValueError(
            f"{path}: Y has shape {Y.shape}, expected ({X.shape[0]}, {config.n_behaviours})"
        )
    if W.shape != (config.n_inputs, config.n_behaviours):
        raise ValueError(
            f"{path}: W has shape {W.shape}, expected ({config.n_inputs}, {config.n_behaviours})"
        )
    low = config.low_value
    for name, arr in (("X", X), ("Y", Y)):
        if not ((arr == low) | (arr == 1)).all():
            raise ValueError(
                f"{path}: {name} holds values other than {{{low}, 1}} "
                f"({config.representation} representation)"
            )
    if X.shape[0] and not ((Y == 1).sum(axis=1) == 1).all():
        raise ValueError(f"{path}: every row of Y must be one-hot (one behaviour)")
    pairs = [(x.astype(np.int8), int(np.argmax(y == 1))) for x, y in zip(X, Y, strict=True)]
    if config.capacity and len(pairs) > config.capacity:
        raise ValueError(
            f"{path}: X holds {len(pairs)} pairs, more than the config's capacity {config.capacity}"
        )
    if config.one_per_antigen:
        if len({x.tobytes() for x, _ in pairs}) != len(pairs):
            raise ValueError(f"{path}: X holds the same antigen twice (one_per_antigen)")
    elif len({(x.tobytes(), b) for x, b in pairs}) != len(pairs):
        raise ValueError(f"{path}: X and Y hold the same pair twice")
    check = HeteroAssociativeMemory(config)
    check._set_pairs(pairs)
    if not np.array_equal(check._W, W):
        raise ValueError(f"{path}: W does not equal the connection matrix (eq. 10) of X and Y")
    return config, pairs
