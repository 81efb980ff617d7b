"""``aimem bench soak``: a long run of random actions that counts broken physics invariants.

Random actions (uniform behaviours or wheel speeds, held for 1-10 steps, shared by both
robots four times in five) drive seeded random starts in three worlds: the default one,
continuous actions, and one with obstacles and a hazard. Every control step counts:

* ``nan``: an observation, reward or body position that is not finite;
* ``outside``: a robot or the rod's centre outside the arena;
* ``rod_length``: while the rod is held, the robots' centres (the rod's pivots) further from
  ``rod_length`` apart than :data:`ROD_TOLERANCE` of it.

All three must be 0. It reads the pymunk bodies themselves, not the observations, which
are clipped to the observation space.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

import aimem_marl
from experiments.common import SEED_LIMIT

ROD_TOLERANCE = 0.01
SOAK_WORLDS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("default", {}),
    ("continuous", {"action_type": "continuous"}),
    (
        "obstacles+hazard",
        {
            "obstacles": ((1.6, 1.6, 0.6, 0.6), (-1.6, -1.2, 0.3, 1.2), (0.0, -2.4, 1.5, 0.1)),
            "hazards": ((1.6, -1.6, 0.3),),
        },
    ),
)


# The most control steps a soak takes (``--steps``): about a day at the env's rate, a
# thousand times the README's run; more is refused before any step, not left running.
MAX_STEPS = 10**9
# Seeds as the trainer takes them (Args.seed: torch's generators take 64 bits).
MAX_SEED = SEED_LIMIT - 1  # every command's seed range


@dataclass
class SoakResult:
    """What a soak counted, per world and in all."""

    steps: int = 0
    episodes: int = 0
    nan: int = 0
    outside: int = 0
    rod_length: int = 0
    max_rod_error: float = 0.0
    """Largest relative deviation of the held rod's length seen."""
    wall_time_s: float = 0.0
    worlds: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def violations(self) -> int:
        return self.nan + self.outside + self.rod_length


class _RandomDriver:
    """Random actions held for 1-10 steps, shared by both robots four times in five: long
    enough episodes to reach the walls and obstacles, and disagreements that drop the rod."""

    def __init__(self, env: Any, rng: np.random.Generator) -> None:
        self.agents = env.possible_agents
        self.continuous = env.config.action_type == "continuous"
        self.v_max = env.config.max_wheel_speed
        self.rng = rng
        self.actions: dict[str, Any] = {}
        self.left = 0

    def _one(self) -> Any:
        if self.continuous:
            return self.rng.uniform(-self.v_max, self.v_max, 2).astype(np.float32)
        return int(self.rng.integers(4))

    def __call__(self) -> dict[str, Any]:
        if self.left == 0:
            self.left = int(self.rng.integers(1, 11))
            if self.rng.random() < 0.8:
                self.actions = dict.fromkeys(self.agents, self._one())
            else:
                self.actions = {agent: self._one() for agent in self.agents}
        self.left -= 1
        return self.actions


def soak_world(
    name: str, kwargs: dict[str, Any], steps: int, seed: int, bar: Any = None
) -> SoakResult:
    """``steps`` control steps of random actions in one world; the counts."""
    env = aimem_marl.parallel_env(start="random", **kwargs)
    cfg = env.config
    half = cfg.arena_size / 2.0
    driver = _RandomDriver(env, np.random.default_rng(seed))
    result = SoakResult()
    observations, _ = env.reset(seed=seed)
    result.episodes = 1
    start = time.perf_counter()
    for step in range(steps):
        observations, rewards, _, _, _ = env.step(driver())
        world = env.world
        bodies = (*world.robots, world.rod)
        positions = [tuple(body.position) for body in bodies]
        finite = all(math.isfinite(v) for p in positions for v in p)
        finite = finite and all(np.isfinite(o).all() for o in observations.values())
        finite = finite and all(math.isfinite(r) for r in rewards.values())
        result.nan += not finite
        result.outside += any(abs(x) > half or abs(y) > half for x, y in positions)
        if world.rod_attached:
            (ax, ay), (bx, by) = positions[0], positions[1]
            error = abs(math.hypot(ax - bx, ay - by) - cfg.rod_length) / cfg.rod_length
            result.max_rod_error = max(result.max_rod_error, error)
            result.rod_length += error > ROD_TOLERANCE
        if not env.agents:
            env.reset()
            result.episodes += 1
        if bar is not None and step % 1000 == 999:
            bar.update(1000)
    if bar is not None:
        bar.update(steps % 1000)
    result.steps = steps
    result.wall_time_s = time.perf_counter() - start
    env.close()
    return result


def soak(steps: int, seed: int = 0, progress: bool = True) -> SoakResult:
    """Split ``steps`` over :data:`SOAK_WORLDS` and add up the counts."""
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= MAX_STEPS:
        raise ValueError(f"--steps: expected an integer in [1, {MAX_STEPS}], got {steps!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"--seed: expected an integer in [0, {MAX_SEED}], got {seed!r}")
    total = SoakResult()
    shares = [steps // len(SOAK_WORLDS)] * len(SOAK_WORLDS)
    shares[0] += steps - sum(shares)
    with tqdm(total=steps, desc="soak", unit="step", disable=not progress) as bar:
        for index, ((name, kwargs), share) in enumerate(zip(SOAK_WORLDS, shares, strict=True)):
            if share == 0:
                continue
            part = soak_world(name, kwargs, share, seed + index, bar)
            for key in ("steps", "episodes", "nan", "outside", "rod_length"):
                setattr(total, key, getattr(total, key) + getattr(part, key))
            total.max_rod_error = max(total.max_rod_error, part.max_rod_error)
            total.wall_time_s += part.wall_time_s
            total.worlds[name] = {
                "steps": part.steps,
                "episodes": part.episodes,
                "nan": part.nan,
                "outside": part.outside,
                "rod_length": part.rod_length,
                "max_rod_error": part.max_rod_error,
            }
    return total


def report(result: SoakResult, seed: int, cpu_s: float, lines: list[str]) -> str:
    """REPORT.md of a soak: what it ran, the counts it printed (``lines``), what it does not
    show."""
    n = result.steps
    worlds = ", ".join(f"`{name}`" for name, _ in SOAK_WORLDS)
    return "\n".join(
        [
            "# Physics soak",
            "",
            f"Command: `aimem bench soak --steps {n} --seed {seed} --out DIR` (wall time "
            f"{result.wall_time_s:.0f} s, {cpu_s:.0f} s of CPU time; the wall time says how "
            "busy the machine was, not how fast the env is).",
            "",
            "Random actions (uniform behaviours or wheel speeds, held for 1–10 control steps, "
            "shared by both robots four times in five) from seeded random starts, an equal "
            f"share of the steps in each world ({worlds}: the default one, continuous actions, "
            "and one with three obstacles and a hazard). Each control step counts a NaN "
            "(observation, reward or body position not finite), a robot or the rod's centre "
            "outside the arena, and, while the rod is held, the robots' centres (the rod's "
            f"pivots) further than {ROD_TOLERANCE:.0%} from `rod_length` apart. Positions and "
            "distances are read off the pymunk bodies, not the observations (which are "
            "clipped to the observation space).",
            "",
            "```",
            *lines,
            "```",
            "",
            "## What this does not show",
            "",
            "- The three worlds are the default geometry and two variants, all within the "
            "config's tunnelling bound; other geometries are not run.",
            "- Random actions reach walls and obstacles often but are not adversarial.",
            f"- {n:,} steps bound the rate of a violation at these settings, they do not rule "
            f"it out: with none seen, below {3 / n:.1e} per step at 95% (the rule of three).",
            "",
        ]
    )


def main(steps: int, seed: int, out: Any = None) -> int:
    """Print the counts (and, with ``out``, write ``out/REPORT.md`` and ``out/soak.json``);
    exit status 1 when any invariant broke."""
    from experiments.common import atomic_write_text, updated_folder, write_json

    cpu = time.process_time()
    result = soak(steps, seed)
    cpu_s = time.process_time() - cpu
    lines = [
        f"soak: {result.steps} control steps, {result.episodes} episodes, seed {seed}, "
        f"{result.wall_time_s:.1f} s ({result.steps / result.wall_time_s:.0f} steps/s)"
    ]
    for name, counts in result.worlds.items():
        lines.append(
            f"  {name:17s}: {counts['steps']:8d} steps, {counts['episodes']:6d} episodes; "
            f"NaN {counts['nan']}, outside the arena {counts['outside']}, rod length beyond "
            f"{ROD_TOLERANCE:.0%} {counts['rod_length']} (largest {counts['max_rod_error']:.2%})"
        )
    lines.append(
        f"violations: NaN {result.nan}, robots/rod outside the arena {result.outside}, "
        f"rod length beyond {ROD_TOLERANCE:.0%} {result.rod_length}"
    )
    print("\n".join(lines))
    if out is not None:
        record = {
            "steps": result.steps,
            "seed": seed,
            "episodes": result.episodes,
            "violations": {
                "nan": result.nan,
                "outside": result.outside,
                "rod_length": result.rod_length,
            },
            "max_rod_error": result.max_rod_error,
            "worlds": result.worlds,
            "wall_time_s": result.wall_time_s,
            "cpu_time_s": cpu_s,
        }
        with updated_folder(out) as folder:  # both files as one set
            write_json(folder / "soak.json", record)
            atomic_write_text(folder / "REPORT.md", report(result, seed, cpu_s, lines))
        print(f"wrote {out}/REPORT.md and soak.json")
    return 0 if result.violations == 0 else 1
