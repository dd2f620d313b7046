"""The MPC's solvers, one interface: ``solve(problem, z0) -> SolveResult``.

* ``newton`` (default): projected Gauss-Newton with a box QP per iteration
  (agents/mpc/newton.py), converging to a projected-gradient tolerance;
* ``bfgs``: projected dense BFGS on the adjoint gradient (this module), for comparison;
* ``scipy-lbfgsb``, ``scipy-slsqp``: scipy's methods on the same compiled objective.

All work on z in [-1, 1]^(2M), the normalised block inputs (agents/mpc/objective.py).
:func:`make_solver` builds one from an :class:`merge_agents.mpc.config.MPCConfig`.
docs/mpc-solver.md has the measurements behind the choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from merge_agents.mpc.config import SOLVER_NAMES, BfgsSettings, MPCConfig, NewtonSettings
from merge_agents.mpc.newton import CONVERGED, newton_solve, projected_gradient
from merge_agents.mpc.objective import CostTerms, objective, objective_gn
from merge_agents.mpc.problem import MPCProblem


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


def projected_bfgs(z0: np.ndarray, max_iter: int, gtol: float, ftol: float,
                   prob: MPCProblem) -> tuple[np.ndarray, float, np.ndarray, int, int, int]:
    """Projected quasi-Newton (dense BFGS with Bertsekas' active-set projection) on [-1, 1]^n.

    The cost, gradient and the linear algebra are compiled; this loop only sequences them (a
    compiled loop around :func:`objective` doubled the first-use compile time for ~0.5 ms per
    solve, see docs/mpc-solver.md). Returns (z, J, dJ/dz, iterations, evaluations, status) with
    status 0 = projected gradient below gtol, 1 = relative reduction below ftol,
    2 = iteration cap, 3 = line search stalled.
    """
    n = z0.shape[0]
    z = np.minimum(np.maximum(np.asarray(z0, dtype=np.float64), -1.0), 1.0)
    f, g, _ = objective(z, prob, True)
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
            fn, gn, _ = objective(zn, prob, True)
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
    return z, f, g, it, nfev, status


def evaluate(z: np.ndarray, prob: MPCProblem) -> tuple[float, CostTerms]:
    """J(z) and its :class:`merge_agents.mpc.objective.CostTerms`; fills ``prob.states``.
    (Through the Newton kernel without its model: the default solver's only compiled entry
    point.)"""
    f, terms = objective_gn(np.ascontiguousarray(z, dtype=np.float64), prob, False,
                            np.empty(0), np.empty((0, 0)))
    return f, terms


@dataclass
class SolveResult:
    """One solve. ``converged``: the solver's own tolerance was met before its iteration cap
    (for every solver, ``projected_gradient`` is ||z - P(z - dJ/dz)||_inf at the result)."""

    z: np.ndarray
    cost: float
    iterations: int
    evaluations: int
    status: str
    success: bool  # a finite result the policy may use
    converged: bool = False
    projected_gradient: float = math.nan


def _result(z: np.ndarray, f: float, it: int, nfev: int, status: str, converged: bool,
            pg: float) -> SolveResult:
    z = np.asarray(z, dtype=np.float64)
    ok = bool(np.all(np.isfinite(z)) and math.isfinite(f))
    return SolveResult(z=z, cost=float(f), iterations=int(it), evaluations=int(nfev),
                       status=status, success=ok, converged=bool(converged and ok),
                       projected_gradient=float(pg))


NEWTON_STATUS = {0: "converged: projected gradient <= gtol", 2: "stopped: iteration limit",
                 3: "stopped: repeated step failures (kink of J)"}


class NewtonSolver:
    """Projected Gauss-Newton with a box QP per iteration (agents/mpc/newton.py)."""

    name = "newton"

    def __init__(self, settings: NewtonSettings) -> None:
        self.settings = settings

    def solve(self, prob: MPCProblem, z0: np.ndarray) -> SolveResult:
        s = self.settings
        z, f, it, nfev, status, pg = newton_solve(np.ascontiguousarray(z0, dtype=np.float64),
                                                  prob, s.max_iterations, s.gtol,
                                                  s.max_failed_steps)
        return _result(z, f, it, nfev, NEWTON_STATUS[status], status == CONVERGED, pg)


BFGS_STATUS = ("converged: projected gradient < gtol", "converged: relative reduction < ftol",
               "stopped: iteration limit", "stopped: line search stalled")


class ProjectedBfgsSolver:
    """The compiled projected BFGS (``solver: bfgs``)."""

    name = "bfgs"

    def __init__(self, settings: BfgsSettings) -> None:
        self.settings = settings

    def solve(self, prob: MPCProblem, z0: np.ndarray) -> SolveResult:
        s = self.settings
        z, f, g, it, nfev, status = projected_bfgs(z0, s.max_iterations, s.gtol, s.ftol, prob)
        return _result(z, f, it, nfev, BFGS_STATUS[status], status in (0, 1),
                       projected_gradient(z, g))


class _ScipySolver:
    """A scipy.optimize method on the same compiled objective and exact gradient, box [-1, 1]."""

    name = "scipy"
    method = ""

    def __init__(self, settings: BfgsSettings) -> None:
        self.settings = settings
        self.options = self._options(settings.max_iterations, settings.ftol, settings.gtol)

    def _options(self, max_iterations: int, ftol: float, gtol: float) -> dict:
        raise NotImplementedError

    def solve(self, prob: MPCProblem, z0: np.ndarray) -> SolveResult:
        def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
            f, g, _ = objective(np.asarray(z, dtype=np.float64), prob, True)
            return f, g

        from scipy.optimize import minimize  # ~0.25 s to import: only for the scipy solvers

        res = minimize(fun, np.clip(z0, -1.0, 1.0), jac=True, method=self.method,
                       bounds=[(-1.0, 1.0)] * z0.size, options=self.options)
        # scipy's success: a tolerance met (its status 0), not the iteration cap.
        x = np.asarray(res.x, dtype=np.float64)
        return _result(x, res.fun, res.nit, res.nfev, str(res.message), bool(res.success),
                       projected_gradient(x, np.asarray(res.jac, dtype=np.float64)))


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


Solver = NewtonSolver | ProjectedBfgsSolver | LbfgsbSolver | SlsqpSolver
SOLVERS: dict[str, type] = {"newton": NewtonSolver, "bfgs": ProjectedBfgsSolver,
                            "scipy-lbfgsb": LbfgsbSolver, "scipy-slsqp": SlsqpSolver}
assert tuple(SOLVERS) == SOLVER_NAMES


def make_solver(name: str, config: MPCConfig) -> Solver:
    """Solver ``name`` (one of :data:`merge_agents.mpc.config.SOLVER_NAMES`) with its settings from
    ``config`` (``config.newton`` for newton, ``config.bfgs`` for the others)."""
    if name not in SOLVERS:
        raise ValueError(f"solver must be one of {list(SOLVER_NAMES)}, got {name!r}")
    return SOLVERS[name](config.newton if name == "newton" else config.bfgs)
