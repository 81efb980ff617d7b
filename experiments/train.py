"""``aimem train``: MAPPO, IPPO or joint PPO on the rod-bearing problem, into a run folder.

Every field of :class:`controllers.baselines.ppo.Args` is a flag (``--total-steps``,
``--num-envs``, ``--ent-coef``, ...); env fields go through ``--env FIELD=VALUE``. The run
folder gets ``config.json`` (the full arguments, the env config, the machine),
``curve.csv`` (rewritten as training goes), ``checkpoints/*.pt`` (``state_dict`` only),
``curve.png``, ``summary.json`` (throughput, wall time, final success) and ``REPORT.md``,
which includes a greedy evaluation in the default scenario through the evaluation harness.

A non-empty ``--out`` is refused unless ``--overwrite`` (cleared first) or ``--resume DIR``.
The training state (:class:`controllers.baselines.ppo.TrainingState`: networks, optimisers,
value normaliser, random state, curve) is saved to ``checkpoints/train_state.pt`` every
``--checkpoint-minutes`` and on SIGINT/SIGTERM, after which the command exits with 130/143
and one line; ``aimem train --resume DIR`` continues the run and ends with the same weights
as one that was never stopped.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import os
import platform
import re
import shutil
import signal
import sys
import textwrap
from pathlib import Path
from typing import Any

from aimem_marl.vector import VECTORS
from experiments.common import (
    add_overwrite_argument,
    atomic_write_text,
    check_label,
    claim_run_folder,
    flag_of,
    or_na,
    read_csv_rows,
    read_json,
    save_figure,
    settle_replaced,
    write_csv,
    write_json,
)

HELP = (
    "Train MAPPO, IPPO or joint PPO (torch, or BenchMARL with --trainer benchmarl) on the "
    "rod-bearing problem: config, curve CSV, checkpoints."
)

# The share of the last iterations whose training episodes give the "final" training numbers.
FINAL_SHARE = 0.05
EVAL_EPISODES = 100  # --eval-episodes' default
MAX_EVAL_EPISODES = 100_000  # --eval-episodes' bound (and a resumed run's config.json's)


# Short flags for some fields of Args, and the fields that take one of a few values.
ALIASES: dict[str, tuple[str, ...]] = {"num_envs": ("--envs",)}
CHOICES: dict[str, tuple[str, ...]] = {"vector": VECTORS}


# The namespace attribute that holds the dests of the flags given on the command line (not
# left at their defaults): a resumed run refuses any of them that contradicts its arguments,
# the default's value included (``--lr 5e-4`` on a run trained with 0.1).
GIVEN = "given_flags"


def _given(ns: argparse.Namespace) -> set[str]:
    return set(getattr(ns, GIVEN, ()))


def _record(namespace: argparse.Namespace, dest: str) -> None:
    setattr(namespace, GIVEN, _given(namespace) | {dest})


class _StoreGiven(argparse._StoreAction):
    """``store``, recording that the flag was given."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: Any = None):
        super().__call__(parser, namespace, values, option_string)
        _record(namespace, self.dest)


class _BooleanGiven(argparse.BooleanOptionalAction):
    """``--x/--no-x``, recording that the flag was given."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: Any = None):
        super().__call__(parser, namespace, values, option_string)
        _record(namespace, self.dest)


def field_docs(cls: type) -> dict[str, str]:
    """Each dataclass field's docstring (the string after it in the class body) as one line of
    help: Sphinx roles and double backticks dropped, ``%`` escaped for argparse. Empty where
    the source cannot be read."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, after in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            text = re.sub(r":\w+:`([^`]+)`", r"\1", " ".join(after.value.value.split()))
            docs[node.target.id] = text.replace("``", "").replace("%", "%%")
    return docs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from controllers.baselines.ppo import ALGOS, Args

    parser.add_argument("--algo", choices=ALGOS, help="required unless --resume")
    parser.add_argument("--out", type=Path, help="the run folder (required unless --resume)")
    parser.add_argument(
        "--resume",
        type=Path,
        metavar="DIR",
        help="continue the interrupted run in DIR with its saved arguments",
    )
    add_overwrite_argument(parser)
    parser.add_argument(
        "--trainer",
        choices=("aimem", "benchmarl"),
        default="aimem",
        help="our PPO (controllers/baselines/ppo.py) or BenchMARL's (needs the benchmarl extra)",
    )
    parser.add_argument(
        "--label", default=None, help="the name `aimem compare` shows (default: from the algo)"
    )
    parser.add_argument(
        "--checkpoint-minutes",
        type=float,
        default=5.0,
        help="minutes between saves of the training state (0: every iteration)",
    )
    parser.add_argument(
        "--env", action="append", default=[], metavar="FIELD=VALUE", help="env field (repeatable)"
    )
    parser.add_argument(
        "--curriculum-env",
        action="append",
        default=None,
        metavar="FIELD=VALUE",
        help="what the curriculum's forgiving world changes (default: grip_time=1e9)",
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=EVAL_EPISODES,
        action=_StoreGiven,
        help="greedy evaluation at the end",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    defaults = Args()
    docs = field_docs(Args)
    for f in dataclasses.fields(Args):
        if f.name in ("algo", "env", "curriculum_env"):
            continue
        default = getattr(defaults, f.name)
        flags = [flag_of(f.name), *ALIASES.get(f.name, ())]
        doc = docs.get(f.name)
        if isinstance(default, bool):
            parser.add_argument(*flags, action=_BooleanGiven, default=default, help=doc)
        elif f.name in CHOICES:
            parser.add_argument(
                *flags, choices=CHOICES[f.name], default=default, action=_StoreGiven, help=doc
            )
        else:
            parser.add_argument(
                *flags, type=type(default), default=default, action=_StoreGiven, help=doc
            )


def build_args(ns: argparse.Namespace) -> Any:
    from controllers.baselines.ppo import Args
    from experiments.common import parse_overrides
    from experiments.evaluate import parse_env_overrides

    values: dict[str, Any] = {}
    for f in dataclasses.fields(Args):
        if f.name in ("env", "curriculum_env"):
            continue
        values[f.name] = getattr(ns, f.name)
    values["env"] = parse_env_overrides(ns.env)
    if ns.curriculum_env is not None:
        if not ns.curriculum_steps:
            raise ValueError(
                f"--curriculum-env {' '.join(ns.curriculum_env)}: unused with "
                "--curriculum-steps 0 (the run trains in the --env world from the start); "
                "expected --curriculum-steps N > 0 or no --curriculum-env"
            )
        values["curriculum_env"] = parse_overrides(ns.curriculum_env, "--curriculum-env")
    try:
        return Args(**values)
    except ValueError as error:
        # A bad field of the curriculum's world is the --curriculum-env flag's, not --env's.
        if str(error).startswith("Args.curriculum_env") and ns.curriculum_env:
            raise ValueError(f"--curriculum-env: {error}") from error
        # Args.total_steps: ... is the --total-steps flag's.
        field = str(error).split(":", 1)[0].removeprefix("Args.")
        if str(error).startswith("Args.") and field.isidentifier():
            raise ValueError(f"{flag_of(field)}: {error}") from error
        raise


def write_curve_csv(path: Path, rows: list[dict[str, Any]], fields: tuple[str, ...]) -> Path:
    return write_csv(path, rows, fields)


# The columns of ``curve.csv`` that readers rely on.
CURVE_COLUMNS: tuple[str, ...] = (
    "iteration",
    "phase",
    "env_steps",
    "episodes",
    "episode_return",
    "success_rate",
    "episode_length",
)


def read_curve_csv(path: Path) -> list[dict[str, Any]]:
    """Rows of a ``curve.csv`` with numbers as floats (``phase`` stays a string).

    Missing columns, a row cut short, a cell that is not a number, a value no training run
    writes (:func:`experiments.learning.check_curve`) or no rows at all raise a ValueError
    naming the file.
    """
    rows = []
    for line, cells in read_csv_rows(path, CURVE_COLUMNS, exact=False):
        row: dict[str, Any] = {}
        for key, value in cells.items():
            try:
                row[key] = (
                    value
                    if key == "phase"
                    else float(value)
                    if value not in ("", "nan")
                    else math.nan
                )
            except ValueError:
                raise ValueError(
                    f"{path}: line {line}, column {key}: {value!r} is not a number"
                ) from None
        rows.append(row)
    from experiments.learning import check_curve

    return check_curve(path, rows)


def final_training_stats(curve: list[dict[str, Any]]) -> dict[str, float]:
    """Episode-weighted means over the last :data:`FINAL_SHARE` of iterations."""
    count = max(1, math.ceil(len(curve) * FINAL_SHARE))
    tail = [r for r in curve[-count:] if r["episodes"] > 0]
    episodes = sum(r["episodes"] for r in tail)
    if not episodes:
        return {
            "episodes": 0,
            "success_rate": math.nan,
            "episode_return": math.nan,
            "episode_length": math.nan,
        }

    def weighted(key: str) -> float:
        return sum(r[key] * r["episodes"] for r in tail) / episodes

    return {
        "episodes": episodes,
        "success_rate": weighted("success_rate"),
        "episode_return": weighted("episode_return"),
        "episode_length": weighted("episode_length"),
    }


def smooth_curve(curve: list[dict[str, Any]], key: str, window: int) -> tuple[Any, Any]:
    """``(env steps, episode-weighted moving average of key over window iterations)``."""
    import numpy as np

    steps = np.array([r["env_steps"] for r in curve], dtype=float)
    counts = np.array([r["episodes"] for r in curve], dtype=float)
    values = np.nan_to_num(np.array([r[key] for r in curve], dtype=float)) * counts
    kernel = np.ones(window)
    total = np.convolve(values, kernel)[: len(values)]
    weight = np.convolve(counts, kernel)[: len(counts)]
    return steps, np.divide(total, weight, out=np.full_like(total, np.nan), where=weight > 0)


def plot_curve(path: Path, curve: list[dict[str, Any]], title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    window = max(1, len(curve) // 50)
    for ax, key, label in zip(
        axes,
        ("success_rate", "episode_return", "episode_length"),
        ("success rate (training episodes)", "episode return", "episode length (steps)"),
        strict=True,
    ):
        steps = np.array([r["env_steps"] for r in curve], dtype=float)
        ax.plot(steps, [r[key] for r in curve], lw=0.8, alpha=0.4, color="tab:blue")
        ax.plot(*smooth_curve(curve, key, window), lw=1.6, color="tab:blue")
        inside = [r["env_steps"] for r in curve if r.get("phase") == "curriculum"]
        if inside:
            switch = [r["env_steps"] for r in curve if r.get("phase") == "main"]
            end = switch[0] if switch else max(inside)
            ax.axvspan(0, end, color="grey", alpha=0.12, label="curriculum (forgiving world)")
            if switch:
                ax.axvline(end, color="grey", ls="--", lw=1, label="curriculum ends")
            ax.legend(loc="best", fontsize=8)
        ax.set_xlabel("env steps (frames)")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, path)


def _resumed_args(ns: argparse.Namespace, saved: Any) -> None:
    """Refuse flags given with ``--resume`` that contradict the run's saved arguments."""
    from controllers.baselines.ppo import Args
    from experiments.common import parse_overrides
    from experiments.evaluate import parse_env_overrides

    if ns.algo is not None and ns.algo != saved.algo:
        raise ValueError(f"--algo {ns.algo}: the run in --resume trained {saved.algo}")
    if ns.env and parse_env_overrides(ns.env) != saved.env:
        raise ValueError(f"--env: the run in --resume was trained with env {saved.env}")
    if ns.curriculum_env is not None:
        curriculum = parse_overrides(ns.curriculum_env, "--curriculum-env")
        if curriculum != saved.curriculum_env:
            raise ValueError(
                f"--curriculum-env {' '.join(ns.curriculum_env)}: the run in --resume has "
                f"curriculum env {saved.curriculum_env} (a resumed run keeps its arguments)"
            )
    defaults, named = Args(), _given(ns)
    for f in dataclasses.fields(Args):
        if f.name in ("algo", "env", "curriculum_env"):
            continue
        given, default = getattr(ns, f.name), getattr(defaults, f.name)
        if (given != default or f.name in named) and given != getattr(saved, f.name):
            raise ValueError(
                f"{flag_of(f.name)} {given}: the run in --resume has {getattr(saved, f.name)!r} "
                "(a resumed run keeps its arguments)"
            )


def _discard_unstarted(out: Path, created: bool, folders: tuple[str, ...] = ()) -> None:
    """Remove what a new run wrote into ``out`` (its config.json, an empty checkpoints/, and
    ``folders``, a trainer's own) when training failed before its first iteration and saved
    no state: the folder is left as claim_run_folder made it (empty, or absent where it was
    absent), so that the same command with sane values is not refused as another
    configuration's folder."""
    from controllers.baselines import TRAIN_STATE_FILE

    if (out / TRAIN_STATE_FILE).exists():
        return
    for name in ("config.json", "curve.csv"):
        (out / name).unlink(missing_ok=True)
    for name in folders:
        shutil.rmtree(out / name, ignore_errors=True)
    checkpoints = out / "checkpoints"
    if checkpoints.is_dir() and not any(checkpoints.iterdir()):
        checkpoints.rmdir()
    if created and out.is_dir() and not any(out.iterdir()):
        out.rmdir()


def print_outcome(
    args: Any,
    curve: list[dict[str, Any]],
    final: dict[str, Any],
    greedy: dict[str, Any] | None,
    out: Path,
) -> None:
    """The lines every training run ends with: the curriculum note, the final training
    episodes, the greedy evaluation, the folder."""
    note = curriculum_note(args, curve, evaluated=greedy is not None)
    if note:
        print(note)
    print(f"final training episodes: {final_text(final)}")
    if greedy is not None:
        print(
            f"greedy evaluation ({greedy['episodes']} episodes, default scenario): success "
            f"{greedy['success_rate']:.1%}, path efficiency "
            f"{or_na(greedy['path_efficiency'], '.3f')}"
        )
    print(f"wrote {out}/")


def final_text(final: dict[str, Any]) -> str:
    """The final training episodes' figures in words (none where no episode ended)."""
    if math.isnan(final["success_rate"]):
        return "none ended in the last iterations (too few frames)"
    return (
        f"success {final['success_rate']:.1%}, return {final['episode_return']:.2f}, "
        f"length {final['episode_length']:.1f}"
    )


def curriculum_note(args: Any, curve: list[dict[str, Any]], evaluated: bool = True) -> str | None:
    """A line saying that a run ended inside its curriculum, else ``None``."""
    if not args.curriculum_steps or not curve or curve[-1].get("phase") != "curriculum":
        return None
    return (
        f"every training step ({curve[-1]['env_steps']:.0f} frames) was inside the curriculum's "
        f"forgiving world ({args.curriculum_env}; --curriculum-steps {args.curriculum_steps}): "
        "the training numbers are not the default world's"
        + (", the greedy evaluation is" if evaluated else "")
    )


def _run_config(args: Any, torch_version: str, label: str) -> dict[str, Any]:
    return {
        "kind": "training",
        "trainer": "aimem",
        "label": label,
        "algo": args.algo,
        "args": args.to_dict(),
        "env": args.env_config().to_dict(),
        "curriculum": args.curriculum_config().to_dict() if args.curriculum_steps else None,
        "machine": {
            "cpus": os.cpu_count(),
            "torch": torch_version,
            "torch_threads": args.torch_threads,
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
    }


def _check_eval_episodes(value: Any, where: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_EVAL_EPISODES:
        raise ValueError(f"{where}: expected an integer in [0, {MAX_EVAL_EPISODES}], got {value!r}")


def main(ns: argparse.Namespace) -> int:
    check_label(ns.label)
    _check_eval_episodes(ns.eval_episodes, "--eval-episodes")
    if ns.trainer == "benchmarl":
        from experiments.benchmarl_train import main as benchmarl_main

        return benchmarl_main(ns)
    import torch

    from controllers.baselines.ppo import (
        CURVE_FIELDS,
        TRAIN_STATE_FILE,
        load_policy,
        load_training_state,
        train,
    )
    from experiments.evaluate import episode_seeds, evaluate, summarise

    if not (math.isfinite(ns.checkpoint_minutes) and ns.checkpoint_minutes >= 0):
        raise ValueError(
            f"--checkpoint-minutes: expected a number >= 0, got {ns.checkpoint_minutes}"
        )
    state = None
    if ns.resume is not None:
        if ns.overwrite:
            raise ValueError("--resume and --overwrite: pass one of them, not both")
        if ns.out is not None and Path(ns.out).resolve() != Path(ns.resume).resolve():
            raise ValueError(f"--out {ns.out}: with --resume the run folder is {ns.resume}")
        out: Path = ns.resume
        if not (out / "config.json").is_file():
            raise FileNotFoundError(f"--resume {out}: no config.json (not a training run folder)")
        state_path = out / TRAIN_STATE_FILE
        if not state_path.is_file():
            raise FileNotFoundError(
                f"--resume {out}: no {TRAIN_STATE_FILE} (the run saved no training state)"
            )
        state = load_training_state(state_path)
        args = state.args
        _resumed_args(ns, args)
        saved = read_json(out / "config.json")
        if not isinstance(saved, dict):
            raise ValueError(f"{out / 'config.json'}: expected a JSON object")
        saved_label = saved.get("label")
        check_label(saved_label, f"{out / 'config.json'}: label")
        if ns.label is not None and saved_label is not None and ns.label != saved_label:
            raise ValueError(f"--label {ns.label}: the run in --resume is labelled {saved_label}")
        label = saved_label or ns.label or args.algo.upper()
        # The greedy evaluation at the end is the run's too (runs from before it was
        # recorded take the flag).
        eval_episodes = saved.get("eval_episodes", ns.eval_episodes)
        _check_eval_episodes(eval_episodes, f"{out / 'config.json'}: eval_episodes")
        flagged = ns.eval_episodes != EVAL_EPISODES or "eval_episodes" in _given(ns)
        if flagged and ns.eval_episodes != eval_episodes:
            raise ValueError(
                f"--eval-episodes {ns.eval_episodes}: the run in --resume has {eval_episodes} "
                "(a resumed run keeps its arguments)"
            )
        if state.env_steps >= args.total_steps and (out / "summary.json").is_file():
            # Nothing left to train: its summary and report stay as they were written.
            print(f"aimem train: {out} finished at {state.env_steps} frames; nothing to resume")
            return 0
    else:
        if ns.algo is None or ns.out is None:
            raise ValueError("--algo and --out are required (or --resume DIR)")
        args = build_args(ns)
        out = ns.out
        label = ns.label or args.algo.upper()
        eval_episodes = ns.eval_episodes
    config = _run_config(args, torch.__version__, label)
    if state is None or "eval_episodes" in saved:  # a run from before it was recorded lacks it
        config["eval_episodes"] = eval_episodes
    # With --resume, config.json must describe the saved state's run (the machine aside).
    created = not out.exists()
    replaced = claim_run_folder(
        out,
        "training",
        config,
        overwrite=ns.overwrite,
        resume=state is not None,
        ignore=("machine",),
    )
    if replaced is not None:
        print(
            f"aimem train: --overwrite: the run that was in {out} is kept in {replaced} "
            "until this one saves its training state",
            file=sys.stderr,
        )
    if state is None:
        try:
            write_json(out / "config.json", config)
        except BaseException:  # a full disk: the replaced run comes back
            settle_replaced(out, replaced, kept=False)
            raise
    rows: list[dict[str, Any]] = list(state.curve) if state is not None else []

    def on_log(row: dict[str, Any]) -> None:
        rows.append(row)
        if len(rows) % 10 == 0:
            write_curve_csv(out / "curve.csv", rows, CURVE_FIELDS)

    requested: list[int] = []

    def on_signal(signum: int, _frame: Any) -> None:
        if requested:
            raise KeyboardInterrupt  # a second signal: stop now, without saving
        requested.append(signum)

    handled = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, on_signal) for sig in handled}
    try:
        result = train(
            args,
            out_dir=out,
            progress=not ns.no_progress,
            on_log=on_log,
            resume=state,
            stop=lambda: bool(requested),
            checkpoint_minutes=ns.checkpoint_minutes,
        )
    except KeyboardInterrupt:
        print(
            f"aimem train: interrupted twice; the last saved state is in {out / TRAIN_STATE_FILE}",
            file=sys.stderr,
        )
        return 128 + (requested[0] if requested else signal.SIGINT)
    except Exception:
        if state is None and not rows:
            _discard_unstarted(out, created)
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        # The replaced run goes once this one can be resumed or is done; else it comes back.
        settle_replaced(out, replaced, kept=(out / TRAIN_STATE_FILE).is_file())
    if result.interrupted:
        name = signal.Signals(requested[0]).name
        print(
            f"aimem train: {name}: stopped after {result.env_steps} frames, state saved in "
            f"{result.state_path}; continue with: aimem train --resume {out}",
            file=sys.stderr,
        )
        return 128 + requested[0]
    write_curve_csv(out / "curve.csv", result.curve, CURVE_FIELDS)
    plot_curve(out / "curve.png", result.curve, f"{label} seed {args.seed}")
    final = final_training_stats(result.curve)

    greedy: dict[str, Any] | None = None
    if eval_episodes > 0 and result.checkpoint is not None:
        controller = load_policy(result.checkpoint)
        rows_eval, _ = evaluate(
            controller, args.env_config(), episode_seeds(args.seed, eval_episodes)
        )
        greedy = summarise(rows_eval)
    summary = {
        "algo": args.algo,
        "seed": args.seed,
        "env_steps": result.env_steps,
        "wall_time_s": result.wall_time_s,
        "frames_per_s": result.frames_per_s,
        "agent_steps_per_s": result.frames_per_s * 2,
        "torch_threads": args.torch_threads,
        "update_threads": args.update_threads,
        "env_time_s": result.env_time_s,
        "final_training": final,
        "greedy_evaluation": greedy,
        "checkpoint": str(result.checkpoint) if result.checkpoint else None,
    }
    write_json(out / "summary.json", summary)
    atomic_write_text(out / "REPORT.md", report(args, summary, result.curve, title=label))
    print(
        f"throughput: {result.frames_per_s:.0f} env frames/s ({2 * result.frames_per_s:.0f} agent "
        f"steps/s) over {result.env_steps} frames in {result.wall_time_s / 60:.1f} min, "
        f"{args.torch_threads} torch thread(s), {args.update_threads} update thread(s), "
        f"{os.cpu_count()} cores; stepping the worlds "
        f"took {result.env_time_s / max(result.wall_time_s, 1e-9):.0%} of the time"
    )
    print_outcome(args, result.curve, final, greedy, out)
    return 0


def report(
    args: Any,
    summary: dict[str, Any],
    curve: list[dict[str, Any]] | None = None,
    title: str | None = None,
) -> str:
    final = summary["final_training"]
    greedy = summary["greedy_evaluation"]
    lines = [
        f"# {title or args.algo.upper()} training, seed {args.seed}",
        "",
        f"- budget: {summary['env_steps']} env steps (frames), "
        f"{args.num_envs} worlds ({args.vector}) x {args.num_steps} steps per iteration",
        f"- wall time: {summary['wall_time_s'] / 60:.1f} min; throughput "
        f"{summary['frames_per_s']:.0f} frames/s on {summary['torch_threads']} torch thread(s)"
        + (
            f", {summary['update_threads']} update thread(s)"
            if summary.get("update_threads")
            else ""
        ),
    ]
    if args.curriculum_steps:
        lines.append(
            f"- curriculum: the first {args.curriculum_steps} frames in a forgiving world "
            f"({args.curriculum_env}), then the default one"
        )
    note = curriculum_note(args, curve or [], evaluated=greedy is not None)
    if note:
        lines.append(f"- **{note[0].upper() + note[1:]}** (shaded on the curve)")
    lines.append(
        f"- final training episodes (last {FINAL_SHARE:.0%} of iterations, stochastic "
        f"policy): {final_text(final)}"
    )
    if greedy is not None:
        steps = greedy["steps_to_target"]
        steps_text = "none (no success)" if steps is None else f"{steps:.1f}"
        lines.append(
            f"- greedy evaluation, {greedy['episodes']} episodes of the default scenario: success "
            f"{greedy['success_rate']:.1%}, steps to target {steps_text}, "
            f"path efficiency {or_na(greedy['path_efficiency'], '.3f')}, "
            f"rod drops {greedy['rod_drops']}"
        )
    lines += ["", "![learning curve](curve.png)", ""]
    return "\n".join(lines)
