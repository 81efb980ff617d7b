"""Shared plumbing of the experiments: atomic files, run folders, episode rollouts and metrics."""

from __future__ import annotations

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


# Episode outcomes a caption names on the frame where they happen (info key, text).
_OUTCOMES = (("success", "target reached"), ("rod_dropped", "rod dropped"), ("hazard", "hazard"))

Policy = Callable[[dict[str, np.ndarray], dict[str, dict[str, Any]]], dict[str, Any]]


def run_episode(
    env: Any,
    policy: Policy,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    record: bool = False,
    on_step: Callable[[dict[str, Any], dict[str, float], dict[str, dict[str, Any]]], None]
    | None = None,
    title: str | None = None,
) -> tuple[EpisodeResult, list[np.ndarray]]:
    """Roll one episode of a parallel env with ``policy(observations, infos) -> actions``.

    ``on_step(actions, rewards, infos)`` is called after every step (controllers learn there).
    With ``record`` the env must have ``render_mode="rgb_array"``; the frames are returned,
    captioned with ``title``, the step, ``D`` and the behaviours executed when ``title`` is
    given (:func:`aimem_marl.render.frame_caption`).
    """
    observations, infos = env.reset(seed=seed, options=options)
    first = infos[env.possible_agents[0]]
    distances = [float(first["distance"])]

    def frame(info: dict[str, Any], actions: dict[str, Any] | None) -> np.ndarray:
        image = env.render()
        if title is None:
            return image
        from aimem_marl.render import annotate, frame_caption

        outcome = next((text for key, text in _OUTCOMES if info.get(key)), None)
        caption = frame_caption(title, int(info["step"]), float(info["distance"]), actions, outcome)
        return annotate(image, caption)

    frames = [frame(first, None)] if record else []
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
            frames.append(frame(last, actions))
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
