"""The optimisation: cost J(U) of eq (14) by single shooting, its exact gradient by an adjoint
(reverse) sweep through the N Euler steps, and scipy's L-BFGS-B on the box bounds.

Decision vector: z in [-1, 1]^(2M), the env's normalised inputs per block (F_lf, delta_f), so
the box bounds are the unit box and both inputs are on the same scale. docs/mpc-solver.md has
the measurements behind this choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy.optimize import minimize

from agents.mpc.cost import collision_cost, effort_cost, tracking_cost
from agents.mpc.model import derivative_jacobian, rollout
from merge_env.dynamics import VL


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
def objective(z: np.ndarray, x0: np.ndarray, p: np.ndarray, u_low: np.ndarray,
              u_high: np.ndarray, dt: float, n_steps: int, block_len: int, every: int,
              t_means: np.ndarray, t_heading: np.ndarray, t_speed: np.ndarray,
              t_pll: np.ndarray, t_pcc: np.ndarray, col_w: np.ndarray, cp: np.ndarray,
              prev_delta: float, states: np.ndarray, want_grad: bool
              ) -> tuple[float, np.ndarray, np.ndarray]:
    """J(z), dJ/dz and the terms [eff, fol, per, col, min_eta]; ``states`` (N+1, 6) is
    filled with the predicted trajectory."""
    m = z.shape[0] // 2
    u = decode_inputs(z, u_low, u_high)
    rollout(x0, u, p, dt, n_steps, block_len, states)
    gu = np.zeros((m, 2))
    eff = effort_cost(u, prev_delta, cp, gu)
    n_samples = n_steps // every
    n_t = t_heading.shape[0]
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
            c, e = collision_cost(s, t_means[j, n, 0], t_means[j, n, 1], t_heading[j],
                                  t_speed[j], t_pll[j, n], t_pcc[j, n], col_w[n - 1], cp, g)
            col += c
            min_eta = min(min_eta, e)
    total = eff + fol + per + col
    terms = np.array([eff, fol, per, col, min_eta])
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
        blk = (i - 1) // block_len
        derivative_jacobian(states[i - 1], u[blk], p, jx, ju)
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
        lam[:] = tmp
    for i in range(m):
        for j in range(2):
            grad[2 * i + j] = gu[i, j] * 0.5 * (u_high[j] - u_low[j])
    return total, grad, terms


@nb.njit(cache=True)
def _direction(z: np.ndarray, g: np.ndarray, h: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    """Bertsekas' projected quasi-Newton direction on [-1, 1]^n, written into ``d``.

    Variables at a bound whose gradient pushes outwards are held (d_i = 0); the rest move along
    -H g restricted to them. Returns (largest projected-gradient entry, slope g.d)."""
    n = z.shape[0]
    free = np.empty(n, dtype=np.bool_)
    pg = 0.0
    for i in range(n):
        step = z[i] - min(max(z[i] - g[i], -1.0), 1.0)
        pg = max(pg, abs(step))
        free[i] = not ((z[i] <= -1.0 + 1e-10 and g[i] > 0.0)
                       or (z[i] >= 1.0 - 1e-10 and g[i] < 0.0))
    slope = 0.0
    for i in range(n):
        acc = 0.0
        if free[i]:
            for j in range(n):
                if free[j]:
                    acc -= h[i, j] * g[j]
        d[i] = acc
        slope += g[i] * acc
    return pg, slope


@nb.njit(cache=True)
def _bfgs_update(h: np.ndarray, s: np.ndarray, y: np.ndarray, fresh: bool) -> bool:
    """Inverse-Hessian BFGS update in place (skipped unless s.y > 0); a fresh H is first
    rescaled to s.y / y.y (Nocedal & Wright eq 6.20). Returns whether H was updated."""
    n = s.shape[0]
    sy = 0.0
    yy = 0.0
    for i in range(n):
        sy += s[i] * y[i]
        yy += y[i] * y[i]
    if sy <= 1e-12:
        return False
    if fresh:
        h[:, :] = 0.0
        for i in range(n):
            h[i, i] = sy / yy
    rho = 1.0 / sy
    # Plain loops, not BLAS: at n = 16 a threaded BLAS only adds contention on a busy machine.
    hy = np.zeros(n)
    yhy = 0.0
    for i in range(n):
        for j in range(n):
            hy[i] += h[i, j] * y[j]
        yhy += y[i] * hy[i]
    for i in range(n):
        for j in range(n):
            h[i, j] += (rho * rho * yhy + rho) * s[i] * s[j] - rho * (hy[i] * s[j] + s[i] * hy[j])
    return True


def projected_bfgs(z0: np.ndarray, max_iter: int, gtol: float, ftol: float, args: tuple
                   ) -> tuple[np.ndarray, float, int, int, int]:
    """Projected quasi-Newton (dense BFGS with Bertsekas' active-set projection) on [-1, 1]^n.

    The cost, gradient and the linear algebra are compiled; this loop only sequences them (a
    compiled loop around :func:`objective` doubled the first-use compile time for ~0.5 ms per
    solve, see docs/mpc-solver.md). Returns (z, J, iterations, evaluations, status) with
    status 0 = projected gradient below gtol, 1 = relative reduction below ftol,
    2 = iteration cap, 3 = line search stalled.
    """
    n = z0.shape[0]
    z = np.minimum(np.maximum(np.asarray(z0, dtype=np.float64), -1.0), 1.0)
    f, g, _ = objective(z, *args, True)
    nfev = 1
    gmax = float(np.max(np.abs(g)))
    scale0 = 0.2 / gmax if gmax > 0.2 else 1.0  # the first step moves at most 0.2 of the box
    h = np.eye(n) * scale0
    fresh = True
    d = np.zeros(n)
    status = 2
    it = 0
    while it < max_iter:
        pg, slope = _direction(z, g, h, d)
        if pg < gtol:
            status = 0
            break
        if slope >= 0.0:  # not a descent direction: restart from steepest descent
            h = np.eye(n) * scale0
            fresh = True
            _direction(z, g, h, d)
        alpha = 1.0
        accepted = False
        for _ in range(30):  # Armijo backtracking along the projection arc
            zn = np.minimum(np.maximum(z + alpha * d, -1.0), 1.0)
            fn, gn, _ = objective(zn, *args, True)
            nfev += 1
            if math.isfinite(fn) and fn <= f + 1e-4 * float(g @ (zn - z)):
                accepted = True
                break
            alpha *= 0.5
        it += 1
        if not accepted:
            if fresh:
                status = 3
                break
            h = np.eye(n) * scale0
            fresh = True
            continue
        f_old = f
        if _bfgs_update(h, zn - z, gn - g, fresh):
            fresh = False
        z, f, g = zn, fn, gn
        if f_old - f <= ftol * max(abs(f_old), abs(f), 1.0):
            status = 1
            break
    return z, f, it, nfev, status


def evaluate(z: np.ndarray, args: tuple) -> tuple[float, np.ndarray]:
    """J(z) and its terms [eff, fol, per, col, min_eta]; fills the ``states`` in ``args``."""
    f, _, terms = objective(np.ascontiguousarray(z, dtype=np.float64), *args, False)
    return f, terms


STATUS_TEXT = ("converged: projected gradient < gtol", "converged: relative reduction < ftol",
               "stopped: iteration limit", "stopped: line search stalled")


@dataclass
class SolveResult:
    z: np.ndarray
    cost: float
    iterations: int
    evaluations: int
    status: str
    success: bool


class ProjectedBfgsSolver:
    """The compiled projected BFGS (default)."""

    name = "projected-bfgs"

    def __init__(self, max_iterations: int, ftol: float, gtol: float) -> None:
        self.max_iterations, self.ftol, self.gtol = max_iterations, ftol, gtol

    def solve(self, args: tuple, z0: np.ndarray) -> SolveResult:
        z, f, it, nfev, status = projected_bfgs(z0, self.max_iterations, self.gtol, self.ftol,
                                                args)
        ok = bool(np.all(np.isfinite(z)) and np.isfinite(f))
        return SolveResult(z=z, cost=float(f), iterations=int(it), evaluations=int(nfev),
                           status=STATUS_TEXT[status], success=ok)


class _ScipySolver:
    """A scipy.optimize method on the same compiled objective and exact gradient, box [-1, 1]."""

    name = "scipy"
    method = ""

    def __init__(self, max_iterations: int, ftol: float, gtol: float) -> None:
        self.options = self._options(max_iterations, ftol, gtol)

    def _options(self, max_iterations: int, ftol: float, gtol: float) -> dict:
        raise NotImplementedError

    def solve(self, args: tuple, z0: np.ndarray) -> SolveResult:
        def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
            f, g, _ = objective(np.asarray(z, dtype=np.float64), *args, True)
            return f, g

        res = minimize(fun, np.clip(z0, -1.0, 1.0), jac=True, method=self.method,
                       bounds=[(-1.0, 1.0)] * z0.size, options=self.options)
        ok = bool(np.all(np.isfinite(res.x)) and np.isfinite(res.fun))
        return SolveResult(z=np.asarray(res.x, dtype=float), cost=float(res.fun),
                           iterations=int(res.nit), evaluations=int(res.nfev),
                           status=str(res.message), success=ok)


class LbfgsbSolver(_ScipySolver):
    """scipy's L-BFGS-B (kept for the comparison in docs/mpc-solver.md)."""

    name = "scipy-lbfgsb"
    method = "L-BFGS-B"

    def _options(self, max_iterations: int, ftol: float, gtol: float) -> dict:
        return {"maxiter": max_iterations, "ftol": ftol, "gtol": gtol, "maxls": 20}


class SlsqpSolver(_ScipySolver):
    """scipy's SLSQP (sequential least squares QP, the closest relative of the paper's
    fmincon/sqp)."""

    name = "scipy-slsqp"
    method = "SLSQP"

    def _options(self, max_iterations: int, ftol: float, gtol: float) -> dict:
        # SLSQP's ftol is an absolute change of J; J is O(1-100) here.
        return {"maxiter": max_iterations, "ftol": max(ftol, 1e-10)}


SOLVERS = {"projected-bfgs": ProjectedBfgsSolver, "scipy-lbfgsb": LbfgsbSolver,
           "scipy-slsqp": SlsqpSolver}
