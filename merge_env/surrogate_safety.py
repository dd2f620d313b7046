"""Surrogate safety measures of a recorded episode: TTC, PET, DRAC and RSS (docs/metrics.md).

Pure functions of a trajectory: per-sample arrays of the ego state ``ego`` (N, 6), the target
states ``targets`` (N, n, 7, columns ``merge_env.traffic.T_*``) and the times ``time`` (N,).
Targets move at their mean speed ``T_VMEAN`` along their heading for every measure: the tracker's
estimate, not the per-step noise draw (docs/traffic-noise.md).

Longitudinal measures (PET, DRAC, RSS) pair the ego with targets on road gamma once the ego
*occupies the lane*, by the criterion the targets' IDM uses to react to the ego (env.py):
x > -lane_width and |y - 7| < lane_width. Gaps are bumper to bumper along +x, the ego's extent
along x being that of its rotated footprint.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env import safety
from merge_env.traffic import T_HEADING, T_VMEAN, T_X, T_Y

DRAC_CONFLICT_MPS2 = 3.35  # [m/s^2] Archer (2005): DRAC above this is a traffic conflict

# RSS (Shalev-Shwartz et al. 2017), the ad-rss-lib's initial values for the accelerations
# (doc/ad_rss/Appendix-ParameterDiscussion.md); the response time is the env's reaction time.
RSS_A_ACCEL = 3.5  # [m/s^2] a_accel,max during the response time
RSS_B_MIN = 4.0  # [m/s^2] b_min: the rear car's braking it can be relied on to apply
RSS_B_MAX = 8.0  # [m/s^2] b_max: the front car's hardest braking

# nuPlan's TTC term (time_to_collision_within_bound): tracks ahead of the ego, or not behind
# it while the ego is in the intersection; agents within these angles of the ego's heading.
AHEAD_DEG = 30.0
BEHIND_DEG = 150.0
STOPPED_SPEED = 5e-3  # [m/s] below this the ego counts as stopped (no TTC)


ego_in_lane = geo.in_gamma_lane  # the ego occupies road gamma's lane (one owner: geometry)


@nb.njit(cache=True)
def ego_x_extent(theta: float, half_length: float, half_width: float) -> float:
    """Half extent [m] of the ego's rotated footprint along +x."""
    return half_length * abs(math.cos(theta)) + half_width * abs(math.sin(theta))


@nb.njit(cache=True)
def ego_x_velocity(ego: np.ndarray) -> float:
    return ego[0] * math.cos(ego[5]) - ego[1] * math.sin(ego[5])


@nb.njit(cache=True)
def ttc_series(ego: np.ndarray, targets: np.ndarray, ego_l: float, ego_w: float, t_l: float,
               t_w: float, horizon: float, relevant_only: bool, regions: np.ndarray
               ) -> np.ndarray:
    """Per sample, the smallest constant-velocity time to collision [s] over the targets
    (``safety.time_to_collision``, the env's ``info["ttc"]``); inf if none within ``horizon``.

    ``relevant_only`` applies nuPlan's selection: the ego moving (speed > 5 mm/s), and only
    targets ahead (within 30 deg of its heading) or, in the turn (region 2, nuPlan's
    intersection), not behind (beyond 150 deg)."""
    n_s, n_t = targets.shape[0], targets.shape[1]
    out = np.full(n_s, np.inf)
    cos_ahead = math.cos(math.radians(AHEAD_DEG))
    cos_behind = math.cos(math.radians(BEHIND_DEG))
    for k in range(n_s):
        e = ego[k]
        if relevant_only and math.hypot(e[0], e[1]) <= STOPPED_SPEED:
            continue
        ch, sh = math.cos(e[5]), math.sin(e[5])
        best = np.inf
        for j in range(n_t):
            tx, ty, th, v = (targets[k, j, T_X], targets[k, j, T_Y], targets[k, j, T_HEADING],
                             targets[k, j, T_VMEAN])
            if relevant_only:
                dx, dy = tx - e[3], ty - e[4]
                dist = math.hypot(dx, dy)
                c = (ch * dx + sh * dy) / dist if dist > 1e-9 else 1.0
                ahead = c > cos_ahead
                not_behind = c >= cos_behind
                if not (ahead or (regions[k] == geo.REGION_TURN and not_behind)):
                    continue
            t = safety.time_to_collision(e, tx, ty, th, v * math.cos(th), v * math.sin(th),
                                         ego_l, ego_w, t_l, t_w, horizon)
            best = min(best, t)
        out[k] = best
    return out


@nb.njit(cache=True)
def lane_neighbours(ego: np.ndarray, targets: np.ndarray, ego_l: float, ego_w: float,
                    t_l: float) -> np.ndarray:
    """Per sample: [in_lane, ego v_x, leader gap, leader speed, follower gap, follower speed].

    The leader is the nearest target ahead (larger x), the follower the nearest behind; gaps
    are bumper to bumper [m]; NaN where there is none or the ego is not in the lane."""
    n_s, n_t = targets.shape[0], targets.shape[1]
    out = np.full((n_s, 6), np.nan)
    for k in range(n_s):
        e = ego[k]
        inside = ego_in_lane(e[3], e[4])
        out[k, 0] = 1.0 if inside else 0.0
        out[k, 1] = ego_x_velocity(e)
        if not inside:
            continue
        reach = ego_x_extent(e[5], ego_l, ego_w) + t_l
        lead, fol = np.inf, np.inf
        for j in range(n_t):
            dx = targets[k, j, T_X] - e[3]
            v = targets[k, j, T_VMEAN] * math.cos(targets[k, j, T_HEADING])
            if dx > 0.0:
                if dx - reach < lead:
                    lead = dx - reach
                    out[k, 2], out[k, 3] = lead, v
            elif -dx - reach < fol:
                fol = -dx - reach
                out[k, 4], out[k, 5] = fol, v
    return out


@nb.njit(cache=True)
def pair_ttc(gap: float, v_follower: float, v_leader: float) -> float:
    """Same-lane TTC [s] = s / (v_f - v_l) while closing (v_f > v_l), else inf."""
    closing = v_follower - v_leader
    return gap / closing if closing > 0.0 and gap >= 0.0 else math.inf


@nb.njit(cache=True)
def drac(gap: float, v_follower: float, v_leader: float) -> float:
    """Deceleration rate to avoid a crash [m/s^2] = (v_f - v_l)^2 / (2 s) while closing, else
    0 (Archer 2005)."""
    closing = v_follower - v_leader
    return closing * closing / (2.0 * gap) if closing > 0.0 and gap > 0.0 else 0.0


@nb.njit(cache=True)
def rss_min_distance(v_rear: float, v_front: float, rho: float, a_accel: float = RSS_A_ACCEL,
                     b_min: float = RSS_B_MIN, b_max: float = RSS_B_MAX) -> float:
    """RSS safe longitudinal distance [m] (Shalev-Shwartz et al. 2017, Def. 1), clipped at 0:
    v_r rho + a rho^2 / 2 + (v_r + rho a)^2 / (2 b_min) - v_f^2 / (2 b_max)."""
    v_r, v_f = max(v_rear, 0.0), max(v_front, 0.0)
    d = (v_r * rho + 0.5 * a_accel * rho * rho + (v_r + rho * a_accel) ** 2 / (2.0 * b_min)
         - v_f * v_f / (2.0 * b_max))
    return max(d, 0.0)


@nb.njit(cache=True)
def max_drac(neighbours: np.ndarray) -> float:
    """Largest DRAC [m/s^2] a follower needs to avoid the ego (0 if none ever closes)."""
    best = 0.0
    for k in range(neighbours.shape[0]):
        if neighbours[k, 0] > 0.5 and not math.isnan(neighbours[k, 4]):
            best = max(best, drac(neighbours[k, 4], neighbours[k, 5], neighbours[k, 1]))
    return best


@nb.njit(cache=True)
def rss_violation_time(neighbours: np.ndarray, dt: float, rho: float) -> float:
    """Time [s] during which the ego, in the lane, is closer to its leader (ego rear) or its
    follower (ego front) than the RSS safe distance."""
    steps = 0
    for k in range(neighbours.shape[0]):
        if neighbours[k, 0] < 0.5:
            continue
        v_e = neighbours[k, 1]
        lead_gap, lead_v = neighbours[k, 2], neighbours[k, 3]
        fol_gap, fol_v = neighbours[k, 4], neighbours[k, 5]
        bad = (not math.isnan(lead_gap) and lead_gap < rss_min_distance(v_e, lead_v, rho)) or (
            not math.isnan(fol_gap) and fol_gap < rss_min_distance(fol_v, v_e, rho))
        if bad:
            steps += 1
    return steps * dt


def _crossing_time(time: np.ndarray, x: np.ndarray, level: float, speed_first: float,
                   speed_last: float) -> float:
    """First time x(t) >= level, linearly interpolated between samples; extrapolated at the
    given speeds before the first or after the last sample (inf if that speed is ~0)."""
    idx = np.flatnonzero(x >= level)
    if idx.size == 0:
        return time[-1] + (level - x[-1]) / speed_last if speed_last > 0.1 else math.inf
    k = int(idx[0])
    if k == 0:
        return time[0] - (x[0] - level) / speed_first if speed_first > 0.1 else -math.inf
    frac = (level - x[k - 1]) / (x[k] - x[k - 1])
    return float(time[k - 1] + frac * (time[k] - time[k - 1]))


def post_encroachment_time(time: np.ndarray, ego: np.ndarray, targets: np.ndarray,
                           ego_l: float, t_l: float) -> float | None:
    """PET [s] at the merge (Allen et al. 1978): the conflict area is the stretch of road gamma
    the ego takes when it joins it, [x_m - l_e, x_m + l_e] around its centre x_m at the first
    sample in the lane (time t_m, when it enters the area). For each target, PET is the time
    from the first of the two leaving the area (a target's rear passing x_m + l_e; the ego's
    rear passing x_m + l_e) to the other entering it (the ego at t_m; a target's front reaching
    x_m - l_e), 0 if both are in it at once. Returns the smallest over the targets, ``None``
    if the ego never joins road gamma or there are no targets. Crossings outside the record are
    extrapolated at constant speed."""
    if targets.shape[1] == 0:
        return None
    inside = np.flatnonzero(geo.in_gamma_lane_mask(np.ascontiguousarray(ego[:, 3]),
                                                   np.ascontiguousarray(ego[:, 4])))
    if inside.size == 0:
        return None
    k_m = int(inside[0])
    t_m, x_m = float(time[k_m]), float(ego[k_m, 3])
    lo, hi = x_m - ego_l, x_m + ego_l
    ex = ego[k_m:, 3]
    t_ego_out = _crossing_time(time[k_m:], ex, hi + ego_l, 0.0,
                               float(ego_x_velocity(ego[-1])))
    best = math.inf
    for j in range(targets.shape[1]):
        xj = targets[:, j, T_X]
        vj0, vj1 = float(targets[0, j, T_VMEAN]), float(targets[-1, j, T_VMEAN])
        t_out = _crossing_time(time, xj, hi + t_l, vj0, vj1)
        t_in = _crossing_time(time, xj, lo - t_l, vj0, vj1)
        if t_out <= t_m:
            pet = t_m - t_out
        elif t_in >= t_ego_out:
            pet = t_in - t_ego_out
        else:
            pet = 0.0
        best = min(best, pet)
    return float(best) if math.isfinite(best) else None
