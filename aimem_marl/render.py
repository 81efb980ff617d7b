"""Drawing the rod-bearing world with pygame: arena, target, hazards, obstacles, robots, rod,
trail."""

from __future__ import annotations

import math
import os

import numpy as np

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
