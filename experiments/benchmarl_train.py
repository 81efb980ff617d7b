"""``aimem train --trainer benchmarl``: BenchMARL's MAPPO or IPPO on the rod-bearing problem.

The same run folder as our own trainer (:mod:`experiments.train`), so ``aimem compare`` reads
both: ``config.json`` (``"trainer": "benchmarl"``, the arguments, the BenchMARL settings they
became), ``curve.csv`` (one row per BenchMARL iteration, the same columns; a loss BenchMARL
does not report is empty), ``curve.png``, ``checkpoints/policy.pt`` (the policy's
``state_dict``), ``summary.json`` and ``REPORT.md`` with a greedy evaluation through the
evaluation harness in the default scenario. The flags are :class:`controllers.baselines.ppo.Args`'
and map onto BenchMARL's (:func:`benchmarl_settings`); the curriculum is
:class:`aimem_marl.integrations.benchmarl.CurriculumRodBearingEnv`'s: every env copy switches to
the default world at its first reset after its share of ``--curriculum-steps``.

Flags with no BenchMARL counterpart (``--value-norm``, ``--feature-norm``, ``--huber-delta``,
``--log-std-init``, ``--checkpoint-every``) are not used: ``config.json``'s ``benchmarl`` entry
is what ran. BenchMARL's own evaluation and loggers are off (the harness evaluates); its
experiment folder is ``OUT/benchmarl/``.
"""

from __future__ import annotations

import argparse
import io
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

from experiments.common import atomic_write_text, claim_run_folder, write_json

BENCHMARL_ALGOS = ("mappo", "ippo")


def require_benchmarl() -> None:
    """Raise ``ValueError`` (one line, exit 2) when the ``benchmarl`` extra is absent."""
    import importlib.util

    if importlib.util.find_spec("benchmarl") is None:
        raise ValueError(
            "--trainer benchmarl: BenchMARL is not installed; "
            "pip install -c constraints.txt '.[benchmarl]'"
        )


def benchmarl_settings(args: Any) -> dict[str, Any]:
    """What ``args`` (:class:`controllers.baselines.ppo.Args`) becomes in BenchMARL."""
    if args.algo not in BENCHMARL_ALGOS:
        raise ValueError(f"--algo: expected one of {BENCHMARL_ALGOS} with --trainer benchmarl")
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


def main(ns: argparse.Namespace) -> int:
    require_benchmarl()
    import benchmarl
    import torch
    import torchrl

    from aimem_marl.integrations.benchmarl import CurveLogger, PolicyController
    from controllers.baselines.ppo import CURVE_FIELDS
    from experiments.evaluate import episode_seeds, evaluate, summarise
    from experiments.train import (
        build_args,
        final_training_stats,
        plot_curve,
        print_outcome,
        report,
        write_curve_csv,
    )

    if ns.resume is not None:
        raise ValueError("--resume: a --trainer benchmarl run cannot be resumed")
    if ns.algo is None or ns.out is None:
        raise ValueError("--algo and --out are required")
    args = build_args(ns)
    settings = benchmarl_settings(args)
    out: Path = ns.out
    label = ns.label or f"BenchMARL {args.algo.upper()}"
    config = {
        "kind": "training",
        "trainer": "benchmarl",
        "label": label,
        "algo": args.algo,
        "args": args.to_dict(),
        "benchmarl": settings,
        "env": args.env_config().to_dict(),
        "curriculum": args.curriculum_config().to_dict() if args.curriculum_steps else None,
        "machine": {
            "cpus": os.cpu_count(),
            "torch": torch.__version__,
            "torchrl": torchrl.__version__,
            "benchmarl": benchmarl.__version__,
            "torch_threads": args.torch_threads,
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
    }
    claim_run_folder(out, "training", config, overwrite=ns.overwrite)
    write_json(out / "config.json", config)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.torch_threads)
    logger = CurveLogger(args.curriculum_steps, CURVE_FIELDS, out / "curve.csv")
    experiment = build_experiment(args, out / "benchmarl", [logger])
    started = time.perf_counter()
    experiment.run()
    wall = time.perf_counter() - started
    rows = logger.rows
    write_curve_csv(out / "curve.csv", rows, CURVE_FIELDS)
    plot_curve(out / "curve.png", rows, f"{label} seed {args.seed}")

    buffer = io.BytesIO()
    torch.save(experiment.policy.state_dict(), buffer)
    from aimem_marl.io import atomic_write_bytes

    checkpoint = atomic_write_bytes(out / "checkpoints" / "policy.pt", buffer.getvalue())
    greedy: dict[str, Any] | None = None
    if ns.eval_episodes > 0:
        continuous = settings["experiment"]["prefer_continuous_actions"]
        controller = PolicyController(experiment.policy, continuous)
        rows_eval, _ = evaluate(
            controller, args.env_config(), episode_seeds(args.seed, ns.eval_episodes)
        )
        greedy = summarise(rows_eval)
    env_steps = int(rows[-1]["env_steps"]) if rows else 0
    final = final_training_stats(rows)
    summary = {
        "trainer": "benchmarl",
        "label": label,
        "algo": args.algo,
        "seed": args.seed,
        "env_steps": env_steps,
        "wall_time_s": wall,
        "frames_per_s": env_steps / wall if wall > 0 else math.nan,
        "agent_steps_per_s": 2 * env_steps / wall if wall > 0 else math.nan,
        "torch_threads": args.torch_threads,
        "final_training": final,
        "greedy_evaluation": greedy,
        "checkpoint": str(checkpoint),
    }
    write_json(out / "summary.json", summary)
    atomic_write_text(out / "REPORT.md", report(args, summary, rows, title=label))
    print(
        f"throughput: {summary['frames_per_s']:.0f} env frames/s over {env_steps} frames in "
        f"{wall / 60:.1f} min (BenchMARL {benchmarl.__version__}, TorchRL "
        f"{torchrl.__version__}), {args.torch_threads} torch thread(s)"
    )
    print_outcome(args, rows, final, greedy, out)
    return 0
