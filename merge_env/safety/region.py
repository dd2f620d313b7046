"""Safety geometry shared by the metrics and the MPC: safe-region ellipse (Fig. 4), eta (22),
rectangle overlap, collision probability and time to collision.

Reading of the safe region (docs/safe-region.md): in the target's frame, with semi-axes

    d_l = d_ul + d_sl,t + d_sl,e + d_bl     d_c = d_uc + d_sc,t + d_sl,e + d_bc

the first two terms are the target (3-sigma uncertainty plus its own half size), the third is
the ego as a disc of radius d_sl,e (its half length covers every relative heading: the ego
crosses the target's lane at right angles in the turn), and the last is the braking space,
d_bl = t_r max(v_xj, v_l) + |v_l^2 / (2 a_e) - v_xj^2 / (2 a_j)|, d_bc = 0.5 m.
eta = (dl / d_l)^2 + (dc / d_c)^2 with (dl, dc) the ego's offset in the target frame, so eta = 1
on the boundary (docs/model.md §5).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def braking_space(v_target: float, v_ego: float, t_r: float, a_ego: float, a_target: float
                  ) -> float:
    """d_bl [m], the longitudinal braking space of Sec. III-A.4."""
    return t_r * max(v_target, v_ego) + abs(
        v_ego * v_ego / (2.0 * a_ego) - v_target * v_target / (2.0 * a_target)
    )


@nb.njit(cache=True)
def follower_braking_space(v_follower: float, v_leader: float, t_r: float, a_follower: float,
                           a_leader: float) -> float:
    """d_bl [m] read as Responsibility-Sensitive Safety's longitudinal distance (docs/mpc-design.md,
    the directional reading the MPC may use): the follower reacts for t_r, then both brake at
    their maximum; only a follower that would need longer to stop adds the difference."""
    return t_r * v_follower + max(
        0.0, v_follower * v_follower / (2.0 * a_follower) - v_leader * v_leader / (2.0 * a_leader)
    )


@nb.njit(cache=True)
def safe_axes(
    p_ll: float, p_cc: float, v_target: float, v_ego: float, target_half_length: float,
    target_half_width: float, ego_half_length: float, d_bc: float, t_r: float, a_ego: float,
    a_target: float,
) -> tuple[float, float]:
    """Semi-axes (d_l, d_c) [m]; p_ll, p_cc are the position variances along the target axes."""
    d_ul = 3.0 * math.sqrt(max(p_ll, 0.0))
    d_uc = 3.0 * math.sqrt(max(p_cc, 0.0))
    d_bl = braking_space(v_target, v_ego, t_r, a_ego, a_target)
    return (d_ul + target_half_length + ego_half_length + d_bl,
            d_uc + target_half_width + ego_half_length + d_bc)


@nb.njit(cache=True)
def eta(ex: float, ey: float, tx: float, ty: float, t_heading: float, d_l: float, d_c: float
        ) -> float:
    """Squared normalised distance of the ego centre to the target (eta = 1 on the boundary)."""
    c, s = math.cos(t_heading), math.sin(t_heading)
    dx, dy = ex - tx, ey - ty
    dl = c * dx + s * dy
    dc = -s * dx + c * dy
    return (dl / d_l) ** 2 + (dc / d_c) ** 2


@nb.njit(cache=True, inline="always")
def _projected_half(ax: float, ay: float, c: float, s: float, half_l: float, half_w: float
                    ) -> float:
    """Half the extent of a rectangle (heading (c, s), half sizes) projected on axis (ax, ay)."""
    return half_l * abs(c * ax + s * ay) + half_w * abs(-s * ax + c * ay)


@nb.njit(cache=True)
def rectangles_overlap(
    x1: float, y1: float, h1: float, l1: float, w1: float,
    x2: float, y2: float, h2: float, l2: float, w2: float,
) -> bool:
    """Separating-axis test of two oriented rectangles given by centre, heading and half sizes."""
    dx, dy = x2 - x1, y2 - y1
    c1, s1, c2, s2 = math.cos(h1), math.sin(h1), math.cos(h2), math.sin(h2)
    axes = ((c1, s1), (-s1, c1), (c2, s2), (-s2, c2))
    for k in range(4):
        ax, ay = axes[k]
        half = _projected_half(ax, ay, c1, s1, l1, w1) + _projected_half(ax, ay, c2, s2, l2, w2)
        if abs(dx * ax + dy * ay) > half:
            return False
    return True


@nb.njit(cache=True)
def rectangle_separation(
    x1: float, y1: float, h1: float, l1: float, w1: float,
    x2: float, y2: float, h2: float, l2: float, w2: float,
) -> float:
    """Largest gap [m] between the two rectangles' projections over the four separating axes
    of :func:`rectangles_overlap`: > 0 exactly when they are disjoint, and then a lower bound
    on their distance (the fail-safe verifier's clearance)."""
    dx, dy = x2 - x1, y2 - y1
    c1, s1, c2, s2 = math.cos(h1), math.sin(h1), math.cos(h2), math.sin(h2)
    axes = ((c1, s1), (-s1, c1), (c2, s2), (-s2, c2))
    best = -math.inf
    for k in range(4):
        ax, ay = axes[k]
        half = _projected_half(ax, ay, c1, s1, l1, w1) + _projected_half(ax, ay, c2, s2, l2, w2)
        best = max(best, abs(dx * ax + dy * ay) - half)
    return best


@nb.njit(cache=True)
def _footprint_extents(rel_heading: float, ego_l: float, ego_w: float, t_l: float, t_w: float
                       ) -> tuple[float, float]:
    """Half extents, along the target's axes, of the set of target-centre positions at which
    the two rectangles' axis-aligned bounds (in the target frame) overlap."""
    c, s = abs(math.cos(rel_heading)), abs(math.sin(rel_heading))
    return t_l + ego_l * c + ego_w * s, t_w + ego_l * s + ego_w * c


@nb.njit(cache=True)
def bumper_gap(ego: np.ndarray, t_x: float, t_y: float, t_heading: float, ego_l: float,
               ego_w: float, t_l: float, t_w: float) -> tuple[float, float, bool]:
    """Bumper-to-bumper gap [m] between the ego (state row) and a target along the target's
    axis, with the footprints of :func:`collision_probability`; also the signed longitudinal
    offset dl of the ego in the target's frame (> 0: ego ahead) and whether the two overlap
    laterally (only then is the gap a following distance)."""
    c, s = math.cos(t_heading), math.sin(t_heading)
    dx, dy = ego[3] - t_x, ego[4] - t_y
    dl = c * dx + s * dy
    dc = -s * dx + c * dy
    half_l, half_c = _footprint_extents(ego[5] - t_heading, ego_l, ego_w, t_l, t_w)
    return abs(dl) - half_l, dl, abs(dc) < half_c


@nb.njit(cache=True)
def _normal_cdf(z: float) -> float:
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


@nb.njit(cache=True)
def _interval_probability(mu: float, sigma: float, half: float) -> float:
    if sigma < 1e-9:
        return 1.0 if abs(mu) < half else 0.0
    return _normal_cdf((half - mu) / sigma) - _normal_cdf((-half - mu) / sigma)


@nb.njit(cache=True)
def collision_probability(
    ego: np.ndarray, t_x: float, t_y: float, t_heading: float, t_vx: float, t_vy: float,
    sigma_x2: float, sigma_y2: float, dt: float, n_samples: int,
    ego_l: float, ego_w: float, t_l: float, t_w: float,
) -> float:
    """Largest probability, over the next ``n_samples`` steps of ``dt``, that the target (its
    position propagated as in eqs 19-20) overlaps the ego (predicted at constant body-frame
    velocity and yaw rate). The overlap region is the bounding box, in the target frame, of the
    two footprints, so the probability is a product of two normal intervals: slightly
    conservative and exact in closed form."""
    v_l, v_c, omega, ex, ey, eth = ego[0], ego[1], ego[2], ego[3], ego[4], ego[5]
    c, s = math.cos(t_heading), math.sin(t_heading)
    # Target velocity in its own frame (mean of W).
    w_l = c * t_vx + s * t_vy
    w_c = -s * t_vx + c * t_vy
    best = 0.0
    for i in range(n_samples + 1):
        t = i * dt
        if i > 0:
            # Ego: constant speed and yaw rate (exact arc integration in small steps).
            ex += (v_l * math.cos(eth) - v_c * math.sin(eth)) * dt
            ey += (v_l * math.sin(eth) + v_c * math.cos(eth)) * dt
            eth += omega * dt
        # Relative mean position of the target w.r.t. the ego, in the target frame.
        mx = t_x + (c * w_l - s * w_c) * t - ex
        my = t_y + (s * w_l + c * w_c) * t - ey
        mu_l = c * mx + s * my
        mu_c = -s * mx + c * my
        var_l = sigma_x2 * (dt * dt) * i  # eq (20) with P_0 = 0, in the target frame
        var_c = sigma_y2 * (dt * dt) * i
        half_l, half_c = _footprint_extents(eth - t_heading, ego_l, ego_w, t_l, t_w)
        p = _interval_probability(mu_l, math.sqrt(var_l), half_l) * _interval_probability(
            mu_c, math.sqrt(var_c), half_c)
        if p > best:
            best = p
    return best


@nb.njit(cache=True)
def time_to_collision(
    ego: np.ndarray, t_x: float, t_y: float, t_heading: float, t_vx: float, t_vy: float,
    ego_l: float, ego_w: float, t_l: float, t_w: float, horizon: float,
) -> float:
    """First time [s] at which, both vehicles moving at constant velocity with their headings
    held (nuPlan's projection), the two footprints overlap; ``inf`` if not within ``horizon``.

    The separating-axis test of :func:`rectangles_overlap` swept over time: on each of the four
    axes (both rectangles' own) the projections overlap during one interval of t, and the
    footprints overlap when all four do, so 0 means :func:`rectangles_overlap` holds now. (Only
    the target's two axes, i.e. the ego's bounding box in the target frame, would report a
    turned ego half a metre clear of a target as touching.)"""
    v_l, v_c, ex, ey, eth = ego[0], ego[1], ego[3], ego[4], ego[5]
    c1, s1 = math.cos(eth), math.sin(eth)
    evx = v_l * c1 - v_c * s1
    evy = v_l * s1 + v_c * c1
    c2, s2 = math.cos(t_heading), math.sin(t_heading)
    rx, ry = t_x - ex, t_y - ey
    rvx, rvy = t_vx - evx, t_vy - evy
    axes = ((c1, s1), (-s1, c1), (c2, s2), (-s2, c2))
    lo, hi = 0.0, horizon
    for k in range(4):
        ax, ay = axes[k]
        half = (_projected_half(ax, ay, c1, s1, ego_l, ego_w)
                + _projected_half(ax, ay, c2, s2, t_l, t_w))
        p = rx * ax + ry * ay
        v = rvx * ax + rvy * ay
        if abs(v) < 1e-9:
            if abs(p) > half:
                return math.inf
        else:
            t1, t2 = (-half - p) / v, (half - p) / v
            if t1 > t2:
                t1, t2 = t2, t1
            lo, hi = max(lo, t1), min(hi, t2)
            if lo > hi:
                return math.inf
    return lo
