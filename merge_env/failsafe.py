"""The fail-safe verifier (docs/failsafe.md): does a way out exist from this state?

Two fail-safe manoeuvres (Pek & Althoff 2020; RSS's proper response), each an executable
controller (:func:`stop_command`, :func:`clear_command`) and a cheap, conservative rollout that
proves it safe or not:

* **stop**: track the route and brake at ``a_stop = sqrt((f_stop mu_hat g)^2 - a_lat^2)``
  (the friction circle's share left by the path's lateral acceleration ``v^2 |k|``), stopping
  with the footprint before the stop line; a stopped ego is then outside every target's lane
  band for good.
* **clear** (once committed): track the route at the allowed maximum speed (the speed limit,
  and ``sqrt(a_lat,clear / |k|)`` in the turn), accelerating at the traction the front axle can
  transmit, braking for a target ahead to keep the RSS distance, until the ego is fully inside
  road gamma's lane and ``clear_hold`` seconds beyond.

The rollouts are point masses along the route coordinate ``s``, bracketed: a *lower* and an
*upper* model of the distance travelled (the real car's ``s(t)`` lies between them: tested on
v0 and v1 in tests/test_failsafe.py). Over each interval of ``dt_check`` the ego's footprint is
bounded by one rectangle on the route from the lower model's start to the upper model's end,
grown by the lateral tracking margin, the heading margin and the route's curvature; the
target's occupancy over the same interval is :func:`merge_env.occupancy.occupancy_box`. Both
are tested for overlap with the separating-axis test. The manoeuvre is safe when no interval
overlaps, and (stop) the upper model stops before the stop line / (clear) the ego is through
the conflict zone within the horizon and keeps the RSS distances.

All kernels are numba-compiled: one :meth:`FailSafeVerifier.verify` costs well under a
millisecond (``merge-env benchmark failsafe``). Units: SI, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env import occupancy as occ
from merge_env.actions import ActionMap
from merge_env.dynamics import (
    P_MU,
    G,
    VehicleParams,
    integrate_actuated,
    integrator_code,
    wrap_angle,
)
from merge_env.safety import rectangle_separation
from merge_env.speed_profile import backward_pass
from merge_env.surrogate_safety import RSS_A_ACCEL, RSS_B_MAX, RSS_B_MIN, rss_min_distance
from merge_env.validation import finite, one_of, require

# Largest |curvature| of the route [1/m]: the turn's at C1, A B / B^3 (geometry).
KAPPA_MAX = geo.ARC_A * geo.ARC_B / geo.ARC_B ** 3
LANE_LOW_EDGE = geo.GAMMA_Y - 0.5 * geo.LANE_WIDTH  # [m] road gamma's near (south) lane edge

RSS_MODES = {"off": 0, "terminal": 1, "in_lane": 2}

# The kernels' parameters as one named record (read by field, passed by reference, as the
# MPC's CostParams record; docs/mpc-params.md), built by FailSafeVerifier from the config and
# the car.
FP_DTYPE = np.dtype([
    ("k", np.float64),  # k_sigma: occupancy half-width in standard deviations
    ("ego_l", np.float64),  # [m] ego half length
    ("ego_w", np.float64),  # [m] ego half width
    ("t_l", np.float64),  # [m] target half length
    ("t_w", np.float64),  # [m] target half width
    ("mass", np.float64),  # [kg]
    ("b", np.float64),  # [m] centre of mass to rear axle
    ("wheelbase", np.float64),  # [m]
    ("kus", np.float64),  # [rad s^2/m^2] understeer gradient
    ("force_min", np.float64),  # [N] per tyre-equivalent
    ("force_max", np.float64),  # [N]
    ("force_rate", np.float64),  # [N/s] 0: no rate limit
    ("stop_frac", np.float64),  # stop's share of mu_hat g
    ("clear_frac", np.float64),  # clear's braking share of mu_hat g
    ("traction_frac", np.float64),  # clear's traction share of mu_hat g
    ("accel_eff", np.float64),  # drive efficiency
    ("clear_lat", np.float64),  # [m/s^2] clear's lateral acceleration cap
    ("speed_margin", np.float64),  # [m/s] below the limit
    ("speed_limit", np.float64),  # [m/s]
    ("track_lat", np.float64),  # [m] tracking margin, lateral
    ("track_heading", np.float64),  # [rad]
    ("track_long", np.float64),  # [m] tracking margin, longitudinal
    ("y_stop", np.float64),  # [m] the stop model's highest y
    ("dt", np.float64),  # [s] check step
    ("horizon", np.float64),  # [s]
    ("clear_hold", np.float64),  # [s] clear's hold in the lane
    ("sx2", np.float64),  # [m^2/s^2] sigma_x^2
    ("sy2", np.float64),  # [m^2/s^2] sigma_y^2
    ("noise_dt", np.float64),  # [s] the noise step
    ("klat", np.float64),  # [1/s] targets' lane-keeping gain
    ("rss_mode", np.float64),  # RSS_MODES code
    ("rss_rho", np.float64),  # [s] RSS response time
    ("rss_a", np.float64),  # [m/s^2] RSS acceleration in the response time
    ("rss_bmin", np.float64),  # [m/s^2] RSS minimum braking
    ("rss_bmax", np.float64),  # [m/s^2] RSS maximum braking
    ("ld_min", np.float64),  # [m] pure pursuit
    ("ld_gain", np.float64),  # [s]
    ("ld_max", np.float64),  # [m]
    ("speed_gain", np.float64),  # [1/s] speed loop
    ("s_in_lane", np.float64),  # [m] route s where the car is fully in the lane
    ("max_decel", np.float64),  # [m/s^2] the lower stop model's braking
    ("lane_width", np.float64),  # [m]
], align=True)

# Output of verify_kernel.
(OUT_STOP_OK, OUT_CLEAR_OK, OUT_STOP_LINE_S, OUT_STOP_S_FINAL, OUT_STOP_TIME,
 OUT_STOP_CLEARANCE, OUT_STOP_TARGET, OUT_STOP_REASON, OUT_CLEAR_TIME, OUT_CLEAR_CLEARANCE,
 OUT_CLEAR_RSS_SLACK, OUT_CLEAR_TARGET, OUT_CLEAR_REASON, OUT_S0, OUT_SPEED,
 OUT_STEP_CLEARANCE, OUT_STOP_FORCE, OUT_STOP_STEER, OUT_CLEAR_FORCE, OUT_CLEAR_STEER
 ) = range(20)
N_OUT = 20

# Why a manoeuvre is not safe (OUT_*_REASON).
REASON_OK = 0
REASON_OVERLAP = 1  # the footprint meets a target's occupancy within the horizon
REASON_STOP_LINE = 2  # the stop ends beyond the stop line
REASON_TRACKING = 3  # the path's lateral acceleration exceeds the friction budget
REASON_RSS = 4  # closer than the RSS distance to a target in the lane
REASON_HORIZON = 5  # not through the conflict zone within the horizon
REASON_BAND = 6  # the stopped ego reaches into a target's lane band
REASON_STEP = 7  # the proposed step itself meets an occupancy (check_action)
REASON_NAMES = {REASON_OK: "ok", REASON_OVERLAP: "overlap", REASON_STOP_LINE: "stop line",
                REASON_TRACKING: "tracking", REASON_RSS: "rss", REASON_HORIZON: "horizon",
                REASON_BAND: "lane band", REASON_STEP: "step"}


@dataclass(frozen=True)
class FailSafeConfig:
    """The verifier's constants (docs/failsafe.md gives each one's reason)."""

    k_sigma: float = 3.0  # occupancy = mean ± k sigma on each lane axis (the paper's 3-sigma)
    stop_friction_fraction: float = 0.75  # f_stop: stop brakes within f_stop mu_hat g
    clear_friction_fraction: float = 0.75  # f_clear: clear's combined acceleration budget
    traction_fraction: float = 0.5  # clear's traction command <= f_trac sqrt((mu_hat g)^2-a_lat^2)
    accel_efficiency: float = 0.7  # lower model: real traction accel >= this x the command
    clear_lateral_accel: float = 4.0  # [m/s^2] a_lat,clear: clear's speed cap in the turn
    clear_speed_margin: float = 0.5  # [m/s] lower model's cap below the controller's target
    track_lateral: float = 0.7  # [m] lateral tracking error beyond the current offset (measured)
    track_heading: float = 0.12  # [rad] heading error beyond the current one
    track_longitudinal: float = 0.2  # [m] along-route error of the footprint
    stop_line_margin: float = 0.5  # [m] the stop line is this far before road gamma's edge
    dt_check: float = 0.05  # [s] interval of the rollouts and the overlap tests
    horizon: float = 8.0  # [s] longest rollout
    clear_hold: float = 1.0  # [s] clear's horizon beyond: in the lane and at the targets' speed
    rss_mode: str = "in_lane"  # RSS distance checked: "in_lane" samples, "terminal", "off"
    rss_response_time: float = 0.7  # [s] rho (the env's reaction time t_r)
    rss_accel: float = RSS_A_ACCEL  # [m/s^2] a_accel,max during rho (surrogate_safety)
    rss_brake_min: float = RSS_B_MIN  # [m/s^2] b_min of the rear car
    rss_brake_max: float = RSS_B_MAX  # [m/s^2] b_max of the front car
    lookahead_min: float = 3.0  # [m] pure-pursuit look-ahead at standstill
    lookahead_gain: float = 0.4  # [s] look-ahead growth with speed
    lookahead_max: float = 10.0  # [m]
    speed_gain: float = 2.0  # [1/s] clear's speed tracking gain

    def __post_init__(self) -> None:
        finite("k_sigma", self.k_sigma, 0.0, 10.0)
        for name in ("stop_friction_fraction", "clear_friction_fraction", "traction_fraction",
                     "accel_efficiency"):
            finite(name, getattr(self, name), 0.0, 1.0, lo_open=True)
        finite("clear_lateral_accel", self.clear_lateral_accel, 0.0, 20.0, lo_open=True)
        finite("clear_speed_margin", self.clear_speed_margin, 0.0, 5.0)
        finite("track_lateral", self.track_lateral, 0.0, 2.0)
        finite("track_heading", self.track_heading, 0.0, 0.5)
        finite("track_longitudinal", self.track_longitudinal, 0.0, 5.0)
        finite("stop_line_margin", self.stop_line_margin, 0.0, 5.0)
        finite("dt_check", self.dt_check, 0.005, 0.5)
        finite("horizon", self.horizon, 0.5, 30.0)
        finite("clear_hold", self.clear_hold, 0.0, 10.0)
        one_of("rss_mode", self.rss_mode, tuple(RSS_MODES))
        finite("rss_response_time", self.rss_response_time, 0.0, 5.0)
        finite("rss_accel", self.rss_accel, 0.0, 20.0)
        finite("rss_brake_min", self.rss_brake_min, 0.0, 20.0, lo_open=True)
        finite("rss_brake_max", self.rss_brake_max, 0.0, 20.0, lo_open=True)
        finite("lookahead_min", self.lookahead_min, 0.5, 20.0)
        finite("lookahead_gain", self.lookahead_gain, 0.0, 5.0)
        finite("lookahead_max", self.lookahead_max, self.lookahead_min, 50.0)
        finite("speed_gain", self.speed_gain, 0.0, 20.0, lo_open=True)


# --------------------------------------------------------------------------- route geometry


# |curvature| of the turn on a uniform grid of route coordinates (table lookups in the hot loop
# instead of the ellipse's arc-length inversion).
GRID_DS = 0.25  # [m]
GRID_N = int(math.ceil(geo.ARC_LENGTH / GRID_DS)) + 1
GRID_KAPPA = np.array([abs(geo.curvature_at_s(min(i * GRID_DS, geo.ARC_LENGTH - 1e-9)))
                       for i in range(GRID_N)])
GRID_KAPPA[0] = abs(geo.arc_curvature(0.0))  # the turn's own value at C1 (the grid's cell)


# The turn's centre line on a uniform grid of route coordinates, for O(1) lookups in the hot
# loop (geometry.point_at_s inverts the arc length by interpolation on a non-uniform table).
# Linear interpolation between points 5 cm apart departs from the ellipse by < k ds^2 / 8 =
# 0.06 mm.
ROUTE_DS = 0.05  # [m]
ROUTE_N = int(math.ceil(geo.ARC_LENGTH / ROUTE_DS)) + 1
ROUTE_TABLE = np.array([geo.point_at_s(min(i * ROUTE_DS, geo.ARC_LENGTH))
                        for i in range(ROUTE_N)])


@nb.njit(cache=True)
def route_point(s: float) -> tuple[float, float, float]:
    """Centre-line point and heading at route coordinate s (geometry.point_at_s, tabulated)."""
    if s <= 0.0:
        return 0.0, s, geo.HALF_PI
    if s >= geo.ARC_LENGTH:
        return geo.C2[0] + (s - geo.ARC_LENGTH), geo.GAMMA_Y, 0.0
    x = s / ROUTE_DS
    i = min(int(x), ROUTE_N - 2)
    f = x - i
    a, b = ROUTE_TABLE[i], ROUTE_TABLE[i + 1]
    return ((1.0 - f) * a[0] + f * b[0], (1.0 - f) * a[1] + f * b[1],
            (1.0 - f) * a[2] + f * b[2])


@nb.njit(cache=True)
def _max_kappa(s_a: float, s_b: float) -> float:
    """Largest |k| of the route on [s_a, s_b] (grid cells that the interval touches)."""
    if s_b < 0.0 or s_a > geo.ARC_LENGTH:
        return 0.0
    i0 = max(int(math.floor(max(s_a, 0.0) / GRID_DS)), 0)
    i1 = min(int(math.ceil(min(s_b, geo.ARC_LENGTH) / GRID_DS)), GRID_N - 1)
    best = 0.0
    for i in range(i0, i1 + 1):
        best = max(best, GRID_KAPPA[i])
    return best


@nb.njit(cache=True)
def ego_on_route(ego: np.ndarray) -> tuple[float, float, float, float, float]:
    """(s, lateral offset D, heading error, speed, speed along the route) of an ego state."""
    offset, _, ref_heading, _, s, _ = geo.route_features(ego[3], ego[4])
    e_psi = wrap_angle(ego[5] - ref_heading)
    speed = math.hypot(ego[0], ego[1])
    along = max(ego[0] * math.cos(e_psi) - ego[1] * math.sin(e_psi), 0.0)
    return s, offset, e_psi, speed, along


@nb.njit(cache=True)
def tracking_margins(offset: float, e_psi: float, fp: np.void) -> tuple[float, float]:
    """(lateral margin m_c [m], heading margin psi_m [rad]) of the fail-safe's footprint: the
    current errors plus the controller's tracking error (tested in tests/test_failsafe.py).
    Correcting an offset D turns the car by up to atan(|D| / look-ahead) towards the path."""
    m_c = abs(offset) + fp.track_lat
    psi_m = abs(e_psi) + math.atan(abs(offset) / fp.ld_min) + fp.track_heading
    return m_c, min(psi_m, 0.5 * math.pi)


@nb.njit(cache=True)
def footprint_halves(length: float, dpsi: float, m_c: float, psi_m: float, fp: np.void
                     ) -> tuple[float, float]:
    """Half sizes (along, across the route at the segment's middle) of a rectangle containing
    the ego's footprint anywhere on a route segment of ``length`` whose heading turns by
    ``dpsi``, the car within ``m_c`` of the route and ``psi_m`` of its heading (docs)."""
    phi = min(psi_m + 0.5 * dpsi, 0.5 * math.pi)
    l, w = fp.ego_l, fp.ego_w
    along = 0.5 * length + m_c * math.sin(0.5 * dpsi) + fp.track_long + l + w * math.sin(phi)
    across = KAPPA_MAX * length * length / 8.0 + m_c + l * math.sin(phi) + w
    return along, across


@nb.njit(cache=True)
def route_box(s_a: float, s_b: float, m_c: float, psi_m: float, fp: np.void
              ) -> tuple[float, float, float, float, float]:
    """(centre x, centre y, heading, half along, half across) of the ego's swept footprint
    between route coordinates ``s_a <= s_b``."""
    s_m = 0.5 * (s_a + s_b)
    px, py, heading = route_point(s_m)
    dpsi = abs(route_point(s_b)[2] - route_point(s_a)[2])
    kappa = _max_kappa(s_a - fp.b, s_b + fp.b)
    m_c_k, psi_m_k = curve_margins(m_c, psi_m, kappa, fp)
    along, across = footprint_halves(s_b - s_a, dpsi, m_c_k, psi_m_k, fp)
    return px, py, heading, along, across


@nb.njit(cache=True)
def curve_margins(m_c: float, psi_m: float, kappa: float, fp: np.void
                  ) -> tuple[float, float]:
    """The margins where the route curves by |k|: a car whose rear axle follows the curve has
    its centre of gravity b^2 |k| / 2 outside it and its body turned by b |k| from the tangent
    at the centre of gravity's projection (the kinematic bicycle)."""
    b = fp.b
    return m_c + 0.5 * b * b * kappa, min(psi_m + b * kappa, 0.5 * math.pi)


@nb.njit(cache=True)
def _top_y(s: float, m_c: float, psi_m: float, fp: np.void) -> float:
    px, py, heading = route_point(s)
    kappa = _max_kappa(s - fp.b, s + fp.b)
    m_c_k, psi_m_k = curve_margins(m_c, psi_m, kappa, fp)
    along, across = footprint_halves(0.0, 0.0, m_c_k, psi_m_k, fp)
    return py + along * abs(math.sin(heading)) + across * abs(math.cos(heading))


@nb.njit(cache=True)
def stop_line_s(m_c: float, psi_m: float, fp: np.void) -> float:
    """Route coordinate of the stop line for a footprint with these margins: the largest s at
    which the footprint's highest point is at ``y_stop`` = road gamma's near lane edge minus
    ``stop_line_margin`` (bisection; the highest point rises monotonically along the route)."""
    y_stop = fp.y_stop
    lo, hi = -20.0, geo.ARC_LENGTH
    if _top_y(lo, m_c, psi_m, fp) > y_stop:
        return -math.inf
    for _ in range(32):
        mid = 0.5 * (lo + hi)
        if _top_y(mid, m_c, psi_m, fp) <= y_stop:
            lo = mid
        else:
            hi = mid
    return lo


@nb.njit(cache=True)
def _bottom_y(s: float, l: float, w: float) -> float:
    px, py, heading = route_point(s)
    return py - l * abs(math.sin(heading)) - w * abs(math.cos(heading))


@nb.njit(cache=True)
def fully_in_lane_s(l: float, w: float) -> float:
    """Smallest route coordinate from which the nominal footprint (half sizes l, w, on the
    route) lies above road gamma's near lane edge: the end of the conflict zone."""
    lo, hi = 0.0, geo.ARC_LENGTH + 10.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _bottom_y(mid, l, w) >= LANE_LOW_EDGE:
            hi = mid
        else:
            lo = mid
    return hi


# --------------------------------------------------------------------------- controllers


@nb.njit(cache=True)
def pursuit_steer(ego: np.ndarray, fp: np.void) -> float:
    """Pure pursuit of the route from the rear axle (Coulter 1992) with the linear bicycle's
    understeer feed-forward K_us v^2 k: the fail-safe's steering law (commanded angle)."""
    x, y, theta = ego[3], ego[4], ego[5]
    speed = math.hypot(ego[0], ego[1])
    b = fp.b
    rx, ry = x - b * math.cos(theta), y - b * math.sin(theta)
    ld = min(max(fp.ld_min + fp.ld_gain * speed, fp.ld_min), fp.ld_max)
    s_rear = geo.route_features(rx, ry)[4]
    px, py, _ = geo.point_at_s(s_rear + ld)
    dx, dy = px - rx, py - ry
    alpha = math.atan2(dy, dx) - theta
    dist = max(math.hypot(dx, dy), 1e-3)
    kappa = 2.0 * math.sin(alpha) / dist
    delta = math.atan(fp.wheelbase * kappa) + fp.kus * speed * speed * kappa
    # Pure pursuit drifts outwards where the curvature ahead falls (the turn's second half):
    # a Stanley-type term on the centre of gravity's offset pulls it back.
    # Only in the turn: on the straights at speed, with the steering rate limit, it would
    # destabilise the lateral loop.
    offset, _, _, _, s, _ = geo.route_features(x, y)
    if 0.0 <= s <= geo.ARC_LENGTH:
        delta -= math.atan(OFFSET_GAIN * offset / (speed + 1.0))
    return delta


@nb.njit(cache=True)
def _path_lat_accel(s: float, v: float, lookahead: float) -> float:
    """v^2 times the largest |k| of the route on [s, s + lookahead]."""
    return v * v * _max_kappa(s, s + lookahead)


@nb.njit(cache=True)
def stop_decel(s: float, v: float, mu_hat: float, fp: np.void) -> float:
    """Deceleration [m/s^2] of *stop* at (s, v): the friction circle's share of f_stop mu_hat g
    that the route's lateral acceleration leaves (0 if it leaves none)."""
    budget = fp.stop_frac * mu_hat * G
    a_lat = _path_lat_accel(s, v, max(v * fp.dt, 0.5))
    return math.sqrt(max(budget * budget - a_lat * a_lat, 0.0))


@nb.njit(cache=True)
def stop_command(ego: np.ndarray, mu_hat: float, fp: np.void) -> tuple[float, float]:
    """The *stop* controller: (F_l [N], delta_f [rad]) commanded, within the car's bounds."""
    s, _, _, speed, _ = ego_on_route(ego)
    a = stop_decel(s, speed, mu_hat, fp)
    if speed < 0.05:  # hold the car with the full budget
        a = fp.stop_frac * mu_hat * G
    force = max(-0.5 * fp.mass * a, fp.force_min)
    return force, pursuit_steer(ego, fp)


@nb.njit(cache=True)
def clear_envelope(mu_hat: float, fp: np.void) -> np.ndarray:
    """Clear's allowed maximum on the turn's grid: the speed limit, sqrt(a_lat / |k|) with
    a_lat = min(a_lat,clear, f_clear mu_hat g), and braking at the friction circle's remainder
    for every cap ahead (the backward pass of merge_env.speed_profile)."""
    budget = fp.clear_frac * mu_hat * G
    a_lat = min(fp.clear_lat, budget)
    v = np.empty(GRID_N)
    for i in range(GRID_N):
        k = GRID_KAPPA[i]
        v[i] = min(math.sqrt(a_lat / k), fp.speed_limit) if k > 0.0 else fp.speed_limit
    h = np.full(GRID_N - 1, GRID_DS)
    backward_pass(v, h, _envelope_decel(mu_hat, fp))
    return v


@nb.njit(cache=True)
def _envelope_decel(mu_hat: float, fp: np.void) -> float:
    budget = fp.clear_frac * mu_hat * G
    a_lat = min(fp.clear_lat, budget)
    return math.sqrt(max(budget * budget - a_lat * a_lat, 1e-6))


@nb.njit(cache=True)
def clear_speed_cap(s: float, envelope: np.ndarray, mu_hat: float, fp: np.void) -> float:
    """Clear's allowed maximum at s from :func:`clear_envelope` (before the turn: braking at the
    envelope's deceleration for the turn's entry; after it: the speed limit)."""
    v_lim = fp.speed_limit
    if s >= geo.ARC_LENGTH:
        return v_lim
    if s <= 0.0:
        v0 = envelope[0]
        return min(math.sqrt(v0 * v0 + 2.0 * _envelope_decel(mu_hat, fp) * -s), v_lim)
    x = s / GRID_DS
    i = min(int(x), GRID_N - 2)
    f = x - i
    return (1.0 - f) * envelope[i] + f * envelope[i + 1]


@nb.njit(cache=True)
def traction_accel(s: float, v: float, mu_hat: float, fp: np.void) -> float:
    """Clear's commanded acceleration [m/s^2]: the drive's 2 F_max / m, at most the traction
    fraction of the friction circle's remainder after the route's lateral acceleration."""
    a_lat = _path_lat_accel(s, v, max(v * fp.dt, 0.5))
    friction = mu_hat * G
    trac = fp.traction_frac * math.sqrt(max(friction * friction - a_lat * a_lat, 0.0))
    return min(2.0 * fp.force_max / fp.mass, trac)


@nb.njit(cache=True)
def _rss_leader_gap(ego_x: float, ego_y: float, ego_heading: float, v_ego: float,
                    means: np.ndarray, covs: np.ndarray, headings: np.ndarray, t: float,
                    fp: np.void) -> float:
    """Smallest (gap - RSS distance) [m] from the ego's nominal footprint to a target ahead in
    its lane (+inf if none): the target's occupancy rear edge at time t, its speed at its lower
    k-sigma bound. The clear controller's (and rollouts') trigger to brake."""
    along, across = fp.ego_l, fp.ego_w
    best = math.inf
    k = fp.k
    for j in range(means.shape[0]):
        th = headings[j]
        c, s = math.cos(th), math.sin(th)
        mx, my = means[j, 0] + means[j, 2] * t, means[j, 1] + means[j, 3] * t
        dl = c * (ego_x - mx) + s * (ego_y - my)
        dc = -s * (ego_x - mx) + c * (ego_y - my)
        if dl >= 0.0 or abs(dc) >= fp.lane_width:
            continue
        sl, _ = occ.lane_sigmas(means[j], covs[j], th, t, fp.sx2, fp.sy2, fp.klat,
                                fp.noise_dt)
        rel = ego_heading - th
        ext = along * abs(math.cos(rel)) + across * abs(math.sin(rel))
        gap = -dl - ext - fp.t_l - k * sl
        v_front = max(c * means[j, 2] + s * means[j, 3] - k * occ.speed_sigma(covs[j], th), 0.0)
        d_min = rss_min_distance(v_ego * math.cos(rel), v_front, fp.rss_rho, fp.rss_a,
                                 fp.rss_bmin, fp.rss_bmax)
        best = min(best, gap - d_min)
    return best


OFFSET_GAIN = 0.0  # [m/s per m] the steering law's Stanley term on the lateral offset
CLEAR_PREVIEW = 0.3  # [s] clear's speed target is the allowed maximum this far ahead
CAP_PREVIEW_EXTRA = 0.2  # [s] the models' preview beyond the controller's (bracketing it)
CLEAR_SPEED_TOLERANCE = 0.5  # [m/s] clear starts at most this far above its allowed maximum


@nb.njit(cache=True)
def clear_command(ego: np.ndarray, means: np.ndarray, covs: np.ndarray, headings: np.ndarray,
                  t0: float, mu_hat: float, fp: np.void) -> tuple[float, float]:
    """The *clear* controller: (F_l [N], delta_f [rad]) commanded. Speed: towards the allowed
    maximum ``CLEAR_PREVIEW`` s ahead (less half the lower model's margin), with its slope as
    a feed-forward, within [-f_clear mu_hat g, :func:`traction_accel`]; braking at
    f_clear mu_hat g when a target ahead is closer than its RSS distance."""
    s, _, _, speed, along_v = ego_on_route(ego)
    envelope = clear_envelope(mu_hat, fp)
    s_ref = s + along_v * CLEAR_PREVIEW
    v_ref = clear_speed_cap(s_ref, envelope, mu_hat, fp) - 0.5 * fp.speed_margin
    slope = (clear_speed_cap(s_ref + 0.5, envelope, mu_hat, fp)
             - clear_speed_cap(s_ref, envelope, mu_hat, fp)) / 0.5  # dv/ds of the target
    a = fp.speed_gain * (v_ref - along_v) + min(slope, 0.0) * along_v
    a = min(a, traction_accel(s, along_v, mu_hat, fp))
    budget = fp.clear_frac * mu_hat * G
    a = max(a, -budget)
    if fp.rss_mode > 0.0:
        slack = _rss_leader_gap(ego[3], ego[4], ego[5], speed, means, covs, headings, t0, fp)
        if slack < 0.0:
            a = -budget
    force = min(max(0.5 * fp.mass * a, fp.force_min), fp.force_max)
    return force, pursuit_steer(ego, fp)


# --------------------------------------------------------------------------- rollouts


@nb.njit(cache=True)
def _advance(s: float, v: float, a: float, dt: float) -> tuple[float, float]:
    """Constant acceleration a over dt, stopping at v = 0 (no reversing)."""
    if a < 0.0 and v + a * dt < 0.0:
        return s + 0.5 * v * v / (-a), 0.0
    return s + v * dt + 0.5 * a * dt * dt, v + a * dt


@nb.njit(cache=True)
def _route_rates(s: float, v: float, m_c: float, psi_m: float, fp: np.void
                 ) -> tuple[float, float]:
    """Bounds (lower, upper) on ds/dt per unit speed for a car within the margins: off the
    route by D on a curve of |k| the route coordinate moves at v cos(e_psi) / (1 - k D)."""
    kappa = _max_kappa(s - fp.b, s + max(v, 1.0) * fp.dt + fp.b)
    m_c_k, psi_m_k = curve_margins(m_c, psi_m, kappa, fp)
    return math.cos(psi_m_k) / (1.0 + kappa * m_c_k), 1.0 / max(1.0 - kappa * m_c_k, 0.2)


@nb.njit(cache=True)
def _interval_clearance(s_a: float, s_b: float, m_c: float, psi_m: float, means: np.ndarray,
                        covs: np.ndarray, headings: np.ndarray, t_a: float, t_b: float,
                        fp: np.void) -> tuple[float, int]:
    """Smallest separation [m] over the targets between the ego's swept footprint on [s_a, s_b]
    and their occupancy over [t_a, t_b], and the target that gives it (-1 if none)."""
    ex, ey, eh, along, across = route_box(s_a, s_b, m_c, psi_m, fp)
    r_ego = math.hypot(along, across)
    best, arg = math.inf, -1
    for j in range(means.shape[0]):
        cx, cy, hl, hc = occ.occupancy_box(means[j], covs[j], headings[j], t_a, t_b, fp.k,
                                           fp.t_l, fp.t_w, fp.sx2, fp.sy2,
                                           fp.klat, fp.noise_dt)
        # Distance between the centres less the two circumradii: a lower bound on the
        # separation, enough when it is positive.
        bound = math.hypot(cx - ex, cy - ey) - r_ego - math.hypot(hl, hc)
        sep = bound if bound > 0.0 else rectangle_separation(ex, ey, eh, along, across, cx, cy,
                                                             headings[j], hl, hc)
        if sep < best:
            best, arg = sep, j
    return best, arg


@nb.njit(cache=True)
def _band_clearance(s_a: float, s_b: float, m_c: float, psi_m: float, means: np.ndarray,
                    covs: np.ndarray, headings: np.ndarray, fp: np.void) -> tuple[float, int]:
    """Smallest lateral clearance [m] between a stopped ego's footprint (anywhere on [s_a,
    s_b]) and each target's lane band for all time: the target's lateral mean ± (half width +
    k sigma), sigma from the estimate and the stationary lane-keeping variance (inf without
    lane keeping, so no stop is safe for good then)."""
    ex, ey, eh, along, across = route_box(s_a, s_b, m_c, psi_m, fp)
    var_inf = occ.stationary_lateral_variance(fp.sy2, fp.klat, fp.noise_dt)
    best, arg = math.inf, -1
    for j in range(means.shape[0]):
        th = headings[j]
        c, s = math.cos(th), math.sin(th)
        var_c = s * s * covs[j, 0, 0] - 2.0 * c * s * covs[j, 0, 1] + c * c * covs[j, 1, 1]
        half = fp.t_w + fp.k * math.sqrt(max(var_c, 0.0) + var_inf)
        # the ego's extent across the target's lane
        rel = eh - th
        ext = along * abs(math.sin(rel)) + across * abs(math.cos(rel))
        dc = -s * (ex - means[j, 0]) + c * (ey - means[j, 1])
        gap = abs(dc) - ext - half
        if gap < best:
            best, arg = gap, j
    return best, arg


@nb.njit(cache=True)
def _stop_rollout(s0: float, speed: float, f0: float, m_c: float, psi_m: float,
                  means: np.ndarray, covs: np.ndarray, headings: np.ndarray, t0: float,
                  mu_hat: float, fp: np.void, out: np.ndarray, trace: np.ndarray) -> None:
    dt = fp.dt
    mass = fp.mass
    s_line = stop_line_s(m_c, psi_m, fp)
    out[OUT_STOP_LINE_S] = s_line
    # Upper model: the force ramps from the applied f0 to the brake command at the rate limit;
    # while it ramps the car keeps accelerating at f0's traction (if any), then it brakes at
    # stop_decel. Lower model: the car's hardest braking from t = 0.
    budget_force = 0.5 * mass * fp.stop_frac * mu_hat * G
    t_ramp = 0.0
    if fp.force_rate > 0.0:
        t_ramp = max(f0 + budget_force, 0.0) / fp.force_rate
    a_ramp = max(2.0 * f0 / mass, 0.0)
    budget = fp.stop_frac * mu_hat * G
    s_hi, v_hi, s_lo, v_lo = s0, speed, s0, speed
    t = 0.0
    best, arg, reason = math.inf, -1, REASON_OK
    n_max = int(fp.horizon / dt) + 1
    tracing = trace.shape[0] > n_max
    for i in range(n_max):
        if tracing:
            trace[i, 0], trace[i, 1], trace[i, 2], trace[i, 3], trace[i, 4] = (
                t, s_lo, v_lo, s_hi, v_hi)
        if v_hi <= 0.0:
            break
        if _path_lat_accel(s_hi, v_hi, max(v_hi * dt, 0.5)) > budget:
            reason = REASON_TRACKING  # the route asks for more than the friction budget
        a_hi = a_ramp if t < t_ramp else -stop_decel(s_hi, v_hi, mu_hat, fp)
        _, g_hi = _route_rates(s_hi, v_hi, m_c, psi_m, fp)
        g_lo, _ = _route_rates(s_lo, v_lo, m_c, psi_m, fp)
        s_hi_new, v_hi_new = _advance(s_hi, v_hi, a_hi, dt)
        s_hi_new = s_hi + g_hi * (s_hi_new - s_hi)
        s_lo_new, v_lo_new = _advance(s_lo, v_lo, -fp.max_decel, dt)
        s_lo_new = s_lo + g_lo * (s_lo_new - s_lo)
        sep, j = _interval_clearance(s_lo, s_hi_new, m_c, psi_m, means, covs, headings,
                                     t0 + t, t0 + t + dt, fp)
        if sep < best:
            best, arg = sep, j
        s_hi, v_hi, s_lo, v_lo = s_hi_new, v_hi_new, s_lo_new, v_lo_new
        t += dt
        if best <= 0.0:
            break  # unsafe: the rest of the rollout cannot change the verdict
    out[OUT_STOP_S_FINAL] = s_hi
    out[OUT_STOP_TIME] = t
    if best <= 0.0 and reason == REASON_OK:
        reason = REASON_OVERLAP
    if v_hi > 0.0 and reason == REASON_OK:
        reason = REASON_HORIZON
    if s_hi > s_line and reason == REASON_OK:
        reason = REASON_STOP_LINE
    band, jb = _band_clearance(s_lo, s_hi, m_c, psi_m, means, covs, headings, fp)
    if band <= 0.0 and reason == REASON_OK:
        reason = REASON_BAND
        arg = jb
    out[OUT_STOP_CLEARANCE] = min(best, band)
    out[OUT_STOP_TARGET] = arg
    out[OUT_STOP_REASON] = reason
    out[OUT_STOP_OK] = 1.0 if reason == REASON_OK else 0.0


@nb.njit(cache=True)
def _rss_slack(s_lo: float, s_hi: float, v_lo: float, v_hi: float, m_c: float, psi_m: float,
               means: np.ndarray, covs: np.ndarray, headings: np.ndarray, t: float,
               fp: np.void) -> tuple[float, int]:
    """Smallest (gap - RSS distance) [m] to the targets in the ego's lane at time t: a target
    behind is the rear car (its occupancy's front edge, speed at mean + k sigma_v, against the
    lower model's rear and speed); a target ahead the front car (its rear edge, speed at
    mean - k sigma_v, against the upper model's front and speed)."""
    ex, ey, eh, along, across = route_box(s_lo, s_hi, m_c, psi_m, fp)
    k = fp.k
    best, arg = math.inf, -1
    for j in range(means.shape[0]):
        th = headings[j]
        c, s = math.cos(th), math.sin(th)
        mx, my = means[j, 0] + means[j, 2] * t, means[j, 1] + means[j, 3] * t
        dl = c * (ex - mx) + s * (ey - my)
        dc = -s * (ex - mx) + c * (ey - my)
        if abs(dc) >= fp.lane_width:
            continue
        sl, _ = occ.lane_sigmas(means[j], covs[j], th, t, fp.sx2, fp.sy2, fp.klat,
                                fp.noise_dt)
        sv = occ.speed_sigma(covs[j], th)
        v_t = c * means[j, 2] + s * means[j, 3]
        rel = eh - th
        ext = along * abs(math.cos(rel)) + across * abs(math.sin(rel))
        gap = abs(dl) - ext - fp.t_l - k * sl
        if dl >= 0.0:  # the target is behind: it is the rear car
            d_min = rss_min_distance(v_t + k * sv, v_lo * math.cos(rel), fp.rss_rho,
                                     fp.rss_a, fp.rss_bmin, fp.rss_bmax)
        else:
            d_min = rss_min_distance(v_hi * math.cos(rel), max(v_t - k * sv, 0.0),
                                     fp.rss_rho, fp.rss_a, fp.rss_bmin,
                                     fp.rss_bmax)
        if gap - d_min < best:
            best, arg = gap - d_min, j
    return best, arg


@nb.njit(cache=True)
def _clear_rollout(s0: float, v_along: float, f0: float, m_c: float, psi_m: float,
                   means: np.ndarray, covs: np.ndarray, headings: np.ndarray, t0: float,
                   mu_hat: float, fp: np.void, out: np.ndarray, trace: np.ndarray) -> None:
    dt = fp.dt
    mass = fp.mass
    eta = fp.accel_eff
    budget = fp.clear_frac * mu_hat * G
    rss_mode = int(fp.rss_mode)
    envelope = clear_envelope(mu_hat, fp)
    # The force ramps from the applied f0 up to the traction command at the rate limit; the
    # lower model keeps f0's braking (if any) meanwhile.
    t_ramp = 0.0
    if fp.force_rate > 0.0:
        t_ramp = max(fp.force_max - f0, 0.0) / fp.force_rate
    a_ramp = min(2.0 * f0 / mass, 0.0)
    s_lo, v_lo, s_hi, v_hi = s0, v_along, s0, v_along
    t = 0.0
    t_end = fp.horizon
    entered, settled = False, False
    # The speed at which no target can close in any more: the fastest target's upper speed,
    # at most the lower model's allowed maximum after the turn.
    v_need = 0.0
    for j in range(means.shape[0]):
        th = headings[j]
        v_t = math.cos(th) * means[j, 2] + math.sin(th) * means[j, 3]
        v_need = max(v_need, v_t + fp.k * occ.speed_sigma(covs[j], th))
    v_need = min(v_need, fp.speed_limit - fp.speed_margin)
    best, arg, reason = math.inf, -1, REASON_OK
    rss_best, rss_arg = math.inf, -1
    n_max = int(fp.horizon / dt) + 1
    tracing = trace.shape[0] > n_max
    for i in range(n_max):
        if tracing:
            trace[i, 0], trace[i, 1], trace[i, 2], trace[i, 3], trace[i, 4] = (
                t, s_lo, v_lo, s_hi, v_hi)
        if t >= t_end - 1e-9:
            break
        # Lower model: braking while the force ramps up, then eta x the traction command; never
        # above the allowed maximum less the margin (dropping to it at once when above).
        a_lo = a_ramp if t < t_ramp else eta * traction_accel(s_lo, v_lo, mu_hat, fp)
        # Upper model: the full traction command from now; above the allowed maximum it holds
        # its speed (the controller brakes there: the upper model does not).
        a_hi = traction_accel(s_hi, v_hi, mu_hat, fp)
        if rss_mode > 0 and means.shape[0] > 0 and s_lo > 0.0:
            ex, ey, eh = route_point(s_lo)
            if _rss_leader_gap(ex, ey, eh, v_lo, means, covs, headings, t0 + t, fp) < 0.0:
                a_lo = -budget / eta
            ex, ey, eh = route_point(s_hi)
            if _rss_leader_gap(ex, ey, eh, v_hi, means, covs, headings, t0 + t, fp) < 0.0:
                a_hi = -budget * eta
        g_lo, _ = _route_rates(s_lo, v_lo, m_c, psi_m, fp)
        _, g_hi = _route_rates(s_hi, v_hi, m_c, psi_m, fp)
        _, v_lo_new = _advance(s_lo, v_lo, a_lo, dt)
        # The controller aims CLEAR_PREVIEW s ahead: the lower model's cap is the smaller of
        # the allowed maximum here and a longer preview's, the upper model's the larger.
        reach_lo = s_lo + v_lo * (CLEAR_PREVIEW + CAP_PREVIEW_EXTRA)
        cap_lo = min(clear_speed_cap(s_lo, envelope, mu_hat, fp),
                     clear_speed_cap(reach_lo, envelope, mu_hat, fp))
        v_lo_new = min(v_lo_new, max(cap_lo - fp.speed_margin, 0.0))
        s_lo_new = s_lo + g_lo * min(v_lo, v_lo_new) * dt
        s_hi_new, v_hi_new = _advance(s_hi, v_hi, a_hi, dt)
        reach_hi = s_hi + v_hi * (CLEAR_PREVIEW + CAP_PREVIEW_EXTRA)
        cap_hi = max(clear_speed_cap(s_hi, envelope, mu_hat, fp),
                     clear_speed_cap(reach_hi, envelope, mu_hat, fp))
        if a_hi > 0.0 and v_hi_new > cap_hi:
            v_hi_new = max(cap_hi, v_hi)
            s_hi_new = s_hi + v_hi_new * dt
        s_hi_new = s_hi + g_hi * (s_hi_new - s_hi)
        sep, j = _interval_clearance(s_lo, s_hi_new, m_c, psi_m, means, covs, headings,
                                     t0 + t, t0 + t + dt, fp)
        if sep < best:
            best, arg = sep, j
        s_lo, v_lo, s_hi, v_hi = s_lo_new, v_lo_new, s_hi_new, v_hi_new
        t += dt
        if best <= 0.0:
            break  # unsafe: the rest of the rollout cannot change the verdict
        if not entered and s_lo >= fp.s_in_lane:
            entered = True
        if entered and not settled and v_lo >= v_need - 1e-9:
            # In the lane and as fast as any target can follow (or at the allowed maximum):
            # gaps no longer shrink but for the occupancy's growth; hold on for clear_hold.
            settled = True
            t_end = min(t + fp.clear_hold, fp.horizon)
        if rss_mode == 2 and entered:
            slack, jr = _rss_slack(s_lo, s_hi, v_lo, v_hi, m_c, psi_m, means, covs, headings,
                                   t0 + t, fp)
            if slack < rss_best:
                rss_best, rss_arg = slack, jr
    if rss_mode == 1 and entered:
        rss_best, rss_arg = _rss_slack(s_lo, s_hi, v_lo, v_hi, m_c, psi_m, means, covs,
                                       headings, t0 + t, fp)
    out[OUT_CLEAR_TIME] = t
    out[OUT_CLEAR_CLEARANCE] = best
    out[OUT_CLEAR_RSS_SLACK] = rss_best
    if best <= 0.0:
        reason = REASON_OVERLAP
    elif not entered:
        reason = REASON_HORIZON
    elif rss_best < 0.0:
        reason = REASON_RSS
        arg = rss_arg
    if v_along > clear_speed_cap(s0, envelope, mu_hat, fp) + CLEAR_SPEED_TOLERANCE:
        reason = REASON_TRACKING  # too fast to keep to the route within the friction budget
    out[OUT_CLEAR_TARGET] = arg
    out[OUT_CLEAR_REASON] = reason
    out[OUT_CLEAR_OK] = 1.0 if reason == REASON_OK else 0.0


@nb.njit(cache=True)
def verify_kernel(ego: np.ndarray, applied: np.ndarray, means: np.ndarray, covs: np.ndarray,
                  headings: np.ndarray, t0: float, mu_hat: float, fp: np.void) -> np.ndarray:
    """Both manoeuvres from ``ego`` (applied actuator state ``applied`` = [F_l, delta_f]) with
    the targets' estimates given at time 0 and the ego at time ``t0``; indexed by ``OUT_*``."""
    no_trace = np.empty((0, 5))
    return _verify(ego, applied, means, covs, headings, t0, mu_hat, fp, no_trace, no_trace)


@nb.njit(cache=True)
def trace_kernel(ego: np.ndarray, applied: np.ndarray, means: np.ndarray, covs: np.ndarray,
                 headings: np.ndarray, t0: float, mu_hat: float, fp: np.void
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`verify_kernel` with the rollouts recorded: (out, stop trace, clear trace), each
    trace row [t, s_lo, v_lo, s_hi, v_hi] (NaN after the rollout's end)."""
    n = int(fp.horizon / fp.dt) + 2
    stop_trace = np.full((n, 5), np.nan)
    clear_trace = np.full((n, 5), np.nan)
    out = _verify(ego, applied, means, covs, headings, t0, mu_hat, fp, stop_trace, clear_trace)
    return out, stop_trace, clear_trace


@nb.njit(cache=True)
def _verify(ego: np.ndarray, applied: np.ndarray, means: np.ndarray, covs: np.ndarray,
            headings: np.ndarray, t0: float, mu_hat: float, fp: np.void,
            stop_trace: np.ndarray, clear_trace: np.ndarray) -> np.ndarray:
    out = np.full(N_OUT, np.nan)
    s0, offset, e_psi, speed, along = ego_on_route(ego)
    out[OUT_S0], out[OUT_SPEED] = s0, speed
    m_c, psi_m = tracking_margins(offset, e_psi, fp)
    _stop_rollout(s0, speed, applied[0], m_c, psi_m, means, covs, headings, t0, mu_hat, fp,
                  out, stop_trace)
    _clear_rollout(s0, along, applied[0], m_c, psi_m, means, covs, headings, t0, mu_hat, fp,
                   out, clear_trace)
    out[OUT_STEP_CLEARANCE] = math.inf
    out[OUT_STOP_FORCE], out[OUT_STOP_STEER] = stop_command(ego, mu_hat, fp)
    out[OUT_CLEAR_FORCE], out[OUT_CLEAR_STEER] = clear_command(ego, means, covs, headings, t0,
                                                               mu_hat, fp)
    return out


@nb.njit(cache=True)
def _pose_clearance(ego: np.ndarray, grow: float, means: np.ndarray, covs: np.ndarray,
                    headings: np.ndarray, t_a: float, t_b: float, fp: np.void) -> float:
    """Separation of the ego's actual footprint, lengthened by ``grow`` at both ends, from the
    targets' occupancy over [t_a, t_b]."""
    best = math.inf
    for j in range(means.shape[0]):
        cx, cy, hl, hc = occ.occupancy_box(means[j], covs[j], headings[j], t_a, t_b, fp.k,
                                           fp.t_l, fp.t_w, fp.sx2, fp.sy2,
                                           fp.klat, fp.noise_dt)
        best = min(best, rectangle_separation(ego[3], ego[4], ego[5], fp.ego_l + grow,
                                              fp.ego_w, cx, cy, headings[j], hl, hc))
    return best


@nb.njit(cache=True)
def step_and_verify(ego: np.ndarray, applied: np.ndarray, command: np.ndarray, vp: np.ndarray,
                    substep: float, n_sub: int, method: int, n_chunks: int, means: np.ndarray,
                    covs: np.ndarray, headings: np.ndarray, mu_hat: float, fp: np.void
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One control step under the world's dynamics (``vp``: the env's car with mu = mu_hat,
    ``n_sub`` substeps of ``substep``, actuator limits applied), the footprint checked against
    the occupancy at ``n_chunks`` points of the step (each lengthened by its chunk's travel),
    then :func:`verify_kernel` from the state reached. Returns (state, applied, out)."""
    x, u = ego.copy(), applied.copy()
    per = n_sub // n_chunks
    chunk_dt = per * substep
    step_best = math.inf
    t = 0.0
    for c in range(n_chunks):
        n = per if c < n_chunks - 1 else n_sub - per * (n_chunks - 1)
        x, u = integrate_actuated(x, u, command, vp, substep, n, method)
        t_next = t + n * substep
        grow = math.hypot(x[0], x[1]) * chunk_dt
        step_best = min(step_best, _pose_clearance(x, grow, means, covs, headings,
                                                   max(t_next - chunk_dt, 0.0), t_next, fp))
        t = t_next
    out = verify_kernel(x, u, means, covs, headings, t, mu_hat, fp)
    out[OUT_STEP_CLEARANCE] = step_best
    if step_best <= 0.0:
        out[OUT_STOP_OK], out[OUT_CLEAR_OK] = 0.0, 0.0
        out[OUT_STOP_REASON], out[OUT_CLEAR_REASON] = REASON_STEP, REASON_STEP
    return x, u, out


# --------------------------------------------------------------------------- Python API


@dataclass(frozen=True)
class TargetSet:
    """The targets as the verifier takes them: estimated states ``means`` (n, 4) =
    [x, y, v_x, v_y] (world frame, m and m/s), their covariances ``covs`` (n, 4, 4) and the
    lane headings ``headings`` (n,) [rad]. ``merge_env.perception.TargetTracker`` produces one;
    :meth:`from_observation` reads the observation's slots directly (measurement covariance)."""

    means: np.ndarray
    covs: np.ndarray
    headings: np.ndarray

    def __post_init__(self) -> None:
        n = self.means.shape[0] if np.ndim(self.means) == 2 else -1
        require(np.shape(self.means) == (n, 4), "means", "an array of shape (n, 4)",
                np.shape(self.means))
        require(np.shape(self.covs) == (n, 4, 4), "covs", f"an array of shape ({n}, 4, 4)",
                np.shape(self.covs))
        require(np.shape(self.headings) == (n,), "headings", f"an array of shape ({n},)",
                np.shape(self.headings))
        for name in ("means", "covs", "headings"):
            require(bool(np.all(np.isfinite(getattr(self, name)))), name, "finite",
                    "non-finite entries")

    @classmethod
    def empty(cls) -> TargetSet:
        return cls(np.zeros((0, 4)), np.zeros((0, 4, 4)), np.zeros(0))

    @classmethod
    def from_arrays(cls, means: np.ndarray, covs: np.ndarray | None = None,
                    headings: np.ndarray | None = None) -> TargetSet:
        m = np.ascontiguousarray(np.asarray(means, dtype=np.float64).reshape(-1, 4))
        n = m.shape[0]
        c = (np.zeros((n, 4, 4)) if covs is None
             else np.ascontiguousarray(np.asarray(covs, dtype=np.float64)))
        h = (np.arctan2(m[:, 3], m[:, 2]) if headings is None
             else np.ascontiguousarray(np.asarray(headings, dtype=np.float64).reshape(-1)))
        return cls(m, c, h)

    @classmethod
    def from_observation(cls, obs: np.ndarray, position_noise: float = 0.0,
                         velocity_noise: float = 0.0) -> TargetSet:
        """The observation's present target slots, each with the sensor's measurement
        covariance diag(pos^2, pos^2, vel^2, vel^2) (``SensorConfig``'s noise)."""
        from merge_env.observation import decode_observation

        targets = decode_observation(obs).targets
        means = np.array([[t["x"], t["y"], t["vx"], t["vy"]] for t in targets]).reshape(-1, 4)
        cov = np.diag([position_noise ** 2] * 2 + [velocity_noise ** 2] * 2)
        covs = np.repeat(cov[None], len(targets), axis=0).reshape(-1, 4, 4)
        headings = np.array([t["heading"] for t in targets]).reshape(-1)
        return cls.from_arrays(means, covs, headings)

    def __len__(self) -> int:
        return int(self.means.shape[0])

    def with_phantom(self, ego_x: float, ego_y: float, sensing_radius: float, speed: float
                     ) -> TargetSet:
        """These targets plus a *phantom*: the worst unseen target, on road gamma's lane
        centre where it enters the sensing radius upstream of the ego, at ``speed`` (the ego
        senses within 35 m, docs/model.md; a target just outside is invisible)."""
        dy = geo.GAMMA_Y - ego_y
        if abs(dy) >= sensing_radius:
            x_p = ego_x  # the lane is out of range here: the phantom is abeam
        else:
            x_p = ego_x - math.sqrt(sensing_radius * sensing_radius - dy * dy)
        row = np.array([[x_p, geo.GAMMA_Y, speed, 0.0]])
        return TargetSet(np.vstack([self.means, row]),
                         np.concatenate([self.covs, np.zeros((1, 4, 4))]),
                         np.append(self.headings, 0.0))


@dataclass(frozen=True)
class Verdict:
    """What :meth:`FailSafeVerifier.verify` found (figures in SI units)."""

    stop_safe: bool
    clear_safe: bool
    stop_action: np.ndarray  # normalised action of the stop controller now, in [-1, 1]^2
    clear_action: np.ndarray  # normalised action of the clear controller now
    stop_reason: str  # "ok" or why not (REASON_NAMES)
    clear_reason: str
    stop_line_s: float  # [m] route coordinate of the stop line for this footprint
    stop_s_final: float  # [m] where the upper model stops
    stop_time_s: float
    stop_clearance_m: float  # smallest separation from an occupancy (or lane band)
    clear_time_s: float  # clear's horizon used
    clear_clearance_m: float
    clear_rss_slack_m: float  # smallest gap minus RSS distance (inf if no target in lane)
    stop_target: int  # index of the limiting target (-1: none)
    clear_target: int
    step_clearance_m: float  # check_action only: the proposed step's own separation

    @property
    def safe(self) -> bool:
        """At least one fail-safe manoeuvre is verified."""
        return self.stop_safe or self.clear_safe

    def action(self, prefer: str = "stop") -> np.ndarray | None:
        """The verified fail-safe's action (``prefer``'s if both are), None if neither."""
        one_of("prefer", prefer, ("stop", "clear"))
        if self.stop_safe and (prefer == "stop" or not self.clear_safe):
            return self.stop_action
        return self.clear_action if self.clear_safe else None


@dataclass(frozen=True)
class ActionCheck:
    """What :meth:`FailSafeVerifier.check_action` found."""

    safe: bool  # the step is clear of every occupancy and a fail-safe exists after it
    state: np.ndarray  # the ego state predicted after the step
    applied: np.ndarray  # the actuator state predicted after the step
    verdict: Verdict  # the fail-safe check from that state


class FailSafeVerifier:
    """The fail-safe verifier (docs/failsafe.md): pure, shared by every policy.

    Built from the car the env uses (:class:`VehicleParams`: v0's or v1's, for the
    one-step prediction of :meth:`check_action` and the actuator limits), the traffic noise
    model (sigma_x^2, sigma_y^2, lane keeping k_lat, target size) and :class:`FailSafeConfig`.
    With a ``sensing_radius`` every check adds a phantom target (:meth:`TargetSet.with_phantom`)
    at ``phantom_speed``: the worst target the ego cannot see yet. ``stop_target`` and
    ``clear_target`` index the given targets; the phantom's index is ``len(targets)``.
    """

    def __init__(self, vehicle: VehicleParams | None = None,
                 config: FailSafeConfig | None = None, *, sigma_x2: float = 3.0,
                 sigma_y2: float = 0.707, lane_keeping_gain: float = 1.0,
                 target_half_length: float = 2.5, target_half_width: float = 1.0,
                 speed_limit: float = 15.0, dt: float = 0.1, substep: float = 0.005,
                 integrator: str = "rk4", sensing_radius: float | None = None,
                 phantom_speed: float = 15.0) -> None:
        self.vehicle = vehicle or VehicleParams()
        self.config = config or FailSafeConfig()
        if sensing_radius is not None:
            finite("sensing_radius", sensing_radius, 0.0, 500.0, lo_open=True)
        finite("phantom_speed", phantom_speed, 0.0, 40.0)
        self.sensing_radius = sensing_radius  # None: no phantom (every target is seen)
        self.phantom_speed = phantom_speed
        finite("sigma_x2", sigma_x2, 0.0, 100.0)
        finite("sigma_y2", sigma_y2, 0.0, 100.0)
        finite("lane_keeping_gain", lane_keeping_gain, 0.0, 10.0)
        finite("target_half_length", target_half_length, 0.0, 20.0, lo_open=True)
        finite("target_half_width", target_half_width, 0.0, 5.0, lo_open=True)
        finite("speed_limit", speed_limit, 0.0, 40.0, lo_open=True)
        finite("dt", dt, 0.0, 1.0, lo_open=True)
        finite("substep", substep, 0.0, dt, lo_open=True)
        ratio = dt / substep
        require(abs(ratio - round(ratio)) < 1e-9, "substep", "a divisor of dt", substep)
        self.dt, self.substep = dt, substep
        self._n_sub = int(round(ratio))
        self._method = integrator_code(integrator)
        self.action_map = ActionMap.from_vehicle(self.vehicle)
        self._vp = self.vehicle.as_array()
        cfg, veh = self.config, self.vehicle
        fp = np.zeros(1, dtype=FP_DTYPE)[0]
        fp["k"] = cfg.k_sigma
        fp["ego_l"], fp["ego_w"] = veh.half_length, veh.half_width
        fp["t_l"], fp["t_w"] = target_half_length, target_half_width
        fp["mass"], fp["b"], fp["wheelbase"] = veh.mass, veh.b, veh.wheelbase
        fp["kus"] = veh.understeer_gradient
        fp["force_min"], fp["force_max"] = veh.force_min, veh.force_max
        fp["force_rate"] = veh.force_rate or 0.0
        fp["stop_frac"] = cfg.stop_friction_fraction
        fp["clear_frac"] = cfg.clear_friction_fraction
        fp["traction_frac"] = cfg.traction_fraction
        fp["accel_eff"] = cfg.accel_efficiency
        fp["clear_lat"] = cfg.clear_lateral_accel
        fp["speed_margin"] = cfg.clear_speed_margin
        fp["speed_limit"] = speed_limit
        fp["track_lat"], fp["track_heading"] = cfg.track_lateral, cfg.track_heading
        fp["track_long"] = cfg.track_longitudinal
        fp["y_stop"] = LANE_LOW_EDGE - cfg.stop_line_margin
        fp["dt"], fp["horizon"], fp["clear_hold"] = cfg.dt_check, cfg.horizon, cfg.clear_hold
        fp["sx2"], fp["sy2"] = sigma_x2, sigma_y2
        fp["noise_dt"], fp["klat"] = occ.NOISE_STEP, lane_keeping_gain
        fp["rss_mode"] = RSS_MODES[cfg.rss_mode]
        fp["rss_rho"], fp["rss_a"] = cfg.rss_response_time, cfg.rss_accel
        fp["rss_bmin"], fp["rss_bmax"] = cfg.rss_brake_min, cfg.rss_brake_max
        fp["ld_min"], fp["ld_gain"] = cfg.lookahead_min, cfg.lookahead_gain
        fp["ld_max"], fp["speed_gain"] = cfg.lookahead_max, cfg.speed_gain
        fp["s_in_lane"] = fully_in_lane_s(veh.half_length, veh.half_width)
        # The lower stop model's braking: the hardest the car can brake (2 |F_min| / m) on a
        # road of unlimited grip: a bound, not an estimate.
        fp["max_decel"] = 2.0 * -veh.force_min / veh.mass
        fp["lane_width"] = geo.LANE_WIDTH
        self.params = fp

    @classmethod
    def from_env_config(cls, env_config, traffic=None, config: FailSafeConfig | None = None,
                        phantom: bool = False) -> FailSafeVerifier:
        """The verifier for an env's ``EnvConfig`` (its car, step, integrator, speed limit) and
        a scenario's ``TrafficConfig`` (noise, lane keeping, target size; default the paper's);
        ``phantom``: add the unseen target at the env's sensing radius, at the speed limit."""
        from merge_env.config import TrafficConfig

        tr = traffic or TrafficConfig()
        return cls(env_config.vehicle, config, sigma_x2=tr.sigma_x2, sigma_y2=tr.sigma_y2,
                   lane_keeping_gain=tr.lane_keeping_gain, target_half_length=tr.half_length,
                   target_half_width=tr.half_width, speed_limit=env_config.speed_limit,
                   dt=env_config.dt, substep=env_config.substep,
                   integrator=env_config.integrator,
                   sensing_radius=env_config.sensing_radius if phantom else None,
                   phantom_speed=env_config.speed_limit)

    # ------------------------------------------------------------------ helpers

    @staticmethod
    def _state(ego: np.ndarray, applied: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        e = np.ascontiguousarray(ego, dtype=np.float64).reshape(-1)
        u = (np.zeros(2) if applied is None
             else np.ascontiguousarray(applied, dtype=np.float64).reshape(-1))
        if e.shape != (6,) or u.shape != (2,) or not math.isfinite(e.sum() + u.sum()):
            require(e.shape == (6,) and bool(np.all(np.isfinite(e))), "ego",
                    "a finite state [v_l, v_c, omega, x, y, theta]", np.asarray(ego).tolist())
            require(u.shape == (2,) and bool(np.all(np.isfinite(u))), "applied",
                    "a finite actuator state [F_l, delta_f]", np.asarray(applied).tolist())
        return e, u

    @staticmethod
    def _mu(mu_hat: float) -> float:
        finite("mu_hat", mu_hat, 0.05, 2.0)
        return float(mu_hat)

    def _with_phantom(self, ego: np.ndarray, targets: TargetSet) -> TargetSet:
        if self.sensing_radius is None:
            return targets
        return targets.with_phantom(float(ego[3]), float(ego[4]), self.sensing_radius,
                                    self.phantom_speed)

    def _normalised(self, force: float, steer: float) -> np.ndarray:
        return np.clip(self.action_map.to_normalised(np.array([force, steer])), -1.0, 1.0)

    def _verdict(self, out: np.ndarray) -> Verdict:
        commands = out[OUT_STOP_FORCE:OUT_CLEAR_STEER + 1].reshape(2, 2)
        actions = np.clip(self.action_map.to_normalised(commands), -1.0, 1.0)
        return Verdict(
            stop_safe=bool(out[OUT_STOP_OK] > 0.5), clear_safe=bool(out[OUT_CLEAR_OK] > 0.5),
            stop_action=actions[0], clear_action=actions[1],
            stop_reason=REASON_NAMES[int(out[OUT_STOP_REASON])],
            clear_reason=REASON_NAMES[int(out[OUT_CLEAR_REASON])],
            stop_line_s=float(out[OUT_STOP_LINE_S]), stop_s_final=float(out[OUT_STOP_S_FINAL]),
            stop_time_s=float(out[OUT_STOP_TIME]),
            stop_clearance_m=float(out[OUT_STOP_CLEARANCE]),
            clear_time_s=float(out[OUT_CLEAR_TIME]),
            clear_clearance_m=float(out[OUT_CLEAR_CLEARANCE]),
            clear_rss_slack_m=float(out[OUT_CLEAR_RSS_SLACK]),
            stop_target=int(out[OUT_STOP_TARGET]), clear_target=int(out[OUT_CLEAR_TARGET]),
            step_clearance_m=float(out[OUT_STEP_CLEARANCE]))

    # ------------------------------------------------------------------ API

    def verify(self, ego: np.ndarray, applied: np.ndarray | None, targets: TargetSet,
               mu_hat: float = 1.0, t0: float = 0.0) -> Verdict:
        """Whether *stop* and *clear* keep the ego safe from ``ego`` (state [v_l, v_c, omega, x,
        y, theta]) with the actuators at ``applied`` ([F_l, delta_f] applied; None = zero),
        the targets' estimates of time 0 and the ego at time ``t0`` >= 0, on a road whose
        friction the ego estimates as ``mu_hat``; with each controller's action now."""
        e, u = self._state(ego, applied)
        mu = self._mu(mu_hat)
        finite("t0", t0, 0.0, 10.0)
        targets = self._with_phantom(e, targets)
        out = verify_kernel(e, u, targets.means, targets.covs, targets.headings, float(t0), mu,
                            self.params)
        return self._verdict(out)

    def check_action(self, ego: np.ndarray, applied: np.ndarray | None, action: np.ndarray,
                     targets: TargetSet, mu_hat: float = 1.0, n_chunks: int = 4
                     ) -> ActionCheck:
        """Simulate one control step (``dt``) of the normalised ``action`` under the world's
        dynamics (the env's car with mu = mu_hat and its actuator limits), check the step's
        footprint against the occupancy, then :meth:`verify` from the state reached (the
        targets' estimates advanced by ``dt``)."""
        e, u = self._state(ego, applied)
        mu = self._mu(mu_hat)
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        require(a.shape == (2,) and bool(np.all(np.isfinite(a))), "action",
                "a finite array of shape (2,)", np.asarray(action).tolist())
        command = self.action_map.to_physical(np.clip(a, -1.0, 1.0))
        targets = self._with_phantom(e, targets)
        vp = self._vp.copy()
        vp[P_MU] = mu
        x, u_next, out = step_and_verify(e, u, command, vp, self.substep, self._n_sub,
                                         self._method, int(n_chunks), targets.means,
                                         targets.covs, targets.headings, mu, self.params)
        verdict = self._verdict(out)
        return ActionCheck(safe=verdict.safe, state=x, applied=u_next, verdict=verdict)

    def trace(self, ego: np.ndarray, applied: np.ndarray | None, targets: TargetSet,
              mu_hat: float = 1.0, t0: float = 0.0) -> dict[str, np.ndarray]:
        """The two rollouts of :meth:`verify`, for tests and plots: ``{"stop": rows, "clear":
        rows}``, each row [t, s_lo, v_lo, s_hi, v_hi] (time after ``t0`` [s], the lower and
        upper models' route coordinate [m] and speed [m/s])."""
        e, u = self._state(ego, applied)
        targets = self._with_phantom(e, targets)
        _, stop, clear = trace_kernel(e, u, targets.means, targets.covs, targets.headings,
                                      float(t0), self._mu(mu_hat), self.params)
        return {"stop": stop[~np.isnan(stop[:, 0])], "clear": clear[~np.isnan(clear[:, 0])]}

    def stop_action(self, ego: np.ndarray, mu_hat: float = 1.0) -> np.ndarray:
        """The *stop* controller's normalised action at ``ego`` (execute it step by step)."""
        e, _ = self._state(ego, None)
        return self._normalised(*stop_command(e, self._mu(mu_hat), self.params))

    def clear_action(self, ego: np.ndarray, targets: TargetSet, mu_hat: float = 1.0,
                     t0: float = 0.0) -> np.ndarray:
        """The *clear* controller's normalised action at ``ego``."""
        e, _ = self._state(ego, None)
        targets = self._with_phantom(e, targets)
        return self._normalised(*clear_command(e, targets.means, targets.covs,
                                               targets.headings, float(t0),
                                               self._mu(mu_hat), self.params))

    def margins(self, ego: np.ndarray, s: float) -> tuple[float, float]:
        """(lateral [m], heading [rad]) margins the rollouts from ``ego`` assume for the car
        where it is at route coordinate ``s`` (the tracking error the tests measure)."""
        e, _ = self._state(ego, None)
        _, offset, e_psi, _, _ = ego_on_route(e)
        m_c, psi_m = tracking_margins(offset, e_psi, self.params)
        b = self.vehicle.b
        return curve_margins(m_c, psi_m, _max_kappa(s - b, s + b), self.params)

    def stop_line(self, ego: np.ndarray) -> float:
        """Route coordinate [m] of the stop line for the footprint margins at ``ego``."""
        e, _ = self._state(ego, None)
        _, offset, e_psi, _, _ = ego_on_route(e)
        m_c, psi_m = tracking_margins(offset, e_psi, self.params)
        return float(stop_line_s(m_c, psi_m, self.params))
