"""Cost terms (14)-(18), (23) and barrier (22), with their exact gradients.

Each function returns its value and writes d/d(state) (or d/d(inputs)) so the solver's adjoint
sweep can chain them through the Euler steps. Geometry comes from merge_env.geometry (the same
functions the env's metrics use), the safe region from merge_env.safety.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import geometry as geo
from merge_env import safety

# Layout of the packed cost parameters handed to the compiled functions.
(C_W1, C_W2, C_W3, C_W4, C_W5, C_W6, C_EPS, C_P, C_C, C_D, C_TR, C_AE, C_AT, C_DBC, C_TL,
 C_TW, C_EL, C_ALPHA, C_VLIM, C_STEER_CHANGE, C_WFLOOR, C_W7, C_APREV, C_VC1, C_DIRECTIONAL,
 C_SWITCH, C_W8) = range(27)
N_COST_PARAMS = 27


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
def _arc_kc_gradient(x: float, y: float) -> tuple[float, float]:
    """d k_c / d(x, y) in the turn: k_c(t*(x, y)) with t* the closest-point parameter."""
    t = geo.arc_closest_t(x, y)
    if t <= 0.0 or t >= geo.HALF_PI:
        return 0.0, 0.0  # clamped at an end point: k_c does not move with the position
    a, b = geo.ARC_A, geo.ARC_B
    st, ct = math.sin(t), math.cos(t)
    s2 = a * a * st * st + b * b * ct * ct
    dk_dt = 3.0 * a * b * (a * a - b * b) * st * ct / s2 ** 2.5
    px, py = geo.ARC_CX - a * ct, b * st
    d1x, d1y = a * st, b * ct
    d2x, d2y = a * ct, -b * st
    h = d1x * d1x + d1y * d1y + (px - x) * d2x + (py - y) * d2y
    if h <= 1e-9:
        return 0.0, 0.0
    return dk_dt * d1x / h, dk_dt * d1y / h


@nb.njit(cache=True)
def tracking_cost(s: np.ndarray, cp: np.ndarray, g: np.ndarray) -> tuple[float, float]:
    """g_fol (16) and g_per (18) of one sampled state; adds d/ds to ``g``.

    Returns (fol, per)."""
    v_l, v_c, omega, x, y = s[0], s[1], s[2], s[3], s[4]
    offset, _, heading, kc, s_route, region = geo.route_features(x, y)
    dkx, dky = 0.0, 0.0
    if region == geo.REGION_TURN:
        dkx, dky = _arc_kc_gradient(x, y)
    # D^2: the closest point slides with the position, so dD/dq is the unit normal.
    nx, ny = -math.sin(heading), math.cos(heading)
    w3, w4, w5 = cp[C_W3], cp[C_W4], cp[C_W5]
    fol = w3 * offset * offset
    g[3] += 2.0 * w3 * offset * nx
    g[4] += 2.0 * w3 * offset * ny
    # Curvature of the followed path, k_v = omega / |v|, regularised near a standstill.
    eps = cp[C_EPS]
    vr = math.sqrt(v_l * v_l + v_c * v_c + eps * eps)
    kv = omega / vr
    e = kv - kc
    fol += w4 * e * e
    dkv_vl = -omega * v_l / (vr * vr * vr)
    dkv_vc = -omega * v_c / (vr * vr * vr)
    g[0] += 2.0 * w4 * e * dkv_vl
    g[1] += 2.0 * w4 * e * dkv_vc
    g[2] += 2.0 * w4 * e / vr
    g[3] -= 2.0 * w4 * e * dkx
    g[4] -= 2.0 * w4 * e * dky
    # g_per: (|v| - v_cap)^2 with v_cap from (17).
    speed = math.sqrt(v_l * v_l + v_c * v_c + 1e-12)
    vcap = geo.v_cap(kc, region, cp[C_ALPHA], cp[C_VLIM])
    dvc_dk = 0.0
    if region == geo.REGION_TURN and kc < 0.0 and vcap < cp[C_VLIM]:
        dvc_dk = 0.5 * math.sqrt(cp[C_ALPHA]) * (-kc) ** -1.5
    dvc_dy = 0.0
    a_prev = cp[C_APREV]
    if region == geo.REGION_APPROACH and a_prev > 0.0:
        # Optional preview (docs/mpc-design.md): on road zeta the cap is the speed from which
        # a_prev still reaches the turn's entry cap at C1, not a cliff from 15 to 4 m/s there.
        v_prev = math.sqrt(cp[C_VC1] * cp[C_VC1] + 2.0 * a_prev * max(-s_route, 0.0))
        if v_prev < vcap:
            vcap = v_prev
            dvc_dy = -a_prev / v_prev if s_route < 0.0 else 0.0  # s = y on road zeta
    ev = speed - vcap
    per = w5 * ev * ev
    g[0] += 2.0 * w5 * ev * v_l / speed
    g[1] += 2.0 * w5 * ev * v_c / speed
    g[3] -= 2.0 * w5 * ev * dvc_dk * dkx
    g[4] -= 2.0 * w5 * ev * (dvc_dk * dky + dvc_dy)
    # The speed limit as a soft bound (w8 on max(0, |v| - v_limit)^2): (18) alone costs 1 m/s
    # over the limit like 1 m/s under it, and a target close behind pushes the ego over it.
    over_limit = speed - cp[C_VLIM]
    if over_limit > 0.0:
        w8 = cp[C_W8]
        per += w8 * over_limit * over_limit
        g[0] += 2.0 * w8 * over_limit * v_l / speed
        g[1] += 2.0 * w8 * over_limit * v_c / speed
    # Soft form of a_c = |omega| |v| <= alpha, the bound (17) derives v_cap from: v_cap alone
    # cannot see a plan that cuts the corner or accelerates while still yawing out of the turn.
    a_c = abs(omega) * speed
    over = a_c - cp[C_ALPHA]
    if over > 0.0:
        w7 = cp[C_W7]
        per += w7 * over * over
        sgn = 1.0 if omega >= 0.0 else -1.0
        g[0] += 2.0 * w7 * over * abs(omega) * v_l / speed
        g[1] += 2.0 * w7 * over * abs(omega) * v_c / speed
        g[2] += 2.0 * w7 * over * sgn * speed
    return fol, per


@nb.njit(cache=True)
def _braking_space_and_slope(v_f: float, v_l: float, t_r: float, a_f: float, a_l: float,
                             ego_follows: bool) -> tuple[float, float]:
    """safety.follower_braking_space(v_f, v_l, ...) and its derivative in the ego's speed,
    which is v_f if ``ego_follows`` else v_l."""
    value = safety.follower_braking_space(v_f, v_l, t_r, a_f, a_l)
    closing = v_f * v_f / (2.0 * a_f) > v_l * v_l / (2.0 * a_l)
    if ego_follows:
        return value, t_r + (v_f / a_f if closing else 0.0)
    return value, (-v_l / a_l if closing else 0.0)


@nb.njit(cache=True)
def safe_region_eta(v_ego: float, x: float, y: float, tx: float, ty: float, th: float,
                    vt: float, p_ll: float, p_cc: float, cp: np.ndarray
                    ) -> tuple[float, float, float, float]:
    """The controller's eta of the ego at (x, y) with speed ``v_ego`` [m/s] (v_l, clamped at 0)
    to one predicted target, and d eta / d(v_l, x, y). The one place the MPC's safe region is
    defined, so that any solver can reuse it (and differentiate it once more).

    ``cp[C_DIRECTIONAL]`` = 0: the paper's symmetric region, merge_env.safety.safe_axes (the
    metric's region with the propagated uncertainty). 1: the directional reading of SPEC
    section 5 (docs/mpc-design.md): the braking space d_bl is that of whoever must brake,
    safety.follower_braking_space(ego, target) behind the target and (target, ego) ahead of it,
    blended by a logistic switch sigma(dl / w) on the longitudinal offset dl in the target's
    frame, w = cp[C_SWITCH] [m], so eta and its gradient are smooth across dl = 0."""
    v = max(v_ego, 0.0)
    d_l, d_c = safety.safe_axes(p_ll, p_cc, vt, v, cp[C_TL], cp[C_TW], cp[C_EL], cp[C_DBC],
                                cp[C_TR], cp[C_AE], cp[C_AT])
    c, sn = math.cos(th), math.sin(th)
    dx, dy = x - tx, y - ty
    dl = c * dx + sn * dy
    dc = -sn * dx + c * dy
    t_r, a_e, a_t = cp[C_TR], cp[C_AE], cp[C_AT]
    ddl_dv = 0.0  # d d_l / d v_l
    ddl_dl = 0.0  # d d_l / d dl (directional only)
    if cp[C_DIRECTIONAL] > 0.5:
        d_l -= safety.braking_space(vt, v, t_r, a_e, a_t)
        behind, s_behind = _braking_space_and_slope(v, vt, t_r, a_e, a_t, True)
        ahead, s_ahead = _braking_space_and_slope(vt, v, t_r, a_t, a_e, False)
        w = cp[C_SWITCH]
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
def collision_cost(s: np.ndarray, tx: float, ty: float, th: float, vt: float, p_ll: float,
                   p_cc: float, weight: float, cp: np.ndarray, g: np.ndarray
                   ) -> tuple[float, float]:
    """w6 w_n h(eta) of eq (23) for one sample and one target; adds d/ds to ``g``.

    Returns (cost, eta)."""
    eta, de_v, de_x, de_y = safe_region_eta(s[0], s[3], s[4], tx, ty, th, vt, p_ll, p_cc, cp)
    h, dh = barrier(eta, cp[C_P], cp[C_C], cp[C_D])
    k = cp[C_W6] * weight
    if dh != 0.0:
        g[0] += k * dh * de_v
        g[3] += k * dh * de_x
        g[4] += k * dh * de_y
    return k * h, eta


@nb.njit(cache=True)
def effort_cost(u_blocks: np.ndarray, prev_delta: float, cp: np.ndarray, g: np.ndarray
                ) -> float:
    """g_eff (15): w1 sum (F / 1 kN)^2 + w2 sum delta^2 (printed) or sum (delta change)^2
    (the text's "change in steering angle", relative to the last applied steer first);
    writes d/d(u_blocks) [per N, per rad] into ``g`` (M, 2)."""
    w1, w2 = cp[C_W1], cp[C_W2]
    total = 0.0
    change = cp[C_STEER_CHANGE] > 0.5
    prev = prev_delta
    for i in range(u_blocks.shape[0]):
        f = u_blocks[i, 0] * 1e-3
        total += w1 * f * f
        g[i, 0] += 2.0 * w1 * f * 1e-3
        dlt = u_blocks[i, 1]
        if change:
            e = dlt - prev
            total += w2 * e * e
            g[i, 1] += 2.0 * w2 * e
            if i > 0:
                g[i - 1, 1] -= 2.0 * w2 * e
            prev = dlt
        else:
            total += w2 * dlt * dlt
            g[i, 1] += 2.0 * w2 * dlt
    return total
