"""Every run of the comparison (``docs/comparison``), run ``--jobs`` at a time, then compared.

``python -m experiments.comparison_runs --out runs/cmp [--jobs 2] [--dry-run]`` (``make
comparison``) runs the README's comparison commands with every seed filled in: the online
learners and references (``OUT/eval/<label>_s<seed>``) and the trained policies
(``OUT/train/<label>_s<seed>``), then each policy evaluated at its final checkpoint, then
``aimem compare`` over them all into ``OUT/compare``. Each command's output goes to
``OUT/logs/`` (``eval-<run>.log``, ``train-<run>.log``, ``compare.log``). A run whose
folder already holds its ``summary.json`` is done and not run again, so a command stopped
part way continues where it stopped. ``--dry-run`` prints the commands instead
(``tests/test_comparison_runs.py`` checks the README's against them and the plan against
the shipped runs' configurations).
Each run is seeded by its own command, so the runs, and what ``compare`` makes of them,
do not depend on ``--jobs`` or on the order they run in.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from experiments.common import check_workers, check_writable_folder

ONLINE_SEEDS = range(20)
"""Seeds of each online learner (one evaluation per seed)."""
REFERENCE_SEEDS = range(3)
"""Seeds of the scripted and random references."""
TRAINED_SEEDS = range(5)
"""Seeds of each trained policy."""

# label: (controller, --immune overrides, episodes); every one with 20 frozen episodes.
ONLINE: dict[str, tuple[str, str | None, int]] = {
    "joint-immune": ("joint-immune", None, 100),
    "joint-immune-nomemory": ("joint-immune-nomemory", None, 100),
    "q-learning": ("q-learning", None, 60),
    "joint-immune-antigen": ("joint-immune", "network.persistence=antigen", 100),
    "joint-immune-nomemory-antigen": (
        "joint-immune-nomemory",
        "network.persistence=antigen",
        100,
    ),
    "per-robot-shared-antigen": ("per-robot-shared", "network.persistence=antigen", 60),
    "joint-immune-dt1": ("joint-immune", "network.dt=1", 100),
    "joint-immune-nomemory-dt1": ("joint-immune-nomemory", "network.dt=1", 100),
    "per-robot-shared-dt1": ("per-robot-shared", "network.dt=1", 60),
    "joint-immune-transient": ("joint-immune-transient", None, 60),
    "q-learning-distance": ("q-learning-distance", None, 60),
    "per-robot-shared": ("per-robot-shared", None, 60),
    "per-robot-nomemory": ("per-robot-nomemory", None, 60),
    "per-robot-private": ("per-robot-private", None, 60),
    "joint-immune-distance": ("joint-immune-distance", None, 40),
}
FROZEN = 20
"""Frozen episodes of every online learner (``--frozen``)."""
REFERENCES: dict[str, int] = {"random": 20, "oracle": 20}
"""The references and their episodes (no frozen ones: they learn nothing)."""

# The two budgets: 150k frames, a checkpoint every 5 iterations (10,240 frames), and 1M,
# every 25 (51,200).
SHORT = "--total-steps 150000 --curriculum-steps {} --checkpoint-every 5"
LONG = "--total-steps 1000000 --curriculum-steps {} --checkpoint-every 25"
# label: (algo, the flags of its training before --seed, after it); the 1M-frame ones
# first, so that the longest runs start first.
TRAINED: dict[str, tuple[str, str, str]] = {
    "mappo-1M": ("mappo", "", LONG.format(100000)),
    "mappo-1M-nocurriculum": ("mappo", "", LONG.format(0)),
    "ippo-1M": ("ippo", "", LONG.format(100000)),
    "joint-ppo": ("joint-ppo", "", SHORT.format(0)),
    "joint-ppo-curriculum": ("joint-ppo", "", SHORT.format(100000)),
    "joint-ppo-antigen-J": ("joint-ppo", "--antigen --reward objective", SHORT.format(0)),
    "mappo": ("mappo", "", SHORT.format(100000)),
    "mappo-nocurriculum": ("mappo", "", SHORT.format(0)),
    "ippo": ("ippo", "", SHORT.format(100000)),
}
POLICY_EPISODES = 20
"""Episodes of each trained policy's evaluation at its final checkpoint."""


@dataclass(frozen=True)
class Run:
    """One command of the comparison and the folder it writes."""

    argv: tuple[str, ...]
    """``aimem``'s arguments."""
    out: Path

    @property
    def name(self) -> str:
        """The run's name in ``OUT/logs``: ``eval-``/``train-`` and its folder's name."""
        return "compare" if self.argv[0] == "compare" else f"{self.out.parent.name}-{self.out.name}"

    def line(self) -> str:
        return shlex.join(("aimem", *self.argv))


def _evaluation(
    out: Path,
    label: str,
    controller: str,
    immune: str | None,
    episodes: int,
    frozen: int,
    seed: int,
) -> Run:
    """``aimem evaluate`` of one seed, its flags in the README's order."""
    folder = out / "eval" / f"{label}_s{seed}"
    argv = ["evaluate", "--controller", controller]
    argv += ["--immune", immune] if immune else []
    argv += ["--label", label] if label != controller else []
    argv += ["--episodes", str(episodes)] + (["--frozen", str(frozen)] if frozen else [])
    return Run((*argv, "--seed", str(seed), "--out", str(folder)), folder)


def plan(out: Path, jobs: int = 2) -> tuple[list[Run], list[Run], Run]:
    """The comparison's runs in three stages: the trainings and the online and reference
    evaluations (longest first), the trained policies' evaluations, and the comparison
    (its ``--workers``: ``jobs``)."""
    first: list[Run] = []
    for label, (algo, before, budget) in TRAINED.items():
        for seed in TRAINED_SEEDS:
            folder = out / "train" / f"{label}_s{seed}"
            argv = f"train --algo {algo} {before} --seed {seed} {budget} --eval-episodes 0 "
            argv += f"--label {label} --workers 1 --update-threads 1"
            first.append(Run((*argv.split(), "--out", str(folder)), folder))
    for label, (controller, immune, episodes) in ONLINE.items():
        for seed in ONLINE_SEEDS:
            first.append(_evaluation(out, label, controller, immune, episodes, FROZEN, seed))
    for label, episodes in REFERENCES.items():
        for seed in REFERENCE_SEEDS:
            first.append(_evaluation(out, label, label, None, episodes, 0, seed))
    second = []
    for label, (algo, _, _) in TRAINED.items():
        for seed in TRAINED_SEEDS:
            trained = out / "train" / f"{label}_s{seed}"
            folder = out / "eval" / f"{label}_s{seed}"
            argv = (
                f"evaluate --controller {algo} --checkpoint {trained} --label {label} "
                f"--episodes {POLICY_EPISODES} --seed {seed} --out {folder}"
            )
            second.append(Run(tuple(argv.split()), folder))
    # As the shell expands eval/* train/*: each folder's runs in name order.
    evaluations = sorted(str(r.out) for r in (*first, *second) if r.out.parent.name == "eval")
    trainings = sorted(str(r.out) for r in first if r.out.parent.name == "train")
    folder = out / "compare"
    argv = ("compare", *evaluations, *trainings, "--out", str(folder), "--workers", str(jobs))
    return first, second, Run(argv, folder)


def _stopped_training(out: Path) -> bool:
    """Whether ``out`` holds a training stopped part way, which ``train --resume`` continues
    (a training saves its state as it goes; an evaluation leaves nothing until it is done)."""
    from controllers.baselines import TRAIN_STATE_FILE

    return (out / TRAIN_STATE_FILE).is_file() and not (out / "summary.json").is_file()


def _stop(signum: int, frame: object) -> None:
    """SIGTERM stops the runs as Ctrl-C does."""
    raise KeyboardInterrupt(f"signal {signum}")


def _run_all(runs: list[Run], jobs: int, logs: Path, desc: str) -> list[Run]:
    """Run the runs not yet done, ``jobs`` at a time; returns those that failed. On an
    interrupt the runs not started are dropped and the running ones stopped (each removes
    its staged folder, as its command does on SIGTERM)."""
    import threading

    from tqdm import tqdm

    todo = [run for run in runs if not (run.out / "summary.json").is_file()]
    failed: list[Run] = []
    running: set[subprocess.Popen[bytes]] = set()
    lock = threading.Lock()
    stopping = threading.Event()

    def one(run: Run) -> None:
        if stopping.is_set():
            return
        command = [sys.executable, "-m", "experiments.cli", *run.argv]
        if run.argv[0] == "train" and _stopped_training(run.out):
            command = [*command[:3], "train", "--resume", str(run.out)]
        if run.argv[0] == "train":
            command.append("--no-progress")  # a log of progress bars says nothing
        with (logs / f"{run.name}.log").open("a") as log:  # a rerun adds to its log
            with lock:
                if stopping.is_set():
                    return
                process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
                running.add(process)
            code = process.wait()
            with lock:
                running.discard(process)
        if code != 0 and not stopping.is_set():
            failed.append(run)

    pool = ThreadPoolExecutor(jobs)
    try:
        for _ in tqdm(pool.map(one, todo), total=len(todo), desc=desc, unit="run"):
            pass
    except BaseException:
        stopping.set()
        pool.shutdown(wait=False, cancel_futures=True)
        with lock:
            for process in running:
                process.terminate()
        raise
    pool.shutdown()
    return failed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.comparison_runs",
        description="Every run of the comparison (docs/comparison), --jobs at a time, then "
        "compared; runs already finished in --out are not run again.",
    )
    parser.add_argument("--out", type=Path, required=True, help="the comparison's folder")
    parser.add_argument("--jobs", type=int, default=2, help="commands at a time (default: 2)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run none")
    args = parser.parse_args(argv)
    first, second, compare = plan(args.out, args.jobs)
    if args.dry_run:
        for run in (*first, *second, compare):
            print(run.line())
        return 0
    try:
        check_workers(args.jobs, "--jobs")
        check_writable_folder(args.out)
    except ValueError as error:
        print(f"{parser.prog}: error: {error}", file=sys.stderr)
        return 2
    logs = args.out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    stages = (
        (first, args.jobs, "trainings and evaluations"),
        (second, args.jobs, "trained policies"),
        ([compare], 1, "compare"),
    )
    previous = signal.signal(signal.SIGTERM, _stop)
    try:
        for runs, jobs, desc in stages:
            failed = _run_all(runs, jobs, logs, desc)
            if failed:
                for run in failed:
                    print(f"failed: {run.line()} (see {logs / run.name}.log)", file=sys.stderr)
                return 1
    except KeyboardInterrupt:
        print(
            f"{parser.prog}: stopped; the same command continues from the runs finished in "
            f"{args.out}",
            file=sys.stderr,
        )
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"wrote {args.out / 'compare'}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
