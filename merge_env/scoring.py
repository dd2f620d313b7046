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
from merge_env.config import COLLISION_SCORING, EnvConfig, Scenario
from merge_env.traffic import N_TARGET_COLS
from merge_env.validation import finite, one_of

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
# nuPlan's filters (nuplan/planning/metrics/utils/state_extractors.py), applied to simulated
# runs as to logged ones. extract_ego_acceleration: every acceleration smoothed by
# savgol_filter(a, window_length=min(8, n), polyorder=2) (scipy's default mode 'interp'; an even
# window evaluates the interior fit half a sample late, docs/metrics.md), rounded to 8 decimals.
ACCEL_WINDOW = 8
ACCEL_POLY = 2
# extract_ego_jerk: the first derivative (approximate_derivatives) of the *smoothed*
# acceleration, window min(15, n), quadratic.
JERK_WINDOW = 15
JERK_POLY = 2
# extract_ego_yaw_rate: derivatives of the phase-unwrapped heading with approximate_derivatives'
# default window 5 (its own window_length=15 argument is not passed on): polyorder 2, deriv 1
# for ego_yaw_rate; polyorder 3, deriv 2 for ego_yaw_acceleration.
YAW_WINDOW = 5
YAW_RATE_POLY = 2
YAW_ACCEL_POLY = 3
ROUND_DECIMALS = 8  # the extractors' np.round(..., decimals=8)

# no_ego_at_fault_collisions: how a collision counts (ScoringParams.collision_scoring). "any":
# every contact multiplies the score by 0 (the benchmark's default, stricter than nuPlan);
# "at_fault": only a contact nuPlan classifies as at fault (surrogate_safety.collision_type).
# The allowed values are the env config's (merge_env.config.COLLISION_SCORING, one owner).

SCORE_TERMS = MULTIPLIERS + tuple(WEIGHTS)
COMFORT_TERMS = tuple(COMFORT_BOUNDS)
# The same extremes before nuPlan's filters (the env's accelerations, the state's omega, the
# info's yaw acceleration): the record's comfort_raw, for comparison with the filtered terms.
RAW_COMFORT_TERMS = tuple(f"raw_{k}" for k in COMFORT_TERMS)
# The keys of episode_metrics, in order: this module's part of the episode record
# (merge_eval.evaluation.episode.EPISODE_FIELDS appends them to the harness's own).
METRIC_FIELDS = ("score", "score_terms", "comfortable", "comfort_terms", "speeding_s",
                 "max_overspeed_mps", "min_ttc_s", "pet_s", "max_drac_mps2", "rss_violation_s",
                 "max_tyre_utilisation", "progress_m", "reference_progress_m",
                 # Comfort extremes before nuPlan's filters; nuPlan's class of the contacts.
                 "comfort_raw", "collision_types", "at_fault_collision",
                 "collision_assumptions")

_ENV, _SCENARIO = EnvConfig(), Scenario()  # ScoringParams' defaults are theirs (one owner)


@dataclass(frozen=True)
class ScoringParams:
    """What the scores need from the env config (:meth:`from_env_config`)."""

    dt: float = _ENV.dt  # [s]
    speed_limit: float = _ENV.speed_limit  # [m/s]
    comfort_accel: float = _ENV.comfort_accel  # [m/s^2] alpha (eq 17), the reference's cap
    s_goal: float = _ENV.s_goal  # [m] route coordinate of the goal
    ego_half_length: float = _ENV.vehicle.half_length  # [m]
    ego_half_width: float = _ENV.vehicle.half_width  # [m]
    target_half_length: float = _SCENARIO.traffic.half_length  # [m]
    target_half_width: float = _SCENARIO.traffic.half_width  # [m]
    reaction_time: float = _ENV.reaction_time  # [s] RSS response time rho
    ttc_horizon: float = _ENV.ttc_horizon  # [s] min_ttc_s's horizon (the env's info["ttc"])
    shoulder: float = _ENV.offroad_margin  # [m] the env's offroad_margin: paved beyond the lane
    time_limit: float = _SCENARIO.time_limit  # [s] the scenario's duration: progress and speed
    ego_rear_axle: float = _ENV.vehicle.b  # [m] CoG to rear axle (nuPlan's ego reference point)
    collision_scoring: str = _ENV.collision_scoring  # one of config.COLLISION_SCORING
    sensing_radius: float = _ENV.sensing_radius  # [m] what the ego sees (collision attribution)

    def __post_init__(self) -> None:
        one_of("collision_scoring", self.collision_scoring, COLLISION_SCORING)
        finite("time_limit", self.time_limit, 0.0, 1e4, lo_open=True)

    @classmethod
    def from_env_config(cls, config: Any, scenario: Any) -> ScoringParams:
        veh, tr = config.vehicle, scenario.traffic
        return cls(dt=config.dt, speed_limit=config.speed_limit,
                   comfort_accel=config.comfort_accel,
                   s_goal=config.s_goal,
                   ego_half_length=veh.half_length, ego_half_width=veh.half_width,
                   target_half_length=tr.half_length, target_half_width=tr.half_width,
                   reaction_time=config.reaction_time, ttc_horizon=config.ttc_horizon,
                   shoulder=config.offroad_margin, time_limit=scenario.time_limit,
                   ego_rear_axle=veh.b, collision_scoring=config.collision_scoring,
                   sensing_radius=config.sensing_radius)


@dataclass
class Trajectory:
    """One episode, sample 0 at reset and one sample after every step.

    ``ego`` (N, 6) and ``targets`` (N, n, 7) are simulator states; ``route_s``, ``speed`` and
    ``region`` the env's info; ``accel_lon``, ``accel_lat``, ``yaw_accel`` (N,) and
    ``tyre_utilisation`` (N, 2) the info's vehicle metrics (sample 0, taken before any input is
    applied, is the car's cruise before reset: a = 0 in the env; ``yaw_accel`` only feeds the
    raw peak, the scored one comes from the heading). ``collision``, ``offroad`` and
    ``success`` are the final flags.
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


def _savgol_coeffs(window: int, poly: int, deriv: int, delta: float) -> np.ndarray:
    """``scipy.signal.savgol_coeffs(window, poly, deriv=deriv, delta=delta)`` (centred, for a
    convolution): the least-squares solution c of A c = e_deriv deriv! / delta^deriv, where A's
    rows are the powers 0..poly of the window's sample offsets from its centre, last sample
    first (Savitzky & Golay 1964; Luo et al. 2005 for even windows). The same LAPACK solve with
    the same cutoff as scipy 1.17's (scipy.linalg.lstsq, gelsd): the same coefficients to the
    bit there (tests/test_scoring.py compares). Not scipy.signal itself: importing it costs
    0.6-1.3 s (it loads scipy.stats; measured, the range is the machine's), paid by every
    process that scores an episode (CLI runs, pool workers, Ray actors), while scipy.linalg is
    loaded already (numba's BLAS bindings)."""
    from scipy.linalg import lstsq

    if deriv > poly:
        return np.zeros(window)
    half, odd = divmod(window, 2)
    centre = half if odd else half - 0.5
    offsets = np.arange(-centre, window - centre, dtype=float)[::-1]
    a = offsets ** np.arange(poly + 1, dtype=float).reshape(-1, 1)
    rhs = np.zeros(poly + 1)
    rhs[deriv] = float(math.factorial(deriv)) / delta ** deriv
    return lstsq(a, rhs, cond=np.finfo(float).eps * max(a.shape))[0]


@functools.lru_cache(maxsize=64)
def _savgol_operators(window: int, poly: int, deriv: int, dt: float
                      ) -> tuple[np.ndarray, int, np.ndarray, np.ndarray]:
    """The linear map of ``scipy.signal.savgol_filter(y, window, poly, deriv=deriv, delta=dt)``
    (mode 'interp', what nuPlan calls): the interior correlation kernel and the index offset
    of its first tap, and for the first and last ``window // 2`` samples the rows that
    evaluate the ``deriv``-th derivative of the least-squares polynomial fitted to the first /
    last ``window`` samples. Cached, so a call costs a correlation instead of savgol_filter's
    fresh least-squares fits (tests/test_scoring.py checks the two agree, even windows
    included)."""
    # scipy convolves with these coefficients (scipy.ndimage.convolve1d, whose even-length
    # kernels are centred one tap to the left): as a correlation, the taps run from
    # window // 2 - 1 (even) or window // 2 (odd) samples before the output sample.
    kernel = _savgol_coeffs(window, poly, deriv, dt)[::-1].copy()
    first = window // 2 - (1 if window % 2 == 0 else 0)
    x = np.arange(window, dtype=float)
    fit = np.linalg.pinv(np.vander(x, poly + 1, increasing=True))  # coefficients c_0..c_poly
    half = window // 2

    def derivative_rows(xs: np.ndarray) -> np.ndarray:
        rows = np.zeros((xs.size, poly + 1))
        for k in range(deriv, poly + 1):
            rows[:, k] = math.perm(k, deriv) * xs ** (k - deriv)
        return rows @ fit / dt ** deriv

    return kernel, first, derivative_rows(x[:half]), derivative_rows(x[window - half:])


def savgol(y: np.ndarray, window: int, poly: int, deriv: int, dt: float) -> np.ndarray:
    """nuPlan's Savitzky-Golay filter (state_extractors.py): ``savgol_filter(y,
    window_length=min(window, n), polyorder=poly, deriv=deriv, delta=dt)``, mode 'interp'.
    Where nuPlan would raise (n <= poly), the series is returned as it is (deriv 0) or
    differenced (np.gradient; zeros below 2 samples)."""
    y = np.asarray(y, dtype=float)
    n = y.size
    window = min(window, n)
    if window <= poly:
        out = y.copy()
        for _ in range(deriv):
            out = np.gradient(out, dt) if n >= 2 else np.zeros(n)
        return out
    kernel, first, head, tail = _savgol_operators(window, poly, deriv, float(dt))
    half = window // 2
    out = np.empty(n)
    inner = np.correlate(y, kernel, mode="valid")  # inner[k] = kernel . y[k:k + window]
    out[half:n - half] = inner[half - first:half - first + n - 2 * half]
    out[:half] = head @ y[:window]
    out[n - half:] = tail @ y[n - window:]
    return out


def phase_unwrap(heading: np.ndarray) -> np.ndarray:
    """Headings equal mod 2 pi to ``heading`` with successive steps of at most pi (nuPlan's
    state_extractors.phase_unwrap: subtract 2 pi times the running sum of the rounded steps)."""
    heading = np.asarray(heading, dtype=float)
    turns = np.zeros_like(heading)
    turns[1:] = np.cumsum(np.round(np.diff(heading) / (2.0 * math.pi)))
    return heading - 2.0 * math.pi * turns


def _extremes(a_lon: np.ndarray, a_lat: np.ndarray, lon_jerk: np.ndarray, jerk: np.ndarray,
              yaw_rate: np.ndarray, yaw_accel: np.ndarray) -> dict[str, float]:
    return {
        "max_abs_lat_accel": float(np.max(np.abs(a_lat))),
        "min_lon_accel": float(np.min(a_lon)),
        "max_lon_accel": float(np.max(a_lon)),
        "max_abs_lon_jerk": float(np.max(np.abs(lon_jerk))),
        "max_abs_jerk": float(np.max(np.abs(jerk))),
        "max_abs_yaw_rate": float(np.max(np.abs(yaw_rate))),
        "max_abs_yaw_accel": float(np.max(np.abs(yaw_accel))),
    }


def comfort_terms(traj: Trajectory, dt: float) -> tuple[dict[str, float], dict[str, float]]:
    """``(terms, raw)``: the extremes that nuPlan's ego_is_comfortable bounds, through nuPlan's
    filters, and the same extremes without them (keys ``raw_*``).

    Filtered, as state_extractors.py: a_lon, a_lat and |a| = sqrt(a_lon^2 + a_lat^2) smoothed
    (window 8, quadratic); lon_jerk and jerk the window-15 quadratic derivative of the
    smoothed a_lon and |a|; yaw rate and yaw acceleration the window-5 derivatives (quadratic,
    first; cubic, second) of the unwrapped heading. Every series starts at reset, like
    nuPlan's history: the accelerations are the env's (state and tyre forces), whose reset
    sample is the cruise before any input (a = 0), so a step of the input at t = 0 is a
    jump the jerk filter sees, as a passenger feels it. Raw: the accelerations unsmoothed,
    the jerks the window-15 derivative of them, the yaw rate the state's omega, the yaw
    acceleration the info's omega-dot."""
    a_lon, a_lat = traj.accel_lon, traj.accel_lat

    def smooth(a: np.ndarray) -> np.ndarray:
        return np.round(savgol(a, ACCEL_WINDOW, ACCEL_POLY, 0, dt), ROUND_DECIMALS)

    def derivative(a: np.ndarray) -> np.ndarray:
        return np.round(savgol(a, JERK_WINDOW, JERK_POLY, 1, dt), ROUND_DECIMALS)

    heading = phase_unwrap(traj.ego[:, 5])
    s_lon, s_lat, s_mag = smooth(a_lon), smooth(a_lat), smooth(np.hypot(a_lon, a_lat))
    terms = _extremes(
        s_lon, s_lat, derivative(s_lon), derivative(s_mag),
        np.round(savgol(heading, YAW_WINDOW, YAW_RATE_POLY, 1, dt), ROUND_DECIMALS),
        np.round(savgol(heading, YAW_WINDOW, YAW_ACCEL_POLY, 2, dt), ROUND_DECIMALS))
    raw = _extremes(a_lon, a_lat, savgol(a_lon, JERK_WINDOW, JERK_POLY, 1, dt),
                    savgol(np.hypot(a_lon, a_lat), JERK_WINDOW, JERK_POLY, 1, dt),
                    traj.ego[:, 2], traj.yaw_accel)
    return terms, {f"raw_{k}": v for k, v in raw.items()}


def is_comfortable(terms: dict[str, float]) -> bool:
    """Every comfort extreme strictly inside nuPlan's bound."""
    b = COMFORT_BOUNDS
    return bool(all(terms[k] < b[k] for k in COMFORT_TERMS if k != "min_lon_accel")
                and terms["min_lon_accel"] > b["min_lon_accel"])


@functools.lru_cache(maxsize=64)
def _savgol_matrix(n: int, window: int, poly: int, deriv: int, dt: float) -> np.ndarray:
    """(n, n) matrix D with D @ y == savgol(y, window, poly, deriv, dt): the filter is linear
    in y (mode 'interp' fits least squares at the ends too), so P series filter as one
    product."""
    return np.stack([savgol(e, window, poly, deriv, dt) for e in np.eye(n)], axis=1)


def comfortable_rows(a_lon: np.ndarray, a_lat: np.ndarray, heading: np.ndarray, dt: float
                     ) -> np.ndarray:
    """``is_comfortable(comfort_terms(...)[0])`` for each row of (P, N) accelerations and
    (P, M) headings, each a series as :func:`comfort_terms` filters it (a Trajectory's, from
    the start, has M = N): a planner scoring P short predicted trajectories at once (the
    ``pdm`` policy, which chooses which samples to pass). The same nuPlan filters, applied as
    their linear maps; only the 8-decimal rounding is left out (tests/test_pdm.py holds the
    two equal)."""
    a_lon, a_lat = np.atleast_2d(a_lon), np.atleast_2d(a_lat)
    heading = np.atleast_2d(heading)
    n = a_lon.shape[1]
    if n == 0:
        return np.ones(a_lon.shape[0], dtype=bool)
    smooth = _savgol_matrix(n, ACCEL_WINDOW, ACCEL_POLY, 0, float(dt)).T
    jerk_of = _savgol_matrix(n, JERK_WINDOW, JERK_POLY, 1, float(dt)).T
    s_lon, s_lat = a_lon @ smooth, a_lat @ smooth
    s_mag = np.hypot(a_lon, a_lat) @ smooth
    turns = np.zeros_like(heading)
    turns[:, 1:] = np.cumsum(np.round(np.diff(heading, axis=1) / (2.0 * math.pi)), axis=1)
    unwrapped = heading - 2.0 * math.pi * turns  # phase_unwrap, row by row
    m = heading.shape[1]
    yaw_rate = unwrapped @ _savgol_matrix(m, YAW_WINDOW, YAW_RATE_POLY, 1, float(dt)).T
    yaw_accel = unwrapped @ _savgol_matrix(m, YAW_WINDOW, YAW_ACCEL_POLY, 2, float(dt)).T
    b = COMFORT_BOUNDS
    # ndarray reductions (not np.max(...)): the same values without numpy's dispatch wrapper,
    # which cost a planner scoring proposals every step ~10 us a call
    return ((np.abs(s_lat).max(axis=1) < b["max_abs_lat_accel"])
            & (s_lon.min(axis=1) > b["min_lon_accel"])
            & (s_lon.max(axis=1) < b["max_lon_accel"])
            & (np.abs(s_lon @ jerk_of).max(axis=1) < b["max_abs_lon_jerk"])
            & (np.abs(s_mag @ jerk_of).max(axis=1) < b["max_abs_jerk"])
            & (np.abs(yaw_rate).max(axis=1) < b["max_abs_yaw_rate"])
            & (np.abs(yaw_accel).max(axis=1) < b["max_abs_yaw_accel"]))


# --------------------------------------------------------------------------- speed, progress


def speed_terms(time: np.ndarray, speed: np.ndarray, limit: float, dt: float,
                duration: float | None = None) -> tuple[float, float, float]:
    """``(speeding_s, max_overspeed_mps, speed_limit_compliance)``.

    speeding_s: time above limit + 2.23 m/s; max_overspeed: the largest v - limit (>= 0);
    compliance (nuPlan speed_limit_compliance): max(0, 1 - sum(max(v - limit, 0)) dt /
    (2.23 m/s * duration)), 1 for a run that never exceeds the limit. ``duration`` is the
    scenario's (nuPlan divides by the scenario's fixed length; the score passes the
    time_limit, over which progress is compared too), at least the record's own length; the
    time after an early end adds no overspeed (a success is credited with driving on at the
    limit, :func:`ego_progress`). None: the record's own length."""
    over = np.maximum(speed - limit, 0.0)
    speeding = float(np.count_nonzero(speed > limit + OVERSPEED_NORM_MPS) * dt)
    recorded = float(time[-1] - time[0])
    duration = recorded if duration is None else max(float(duration), recorded)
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


def progress_ratio(progress: float, reference: float) -> float:
    """ego_progress_along_expert_route's score: 0 if the ego went back more than 2 m, else
    min(1, max(progress, 2 m) / max(reference, 2 m))."""
    if progress < -PROGRESS_MIN_M:
        return 0.0
    return min(1.0, max(progress, PROGRESS_MIN_M) / max(reference, PROGRESS_MIN_M))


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


def collision_contacts(traj: Trajectory, p: ScoringParams) -> list[tuple[int, int, bool]]:
    """``(target, collision type, at fault)`` for the contacts at the collision sample (the
    last: the episode ends at contact), by nuPlan's classification
    (:func:`surrogate_safety.classify_contacts`); empty without a collision."""
    if not traj.collision:
        return []
    return ss.classify_contacts(traj.ego[-1], traj.targets[-1], p.ego_half_length,
                                p.ego_half_width, p.ego_rear_axle, p.target_half_length,
                                p.target_half_width)


def collision_assumptions(traj: Trajectory, p: ScoringParams,
                          contacts: list[tuple[int, int, bool]]) -> list[dict[str, Any]]:
    """For each contact, the assumption of the verifier's guarantee its target broke
    (merge_env.safety.attribution): ``{"target", "assumption", "detail"}``."""
    from merge_env.safety.attribution import broken_assumption

    out = []
    for j, _, _ in contacts:
        name, detail = broken_assumption(traj.ego, traj.targets, int(j), dt=p.dt,
                                         speed_limit=p.speed_limit,
                                         sensing_radius=p.sensing_radius)
        out.append({"target": int(j), "assumption": name, "detail": detail})
    return out


def collision_multiplier(traj: Trajectory, p: ScoringParams,
                         contacts: list[tuple[int, int, bool]]) -> float:
    """no_collision: 0 on any contact (``any``), or only on one nuPlan holds the ego at fault
    for (``at_fault``: its vehicle and VRU thresholds are 0 collisions, so one at-fault contact
    with a vehicle scores 0; the 0.5 of one contact with a static object, threshold 1, has no
    counterpart here: this world has no static objects). A reported collision whose contact
    is not found in the record counts as at fault."""
    if not traj.collision:
        return 1.0
    if p.collision_scoring == "any" or not contacts:
        return 0.0
    return 0.0 if any(fault for _, _, fault in contacts) else 1.0


def _score_ttc(traj: Trajectory, p: ScoringParams,
               contacts: list[tuple[int, int, bool]]) -> np.ndarray:
    """time_to_collision_within_bound's series: with ``at_fault`` scoring, the targets of a
    contact that is not the ego's fault leave the check from the collision sample on, as nuPlan
    drops collided tracks (an at-fault contact scores 0 through no_collision anyway)."""
    targets = traj.targets
    if p.collision_scoring == "at_fault" and contacts and not any(f for _, _, f in contacts):
        keep = np.ones(targets.shape[1], dtype=bool)
        keep[[j for j, _, _ in contacts]] = False
        regions = traj.region.astype(np.int64)
        head = ss.ttc_series(traj.ego[:-1], targets[:-1], p.ego_half_length, p.ego_half_width,
                             p.target_half_length, p.target_half_width, TTC_HORIZON_S, True,
                             regions[:-1])
        last = ss.ttc_series(traj.ego[-1:], targets[-1:, keep], p.ego_half_length,
                             p.ego_half_width, p.target_half_length, p.target_half_width,
                             TTC_HORIZON_S, True, regions[-1:])
        return np.concatenate([head, last])
    return ss.ttc_series(traj.ego, targets, p.ego_half_length, p.ego_half_width,
                         p.target_half_length, p.target_half_width, TTC_HORIZON_S, True,
                         traj.region.astype(np.int64))


def score_terms(traj: Trajectory, p: ScoringParams, comfortable: bool, compliance: float,
                contacts: list[tuple[int, int, bool]] | None = None
                ) -> tuple[dict[str, float], dict[str, float]]:
    """nuPlan's sub-scores (each in [0, 1]) and the raw figures behind them. ``contacts``:
    :func:`collision_contacts` (computed here if not given)."""
    if contacts is None:
        contacts = collision_contacts(traj, p)
    ttc = _score_ttc(traj, p, contacts)
    ttc_min = float(ttc.min())
    depth = max_outside_depth(traj.ego, p.ego_half_length, p.ego_half_width, p.shoulder)
    progress = ego_progress(traj, p)
    reference = reference_progress(float(traj.route_s[0]), float(traj.speed[0]), p.time_limit,
                                   p)
    ratio = progress_ratio(progress, reference)
    terms = {
        "no_collision": collision_multiplier(traj, p, contacts),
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
    comfort, comfort_raw = comfort_terms(traj, p.dt)
    comfortable = is_comfortable(comfort)
    speeding, overspeed, compliance = speed_terms(traj.time, traj.speed, p.speed_limit, p.dt,
                                                  p.time_limit)
    contacts = collision_contacts(traj, p)
    terms, raw = score_terms(traj, p, comfortable, compliance, contacts)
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
        "comfort_raw": comfort_raw,
        "collision_types": [ss.COLLISION_TYPE_NAMES[k] for _, k, _ in contacts],
        "at_fault_collision": (any(f for _, _, f in contacts) or not contacts)
        if traj.collision else None,
        "collision_assumptions": collision_assumptions(traj, p, contacts)
        if traj.collision else None,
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
