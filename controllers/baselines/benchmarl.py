"""BenchMARL's MAPPO and IPPO: the experiment that our training arguments become, and a trained
policy loaded back from its run folder.

``aimem train --trainer benchmarl`` (:mod:`experiments.benchmarl_train`) builds and runs the
experiment; ``aimem evaluate --controller benchmarl --checkpoint RUN`` rebuilds the same
experiment from ``RUN/config.json`` and loads ``RUN/checkpoints/policy.pt`` into its policy
(:func:`load_policy`). Needs the ``benchmarl`` extra; BenchMARL and TorchRL are imported only
when an experiment is built.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from controllers.baselines.ppo import Args

BENCHMARL_ALGOS = ("mappo", "ippo")
# Where a --trainer benchmarl run keeps its policy's state_dict.
POLICY_FILE = Path("checkpoints") / "policy.pt"


def require_benchmarl(flag: str = "--trainer benchmarl") -> None:
    """Raise ``ValueError`` (one line, exit 2) naming ``flag`` when the ``benchmarl`` extra is
    absent."""
    import importlib.util

    if importlib.util.find_spec("benchmarl") is None:
        raise ValueError(
            f"{flag}: BenchMARL is not installed; pip install -c constraints.txt '.[benchmarl]'"
        )


def benchmarl_settings(args: Any) -> dict[str, Any]:
    """What ``args`` (:class:`controllers.baselines.ppo.Args`) becomes in BenchMARL."""
    if args.algo not in BENCHMARL_ALGOS:
        raise ValueError(f"--algo: expected one of {BENCHMARL_ALGOS} with --trainer benchmarl")
    # Options of our trainer that BenchMARL's has no counterpart for: refused, not recorded
    # as if they had been applied.
    for flag, used in (
        ("--antigen", args.antigen),
        ("--reward objective", args.reward != "env"),
        ("--vector loop", args.vector != "batched"),
    ):
        if used:
            raise ValueError(f"{flag}: not available with --trainer benchmarl")
    frames = args.num_envs * args.num_steps
    iterations = math.ceil(args.total_steps / frames)
    return {
        "experiment": {
            "sampling_device": "cpu",
            "train_device": "cpu",
            "buffer_device": "cpu",
            "prefer_continuous_actions": args.env_config().action_type == "continuous",
            "gamma": args.gamma,
            "lr": args.lr,
            "adam_eps": args.adam_eps,
            "clip_grad_norm": True,
            "clip_grad_val": args.max_grad_norm,
            "max_n_iters": iterations,
            "max_n_frames": iterations * frames,
            "on_policy_collected_frames_per_batch": frames,
            "on_policy_n_envs_per_worker": args.num_envs,
            "on_policy_n_minibatch_iters": args.update_epochs,
            "on_policy_minibatch_size": max(1, frames // args.num_minibatches),
            "evaluation": False,
            "render": False,
            "loggers": [],
            "create_json": False,
            "checkpoint_at_end": False,
        },
        "algorithm": {
            "clip_epsilon": args.clip_coef,
            "entropy_coef": args.ent_coef,
            "critic_coef": args.vf_coef,
            "lmbda": args.gae_lambda,
        },
        "model": {"num_cells": [args.hidden, args.hidden]},
        "task": {
            **args.env,
            "curriculum_steps": args.curriculum_steps,
            "curriculum_env": dict(args.curriculum_env),
        },
    }


def build_experiment(args: Any, save_folder: Path, callbacks: list[Any]) -> Any:
    """The BenchMARL ``Experiment`` of ``args`` (see :func:`benchmarl_settings`)."""
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from aimem_marl.integrations.benchmarl import RodBearingTask

    settings = benchmarl_settings(args)
    config = ExperimentConfig.get_from_yaml()
    for key, value in settings["experiment"].items():
        setattr(config, key, value)
    save_folder.mkdir(parents=True, exist_ok=True)
    config.save_folder = str(save_folder)
    algorithm = (MappoConfig if args.algo == "mappo" else IppoConfig).get_from_yaml()
    for key, value in settings["algorithm"].items():
        setattr(algorithm, key, value)
    model = MlpConfig.get_from_yaml()
    critic = MlpConfig.get_from_yaml()
    for m in (model, critic):
        m.num_cells = settings["model"]["num_cells"]
    return Experiment(
        task=RodBearingTask.RODBEARING.get_task(settings["task"]),
        algorithm_config=algorithm,
        model_config=model,
        critic_model_config=critic,
        seed=args.seed,
        config=config,
        callbacks=callbacks,
    )


# ------------------------------------------------------------------ run folders
def run_folder(path: str | os.PathLike[str]) -> Path | None:
    """The ``--trainer benchmarl`` run folder of ``path`` (the folder itself or its
    :data:`POLICY_FILE`), or None where ``path`` is neither (a run of our own trainer, a
    ``.pt`` file elsewhere). A run folder's ``config.json`` that is there but not JSON is
    refused (ValueError naming it): it cannot say which trainer wrote the run."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent.parent
    if not path.is_dir() and Path(*path.parts[-2:]) != POLICY_FILE:
        return None
    where = folder / "config.json"
    try:
        text = where.read_text()
    except OSError:
        return None
    try:
        config = json.loads(text)
    except ValueError as error:
        raise ValueError(f"{where}: not JSON ({error}); expected a training run's config") from None
    return folder if isinstance(config, dict) and config.get("trainer") == "benchmarl" else None


def run_args(folder: Path) -> Args:
    """The training arguments of the run in ``folder`` (its ``config.json``'s ``args``)."""
    from controllers.baselines.ppo import _args_from

    path = folder / "config.json"
    return _args_from(json.loads(path.read_text()), path)


def run_env_steps(folder: Path) -> int:
    """The env steps the run in ``folder`` trained for (its ``summary.json``)."""
    path = folder / "summary.json"
    try:
        steps = json.loads(path.read_text())["env_steps"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ValueError(f"{path}: no env_steps of a finished run ({error})") from error
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ValueError(f"{path}: env_steps is {steps!r}, expected an integer >= 0")
    return steps


def load_policy(folder: Path) -> tuple[Args, Any]:
    """``(args, policy)`` of the ``--trainer benchmarl`` run in ``folder``: the experiment of
    its ``config.json`` rebuilt (in a scratch folder) and :data:`POLICY_FILE` loaded into its
    policy, read with ``weights_only=True`` and checked key by key, shape by shape (a file
    that does not fit raises one line naming it)."""
    from controllers.baselines.ppo import _load_module_state, _torch_load

    require_benchmarl("--controller benchmarl")
    args = run_args(folder)
    path = folder / POLICY_FILE
    state = _torch_load(path, "BenchMARL policy")
    with tempfile.TemporaryDirectory(prefix="aimem-benchmarl-") as scratch:
        experiment = build_experiment(args, Path(scratch), [])
    policy = experiment.policy
    _load_module_state(policy, state, path, "policy")
    policy.eval()
    return args, policy
