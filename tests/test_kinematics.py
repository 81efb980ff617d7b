import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from aimem_marl import kinematics

speeds = st.floats(-1.0, 1.0, allow_nan=False)


def test_equal_wheel_speeds_drive_straight_along_heading():
    x, y, theta = kinematics.integrate_pose(1.0, 2.0, math.pi / 3, 0.4, 0.4, 0.3, 0.5)
    assert theta == pytest.approx(math.pi / 3)
    assert x == pytest.approx(1.0 + 0.2 * math.cos(math.pi / 3))
    assert y == pytest.approx(2.0 + 0.2 * math.sin(math.pi / 3))


def test_opposite_wheel_speeds_turn_in_place():
    x, y, theta = kinematics.integrate_pose(1.0, -1.0, 0.2, -0.1, 0.1, 0.25, 0.5)
    assert (x, y) == pytest.approx((1.0, -1.0), abs=1e-12)
    assert theta == pytest.approx(0.2 + 0.2 / 0.25 * 0.5)


def test_icc_radius_and_angular_velocity_match_eqs_1_to_4():
    omega, radius, wheel_base = 0.7, 1.3, 0.3
    v_left, v_right = kinematics.wheel_speeds_from_arc(omega, radius, wheel_base)
    assert v_right == pytest.approx(omega * (radius + wheel_base / 2))
    assert kinematics.icc_radius(v_left, v_right, wheel_base) == pytest.approx(radius)
    assert kinematics.angular_velocity(v_left, v_right, wheel_base) == pytest.approx(omega)
    assert kinematics.icc_radius(0.3, 0.3, wheel_base) == math.inf


@given(v_left=speeds, v_right=speeds, theta=st.floats(-4, 4), dt=st.floats(0.01, 2.0))
def test_arc_keeps_distance_to_icc_and_matches_closed_form(v_left, v_right, theta, dt):
    wheel_base = 0.3
    x, y = 0.5, -0.25
    nx, ny, ntheta = kinematics.integrate_pose(x, y, theta, v_left, v_right, wheel_base, dt)
    omega = kinematics.angular_velocity(v_left, v_right, wheel_base)
    assert ntheta == pytest.approx(theta + omega * dt, abs=1e-12)
    v = kinematics.linear_velocity(v_left, v_right)
    if abs(omega * dt) < 1e-6:
        # Straight-line limit.
        assert nx == pytest.approx(x + v * dt * math.cos(theta), abs=1e-6)
        assert ny == pytest.approx(y + v * dt * math.sin(theta), abs=1e-6)
    else:
        # Closed form of the unicycle: x' = x + v/omega (sin(theta + omega dt) - sin theta).
        assert nx == pytest.approx(x + v / omega * (math.sin(ntheta) - math.sin(theta)), abs=1e-9)
        assert ny == pytest.approx(y - v / omega * (math.cos(ntheta) - math.cos(theta)), abs=1e-9)
