"""The paper's robot-team behaviours (Table I) as wheel commands.

========  ===========  =====================================================
action    behaviour    wheel speeds ``(V_l, V_r)`` for one control step
========  ===========  =====================================================
0 (A1)    turn left    ``(-w, +w)``, ``w = omega l / 2``, ``omega = theta / dt``
1 (A2)    turn right   ``(+w, -w)``
2 (A3)    forward      ``(+v, +v)``, ``v`` = ``drive_speed``
3 (A4)    backward     ``(-v, -v)``
========  ===========  =====================================================

A1/A2 rotate the robot in place by ``turn_angle`` over one control step (eqs. 1-2 with
``R = 0``), so a robot can turn under the rod without moving its end.
"""

from __future__ import annotations

from aimem_marl.config import RodBearingConfig
from aimem_marl.kinematics import wheel_speeds_from_arc

BEHAVIOUR_NAMES: tuple[str, ...] = ("turn_left", "turn_right", "forward", "backward")
BEHAVIOUR_LABELS: tuple[str, ...] = ("A1", "A2", "A3", "A4")
TURN_LEFT, TURN_RIGHT, FORWARD, BACKWARD = range(4)
N_BEHAVIOURS = len(BEHAVIOUR_NAMES)


def behaviour_wheel_speeds(config: RodBearingConfig) -> tuple[tuple[float, float], ...]:
    """``(V_l, V_r)`` of each behaviour, indexed by action, for ``config``."""
    omega = config.turn_angle / config.control_dt
    left = wheel_speeds_from_arc(omega, 0.0, config.wheel_base)  # eqs. (1)-(2), R = 0
    right = wheel_speeds_from_arc(-omega, 0.0, config.wheel_base)
    v = config.drive_speed
    return (left, right, (v, v), (-v, -v))
