"""Cost terms (14)-(18), (23) and barrier (22), with their exact gradients.

Each function returns its value and writes d/d(state) (or d/d(inputs)) so the solver's adjoint
sweep can chain them through the Euler steps. Geometry comes from merge_env.geometry (the same
functions the env's metrics use), the safe region from merge_env.safety. Their parameters
``cp`` are the compiled form of one :class:`merge_agents.mpc.params.CostParams` (a numpy
record, ``CostParams.record()[0]``), read by field name.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_agents.mpc.params import CostRecord
from merge_env import geometry as geo
from merge_env import safety


@nb.njit(cache=True)
def barrier(eta: float, big_p: float, c: float, d: float) -> tuple[float, float]:
    """h(eta) of eq (22) and dh/deta. Infinite at eta = 0: clamped just above it, so an
    overlapping plan costs a huge finite amount and the solver can still leave it."""
    e = max(eta, 1.0e-3)
    q = (e - c) ** 5 + d * (e - c) + c ** 5 + d * c
    dq = 5.0 * (e - c) ** 4 + d
    h = big_p / q
    dh = -big_p * dq / (q * q) if eta > 1.0e-3 else 0.0
    return h, dh


@nb.njit(cache=True)
def barrier_curvature(eta: float, big_p: float, c: float, d: float) -> float:
    """d^2 h / d eta^2 of eq (22) (0 where :func:`barrier` is clamped): with
    q = (eta - c)^5 + d (eta - c) + c^5 + d c, h'' = P (2 q'^2 - q q'') / q^3."""
    if eta <= 1.0e-3:
        return 0.0
    q = (eta - c) ** 5 + d * (eta - c) + c ** 5 + d * c
    dq = 5.0 * (eta - c) ** 4 + d
    d2q = 20.0 * (eta - c) ** 3
    return big_p * (2.0 * dq * dq - q * d2q) / (q * q * q)


@nb.njit(cache=True)
def _arc_t_gradient(x: float, y: float) -> tuple[float, float, float]:
    """(t*, dt*/dx, dt*/dy): the closest-point parameter of the turn's ellipse and how it
    slides with the position (0 where it is clamped at an end point)."""
    t = geo.arc_closest_t(x, y)
    if t <= 0.0 or t >= geo.HALF_PI:
        return t, 0.0, 0.0
    a, b = geo.ARC_A, geo.ARC_B
    st, ct = math.sin(t), math.cos(t)
    px, py = geo.ARC_CX - a * ct, b * st
    d1x, d1y = a * st, b * ct
    d2x, d2y = a * ct, -b * st
    h = d1x * d1x + d1y * d1y + (px - x) * d2x + (py - y) * d2y
    if h <= 1e-9:
        return t, 0.0, 0.0
    return t, d1x / h, d1y / h


@nb.njit(cache=True)
def _smoothstep(u: float) -> tuple[float, float]:
    """3u^2 - 2u^3 on [0, 1] (0 below, 1 above) and its derivative: a C1 ramp."""
    if u <= 0.0:
        return 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0
    return u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u)


@nb.njit(cache=True)
def _arc_kc_gradient(t: float, dtx: float, dty: float) -> tuple[float, float]:
    """d k_c / d(x, y) in the turn, k_c(t*(x, y)), from the closest point's gradient."""
    a, b = geo.ARC_A, geo.ARC_B
    st, ct = math.sin(t), math.cos(t)
    s2 = a * a * st * st + b * b * ct * ct
    dk_dt = 3.0 * a * b * (a * a - b * b) * st * ct / s2 ** 2.5
    return dk_dt * dtx, dk_dt * dty


@nb.njit(cache=True)
def reference_curvature(region: int, kc: float, dkx: float, dky: float, s_route: float,
                        t: float, dtx: float, dty: float, cp: CostRecord
                        ) -> tuple[float, float, float]:
    """The curvature the follow term (16) tracks, k_ref, and d k_ref / d(x, y), given the
    printed k_c and its gradient (and, in the turn, the closest point t* and its gradient).

    The printed k_c steps at C1 (0 to -0.18 1/m) and C2 (-0.09 to 0), so J jumps wherever a
    sample crosses them and no derivative-based solver converges there (docs/mpc-solver.md).
    With ``cp.curvature_blend`` = L > 0, k_ref = w(s) k_arc(clamp(s, 0, L_arc)), w a smoothstep
    over [-L/2, L/2] around C1 times one over [L_arc - L/2, L_arc + L/2] around C2: a C1 curvature
    profile, the easement a car with rate-limited steering drives anyway. L = 0: the step."""
    blend = cp.curvature_blend
    if blend <= 0.0:
        return kc, dkx, dky
    k_ext = kc
    if region == geo.REGION_APPROACH:
        k_ext = cp.entry_curvature
    elif region == geo.REGION_TARGET_ROAD:
        k_ext = cp.exit_curvature
    w1, dw1 = _smoothstep((s_route + 0.5 * blend) / blend)
    w2, dw2 = _smoothstep((geo.ARC_LENGTH + 0.5 * blend - s_route) / blend)
    w = w1 * w2
    dw_ds = (dw1 * w2 - w1 * dw2) / blend
    # ds/d(x, y): the route coordinate is y along road zeta and x (+ const) along road gamma;
    # in the turn it is the closest point's arc length, ds = |p'(t)| dt.
    if region == geo.REGION_APPROACH:
        dsx, dsy = 0.0, 1.0
    elif region == geo.REGION_TARGET_ROAD:
        dsx, dsy = 1.0, 0.0
    else:
        speed_t = geo.arc_speed(t)
        dsx, dsy = speed_t * dtx, speed_t * dty
    return w * k_ext, w * dkx + k_ext * dw_ds * dsx, w * dky + k_ext * dw_ds * dsy


N_RESIDUALS = 5  # least-squares residuals per sample: offset, curvature, speed, comfort,
                 # overspeed


@nb.njit(cache=True)
def tracking_residuals(s: np.ndarray, cp: CostRecord, r: np.ndarray, dr: np.ndarray) -> None:
    """g_fol (16) and g_per (18) of one sampled state as least squares: the cost is
    sum_k r_k^2 with r = sqrt(w) * (D, k_v - k_c, |v| - v_cap, max(0, a_c - alpha),
    max(0, |v| - v_limit)).

    Writes the residuals into ``r`` (5,) and their exact derivatives d r_k / d s into ``dr``
    (5, 6); the Gauss-Newton solver uses both, the gradient only needs 2 r_k dr_k."""
    v_l, v_c, omega, x, y = s[0], s[1], s[2], s[3], s[4]
    offset, _, heading, kc, s_route, region = geo.route_features(x, y)
    t, dtx, dty, dkx, dky = 0.0, 0.0, 0.0, 0.0, 0.0
    if region == geo.REGION_TURN:
        t, dtx, dty = _arc_t_gradient(x, y)
        dkx, dky = _arc_kc_gradient(t, dtx, dty)
    k_ref, dkrx, dkry = reference_curvature(region, kc, dkx, dky, s_route, t, dtx, dty, cp)
    dr[:, :] = 0.0
    # D: the closest point slides with the position, so dD/dq is the unit normal.
    q3 = math.sqrt(cp.w_dist)
    r[0] = q3 * offset
    dr[0, 3] = -q3 * math.sin(heading)
    dr[0, 4] = q3 * math.cos(heading)
    # Curvature of the followed path, k_v = omega / |v|, regularised near a standstill.
    eps = cp.curvature_speed_eps
    vr = math.sqrt(v_l * v_l + v_c * v_c + eps * eps)
    q4 = math.sqrt(cp.w_curv)
    r[1] = q4 * (omega / vr - k_ref)
    dr[1, 0] = -q4 * omega * v_l / (vr * vr * vr)
    dr[1, 1] = -q4 * omega * v_c / (vr * vr * vr)
    dr[1, 2] = q4 / vr
    dr[1, 3] = -q4 * dkrx
    dr[1, 4] = -q4 * dkry
    # g_per: (|v| - v_cap)^2 with v_cap from (17), on the printed (unblended) k_c.
    speed = math.sqrt(v_l * v_l + v_c * v_c + 1e-12)
    vcap = geo.v_cap(kc, region, cp.comfort_accel, cp.speed_limit)
    dvc_dk = 0.0
    if region == geo.REGION_TURN and kc < 0.0 and vcap < cp.speed_limit:
        dvc_dk = 0.5 * math.sqrt(cp.comfort_accel) * (-kc) ** -1.5
    dvc_dx, dvc_dy = 0.0, 0.0
    a_prev = cp.approach_decel
    if region == geo.REGION_APPROACH and a_prev > 0.0:
        # Optional preview (docs/mpc-design.md): on road zeta the cap is the speed from which
        # a_prev still reaches the turn's entry cap at C1, not a cliff from 15 to 4 m/s there.
        v_prev = geo.approach_preview(cp.entry_v_cap, a_prev, s_route)
        if v_prev < vcap:
            vcap = v_prev
            dvc_dy = -a_prev / v_prev if s_route < 0.0 else 0.0  # s = y on road zeta
    exit_len = cp.exit_cap_blend
    if region == geo.REGION_TARGET_ROAD and exit_len > 0.0:
        # At C2 the printed cap jumps from the turn's exit cap (5.9 m/s) to the limit, a step
        # of J wherever a sample crosses C2. Ours: the same rise as a smoothstep over the
        # first exit_len metres of road gamma (continuously differentiable, and as brisk as
        # the jump beyond them).
        ds = s_route - geo.ARC_LENGTH
        if ds < exit_len:
            w, dw = _smoothstep(ds / exit_len)
            vcap = cp.exit_v_cap + (cp.speed_limit - cp.exit_v_cap) * w
            dvc_dx = (cp.speed_limit - cp.exit_v_cap) * dw / exit_len  # s = L_arc + (x - x_C2)
    q5 = math.sqrt(cp.w_speed)
    r[2] = q5 * (speed - vcap)
    dr[2, 0] = q5 * v_l / speed
    dr[2, 1] = q5 * v_c / speed
    dr[2, 3] = -q5 * (dvc_dk * dkx + dvc_dx)
    dr[2, 4] = -q5 * (dvc_dk * dky + dvc_dy)
    # The speed limit as a soft bound (w8 on max(0, |v| - v_limit)^2): (18) alone costs 1 m/s
    # over the limit like 1 m/s under it, and a target close behind pushes the ego over it.
    over_limit = speed - cp.speed_limit
    r[4] = 0.0
    if over_limit > 0.0:
        q8 = math.sqrt(cp.w_overspeed)
        r[4] = q8 * over_limit
        dr[4, 0] = q8 * v_l / speed
        dr[4, 1] = q8 * v_c / speed
    # Soft form of a_c = |omega| |v| <= alpha, the bound (17) derives v_cap from: v_cap alone
    # cannot see a plan that cuts the corner or accelerates while still yawing out of the turn.
    over = abs(omega) * speed - cp.comfort_accel
    r[3] = 0.0
    if over > 0.0:
        q7 = math.sqrt(cp.w_comfort)
        sgn = 1.0 if omega >= 0.0 else -1.0
        r[3] = q7 * over
        dr[3, 0] = q7 * abs(omega) * v_l / speed
        dr[3, 1] = q7 * abs(omega) * v_c / speed
        dr[3, 2] = q7 * sgn * speed


@nb.njit(cache=True)
def curvature_residual_hessian(s: np.ndarray, cp: CostRecord, k: np.ndarray) -> None:
    """d^2 r_1 / d(v_l, v_c, omega)^2 of the curvature residual r_1 = sqrt(w4) (k_v - k_c),
    k_v = omega / sqrt(v_l^2 + v_c^2 + eps^2), into ``k`` (3, 3). The Newton model keeps
    r_1 times this (k_v couples yaw rate and speed: on the benchmark's problems it is the
    second-order term Gauss-Newton misses most; k_c's own curvature is dropped)."""
    v_l, v_c, omega = s[0], s[1], s[2]
    eps = cp.curvature_speed_eps
    vr2 = v_l * v_l + v_c * v_c + eps * eps
    vr = math.sqrt(vr2)
    q4 = math.sqrt(cp.w_curv)
    i3 = q4 / (vr2 * vr)
    i5 = i3 / vr2
    k[0, 0] = omega * (3.0 * v_l * v_l - vr2) * i5
    k[1, 1] = omega * (3.0 * v_c * v_c - vr2) * i5
    k[0, 1] = k[1, 0] = 3.0 * omega * v_l * v_c * i5
    k[0, 2] = k[2, 0] = -v_l * i3
    k[1, 2] = k[2, 1] = -v_c * i3
    k[2, 2] = 0.0


@nb.njit(cache=True)
def tracking_cost(s: np.ndarray, cp: CostRecord, g: np.ndarray) -> tuple[float, float]:
    """g_fol (16) and g_per (18) of one sampled state; adds d/ds to ``g``.

    Returns (fol, per)."""
    r = np.empty(N_RESIDUALS)
    dr = np.empty((N_RESIDUALS, 6))
    tracking_residuals(s, cp, r, dr)
    for k in range(N_RESIDUALS):
        for i in range(6):
            g[i] += 2.0 * r[k] * dr[k, i]
    return r[0] * r[0] + r[1] * r[1], r[2] * r[2] + r[3] * r[3] + r[4] * r[4]


@nb.njit(cache=True)
def _smooth_max0(x: float, width: float) -> tuple[float, float]:
    """max(0, x) with its corner rounded over |x| < width/2 by a parabola, and its slope:
    (x + width/2)^2 / (2 width) there, exact outside. C1, never below max(0, x), at most
    width/8 above it (at x = 0). width 0: the plain max."""
    half = 0.5 * width
    if x >= half:
        return x, 1.0
    if x <= -half:
        return 0.0, 0.0
    return (x + half) * (x + half) / (2.0 * width), (x + half) / width


@nb.njit(cache=True)
def _braking_space_and_slope(v_f: float, v_l: float, t_r: float, a_f: float, a_l: float,
                             ego_follows: bool, width: float) -> tuple[float, float]:
    """safety.follower_braking_space(v_f, v_l, ...), t_r v_f + max(0, v_f^2/2a_f - v_l^2/2a_l),
    with the max's corner rounded over ``width`` [m] (:func:`_smooth_max0`: the corner sits
    exactly where the ego matches a target's speed, the closed loop's usual state behind one,
    and a kink there stalls the Newton solver; docs/mpc-solver.md "Continuity"), and its
    derivative in the ego's speed, which is v_f if ``ego_follows`` else v_l."""
    extra, slope = _smooth_max0(v_f * v_f / (2.0 * a_f) - v_l * v_l / (2.0 * a_l), width)
    value = t_r * v_f + extra
    if ego_follows:
        return value, t_r + slope * v_f / a_f
    return value, -slope * v_l / a_l


@nb.njit(cache=True)
def safe_region_eta(v_ego: float, x: float, y: float, tx: float, ty: float, th: float,
                    vt: float, p_ll: float, p_cc: float, cp: CostRecord
                    ) -> tuple[float, float, float, float]:
    """The controller's eta of the ego at (x, y) with speed ``v_ego`` [m/s] (v_l, clamped at 0)
    to one predicted target, and d eta / d(v_l, x, y). The one place the MPC's safe region is
    defined, so that any solver can reuse it (and differentiate it once more).

    ``cp.directional`` False: the paper's symmetric region, merge_env.safety.safe_axes (the
    metric's region with the propagated uncertainty). True: the directional (RSS-style) reading
    (docs/mpc-design.md): the braking space d_bl is that of whoever must brake,
    safety.follower_braking_space(ego, target) behind the target and (target, ego) ahead of it,
    blended by a logistic switch sigma(dl / w) on the longitudinal offset dl in the target's
    frame, w = cp.braking_switch_width [m], so eta and its gradient are smooth across dl = 0."""
    v = max(v_ego, 0.0)
    d_l, d_c = safety.safe_axes(p_ll, p_cc, vt, v, cp.target_half_length, cp.target_half_width,
                                cp.ego_half_length, cp.lateral_braking_space, cp.reaction_time,
                                cp.ego_max_decel, cp.target_max_decel)
    c, sn = math.cos(th), math.sin(th)
    dx, dy = x - tx, y - ty
    dl = c * dx + sn * dy
    dc = -sn * dx + c * dy
    t_r, a_e, a_t = cp.reaction_time, cp.ego_max_decel, cp.target_max_decel
    ddl_dv = 0.0  # d d_l / d v_l
    ddl_dl = 0.0  # d d_l / d dl (directional only)
    if cp.directional:
        d_l -= safety.braking_space(vt, v, t_r, a_e, a_t)
        corner = cp.braking_corner_width
        behind, s_behind = _braking_space_and_slope(v, vt, t_r, a_e, a_t, True, corner)
        ahead, s_ahead = _braking_space_and_slope(vt, v, t_r, a_t, a_e, False, corner)
        w = cp.braking_switch_width
        sig = 0.5 * (1.0 + math.tanh(0.5 * dl / w))  # 1: ego ahead of the target
        d_l += sig * ahead + (1.0 - sig) * behind
        ddl_dv = sig * s_ahead + (1.0 - sig) * s_behind
        ddl_dl = sig * (1.0 - sig) / w * (ahead - behind)
    else:
        if v > vt:
            ddl_dv += t_r
        gap = v * v / (2.0 * a_e) - vt * vt / (2.0 * a_t)
        ddl_dv += (1.0 if gap >= 0.0 else -1.0) * v / a_e
    eta = (dl / d_l) ** 2 + (dc / d_c) ** 2
    if v_ego <= 0.0:
        ddl_dv = 0.0  # the clamp at v_l = 0 is active
    # eta = dl^2 / d_l(v, dl)^2 + dc^2 / d_c^2
    q = 2.0 * dl * dl / (d_l * d_l * d_l)
    de_dl = 2.0 * dl / (d_l * d_l) - q * ddl_dl
    de_dc = 2.0 * dc / (d_c * d_c)
    de_v = -q * ddl_dv
    return eta, de_v, de_dl * c - de_dc * sn, de_dl * sn + de_dc * c


@nb.njit(cache=True)
def collision_eta(s: np.ndarray, tx: float, ty: float, th: float, vt: float, p_ll: float,
                  p_cc: float, cp: CostRecord, de: np.ndarray) -> float:
    """eta of one sample and one target (:func:`safe_region_eta`, the controller's region in
    the configured braking-space reading); writes d eta / d s into ``de`` (6,)."""
    eta, de_v, de_x, de_y = safe_region_eta(s[0], s[3], s[4], tx, ty, th, vt, p_ll, p_cc, cp)
    de[:] = 0.0
    de[0], de[3], de[4] = de_v, de_x, de_y
    return eta


@nb.njit(cache=True)
def collision_cost(s: np.ndarray, tx: float, ty: float, th: float, vt: float, p_ll: float,
                   p_cc: float, weight: float, cp: CostRecord, g: np.ndarray
                   ) -> tuple[float, float]:
    """w6 w_n h(eta) of eq (23) for one sample and one target; adds d/ds to ``g``.

    Returns (cost, eta)."""
    de = np.empty(6)
    eta = collision_eta(s, tx, ty, th, vt, p_ll, p_cc, cp, de)
    h, dh = barrier(eta, cp.barrier_p, cp.barrier_c, cp.barrier_d)
    k = cp.w_col * weight
    if dh != 0.0:
        for i in range(6):
            g[i] += k * dh * de[i]
    return k * h, eta


@nb.njit(cache=True)
def input_terms(u_blocks: np.ndarray, prev_delta: float, prev_force: float, cp: CostRecord,
                 g: np.ndarray, hu: np.ndarray, want_hess: bool) -> float:
    """The effort (15) and the soft input bounds on the blocks: value, d/d(u_blocks) added to
    ``g`` (M, 2) and, with ``want_hess``, the exact (piecewise constant) Hessian over
    (F_0, delta_0, F_1, ...) added to ``hu`` (2M, 2M). (The Newton kernel calls it once for
    all three; :func:`effort_cost` and :func:`effort_hessian` are the two halves.)

    * g_eff: w1 sum (F / 1 kN)^2 + w2 sum delta^2 (printed) or sum (delta change)^2 (the
      text's "change in steering angle", relative to the last applied steer first);
    * longitudinal comfort (ours): a_i = 2 F_i / m against [a_min, a_max], and its change
      a_i - a_{i-1} against j_max T_i (T_0 the control period, from the last command;
      T_i the block length after);
    * steering rate (ours): delta_i - delta_{i-1} against the actuator's rate T_i."""
    w1, w2 = cp.w_force, cp.w_steer
    total = 0.0
    change = cp.steer_change
    m = u_blocks.shape[0]
    k_acc = 2.0 / cp.mass  # a = k F
    w_acc, a_lo, a_hi = cp.w_lon_accel, cp.lon_accel_min, cp.lon_accel_max
    w_j, j_max = cp.w_lon_jerk, cp.lon_jerk_max
    w_sr, s_rate = cp.w_steer_rate, cp.steer_rate
    prev_d, prev_f = prev_delta, prev_force
    for i in range(m):
        f_n, dlt = u_blocks[i, 0], u_blocks[i, 1]
        t_i = cp.control_period if i == 0 else cp.block_time
        f = f_n * 1e-3
        total += w1 * f * f
        g[i, 0] += 2.0 * w1 * f * 1e-3
        if want_hess:
            hu[2 * i, 2 * i] += 2.0 * w1 * 1e-6
        if change:
            e = dlt - prev_d
            total += w2 * e * e
            g[i, 1] += 2.0 * w2 * e
            if want_hess:
                hu[2 * i + 1, 2 * i + 1] += 2.0 * w2
            if i > 0:
                g[i - 1, 1] -= 2.0 * w2 * e
                if want_hess:
                    hu[2 * i - 1, 2 * i - 1] += 2.0 * w2
                    hu[2 * i + 1, 2 * i - 1] -= 2.0 * w2
                    hu[2 * i - 1, 2 * i + 1] -= 2.0 * w2
        else:
            total += w2 * dlt * dlt
            g[i, 1] += 2.0 * w2 * dlt
            if want_hess:
                hu[2 * i + 1, 2 * i + 1] += 2.0 * w2
        if w_acc > 0.0:
            a = k_acc * f_n
            ex = a - a_hi if a > a_hi else (a - a_lo if a < a_lo else 0.0)
            if ex != 0.0:
                total += w_acc * ex * ex
                g[i, 0] += 2.0 * w_acc * ex * k_acc
                if want_hess:
                    hu[2 * i, 2 * i] += 2.0 * w_acc * k_acc * k_acc
        # Rate terms on (x_i - x_{i-1}); x_{-1} the last command (a constant).
        for j in range(2):
            if j == 0:
                w, lim, dx, kk = w_j, j_max * t_i, k_acc * (f_n - prev_f), k_acc
            else:
                w, lim, dx, kk = w_sr, s_rate * t_i, dlt - prev_d, 1.0
            if w <= 0.0 or lim <= 0.0:
                continue
            ex = dx - lim if dx > lim else (dx + lim if dx < -lim else 0.0)
            if ex == 0.0:
                continue
            total += w * ex * ex
            g[i, j] += 2.0 * w * ex * kk
            if i > 0:
                g[i - 1, j] -= 2.0 * w * ex * kk
            if want_hess:
                c2 = 2.0 * w * kk * kk
                hu[2 * i + j, 2 * i + j] += c2
                if i > 0:
                    hu[2 * (i - 1) + j, 2 * (i - 1) + j] += c2
                    hu[2 * i + j, 2 * (i - 1) + j] -= c2
                    hu[2 * (i - 1) + j, 2 * i + j] -= c2
        prev_d, prev_f = dlt, f_n
    return total


# A literal True or False would compile input_terms once more for each (numba specialises a
# callee on a literal argument). Passed as these globals' values, both callers share the
# objective's compiled version (measured: 2 of input_terms' 3 compilations; the MPC's warm-up
# 20.6 -> 18.4 s with an empty cache).
_WITHOUT_HESSIAN, _WITH_HESSIAN = np.bool_(False), np.bool_(True)


@nb.njit(cache=True)
def effort_cost(u_blocks: np.ndarray, prev_delta: float, prev_force: float, cp: CostRecord,
                g: np.ndarray) -> float:
    """g_eff (15) and the soft input bounds (:func:`input_terms`); writes d/d(u_blocks)
    [per N, per rad] into ``g`` (M, 2)."""
    return input_terms(u_blocks, prev_delta, prev_force, cp, g, np.empty((0, 0)),
                       _WITHOUT_HESSIAN)


@nb.njit(cache=True)
def effort_hessian(u_blocks: np.ndarray, prev_delta: float, prev_force: float, cp: CostRecord,
                   hu: np.ndarray) -> None:
    """The Hessian of :func:`effort_cost` over the block inputs, flattened as (F_0, delta_0,
    F_1, ...) [per N^2, per rad^2], written into ``hu`` (2M, 2M): constant for the effort
    alone, piecewise constant with the soft input bounds."""
    hu[:, :] = 0.0
    input_terms(u_blocks, prev_delta, prev_force, cp, np.zeros(u_blocks.shape), hu,
                _WITH_HESSIAN)
