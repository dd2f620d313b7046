"""The static map a policy may know besides its observation (docs/model.md §6).

Geometry lives in :mod:`merge_env.geometry` (pure functions of a position); this object carries
the map's scalar facts. A policy is built from a ``RoadMap`` and acts on observations alone.
"""

from __future__ import annotations

from dataclasses import dataclass

from merge_env import geometry as geo
from merge_env.config import EnvConfig

_ENV = EnvConfig()  # the defaults below are EnvConfig's (one owner; tests/test_repo.py)


@dataclass(frozen=True)
class RoadMap:
    speed_limit: float = _ENV.speed_limit  # [m/s] v_limit, eq (17)
    comfort_accel: float = _ENV.comfort_accel  # [m/s^2] alpha, eq (17)
    x_goal: float = _ENV.x_goal  # [m]
    lane_width: float = geo.LANE_WIDTH  # [m]
    n_target_slots: int = _ENV.n_target_slots  # layout of the observation
    dt: float = _ENV.dt  # [s] control period

    @property
    def s_goal(self) -> float:
        """[m] route coordinate of the goal line (merge_env.geometry.goal_route_s)."""
        return geo.goal_route_s(self.x_goal)

    @classmethod
    def from_env_config(cls, cfg: EnvConfig) -> RoadMap:
        return cls(speed_limit=cfg.speed_limit, comfort_accel=cfg.comfort_accel,
                   x_goal=cfg.x_goal, n_target_slots=cfg.n_target_slots, dt=cfg.dt)
