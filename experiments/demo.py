"""``aimem demo``: rod-bearing episodes with their GIFs and metrics."""

from __future__ import annotations

import argparse
from pathlib import Path

from tqdm import tqdm

import aimem_marl
from controllers.reference import OracleController, RandomPolicy
from experiments.common import run_episode, write_gif, write_json

HELP = "Run one rod-bearing episode (oracle or random policy), write its GIF and print its metrics."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", choices=("oracle", "random"), default="oracle")
    parser.add_argument("--start", default="N", help="N, E, S, W, cardinal or random")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-cycles", type=int, default=300)
    parser.add_argument("--out", type=Path, default=Path("runs/demo"))


def main(args: argparse.Namespace) -> int:
    env = aimem_marl.parallel_env(
        render_mode="rgb_array", start=args.start, max_cycles=args.max_cycles
    )
    policy = OracleController(env) if args.policy == "oracle" else RandomPolicy(env, seed=args.seed)
    bar = tqdm(total=args.max_cycles, desc=f"demo ({args.policy})", unit="step", leave=False)
    result, frames = run_episode(
        env, policy, seed=args.seed, record=True, on_step=lambda *_: bar.update()
    )
    bar.close()
    env.close()
    gif = write_gif(args.out / f"episode_{args.policy}.gif", frames, fps=env.metadata["render_fps"])
    metrics = result.summary()
    write_json(
        args.out / "metrics.json",
        {"policy": args.policy, "seed": args.seed, **metrics, "config": env.config.to_dict()},
    )
    print(
        f"policy={args.policy} start={result.start} success={result.success} steps={result.steps} "
        f"final_D={result.final_distance:.3f} m path={result.path_length:.2f} m "
        f"D_increases={result.distance_increases} rod_dropped={result.rod_dropped}"
    )
    print(f"wrote {gif} and {args.out / 'metrics.json'}")
    return 0
