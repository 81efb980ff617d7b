"""``aimem/RodBearing-v0`` as a BenchMARL task (through TorchRL's ``PettingZooWrapper``).

Needs the ``benchmarl`` extra (``pip install -c constraints.txt '.[benchmarl]'``); importing
this module without it raises an ``ImportError`` that says so. The base package never imports
it.

Use it as any BenchMARL task (the README has a runnable example)::

    from aimem_marl.integrations.benchmarl import RodBearingTask

    task = RodBearingTask.RODBEARING.get_task({"max_cycles": 100})  # RodBearingConfig fields
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), ...)
    experiment.run()

The task:

* takes a dict of :class:`aimem_marl.config.RodBearingConfig` fields as its config
  (validated when the task is made: an unknown or bad field raises ``ValueError`` naming it);
  ``action_type`` is set by BenchMARL's choice of discrete or continuous actions
  (``ExperimentConfig.prefer_continuous_actions`` and the algorithm), not by the config;
* supports discrete (``Discrete(4)``, Table I) and continuous (wheel speeds) actions;
* gives the env's ``state()`` (23 floats) as the global state for centralised critics
  (MAPPO, MADDPG, QMIX, ...) and the flat infos as ``("robot", "info", ...)``;
* one agent group ``"robot"`` with ``robot_0`` and ``robot_1``;
* with ``curriculum_steps`` > 0 in the config, trains first in a forgiving world (the config
  updated by ``curriculum_env``, default ``{"grip_time": 1e9}``: a rod that is never dropped):
  each env copy switches to the configured world at its first reset after its share
  (``ceil(curriculum_steps / num_envs)``) of steps (:class:`CurriculumRodBearingEnv`); the
  evaluation env BenchMARL makes follows the same rule;
* seeds each env copy it makes differently: the k-th env made by one task object (BenchMARL
  makes the evaluation env first, then the training copies) gets ``seed + k``, so the copies
  draw different start sequences. Copies made in worker processes
  (``ExperimentConfig.parallel_collection=True``) each count from their own copy of the task
  and so share seeds; the default serial collection does not.

:meth:`RodBearingClass.log_info` adds the training episodes' success rate, rod drops and length
to BenchMARL's logs.
"""

from __future__ import annotations

import copy
import csv
import io
import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

try:
    import torch
    from benchmarl.environments.common import Task, TaskClass
    from benchmarl.experiment.callback import Callback
    from tensordict import TensorDictBase
    from torchrl.data import Composite
    from torchrl.envs import EnvBase, PettingZooWrapper
except ImportError as error:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "aimem_marl.integrations.benchmarl needs BenchMARL: "
        "pip install -c constraints.txt '.[benchmarl]'"
    ) from error

from aimem_marl.config import RodBearingConfig
from aimem_marl.io import atomic_write_bytes
from aimem_marl.rod_bearing import AGENTS, RodBearingEnv

GROUP = "robot"
"""TorchRL's agent group of ``robot_0`` and ``robot_1`` (the name before the underscore)."""


CURRICULUM_KEYS = ("curriculum_steps", "curriculum_env")
"""Task-config keys that are not :class:`RodBearingConfig` fields."""
DEFAULT_CURRICULUM_ENV: dict[str, Any] = {"grip_time": 1e9}
# What a curriculum world may not change: the spaces and the episode length.
_FIXED_BY_CURRICULUM = ("action_type", "arena_size", "max_wheel_speed", "max_cycles")


def task_config(config: dict[str, Any] | None) -> dict[str, Any]:
    """The task's config (a copy), validated: ``RodBearingConfig`` fields plus
    :data:`CURRICULUM_KEYS`; a bad field raises ``ValueError`` naming it."""
    config = dict(config or {})
    steps = config.get("curriculum_steps", 0)
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
        raise ValueError(f"task config curriculum_steps: expected an integer >= 0, got {steps!r}")
    forgiving = config.get("curriculum_env", DEFAULT_CURRICULUM_ENV)
    if not isinstance(forgiving, dict):
        raise ValueError(
            f"task config curriculum_env: expected a dict of RodBearingConfig fields, "
            f"got {forgiving!r}"
        )
    env_fields = {k: v for k, v in config.items() if k not in CURRICULUM_KEYS}
    RodBearingConfig.from_kwargs(**env_fields)
    RodBearingConfig.from_kwargs(**{**env_fields, **forgiving})
    return config


class CurriculumRodBearingEnv(RodBearingEnv):
    """A rod-bearing env that plays ``forgiving`` until it has taken ``steps`` steps, then
    ``main`` from its next reset on (an episode never changes world midway)."""

    def __init__(
        self,
        main: RodBearingConfig,
        forgiving: RodBearingConfig,
        steps: int,
        render_mode: str | None = None,
    ) -> None:
        for name in _FIXED_BY_CURRICULUM:
            if getattr(forgiving, name) != getattr(main, name):
                raise ValueError(
                    f"curriculum_env: {name} must stay {getattr(main, name)!r}, "
                    f"got {getattr(forgiving, name)!r}"
                )
        super().__init__(render_mode=render_mode, config=forgiving if steps > 0 else main)
        self.main_config = main
        self.curriculum_left = steps

    @property
    def in_curriculum(self) -> bool:
        """Whether the current episode is played in the forgiving world."""
        return self.config is not self.main_config

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if self.curriculum_left <= 0:
            self.config = self.main_config
        return super().reset(seed=seed, options=options)

    def step(self, actions: dict[str, Any]) -> tuple[Any, ...]:
        self.curriculum_left -= 1
        return super().step(actions)


def torchrl_env(
    config: dict[str, Any] | None = None,
    continuous_actions: bool = False,
    seed: int | None = None,
    device: Any = "cpu",
    render_mode: str | None = None,
    num_envs: int = 1,
) -> PettingZooWrapper:
    """One TorchRL env of the rod-bearing problem, with the global state and flat infos.

    ``config`` is a task config (:func:`task_config`); a curriculum's steps are shared
    among ``num_envs`` copies.
    """
    fields = task_config(config)
    steps = fields.pop("curriculum_steps", 0)
    forgiving = fields.pop("curriculum_env", DEFAULT_CURRICULUM_ENV)
    fields["action_type"] = "continuous" if continuous_actions else "discrete"
    main = RodBearingConfig.from_kwargs(**fields)
    env = CurriculumRodBearingEnv(
        main,
        RodBearingConfig.from_kwargs(**{**fields, **forgiving}),
        math.ceil(steps / max(1, num_envs)),
        render_mode=render_mode,
    )
    return PettingZooWrapper(
        env,
        return_state=True,
        categorical_actions=True,
        use_mask=False,
        seed=seed,
        device=device,
    )


class RodBearingClass(TaskClass):
    """BenchMARL's task class of ``aimem/RodBearing-v0`` (see the module docstring)."""

    def __init__(self, name: str, config: dict[str, Any] | None) -> None:
        super().__init__(name=name, config=task_config(config))
        self._made = 0

    def get_env_fun(
        self,
        num_envs: int,
        continuous_actions: bool,
        seed: int | None,
        device: Any,
    ) -> Callable[[], EnvBase]:
        config = copy.deepcopy(self.config)

        def make() -> EnvBase:
            copy_seed = None if seed is None else seed + self._made
            self._made += 1
            return torchrl_env(config, continuous_actions, copy_seed, device, "rgb_array", num_envs)

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return True

    def max_steps(self, env: EnvBase) -> int:
        fields = {k: v for k, v in self.config.items() if k not in CURRICULUM_KEYS}
        return RodBearingConfig.from_kwargs(**fields).max_cycles

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return env.group_map

    def _only(self, env: EnvBase, keep: str) -> Composite:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for key in list(spec[group].keys()):
                if key != keep:
                    del spec[group][key]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._only(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return self._only(env, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "aimem"

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        stats = episode_stats(batch)
        if not stats["episodes"]:
            return {}
        return {
            "aimem/success_rate": stats["success_rate"],
            "aimem/rod_drop_rate": stats["rod_drop_rate"],
            "aimem/episode_length": stats["episode_length"],
        }


class RodBearingTask(Task):
    """BenchMARL's enum of the rod-bearing tasks: one, ``RODBEARING``."""

    RODBEARING = None

    @staticmethod
    def associated_class() -> type[RodBearingClass]:
        return RodBearingClass

    def get_from_yaml(self, path: str | None = None) -> RodBearingClass:
        """The task with the env's defaults, or with the ``RodBearingConfig`` fields of a YAML."""
        if path is None:
            return RodBearingClass(name=self.name, config={})
        from benchmarl.utils import _read_yaml_config

        return RodBearingClass(name=self.name, config=_read_yaml_config(path))


def episode_stats(batch: TensorDictBase) -> dict[str, float]:
    """Training episodes that ended in a collected batch: count, success, drops, return, length.

    ``batch`` is a BenchMARL/TorchRL collection (``(..., time)``) with
    ``("next", "robot", "info", ...)`` and, where :class:`torchrl.envs.RewardSum` ran,
    ``("next", "robot", "episode_reward")``. The reward is the team's, so robot 0's is read.
    """
    done = batch.get(("next", "done")).reshape(batch.shape)
    info = batch.get(("next", GROUP, "info"))
    ended = done.nonzero(as_tuple=True)
    count = int(done.sum())
    if not count:
        return {
            "episodes": 0,
            "success_rate": float("nan"),
            "rod_drop_rate": float("nan"),
            "episode_return": float("nan"),
            "episode_length": float("nan"),
        }

    def at_end(value: torch.Tensor) -> torch.Tensor:
        return value[ended][:, 0].float()

    reward_key = ("next", GROUP, "episode_reward")
    returns = (
        at_end(batch.get(reward_key)).reshape(count, -1)[:, 0]
        if reward_key in batch.keys(True)
        else torch.full((count,), float("nan"))
    )
    return {
        "episodes": count,
        "success_rate": float(at_end(info["success"]).mean()),
        "rod_drop_rate": float(at_end(info["rod_dropped"]).mean()),
        "episode_return": float(returns.mean()),
        "episode_length": float(at_end(info["step"]).mean()),
    }


class PolicyController:
    """A trained BenchMARL/TorchRL policy as an aimem controller (``policy(observations,
    infos) -> actions``), acting deterministically (the mode of its distribution).

    ``policy`` reads ``("robot", "observation")`` (2 x 15) and writes ``("robot", "action")``.
    """

    def __init__(self, policy: Any, continuous: bool) -> None:
        self.policy = policy
        self.continuous = continuous

    def reset(self) -> None:
        """Stateless (an MLP policy): nothing to reset."""

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, Any]:
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        obs = torch.as_tensor(np.stack([observations[a] for a in AGENTS]), dtype=torch.float32)
        data = TensorDict({GROUP: TensorDict({"observation": obs}, batch_size=[len(AGENTS)])})
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            action = self.policy(data).get((GROUP, "action"))
        if self.continuous:
            return {a: action[i].numpy().astype(np.float32) for i, a in enumerate(AGENTS)}
        return {a: int(action[i]) for i, a in enumerate(AGENTS)}


# Learning-curve columns our trainer logs that BenchMARL's PPO losses report under other names.
LOSS_KEYS = {
    "policy_loss": "loss_objective",
    "value_loss": "loss_critic",
    "entropy": "entropy",
    "approx_kl": "kl_approx",
    "clip_fraction": "clip_fraction",
}


class CurveLogger(Callback):
    """A BenchMARL callback: one learning-curve row per iteration (``rows``), rewritten to
    ``path`` as CSV every ``every`` rows when given.

    A row has ``iteration``, ``phase`` (``"curriculum"`` while fewer than
    ``curriculum_steps`` frames had been collected before the batch, else ``"main"``),
    ``env_steps`` (frames so far), ``wall_time_s``, the batch's ended training episodes
    (:func:`episode_stats`), the mean PPO losses (:data:`LOSS_KEYS`) and ``frames_per_s``.
    """

    def __init__(
        self,
        curriculum_steps: int = 0,
        fields: tuple[str, ...] | None = None,
        path: str | os.PathLike[str] | None = None,
        every: int = 10,
    ) -> None:
        super().__init__()
        self.curriculum_steps = curriculum_steps
        self.fields = fields
        self.path = path
        self.every = every
        self.rows: list[dict[str, Any]] = []
        self.env_steps = 0
        self._start: float | None = None
        self._pending: dict[str, Any] = {}

    def on_setup(self) -> None:
        self._start = time.perf_counter()

    def on_batch_collected(self, batch: TensorDictBase) -> None:
        phase = "curriculum" if self.env_steps < self.curriculum_steps else "main"
        self.env_steps += batch.numel()
        stats = episode_stats(batch)
        self._pending = {
            "phase": phase,
            "env_steps": self.env_steps,
            "episodes": stats["episodes"],
            "episode_return": stats["episode_return"],
            "success_rate": stats["success_rate"],
            "episode_length": stats["episode_length"],
        }

    def on_train_end(self, training_td: TensorDictBase, group: str) -> None:
        wall = time.perf_counter() - (self._start or time.perf_counter())
        row: dict[str, Any] = {"iteration": len(self.rows), **self._pending}
        for column, key in LOSS_KEYS.items():
            row[column] = (
                float(training_td.get(key).float().mean())
                if key in training_td.keys()
                else math.nan
            )
        row["wall_time_s"] = wall
        row["frames_per_s"] = self.env_steps / wall if wall > 0 else math.nan
        if self.fields is not None:
            row = {name: row.get(name, math.nan) for name in self.fields}
        self.rows.append(row)
        if self.path is not None and len(self.rows) % self.every == 0:
            self.write()

    def write(self) -> None:
        """Write ``rows`` to ``path`` as CSV, atomically."""
        if self.path is None or not self.rows:
            return
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=list(self.rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(self.rows)
        atomic_write_bytes(self.path, buffer.getvalue().encode("utf-8"))
