"""Reference policies: ``random`` (the floor) and ``oracle`` (a scripted team that knows the geometry).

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
* **continuous** (wheel speeds): the team is driven as one rigid body about the rod's
  centre, at the wheel limit. Each step it turns towards the target (or its reverse, whichever
  is nearer) as fast as the wheels allow and spends the rest of the wheel-speed budget on
  driving; each robot's wheel speeds are those that move its end of the rod with the rigid
  body, so the rod is never strained either.

The oracle ignores hazards and obstacles (the default scenario has none).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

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
_PLAN_MARGIN = 0.8


class OracleController:
    """The scripted team that knows the geometry (see the module docstring for both action types).

    ``OracleController(env)`` reads the geometry from ``env.config``; the pose of the team
    comes from each step's infos (``distance``, ``heading``, ``bearing``: noise-free) and, for
    continuous actions, the robots' positions and headings from the observations.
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
        heading = float(info["heading"])
        bearing = float(info["bearing"])
        distance = float(info["distance"])
        if not self.discrete:
            return self._wheel_speeds(observations, heading, bearing)
        behaviour = self.plan(distance, heading, bearing)[0]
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

    def plan(self, distance: float, heading: float, bearing: float) -> tuple[int, int]:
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
        px = m1 * d * s1 * np.cos(h1)
        py = m1 * d * s1 * np.sin(h1)
        # Leg 2: k2 more turns, direction s2, then the fewest drives that enter the disc.
        k2 = self._turns
        h2 = h1[..., None, None] + k2[:, None] * self.turn_angle
        s2 = np.array([1.0, -1.0])[None, :]
        ux, uy = s2 * np.cos(h2), s2 * np.sin(h2)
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
        self, observations: dict[str, np.ndarray], heading: float, bearing: float
    ) -> dict[str, np.ndarray]:
        """Rigid-body team motion at the wheel limit: turn towards the target, drive with the rest."""
        cfg = self.config
        v_max = cfg.max_wheel_speed
        half_base = cfg.wheel_base / 2.0
        forward = abs(bearing) <= math.pi / 2.0
        sign = 1.0 if forward else -1.0
        error = bearing if forward else math.remainder(bearing + math.pi, 2.0 * math.pi)
        # Each robot's lateral offset from the rod's centre, in the team's frame (left +).
        positions = np.array([observations[a][:2] for a in self.agents], dtype=np.float64)
        centre = positions.mean(axis=0)
        left = np.array([-math.sin(heading), math.cos(heading)])
        offsets = (positions - centre) @ left
        # Wheel budget: a robot at lateral offset y turning at omega needs |v - omega y| +
        # |omega| l/2 <= v_max. Turn first (cancel the error within one step if possible).
        reach = float(np.max(np.abs(offsets))) + half_base
        omega = float(np.clip(error / cfg.control_dt, -v_max / reach, v_max / reach))
        speed = (v_max - abs(omega) * reach) * max(0.0, math.cos(error))
        actions = {}
        for agent, offset, obs in zip(self.agents, offsets, observations.values(), strict=True):
            robot_heading = math.atan2(float(obs[3]), float(obs[2]))
            # Keep each robot aligned with the team (a small correction, within the budget).
            correction = math.remainder(heading - robot_heading, 2.0 * math.pi) / cfg.control_dt
            robot_omega = omega + 0.5 * correction
            v = sign * speed - omega * offset
            wheels = np.array([v - robot_omega * half_base, v + robot_omega * half_base])
            scale = max(1.0, float(np.max(np.abs(wheels))) / v_max)
            actions[agent] = (wheels / scale).astype(np.float32)
        return actions
