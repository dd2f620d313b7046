"""Prediction model: the env's own dynamics (merge_env.dynamics), Euler T = 0.005 s, eq (9).

The forward pass calls :func:`merge_env.dynamics.euler_step` itself, so the controller
predicts with exactly the plant's model. For exact derivatives (the adjoint gradient, the
forward sensitivities of agents/mpc/objective.py) the solvers also need the Jacobians of one
Euler step, I + T df/dx and T df/du: :func:`derivative_jacobian` is the hand-derived df/dx,
df/du of :func:`merge_env.dynamics.derivatives` (tested against finite differences of that
function in tests/test_mpc_model.py).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env.dynamics import (
    OMEGA,
    P_A,
    P_B,
    P_BRAKE_FRONT,
    P_CF,
    P_CR,
    P_FZF,
    P_FZR,
    P_I,
    P_M,
    P_MU,
    P_TYRE,
    P_VBRAKE,
    P_VSLIP,
    THETA,
    TYRE_FIALA,
    VC,
    VL,
    XE,
    YE,
    euler_step,
)


@nb.njit(cache=True, inline="always")
def _fiala_partials(c: float, z: float, f_max: float) -> tuple[float, float, float]:
    """merge_env.dynamics._fiala(c, z, f_max) and its partials d/dz, d/df_max."""
    z_sl = 3.0 * f_max / c
    if abs(z) >= z_sl:
        sgn = 1.0 if z > 0.0 else -1.0
        return -sgn * f_max, 0.0, -sgn
    az = abs(z)
    f = -c * z + c * c * z * az / (3.0 * f_max) - c * c * c * z * z * z / (27.0 * f_max * f_max)
    df_dz = -c + 2.0 * c * c * az / (3.0 * f_max) - c * c * c * z * z / (9.0 * f_max * f_max)
    df_dm = -c * c * z * az / (3.0 * f_max * f_max) + 2.0 * c * c * c * z * z * z / (
        27.0 * f_max * f_max * f_max)
    return f, df_dz, df_dm


@nb.njit(cache=True, inline="always")
def _saturating_tyre(c: float, alpha: float, f_l: float, cap: float
                     ) -> tuple[float, float, float, float]:
    """The Fiala tyre of merge_env.dynamics._tyres for a longitudinal force demand ``f_l``:
    (F_l clipped to mu F_z, F_c, d F_l / d f_l, d F_c / d alpha, d F_c / d f_l)."""
    dl = 1.0
    if f_l > cap:
        f_l, dl = cap, 0.0
    elif f_l < -cap:
        f_l, dl = -cap, 0.0
    rem = cap * cap - f_l * f_l
    f_max = math.sqrt(max(rem, 0.0))
    f_c, dc_da, dc_dm = _fiala_partials(c, alpha, f_max)
    dm_dl = -f_l / f_max if f_max > 1e-9 else 0.0
    return f_l, f_c, dl, dc_da, dc_dm * dm_dl * dl


@nb.njit(cache=True)
def derivative_jacobian(x: np.ndarray, u: np.ndarray, p: np.ndarray,
                        jx: np.ndarray, ju: np.ndarray) -> None:
    """d f / d x (6x6) and d f / d u (6x2) of ``merge_env.dynamics.derivatives``, in place,
    for both tyre models of the parameter vector (P_TYRE: the paper's linear (5a) or the
    saturating Fiala tyre with the friction ellipse) and any brake balance. Static axle loads
    only: :class:`merge_agents.mpc.MPCPolicy` refuses a prediction vehicle with load transfer
    (cg_height > 0), whose loads would depend on the inputs.

    Partials are carried over (v_l, v_c, omega, F_l, delta); theta enters only the
    kinematics (6a-b).
    """
    v_l, v_c, omega, theta = x[VL], x[VC], x[OMEGA], x[THETA]
    f_cmd, delta = u[0], u[1]
    a, b, inertia, mass = p[P_A], p[P_B], p[P_I], p[P_M]
    cf, cr, v_slip, v_brake = p[P_CF], p[P_CR], p[P_VSLIP], p[P_VBRAKE]

    # Braking fade: F_e = F tanh(max(v_l, 0) / v_brake) for F < 0, then the brake balance.
    fe, dfe_vl, dfe_f = f_cmd, 0.0, 1.0
    beta_f, beta_r = 1.0, 0.0
    if f_cmd < 0.0:
        g = math.tanh(max(v_l, 0.0) / v_brake)
        fe = f_cmd * g
        dfe_f = g
        dfe_vl = f_cmd * (1.0 - g * g) / v_brake if v_l > 0.0 else 0.0
        beta_f = p[P_BRAKE_FRONT]
        beta_r = 1.0 - beta_f

    sd, cd = math.sin(delta), math.cos(delta)
    v_yf = v_c + a * omega
    v_yr = v_c - b * omega
    v_lf = v_yf * sd + v_l * cd
    v_cf = v_yf * cd - v_l * sd
    # Slip angles and their partials over (v_l, v_c, omega, delta)
    nf = math.sqrt(v_lf * v_lf + v_slip * v_slip)
    alpha_f = v_cf / nf
    k1 = 1.0 / nf
    k2 = -v_cf * v_lf / (nf * nf * nf)
    da_vl = k1 * (-sd) + k2 * cd
    da_vc = k1 * cd + k2 * sd
    da_w = k1 * (a * cd) + k2 * (a * sd)
    da_d = k1 * (-v_lf) + k2 * v_cf
    nr = math.sqrt(v_l * v_l + v_slip * v_slip)
    alpha_r = v_yr / nr
    dr_vl = -v_yr * v_l / (nr * nr * nr)
    dr_vc = 1.0 / nr
    dr_w = -b / nr

    # Per-tyre forces (tyre frame): F_l = F_l(f_l demand), F_c = F_c(alpha, f_l demand).
    dem_f, dem_r = beta_f * fe, beta_r * fe
    if p[P_TYRE] == TYRE_FIALA:
        mu = p[P_MU]
        f_lf, f_cf, dlf, dcf_a, dcf_l = _saturating_tyre(cf, alpha_f, dem_f, mu * p[P_FZF])
        _, _, dlr, dcr_a, dcr_l = _saturating_tyre(cr, alpha_r, dem_r, mu * p[P_FZR])
    else:
        f_lf, f_cf, dlf, dcf_a, dcf_l = dem_f, -cf * alpha_f, 1.0, -cf, 0.0
        dlr, dcr_a, dcr_l = 1.0, -cr, 0.0  # the rear is unsteered: only its partials enter
    # Chain through the demands: d dem / d v_l = beta dfe_vl, d dem / d F = beta dfe_f
    lf_vl, lf_f = dlf * beta_f * dfe_vl, dlf * beta_f * dfe_f
    lr_vl, lr_f = dlr * beta_r * dfe_vl, dlr * beta_r * dfe_f
    cf_vl = dcf_a * da_vl + dcf_l * beta_f * dfe_vl
    cf_vc, cf_w, cf_d = dcf_a * da_vc, dcf_a * da_w, dcf_a * da_d
    cf_f = dcf_l * beta_f * dfe_f
    cr_vl = dcr_a * dr_vl + dcr_l * beta_r * dfe_vl
    cr_vc, cr_w = dcr_a * dr_vc, dcr_a * dr_w
    cr_f = dcr_l * beta_r * dfe_f

    # Body frame, (5b-c): F_xf = F_lf cd - F_cf sd, F_yf = F_lf sd + F_cf cd; rear unsteered.
    dxf_vl = cd * lf_vl - sd * cf_vl
    dxf_vc = -sd * cf_vc
    dxf_w = -sd * cf_w
    dxf_f = cd * lf_f - sd * cf_f
    dxf_d = -f_lf * sd - f_cf * cd - sd * cf_d
    dyf_vl = sd * lf_vl + cd * cf_vl
    dyf_vc = cd * cf_vc
    dyf_w = cd * cf_w
    dyf_f = sd * lf_f + cd * cf_f
    dyf_d = f_lf * cd - f_cf * sd + cd * cf_d

    st, ct = math.sin(theta), math.cos(theta)
    jx[:, :] = 0.0
    ju[:, :] = 0.0
    k = 2.0 / mass
    # (2a) v_l' = v_c omega + 2 (F_xf + F_xr) / m
    jx[VL, VL] = k * (dxf_vl + lr_vl)
    jx[VL, VC] = omega + k * dxf_vc
    jx[VL, OMEGA] = v_c + k * dxf_w
    ju[VL, 0] = k * (dxf_f + lr_f)
    ju[VL, 1] = k * dxf_d
    # (2b) v_c' = -v_l omega + 2 (F_yf + F_yr) / m
    jx[VC, VL] = -omega + k * (dyf_vl + cr_vl)
    jx[VC, VC] = k * (dyf_vc + cr_vc)
    jx[VC, OMEGA] = -v_l + k * (dyf_w + cr_w)
    ju[VC, 0] = k * (dyf_f + cr_f)
    ju[VC, 1] = k * dyf_d
    # (2c) omega' = (2 a F_yf - 2 b F_yr) / I
    ka, kb = 2.0 * a / inertia, 2.0 * b / inertia
    jx[OMEGA, VL] = ka * dyf_vl - kb * cr_vl
    jx[OMEGA, VC] = ka * dyf_vc - kb * cr_vc
    jx[OMEGA, OMEGA] = ka * dyf_w - kb * cr_w
    ju[OMEGA, 0] = ka * dyf_f - kb * cr_f
    ju[OMEGA, 1] = ka * dyf_d
    # (6a-c)
    jx[XE, VL] = ct
    jx[XE, VC] = -st
    jx[XE, THETA] = -v_l * st - v_c * ct
    jx[YE, VL] = st
    jx[YE, VC] = ct
    jx[YE, THETA] = v_l * ct - v_c * st
    jx[THETA, OMEGA] = 1.0


@nb.njit(cache=True)
def rollout(x0: np.ndarray, u_blocks: np.ndarray, p: np.ndarray, dt: float, n_steps: int,
            block_len: int, states: np.ndarray) -> None:
    """Euler rollout of the blocked inputs ``u_blocks`` (M, 2) [N, rad]: states (N+1, 6)."""
    for k in range(6):  # element loops: see objective.objective_gn
        states[0, k] = x0[k]
    for i in range(n_steps):
        xn = euler_step(states[i], u_blocks[i // block_len], p, dt)
        for k in range(6):
            states[i + 1, k] = xn[k]


def sample_states(states: np.ndarray, every: int) -> np.ndarray:
    """The sampled trajectory (12)-(13) plus the initial state: rows 0, every, 2 every, ..."""
    return states[::every].copy()
