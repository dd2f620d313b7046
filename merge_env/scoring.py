"""Per-episode closed-loop score in the form of nuPlan's, comfort, speeding, and the episode's
surrogate safety measures, from a recorded trajectory (docs/metrics.md).

Every figure is a pure function of a :class:`Trajectory` (what the env reports at reset and after
each step) and :class:`ScoringParams` (from the env config), so every policy is scored by the same
code. nuPlan's values are those of its closed-loop challenge configuration (nuplan-devkit,
``nuplan/planning/script/config/...``; file paths in docs/metrics.md).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env import surrogate_safety as ss
from merge_env.traffic import N_TARGET_COLS

# --- nuPlan closed_loop_*_weighted_average.yaml: weights of the weighted average -------------
WEIGHTS = {"ttc_within_bound": 5.0, "speed_limit_compliance": 4.0, "progress": 5.0,
           "comfortable": 2.0}
MULTIPLIERS = ("no_collision", "drivable_area_compliance", "making_progress")
TTC_BOUND_S = 0.95  # time_to_collision_within_bound: least_min_ttc
TTC_HORIZON_S = 3.0  # time_to_collision_within_bound: time_horizon
OVERSPEED_NORM_MPS = 2.23  # speed_limit_compliance: max_overspeed_value_threshold
DRIVABLE_TOLERANCE_M = 0.3  # drivable_area_compliance: max_violation_threshold
PROGRESS_MIN_M = 2.0  # ego_progress_along_expert_route: score_progress_threshold
MIN_PROGRESS_RATIO = 0.2  # ego_is_making_progress: min_progress_threshold
# ego_is_comfortable's bounds (ego_*_statistics.yaml); a run is comfortable if every sample is
# strictly inside them (nuPlan's within-bound test).
COMFORT_BOUNDS = {
    "max_abs_lat_accel": 4.89,  # [m/s^2]
    "min_lon_accel": -4.05,  # [m/s^2] (a lower bound)
    "max_lon_accel": 2.40,  # [m/s^2]
    "max_abs_lon_jerk": 4.13,  # [m/s^3]
    "max_abs_jerk": 8.37,  # [m/s^3]
    "max_abs_yaw_rate": 0.95,  # [rad/s]
    "max_abs_yaw_accel": 1.93,  # [rad/s^2]
}
# nuPlan's jerk: Savitzky-Golay derivative, window 15 samples, quadratic (state_extractors.py).
JERK_WINDOW = 15
JERK_POLY = 2

SCORE_TERMS = MULTIPLIERS + tuple(WEIGHTS)
COMFORT_TERMS = tuple(COMFORT_BOUNDS)


@dataclass(frozen=True)
class ScoringParams:
    """What the scores need from the env config (:meth:`from_env_config`)."""

    dt: float = 0.1  # [s]
    speed_limit: float = 15.0  # [m/s]
    comfort_accel: float = 3.0  # [m/s^2] alpha of v_cap (eq 17), the reference drive's cap
    s_goal: float = geo.ARC_LENGTH + 36.0  # [m] route coordinate of the goal
    ego_half_length: float = 2.5  # [m]
    ego_half_width: float = 1.0  # [m]
    target_half_length: float = 2.5  # [m]
    target_half_width: float = 1.0  # [m]
    reaction_time: float = 0.7  # [s] RSS response time rho
    ttc_horizon: float = 10.0  # [s] min_ttc_s's horizon (the env's info["ttc"])
    shoulder: float = 0.5  # [m] the env's offroad_margin: paved beyond the lane edge
    time_limit: float = 20.0  # [s] the scenario's duration, over which progress is compared

    @classmethod
    def from_env_config(cls, config: Any, scenario: Any) -> ScoringParams:
        veh, tr = config.vehicle, scenario.traffic
        return cls(dt=config.dt, speed_limit=config.speed_limit,
                   comfort_accel=config.comfort_accel,
                   s_goal=geo.ARC_LENGTH + (config.x_goal - geo.C2[0]),
                   ego_half_length=veh.half_length, ego_half_width=veh.half_width,
                   target_half_length=tr.half_length, target_half_width=tr.half_width,
                   reaction_time=config.reaction_time, ttc_horizon=config.ttc_horizon,
                   shoulder=config.offroad_margin, time_limit=scenario.time_limit)


@dataclass
class Trajectory:
    """One episode, sample 0 at reset and one sample after every step.

    ``ego`` (N, 6) and ``targets`` (N, n, 7) are simulator states; ``route_s``, ``speed`` and
    ``region`` the env's info; ``accel_lon``, ``accel_lat``, ``yaw_accel`` (N,) and
    ``tyre_utilisation`` (N, 2) the info's vehicle metrics (sample 0, taken before any input is
    applied, is left out of comfort). ``collision``, ``offroad`` and ``success`` are the final
    flags.
    ``ttc``, if given, is the env's ``info["ttc"]``, which :func:`surrogate_safety.ttc_series`
    reproduces (tests/test_scoring.py); passing it saves recomputing it."""

    time: np.ndarray
    ego: np.ndarray
    targets: np.ndarray
    route_s: np.ndarray
    speed: np.ndarray
    region: np.ndarray
    accel_lon: np.ndarray
    accel_lat: np.ndarray
    yaw_accel: np.ndarray
    tyre_utilisation: np.ndarray
    collision: bool
    offroad: bool
    success: bool = False
    ttc: np.ndarray | None = None  # the env's info["ttc"] per sample (None: computed here)

    def __post_init__(self) -> None:
        n = np.shape(self.time)[0] if np.ndim(self.time) == 1 else -1
        if n < 1:
            raise ValueError(f"trajectory.time: must be a non-empty 1-D array, got shape "
                             f"{np.shape(self.time)}")
        shapes = {"ego": (n, 6), "route_s": (n,), "speed": (n,), "region": (n,),
                  "accel_lon": (n,), "accel_lat": (n,), "yaw_accel": (n,),
                  "tyre_utilisation": (n, 2)}
        if self.ttc is not None:
            shapes["ttc"] = (n,)
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"trajectory.{name}: must have shape {shape} (one row per "
                                 f"sample of time), got {np.shape(getattr(self, name))}")
        t = np.shape(self.targets)
        if len(t) != 3 or t[0] != n or t[2] != N_TARGET_COLS:
            raise ValueError(f"trajectory.targets: must have shape ({n}, n_targets, "
                             f"{N_TARGET_COLS}), got {t}")


# --------------------------------------------------------------------------- comfort


@functools.lru_cache(maxsize=64)
def _savgol_operators(window: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The linear maps of ``scipy.signal.savgol_filter(y, window, 2, deriv=1, delta=dt)`` (mode
    'interp'): the interior convolution kernel, and for the first and last window // 2 samples
    the derivative of the quadratic least-squares fit to the first / last ``window`` samples.
    Cached, so a call costs a convolution instead of savgol_filter's fresh least-squares fits
    (tests/test_scoring.py checks the two agree)."""
    # Imported here: scipy.signal costs ~0.6 s to import, and every `import merge_env` (the
    # env, the MPC's set-up) would pay it before the first episode's metrics need it.
    from scipy.signal import savgol_coeffs

    kernel = savgol_coeffs(window, JERK_POLY, deriv=1, delta=dt)
    x = np.arange(window) * dt
    fit = np.linalg.pinv(np.vander(x, JERK_POLY + 1))  # coefficients [x^2, x, 1] from samples
    half = window // 2

    def slope_rows(xs: np.ndarray) -> np.ndarray:
        return np.stack([2.0 * xs, np.ones_like(xs), np.zeros_like(xs)], axis=1) @ fit

    return kernel, slope_rows(x[:half]), slope_rows(x[window - half:])


def _savgol_derivative(y: np.ndarray, dt: float) -> np.ndarray:
    """First derivative by nuPlan's Savitzky-Golay filter (window 15, quadratic; mode
    'interp'), the window shrunk to the longest odd length the series allows; a finite
    difference below 3 samples."""
    n = y.size
    if n < 2:
        return np.zeros(n)
    window = min(JERK_WINDOW, n if n % 2 else n - 1)
    if window <= JERK_POLY:
        return np.gradient(y, dt)
    kernel, head, tail = _savgol_operators(window, float(dt))
    half = window // 2
    out = np.empty(n)
    out[half:n - half] = np.convolve(y, kernel, mode="valid")
    out[:half] = head @ y[:window]
    out[n - half:] = tail @ y[n - window:]
    return out


def comfort_terms(traj: Trajectory, dt: float) -> dict[str, float]:
    """The extremes that nuPlan's ego_is_comfortable bounds, over the samples after reset.

    Accelerations and the yaw acceleration are the env's (from state and tyre forces, not
    differentiated positions), the yaw rate is the state's omega. Jerk is the Savitzky-Golay
    derivative of the longitudinal acceleration and of the acceleration magnitude (nuPlan's
    lon_jerk and jerk)."""
    a_lon, a_lat = traj.accel_lon[1:], traj.accel_lat[1:]
    if a_lon.size == 0:
        return dict.fromkeys(COMFORT_TERMS, 0.0)
    lon_jerk = _savgol_derivative(a_lon, dt)
    jerk = _savgol_derivative(np.hypot(a_lon, a_lat), dt)
    return {
        "max_abs_lat_accel": float(np.max(np.abs(a_lat))),
        "min_lon_accel": float(np.min(a_lon)),
        "max_lon_accel": float(np.max(a_lon)),
        "max_abs_lon_jerk": float(np.max(np.abs(lon_jerk))),
        "max_abs_jerk": float(np.max(np.abs(jerk))),
        "max_abs_yaw_rate": float(np.max(np.abs(traj.ego[1:, 2]))),
        "max_abs_yaw_accel": float(np.max(np.abs(traj.yaw_accel[1:]))),
    }


def is_comfortable(terms: dict[str, float]) -> bool:
    """Every comfort extreme strictly inside nuPlan's bound."""
    b = COMFORT_BOUNDS
    return bool(all(terms[k] < b[k] for k in COMFORT_TERMS if k != "min_lon_accel")
                and terms["min_lon_accel"] > b["min_lon_accel"])


def _savgol_matrix(n: int, dt: float) -> np.ndarray:
    """(n, n) matrix D with D @ y == _savgol_derivative(y, dt): the filter is linear in y."""
    return _savgol_matrix_cached(int(n), float(dt))


@functools.lru_cache(maxsize=16)
def _savgol_matrix_cached(n: int, dt: float) -> np.ndarray:
    return np.stack([_savgol_derivative(e, dt) for e in np.eye(n)], axis=1)


def comfortable_rows(a_lon: np.ndarray, a_lat: np.ndarray, yaw_rate: np.ndarray,
                     yaw_accel: np.ndarray, dt: float) -> np.ndarray:
    """``is_comfortable(comfort_terms(...))`` for each row of (P, N) arrays of the samples after
    the start (what :func:`comfort_terms` takes from a Trajectory): a planner scoring P short
    predicted trajectories at once (the ``pdm`` policy). Same jerk (the Savitzky-Golay
    derivative, applied as its linear map) and the same strict bounds
    (tests/test_pdm.py holds the two equal)."""
    a_lon, a_lat = np.atleast_2d(a_lon), np.atleast_2d(a_lat)
    if a_lon.shape[1] == 0:
        return np.ones(a_lon.shape[0], dtype=bool)
    d = _savgol_matrix(a_lon.shape[1], dt)
    lon_jerk = a_lon @ d.T
    jerk = np.hypot(a_lon, a_lat) @ d.T
    b = COMFORT_BOUNDS
    return ((np.max(np.abs(a_lat), axis=1) < b["max_abs_lat_accel"])
            & (np.min(a_lon, axis=1) > b["min_lon_accel"])
            & (np.max(a_lon, axis=1) < b["max_lon_accel"])
            & (np.max(np.abs(lon_jerk), axis=1) < b["max_abs_lon_jerk"])
            & (np.max(np.abs(jerk), axis=1) < b["max_abs_jerk"])
            & (np.max(np.abs(np.atleast_2d(yaw_rate)), axis=1) < b["max_abs_yaw_rate"])
            & (np.max(np.abs(np.atleast_2d(yaw_accel)), axis=1) < b["max_abs_yaw_accel"]))


# --------------------------------------------------------------------------- speed, progress


def speed_terms(time: np.ndarray, speed: np.ndarray, limit: float, dt: float
                ) -> tuple[float, float, float]:
    """``(speeding_s, max_overspeed_mps, speed_limit_compliance)``.

    speeding_s: time above limit + 2.23 m/s; max_overspeed: the largest v - limit (>= 0);
    compliance (nuPlan speed_limit_compliance): max(0, 1 - sum(max(v - limit, 0)) dt /
    (2.23 m/s * duration)), 1 for a run that never exceeds the limit."""
    over = np.maximum(speed - limit, 0.0)
    speeding = float(np.count_nonzero(speed > limit + OVERSPEED_NORM_MPS) * dt)
    duration = float(time[-1] - time[0])
    if duration <= 0.0 or not np.any(over > 0.0):
        compliance = 1.0
    else:
        compliance = max(0.0, 1.0 - float(over.sum()) * dt / (OVERSPEED_NORM_MPS * duration))
    return speeding, float(over.max()), compliance


@nb.njit(cache=True)
def _reference_profile(s0: float, v0: float, s_goal: float, speed_limit: float,
                       comfort_accel: float, a_max: float, b_max: float, ds: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Route coordinates and arrival times of the free-road reference drive (see
    :func:`reference_progress`)."""
    n = max(int(math.ceil((s_goal - s0) / ds)), 1) + 1
    s = np.linspace(s0, s_goal, n)
    h = s[1] - s[0] if n > 1 else 0.0
    vmax = np.empty(n)
    for i in range(n):
        kappa = geo.curvature_at_s(s[i])
        region = geo.REGION_TURN if 0.0 < s[i] < geo.ARC_LENGTH else geo.REGION_APPROACH
        vmax[i] = geo.v_cap(kappa, region, comfort_accel, speed_limit)
    v = np.empty(n)
    v[0] = v0
    for i in range(1, n):  # accelerate at a_max up to the cap
        v[i] = min(vmax[i], math.sqrt(v[i - 1] * v[i - 1] + 2.0 * a_max * h))
    for i in range(n - 2, 0, -1):  # brake at b_max into the turn (the start speed is given)
        v[i] = min(v[i], math.sqrt(v[i + 1] * v[i + 1] + 2.0 * b_max * h))
    t = np.zeros(n)
    for i in range(1, n):
        t[i] = t[i - 1] + 2.0 * h / max(v[i - 1] + v[i], 1e-6)
    return s, t


def reference_progress(s0: float, v0: float, duration: float, p: ScoringParams) -> float:
    """Route distance [m] the reference covers in ``duration``: nuPlan's expert, for us a drive
    on an empty road from the ego's start (route coordinate s0, speed v0) along the centre line
    at v_ref(s) = min(speed limit, v_cap(s)) (eq 17), accelerating at nuPlan's comfortable
    2.40 m/s^2 and braking at 4.05 m/s^2 for the turn; past the goal it drives on along road
    gamma at the speed limit."""
    if p.s_goal <= s0:
        return p.speed_limit * duration
    s, t = _reference_profile(s0, v0, p.s_goal, p.speed_limit, p.comfort_accel,
                              COMFORT_BOUNDS["max_lon_accel"],
                              -COMFORT_BOUNDS["min_lon_accel"], 0.25)
    if duration >= t[-1]:
        return float(s[-1] - s0 + p.speed_limit * (duration - t[-1]))
    return float(np.interp(duration, t, s) - s0)


def ego_progress(traj: Trajectory, p: ScoringParams) -> float:
    """Route distance [m] the ego covers over the scenario's duration: the episode's, plus,
    if it ended in success before the time limit, the rest of the duration at the speed limit
    (nuPlan's scenarios run for a fixed time; ours stop at the goal)."""
    progress = float(traj.route_s[-1] - traj.route_s[0])
    if traj.success:
        progress += p.speed_limit * max(p.time_limit - float(traj.time[-1] - traj.time[0]), 0.0)
    return progress


# --------------------------------------------------------------------------- drivable area


@nb.njit(cache=True)
def _outside_depth(x: float, y: float, shoulder: float) -> float:
    """How far [m] a point lies outside the drivable area: the union of road zeta's lane
    (|x| <= 1.5 + shoulder, up to road gamma's far edge), road gamma's lane (|y - 7| <= 1.5 +
    shoulder) and the band of the same half width around the turn's arc. The shoulder is the
    env's offroad_margin: the env itself counts a centre within it as on the road."""
    half = 0.5 * geo.LANE_WIDTH + shoulder
    dxz = max(abs(x) - half, 0.0)
    top = geo.GAMMA_Y + half
    d_zeta = dxz if y <= top else math.hypot(dxz, y - top)
    d_gamma = max(abs(y - geo.GAMMA_Y) - half, 0.0)
    if d_zeta == 0.0 or d_gamma == 0.0:
        return 0.0  # on a straight: no need for the (costlier) closest point of the arc
    t = geo.arc_closest_t(x, y)
    px, py = geo.arc_point(t)
    d_arc = max(math.hypot(x - px, y - py) - half, 0.0)
    return min(d_zeta, min(d_gamma, d_arc))


@nb.njit(cache=True)
def max_outside_depth(ego: np.ndarray, half_l: float, half_w: float, shoulder: float) -> float:
    """Largest depth [m] of any footprint corner outside the drivable area over the samples."""
    worst = 0.0
    for k in range(ego.shape[0]):
        c, s = math.cos(ego[k, 5]), math.sin(ego[k, 5])
        for sl in (-1.0, 1.0):
            for sw in (-1.0, 1.0):
                x = ego[k, 3] + sl * half_l * c - sw * half_w * s
                y = ego[k, 4] + sl * half_l * s + sw * half_w * c
                worst = max(worst, _outside_depth(x, y, shoulder))
    return worst


# nuPlan's driving_direction_compliance thresholds, as PDM-Closed's scorer applies them to a
# proposal (tuplan_garage pdm_scorer.py: DRIVING_DIRECTION_{COMPLIANCE,VIOLATION}_THRESHOLD).
DRIVING_DIRECTION_COMPLIANCE_M = 2.0
DRIVING_DIRECTION_VIOLATION_M = 6.0


@nb.njit(cache=True)
def driving_direction_compliance(route_s: np.ndarray) -> float:
    """1, 0.5 or 0 as the longest stretch driven against the route (backwards along s, in
    consecutive samples) is under 2 m, under 6 m, or longer. The route is one-way, so driving
    against its direction is the oncoming-lane progress nuPlan's metric measures."""
    worst, run = 0.0, 0.0
    for k in range(1, route_s.shape[0]):
        ds = route_s[k] - route_s[k - 1]
        run = run - ds if ds < 0.0 else 0.0
        worst = max(worst, run)
    if worst < DRIVING_DIRECTION_COMPLIANCE_M:
        return 1.0
    return 0.5 if worst < DRIVING_DIRECTION_VIOLATION_M else 0.0


# --------------------------------------------------------------------------- the score


def score_terms(traj: Trajectory, p: ScoringParams, comfortable: bool,
                compliance: float) -> tuple[dict[str, float], dict[str, float]]:
    """nuPlan's sub-scores (each in [0, 1]) and the raw figures behind them."""
    ttc = ss.ttc_series(traj.ego, traj.targets, p.ego_half_length, p.ego_half_width,
                        p.target_half_length, p.target_half_width, TTC_HORIZON_S, True,
                        traj.region.astype(np.int64))
    ttc_min = float(ttc.min())
    depth = max_outside_depth(traj.ego, p.ego_half_length, p.ego_half_width, p.shoulder)
    progress = ego_progress(traj, p)
    reference = reference_progress(float(traj.route_s[0]), float(traj.speed[0]), p.time_limit,
                                   p)
    ratio = min(1.0, max(0.0, progress / max(reference, PROGRESS_MIN_M)))
    terms = {
        "no_collision": 0.0 if traj.collision else 1.0,
        "drivable_area_compliance": 1.0 if depth <= DRIVABLE_TOLERANCE_M else 0.0,
        "making_progress": 1.0 if ratio >= MIN_PROGRESS_RATIO else 0.0,
        "ttc_within_bound": 1.0 if ttc_min > TTC_BOUND_S else 0.0,
        "speed_limit_compliance": float(compliance),
        "progress": float(ratio),
        "comfortable": 1.0 if comfortable else 0.0,
    }
    raw = {"nuplan_min_ttc_s": ttc_min, "max_outside_drivable_m": float(depth),
           "progress_m": progress, "reference_progress_m": reference}
    return terms, raw


def combine(terms: dict[str, float]) -> float:
    """Product of the multipliers times the weighted average of the compliance terms."""
    product = math.prod(terms[k] for k in MULTIPLIERS)
    average = sum(w * terms[k] for k, w in WEIGHTS.items()) / sum(WEIGHTS.values())
    return float(product * average)


def episode_metrics(traj: Trajectory, p: ScoringParams) -> dict[str, Any]:
    """Every per-episode figure of docs/metrics.md, JSON-ready (``None`` for undefined)."""
    comfort = comfort_terms(traj, p.dt)
    comfortable = is_comfortable(comfort)
    speeding, overspeed, compliance = speed_terms(traj.time, traj.speed, p.speed_limit, p.dt)
    terms, raw = score_terms(traj, p, comfortable, compliance)
    ttc = traj.ttc if traj.ttc is not None else ss.ttc_series(
        traj.ego, traj.targets, p.ego_half_length, p.ego_half_width, p.target_half_length,
        p.target_half_width, p.ttc_horizon, False, traj.region.astype(np.int64))
    min_ttc = float(np.min(ttc))
    neighbours = ss.lane_neighbours(traj.ego, traj.targets, p.ego_half_length,
                                    p.ego_half_width, p.target_half_length)
    pet = ss.post_encroachment_time(traj.time, traj.ego, traj.targets, p.ego_half_length,
                                    p.target_half_length)
    util = traj.tyre_utilisation[1:]
    return {
        "score": combine(terms),
        "score_terms": terms,
        "comfortable": comfortable,
        "comfort_terms": comfort,
        "speeding_s": speeding,
        "max_overspeed_mps": overspeed,
        "min_ttc_s": min_ttc if math.isfinite(min_ttc) else None,
        "pet_s": pet,
        "max_drac_mps2": float(ss.max_drac(neighbours)),
        "rss_violation_s": ss.rss_violation_time(neighbours, p.dt, p.reaction_time),
        "max_tyre_utilisation": float(util.max()) if util.size else 0.0,
        "progress_m": raw["progress_m"],
        "reference_progress_m": raw["reference_progress_m"],
    }
