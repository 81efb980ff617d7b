"""The rod-bearing problem batched: ``N`` independent worlds stepped in one process.

:class:`RodBearingVecEnv` is what trainers use: it takes and hands out arrays instead of dicts
keyed by agent, and resets a finished world by itself. Each world is a
:class:`~aimem_marl.rod_bearing.RodBearingEnv` stepped through its own ``step``: the batch is
a loop, not a re-implementation, so world ``i`` reset with seed ``s`` follows exactly the
trajectory of the single env reset with seed ``s`` and then reset without a seed at each
episode end (the single env's own random stream carries on, as it does in
:func:`experiments.common.run_episode`-style loops).

Shapes (``N`` worlds, ``A = 2`` agents in :data:`~aimem_marl.rod_bearing.AGENTS` order):

==================  =================================  ============================================
what                shape, dtype                       meaning
==================  =================================  ============================================
observations        ``(N, A, 15)`` float32             each robot's observation (env docstring)
``state()``         ``(N, 23)`` float32                the global state of each world
actions             ``(N, A)`` int (discrete) or       one behaviour / wheel-speed pair per robot
                    ``(N, A, 2)`` float (continuous)
rewards             ``(N, A)`` float64                 the team reward (the same for both robots)
terminations        ``(N,)`` bool                      success, rod dropped or hazard
truncations         ``(N,)`` bool                      ``max_cycles`` reached, never with a
                                                       termination
==================  =================================  ============================================

Autoreset (gymnasium's "same step" mode): when world ``i`` finishes, ``step`` returns the
*new* episode's first observation for it, and the finished episode's last observation,
state and infos under ``infos["final_observation"][i]``, ``infos["final_state"][i]`` and
``infos["final_info"][i]`` (``infos["_final"][i]`` is True). A trainer bootstraps a truncated
episode from ``final_observation``/``final_state``, never from the reset observation.

``infos`` holds one array of shape ``(N,)`` per scalar team field of the single env's infos
(:data:`INFO_FIELDS`: ``distance``, ``success``, ``rod_dropped``, ``hazard``, ``rod_tension``,
``path_length``, ``step``) plus ``episode_return`` (the team reward summed over the current
episode) and ``episode``/``final_info``/``final_observation``/``final_state``/``_final``.
``final_info[i]`` is the single env's infos dict of ``robot_0`` at the episode's end (all of
its keys) with ``episode_return`` added, or ``None`` for a world that did not finish.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from aimem_marl.behaviours import N_BEHAVIOURS
from aimem_marl.config import RodBearingConfig
from aimem_marl.rod_bearing import AGENTS, OBS_DIM, STATE_DIM, RodBearingEnv

INFO_FIELDS: tuple[str, ...] = (
    "distance",
    "success",
    "rod_dropped",
    "hazard",
    "rod_tension",
    "path_length",
    "step",
)
_BOOL_FIELDS = frozenset({"success", "rod_dropped", "hazard"})


def validate_actions(actions: np.ndarray, discrete: bool, max_wheel_speed: float) -> None:
    """Check every world's actions before any world steps: a bad one raises naming it.

    ``actions`` has the batch's shape, ``(N, A)`` behaviours or ``(N, A, 2)`` wheel speeds;
    the rules are the single env's (behaviours 0..3; finite speeds within
    ``max_wheel_speed``), so a batch that passes here steps without an error in any world.
    """
    if discrete:
        bad = (actions < 0) | (actions >= N_BEHAVIOURS)
        expected = f"a behaviour in 0..{N_BEHAVIOURS - 1}"
    else:
        values = actions.astype(np.float64, copy=False)
        limit = max_wheel_speed * (1 + 1e-6)
        with np.errstate(invalid="ignore"):
            bad = (~np.isfinite(values) | (np.abs(values) > limit)).any(axis=-1)
        expected = f"finite wheel speeds in [-{max_wheel_speed}, {max_wheel_speed}]"
    if bad.any():
        world, agent = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"RodBearingVecEnv.step: actions[{world}, {agent}] ({AGENTS[agent]} of world "
            f"{world}): expected {expected}, got {actions[world, agent]!r}; no world was stepped"
        )


class RodBearingVecEnv:
    """``num_envs`` independent rod-bearing worlds with array I/O and autoreset.

    ``RodBearingVecEnv(num_envs, config=None, **kwargs)``: keyword arguments are fields of
    :class:`~aimem_marl.config.RodBearingConfig`, as for ``aimem_marl.parallel_env``; every
    world shares the one config. Call :meth:`reset` first.
    """

    def __init__(
        self, num_envs: int, config: RodBearingConfig | None = None, **kwargs: Any
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(
                f"RodBearingVecEnv.num_envs: expected an integer >= 1, got {num_envs!r}"
            )
        if config is not None and kwargs:
            raise TypeError("RodBearingVecEnv: pass either config or keyword fields, not both")
        if config is None:
            config = RodBearingConfig.from_kwargs(**kwargs)
        self.config = config
        self.num_envs = num_envs
        self.agents: tuple[str, ...] = AGENTS
        self.n_agents = len(AGENTS)
        self.obs_dim = OBS_DIM
        self.state_dim = STATE_DIM
        self.envs = [RodBearingEnv(config=config) for _ in range(num_envs)]
        first = self.envs[0]
        self.single_observation_space: gymnasium.spaces.Box = first.observation_space(AGENTS[0])
        self.single_action_space: gymnasium.spaces.Space = first.action_space(AGENTS[0])
        self.state_space: gymnasium.spaces.Box = first.state_space
        self.discrete = config.action_type == "discrete"
        self._returns = np.zeros(num_envs, dtype=np.float64)
        self._started = False

    # ------------------------------------------------------------------- reset
    def reset(
        self,
        seed: int | Sequence[int] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every world; returns observations ``(N, A, 15)`` and infos.

        ``seed``: an int ``s`` seeds world ``i`` with ``s + i``; a sequence gives one seed per
        world; ``None`` re-seeds nothing (each world's stream carries on). ``options`` is
        passed to every world's ``reset`` (this reset only, not the autoresets).
        """
        seeds = self._seeds(seed)
        observations = np.empty((self.num_envs, self.n_agents, self.obs_dim), dtype=np.float32)
        team_infos = []
        for i, (env, world_seed) in enumerate(zip(self.envs, seeds, strict=True)):
            obs, infos = env.reset(seed=world_seed, options=options)
            self._write_observation(observations, i, obs)
            team_infos.append(infos[AGENTS[0]])
        self._returns[:] = 0.0
        self._started = True
        return observations, self._collect(team_infos, finals={})

    def _seeds(self, seed: int | Sequence[int] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs or not all(
            isinstance(s, int | np.integer) and not isinstance(s, bool) for s in seeds
        ):
            raise ValueError(
                f"RodBearingVecEnv.reset(seed=...): expected None, an int or {self.num_envs} ints, "
                f"got {seed!r}"
            )
        return [int(s) for s in seeds]

    # -------------------------------------------------------------------- step
    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every world once; finished worlds are reset (see the module docstring)."""
        if not self._started:
            raise RuntimeError("RodBearingVecEnv.step() called before reset()")
        actions = self._check_actions(actions)
        # Every world's action is checked before any world steps (nothing half-done).
        validate_actions(actions, self.discrete, self.config.max_wheel_speed)
        n, a = self.num_envs, self.n_agents
        observations = np.empty((n, a, self.obs_dim), dtype=np.float32)
        rewards = np.empty((n, a), dtype=np.float64)
        terminations = np.zeros(n, dtype=bool)
        truncations = np.zeros(n, dtype=bool)
        team_infos = []
        finals: dict[int, tuple[np.ndarray, np.ndarray, dict[str, Any]]] = {}
        for i, env in enumerate(self.envs):
            if self.discrete:
                action = {agent: int(actions[i, j]) for j, agent in enumerate(AGENTS)}
            else:
                action = {agent: actions[i, j] for j, agent in enumerate(AGENTS)}
            obs, reward, terminated, truncated, infos = env.step(action)
            team_reward = reward[AGENTS[0]]
            rewards[i] = team_reward
            self._returns[i] += team_reward
            terminations[i] = terminated[AGENTS[0]]
            truncations[i] = truncated[AGENTS[0]]
            self._write_observation(observations, i, obs)
            info = infos[AGENTS[0]]
            if terminations[i] or truncations[i]:
                final_info = {**info, "episode_return": float(self._returns[i])}
                finals[i] = (observations[i].copy(), env.state(), final_info)
                self._returns[i] = 0.0
                obs, infos = env.reset()
                self._write_observation(observations, i, obs)
                info = infos[AGENTS[0]]
            team_infos.append(info)
        return observations, rewards, terminations, truncations, self._collect(team_infos, finals)

    def _check_actions(self, actions: Any) -> np.ndarray:
        n, a = self.num_envs, self.n_agents
        actions = np.asarray(actions)
        expected = (n, a) if self.discrete else (n, a, 2)
        if actions.shape != expected:
            raise ValueError(
                f"RodBearingVecEnv.step: expected actions of shape {expected} "
                f"({self.config.action_type}), got {actions.shape}"
            )
        if self.discrete and not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(
                f"RodBearingVecEnv.step: expected integer behaviours, got {actions.dtype}"
            )
        return actions

    def _write_observation(self, out: np.ndarray, i: int, obs: dict[str, np.ndarray]) -> None:
        for j, agent in enumerate(AGENTS):
            out[i, j] = obs[agent]

    def _collect(
        self,
        team_infos: list[dict[str, Any]],
        finals: dict[int, tuple[np.ndarray, np.ndarray, dict[str, Any]]],
    ) -> dict[str, Any]:
        infos: dict[str, Any] = {}
        for name in INFO_FIELDS:
            dtype = bool if name in _BOOL_FIELDS else np.int64 if name == "step" else np.float64
            infos[name] = np.array([info[name] for info in team_infos], dtype=dtype)
        infos["episode_return"] = self._returns.copy()
        mask = np.zeros(self.num_envs, dtype=bool)
        final_observation = np.zeros((self.num_envs, self.n_agents, self.obs_dim), dtype=np.float32)
        final_state = np.zeros((self.num_envs, self.state_dim), dtype=np.float32)
        final_info: list[dict[str, Any] | None] = [None] * self.num_envs
        for i, (obs, state, info) in finals.items():
            mask[i] = True
            final_observation[i] = obs
            final_state[i] = state
            final_info[i] = info
        infos["_final"] = mask
        infos["final_observation"] = final_observation
        infos["final_state"] = final_state
        infos["final_info"] = final_info
        return infos

    # ------------------------------------------------------------------- state
    def state(self) -> np.ndarray:
        """The global state of every world, ``(N, 23)`` float32 (after any autoreset)."""
        return np.stack([env.state() for env in self.envs])

    def close(self) -> None:
        for env in self.envs:
            env.close()


def vector_env(
    num_envs: int, config: RodBearingConfig | None = None, **kwargs: Any
) -> RodBearingVecEnv:
    """``num_envs`` batched rod-bearing worlds (see :class:`RodBearingVecEnv`)."""
    return RodBearingVecEnv(num_envs, config=config, **kwargs)
