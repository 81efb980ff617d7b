"""``aimem sweep SPEC.toml --out DIR``: a grid of seeded trials, resumable, local or on Ray.

**The spec** is a TOML file::

    seeds = 20                      # a count (seeds 0..19) or a list ([0, 5, 7])
    [fixed]                         # single values, the same in every trial
    episodes = 10
    env.max_cycles = 200
    [grid]                          # lists; the sweep is the product of its axes
    controller = ["joint-immune", "per-robot-shared"]
    env.start = ["cardinal", "random"]
    [[grid.variant]]                # an axis of tables: each sets several fields at once
    name = "coupled"                # and its name labels it
    immune.coupling = 0.5
    [[grid.variant]]
    name = "uncoupled"

Trial fields: ``controller`` (a name in :data:`controllers.REGISTRY`), ``episodes`` (K),
``env.<field>`` (:class:`aimem_marl.config.RodBearingConfig`), ``immune.<field>`` (dotted
fields of :class:`controllers.teams.ImmuneConfig`, e.g. ``immune.network.k4``; immune
controllers only), ``options.<name>`` (the registry options of the controller, such as
``stochastic``) and, for the learners ``ippo``/``mappo``/``joint-ppo``, ``train.<field>``
(:class:`controllers.baselines.ppo.Args`: the trial trains its own policy, in the trial's
world, then plays it). Every field and value is checked, and every trial's configs are built,
before anything runs: an unknown field is refused with an error naming it.

**A trial** is a pure function of its fields and its seed: the seed fixes the episodes' reset
seeds (:func:`experiments.evaluate.episode_seeds`) and the controller's seed, exactly as
``aimem evaluate --seed``. It plays its K episodes in order through
:func:`experiments.evaluate.evaluate` (episode 0 the primary response, then secondary
responses with the memory carried). Its **key** is a hash of its fields (:func:`trial_key`).

**The run folder** ``DIR``: ``sweep.json`` (the spec as parsed, its digest, the trial count),
``spec.toml`` (the text given), ``results.jsonl`` (one line per finished trial: key, fields,
labels, the run's scores of :mod:`experiments.aggregate` and evaluate's summary; each line
written whole and flushed to disk), ``trials/<key>/`` (an ``aimem evaluate`` folder:
``config.json``, ``episodes.csv``, ``summary.json``; ``aimem compare`` reads them) and
``cells.csv`` / ``cells.json`` (each cell's figures: the trials that differ only in seed).

**Resume**: rerunning the same command runs only the trials without a line; a sweep killed
(SIGKILL included) and rerun ends with every trial exactly once. A trial folder is written
(temp, then rename) before its line is appended, so a line always has its folder. A
different spec in a non-empty ``DIR`` is refused, except the same spec with more seeds, which
grows the sweep (``aimem study --seeds 40`` on a study of 20 runs only the new seeds).

**Backends**: ``local`` (default) is a process pool of ``--workers`` (default: the machine's
cores; 1 runs in this process). ``ray`` runs each trial as a Ray task: ``ray.init()`` joins
the cluster in ``RAY_ADDRESS`` when set, else starts a local one with ``--workers`` CPUs
(about 5 s and 700 MiB). Ray is the optional extra ``.[ray]``. Results come back to this
process, which alone writes ``DIR``, so both backends write the same lines.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import os
import shutil
import sys
import tempfile
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from experiments.common import (
    SEED_LIMIT,
    append_jsonl,
    atomic_write_text,
    check_label,
    check_workers,
    check_writable_folder,
    counted,
    process_pool,
    read_json,
    read_jsonl,
    updated_folder,
    write_csv,
    write_json,
    write_jsonl,
)

HELP = "Run a TOML grid of seeded trials (resumable; local process pool or Ray)."

BACKENDS = ("local", "ray")
# The most seeds a spec may ask for: a count above it is a slip, and its trial list would not
# fit in memory.
MAX_SEEDS = 100_000
# The most episodes a trial may play (as ``aimem evaluate --episodes``): its episode seeds and
# rows are held in memory.
MAX_EPISODES = 1_000_000
# The most trials a sweep may hold (cells x seeds): its trial list is held in memory.
MAX_TRIALS = 1_000_000
# [report] is read by `aimem study` (experiments/study.py), not by the sweep.
TOP_LEVEL = ("name", "description", "seeds", "fixed", "grid", "report")
PREFIXES = ("env", "immune", "options", "train")
LEARNERS = ("ippo", "mappo", "joint-ppo")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, help="the sweep's TOML spec")
    parser.add_argument("--out", type=Path, required=True, help="the run folder")
    add_backend_arguments(parser)


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """The options ``sweep`` and ``study`` share."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: a process pool here (default); ray: Ray tasks, on RAY_ADDRESS or a local Ray",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="parallel trials (default: the machine's cores; 1 runs in this process)",
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="print the trial list and its size; run nothing"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


# ====================================================================== the spec
def _flatten(table: dict[str, Any], where: str) -> dict[str, Any]:
    """TOML's nested tables back to dotted trial fields (``immune`` to full depth)."""
    flat: dict[str, Any] = {}
    for key, value in table.items():
        if key in PREFIXES and isinstance(value, dict):
            stack = [(f"{key}.{k}", v) for k, v in value.items()]
            while stack:
                name, sub = stack.pop(0)
                if key == "immune" and isinstance(sub, dict):
                    stack.extend((f"{name}.{k}", v) for k, v in sub.items())
                else:
                    flat[name] = sub
        elif key in PREFIXES:
            raise ValueError(f"{where}: {key!r} must be a table of fields ({key}.<field> = ...)")
        else:
            flat[key] = value
    return flat


def is_trial_field(name: str) -> bool:
    """Whether ``name`` has the form of a trial field (its validity is checked per trial)."""
    head, dot, rest = name.partition(".")
    return name in ("controller", "episodes") or (head in PREFIXES and bool(dot and rest))


@dataclass(frozen=True)
class Axis:
    """One axis of the grid: a trial field and its values, or named bundles of fields."""

    name: str
    values: tuple[Any, ...]
    bundles: bool

    def choices(self) -> Iterator[tuple[str, dict[str, Any]]]:
        """``(label, fields)`` for each value."""
        for value in self.values:
            if self.bundles:
                yield value["name"], {k: v for k, v in value.items() if k != "name"}
            else:
                yield _label(value), {self.name: value}


def _label(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))


@dataclass(frozen=True)
class Trial:
    """One trial: its fields (seed included), the grid labels it came from, its key."""

    fields: dict[str, Any]
    labels: dict[str, str]

    @property
    def key(self) -> str:
        return trial_key(self.fields)

    @property
    def cell(self) -> str:
        """The trial's grid labels without its seed: trials of one cell differ only in seed."""
        return " ".join(f"{k}={v}" for k, v in self.labels.items()) or "all"

    def section(self, prefix: str) -> dict[str, Any]:
        """The fields ``prefix.<name>`` as ``{name: value}``."""
        head = prefix + "."
        return {k[len(head) :]: v for k, v in self.fields.items() if k.startswith(head)}


def trial_key(fields: dict[str, Any]) -> str:
    """A hash of a trial's fields (canonical JSON, SHA-256, 16 hex digits)."""
    text = json.dumps(fields, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


@dataclass(frozen=True)
class Spec:
    """A parsed sweep spec (see the module docstring)."""

    seeds: tuple[int, ...]
    fixed: dict[str, Any]
    axes: tuple[Axis, ...]
    name: str = "sweep"
    description: str = ""
    source: str = "spec"

    def canonical(self) -> dict[str, Any]:
        """What defines the sweep (its digest's input): seeds, fixed fields, axes."""
        return {
            "seeds": list(self.seeds),
            "fixed": self.fixed,
            "grid": {a.name: list(a.values) for a in self.axes},
        }

    @property
    def digest(self) -> str:
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def with_seeds(self, seeds: int | list[int]) -> Spec:
        return dataclasses.replace(self, seeds=_parse_seeds(seeds, f"{self.source}: seeds"))

    def trials(self) -> list[Trial]:
        """The product of the axes, then the seeds; every trial validated."""
        count = math.prod(len(a.values) for a in self.axes) * len(self.seeds)
        if count > MAX_TRIALS:
            raise ValueError(
                f"{self.source}: {count:,} trials ({count // len(self.seeds):,} cells x "
                f"{len(self.seeds):,} seeds); expected at most {MAX_TRIALS:,}"
            )
        trials = []
        seen: dict[str, str] = {}
        for combo in itertools.product(*(list(a.choices()) for a in self.axes)):
            labels: dict[str, str] = {}
            fields = dict(self.fixed)
            for axis, (label, chosen) in zip(self.axes, combo, strict=True):
                labels[axis.name] = label
                for key, value in chosen.items():
                    if key in fields:
                        raise ValueError(
                            f"{self.source}: field {key!r} is set twice "
                            f"(by [grid] {axis.name}={label} and by another axis or [fixed])"
                        )
                    fields[key] = value
            check_fields(fields, f"{self.source}: trial {labels or '(the only cell)'}")
            # The cell is its trials' label, which compare reads back (a table's row).
            check_label(Trial(fields, labels).cell, f"{self.source}: a cell's grid labels")
            for seed in self.seeds:
                trial = Trial({**fields, "seed": seed}, labels)
                if trial.key in seen:
                    raise ValueError(
                        f"{self.source}: cells {seen[trial.key]!r} and {trial.cell!r} are "
                        "the same trial (identical fields)"
                    )
                seen[trial.key] = trial.cell
                trials.append(trial)
        return trials


def _parse_seeds(value: Any, where: str) -> tuple[int, ...]:
    def integer(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < SEED_LIMIT

    if integer(value) and value >= 1:
        if value > MAX_SEEDS:
            raise ValueError(f"{where}: {value} seeds; expected at most {MAX_SEEDS:,}")
        return tuple(range(value))
    if isinstance(value, list) and value and all(integer(v) for v in value):
        if len(set(value)) != len(value):
            raise ValueError(f"{where}: the seeds repeat: {value}")
        return tuple(value)
    raise ValueError(f"{where}: expected a count >= 1 or a list of distinct integers in [0, 2**63)")


def _integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _plain(value: Any) -> str | None:
    """What is wrong with a trial field's value that no config would say (a TOML date, a
    NaN), or None."""
    if isinstance(value, float) and not math.isfinite(value):
        return f"expected a finite number, got {value!r}"
    if isinstance(value, list):
        return next((bad for v in value if (bad := _plain(v))), None)
    if isinstance(value, dict):
        return next((bad for v in value.values() if (bad := _plain(v))), None)
    if not isinstance(value, str | int | float | bool):
        return f"expected a string, number, boolean, list or table, got the TOML value {value!s}"
    return None


def check_value(field: str, value: Any, where: str) -> None:
    """Refuse a trial field's value of the wrong type, naming ``where`` (``SPEC: fixed.episodes``);
    the values of ``env.*``, ``immune.*``, ``options.*`` and ``train.*`` are checked further
    by the configs they build (:func:`check_fields`)."""
    from controllers import REGISTRY, controller_names

    if field == "controller":
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a registry name (a string), got {value!r}")
        if value not in REGISTRY:
            raise ValueError(f"{where}: expected one of {controller_names()}, got {value!r}")
    elif field == "episodes":
        if not (_integer(value) and 1 <= value <= MAX_EPISODES):
            raise ValueError(f"{where}: expected an integer in [1, {MAX_EPISODES}], got {value!r}")
    bad = _plain(value)
    if bad:
        raise ValueError(f"{where}: {bad}")


def parse_spec(data: dict[str, Any], source: str = "spec") -> Spec:
    """Check and parse a spec's TOML table (see the module docstring); refuses before running."""
    unknown = sorted(set(data) - set(TOP_LEVEL))
    if unknown:
        raise ValueError(f"{source}: unknown top-level key(s) {unknown}; known: {list(TOP_LEVEL)}")
    if "seeds" not in data:
        raise ValueError(f"{source}: seeds: required (a count or a list of seeds)")
    seeds = _parse_seeds(data["seeds"], f"{source}: seeds")
    for key, default in (("name", "sweep"), ("description", "")):
        value = data.get(key, default)
        if not isinstance(value, str) or (key == "name" and not value.strip()):
            expected = "a non-empty string" if key == "name" else "a string"
            raise ValueError(f"{source}: {key}: expected {expected}, got {value!r}")
    for table in ("fixed", "grid"):
        if not isinstance(data.get(table, {}), dict):
            raise ValueError(f"{source}: [{table}] must be a table")
    fixed = _flatten(data.get("fixed", {}), f"{source}: [fixed]")
    for key in fixed:
        if not is_trial_field(key):
            raise ValueError(
                f"{source}: [fixed] {key}: not a trial field (controller, "
                "episodes, env.<field>, immune.<field>, options.<name>, "
                "train.<field>)"
            )
        check_value(key, fixed[key], f"{source}: fixed.{key}")
    axes = []
    for key, values in _flatten(data.get("grid", {}), f"{source}: [grid]").items():
        where = f"{source}: [grid] {key}"
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}: expected a non-empty list of values")
        if key in fixed:
            raise ValueError(f"{where}: also set in [fixed]")
        if is_trial_field(key):
            for index, value in enumerate(values):
                check_value(key, value, f"{source}: grid.{key}[{index}]")
            axes.append(Axis(key, tuple(values), bundles=False))
            continue
        if not all(isinstance(v, dict) for v in values):
            raise ValueError(
                f"{where}: not a trial field (controller, episodes, env.<field>, "
                "immune.<field>, options.<name>, train.<field>), nor an axis of tables "
                "([[grid." + key + "]] with a name)"
            )
        bundles = []
        for index, value in enumerate(values):
            if not isinstance(value.get("name"), str) or not value["name"]:
                raise ValueError(f"{where}: every table needs a name (a non-empty string)")
            fields = _flatten({k: v for k, v in value.items() if k != "name"}, where)
            for field in fields:
                if not is_trial_field(field):
                    raise ValueError(f"{where} {value['name']}: {field}: not a trial field")
                check_value(field, fields[field], f"{source}: grid.{key}[{index}].{field}")
            bundles.append({"name": value["name"], **fields})
        names = [b["name"] for b in bundles]
        if len(set(names)) != len(names):
            raise ValueError(f"{where}: names repeat: {names}")
        axes.append(Axis(key, tuple(bundles), bundles=True))
    spec = Spec(
        seeds,
        fixed,
        tuple(axes),
        name=data.get("name", "sweep"),
        description=data.get("description", ""),
        source=source,
    )
    spec.trials()  # validates every trial's fields
    return spec


def load_spec(path: str | os.PathLike[str]) -> Spec:
    """Read and parse a spec file (a missing file or bad TOML is refused naming the file)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"spec {path}: a folder; expected a TOML spec file")
    if not path.is_file():
        raise FileNotFoundError(f"spec not found: {path}")
    try:
        data = tomllib.loads(read_spec_text(path))
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path}: not valid TOML ({error})") from error
    return parse_spec(data, str(path))


def read_spec_text(path: Path) -> str:
    """A spec file's text; one that is not UTF-8 raises ValueError naming the file and byte."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ValueError(
            f"{path}: not UTF-8 text ({error.reason} at byte {error.start})"
        ) from error


def check_fields(fields: dict[str, Any], where: str) -> None:
    """Build every config of a trial's fields; a bad field or value raises naming it."""
    from controllers import REGISTRY, controller_names

    if "controller" not in fields:
        raise ValueError(f"{where}: controller: required (one of {controller_names()})")
    name = fields["controller"]
    check_value("controller", name, f"{where}: controller")
    spec = REGISTRY[name]
    if "checkpoint" in spec.options and name not in LEARNERS:
        raise ValueError(
            f"{where}: controller: {name} plays a checkpoint that a sweep cannot train "
            f"(it trains {', '.join(LEARNERS)}); evaluate it with aimem evaluate --checkpoint"
        )
    if "episodes" not in fields:
        raise ValueError(f"{where}: episodes: required (an integer >= 1)")
    for field, value in fields.items():
        check_value(field, value, f"{where}: {field}")
    trial = Trial(fields, {})
    config = env_config(trial, where)
    immune = trial.section("immune")
    if immune and spec.kind != "immune":
        raise ValueError(f"{where}: immune.*: {name} is not an immune controller")
    immune = immune_config(trial, where)
    options = trial.section("options")
    bad = sorted(set(options) - (set(spec.options) - {"checkpoint"}))
    if bad:
        allowed = sorted(set(spec.options) - {"checkpoint"})
        raise ValueError(f"{where}: options.{bad[0]}: {name} takes options {allowed}")
    if name in LEARNERS:
        for option, value in options.items():
            if not isinstance(value, bool):
                raise ValueError(
                    f"{where}: options.{option}: expected true or false, got {value!r}"
                )
    elif options:
        _build_controller(name, config, immune, options, where)
    train = trial.section("train")
    if name in LEARNERS:
        train_args(trial, where)
    elif train:
        raise ValueError(f"{where}: train.*: only the learners {LEARNERS} train")


# The option sets already built by _build_controller (trials() checks every cell each call).
_BUILT: set[str] = set()


def _build_controller(
    name: str, config: Any, immune: Any, options: dict[str, Any], where: str
) -> None:
    """Build the controller once with its options, so that a bad option value is refused
    before any trial runs (the registry checks option values only as it builds)."""
    from aimem_marl.rod_bearing import RodBearingEnv
    from controllers import make_controller

    key = json.dumps(
        [name, config.to_dict(), None if immune is None else repr(immune), options],
        sort_keys=True,
        default=repr,
    )
    if key in _BUILT:
        return
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        make_controller(name, RodBearingEnv(config=config), seed=0, immune=immune, **options)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{where}: options.*: {error}") from error
    _BUILT.add(key)


def env_config(trial: Trial, where: str = "trial") -> Any:
    from aimem_marl.config import RodBearingConfig

    try:
        return RodBearingConfig.from_kwargs(**trial.section("env"))
    except TypeError as error:
        raise ValueError(f"{where}: env.*: {error}") from error
    except ValueError as error:
        raise ValueError(f"{where}: env.*: {error}") from error


def immune_config(trial: Trial, where: str = "trial") -> Any:
    from controllers.teams import ImmuneConfig, with_overrides

    overrides = trial.section("immune")
    if not overrides:
        return None
    try:
        return with_overrides(ImmuneConfig(), overrides)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{where}: immune.*: {error}") from error


def train_args(trial: Trial, where: str = "trial") -> Any:
    from controllers.baselines.ppo import Args

    fields = trial.section("train")
    known = {f.name for f in dataclasses.fields(Args)} - {"algo", "seed", "env"}
    bad = sorted(set(fields) - known)
    if bad:
        raise ValueError(f"{where}: train.{bad[0]}: not a training option; known: {sorted(known)}")
    try:
        return Args(
            algo=trial.fields["controller"],
            seed=int(trial.fields.get("seed", 0)),
            env=trial.section("env"),
            **fields,
        )
    except (TypeError, ValueError) as error:
        raise ValueError(f"{where}: train.*: {error}") from error


# ===================================================================== a trial
def run_trial(fields: dict[str, Any]) -> dict[str, Any]:
    """Play one trial; returns ``{"line": results.jsonl record, "rows": episode rows}``.

    Pure: the same fields give the same return value, in any process.
    """
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from aimem_marl.rod_bearing import RodBearingEnv
    from controllers import make_controller
    from experiments.aggregate import run_scores
    from experiments.evaluate import episode_seeds, evaluate, summarise

    trial = Trial(dict(fields), {})
    name = fields["controller"]
    seed = int(fields["seed"])
    config = env_config(trial)
    seeds = episode_seeds(seed, int(fields["episodes"]))
    env = RodBearingEnv(config=config)
    options = trial.section("options")
    sample_cost = 0
    with tempfile.TemporaryDirectory(prefix="aimem-trial-") as scratch:
        if name in LEARNERS:
            from controllers.baselines.ppo import train

            result = train(train_args(trial), out_dir=scratch, progress=False)
            options["checkpoint"] = result.checkpoint
            sample_cost = int(result.env_steps)
        controller = make_controller(name, env, seed=seed, immune=immune_config(trial), **options)
        rows, _ = evaluate(controller, config, seeds)
    if name not in LEARNERS and hasattr(controller, "memory_size"):
        sample_cost = int(rows[0]["steps"])
    summary = summarise(rows)
    summary["sample_cost"] = sample_cost
    line = {
        "key": trial_key(fields),
        "fields": fields,
        "scores": run_scores(rows),
        "summary": summary,
        "episode_seeds": seeds,
        "env": config.to_dict(),
    }
    return {"line": line, "rows": rows}


# ================================================================== run folder
@dataclass
class SweepState:
    """What ``DIR`` holds: the finished trials' lines, by key."""

    out: Path
    done: dict[str, dict[str, Any]]


# The files a sweep writes in ``DIR`` (besides ``trials/``): a folder in the place of one is
# refused before anything runs.
RUN_FILES = ("sweep.json", "spec.toml", "results.jsonl", "cells.json", "cells.csv")


def open_run_folder(
    spec: Spec,
    out: Path,
    spec_text: str | None,
    write: bool = True,
    warn: bool = True,
    files: tuple[str, ...] = (),
) -> SweepState:
    """Check ``out`` holds this spec's sweep (or nothing), create it, read the finished trials.

    Every check comes first, then the writes: a damaged ``out`` is refused as it was found.
    ``warn``: say on stderr which finished trials lost their folder (they run again);
    ``files``: more files the run will write in ``out`` (``aimem study``'s report).
    """
    meta = out / "sweep.json"
    results = out / "results.jsonl"
    trials_dir = out / "trials"
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: exists and is not a folder")
    if write:
        check_writable_folder(out, staged=True)
    grows = False
    if meta.is_file():
        held = read_sweep_record(meta)
        grows = held["digest"] != spec.digest and _grows(held["spec"], spec)
        if held["digest"] != spec.digest and not grows:
            raise ValueError(
                f"--out {out}: holds a different sweep (spec digest {held['digest'][:12]}"
                f", this spec {spec.digest[:12]}); use a new --out"
            )
    elif out.is_dir() and any(out.iterdir()):
        raise ValueError(f"--out {out}: not empty and holds no sweep.json; use a new --out")
    for name in RUN_FILES + tuple(files):
        if (out / name).exists() and not (out / name).is_file():
            raise ValueError(f"{out / name}: not a file (the run writes a file there)")
    if trials_dir.exists() and not trials_dir.is_dir():
        raise ValueError(f"{trials_dir}: not a folder (expected a folder per finished trial)")
    trials = spec.trials()
    keys = {t.key for t in trials}
    if trials_dir.is_dir():
        for entry in trials_dir.iterdir():
            if entry.name in keys and not entry.is_dir():
                raise ValueError(f"{entry}: not a folder (expected a trial's folder)")
    done: dict[str, dict[str, Any]] = {}
    for number, line in enumerate(read_jsonl(results), start=1):
        key = line.get("key")
        if not isinstance(key, str):
            raise ValueError(
                f"{results}: line {number}: key: expected a trial key (a string), got {key!r}"
            )
        if key not in keys:
            raise ValueError(f"{results}: line {number}: trial {key!r} is not in this spec")
        if key in done:
            raise ValueError(f"{results}: line {number}: trial {key} appears twice")
        done[key] = line
    # A finished trial is its line and its folder: one whose folder is gone runs again.
    lost = [key for key in done if not (trials_dir / key).is_dir()]
    if lost and warn:
        print(
            f"aimem sweep: {len(lost)} trial(s) in {results} have no folder in "
            f"{trials_dir} (e.g. {lost[0]}): they run again",
            file=sys.stderr,
        )
    for key in lost:
        del done[key]
    # Every check has passed: now write.
    if write:
        out.mkdir(parents=True, exist_ok=True)
        # sweep.json first, the mark of a sweep folder (a kill before it leaves the folder as
        # it was); spec.toml after it, written again until it is this spec's text.
        if not meta.is_file() or grows:
            write_json(
                meta,
                {
                    "name": spec.name,
                    "description": spec.description,
                    "digest": spec.digest,
                    "spec": spec.canonical(),
                    "trials": len(trials),
                },
            )
        held_text = out / "spec.toml"
        if spec_text is not None and (
            not held_text.is_file() or held_text.read_bytes() != spec_text.encode()
        ):
            atomic_write_text(held_text, spec_text)
        if trials_dir.is_dir():
            for stale in trials_dir.glob(".*"):  # staging folders of a killed run
                shutil.rmtree(stale, ignore_errors=True)
        read_jsonl(results, repair=True)  # a torn last line is cut, so appends start afresh
        if lost:
            write_jsonl(results, done.values())
    return SweepState(out, done)


def read_sweep_record(meta: Path) -> dict[str, Any]:
    """A run folder's ``sweep.json``, its fields checked (a damaged one raises naming it)."""
    held = read_json(meta)
    if not isinstance(held, dict):
        raise ValueError(f"{meta}: expected a JSON object (a sweep's record)")
    digest = held.get("digest")
    if not (
        isinstance(digest, str)
        and len(digest) == 64
        and all(c in "0123456789abcdef" for c in digest)
    ):
        raise ValueError(
            f"{meta}: digest: expected a SHA-256 digest (64 hex digits), got {_short(digest)}"
        )
    canonical = held.get("spec")
    if not (
        isinstance(canonical, dict)
        and isinstance(canonical.get("seeds"), list)
        and all(_integer(s) for s in canonical["seeds"])
        and isinstance(canonical.get("fixed"), dict)
        and isinstance(canonical.get("grid"), dict)
    ):
        raise ValueError(
            f"{meta}: spec: expected an object with seeds (a list of integers), fixed and "
            f"grid (objects), got {_short(canonical)}"
        )
    return held


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _grows(held: dict[str, Any], spec: Spec) -> bool:
    """Whether ``spec`` is the held sweep with more seeds (its finished trials stay valid)."""
    new = spec.canonical()
    same = all(held.get(k) == new[k] for k in ("fixed", "grid"))
    return same and set(held.get("seeds", [])) < set(new["seeds"])


def write_trial(out: Path, trial: Trial, result: dict[str, Any]) -> dict[str, Any]:
    """The trial's folder (whole or absent), then its line; returns the line."""
    from experiments.evaluate import write_episodes_csv

    line = {**result["line"], "labels": trial.labels, "cell": trial.cell}
    if line["key"] != trial.key:
        raise RuntimeError(f"trial {trial.key}: the result came back under {line['key']}")
    trials_dir = out / "trials"
    trials_dir.mkdir(parents=True, exist_ok=True)
    final = trials_dir / trial.key
    staging = Path(tempfile.mkdtemp(dir=trials_dir, prefix=f".{trial.key}."))
    fields = trial.fields
    write_json(
        staging / "config.json",
        {
            "kind": "evaluation",
            "controller": fields["controller"],
            "label": trial.cell,
            "checkpoint": None,
            "stochastic": bool(fields.get("options.stochastic", False)),
            "episodes": fields["episodes"],
            "seed": fields["seed"],
            "episode_seeds": line["episode_seeds"],
            "env": line["env"],
            "trial": {"key": trial.key, "fields": fields, "labels": trial.labels},
        },
    )
    write_episodes_csv(staging / "episodes.csv", result["rows"])
    write_json(
        staging / "summary.json",
        {"controller": fields["controller"], "seed": fields["seed"], **line["summary"]},
    )
    if final.exists():  # left by a run killed between the folder and its line
        shutil.rmtree(final)
    os.replace(staging, final)
    append_jsonl(out / "results.jsonl", line)
    return line


# ==================================================================== backends
Runner = Callable[[list[Trial], Callable[[Trial, dict[str, Any]], None]], None]


def _failed(trial: Trial, error: BaseException) -> BaseException:
    """``error``, raised by ``trial``, naming the trial: a ``ValueError`` (bad input met only
    as the trial ran, as a random start that finds no room) in its one line, anything else
    with a note. The trials recorded before it stay in the folder, and a rerun resumes."""
    cause = getattr(error, "cause", None)  # Ray's RayTaskError wraps the trial's own error
    error = cause if isinstance(cause, BaseException) else error
    where = f"trial {trial.cell!r}, seed {trial.fields['seed']} (key {trial.key})"
    if type(error) is ValueError:
        return ValueError(f"{where}: {error}; the trials finished before it are kept")
    error.add_note(f"while running sweep {where}")
    return error


def run_local(
    trials: list[Trial], record: Callable[[Trial, dict[str, Any]], None], workers: int
) -> None:
    """A process pool of ``workers`` (1: this process)."""
    if workers == 1:
        for trial in trials:
            try:
                line = run_trial(trial.fields)
            except Exception as error:
                raise _failed(trial, error)  # noqa: B904 (the trial's error, named)
            record(trial, line)
        return
    from concurrent.futures import FIRST_COMPLETED, wait

    with process_pool(workers) as pool:
        pending = {pool.submit(run_trial, t.fields): t for t in trials}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                trial = pending.pop(future)
                try:
                    line = future.result()
                except Exception as error:
                    raise _failed(trial, error)  # noqa: B904 (the trial's error, named)
                record(trial, line)


def run_ray(
    trials: list[Trial], record: Callable[[Trial, dict[str, Any]], None], workers: int
) -> None:
    """Each trial a Ray task; ``ray.init()`` joins ``RAY_ADDRESS`` when set, else starts one."""
    try:
        import ray
    except ImportError as error:
        raise ValueError(
            "--backend ray: ray is not installed (pip install -c constraints.txt -e '.[ray]')"
        ) from error
    started = not ray.is_initialized()
    if started:
        address = os.environ.get("RAY_ADDRESS")
        ray.init(
            address=address or None,
            num_cpus=None if address else workers,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )
    try:
        task = ray.remote(num_cpus=1)(run_trial)
        pending = {task.remote(t.fields): t for t in trials}
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                trial = pending.pop(ref)
                try:
                    line = ray.get(ref)
                except Exception as error:
                    raise _failed(trial, error)  # noqa: B904 (the trial's error, named)
                record(trial, line)
    finally:
        if started:
            ray.shutdown()


# ====================================================================== driver
_LOCKED: set[str] = set()  # the run folders this process holds (run_folder_lock)


@contextmanager
def run_folder_lock(out: Path) -> Iterator[None]:
    """Hold ``out`` for one sweep or study at a time: a second command into the same folder
    (which would clear the first's staging folders and append the same trials twice) is
    refused with one line while the first runs. An absent ``out`` is created to be held, and
    removed again (with the parents this call created) where the command ends with it
    still empty; a lock this process holds already is held on. An advisory ``flock`` on the
    folder, released when the process ends however it ends; where the platform has none
    (Windows), nothing is held."""
    out = Path(out)
    key = os.path.realpath(out)
    try:
        import fcntl
    except ImportError:
        fcntl = None  # type: ignore[assignment]
    if key in _LOCKED or fcntl is None:
        yield
        return
    check_writable_folder(out, staged=True)
    created = [p for p in (out, *out.parents) if not p.exists()]
    out.mkdir(parents=True, exist_ok=True)
    handle = os.open(out, os.O_RDONLY)
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(
                f"--out {out}: another sweep or study is running into it; wait for it to "
                "end, or use a new --out"
            ) from None
        _LOCKED.add(key)
        try:
            yield
        finally:
            _LOCKED.discard(key)
    finally:
        os.close(handle)
        for folder in created:  # innermost first; stop at the first that is not empty
            try:
                folder.rmdir()
            except OSError:
                break


def run_sweep(
    spec: Spec,
    out: Path,
    backend: str = "local",
    workers: int | None = None,
    spec_text: str | None = None,
    progress: bool = True,
    report: bool = True,
) -> SweepState:
    """Run the spec's unfinished trials into ``out``; returns every finished trial's line.
    ``report``: then write ``cells.json`` and ``cells.csv`` (False: the caller writes them
    with its own report, :func:`write_cells`)."""
    if backend not in BACKENDS:
        raise ValueError(f"--backend: expected one of {BACKENDS}, got {backend!r}")
    workers = workers if workers is not None else (os.cpu_count() or 1)
    _check_workers_for(backend, workers)
    with run_folder_lock(out):
        return _run_sweep(spec, out, backend, workers, spec_text, progress, report)


def _run_sweep(
    spec: Spec,
    out: Path,
    backend: str,
    workers: int,
    spec_text: str | None,
    progress: bool,
    report: bool,
) -> SweepState:
    state = open_run_folder(spec, out, spec_text)
    trials = spec.trials()
    todo = [t for t in trials if t.key not in state.done]
    bar = tqdm(
        total=len(trials),
        initial=len(trials) - len(todo),
        desc=spec.name,
        unit="trial",
        disable=not progress,
        file=sys.stderr,
    )

    def record(trial: Trial, result: dict[str, Any]) -> None:
        state.done[trial.key] = write_trial(out, trial, result)
        bar.update(1)

    try:
        if todo:
            runner = run_local if backend == "local" else run_ray
            runner(todo, record, min(workers, len(todo)))
    finally:
        bar.close()
    # Lines are appended as trials finish (in the pool's order; state.done holds them in the
    # file's order); once every trial has run, the file is rewritten in the spec's order, so
    # that a sweep's bytes do not depend on it.
    keys = [t.key for t in trials]
    if list(state.done) != keys and set(state.done) == set(keys):
        write_jsonl(out / "results.jsonl", [state.done[key] for key in keys])
    if report:
        with updated_folder(out) as folder:
            write_cells(out, trials, into=folder)
    return state


def trial_rows(out: Path, trial: Trial) -> list[dict[str, Any]]:
    from experiments.evaluate import read_episodes_csv

    return read_episodes_csv(out / "trials" / trial.key / "episodes.csv")


def cells(trials: list[Trial]) -> dict[str, list[Trial]]:
    """Trials grouped by cell (their grid labels), in spec order."""
    grouped: dict[str, list[Trial]] = {}
    for trial in trials:
        grouped.setdefault(trial.cell, []).append(trial)
    return grouped


def write_cells(
    out: Path, trials: list[Trial], reps: int = 10_000, into: Path | None = None
) -> list[dict[str, Any]]:
    """Each cell's figures (:mod:`experiments.aggregate`) from the trials in ``out``, as
    ``cells.json`` and ``cells.csv`` in ``into`` (default ``out``; a staging copy of it, see
    :func:`~experiments.common.updated_folder`, to write them with other files as one set)."""
    from experiments.aggregate import MEASURES, cell_figures

    table = []
    for cell, members in cells(trials).items():
        runs = [trial_rows(out, t) for t in members if (out / "trials" / t.key).is_dir()]
        if not runs:
            continue
        figures = cell_figures(runs, reps=reps)
        table.append(
            {
                "cell": cell,
                "labels": members[0].labels,
                "seeds": len(runs),
                "figures": {m: f.as_dict() for m, f in figures.items()},
            }
        )
    into = out if into is None else into
    write_json(into / "cells.json", {"reps": reps, "cells": table})
    rows = []
    for entry in table:
        row: dict[str, Any] = {"cell": entry["cell"], "seeds": entry["seeds"]}
        for measure in MEASURES:
            figure = entry["figures"][measure]
            for kind in ("pooled", "iqm"):
                est = figure[kind]
                for part in ("point", "ci_low", "ci_high"):
                    row[f"{measure}_{kind}_{part}"] = None if est is None else est[part]
        rows.append(row)
    columns = ["cell", "seeds"] + [
        f"{m}_{k}_{p}"
        for m in MEASURES
        for k in ("pooled", "iqm")
        for p in ("point", "ci_low", "ci_high")
    ]
    write_csv(into / "cells.csv", rows, columns)
    return table


def _check_workers_for(backend: str, workers: int) -> None:
    """``--workers`` bounded where it sizes processes on this machine: the local pool, and
    the local Ray cluster started without ``RAY_ADDRESS`` (a cluster's own size rules there)."""
    if backend == "local" or not os.environ.get("RAY_ADDRESS"):
        check_workers(workers)
    elif isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers: expected an integer >= 1, got {workers!r}")


def check_run_arguments(
    spec: Spec,
    out: Path | None,
    workers: int | None,
    files: tuple[str, ...] = (),
    backend: str = "local",
) -> None:
    """Refuse, writing nothing, an ``--out`` or ``--workers`` the run would refuse (so that
    ``--dry-run`` refuses them too); ``files``: more files the run writes in ``--out``."""
    if workers is not None:
        _check_workers_for(backend, workers)
    if out is not None:
        open_run_folder(spec, out, None, write=False, warn=False, files=files)
        check_writable_folder(out, staged=True)


def describe(spec: Spec, out: Path | None) -> str:
    """The ``--dry-run`` listing: every trial and the sweep's size."""
    trials = spec.trials()
    done: set[str] = set()
    if out is not None and (out / "sweep.json").is_file():
        done = set(open_run_folder(spec, out, None, write=False).done)
    lines = []
    for trial in trials:
        mark = "done" if trial.key in done else "todo"
        lines.append(f"{trial.key}  {mark}  seed={trial.fields['seed']}  {trial.cell}")
    episodes = sum(int(t.fields["episodes"]) for t in trials)
    lines.append(
        f"{len(trials)} trials ({len(cells(trials))} cells x {len(spec.seeds)} seeds; "
        f"{len(done)} done, {len(trials) - len(done)} to run), {episodes} episodes"
    )
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    spec = load_spec(args.spec)
    check_run_arguments(spec, args.out, args.workers, backend=args.backend)
    if args.dry_run:
        print(describe(spec, args.out))
        return 0
    state = run_sweep(
        spec,
        args.out,
        backend=args.backend,
        workers=args.workers,
        spec_text=args.spec.read_text(encoding="utf-8"),
        progress=not args.no_progress,
    )
    trials = counted(len(state.done), "trial")
    print(f"{trials} in {args.out}/results.jsonl; cells in {args.out}/cells.csv")
    return 0
