"""Where a sensed target can be: its occupancy over an interval of the future, for each
behaviour class of the world's traffic (docs/safety-core.md, "The occupancy").

A target is given by its estimate ``m = [x, y, v_x, v_y]`` (world frame), the estimate's 4x4
covariance ``P`` and its lane heading. In the target's lane frame (along l, across c):

* **along the lane** its mean travels between two edges that start from the estimated speed
  v_l -+ k sigma_v (the track's own speed uncertainty):
  - the *non-yielding* class (the paper's behaviour: a constant mean speed) keeps each edge's
    speed;
  - the *IDM* class changes its own speed, for a reason the observation can show: a leader.
    - *behind a sensed leader* (ahead in its lane within ``free_gap``): both edges follow the
      world's IDM kernel (merge_env.traffic) bounded by the leader's own edges. The IDM grows
      with the gap and the leader's speed, and a mean speed never exceeds its desired v0 (at
      most ``v0_max``, the speed limit; assumption (a)); so the front edge takes the largest
      gap the two occupancies leave, the leader's upper speed and v0 = max(v0_max, its
      speed), the rear edge the smallest gap, the leader's lower speed and a free term of 0.
      Leaders are integrated first;
    - *free* (no target ahead within ``free_gap``, and that stretch of lane inside the sensing
      radius): it drives at its desired speed and within the horizon no leader comes close
      enough to slow it, so its edges keep their speeds, as the non-yielding class's do;
    - *its lane ahead unseen*: the simple bound, the free-road IDM up to max(v0_max, its
      speed) in front, braking at the world's cap b_max behind.
    :func:`band_tables` integrates the edges on the noise step T, as the world advances a
    target (speed first, then position); the calibration (merge_env.safety.calibration)
    checks the whole class against the world;
* **across the lane** its mean returns to the lane's centre line as the world pulls it,
  e(t) = e_0 (1 - k_lat T)^(t / T);
* both grow by k sigma: along, sqrt(P_ll + sigma_x^2 T t) (eq 20); across, the lane-keeping
  recursion P_{i+1} = (1 - k_lat T)^2 P_i + sigma_y^2 T^2 from the estimate's P_cc (k_lat = 0
  gives eq 20 exactly).

The occupancy over [t_a, t_b] is the target's footprint over the rear edge at t_a, the front
edge at t_b and the lateral means of both ends, grown by k sigma at the interval's wider end.
k is calibrated path-wise against the world (merge_env.safety.calibration).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env.traffic import idm_acceleration as _idm

NOISE_STEP = 0.1  # [s] T of eq (20): the hold time of the simulated velocity noise
CLASS_NON_YIELDING = 0  # the paper's behaviour: constant mean speed, nobody yields
CLASS_IDM = 1  # the world's IDM traffic
CLASSES = {"paper": CLASS_NON_YIELDING, "idm": CLASS_IDM}


@nb.njit(cache=True)
def lateral_process_variance(t: float, sigma_y2: float, k_lat: float, noise_dt: float) -> float:
    """Across-lane position variance [m^2] that the velocity noise adds after ``t`` [s]: eq (20)
    with the lane-keeping pull (the module docstring); bounded by its stationary value."""
    if t <= 0.0:
        return 0.0
    n = t / noise_dt
    step = sigma_y2 * noise_dt * noise_dt
    r = 1.0 - k_lat * noise_dt
    if k_lat <= 0.0 or r >= 1.0:
        return step * n
    r2 = r * r
    return step * (1.0 - r2 ** n) / (1.0 - r2)


@nb.njit(cache=True)
def stationary_lateral_variance(sigma_y2: float, k_lat: float, noise_dt: float) -> float:
    """The limit of :func:`lateral_process_variance` as t -> inf (inf without lane keeping)."""
    r = 1.0 - k_lat * noise_dt
    if k_lat <= 0.0 or r >= 1.0:
        return math.inf
    return sigma_y2 * noise_dt * noise_dt / (1.0 - r * r)


@nb.njit(cache=True)
def lane_frame(mean: np.ndarray, cov: np.ndarray, heading: float
               ) -> tuple[float, float, float, float, float, float]:
    """(l_0, e_0, v_l, var_l, var_c, var_v): the estimate in the lane frame, the lane's centre
    line through (0, GAMMA_Y) along ``heading``: position along it, offset from it, speed along
    it, and the variances of the position along, across and of the speed along."""
    c, s = math.cos(heading), math.sin(heading)
    dy = mean[1] - geo.GAMMA_Y
    l0 = c * mean[0] + s * dy
    e0 = -s * mean[0] + c * dy
    v_l = c * mean[2] + s * mean[3]
    var_l = c * c * cov[0, 0] + 2.0 * c * s * cov[0, 1] + s * s * cov[1, 1]
    var_c = s * s * cov[0, 0] - 2.0 * c * s * cov[0, 1] + c * c * cov[1, 1]
    var_v = c * c * cov[2, 2] + 2.0 * c * s * cov[2, 3] + s * s * cov[3, 3]
    return l0, e0, v_l, max(var_l, 0.0), max(var_c, 0.0), max(var_v, 0.0)


@nb.njit(cache=True)
def _leaders(means: np.ndarray, headings: np.ndarray, reach: float) -> np.ndarray:
    """Each target's nearest target ahead in the same lane within ``reach`` [m] (-1: none)."""
    n = means.shape[0]
    lead = np.full(n, -1, dtype=np.int64)
    for j in range(n):
        c, s = math.cos(headings[j]), math.sin(headings[j])
        lj = c * means[j, 0] + s * (means[j, 1] - geo.GAMMA_Y)
        ej = -s * means[j, 0] + c * (means[j, 1] - geo.GAMMA_Y)
        best = reach
        for i in range(n):
            if i == j or abs(math.sin(headings[i] - headings[j])) > 0.5:
                continue
            li = c * means[i, 0] + s * (means[i, 1] - geo.GAMMA_Y)
            ei = -s * means[i, 0] + c * (means[i, 1] - geo.GAMMA_Y)
            if abs(ei - ej) < geo.LANE_WIDTH and lj < li and li - lj <= best:
                best, lead[j] = li - lj, i
    return lead


@nb.njit(cache=True)
def _free(means: np.ndarray, headings: np.ndarray, lead: np.ndarray, free_gap: float,
          sensed_to: float) -> np.ndarray:
    """:func:`free_targets` from the targets' leaders within ``free_gap`` (:func:`_leaders`)."""
    n = means.shape[0]
    free = np.zeros(n, dtype=np.bool_)
    for j in range(n):
        c, s = math.cos(headings[j]), math.sin(headings[j])
        lj = c * means[j, 0] + s * (means[j, 1] - geo.GAMMA_Y)
        free[j] = lead[j] < 0 and abs(s) <= 0.5 and lj + free_gap <= sensed_to
    return free


@nb.njit(cache=True)
def free_targets(means: np.ndarray, headings: np.ndarray, free_gap: float, sensed_to: float
                 ) -> np.ndarray:
    """Which targets are *free* (the module docstring): no target ahead in the same lane within
    ``free_gap`` [m], and the lane up to ``free_gap`` ahead of it inside the sensing radius
    (``sensed_to``: the lane coordinate where road gamma's lane leaves it downstream)."""
    return _free(means, headings, _leaders(means, headings, free_gap), free_gap, sensed_to)


@nb.njit(cache=True)
def band_tables(means: np.ndarray, covs: np.ndarray, headings: np.ndarray, behaviour: int,
                k: float, idm: np.ndarray, length: float, sigma_x2: float, v0_max: float,
                b_max: float, free_gap: float, sensed_to: float, noise_dt: float,
                n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(rear, front, v_rear, v_front), each (n, n_steps + 1): every target's two edges of the
    mean's travel along the lane [m] and their speeds [m/s] at t = i T (the module
    docstring), from the speeds v_l -+ k sigma_v. ``idm`` = [a_max, b_comf, headway, s0,
    delta], the world's; ``length`` [m] the targets' length in the IDM's gap."""
    n = means.shape[0]
    rear = np.zeros((n, n_steps + 1))
    front = np.zeros((n, n_steps + 1))
    v_rear = np.zeros((n, n_steps + 1))
    v_front = np.zeros((n, n_steps + 1))
    lead = _leaders(means, headings, free_gap)
    free = _free(means, headings, lead, free_gap, sensed_to)
    l0 = np.zeros(n)
    var_l = np.zeros(n)
    changes = np.zeros(n, dtype=np.bool_)
    for j in range(n):
        l0[j], _, v, var_l[j], _, var_v = lane_frame(means[j], covs[j], headings[j])
        dv = k * math.sqrt(var_v)
        v_rear[j, 0], v_front[j, 0] = max(v - dv, 0.0), max(v + dv, 0.0)
        changes[j] = behaviour == CLASS_IDM and not free[j]
    order = np.argsort(-l0)  # leaders first
    a_max, b_comf, headway, s0, delta = idm[0], idm[1], idm[2], idm[3], idm[4]
    for i in range(1, n_steps + 1):
        t = (i - 1) * noise_dt
        for j in order:
            lo_v, hi_v = v_rear[j, i - 1], v_front[j, i - 1]
            if changes[j]:
                v0 = max(v0_max, v_front[j, 0])
                L = lead[j]
                if L >= 0:
                    # The IDM is monotone in the gap and the leader's speed: the largest gap
                    # and the leader's upper speed bound the acceleration from above, the
                    # smallest gap and its lower speed from below (the mean speed never
                    # exceeds v0: the free term is >= 0 at the lower edge).
                    spread = k * (sigma_along(var_l[L], t, sigma_x2, noise_dt)
                                  + sigma_along(var_l[j], t, sigma_x2, noise_dt))
                    gap_hi = l0[L] + front[L, i - 1] - l0[j] - rear[j, i - 1] - length + spread
                    gap_lo = l0[L] + rear[L, i - 1] - l0[j] - front[j, i - 1] - length - spread
                    a_hi = _idm(hi_v, v0, gap_hi, v_front[L, i - 1], a_max, b_comf, headway,
                                s0, delta, b_max)
                    a_lo = _idm(lo_v, max(lo_v, 1e-9), gap_lo, v_rear[L, i - 1], a_max,
                                b_comf, headway, s0, delta, b_max)
                else:  # its leader may be out of sight: the simple bound
                    a_hi = a_max * (1.0 - (hi_v / v0) ** delta) if v0 > 0.0 else 0.0
                    a_lo = -b_max
                hi_v = min(max(hi_v + a_hi * noise_dt, 0.0), v0)
                lo_v = min(max(lo_v + a_lo * noise_dt, 0.0), hi_v)
            front[j, i] = front[j, i - 1] + hi_v * noise_dt
            rear[j, i] = rear[j, i - 1] + lo_v * noise_dt
            v_rear[j, i], v_front[j, i] = lo_v, hi_v
    return rear, front, v_rear, v_front


@nb.njit(cache=True)
def edge_at(table: np.ndarray, j: int, t: float, noise_dt: float, upper: bool) -> float:
    """An edge's travel [m] at time ``t`` from its table: the next grid time's for the front
    edge (``upper``), the previous one's for the rear edge; both edges only move forward, so
    either is a bound. Past the table's end it extrapolates at the last speed (not reached by
    the rollouts, whose horizon sizes the table)."""
    m = t / noise_dt
    last = table.shape[1] - 1
    i = int(math.ceil(m - 1e-9)) if upper else int(math.floor(m + 1e-9))
    i = min(max(i, 0), last)
    return table[j, i]


@nb.njit(cache=True)
def sigma_along(var_l: float, t: float, sigma_x2: float, noise_dt: float) -> float:
    """Along-lane position sigma [m] at ``t`` ahead: the estimate's and eq (20)'s."""
    return math.sqrt(var_l + sigma_x2 * noise_dt * max(t, 0.0))


@nb.njit(cache=True)
def sigma_across(var_c: float, t: float, sigma_y2: float, k_lat: float, noise_dt: float
                 ) -> float:
    """Across-lane position sigma [m] at ``t`` ahead: the estimate's, pulled in by the lane
    keeping, and the process's (the module docstring)."""
    r = 1.0 - k_lat * noise_dt
    decay = r ** (2.0 * max(t, 0.0) / noise_dt) if 0.0 < r < 1.0 else 1.0
    return math.sqrt(var_c * decay + lateral_process_variance(t, sigma_y2, k_lat, noise_dt))


@nb.njit(cache=True)
def lateral_mean(e0: float, t: float, k_lat: float, noise_dt: float) -> float:
    """The mean offset [m] from the lane's centre line at ``t`` ahead (the lane keeping)."""
    r = 1.0 - k_lat * noise_dt
    if r >= 1.0 or r <= 0.0:
        return e0
    return e0 * r ** (max(t, 0.0) / noise_dt)


@nb.njit(cache=True)
def occupancy_interval(mean: np.ndarray, cov: np.ndarray, heading: float, rear_a: float,
                       front_b: float, t_a: float, t_b: float, k: float, half_length: float,
                       half_width: float, sigma_x2: float, sigma_y2: float, k_lat: float,
                       noise_dt: float) -> tuple[float, float, float, float]:
    """The box (centre x, centre y, half length, half width; heading = the lane's) that holds
    the target's occupancy at every time in [t_a, t_b]: its mean between the rear edge's travel
    ``rear_a`` at t_a and the front edge's ``front_b`` at t_b (the module docstring)."""
    l0, e0, _, var_l, var_c, _ = lane_frame(mean, cov, heading)
    sl = sigma_along(var_l, t_b, sigma_x2, noise_dt)
    sc = max(sigma_across(var_c, t_a, sigma_y2, k_lat, noise_dt),
             sigma_across(var_c, t_b, sigma_y2, k_lat, noise_dt))
    ea, eb = lateral_mean(e0, t_a, k_lat, noise_dt), lateral_mean(e0, t_b, k_lat, noise_dt)
    lc = l0 + 0.5 * (rear_a + front_b)
    ec = 0.5 * (ea + eb)
    hl = 0.5 * (front_b - rear_a) + half_length + k * sl
    hc = 0.5 * abs(ea - eb) + half_width + k * sc
    c, s = math.cos(heading), math.sin(heading)
    return c * lc - s * ec, geo.GAMMA_Y + s * lc + c * ec, hl, hc


@nb.njit(cache=True)
def lane_band(mean: np.ndarray, cov: np.ndarray, heading: float, k: float, half_width: float,
              sigma_y2: float, k_lat: float, noise_dt: float) -> tuple[float, float]:
    """(offset of the band's centre from the lane's centre line [m], half width [m]) that holds
    the target across the lane for all time: from its offset now to the centre line, grown by
    k sigma at the larger of the estimate's and the stationary lateral variance (inf without
    lane keeping: then no stop near the lane is safe for good)."""
    _, e0, _, _, var_c, _ = lane_frame(mean, cov, heading)
    var_inf = stationary_lateral_variance(sigma_y2, k_lat, noise_dt)
    half = 0.5 * abs(e0) + half_width + k * math.sqrt(max(var_c, 0.0) + var_inf)
    return 0.5 * e0, half
