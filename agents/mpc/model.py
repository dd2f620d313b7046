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
    P_CF,
    P_CR,
    P_I,
    P_M,
    P_VBRAKE,
    P_VSLIP,
    THETA,
    VC,
    VL,
    XE,
    YE,
    euler_step,
)


@nb.njit(cache=True)
def derivative_jacobian(x: np.ndarray, u: np.ndarray, p: np.ndarray,
                        jx: np.ndarray, ju: np.ndarray) -> None:
    """d f / d x (6x6) and d f / d u (6x2) of ``merge_env.dynamics.derivatives``, in place.

    Partials are carried as 5-tuples over (v_l, v_c, omega, F_lf, delta); theta enters only
    the kinematics (6a-b).
    """
    v_l, v_c, omega, theta = x[VL], x[VC], x[OMEGA], x[THETA]
    f_lf, delta = u[0], u[1]
    a, b, inertia, mass = p[P_A], p[P_B], p[P_I], p[P_M]
    cf, cr, v_slip, v_brake = p[P_CF], p[P_CR], p[P_VSLIP], p[P_VBRAKE]

    # Braking fade: F_e = F tanh(max(v_l, 0) / v_brake) for F < 0.
    fe, dfe_vl, dfe_f = f_lf, 0.0, 1.0
    if f_lf < 0.0:
        g = math.tanh(max(v_l, 0.0) / v_brake)
        fe = f_lf * g
        dfe_f = g
        dfe_vl = f_lf * (1.0 - g * g) / v_brake if v_l > 0.0 else 0.0

    sd, cd = math.sin(delta), math.cos(delta)
    v_yf = v_c + a * omega
    v_yr = v_c - b * omega
    v_lf = v_yf * sd + v_l * cd
    v_cf = v_yf * cd - v_l * sd
    # d v_lf, d v_cf over (v_l, v_c, omega, delta)
    nf = math.sqrt(v_lf * v_lf + v_slip * v_slip)
    alpha_f = v_cf / nf
    k1 = 1.0 / nf
    k2 = -v_cf * v_lf / (nf * nf * nf)
    da_vl = k1 * (-sd) + k2 * cd
    da_vc = k1 * cd + k2 * sd
    da_w = k1 * (a * cd) + k2 * (a * sd)
    da_d = k1 * (-v_lf) + k2 * v_cf
    nr = math.sqrt(v_l * v_l + v_slip * v_slip)
    dr_vl = -v_yr * v_l / (nr * nr * nr)
    dr_vc = 1.0 / nr
    dr_w = -b / nr

    f_cf = -cf * alpha_f
    # F_xf = F_e cd - F_cf sd ; F_yf = F_e sd + F_cf cd
    dxf_vl = cd * dfe_vl + sd * cf * da_vl
    dxf_vc = sd * cf * da_vc
    dxf_w = sd * cf * da_w
    dxf_f = cd * dfe_f
    dxf_d = -fe * sd - f_cf * cd + sd * cf * da_d
    dyf_vl = sd * dfe_vl - cd * cf * da_vl
    dyf_vc = -cd * cf * da_vc
    dyf_w = -cd * cf * da_w
    dyf_f = sd * dfe_f
    dyf_d = fe * cd - f_cf * sd - cd * cf * da_d
    dcr_vl = -cr * dr_vl
    dcr_vc = -cr * dr_vc
    dcr_w = -cr * dr_w

    st, ct = math.sin(theta), math.cos(theta)
    jx[:, :] = 0.0
    ju[:, :] = 0.0
    k = 2.0 / mass
    # (2a) v_l' = v_c omega + 2 F_xf / m
    jx[VL, VL] = k * dxf_vl
    jx[VL, VC] = omega + k * dxf_vc
    jx[VL, OMEGA] = v_c + k * dxf_w
    ju[VL, 0] = k * dxf_f
    ju[VL, 1] = k * dxf_d
    # (2b) v_c' = -v_l omega + 2 (F_yf + F_cr) / m
    jx[VC, VL] = -omega + k * (dyf_vl + dcr_vl)
    jx[VC, VC] = k * (dyf_vc + dcr_vc)
    jx[VC, OMEGA] = -v_l + k * (dyf_w + dcr_w)
    ju[VC, 0] = k * dyf_f
    ju[VC, 1] = k * dyf_d
    # (2c) omega' = (2 a F_yf - 2 b F_cr) / I
    ka, kb = 2.0 * a / inertia, 2.0 * b / inertia
    jx[OMEGA, VL] = ka * dyf_vl - kb * dcr_vl
    jx[OMEGA, VC] = ka * dyf_vc - kb * dcr_vc
    jx[OMEGA, OMEGA] = ka * dyf_w - kb * dcr_w
    ju[OMEGA, 0] = ka * dyf_f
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
    states[0, :] = x0
    for i in range(n_steps):
        states[i + 1, :] = euler_step(states[i], u_blocks[i // block_len], p, dt)


def sample_states(states: np.ndarray, every: int) -> np.ndarray:
    """The sampled trajectory (12)-(13) plus the initial state: rows 0, every, 2 every, ..."""
    return states[::every].copy()
