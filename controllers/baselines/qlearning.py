"""Tabular Q-learning on the joint immune controller's footing: a generic learner, same inputs.

The joint immune controller (:class:`controllers.teams.JointTeamController`) owes its few
samples to three things besides its memory: a hand-built abstraction (the paper's 8-element
antigen, 16 situations), a joint action (one of the four behaviours, executed by both robots,
so the rod is never pulled apart) and a shaped learning signal (the objective ``J = D + kappa
|bearing|``, :func:`controllers.teams.objective`). :class:`QLearningController` takes exactly
those three and replaces the idiotypic network and the associative memory by Watkins'
Q-learning over a table of ``16 x 4`` values, so that what the immune mechanism adds beyond
them can be measured.

* State: the team's antigen (``infos[agent]["antigen_<representation>"]``), as the joint
  immune controller reads it.
* Action: one of the four behaviours (Table I), both robots execute it.
* Reward: the immune controller's gain, the fall of ``J`` over the step in forward steps,
  ``(J_before - J_after) / (drive_speed * control_dt)``, with the same ``kappa``
  (:func:`controllers.teams.default_bearing_weight`; ``bearing_weight=0`` gives the paper's
  pure-distance signal).
* Update: ``Q(s, a) += alpha (r + gamma max_a' Q(s', a') - Q(s, a))``; a terminated episode
  (success, dropped rod, hazard) does not bootstrap; a truncated one does.
* Acting: epsilon-greedy, ties among the best values broken by the seeded generator. The
  table starts at zero and persists across episodes (``reset()`` starts an episode only).

It learns online, on every step it acts, like the immune controllers: every env step it plays
is a learning step.
"""

from __future__ import annotations

import dataclasses
import math
from copy import deepcopy
from dataclasses import dataclass
from typing import Any

import numpy as np

from aimem_marl.behaviours import N_BEHAVIOURS
from aimem_marl.config import RodBearingConfig
from controllers.idiotypic import antigen_key
from controllers.teams import default_bearing_weight, objective

REPRESENTATIONS: tuple[str, ...] = ("binary", "bipolar")


@dataclass(frozen=True)
class QLearningConfig:
    """Attributes:
    alpha: learning rate, in (0, 1]. Default 0.5.
    gamma: discount, in [0, 1). Default 0.9.
    epsilon: probability of a uniformly random behaviour, in [0, 1]. Default 0.05.
    bearing_weight: ``kappa`` of ``J`` (m/rad, >= 0); None (default) derives it from the env
        exactly as the immune controllers do; 0 is the distance alone.
    representation: which antigen form is read (``binary`` or ``bipolar``; the same 16 states).
    """

    alpha: float = 0.5
    gamma: float = 0.9
    epsilon: float = 0.05
    bearing_weight: float | None = None
    representation: str = "bipolar"

    def __post_init__(self) -> None:
        def check(ok: bool, name: str, expected: str) -> None:
            if not ok:
                raise ValueError(
                    f"QLearningConfig.{name}: expected {expected}, got {getattr(self, name)!r}"
                )

        check(math.isfinite(self.alpha) and 0 < self.alpha <= 1, "alpha", "a value in (0, 1]")
        check(math.isfinite(self.gamma) and 0 <= self.gamma < 1, "gamma", "a value in [0, 1)")
        check(
            math.isfinite(self.epsilon) and 0 <= self.epsilon <= 1, "epsilon", "a value in [0, 1]"
        )
        check(
            self.bearing_weight is None
            or (math.isfinite(self.bearing_weight) and self.bearing_weight >= 0),
            "bearing_weight",
            "None or a finite value >= 0",
        )
        check(self.representation in REPRESENTATIONS, "representation", f"one of {REPRESENTATIONS}")


class QLearningController:
    """Joint tabular Q-learning over the antigen (module docstring); learns in ``observe``."""

    def __init__(self, env: Any, config: QLearningConfig | None = None, seed: int = 0) -> None:
        env_config = getattr(env, "config", env)
        if not isinstance(env_config, RodBearingConfig):
            raise ValueError(
                f"env: expected a RodBearingEnv or RodBearingConfig, got {type(env).__name__}"
            )
        if env_config.action_type != "discrete":
            raise ValueError(
                "env: Q-learning selects the paper's Table I behaviours and needs "
                f"action_type='discrete', got {env_config.action_type!r}"
            )
        self.config = config if config is not None else QLearningConfig()
        weight = self.config.bearing_weight
        self.bearing_weight = default_bearing_weight(env_config) if weight is None else weight
        self.drive_step = env_config.drive_speed * env_config.control_dt
        self.rng = np.random.default_rng(seed)
        self.table: dict[bytes, np.ndarray] = {}
        self._last: tuple[bytes, int, float] | None = None
        # False in a frozen copy: observe() then updates nothing.
        self.learning = True

    def values(self, antigen: np.ndarray) -> np.ndarray:
        """The row of Q-values of ``antigen`` (zeros for an antigen not met yet)."""
        key = antigen_key(antigen)
        if key not in self.table:
            self.table[key] = np.zeros(N_BEHAVIOURS)
        return self.table[key]

    def reset(self) -> None:
        """A new episode: the table is kept."""
        self._last = None

    def frozen(self) -> QLearningController:
        """A copy with the table as it stands, fixed (no update), and exploration off
        (``epsilon`` 0): a greedy policy, for a frozen evaluation
        (:func:`experiments.evaluate.evaluate_frozen`)."""
        copy = deepcopy(self)
        copy.config = dataclasses.replace(self.config, epsilon=0.0)
        copy.learning = False
        return copy

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, int]:
        info = next(iter(infos.values()))
        antigen = info[f"antigen_{self.config.representation}"]
        q = self.values(antigen)
        if self.rng.random() < self.config.epsilon:
            behaviour = int(self.rng.integers(N_BEHAVIOURS))
        else:
            best = np.flatnonzero(q == q.max())
            behaviour = int(best[self.rng.integers(len(best))])
        before = objective(info["distance"], info["bearing"], self.bearing_weight)
        self._last = (antigen_key(antigen), behaviour, before)
        return dict.fromkeys(observations, behaviour)

    def observe(
        self, actions: dict[str, Any], rewards: dict[str, float], infos: dict[str, dict[str, Any]]
    ) -> None:
        if self._last is None or not self.learning:
            return
        key, behaviour, before = self._last
        info = next(iter(infos.values()))
        after = objective(info["distance"], info["bearing"], self.bearing_weight)
        reward = (before - after) / self.drive_step
        terminated = bool(info["success"] or info["rod_dropped"] or info["hazard"])
        future = (
            0.0
            if terminated
            else float(self.values(info[f"antigen_{self.config.representation}"]).max())
        )
        q = self.table[key]
        q[behaviour] += self.config.alpha * (reward + self.config.gamma * future - q[behaviour])
        self._last = None
