"""Reference policies: ``random`` (the floor) and ``oracle`` (a scripted team that knows geometry).

Both take the parallel env's observations and infos and return an action dict, like every
controller in this package (``reset()`` at each episode start, ``controller(observations,
infos) -> actions``).

The oracle is the upper bound every learner is measured against, for either action type:

* **discrete** (the paper's Table I behaviours): a planner. Each control step it searches
  every plan of the form *turn, drive, turn, drive* (any number of 20-degree turns, forward
  or backward, any number of drive steps) on the team's kinematic model, and executes the
  first action of the shortest plan that puts the rod's centre inside the target. Both robots
  execute the same behaviour, so the rod is never strained. Re-planning from the measured
  pose every step absorbs what the kinematic model leaves out (acceleration from rest,
  wheel slip). With 20-degree turns a 90-degree turn cannot be made exactly, so a single
  straight leg may miss the target: the second leg is what makes the plan optimal.
* **continuous** (wheel speeds): both robots get the same wheel speeds, so they move
  identically, the rod is carried without strain and the team is one differential-drive
  body at the rod's centre. Each step it turns towards the target (or its reverse, whichever
  is nearer) as fast as the wheels allow, cancelling at most the whole error in one step, and
  drives with the rest of the wheel-speed budget (``|v| + |omega| l/2 <= max_wheel_speed``).
  (Rotating the team rigidly about the rod's centre, each robot on its own arc, strains the
  rod beyond its limit from rest in this physics: the robots' arcs lead their anchors.)

The oracle ignores hazards and obstacles (the default scenario has none).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from aimem_marl import kinematics, libm
from aimem_marl.behaviours import BACKWARD, FORWARD, TURN_LEFT, TURN_RIGHT


class RandomPolicy:
    """Uniform random actions from each agent's action space, seeded."""

    def __init__(self, env: Any, seed: int = 0) -> None:
        self.env = env
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """No episode state (the random stream carries on across episodes)."""

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, Any]:
        actions: dict[str, Any] = {}
        for agent in observations:
            space = self.env.action_space(agent)
            if hasattr(space, "n"):
                actions[agent] = int(self.rng.integers(space.n))
            else:
                actions[agent] = self.rng.uniform(space.low, space.high).astype(np.float32)
        return actions


# The planner aims at a disc this much smaller than the target, so that the model's small
# errors (acceleration from rest, slip) do not turn a plan's last step into a miss.
_PLAN_MARGIN = 0.7


class OracleController:
    """The scripted team that knows the geometry (see the module docstring for both action types).

    ``OracleController(env)`` reads the geometry from ``env.config``; the team's situation
    comes from each step's infos (``distance`` and ``bearing``, noise-free).
    """

    def __init__(self, env: Any) -> None:
        cfg = env.config
        self.config = cfg
        self.discrete = cfg.action_type == "discrete"
        self.turn_angle = float(cfg.turn_angle)
        self.drive_step = float(cfg.drive_speed * cfg.control_dt)
        self.agents = list(env.possible_agents)
        self._plan_radius = _PLAN_MARGIN * cfg.target_radius
        # Every turn count worth considering: at most half a revolution either way.
        half_turn = math.ceil(math.pi / self.turn_angle)
        self._turns = np.arange(-half_turn, half_turn + 1)

    def reset(self) -> None:
        """No episode state."""

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, Any]:
        info = next(iter(infos.values()))
        bearing = float(info["bearing"])
        if not self.discrete:
            return self._wheel_speeds(observations, bearing)
        behaviour = self.plan(float(info["distance"]), bearing)[0]
        return {agent: behaviour for agent in observations}

    # ------------------------------------------------------------- discrete
    def behaviour(self, bearing: float) -> int:
        """The reactive rule: drive if the target is within half a turn of the heading (or its
        reverse), else turn towards the nearer of the two. Used only when no plan reaches
        the target (a target beyond the planner's horizon)."""
        tolerance = self.turn_angle / 2.0
        if abs(bearing) <= tolerance:
            return FORWARD
        reverse = math.remainder(bearing + math.pi, 2 * math.pi)
        if abs(reverse) <= tolerance:
            return BACKWARD
        error = bearing if abs(bearing) <= abs(reverse) else reverse
        return TURN_LEFT if error > 0 else TURN_RIGHT

    def plan(self, distance: float, bearing: float) -> tuple[int, int]:
        """``(first behaviour, plan length in steps)`` of the shortest turn-drive-turn-drive plan.

        The team's kinematic model: a turn rotates the heading by ``turn_angle`` in place, a
        drive moves the rod's centre ``drive_speed * control_dt`` along (or against) it. Plan
        length -1 means no plan within the horizon; the reactive rule then decides.
        """
        if distance <= self._plan_radius:
            return FORWARD, 0
        # The target in a frame centred on the rod's centre, x along the heading.
        tx, ty = distance * math.cos(bearing), distance * math.sin(bearing)
        d, r = self.drive_step, self._plan_radius
        horizon = math.ceil((distance + r) / d) + 1
        # Leg 1: k1 turns, s1 direction, m1 drives. Shapes broadcast as (k1, s1, m1).
        k1 = self._turns[:, None, None]
        s1 = np.array([1.0, -1.0])[None, :, None]
        m1 = np.arange(horizon + 1)[None, None, :]
        h1 = k1 * self.turn_angle
        px = m1 * d * s1 * libm.cos(h1)
        py = m1 * d * s1 * libm.sin(h1)
        # Leg 2: k2 more turns, direction s2, then the fewest drives that enter the disc.
        k2 = self._turns
        h2 = h1[..., None, None] + k2[:, None] * self.turn_angle
        s2 = np.array([1.0, -1.0])[None, :]
        ux, uy = s2 * libm.cos(h2), s2 * libm.sin(h2)
        wx, wy = (px - tx)[..., None, None], (py - ty)[..., None, None]
        along = wx * ux + wy * uy
        discriminant = along**2 - (wx**2 + wy**2) + r**2
        root = np.sqrt(np.maximum(discriminant, 0.0))
        lo, hi = (-along - root) / d, (-along + root) / d
        m2 = np.maximum(np.ceil(lo), 0.0)
        reachable = (discriminant >= 0) & (m2 <= hi)
        # A plan that is already inside the disc after leg 1 needs no second turn.
        inside = (wx**2 + wy**2) <= r**2
        cost = np.abs(k1)[..., None, None] + m1[..., None, None] + np.abs(k2)[:, None] + m2
        cost = np.where(inside, (np.abs(k1) + m1)[..., None, None], cost)
        cost = np.where(reachable | inside, cost, np.inf)
        best = np.unravel_index(int(np.argmin(cost)), cost.shape)
        if not math.isfinite(float(cost[best])):
            return self.behaviour(bearing), -1
        i1, j1, n1, i2, j2 = (int(v) for v in best)
        first_turns = int(self._turns[i1])
        if first_turns != 0:
            return (TURN_LEFT if first_turns > 0 else TURN_RIGHT), int(cost[best])
        if n1 > 0:
            return (FORWARD if j1 == 0 else BACKWARD), int(cost[best])
        second_turns = int(self._turns[i2])
        if second_turns != 0 and not inside[i1, j1, n1, 0, 0]:
            return (TURN_LEFT if second_turns > 0 else TURN_RIGHT), int(cost[best])
        return (FORWARD if j2 == 0 else BACKWARD), int(cost[best])

    # ----------------------------------------------------------- continuous
    def _wheel_speeds(
        self, observations: dict[str, np.ndarray], bearing: float
    ) -> dict[str, np.ndarray]:
        """The same wheel speeds for both robots: the team moves as one differential-drive body.

        Turn towards the target (or its reverse, whichever is nearer) as fast as the wheels
        allow, at most the whole error in one step, and drive with what the wheel limit
        leaves: ``|v| + |omega| l / 2 <= max_wheel_speed``.
        """
        cfg = self.config
        v_max, half_base = cfg.max_wheel_speed, cfg.wheel_base / 2.0
        forward = abs(bearing) <= math.pi / 2.0
        error = bearing if forward else math.remainder(bearing + math.pi, 2.0 * math.pi)
        omega_max = v_max / half_base
        omega = float(np.clip(error / cfg.control_dt, -omega_max, omega_max))
        speed = (v_max - abs(omega) * half_base) * max(0.0, math.cos(error))
        v = speed if forward else -speed
        wheels = np.array(kinematics.wheel_speeds(v, omega, cfg.wheel_base), dtype=np.float32)
        wheels = np.clip(wheels, -v_max, v_max)
        return {agent: wheels.copy() for agent in observations}
