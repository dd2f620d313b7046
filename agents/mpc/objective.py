"""The cost J(z) of eq (14) by single shooting, with exact derivatives, as compiled kernels.

* :func:`objective`: J and (optionally) dJ/dz by an adjoint (reverse) sweep through the N
  Euler steps: one backward pass, the cheapest gradient (the first-order solvers use it).
* :func:`objective_gn`: J, dJ/dz and a Gauss-Newton Hessian model by forward sensitivities
  S_i = dx_i/dz (6 x 2M) carried through the same N steps (the Newton solver uses it).

Decision vector: z in [-1, 1]^(2M), the env's normalised inputs per block (F_lf, delta_f), so
the box bounds are the unit box and both inputs are on the same scale. Every kernel takes the
problem as one :class:`merge_agents.mpc.problem.MPCProblem` and writes the predicted trajectory into
its ``states`` work buffer. docs/mpc-solver.md describes the derivatives and their tests.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from merge_agents.mpc.cost import (
    N_RESIDUALS,
    barrier,
    barrier_curvature,
    collision_cost,
    collision_eta,
    curvature_residual_hessian,
    effort_cost,
    input_terms,
    tracking_cost,
    tracking_residuals,
)
from merge_agents.mpc.model import derivative_jacobian, rollout
from merge_agents.mpc.problem import MPCProblem
from merge_env.dynamics import VL, euler_step


class CostTerms(NamedTuple):
    """J's terms at one z (J is the sum of the first four) and the safety margin of the plan;
    compiled kernels build and return it (numba boxes it as this class)."""

    effort: float  # g_eff (15) and the soft input bounds
    following: float  # g_fol (16): lateral offset and curvature
    performance: float  # g_per (18), the soft comfort (a_c) and speed-limit terms
    collision: float  # g_col (23): the weighted barrier h(eta), all targets and samples
    min_eta: float  # smallest eta over the samples and targets (inf with no target)


# The summed terms, by name (the policy's ``LastSolve.cost_terms``).
COST_TERM_NAMES = ("effort", "following", "performance", "collision")


@nb.njit(cache=True)
def decode_inputs(z: np.ndarray, u_low: np.ndarray, u_high: np.ndarray) -> np.ndarray:
    """(2M,) normalised -> (M, 2) physical [N, rad]."""
    m = z.shape[0] // 2
    u = np.empty((m, 2))
    for i in range(m):
        for j in range(2):
            u[i, j] = u_low[j] + 0.5 * (z[2 * i + j] + 1.0) * (u_high[j] - u_low[j])
    return u


@nb.njit(cache=True)
def objective(z: np.ndarray, prob: MPCProblem, want_grad: bool
              ) -> tuple[float, np.ndarray, CostTerms]:
    """J(z), dJ/dz (zeros unless ``want_grad``) and its :class:`CostTerms`."""
    m = z.shape[0] // 2
    states, every, n_steps, dt = prob.states, prob.every, prob.n_steps, prob.dt
    cp = prob.cost_params[0]
    u = decode_inputs(z, prob.u_low, prob.u_high)
    rollout(prob.x0, u, prob.params, dt, n_steps, prob.block_len, states)
    gu = np.zeros((m, 2))
    eff = effort_cost(u, prob.prev_delta, prob.prev_force, cp, gu)
    n_samples = n_steps // every
    n_t = prob.t_heading.shape[0]
    gs = np.zeros((n_samples + 1, 6))  # dJ/d(sampled state)
    fol, per, col = 0.0, 0.0, 0.0
    min_eta = np.inf
    for n in range(1, n_samples + 1):
        s = states[n * every]
        g = gs[n]
        f1, f2 = tracking_cost(s, cp, g)
        fol += f1
        per += f2
        for j in range(n_t):
            c, e = collision_cost(s, prob.t_means[j, n, 0], prob.t_means[j, n, 1],
                                  prob.t_heading[j], prob.t_speed[j], prob.t_pll[j, n],
                                  prob.t_pcc[j, n], prob.col_w[n - 1], cp, g)
            col += c
            min_eta = min(min_eta, e)
    total = eff + fol + per + col
    terms = CostTerms(eff, fol, per, col, min_eta)
    grad = np.zeros(2 * m)
    if not want_grad:
        return total, grad, terms
    # Adjoint sweep: lam_i = dJ/dx_i through x_{i+1} = x_i + T f(x_i, u_i).
    lam = np.zeros(6)
    jx = np.zeros((6, 6))
    ju = np.zeros((6, 2))
    tmp = np.zeros(6)
    for i in range(n_steps, 0, -1):
        if i % every == 0:
            for k in range(6):
                lam[k] += gs[i // every, k]
        if states[i, VL] == 0.0:
            lam[VL] = 0.0  # the v_l >= 0 clamp was active: x_i[VL] ignores x_{i-1}, u
        blk = (i - 1) // prob.block_len
        derivative_jacobian(states[i - 1], u[blk], prob.params, jx, ju)
        for j in range(2):
            acc = 0.0
            for k in range(6):
                acc += ju[k, j] * lam[k]
            gu[blk, j] += dt * acc
        for j in range(6):
            acc = 0.0
            for k in range(6):
                acc += jx[k, j] * lam[k]
            tmp[j] = lam[j] + dt * acc
        for k in range(6):
            lam[k] = tmp[k]
    for i in range(m):
        for j in range(2):
            grad[2 * i + j] = gu[i, j] * 0.5 * (prob.u_high[j] - prob.u_low[j])
    return total, grad, terms


@nb.njit(cache=True, inline="always")
def _add_outer(hess: np.ndarray, sens: np.ndarray, a: np.ndarray, weight: float, ncols: int,
               tmp: np.ndarray) -> None:
    """hess += weight * b b^T with b = sens^T a (only the first ``ncols`` entries of b can be
    nonzero: later blocks have not acted yet)."""
    for c in range(ncols):
        acc = 0.0
        for k in range(6):
            acc += sens[k, c] * a[k]
        tmp[c] = acc
    for r in range(ncols):
        wr = weight * tmp[r]
        if wr != 0.0:
            for c in range(ncols):
                hess[r, c] += wr * tmp[c]


@nb.njit(cache=True, inline="always")
def _add_sandwich(hess: np.ndarray, sens: np.ndarray, k3: np.ndarray, weight: float,
                  ncols: int, tmp: np.ndarray) -> None:
    """hess += weight * S^T K S with K (3, 3) over the states (v_l, v_c, omega)."""
    for a in range(3):
        for c in range(ncols):
            acc = 0.0
            for b in range(3):
                acc += k3[a, b] * sens[b, c]
            tmp[a, c] = weight * acc
    for r in range(ncols):
        for c in range(ncols):
            acc = 0.0
            for a in range(3):
                acc += sens[a, r] * tmp[a, c]
            hess[r, c] += acc


@nb.njit(cache=True)
def objective_gn(z: np.ndarray, prob: MPCProblem, want_model: bool, grad: np.ndarray,
                 hess: np.ndarray) -> tuple[float, CostTerms]:
    """J(z) and its :class:`CostTerms`; with ``want_model``, also writes
    dJ/dz into ``grad`` (2M,) and the Gauss-Newton model of d^2J/dz^2 into ``hess`` (2M, 2M)
    (without, J alone: the line search's trial points and the policy's evaluations).

    One kernel for both on purpose: each compiled entry point re-optimises the whole cost,
    dynamics and geometry tree, so a second one would double the first-use compile time.

    With S_n = dx_n/dz the sensitivity of sample n (exact, by the forward recursion
    S_{i+1} = (I + T df/dx) S_i + T df/du du/dz, the v_l clamp zeroing its row):

    * effort (15) and the soft input bounds (cost.input_terms): their exact Hessian
      (constant for the effort, piecewise constant for the bounds);
    * least-squares terms (16), (18) and the comfort term, sum r^2: 2 sum (S^T dr)(S^T dr)^T;
      plus, for the curvature residual r_1, its exact second-order term
      2 r_1 S^T (d^2 r_1 / ds^2) S over (v_l, v_c, omega) (cost.curvature_residual_hessian);
    * barrier (22), w h(eta): w max(h''(eta), 0) (S^T d eta)(S^T d eta)^T, the barrier's
      exact second derivative along the sensitivity (h is not convex everywhere: around
      eta in (0.73, 1.05) with the paper config's P, c, d, h'' < 0 and that part is dropped).

    Dropped: the other residuals' second-order terms, w h'(eta) S^T (d^2 eta/ds^2) S, and
    the second derivatives of the dynamics. The r_1 term can make the model indefinite:
    the solver damps it to positive definite. The gradient is exact (the same as
    :func:`objective`'s adjoint, up to rounding)."""
    m = z.shape[0] // 2
    nz = 2 * m
    states, every, n_steps, dt = prob.states, prob.every, prob.n_steps, prob.dt
    cp, params, block_len = prob.cost_params[0], prob.params, prob.block_len
    u = decode_inputs(z, prob.u_low, prob.u_high)
    scale = np.empty(2)
    for j in range(2):
        scale[j] = 0.5 * (prob.u_high[j] - prob.u_low[j])  # du/dz
    # Effort: exact value, gradient and Hessian over the inputs, chained to z.
    gu = np.zeros((m, 2))
    hu = np.zeros((nz, nz))
    eff = input_terms(u, prob.prev_delta, prob.prev_force, cp, gu, hu, want_model)
    if want_model:
        for r in range(nz):
            grad[r] = gu[r // 2, r % 2] * scale[r % 2]
            for c in range(nz):
                hess[r, c] = hu[r, c] * scale[r % 2] * scale[c % 2]
    n_t = prob.t_heading.shape[0]
    sens = np.zeros((6, nz))
    nxt = np.zeros((6, nz))
    jx = np.zeros((6, 6))
    ju = np.zeros((6, 2))
    gs = np.zeros(6)
    res = np.empty(N_RESIDUALS)
    dres = np.empty((N_RESIDUALS, 6))
    de = np.empty(6)
    tmp = np.empty(nz)
    k3 = np.empty((3, 3))
    tmp3 = np.empty((3, nz))
    fol, per, col = 0.0, 0.0, 0.0
    min_eta = np.inf
    k6 = cp.w_col
    # Element loops, not slice assignments: an array-to-slice copy compiles numba's shape-
    # mismatch error path (string formatting), ~3 s of the first-use set-up (measured).
    for k in range(6):
        states[0, k] = prob.x0[k]
    for i in range(n_steps):
        blk = i // block_len
        ncols = 2 * (blk + 1)  # later blocks have not acted yet: their columns stay zero
        x = states[i]
        if want_model:
            derivative_jacobian(x, u[blk], params, jx, ju)
        xn = euler_step(x, u[blk], params, dt)
        for k in range(6):
            states[i + 1, k] = xn[k]
        if want_model:
            for r in range(6):
                for c in range(ncols):
                    acc = 0.0
                    for k in range(6):
                        acc += jx[r, k] * sens[k, c]
                    nxt[r, c] = sens[r, c] + dt * acc
                for j in range(2):
                    nxt[r, 2 * blk + j] += dt * ju[r, j] * scale[j]
            if states[i + 1, VL] == 0.0:
                for c in range(ncols):
                    nxt[VL, c] = 0.0  # the v_l >= 0 clamp was active
            sens, nxt = nxt, sens
        if (i + 1) % every:
            continue
        n = (i + 1) // every
        s = states[i + 1]
        tracking_residuals(s, cp, res, dres)
        fol += res[0] * res[0] + res[1] * res[1]
        per += res[2] * res[2] + res[3] * res[3] + res[4] * res[4]
        if want_model:
            gs[:] = 0.0
            for k in range(N_RESIDUALS):
                for j in range(6):
                    gs[j] += 2.0 * res[k] * dres[k, j]
                _add_outer(hess, sens, dres[k], 2.0, ncols, tmp)
            curvature_residual_hessian(s, cp, k3)
            _add_sandwich(hess, sens, k3, 2.0 * res[1], ncols, tmp3)
        w = k6 * prob.col_w[n - 1]
        for j in range(n_t):
            e = collision_eta(s, prob.t_means[j, n, 0], prob.t_means[j, n, 1],
                              prob.t_heading[j], prob.t_speed[j], prob.t_pll[j, n],
                              prob.t_pcc[j, n], cp, de)
            h, dh = barrier(e, cp.barrier_p, cp.barrier_c, cp.barrier_d)
            col += w * h
            min_eta = min(min_eta, e)
            if want_model and dh != 0.0:
                for q in range(6):
                    gs[q] += w * dh * de[q]
                d2h = barrier_curvature(e, cp.barrier_p, cp.barrier_c, cp.barrier_d)
                if d2h > 0.0:
                    _add_outer(hess, sens, de, w * d2h, ncols, tmp)
        if want_model:
            for c in range(ncols):
                acc = 0.0
                for k in range(6):
                    acc += sens[k, c] * gs[k]
                grad[c] += acc
    total = eff + fol + per + col
    return total, CostTerms(eff, fol, per, col, min_eta)
