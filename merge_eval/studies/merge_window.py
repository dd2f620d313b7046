"""The earliest merge a comfortable car can make: a bound no controller beats (docs/comfort.md).

    merge-env merge-window [--scenario paper-2] [--follower 1] [--comfort-accel 3]
                                      [--accel-max 2.4] [--decel-max 4.05] [--racing-line D]
                                      [--json FILE]

Along the route's centre line (road zeta, the turn's quarter ellipse, road gamma), the speed
profile of the forward-backward passes

    v(s) = min over the bounds of  v_cap(s) = min(v_limit, sqrt(alpha / |k_c(s)|))   (eq 17)
                                   sqrt(v(s - ds)^2 + 2 a ds)                       (a_lon <= a)
                                   sqrt(v(s + ds)^2 + 2 b ds)                       (a_lon >= -b)

is, at every s, the largest speed any profile with |a_c| = v^2 |k_c| <= alpha and a_lon in
[-b, a] can have there (the classic minimum-time result), so it reaches every s at the earliest
time t(s). A target on road gamma at constant speed behind the merge point is then, at every
ego position, as far behind as it can be, and the profile's smallest bumper gap to it after C2
is an upper bound on any such controller's; the profile's largest DRAC of it is a lower bound.
If the bound is below the gap required, no controller with these bounds merges ahead of that
target along the centre line. The targets are the paper's (``behaviour: paper``): their speed
does not react to the ego, as in paper-1 and paper-2.

The leader's gap is reported for the same profile; it is not a bound (waiting behind a leader
widens it), so a feasible follower gap with a negative leader gap is undecided here.

The bound is the centre line's. ``--racing-line D`` also searches smooth paths within |D| of it
(:func:`racing_line`) for one whose fastest profile keeps both gaps: an example beyond the bound.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from merge_env import geometry as geo
from merge_env.config import Scenario, load_scenario
from merge_env.scoring import COMFORT_BOUNDS
from merge_env.speed_profile import (  # noqa: F401 (SpeedProfile: re-exported)
    DEFAULT_DS,
    SpeedProfile,
    earliest_profile,
    fastest_profile,
    speed_caps,
)
from merge_env.validation import finite, integer


@dataclass(frozen=True)
class MergeBound:
    """What the earliest profile achieves against the targets around one merge slot."""

    comfort_accel: float  # [m/s^2] alpha of v_cap
    accel_max: float  # [m/s^2]
    decel_max: float  # [m/s^2]
    c1_time_s: float
    c1_speed_mps: float
    c2_time_s: float
    c2_speed_mps: float
    follower_min_gap_m: float  # upper bound: bumper gap to the target behind, after C2
    follower_max_drac: float  # lower bound: (v_f - v_e)^2 / (2 gap) of that target [m/s^2];
    # inf (JSON null) when the gap closes
    leader_min_gap_m: float | None  # the same profile's gap to the target ahead (not a bound)


def merge_bound(scenario: Scenario, follower: int, comfort_accel: float, accel_max: float,
                decel_max: float, speed_limit: float = 15.0, ego_half_length: float = 2.5,
                target_half_length: float = 2.5, ds: float = DEFAULT_DS) -> MergeBound:
    """The bound for merging ahead of ``scenario.targets[follower]`` (and behind the target
    before it in the list, if any), the ego on the centre line from its start."""
    integer("follower", follower, 0, max(len(scenario.targets) - 1, 0))
    if not scenario.targets:
        raise ValueError("scenario.targets: the scenario has no targets to merge between")
    ego = scenario.ego
    prof = earliest_profile(ego.y, math.hypot(ego.v_l, ego.v_c), comfort_accel, accel_max,
                            decel_max, speed_limit, ds=ds)
    on_gamma = prof.s >= geo.ARC_LENGTH
    x_ego = geo.C2[0] + (prof.s[on_gamma] - geo.ARC_LENGTH)
    t, v = prof.t[on_gamma], prof.v[on_gamma]
    reach = ego_half_length + target_half_length
    back = scenario.targets[follower]
    gap = x_ego - (back.x + back.speed * t) - reach
    closing = np.maximum(back.speed - v, 0.0)
    drac = np.where(gap > 0.0, closing ** 2 / (2.0 * np.maximum(gap, 1e-9)), math.inf)
    drac = np.where(closing > 0.0, drac, 0.0)
    leader = None
    if follower > 0:
        front = scenario.targets[follower - 1]
        leader = float(np.min(front.x + front.speed * t - x_ego - reach))
    t1, v1 = prof.at(0.0)
    t2, v2 = prof.at(geo.ARC_LENGTH)
    return MergeBound(comfort_accel=comfort_accel, accel_max=accel_max, decel_max=decel_max,
                      c1_time_s=t1, c1_speed_mps=v1, c2_time_s=t2, c2_speed_mps=v2,
                      follower_min_gap_m=float(np.min(gap)), follower_max_drac=float(np.max(drac)),
                      leader_min_gap_m=leader)


def least_accel_for_gap(scenario: Scenario, follower: int, comfort_accel: float,
                        decel_max: float, gap_m: float, hi: float = 12.0,
                        tol: float = 1e-3) -> float | None:
    """The smallest accel_max whose bound reaches a follower gap of ``gap_m`` (bisection: the
    bound grows with accel_max); None if even ``hi`` does not."""
    def gap(a: float) -> float:
        return merge_bound(scenario, follower, comfort_accel, a, decel_max,
                           ds=0.02).follower_min_gap_m
    if gap(hi) < gap_m:
        return None
    lo = 1e-3
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if gap(mid) >= gap_m else (mid, hi)
    return hi


@dataclass(frozen=True)
class RacingLine:
    """The best merge found on paths within |D| <= ``max_offset_m`` of the centre line."""

    max_offset_m: float
    offsets_m: tuple[float, ...]  # D at the knots [m] (positive left of travel)
    knots_s_m: tuple[float, ...]  # route coordinate of the knots [m]
    follower_min_gap_m: float  # bumper gap to the target behind once on road gamma
    leader_min_gap_m: float | None
    turn_entry_time_s: float  # the ego crosses y = 0 (C1's line)
    turn_entry_speed_mps: float
    gamma_time_s: float  # the ego's x reaches C2's
    gamma_speed_mps: float
    min_eta: tuple[float, ...]  # per target: the metric's symmetric region, no noise term


def _offset_path(offsets: np.ndarray, knots: np.ndarray, s: np.ndarray, ref: np.ndarray,
                 max_offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """x, y, |curvature| and arc length of the path D(s) = max_offset tanh(spline) beside the
    centre line, the spline through ``offsets`` at ``knots`` with zero end slopes."""
    from scipy.interpolate import CubicSpline

    d = max_offset * np.tanh(CubicSpline(knots, offsets, bc_type="clamped")(s))
    x = ref[:, 0] - d * np.sin(ref[:, 2])
    y = ref[:, 1] + d * np.cos(ref[:, 2])
    h = s[1] - s[0]
    dx, dy = np.gradient(x, h), np.gradient(y, h)
    ddx, ddy = np.gradient(dx, h), np.gradient(dy, h)
    kappa = np.abs(dx * ddy - dy * ddx) / np.hypot(dx, dy) ** 3
    length = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    return x, y, kappa, length


def racing_line(scenario: Scenario, follower: int, max_offset: float, comfort_accel: float,
                accel_max: float, decel_max: float, speed_limit: float = 15.0,
                ego_half_length: float = 2.5, target_half_length: float = 2.5,
                target_half_width: float = 1.0, ego_max_decel: float = 9.81,
                target_max_decel: float = 12.6, restarts: int = 4, seed: int = 0,
                ds: float = 0.02) -> RacingLine:
    """Search paths that leave the centre line by at most ``max_offset`` (a smooth offset
    through 8 free knots, starting and ending on the centre line) for the one whose fastest
    comfortable profile keeps the larger of the smaller bumper gaps to the leader and the
    follower (Powell, ``restarts`` starts: 0 and seeded draws). A found path is an example
    that the bound along the centre line does not cover; not finding one proves nothing."""
    from scipy.optimize import minimize

    from merge_env import safety

    finite("max_offset", max_offset, 0.0, 0.5 * geo.LANE_WIDTH + 0.5, lo_open=True)
    integer("restarts", restarts, 1, 100)
    integer("follower", follower, 0, max(len(scenario.targets) - 1, 0))
    ego = scenario.ego
    finite("scenario.ego.y", ego.y, -1000.0, -9.0)
    v0 = math.hypot(ego.v_l, ego.v_c)
    end = geo.ARC_LENGTH + 60.0
    s = np.arange(ego.y, end + 0.5 * ds, ds)
    ref = np.array([geo.point_at_s(float(x)) for x in s])
    length = geo.ARC_LENGTH
    knots = np.array([ego.y, -8.0, -3.0, 0.0, 3.0, 6.3, 9.5, length, length + 4.0,
                      length + 10.0, end])
    reach = ego_half_length + target_half_length
    back = scenario.targets[follower]
    front = scenario.targets[follower - 1] if follower > 0 else None

    def evaluate(c: np.ndarray):
        offsets = np.concatenate([[0.0], c, [0.0, 0.0]])
        x, y, kappa, el = _offset_path(offsets, knots, s, ref, max_offset)
        v, t = fastest_profile(speed_caps(kappa, comfort_accel, speed_limit), np.diff(el), v0,
                                accel_max, decel_max)
        on = x >= geo.C2[0]
        gap_f = float(np.min(x[on] - (back.x + back.speed * t[on]) - reach))
        gap_l = (None if front is None
                 else float(np.min(front.x + front.speed * t[on] - x[on] - reach)))
        return gap_f, gap_l, x, y, v, t

    def objective(c: np.ndarray) -> float:
        try:
            gap_f, gap_l, *_ = evaluate(c)
        except ValueError:  # cannot brake for this path's curvature from v0
            return 1e6
        return -min(gap_f, gap_l if gap_l is not None else math.inf)

    n_free = knots.size - 3
    rng = np.random.default_rng(seed)
    best = None
    for k in range(restarts):
        c0 = np.zeros(n_free) if k == 0 else rng.normal(0.0, 0.7, n_free)
        res = minimize(objective, c0, method="Powell",
                       options={"maxiter": 4000, "xtol": 1e-3, "ftol": 1e-5})
        if best is None or res.fun < best.fun:
            best = res
    gap_f, gap_l, x, y, v, t = evaluate(best.x)
    i_entry = int(np.argmax(y >= 0.0))
    i_gamma = int(np.argmax(x >= geo.C2[0]))
    etas = []
    for tgt in scenario.targets:
        worst = math.inf
        for k in range(0, t.size, 5):
            d_l, d_c = safety.safe_axes(0.0, 0.0, tgt.speed, float(v[k]), target_half_length,
                                        target_half_width, ego_half_length, 0.5, 0.7,
                                        ego_max_decel, target_max_decel)
            worst = min(worst, safety.eta(float(x[k]), float(y[k]), tgt.x + tgt.speed * t[k],
                                          geo.GAMMA_Y, 0.0, d_l, d_c))
        etas.append(worst)
    offsets = np.concatenate([[0.0], best.x, [0.0, 0.0]])
    return RacingLine(max_offset_m=max_offset,
                      offsets_m=tuple(float(o) for o in max_offset * np.tanh(offsets)),
                      knots_s_m=tuple(float(k) for k in knots), follower_min_gap_m=gap_f,
                      leader_min_gap_m=gap_l, turn_entry_time_s=float(t[i_entry]),
                      turn_entry_speed_mps=float(v[i_entry]), gamma_time_s=float(t[i_gamma]),
                      gamma_speed_mps=float(v[i_gamma]), min_eta=tuple(etas))


def merge_window_report(scenario: str = "paper-2", follower: int = 1, comfort_accel: float = 3.0,
                        accel_max: float = COMFORT_BOUNDS["max_lon_accel"],
                        decel_max: float = -COMFORT_BOUNDS["min_lon_accel"],
                        required_gap: float = 2.0, racing_line_offset: float | None = None
                        ) -> dict[str, Any]:
    """``merge-env merge-window``'s result: the bound, whether it leaves ``required_gap`` [m],
    the least ``accel_max`` that would, and (``racing_line_offset`` D) the racing-line search
    within |D| m of the centre line. ValueError naming a bad argument."""
    scen = load_scenario(scenario)
    bound = merge_bound(scen, follower, comfort_accel, accel_max, decel_max)
    least = least_accel_for_gap(scen, follower, comfort_accel, decel_max, required_gap)
    racing = (None if racing_line_offset is None else
              racing_line(scen, follower, racing_line_offset, comfort_accel, accel_max,
                          decel_max))
    out = {"scenario": scen.name, "follower": follower, **asdict(bound),
           "required_gap_m": required_gap,
           "feasible": bound.follower_min_gap_m >= required_gap,
           "least_accel_max_for_required_gap": least}
    if racing is not None:
        out["racing_line"] = asdict(racing)
    return out
