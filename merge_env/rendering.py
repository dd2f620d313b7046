"""Drawing the scene with highway-env's road graphics (pygame), offscreen or in a window.

Lanes come from the highway-env ``RoadNetwork`` of :mod:`merge_env.lanes`; on top we draw the
sensing radius, the targets with their predicted 3-sigma ellipses (eqs 19-21) and safe
regions (Fig. 4), the ego, and any ``env.overlay`` path (e.g. the MPC's predicted trajectory).
highway-env's surface maps world y downwards, so the finished frame is flipped to show north
up, as in the paper's figures.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402
from highway_env.road.graphics import RoadGraphics, WorldSurface  # noqa: E402

from merge_env.lanes import ROUTE, build_road  # noqa: E402
from merge_env.scene import scene_shapes  # noqa: E402

if TYPE_CHECKING:
    from merge_env.env import RightTurnEnv

WIDTH, HEIGHT = 800, 500  # [px]
SCALE = 7.0  # [px/m]
VIEW_CENTRE = (-4.0, 4.0)  # [m] fixed camera: the approach, the turn and road gamma upstream
EGO_COLOUR = (240, 200, 40)
TARGET_COLOUR = (60, 130, 240)
COLLIDED_COLOUR = (230, 40, 40)
UNCERTAINTY_COLOUR = (60, 200, 60)
SAFE_COLOUR = (220, 60, 60)
SENSING_COLOUR = (200, 200, 200)
PLAN_COLOUR = (230, 60, 230)


class Renderer:
    """Draws a :class:`RightTurnEnv`; ``human=True`` also shows a pygame window if possible."""

    def __init__(self, env: RightTurnEnv, human: bool = False) -> None:
        self.env = env
        # Only the display module, and only for a window: drawing on Surfaces needs no init, and
        # pygame.init() would also open the audio device (noisy on headless machines).
        self.road = build_road(speed_limit=env.config.speed_limit)
        self.surface = WorldSurface((WIDTH, HEIGHT), 0, pygame.Surface((WIDTH, HEIGHT)))
        self.surface.scaling = SCALE
        self.surface.centering_position = [0.5, 0.5]
        self.surface.move_display_window_to(np.array(VIEW_CENTRE))
        arc = self.road.network.get_lane(ROUTE[1])
        s = np.linspace(0.0, arc.length, 60)
        self._kerb = [self.surface.vec2pix(arc.position(si, -0.5 * arc.width)) for si in s]
        self.screen = None
        self.clock = None
        if human:
            try:
                pygame.display.init()
                self.screen = pygame.display.set_mode((WIDTH, HEIGHT))
                pygame.display.set_caption("merge_env RightTurn-v0")
                self.clock = pygame.time.Clock()
            except pygame.error as exc:  # no display (headless): keep drawing offscreen
                from gymnasium import logger

                logger.warn(f"render_mode='human' has no display ({exc}); drawing offscreen")
                self.screen = None

    def _poly(self, points: np.ndarray, colour: tuple[int, int, int], width: int = 0) -> None:
        pix = [self.surface.vec2pix(p) for p in points]
        pygame.draw.polygon(self.surface, colour, pix, width)

    def draw(self) -> np.ndarray:
        env, surf = self.env, self.surface
        cfg, tr = env.config, env.scenario.traffic
        RoadGraphics.display(self.road, surf)
        # The turn's kerb (right edge) and the opening onto road gamma (dashed, left edge).
        pygame.draw.lines(surf, surf.WHITE, False, self._kerb, 2)
        scene = scene_shapes(env.ego_state, env.target_states, tr, cfg)
        pygame.draw.circle(surf, SENSING_COLOUR, surf.vec2pix(scene.sensing_centre),
                           surf.pix(scene.sensing_radius), 1)
        for target in scene.targets:
            for ellipse in target.uncertainty:
                self._poly(ellipse, UNCERTAINTY_COLOUR, 1)
            if target.safe_region is not None:
                self._poly(target.safe_region, SAFE_COLOUR, 1)
            self._poly(target.box, TARGET_COLOUR)
        plan = env.overlay.get("plan") if env.overlay else None
        if plan is not None and len(plan) > 1:
            pygame.draw.lines(surf, PLAN_COLOUR, False,
                              [surf.vec2pix(p) for p in np.asarray(plan)[:, :2]], 2)
        self._poly(scene.ego_box, COLLIDED_COLOUR if scene.collided else EGO_COLOUR)
        # Heading tick on the ego's nose.
        pygame.draw.line(surf, (0, 0, 0), surf.vec2pix(scene.sensing_centre),
                         surf.vec2pix(scene.ego_nose), 2)
        frame = np.ascontiguousarray(np.flipud(np.moveaxis(pygame.surfarray.array3d(surf), 0, 1)))
        if self.screen is not None:
            pygame.surfarray.blit_array(self.screen, np.moveaxis(frame, 0, 1))
            pygame.event.pump()
            pygame.display.flip()
            self.clock.tick(env.metadata["render_fps"])
        return frame

    def close(self) -> None:
        if self.screen is not None:
            pygame.display.quit()
            self.screen = None
