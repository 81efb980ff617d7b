"""Differential-drive kinematics: the paper's eqs. (1)-(6), exact.

A pose is ``(x, y, theta)`` with ``theta`` the heading, counter-clockwise from +x, in
radians. Wheel speeds ``V_l, V_r`` are in m/s, the wheel base ``l`` in metres.

The paper integrates a pose by rotating it about the instantaneous centre of curvature
(ICC) through ``omega * dt`` (eq. 6). That is exact for constant wheel speeds, but eq. (3)
divides by ``V_r - V_l``: for equal wheel speeds (straight motion) R is infinite. We handle
that limit explicitly with the straight-line displacement ``v dt`` along the heading (the
limit of eq. 6 as ``omega -> 0``), and use the arc for every other case.

Floats with :mod:`math` for one robot (the single env); eqs. (3)-(5) also take numpy arrays,
element by element, for every robot of a batch at once (:meth:`aimem_marl.physics.WorldBatch.
_command`), with the same operations in the same order, so the same bits.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

# Below this |omega * dt| the arc of eq. (6) is replaced by its straight-line limit; the
# two agree to ~1e-13 m there, while the arc formula loses precision as R grows.
STRAIGHT_EPS = 1e-9


def wheel_speeds(speed: Any, omega: Any, wheel_base: float) -> tuple[Any, Any]:
    """Eqs. (1)-(2): wheel speeds ``(V_l, V_r)`` of a rotation ``omega`` about an ICC at ``R``,
    written with the axle midpoint's speed ``v = omega R``, so that straight motion
    (``omega = 0``, ``R`` infinite) is one of them.

    ``V_r = omega (R + l/2) = v + omega l/2`` (eq. 1), ``V_l = omega (R - l/2) = v - omega l/2``
    (eq. 2).
    """
    half = wheel_base / 2.0
    return speed - omega * half, speed + omega * half


def wheel_speeds_from_arc(omega: float, radius: float, wheel_base: float) -> tuple[float, float]:
    """:func:`wheel_speeds` (eqs. 1-2) of a rotation ``omega`` about an ICC at ``radius``."""
    return wheel_speeds(omega * radius, omega, wheel_base)


def icc_radius(v_left: Any, v_right: Any, wheel_base: float) -> Any:
    """Eq. (3): signed distance ``R`` from the ICC to the wheel-axle midpoint.

    ``R = l/2 (V_l + V_r) / (V_r - V_l)``; ``math.inf`` for straight motion (``V_l == V_r``).
    Floats, or numpy arrays of one shape (``inf`` where ``V_l == V_r``).
    """
    if isinstance(v_left, np.ndarray) or isinstance(v_right, np.ndarray):
        difference = v_right - v_left
        radius = np.full(difference.shape, math.inf)
        return np.divide(
            wheel_base / 2.0 * (v_left + v_right), difference, out=radius, where=difference != 0.0
        )
    if v_right == v_left:
        return math.inf
    return wheel_base / 2.0 * (v_left + v_right) / (v_right - v_left)


def angular_velocity(v_left: Any, v_right: Any, wheel_base: float) -> Any:
    """Eq. (4): ``omega = (V_r - V_l) / l`` (floats, or numpy arrays element by element)."""
    return (v_right - v_left) / wheel_base


def linear_velocity(v_left: Any, v_right: Any) -> Any:
    """Forward speed of the axle midpoint, ``v = (V_l + V_r) / 2`` (``omega R``, eqs. 1-4)."""
    return 0.5 * (v_left + v_right)


def icc(x: float, y: float, theta: float, radius: float) -> tuple[float, float]:
    """Eq. (5) for a heading ``theta`` (floats): :func:`icc_of` its ``math`` sine and cosine."""
    return icc_of(x, y, math.sin(theta), math.cos(theta), radius)


def icc_of(x: Any, y: Any, sin_theta: Any, cos_theta: Any, radius: Any) -> tuple[Any, Any]:
    """Eq. (5): ``ICC = [x - R sin(theta), y + R cos(theta)]``, from the heading's sine and
    cosine (floats, or numpy arrays element by element)."""
    return x - radius * sin_theta, y + radius * cos_theta


def integrate_pose(
    x: float,
    y: float,
    theta: float,
    v_left: float,
    v_right: float,
    wheel_base: float,
    dt: float,
) -> tuple[float, float, float]:
    """Eq. (6): the pose after ``dt`` seconds at constant wheel speeds, exactly.

    Rotates ``(x - ICC_x, y - ICC_y)`` by ``omega dt`` about the ICC and adds ``omega dt`` to
    the heading. For ``|omega dt| < STRAIGHT_EPS`` (including ``V_l == V_r``, where eq. 3's R is
    infinite) the straight-line limit ``(x + v dt cos theta, y + v dt sin theta, theta)`` is
    used. The returned heading is not wrapped.
    """
    omega = angular_velocity(v_left, v_right, wheel_base)
    turn = omega * dt
    if abs(turn) < STRAIGHT_EPS:
        step = linear_velocity(v_left, v_right) * dt
        return x + step * math.cos(theta), y + step * math.sin(theta), theta + turn
    radius = icc_radius(v_left, v_right, wheel_base)
    icc_x, icc_y = icc(x, y, theta, radius)
    cos_t, sin_t = math.cos(turn), math.sin(turn)
    dx, dy = x - icc_x, y - icc_y
    return (
        cos_t * dx - sin_t * dy + icc_x,
        sin_t * dx + cos_t * dy + icc_y,
        theta + turn,
    )
