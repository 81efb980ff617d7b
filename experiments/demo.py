"""``aimem demo``: rod-bearing episodes with their GIFs and metrics.

``--controller joint`` (the paper's) or ``per-robot`` (``--memory shared|private``) runs a
primary-response episode with an empty memory, then a secondary-response episode with the
memory it built; ``--controller oracle|random`` runs one episode of a reference policy.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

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

    def on_step(actions: Any, rewards: Any, infos: Any) -> None:
        if observe is not None:
            observe(actions, rewards, infos)
        bar.update()

    if hasattr(policy, "reset"):
        policy.reset()
    result, frames = run_episode(env, policy, seed=seed, record=True, on_step=on_step)
    bar.close()
    return result, frames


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
        result, frames = _episode(env, policy, args.seed, f"{name} {phase}")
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
        summary[phase] = {**metrics, "distances": result.distances, "gif": gif.name}
        print(line)
    env.close()
    summary["config"] = env.config.to_dict()
    path = write_json(args.out / f"{name}_metrics.json", summary)
    print(f"wrote {args.out}/{name}_*.gif and {path}")
    return 0
