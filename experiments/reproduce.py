"""``aimem reproduce``: the paper's section 6 (Figs. 6-9), regenerated and set beside the paper.

One command runs every result of the paper's section 6 on our implementation and writes a
run folder (``--out``):

1. **Primary vs secondary response (Fig. 7)**: the joint team controller from the four
   cardinal starts, a primary episode with an empty memory and then a secondary episode with
   the memory it built, over ``--seeds`` seeds (:mod:`experiments.fig7`); steps, distance
   increases (the oscillation), path length and success with 95% intervals over seeds.
2. **The association rules (Fig. 6)**: what the primary responses memorised, and how often.
3. **Recognition under noise (Figs. 8-9)**: the hetero-associative memory on ``p = 4`` pairs,
   binary and bipolar, 0/1/2 flipped bits of 8, by the paper's protocol (16 seeded random
   trials per level, Clopper-Pearson intervals) and by exhaustive enumeration (exact rates);
   the paper's other reading of its noise, memory capacity on random associations, and the
   alternatives (:mod:`experiments.recognition`; report text in
   :mod:`experiments.recognition_report`).
4. **The paper's table beside ours**, each paper count tested against our exact rate
   (two-sided exact binomial test).
5. **What the primary response rests on** (:mod:`experiments.ablations`): the sensitivity
   of the primary response to the network's constants (``metrics.json["sensitivity"]``),
   the "no network" table and every heuristic at the paper's choice on the cardinal
   starts, held-out random starts and an obstacle layout (``["ablations"]``), and the
   per-robot controllers' memory channel (``["channel"]``), in ``--workers`` processes.

``--immune FIELD=VALUE`` changes the Fig. 7 controller's ``ImmuneConfig`` (the study's
rows keep their own settings); ``config.json`` records it with the rest of the run's
configuration.

Files: ``metrics.json`` (deterministic: the same ``--seed`` gives the same bytes),
``config.json``,
``episodes.csv`` and ``traces.csv`` (raw data), ``rules.csv``, ``fig7_distance.png``,
``fig8_binary.png``, ``fig9_bipolar.png``, ``episode_primary.gif``,
``episode_secondary.gif``, ``REPORT.md``, and ``timing.json`` (wall time, and the
``--workers`` it ran with: the one non-deterministic file).

The memories the recognition tables call "binary" and "bipolar"
(:data:`~experiments.recognition.MEMORIES`) are described in :mod:`experiments.recognition`.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from tqdm import tqdm

import aimem_marl
from aimem_marl.behaviours import BEHAVIOUR_LABELS
from controllers.teams import default_bearing_weight
from experiments import ablations, fig7, recognition_report, reproduce_report
from experiments.common import (
    add_immune_argument,
    add_overwrite_argument,
    atomic_write_text,
    check_seed,
    check_workers,
    immune_config,
    parse_overrides,
    staged_run_folder,
    write_csv,
    write_gif,
    write_json,
)
from experiments.recognition import (
    CAPACITY_MEMORIES,
    MEMORIES,
    MEMORY_LABELS,
    NOISE_LEVELS,
    PAPER_RATES,
    PAPER_TRIALS,
    compare_with_paper,
    plot_recognition_protocols,
    run_recognition,
)

HELP = "Regenerate the paper's section 6 (Figs. 6-9) on our implementation, beside the paper's."

DEFAULT_SEEDS = 10
QUICK_SEEDS = 2
QUICK_CAPACITY_MEMORIES = 20  # random memories per size in the capacity table with --quick
QUICK_STUDY_SEEDS = 2  # --quick: pairs per sensitivity / ablation row and held-out starts
QUICK_STUDY_ROWS = 2  # --quick: rows per table
RECORDED_PAIR = (0, "N")  # (seed index, start) of the episodes written as GIFs

# --- figures and files ----------------------------------------------------------------------


EPISODE_COLUMNS = (
    "seed_index",
    "start",
    "seed",
    "response",
    "success",
    "steps",
    "distance_increases",
    "path_length",
    "final_distance",
    "memory_decisions",
    "network_decisions",
    "memorized",
    "memory_size",
    "decisions_Q1",
    "decisions_Q2",
    "decisions_Q3",
    "decisions_Q4",
    "rod_dropped",
    "hazard",
)
RULE_COLUMNS = (
    "team_status",
    "target_status",
    "target_meaning",
    "behaviour",
    "behaviour_name",
    "count",
    "episodes",
    "fraction",
    "starts",
)


def episode_rows(pairs: Sequence[fig7.ResponsePair]) -> list[dict[str, Any]]:
    """One row per episode (the raw data of Fig. 7's metrics)."""
    rows = []
    for pair in pairs:
        for response in fig7.RESPONSES:
            result = getattr(pair, response)
            rows.append(
                {
                    "seed_index": pair.seed_index,
                    "start": pair.start,
                    "seed": pair.seed,
                    "response": response,
                    **{c: result.summary()[c] for c in EPISODE_COLUMNS[4:]},
                }
            )
    return rows


def trace_rows(pairs: Sequence[fig7.ResponsePair]) -> list[dict[str, Any]]:
    """One row per control step of every episode: the distance traces of Fig. 7."""
    return [
        {
            "seed_index": p.seed_index,
            "start": p.start,
            "response": r,
            "step": i,
            "distance": d,
        }
        for p in pairs
        for r in fig7.RESPONSES
        for i, d in enumerate(getattr(p, r).distances)
    ]


# --- the report -----------------------------------------------------------------------------


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}%"


def _ci(block: Mapping[str, Any], digits: int = 2, pct: bool = False) -> str:
    """``mean [lo, hi]`` of a t-interval or proportion block."""
    if pct:
        return f"{_pct(block['rate'])} [{_pct(block['ci_low'])}, {_pct(block['ci_high'])}]"
    mean = block["mean"]
    if block["ci_low"] is None:
        return f"{mean:.{digits}f} (one seed: no interval)"
    return f"{mean:.{digits}f} [{block['ci_low']:.{digits}f}, {block['ci_high']:.{digits}f}]"


def _differences_section(metrics: Mapping[str, Any]) -> list[str]:
    f7 = metrics["fig7"]
    p, s = f7["primary"], f7["secondary"]
    rec = metrics["recognition"]
    env = metrics["config"]["env"]

    holds = (
        s["distance_increases"]["mean"] < p["distance_increases"]["mean"]
        and s["steps"]["mean"] < p["steps"]["mean"]
    )
    fig7_claim = (
        f"The paper's claim {'holds' if holds else 'does not hold'}: the primary response "
        f"oscillates (D rose on {p['distance_increases']['mean']:.2f} steps per episode; D "
        f"never rose in {_pct(p['monotone']['rate'])} of episodes), the secondary response "
        f"{'is close to monotone' if holds else 'is not clearly better'} "
        f"({s['distance_increases']['mean']:.2f} rises per episode; monotone in "
        f"{_pct(s['monotone']['rate'])}) and takes {s['steps']['mean']:.1f} steps against "
        f"{p['steps']['mean']:.1f}."
    )
    behaviours = sorted({r["behaviour"] for r in metrics["rules"]})
    learned = rec["pattern_sets"]["learned"]
    never = [b for b in BEHAVIOUR_LABELS if b not in behaviours]
    sectors = p["decisions_by_target_status"]
    rear = (
        f" ({', '.join(never)} never: the four starts put the target to the team's left and "
        f"the target was behind the team, where backing up would pay, on {sectors['Q3']} of "
        f"{sum(sectors.values())} primary-response decisions)"
        if never
        else ""
    )
    return [
        "## 5. Where and why we differ from the paper",
        "",
        f"- **Undefined geometry.** The paper gives no arena, robot, rod or target sizes and "
        f"no numbers for Fig. 7, only the shape of two traces. Ours are `RodBearingConfig`'s "
        f"(start {env['start_distance']} m from the target, target radius "
        f"{env['target_radius']} m, rod {env['rod_length']} m, at most {env['max_cycles']} "
        f"control steps), so step counts and path lengths are ours and the comparison with "
        f"Fig. 7 is of its shape. {fig7_claim}",
        "- **The objective.** The paper's affinity is the distance D alone, but a turn in place "
        "leaves D unchanged, so no turn could ever fulfil the objective and be memorised. We "
        "reinforce J = D + kappa |bearing| (`controllers/teams.py`), with kappa = "
        f"{metrics['config']['bearing_weight']:.4f} m/rad (a turn is worth a forward step at "
        "45 degrees bearing); section 7's *bearing term off* row is the paper's D alone.",
        f"- **Undefined rules and patterns.** The text we have does not list the rules of "
        f"Fig. 6 nor the p = 4 pairs of the recognition experiment, so no rule-by-rule "
        f"comparison is possible. `PAPER_PATTERNS` is a one-hot set with every behaviour once "
        f"(minimum distance {rec['pattern_sets']['paper']['minimum_distance']}). The four "
        f"rules our primary responses learned most often (section 2) form a crowded set "
        f"(minimum distance {learned['minimum_distance']}; its commonest behaviour covers "
        f"{_pct(learned['majority_behaviour_fraction'])} of it: "
        f"{', '.join(sorted({pair['behaviour'] for pair in learned['pairs']}))} only); the "
        f"{len(metrics['rules'])} rules they learned in all use {', '.join(behaviours)}{rear}.",
        "- **Eq. 7's typo.** The paper's stimulation term `m_ji c_j c_j` is Farmer's "
        "`m_ji c_i c_j`; our full mode uses Farmer's. The paper ran the simplified eq. 8; "
        f'Fig. 7 here runs mode "{metrics["config"]["controller"]["network"]["mode"]}" '
        "(`controllers.idiotypic`), and the sensitivity rows with a random or learned m_ij "
        "(section 6) run eq. 7 with Farmer's term. Eq. 9 applied to c itself erases the "
        "network's state; we keep the stimulus and the concentration apart, as Ishiguro's "
        "networks do, and re-centre the stimuli after each Euler step (section 6 shows the "
        "literal, un-normalised equations beside them).",
        *recognition_report.differences(metrics),
        "",
    ]


def write_report(path: Path, metrics: Mapping[str, Any]) -> None:
    """REPORT.md: figures, tables, the side-by-side comparison and the differences."""
    config = metrics["config"]
    lines = [
        "# Reproduction of the paper's section 6",
        "",
        f"`aimem reproduce --seeds {config['seeds']} --seed {config['seed']}"
        f"{' --quick' if config['quick'] else ''}`. All numbers are in "
        "[metrics.json](metrics.json) (deterministic for a given `--seed`); raw data in "
        "[episodes.csv](episodes.csv) and [traces.csv](traces.csv).",
        "",
        *reproduce_report.fig7_section(metrics),
        *reproduce_report.rules_section(metrics),
        *recognition_report.recognition_section(metrics),
        *recognition_report.paper_section(metrics),
        *_differences_section(metrics),
        *reproduce_report.sensitivity_section(metrics),
        *reproduce_report.ablations_section(metrics),
        *reproduce_report.channel_section(metrics),
        *reproduce_report.limits_section(metrics),
    ]
    atomic_write_text(path, "\n".join(lines))


# --- the command ----------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("runs/reproduce"), help="run folder")
    parser.add_argument(
        "--seeds",
        type=int,
        default=None,
        help=f"seeds per start for Fig. 7 (default {DEFAULT_SEEDS}; {QUICK_SEEDS} with --quick)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        help="base seed of every random choice (the held-out start list is fixed in code)",
    )
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_SEEDS} seeds: a smoke run")
    add_immune_argument(
        parser, "Fig. 7 and the rules; the sensitivity and ablation rows keep their own settings"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="processes for the sensitivity and ablation rows (results do not depend on it)",
    )
    add_overwrite_argument(parser)


def check_arguments(seeds: int, seed: int, immune: list[str], workers: int) -> Any:
    """Refuse a bad ``--seeds``, ``--seed``, ``--immune`` or ``--workers`` (naming it); the
    controller's config of ``--immune``."""
    if not 1 <= seeds <= fig7.SEEDS_PER_BASE // len(fig7.STARTS):
        raise ValueError(f"--seeds: expected 1..{fig7.SEEDS_PER_BASE // 4}, got {seeds}")
    check_seed(seed)
    check_workers(workers)
    return immune_config(immune)


def run(
    out: Path,
    seeds: int,
    seed: int,
    quick: bool = False,
    immune: list[str] | None = None,
    workers: int = 1,
) -> dict[str, Any]:
    """Run everything into ``out``; returns the metrics (as written to metrics.json)."""
    immune = list(immune or [])
    controller_config = check_arguments(seeds, seed, immune, workers)
    study_seeds = QUICK_STUDY_SEEDS if quick else ablations.DEFAULT_SEEDS
    n_heldout = QUICK_STUDY_SEEDS if quick else ablations.N_HELDOUT
    # --quick: the first QUICK_STUDY_ROWS rows of each table (default first), a smoke run.
    rows = QUICK_STUDY_ROWS if quick else None
    tasks = ablations.tasks_for(
        "sensitivity", ablations.SENSITIVITY[:rows], ["cardinal"], study_seeds, seed, n_heldout
    )
    tasks += ablations.tasks_for(
        "ablations",
        ablations.ABLATIONS[:rows],
        ablations.ABLATION_SCENARIOS,
        study_seeds,
        seed,
        n_heldout,
    )
    tasks += ablations.tasks_for(
        "channel", ablations.CHANNEL[:rows], ablations.CHANNEL_SCENARIOS, study_seeds, seed, 0
    )
    out.mkdir(parents=True, exist_ok=True)
    n_pairs = seeds * len(fig7.STARTS)
    bar = tqdm(total=n_pairs + len(tasks) + 3, desc="reproduce", unit="task")
    try:
        env = aimem_marl.parallel_env(render_mode="rgb_array", start="N")
        bar.set_postfix_str("Fig. 7: primary/secondary pairs")
        pairs, frames = fig7.run_responses(
            env, seeds, seed, controller_config, RECORDED_PAIR, on_pair=lambda _: bar.update()
        )
        fps = env.metadata["render_fps"]
        target_radius = env.config.target_radius
        env_config = env.config.to_dict()
        bearing_weight = default_bearing_weight(env.config)
        env.close()

        bar.set_postfix_str("Figs. 8-9: recognition")
        probe_seed = seed * fig7.SEEDS_PER_BASE
        learned = fig7.most_learned_patterns(pairs)
        recognition = run_recognition(
            learned,
            [p.rules for p in pairs if p.rules],
            probe_seed,
            capacity_memories=QUICK_CAPACITY_MEMORIES if quick else CAPACITY_MEMORIES,
        )
        bar.update()

        bar.set_postfix_str("sensitivity and ablations")
        study = ablations.run_study(tasks, workers=workers, on_task=lambda _: bar.update())

        metrics: dict[str, Any] = {
            "fig7": fig7.summarise_responses(pairs),
            "rules": fig7.rule_table(pairs),
            "recognition": recognition,
            "paper": compare_with_paper(recognition),
            "paper_learned": compare_with_paper(recognition["learned"]),
            "sensitivity": study["sensitivity"],
            "ablations": study["ablations"],
            "channel": study["channel"],
            "config": {
                "seed": seed,
                "seeds": seeds,
                "quick": quick,
                "starts": list(fig7.STARTS),
                "episode_seed": "seed * 1000 + 4 * seed_index + start_index",
                "recorded_pair": {"seed_index": RECORDED_PAIR[0], "start": RECORDED_PAIR[1]},
                "env": env_config,
                "controller": asdict(controller_config),
                "immune_overrides": parse_overrides(immune, "--immune"),
                "study": ablations.study_config(study_seeds, seed, n_heldout),
                "bearing_weight": bearing_weight,
                "recognition": {
                    "memories": {name: asdict(c) for name, c in MEMORIES.items()},
                    "noise_levels": list(NOISE_LEVELS),
                    "paper_trials": PAPER_TRIALS,
                    "probe_seed": f"{probe_seed} + flipped bits",
                },
            },
        }
        bar.set_postfix_str("figures and files")
        write_json(out / "metrics.json", metrics)
        write_csv(out / "episodes.csv", episode_rows(pairs), EPISODE_COLUMNS)
        write_csv(
            out / "traces.csv",
            trace_rows(pairs),
            ("seed_index", "start", "response", "step", "distance"),
        )
        write_csv(out / "rules.csv", metrics["rules"], RULE_COLUMNS)
        fig7.plot_distance(pairs, out / "fig7_distance.png", target_radius)
        for name, filename, fig in (
            ("binary", "fig8_binary.png", 8),
            ("bipolar", "fig9_bipolar.png", 9),
        ):
            plot_recognition_protocols(
                recognition[name],
                out / filename,
                f"Recognition, {name} inputs (cf. paper Fig. {fig})\n{MEMORY_LABELS[name]}",
                PAPER_RATES[name],
            )
        for response in fig7.RESPONSES:
            write_gif(out / f"episode_{response}.gif", frames[response], fps=fps)
        bar.update()
        bar.set_postfix_str("report")
        write_report(out / "REPORT.md", metrics)
        bar.update()
    finally:
        bar.close()
    return metrics


def print_summary(metrics: Mapping[str, Any], out: Path) -> None:
    """The main numbers, for the terminal."""
    f7 = metrics["fig7"]
    print(f"Fig. 7 ({f7['n_seeds']} seeds x 4 starts; mean [95% CI]):")
    for metric in ("steps", "distance_increases", "path_length"):
        print(
            f"  {metric:20s} primary {_ci(f7['primary'][metric])}  "
            f"secondary {_ci(f7['secondary'][metric])}"
        )
    print(
        f"  {'success':20s} primary {_ci(f7['primary']['success'], pct=True)}  "
        f"secondary {_ci(f7['secondary']['success'], pct=True)}"
    )
    for line in recognition_report.summary_lines(metrics):
        print(line)
    print(f"wrote {out}/REPORT.md, metrics.json and figures")


def main(args: argparse.Namespace) -> int:
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else DEFAULT_SEEDS)
    start = time.perf_counter()
    # The arguments are checked before --out is: a bad one is named, not the folder.
    check_arguments(seeds, args.seed, list(args.immune or []), args.workers)
    run_config = {
        "kind": "reproduce",
        "seed": args.seed,
        "seeds": seeds,
        "quick": args.quick,
        "immune_overrides": parse_overrides(args.immune, "--immune"),
    }
    # Written beside --out and renamed into place: the folder is whole or absent.
    with staged_run_folder(args.out, "reproduce", run_config, args.overwrite) as folder:
        write_json(folder / "config.json", run_config)
        metrics = run(folder, seeds, args.seed, args.quick, args.immune, args.workers)
        wall = time.perf_counter() - start
        # Wall time stays out of metrics.json, which must be byte-identical for a given --seed
        # (and for any --workers: the processes it took are the wall time's, beside it).
        timing = {"wall_time_s": round(wall, 2), "workers": args.workers}
        atomic_write_text(folder / "timing.json", json.dumps(timing, indent=2) + "\n")
    print_summary(metrics, args.out)
    print(f"wall time {wall:.1f} s")
    return 0
