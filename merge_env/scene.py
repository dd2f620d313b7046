"""What a picture of the scene shows, as plain point arrays: the one owner of the scene's shapes.

Both the env's renderer (pygame, :mod:`merge_env.rendering`) and the paper's figures
(matplotlib, :mod:`merge_eval.media.plots`) draw these shapes; only colours and styles are theirs.
Shown per target: its box, and if it is within the sensing radius, its predicted 3-sigma
ellipses (eqs 19-21; every 4th 0.1 s sample, i.e. 0.4 s apart) and its safe region (Fig. 4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from merge_env import safety
from merge_env.config import EnvConfig, TrafficConfig
from merge_env.traffic import (
    T_HEADING,
    T_VMEAN,
    T_X,
    T_Y,
    covariance_ellipse,
    predict_gaussian,
)

ELLIPSE_EVERY = 4  # draw every 4th prediction sample (0.4 s apart at 10 Hz)
MIN_AXIS = 0.05  # [m] a degenerate (zero-variance) ellipse is still drawn


def ellipse_points(cx: float, cy: float, a: float, b: float, angle: float, n: int = 48
                   ) -> np.ndarray:
    """(n, 2) points of the ellipse with semi-axes a (along ``angle``) and b."""
    t = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    c, s = math.cos(angle), math.sin(angle)
    x, y = a * np.cos(t), b * np.sin(t)
    return np.stack([cx + c * x - s * y, cy + s * x + c * y], axis=1)


def rectangle_points(x: float, y: float, heading: float, half_l: float, half_w: float
                     ) -> np.ndarray:
    """(4, 2) corners of a car's box centred at (x, y)."""
    c, s = math.cos(heading), math.sin(heading)
    corners = np.array([[half_l, half_w], [half_l, -half_w], [-half_l, -half_w],
                        [-half_l, half_w]])
    return np.stack([x + c * corners[:, 0] - s * corners[:, 1],
                     y + s * corners[:, 0] + c * corners[:, 1]], axis=1)


@dataclass
class TargetShapes:
    box: np.ndarray  # (4, 2)
    sensed: bool
    uncertainty: list[np.ndarray] = field(default_factory=list)  # 3-sigma ellipses, (n, 2)
    safe_region: np.ndarray | None = None  # (n, 2), only if sensed


@dataclass
class SceneShapes:
    ego_box: np.ndarray  # (4, 2)
    ego_nose: tuple[float, float]  # [m] the front centre (heading tick)
    collided: bool
    sensing_centre: tuple[float, float]
    sensing_radius: float
    targets: list[TargetShapes]


def scene_shapes(ego: np.ndarray, targets: np.ndarray, traffic: TrafficConfig,
                 config: EnvConfig) -> SceneShapes:
    """The shapes of one instant: ``ego`` is the 6-state, ``targets`` the target table."""
    veh = config.vehicle
    ex, ey, eth = float(ego[3]), float(ego[4]), float(ego[5])
    v_ego = max(float(ego[0]), 0.0)
    shapes = []
    collided = False
    for j in range(targets.shape[0]):
        tx, ty, th, v = (float(targets[j, T_X]), float(targets[j, T_Y]),
                         float(targets[j, T_HEADING]), float(targets[j, T_VMEAN]))
        sensed = math.hypot(tx - ex, ty - ey) <= config.sensing_radius
        t = TargetShapes(rectangle_points(tx, ty, th, traffic.half_length, traffic.half_width),
                         sensed)
        if sensed:
            means, covs = predict_gaussian(tx, ty, th, v, 0.0, traffic.sigma_x2,
                                           traffic.sigma_y2, config.dt,
                                           config.prediction_samples)
            for i in range(ELLIPSE_EVERY, len(means), ELLIPSE_EVERY):
                a, b, ang = covariance_ellipse(covs[i])
                t.uncertainty.append(ellipse_points(means[i, 0], means[i, 1], max(a, MIN_AXIS),
                                                    max(b, MIN_AXIS), ang))
            d_l, d_c = safety.safe_axes(0.0, 0.0, v, v_ego, traffic.half_length,
                                        traffic.half_width, veh.half_length,
                                        config.lateral_braking_space, config.reaction_time,
                                        veh.max_decel, traffic.max_decel)
            t.safe_region = ellipse_points(tx, ty, d_l, d_c, th)
        collided = collided or safety.rectangles_overlap(
            ex, ey, eth, veh.half_length, veh.half_width, tx, ty, th, traffic.half_length,
            traffic.half_width)
        shapes.append(t)
    nose = (ex + veh.half_length * math.cos(eth), ey + veh.half_length * math.sin(eth))
    return SceneShapes(rectangle_points(ex, ey, eth, veh.half_length, veh.half_width), nose,
                       bool(collided), (ex, ey), config.sensing_radius, shapes)
