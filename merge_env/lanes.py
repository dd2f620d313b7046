"""The intersection as a highway-env road network, so its tools and rendering work on our roads.

highway-env ships straight, sine, circular and polyline lanes; the paper's turn is a quarter
*ellipse*, so we add :class:`EllipticArcLane` beside its ``StraightLane``. Lane coordinates
follow highway-env: ``longitudinal`` is arc length from the lane start [m], ``lateral`` is the
offset to the left of travel [m].
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.road.lane import AbstractLane, LineType, StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.utils import get_class_path

from merge_env import geometry as geo


class EllipticArcLane(AbstractLane):
    """Lane along p(t) = centre + (-a cos t, b sin t) rotated by ``rotation``, t in [t0, t1].

    With the defaults this is the paper's turn: centre (9, 0), a = 9, b = 7, t in [0, pi/2],
    from C1 = (0, 0) heading north to C2 = (9, 7) heading east.
    """

    def __init__(
        self,
        center: tuple[float, float] = (geo.ARC_CX, 0.0),
        semi_axis_x: float = geo.ARC_A,
        semi_axis_y: float = geo.ARC_B,
        start_param: float = 0.0,
        end_param: float = 0.5 * math.pi,
        width: float = geo.LANE_WIDTH,
        line_types: list[int] | None = None,
        forbidden: bool = False,
        speed_limit: float = 15.0,
        priority: int = 0,
        table_size: int = 2049,
    ) -> None:
        super().__init__()
        if semi_axis_x <= 0 or semi_axis_y <= 0:
            raise ValueError("semi_axis_x and semi_axis_y must be > 0")
        self.center = np.asarray(center, dtype=float)
        self.semi_axis_x = float(semi_axis_x)
        self.semi_axis_y = float(semi_axis_y)
        self.start_param = float(start_param)
        self.end_param = float(end_param)
        self.width = float(width)
        self.line_types = line_types or [LineType.CONTINUOUS, LineType.CONTINUOUS]
        self.forbidden = forbidden
        self.speed_limit = speed_limit
        self.priority = priority
        self._t = np.linspace(self.start_param, self.end_param, table_size)
        speed = np.hypot(self.semi_axis_x * np.sin(self._t), self.semi_axis_y * np.cos(self._t))
        self._s = np.concatenate(
            [[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(self._t))]
        )
        self.length = float(self._s[-1])

    def _param(self, longitudinal: float) -> float:
        return float(np.interp(longitudinal, self._s, self._t))

    def _point(self, t: float) -> np.ndarray:
        return self.center + np.array(
            [-self.semi_axis_x * math.cos(t), self.semi_axis_y * math.sin(t)]
        )

    def _tangent_heading(self, t: float) -> float:
        return math.atan2(self.semi_axis_y * math.cos(t), self.semi_axis_x * math.sin(t))

    def position(self, longitudinal: float, lateral: float) -> np.ndarray:
        t = self._param(longitudinal)
        psi = self._tangent_heading(t)
        return self._point(t) + lateral * np.array([-math.sin(psi), math.cos(psi)])

    def heading_at(self, longitudinal: float) -> float:
        return self._tangent_heading(self._param(longitudinal))

    def width_at(self, longitudinal: float) -> float:
        return self.width

    def curvature_at(self, longitudinal: float) -> float:
        """Signed curvature [1/m] (negative: clockwise, a right turn)."""
        t = self._param(longitudinal)
        a, b = self.semi_axis_x, self.semi_axis_y
        return -a * b / (a * a * math.sin(t) ** 2 + b * b * math.cos(t) ** 2) ** 1.5

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        # Closest point by dense search then Newton refinement; exact to ~1e-9 m.
        q = np.asarray(position, dtype=float)
        pts = self.center + np.stack(
            [-self.semi_axis_x * np.cos(self._t), self.semi_axis_y * np.sin(self._t)], axis=1
        )
        k = int(np.argmin(np.sum((pts - q) ** 2, axis=1)))
        t = self._t[k]
        a, b = self.semi_axis_x, self.semi_axis_y
        for _ in range(6):
            p = self._point(t)
            d1 = np.array([a * math.sin(t), b * math.cos(t)])
            d2 = np.array([a * math.cos(t), -b * math.sin(t)])
            e = p - q
            h = d1 @ d1 + e @ d2
            if h <= 1e-9:
                break
            t = min(max(t - (e @ d1) / h, self.start_param), self.end_param)
        psi = self._tangent_heading(t)
        e = q - self._point(t)
        lateral = -e[0] * math.sin(psi) + e[1] * math.cos(psi)
        longitudinal = float(np.interp(t, self._t, self._s))
        return longitudinal, float(lateral)

    @classmethod
    def from_config(cls, config: dict) -> EllipticArcLane:
        return cls(**config)

    def to_config(self) -> dict:
        return {
            "class_path": get_class_path(self.__class__),
            "config": {
                "center": [float(v) for v in self.center],
                "semi_axis_x": self.semi_axis_x,
                "semi_axis_y": self.semi_axis_y,
                "start_param": self.start_param,
                "end_param": self.end_param,
                "width": self.width,
                "line_types": list(self.line_types),
                "forbidden": self.forbidden,
                "speed_limit": self.speed_limit,
                "priority": self.priority,
            },
        }


# Node names of the network: the ego's route is "zeta_in" -> "C1" -> "C2" -> "gamma_out".
ROUTE = [("zeta_in", "C1", 0), ("C1", "C2", 0), ("C2", "gamma_out", 0)]
# The targets' route along road gamma: upstream to C2, then shared with the ego's last lane.
TARGET_ROUTE = [("gamma_in", "C2", 0), ("C2", "gamma_out", 0)]
TARGET_LANE = TARGET_ROUTE[0]  # road gamma upstream of the exit, where the targets come from


def build_road_network(
    approach_length: float = 120.0, gamma_upstream: float = 320.0, gamma_downstream: float = 120.0,
    speed_limit: float = 15.0,
) -> RoadNetwork:
    """The docs/model.md §1 layout as a highway-env ``RoadNetwork``."""
    # line_types are [right, left] of the direction of travel (highway-env's side 0, 1).
    c, s, n = LineType.CONTINUOUS, LineType.STRIPED, LineType.NONE
    w = geo.LANE_WIDTH
    net = RoadNetwork()
    net.add_lane("zeta_in", "C1", StraightLane(
        [0.0, -approach_length], [0.0, 0.0], width=w, line_types=[c, c], speed_limit=speed_limit))
    # highway-env draws lane lines as 4.33 m chords, too coarse for a 12.6 m arc: the renderer
    # draws the arc's kerb itself, so its line types are NONE here.
    net.add_lane("C1", "C2", EllipticArcLane(speed_limit=speed_limit, line_types=[n, n]))
    net.add_lane("C2", "gamma_out", StraightLane(
        [geo.C2[0], geo.GAMMA_Y], [geo.C2[0] + gamma_downstream, geo.GAMMA_Y], width=w,
        line_types=[c, s], speed_limit=speed_limit))
    # Road gamma upstream of the exit, where the targets come from (through the intersection).
    net.add_lane("gamma_in", "C2", StraightLane(
        [-gamma_upstream, geo.GAMMA_Y], [geo.C2[0], geo.GAMMA_Y], width=w, line_types=[n, s],
        speed_limit=speed_limit))
    # The opposite lane of road gamma, drawn for context (no traffic uses it).
    net.add_lane("gamma_back_in", "gamma_back_out", StraightLane(
        [geo.C2[0] + gamma_downstream, geo.GAMMA_Y + w], [-gamma_upstream, geo.GAMMA_Y + w],
        width=w, line_types=[c, n], speed_limit=speed_limit))
    return net


def build_road(speed_limit: float = 15.0, np_random: np.random.Generator | None = None) -> Road:
    return Road(network=build_road_network(speed_limit=speed_limit), np_random=np_random,
                record_history=False)
