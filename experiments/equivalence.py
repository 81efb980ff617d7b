"""The batched env against the single env: the same episodes, the same outcomes?

``aimem bench equivalence [--seed S] [--out DIR]`` plays the first episode of
:data:`EPISODES` seeded worlds (seeds ``S, S + 1, ...``) under one fixed controller
(:func:`greedy_towards_target`), once in the batched env (:class:`~aimem_marl.vector.
RodBearingVecEnv`, its default ``apart`` layout, whose offsets round differently from a lone
world's) and once in a loop of single envs (:class:`~aimem_marl.vector.RodBearingLoopVecEnv`),
in a world that leaves some episodes short of the target (random starts, two obstacles, 30
steps), and counts the episodes whose outcome and length agree. With ``--out`` it writes
``equivalence.json`` and ``REPORT.md`` there.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from experiments.stats import clopper_pearson

EPISODES = 200
# Obstacles to push against, and a budget that leaves some episodes short of the target.
WORLD: dict[str, Any] = {
    "start": "random",
    "max_cycles": 30,
    "obstacles": ((-1.0, 0.5, 0.8, 0.8), (1.2, -0.8, 0.8, 0.8)),
}


def greedy_towards_target(observations: np.ndarray) -> np.ndarray:
    """A fixed controller: the team turns towards the target, then drives at it.

    The target is seen from the rod's centre (the mean of the robots' views of it); both robots
    take the same behaviour.
    """
    dx, dy = observations[..., 11].mean(axis=1), observations[..., 12].mean(axis=1)
    bearing = np.arctan2(dy, dx)
    team = np.where(np.abs(bearing) < 0.35, 2, np.where(bearing > 0, 0, 1))
    return np.repeat(team[:, None], 2, axis=1).astype(np.int64)


def first_episode_outcomes(vec: Any, seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Success (0/1) and length of each world's first episode under
    :func:`greedy_towards_target`."""
    obs, _ = vec.reset(seed=seeds)
    outcome = np.full(len(seeds), -1)
    length = np.zeros(len(seeds), dtype=int)
    while (outcome < 0).any():
        obs, _, _, _, infos = vec.step(greedy_towards_target(obs))
        for i in np.flatnonzero(infos["_final"] & (outcome < 0)):
            outcome[i] = int(infos["final_info"][i]["success"])
            length[i] = infos["final_info"][i]["step"]
    return outcome, length


def measure(seed: int = 0, episodes: int = EPISODES) -> dict[str, Any]:
    """Both envs' first episodes of seeds ``seed .. seed + episodes - 1``, compared."""
    from aimem_marl.vector import RodBearingLoopVecEnv, RodBearingVecEnv

    seeds = list(range(seed, seed + episodes))
    start = time.perf_counter()
    runs = {}
    for name, make in (("batched", RodBearingVecEnv), ("single", RodBearingLoopVecEnv)):
        vec = make(episodes, **WORLD)
        try:
            runs[name] = first_episode_outcomes(vec, seeds)
        finally:
            vec.close()
    (batched, batched_steps), (single, single_steps) = runs["batched"], runs["single"]
    return {
        "episodes": episodes,
        "seeds": [seeds[0], seeds[-1]],
        "world": {k: list(map(list, v)) if k == "obstacles" else v for k, v in WORLD.items()},
        "successes": {"batched": int(batched.sum()), "single": int(single.sum())},
        "same_outcome": int((batched == single).sum()),
        "same_length": int((batched_steps == single_steps).sum()),
        "mean_steps": {
            "batched": float(batched_steps.mean()),
            "single": float(single_steps.mean()),
        },
        "wall_time_s": time.perf_counter() - start,
    }


def summary_lines(result: dict[str, Any]) -> list[str]:
    """The comparison in a few lines (printed, and the report's core)."""
    n = result["episodes"]
    lines = [f"equivalence: {n} first episodes, seeds {result['seeds'][0]}..{result['seeds'][1]}"]
    for name in ("batched", "single"):
        k = result["successes"][name]
        low, high = clopper_pearson(k, n)
        lines.append(
            f"  {name:8s}: {k} successes, {k / n:.1%} [{low:.1%}, {high:.1%}]; mean length "
            f"{result['mean_steps'][name]:.2f} steps"
        )
    lines.append(
        f"  agree: outcome in {result['same_outcome']} of {n}, length in "
        f"{result['same_length']} of {n}"
    )
    return lines


def report(result: dict[str, Any], lines: list[str]) -> str:
    """REPORT.md of one run."""
    n = result["episodes"]
    return "\n".join(
        [
            "# The batched env against the single env",
            "",
            f"Command: `aimem bench equivalence --seed {result['seeds'][0]} --out DIR` (wall "
            f"time {result['wall_time_s']:.0f} s).",
            "",
            f"The first episode of {n} seeded worlds, played by one fixed controller (the team "
            "turns towards the target, then drives at it: "
            "`experiments.equivalence.greedy_towards_target`), in the batched env "
            "(`RodBearingVecEnv`, its default `apart` layout: the worlds side by side, so their "
            "coordinates carry offsets and round differently from a lone world's) and in a loop "
            "of single envs (`RodBearingLoopVecEnv`), each world from the same seed in both. The "
            f"world leaves some episodes short of the target: {WORLD['start']} starts, "
            f"{len(WORLD['obstacles'])} obstacles, {WORLD['max_cycles']} control steps. "
            "Success rates: exact 95% Clopper-Pearson intervals over the starts "
            "(a sample of starts); the agreement counts are of these episodes.",
            "",
            "```",
            *lines,
            "```",
            "",
            "## What this does not show",
            "",
            "- **Other controllers and worlds.** One fixed controller in one world: a learner's "
            "episodes, or longer ones, run further on the last bits that differ.",
            "- **Other CPUs.** The figures are this machine's; `tests/test_vector.py` runs "
            "the same comparison and allows 1% of the episodes to differ in outcome or length "
            "elsewhere.",
            "- **Trajectories.** Outcomes and lengths, not poses: `tests/test_vector.py` "
            "checks the observations over whole episodes against the single env's (within "
            "1e-6).",
            "",
        ]
    )


def agrees(result: dict[str, Any]) -> bool:
    """The same successes in both, and at most 1% of the episodes apart in outcome or length
    (the last bits of another CPU's libm may move an episode; on this one none moves)."""
    n = result["episodes"]
    most_apart = n // 100
    return (
        result["successes"]["batched"] == result["successes"]["single"]
        and n - result["same_outcome"] <= most_apart
        and n - result["same_length"] <= most_apart
    )


def main(seed: int, out: Path | None = None) -> int:
    """Print the comparison (and, with ``out``, write ``out/REPORT.md`` and
    ``out/equivalence.json``); exit status 1 when the two envs disagree (:func:`agrees`)."""
    from experiments.common import atomic_write_text, updated_folder, write_json

    result = measure(seed)
    lines = summary_lines(result)
    print("\n".join(lines))
    if out is not None:
        with updated_folder(out) as folder:  # both files as one set
            write_json(folder / "equivalence.json", result)
            atomic_write_text(folder / "REPORT.md", report(result, lines))
        print(f"wrote {out}/REPORT.md and equivalence.json")
    return 0 if agrees(result) else 1
