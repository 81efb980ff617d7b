"""The rod-bearing problem as a PettingZoo parallel environment (``aimem/RodBearing-v0``)."""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec_wrapper

from aimem_marl import encoding
from aimem_marl.behaviours import N_BEHAVIOURS, behaviour_wheel_speeds
from aimem_marl.config import WALL_RADIUS, RodBearingConfig
from aimem_marl.physics import RodBearingWorld, rod_ends

try:  # the clip ufunc (numpy 2), without np.clip's dispatch
    from numpy._core.umath import clip as _clip
except ImportError:  # pragma: no cover - numpy 1.x
    _clip = np.clip

AGENTS: tuple[str, ...] = ("robot_0", "robot_1")

OBS_FIELDS: tuple[str, ...] = (
    "x",
    "y",
    "cos_heading",
    "sin_heading",
    "v_left",
    "v_right",
    "partner_dx",
    "partner_dy",
    "cos_rod_angle",
    "sin_rod_angle",
    "rod_tension",
    "target_dx",
    "target_dy",
    "distance",
    "time_fraction",
)
STATE_FIELDS: tuple[str, ...] = (
    *(
        f"robot_{i}_{name}"
        for i in range(2)
        for name in ("x", "y", "cos", "sin", "v_left", "v_right")
    ),
    "rod_x",
    "rod_y",
    "rod_cos",
    "rod_sin",
    "rod_tension",
    "target_x",
    "target_y",
    "distance",
    "team_cos_heading",
    "team_sin_heading",
    "time_fraction",
)
OBS_DIM = len(OBS_FIELDS)
STATE_DIM = len(STATE_FIELDS)
# Tension is observed as a fraction of the limit, capped here (the rod drops once it has
# stayed above 1 for longer than grip_time).
TENSION_OBS_CAP = 2.0
# ``infos[agent]["start"]`` is an index into this table (infos hold numbers only).
START_NAMES: tuple[str, ...] = ("N", "E", "S", "W", "random", "pose")
# ``start="random"`` draws at most this many positions before it names what blocks them.
MAX_START_TRIES = 1000
# With this environment variable set to 1 (the test suite sets it), every step checks the
# physics' invariants (:meth:`RodBearingEnv._check_invariants`).
DEBUG_ENV_VAR = "AIMEM_DEBUG"


class PhysicsInvariantError(RuntimeError):
    """The physics broke an invariant (a body outside the arena, a position not finite)."""


def debug_checks() -> bool:
    """Whether :data:`DEBUG_ENV_VAR` asks for the per-step invariant checks."""
    return os.environ.get(DEBUG_ENV_VAR, "").strip().lower() in ("1", "true", "yes", "on")


# The keys of ``infos[agent]``, at reset and at every step, in order. Every value is a Python
# number or bool, or (the antigens) a read-only int8 array of shape (8,).
INFO_FIELDS: tuple[str, ...] = (
    "distance",
    "success",
    "rod_dropped",
    "hazard",
    "rod_tension",
    "path_length",
    "step",
    "start",
    "heading",
    "bearing",
    "team_status",
    "target_status",
    "antigen_binary",
    "antigen_bipolar",
    "robot_heading",
    "robot_bearing",
    "robot_team_status",
    "robot_target_status",
    "robot_antigen_binary",
    "robot_antigen_bipolar",
)


class RodBearingEnv(ParallelEnv):
    """Two differential-drive robots carry a rod into a target area.

    ## Description

    The rod-bearing problem of the paper's section 3: a robot-team of two differential-drive
    robots (``robot_0``, ``robot_1``) must carry a rod together into a circular target area
    of radius ``R_r``. Each robot is its own agent; the rod couples them physically (pymunk):
    it is held at its ends by pivot joints on the robots' centres, so when their motions
    disagree the joints carry the conflict and, above a tension limit, the rod is dropped.
    Robots are driven through the paper's kinematics, eqs. (1)-(6)
    (:mod:`aimem_marl.kinematics`), with pymunk's tank idiom for traction
    (:mod:`aimem_marl.physics`). The paper leaves the geometry undefined; ours is in
    :class:`aimem_marl.config.RodBearingConfig`.

    ## Action Space

    ``action_type="discrete"``: ``Discrete(4)`` per robot, the paper's Table I
    (:mod:`aimem_marl.behaviours`): 0 = A1 turn left by ``turn_angle``, 1 = A2 turn right,
    2 = A3 forward at ``drive_speed``, 3 = A4 backward. Turns rotate the robot in place.

    ``action_type="continuous"``: ``Box(-max_wheel_speed, max_wheel_speed, (2,), float32)``
    per robot, the wheel speeds ``(V_l, V_r)`` in m/s.

    An action dict with a missing or unknown agent, or an action outside its space or not
    finite, raises ``ValueError`` naming the agent and the value.

    ## Observation Space

    Per robot, ``Box(float32)`` of shape ``(15,)``; positions in metres in the world frame,
    relative vectors in the robot's own frame (x forward, y left):

    ===  ================  ======================================  ===========  ==========
    idx  name              meaning                                 min          max
    ===  ================  ======================================  ===========  ==========
    0    x                 own position x                          -arena/2     arena/2
    1    y                 own position y                          -arena/2     arena/2
    2    cos_heading       cos of own heading                      -1           1
    3    sin_heading       sin of own heading                      -1           1
    4    v_left            own left wheel speed (last command)     -v_max       v_max
    5    v_right           own right wheel speed (last command)    -v_max       v_max
    6    partner_dx        partner's position, own frame, x        -diag        diag
    7    partner_dy        partner's position, own frame, y        -diag        diag
    8    cos_rod_angle     cos of rod angle minus own heading      -1           1
    9    sin_rod_angle     sin of rod angle minus own heading      -1           1
    10   rod_tension       peak joint force / tension_limit        0            2
    11   target_dx         target centre, own frame, x             -diag        diag
    12   target_dy         target centre, own frame, y             -diag        diag
    13   distance          D, rod centre to target centre          0            diag
    14   time_fraction     control steps taken / max_cycles        0            1
    ===  ================  ======================================  ===========  ==========

    ``diag`` is the arena's diagonal. With ``obs_noise > 0`` Gaussian noise of that standard
    deviation is added to indices 0-13 and the result clipped to the bounds. Observations
    never depend on ``render_mode``.

    ``state()`` (for centralised critics) is the noise-free ``Box(float32)`` of shape ``(23,)``
    listed in :data:`STATE_FIELDS`: both robots' position, heading cos/sin and wheel speeds,
    the rod's centre, angle cos/sin and tension, the target, ``D``, the team heading cos/sin
    and the time fraction.

    ``infos[agent]`` is flat: every value is a number, a bool or a fixed-shape int8 array,
    with the same keys (:data:`INFO_FIELDS`) at reset and at every step, so that TorchRL and
    BenchMARL can store each leaf as a tensor. It holds ``distance`` (D), ``success``,
    ``rod_dropped``, ``hazard``, ``rod_tension`` (N), ``path_length`` (rod centre, m),
    ``step``, ``start`` (an index into :data:`START_NAMES`: 0-3 = N, E, S, W, 4 = random,
    5 = a pose given in ``options``); the team's situation: ``heading`` (circular mean of the
    robots'), ``bearing`` (target seen from the rod centre, relative to the team heading),
    ``team_status``, ``target_status``, ``antigen_binary`` and ``antigen_bipolar`` (int8[8],
    the paper's encoding, :mod:`aimem_marl.encoding`); and the same for the robot itself,
    computed from the true poses: ``robot_heading`` (its own), ``robot_bearing`` (the target
    seen from the midpoint of the two robots, relative to the robot's own heading),
    ``robot_team_status``, ``robot_target_status``, ``robot_antigen_binary``,
    ``robot_antigen_bipolar``. These are ground truth, free of ``obs_noise``: a decentralised
    controller computes its own from its observation (:mod:`controllers.observation`).
    Antigen arrays are read-only and shared; copy them to modify.

    ## Rewards

    One team reward, the same for both robots, each step:
    ``progress_reward * (D_prev - D) - step_penalty``, plus ``success_reward`` when the rod's
    centre enters the target, minus ``drop_penalty`` when the rod is dropped and
    ``hazard_penalty`` when a robot or the rod's centre enters a hazard.

    ## Starting State

    ``start`` = ``"N"``, ``"E"``, ``"S"`` or ``"W"``: the rod's centre ``start_distance`` from
    the target on that side, the team heading a quarter turn counter-clockwise from that
    direction (N: heading W), robots side by side with the rod across the heading, at rest.
    ``"cardinal"`` (default) draws one of the four at each reset; ``"random"`` a uniform
    position and heading (see :class:`RodBearingConfig`). ``infos[agent]["start"]`` is its
    index in :data:`START_NAMES`. A start that would put a robot outside the arena or the
    team inside a hazard or an obstacle raises ``ValueError`` naming it (a configured N/E/S/W
    start already when the env is built); ``"random"`` gives up after
    :data:`MAX_START_TRIES` draws, naming what blocked them.

    ## Episode End

    Termination: success (``D <= target_radius``, the rod held and no hazard entered on
    that step), rod dropped (joint force above ``tension_limit`` for longer than
    ``grip_time``) or hazard entered; a drop or a hazard is a failure even on the step that
    brings the rod's centre into the target. Truncation:
    ``max_cycles`` control steps. Both robots
    finish together and leave ``agents``.

    ## Arguments

    ``parallel_env(render_mode=None, config=None, **kwargs)``: keyword arguments are fields of
    :class:`RodBearingConfig` (``max_cycles``, ``action_type``, ``start``, ``target``, ...);
    ``config`` passes a whole config instead. ``render_mode``: ``None``, ``"rgb_array"``
    (``uint8`` H x W x 3) or ``"human"`` (pygame window).

    ## Version History

    * v0: initial release.
    """

    metadata = {
        "name": "rod_bearing_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 8,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        render_mode: str | None = None,
        config: RodBearingConfig | None = None,
        **kwargs: Any,
    ) -> None:
        if config is not None and kwargs:
            raise TypeError("RodBearingEnv: pass either config or keyword fields, not both")
        if config is None:
            config = RodBearingConfig.from_kwargs(**kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.config = config
        self.render_mode = render_mode
        self.possible_agents = list(AGENTS)
        self._agent_set = frozenset(AGENTS)
        self._discrete = config.action_type == "discrete"
        self.agents: list[str] = []

        half = config.arena_size / 2.0
        diag = config.arena_size * math.sqrt(2.0)
        v_max = config.max_wheel_speed
        low = np.array(
            [-half, -half, -1, -1, -v_max, -v_max, -diag, -diag, -1, -1, 0, -diag, -diag, 0, 0],
            dtype=np.float32,
        )
        high = np.array(
            [
                half,
                half,
                1,
                1,
                v_max,
                v_max,
                diag,
                diag,
                1,
                1,
                TENSION_OBS_CAP,
                diag,
                diag,
                diag,
                1,
            ],
            dtype=np.float32,
        )
        self._obs_low, self._obs_high = low, high
        # Both robots' bounds end to end (_observations clips both in one call).
        self._team_obs_low, self._team_obs_high = np.tile(low, 2), np.tile(high, 2)
        self._observation_spaces = {
            a: gymnasium.spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents
        }
        if config.action_type == "discrete":
            self._action_spaces = {
                a: gymnasium.spaces.Discrete(N_BEHAVIOURS) for a in self.possible_agents
            }
        else:
            self._action_spaces = {
                a: gymnasium.spaces.Box(-v_max, v_max, (2,), dtype=np.float32)
                for a in self.possible_agents
            }
        state_low = np.array(
            [-half, -half, -1, -1, -v_max, -v_max] * 2
            + [-half, -half, -1, -1, 0, -half, -half, 0, -1, -1, 0],
            dtype=np.float32,
        )
        state_high = np.array(
            [half, half, 1, 1, v_max, v_max] * 2
            + [half, half, 1, 1, TENSION_OBS_CAP, half, half, diag, 1, 1, 1],
            dtype=np.float32,
        )
        self.state_space = gymnasium.spaces.Box(state_low, state_high, dtype=np.float32)
        self._behaviour_speeds = behaviour_wheel_speeds(config)
        self._code = encoding.DEFAULT_CODE
        self.np_random, _ = seeding.np_random(None)
        self.world: RodBearingWorld | None = None
        self._renderer: Any = None
        self._steps = 0
        self._distance = 0.0
        self._path_length = 0.0
        self._start_name = ""
        self._start_index = 0
        self._trail: list[tuple[float, float]] = []
        # (x, y, angle) of robot_0, robot_1 and the rod, read once each time the world moves.
        self._poses_now: list[tuple[float, float, float]] = []
        self._last_outcome = {"success": False, "rod_dropped": False, "hazard": False}
        self._debug = debug_checks()
        self._check_fixed_starts()

    # ------------------------------------------------------------------ spaces
    @property
    def max_cycles(self) -> int:
        """The episode limit in control steps, PettingZoo's name for ``config.max_cycles``
        (its API test sets it): setting it sets the config's, validated, from the next step
        on."""
        return self.config.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.config = dataclasses.replace(self.config, max_cycles=value)

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        return self._action_spaces[agent]

    # ------------------------------------------------------------------- reset
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; re-seeds only when ``seed`` is given (an env never seeded draws
        from the operating system's entropy, as gymnasium's envs do: pass a seed to the first
        reset for a run that repeats).

        ``options`` may hold ``"start"`` (one of the config's start choices) to override the
        configured start for this episode, or ``"pose"`` = ``(x, y, heading)`` of the team.
        """
        options = check_reset_options(options)
        # The start is chosen (and checked) before the old world is replaced, and a refused
        # one leaves the env as it was: its random stream too (the seed's, or the draws).
        before, drawn = self.np_random, self.np_random.bit_generator.state
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        try:
            x, y, heading, name = self._start_pose(options)
        except BaseException:
            self.np_random = before
            before.bit_generator.state = drawn
            raise
        # The old world empties its space as it goes (RodBearingWorld.release).
        self.world = RodBearingWorld(self.config)
        self.world.place_team(x, y, heading)
        self._poses_now = self.world.poses()
        self.agents = list(self.possible_agents)
        self._steps = 0
        self._distance = self._team_distance()
        self._path_length = 0.0
        self._start_name = name
        self._start_index = START_NAMES.index(name)
        self._trail = [self._rod_centre()]
        self._last_outcome = {"success": False, "rod_dropped": False, "hazard": False}
        observations = self._observations()
        infos = self._infos()
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def _start_pose(self, options: dict[str, Any]) -> tuple[float, float, float, str]:
        """``(x, y, heading, start name)`` of the episode's start; a blocked one raises.

        A start is blocked when a robot would stand outside the arena (or in its walls), or
        the team would begin inside a hazard or overlapping an obstacle
        (:meth:`_start_blocker`): the episode would end, or tunnel, at its first step.
        """
        cfg = self.config
        if "pose" in options:
            try:  # three numbers; a string's characters are not
                given = options["pose"]
                pose = () if isinstance(given, str | bytes) else tuple(float(v) for v in given)
            except (TypeError, ValueError):
                pose = ()
            if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
                raise ValueError(
                    f"options['pose']: expected (x, y, heading), got {options['pose']!r}"
                )
            blocker = self._start_blocker(*pose)
            if blocker is not None:
                raise ValueError(f"options['pose'] {options['pose']!r}: {blocker}")
            return pose[0], pose[1], pose[2], "pose"
        start = options.get("start", cfg.start)
        if start not in ("N", "E", "S", "W", "cardinal", "random"):
            raise ValueError(
                f"options['start']: expected one of N, E, S, W, cardinal, random; got {start!r}"
            )
        if start == "cardinal":
            start = ("N", "E", "S", "W")[int(self.np_random.integers(4))]
        if start == "random":
            return self._random_pose()
        x, y, heading = self._cardinal_pose(start)
        blocker = self._start_blocker(x, y, heading)
        if blocker is not None:
            raise ValueError(f"start {start!r}: {blocker}")
        return x, y, heading, start

    def _cardinal_pose(self, start: str) -> tuple[float, float, float]:
        cfg = self.config
        direction = encoding.CARDINAL_HEADINGS[start]
        x = cfg.target[0] + cfg.start_distance * math.cos(direction)
        y = cfg.target[1] + cfg.start_distance * math.sin(direction)
        return x, y, encoding.wrap_angle(direction + math.pi / 2.0)

    def _random_pose(self) -> tuple[float, float, float, str]:
        """A uniform clear position and heading; gives up after :data:`MAX_START_TRIES`."""
        cfg = self.config
        tx, ty = cfg.target
        half = cfg.arena_size / 2.0
        margin = cfg.rod_length / 2.0 + cfg.robot_radius + 0.1
        rejected: dict[str, int] = {}
        for _ in range(MAX_START_TRIES):
            x = float(self.np_random.uniform(-half + margin, half - margin))
            y = float(self.np_random.uniform(-half + margin, half - margin))
            if math.hypot(x - tx, y - ty) < cfg.start_distance:
                reason = f"start_distance={cfg.start_distance} (from target {cfg.target})"
            else:
                hazard = self._hazard_near(x, y)
                if hazard is None:
                    heading = float(self.np_random.uniform(-math.pi, math.pi))
                    blocker = self._start_blocker(x, y, heading) if cfg.obstacles else None
                    if blocker is None:
                        return x, y, heading, "random"
                    reason = blocker.split(":")[0]
                else:
                    reason = f"hazards[{hazard}]={cfg.hazards[hazard]}"
            rejected[reason] = rejected.get(reason, 0) + 1
        worst = sorted(rejected.items(), key=lambda item: -item[1])
        detail = ", ".join(f"{reason} in {count}" for reason, count in worst[:3])
        raise ValueError(
            f"start='random': no clear start in {MAX_START_TRIES} tries in an arena of size "
            f"{cfg.arena_size}; blocked by {detail}"
        )

    def _hazard_near(self, x: float, y: float) -> int | None:
        """The first hazard within reach of a team centred at ``(x, y)``, whatever its heading."""
        reach = self.config.rod_length / 2.0 + self.config.robot_radius
        for index, (hx, hy, r) in enumerate(self.config.hazards):
            if math.hypot(x - hx, y - hy) <= r + reach:
                return index
        return None

    def _start_blocker(self, x: float, y: float, heading: float) -> str | None:
        """Why the team cannot start at ``(x, y, heading)``, naming the config; None if it can."""
        cfg = self.config
        radius = cfg.robot_radius
        inner = cfg.arena_size / 2.0 - WALL_RADIUS - radius
        ends = rod_ends(x, y, heading, cfg.rod_length)
        for i, (ex, ey) in enumerate(ends):
            if abs(ex) > inner or abs(ey) > inner:
                return (
                    f"{AGENTS[i]} at ({ex:.3f}, {ey:.3f}) would be outside the arena "
                    f"(|x|, |y| <= {inner:.3f} for arena_size {cfg.arena_size}, robot_radius "
                    f"{radius})"
                )
        for k, (hx, hy, r) in enumerate(cfg.hazards):
            inside = math.hypot(x - hx, y - hy) < r or any(
                math.hypot(ex - hx, ey - hy) < r + radius for ex, ey in ends
            )
            if inside:
                return f"hazards[{k}]={cfg.hazards[k]}: the team would start inside it"
        for k, (ox, oy, w, h) in enumerate(cfg.obstacles):
            box = (ox - w / 2.0, oy - h / 2.0, ox + w / 2.0, oy + h / 2.0)
            touches = any(_point_box_distance(ex, ey, box) < radius for ex, ey in ends)
            if touches or _segment_crosses_box(ends[0], ends[1], box):
                return f"obstacles[{k}]={cfg.obstacles[k]}: the team would start overlapping it"
        return None

    def _check_fixed_starts(self) -> None:
        """Refuse, at construction, a config whose own N/E/S/W start is blocked."""
        start = self.config.start
        names = ("N", "E", "S", "W") if start == "cardinal" else (start,)
        for name in names:
            if name == "random":
                continue
            blocker = self._start_blocker(*self._cardinal_pose(name))
            if blocker is not None:
                raise ValueError(f"RodBearingConfig.start={start!r}: the {name} start: {blocker}")

    # -------------------------------------------------------------------- step
    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """One control step of both robots: ``actions`` maps each live agent to its behaviour
        (0..3) or wheel speeds ``(V_l, V_r)``; returns PettingZoo's five dicts. A bad action
        raises ValueError naming the agent and the value, before anything moves."""
        if self.world is None:
            raise RuntimeError("step() called before reset()")
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        world = self.world
        assert world is not None
        wheel_speeds = self._wheel_speeds(actions)
        previous = self._distance
        px, py = self._trail[-1]
        # The poses read after the last step (or the reset) are the bodies' still.
        dropped = world.drive(wheel_speeds, self._poses_now)
        self._poses_now = world.poses()
        self._steps += 1
        if self._debug:
            self._check_invariants()

        cfg = self.config
        cx, cy, _ = self._poses_now[2]
        self._path_length += math.hypot(cx - px, cy - py)
        self._trail.append((cx, cy))
        tx, ty = cfg.target
        self._distance = distance = math.hypot(cx - tx, cy - ty)
        hazard = self._in_hazard() if cfg.hazards else False
        # A drop or a hazard is a failure even on the step that reaches the target.
        success = distance <= cfg.target_radius and not (dropped or hazard)
        self._last_outcome = {"success": success, "rod_dropped": dropped, "hazard": hazard}

        reward = cfg.progress_reward * (previous - distance) - cfg.step_penalty
        reward += cfg.success_reward * success
        reward -= cfg.drop_penalty * dropped + cfg.hazard_penalty * hazard
        terminated = bool(success or dropped or hazard)
        truncated = (not terminated) and self._steps >= cfg.max_cycles

        observations = self._observations()
        infos = self._infos()
        rewards = dict.fromkeys(self.agents, float(reward))
        terminations = dict.fromkeys(self.agents, terminated)
        truncations = dict.fromkeys(self.agents, truncated)
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _check_invariants(self) -> None:
        """Debug mode (:data:`DEBUG_ENV_VAR`): a body outside the arena or a position that is
        not finite is an error, never an observation clipped to the bounds."""
        assert self.world is not None
        half = self.config.arena_size / 2.0
        names = (*AGENTS, "rod")
        for name, body in zip(names, (*self.world.robots, self.world.rod), strict=True):
            x, y = body.position
            if not (math.isfinite(x) and math.isfinite(y) and abs(x) <= half and abs(y) <= half):
                cfg = self.config
                raise PhysicsInvariantError(
                    f"step {self._steps}: {name} at ({x:.3f}, {y:.3f}) is outside the arena "
                    f"(|x|, |y| <= {half}); the physics step (control_dt={cfg.control_dt}, "
                    f"substeps={cfg.substeps}) let it through a wall"
                )

    def _wheel_speeds(self, actions: dict[str, Any]) -> list[tuple[float, float]]:
        if not isinstance(actions, dict):
            raise ValueError(
                f"actions: expected a dict keyed by agent, got {type(actions).__name__}"
            )
        # Both robots live or neither (the episode ends for the team): a step's actions are
        # right when their keys are exactly the two agents, checked in one comparison.
        if actions.keys() != self._agent_set:
            unknown = [a for a in actions if a not in self.agents]
            if unknown:
                raise ValueError(
                    f"actions: unknown or finished agent(s) {unknown}; live agents {self.agents}"
                )
            missing = [a for a in self.agents if a not in actions]
            raise ValueError(f"actions: missing an action for agent {missing[0]!r}")
        return [self.wheel_speeds_of(agent, actions[agent]) for agent in self.possible_agents]

    def wheel_speeds_of(self, agent: str, action: Any) -> tuple[float, float]:
        """``(V_l, V_r)`` of ``agent``'s ``action``; one outside the action space raises
        ValueError naming the agent and the value (the AEC env checks each agent's action with
        it at that agent's turn)."""
        if self._discrete:
            # A plain int in range needs none of _as_discrete's checks.
            if type(action) is int and 0 <= action < N_BEHAVIOURS:
                return self._behaviour_speeds[action]
            return self._behaviour_speeds[_as_discrete(agent, action)]
        v_max = self.config.max_wheel_speed
        try:
            raw = np.asarray(action)
            # Real numbers only: no strings, booleans, complex or objects.
            value = raw.astype(np.float64) if raw.dtype.kind in "iuf" else np.empty(0)
        except (TypeError, ValueError):
            value = np.empty(0)
        if value.shape != (2,):
            raise ValueError(
                f"actions[{agent!r}]: expected two real wheel speeds, shape (2,), got {action!r}"
            )
        if not np.isfinite(value).all():
            raise ValueError(f"actions[{agent!r}]: wheel speeds must be finite, got {action!r}")
        if np.abs(value).max() > v_max * (1 + 1e-6):
            raise ValueError(
                f"actions[{agent!r}]: wheel speeds must lie in [-{v_max}, {v_max}], got {action!r}"
            )
        return float(value[0]), float(value[1])

    # ------------------------------------------------------------ observations
    def _rod_centre(self) -> tuple[float, float]:
        x, y, _ = self._poses_now[2]
        return x, y

    def _team_distance(self) -> float:
        cx, cy = self._rod_centre()
        return math.hypot(cx - self.config.target[0], cy - self.config.target[1])

    def _in_hazard(self) -> bool:
        if not self.config.hazards:
            return False
        assert self.world is not None
        points = [self._rod_centre()] + [(x, y) for x, y, _ in self._poses_now[:2]]
        margins = [0.0, self.config.robot_radius, self.config.robot_radius]
        return any(
            math.hypot(px - hx, py - hy) < r + margin
            for hx, hy, r in self.config.hazards
            for (px, py), margin in zip(points, margins, strict=True)
        )

    def _poses(self) -> list[tuple[float, float, float]]:
        return self._poses_now[:2]

    def _observations(self) -> dict[str, np.ndarray]:
        world = self.world
        assert world is not None
        cfg = self.config
        poses = self._poses_now
        tx, ty = cfg.target
        rod_angle = poses[2][2]
        tension = min(world.tension / cfg.tension_limit, TENSION_OBS_CAP)
        time_fraction = min(self._steps / cfg.max_cycles, 1.0)
        distance = self._distance
        cos, sin = math.cos, math.sin
        # Both robots written out (an episode always has both): robot i sees its partner at
        # (px, py) and the target at (gx, gy), both in its own frame.
        (x0, y0, a0), (x1, y1, a1) = poses[0], poses[1]
        (l0, r0), (l1, r1) = world.wheel_speeds
        c0, s0, c1, s1 = cos(a0), sin(a0), cos(a1), sin(a1)
        px0, py0, px1, py1 = x1 - x0, y1 - y0, x0 - x1, y0 - y1
        gx0, gy0, gx1, gy1 = tx - x0, ty - y0, tx - x1, ty - y1
        rod0, rod1 = rod_angle - a0, rod_angle - a1
        # One flat array for both robots; each gets its half.
        obs = np.array(
            [
                x0, y0, c0, s0, l0, r0,
                c0 * px0 + s0 * py0, -s0 * px0 + c0 * py0,
                cos(rod0), sin(rod0), tension,
                c0 * gx0 + s0 * gy0, -s0 * gx0 + c0 * gy0,
                distance, time_fraction,
                x1, y1, c1, s1, l1, r1,
                c1 * px1 + s1 * py1, -s1 * px1 + c1 * py1,
                cos(rod1), sin(rod1), tension,
                c1 * gx1 + s1 * gy1, -s1 * gx1 + c1 * gy1,
                distance, time_fraction,
            ],
            dtype=np.float32,
        )  # fmt: skip
        if cfg.obs_noise > 0:
            for row in (obs[:OBS_DIM], obs[OBS_DIM:]):
                row[:14] += self.np_random.normal(0.0, cfg.obs_noise, 14).astype(np.float32)
        # The ufunc itself: np.clip and the array method cost more than the clip.
        _clip(obs, self._team_obs_low, self._team_obs_high, out=obs)
        first, second = self.agents
        return {first: obs[:OBS_DIM], second: obs[OBS_DIM:]}

    def team_heading(self) -> float:
        """The team's heading: the circular mean of the two robots' headings."""
        assert self.world is not None
        a, b = self._poses_now[0][2], self._poses_now[1][2]
        return math.atan2(math.sin(a) + math.sin(b), math.cos(a) + math.cos(b))

    def state(self) -> np.ndarray:
        """The global state, ``(23,)`` float32 in :data:`STATE_FIELDS` order (the centralised
        critic's input; a decentralised controller never reads it)."""
        world = self.world
        if world is None:
            raise RuntimeError("state() called before reset()")
        cfg = self.config
        values: list[float] = []
        for (x, y, theta), (v_left, v_right) in zip(self._poses(), world.wheel_speeds, strict=True):
            values += [x, y, math.cos(theta), math.sin(theta), v_left, v_right]
        cx, cy = self._rod_centre()
        heading = self.team_heading()
        values += [
            cx,
            cy,
            math.cos(self._poses_now[2][2]),
            math.sin(self._poses_now[2][2]),
            min(world.tension / cfg.tension_limit, TENSION_OBS_CAP),
            cfg.target[0],
            cfg.target[1],
            self._distance,
            math.cos(heading),
            math.sin(heading),
            min(self._steps / cfg.max_cycles, 1.0),
        ]
        state = np.array(values, dtype=np.float32)
        return state.clip(self.state_space.low, self.state_space.high, out=state)

    def _infos(self) -> dict[str, dict[str, Any]]:
        world = self.world
        assert world is not None
        poses = self._poses_now
        return team_infos(
            self.config,
            self._code,
            poses[2][:2],
            poses,
            self._distance,
            self._last_outcome,
            world.tension,
            self._path_length,
            self._steps,
            self._start_index,
            self.agents,
        )

    # --------------------------------------------------------------- rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; nothing is drawn")
            return None
        if self.world is None:
            raise RuntimeError("render() called before reset()")
        if self._renderer is None:
            from aimem_marl.render import Renderer

            self._renderer = Renderer(self.config, self.render_mode, self.metadata["render_fps"])
        return self._renderer.draw(self.world, self._trail)

    def close(self) -> None:
        """Close the renderer and let go of the world (which empties its space as it goes,
        :meth:`RodBearingWorld.release`); the episode ends. ``reset()`` starts a new one."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.world = None
        self.agents = []


def team_infos(
    config: RodBearingConfig,
    code: encoding.AntigenCode,
    centre: tuple[float, float],
    poses: list[tuple[float, float, float]],
    distance: float,
    outcome: dict[str, bool],
    tension: float,
    path_length: float,
    steps: int,
    start: int,
    agents: list[str],
) -> dict[str, dict[str, Any]]:
    """``infos`` of every agent in ``agents``: the keys of :data:`INFO_FIELDS`, in order.

    Flat by design: every value a number, a bool or a fixed-shape int8 array, the same keys
    at reset and at every step, so TorchRL/BenchMARL can store each leaf as a tensor.
    ``poses`` are the robots' ``(x, y, heading)``, ``centre`` the rod's, ``outcome`` the
    step's ``success``/``rod_dropped``/``hazard``.
    """
    tx, ty = config.target
    (x0, y0, a), (x1, y1, b) = poses[0], poses[1]
    wrap, atan2 = encoding.wrap_angle, math.atan2
    quarter, of_quarter = encoding.QUARTER_TURN, encoding.TEAM_STATUS_OF_QUARTER
    heading = atan2(math.sin(a) + math.sin(b), math.cos(a) + math.cos(b))
    # encoding.target_bearing, team_status and target_status, written out: this runs at every
    # step. A bearing is wrapped already, so its status skips target_status's own wrap (the
    # identity on (-pi, pi]).
    bearing = wrap(atan2(ty - centre[1], tx - centre[0]) - heading)
    team = encoding.team_status(heading)
    target = round(bearing / quarter) % 4
    binary, bipolar = code.antigens(team, target)
    # Each robot's own situation, from the true poses (a diagnostic: decentralised
    # controllers compute theirs from their own observation, see controllers.observation):
    # its own heading, and the target seen from the midpoint of the two robots, so that two
    # robots facing the same way share an antigen.
    towards = atan2(ty - (y0 + y1) / 2.0, tx - (x0 + x1) / 2.0)
    # The fields both robots share, then each robot's own, in INFO_FIELDS order (a copy of
    # the shared dict costs half of a whole literal). ``agents`` may be robot_0 alone (the
    # batched env's per-world infos).
    shared = {
        "distance": distance,
        "success": outcome["success"],
        "rod_dropped": outcome["rod_dropped"],
        "hazard": outcome["hazard"],
        "rod_tension": tension,
        "path_length": path_length,
        "step": steps,
        "start": start,
        "heading": heading,
        "bearing": bearing,
        "team_status": team,
        "target_status": target,
        "antigen_binary": binary,
        "antigen_bipolar": bipolar,
    }
    infos = {}
    for agent, theta in zip(agents, (a, b), strict=False):
        robot_heading = wrap(theta)
        robot_bearing = wrap(towards - theta)
        r_team = of_quarter[round(robot_heading / quarter) % 4]
        r_target = round(robot_bearing / quarter) % 4
        r_binary, r_bipolar = code.antigens(r_team, r_target)
        infos[agent] = {
            **shared,
            "robot_heading": robot_heading,
            "robot_bearing": robot_bearing,
            "robot_team_status": r_team,
            "robot_target_status": r_target,
            "robot_antigen_binary": r_binary,
            "robot_antigen_bipolar": r_bipolar,
        }
    return infos


def _point_box_distance(x: float, y: float, box: tuple[float, float, float, float]) -> float:
    """Distance from a point to an axis-aligned box ``(x0, y0, x1, y1)`` (0 inside it)."""
    x0, y0, x1, y1 = box
    return math.hypot(max(x0 - x, 0.0, x - x1), max(y0 - y, 0.0, y - y1))


def _segment_crosses_box(
    a: tuple[float, float], b: tuple[float, float], box: tuple[float, float, float, float]
) -> bool:
    """Whether segment ``a``-``b`` meets the axis-aligned box (Liang-Barsky clipping)."""
    x0, y0, x1, y1 = box
    dx, dy = b[0] - a[0], b[1] - a[1]
    low, high = 0.0, 1.0
    for p, q in ((-dx, a[0] - x0), (dx, x1 - a[0]), (-dy, a[1] - y0), (dy, y1 - a[1])):
        if p == 0.0:
            if q < 0.0:
                return False
            continue
        t = q / p
        if p < 0.0:
            low = max(low, t)
        else:
            high = min(high, t)
        if low > high:
            return False
    return True


# The keys reset's ``options`` may hold (one of them at most).
RESET_OPTIONS: tuple[str, ...] = ("start", "pose")


def check_reset_options(options: Any) -> dict[str, Any]:
    """``options`` of a reset as a dict, ``{}`` for ``None``. Not a dict, or both of
    :data:`RESET_OPTIONS`, raises ValueError; another key is ignored with a warning naming
    it (PettingZoo's API test resets with ``options={"options": 1}`` and expects it to
    pass, so such keys cannot be refused; the warning shows a misspelt ``start``)."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(
            f"options: expected a dict with 'start' or 'pose', got {type(options).__name__}"
        )
    unknown = [key for key in options if key not in RESET_OPTIONS]
    if unknown:
        warnings.warn(
            f"options: key {unknown[0]!r} ignored; the env reads 'start' and 'pose'",
            UserWarning,
            stacklevel=3,
        )
    if all(key in options for key in RESET_OPTIONS):
        raise ValueError("options: 'start' and 'pose' both given; expected one of them")
    return {key: options[key] for key in RESET_OPTIONS if key in options}


def _as_discrete(agent: str, action: Any) -> int:
    if isinstance(action, bool) or not isinstance(action, int | np.integer):
        if (
            isinstance(action, np.ndarray)
            and action.shape == ()
            and np.issubdtype(action.dtype, np.integer)
        ):
            action = int(action)
        else:
            raise ValueError(
                f"actions[{agent!r}]: expected an integer behaviour 0..3, got {action!r}"
            )
    if not 0 <= int(action) < N_BEHAVIOURS:
        raise ValueError(f"actions[{agent!r}]: expected a behaviour in 0..3, got {action!r}")
    return int(action)


def parallel_env(render_mode: str | None = None, **kwargs: Any) -> RodBearingEnv:
    """The native PettingZoo parallel environment (see :class:`RodBearingEnv`)."""
    return RodBearingEnv(render_mode=render_mode, **kwargs)


class _CheckedAEC(parallel_to_aec_wrapper):
    """PettingZoo's AEC view of the parallel env, checking each agent's action at its own
    turn: the parallel env sees the actions only when the last agent has acted, so an
    action outside its space would otherwise raise at the other agent's turn, and again at
    every turn after it. A refused action is not kept; the agent is still to act."""

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if action is not None and not (self.terminations[agent] or self.truncations[agent]):
            self.env.wheel_speeds_of(agent, action)
        super().step(action)


def raw_env(render_mode: str | None = None, **kwargs: Any):
    """The AEC environment (PettingZoo's ``parallel_to_aec`` conversion, each agent's action
    checked at its turn), without wrappers."""
    return _CheckedAEC(parallel_env(render_mode=render_mode, **kwargs))


def env(render_mode: str | None = None, **kwargs: Any):
    """The AEC environment with PettingZoo's usual wrappers (order enforcing)."""
    aec = raw_env(render_mode=render_mode, **kwargs)
    return wrappers.OrderEnforcingWrapper(aec)
