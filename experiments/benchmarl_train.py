"""``aimem train --trainer benchmarl``: BenchMARL's MAPPO or IPPO on the rod-bearing problem.

The same run folder as our own trainer (:mod:`experiments.train`), so ``aimem compare`` reads
both: ``config.json`` (``"trainer": "benchmarl"``, the arguments, the BenchMARL settings they
became), ``curve.csv`` (one row per BenchMARL iteration, the same columns; a loss BenchMARL
does not report is empty), ``curve.png``, ``checkpoints/policy.pt`` (the policy's
``state_dict``; ``aimem evaluate --controller benchmarl --checkpoint OUT`` loads it back,
:func:`controllers.baselines.benchmarl.load_policy`), ``summary.json`` and ``REPORT.md`` with a
greedy evaluation through the evaluation harness in the default scenario. The flags are
:class:`controllers.baselines.ppo.Args`' and map onto BenchMARL's
(:func:`controllers.baselines.benchmarl.benchmarl_settings`); the curriculum is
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
import sys
import time
from pathlib import Path
from typing import Any

from controllers.baselines.benchmarl import (
    POLICY_FILE,
    benchmarl_settings,
    build_experiment,
    require_benchmarl,
)
from experiments.common import (
    atomic_write_text,
    claim_run_folder,
    settle_replaced,
    write_json,
)


def main(ns: argparse.Namespace) -> int:
    require_benchmarl()
    import benchmarl
    import torch
    import torchrl

    from experiments.train import build_args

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
    created = not out.exists()
    replaced = claim_run_folder(out, "training", config, overwrite=ns.overwrite)
    if replaced is not None:
        print(
            f"aimem train: --overwrite: the run that was in {out} is kept in {replaced} "
            "until this one has written its summary",
            file=sys.stderr,
        )
    try:
        return _run(ns, args, settings, config, out, created, label)
    finally:
        # A BenchMARL run cannot be resumed: the replaced run goes once this one is done.
        settle_replaced(out, replaced, kept=(out / "summary.json").is_file())


def _run(
    ns: argparse.Namespace,
    args: Any,
    settings: dict[str, Any],
    config: dict[str, Any],
    out: Path,
    created: bool,
    label: str,
) -> int:
    """Train, evaluate and report the run claimed in ``out`` (:func:`main`)."""
    import benchmarl
    import torch
    import torchrl

    from aimem_marl.integrations.benchmarl import CurveLogger, PolicyController
    from controllers.baselines.ppo import CURVE_FIELDS
    from experiments.evaluate import episode_seeds, evaluate, summarise
    from experiments.train import (
        _discard_unstarted,
        final_training_stats,
        plot_curve,
        print_outcome,
        report,
        write_curve_csv,
    )

    write_json(out / "config.json", config)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.torch_threads)
    logger = CurveLogger(args.curriculum_steps, CURVE_FIELDS, out / "curve.csv")
    try:
        experiment = build_experiment(args, out / "benchmarl", [logger])
        started = time.perf_counter()
        experiment.run()
    except Exception:
        # BenchMARL's own checks (or anything before its first iteration) refused the run:
        # no config.json is left to make the same folder another configuration's.
        if not logger.rows:
            _discard_unstarted(out, created, folders=("benchmarl",))
        raise
    wall = time.perf_counter() - started
    rows = logger.rows
    write_curve_csv(out / "curve.csv", rows, CURVE_FIELDS)
    plot_curve(out / "curve.png", rows, f"{label} seed {args.seed}")

    buffer = io.BytesIO()
    torch.save(experiment.policy.state_dict(), buffer)
    from aimem_marl.io import atomic_write_bytes

    checkpoint = atomic_write_bytes(out / POLICY_FILE, buffer.getvalue())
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
