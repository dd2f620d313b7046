"""Drawing the scene with highway-env's road graphics (pygame), offscreen or in a window.

Lanes come from the highway-env ``RoadNetwork`` of :mod:`merge_env.lanes`; on top we draw the
sensing radius, the targets with their predicted 3-sigma ellipses (eqs 19-21) and safe
regions (Fig. 4), the ego, and any ``env.overlay`` path (e.g. the MPC's predicted trajectory).
highway-env's surface maps world y downwards, so the finished frame is flipped to show north
up, as in the paper's figures.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402
from highway_env.road.graphics import RoadGraphics, WorldSurface  # noqa: E402

from merge_env import safety  # noqa: E402
from merge_env.lanes import ROUTE, build_road  # noqa: E402
from merge_env.traffic import (  # noqa: E402
    T_HEADING,
    T_VMEAN,
    T_X,
    T_Y,
    covariance_ellipse,
    predict_gaussian,
)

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


def _ellipse_points(cx: float, cy: float, a: float, b: float, angle: float, n: int = 48
                    ) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    c, s = math.cos(angle), math.sin(angle)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)


def _rectangle_points(x: float, y: float, heading: float, half_l: float, half_w: float
                      ) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    corners = np.array([[half_l, half_w], [half_l, -half_w], [-half_l, -half_w],
                        [-half_l, half_w]])
    return np.stack([x + c * corners[:, 0] - s * corners[:, 1],
                     y + s * corners[:, 0] + c * corners[:, 1]], axis=1)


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
        ego = env.ego_state
        ex, ey = ego[3], ego[4]
        pygame.draw.circle(surf, SENSING_COLOUR, surf.vec2pix((ex, ey)),
                           surf.pix(cfg.sensing_radius), 1)
        targets = env.target_states
        v_ego = max(ego[0], 0.0)
        for j in range(targets.shape[0]):
            tx, ty, th, v = targets[j, T_X], targets[j, T_Y], targets[j, T_HEADING], \
                targets[j, T_VMEAN]
            if math.hypot(tx - ex, ty - ey) <= cfg.sensing_radius:
                means, covs = predict_gaussian(tx, ty, th, v, 0.0, tr.sigma_x2, tr.sigma_y2,
                                               cfg.dt, cfg.prediction_samples)
                for i in range(4, len(means), 4):
                    a, b, ang = covariance_ellipse(covs[i])
                    self._poly(_ellipse_points(means[i, 0], means[i, 1], max(a, 0.05),
                                               max(b, 0.05), ang), UNCERTAINTY_COLOUR, 1)
                d_l, d_c = safety.safe_axes(0.0, 0.0, v, v_ego, tr.half_length, tr.half_width,
                                            cfg.vehicle.half_length, cfg.lateral_braking_space,
                                            cfg.reaction_time, cfg.vehicle.max_decel,
                                            tr.max_decel)
                self._poly(_ellipse_points(tx, ty, d_l, d_c, th), SAFE_COLOUR, 1)
            self._poly(_rectangle_points(tx, ty, th, tr.half_length, tr.half_width),
                       TARGET_COLOUR)
        plan = env.overlay.get("plan") if env.overlay else None
        if plan is not None and len(plan) > 1:
            pygame.draw.lines(surf, PLAN_COLOUR, False,
                              [surf.vec2pix(p) for p in np.asarray(plan)[:, :2]], 2)
        collided = any(
            safety.rectangles_overlap(ex, ey, ego[5], cfg.vehicle.half_length,
                                      cfg.vehicle.half_width, targets[j, T_X], targets[j, T_Y],
                                      targets[j, T_HEADING], tr.half_length, tr.half_width)
            for j in range(targets.shape[0]))
        self._poly(_rectangle_points(ex, ey, ego[5], cfg.vehicle.half_length,
                                     cfg.vehicle.half_width),
                   COLLIDED_COLOUR if collided else EGO_COLOUR)
        # Heading tick on the ego's nose.
        nose = (ex + cfg.vehicle.half_length * math.cos(ego[5]),
                ey + cfg.vehicle.half_length * math.sin(ego[5]))
        pygame.draw.line(surf, (0, 0, 0), surf.vec2pix((ex, ey)), surf.vec2pix(nose), 2)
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
