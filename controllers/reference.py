"""Reference policies: ``random`` (the floor) and ``oracle`` (a scripted team that knows the geometry).

Both take the parallel env's observations and infos and return an action dict, like every
controller in this package.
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

    def __call__(self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]) -> dict[str, Any]:
        actions: dict[str, Any] = {}
        for agent in observations:
            space = self.env.action_space(agent)
            if hasattr(space, "n"):
                actions[agent] = int(self.rng.integers(space.n))
            else:
                actions[agent] = self.rng.uniform(space.low, space.high).astype(np.float32)
        return actions


class OracleController:
    """The scripted team: face the target along the shorter of forward/backward, then drive.

    Both robots execute the same Table I behaviour (so the rod is never strained). Each
    control step: if the target's bearing from the rod's centre is within half a turn step
    of the heading (or of its reverse) the team drives forward (backward); otherwise it turns
    towards the nearer of the two. This is the fastest the four discrete behaviours allow:
    the least turning, then a straight drive.
    """

    def __init__(self, env: Any) -> None:
        self.turn_angle = float(env.config.turn_angle)
        if env.config.action_type != "discrete":
            raise ValueError("OracleController: expected an env with action_type='discrete'")

    def reset(self) -> None:
        """No episode state."""

    def __call__(self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]) -> dict[str, Any]:
        info = next(iter(infos.values()))
        bearing = float(info["bearing"])
        behaviour = self.behaviour(bearing)
        return {agent: behaviour for agent in observations}

    def behaviour(self, bearing: float) -> int:
        """The behaviour for a target at ``bearing`` (radians, left positive) from the team."""
        tolerance = self.turn_angle / 2.0
        if abs(bearing) <= tolerance:
            return FORWARD
        reverse = math.remainder(bearing + math.pi, 2 * math.pi)
        if abs(reverse) <= tolerance:
            return BACKWARD
        # Turn towards whichever of the two driving directions is nearer.
        error = bearing if abs(bearing) <= abs(reverse) else reverse
        return TURN_LEFT if error > 0 else TURN_RIGHT
