"""The primary immune response: an idiotypic artificial immune network (the paper's eqs. 7-9).

One B-cell (the robot-team, or one robot) holds ``N`` antibodies, one per behaviour of the
paper's Table I (0 = A1 turn left, 1 = A2 turn right, 2 = A3 forward, 3 = A4 backward).
Each antibody ``i`` has

* a **stimulus** ``A_i``, integrated over time from eq. (7) (full) or eq. (8) (simplified);
* a **concentration** ``a_i = squash(A_i)`` (eq. 9). The two are kept apart, as in the
  behaviour-arbitration networks eq. (9) comes from (Ishiguro et al., ICEC'95). Feeding the
  squash back onto its own output, as the paper's notation ``c_i = squash(c_i)`` reads
  (``IdiotypicConfig.squash_feedback``), makes each Euler step a contraction (the squash's
  slope is at most 1/4): the concentrations settle within a few control steps at levels
  that the current antigen's ``m`` alone sets, in its order, so the network forgets what
  came before and selects nearly as the plain table does (the ablation rows *eq. 9 on c*).

The antigen (the encoded situation, :mod:`aimem_marl.encoding`) stimulates antibody ``i``
with a strength ``m_i`` that the network learns from the objective (the team's distance to
target ``D``): after a behaviour ran, :meth:`IdiotypicNetwork.reinforce` moves its ``m_i``
towards the improvement (D fell: stimulated; D rose: suppressed). The network selects the
behaviour of highest concentration; exact ties are broken by a seeded generator (the
paper's algorithm, steps 8-10).

The dynamics are persistent: within an episode the stimuli carry over from one control step
to the next and across antigens (``persistence="episode"``, default). At every step the
current antigen's stimulation ``k4 m_i a_i``, the death term ``-k5 a_i`` and, in the full
mode, the antibody-antibody terms of eq. (7) move the stimuli, so a behaviour that won
under one antigen keeps part of its lead under the next, the constants ``k3, k4, k5, dt``
and the initial stimulus shape which behaviour is selected, and the network is more than a
table. ``persistence="antigen"`` restarts the stimuli at each new antigen; from equal
stimuli eq. (8) then picks ``argmax m_i`` whatever the constants.
:meth:`IdiotypicNetwork.greedy` is the plain table itself (no dynamics), the "no network"
ablation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from aimem_marl import libm

Mode = Literal["full", "simplified"]
Selection = Literal["max", "roulette"]
Persistence = Literal["episode", "antigen"]
IdiotypicInit = Literal["zero", "random"]
MODES: tuple[str, ...] = ("full", "simplified")
SELECTIONS: tuple[str, ...] = ("max", "roulette")
PERSISTENCES: tuple[str, ...] = ("episode", "antigen")
IDIOTYPIC_INITS: tuple[str, ...] = ("zero", "random")


@dataclass(frozen=True)
class IdiotypicConfig:
    """Configuration of an :class:`IdiotypicNetwork`.

    Attributes:
        n_antibodies: number of antibodies (behaviours); the paper's Table I has 4.
        mode: ``"simplified"`` integrates eq. (8), the paper's choice (no interaction between
            antibodies); ``"full"`` integrates eq. (7) with the idiotypic matrix ``m_ij``.
        k3: suppression coefficient of eq. (7) (Farmer's k1). Default 1: stimulation and
            suppression by the same matrix weigh the same.
        k4: antigen stimulation coefficient (eqs. 7, 8). Default 1: ``m_i`` in [-1, 1] then
            drives the stimulus at up to one unit of ``A`` per unit of time.
        k5: death rate (eqs. 7, 8; Farmer's k2). Default 0.1: small, so an antibody whose
            stimulation is unknown (``m_i = 0``) fades slowly, and one needs ``m_i > k5 / k4``
            to grow.
        dt: the Euler step (time units). Default 0.5, with ``substeps`` 2: one control step
            integrates one unit of time. Euler's error is then a few per cent of the change
            of ``A``, and the order of the stimuli under eq. (8), which is all that selection
            reads, is exact for any ``dt`` that passes validation while the antigen stays
            the same; finer steps cost more on every control step. The time a control step
            integrates (``dt * substeps``; the paper gives none) does change what is
            selected once the antigen changes, with persistent stimuli: it sets how far the
            concentrations move in a decision, so how long a lead carried over from the last
            antigen lasts (README, the comparison's ``-dt1`` rows and ``docs/trace``: with
            ``dt = 1`` the kept network without memory stays put in 6 of 2000 episodes, with
            the default in 708).
        substeps: Euler steps per control step (:meth:`IdiotypicNetwork.step`).
        initial_stimulus: ``A_i`` after a reset. Default 0.5, where eq. (9) gives the
            concentration 0.5: the middle of the squash, where it is most sensitive.
        selection: ``"max"`` picks the highest concentration (the paper's step 8);
            ``"roulette"`` samples from ``softmax(a / temperature)``.
        temperature: the roulette's temperature, > 0 (unused by ``"max"``). Default 0.1:
            concentrations lie in (0, 1), so their differences need sharpening.
        learning_rate: step size in (0, 1] of the running average of improvements that
            forms the antigen stimulation ``m_i``. Default 0.5: the latest outcome weighs
            as much as all earlier ones together.
        learn_idiotypic: whether :meth:`IdiotypicNetwork.reinforce` also learns ``m_ij``
            (see there). Default False, as in the paper.
        idiotypic_rate: step size in [0, 1] of that ``m_ij`` learning. Default 0.1.
        idiotypic_matrix: the initial ``m_ij`` as an ``N x N`` tuple of tuples, or None
            (default) for the one ``idiotypic_init`` draws. ``m_ij[j][i] > 0`` makes antibody
            ``j`` stimulate antibody ``i`` (eq. 7's first term) and antibody ``i`` suppress
            antibody ``j`` (its second term, weighted by ``k3``).
        idiotypic_init: the initial ``m_ij`` when no matrix is given: ``"zero"`` (default)
            or ``"random"``, off-diagonal entries uniform in ``[-idiotypic_scale,
            idiotypic_scale]`` drawn from the network's seed (the diagonal stays 0). Only the
            full mode reads ``m_ij``.
        idiotypic_scale: the range of the random ``m_ij``, >= 0. Default 0.5.
        persistence: ``"episode"`` (default): the stimuli carry over from step to step and
            across antigens within an episode (reset only by :meth:`IdiotypicNetwork.
            reset_stimulus`, at an episode's start). ``"antigen"``: the controller restarts
            them at ``initial_stimulus`` on each new antigen.
        normalise: after each Euler step, shift the stimuli by a common amount so that their
            mean stays at ``initial_stimulus``. Default True. Eqs. (7)-(8) move every
            stimulus at a rate proportional to its own concentration, and the death term
            pulls all of them down; persistent over an episode, every antibody's
            concentration then sinks towards 0, where it can no longer change, and the last
            one above the others is selected whatever the antigen (``normalise=False``, the
            literal equations: the primary response succeeds on about a third of the
            cardinal starts). The shift changes no difference between stimuli, so it keeps
            what selection reads; it replaces the antibody influx of Farmer et al.'s model
            and is the total-concentration normalisation of idiotypic robot controllers.
        stimulus_range: None (default), or a bound ``r > 0`` on ``|A_i - initial_stimulus|``
            (stimuli clipped after each Euler step), so no antibody's lead or deficit grows
            past ``r``.
        squash_feedback: eq. (9) read literally, ``c <- squash(c)``: after each Euler step
            the squash is applied to the state itself, which is then the concentration
            (eqs. 7-8 integrate it directly). Default False: the squash reads a separate
            stimulus, ``a = squash(A)`` (see the module docstring; the rows *eq. 9 on c* of
            the ablations and the sensitivity study measure the literal reading).
        clip_reinforcement: whether :meth:`IdiotypicNetwork.reinforce` clips an outcome to
            [-1, 1] before averaging it into ``m_i``. Default True: ``m_i`` then stays in
            [-1, 1], where ``k4`` is scaled (the paper gives no rule for ``m_i``); False
            averages the gain as measured (the ablation row *gains unclipped*).
    """

    n_antibodies: int = 4
    mode: Mode = "simplified"
    k3: float = 1.0
    k4: float = 1.0
    k5: float = 0.1
    dt: float = 0.5
    substeps: int = 2
    initial_stimulus: float = 0.5
    selection: Selection = "max"
    temperature: float = 0.1
    learning_rate: float = 0.5
    learn_idiotypic: bool = False
    idiotypic_rate: float = 0.1
    idiotypic_matrix: tuple[tuple[float, ...], ...] | None = None
    idiotypic_init: IdiotypicInit = "zero"
    idiotypic_scale: float = 0.5
    persistence: Persistence = "episode"
    normalise: bool = True
    stimulus_range: float | None = None
    squash_feedback: bool = False
    clip_reinforcement: bool = True

    def __post_init__(self) -> None:
        def is_int(value: object) -> bool:
            return isinstance(value, int | np.integer) and not isinstance(value, bool)

        def finite(name: str) -> float:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(f"IdiotypicConfig.{name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"IdiotypicConfig.{name}: expected a finite number, got {value}")
            return float(value)

        if not is_int(self.n_antibodies) or self.n_antibodies < 1:
            raise ValueError(
                f"IdiotypicConfig.n_antibodies: expected an integer >= 1, got {self.n_antibodies!r}"
            )
        if self.mode not in MODES:
            raise ValueError(f"IdiotypicConfig.mode: expected one of {MODES}, got {self.mode!r}")
        for name in ("k3", "k4", "k5"):
            if finite(name) < 0:
                raise ValueError(
                    f"IdiotypicConfig.{name}: expected >= 0, got {getattr(self, name)}"
                )
        if finite("dt") <= 0:
            raise ValueError(f"IdiotypicConfig.dt: expected > 0, got {self.dt}")
        # With |m_i| <= 1, one Euler step keeps the stimuli's order (eq. 8 has a unique
        # argmax winner) when dt * (k4 + k5) < 4, since the squash's slope is at most 1/4.
        if self.dt * (self.k4 + self.k5) >= 4:
            raise ValueError(
                f"IdiotypicConfig.dt: expected dt * (k4 + k5) < 4 for a stable Euler step, "
                f"got {self.dt} * ({self.k4} + {self.k5})"
            )
        if not is_int(self.substeps) or self.substeps < 1:
            raise ValueError(
                f"IdiotypicConfig.substeps: expected an integer >= 1, got {self.substeps!r}"
            )
        finite("initial_stimulus")
        if self.selection not in SELECTIONS:
            raise ValueError(
                f"IdiotypicConfig.selection: expected one of {SELECTIONS}, got {self.selection!r}"
            )
        if finite("temperature") <= 0:
            raise ValueError(f"IdiotypicConfig.temperature: expected > 0, got {self.temperature}")
        if not 0 < finite("learning_rate") <= 1:
            raise ValueError(
                f"IdiotypicConfig.learning_rate: expected a value in (0, 1], "
                f"got {self.learning_rate}"
            )
        if not isinstance(self.learn_idiotypic, bool | np.bool_):
            raise ValueError(
                f"IdiotypicConfig.learn_idiotypic: expected a bool, got {self.learn_idiotypic!r}"
            )
        if not 0 <= finite("idiotypic_rate") <= 1:
            raise ValueError(
                f"IdiotypicConfig.idiotypic_rate: expected a value in [0, 1], "
                f"got {self.idiotypic_rate}"
            )
        if self.idiotypic_init not in IDIOTYPIC_INITS:
            raise ValueError(
                f"IdiotypicConfig.idiotypic_init: expected one of {IDIOTYPIC_INITS}, "
                f"got {self.idiotypic_init!r}"
            )
        if finite("idiotypic_scale") < 0:
            raise ValueError(
                f"IdiotypicConfig.idiotypic_scale: expected >= 0, got {self.idiotypic_scale}"
            )
        if self.persistence not in PERSISTENCES:
            raise ValueError(
                f"IdiotypicConfig.persistence: expected one of {PERSISTENCES}, "
                f"got {self.persistence!r}"
            )
        for name in ("normalise", "squash_feedback", "clip_reinforcement"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(
                    f"IdiotypicConfig.{name}: expected a bool, got {getattr(self, name)!r}"
                )
        if self.stimulus_range is not None and finite("stimulus_range") <= 0:
            raise ValueError(
                f"IdiotypicConfig.stimulus_range: expected None or > 0, got {self.stimulus_range}"
            )
        if self.idiotypic_matrix is not None:
            n = self.n_antibodies
            try:
                matrix = np.array(self.idiotypic_matrix, dtype=np.float64)
            except (TypeError, ValueError) as error:
                raise ValueError(
                    f"IdiotypicConfig.idiotypic_matrix: expected an {n} x {n} table of numbers "
                    f"({error})"
                ) from error
            if matrix.shape != (n, n) or not np.isfinite(matrix).all():
                raise ValueError(
                    f"IdiotypicConfig.idiotypic_matrix: expected an {n} x {n} table of finite "
                    f"numbers, got shape {matrix.shape}"
                )
            # Store as a hashable tuple of tuples of floats, whatever sequence was given.
            object.__setattr__(
                self, "idiotypic_matrix", tuple(tuple(float(v) for v in row) for row in matrix)
            )

    def initial_idiotypic_matrix(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """The initial ``m_ij`` as a fresh float64 array, shape ``(N, N)``.

        ``idiotypic_init="random"`` (and no explicit matrix) draws it from ``rng``, which is
        then required.
        """
        n = self.n_antibodies
        if self.idiotypic_matrix is not None:
            return np.array(self.idiotypic_matrix, dtype=np.float64)
        if self.idiotypic_init == "zero":
            return np.zeros((n, n))
        if rng is None:
            raise ValueError("IdiotypicConfig.idiotypic_init='random': needs a generator")
        matrix = rng.uniform(-self.idiotypic_scale, self.idiotypic_scale, (n, n))
        np.fill_diagonal(matrix, 0.0)
        return matrix


# --- The paper's equations, one function each -------------------------------------------


def _matvec(matrix: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """``matrix @ vector`` summed in index order, the same bits on every CPU.

    numpy hands ``@`` to its BLAS, whose kernel (and so its order of additions) follows the
    CPU; the networks are small (N = 4), where the products and one ordered sum cost less.
    """
    return np.add.reduce(np.asarray(matrix) * vector, axis=-1)


def squash(stimulus: np.ndarray | float) -> np.ndarray:
    """Eq. (9): the concentration ``a = 1 / (1 + exp(0.5 - A))`` of a stimulus ``A``.

    By default applied to the stimulus, never to its own output (see the module
    docstring); ``squash_feedback=True`` applies it to the concentration itself, as the
    paper's notation reads.
    """
    return 1.0 / (1.0 + libm.exp(0.5 - np.asarray(stimulus, dtype=np.float64)))


def idiotypic_rate(
    a: np.ndarray,
    m: np.ndarray,
    m_ij: np.ndarray,
    k3: float,
    k4: float,
    k5: float,
) -> np.ndarray:
    """Eq. (7), corrected: the rate of change of the stimuli, ``dA_i/dt``::

        dA_i/dt = sum_j m_ji a_i a_j - k3 sum_k m_ik a_i a_k + k4 m_i a_i - k5 a_i

    with ``a`` the concentrations, ``m`` the antigen stimulations and ``m_ij[j, i] = m_ji``.
    The paper prints the first term as ``m_ji c_j c_j``, a typo: in Farmer, Packard and
    Perelson (1986, Physica D 22:187), the source of the equation, antibody ``i`` is
    stimulated in proportion to its own concentration times that of ``j`` (``m_ji c_i c_j``).
    """
    return (_interaction(m_ij, a, k3) + k4 * m - k5) * a


def _interaction(m_ij: np.ndarray, b: np.ndarray, k3: float) -> np.ndarray:
    """Eq. (7)'s idiotypic terms over ``a_i``: ``sum_j m_ji b_j - k3 sum_k m_ik b_k``, with ``b``
    the concentrations of the antibodies acting (this network's, or its partner's)."""
    stimulation = _matvec(m_ij.T, b)  # sum_j m_ji b_j
    suppression = k3 * _matvec(m_ij, b)  # k3 sum_k m_ik b_k
    return stimulation - suppression


def coupling_rate(a: np.ndarray, partner: np.ndarray, m_cross: np.ndarray, k3: float) -> np.ndarray:
    """Eq. (7)'s inter-B-cell terms: the partner's antibodies acting on this B-cell's stimuli.

    ``dA_i/dt += sum_j m_ji a_i b_j - k3 sum_k m_ik a_i b_k`` with ``b`` the partner B-cell's
    concentrations and ``m_cross[j, i] = m_ji`` the cross-network matrix: the same two terms
    as :func:`idiotypic_rate`, with the partner's antibodies in place of this network's own.
    The paper switched these off ("neither stimulation nor suppression is allowed to happen
    between" the robots); the per-robot controllers offer them as an option.
    """
    return _interaction(m_cross, partner, k3) * a


def simplified_rate(a: np.ndarray, m: np.ndarray, k4: float, k5: float) -> np.ndarray:
    """Eq. (8): ``dA_i/dt = (k4 m_i - k5) a_i``, eq. (7) without the idiotypic terms."""
    return (k4 * m - k5) * a


def integrate_stimulus(
    stimulus: np.ndarray,
    m: np.ndarray,
    m_ij: np.ndarray,
    config: IdiotypicConfig,
) -> np.ndarray:
    """Forward-Euler integration of eq. (7) or (8) over ``config.substeps`` steps of ``dt``.

    Each step evaluates the concentrations ``a = squash(A)`` (eq. 9) and moves the stimuli
    by ``dt * dA/dt``; then, with ``config.normalise``, shifts them so their mean is
    ``initial_stimulus``, and with ``config.stimulus_range`` clips them. Returns the new
    stimuli; the input is not modified. With ``config.squash_feedback`` the state is the
    concentration itself: the rates read it as it is and the squash is applied to it after
    the Euler step (``c <- squash(c)``, eq. 9 read literally), before the shift and clip.
    """
    A = np.array(stimulus, dtype=np.float64)  # noqa: N806 - the paper's symbol
    c = config
    for _ in range(c.substeps):
        a = A if c.squash_feedback else squash(A)  # the rate is taken before A moves
        if c.mode == "simplified":
            A += c.dt * simplified_rate(a, m, c.k4, c.k5)
        else:
            A += c.dt * idiotypic_rate(a, m, m_ij, c.k3, c.k4, c.k5)
        if c.squash_feedback:
            A = squash(A)  # noqa: N806
        if c.normalise:
            A += c.initial_stimulus - A.mean()
        if c.stimulus_range is not None:
            low, high = c.initial_stimulus - c.stimulus_range, c.initial_stimulus + c.stimulus_range
            np.clip(A, low, high, out=A)
    return A


def antigen_key(antigen: np.ndarray | tuple[int, ...]) -> bytes:
    """A dictionary key for an antigen: the bytes of its int8 values.

    Accepts an encoded antigen array (binary or bipolar, any integer dtype) or a tuple such
    as ``(team_status, target_status)``; equal values give equal keys whatever the dtype.
    """
    arr = np.asarray(antigen)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"antigen: expected a non-empty 1-d array, got shape {arr.shape}")
    if arr.dtype == np.int8:  # the encoding's own dtype: the hot path
        return arr.tobytes()
    as_int8 = arr.astype(np.int8)
    if not np.array_equal(as_int8, arr):
        raise ValueError(f"antigen: expected small integer values, got {arr.tolist()}")
    return as_int8.tobytes()


# --- The network -------------------------------------------------------------------------


class IdiotypicNetwork:
    """One B-cell's idiotypic network: stimuli, learned antigen stimulation, selection.

    A control step reads, by default (``ImmuneConfig(update_order="before_selection")``):
    :meth:`step` (update the concentrations under the current antigen, eqs. 7-8), then
    :meth:`select` (the behaviour of highest concentration), and, once the behaviour's
    effect on the objective is known, :meth:`reinforce` (the learning of ``m_i``). The
    paper's algorithm selects first (steps 7-8) and updates after (step 12):
    ``update_order="after_selection"``.
    """

    def __init__(self, config: IdiotypicConfig | None = None, seed: int | None = None) -> None:
        self.config = config if config is not None else IdiotypicConfig()
        self._rng = np.random.default_rng(seed)
        self._stimulation: dict[bytes, np.ndarray] = {}
        self._stimulus = np.full(self.config.n_antibodies, self.config.initial_stimulus)
        # A random initial m_ij takes one draw from the generator: a seed of its own, kept so
        # that reset() returns to the same matrix.
        self._initial_m_ij = self.config.initial_idiotypic_matrix(
            np.random.default_rng(int(self._rng.integers(2**63)))
            if self.config.idiotypic_matrix is None and self.config.idiotypic_init == "random"
            else None
        )
        self._m_ij = self._initial_m_ij.copy()

    # --- state ---------------------------------------------------------------------------

    @property
    def stimulus(self) -> np.ndarray:
        """A copy of the stimuli ``A``, shape ``(N,)``."""
        return self._stimulus.copy()

    @property
    def concentration(self) -> np.ndarray:
        """The concentrations ``a = squash(A)`` (eq. 9), shape ``(N,)``; the state itself
        with ``squash_feedback``."""
        if self.config.squash_feedback:
            return self._stimulus.copy()
        return squash(self._stimulus)

    @property
    def idiotypic_matrix(self) -> np.ndarray:
        """A copy of the current ``m_ij``, shape ``(N, N)``."""
        return self._m_ij.copy()

    @property
    def n_antigens(self) -> int:
        """Number of antigens whose stimulation the network has learned."""
        return len(self._stimulation)

    def stimulation(self, antigen: np.ndarray | tuple[int, ...]) -> np.ndarray:
        """A copy of the learned stimulation ``m`` of ``antigen`` (zeros if never reinforced)."""
        m = self._stimulation.get(antigen_key(antigen))
        return np.zeros(self.config.n_antibodies) if m is None else m.copy()

    def reset(self, seed: int | None = None) -> None:
        """Full reset: stimuli to ``initial_stimulus``, learned ``m`` forgotten, ``m_ij`` back to
        the config's. The generator is re-seeded only when ``seed`` is given."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._stimulation.clear()
        self._m_ij = self._initial_m_ij.copy()
        self.reset_stimulus()

    def reset_stimulus(self) -> None:
        """Stimuli back to ``initial_stimulus``; what was learned is kept."""
        self._stimulus = np.full(self.config.n_antibodies, self.config.initial_stimulus)

    def get_state(self) -> dict[str, Any]:
        """A deep copy of the whole state (stimuli, learned tables, generator)."""
        return {
            "stimulus": self._stimulus.copy(),
            "stimulation": {key: m.copy() for key, m in self._stimulation.items()},
            "idiotypic_matrix": self._m_ij.copy(),
            "rng": self._rng.bit_generator.state,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`get_state` (copied, so it can be reused)."""
        n = self.config.n_antibodies
        stimulus = np.array(state["stimulus"], dtype=np.float64)
        m_ij = np.array(state["idiotypic_matrix"], dtype=np.float64)
        stimulation = {
            bytes(key): np.array(m, dtype=np.float64) for key, m in state["stimulation"].items()
        }
        if stimulus.shape != (n,) or m_ij.shape != (n, n):
            raise ValueError(
                f"state: expected stimulus ({n},) and idiotypic_matrix ({n}, {n}), "
                f"got {stimulus.shape} and {m_ij.shape}"
            )
        if any(m.shape != (n,) for m in stimulation.values()):
            raise ValueError(f"state: every stimulation vector must have shape ({n},)")
        rng = np.random.default_rng()
        rng.bit_generator.state = state["rng"]
        self._stimulus, self._m_ij, self._stimulation, self._rng = (
            stimulus,
            m_ij,
            stimulation,
            rng,
        )

    # --- dynamics ------------------------------------------------------------------------

    def step(self, antigen: np.ndarray | tuple[int, ...]) -> None:
        """Integrate the stimuli over one control step under ``antigen`` (eq. 7 or 8)."""
        m = self._stimulation.get(antigen_key(antigen))
        if m is None:
            m = np.zeros(self.config.n_antibodies)
        self._stimulus = integrate_stimulus(self._stimulus, m, self._m_ij, self.config)

    def add_stimulus(self, delta: np.ndarray) -> None:
        """Add ``delta`` to the stimuli (an outside influence, e.g. a coupled partner network)."""
        delta = np.asarray(delta, dtype=np.float64)
        if delta.shape != self._stimulus.shape or not np.isfinite(delta).all():
            raise ValueError(
                f"delta: expected {self._stimulus.shape[0]} finite values, got {delta!r}"
            )
        self._stimulus = self._stimulus + delta

    def prime(self, antigen: np.ndarray | tuple[int, ...], stimulation: np.ndarray) -> bool:
        """Set the antigen stimulation ``m`` of an antigen the network has not learned yet.

        A cross-reactive head start: the memory's closest-match suggestion for an antigen it
        cannot recall exactly (clipped to [-1, 1]). Returns False, changing nothing, when the
        network has already learned this antigen.
        """
        if antigen_key(antigen) in self._stimulation:
            return False
        self.set_stimulation(antigen, np.clip(np.asarray(stimulation, dtype=np.float64), -1, 1))
        return True

    def set_stimulation(
        self, antigen: np.ndarray | tuple[int, ...], stimulation: np.ndarray
    ) -> None:
        """Set the antigen stimulation ``m`` of ``antigen``, learned or not (a stimulation
        computed outside the network, e.g. from ``D``: ``ImmuneConfig.stimulation``)."""
        m = np.asarray(stimulation, dtype=np.float64)
        if m.shape != (self.config.n_antibodies,) or not np.isfinite(m).all():
            raise ValueError(
                f"stimulation: expected {self.config.n_antibodies} finite values, "
                f"got {stimulation!r}"
            )
        self._stimulation[antigen_key(antigen)] = m.copy()

    def select(self) -> int:
        """The selected antibody (behaviour index).

        ``"max"``: the highest concentration (step 8); an exact tie is broken uniformly at
        random by the seeded generator ("pick behaviour from the available list", step 10).
        ``"roulette"``: a sample from ``softmax(a / temperature)``.
        """
        a = self.concentration
        if self.config.selection == "roulette":
            logits = a / self.config.temperature
            p = libm.exp(logits - logits.max())
            return int(self._rng.choice(a.size, p=p / p.sum()))
        values = a.tolist()  # plain floats: cheaper than numpy for N = 4
        highest = max(values)
        best = [i for i, value in enumerate(values) if value == highest]
        if len(best) == 1:
            return best[0]
        return best[int(self._rng.integers(len(best)))]

    def greedy(self, antigen: np.ndarray | tuple[int, ...]) -> int:
        """The "no network" choice: ``argmax`` of the antigen's learned stimulation ``m``.

        A plain lookup table with seeded uniform tie-breaks (an unknown antigen: every
        behaviour ties). No stimulus, concentration or constant takes part.
        """
        m = self._stimulation.get(antigen_key(antigen))
        if m is None:
            return int(self._rng.integers(self.config.n_antibodies))
        values = m.tolist()
        highest = max(values)
        best = [i for i, value in enumerate(values) if value == highest]
        if len(best) == 1:
            return best[0]
        return best[int(self._rng.integers(len(best)))]

    def reinforce(
        self, antigen: np.ndarray | tuple[int, ...], behaviour: int, improvement: float
    ) -> None:
        """Learn from the effect of ``behaviour`` run under ``antigen``.

        ``improvement`` > 0 when the behaviour brought the objective closer (D fell). With
        ``r = clip(improvement, -1, 1)`` (``r = improvement`` when ``config.
        clip_reinforcement`` is off) and ``lr`` the learning rate, the antigen's
        stimulation of that antibody becomes ``m_b <- (1 - lr) m_b + lr r``: stimulated after
        a success, suppressed after a failure.

        With ``learn_idiotypic``, the rewarded antibody ``b`` also learns to suppress the
        others: for every ``j != b``, ``m_ij[j, b] <- (1 - rate) m_ij[j, b] + rate r``. In
        eq. (7) a positive ``m_jb`` makes ``b`` stimulated by ``j`` and ``j`` suppressed by
        ``b``, so a success shifts concentration from the others to ``b`` and a failure
        (``r < 0``) the other way. The diagonal stays untouched.
        """
        n = self.config.n_antibodies
        if isinstance(behaviour, bool) or not isinstance(behaviour, int | np.integer):
            raise ValueError(f"behaviour: expected an integer index, got {behaviour!r}")
        if not 0 <= behaviour < n:
            raise ValueError(f"behaviour: expected an index in [0, {n - 1}], got {behaviour}")
        if not math.isfinite(improvement):
            raise ValueError(f"improvement: expected a finite number, got {improvement}")
        r = float(improvement)
        if self.config.clip_reinforcement:
            r = min(1.0, max(-1.0, r))
        key = antigen_key(antigen)
        m = self._stimulation.get(key)
        if m is None:
            m = self._stimulation[key] = np.zeros(n)
        lr = self.config.learning_rate
        m[behaviour] = (1.0 - lr) * m[behaviour] + lr * r
        if self.config.learn_idiotypic:
            rate = self.config.idiotypic_rate
            others = np.arange(n) != behaviour
            self._m_ij[others, behaviour] = (1.0 - rate) * self._m_ij[others, behaviour] + rate * r
