"""What the idiotypic network and each heuristic are worth: a sensitivity study and ablations.

Every row runs the joint team controller's primary response (an empty memory) and then its
secondary response (the memory it built) on the pairs of one :class:`Scenario`, with one
:class:`Setting` of :class:`~controllers.teams.ImmuneConfig` overrides:

* :data:`SENSITIVITY`: one row per setting of the network's constants (``k3``, ``k4``,
  ``k5``, ``dt``, the ``m_ij`` initialisation zero / random / learned, the initial stimulus,
  the selection, the normalisation, the persistence), on the cardinal starts.
* :data:`ABLATIONS`: the "no network" table and one row per heuristic switched to the
  paper's literal choice, on the cardinal starts, on a held-out list of random starts
  (:func:`heldout_poses`: a seeded list fixed here, never used to choose a default) and on
  one obstacle layout (:data:`OBSTACLES`).
* :data:`CHANNEL`: per-robot controllers (each robot decides from its own observation) with
  a shared, lossy or private memory, beside the joint controller, without and with
  observation noise: what the robots' channel is worth.

Each row gives primary success, steps and distance rises, secondary success, steps and
the fraction of monotone secondary episodes, with 95% intervals (Student t over pairs,
each pair its own seed; Clopper-Pearson for proportions), and how many primary episodes
ran exactly as under the default (the same distance trace, step for step). Rows are
independent, so :func:`run_study` spreads them over worker processes; the numbers do not
depend on the number of workers.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import aimem_marl
from aimem_marl.config import RodBearingConfig
from controllers.teams import LEARNED_M_FIELDS, ImmuneConfig, with_overrides
from experiments import fig7
from experiments.common import check_workers, process_pool
from experiments.stats import mcnemar_exact

DEFAULT_SEEDS = 20
HELDOUT_SEED = 20_261_214
"""The seed of the held-out start list. Its starts are reported, never used to tune."""
N_HELDOUT = 20
HELDOUT_PAIR_SEED = 500_000
"""Held-out pair k of base seed b is seeded ``HELDOUT_PAIR_SEED + N_HELDOUT * b + k`` (its
controller and env; the starts themselves are the fixed list of :func:`heldout_poses`)."""
OBSTACLES: tuple[tuple[float, float, float, float], ...] = (
    (0.5, 1.2, 0.3, 0.3),
    (-1.2, 0.5, 0.3, 0.3),
    (-0.5, -1.2, 0.3, 0.3),
    (1.2, -0.5, 0.3, 0.3),
)
"""One box (0.3 m square) beside each cardinal approach, 0.5 m off its straight line: a
robot of a team that drives straight in from a cardinal start clips it."""


@dataclass(frozen=True)
class Setting:
    """One row: a name, what it changes, its ImmuneConfig overrides (dotted keys), the
    registered immune controller that runs it (with its options) and the env fields it sets
    on every scenario it runs on."""

    name: str
    description: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    controller: str = "joint-immune"
    options: Mapping[str, Any] = field(default_factory=dict)
    env: Mapping[str, Any] = field(default_factory=dict)  # over the scenario's env

    def config(self) -> ImmuneConfig:
        return with_overrides(ImmuneConfig(), dict(self.overrides))


@dataclass(frozen=True)
class Scenario:
    """Where a row runs: env overrides and the kind of starts."""

    name: str
    description: str
    env: Mapping[str, Any] = field(default_factory=dict)
    starts: str = "cardinal"  # "cardinal" (4 per seed) or "heldout" (one pose per pair)

    def env_config(self) -> RodBearingConfig:
        return RodBearingConfig.from_kwargs(**dict(self.env))


def heldout_poses(
    n: int = N_HELDOUT, seed: int = HELDOUT_SEED, config: RodBearingConfig | None = None
) -> list[tuple[float, float, float]]:
    """``n`` random starts ``(x, y, heading)``: fixed by ``seed``, never used for tuning.

    The env's own rule for a random start: the rod's centre uniform in the arena (a margin
    of half a rod plus a robot radius plus 0.1 m from the walls) and at least
    ``start_distance`` from the target, the heading uniform.
    """
    cfg = config if config is not None else RodBearingConfig()
    rng = np.random.default_rng(seed)
    half = cfg.arena_size / 2.0
    margin = cfg.rod_length / 2.0 + cfg.robot_radius + 0.1
    tx, ty = cfg.target
    poses: list[tuple[float, float, float]] = []
    while len(poses) < n:
        x, y = (float(v) for v in rng.uniform(-half + margin, half - margin, 2))
        heading = float(rng.uniform(-math.pi, math.pi))
        if math.hypot(x - tx, y - ty) >= cfg.start_distance:
            poses.append((round(x, 4), round(y, 4), round(heading, 4)))
    return poses


SCENARIOS: dict[str, Scenario] = {
    "cardinal": Scenario("cardinal", "the four cardinal starts (the paper's)"),
    "heldout": Scenario(
        "heldout",
        f"{N_HELDOUT} held-out random starts (seed {HELDOUT_SEED}, fixed in code)",
        starts="heldout",
    ),
    "obstacles": Scenario(
        "obstacles",
        "the cardinal starts with four boxes beside the approaches",
        env={"obstacles": [list(b) for b in OBSTACLES]},
    ),
    "noisy": Scenario(
        "noisy",
        "the cardinal starts with observation noise 0.01 (per-robot views noised)",
        env={"obs_noise": 0.01},
    ),
}
CHANNEL_SCENARIOS: tuple[str, ...] = ("cardinal", "noisy")
ABLATION_SCENARIOS: tuple[str, ...] = ("cardinal", "heldout", "obstacles")

SENSITIVITY: tuple[Setting, ...] = (
    Setting("default", "the defaults (eq. 8, k4 = 1, k5 = 0.1, dt = 0.5, A0 = 0.5)"),
    Setting("k4=0.3", "antigen stimulation k4 = 0.3", {"network.k4": 0.3}),
    Setting("k4=3", "antigen stimulation k4 = 3", {"network.k4": 3.0}),
    Setting("k5=0", "no death term, k5 = 0", {"network.k5": 0.0}),
    Setting("k5=0.5", "death rate k5 = 0.5", {"network.k5": 0.5}),
    Setting("dt=0.1", "Euler step dt = 0.1 (0.2 time units per control step)", {"network.dt": 0.1}),
    Setting("dt=1", "Euler step dt = 1 (2 time units per control step)", {"network.dt": 1.0}),
    Setting("A0=-2", "initial stimulus -2", {"network.initial_stimulus": -2.0}),
    Setting("A0=2", "initial stimulus 2", {"network.initial_stimulus": 2.0}),
    Setting(
        "m_i rate 0.25",
        "the running average that learns m_i at rate 0.25 (default 0.5)",
        {"network.learning_rate": 0.25},
    ),
    Setting(
        "m_i rate 1",
        "m_i is the latest outcome alone (learning rate 1)",
        {"network.learning_rate": 1.0},
    ),
    Setting(
        "eq. 9 on c, literal",
        "c <- squash(c) and the literal eqs. 7-8 (squash_feedback, no normalisation)",
        {"network.squash_feedback": True, "network.normalise": False},
    ),
    Setting("full, m_ij=0", "eq. 7 with m_ij = 0 (equals eq. 8)", {"network.mode": "full"}),
    Setting(
        "full, m_ij random",
        "eq. 7, m_ij uniform in [-0.5, 0.5] (seeded), k3 = 1",
        {"network.mode": "full", "network.idiotypic_init": "random"},
    ),
    Setting(
        "full, m_ij random, k3=0",
        "eq. 7, random m_ij, no suppression term (k3 = 0)",
        {"network.mode": "full", "network.idiotypic_init": "random", "network.k3": 0.0},
    ),
    Setting(
        "full, m_ij random, k3=3",
        "eq. 7, random m_ij, suppression weighted k3 = 3",
        {"network.mode": "full", "network.idiotypic_init": "random", "network.k3": 3.0},
    ),
    Setting(
        "full, m_ij learned",
        "eq. 7, m_ij from 0, learned (a success makes b suppress the others), k3 = 1",
        {"network.mode": "full", "network.learn_idiotypic": True},
    ),
    Setting(
        "roulette",
        "selection by softmax(a / 0.1) instead of the maximum",
        {"network.selection": "roulette"},
    ),
    Setting(
        "no normalisation",
        "the literal eqs. 7-8: stimuli not re-centred (see IdiotypicConfig.normalise)",
        {"network.normalise": False},
    ),
    Setting(
        "reset per antigen",
        "stimuli restart at each new antigen (persistence='antigen')",
        {"network.persistence": "antigen"},
    ),
)

PAPER_LITERAL: dict[str, Any] = {
    "bearing_weight": 0.0,
    "prime_from_memory": False,
    "memorize_only_best": False,
    "learn_from_memory": False,
    "failure_reinforcement": "proportional",
    "memorize_threshold": 0.0,
    "fulfil_threshold": 0.0,
    "update_order": "after_selection",
    "failed_recall_unsuitable": False,
    "memory.one_per_antigen": False,
    "memory.capacity": 4,
    "memory.tie_policy": "high",
}
"""Every heuristic at the paper's literal choice (the objective D alone, no priming, every
fulfilling behaviour memorised, a memory response ends the step, failures suppressed in
proportion to the loss, any fall of the objective fulfils it, the concentrations updated
after the selection, the memory answering whenever it decodes, eq. 10 over every pair, and
of them p = 4, eq. 13's ``>=`` at theta). It keeps this package's reading of the network's
equations (stimuli re-centred, eq. 9 squashing a separate stimulus: the *paper literal,
eq. 9 on c* row takes the literal ones too), of the antigen (heading and sector: *antigen from
location* is the other reading), of the stimuli's persistence (the paper does not say when
they restart) and its learned ``m_i`` (the *paper literal, m_i from D* row computes it from
``D``, :data:`PAPER_LITERAL_FROM_D`)."""

PAPER_LITERAL_FROM_D: dict[str, Any] = {
    **{key: value for key, value in PAPER_LITERAL.items() if key not in LEARNED_M_FIELDS},
    "stimulation": "distance",
}
""":data:`PAPER_LITERAL` with ``m_i`` computed from ``D``, the paper's affinity (each
behaviour's predicted one-step fall of ``D``), instead of learned: the heuristics that act
only on a learned ``m`` (``LEARNED_M_FIELDS``: the failure's suppression, the memory's
training of the network, priming) have nothing to act on and stay at their defaults, which
``ImmuneConfig`` requires."""

ABLATIONS: tuple[Setting, ...] = (
    Setting("default", "the defaults: persistent idiotypic network and every heuristic on"),
    Setting("table (no network)", "greedy table of learned m_i, seeded ties", {"primary": "table"}),
    Setting("bearing term off", "the paper's objective D alone", {"bearing_weight": 0.0}),
    # kappa's size, about half and twice the derived default (0.203 m/rad, controllers.teams).
    Setting(
        "bearing weight 0.1",
        "J = D + 0.1 |bearing| (kappa about half its default)",
        {"bearing_weight": 0.1},
    ),
    Setting(
        "bearing weight 0.4",
        "J = D + 0.4 |bearing| (kappa about twice its default)",
        {"bearing_weight": 0.4},
    ),
    Setting("priming off", "unseen antigens start at m = 0", {"prime_from_memory": False}),
    Setting(
        "memorise any fulfilling",
        "not only the network's best (the paper's step 15)",
        {"memorize_only_best": False},
    ),
    Setting(
        "memory does not train",
        "a memory response ends the step (the paper's steps 3-5)",
        {"learn_from_memory": False},
    ),
    Setting(
        "failure proportional",
        "a failure suppresses in proportion to its loss, not to -1",
        {"failure_reinforcement": "proportional"},
    ),
    Setting(
        "memorize_threshold=0.3",
        "memorise gains of 0.3 forward steps or more",
        {"memorize_threshold": 0.3},
    ),
    Setting(
        "memorize_threshold=0.6",
        "memorise gains of 0.6 forward steps or more",
        {"memorize_threshold": 0.6},
    ),
    Setting(
        "fulfil: any fall",
        "J falling at all fulfils the objective (fulfil_threshold = 0, default 0.05)",
        {"fulfil_threshold": 0.0},
    ),
    Setting(
        "update after selection",
        "the paper's order: select, then integrate eqs. 7-8, in network steps only",
        {"update_order": "after_selection"},
    ),
    Setting(
        "failed recall retried",
        "a recall that failed stays suitable (the paper's step 3, read literally)",
        {"failed_recall_unsuitable": False},
    ),
    Setting(
        "eq. 10 over every pair",
        "an antigen keeps every behaviour memorised for it, not only the latest",
        {"memory.one_per_antigen": False},
    ),
    Setting(
        "eq. 9 on c",
        "eq. 9 on the concentration, c <- squash(c) after each Euler step (squash_feedback; "
        "the stimuli still re-centred as by default, so c can leave (0, 1))",
        {"network.squash_feedback": True},
    ),
    Setting(
        "fulfil: D may rise",
        "a fall of J fulfils even where D rose by more than 1 mm (fulfil_needs_distance)",
        {"fulfil_needs_distance": False},
    ),
    Setting(
        "gains unclipped",
        "m_i averages each gain as measured, not clipped to [-1, 1] (clip_reinforcement)",
        {"network.clip_reinforcement": False},
    ),
    Setting(
        "episode limit 600",
        "episodes end after 600 control steps, not 300 (the env's max_cycles)",
        env={"max_cycles": 600},
    ),
    Setting(
        "network kept",
        "the network keeps its learned m_i across episodes (keep_network)",
        {"keep_network": True},
    ),
    Setting(
        "memory of 4 pairs",
        "eqs. 10 and 12's p = 4: the memory keeps its 4 latest pairs",
        {"memory.capacity": 4},
    ),
    Setting(
        "tie at theta on",
        "eq. 13 read literally: an output unit at y_net = theta is on",
        {"memory.tie_policy": "high"},
    ),
    Setting(
        "antigen from location",
        "the paper's \"location\" read as places in the arena's frame, blind to the heading",
        {"situation": "location"},
    ),
    # m_i computed rather than learned (ImmuneConfig.stimulation): from a one-step look-ahead
    # on the team's kinematic model, which the learned m_i does not need.
    Setting(
        "m_i from D",
        "m_i computed, not learned: each behaviour's predicted one-step fall of D (the "
        "paper's affinity) on the team's kinematic model",
        {"stimulation": "distance"},
    ),
    Setting(
        "m_i from J",
        "m_i computed, not learned: each behaviour's predicted one-step fall of J",
        {"stimulation": "objective"},
    ),
    Setting("paper literal", "every heuristic at the paper's choice", PAPER_LITERAL),
    Setting(
        "paper literal, eq. 9 on c",
        "every heuristic at the paper's choice, eq. 9 on c and the literal eqs. 7-8",
        {**PAPER_LITERAL, "network.squash_feedback": True, "network.normalise": False},
    ),
    Setting(
        "paper literal, m_i from D",
        "every heuristic at the paper's choice, m_i computed from D (the paper's affinity), "
        "not learned",
        PAPER_LITERAL_FROM_D,
    ),
    Setting(
        "paper literal, limit 600",
        "every heuristic at the paper's choice, episodes of up to 600 control steps",
        PAPER_LITERAL,
        env={"max_cycles": 600},
    ),
    Setting(
        "table, paper literal",
        "the table with every heuristic at the paper's choice",
        {**PAPER_LITERAL, "primary": "table"},
    ),
)


CHANNEL: tuple[Setting, ...] = (
    Setting("joint (reference)", "the paper's joint controller: one B-cell, one memory"),
    Setting(
        "shared memory",
        "one B-cell per robot, one memory: an instant noiseless channel",
        controller="per-robot-shared",
    ),
    Setting(
        "lossy, p=0.9",
        "own memories, each write reaches the partner with probability 0.9",
        controller="per-robot-lossy",
        options={"channel_p": 0.9},
    ),
    Setting(
        "lossy, p=0.5",
        "own memories, each write reaches the partner with probability 0.5",
        controller="per-robot-lossy",
        options={"channel_p": 0.5},
    ),
    Setting("private memory", "own memories, no channel", controller="per-robot-private"),
    Setting(
        "shared, common seeding",
        "identical per-robot controllers with common randomness, one memory",
        controller="per-robot-common",
    ),
)
"""What the robots' channel is worth: per-robot controllers, each deciding from its own
observation, with a shared, lossy or no memory channel."""


# --- running --------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """One row of a table: a setting on a scenario, ``seeds`` seeds (held-out: poses)."""

    table: str
    setting: Setting
    scenario: Scenario
    seeds: int
    base_seed: int
    n_heldout: int


def scenario_pairs(
    scenario: Scenario, seeds: int, base_seed: int, n_heldout: int = N_HELDOUT
) -> list[tuple[int, str, int, tuple[float, float, float] | None]]:
    """``(seed_index, start label, seed, pose or None)`` of every pair of a scenario.

    Cardinal starts: ``seeds`` pairs, pair ``k`` from start ``STARTS[k % 4]`` with seed
    :func:`fig7.episode_seed` ``(base_seed, k // 4, k % 4)`` (``seeds / 4`` per start).
    Held-out: one pair per pose of :func:`heldout_poses` (at most :data:`N_HELDOUT`), pair
    ``k`` seeded ``HELDOUT_PAIR_SEED + N_HELDOUT * base_seed + k``.
    """
    if scenario.starts == "heldout":
        if not 0 <= n_heldout <= N_HELDOUT:
            raise ValueError(f"n_heldout: expected 0..{N_HELDOUT}, got {n_heldout}")
        poses = heldout_poses(n_heldout, config=scenario.env_config())
        first = HELDOUT_PAIR_SEED + N_HELDOUT * base_seed
        return [(k, "random", first + k, pose) for k, pose in enumerate(poses)]
    n = len(fig7.STARTS)
    return [
        (k, fig7.STARTS[k % n], fig7.episode_seed(base_seed, k // n, k % n), None)
        for k in range(seeds)
    ]


def _digest(distances: Sequence[float]) -> str:
    return hashlib.sha256(np.asarray(distances, dtype=np.float64).tobytes()).hexdigest()[:16]


def run_task(task: Task) -> tuple[dict[str, Any], list[str]]:
    """One row's summary and its primary episodes' trace digests (in pair order).

    The summary keeps each pair's outcome (``pair_success``: primary and secondary success,
    in pair order) for the paired test against the table's first row."""
    from controllers import make_controller

    setting = task.setting
    env_config = RodBearingConfig.from_kwargs(**{**task.scenario.env, **setting.env})
    env = aimem_marl.parallel_env(config=env_config)
    config = setting.config()
    pairs = []
    for seed_index, start, seed, pose in scenario_pairs(
        task.scenario, task.seeds, task.base_seed, task.n_heldout
    ):
        controller = make_controller(
            setting.controller, env, seed=seed, immune=config, **dict(setting.options)
        )
        pair, _, _ = fig7.run_response_pair(
            env, start, seed, seed_index, pose=pose, controller=controller
        )
        pairs.append(pair)
    env.close()
    summary = summarise_pairs(pairs)
    summary["pair_success"] = {
        "primary": [bool(p.primary.success) for p in pairs],
        "secondary": [bool(p.secondary.success) for p in pairs],
    }
    return summary, [_digest(p.primary.distances) for p in pairs]


def summarise_pairs(pairs: Sequence[fig7.ResponsePair]) -> dict[str, Any]:
    """A row: primary/secondary success, steps, rises; 95% intervals over pairs."""

    def interval(values: Sequence[float]) -> dict[str, Any]:
        return fig7.t_interval(values, lower=0.0)

    n = len(pairs)
    primary = [p.primary for p in pairs]
    secondary = [p.secondary for p in pairs]
    return {
        "n_pairs": n,
        "primary_success": fig7.proportion(sum(r.success for r in primary), n),
        "primary_steps": interval([r.steps for r in primary]),
        "primary_rises_1mm": interval([len(fig7.rises(r.distances, 0.001)) for r in primary]),
        "primary_rises_5mm": interval([len(fig7.rises(r.distances, 0.005)) for r in primary]),
        "primary_rod_dropped": sum(r.rod_dropped for r in primary),
        "memory_size": interval([p.secondary.extra["memory_size"] for p in pairs]),
        "secondary_success": fig7.proportion(sum(r.success for r in secondary), n),
        "secondary_steps": interval([r.steps for r in secondary]),
        "secondary_monotone": fig7.proportion(
            sum(len(fig7.rises(r.distances, 0.001)) == 0 for r in secondary), n
        ),
    }


def tasks_for(
    table: str,
    settings: Sequence[Setting],
    scenarios: Sequence[str],
    seeds: int,
    base_seed: int,
    n_heldout: int,
) -> list[Task]:
    return [
        Task(table, setting, SCENARIOS[name], seeds, base_seed, n_heldout)
        for setting in settings
        for name in scenarios
    ]


def run_study(
    tasks: Sequence[Task],
    workers: int = 1,
    on_task: Callable[[Task], None] | None = None,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Every task's row, as ``{table: {setting: {scenario: row}}}``.

    Each row also gets ``same_primary_as_default``: how many of its primary episodes ran
    exactly as the same table's first row (its ``"default"`` or reference) on the same
    scenario (identical distance traces). ``workers > 1`` runs tasks in that many
    processes; the rows are the same.
    """
    check_workers(workers, "workers")
    results: list[tuple[dict[str, Any], list[str]]] = []
    if workers == 1:
        for task in tasks:
            results.append(run_task(task))
            if on_task is not None:
                on_task(task)
    else:
        with process_pool(workers, spawn=False) as pool:
            for task, result in zip(tasks, pool.map(run_task, tasks), strict=True):
                results.append(result)
                if on_task is not None:
                    on_task(task)
    study: dict[str, dict[str, dict[str, Any]]] = {}
    digests: dict[tuple[str, str, str], list[str]] = {}
    for task, (row, digest) in zip(tasks, results, strict=True):
        row = {**row, "description": task.setting.description}
        row["overrides"] = dict(task.setting.overrides)
        row["controller"] = task.setting.controller
        row["options"] = dict(task.setting.options)
        row["env"] = dict(task.setting.env)
        study.setdefault(task.table, {}).setdefault(task.setting.name, {})[task.scenario.name] = row
        digests[(task.table, task.setting.name, task.scenario.name)] = digest
    first: dict[str, str] = {}
    for task in tasks:
        first.setdefault(task.table, task.setting.name)
    for (table, name, scenario), digest in digests.items():
        default = digests.get((table, first[table], scenario))
        row = study[table][name][scenario]
        row["same_primary_as_default"] = (
            None if default is None else sum(a == b for a, b in zip(digest, default, strict=True))
        )
    for table, settings in study.items():
        for scenarios in settings.values():
            for scenario, row in scenarios.items():
                reference = settings[first[table]].get(scenario)
                row["paired_vs_default"] = (
                    None if reference is None else paired_test(row, reference)
                )
    return study


def paired_test(row: dict[str, Any], reference: dict[str, Any]) -> dict[str, Any]:
    """Exact McNemar tests of a row's primary and secondary success against the reference
    row's on the same pairs: the pairs only the row won, only the reference won, and p."""
    out: dict[str, Any] = {}
    for response in ("primary", "secondary"):
        mine, theirs = row["pair_success"][response], reference["pair_success"][response]
        only_row = sum(a and not b for a, b in zip(mine, theirs, strict=True))
        only_reference = sum(b and not a for a, b in zip(mine, theirs, strict=True))
        out[response] = {
            "only_row": only_row,
            "only_default": only_reference,
            "p": mcnemar_exact(only_row, only_reference),
        }
    return out


def study_config(seeds: int, base_seed: int, n_heldout: int) -> dict[str, Any]:
    """What the study ran, for metrics.json."""
    return {
        "seeds": seeds,
        "base_seed": base_seed,
        "pairs_per_row": {"cardinal": seeds, "obstacles": seeds, "heldout": n_heldout},
        "heldout": {
            "seed": HELDOUT_SEED,
            "pair_seed": f"{HELDOUT_PAIR_SEED} + {N_HELDOUT} * base_seed + index",
            "poses": [list(p) for p in heldout_poses(n_heldout)],
        },
        "obstacles": [list(b) for b in OBSTACLES],
        "cardinal_pair": "pair k: start STARTS[k % 4], seed base_seed * 1000 + k",
    }
