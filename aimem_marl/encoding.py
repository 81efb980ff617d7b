"""Antigens: how a situation of the robot-team is encoded for the immune controllers.

The paper (section 5, Fig. 5) feeds its hetero-associative memory two four-element vectors,
the status of the robot-team and that of the target, which it calls "robot-team location and
target location", and it places its teams at the four cardinal directions N, E, S, W, in an
arena divided into four quadrants Q1-Q4. It says no more of either. This package reads the
two statuses as the team's situation relative to the target, not as two places:

* **team status**: the team's heading quantised to the four cardinal directions, in the
  order ``N, E, S, W`` (index 0..3);
* **target status**: the quadrant ``Q1..Q4`` in which the target lies, in the team's own
  frame (index 0..3).

Read as places (:func:`location_statuses`: where the team lies seen from the target, where
the target lies seen from the team, both in the arena's frame) the antigen says nothing of
the heading, and a team cannot know whether to turn or drive on: the ablation row *antigen
from location* (``ImmuneConfig.situation = "location"``) measures it.

The paper does not define its quadrants. We use the four 90-degree sectors of the team's
frame centred on its axes: ``Q1`` front (bearing within +-45 deg of the heading), ``Q2`` left,
``Q3`` rear, ``Q4`` right. Sectors centred on the axes (rather than quadrants bounded by
them) make "target ahead: go forward, target to a side: turn towards it" a rule that a
four-behaviour controller can learn and that converges on the target.

Each status is one-hot and the two are joined into an 8-element antigen, in a binary (0/1)
or bipolar (-1/+1) representation. Other codes (for instance ones with a larger minimum
Hamming distance) plug in behind the same :class:`AntigenCode` interface: a table of one
binary codeword per (team status, target status) pair.

Every array handed out by a code is read-only and cached, so calling :meth:`AntigenCode.encode`
on the environment's hot path costs a table lookup.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

TEAM_STATUS_NAMES: tuple[str, ...] = ("N", "E", "S", "W")
TARGET_STATUS_NAMES: tuple[str, ...] = ("Q1", "Q2", "Q3", "Q4")
TARGET_STATUS_MEANING: dict[str, str] = {"Q1": "front", "Q2": "left", "Q3": "rear", "Q4": "right"}
# World heading (radians, counter-clockwise from +x) at the centre of each team status.
CARDINAL_HEADINGS: dict[str, float] = {
    "N": math.pi / 2,
    "E": 0.0,
    "S": -math.pi / 2,
    "W": math.pi,
}
N_STATUS = 4
ANTIGEN_SIZE = 2 * N_STATUS

Representation = Literal["binary", "bipolar"]
REPRESENTATIONS: tuple[str, ...] = ("binary", "bipolar")

# Quadrant index of heading / 90deg (0 = E, 1 = N, 2 = W, 3 = S) -> team status index (N,E,S,W).
TEAM_STATUS_OF_QUARTER = (1, 0, 3, 2)
# The angles the functions below use, computed once (the env calls them at every step).
_PI, _TAU, QUARTER_TURN = math.pi, 2.0 * math.pi, math.pi / 2


def wrap_angle(angle: float) -> float:
    """Wrap an angle in radians to ``(-pi, pi]``."""
    wrapped = math.remainder(angle, _TAU)
    return _PI if wrapped == -_PI else wrapped


def team_status(heading: float) -> int:
    """Team status index (0..3 for N, E, S, W) of a world heading in radians."""
    quarter = round(wrap_angle(heading) / QUARTER_TURN) % 4
    return TEAM_STATUS_OF_QUARTER[quarter]


def target_bearing(heading: float, position: Sequence[float], target: Sequence[float]) -> float:
    """Bearing of ``target`` seen from ``position`` relative to ``heading``, in ``(-pi, pi]``.

    Positive bearings are to the left (counter-clockwise).
    """
    dx = target[0] - position[0]
    dy = target[1] - position[1]
    return wrap_angle(math.atan2(dy, dx) - heading)


def target_status(bearing: float) -> int:
    """Target status index (0..3 for Q1 front, Q2 left, Q3 rear, Q4 right) of a bearing."""
    return round(wrap_angle(bearing) / QUARTER_TURN) % 4


def location_statuses(direction: float) -> tuple[int, int]:
    """``(team status, target status)`` read as places, from the world direction (radians,
    counter-clockwise from +x) from the team to the target: the team status is the cardinal
    direction in which the team lies seen from the target (0..3 for N, E, S, W), the target
    status the arena-frame sector in which the target lies seen from the team (0..3 for Q1
    east, Q2 north, Q3 west, Q4 south, 90-degree sectors centred on the axes). Neither
    depends on the team's heading; with a fixed target the two carry the same information."""
    return team_status(direction + _PI), target_status(direction)


def one_hot_codewords() -> np.ndarray:
    """The paper's code: team one-hot (4) joined to target one-hot (4), binary, shape (4, 4, 8)."""
    table = np.zeros((N_STATUS, N_STATUS, ANTIGEN_SIZE), dtype=np.int8)
    for team in range(N_STATUS):
        for target in range(N_STATUS):
            table[team, target, team] = 1
            table[team, target, N_STATUS + target] = 1
    return table


def to_bipolar(binary: np.ndarray) -> np.ndarray:
    """Map a 0/1 array to -1/+1 (``2x - 1``), keeping the shape; dtype int8."""
    binary = np.asarray(binary)
    if not np.isin(binary, (0, 1)).all():
        raise ValueError("to_bipolar expects an array of 0 and 1 only")
    return (2 * binary.astype(np.int8) - 1).astype(np.int8)


def to_binary(bipolar: np.ndarray) -> np.ndarray:
    """Map a -1/+1 array to 0/1, keeping the shape; dtype int8."""
    bipolar = np.asarray(bipolar)
    if not np.isin(bipolar, (-1, 1)).all():
        raise ValueError("to_binary expects an array of -1 and +1 only")
    return ((bipolar.astype(np.int8) + 1) // 2).astype(np.int8)


def hamming_distance(a: np.ndarray, b: np.ndarray) -> int:
    """Number of positions where two codewords (same representation) differ."""
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"hamming_distance: shapes differ, {a.shape} vs {b.shape}")
    return int(np.count_nonzero(a != b))


@dataclass(frozen=True)
class AntigenCode:
    """A table of binary codewords, one per (team status, target status) pair.

    ``codewords`` has shape ``(4, 4, n_bits)`` with entries 0/1. The default is the paper's
    one-hot code (:func:`one_hot_codewords`, 8 bits, minimum Hamming distance 2).
    """

    codewords: np.ndarray = field(default_factory=one_hot_codewords)
    name: str = "one_hot"

    def __post_init__(self) -> None:
        table = np.array(self.codewords, dtype=np.int8, copy=True)
        if table.ndim != 3 or table.shape[:2] != (N_STATUS, N_STATUS) or table.shape[2] < 1:
            raise ValueError(
                f"AntigenCode.codewords: expected shape (4, 4, n_bits), got {table.shape}"
            )
        if not np.isin(table, (0, 1)).all():
            raise ValueError("AntigenCode.codewords: entries must be 0 or 1")
        flat = table.reshape(N_STATUS * N_STATUS, -1)
        if len({row.tobytes() for row in flat}) != flat.shape[0]:
            raise ValueError("AntigenCode.codewords: the 16 codewords must be distinct")
        table.setflags(write=False)
        bipolar = to_bipolar(table)
        bipolar.setflags(write=False)
        object.__setattr__(self, "codewords", table)
        object.__setattr__(self, "_bipolar", bipolar)
        pairs = tuple(
            tuple((table[team, target], bipolar[team, target]) for target in range(N_STATUS))
            for team in range(N_STATUS)
        )
        object.__setattr__(self, "_pairs", pairs)

    @property
    def n_bits(self) -> int:
        """Length of one antigen."""
        return int(self.codewords.shape[2])

    def encode(
        self, team: int, target: int, representation: Representation = "bipolar"
    ) -> np.ndarray:
        """The read-only antigen of (team status, target status) in ``representation``."""
        if representation == "bipolar":
            return self._bipolar[team, target]  # type: ignore[attr-defined]
        if representation == "binary":
            return self.codewords[team, target]
        raise ValueError(
            f"representation: expected one of {REPRESENTATIONS}, got {representation!r}"
        )

    def antigens(self, team: int, target: int) -> tuple[np.ndarray, np.ndarray]:
        """``(binary, bipolar)``: the read-only antigens of (team status 0..3, target status 0..3).

        The same two array objects at every call for the same pair.
        """
        return self._pairs[team][target]  # type: ignore[attr-defined]

    def all_antigens(self, representation: Representation = "bipolar") -> np.ndarray:
        """All 16 antigens, shape ``(16, n_bits)``, row ``4 * team + target``."""
        table = self._bipolar if representation == "bipolar" else self.codewords  # type: ignore[attr-defined]
        if representation not in REPRESENTATIONS:
            raise ValueError(
                f"representation: expected one of {REPRESENTATIONS}, got {representation!r}"
            )
        return table.reshape(N_STATUS * N_STATUS, -1)

    def minimum_distance(self) -> int:
        """Minimum Hamming distance between two distinct codewords of the table."""
        flat = self.codewords.reshape(N_STATUS * N_STATUS, -1).astype(np.int16)
        diff = (flat[:, None, :] != flat[None, :, :]).sum(axis=2)
        np.fill_diagonal(diff, flat.shape[1] + 1)
        return int(diff.min())


DEFAULT_CODE = AntigenCode()


def describe(team: int, target: int) -> str:
    """Human-readable name of an antigen, e.g. ``"W/Q2 (left)"``."""
    target_name = TARGET_STATUS_NAMES[target]
    return f"{TEAM_STATUS_NAMES[team]}/{target_name} ({TARGET_STATUS_MEANING[target_name]})"


def situation(
    heading: float,
    position: Sequence[float],
    target: Sequence[float],
) -> tuple[int, int]:
    """(team status, target status) of a pose and a target: the antigen's two indices."""
    return team_status(heading), target_status(target_bearing(heading, position, target))
