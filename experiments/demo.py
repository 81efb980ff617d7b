"""``aimem demo``: rod-bearing episodes with their GIFs and metrics.

``--controller joint`` (the paper's) or ``per-robot`` (``--memory shared|private``) runs a
primary-response episode with an empty memory, then a secondary-response episode with the
memory it built; ``--controller oracle|random`` runs one episode of a reference policy.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

import aimem_marl
from controllers.reference import OracleController, RandomPolicy
from controllers.teams import JointTeamController, PerRobotController
from experiments.common import EpisodeResult, run_episode, write_gif, write_json

HELP = "Run a primary then a secondary immune episode (or a reference policy); write GIFs."
CONTROLLERS = ("joint", "per-robot", "oracle", "random")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", choices=CONTROLLERS, default="joint")
    parser.add_argument(
        "--memory",
        choices=("shared", "private"),
        default="shared",
        help="per-robot controller: one memory for both robots, or one each",
    )
    parser.add_argument(
        "--seeding",
        choices=("independent", "common"),
        default="independent",
        help="per-robot controller: each robot's network its own generator, or one seed for both",
    )
    parser.add_argument("--start", default="N", help="N, E, S, W, cardinal or random")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-cycles", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))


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
    result, frames = run_episode(env, policy, seed=seed, record=True, on_step=on_step, title=label)
    result.extra["disagreement_steps"] = disagreements
    bar.close()
    return result, frames


def failure_reason(
    result: EpisodeResult, disagreements: list[int], args: argparse.Namespace, grip_time: float
) -> str:
    """Why an episode failed, in one line, with what to try (empty for a success).

    ``disagreements``: the steps on which the robots executed different actions."""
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
        if args.controller == "per-robot" and args.seeding == "independent":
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
    env = aimem_marl.parallel_env(
        render_mode="rgb_array", start=args.start, max_cycles=args.max_cycles
    )
    name = args.controller if args.controller != "per-robot" else f"per-robot-{args.memory}"
    if args.controller == "joint":
        policy: Any = JointTeamController(env, seed=args.seed)
    elif args.controller == "per-robot":
        policy = PerRobotController(env, seed=args.seed, memory=args.memory, seeding=args.seeding)
    elif args.controller == "oracle":
        policy = OracleController(env)
    else:
        policy = RandomPolicy(env, seed=args.seed)
    phases = ("primary", "secondary") if args.controller in ("joint", "per-robot") else ("episode",)
    summary: dict[str, Any] = {"controller": name, "seed": args.seed, "start": args.start}
    for phase in phases:
        title = f"{name} controller" + (f", {phase} response" if phase != "episode" else "")
        result, frames = _episode(env, policy, args.seed, title)
        disagreements = result.extra.pop("disagreement_steps")
        gif = write_gif(args.out / f"{name}_{phase}.gif", frames, fps=env.metadata["render_fps"])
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
        reason = failure_reason(result, disagreements, args, env.config.grip_time)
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
    path = write_json(args.out / f"{name}_metrics.json", summary)
    print(f"wrote {args.out}/{name}_*.gif and {path}")
    return 0
