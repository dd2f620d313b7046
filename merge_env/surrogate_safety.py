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


# --------------------------------------------------------------------------- collision fault

# nuPlan's collision classes (nuplan/planning/metrics/utils/collision_utils.py, CollisionType),
# decided in this order by no_ego_at_fault_collisions._get_collision_type.
STOPPED_EGO, STOPPED_TRACK, ACTIVE_FRONT, ACTIVE_REAR, ACTIVE_LATERAL = range(5)
COLLISION_TYPE_NAMES = ("stopped_ego", "stopped_track", "active_front", "active_rear",
                        "active_lateral")
COLLISION_STOPPED_MPS = 5e-2  # [m/s] _get_collision_type / is_track_stopped: "stopped" below
# The lanes of the ego's route, nuPlan's lane / lane-connector objects: road zeta's lane up to
# the intersection entrance C1, the turn's connector (the band around the arc) and road gamma's
# lane; each leads into the next (outgoing edge), nothing else is connected.
LANE_ZETA, LANE_TURN, LANE_GAMMA = 1, 2, 4


@nb.njit(cache=True)
def ego_corners(e: np.ndarray, half_l: float, half_w: float) -> np.ndarray:
    """Footprint corners (4, 2) in nuPlan's order: front left, rear left, rear right, front
    right (OrientedBox.all_corners)."""
    c, s = math.cos(e[5]), math.sin(e[5])
    signs = ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0))
    out = np.empty((4, 2))
    for k in range(4):
        sl, sw = signs[k]
        out[k, 0] = e[3] + sl * half_l * c - sw * half_w * s
        out[k, 1] = e[4] + sl * half_l * s + sw * half_w * c
    return out


@nb.njit(cache=True)
def lanes_at(x: float, y: float) -> int:
    """Bit set of the route's lanes (LANE_*) that contain the point: within half a lane width
    (1.5 m, no shoulder: nuPlan's lane polygons) of road zeta's centre line up to C1, of the
    turn's arc, or of road gamma's centre line."""
    half = 0.5 * geo.LANE_WIDTH
    lanes = 0
    if abs(x - geo.C1[0]) <= half and y <= geo.C1[1]:
        lanes |= LANE_ZETA
    if abs(y - geo.GAMMA_Y) <= half:
        lanes |= LANE_GAMMA
    px, py = geo.arc_point(geo.arc_closest_t(x, y))
    if math.hypot(x - px, y - py) <= half:
        lanes |= LANE_TURN
    return lanes


@nb.njit(cache=True)
def _with_outgoing(lanes: int) -> int:
    return lanes | ((lanes << 1) & 7)  # zeta -> turn -> gamma


@nb.njit(cache=True)
def _with_incoming(lanes: int) -> int:
    return lanes | (lanes >> 1)


@nb.njit(cache=True)
def in_common_or_connected_lanes(corners: np.ndarray) -> bool:
    """nuPlan's "ego in common or connected route objects" (route_extractor.py,
    extract_common_or_connecting_route_objs) on this map: every corner is in a lane, and either
    one lane holds all four, or the rear corners share a lane or one's lane leads into the
    other's and each front corner's lane is, or is led into by, a lane of the opposite rear
    corner's (lane, or the lane it leads into). False: the ego straddles lanes or has a corner
    outside every lane (nuPlan's "multiple lanes or non-drivable area")."""
    fl, rl = lanes_at(corners[0, 0], corners[0, 1]), lanes_at(corners[1, 0], corners[1, 1])
    rr, fr = lanes_at(corners[2, 0], corners[2, 1]), lanes_at(corners[3, 0], corners[3, 1])
    if fl == 0 or rl == 0 or rr == 0 or fr == 0:
        return False
    if fl & rl & rr & fr:
        return True
    rr_out, rl_out = _with_outgoing(rr), _with_outgoing(rl)
    if not ((rl & rr_out) | (rr & rl_out)):
        return False
    return bool((_with_incoming(fl) & rr_out) & (_with_incoming(fr) & rl_out))


@nb.njit(cache=True)
def _segment_hits_box(ax: float, ay: float, bx: float, by: float, cx: float, cy: float,
                      heading: float, half_l: float, half_w: float) -> bool:
    """Whether segment a-b meets the closed rectangle (centre, heading, half sizes):
    Liang-Barsky clipping in the rectangle's frame."""
    c, s = math.cos(heading), math.sin(heading)
    u0, v0 = c * (ax - cx) + s * (ay - cy), -s * (ax - cx) + c * (ay - cy)
    u1, v1 = c * (bx - cx) + s * (by - cy), -s * (bx - cx) + c * (by - cy)
    lo, hi = 0.0, 1.0
    for axis in range(2):
        p0, d, lim = (u0, u1 - u0, half_l) if axis == 0 else (v0, v1 - v0, half_w)
        if abs(d) < 1e-12:
            if abs(p0) > lim:
                return False
            continue
        t0, t1 = (-lim - p0) / d, (lim - p0) / d
        if t0 > t1:
            t0, t1 = t1, t0
        lo, hi = max(lo, t0), min(hi, t1)
        if lo > hi:
            return False
    return True


@nb.njit(cache=True)
def collision_type(e: np.ndarray, target: np.ndarray, ego_l: float, ego_w: float,
                   rear_axle: float, t_l: float, t_w: float) -> int:
    """nuPlan's class of a contact between the ego (state row) and a target (T_* row), in
    _get_collision_type's order: the ego stopped (speed <= 0.05 m/s); the target stopped (its
    mean speed, the measure every other one uses, <= 0.05 m/s); the target's centre behind the
    ego's rear axle (more than 150 deg from its heading, is_agent_behind): rear; the ego's front
    edge (front-left to front-right corner) meets the target's footprint: front; else lateral.
    """
    if math.hypot(e[0], e[1]) <= COLLISION_STOPPED_MPS:
        return STOPPED_EGO
    if target[T_VMEAN] <= COLLISION_STOPPED_MPS:
        return STOPPED_TRACK
    c, s = math.cos(e[5]), math.sin(e[5])
    dx, dy = target[T_X] - (e[3] - rear_axle * c), target[T_Y] - (e[4] - rear_axle * s)
    dist = math.hypot(dx, dy)
    if dist > 1e-9 and (c * dx + s * dy) / dist < math.cos(math.radians(BEHIND_DEG)):
        return ACTIVE_REAR
    k = ego_corners(e, ego_l, ego_w)
    if _segment_hits_box(k[0, 0], k[0, 1], k[3, 0], k[3, 1], target[T_X], target[T_Y],
                         target[T_HEADING], t_l, t_w):
        return ACTIVE_FRONT
    return ACTIVE_LATERAL


@nb.njit(cache=True)
def is_at_fault(kind: int, ego_in_lanes: bool) -> bool:
    """no_ego_at_fault_collisions.classify_at_fault_collisions: front and stopped-target
    contacts are the ego's fault, a lateral one only while it straddles lanes or is outside
    them; being rear-ended and being hit while stopped are not."""
    if kind == ACTIVE_FRONT or kind == STOPPED_TRACK:
        return True
    return kind == ACTIVE_LATERAL and not ego_in_lanes


def classify_contacts(ego: np.ndarray, targets: np.ndarray, ego_l: float, ego_w: float,
                      rear_axle: float, t_l: float, t_w: float) -> list[tuple[int, int, bool]]:
    """``(target index, collision type, at fault)`` for every target whose footprint overlaps
    the ego's at this sample (state row ``ego``, targets (n, 7)): what the env reports as
    ``collision`` (safety.rectangles_overlap), classified by nuPlan's rules."""
    in_lanes = in_common_or_connected_lanes(ego_corners(ego, ego_l, ego_w))
    out = []
    for j in range(targets.shape[0]):
        t = targets[j]
        if safety.rectangles_overlap(ego[3], ego[4], ego[5], ego_l, ego_w, t[T_X], t[T_Y],
                                     t[T_HEADING], t_l, t_w):
            kind = collision_type(ego, t, ego_l, ego_w, rear_axle, t_l, t_w)
            out.append((j, int(kind), bool(is_at_fault(kind, in_lanes))))
    return out
