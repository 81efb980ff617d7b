"""The pymunk world of the rod-bearing problem: two differential-drive robots and a rod.

Building the world (:meth:`RodBearingWorld.__init__`), placing the team
(:meth:`RodBearingWorld.place_team`) and driving it (:meth:`RodBearingWorld.drive`) live
here; observing and scoring live in :mod:`aimem_marl.rod_bearing`.

Driving follows pymunk's top-down "tank" idiom: each robot is a dynamic disc joined to a
kinematic *control body* by a ``PivotJoint`` (``max_bias = 0``, ``max_force`` = traction)
and a ``GearJoint`` (``max_bias = 0``, ``max_force`` = turn torque). The joints pull the
robot's velocity towards the control body's, up to what the wheels' grip allows; the rest
is slip. The control body realises the paper's kinematics exactly: for wheel speeds
``(V_l, V_r)`` it sits on the instantaneous centre of curvature (eq. 5) and rotates at
``omega`` (eq. 4), with the pivot anchored where the robot's axle midpoint is, so the anchor
traces the arc of eq. (6); for straight motion (eq. 3's ``R`` infinite) it translates at
``v`` along the heading. This is set once per control step; pymunk's substeps then run with
no Python in between.

The rod is a dynamic segment held at its two ends by pivot joints on the robots' centres, so
a robot can turn in place under it. When the robots' motions disagree, the joints carry the
conflict: the rod swings, the wheels slip, and when either joint's force stays above the
tension limit for longer than ``grip_time`` the rod is dropped.

:class:`WorldBatch` holds many such worlds in a few shared spaces for the batched env
(:mod:`aimem_marl.vector`). Both step through chipmunk's ``cpSpaceStep`` (and set bodies and
joints through chipmunk's own setters on the hot paths): pymunk's ``Space.step`` wrapper
handles collision callbacks and objects added during a step, which these worlds never use,
and costs as much again as the physics of one world.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import pymunk
import pymunk.batch
from pymunk._chipmunk_cffi import ffi as _ffi
from pymunk._chipmunk_cffi import lib as _lib

from aimem_marl import kinematics, libm
from aimem_marl.config import ROD_RADIUS, WALL_RADIUS, RodBearingConfig

# A rise of the team's distance D below this (metres) is physics jitter, not a step away
# from the target: a turn in place moves the rod's centre by ~1e-4 m.
DISTANCE_JITTER = 1e-3
# Robots and rod share a group: they never collide with each other, only with the world.
_TEAM_GROUP = 1
# Below this |omega| a wheel command is driven as a straight line (eq. 3's R -> infinity).
_STRAIGHT_OMEGA = 1e-9
# The most wheel-speed pairs a world keeps the arc of (RodBearingWorld._arc).
_ARCS_KEPT = 64


def rod_ends(x: float, y: float, heading: float, rod_length: float) -> list[tuple[float, float]]:
    """Where the robots stand for a team placed at ``(x, y)`` facing ``heading``.

    ``robot_0`` holds the rod's end on the team's left, ``robot_1`` on its right.
    """
    half = rod_length / 2.0
    left = heading + math.pi / 2.0
    return [
        (x + half * math.cos(left), y + half * math.sin(left)),
        (x - half * math.cos(left), y - half * math.sin(left)),
    ]


class RodBearingWorld:
    """A pymunk space holding the arena, obstacles, two robots and the rod.

    Rebuilt from scratch for every episode: rebuilding in the same order is bit-identical,
    while ``Space.copy()`` is not an exact snapshot (NOTES.md §3).

    ``space``, ``offset`` and ``category`` build the world inside a shared space instead
    (:class:`WorldBatch`): every coordinate shifted by ``offset``, and with ``category``
    (a one-bit mask) its shapes colliding only with shapes of the same category.
    """

    def __init__(
        self,
        config: RodBearingConfig,
        space: pymunk.Space | None = None,
        offset: tuple[float, float] = (0.0, 0.0),
        category: int | None = None,
    ) -> None:
        self.config = config
        # A world with a space of its own empties it when released or deleted.
        self._owns_space = space is None
        if space is None:
            space = new_space()
        self.space = space
        self.offset = offset
        # Only a world at the origin takes poses handed to it in its own frame (_command).
        self._at_origin = tuple(offset) == (0.0, 0.0)
        if category is None:
            self._static_filter = pymunk.ShapeFilter()
            self._team_filter = pymunk.ShapeFilter(group=_TEAM_GROUP)
        else:
            self._static_filter = pymunk.ShapeFilter(categories=category, mask=category)
            self._team_filter = pymunk.ShapeFilter(
                group=_TEAM_GROUP, categories=category, mask=category
            )
        self._build_walls()
        self._build_obstacles()
        self.robots: list[pymunk.Body] = []
        self.controls: list[pymunk.Body] = []
        self.drive_pivots: list[pymunk.PivotJoint] = []
        self.drive_gears: list[pymunk.GearJoint] = []
        for _ in range(2):
            self._build_robot()
        self.rod = self._build_rod()
        self.rod_joints: list[pymunk.PivotJoint] = []
        self.rod_attached = False
        self.wheel_speeds: list[tuple[float, float]] = [(0.0, 0.0), (0.0, 0.0)]
        self.tension = 0.0
        self.overload_time = 0.0
        # Chipmunk's handles and the settings that :meth:`drive` reads at every control step,
        # looked up once (the bodies and drive joints live as long as the world).
        self._space_handle = space._space
        self._robot_handles = [body._body for body in self.robots]
        self._control_handles = [body._body for body in self.controls]
        self._pivot_handles = [pivot._constraint for pivot in self.drive_pivots]
        self._pose_handles = [body._body for body in (*self.robots, self.rod)]
        # Per robot: its body's, its control body's and its drive pivot's handles.
        self._drive_handles = tuple(
            zip(self._robot_handles, self._control_handles, self._pivot_handles, strict=True)
        )
        self._substep_dt = config.substep_dt
        self._arcs: dict[tuple[float, float], tuple[float, bool, float, float]] = {}
        # The attached rod joints' handles (set by place_team, emptied by drop_rod).
        self._rod_handles: tuple[Any, ...] = ()

    def release(self) -> None:
        """Take every joint, shape and body out of the world's own space (idempotent).

        pymunk frees a space by walking the objects it still holds, and the cyclic garbage
        collector, running in the middle of that walk, can free one of them first: a
        segfault in ``spacefree`` (seen on env resets). An emptied space leaves nothing to
        walk; each object is then freed on its own. Called when the world is deleted (an
        env lets go of its world on reset and on close). A world in a shared space is
        released with its :class:`WorldBatch`: here, nothing.
        """
        if self._owns_space:
            release_space(self.space)

    def __del__(self) -> None:
        try:
            self.release()
        except Exception:  # noqa: BLE001 - interpreter shutdown: pymunk may be gone
            pass

    # ----------------------------------------------------------------- building
    def _build_walls(self) -> None:
        half = self.config.arena_size / 2.0
        ox, oy = self.offset
        corners = [
            (ox - half, oy - half),
            (ox + half, oy - half),
            (ox + half, oy + half),
            (ox - half, oy + half),
        ]
        static = self.space.static_body
        for i in range(4):
            wall = pymunk.Segment(static, corners[i], corners[(i + 1) % 4], WALL_RADIUS)
            wall.friction = 0.5
            wall.elasticity = 0.0
            wall.filter = self._static_filter
            self.space.add(wall)

    def _build_obstacles(self) -> None:
        static = self.space.static_body
        ox, oy = self.offset
        for x, y, width, height in self.config.obstacles:
            w, h = width / 2.0, height / 2.0
            x, y = ox + x, oy + y
            box = pymunk.Poly(
                static, [(x - w, y - h), (x + w, y - h), (x + w, y + h), (x - w, y + h)]
            )
            box.friction = 0.5
            box.filter = self._static_filter
            self.space.add(box)

    def _build_robot(self) -> None:
        cfg = self.config
        moment = pymunk.moment_for_circle(cfg.robot_mass, 0.0, cfg.robot_radius)
        body = pymunk.Body(cfg.robot_mass, moment)
        body.position = self.offset
        shape = pymunk.Circle(body, cfg.robot_radius)
        shape.friction = 0.5
        shape.filter = self._team_filter
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        control.position = self.offset
        pivot, gear = self._drive_joints(control, body)
        self.space.add(body, shape, control, pivot, gear)
        self.robots.append(body)
        self.controls.append(control)
        self.drive_pivots.append(pivot)
        self.drive_gears.append(gear)

    def _drive_joints(
        self, control: pymunk.Body, body: pymunk.Body
    ) -> tuple[pymunk.PivotJoint, pymunk.GearJoint]:
        cfg = self.config
        pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0
        pivot.max_force = cfg.traction_force
        gear = pymunk.GearJoint(control, body, 0.0, 1.0)
        gear.error_bias = 0.0
        gear.max_bias = 0.0
        gear.max_force = cfg.turn_torque
        return pivot, gear

    def _build_rod(self) -> pymunk.Body:
        cfg = self.config
        half = cfg.rod_length / 2.0
        moment = pymunk.moment_for_segment(cfg.rod_mass, (-half, 0.0), (half, 0.0), ROD_RADIUS)
        rod = pymunk.Body(cfg.rod_mass, moment)
        rod.position = self.offset
        shape = pymunk.Segment(rod, (-half, 0.0), (half, 0.0), ROD_RADIUS)
        shape.friction = 0.3
        shape.filter = self._team_filter
        self.space.add(rod, shape)
        return rod

    def _new_rod_joints(self) -> list[pymunk.PivotJoint]:
        half = self.config.rod_length / 2.0
        # The rod's local +x end is on robot_0, its -x end on robot_1.
        return [
            pymunk.PivotJoint(self.rod, self.robots[0], (half, 0.0), (0.0, 0.0)),
            pymunk.PivotJoint(self.rod, self.robots[1], (-half, 0.0), (0.0, 0.0)),
        ]

    def constraints(self) -> list[pymunk.Constraint]:
        """The world's joints in the space's solving order (the order a fresh world adds them)."""
        drive = [j for pair in zip(self.drive_pivots, self.drive_gears, strict=True) for j in pair]
        return drive + self.rod_joints

    # ------------------------------------------------------------------ placing
    def _set_pose(self, x: float, y: float, heading: float) -> None:
        """Move the team to ``(x, y, heading)`` (local coordinates), at rest; joints untouched."""
        ox, oy = self.offset
        x, y = ox + x, oy + y
        left = heading + math.pi / 2.0
        ends = rod_ends(x, y, heading, self.config.rod_length)
        # pymunk's setters, called through chipmunk directly (a reset of every world per
        # episode in the batched env).
        placements = [
            (self.robots[0], ends[0], heading),
            (self.controls[0], ends[0], heading),
            (self.robots[1], ends[1], heading),
            (self.controls[1], ends[1], heading),
            (self.rod, (x, y), left),
        ]
        for body, position, angle in placements:
            handle = body._body
            _lib.cpBodySetPosition(handle, position)
            _lib.cpBodySetAngle(handle, angle)
            _lib.cpBodySetVelocity(handle, (0.0, 0.0))
            _lib.cpBodySetAngularVelocity(handle, 0.0)
        self.rod_attached = True
        self.wheel_speeds = [(0.0, 0.0), (0.0, 0.0)]
        self.tension = 0.0
        self.overload_time = 0.0

    def place_team(self, x: float, y: float, heading: float) -> None:
        """Put the rod's centre at ``(x, y)``, both robots facing ``heading``, side by side.

        ``robot_0`` holds the rod's end on the team's left, ``robot_1`` on its right; the rod
        lies across the heading. Velocities are zero and the rod is attached.
        """
        self._set_pose(x, y, heading)
        if self.rod_joints:
            self.space.remove(*self.rod_joints)
        self.rod_joints = self._new_rod_joints()
        self.space.add(*self.rod_joints)
        self._rod_handles = tuple(joint._constraint for joint in self.rod_joints)

    def drop_rod(self) -> None:
        """Detach the rod from both robots (it stays in the world, free)."""
        if self.rod_attached:
            self.space.remove(*self.rod_joints)
            self.rod_joints = []
            self._rod_handles = ()
            self.rod_attached = False

    # ------------------------------------------------------------------ driving
    def poses(self) -> list[tuple[float, float, float]]:
        """``(x, y, angle)`` of ``robot_0``, ``robot_1`` and the rod, in the world's own frame."""
        ox, oy = self.offset
        get_position, get_angle = _lib.cpBodyGetPosition, _lib.cpBodyGetAngle
        first, second, rod = self._pose_handles
        a, b, c = get_position(first), get_position(second), get_position(rod)
        return [
            (a.x - ox, a.y - oy, get_angle(first)),
            (b.x - ox, b.y - oy, get_angle(second)),
            (c.x - ox, c.y - oy, get_angle(rod)),
        ]

    def _arc(self, speeds: tuple[float, float]) -> tuple[float, bool, float, float]:
        """``(omega, straight, speed, radius)`` of wheel speeds ``(V_l, V_r)``: eqs. (3)–(4).

        Kept per pair (a discrete policy has a few), up to :data:`_ARCS_KEPT` pairs; a pair of
        zeros is never kept, as ``0.0 == -0.0`` would make the two signs share a result.
        """
        arc = self._arcs.get(speeds)
        if arc is None:
            v_left, v_right = speeds
            wheel_base = self.config.wheel_base
            omega = kinematics.angular_velocity(v_left, v_right, wheel_base)
            straight = abs(omega) < _STRAIGHT_OMEGA
            speed = kinematics.linear_velocity(v_left, v_right)
            radius = math.inf if straight else kinematics.icc_radius(v_left, v_right, wheel_base)
            arc = (omega, straight, speed, radius)
            if len(self._arcs) < _ARCS_KEPT and (v_left != 0.0 or v_right != 0.0):
                self._arcs[speeds] = arc
        return arc

    def _command(
        self,
        wheel_speeds: list[tuple[float, float]],
        poses: list[tuple[float, float, float]] | None = None,
    ) -> None:
        """Set each robot's control body to realise its wheel speeds over the next control step.

        Through chipmunk's setters directly (what pymunk's properties call, without their
        Python-level checks): this runs for both robots at every control step. ``poses``:
        the robots' poses as :meth:`poses` gave them, the bodies not moved since (the env
        hands over those it read after the last step); read from chipmunk where not given
        and in a world at another offset than ``(0, 0)`` (whose poses are in its own frame).
        """
        set_position, set_velocity = _lib.cpBodySetPosition, _lib.cpBodySetVelocity
        cos, sin = math.cos, math.sin
        if poses is None or not self._at_origin:
            get_position, get_angle = _lib.cpBodyGetPosition, _lib.cpBodyGetAngle
            poses = []
            for body, _, _ in self._drive_handles:
                p = get_position(body)
                poses.append((p.x, p.y, get_angle(body)))
        # poses may go on with the rod's (poses() gives it third): the robots' come first.
        for speeds, (x, y, theta), (_, control, pivot) in zip(
            wheel_speeds, poses, self._drive_handles, strict=False
        ):
            omega, straight, speed, radius = self._arc(speeds)
            if straight:
                set_position(control, (x, y))
                set_velocity(control, (speed * cos(theta), speed * sin(theta)))
                _lib.cpPivotJointSetAnchorA(pivot, (0.0, 0.0))
            else:
                icc_x, icc_y = kinematics.icc_of(x, y, sin(theta), cos(theta), radius)
                set_position(control, (icc_x, icc_y))
                set_velocity(control, (0.0, 0.0))
                # Control body angle 0 at the start of the step: the anchor is in world axes.
                _lib.cpBodySetAngle(control, 0.0)
                _lib.cpPivotJointSetAnchorA(pivot, (x - icc_x, y - icc_y))
            _lib.cpBodySetAngularVelocity(control, omega)
        self.wheel_speeds = list(wheel_speeds)

    def drive(
        self,
        wheel_speeds: list[tuple[float, float]],
        poses: list[tuple[float, float, float]] | None = None,
    ) -> bool:
        """Run one control step with the given ``(V_l, V_r)`` per robot; True if the rod dropped.

        The rod's tension is the larger of its two joints' forces (``impulse / dt``, NOTES.md
        §3); :attr:`tension` holds its peak over the step's substeps. The grips hold a force
        above ``tension_limit`` for at most ``grip_time`` seconds in a row (:attr:`overload_time`
        counts it, across control steps): a brief disagreement between the robots makes the
        wheels slip, a sustained one pulls the rod out of their grips and it is dropped.
        ``poses``: see :meth:`_command`.
        """
        self._command(wheel_speeds, poses)
        cfg = self.config
        dt = self._substep_dt
        substeps = cfg.substeps
        step, handle = _lib.cpSpaceStep, self._space_handle
        if not self.rod_attached:
            for _ in range(substeps):
                step(handle, dt)
            self.tension = 0.0
            return False
        # The joints' impulses read straight from chipmunk: the property costs 3x as much.
        impulse = _lib.cpConstraintGetImpulse
        joint_a, joint_b = self._rod_handles
        limit, grip_time = cfg.tension_limit, cfg.grip_time
        peak = 0.0
        overload = self.overload_time
        dropped = False
        done = substeps
        for substep in range(1, substeps + 1):
            step(handle, dt)
            a = impulse(joint_a)
            b = impulse(joint_b)
            # max(a, b), without the call.
            force = (b if b > a else a) / dt
            if force > peak:
                peak = force
            if force > limit:
                overload += dt
                if overload > grip_time:
                    dropped = True
                    done = substep
                    break
            else:
                overload = 0.0
        self.tension = peak
        self.overload_time = overload
        if dropped:
            # The rest of the control step runs with the rod free.
            self.drop_rod()
            for _ in range(substeps - done):
                step(handle, dt)
        return dropped


def release_space(space: pymunk.Space) -> None:
    """Remove every joint, shape and body from ``space``: see :meth:`RodBearingWorld.release`."""
    space.remove(*space.constraints)
    space.remove(*space.shapes)
    space.remove(*space.bodies)


def new_space() -> pymunk.Space:
    """An empty space with the rod-bearing problem's settings (no gravity, 20 iterations)."""
    space = pymunk.Space(threaded=False)
    space.gravity = (0.0, 0.0)
    space.iterations = 20
    return space


# Byte offsets of the accumulated impulse ``jAcc`` in chipmunk 7's ``cpPivotJoint`` (a cpVect)
# and ``cpGearJoint`` (a cpFloat), and of the pivot's ``anchorA`` (a cpVect), after the 104-byte
# ``cpConstraint`` header, on 64-bit platforms; joint_memory_layout checks them before use.
_PIVOT_JACC = 200
_GEAR_JACC = 144
_PIVOT_ANCHOR_A = 104
# Where a constraint's bodies and user data sit in that header.
_HEADER_A, _HEADER_B, _HEADER_USER_DATA = 16, 24, 96


class JointLayout(NamedTuple):
    """Byte offsets of the joint fields :class:`WorldBatch` reads and writes in chipmunk's
    memory (see :func:`joint_memory_layout`)."""

    pivot_jacc: int
    gear_jacc: int
    pivot_anchor_a: int


class _JointIndex(NamedTuple):
    """Float64 indices into a memory view (see _joint_view) of each world's joint fields."""

    # (N, 2 joints, 2 components): the rod joints' jAcc.
    rods: np.ndarray
    # (N, 10): every joint's jAcc, drive pivots (2 each), gears (1 each) and rod joints.
    impulses: np.ndarray
    # (N, 2 robots, 2 components): the drive pivots' anchorA.
    anchors: np.ndarray


def _address(handle: Any) -> int:
    return int(_ffi.cast("uintptr_t", handle))


def _floats_at(address: int, count: int) -> np.ndarray:
    """``count`` float64 of chipmunk's memory from ``address`` on, as a writable numpy view."""
    return np.frombuffer(_ffi.buffer(_ffi.cast("char *", address), 8 * count), dtype=np.float64)


@functools.cache
def joint_memory_layout() -> JointLayout | None:
    """Where chipmunk keeps the joint fields that :class:`WorldBatch` reads and writes with
    numpy, else ``None`` (WorldBatch then keeps to chipmunk's API).

    Checked on a probe scene against chipmunk's getters: the header's bodies and user data
    and the pivot's anchor, then ``cpConstraintGetImpulse`` against the impulse computed from
    the memory read, for the probe's own impulses (read only) and, once those agree, for 256
    values written there (bit for bit: a chipmunk built to fuse its ``x*x + y*y`` would fail
    it), and an anchor written there against ``cpPivotJointGetAnchorA``.
    """
    if _ffi.sizeof("void *") != 8:
        return None
    space = new_space()
    a, b = pymunk.Body(1.0, 1.0), pymunk.Body(2.0, 3.0)
    b.position, b.velocity, b.angular_velocity = (1.0, 0.0), (0.3, 1.7), 2.0
    control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
    control.angular_velocity = 0.7
    pivot = pymunk.PivotJoint(a, b, (0.25, 0.0), (-0.5, 0.125))
    gear = pymunk.GearJoint(control, a, 0.3, 1.5)
    space.add(a, b, control, pivot, gear)
    space.step(0.01)
    impulse = _lib.cpConstraintGetImpulse
    for joint, first, second in ((pivot, a, b), (gear, control, a)):
        start = _address(joint._constraint)
        header = np.frombuffer(_ffi.buffer(_ffi.cast("char *", start), 104), dtype=np.uint64)
        found = [int(header[k // 8]) for k in (_HEADER_A, _HEADER_B, _HEADER_USER_DATA)]
        expected = [
            _address(first._body),
            _address(second._body),
            _address(_lib.cpConstraintGetUserData(joint._constraint)),
        ]
        if found != expected:
            return None
    anchor = _floats_at(_address(pivot._constraint) + _PIVOT_ANCHOR_A, 2)
    if tuple(anchor) != (0.25, 0.0):
        return None
    pivot_jacc = _floats_at(_address(pivot._constraint) + _PIVOT_JACC, 2)
    gear_jacc = _floats_at(_address(gear._constraint) + _GEAR_JACC, 1)

    def agrees() -> bool:
        x, y = pivot_jacc
        return bool(
            impulse(pivot._constraint) == np.sqrt(x * x + y * y)
            and impulse(gear._constraint) == abs(gear_jacc[0])
        )

    # Read first: the probe's own impulses (non-zero after its step) found where expected.
    if impulse(pivot._constraint) == 0.0 or impulse(gear._constraint) == 0.0 or not agrees():
        return None
    # Then written values, read back through chipmunk.
    for x, y, g in np.random.default_rng(0).normal(0.0, 10.0, (256, 3)).tolist():
        pivot_jacc[:], gear_jacc[0] = (x, y), g
        if not agrees():
            return None
    pivot_jacc[:], gear_jacc[0] = 0.0, 0.0
    if impulse(pivot._constraint) != 0.0 or impulse(gear._constraint) != 0.0:
        return None
    anchor[:] = (-1.5, 0.375)
    written = _lib.cpPivotJointGetAnchorA(pivot._constraint)
    if (written.x, written.y) != (-1.5, 0.375):
        return None
    return JointLayout(_PIVOT_JACC, _GEAR_JACC, _PIVOT_ANCHOR_A)


def _joint_view(
    drive_handles: list[list[Any]], rod_handles: list[list[Any]], layout: JointLayout
) -> tuple[np.ndarray, _JointIndex]:
    """A float64 view of the memory that holds the given joints, and where their fields are.

    The view spans the lowest joint's address to the highest's end; only the indexed
    float64s are ever read or written. Joints live as long as their WorldBatch, and so does
    the view (the batch holds both).
    """
    jacc, gear, anchor = layout
    addresses = [
        _address(h) for handles in (drive_handles, rod_handles) for w in handles for h in w
    ]
    low = min(addresses) & ~7
    span = max(addresses) + max(layout) + 16 - low
    memory = _floats_at(low, span // 8 + 1)

    def at(handle: Any, offset: int) -> list[int]:
        first = (_address(handle) + offset - low) // 8
        return [first, first + 1]

    rods, impulses, anchors = [], [], []
    for drive, rod in zip(drive_handles, rod_handles, strict=True):
        pivot_0, gear_0, pivot_1, gear_1 = drive
        rods.append([at(h, jacc) for h in rod])
        impulses.append(
            at(pivot_0, jacc) + at(gear_0, gear)[:1] + at(pivot_1, jacc) + at(gear_1, gear)[:1]
            + at(rod[0], jacc) + at(rod[1], jacc)
        )  # fmt: skip
        anchors.append([at(pivot_0, anchor), at(pivot_1, anchor)])
    index = _JointIndex(*(np.array(rows, dtype=np.intp) for rows in (rods, impulses, anchors)))
    return memory, index


def _joint_inits(world: RodBearingWorld) -> list[tuple[Any, ...]]:
    """``(init, typed joint, args, handle, user data)`` that re-initialise ``world``'s joints
    as a rebuilt world has them, in a fresh world's order (WorldBatch._renew_joints)."""
    half = world.config.rod_length / 2.0
    origin = (0.0, 0.0)
    inits: list[tuple[Any, ...]] = []
    for pivot, gear, control, body in zip(
        world.drive_pivots, world.drive_gears, world.controls, world.robots, strict=True
    ):
        pivot_args = (control._body, body._body, origin, origin)
        inits.append((_lib.cpPivotJointInit, "cpPivotJoint *", pivot_args, pivot._constraint))
        gear_args = (control._body, body._body, 0.0, 1.0)
        inits.append((_lib.cpGearJointInit, "cpGearJoint *", gear_args, gear._constraint))
    for joint, robot, anchor in zip(
        world.rod_joints, world.robots, ((half, 0.0), (-half, 0.0)), strict=True
    ):
        args = (world.rod._body, robot._body, anchor, origin)
        inits.append((_lib.cpPivotJointInit, "cpPivotJoint *", args, joint._constraint))
    return [
        (init, _ffi.cast(typed, handle), args, handle, _lib.cpConstraintGetUserData(handle))
        for init, typed, args, handle in inits
    ]


# Worlds in one space with the "overlap" layout each take one bit of the collision mask.
MAX_OVERLAPPING = 32
LAYOUTS: tuple[str, ...] = ("apart", "overlap")
# Worlds per space by default: a rod drop or a reset re-adds the joints of the worlds after it
# in its space, so smaller spaces make those cheaper; below ~16 the per-space cost shows.
WORLDS_PER_SPACE = 16
# Body records of one world in a space's bulk read-out, in the order a world adds them.
_ROBOT_ROWS = (0, 2)
_CONTROL_ROWS = (1, 3)
_ROD_ROW = 4
_BODIES_PER_WORLD = 5
_FIELDS = (
    pymunk.batch.BodyFields.ANGLE
    | pymunk.batch.BodyFields.POSITION
    | pymunk.batch.BodyFields.VELOCITY
    | pymunk.batch.BodyFields.ANGULAR_VELOCITY
)
# Columns of a body record (pymunk.batch's packing order for _FIELDS).
_ANGLE, _X, _Y, _VX, _VY, _W = range(6)


class WorldBatch:
    """``num_worlds`` rod-bearing worlds in a few shared pymunk spaces, driven together.

    Each world is a :class:`RodBearingWorld` built into a shared space; up to
    ``worlds_per_space`` share one. Commands, the tension check and the rod-drop rule run with
    numpy over every world at once, and bodies are read and written in one call per space
    (``pymunk.batch``), so Python's cost per control step is shared by all worlds.

    ``layout="apart"`` places the worlds side by side, ``arena_size + 2`` m apart: fastest,
    but a world's coordinates carry its offset, so they round differently from a lone
    world's and its trajectory agrees with one only to a tolerance (tests/test_vector.py
    states it). ``layout="overlap"`` puts every world at the origin, kept apart by collision
    categories (one bit each, at most :data:`MAX_OVERLAPPING` worlds a space): each world is
    then bit-identical to a lone :class:`RodBearingWorld`, at more physics cost (1.2x for
    64 worlds driving into their walls, 16 a space, in one measurement).

    Both layouts keep, across rod drops and resets, the order in which a fresh world's
    joints act on each body, since chipmunk's solver is order-dependent (see _drop), and a
    reset world gets fresh joints (no warm-started impulses), as a rebuilt world has.
    """

    def __init__(
        self,
        config: RodBearingConfig,
        num_worlds: int,
        layout: str = "apart",
        worlds_per_space: int = WORLDS_PER_SPACE,
    ) -> None:
        if layout not in LAYOUTS:
            raise ValueError(f"layout: expected one of {LAYOUTS}, got {layout!r}")
        whole = isinstance(worlds_per_space, int | np.integer) and not isinstance(
            worlds_per_space, bool
        )
        top = MAX_OVERLAPPING if layout == "overlap" else 10**6
        if not whole or not 1 <= worlds_per_space <= top:
            raise ValueError(
                f"worlds_per_space: expected 1..{MAX_OVERLAPPING} for the overlap layout "
                f"(one collision bit per world) or >= 1, got {worlds_per_space!r}"
            )
        self.config = config
        self.num_worlds = num_worlds
        self.layout = layout
        self._per_space = worlds_per_space
        self.spaces: list[pymunk.Space] = []
        self.worlds: list[RodBearingWorld] = []
        self._groups: list[tuple[int, int]] = []
        spacing = config.arena_size + 2.0
        for start in range(0, num_worlds, worlds_per_space):
            stop = min(num_worlds, start + worlds_per_space)
            space = new_space()
            columns = math.ceil(math.sqrt(stop - start))
            centre = (columns - 1) / 2.0
            for k in range(stop - start):
                if layout == "apart":
                    offset = ((k % columns - centre) * spacing, (k // columns - centre) * spacing)
                    category = None
                else:
                    offset, category = (0.0, 0.0), 1 << k
                self.worlds.append(RodBearingWorld(config, space, offset, category))
            self.spaces.append(space)
            self._groups.append((start, stop))
        self.offsets = np.array([w.offset for w in self.worlds], dtype=np.float64)
        self._handles = [space._space for space in self.spaces]  # chipmunk's cpSpace *
        self._buffers: list[pymunk.batch.Buffer] = []
        self._records: list[np.ndarray] = []
        for space, (start, stop) in zip(self.spaces, self._groups, strict=True):
            self._check_body_order(space, self.worlds[start:stop])
            # One record to spare, so that chipmunk never grows (reallocates) numpy's memory.
            records = np.zeros((len(space.bodies) + 2, 6), dtype=np.float64)
            buffer = pymunk.batch.Buffer()
            buffer.set_float_buf(records.reshape(-1))
            self._buffers.append(buffer)
            self._records.append(records)
        # Every world's body records, global coordinates: (N, 5, 6) as _ROBOT_ROWS etc. index.
        self.bodies = np.zeros((num_worlds, _BODIES_PER_WORLD, 6), dtype=np.float64)
        self.attached = np.zeros(num_worlds, dtype=bool)
        self.tension = np.zeros(num_worlds, dtype=np.float64)
        self.overload_time = np.zeros(num_worlds, dtype=np.float64)
        self.wheel_speeds = np.zeros((num_worlds, 2, 2), dtype=np.float64)
        self._anchors = np.zeros((num_worlds, 2, 2), dtype=np.float64)
        self._new_anchors = np.zeros_like(self._anchors)  # _command's, swapped with _anchors
        # Each world's joints exist for good; pymunk registers them once, and from then on the
        # rod joints go in and out of the space through chipmunk itself (see _drop, _restart).
        self._drive_handles: list[list[Any]] = []
        self._rod_handles: list[list[Any]] = []
        for world in self.worlds:
            world.rod_joints = world._new_rod_joints()
            world.space.add(*world.rod_joints)
            for joint in reversed(world.rod_joints):
                _lib.cpSpaceRemoveConstraint(world.space._space, joint._constraint)
            self._drive_handles.append([j._constraint for j in world.constraints()[:4]])
            self._rod_handles.append([j._constraint for j in world.rod_joints])
        # The joints' accumulated impulses as numpy reads and writes them, where chipmunk's
        # layout is known; else the re-initialisations that _rebuild_joints runs.
        self._memory: np.ndarray | None = None
        self._inits: list[list[tuple[Any, ...]]] = []
        layout = joint_memory_layout()
        if layout is None:
            self._inits = [_joint_inits(world) for world in self.worlds]
        else:
            self._memory, self._joint_index = _joint_view(
                self._drive_handles, self._rod_handles, layout
            )
        self.read()

    @staticmethod
    def _check_body_order(space: pymunk.Space, worlds: list[RodBearingWorld]) -> None:
        ids = pymunk.batch.Buffer()
        pymunk.batch.get_space_bodies(space, pymunk.batch.BodyFields.BODY_ID, ids)
        found = list(memoryview(ids.int_buf()).cast("P"))
        expected = [
            body.id
            for w in worlds
            for body in (w.robots[0], w.controls[0], w.robots[1], w.controls[1], w.rod)
        ]
        if found[: len(expected)] != expected:
            raise RuntimeError("WorldBatch: pymunk.batch does not list bodies in insertion order")

    # ----------------------------------------------------------------- bulk I/O
    def release(self) -> None:
        """Empty every space of the batch (:meth:`RodBearingWorld.release`; idempotent).
        Called when the batch is deleted, too."""
        for space in self.spaces:
            release_space(space)

    def __del__(self) -> None:
        try:
            self.release()
        except Exception:  # noqa: BLE001 - interpreter shutdown: pymunk may be gone
            pass

    def read(self) -> None:
        """Refresh :attr:`bodies` from the spaces (one bulk read per space)."""
        for space, buffer, records, (start, stop) in zip(
            self.spaces, self._buffers, self._records, self._groups, strict=True
        ):
            buffer.clear()
            pymunk.batch.get_space_bodies(space, _FIELDS, buffer)
            count = stop - start
            self.bodies[start:stop] = records[: count * _BODIES_PER_WORLD].reshape(
                count, _BODIES_PER_WORLD, 6
            )
        robots = self.bodies[:, _ROBOT_ROWS]
        rod = self.bodies[:, _ROD_ROW]
        self._robot_xy = robots[:, :, _X : _Y + 1] - self.offsets[:, None, :]
        self._robot_angle = robots[:, :, _ANGLE]
        self._rod_xy = rod[:, _X : _Y + 1] - self.offsets
        self._rod_angle = rod[:, _ANGLE]

    def _write(self, spaces: set[int] | None = None) -> None:
        """Write :attr:`bodies` back into the spaces (one bulk write per space; only
        ``spaces``, their indices, where given)."""
        for s, (space, buffer, records, (start, stop)) in enumerate(
            zip(self.spaces, self._buffers, self._records, self._groups, strict=True)
        ):
            if spaces is not None and s not in spaces:
                continue
            count = stop - start
            records[: count * _BODIES_PER_WORLD] = self.bodies[start:stop].reshape(-1, 6)
            pymunk.batch.set_space_bodies(space, _FIELDS, buffer)

    def robot_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xy (N, 2, 2), angle (N, 2))`` of the robots, in each world's own coordinates."""
        return self._robot_xy, self._robot_angle

    def rod_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``(centre (N, 2), angle (N,))`` of the rods, in each world's own coordinates."""
        return self._rod_xy, self._rod_angle

    # ------------------------------------------------------------------ placing
    def place(self, indices: Sequence[int], poses: Sequence[tuple[float, float, float]]) -> None:
        """Start worlds ``indices`` afresh at ``poses`` = ``(x, y, heading)`` (their own frame).

        As :meth:`RodBearingWorld.place_team` on a rebuilt world: at rest, rod attached,
        fresh joints. :attr:`bodies` is refreshed.

        The bodies are set through the bulk write of the spaces they are in, with the values
        :meth:`RodBearingWorld._set_pose` gives them (the other worlds' bodies are written
        back as they are, as at every control step).
        """
        half = self.config.rod_length / 2.0
        rows = []
        for i, (x, y, heading) in zip(indices, poses, strict=True):
            ox, oy = self.worlds[i].offset
            x, y = ox + x, oy + y
            left = heading + math.pi / 2.0
            dx, dy = half * math.cos(left), half * math.sin(left)
            first = (heading, x + dx, y + dy, 0.0, 0.0, 0.0)
            second = (heading, x - dx, y - dy, 0.0, 0.0, 0.0)
            rows.append((first, first, second, second, (left, x, y, 0.0, 0.0, 0.0)))
        index = np.asarray(indices, dtype=np.intp)
        if rows:
            self.bodies[index] = rows
        self._write(spaces={self._space_of(i) for i in index.tolist()})
        self._restart(index)
        self.tension[index] = 0.0
        self.overload_time[index] = 0.0
        self.wheel_speeds[index] = 0.0
        self.read()

    def _space_of(self, i: int) -> int:
        """The index of world ``i``'s space."""
        return i // self._per_space

    # ------------------------------------------------------------------- joints
    # Chipmunk's solver takes a space's joints in the order of its array, and removes a joint
    # by moving the array's last one into its slot. Joints that share no body commute exactly
    # (each writes only its two bodies' velocities), so what must hold is each world's order
    # among joints on the same bodies: a robot's drive pivot before its gear, both before the
    # rod joint on that robot, the rod's first joint before its second. The batched worlds
    # keep every drive joint where the world added it, at the front of the array, for good,
    # and the rod joints after them, in pairs: a pair is added at the end, and a pair taken
    # out (second joint first) has the array's last pair moved into its slots, in order. So
    # every world solves as a lone world does (tests/test_vector.py checks it bit for bit).

    def _drop(self, worlds: Sequence[int]) -> None:
        """Take the rods of ``worlds`` off their robots (the rods stay, free)."""
        remove = _lib.cpSpaceRemoveConstraint
        for i in worlds:
            first, second = self._rod_handles[i]
            handle = self.worlds[i].space._space
            remove(handle, second)
            remove(handle, first)
            self.attached[i] = False
            self.worlds[i].rod_attached = False

    def _restart(self, index: np.ndarray) -> None:
        """Give worlds ``index`` joints as a rebuilt world has them, the rod attached.

        A fresh joint has no accumulated impulse (what chipmunk warm-starts the next step
        from) and its drive pivot is anchored at the control body's centre. Where chipmunk's
        joint layout is known (:func:`joint_memory_layout`) the impulses are zeroed in place;
        elsewhere each touched space's joints are taken out, re-initialised and put back.
        """
        worlds = index.tolist()
        if self._memory is None:
            self._rebuild_joints(worlds)
        else:
            self._memory[self._joint_index.impulses[index].ravel()] = 0.0
            set_anchor, add = _lib.cpPivotJointSetAnchorA, _lib.cpSpaceAddConstraint
            origin = (0.0, 0.0)
            for i in worlds:
                pivot_0, _, pivot_1, _ = self._drive_handles[i]
                set_anchor(pivot_0, origin)
                set_anchor(pivot_1, origin)
                if not self.attached[i]:
                    handle = self.worlds[i].space._space
                    for joint in self._rod_handles[i]:
                        add(handle, joint)
        self.attached[index] = True
        self._anchors[index] = 0.0
        for i in worlds:
            self.worlds[i].rod_attached = True

    def _rebuild_joints(self, worlds: list[int]) -> None:
        """:meth:`_restart` through chipmunk's API alone: every joint of each space that holds
        one of ``worlds`` is taken out, theirs re-initialised (``cp*JointInit``, then the
        settings again) and all put back, drive joints first, then the attached rods."""
        remove, add = _lib.cpSpaceRemoveConstraint, _lib.cpSpaceAddConstraint
        restarted = set(worlds)
        for s in sorted({self._space_of(i) for i in worlds}):
            handle = self.spaces[s]._space
            start, stop = self._groups[s]
            members = range(start, stop)
            held = [i for i in members if self.attached[i] or i in restarted]
            for i in members:
                if self.attached[i]:
                    for joint in reversed(self._rod_handles[i]):
                        remove(handle, joint)
            for i in reversed(members):
                for joint in reversed(self._drive_handles[i]):
                    remove(handle, joint)
            for i in sorted(restarted & set(members)):
                self._renew_joints(i)
            for i in members:
                for joint in self._drive_handles[i]:
                    add(handle, joint)
            for i in held:
                for joint in self._rod_handles[i]:
                    add(handle, joint)

    def _renew_joints(self, i: int) -> None:
        """Re-initialise world ``i``'s joints (out of the space) as a rebuilt world has them:
        ``cp*JointInit`` (keeping pymunk's user data), then RodBearingWorld._drive_joints's
        settings again."""
        cfg = self.config
        set_user_data = _lib.cpConstraintSetUserData
        for init, typed, args, handle, user_data in self._inits[i]:
            init(typed, *args)
            set_user_data(handle, user_data)
        set_max_bias, set_max_force = _lib.cpConstraintSetMaxBias, _lib.cpConstraintSetMaxForce
        pivot_0, gear_0, pivot_1, gear_1 = self._drive_handles[i]
        for pivot, gear in ((pivot_0, gear_0), (pivot_1, gear_1)):
            set_max_bias(pivot, 0.0)
            set_max_force(pivot, cfg.traction_force)
            _lib.cpConstraintSetErrorBias(gear, 0.0)
            set_max_bias(gear, 0.0)
            set_max_force(gear, cfg.turn_torque)

    def _rod_reader(self, live: np.ndarray) -> tuple[Any, Any]:
        """``(read, impulses)`` for the rod joints of worlds ``live``: ``read()`` takes what
        chipmunk holds for them now, and ``impulses(taken)`` turns one read ``(..., R)``, or
        several stacked ``(k, ..., R)``, into the impulses ``(..., 2 L)`` (each world's first
        joint, then its second) that ``cpConstraintGetImpulse`` gives."""
        if self._memory is None:
            impulse = _lib.cpConstraintGetImpulse
            ptrs = [p for i in live.tolist() for p in self._rod_handles[i]]
            return lambda: list(map(impulse, ptrs)), np.asarray
        memory = self._memory
        flat = self._joint_index.rods[live].reshape(-1)

        def impulses(taken: Any) -> np.ndarray:
            # cpvlength(jAcc), as chipmunk computes it (joint_memory_layout checks equality).
            components = np.asarray(taken)
            x, y = components[..., 0::2], components[..., 1::2]
            return np.sqrt(x * x + y * y)

        return lambda: memory[flat], impulses

    # ------------------------------------------------------------------ driving
    @staticmethod
    def _peak(largest: np.ndarray, dt: float) -> np.ndarray:
        """Per world, the peak rod force from its joints' ``largest`` impulses (2 per world)."""
        return np.maximum(largest[0::2], largest[1::2]) / dt

    def _command(self, wheel_speeds: np.ndarray) -> None:
        """Set every control body for its robot's wheel speeds, as RodBearingWorld._command."""
        cfg = self.config
        bodies = self.bodies
        # Views of the robots' and the control bodies' rows (_ROBOT_ROWS, _CONTROL_ROWS).
        robots, controls = bodies[:, 0:3:2], bodies[:, 1:4:2]
        x, y, theta = robots[:, :, _X], robots[:, :, _Y], robots[:, :, _ANGLE]
        v_left, v_right = wheel_speeds[:, :, 0], wheel_speeds[:, :, 1]
        omega = kinematics.angular_velocity(v_left, v_right, cfg.wheel_base)
        straight = np.abs(omega) < _STRAIGHT_OMEGA
        speed = kinematics.linear_velocity(v_left, v_right)
        cos_t, sin_t = libm.cos(theta), libm.sin(theta)
        # The straight lanes' R (infinite where V_l == V_r) is not used: they take the
        # straight branch, as RodBearingWorld._command does.
        radius = np.where(straight, 0.0, kinematics.icc_radius(v_left, v_right, cfg.wheel_base))
        arc_x, arc_y = kinematics.icc_of(x, y, sin_t, cos_t, radius)
        icc_x = np.where(straight, x, arc_x)
        icc_y = np.where(straight, y, arc_y)
        anchors = self._new_anchors
        np.subtract(x, icc_x, out=anchors[:, :, 0])
        np.subtract(y, icc_y, out=anchors[:, :, 1])
        anchors[straight] = 0.0
        controls[:, :, _X] = icc_x
        controls[:, :, _Y] = icc_y
        controls[:, :, _VX] = np.where(straight, speed * cos_t, 0.0)
        controls[:, :, _VY] = np.where(straight, speed * sin_t, 0.0)
        controls[:, :, _ANGLE] = np.where(straight, controls[:, :, _ANGLE], 0.0)
        controls[:, :, _W] = omega
        self._write()
        # The drive pivots whose anchor moved (cpPivotJointSetAnchorA, or its field written).
        changed = (anchors != self._anchors).any(axis=-1)
        if self._memory is not None:
            self._memory[self._joint_index.anchors[changed]] = anchors[changed]
        else:
            set_anchor = _lib.cpPivotJointSetAnchorA
            for i, j in np.argwhere(changed).tolist():
                pivot = self._drive_handles[i][2 * j]
                set_anchor(pivot, tuple(anchors[i, j].tolist()))
        self._anchors, self._new_anchors = anchors, self._anchors
        self.wheel_speeds[:] = wheel_speeds

    def _may_drop(self, overload: np.ndarray) -> np.ndarray:
        """Which of the rods with ``overload`` seconds of overload can be dropped in this
        control step. A rod's overload grows by ``substep_dt`` in each substep over the limit
        and goes back to 0 in each under it, and a drop needs more than ``grip_time``;
        floating-point addition is monotonic, so its overload plus ``dt`` at every substep,
        added as the grip rule adds it, bounds it (the largest one's bounds them all)."""
        cfg = self.config
        dt = cfg.substep_dt
        worst = float(overload.max()) if overload.size else 0.0
        for _ in range(cfg.substeps):
            worst += dt
        if worst <= cfg.grip_time:
            return np.zeros(overload.size, dtype=bool)
        each = overload.copy()
        for _ in range(cfg.substeps):
            each += dt
        return ~(each <= cfg.grip_time)

    def drive(self, wheel_speeds: np.ndarray) -> np.ndarray:
        """One control step of every world, ``wheel_speeds`` ``(N, 2, 2)``; which rods dropped.

        :meth:`RodBearingWorld.drive` for all worlds at once: the tension check runs after
        every substep on every attached rod, and a rod dropped mid-step leaves the rest of
        the step free, as in a lone world. :attr:`bodies` is refreshed.

        Only the rods that can be dropped in this step (:meth:`_may_drop`: those close enough
        to ``grip_time`` of overload, in most steps none) are checked after each substep
        (:class:`_GripRule`). The others' impulses are kept after each substep and the grip
        rule runs on them after the last, with the same operations in the same order: the
        same numbers, in a few numpy calls per step instead of a few per substep.
        """
        cfg = self.config
        dt, substeps = cfg.substep_dt, cfg.substeps
        self._command(np.asarray(wheel_speeds, dtype=np.float64))
        live = np.flatnonzero(self.attached)
        overload = self.overload_time[live]
        risky = self._may_drop(overload)
        tension = np.zeros(self.num_worlds)
        overload_time = self.overload_time.copy()
        dropped = np.zeros(self.num_worlds, dtype=bool)
        safe, safe_overload = live[~risky], overload[~risky]
        # The safe rods' joints are read after each substep, their impulses taken after the last.
        read, impulses = self._rod_reader(safe)
        seen: list[Any] = []
        checked = None
        if risky.any():
            checked = _GripRule(self, live[risky], overload[risky], tension, overload_time, dropped)
        step, handles = _lib.cpSpaceStep, self._handles
        for _ in range(substeps):
            for handle in handles:
                step(handle, dt)
            if safe.size:
                seen.append(read())
            if checked is not None:
                checked.substep()
        if checked is not None:
            checked.finish()
        if safe.size:
            peak, safe_overload = self._grip_rule_after(impulses(seen), safe_overload)
            tension[safe] = peak
            overload_time[safe] = safe_overload
        self.tension = tension
        self.overload_time = overload_time
        self.read()
        return dropped

    def _grip_rule_after(
        self, impulses: np.ndarray, overload: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The grip rule of :class:`_GripRule` run after the step's last substep for rods
        that cannot drop in it: from their joints' impulses at each substep
        ``(substeps, 2 L)`` and their overload times before the step, their peak forces and
        overload times after it."""
        cfg = self.config
        dt, limit = cfg.substep_dt, cfg.tension_limit
        # Division by dt > 0 is monotonic, so max(force) > limit iff max(impulse)/dt is.
        if impulses.max() / dt <= limit:
            overload = np.zeros_like(overload)
        else:
            # Substep by substep: a rod's overload grows by dt in each substep over the limit
            # and is 0 after one under it.
            over = np.maximum(impulses[:, 0::2], impulses[:, 1::2]) / dt > limit
            for row in over:
                overload = np.where(row, overload + dt, 0.0)
        peak = np.maximum(np.zeros(overload.size), self._peak(impulses.max(axis=0), dt))
        return peak, overload


class _GripRule:
    """The grip rule checked after every substep, for the rods of worlds ``live`` of ``batch``
    that can be dropped in this control step (:meth:`WorldBatch.drive`).

    Per live world: its overload time and its peak force; per rod joint, its largest impulse
    of the substeps since the last drop (``largest``, the peaks taken from it). A dropped
    rod's ``tension``, ``overload_time`` and ``dropped`` (every world's) are written when it
    drops, the others' by :meth:`finish`.
    """

    def __init__(
        self,
        batch: WorldBatch,
        live: np.ndarray,
        overload: np.ndarray,
        tension: np.ndarray,
        overload_time: np.ndarray,
        dropped: np.ndarray,
    ) -> None:
        self.batch = batch
        self.live, self.overload = live, overload
        self.tension, self.overload_time, self.dropped = tension, overload_time, dropped
        self.overloaded = bool(overload.any())
        self.largest = np.zeros(2 * live.size)
        self.peak = np.zeros(live.size)
        self._reader = batch._rod_reader(live)

    def substep(self) -> None:
        """The rule after one substep."""
        if not self.live.size:
            return
        cfg, batch = self.batch.config, self.batch
        dt, limit = cfg.substep_dt, cfg.tension_limit
        read, impulses = self._reader
        row = impulses(read())
        np.maximum(self.largest, row, out=self.largest)
        # Division by dt > 0 is monotonic, so max(force) > limit iff max(impulse)/dt is.
        if np.maximum.reduce(row) / dt <= limit:
            if self.overloaded:
                self.overload[:] = 0.0
                self.overloaded = False
            return
        # Some rod is over the limit: the grip rule, world by world.
        impulses = row.reshape(-1, 2)
        force = np.maximum(impulses[:, 0], impulses[:, 1]) / dt
        over = force > limit
        overload = np.where(over, self.overload + dt, 0.0)
        self.overload, self.overloaded = overload, True
        drop = over & (overload > cfg.grip_time)
        if drop.any():
            live, peak = self.live, self.peak
            np.maximum(peak, batch._peak(self.largest, dt), out=peak)
            gone = live[drop]
            self.dropped[gone] = True
            self.tension[gone] = peak[drop]
            self.overload_time[gone] = overload[drop]
            batch._drop(gone.tolist())
            keep = ~drop
            self.live, self.peak, self.overload = live[keep], peak[keep], overload[keep]
            self.largest = np.zeros(2 * self.live.size)
            self._reader = batch._rod_reader(self.live)

    def finish(self) -> None:
        """After the last substep: the peak forces and overload times of the rods still held."""
        if self.live.size:
            np.maximum(
                self.peak,
                self.batch._peak(self.largest, self.batch.config.substep_dt),
                out=self.peak,
            )
        self.tension[self.live] = self.peak
        self.overload_time[self.live] = self.overload
