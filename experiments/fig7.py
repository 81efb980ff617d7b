"""Primary vs secondary immune response (the paper's Figs. 6-7), measured over seeds.

The paper's section 6 runs the joint team controller from the four cardinal starts: a
*primary-response* episode with an empty memory (the idiotypic network learns, the memory
stores the fulfilling behaviours), then a *secondary-response* episode with that memory.
Fig. 7 shows one distance trace of each; Fig. 6 "some association rules" the primary response
generated. This module repeats both over seeds and quantifies what the figures only show:

* :func:`run_response_pair`: one primary episode from an empty memory, then one secondary
  episode with the memory it built, both from the same start, one controller;
* :func:`run_responses`: that for every start and seed, each pair with its own seed
  (:func:`episode_seed`);
* :func:`summarise_responses`: steps, distance increases (the oscillation), path length,
  final distance and success of each response, with 95% confidence intervals over seeds,
  and the paired difference secondary - primary;
* :func:`rule_table`: the (antigen -> behaviour) associations the primary responses
  memorised, with how often each was learned (Fig. 6);
* :func:`rise_summary`: the distance rises counted at 1 mm, 5 mm and 1 cm, with their sizes;
* :func:`plot_distance`: D against control step, one panel per start and one over all, and
  below them the per-step change of D with the three thresholds.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from aimem_marl.behaviours import BEHAVIOUR_LABELS, BEHAVIOUR_NAMES
from aimem_marl.encoding import (
    DEFAULT_CODE,
    TARGET_STATUS_MEANING,
    TARGET_STATUS_NAMES,
    TEAM_STATUS_NAMES,
    Representation,
)
from controllers import finisher
from controllers.teams import ImmuneConfig, JointTeamController
from experiments.common import EpisodeResult, run_episode, save_figure
from experiments.recognition import PatternPair
from experiments.stats import proportion, t_interval

STARTS: tuple[str, ...] = ("N", "E", "S", "W")
RESPONSES: tuple[str, ...] = ("primary", "secondary")
# Scalar episode metrics summarised with a t-interval; success is summarised as a proportion.
METRICS: tuple[str, ...] = ("steps", "distance_increases", "path_length", "final_distance")
SEEDS_PER_BASE = 1000
RISE_THRESHOLDS: tuple[float, ...] = (0.001, 0.005, 0.01)
"""Rises of D are counted above each of these (m): 1 mm (physics jitter), 5 mm, 1 cm."""


def episode_seed(base_seed: int, seed_index: int, start_index: int) -> int:
    """The seed of the ``seed_index``-th pair from start ``STARTS[start_index]``.

    ``base_seed * 1000 + 4 * seed_index + start_index``: every pair has its own seed. The
    geometry is rotation-symmetric, so one controller seed would give the same trajectory
    from every start; distinct seeds make the four starts distinct samples.
    """
    if not 0 <= seed_index < SEEDS_PER_BASE // len(STARTS):
        raise ValueError(
            f"seed_index: expected 0..{SEEDS_PER_BASE // len(STARTS) - 1}, got {seed_index}"
        )
    return base_seed * SEEDS_PER_BASE + len(STARTS) * seed_index + start_index


@dataclass
class ResponsePair:
    """A primary-response episode and the secondary-response episode that followed it."""

    seed_index: int
    start: str
    seed: int
    primary: EpisodeResult
    secondary: EpisodeResult
    rules: list[PatternPair] = field(default_factory=list)  # the memory after the primary


def decode_antigen(antigen: np.ndarray, representation: Representation) -> tuple[int, int]:
    """(team status, target status) of an antigen of :data:`DEFAULT_CODE`."""
    table = DEFAULT_CODE.all_antigens(representation)
    match = np.flatnonzero((table == np.asarray(antigen)).all(axis=1))
    if match.size != 1:
        raise ValueError(f"decode_antigen: {antigen!r} is not an antigen of the default code")
    return divmod(int(match[0]), 4)


def memory_rules(controller: JointTeamController) -> list[PatternPair]:
    """The associations in a controller's memory, as (team, target, behaviour), stored order."""
    representation = controller.memory.config.representation
    rules = []
    for antigen, behaviour in controller.memory.pairs:
        team, target = decode_antigen(antigen, representation)
        rules.append(PatternPair(team, target, int(behaviour)))
    return rules


def _episode(
    env: Any,
    controller: JointTeamController,
    seed: int,
    options: dict[str, Any],
    record: bool,
    title: str | None = None,
) -> tuple[EpisodeResult, list[np.ndarray]]:
    controller.reset()
    sectors = [0] * len(TARGET_STATUS_NAMES)  # decisions taken with the target in each sector
    chosen: list[int] = []  # the team's behaviour at each step

    def policy(observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]) -> dict:
        sectors[next(iter(infos.values()))["target_status"]] += 1
        actions = controller(observations, infos)
        chosen.append(int(next(iter(actions.values()))))
        return actions

    result, frames = run_episode(
        env,
        policy,
        seed=seed,
        options=options,
        record=record,
        on_step=controller.observe,
        title=title,
        on_end=finisher(controller),
    )
    counts = controller.counts()
    result.extra.update(
        behaviours=chosen,
        memory_decisions=counts["memory"],
        network_decisions=counts["network"],
        memorized=counts["memorized"],
        memory_size=controller.memory_size(),
        **{f"decisions_{q}": n for q, n in zip(TARGET_STATUS_NAMES, sectors, strict=True)},
    )
    return result, frames


def run_response_pair(
    env: Any,
    start: str,
    seed: int,
    seed_index: int = 0,
    config: ImmuneConfig | None = None,
    record: bool = False,
    pose: tuple[float, float, float] | None = None,
    controller: Any = None,
) -> tuple[ResponsePair, list[np.ndarray], list[np.ndarray]]:
    """A primary episode from an empty memory, then a secondary one with the memory it built.

    One :class:`JointTeamController` (seeded with ``seed``) runs both; the env is reset with
    ``seed`` and ``options={"start": start}`` each time, or ``{"pose": pose}`` when a pose
    ``(x, y, heading)`` is given (``start`` then only labels the pair). With ``record`` (the
    env must render ``rgb_array``) the two episodes' frames are returned, otherwise empty lists.
    ``controller``: an immune controller to run instead of a fresh joint one (``config`` is
    then unused); the rules are read from a joint controller's memory only.
    """
    if controller is None:
        controller = JointTeamController(env, config=config, seed=seed)
    options: dict[str, Any] = {"start": start} if pose is None else {"pose": pose}
    name = (
        "joint immune controller"
        if isinstance(controller, JointTeamController)
        else type(controller).__name__
    )
    primary, primary_frames = _episode(
        env, controller, seed, options, record, f"{name}, primary response"
    )
    rules = memory_rules(controller) if isinstance(controller, JointTeamController) else []
    secondary, secondary_frames = _episode(
        env, controller, seed, options, record, f"{name}, secondary response"
    )
    pair = ResponsePair(seed_index, start, seed, primary, secondary, rules)
    return pair, primary_frames, secondary_frames


def run_responses(
    env: Any,
    seeds: int,
    base_seed: int = 0,
    config: ImmuneConfig | None = None,
    record: tuple[int, str] | None = (0, "N"),
    on_pair: Callable[[ResponsePair], None] | None = None,
) -> tuple[list[ResponsePair], dict[str, list[np.ndarray]]]:
    """Response pairs for ``seeds`` seeds x the four starts (seed index outer, start inner).

    ``record = (seed_index, start)`` records that pair's two episodes; the frames come back
    as ``{"primary": [...], "secondary": [...]}``. ``on_pair`` is called after each pair.
    """
    if seeds < 1:
        raise ValueError(f"seeds: expected >= 1, got {seeds}")
    pairs: list[ResponsePair] = []
    frames: dict[str, list[np.ndarray]] = {"primary": [], "secondary": []}
    for k in range(seeds):
        for i, start in enumerate(STARTS):
            recording = record == (k, start)
            pair, primary_frames, secondary_frames = run_response_pair(
                env, start, episode_seed(base_seed, k, i), k, config, recording
            )
            if recording:
                frames = {"primary": primary_frames, "secondary": secondary_frames}
            pairs.append(pair)
            if on_pair is not None:
                on_pair(pair)
    return pairs, frames


def rises(distances: Sequence[float], threshold: float) -> list[float]:
    """The sizes (m) of the per-step increases of D larger than ``threshold``."""
    d = np.diff(np.asarray(distances, dtype=np.float64))
    return [float(x) for x in d[d > threshold]]


def rise_summary(results: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Rises of D at each of :data:`RISE_THRESHOLDS`, over episodes.

    Per threshold (keyed in mm): ``per_episode`` (mean count with a t-interval over
    episodes), ``total`` rises, ``episodes_with_rise``, the sizes of the rises in mm
    (``size_mean_mm``, ``size_median_mm``, ``size_max_mm``; None when there is none) and,
    where the episodes recorded their behaviours (``extra["behaviours"]``), ``by_behaviour``:
    how many rises followed each behaviour (the step's behaviour caused its change of D).
    """
    out: dict[str, Any] = {}
    for threshold in RISE_THRESHOLDS:
        sizes = [rises(r.distances, threshold) for r in results]
        by_behaviour = dict.fromkeys(BEHAVIOUR_LABELS, 0)
        for r in results:
            chosen = r.extra.get("behaviours")
            if chosen is None:
                continue
            d = np.diff(np.asarray(r.distances, dtype=np.float64))
            for step in np.flatnonzero(d > threshold):
                by_behaviour[BEHAVIOUR_LABELS[chosen[step]]] += 1
        flat = np.array([x for row in sizes for x in row]) * 1000.0
        counts = [len(row) for row in sizes]
        out[f"{threshold * 1000:g}"] = {
            "threshold_mm": threshold * 1000,
            "per_episode": t_interval(counts, lower=0.0),
            "total": int(sum(counts)),
            "episodes_with_rise": int(sum(c > 0 for c in counts)),
            "n_episodes": len(results),
            "size_mean_mm": float(flat.mean()) if flat.size else None,
            "size_median_mm": float(np.median(flat)) if flat.size else None,
            "size_max_mm": float(flat.max()) if flat.size else None,
            "by_behaviour": by_behaviour,
        }
    return out


def _value(result: EpisodeResult, metric: str) -> float:
    return float(getattr(result, metric))


def _per_seed_means(pairs: Sequence[ResponsePair], fn: Callable[[ResponsePair], float]) -> list:
    """The mean of ``fn`` over each seed's starts: one value per seed (the unit of the CIs)."""
    by_seed: dict[int, list[float]] = {}
    for pair in pairs:
        by_seed.setdefault(pair.seed_index, []).append(fn(pair))
    return [float(np.mean(v)) for _, v in sorted(by_seed.items())]


def summarise_response(pairs: Sequence[ResponsePair], response: str) -> dict[str, Any]:
    """One response's metrics over all pairs and by start.

    Scalar metrics: the mean over episodes with a t-interval over seeds (each seed's value is
    its mean over the starts it ran; by start, one episode per seed). Success and "D never
    rose" (the paper's monotone secondary response): proportions of episodes with
    Clopper-Pearson intervals.
    """

    def block(group: Sequence[ResponsePair]) -> dict[str, Any]:
        results = [getattr(p, response) for p in group]
        # Every metric is >= 0: the intervals are clipped there.
        out: dict[str, Any] = {
            m: t_interval(
                _per_seed_means(group, lambda p, m=m: _value(getattr(p, response), m)), lower=0.0
            )
            for m in METRICS
        }
        out["memory_decisions"] = t_interval(
            _per_seed_means(group, lambda p: getattr(p, response).extra["memory_decisions"]),
            lower=0.0,
        )
        out["decisions_by_target_status"] = {
            q: sum(r.extra[f"decisions_{q}"] for r in results) for q in TARGET_STATUS_NAMES
        }
        out["success"] = proportion(sum(r.success for r in results), len(results))
        out["monotone"] = proportion(sum(r.distance_increases == 0 for r in results), len(results))
        out["rises"] = rise_summary(results)
        return out

    summary = block(pairs)
    summary["by_start"] = {
        s: block([p for p in pairs if p.start == s])
        for s in STARTS
        if any(p.start == s for p in pairs)
    }
    return summary


def summarise_difference(pairs: Sequence[ResponsePair]) -> dict[str, Any]:
    """Paired difference secondary - primary of each scalar metric (t-interval over seeds)."""
    return {
        m: t_interval(
            _per_seed_means(pairs, lambda p, m=m: _value(p.secondary, m) - _value(p.primary, m))
        )
        for m in METRICS
    }


def summarise_responses(pairs: Sequence[ResponsePair]) -> dict[str, Any]:
    """``{"primary": ..., "secondary": ..., "difference": ..., "n_seeds", "n_episodes"}``."""
    return {
        "primary": summarise_response(pairs, "primary"),
        "secondary": summarise_response(pairs, "secondary"),
        "difference": summarise_difference(pairs),
        "n_seeds": len({p.seed_index for p in pairs}),
        "n_episodes_per_response": len(pairs),
    }


# --- the association rules (Fig. 6) ---------------------------------------------------------


def rule_table(pairs: Sequence[ResponsePair]) -> list[dict[str, Any]]:
    """Every association memorised by a primary response, with how often it was learned.

    One row per (team status, target status, behaviour): ``count`` = primary episodes whose
    memory held it at the end, ``fraction`` = count / episodes, ``starts`` = the starts it was
    learned from. Sorted by count (descending), then team, target, behaviour.
    """
    counts: Counter[PatternPair] = Counter()
    starts: dict[PatternPair, set[str]] = {}
    for pair in pairs:
        for rule in pair.rules:
            counts[rule] += 1
            starts.setdefault(rule, set()).add(pair.start)
    rows = []
    for rule, count in sorted(counts.items(), key=lambda kv: (-kv[1], *kv[0])):
        target = TARGET_STATUS_NAMES[rule.target]
        rows.append(
            {
                "team_status": TEAM_STATUS_NAMES[rule.team],
                "target_status": target,
                "target_meaning": TARGET_STATUS_MEANING[target],
                "behaviour": BEHAVIOUR_LABELS[rule.behaviour],
                "behaviour_name": BEHAVIOUR_NAMES[rule.behaviour],
                "count": count,
                "episodes": len(pairs),
                "fraction": count / len(pairs),
                "starts": "".join(s for s in STARTS if s in starts[rule]),
            }
        )
    return rows


def most_learned_patterns(pairs: Sequence[ResponsePair], p: int = 4) -> list[PatternPair]:
    """The ``p`` associations learned most often, one per antigen (eq. 10's ``p = 4``).

    Each antigen keeps its most often learned behaviour; antigens are ranked by that count,
    ties broken by (team, target, behaviour) order, so the set is deterministic.
    """
    counts: Counter[PatternPair] = Counter(rule for pair in pairs for rule in pair.rules)
    best: dict[tuple[int, int], tuple[int, PatternPair]] = {}
    for rule, count in sorted(counts.items(), key=lambda kv: (-kv[1], *kv[0])):
        best.setdefault((rule.team, rule.target), (count, rule))
    ranked = sorted(best.values(), key=lambda cr: (-cr[0], *cr[1]))
    return [rule for _, rule in ranked[:p]]


# --- Fig. 7 ----------------------------------------------------------------------------------


def _padded(traces: Sequence[Sequence[float]]) -> np.ndarray:
    """Traces of unequal length as rows, each held at its last value (the team stays put)."""
    length = max(len(t) for t in traces)
    return np.array([list(t) + [t[-1]] * (length - len(t)) for t in traces], dtype=np.float64)


def plot_distance(
    pairs: Sequence[ResponsePair], path: str | os.PathLike[str], target_radius: float
) -> None:
    """D against control step, primary vs secondary: one panel per start and one over all.

    Each panel shows the mean over seeds (bold), the min-max envelope (band) and, per start,
    the first seed's episode (dotted); a finished episode's trace is held at its final
    distance. Written atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [(f"start {s}", [p for p in pairs if p.start == s]) for s in STARTS]
    groups = [g for g in groups if g[1]]
    groups.append(("all starts", list(pairs)))
    fig, grid = plt.subplots(
        2,
        len(groups),
        figsize=(3.2 * len(groups), 6.0),
        sharey="row",
        gridspec_kw={"height_ratios": [3, 2]},
        squeeze=False,
    )
    axes, lower = grid[0], grid[1]
    colours = {"primary": "tab:red", "secondary": "tab:blue"}
    for ax, (title, group) in zip(axes, groups, strict=True):
        for response in RESPONSES:
            traces = _padded([getattr(p, response).distances for p in group])
            steps = np.arange(traces.shape[1])
            ax.fill_between(
                steps, traces.min(axis=0), traces.max(axis=0), color=colours[response], alpha=0.2
            )
            ax.plot(steps, traces.mean(axis=0), color=colours[response], lw=2, label=response)
            if title != "all starts":
                # One episode as it ran (seed index 0, the GIFs' for start N): the mean hides
                # the primary response's oscillation, a single trace shows it.
                example = getattr(group[0], response).distances
                ax.plot(
                    np.arange(len(example)),
                    example,
                    color=colours[response],
                    lw=0.8,
                    ls=":",
                    label=f"{response}, one episode",
                )
        ax.axhline(target_radius, color="grey", ls="--", lw=1, label="target radius")
        ax.set_title(f"{title} (n={len(group)})")
        ax.set_xlabel("control step")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("distance to target D (m)")
    axes[0].legend(fontsize=8, loc="upper right")
    # The per-step change of D: every step of every episode, in mm, with the thresholds at
    # which the report counts rises. Negative = progress; the right tail is the oscillation.
    bins = np.linspace(-110.0, 110.0, 89)
    for ax, (_, group) in zip(lower, groups, strict=True):
        for response in RESPONSES:
            delta = np.concatenate([np.diff(getattr(p, response).distances) for p in group])
            ax.hist(
                np.clip(delta * 1000.0, bins[0], bins[-1]),
                bins=bins,
                color=colours[response],
                alpha=0.5,
                label=response,
            )
        for threshold, ls in zip(RISE_THRESHOLDS, (":", "--", "-"), strict=True):
            ax.axvline(threshold * 1000, color="black", lw=0.8, ls=ls)
        ax.set_yscale("log")
        ax.set_xlabel("per-step change of D (mm)")
        ax.grid(alpha=0.3)
    lower[0].set_ylabel("control steps")
    lower[0].legend(fontsize=8, loc="upper left", title="lines: 1 mm, 5 mm, 1 cm", title_fontsize=7)
    fig.suptitle(
        "Robot-team distance during primary and secondary responses (cf. paper Fig. 7): "
        "mean over seeds, band = min-max, dotted = one episode; below, the change of D per step"
    )
    fig.tight_layout()
    save_figure(fig, path)
