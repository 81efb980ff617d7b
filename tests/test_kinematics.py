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


def test_eqs_3_to_5_on_arrays_give_each_elements_float_result_bit_for_bit():
    """The batched env's commands (numpy arrays) and the single env's (floats) go through the
    same functions: element by element, the same bits, inf where V_l == V_r (eq. 3)."""
    import numpy as np

    from aimem_marl import libm

    rng = np.random.default_rng(7)
    v_left = rng.choice([-0.4, -0.1, 0.0, 0.1, 0.4], size=(50, 2)) + rng.normal(0, 1e-3, (50, 2))
    v_right = v_left.copy()
    v_right[::3] += rng.normal(0, 0.2, v_right[::3].shape)  # the rest: V_l == V_r
    x, y, theta = (rng.normal(0, 3, (50, 2)) for _ in range(3))
    radius = kinematics.icc_radius(v_left, v_right, 0.3)
    omega = kinematics.angular_velocity(v_left, v_right, 0.3)
    speed = kinematics.linear_velocity(v_left, v_right)
    finite = np.isfinite(radius)
    sin, cos = libm.sin(theta), libm.cos(theta)  # math's, element by element
    arc_x, arc_y = kinematics.icc_of(x, y, sin, cos, np.where(finite, radius, 0.0))
    assert not finite.all() and finite.any()
    for i, j in np.ndindex(v_left.shape):
        vl, vr = float(v_left[i, j]), float(v_right[i, j])
        assert radius[i, j] == kinematics.icc_radius(vl, vr, 0.3)
        assert omega[i, j] == kinematics.angular_velocity(vl, vr, 0.3)
        assert speed[i, j] == kinematics.linear_velocity(vl, vr)
        if finite[i, j]:
            r, t = float(radius[i, j]), float(theta[i, j])
            expected = kinematics.icc(float(x[i, j]), float(y[i, j]), t, r)
            assert (arc_x[i, j], arc_y[i, j]) == expected


@pytest.mark.parametrize(
    "fields", [{}, {"turn_angle": 0.3, "wheel_base": 0.37, "control_dt": 0.7}, {"wheel_base": 0.1}]
)
def test_the_turn_behaviours_are_eqs_1_and_2_about_the_axle_midpoint(fields):
    """A1/A2 (Table I) turn in place: eqs. (1)-(2) at R = 0, ``-/+ omega l / 2``, to the bit."""
    from aimem_marl.behaviours import TURN_LEFT, TURN_RIGHT, behaviour_wheel_speeds
    from aimem_marl.config import RodBearingConfig

    config = RodBearingConfig.from_kwargs(**fields)
    omega = config.turn_angle / config.control_dt
    turn = omega * config.wheel_base / 2.0
    speeds = behaviour_wheel_speeds(config)
    assert speeds[TURN_LEFT] == (-turn, turn)
    assert speeds[TURN_RIGHT] == (turn, -turn)
    assert kinematics.angular_velocity(*speeds[TURN_LEFT], config.wheel_base) == pytest.approx(
        omega
    )


def test_the_physics_follows_eq_6_while_a_behaviour_repeats_and_lags_a_substep_at_a_change():
    """The robots' poses after each control step against eq. (6) from the poses before it.

    A repeated behaviour (forward, or a turn in place) is eq. 6 to 1 mm (the rod pulls a
    turning robot by ~0.35 mm) and 1e-9 rad; the
    first step of a new behaviour lags it by about one substep of ten, as the robot is
    dragged up to speed through its joints.
    """
    import aimem_marl
    from aimem_marl.behaviours import FORWARD, TURN_LEFT, behaviour_wheel_speeds

    env = aimem_marl.parallel_env(start="N")
    env.reset(seed=0)
    cfg = env.config
    speeds = behaviour_wheel_speeds(cfg)
    last = None
    for behaviour in (FORWARD,) * 4 + (TURN_LEFT,) * 4 + (FORWARD,) * 3:
        before = env.world.poses()
        env.step({agent: behaviour for agent in env.agents})
        after = env.world.poses()
        for robot in range(2):
            x, y, theta = before[robot]
            ex, ey, etheta = kinematics.integrate_pose(
                x, y, theta, *speeds[behaviour], cfg.wheel_base, cfg.control_dt
            )
            off = math.hypot(after[robot][0] - ex, after[robot][1] - ey)
            turn = abs(math.remainder(after[robot][2] - etheta, 2 * math.pi))
            if behaviour == last:
                assert off < 1e-3 and turn < 1e-9
            else:
                step = math.hypot(ex - x, ey - y)
                assert off <= 0.11 * max(step, cfg.drive_speed * cfg.control_dt)
                assert turn <= 0.11 * cfg.turn_angle
                assert off > 1e-3 or turn > 1e-3  # the lag is there: not eq. 6 exactly
        last = behaviour


@given(speed=speeds, omega=st.floats(-4, 4), wheel_base=st.floats(0.1, 1.0))
def test_wheel_speeds_invert_the_speed_and_eq_4(speed, omega, wheel_base):
    v_left, v_right = kinematics.wheel_speeds(speed, omega, wheel_base)
    assert kinematics.linear_velocity(v_left, v_right) == pytest.approx(speed, abs=1e-12)
    assert kinematics.angular_velocity(v_left, v_right, wheel_base) == pytest.approx(
        omega, abs=1e-9
    )


def test_wheel_speeds_of_straight_motion_and_of_a_turn_in_place():
    assert kinematics.wheel_speeds(0.4, 0.0, 0.3) == (0.4, 0.4)
    # A turn in place (R = 0): the wheels opposite, as Table I's turns (aimem_marl.behaviours).
    assert kinematics.wheel_speeds_from_arc(2.0, 0.0, 0.3) == (-0.3, 0.3)
