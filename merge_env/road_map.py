"""The static map a policy may know besides its observation (docs/model.md §6).

Geometry lives in :mod:`merge_env.geometry` (pure functions of a position); this object carries
the map's scalar facts. A policy is built from a ``RoadMap`` and acts on observations alone.
"""

from __future__ import annotations

from dataclasses import dataclass

from merge_env import geometry as geo
from merge_env.config import EnvConfig


@dataclass(frozen=True)
class RoadMap:
    speed_limit: float = 15.0  # [m/s] v_limit, eq (17)
    comfort_accel: float = 3.0  # [m/s^2] alpha, eq (17)
    x_goal: float = 45.0  # [m]
    lane_width: float = geo.LANE_WIDTH  # [m]
    n_target_slots: int = 6  # layout of the observation
    dt: float = 0.1  # [s] control period

    @classmethod
    def from_env_config(cls, cfg: EnvConfig) -> RoadMap:
        return cls(speed_limit=cfg.speed_limit, comfort_accel=cfg.comfort_accel,
                   x_goal=cfg.x_goal, n_target_slots=cfg.n_target_slots, dt=cfg.dt)
