"""Drawing the rod-bearing world with pygame: arena, target, hazards, obstacles, robots, rod,
trail; and captions on recorded frames (:func:`annotate`, :func:`frame_caption`)."""

from __future__ import annotations

import functools
import math
import os
from typing import Any

import numpy as np

from aimem_marl.behaviours import BEHAVIOUR_LABELS, BEHAVIOUR_NAMES
from aimem_marl.config import RodBearingConfig
from aimem_marl.physics import RodBearingWorld

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

SIZE = 480
_BACKGROUND = (245, 245, 240)
_TARGET = (120, 200, 120)
_HAZARD = (230, 120, 110)
_OBSTACLE = (120, 120, 130)
_TRAIL = (90, 120, 220)
_ROBOT = ((60, 90, 200), (200, 120, 40))


def tension_colour(fraction: float) -> tuple[int, int, int]:
    """Rod colour from green (no tension) through yellow to red (at the limit)."""
    f = min(max(fraction, 0.0), 1.0)
    return (int(255 * min(1.0, 2 * f)), int(200 * min(1.0, 2 * (1 - f))), 40)


class Renderer:
    """A pygame surface (and, for ``"human"``, a window) that draws a :class:`RodBearingWorld`."""

    def __init__(self, config: RodBearingConfig, mode: str, fps: int) -> None:
        import pygame

        self._pygame = pygame
        self.config = config
        self.mode = mode
        self.fps = fps
        self.scale = SIZE / config.arena_size
        # SDL installs its own SIGTERM handler (turning the signal into a quit event nobody
        # reads here), so a process that has rendered would ignore SIGTERM; not unless asked.
        os.environ.setdefault("SDL_NO_SIGNAL_HANDLERS", "1")
        pygame.init()
        if mode == "human":
            pygame.display.init()
            self.screen = pygame.display.set_mode((SIZE, SIZE))
            pygame.display.set_caption("aimem RodBearing-v0")
            self.clock = pygame.time.Clock()
        else:
            self.screen = pygame.Surface((SIZE, SIZE))
            self.clock = None

    def _px(self, x: float, y: float) -> tuple[int, int]:
        half = self.config.arena_size / 2.0
        return int((x + half) * self.scale), int((half - y) * self.scale)

    def draw(self, world: RodBearingWorld, trail: list[tuple[float, float]]) -> np.ndarray | None:
        pg = self._pygame
        cfg = self.config
        screen = self.screen
        screen.fill(_BACKGROUND)
        pg.draw.circle(screen, _TARGET, self._px(*cfg.target), int(cfg.target_radius * self.scale))
        for hx, hy, r in cfg.hazards:
            pg.draw.circle(screen, _HAZARD, self._px(hx, hy), int(r * self.scale))
        for x, y, w, h in cfg.obstacles:
            left, top = self._px(x - w / 2, y + h / 2)
            pg.draw.rect(screen, _OBSTACLE, (left, top, int(w * self.scale), int(h * self.scale)))
        if len(trail) > 1:
            pg.draw.lines(screen, _TRAIL, False, [self._px(*p) for p in trail], 2)
        rod = world.rod
        half = cfg.rod_length / 2.0
        ends = [rod.local_to_world((half, 0.0)), rod.local_to_world((-half, 0.0))]
        colour = (
            tension_colour(world.tension / cfg.tension_limit)
            if world.rod_attached
            else (90, 90, 90)
        )
        pg.draw.line(screen, colour, self._px(*ends[0]), self._px(*ends[1]), 5)
        radius = int(cfg.robot_radius * self.scale)
        for body, body_colour in zip(world.robots, _ROBOT, strict=True):
            x, y = body.position
            centre = self._px(x, y)
            pg.draw.circle(screen, body_colour, centre, radius)
            nose = self._px(
                x + cfg.robot_radius * math.cos(body.angle),
                y + cfg.robot_radius * math.sin(body.angle),
            )
            pg.draw.line(screen, (255, 255, 255), centre, nose, 3)
        pg.draw.rect(screen, (40, 40, 40), (0, 0, SIZE, SIZE), 2)
        if self.mode == "human":
            pg.event.pump()
            pg.display.flip()
            if self.clock is not None:
                self.clock.tick(self.fps)
            return None
        return np.ascontiguousarray(
            np.transpose(pg.surfarray.array3d(screen), (1, 0, 2)), dtype=np.uint8
        )

    def close(self) -> None:
        if self.mode == "human":
            self._pygame.display.quit()


_CAPTION_BAND = (255, 255, 255)
_CAPTION_TEXT = (20, 20, 20)
_CAPTION_SIZE = 18


def behaviour_text(action: Any) -> str:
    """One robot's action as text: ``"A3 forward"`` (Table I) or wheel speeds ``(V_l, V_r)``."""
    if np.ndim(action) == 0:
        index = int(action)
        return f"{BEHAVIOUR_LABELS[index]} {BEHAVIOUR_NAMES[index].replace('_', ' ')}"
    left, right = (float(v) for v in np.asarray(action).reshape(-1)[:2])
    return f"wheels ({left:+.2f}, {right:+.2f}) m/s"


def frame_caption(
    title: str,
    step: int,
    distance: float,
    actions: dict[str, Any] | None,
    outcome: str | None = None,
) -> list[str]:
    """The caption lines of one recorded frame: the title (controller and response), the
    step counter and ``D``, and the behaviour each robot executed to reach this frame
    (``actions`` is ``None`` on the first frame)."""
    lines = [title, f"step {step}   D = {distance:.3f} m" + (f"   {outcome}" if outcome else "")]
    if actions is None:
        lines.append("start")
    else:
        texts = {agent: behaviour_text(action) for agent, action in actions.items()}
        if len(set(texts.values())) == 1:
            lines.append(f"both robots: {next(iter(texts.values()))}")
        else:
            lines.append(", ".join(f"{agent}: {text}" for agent, text in texts.items()))
    return lines


@functools.cache
def _caption_font() -> Any:
    import pygame

    if not pygame.font.get_init():
        pygame.font.init()
    return pygame.font.Font(None, _CAPTION_SIZE)


def annotate(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """``frame`` (H x W x 3 uint8) below a light band with ``lines`` of text: the band is
    added above the arena (the frame grows by its height), so no part of the arena is
    covered."""
    import pygame

    font = _caption_font()
    image = pygame.surfarray.make_surface(np.ascontiguousarray(np.transpose(frame, (1, 0, 2))))
    line_height = font.get_linesize()
    band = line_height * len(lines) + 6
    surface = pygame.Surface((image.get_width(), image.get_height() + band))
    surface.fill(_CAPTION_BAND)
    surface.blit(image, (0, band))
    for index, line in enumerate(lines):
        surface.blit(font.render(line, True, _CAPTION_TEXT), (6, 3 + index * line_height))
    return np.ascontiguousarray(
        np.transpose(pygame.surfarray.array3d(surface), (1, 0, 2)), dtype=np.uint8
    )
