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
conflict: the rod swings, the wheels slip, and when either joint's force exceeds the
tension limit the rod is dropped.
"""

from __future__ import annotations

import math

import pymunk

from aimem_marl import kinematics
from aimem_marl.config import ROD_RADIUS, WALL_RADIUS, RodBearingConfig

# A rise of the team's distance D below this (metres) is physics jitter, not a step away
# from the target: a turn in place moves the rod's centre by ~1e-4 m.
DISTANCE_JITTER = 1e-3
# Robots and rod share a group: they never collide with each other, only with the world.
_TEAM_GROUP = 1
# Below this |omega| a wheel command is driven as a straight line (eq. 3's R -> infinity).
_STRAIGHT_OMEGA = 1e-9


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
    """

    def __init__(self, config: RodBearingConfig) -> None:
        self.config = config
        space = pymunk.Space(threaded=False)
        space.gravity = (0.0, 0.0)
        space.iterations = 20
        self.space = space
        self._build_walls()
        self._build_obstacles()
        self.robots: list[pymunk.Body] = []
        self.controls: list[pymunk.Body] = []
        self.drive_pivots: list[pymunk.PivotJoint] = []
        for _ in range(2):
            self._build_robot()
        self.rod = self._build_rod()
        self.rod_joints: list[pymunk.PivotJoint] = []
        self.rod_attached = False
        self.wheel_speeds: list[tuple[float, float]] = [(0.0, 0.0), (0.0, 0.0)]
        self.tension = 0.0
        self.overload_time = 0.0

    # ----------------------------------------------------------------- building
    def _build_walls(self) -> None:
        half = self.config.arena_size / 2.0
        corners = [(-half, -half), (half, -half), (half, half), (-half, half)]
        static = self.space.static_body
        for i in range(4):
            wall = pymunk.Segment(static, corners[i], corners[(i + 1) % 4], WALL_RADIUS)
            wall.friction = 0.5
            wall.elasticity = 0.0
            self.space.add(wall)

    def _build_obstacles(self) -> None:
        static = self.space.static_body
        for x, y, width, height in self.config.obstacles:
            w, h = width / 2.0, height / 2.0
            box = pymunk.Poly(
                static, [(x - w, y - h), (x + w, y - h), (x + w, y + h), (x - w, y + h)]
            )
            box.friction = 0.5
            self.space.add(box)

    def _build_robot(self) -> None:
        cfg = self.config
        moment = pymunk.moment_for_circle(cfg.robot_mass, 0.0, cfg.robot_radius)
        body = pymunk.Body(cfg.robot_mass, moment)
        shape = pymunk.Circle(body, cfg.robot_radius)
        shape.friction = 0.5
        shape.filter = pymunk.ShapeFilter(group=_TEAM_GROUP)
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0
        pivot.max_force = cfg.traction_force
        gear = pymunk.GearJoint(control, body, 0.0, 1.0)
        gear.error_bias = 0.0
        gear.max_bias = 0.0
        gear.max_force = cfg.turn_torque
        self.space.add(body, shape, control, pivot, gear)
        self.robots.append(body)
        self.controls.append(control)
        self.drive_pivots.append(pivot)

    def _build_rod(self) -> pymunk.Body:
        cfg = self.config
        half = cfg.rod_length / 2.0
        moment = pymunk.moment_for_segment(cfg.rod_mass, (-half, 0.0), (half, 0.0), ROD_RADIUS)
        rod = pymunk.Body(cfg.rod_mass, moment)
        shape = pymunk.Segment(rod, (-half, 0.0), (half, 0.0), ROD_RADIUS)
        shape.friction = 0.3
        shape.filter = pymunk.ShapeFilter(group=_TEAM_GROUP)
        self.space.add(rod, shape)
        return rod

    # ------------------------------------------------------------------ placing
    def place_team(self, x: float, y: float, heading: float) -> None:
        """Put the rod's centre at ``(x, y)``, both robots facing ``heading``, side by side.

        ``robot_0`` holds the rod's end on the team's left, ``robot_1`` on its right; the rod
        lies across the heading. Velocities are zero and the rod is attached.
        """
        half = self.config.rod_length / 2.0
        left = heading + math.pi / 2.0
        ends = rod_ends(x, y, heading, self.config.rod_length)
        for body, control, end in zip(self.robots, self.controls, ends, strict=True):
            body.position = end
            body.angle = heading
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
            control.position = end
            control.angle = heading
            control.velocity = (0.0, 0.0)
            control.angular_velocity = 0.0
        self.rod.position = (x, y)
        self.rod.angle = left
        self.rod.velocity = (0.0, 0.0)
        self.rod.angular_velocity = 0.0
        if self.rod_joints:
            self.space.remove(*self.rod_joints)
        # The rod's local +x end is on robot_0, its -x end on robot_1.
        self.rod_joints = [
            pymunk.PivotJoint(self.rod, self.robots[0], (half, 0.0), (0.0, 0.0)),
            pymunk.PivotJoint(self.rod, self.robots[1], (-half, 0.0), (0.0, 0.0)),
        ]
        self.space.add(*self.rod_joints)
        self.rod_attached = True
        self.wheel_speeds = [(0.0, 0.0), (0.0, 0.0)]
        self.tension = 0.0
        self.overload_time = 0.0

    def drop_rod(self) -> None:
        """Detach the rod from both robots (it stays in the world, free)."""
        if self.rod_attached:
            self.space.remove(*self.rod_joints)
            self.rod_joints = []
            self.rod_attached = False

    # ------------------------------------------------------------------ driving
    def _command(self, index: int, v_left: float, v_right: float) -> None:
        """Set robot ``index``'s control body to realise wheel speeds over the next control step."""
        cfg = self.config
        body = self.robots[index]
        control = self.controls[index]
        pivot = self.drive_pivots[index]
        x, y = body.position
        theta = body.angle
        omega = kinematics.angular_velocity(v_left, v_right, cfg.wheel_base)
        if abs(omega) < _STRAIGHT_OMEGA:
            speed = kinematics.linear_velocity(v_left, v_right)
            control.position = (x, y)
            control.velocity = (speed * math.cos(theta), speed * math.sin(theta))
            pivot.anchor_a = (0.0, 0.0)
        else:
            radius = kinematics.icc_radius(v_left, v_right, cfg.wheel_base)
            icc_x, icc_y = kinematics.icc(x, y, theta, radius)
            control.position = (icc_x, icc_y)
            control.velocity = (0.0, 0.0)
            # Control body angle 0 at the start of the step: the anchor is in world axes.
            control.angle = 0.0
            pivot.anchor_a = (x - icc_x, y - icc_y)
        control.angular_velocity = omega
        self.wheel_speeds[index] = (v_left, v_right)

    def drive(self, wheel_speeds: list[tuple[float, float]]) -> bool:
        """Run one control step with the given ``(V_l, V_r)`` per robot; True if the rod dropped.

        The rod's tension is the larger of its two joints' forces (``impulse / dt``, NOTES.md
        §3); :attr:`tension` holds its peak over the step's substeps. The grips hold a force
        above ``tension_limit`` for at most ``grip_time`` seconds in a row (:attr:`overload_time`
        counts it, across control steps): a brief disagreement between the robots makes the
        wheels slip, a sustained one pulls the rod out of their grips and it is dropped.
        """
        for index, (v_left, v_right) in enumerate(wheel_speeds):
            self._command(index, v_left, v_right)
        cfg = self.config
        dt = cfg.substep_dt
        step = self.space.step
        if not self.rod_attached:
            for _ in range(cfg.substeps):
                step(dt)
            self.tension = 0.0
            return False
        joint_a, joint_b = self.rod_joints
        limit, grip_time = cfg.tension_limit, cfg.grip_time
        peak = 0.0
        overload = self.overload_time
        dropped = False
        done = 0
        while done < cfg.substeps:
            step(dt)
            done += 1
            force = max(joint_a.impulse, joint_b.impulse) / dt
            if force > peak:
                peak = force
            if force > limit:
                overload += dt
                if overload > grip_time:
                    dropped = True
                    break
            else:
                overload = 0.0
        self.tension = peak
        self.overload_time = overload
        if dropped:
            # The rest of the control step runs with the rod free.
            self.drop_rod()
            for _ in range(cfg.substeps - done):
                step(dt)
        return dropped
