"""``aimem demo``: rod-bearing episodes with their GIFs and metrics.

``--controller NAME`` is any controller of the registry (:mod:`controllers`) that needs no
checkpoint. An immune controller (``joint-immune``, the paper's, ``joint-table``,
``per-robot-shared``, ...) runs a primary-response episode with an empty memory, then a
secondary-response episode with the memory it built; a reference policy (``oracle``,
``random``) runs one episode. ``joint`` and ``per-robot`` (with ``--memory``) are kept as
short names. ``--immune FIELD=VALUE`` changes the immune controller's
:class:`~controllers.teams.ImmuneConfig` (dotted for nested fields: ``network.k4=2``); the
run's ``config.json`` records it.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import aimem_marl
from controllers import REGISTRY, controller_names, finisher, make_controller
from experiments.common import (
    EpisodeResult,
    add_immune_argument,
    add_overwrite_argument,
    check_seed,
    immune_config,
    parse_overrides,
    run_episode,
    staged_run_folder,
    write_gif,
    write_json,
)

HELP = "Run a primary then a secondary immune episode (or a reference policy); write GIFs."
ALIASES = ("joint", "per-robot")
CONTROLLERS = ALIASES + tuple(n for n in controller_names() if REGISTRY[n].kind != "learner")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", choices=CONTROLLERS, default="joint-immune")
    parser.add_argument(
        "--memory",
        choices=("shared", "private", "lossy"),
        default=None,
        help="--controller per-robot: one memory for both robots (shared; what per-robot "
        "plays without --memory), one each (private), or one each with each write copied to "
        "the partner with probability 0.5 (lossy)",
    )
    parser.add_argument(
        "--seeding",
        choices=("independent", "common"),
        default=None,
        help="per-robot controllers: each robot's network its own generator, or one seed for "
        "both (default: the controller's own)",
    )
    add_immune_argument(parser)
    parser.add_argument("--start", default="N", help="N, E, S, W, cardinal or random")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-cycles", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))
    add_overwrite_argument(parser)


def resolve_name(controller: str, memory: str | None) -> str:
    """The registry name of ``--controller`` (``joint`` / ``per-robot`` are short names);
    ``--memory`` belongs to ``per-robot`` alone (any other name says its memory itself)."""
    if memory is not None and controller != "per-robot":
        raise ValueError(
            f"--memory {memory}: only with --controller per-robot (--controller {controller} "
            "has its memory in its name)"
        )
    if controller == "joint":
        return "joint-immune"
    if controller == "per-robot":
        return f"per-robot-{memory or 'shared'}"
    return controller


def _episode(env: Any, policy: Any, seed: int, label: str) -> tuple[EpisodeResult, list]:
    bar = tqdm(total=env.config.max_cycles, desc=label, unit="step", leave=False)
    observe = getattr(policy, "observe", None)
    disagreements: list[int] = []

    def on_step(actions: Any, rewards: Any, infos: Any) -> None:
        if observe is not None:
            observe(actions, rewards, infos)
        values = [np.asarray(a) for a in actions.values()]
        if any(not np.array_equal(values[0], v) for v in values[1:]):
            disagreements.append(int(next(iter(infos.values()))["step"]))
        bar.update()

    if hasattr(policy, "reset"):
        policy.reset()
    result, frames = run_episode(
        env,
        policy,
        seed=seed,
        record=True,
        on_step=on_step,
        title=label,
        on_end=finisher(policy),
    )
    result.extra["disagreement_steps"] = disagreements
    bar.close()
    return result, frames


def failure_reason(
    result: EpisodeResult, disagreements: list[int], grip_time: float, seeding: str | None
) -> str:
    """Why an episode failed, in one line, with what to try (empty for a success).

    ``disagreements``: the steps on which the robots executed different actions; ``seeding``:
    a per-robot controller's (``None`` for others)."""
    if result.success:
        return ""
    if result.rod_dropped:
        recent = [k for k in disagreements if k > result.steps - 5]
        why = (
            f"the robots disagreed (different behaviours on step(s) "
            f"{', '.join(map(str, recent))}), and the rod's joints carried the conflict for "
            f"longer than grip_time ({grip_time} s)"
            if recent
            else f"the rod's joints were over tension_limit for longer than grip_time "
            f"({grip_time} s)"
        )
        line = f"rod dropped at step {result.steps}: {why}"
        if seeding == "independent":
            line += (
                "; try --seeding common (both robots' networks from one seed, so they break "
                "ties alike)"
            )
        return line
    if result.hazard:
        return f"a robot or the rod's centre entered a hazard at step {result.steps}"
    return (
        f"max_cycles ({result.steps} steps) reached {result.final_distance:.3f} m from the "
        "target; try --max-cycles"
    )


def main(args: argparse.Namespace) -> int:
    check_seed(args.seed)
    if args.max_cycles < 1:
        raise ValueError(f"--max-cycles: expected an integer >= 1, got {args.max_cycles}")
    name = resolve_name(args.controller, args.memory)
    spec = REGISTRY[name]
    immune = immune_config(args.immune) if args.immune else None
    if immune is not None and spec.kind != "immune":
        raise ValueError(f"--immune: --controller {name} is not an immune controller")
    try:
        env = aimem_marl.parallel_env(
            render_mode="rgb_array", start=args.start, max_cycles=args.max_cycles
        )
    except ValueError as error:
        if str(error).startswith("RodBearingConfig.start"):
            raise ValueError(f"--start: {error}") from error
        raise
    options: dict[str, Any] = {}
    if args.seeding is not None:
        if "seeding" not in spec.options:
            raise ValueError(f"--seeding: --controller {name} takes no seeding")
        options["seeding"] = args.seeding
    policy = make_controller(name, env, seed=args.seed, immune=immune, **options)
    run_config = {
        "kind": "demo",
        "controller": name,
        "options": {**spec.options, **options},
        "seed": args.seed,
        "start": args.start,
        "env": env.config.to_dict(),
        "immune_overrides": parse_overrides(args.immune, "--immune"),
        "immune": dataclasses.asdict(policy.config) if spec.kind == "immune" else None,
    }
    # Written whole into a hidden sibling, then renamed into place (refused first where
    # --out holds another run), as evaluate's folders are.
    with staged_run_folder(args.out, "demo", run_config, args.overwrite) as folder:
        path = _play(args, env, policy, name, spec, options, folder)
        write_json(folder / "config.json", run_config)
    print(f"wrote {args.out}/{name}_*.gif, config.json and {args.out / path.name}")
    return 0


def _play(
    args: argparse.Namespace,
    env: Any,
    policy: Any,
    name: str,
    spec: Any,
    options: dict[str, Any],
    folder: Path,
) -> Path:
    """The demo's episodes, their GIFs and metrics written into ``folder``; the metrics' path."""
    phases = ("primary", "secondary") if spec.learns_online else ("episode",)
    summary: dict[str, Any] = {"controller": name, "seed": args.seed, "start": args.start}
    for phase in phases:
        title = f"{name} controller" + (f", {phase} response" if phase != "episode" else "")
        result, frames = _episode(env, policy, args.seed, title)
        disagreements = result.extra.pop("disagreement_steps")
        gif = write_gif(folder / f"{name}_{phase}.gif", frames, fps=env.metadata["render_fps"])
        metrics = result.summary()
        line = (
            f"{name} {phase:9s} start={result.start} success={result.success} "
            f"steps={result.steps} D_increases={result.distance_increases} "
            f"path={result.path_length:.2f} m final_D={result.final_distance:.3f} m "
            f"rod_dropped={result.rod_dropped}"
        )
        if hasattr(policy, "memory_size"):
            counts = policy.counts()
            metrics.update(memory_size=policy.memory_size(), **counts)
            line += (
                f" memory_size={policy.memory_size()} "
                f"decisions(memory/network)={counts['memory']}/{counts['network']}"
            )
        seeding = {**spec.options, **options}.get("seeding")
        reason = failure_reason(result, disagreements, env.config.grip_time, seeding)
        summary[phase] = {
            **metrics,
            "distances": result.distances,
            "gif": gif.name,
            "disagreement_steps": disagreements,
            "failure": reason or None,
        }
        print(line)
        if reason:
            print(f"  {name} {phase} failed: {reason}")
    env.close()
    summary["config"] = env.config.to_dict()
    return write_json(folder / f"{name}_metrics.json", summary)
