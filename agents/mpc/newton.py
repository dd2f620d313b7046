"""Projected Gauss-Newton for the MPC problem, min J(z) on [-1, 1]^n (``solver: newton``).

Each iteration builds the Gauss-Newton model of :func:`merge_agents.mpc.objective.objective_gn`
(exact gradient, Hessian model from forward sensitivities), solves the box-constrained QP

    min_d  g.d + 1/2 d.(H + mu I).d   s.t.  -1 <= z + d <= 1

exactly (:func:`box_qp`, a projected-Newton active-set method on the 16 variables), and accepts
z + alpha d by an Armijo line search (alpha = 1 first). mu is a Levenberg damping adapted from
the ratio of actual to predicted reduction. Stops when the projected gradient
||z - P(z - dJ/dz)||_inf (the box's first-order KKT residual) is at most ``gtol``.
docs/mpc-solver.md has the measurements.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_agents.mpc.objective import objective_gn
from merge_agents.mpc.problem import MPCProblem

# The small kernels below are inlined into newton_step (numba IR inlining): compiled and linked
# as separate functions they cost ~0.6 s more CPU on first use (measured).

# Status codes of :func:`newton_solve`.
CONVERGED, ITERATION_LIMIT, STALLED = 0, 2, 3


def projected_gradient(z: np.ndarray, g: np.ndarray) -> float:
    """||z - P(z - g)||_inf on [-1, 1]^n: zero exactly at a KKT point of the box problem."""
    return float(np.max(np.abs(z - np.clip(z - g, -1.0, 1.0))))


@nb.njit(cache=True, inline="always")
def _cholesky_factor(a: np.ndarray, idx: np.ndarray, nf: int, low: np.ndarray) -> bool:
    """Cholesky factor of a[idx, idx] (first ``nf`` indices) into ``low``; False if not PD."""
    for r in range(nf):
        for c in range(r + 1):
            acc = a[idx[r], idx[c]]
            for k in range(c):
                acc -= low[r, k] * low[c, k]
            if r == c:
                if acc <= 0.0 or not math.isfinite(acc):
                    return False
                low[r, r] = math.sqrt(acc)
            else:
                low[r, c] = acc / low[c, c]
    return True


@nb.njit(cache=True, inline="always")
def _cholesky_solve(a: np.ndarray, idx: np.ndarray, nf: int, rhs: np.ndarray,
                    low: np.ndarray, out: np.ndarray) -> bool:
    """Solve a[idx, idx] out = rhs (first ``nf`` indices) by Cholesky; False if not PD."""
    if not _cholesky_factor(a, idx, nf, low):
        return False
    for r in range(nf):  # L y = rhs
        acc = rhs[r]
        for k in range(r):
            acc -= low[r, k] * out[k]
        out[r] = acc / low[r, r]
    for r in range(nf - 1, -1, -1):  # L^T x = y
        acc = out[r]
        for k in range(r + 1, nf):
            acc -= low[k, r] * out[k]
        out[r] = acc / low[r, r]
    return True


@nb.njit(cache=True, inline="always")
def _qp_value(h: np.ndarray, g: np.ndarray, x: np.ndarray) -> float:
    n = x.shape[0]
    v = 0.0
    for r in range(n):
        acc = 0.0
        for c in range(n):
            acc += h[r, c] * x[c]
        v += x[r] * (g[r] + 0.5 * acc)
    return v


@nb.njit(cache=True, inline="always")
def box_qp(h: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray,
           max_iter: int) -> int:
    """min g.x + 1/2 x.h.x on lo <= x <= hi, h positive definite; ``x`` is the start and the
    result. Projected Newton (Bertsekas 1982; Tassa et al. 2014's boxQP): Newton steps on the
    variables not held at a bound by the gradient, projected Armijo search. Returns the
    iterations used, or -1 if the free block of ``h`` is not positive definite."""
    n = x.shape[0]
    grad = np.empty(n)
    idx = np.empty(n, dtype=np.int64)
    rhs = np.empty(n)
    sol = np.empty(n)
    low = np.empty((n, n))
    d = np.empty(n)
    xn = np.empty(n)
    gscale = 0.0
    for i in range(n):
        x[i] = min(max(x[i], lo[i]), hi[i])
        gscale = max(gscale, abs(g[i]))
    tol = 1e-13 * max(gscale, 1e-300)
    for it in range(max_iter):
        for r in range(n):
            acc = g[r]
            for c in range(n):
                acc += h[r, c] * x[c]
            grad[r] = acc
        nf = 0
        gmax = 0.0
        for i in range(n):
            held = (x[i] <= lo[i] and grad[i] > 0.0) or (x[i] >= hi[i] and grad[i] < 0.0)
            if not held:
                idx[nf] = i
                rhs[nf] = -grad[i]
                gmax = max(gmax, abs(grad[i]))
                nf += 1
        if nf == 0 or gmax <= tol:
            return it
        if not _cholesky_solve(h, idx, nf, rhs, low, sol):
            return -1
        d[:] = 0.0
        for k in range(nf):
            d[idx[k]] = sol[k]
        q0 = _qp_value(h, g, x)
        alpha = 1.0
        for _ in range(40):
            slope = 0.0
            for i in range(n):
                xn[i] = min(max(x[i] + alpha * d[i], lo[i]), hi[i])
                slope += grad[i] * (xn[i] - x[i])
            if _qp_value(h, g, xn) <= q0 + 0.1 * slope:
                break
            alpha *= 0.5
        moved = 0.0
        for i in range(n):
            moved = max(moved, abs(xn[i] - x[i]))
            x[i] = xn[i]
        if moved <= 1e-15:
            return it + 1
    return max_iter


@nb.njit(cache=True)
def newton_step(z: np.ndarray, g: np.ndarray, h: np.ndarray, mu: float, d: np.ndarray
                ) -> tuple[bool, float, float, float]:
    """The damped Newton step of one iteration, into ``d``: mu is raised until H + mu I is
    positive definite (the model's second-order curvature term can make H indefinite;
    Nocedal & Wright, Alg. 3.3), then the box QP on [-1 - z, 1 - z] is solved from d = 0.

    Returns (ok, mu used, slope g.d, reduction the undamped model predicts)."""
    n = z.shape[0]
    diag = 0.0
    for i in range(n):
        diag += h[i, i]
    mu_floor = 1e-6 * max(diag / n, 1e-6)
    b = np.empty((n, n))
    low = np.empty((n, n))
    every = np.arange(n)  # factor the whole matrix: is H + mu I positive definite?
    for _ in range(80):
        for r in range(n):
            for c in range(n):
                b[r, c] = h[r, c]
            b[r, r] += mu
        if _cholesky_factor(b, every, n, low):
            break
        mu = max(4.0 * mu, mu_floor)
    lo = np.empty(n)
    hi = np.empty(n)
    for r in range(n):
        lo[r] = -1.0 - z[r]
        hi[r] = 1.0 - z[r]
        d[r] = 0.0
    if box_qp(b, g, lo, hi, d, 50) < 0:
        return False, max(10.0 * mu, 1e3 * mu_floor), 0.0, 0.0
    slope = 0.0
    for i in range(n):
        slope += g[i] * d[i]
    return True, mu, slope, -_qp_value(h, g, d)


def newton_solve(z0: np.ndarray, prob: MPCProblem, max_iter: int, gtol: float,
                 max_failures: int) -> tuple[np.ndarray, float, int, int, int, float]:
    """Projected Gauss-Newton from ``z0`` (clipped to the box).

    Returns (z, J, iterations, evaluations, status, projected gradient) with status
    CONVERGED (projected gradient <= gtol), ITERATION_LIMIT, or STALLED (more than
    ``max_failures`` consecutive full steps rejected, or no decrease even with heavy damping).

    The loop is Python around compiled kernels: compiling it would re-optimise the whole
    cost tree into it once more (about twice the first-use compile time) to save ~10 us per
    iteration."""
    n = z0.shape[0]
    z = np.clip(np.asarray(z0, dtype=np.float64), -1.0, 1.0)
    g, h = np.empty(n), np.empty((n, n))
    gn, hn = np.empty(n), np.empty((n, n))
    d = np.empty(n)
    f, _ = objective_gn(z, prob, True, g, h)
    nfev = 1
    mu = 0.0
    status = ITERATION_LIMIT
    it = 0
    failures = 0  # consecutive rejected full steps
    pg = projected_gradient(z, g)
    while True:
        if pg <= gtol:
            status = CONVERGED
            break
        if it >= max_iter:
            break
        it += 1
        ok, mu, slope, pred = newton_step(z, g, h, mu, d)
        if not ok:
            continue
        mu_floor = 1e-6 * max(float(np.trace(h)) / n, 1e-6)
        zn = np.clip(z + d, -1.0, 1.0)
        fn, _ = objective_gn(zn, prob, True, gn, hn)
        nfev += 1
        # Armijo, or, near the solution, no change J can resolve: the model's predicted
        # reduction is below J's rounding (~1e-16 |J|; the Hessian's eigenvalues reach 1e6, so
        # a step that meets gtol = 1e-4 may lower J by 1e-12 of |J|). Without the second test
        # such steps are "failures" and the solve stops just above the tolerance.
        noise = 1e-13 * max(abs(f), 1.0)
        if math.isfinite(fn) and (fn <= f + 1e-4 * slope or (pred <= noise and fn <= f + noise)):
            failures = 0
            rho = (f - fn) / pred if pred > 0.0 else 0.0
            if rho > 0.75:
                mu = 0.0 if mu <= mu_floor else mu / 4.0
            elif rho < 0.25:
                mu = max(4.0 * mu, mu_floor)
            # The slope at the new point tells the curvature of J along d. Where the model
            # overestimates it (its step is too short, e.g. at a crawl, where the dynamics'
            # own curvature matters), one extrapolated trial at the secant minimiser.
            slope1 = float(gn @ d)
            curv = slope1 - slope
            if slope1 < 0.0 and curv > 0.0 and -slope / curv > 1.5:
                zx = np.clip(z + min(-slope / curv, 4.0) * d, -1.0, 1.0)
                fx, _ = objective_gn(zx, prob, True, g, h)
                nfev += 1
                if math.isfinite(fx) and fx < fn:
                    z, f = zx, fx
                    pg = projected_gradient(z, g)
                    continue
            z, f = zn, fn
            g, gn = gn, g
            h, hn = hn, h
            pg = projected_gradient(z, g)
            continue
        # The full step failed. Repeatedly so, the model is wrong at every scale it is tried
        # on: z sits on a kink or jump of J (region switches, max(0, .)), where no step
        # reaches the tolerance; stop rather than spend the cap on line searches.
        failures += 1
        if failures > max_failures:
            status = STALLED
            break
        # Backtrack on J alone, then take the model at the new point.
        # (Plain halving: on the benchmark's problems it keeps larger steps, and converges
        # more often, than a quadratic interpolation of J along d.)
        alpha = 0.5
        accepted = False
        for _ in range(12):
            zn = z + alpha * d
            fn, _ = objective_gn(zn, prob, False, gn, hn)
            nfev += 1
            if math.isfinite(fn) and fn <= f + 1e-4 * alpha * slope:
                accepted = True
                break
            alpha *= 0.5
        mu = max(4.0 * mu, mu_floor)
        if not accepted:
            if mu > 1e12 * mu_floor:
                status = STALLED
                break
            mu = max(10.0 * mu, mu_floor * 1e3)
            continue
        f, _ = objective_gn(zn, prob, True, g, h)
        nfev += 1
        z = zn
        pg = projected_gradient(z, g)
    return z, float(f), it, nfev, status, float(pg)
