"""What one robot knows of its situation, computed from its own observation only.

A decentralised robot never reads ``infos`` (the env computes those from the true poses,
free of ``obs_noise``). Everything a per-robot B-cell needs comes from the robot's own
observation row (:data:`aimem_marl.rod_bearing.OBS_FIELDS`), noise included:

* its heading, ``atan2(sin_heading, cos_heading)`` (indices 2-3);
* the target's bearing seen from the midpoint of the two robots, in the robot's own frame:
  the target vector (indices 11-12) minus half the partner vector (indices 6-7), so that two
  robots facing the same way share an antigen;
* the team's distance to target ``D`` (index 13).

With ``obs_noise = 0`` these equal the env's ``robot_heading``, ``robot_bearing`` and
``distance`` infos up to float32 rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aimem_marl import encoding
from aimem_marl.rod_bearing import OBS_FIELDS

_INDEX = {name: i for i, name in enumerate(OBS_FIELDS)}


@dataclass(frozen=True)
class RobotView:
    """One robot's own estimate of its situation."""

    heading: float
    bearing: float
    distance: float
    team_status: int
    target_status: int

    def antigen(
        self,
        representation: str,
        code: encoding.AntigenCode = encoding.DEFAULT_CODE,
    ) -> np.ndarray:
        """The robot's antigen (read-only int8 array) in ``representation``."""
        return code.encode(self.team_status, self.target_status, representation)

    def location_antigen(
        self,
        representation: str,
        code: encoding.AntigenCode = encoding.DEFAULT_CODE,
    ) -> np.ndarray:
        """The antigen of :func:`aimem_marl.encoding.location_statuses`: where the robots'
        midpoint and the target lie, in the arena's frame (``ImmuneConfig.situation``)."""
        team, target = encoding.location_statuses(self.heading + self.bearing)
        return code.encode(team, target, representation)


def robot_view(observation: np.ndarray) -> RobotView:
    """A robot's heading, target bearing (from the robots' midpoint), D and statuses."""
    obs = np.asarray(observation, dtype=np.float64)
    if obs.shape != (len(OBS_FIELDS),):
        raise ValueError(f"observation: expected shape ({len(OBS_FIELDS)},), got {obs.shape}")
    heading = math.atan2(obs[_INDEX["sin_heading"]], obs[_INDEX["cos_heading"]])
    dx = obs[_INDEX["target_dx"]] - 0.5 * obs[_INDEX["partner_dx"]]
    dy = obs[_INDEX["target_dy"]] - 0.5 * obs[_INDEX["partner_dy"]]
    bearing = encoding.wrap_angle(math.atan2(dy, dx))
    return RobotView(
        heading=heading,
        bearing=bearing,
        distance=float(obs[_INDEX["distance"]]),
        team_status=encoding.team_status(heading),
        target_status=encoding.target_status(bearing),
    )
