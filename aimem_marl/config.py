"""Configuration of the rod-bearing world: one frozen, validated dataclass.

The paper leaves the geometry undefined (NOTES.md §1); every number below is ours, chosen so
that the paper's four behaviours (Table I) can carry the rod to the target from each of the
paper's four cardinal starts in a few dozen control steps. Units: metres, seconds, radians,
kilograms, newtons.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from aimem_marl.kinematics import wheel_speeds_from_arc

START_CHOICES: tuple[str, ...] = ("N", "E", "S", "W", "cardinal", "random")
ACTION_TYPES: tuple[str, ...] = ("discrete", "continuous")
# Half-thickness (segment radius) of the arena walls and of the rod, metres (physics.py).
WALL_RADIUS = 0.05
ROD_RADIUS = 0.02
# pymunk detects contacts at the end of each substep only: a body that moves further in one
# substep than this share of (its own radius + the half-thickness of what it hits) could come
# out on the far side (tunnelling). Half leaves room for the solver's push-out.
TUNNEL_SAFETY = 0.5
# More physics substeps per control step than this only cost time (10 is the default).
MAX_SUBSTEPS = 1000
# The least mass (kg) and moment of inertia (kg m^2) a body may have: far below any robot,
# far above where the physics' inverse masses overflow (near 1e-154).
MIN_INERTIA = 1e-150
# The most: far above any robot, far below where products of two masses overflow (a robot
# of 1e160 kg turned the heading NaN).
MAX_INERTIA = 1e150


def _require(condition: bool, name: str, expected: str, value: Any) -> None:
    if not condition:
        raise ValueError(f"RodBearingConfig.{name}: expected {expected}, got {value!r}")


def _finite(value: Any) -> bool:
    """A real number that a float holds (an int too large for one is not)."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _circles(value: Any) -> bool:
    return isinstance(value, tuple) and all(
        isinstance(c, tuple) and len(c) == 3 and all(_finite(v) for v in c) and c[2] > 0
        for c in value
    )


def _boxes(value: Any) -> bool:
    return isinstance(value, tuple) and all(
        isinstance(b, tuple)
        and len(b) == 4
        and all(_finite(v) for v in b)
        and b[2] > 0
        and b[3] > 0
        for b in value
    )


@dataclass(frozen=True)
class RodBearingConfig:
    """Everything that defines one rod-bearing world.

    Geometry: a square arena of side ``arena_size`` centred on the origin; the target is a
    disc of radius ``target_radius`` (the paper's ``R_r``) at ``target``; ``hazards`` are discs
    ``(x, y, radius)`` whose entry ends the episode as a failure; ``obstacles`` are static
    axis-aligned boxes ``(x_centre, y_centre, width, height)``.

    Robots: differential drive with wheel base ``wheel_base`` (the paper's ``l``), a disc body
    of radius ``robot_radius`` and mass ``robot_mass``; wheel speeds are limited to
    ``max_wheel_speed``. ``traction_force`` is the most force the wheels' grip can exert (the
    tank idiom's pivot ``max_force``), ``turn_torque`` the most torque.

    Rod: length ``rod_length`` between the two pivot joints on the robots' centres, mass
    ``rod_mass``. When the force in either joint stays above ``tension_limit`` for longer than
    ``grip_time`` seconds the rod is pulled out of the robots' grips: it is dropped. A brief
    disagreement between the robots (one control step) makes the wheels slip; a sustained one
    drops the rod.

    Behaviours (discrete actions, the paper's Table I): A3/A4 drive at ``drive_speed``; A1/A2
    rotate in place by ``turn_angle`` over one control step.

    Time: each control step lasts ``control_dt`` seconds, split into ``substeps`` physics steps
    (at most :data:`MAX_SUBSTEPS`, and enough that no body can tunnel through a wall or an
    obstacle in one: :meth:`_check_tunnelling`); episodes are truncated after ``max_cycles``
    control steps.

    Start (``start``): ``"N"``, ``"E"``, ``"S"``, ``"W"`` place the rod's centre
    ``start_distance`` from the target on that side of it, the team heading a quarter turn
    counter-clockwise from that direction (N start: heading W), so the target lies to the
    team's left and the team must turn before it can drive in; ``"cardinal"`` draws one of the
    four per reset; ``"random"`` draws a uniform position in the square of half-side
    ``arena_size/2 - (rod_length/2 + robot_radius + 0.1)`` about the arena's centre, at least
    ``start_distance`` from the target and clear of hazards and obstacles (drawn again until
    it is), and a uniform heading.

    Reward (shared by both robots): ``progress_reward * (D_prev - D)`` each step, plus
    ``success_reward`` on success, minus ``drop_penalty`` for a dropped rod, ``hazard_penalty``
    for a hazard entry, ``step_penalty`` every step.
    """

    arena_size: float = 6.0
    wheel_base: float = 0.3
    robot_radius: float = 0.15
    robot_mass: float = 1.0
    max_wheel_speed: float = 0.5
    drive_speed: float = 0.4
    turn_angle: float = math.radians(20.0)
    rod_length: float = 0.8
    rod_mass: float = 0.5
    traction_force: float = 30.0
    turn_torque: float = 20.0
    tension_limit: float = 20.0
    grip_time: float = 0.4
    target: tuple[float, float] = (0.0, 0.0)
    target_radius: float = 0.35
    hazards: tuple[tuple[float, float, float], ...] = ()
    obstacles: tuple[tuple[float, float, float, float], ...] = ()
    control_dt: float = 0.25
    substeps: int = 10
    max_cycles: int = 300
    start: str = "cardinal"
    start_distance: float = 2.2
    action_type: str = "discrete"
    obs_noise: float = 0.0
    progress_reward: float = 1.0
    success_reward: float = 10.0
    drop_penalty: float = 10.0
    hazard_penalty: float = 10.0
    step_penalty: float = 0.01

    def __post_init__(self) -> None:
        # numpy's scalars become the plain numbers they hold (np.int64(5) is 5; np.float32(0.4)
        # is the float it holds, 0.4000000059604645), so they pass the checks below.
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.integer):
                object.__setattr__(self, f.name, int(value))
            elif isinstance(value, np.floating):
                object.__setattr__(self, f.name, float(value))
        positive = (
            "arena_size",
            "wheel_base",
            "robot_radius",
            "robot_mass",
            "max_wheel_speed",
            "drive_speed",
            "turn_angle",
            "rod_length",
            "rod_mass",
            "traction_force",
            "turn_torque",
            "tension_limit",
            "grip_time",
            "target_radius",
            "control_dt",
            "start_distance",
        )
        for name in positive:
            value = getattr(self, name)
            _require(_finite(value) and value > 0, name, "a finite number > 0", value)
        non_negative = (
            "obs_noise",
            "progress_reward",
            "success_reward",
            "drop_penalty",
            "hazard_penalty",
            "step_penalty",
        )
        for name in non_negative:
            value = getattr(self, name)
            _require(_finite(value) and value >= 0, name, "a finite number >= 0", value)
        for name in ("substeps", "max_cycles"):
            value = getattr(self, name)
            _require(
                isinstance(value, int) and not isinstance(value, bool) and value >= 1,
                name,
                "an integer >= 1",
                value,
            )
        _require(
            self.substeps <= MAX_SUBSTEPS,
            "substeps",
            f"an integer <= {MAX_SUBSTEPS}",
            self.substeps,
        )
        _require(self.start in START_CHOICES, "start", f"one of {START_CHOICES}", self.start)
        _require(
            self.action_type in ACTION_TYPES,
            "action_type",
            f"one of {ACTION_TYPES}",
            self.action_type,
        )
        _require(
            self.drive_speed <= self.max_wheel_speed,
            "drive_speed",
            f"<= max_wheel_speed ({self.max_wheel_speed})",
            self.drive_speed,
        )
        # Table I's turn in place: eqs. (1)-(2) at R = 0 (aimem_marl.behaviours).
        _, turn_wheel_speed = wheel_speeds_from_arc(
            self.turn_angle / self.control_dt, 0.0, self.wheel_base
        )
        _require(
            turn_wheel_speed <= self.max_wheel_speed,
            "turn_angle",
            f"a turn whose wheel speed turn_angle/control_dt*wheel_base/2 <= max_wheel_speed "
            f"({self.max_wheel_speed}); it needs {turn_wheel_speed:.3f}",
            self.turn_angle,
        )
        # Chipmunk's solver works with masses, moments, their inverses and their products,
        # which overflow to inf (then NaN) for bodies far lighter than MIN_INERTIA or far
        # heavier than MAX_INERTIA.
        for name, inertia, what in (
            ("robot_mass", self.robot_mass, "robot_mass"),
            ("rod_mass", self.rod_mass, "rod_mass"),
            (
                "robot_radius",
                self.robot_mass * self.robot_radius * self.robot_radius / 2,
                "the robot's moment robot_mass * robot_radius**2 / 2",
            ),
            (
                "rod_length",
                self.rod_mass * self.rod_length * self.rod_length / 12,
                "the rod's moment rod_mass * rod_length**2 / 12",
            ),
        ):
            _require(
                MIN_INERTIA <= inertia <= MAX_INERTIA,
                name,
                f"a value that keeps {what} within [{MIN_INERTIA:g}, {MAX_INERTIA:g}] (it "
                f"gives {inertia:.3g})",
                getattr(self, name),
            )
        _require(
            self.robot_radius * 2 < self.rod_length,
            "rod_length",
            f"> 2 * robot_radius ({2 * self.robot_radius})",
            self.rod_length,
        )
        half = self.arena_size / 2.0
        _require(
            isinstance(self.target, tuple)
            and len(self.target) == 2
            and all(_finite(v) and abs(v) < half for v in self.target),
            "target",
            f"a tuple (x, y) inside the arena (|x|, |y| < {half})",
            self.target,
        )
        reach = self.start_distance + self.rod_length / 2 + self.robot_radius
        _require(
            max(abs(self.target[0]), abs(self.target[1])) + reach < half - WALL_RADIUS,
            "start_distance",
            f"a value that keeps the cardinal starts inside the arena's walls "
            f"(max |target| + start_distance + rod_length/2 + robot_radius < "
            f"arena_size/2 - {WALL_RADIUS})",
            self.start_distance,
        )
        _require(
            _circles(self.hazards), "hazards", "a tuple of (x, y, radius>0) tuples", self.hazards
        )
        _require(
            _boxes(self.obstacles),
            "obstacles",
            "a tuple of (x, y, width>0, height>0) tuples",
            self.obstacles,
        )
        self._check_tunnelling()

    def _check_tunnelling(self) -> None:
        """Rule out a physics step long enough for a body to pass through a wall or obstacle.

        A robot's centre moves at most ``max_wheel_speed`` (its speed ``v = (V_l + V_r) / 2``,
        from eqs. 1-2), so at most ``max_wheel_speed * control_dt / substeps`` per substep.
        That must stay within :data:`TUNNEL_SAFETY` of the robot's radius plus the wall's
        half-thickness, and of the rod's radius plus half the thinnest obstacle's side (the
        rod sweeps between the robots, which hold its ends, so the walls stop it whenever
        they stop the robots).
        """
        step = self.max_wheel_speed * self.substep_dt
        limits = [
            (
                self.robot_radius + WALL_RADIUS,
                f"(robot_radius + wall thickness) = ({self.robot_radius} + {WALL_RADIUS})",
            )
        ]
        if self.obstacles:
            thinnest = min(min(w, h) for _, _, w, h in self.obstacles) / 2.0
            limits.append(
                (
                    ROD_RADIUS + thinnest,
                    f"(rod radius + half the thinnest obstacle) = ({ROD_RADIUS} + {thinnest:g})",
                )
            )
        for size, what in limits:
            allowed = TUNNEL_SAFETY * size
            if step > allowed:
                ratio = self.max_wheel_speed * self.control_dt / allowed
                needed = math.ceil(ratio) if math.isfinite(ratio) else "a count past any float"
                _require(
                    False,
                    "substeps",
                    f"a physics step that cannot tunnel: a robot moves up to max_wheel_speed * "
                    f"control_dt / substeps = {step:.4g} m per substep, more than "
                    f"{TUNNEL_SAFETY} x {what} = {allowed:.4g} m; use substeps >= {needed} "
                    f"(or a shorter control_dt, a lower max_wheel_speed)",
                    self.substeps,
                )

    @property
    def substep_dt(self) -> float:
        """Physics step length, ``control_dt / substeps``."""
        return self.control_dt / self.substeps

    def to_dict(self) -> dict[str, Any]:
        """A copy as a dict of plain values (its tuples stay tuples; JSON writes them as lists)."""
        return asdict(self)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> RodBearingConfig:
        """Build from keyword arguments; an unknown one raises ValueError naming it; lists become
        tuples."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ValueError(
                f"RodBearingConfig: unknown argument(s) {unknown}; known: {sorted(known)}"
            )
        converted: dict[str, Any] = {}
        for key, value in kwargs.items():
            if key == "target" and isinstance(value, list):
                value = tuple(value)
            if key in ("hazards", "obstacles") and isinstance(value, list | tuple):
                value = tuple(tuple(v) if isinstance(v, list | tuple) else v for v in value)
            converted[key] = value
        return cls(**converted)
