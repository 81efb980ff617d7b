"""The rod-bearing problem batched: ``N`` independent worlds stepped in one process.

:class:`RodBearingVecEnv` is what trainers use: it takes and hands out arrays instead of dicts
keyed by agent, and resets a finished world by itself. Its worlds live in a few shared pymunk
spaces (:class:`aimem_marl.physics.WorldBatch`): bodies are read and written in bulk through
``pymunk.batch``, and commands, the tension check, observations, rewards and terminations are
computed with numpy over every world at once. :class:`RodBearingLoopVecEnv` has the same API
and steps one :class:`~aimem_marl.rod_bearing.RodBearingEnv` per world in a Python loop: it is
the reference the batched env is tested against, and the ``--vector loop`` of ``aimem train``.

What "world ``i`` is the single env" means: world ``i`` reset with seed ``s`` draws its starts
(and its observation noise) from the same random stream as the single env reset with seed
``s`` and then reset without a seed at each episode end. In the loop env it follows exactly
that env's trajectory. In the batched env with ``layout="overlap"`` (every world at the
origin, kept apart by collision categories) it does too, bit for bit; with the default
``layout="apart"`` (worlds side by side, the fastest) its coordinates carry an offset of a
few tens of metres and round differently, so its trajectory agrees with the single env's to
a tolerance that tests/test_vector.py states, and sequences of decisions that hinge on a
threshold (a rod dropped or not) may part. The same controller succeeds as often in both.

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

Autoreset (the timing of gymnasium's "same step" mode, with this module's own keys, not
gymnasium 1.x's ``final_obs``/``_final_obs`` and dict-of-arrays ``final_info``; these are
not gymnasium ``VectorEnv`` objects): when world ``i`` finishes, ``step`` returns the *new*
episode's first observation for it, and the finished episode's last observation, state and
infos under ``infos["final_observation"][i]``, ``infos["final_state"][i]`` and
``infos["final_info"][i]`` (``infos["_final"][i]`` is True). A trainer bootstraps a truncated
episode from ``final_observation``/``final_state``, never from the reset observation.

``infos`` holds one array of shape ``(N,)`` per scalar team field of the single env's infos
(:data:`BATCHED_INFO_FIELDS`: ``distance``, ``success``, ``rod_dropped``, ``hazard``,
``rod_tension``, ``path_length``, ``step``) plus ``episode_return`` (the team reward summed
over the current episode) and ``final_info``, ``final_observation``, ``final_state``,
``_final`` (which worlds finished in this step).
``final_info[i]`` is the single env's infos dict of ``robot_0`` at the episode's end (all of
its keys) with ``episode_return`` added, or ``None`` for a world that did not finish.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding

from aimem_marl import encoding, libm
from aimem_marl.behaviours import N_BEHAVIOURS, behaviour_wheel_speeds
from aimem_marl.config import RodBearingConfig
from aimem_marl.physics import WORLDS_PER_SPACE, WorldBatch
from aimem_marl.rod_bearing import (
    AGENTS,
    OBS_DIM,
    START_NAMES,
    STATE_DIM,
    TENSION_OBS_CAP,
    RodBearingEnv,
    check_reset_options,
    team_infos,
)

if TYPE_CHECKING:
    from aimem_marl.shards import RodBearingShardedVecEnv

BATCHED_INFO_FIELDS: tuple[str, ...] = (
    "distance",
    "success",
    "rod_dropped",
    "hazard",
    "rod_tension",
    "path_length",
    "step",
)
_BOOL_FIELDS = frozenset({"success", "rod_dropped", "hazard"})
# The dtype of each of those arrays in a batch's infos.
INFO_DTYPES: dict[str, type] = {
    name: bool if name in _BOOL_FIELDS else np.int64 if name == "step" else np.float64
    for name in BATCHED_INFO_FIELDS
}
# ``vector=`` of :func:`vector_env` and ``aimem train --vector``.
VECTORS: tuple[str, ...] = ("batched", "loop")


def validate_actions(
    actions: np.ndarray, discrete: bool, max_wheel_speed: float, owner: str = "RodBearingVecEnv"
) -> None:
    """Check every world's actions before any world steps: a bad one raises naming it (and
    ``owner``, the env's class).

    ``actions`` has the batch's shape, ``(N, A)`` behaviours or ``(N, A, 2)`` wheel speeds;
    the rules are the single env's (behaviours 0..3; real, finite speeds within
    ``max_wheel_speed``), so a batch that passes here steps without an error in any world.
    """
    if not discrete and actions.dtype.kind not in "iuf":
        raise ValueError(
            f"{owner}.step: expected real wheel speeds (an integer or float array), got "
            f"dtype {actions.dtype}; no world was stepped"
        )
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
            f"{owner}.step: actions[{world}, {agent}] ({AGENTS[agent]} of world "
            f"{world}): expected {expected}, got {actions[world, agent]!r}; no world was stepped"
        )


class _VecEnvBase:
    """What both vector envs share: arguments, spaces, seeds, action checks."""

    def __init__(self, num_envs: int, config: RodBearingConfig | None, kwargs: dict[str, Any]):
        name = type(self).__name__
        if isinstance(num_envs, np.integer):
            num_envs = int(num_envs)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"{name}.num_envs: expected an integer >= 1, got {num_envs!r}")
        if config is not None and kwargs:
            raise TypeError(f"{name}: pass either config or keyword fields, not both")
        if config is None:
            config = RodBearingConfig.from_kwargs(**kwargs)
        self.config = config
        self.num_envs = num_envs
        self.agents: tuple[str, ...] = AGENTS
        self.n_agents = len(AGENTS)
        self.obs_dim = OBS_DIM
        self.state_dim = STATE_DIM
        template = RodBearingEnv(config=config)
        self.single_observation_space: gymnasium.spaces.Box = template.observation_space(AGENTS[0])
        self.single_action_space: gymnasium.spaces.Space = template.action_space(AGENTS[0])
        self.state_space: gymnasium.spaces.Box = template.state_space
        self.discrete = config.action_type == "discrete"
        self._returns = np.zeros(num_envs, dtype=np.float64)
        self._started = False
        self._closed = False
        self._sent: np.ndarray | None = None

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every world once; finished worlds are reset (see the module docstring). Every
        world's action is checked before any world steps (nothing half-done)."""
        return self._step(self._check_actions(actions))

    def step_async(self, actions: np.ndarray) -> None:
        """Hand over a step's actions; :meth:`step_wait` steps the worlds and returns the
        results, as ``step(actions)`` would (gymnasium's ``VectorEnv`` split). A bad action
        raises here. Here the actions are kept until then; the sharded env sends them, so that
        its workers step while the caller does other work."""
        name = type(self).__name__
        if self._sent is not None:
            raise RuntimeError(f"{name}.step_async() called twice: call step_wait() first")
        # A copy: the caller may refill its buffer before step_wait.
        self._sent = self._check_actions(actions).copy()

    def _take_sent(self) -> np.ndarray:
        """The actions :meth:`step_async` handed over, taken for :meth:`step_wait`; refused
        after close() or before step_async()."""
        name = type(self).__name__
        if self._closed:
            self._sent = None
            raise RuntimeError(f"{name}.step_wait() called after close()")
        if self._sent is None:
            raise RuntimeError(f"{name}.step_wait() called before step_async()")
        actions, self._sent = self._sent, None
        return actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """The results of the step whose actions :meth:`step_async` handed over."""
        return self._step(self._take_sent())

    def _step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """:meth:`step` on actions :meth:`_check_actions` has passed."""
        raise NotImplementedError

    def _seeds(self, seed: int | Sequence[int] | None) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs

        def is_seed(s: Any) -> bool:
            return isinstance(s, int | np.integer) and not isinstance(s, bool) and s >= 0

        if is_seed(seed):
            return [int(seed) + i for i in range(self.num_envs)]
        try:
            seeds = None if isinstance(seed, str | bytes) else list(seed)  # type: ignore[arg-type]
        except TypeError:
            seeds = None
        if seeds is None or len(seeds) != self.num_envs or not all(map(is_seed, seeds)):
            raise ValueError(
                f"{type(self).__name__}.reset(seed=...): expected None, an int >= 0 or "
                f"{self.num_envs} ints >= 0, got {seed!r}"
            )
        return [int(s) for s in seeds]

    def _no_step_in_flight(self, call: str) -> None:
        if self._sent is not None:
            raise RuntimeError(
                f"{type(self).__name__}.{call}() called between step_async() and step_wait()"
            )

    def _ready(self, call: str, started: bool = True) -> None:
        """Refuse ``call`` on a closed env, between step_async and step_wait, or (``started``)
        before the first reset."""
        name = type(self).__name__
        if self._closed:
            raise RuntimeError(f"{name}.{call}() called after close()")
        self._no_step_in_flight(call)
        if started and not self._started:
            raise RuntimeError(f"{name}.{call}() called before reset()")

    def _check_actions(self, actions: Any) -> np.ndarray:
        self._ready("step")
        n, a = self.num_envs, self.n_agents
        actions = np.asarray(actions)
        expected = (n, a) if self.discrete else (n, a, 2)
        if actions.shape != expected:
            raise ValueError(
                f"{type(self).__name__}.step: expected actions of shape {expected} "
                f"({self.config.action_type}), got {actions.shape}"
            )
        if self.discrete and not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(
                f"{type(self).__name__}.step: expected integer behaviours, got {actions.dtype}"
            )
        # Every world's action is checked before any world steps (nothing half-done).
        validate_actions(actions, self.discrete, self.config.max_wheel_speed, type(self).__name__)
        return actions

    def _final_arrays(
        self, infos: dict[str, Any], finals: dict[int, tuple[np.ndarray, np.ndarray, dict]]
    ) -> dict[str, Any]:
        infos["episode_return"] = self._returns.copy()
        mask = np.zeros(self.num_envs, dtype=bool)
        final_observation = np.zeros((self.num_envs, self.n_agents, self.obs_dim), np.float32)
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

    def close(self) -> None:
        """Nothing to release here (kept for the gymnasium-like API)."""


class RodBearingLoopVecEnv(_VecEnvBase):
    """``num_envs`` single envs stepped one after the other, with the batched env's API.

    ``RodBearingLoopVecEnv(num_envs, config=None, **kwargs)``: keyword arguments are fields of
    :class:`~aimem_marl.config.RodBearingConfig`. World ``i`` *is* a
    :class:`~aimem_marl.rod_bearing.RodBearingEnv` (:attr:`envs`), stepped through its own
    ``step``. Call :meth:`reset` first.
    """

    def __init__(
        self, num_envs: int, config: RodBearingConfig | None = None, **kwargs: Any
    ) -> None:
        super().__init__(num_envs, config, kwargs)
        self.envs = [RodBearingEnv(config=self.config) for _ in range(num_envs)]

    def reset(
        self,
        seed: int | Sequence[int] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every world; as :meth:`RodBearingVecEnv.reset`, except that a reset refused in
        one world (a start it cannot place) leaves the worlds before it reset: the env then
        refuses to step until a reset succeeds."""
        self._ready("reset", started=False)
        options = check_reset_options(options)
        seeds = self._seeds(seed)
        observations = np.empty((self.num_envs, self.n_agents, self.obs_dim), dtype=np.float32)
        team_infos = []
        try:
            for i, (env, world_seed) in enumerate(zip(self.envs, seeds, strict=True)):
                obs, infos = env.reset(seed=world_seed, options=options)
                self._write_observation(observations, i, obs)
                team_infos.append(infos[AGENTS[0]])
        except BaseException:
            self._started = False  # some worlds reset, some not: no step mixes them
            raise
        self._returns[:] = 0.0
        self._started = True
        return observations, self._collect(team_infos, finals={})

    def _step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Each single env stepped in turn with its checked actions."""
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

    def _write_observation(self, out: np.ndarray, i: int, obs: dict[str, np.ndarray]) -> None:
        for j, agent in enumerate(AGENTS):
            out[i, j] = obs[agent]

    def _collect(
        self,
        team_infos: list[dict[str, Any]],
        finals: dict[int, tuple[np.ndarray, np.ndarray, dict[str, Any]]],
    ) -> dict[str, Any]:
        infos: dict[str, Any] = {}
        for name in BATCHED_INFO_FIELDS:
            infos[name] = np.array([info[name] for info in team_infos], dtype=INFO_DTYPES[name])
        return self._final_arrays(infos, finals)

    def state(self) -> np.ndarray:
        """The global state of every world, ``(N, 23)`` float32 (after any autoreset)."""
        self._ready("state")
        return np.stack([env.state() for env in self.envs])

    def close(self) -> None:
        """Close every world's env (idempotent); the env cannot be reset or stepped after it."""
        if not self._closed:
            for env in self.envs:
                env.close()
            self._closed = True


class RodBearingVecEnv(_VecEnvBase):
    """``num_envs`` independent rod-bearing worlds in shared spaces, array I/O, autoreset.

    ``RodBearingVecEnv(num_envs, config=None, layout="apart", worlds_per_space=16, **kwargs)``:
    keyword arguments are fields of :class:`~aimem_marl.config.RodBearingConfig`, as for
    ``aimem_marl.parallel_env``; every world shares the one config. ``layout`` and
    ``worlds_per_space`` are those of :class:`~aimem_marl.physics.WorldBatch` (see the module
    docstring for what each layout guarantees). Call :meth:`reset` first.
    """

    def __init__(
        self,
        num_envs: int,
        config: RodBearingConfig | None = None,
        layout: str = "apart",
        worlds_per_space: int = WORLDS_PER_SPACE,
        **kwargs: Any,
    ) -> None:
        super().__init__(num_envs, config, kwargs)
        cfg = self.config
        self.worlds = WorldBatch(cfg, num_envs, layout=layout, worlds_per_space=worlds_per_space)
        self._template = RodBearingEnv(config=cfg)
        self._obs_low, self._obs_high = self._template._obs_low, self._template._obs_high
        self._speeds = np.array(behaviour_wheel_speeds(cfg), dtype=np.float64)
        self._target = np.array(cfg.target, dtype=np.float64)
        self._code = encoding.DEFAULT_CODE
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._distance = np.zeros(num_envs, dtype=np.float64)
        self._path_length = np.zeros(num_envs, dtype=np.float64)
        self._centre = np.zeros((num_envs, 2), dtype=np.float64)
        self._start = np.zeros(num_envs, dtype=np.int64)
        self._success = np.zeros(num_envs, dtype=bool)
        self._dropped = np.zeros(num_envs, dtype=bool)
        self._hazard = np.zeros(num_envs, dtype=bool)

    # ------------------------------------------------------------------- reset
    def reset(
        self,
        seed: int | Sequence[int] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every world; returns observations ``(N, A, 15)`` and infos.

        ``seed``: an int ``s`` seeds world ``i`` with ``s + i``; a sequence gives one seed per
        world (so seed ``s``'s world 1 plays seed ``s + 1``'s world 0: for independent runs of
        N worlds, space their seeds N apart); ``None`` re-seeds nothing (each world's stream
        carries on; worlds never seeded draw from the operating system's entropy, as
        gymnasium's envs do). ``options`` is
        passed to every world's start (this reset only, not the autoresets), as to
        :meth:`RodBearingEnv.reset`.
        """
        self._ready("reset", started=False)
        options = check_reset_options(options)
        seeds = self._seeds(seed)
        # A refused start leaves every world's random stream as it was (as the single env).
        before = [(rng, rng.bit_generator.state) for rng in self._rngs]
        for i, world_seed in enumerate(seeds):
            if world_seed is not None:
                self._rngs[i] = seeding.np_random(world_seed)[0]
        everyone = np.arange(self.num_envs)
        try:
            self._begin(everyone, options)
        except BaseException:
            for i, (rng, state) in enumerate(before):
                rng.bit_generator.state = state
                self._rngs[i] = rng
            raise
        observations = self._observe(everyone)
        self._returns[:] = 0.0
        self._started = True
        return observations, self._collect(finals={})

    def _begin(self, index: np.ndarray, options: dict[str, Any]) -> None:
        """Start an episode in worlds ``index`` (as :meth:`RodBearingEnv.reset` does)."""
        # The single env's own start rule (and its checks), drawn from world i's stream.
        template = self._template
        poses = []
        for i in index.tolist():
            template.np_random = self._rngs[i]
            poses.append(template._start_pose(options))
        self.worlds.place(index.tolist(), [(x, y, heading) for x, y, heading, _ in poses])
        centre, _ = self.worlds.rod_pose()
        self._centre[index] = centre[index]
        self._distance[index] = libm.hypot(
            centre[index, 0] - self._target[0], centre[index, 1] - self._target[1]
        )
        self._steps[index] = 0
        self._path_length[index] = 0.0
        self._start[index] = [START_NAMES.index(name) for *_, name in poses]
        self._success[index] = self._dropped[index] = self._hazard[index] = False

    # -------------------------------------------------------------------- step
    def _step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Every world driven at once with its checked actions, the finished ones reset."""
        cfg = self.config
        wheel_speeds = self._wheel_speeds(actions)
        previous = self._distance
        px, py = self._centre[:, 0], self._centre[:, 1]
        dropped = self.worlds.drive(wheel_speeds)
        self._steps += 1

        centre, _ = self.worlds.rod_pose()
        cx, cy = centre[:, 0], centre[:, 1]
        self._path_length += libm.hypot(cx - px, cy - py)
        self._centre = centre
        self._distance = distance = libm.hypot(cx - self._target[0], cy - self._target[1])
        hazard = self._in_hazard()
        # As the single env: a drop or a hazard is a failure even on the step that succeeds.
        success = (distance <= cfg.target_radius) & ~(dropped | hazard)
        self._success, self._dropped, self._hazard = success, dropped, hazard

        reward = cfg.progress_reward * (previous - distance) - cfg.step_penalty
        reward += cfg.success_reward * success
        reward -= cfg.drop_penalty * dropped + cfg.hazard_penalty * hazard
        terminated = success | dropped | hazard
        truncated = ~terminated & (self._steps >= cfg.max_cycles)

        observations = self._observe(slice(None))
        rewards = np.repeat(reward[:, None], self.n_agents, axis=1)
        self._returns += reward
        finals: dict[int, tuple[np.ndarray, np.ndarray, dict[str, Any]]] = {}
        done = np.flatnonzero(terminated | truncated)
        if done.size:
            states = self._states(done)
            for k, i in enumerate(done.tolist()):
                info = {**self._team_info(i), "episode_return": float(self._returns[i])}
                finals[i] = (observations[i].copy(), states[k], info)
            self._returns[done] = 0.0
            self._begin(done, {})
            observations[done] = self._observe(done)
        return observations, rewards, terminated, truncated, self._collect(finals)

    def _wheel_speeds(self, actions: np.ndarray) -> np.ndarray:
        """``(V_l, V_r)`` of every robot, ``(N, 2, 2)`` float64 (actions already checked)."""
        if self.discrete:
            return self._speeds[actions]
        return actions.astype(np.float64)

    def _in_hazard(self) -> np.ndarray:
        """Whether a robot or the rod's centre is inside a hazard, per world."""
        cfg = self.config
        inside = np.zeros(self.num_envs, dtype=bool)
        if not cfg.hazards:
            return inside
        robots, _ = self.worlds.robot_poses()
        points = np.concatenate([self._centre[:, None, :], robots], axis=1)  # (N, 3, 2)
        margins = np.array([0.0, cfg.robot_radius, cfg.robot_radius])
        for hx, hy, r in cfg.hazards:
            near = libm.hypot(points[..., 0] - hx, points[..., 1] - hy) < r + margins
            inside |= near.any(axis=1)
        return inside

    # ------------------------------------------------------------ observations
    def _observe(self, index: np.ndarray | slice) -> np.ndarray:
        """Observations ``(n, A, 15)`` float32 of the ``n`` worlds ``index`` (env docstring);
        ``slice(None)``: every world, read through views."""
        cfg = self.config
        robots, angles = self.worlds.robot_poses()
        _, rod_angle = self.worlds.rod_pose()
        x, y = robots[index, :, 0], robots[index, :, 1]
        theta = angles[index]
        c, s = libm.cos(theta), libm.sin(theta)
        pdx, pdy = x[:, ::-1] - x, y[:, ::-1] - y
        gdx, gdy = self._target[0] - x, self._target[1] - y
        relative_rod = rod_angle[index, None] - theta
        speeds = self.worlds.wheel_speeds[index]
        out = np.empty((len(theta), self.n_agents, OBS_DIM), dtype=np.float64)
        out[..., 0:2] = robots[index]
        out[..., 2] = c
        out[..., 3] = s
        out[..., 4:6] = speeds
        out[..., 6] = c * pdx + s * pdy
        out[..., 7] = -s * pdx + c * pdy
        out[..., 8] = libm.cos(relative_rod)
        out[..., 9] = libm.sin(relative_rod)
        out[..., 10] = np.minimum(self.worlds.tension[index] / cfg.tension_limit, TENSION_OBS_CAP)[
            :, None
        ]
        out[..., 11] = c * gdx + s * gdy
        out[..., 12] = -s * gdx + c * gdy
        out[..., 13] = self._distance[index, None]
        out[..., 14] = np.minimum(self._steps[index] / cfg.max_cycles, 1.0)[:, None]
        obs = out.astype(np.float32)
        if cfg.obs_noise > 0:
            for k, i in enumerate(np.arange(self.num_envs)[index].tolist()):
                rng = self._rngs[i]
                for j in range(self.n_agents):
                    obs[k, j, :14] += rng.normal(0.0, cfg.obs_noise, 14).astype(np.float32)
        np.clip(obs, self._obs_low, self._obs_high, out=obs)
        return obs

    def _states(self, index: np.ndarray | slice) -> np.ndarray:
        """Global states ``(n, 23)`` float32 of the ``n`` worlds ``index`` (STATE_FIELDS);
        ``slice(None)``: every world, read through views."""
        cfg = self.config
        robots, angles = self.worlds.robot_poses()
        centre, rod_angle = self.worlds.rod_pose()
        theta = angles[index]
        cos, sin = libm.cos(theta), libm.sin(theta)
        heading = libm.atan2(sin[:, 0] + sin[:, 1], cos[:, 0] + cos[:, 1])
        rod = rod_angle[index]
        out = np.empty((len(theta), STATE_DIM), dtype=np.float64)
        # Each robot's six fields (STATE_FIELDS), both robots at once.
        per_robot = out[:, :12].reshape(-1, self.n_agents, 6)
        per_robot[..., 0:2] = robots[index]
        per_robot[..., 2] = cos
        per_robot[..., 3] = sin
        per_robot[..., 4:6] = self.worlds.wheel_speeds[index]
        out[:, 12:14] = centre[index]
        out[:, 14] = libm.cos(rod)
        out[:, 15] = libm.sin(rod)
        out[:, 16] = np.minimum(self.worlds.tension[index] / cfg.tension_limit, TENSION_OBS_CAP)
        out[:, 17:19] = cfg.target
        out[:, 19] = self._distance[index]
        out[:, 20] = libm.cos(heading)
        out[:, 21] = libm.sin(heading)
        out[:, 22] = np.minimum(self._steps[index] / cfg.max_cycles, 1.0)
        return np.clip(out.astype(np.float32), self.state_space.low, self.state_space.high)

    def state(self) -> np.ndarray:
        """The global state of every world, ``(N, 23)`` float32 (after any autoreset)."""
        self._ready("state")
        return self._states(slice(None))

    def close(self) -> None:
        """Empty the worlds' spaces, so that they are freed object by object
        (:meth:`~aimem_marl.physics.WorldBatch.release`); idempotent. The env cannot be reset
        or stepped after it."""
        if not self._closed:
            self.worlds.release()
            self._closed = True

    def _team_info(self, i: int) -> dict[str, Any]:
        """The single env's ``infos["robot_0"]`` for world ``i`` now (every INFO_FIELDS key)."""
        robots, angles = self.worlds.robot_poses()
        poses = [
            (float(robots[i, j, 0]), float(robots[i, j, 1]), float(angles[i, j]))
            for j in range(self.n_agents)
        ]
        outcome = {
            "success": bool(self._success[i]),
            "rod_dropped": bool(self._dropped[i]),
            "hazard": bool(self._hazard[i]),
        }
        infos = team_infos(
            self.config,
            self._code,
            (float(self._centre[i, 0]), float(self._centre[i, 1])),
            poses,
            float(self._distance[i]),
            outcome,
            float(self.worlds.tension[i]),
            float(self._path_length[i]),
            int(self._steps[i]),
            int(self._start[i]),
            [AGENTS[0]],
        )
        return infos[AGENTS[0]]

    def _collect(self, finals: dict[int, tuple[np.ndarray, np.ndarray, dict]]) -> dict[str, Any]:
        infos: dict[str, Any] = {
            "distance": self._distance.copy(),
            "success": self._success.copy(),
            "rod_dropped": self._dropped.copy(),
            "hazard": self._hazard.copy(),
            "rod_tension": self.worlds.tension.copy(),
            "path_length": self._path_length.copy(),
            "step": self._steps.copy(),
        }
        return self._final_arrays(infos, finals)


def vector_env(
    num_envs: int,
    config: RodBearingConfig | None = None,
    vector: str = "batched",
    workers: int | None = 1,
    **kwargs: Any,
) -> RodBearingVecEnv | RodBearingLoopVecEnv | RodBearingShardedVecEnv:
    """``num_envs`` rod-bearing worlds: ``vector="batched"`` (:class:`RodBearingVecEnv`,
    keyword ``layout``/``worlds_per_space`` too) or ``"loop"`` (:class:`RodBearingLoopVecEnv`).

    ``workers`` (batched only): processes stepping the worlds, the calling one included;
    ``None`` is one per available core. Above one, and with more than one space of worlds,
    the batched env is cut into shards (:class:`aimem_marl.shards.RodBearingShardedVecEnv`,
    the same results bit for bit).
    """
    if vector == "batched":
        from aimem_marl.shards import RodBearingShardedVecEnv, available_cores, shard_ranges

        if isinstance(num_envs, np.integer):
            num_envs = int(num_envs)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs: expected an integer >= 1, got {num_envs!r}")
        wanted = available_cores() if workers is None else workers
        per_space = kwargs.get("worlds_per_space", WORLDS_PER_SPACE)
        if (
            isinstance(per_space, bool)
            or not isinstance(per_space, int | np.integer)
            or per_space < 1
        ):
            raise ValueError(f"worlds_per_space: expected an integer >= 1, got {per_space!r}")
        if isinstance(wanted, int) and len(shard_ranges(num_envs, wanted, per_space)) > 1:
            return RodBearingShardedVecEnv(num_envs, config=config, workers=wanted, **kwargs)
        if not isinstance(wanted, int) or isinstance(wanted, bool) or wanted < 1:
            raise ValueError(f"workers: expected an integer >= 1 or None, got {workers!r}")
        return RodBearingVecEnv(num_envs, config=config, **kwargs)
    if vector == "loop":
        if workers not in (None, 1):
            raise ValueError(
                f"workers: the loop env steps its worlds in this process; expected 1 or None, "
                f"got {workers!r}"
            )
        return RodBearingLoopVecEnv(num_envs, config=config, **kwargs)
    raise ValueError(f"vector: expected one of {VECTORS}, got {vector!r}")
