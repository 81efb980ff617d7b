"""Immune controllers for the robot-team: the paper's joint controller and per-robot networks.

Every controller takes the parallel env's observations and infos and returns an action dict
(``controller(observations, infos)``), and learns from the step's outcome in
``controller.observe(actions, rewards, infos)``. Its memory persists across episodes: a
primary-response episode fills it, the next episode's secondary response uses it;
``controller.reset()`` starts a new episode (the idiotypic networks start afresh, the memory
is kept).

* :class:`JointTeamController`, the paper's design: one B-cell (idiotypic network) and one
  hetero-associative memory for the robot-team, fed the team's antigen
  (``infos[agent]["antigen_binary"]`` or ``"antigen_bipolar"``); both robots execute the
  team's behaviour.
* :class:`PerRobotController`, the study's extension: one B-cell per robot, deciding and
  learning from that robot's own observation only (:func:`controllers.observation.robot_view`:
  its antigen, the team's distance ``D`` and the target's bearing, noised when
  ``obs_noise > 0``; it never reads ``infos``). The memory is ``"shared"`` (one object both
  robots read and write: an instant, noiseless channel between the robots), ``"private"``
  (one each, no channel) or ``"lossy"`` (one each; each write reaches the partner's with
  probability ``channel_p``, seeded: :class:`LossyChannel`). Optional coupling between the
  two robots' networks: eq. (7)'s inter-B-cell terms, which the paper switched off.

The objective. The paper's affinity is the team's distance to target ``D``; its algorithm
reinforces a behaviour when it "fulfils the objective". A turn in place leaves ``D``
unchanged, so with ``D`` alone a turn could never be learned. Our objective is
``J = D + kappa |bearing|`` (bearing of the target relative to the heading), with ``kappa``
chosen so that a turn step is worth exactly as much as a forward step when the target is at
the edge of the front sector (45 deg): ``kappa = drive_step cos(45 deg) / turn_angle``. Set
``bearing_weight=0`` for the paper's pure-``D`` objective.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from copy import deepcopy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aimem_marl.config import RodBearingConfig
from aimem_marl.encoding import ANTIGEN_SIZE, DEFAULT_CODE, location_statuses, wrap_angle
from aimem_marl.physics import DISTANCE_JITTER
from controllers import finisher
from controllers.idiotypic import (
    IdiotypicConfig,
    IdiotypicNetwork,
    antigen_key,
    coupling_rate,
)
from controllers.memory import HeteroAssociativeMemory, MemoryConfig
from controllers.observation import robot_view

MEMORY_MODES: tuple[str, ...] = ("shared", "private", "lossy")
SEEDINGS: tuple[str, ...] = ("independent", "common")
PRIMARIES: tuple[str, ...] = ("network", "table")
FAILURE_REINFORCEMENTS: tuple[str, ...] = ("minus_one", "proportional")
UPDATE_ORDERS: tuple[str, ...] = ("before_selection", "after_selection")
SITUATIONS: tuple[str, ...] = ("heading", "location")
STIMULATIONS: tuple[str, ...] = ("learned", "distance", "objective")
# The fields that act on a learned m only: a computed m (stimulation != "learned") refuses
# them off their defaults.
LEARNED_M_NETWORK_FIELDS: tuple[str, ...] = (
    "learning_rate",
    "clip_reinforcement",
    "learn_idiotypic",
)
LEARNED_M_FIELDS: tuple[str, ...] = (
    "failure_reinforcement",
    "learn_from_memory",
    "prime_from_memory",
)


def is_probability(p: Any) -> bool:
    """Whether ``p`` is a real number in [0, 1] (numpy's included; not a bool)."""
    return (
        isinstance(p, int | float | np.integer | np.floating)
        and not isinstance(p, bool | np.bool_)
        and math.isfinite(p)
        and 0.0 <= p <= 1.0
    )


@dataclass(frozen=True)
class ImmuneConfig:
    """How an immune controller learns and decides.

    Attributes:
        network: the idiotypic network of each B-cell (:class:`IdiotypicConfig`).
        memory: the hetero-associative memory (:class:`MemoryConfig`); its ``representation``
            also picks the antigen form read from the env's infos.
        bearing_weight: ``kappa`` of the objective ``J = D + kappa |bearing|`` (m/rad), >= 0;
            None (default) derives it from the env: ``drive_step cos(45 deg) / turn_angle``.
        use_memory: consult the memory before the network (the algorithm's step 2). False
            makes every episode a primary response.
        primary: what selects a behaviour when the memory gives none. ``"network"``
            (default): the idiotypic network's concentrations (eqs. 7-9, persistent within the
            episode). ``"table"``: the "no network" ablation, ``argmax`` of the antigen's
            learned stimulation with seeded tie-breaks (:meth:`IdiotypicNetwork.greedy`);
            no constant of the network takes part.
        memorize: add fulfilling behaviours to the memory (the algorithm's step 15).
        fulfil_threshold: the objective is "fulfilled" when ``J`` fell by more than this
            fraction of a forward step and ``D`` did not rise by more than
            ``aimem_marl.physics.DISTANCE_JITTER`` (1 mm; a turn in place moves the rod's
            centre by ~0.1 mm). Default 0.05; 0: any fall of ``J`` (with ``D`` not rising past
            the 1 mm, while ``fulfil_needs_distance``), the paper's "fulfilled" where ``J``
            is ``D`` (``bearing_weight=0``).
        fulfil_needs_distance: the condition on ``D`` in "fulfilled" (above). Default True;
            False: a fall of ``J`` alone fulfils, even where ``D`` rose (the ablation row
            *fulfil: D may rise*; with the paper's pure-``D`` objective the two agree).
        update_order: when the network's concentrations are integrated (eqs. 7-8).
            ``"before_selection"`` (default): at every control step, whoever decides, under
            the current antigen, before the memory is consulted and the network selects.
            ``"after_selection"``: the paper's order, in network steps only: select on the
            concentrations as they stand (steps 7-8), then update them (step 12).
        failed_recall_unsuitable: a recalled behaviour that fails to fulfil the objective
            is not a "suitable response" (step 3) for that antigen again in the episode,
            so the network decides there. Default True; False is the paper's literal
            algorithm: the memory answers whenever it decodes.
        memorize_threshold: the least gain (in forward steps) that makes a fulfilling
            behaviour worth memorising, >= 0. Default 0.0 (the paper: every fulfilling
            behaviour); 0.6 would keep turns towards the target (gain cos(45 deg) ~ 0.71)
            and forward steps towards a target in the front sector (at least ~0.65) and drop
            driving on with the target off to the side.
        memorize_only_best: memorise a fulfilling behaviour only if it is the network's best
            for the antigen (highest learned stimulation). Default True; False is the
            paper's step 15 (every fulfilling behaviour).
        learn_from_memory: a behaviour recalled from the memory also trains the network
            (its outcome reinforces the antigen's stimulation). Default True; False is the
            paper's algorithm, where a memory response ends the step (steps 3-5).
        failure_reinforcement: what a behaviour that did not fulfil the objective teaches.
            ``"minus_one"`` (default): full suppression, ``m_b`` moves towards -1 (a small rise
            of D must not leave a failing behaviour in charge). ``"proportional"``: towards
            minus the loss in forward steps (the larger of the rise of ``J`` and of ``D``,
            clipped to 1), as a success is rewarded in proportion to its gain.
        prime_from_memory: start the network's stimulation of an antigen it has not learned
            with the memory's net input (a cross-reactive head start). Default True; False
            is the paper's (it has no priming).
        keep_network: keep the networks' learned antigen stimulation across episodes. False
            (default): the primary response is transient and the memory alone carries what
            was learned into the next episode.
        coupling: strength of the inter-B-cell coupling between the two robots' networks
            (per-robot only), >= 0. 0 (default) is the paper's choice.
        learn_last_step: per-robot only: each robot also learns the step that ends an
            episode, from its final observation (:meth:`PerRobotController.finish`). False
            (default): a robot learns a step at its next decision, so that step goes
            unlearned; the joint controller learns every step, from ``infos``.
        situation: what the antigen's two statuses say (:mod:`aimem_marl.encoding`).
            ``"heading"`` (default): the team's heading and the target's sector in the
            team's frame (the env's ``antigen_*`` infos; a robot's own from its view).
            ``"location"``: the paper's words read as places, where the team lies seen from
            the target and where the target lies seen from the team, in the arena's frame
            (:func:`~aimem_marl.encoding.location_statuses`), blind to the heading.
        stimulation: where the antigen's stimulation ``m_i`` of eqs. 7-8 comes from.
            ``"learned"`` (default): each behaviour's measured gains, averaged
            (:meth:`~controllers.idiotypic.IdiotypicNetwork.reinforce`). ``"distance"``: the
            paper's words, ``D`` the affinity of antigen and antibody, computed at every
            control step as the fall of ``D`` that behaviour ``i`` would give in one control
            step on the team's kinematic model (:func:`predicted_gains`), in forward steps,
            clipped to [-1, 1]; nothing is learned into ``m``. ``"objective"``: the same
            with the fall of ``J`` (so a turn towards the target counts).
    """

    network: IdiotypicConfig = field(default_factory=IdiotypicConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    bearing_weight: float | None = None
    use_memory: bool = True
    memorize: bool = True
    primary: str = "network"
    fulfil_threshold: float = 0.05
    memorize_threshold: float = 0.0
    memorize_only_best: bool = True
    learn_from_memory: bool = True
    failure_reinforcement: str = "minus_one"
    prime_from_memory: bool = True
    keep_network: bool = False
    coupling: float = 0.0
    learn_last_step: bool = False
    update_order: str = "before_selection"
    failed_recall_unsuitable: bool = True
    fulfil_needs_distance: bool = True
    situation: str = "heading"
    stimulation: str = "learned"

    def __post_init__(self) -> None:
        if not isinstance(self.network, IdiotypicConfig):
            raise ValueError(
                f"ImmuneConfig.network: expected an IdiotypicConfig, got {self.network!r}"
            )
        if not isinstance(self.memory, MemoryConfig):
            raise ValueError(f"ImmuneConfig.memory: expected a MemoryConfig, got {self.memory!r}")
        for name in ("bearing_weight", "fulfil_threshold", "memorize_threshold", "coupling"):
            value = getattr(self, name)
            if value is None and name == "bearing_weight":
                continue
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise ValueError(f"ImmuneConfig.{name}: expected a number, got {value!r}")
        if self.bearing_weight is not None and not (
            math.isfinite(self.bearing_weight) and self.bearing_weight >= 0
        ):
            raise ValueError(
                f"ImmuneConfig.bearing_weight: expected None or a finite value >= 0, "
                f"got {self.bearing_weight}"
            )
        if not (math.isfinite(self.fulfil_threshold) and 0 <= self.fulfil_threshold < 1):
            raise ValueError(
                f"ImmuneConfig.fulfil_threshold: expected a value in [0, 1), "
                f"got {self.fulfil_threshold}"
            )
        if not (math.isfinite(self.memorize_threshold) and self.memorize_threshold >= 0):
            raise ValueError(
                f"ImmuneConfig.memorize_threshold: expected a finite value >= 0, "
                f"got {self.memorize_threshold}"
            )
        if self.primary not in PRIMARIES:
            raise ValueError(
                f"ImmuneConfig.primary: expected one of {PRIMARIES}, got {self.primary!r}"
            )
        if self.failure_reinforcement not in FAILURE_REINFORCEMENTS:
            raise ValueError(
                f"ImmuneConfig.failure_reinforcement: expected one of {FAILURE_REINFORCEMENTS}, "
                f"got {self.failure_reinforcement!r}"
            )
        for name in (
            "use_memory",
            "memorize",
            "memorize_only_best",
            "learn_from_memory",
            "prime_from_memory",
            "keep_network",
            "learn_last_step",
            "failed_recall_unsuitable",
            "fulfil_needs_distance",
        ):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ValueError(
                    f"ImmuneConfig.{name}: expected a bool, got {getattr(self, name)!r}"
                )
        if self.update_order not in UPDATE_ORDERS:
            raise ValueError(
                f"ImmuneConfig.update_order: expected one of {UPDATE_ORDERS}, "
                f"got {self.update_order!r}"
            )
        if not (math.isfinite(self.coupling) and self.coupling >= 0):
            raise ValueError(
                f"ImmuneConfig.coupling: expected a finite value >= 0, got {self.coupling}"
            )
        if self.situation not in SITUATIONS:
            raise ValueError(
                f"ImmuneConfig.situation: expected one of {SITUATIONS}, got {self.situation!r}"
            )
        if self.stimulation not in STIMULATIONS:
            raise ValueError(
                f"ImmuneConfig.stimulation: expected one of {STIMULATIONS}, "
                f"got {self.stimulation!r}"
            )
        if self.stimulation != "learned":
            # Fields that act only on a learned m: refused off their defaults, not unused.
            defaults, network = ImmuneConfig(), IdiotypicConfig()
            learned_only = [
                *((f"network.{n}", self.network, network, n) for n in LEARNED_M_NETWORK_FIELDS),
                *((n, self, defaults, n) for n in LEARNED_M_FIELDS),
            ]
            for name, config, default_config, field_name in learned_only:
                value, default = getattr(config, field_name), getattr(default_config, field_name)
                if value != default:
                    raise ValueError(
                        f"ImmuneConfig.{name}: acts on a learned m only; with stimulation="
                        f"{self.stimulation!r} expected its default {default!r}, got {value!r}"
                    )


def with_overrides(config: Any, overrides: dict[str, Any], _path: str = "") -> Any:
    """A copy of a (nested) frozen config dataclass with dotted-key fields replaced.

    ``with_overrides(ImmuneConfig(), {"network.k4": 2.0, "use_memory": False})``: a key names
    a field of ``config`` or, through dots, of a nested config (``network.<field>``,
    ``memory.<field>``). Lists become tuples (TOML and JSON give lists). An unknown field
    raises ``ValueError`` naming it and the known ones; values are validated by the
    dataclasses' own ``__post_init__``.
    """
    nested: dict[str, dict[str, Any]] = {}
    direct: dict[str, Any] = {}
    known = {f.name: f for f in dataclasses.fields(config)}
    prefix = type(config).__name__
    for key, value in overrides.items():
        head, dot, rest = str(key).partition(".")
        if head not in known:
            raise ValueError(
                f"{prefix}: unknown field {_path + str(key)!r}; known: {sorted(known)}"
            )
        current = getattr(config, head)
        if dot:
            if not dataclasses.is_dataclass(current):
                raise ValueError(f"{prefix}.{head}: has no fields, so {key!r} is not one")
            nested.setdefault(head, {})[rest] = value
        else:
            if dataclasses.is_dataclass(current):
                raise ValueError(f"{prefix}.{head}: set its fields ({head}.<field>=...)")
            direct[head] = _as_tuples(value)
    for head, sub in nested.items():
        direct[head] = with_overrides(getattr(config, head), sub, f"{_path}{head}.")
    return dataclasses.replace(config, **direct)


def _as_tuples(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return tuple(_as_tuples(v) for v in value)
    return value


def default_bearing_weight(env_config: RodBearingConfig) -> float:
    """``kappa`` such that a turn step equals a forward step at 45 deg bearing (m/rad)."""
    drive_step = env_config.drive_speed * env_config.control_dt
    return drive_step * math.cos(math.pi / 4) / env_config.turn_angle


def objective(distance: float, bearing: float, bearing_weight: float) -> float:
    """The objective the B-cells reinforce: ``J = D + kappa |bearing|`` (lower is better)."""
    return distance + bearing_weight * abs(bearing)


def predicted_gains(
    distance: float, bearing: float, drive_step: float, turn_angle: float, bearing_weight: float
) -> np.ndarray:
    """The fall of ``J = D + kappa |bearing|`` each behaviour (Table I, by action) would give
    in one control step, in forward steps, clipped to [-1, 1]: ``m`` computed, not learned
    (``ImmuneConfig.stimulation``; ``bearing_weight = 0`` is the fall of ``D`` alone).

    The model is the team's kinematics with the rod's centre as one differential-drive body
    (what both robots executing the behaviour would give), in eq. (6)'s two limits that
    the behaviours are, ``R = 0`` and ``R -> inf`` (eq. 3): a turn rotates the heading by
    ``turn_angle`` in place (``D`` unchanged; left: the bearing falls by it), forward and
    backward move ``drive_step`` along the heading. In the team's frame the target lies at
    ``D (cos b, sin b)``.
    """
    x, y = distance * math.cos(bearing), distance * math.sin(bearing)
    after = (
        (distance, wrap_angle(bearing - turn_angle)),  # turn left
        (distance, wrap_angle(bearing + turn_angle)),  # turn right
        (math.hypot(x - drive_step, y), math.atan2(y, x - drive_step)),  # forward
        (math.hypot(x + drive_step, y), math.atan2(y, x + drive_step)),  # backward
    )
    before = objective(distance, bearing, bearing_weight)
    falls = [before - objective(d, b, bearing_weight) for d, b in after]
    return np.clip(np.array(falls) / drive_step, -1.0, 1.0)


@dataclass
class Decision:
    """One B-cell's choice in one control step, kept until its effect is known."""

    antigen: np.ndarray
    behaviour: int
    source: str  # "memory" or "network"
    objective_before: float
    distance_before: float


class BCell:
    """One B-cell: an idiotypic network, a memory it reads and writes, and the algorithm's steps.

    :meth:`respond` is steps 2-11 of the paper's "Primary Immune Memory Response" algorithm
    and step 12, the update of the concentrations (eqs. 7-8), where ``update_order`` puts
    it (before the selection by default, after it in the paper's order); :meth:`learn` is
    steps 13-16 with the learning of ``m_i``, which the algorithm does not name. The memory
    may be shared with another B-cell.
    """

    def __init__(
        self,
        network: IdiotypicNetwork,
        memory: HeteroAssociativeMemory,
        config: ImmuneConfig,
        bearing_weight: float,
        drive_step: float,
        turn_angle: float,
    ) -> None:
        self.network = network
        self.memory = memory
        self.config = config
        self.bearing_weight = bearing_weight
        self.drive_step = drive_step
        self.turn_angle = turn_angle
        self.decision: Decision | None = None
        self._last_key: bytes | None = None
        # Antigens whose recalled response failed this episode: not "suitable" (step 3).
        self._unsuitable: set[bytes] = set()
        self.counts = {"memory": 0, "network": 0, "memorized": 0, "fulfilled": 0}
        # False in a frozen copy (_ImmuneController.frozen): nothing is reinforced or
        # memorised; the network's dynamics and the memory's recall act as they stand.
        self.learning = True
        # Called with (self, decision, bearing) after every decision (experiments.decisions,
        # aimem evaluate --trace); it reads the cell and changes nothing. None: no trace.
        self.tracer: Callable[[BCell, Decision, float], None] | None = None

    def reset(self) -> None:
        """A new episode: memory kept; the network's stimuli start level and, unless
        ``config.keep_network``, what it learned (the transient primary response) is forgotten."""
        if self.config.keep_network:
            self.network.reset_stimulus()
        else:
            self.network.reset()
        self.decision = None
        self._last_key = None
        self._unsuitable.clear()
        self.counts = {"memory": 0, "network": 0, "memorized": 0, "fulfilled": 0}

    def respond(self, antigen: np.ndarray, distance: float, bearing: float) -> Decision:
        """Choose a behaviour for ``antigen`` (the algorithm's steps 2-11), and hand it to
        :attr:`tracer` where one is set."""
        decision = self._respond(antigen, distance, bearing)
        if self.tracer is not None:
            self.tracer(self, decision, bearing)
        return decision

    def _respond(self, antigen: np.ndarray, distance: float, bearing: float) -> Decision:
        before = objective(distance, bearing, self.bearing_weight)
        key = antigen_key(antigen)
        config = self.config
        computed = config.stimulation != "learned"
        if computed:
            # m computed from the situation (D, or J), at every step: nothing to prime.
            weight = self.bearing_weight if config.stimulation == "objective" else 0.0
            gains = predicted_gains(distance, bearing, self.drive_step, self.turn_angle, weight)
            self.network.set_stimulation(antigen, gains)
        if key != self._last_key:
            self._last_key = key
            # An antigen the network has not met is primed with the memory's closest-match
            # suggestion (its net input, eq. 12), when the memory holds anything.
            if not computed and config.prime_from_memory and config.use_memory and len(self.memory):
                y_net = self.memory.recall_net(antigen)
                scale = float(np.abs(y_net).max())
                if scale > 0:
                    self.network.prime(antigen, 0.5 * y_net / scale)
            # persistence="antigen": a new antigen is a new encounter, the stimuli restart.
            if self.network.config.persistence == "antigen":
                self.network.reset_stimulus()
        # Update the concentrations (eqs. 7-8): by default at every control step under the
        # current antigen, whoever decides, before the selection; its stimuli carry over
        # within the episode. update_order="after_selection" is the paper's step 12 instead.
        dynamics = config.primary == "network"
        if dynamics and config.update_order == "before_selection":
            self.network.step(antigen)
        # Step 2: check the immune memory for a response.
        recalled = None
        if config.use_memory and len(self.memory) and key not in self._unsuitable:
            recalled = self.memory.recall(antigen)
            # Steps 3-5: a suitable response is executed (the secondary response). A recall
            # that failed to fulfil the objective earlier in this episode is not suitable.
            if recalled is not None:
                self.counts["memory"] += 1
                self.decision = Decision(antigen, recalled, "memory", before, distance)
                return self.decision
        # Step 6: else the primary response. Step 8: select the highest concentration;
        # steps 9-10: ties are broken by the seeded generator (IdiotypicNetwork.select).
        # primary="table": the learned stimulations alone, no dynamics.
        if config.primary == "table":
            behaviour = self.network.greedy(antigen)
        else:
            behaviour = self.network.select()
        # Step 12 in the paper's order: the concentrations are updated after the selection
        # (the behaviour's execution, step 11, does not touch them).
        if dynamics and config.update_order == "after_selection":
            self.network.step(antigen)
        self.counts["network"] += 1
        # Step 11: the caller executes the behaviour.
        self.decision = Decision(antigen, behaviour, "network", before, distance)
        return self.decision

    def learn(self, distance: float, bearing: float) -> bool:
        """Learn from the executed behaviour's effect (steps 13-16 and ``m_i``'s learning);
        True if it was memorised."""
        decision = self.decision
        if decision is None:
            return False
        after = objective(distance, bearing, self.bearing_weight)
        # Step 13: the behaviour's effect on the objective, in forward steps. It is fulfilled
        # (step 14) when J fell and (with fulfil_needs_distance) D did not rise beyond
        # physics jitter.
        improvement = (decision.objective_before - after) / self.drive_step
        fulfilled = improvement > self.config.fulfil_threshold and (
            not self.config.fulfil_needs_distance
            or distance <= decision.distance_before + DISTANCE_JITTER
        )
        # The antigen's stimulation m_i of the behaviour is learned (IdiotypicNetwork.
        # reinforce), a departure: the paper names D the affinity of antigen and antibody and
        # gives no rule for m_i; here D acts only through the gains of J. m_i stimulates
        # the antibody whose behaviour fulfilled the objective, in proportion to the gain,
        # and suppresses one that did not (fully, or in proportion to the loss:
        # failure_reinforcement).
        config = self.config
        learns = self.learning and config.stimulation == "learned"
        if learns and (decision.source == "network" or config.learn_from_memory):
            if fulfilled:
                reinforcement = improvement
            elif config.failure_reinforcement == "minus_one":
                reinforcement = -1.0
            else:
                rise = (distance - decision.distance_before) / self.drive_step
                reinforcement = -min(1.0, max(0.0, -improvement, rise))
            self.network.reinforce(decision.antigen, decision.behaviour, reinforcement)
        memorised = False
        if fulfilled:
            self.counts["fulfilled"] += 1
        elif decision.source == "memory" and config.failed_recall_unsuitable:
            self._unsuitable.add(antigen_key(decision.antigen))
        # Step 15: add the behaviour to the memory, if its gain is at least
        # memorize_threshold forward steps and (memorize_only_best) it is the network's best
        # for this antigen (one association per antigen: the latest replaces the old one).
        strong = improvement >= config.memorize_threshold
        writes = self.learning and config.memorize
        if fulfilled and strong and writes and decision.source == "network":
            stimulation = self.network.stimulation(decision.antigen)
            best = stimulation[decision.behaviour] >= stimulation.max()
            if best or not config.memorize_only_best:
                self.memory.memorize(decision.antigen, decision.behaviour)
                memorised = True
                self.counts["memorized"] += 1
        # Step 16: end if; steps 17-18 (check the environment and the team's state) are
        # the next call of respond() with the new antigen.
        self.decision = None
        return memorised


def _env_config(env: Any) -> RodBearingConfig:
    config = getattr(env, "config", env)
    if not isinstance(config, RodBearingConfig):
        raise ValueError(
            f"env: expected a RodBearingEnv or RodBearingConfig, got {type(env).__name__}"
        )
    if config.action_type != "discrete":
        raise ValueError(
            "env: immune controllers select the paper's Table I behaviours and need "
            f"action_type='discrete', got {config.action_type!r}"
        )
    return config


class _ImmuneController:
    """What the joint and per-robot controllers share: config, objective scale, memories."""

    agents: tuple[str, ...] = ("robot_0", "robot_1")

    def __init__(self, env: Any, config: ImmuneConfig | None, seed: int) -> None:
        self.env_config = _env_config(env)
        self.config = config if config is not None else ImmuneConfig()
        if self.config.network.n_antibodies != 4:
            raise ValueError("ImmuneConfig.network.n_antibodies: expected 4 (Table I's behaviours)")
        memory = self.config.memory
        if memory.n_behaviours != 4:
            raise ValueError("ImmuneConfig.memory.n_behaviours: expected 4 (Table I's behaviours)")
        if memory.n_inputs != ANTIGEN_SIZE:
            raise ValueError(
                f"ImmuneConfig.memory.n_inputs: expected {ANTIGEN_SIZE} (the antigen's length, "
                f"Fig. 5), got {memory.n_inputs}"
            )
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
        self.seed = int(seed)
        self.representation = self.config.memory.representation
        weight = self.config.bearing_weight
        self.bearing_weight = default_bearing_weight(self.env_config) if weight is None else weight
        self.drive_step = self.env_config.drive_speed * self.env_config.control_dt
        self.cells: list[BCell] = []

    def _cell(self, seed: int, memory: HeteroAssociativeMemory) -> BCell:
        network = IdiotypicNetwork(self.config.network, seed=seed)
        return BCell(
            network,
            memory,
            self.config,
            self.bearing_weight,
            self.drive_step,
            self.env_config.turn_angle,
        )

    def reset(self) -> None:
        """Start an episode: networks afresh, memory kept."""
        for cell in self.cells:
            cell.reset()

    @property
    def memories(self) -> list[HeteroAssociativeMemory]:
        """The distinct memories (one when shared or joint, two when private)."""
        distinct: list[HeteroAssociativeMemory] = []
        for cell in self.cells:
            if all(cell.memory is not m for m in distinct):
                distinct.append(cell.memory)
        return distinct

    def frozen(self) -> _ImmuneController:
        """A copy as its learning left it that learns nothing: no stimulation reinforced,
        nothing memorised (a fixed policy, for a frozen evaluation:
        :func:`experiments.evaluate.evaluate_frozen`)."""
        copy = deepcopy(self)
        for cell in copy.cells:
            cell.learning = False
        return copy

    def memory_size(self) -> int:
        """Stored associations, summed over the distinct memories."""
        return sum(len(m) for m in self.memories)

    def counts(self) -> dict[str, int]:
        """Decisions taken from memory / network and memorisations this episode, over B-cells."""
        total = {"memory": 0, "network": 0, "memorized": 0, "fulfilled": 0}
        for cell in self.cells:
            for key, value in cell.counts.items():
                total[key] += value
        return total


class JointTeamController(_ImmuneController):
    """The paper's controller: one B-cell and one memory for the robot-team.

    The team's antigen, distance and bearing come from ``infos[agent]`` (identical for both
    robots); both robots receive the team's behaviour, so the team moves as one.
    """

    def __init__(
        self,
        env: Any,
        config: ImmuneConfig | None = None,
        seed: int = 0,
        memory: HeteroAssociativeMemory | None = None,
    ) -> None:
        super().__init__(env, config, seed)
        # Fields that act between the per-robot B-cells only: refused, not silently unused.
        for name, unused in (("coupling", 0.0), ("learn_last_step", False)):
            if getattr(self.config, name) != unused:
                raise ValueError(
                    f"ImmuneConfig.{name}: acts between per-robot B-cells only; the joint "
                    f"controller has one B-cell (expected {unused!r}, got "
                    f"{getattr(self.config, name)!r})"
                )
        self.memory = memory if memory is not None else HeteroAssociativeMemory(self.config.memory)
        self.cells = [self._cell(self.seed, self.memory)]

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, int]:
        info = next(iter(infos.values()))
        if self.config.situation == "location":
            # The world direction from the rod's centre to the target: heading + bearing.
            team, target = location_statuses(info["heading"] + info["bearing"])
            antigen = DEFAULT_CODE.encode(team, target, self.representation)
        else:
            antigen = info[f"antigen_{self.representation}"]
        decision = self.cells[0].respond(antigen, info["distance"], info["bearing"])
        return dict.fromkeys(observations, decision.behaviour)

    def observe(
        self, actions: dict[str, Any], rewards: dict[str, float], infos: dict[str, dict[str, Any]]
    ) -> None:
        info = next(iter(infos.values()))
        self.cells[0].learn(info["distance"], info["bearing"])


class LossyChannel:
    """One robot's memory, with each of its writes copied to the partner's with probability p.

    The shared memory (``memory="shared"``) is an instant, noiseless channel between the
    robots: a rule one robot memorises is the other's at once. This prices that channel: each
    robot keeps its own memory, and each :meth:`memorize` also reaches the partner's memory
    with probability ``p`` (a seeded draw per write). ``p = 1`` copies every rule (as
    "shared", except that each copy is a separate store), ``p = 0`` is ``"private"``. Reads
    go to the robot's own memory.
    """

    def __init__(
        self,
        own: HeteroAssociativeMemory,
        partners: list[HeteroAssociativeMemory],
        p: float,
        rng: np.random.Generator,
    ) -> None:
        if not is_probability(p):
            raise ValueError(f"channel_p: expected a probability in [0, 1], got {p!r}")
        self.own = own
        self.partners = partners
        self.p = float(p)
        self._rng = rng
        self.sent = 0
        self.delivered = 0

    @property
    def config(self) -> MemoryConfig:
        return self.own.config

    @property
    def pairs(self) -> list[tuple[np.ndarray, int]]:
        return self.own.pairs

    def __len__(self) -> int:
        return len(self.own)

    def recall(self, antigen: np.ndarray) -> int | None:
        return self.own.recall(antigen)

    def recall_net(self, antigen: np.ndarray) -> np.ndarray:
        return self.own.recall_net(antigen)

    def memorize(self, antigen: np.ndarray, behaviour: int) -> None:
        """Store in the robot's own memory; each partner receives it with probability p."""
        self.own.memorize(antigen, behaviour)
        for partner in self.partners:
            self.sent += 1
            if self._rng.random() < self.p:
                partner.memorize(antigen, behaviour)
                self.delivered += 1


class PerRobotController(_ImmuneController):
    """One B-cell per robot, each deciding and learning from its own observation only.

    Robot ``i``'s B-cell reads :func:`~controllers.observation.robot_view` of
    ``observations[robot_i]``: its own antigen (its heading and the target's sector seen from
    the robots' midpoint), the team's distance ``D`` and that bearing, all from its own
    observation row, noised when ``obs_noise > 0``. It never reads ``infos`` (which the env
    computes from the true poses): the controller works with every ``infos[agent]`` empty,
    and a robot's decision depends on its partner's observation only through the channels
    configured: the shared memory (what the partner memorised, this step included), the
    lossy copies of its writes, and with ``coupling`` the partner network's concentrations.
    Each robot learns
    the effect of its last behaviour at its next decision, from the new observation; the
    step that ends an episode is learned from only with ``config.learn_last_step``, in
    :meth:`finish`.

    With ``memory="shared"`` both B-cells read and write one memory, an instant noiseless
    channel: a rule memorised from one robot's experience is recalled for the other at once.
    ``"private"`` gives each its own (no channel); ``"lossy"`` gives each its own and copies
    each write to the partner's with probability ``channel_p`` (:class:`LossyChannel`, seeded
    from ``seed``). With ``config.coupling > 0`` each robot's concentrations stimulate the
    same antibody and suppress the others in its partner (eq. 7's inter-B-cell terms,
    :func:`coupling_rate`): a channel too.

    ``seeding="independent"`` (default) gives each robot's network its own generator, so two
    robots meeting an unknown antigen break the tie among behaviours independently and often
    disagree, which the rod punishes. ``"common"`` gives both the same seed: identical
    controllers with common randomness, which agree as long as their experience does.
    """

    def __init__(
        self,
        env: Any,
        config: ImmuneConfig | None = None,
        seed: int = 0,
        memory: str = "shared",
        seeding: str = "independent",
        channel_p: float = 0.5,
    ) -> None:
        super().__init__(env, config, seed)
        if memory not in MEMORY_MODES:
            raise ValueError(f"memory: expected one of {MEMORY_MODES}, got {memory!r}")
        # The channel's probability is checked whatever the memory, so a bad one is never
        # silently unused; only the lossy memory has a channel to use it.
        if not is_probability(channel_p):
            raise ValueError(f"channel_p: expected a probability in [0, 1], got {channel_p!r}")
        if seeding not in SEEDINGS:
            raise ValueError(f"seeding: expected one of {SEEDINGS}, got {seeding!r}")
        self.memory_mode = memory
        self.seeding = seeding
        n = len(self.agents)
        if memory == "shared":
            shared = HeteroAssociativeMemory(self.config.memory)
            stores: list[Any] = [shared] * n
        else:
            own = [HeteroAssociativeMemory(self.config.memory) for _ in range(n)]
            stores = list(own)
            if memory == "lossy":
                rng = np.random.default_rng([self.seed, 0x10557])
                stores = [
                    LossyChannel(own[i], [m for j, m in enumerate(own) if j != i], channel_p, rng)
                    for i in range(n)
                ]
        self.cells = [
            self._cell(self.seed * 2 + (i if seeding == "independent" else 0), stores[i])
            for i in range(n)
        ]

    @property
    def memories(self) -> list[HeteroAssociativeMemory]:
        """The distinct stores (one when shared, one per robot otherwise)."""
        stores = super().memories
        return [getattr(m, "own", m) for m in stores]

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, int]:
        views = self._learn(observations)
        if self.config.coupling > 0:
            self._couple()
        actions = {}
        for agent, cell in zip(self.agents, self.cells, strict=True):
            if agent not in views:
                continue
            view = views[agent]
            if self.config.situation == "location":
                antigen = view.location_antigen(self.representation)
            else:
                antigen = view.antigen(self.representation)
            decision = cell.respond(antigen, view.distance, view.bearing)
            actions[agent] = decision.behaviour
        return actions

    def _learn(self, observations: dict[str, np.ndarray]) -> dict[str, Any]:
        """Each robot learns its last behaviour's effect from what it sees now (steps 13-16
        and ``m_i``'s learning); returns the robots' views."""
        views = {agent: robot_view(observations[agent]) for agent in observations}
        for agent, cell in zip(self.agents, self.cells, strict=True):
            if agent in views:
                cell.learn(views[agent].distance, views[agent].bearing)
        return views

    def finish(self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]) -> None:
        """The episode has ended, ``observations`` its last: with ``config.learn_last_step``
        each robot learns the final step from its own (``infos`` unread), else nothing."""
        if self.config.learn_last_step:
            self._learn(observations)

    def _couple(self) -> None:
        """Eq. (7)'s inter-B-cell terms: each robot's antibodies act on its partner's stimuli."""
        first, second = (cell.network for cell in self.cells)
        a, b = first.concentration, second.concentration
        dt = self.config.network.dt
        # m_ji between the robots: the partner's antibody for the same behaviour stimulates
        # (+c), each of its others suppresses (-c / (N - 1)). The matrix is symmetric, and
        # with a symmetric matrix eq. (7)'s stimulation and k3-suppression terms cancel at
        # k3 = 1, so the sign of m carries both roles and the cross k3 is 0.
        n = a.size
        m_cross = self.config.coupling * (np.eye(n) - (1.0 - np.eye(n)) / (n - 1))
        first.add_stimulus(dt * coupling_rate(a, b, m_cross, 0.0))
        second.add_stimulus(dt * coupling_rate(b, a, m_cross, 0.0))

    def observe(
        self, actions: dict[str, Any], rewards: dict[str, float], infos: dict[str, dict[str, Any]]
    ) -> None:
        """Nothing: a robot learns from its own next observation (see :meth:`__call__`)."""


def primary_immune_memory_response(
    env: Any,
    controller: JointTeamController | PerRobotController,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """The paper's "Primary Immune Memory Response" algorithm, run for one episode.

    The outer loop of the algorithm; its inner steps live in :meth:`BCell.respond` (steps
    2-12: step 12, the concentrations' update, before or after the selection) and
    :meth:`BCell.learn` (steps 13-16), one B-cell per network. Returns the
    ``infos`` of ``robot_0`` after each control step (the first entry is the reset's).
    With a filled memory the same loop is the secondary response: step 3 finds a suitable
    response and the network is not consulted.
    """
    controller.reset()
    observations, infos = env.reset(seed=seed, options=options)
    trace = [infos[env.possible_agents[0]]]
    # Step 1: do while D > R_r (the env terminates on success, a dropped rod or a hazard,
    # and truncates at max_cycles).
    while env.agents:
        # Steps 2-12: consult the memory, else select by concentration; execute. Step 12,
        # the concentrations' update (eqs. 7-8), runs in BCell.respond: before the selection
        # by default, after it with update_order="after_selection" (the paper's order).
        actions = controller(observations, infos)
        observations, rewards, _, _, infos = env.step(actions)
        # Steps 13-16: check the objective, memorise; and learn m_i from the effect.
        controller.observe(actions, rewards, infos)
        # Steps 17-18: check the environment and the robot-team's state (the new infos).
        trace.append(infos[env.possible_agents[0]])
    # Step 19: end while. A controller that learns a step at its next decision may learn
    # the last one now (PerRobotController.finish).
    finish = finisher(controller)
    if finish is not None:
        finish(observations, infos)
    return trace
