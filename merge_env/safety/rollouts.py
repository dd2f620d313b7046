"""The ego's two fail-safes, *stop* and *clear*, rolled out at its real capability and checked
against every target's occupancy (docs/safety-core.md).

Each fail-safe is a feedback controller (:func:`stop_command`, :func:`clear_command`). The
policies execute it at the env's control step; the rollout runs the same controller at the
same step on the world's own car: :func:`merge_env.dynamics.integrate_actuated_into`, with its
friction ellipse and actuator rate limits. The one margin is on the road: the car is rolled out
on friction (1 - ``mu_margin``) mu_hat, the worst that mu_hat's error allows. The controllers
keep ``headroom`` of that road's ellipse for tracking. Nothing else is pessimistic: no lower
model of the ego, no comfort cap in the turn, no RSS distance at the end.

* **stop** brakes along the route at the ellipse's remainder after the lateral acceleration,
  steering by pure pursuit. It is verified when the car stands still with its front short of
  road gamma's lane, clear of every target's lane band for good, and its footprint met no
  occupancy on the way.
* **clear** drives along the route at the allowed maximum: the speed limit, and in the turn
  sqrt(a_lat / |k|) at the ellipse's lateral share; it follows a target ahead so that it can
  stop behind that target's occupancy. It is verified when its footprints stay disjoint from
  every occupancy until the ego is fully in road gamma's lane, ahead of every follower's
  occupancy and no slower than that follower's upper mean speed (within ``speed_tol``; that
  edge capped at the speed limit, which no target's mean speed exceeds). The check is capped at
  ``horizon``: behind a slower leader the ego may never get ahead of a follower's widening
  occupancy; clear is then verified if nothing met over the whole horizon and, at its end, the
  ego is in the lane and no follower is closing on it (no slower than its upper speed): a
  follower faster than the ego's leader, which would drive through it, fails clear.

Footprints are checked every ``check_dt``: the car's rectangle at both ends of the interval,
lengthened by half the interval's travel and widened by half its yaw's sweep, against each
target's occupancy over the interval (merge_env.safety.occupancy). Units: SI, rad.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env.dynamics import P_MU, G, integrate_actuated_into
from merge_env.safety import occupancy as occ
from merge_env.safety.pursuit import pursuit_steer, rear_axle_s
from merge_env.safety.region import rectangle_separation
from merge_env.safety.route import (
    GRID_DS,
    GRID_KAPPA,
    GRID_N,
    LANE_LOW_EDGE,
    ego_on_route,
    front_edge_y,
    max_kappa,
)

# The rollouts' parameters as one named record (read by field, passed by reference), built by
# merge_env.safety.verifier.FailSafeVerifier from the env's config.
SP_DTYPE = np.dtype([
    ("k", np.float64),  # occupancy half-width in sigmas
    ("ego_l", np.float64), ("ego_w", np.float64),  # [m] ego half length, half width
    ("t_l", np.float64), ("t_w", np.float64),  # [m] target half length, half width
    ("mass", np.float64),  # [kg]
    ("b", np.float64),  # [m] centre of gravity to rear axle
    ("wheelbase", np.float64),  # [m]
    ("kus", np.float64),  # [rad s^2/m] understeer gradient
    ("force_min", np.float64), ("force_max", np.float64),  # [N]
    ("steer_max", np.float64),  # [rad]
    ("ld_min", np.float64), ("ld_gain", np.float64), ("ld_max", np.float64),  # pure pursuit
    ("speed_limit", np.float64),  # [m/s]
    ("speed_tol", np.float64),  # [m/s] "no slower than the follower" within this
    ("mu_margin", np.float64),  # the road may be this much worse than mu_hat
    ("headroom", np.float64),  # the controllers' share of that road's ellipse
    ("drive_share", np.float64),  # the driven (front) axle's share of the weight, b / L
    ("control_dt", np.float64),  # [s] the env's step: the command is held this long
    ("check_dt", np.float64),  # [s] footprint checks
    ("substep", np.float64),  # [s] integration step of the rollouts
    ("method", np.float64),  # integrator code (merge_env.dynamics.integrator_code)
    ("horizon", np.float64),  # [s] the check's cap
    ("sx2", np.float64), ("sy2", np.float64),  # [m^2/s^2] the targets' velocity noise
    ("klat", np.float64),  # [1/s] their lane keeping
    ("noise_dt", np.float64),  # [s] T of eq (20)
    ("behaviour", np.float64),  # occupancy class (occ.CLASSES)
    ("idm_a", np.float64), ("idm_b", np.float64),  # the world's IDM a_max, b_comf [m/s^2]
    ("idm_T", np.float64), ("idm_s0", np.float64),  # its headway [s] and jam gap [m]
    ("idm_delta", np.float64),  # its exponent
    ("b_max", np.float64),  # [m/s^2] the targets' braking cap
    ("free_gap", np.float64),  # [m] an IDM target with no leader this close keeps its speed
    ("radius", np.float64),  # [m] the sensing radius (inf: every target is sensed)
    ("s_in_lane", np.float64),  # [m] route s where the car is fully in road gamma's lane
    ("max_offset", np.float64),  # [m] the ego's |D| beyond which it is off the road
], align=True)

STOP, CLEAR = 0, 1
STILL = 0.05  # [m/s] the stop has ended: the car stands
FOLLOW_GAP = 1.0  # [m] clear keeps at least this behind a leader's occupancy when it stops

# Why a fail-safe is not verified.
REASON_OK = 0
REASON_OVERLAP = 1  # the footprint meets a target's occupancy within the horizon
REASON_STOP_LINE = 2  # the stop ends with the front in road gamma's lane
REASON_TRACKING = 3  # the car leaves the road
REASON_HORIZON = 4  # not settled within the horizon
REASON_BAND = 5  # the stopped ego reaches into a target's lane band
REASON_STEP = 6  # the proposed step itself meets an occupancy (check_action)
REASON_UNCHECKED = 7  # not rolled out: the other fail-safe was verified first
REASON_NAMES = {REASON_OK: "ok", REASON_OVERLAP: "overlap", REASON_STOP_LINE: "stop line",
                REASON_TRACKING: "off road", REASON_HORIZON: "horizon",
                REASON_BAND: "lane band", REASON_STEP: "step", REASON_UNCHECKED: "unchecked"}

# Output of verify_kernel.
(OUT_STOP_OK, OUT_STOP_REASON, OUT_STOP_TIME, OUT_STOP_CLEARANCE, OUT_STOP_TARGET,
 OUT_STOP_FRONT_Y, OUT_CLEAR_OK, OUT_CLEAR_REASON, OUT_CLEAR_TIME, OUT_CLEAR_CLEARANCE,
 OUT_CLEAR_TARGET, OUT_STEP_CLEARANCE, OUT_STOP_FORCE, OUT_STOP_STEER, OUT_CLEAR_FORCE,
 OUT_CLEAR_STEER) = range(16)
N_OUT = 16
TRACE_COLS = 9  # t, the ego's state (6), its route coordinate s and speed


# --------------------------------------------------------------------------- controllers


@nb.njit(cache=True)
def _budget(mu_hat: float, sp: np.void) -> float:
    """[m/s^2] the controllers' share of the worst road's friction ellipse."""
    return sp.headroom * (1.0 - sp.mu_margin) * mu_hat * G


@nb.njit(cache=True)
def route_steer(ego: np.ndarray, speed: float, sp: np.void) -> float:
    """[rad] both fail-safes' steering: the core's pure pursuit of the centre line."""
    s_rear = rear_axle_s(ego[3], ego[4], ego[5], sp.b)
    return pursuit_steer(ego[3], ego[4], ego[5], speed, s_rear, 0.0, sp.b, sp.wheelbase,
                         sp.kus, sp.ld_min, sp.ld_gain, sp.ld_max, sp.steer_max)


@nb.njit(cache=True)
def stop_command(ego: np.ndarray, mu_hat: float, sp: np.void) -> tuple[float, float]:
    """*stop*: (F_l [N], delta_f [rad]) commanded: braking at the ellipse's remainder after the
    route's lateral acceleration over the next step (all of it once the car stands)."""
    s, _, _, speed, _ = ego_on_route(ego)
    budget = _budget(mu_hat, sp)
    a_lat = speed * speed * max_kappa(s, s + max(speed * sp.control_dt, 0.5))
    a = math.sqrt(max(budget * budget - a_lat * a_lat, 0.0)) if speed >= STILL else budget
    return max(-0.5 * sp.mass * a, sp.force_min), route_steer(ego, speed, sp)


@nb.njit(cache=True)
def clear_envelope(mu_hat: float, sp: np.void) -> np.ndarray:
    """Clear's allowed maximum on the turn's grid: sqrt(a_lat / |k|) with a_lat the whole
    budget, at most the speed limit, and no higher than any cap further along (the turn's
    curvature falls from C1 to C2, so this is the cap itself)."""
    a_lat = _budget(mu_hat, sp)
    v = np.empty(GRID_N)
    nxt = sp.speed_limit
    for i in range(GRID_N - 1, -1, -1):
        kappa = GRID_KAPPA[i]
        cap = min(math.sqrt(a_lat / kappa), sp.speed_limit) if kappa > 0.0 else sp.speed_limit
        nxt = min(cap, nxt)
        v[i] = nxt
    return v


@nb.njit(cache=True)
def clear_speed_cap(s: float, envelope: np.ndarray, mu_hat: float, sp: np.void) -> float:
    """Clear's allowed maximum at route coordinate s: in the turn the envelope's; before it
    the speed from which braking at the whole budget on the straight reaches the turn's entry
    cap; after it the speed limit."""
    v_lim = sp.speed_limit
    if s >= geo.ARC_LENGTH:
        return v_lim
    if s <= 0.0:
        v0 = envelope[0]
        return min(math.sqrt(v0 * v0 + 2.0 * _budget(mu_hat, sp) * -s), v_lim)
    x = s / GRID_DS
    i = min(int(x), GRID_N - 2)
    f = x - i
    return (1.0 - f) * envelope[i] + f * envelope[i + 1]


@nb.njit(cache=True)
def _follow_speed(ego: np.ndarray, t: float, means: np.ndarray, covs: np.ndarray,
                  headings: np.ndarray, rear: np.ndarray, v_rear: np.ndarray,
                  budget: float, sp: np.void) -> float:
    """[m/s] the highest speed from which the ego, braking at ``budget``, stops behind the
    occupancy of every target ahead of it in road gamma's lane, that target braking at the
    world's cap b_max from its rear edge's speed (inf: no such target)."""
    best = math.inf
    front_x = ego[3] + sp.ego_l
    for j in range(means.shape[0]):
        l0, e0, _, var_l, _, _ = occ.lane_frame(means[j], covs[j], headings[j])
        if abs(e0) > 0.5 * geo.LANE_WIDTH + sp.t_w:
            continue
        rear_x = (l0 + occ.edge_at(rear, j, t, sp.noise_dt, False) - sp.t_l
                  - sp.k * occ.sigma_along(var_l, t, sp.sx2, sp.noise_dt))
        if rear_x <= ego[3]:
            continue  # beside or behind the ego: not a leader
        v_l = occ.edge_at(v_rear, j, t, sp.noise_dt, False)
        room = rear_x - front_x - FOLLOW_GAP + v_l * v_l / (2.0 * sp.b_max)
        best = min(best, math.sqrt(2.0 * budget * max(room, 0.0)))
    return best


@nb.njit(cache=True)
def clear_command(ego: np.ndarray, t: float, means: np.ndarray, covs: np.ndarray,
                  headings: np.ndarray, rear: np.ndarray, v_rear: np.ndarray,
                  envelope: np.ndarray, mu_hat: float, sp: np.void) -> tuple[float, float]:
    """*clear*: (F_l [N], delta_f [rad]) commanded at time ``t`` (the targets' clock): a
    deadbeat loop on the allowed maximum previewed two steps ahead and on the following speed,
    accelerating with the drive's force within the driven axle's share of the ellipse's
    remainder after the lateral acceleration."""
    s, _, _, speed, along = ego_on_route(ego)
    budget = _budget(mu_hat, sp)
    reach = s + along * 2.0 * sp.control_dt
    cap = min(clear_speed_cap(s, envelope, mu_hat, sp),
              clear_speed_cap(reach, envelope, mu_hat, sp))
    cap = min(cap, _follow_speed(ego, t, means, covs, headings, rear, v_rear, budget, sp))
    if along < cap:
        a_lat = along * along * max_kappa(s, reach)
        trac = sp.drive_share * math.sqrt(max(budget * budget - a_lat * a_lat, 0.0))
        a = min(trac, (cap - along) / sp.control_dt)
    else:
        a = -min((along - cap) / sp.control_dt, budget)
    force = min(max(0.5 * sp.mass * a, sp.force_min), sp.force_max)
    return force, route_steer(ego, speed, sp)


# --------------------------------------------------------------------------- checks


@nb.njit(cache=True)
def _occupancy(j: int, t_a: float, t_b: float, means: np.ndarray, covs: np.ndarray,
               headings: np.ndarray, rear: np.ndarray, front: np.ndarray, sp: np.void
               ) -> tuple[float, float, float, float]:
    return occ.occupancy_interval(
        means[j], covs[j], headings[j], occ.edge_at(rear, j, t_a, sp.noise_dt, False),
        occ.edge_at(front, j, t_b, sp.noise_dt, True), t_a, t_b, sp.k, sp.t_l, sp.t_w,
        sp.sx2, sp.sy2, sp.klat, sp.noise_dt)


@nb.njit(cache=True)
def swept_clearance(xa: np.ndarray, xb: np.ndarray, t_a: float, t_b: float, means: np.ndarray,
                    covs: np.ndarray, headings: np.ndarray, rear: np.ndarray,
                    front: np.ndarray, sp: np.void) -> tuple[float, int]:
    """Smallest separation [m] over the targets between the ego's footprint over an interval
    (the rectangles at both ends, lengthened by half the interval's travel and widened by half
    its yaw's sweep of the car's length) and their occupancy over [t_a, t_b] on the targets'
    clock; and the target that gives it (-1: none)."""
    dt = t_b - t_a
    grow_l = 0.5 * max(math.hypot(xa[0], xa[1]), math.hypot(xb[0], xb[1])) * dt
    grow_w = 0.5 * abs(xb[5] - xa[5]) * sp.ego_l
    ego_l, ego_w = sp.ego_l + grow_l, sp.ego_w + grow_w
    r_ego = math.hypot(ego_l, ego_w)
    best, arg = math.inf, -1
    for j in range(means.shape[0]):
        cx, cy, hl, hc = _occupancy(j, t_a, t_b, means, covs, headings, rear, front, sp)
        r_occ = math.hypot(hl, hc)
        for e in (xa, xb):
            bound = math.hypot(cx - e[3], cy - e[4]) - r_ego - r_occ
            sep = bound if bound > 0.0 else rectangle_separation(
                e[3], e[4], e[5], ego_l, ego_w, cx, cy, headings[j], hl, hc)
            if sep < best:
                best, arg = sep, j
    return best, arg


@nb.njit(cache=True)
def band_clearance(ego: np.ndarray, means: np.ndarray, covs: np.ndarray, headings: np.ndarray,
                   sp: np.void) -> tuple[float, int]:
    """Smallest clearance [m] across the lane between a standing ego's footprint and every
    target's lane band for all time (occ.lane_band), and the target that gives it."""
    best, arg = math.inf, -1
    for j in range(means.shape[0]):
        th = headings[j]
        c, s = math.cos(th), math.sin(th)
        centre, half = occ.lane_band(means[j], covs[j], th, sp.k, sp.t_w, sp.sy2, sp.klat,
                                     sp.noise_dt)
        rel = ego[5] - th
        ext = sp.ego_l * abs(math.sin(rel)) + sp.ego_w * abs(math.cos(rel))
        dc = -s * ego[3] + c * (ego[4] - geo.GAMMA_Y) - centre
        gap = abs(dc) - ext - half
        if gap < best:
            best, arg = gap, j
    return best, arg


@nb.njit(cache=True)
def _settled(ego: np.ndarray, s: float, along: float, t: float, means: np.ndarray,
             covs: np.ndarray, headings: np.ndarray, front: np.ndarray, v_front: np.ndarray,
             sp: np.void, behind: bool) -> bool:
    """Clear's end: fully in road gamma's lane and no slower than any follower's upper mean
    speed (capped at the speed limit: no target's mean speed exceeds it, assumption (a)); with
    ``behind``, also the rear ahead of every follower's occupancy."""
    if s < sp.s_in_lane:
        return False
    rear_x = ego[3] - sp.ego_l
    for j in range(means.shape[0]):
        l0, _, _, var_l, _, _ = occ.lane_frame(means[j], covs[j], headings[j])
        head = l0 + occ.edge_at(front, j, t, sp.noise_dt, True)
        if head > ego[3]:
            continue  # its mean's front edge is ahead of the ego: a leader, checked by overlap
        reach = head + sp.t_l + sp.k * occ.sigma_along(var_l, t, sp.sx2, sp.noise_dt)
        if behind and reach >= rear_x:
            return False
        v_up = min(occ.edge_at(v_front, j, t, sp.noise_dt, True), sp.speed_limit)
        if along < v_up - sp.speed_tol:
            return False
    return True


# --------------------------------------------------------------------------- rollouts


@nb.njit(cache=True)
def rollout(mode: int, ego0: np.ndarray, u0: np.ndarray, t0: float, mu_hat: float,
            means: np.ndarray, covs: np.ndarray, headings: np.ndarray, rear: np.ndarray,
            front: np.ndarray, v_rear: np.ndarray, v_front: np.ndarray, envelope: np.ndarray,
            sp: np.void, vp: np.ndarray, trace: np.ndarray
            ) -> tuple[int, float, float, int, float]:
    """One fail-safe (``mode`` STOP or CLEAR) from ``ego0`` with the actuators at ``u0``, the
    ego at time ``t0`` on the targets' clock: (reason, duration [s], smallest clearance [m],
    the target that gives it, the final front edge's y [m]). ``trace`` (K, TRACE_COLS), if it
    has rows, records every check sample."""
    p = vp.copy()
    p[P_MU] = (1.0 - sp.mu_margin) * mu_hat
    n_check = int(round(sp.horizon / sp.check_dt))
    per_ctrl = max(int(round(sp.control_dt / sp.check_dt)), 1)
    n_sub = max(int(round(sp.check_dt / sp.substep)), 1)
    h = sp.check_dt / n_sub
    method = int(sp.method)
    x, u = ego0.copy(), u0.copy()
    x_prev = np.empty(6)
    work = np.empty((5, 6))
    command = np.zeros(2)
    best, arg, reason = math.inf, -1, REASON_HORIZON
    t = 0.0
    tracing = trace.shape[0] > 0
    for i in range(n_check + 1):
        s, offset, _, speed, along = ego_on_route(x)
        if tracing and i < trace.shape[0]:
            trace[i, 0] = t
            trace[i, 1:7] = x
            trace[i, 7], trace[i, 8] = s, speed
        if abs(offset) > sp.max_offset:
            reason = REASON_TRACKING
            break
        if mode == STOP and speed < STILL:
            band, jb = band_clearance(x, means, covs, headings, sp)
            if front_edge_y(x[4], x[5], sp.ego_l, sp.ego_w) > LANE_LOW_EDGE:
                reason = REASON_STOP_LINE
            elif band <= 0.0:
                reason, arg = REASON_BAND, jb
            else:
                reason = REASON_OK
            best = min(best, band)
            break
        if mode == CLEAR and i > 0 and _settled(x, s, along, t0 + t, means, covs, headings,
                                                front, v_front, sp, True):
            reason = REASON_OK
            break
        if i == n_check:
            # The capped horizon: nothing met, in the lane, and no follower closing on it.
            if mode == CLEAR and _settled(x, s, along, t0 + t, means, covs, headings, front,
                                          v_front, sp, False):
                reason = REASON_OK
            break
        if i % per_ctrl == 0:
            if mode == STOP:
                command[0], command[1] = stop_command(x, mu_hat, sp)
            else:
                command[0], command[1] = clear_command(x, t0 + t, means, covs, headings,
                                                       rear, v_rear, envelope, mu_hat, sp)
        x_prev[:] = x
        integrate_actuated_into(x, u, command, p, h, n_sub, method, work)
        sep, j = swept_clearance(x_prev, x, t0 + t, t0 + t + sp.check_dt, means, covs,
                                 headings, rear, front, sp)
        if sep < best:
            best, arg = sep, j
        t += sp.check_dt
        if best <= 0.0:
            reason = REASON_OVERLAP
            break
    return reason, t, best, arg, front_edge_y(x[4], x[5], sp.ego_l, sp.ego_w)


@nb.njit(cache=True)
def sensed_to(ego: np.ndarray, sp: np.void) -> float:
    """[m] road gamma's lane coordinate where the lane leaves the sensing radius downstream of
    the ego (inf: no radius; -inf: the lane is out of range)."""
    if not math.isfinite(sp.radius):
        return math.inf
    dy = geo.GAMMA_Y - ego[4]
    if abs(dy) >= sp.radius:
        return -math.inf
    return ego[3] + math.sqrt(sp.radius * sp.radius - dy * dy)


@nb.njit(cache=True)
def tables(ego: np.ndarray, means: np.ndarray, covs: np.ndarray, headings: np.ndarray,
           t_end: float, sp: np.void) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every target's band edges (occ.band_tables) on the noise step up to ``t_end``, as seen
    from ``ego``."""
    n_steps = int(math.ceil(t_end / sp.noise_dt)) + 1
    idm = np.array([sp.idm_a, sp.idm_b, sp.idm_T, sp.idm_s0, sp.idm_delta])
    return occ.band_tables(means, covs, headings, int(sp.behaviour), sp.k, idm, 2.0 * sp.t_l,
                           sp.sx2, sp.speed_limit, sp.b_max, sp.free_gap, sensed_to(ego, sp),
                           sp.noise_dt, n_steps)


@nb.njit(cache=True)
def verify_kernel(ego: np.ndarray, applied: np.ndarray, means: np.ndarray, covs: np.ndarray,
                  headings: np.ndarray, t0: float, mu_hat: float, need_both: bool, sp: np.void,
                  vp: np.ndarray, stop_trace: np.ndarray, clear_trace: np.ndarray
                  ) -> np.ndarray:
    """Both fail-safes from ``ego`` (actuators at ``applied`` = [F_l, delta_f]) with the
    targets' estimates of time 0 and the ego at ``t0``, indexed by ``OUT_*``. Without
    ``need_both``, *clear* is not rolled out once *stop* is verified."""
    out = np.full(N_OUT, np.nan)
    rear, front, v_rear, v_front = tables(ego, means, covs, headings, t0 + sp.horizon, sp)
    envelope = clear_envelope(mu_hat, sp)
    r, t, c, j, y = rollout(STOP, ego, applied, t0, mu_hat, means, covs, headings, rear, front,
                            v_rear, v_front, envelope, sp, vp, stop_trace)
    out[OUT_STOP_OK] = 1.0 if r == REASON_OK else 0.0
    out[OUT_STOP_REASON], out[OUT_STOP_TIME], out[OUT_STOP_CLEARANCE] = r, t, c
    out[OUT_STOP_TARGET], out[OUT_STOP_FRONT_Y] = j, y
    if need_both or r != REASON_OK:
        r, t, c, j, _ = rollout(CLEAR, ego, applied, t0, mu_hat, means, covs, headings, rear,
                                front, v_rear, v_front, envelope, sp, vp, clear_trace)
    else:
        r, t, c, j = REASON_UNCHECKED, 0.0, math.inf, -1
    out[OUT_CLEAR_OK] = 1.0 if r == REASON_OK else 0.0
    out[OUT_CLEAR_REASON], out[OUT_CLEAR_TIME], out[OUT_CLEAR_CLEARANCE] = r, t, c
    out[OUT_CLEAR_TARGET] = j
    out[OUT_STEP_CLEARANCE] = math.inf
    out[OUT_STOP_FORCE], out[OUT_STOP_STEER] = stop_command(ego, mu_hat, sp)
    out[OUT_CLEAR_FORCE], out[OUT_CLEAR_STEER] = clear_command(
        ego, t0, means, covs, headings, rear, v_rear, envelope, mu_hat, sp)
    return out


@nb.njit(cache=True)
def step_and_verify(ego: np.ndarray, applied: np.ndarray, command: np.ndarray, vp: np.ndarray,
                    substep: float, n_sub: int, method: int, n_chunks: int, means: np.ndarray,
                    covs: np.ndarray, headings: np.ndarray, mu_hat: float, need_both: bool,
                    sp: np.void) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One control step of ``command`` under the world's dynamics (``vp``: the env's car with
    mu = mu_hat, ``n_sub`` substeps of ``substep``), its footprint checked against the
    occupancy over ``n_chunks`` parts of the step, then :func:`verify_kernel` from the state
    reached. Returns (state, applied, out)."""
    x, u = ego.copy(), applied.copy()
    x_prev = np.empty(6)
    work = np.empty((5, 6))
    per = n_sub // n_chunks
    t = 0.0
    step_dt = n_sub * substep
    rear, front, _, _ = tables(ego, means, covs, headings, step_dt, sp)
    best = math.inf
    for c in range(n_chunks):
        n = per if c < n_chunks - 1 else n_sub - per * (n_chunks - 1)
        x_prev[:] = x
        integrate_actuated_into(x, u, command, vp, substep, n, method, work)
        sep, _ = swept_clearance(x_prev, x, t, t + n * substep, means, covs, headings, rear,
                                 front, sp)
        best = min(best, sep)
        t += n * substep
    no_trace = np.empty((0, TRACE_COLS))
    out = verify_kernel(x, u, means, covs, headings, t, mu_hat, need_both, sp, vp, no_trace,
                        no_trace)
    out[OUT_STEP_CLEARANCE] = best
    if best <= 0.0:
        out[OUT_STOP_OK], out[OUT_CLEAR_OK] = 0.0, 0.0
        out[OUT_STOP_REASON], out[OUT_CLEAR_REASON] = REASON_STEP, REASON_STEP
    return x, u, out
