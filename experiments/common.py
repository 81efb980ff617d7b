"""Shared plumbing of the experiments: atomic files, run folders, episode rollouts and metrics."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aimem_marl.io import atomic_write_bytes
from aimem_marl.physics import DISTANCE_JITTER
from aimem_marl.rod_bearing import START_NAMES


def parse_overrides(items: list[str], flag: str = "--env") -> dict[str, Any]:
    """``["max_cycles=200", "network.k4=2"]`` -> ``{"max_cycles": 200, "network.k4": 2}``.

    Each item is ``FIELD=VALUE`` (a dotted field names a nested config's field); the value is
    read as JSON (``2``, ``0.5``, ``true``, ``[1, 2]``, ``null``) and otherwise kept as a
    string. A malformed item or a field given twice raises ``ValueError`` naming ``flag``.
    The fields themselves are validated by the config they override
    (:func:`controllers.teams.with_overrides`, ``RodBearingConfig.from_kwargs``).
    """
    overrides: dict[str, Any] = {}
    for item in items:
        key, eq, raw = str(item).partition("=")
        key = key.strip()
        if not eq or not key:
            raise ValueError(f"{flag} {item!r}: expected FIELD=VALUE")
        if key in overrides:
            raise ValueError(f"{flag} {item!r}: {key} is given twice")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        overrides[key] = value
    return overrides


def immune_config(items: list[str]) -> Any:
    """The default ``ImmuneConfig`` with ``--immune FIELD=VALUE`` items applied (validated)."""
    from controllers.teams import ImmuneConfig, with_overrides

    overrides = parse_overrides(items, "--immune")
    try:
        return with_overrides(ImmuneConfig(), overrides)
    except (TypeError, ValueError) as error:
        raise ValueError(f"--immune: {error}") from error


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write text (UTF-8) atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating | float):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(path: str | os.PathLike[str], data: Any) -> Path:
    """Write ``data`` as sorted, indented JSON atomically (numpy values converted, NaN -> null)."""
    text = json.dumps(_jsonable(data), indent=2, sort_keys=True, allow_nan=False)
    return atomic_write_text(path, text + "\n")


# --------------------------------------------------------------- CSV and JSONL
def write_csv(
    path: str | os.PathLike[str], rows: list[dict[str, Any]], fields: tuple[str, ...] | list[str]
) -> Path:
    """Write ``rows`` as CSV with the columns ``fields``, atomically (None: an empty cell)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fields), lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in fields})
    return atomic_write_text(path, buffer.getvalue())


def _cell(key: str, value: str, types: dict[str, type]) -> Any:
    kind = types.get(key, str)
    if value == "":
        return None
    if kind is bool:
        if value not in ("True", "False"):
            raise ValueError(f"column {key!r}: expected True or False, got {value!r}")
        return value == "True"
    try:
        return kind(value)
    except ValueError as error:
        raise ValueError(f"column {key!r}: expected {kind.__name__}, got {value!r}") from error


def read_csv(path: str | os.PathLike[str], types: dict[str, type]) -> list[dict[str, Any]]:
    """Rows of a CSV written by :func:`write_csv`, each column converted by ``types``.

    ``types`` maps a column to ``int``, ``float``, ``bool`` or ``str`` (the default for columns
    it does not name); an empty cell reads as None. A bad cell raises ValueError naming the
    file, the line and the column.
    """
    rows = []
    with open(path, newline="") as handle:
        for line, raw in enumerate(csv.DictReader(handle), start=2):
            try:
                rows.append({k: _cell(k, v, types) for k, v in raw.items()})
            except (ValueError, TypeError) as error:
                raise ValueError(f"{path}: line {line}: {error}") from error
    return rows


def append_jsonl(path: str | os.PathLike[str], record: dict[str, Any]) -> None:
    """Append ``record`` as one JSON line, in one write, flushed to disk before returning.

    A crash can leave at most a torn last line, which :func:`read_jsonl` sets aside.
    """
    line = json.dumps(_jsonable(record), sort_keys=True, allow_nan=False) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line.encode("utf-8"))
        os.fsync(fd)
    finally:
        os.close(fd)


def read_jsonl(path: str | os.PathLike[str], repair: bool = False) -> list[dict[str, Any]]:
    """The records of a JSON-lines file; a torn last line (no newline) is set aside.

    With ``repair`` the torn line is cut from the file, so that appends start on a fresh line.
    A complete line that is not a JSON object raises ValueError naming the file and line.
    """
    path = Path(path)
    if not path.is_file():
        return []
    data = path.read_bytes()
    complete = data[: data.rfind(b"\n") + 1]
    if repair and len(complete) != len(data):
        with open(path, "r+b") as handle:
            handle.truncate(len(complete))
            os.fsync(handle.fileno())
    records = []
    for number, line in enumerate(complete.decode("utf-8").splitlines(), start=1):
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            raise ValueError(f"{path}: line {number}: not JSON ({error.msg})") from error
        if not isinstance(record, dict):
            raise ValueError(f"{path}: line {number}: expected a JSON object")
        records.append(record)
    return records


def write_gif(path: str | os.PathLike[str], frames: list[np.ndarray], fps: int = 8) -> Path:
    """Write RGB frames as a looping GIF atomically."""
    import imageio.v3 as iio

    if not frames:
        raise ValueError(f"write_gif({path}): no frames to write")
    data = iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000 / fps, loop=0)
    return atomic_write_bytes(path, data)


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import io

    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


@dataclass
class EpisodeResult:
    """What one episode did: outcome, cost and the distance trace D_0..D_T."""

    success: bool
    rod_dropped: bool
    hazard: bool
    steps: int
    final_distance: float
    path_length: float
    distance_increases: int
    episode_return: float
    start: str
    distances: list[float] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The scalar metrics (no trace)."""
        data = asdict(self)
        data.pop("distances")
        extra = data.pop("extra")
        data.update(extra)
        return data


def count_increases(distances: list[float], tolerance: float = DISTANCE_JITTER) -> int:
    """Number of control steps on which D rose by more than ``tolerance``."""
    return int(sum(1 for a, b in zip(distances, distances[1:], strict=False) if b > a + tolerance))


Policy = Callable[[dict[str, np.ndarray], dict[str, dict[str, Any]]], dict[str, Any]]


def run_episode(
    env: Any,
    policy: Policy,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    record: bool = False,
    on_step: Callable[[dict[str, Any], dict[str, float], dict[str, dict[str, Any]]], None]
    | None = None,
) -> tuple[EpisodeResult, list[np.ndarray]]:
    """Roll one episode of a parallel env with ``policy(observations, infos) -> actions``.

    ``on_step(actions, rewards, infos)`` is called after every step (controllers learn there).
    With ``record`` the env must have ``render_mode="rgb_array"``; the frames are returned.
    """
    observations, infos = env.reset(seed=seed, options=options)
    first = infos[env.possible_agents[0]]
    distances = [float(first["distance"])]
    frames = [env.render()] if record else []
    total = 0.0
    last = first
    while env.agents:
        actions = policy(observations, infos)
        observations, rewards, _, _, infos = env.step(actions)
        if on_step is not None:
            on_step(actions, rewards, infos)
        total += float(next(iter(rewards.values()))) if rewards else 0.0
        last = infos[env.possible_agents[0]]
        distances.append(float(last["distance"]))
        if record:
            frames.append(env.render())
    result = EpisodeResult(
        success=bool(last["success"]),
        rod_dropped=bool(last["rod_dropped"]),
        hazard=bool(last["hazard"]),
        steps=int(last["step"]),
        final_distance=float(last["distance"]),
        path_length=float(last["path_length"]),
        distance_increases=count_increases(distances),
        episode_return=total,
        start=START_NAMES[int(first["start"])],
        distances=distances,
    )
    return result, frames
