"""The Newton solver's model and kernels: every derivative it uses against finite
differences, the box QP against its optimality conditions, convergence to the tolerance."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from merge_agents.mpc import MPCPolicy, load_mpc_config
from merge_agents.mpc.cost import (
    N_RESIDUALS,
    barrier,
    barrier_curvature,
    collision_eta,
    curvature_residual_hessian,
    effort_cost,
    effort_hessian,
    tracking_residuals,
)
from merge_agents.mpc.model import rollout
from merge_agents.mpc.newton import box_qp, newton_solve, projected_gradient
from merge_agents.mpc.objective import decode_inputs, objective, objective_gn

TARGETS = [{"x": -8.0, "y": 7.0, "vx": 15.0, "vy": 0.0, "heading": 0.0},
           {"x": 20.0, "y": 7.1, "vx": 12.0, "vy": 0.0, "heading": 0.0}]
STATES = [
    [9.3, 0.01, 0.0, 0.3, -15.5, 0.5 * math.pi],    # road zeta, approaching the turn
    [4.5, 0.0, -0.6, 2.0, 4.4, 0.9],                 # in the turn
    [8.0, 0.1, -0.2, 12.0, 7.3, 0.05],               # road gamma, just merged
    [0.3, 0.0, 0.0, 0.0, -1.0, 0.5 * math.pi],       # nearly stopped before C1
    [16.5, 0.0, 0.0, -1.0, 7.0, 0.0],                # over the limit, 7 m ahead of target 1:
                                                     # overspeed residual and directional switch
]


@pytest.fixture(params=["directional", "symmetric"])
def policy(request: pytest.FixtureRequest) -> MPCPolicy:
    """The default MPC with each braking-space reading of the controller's safe region (the
    default, directional, one adds d d_l / d dl through the switch to d eta / d s)."""
    return MPCPolicy(None, dataclasses.replace(load_mpc_config(),
                                               braking_space=request.param))


def _z(seed: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.6, 0.6, 16)


@pytest.mark.parametrize("x0", STATES)
def test_sensitivity_gradient_is_exact(policy: MPCPolicy, x0: list[float]) -> None:
    """objective_gn's gradient (forward sensitivities) equals central differences of J and
    the adjoint gradient of objective."""
    prob = policy._problem(np.array(x0), TARGETS, 0.05)
    z = _z()
    g, h = np.empty(16), np.empty((16, 16))
    f, _ = objective_gn(z, prob, True, g, h)
    f_adj, g_adj, terms_adj = objective(z, prob, True)
    f_only, terms_only = objective_gn(z, prob, False, np.empty(0), np.empty((0, 0)))
    assert f == f_adj == f_only
    np.testing.assert_array_equal(terms_only, terms_adj)
    fd = np.array([(objective(z + e, prob, False)[0] - objective(z - e, prob, False)[0]) / 2e-6
                   for e in np.eye(16) * 1e-6])
    scale = max(1.0, np.max(np.abs(fd)))
    assert np.max(np.abs(g - fd)) <= 1e-5 * scale
    assert np.max(np.abs(g - g_adj)) <= 1e-9 * scale


def _sampled(prob, z: np.ndarray) -> np.ndarray:
    states = np.zeros_like(prob.states)
    u = decode_inputs(z, prob.u_low, prob.u_high)
    rollout(prob.x0, u, prob.params, prob.dt, prob.n_steps, prob.block_len, states)
    return states[::prob.every]


def _eta(prob, s: np.ndarray, n: int, j: int) -> float:
    return collision_eta(s, prob.t_means[j, n, 0], prob.t_means[j, n, 1], prob.t_heading[j],
                         prob.t_speed[j], prob.t_pll[j, n], prob.t_pcc[j, n], prob.cost_params[0],
                         np.empty(6))


@pytest.mark.parametrize("x0", STATES)
def test_gauss_newton_model_is_built_from_exact_pieces(policy: MPCPolicy,
                                                       x0: list[float]) -> None:
    """The model equals its definition assembled from finite differences through the whole
    rollout: effort Hessian + 2 J_r^T J_r (residuals) + 2 r_1 S^T K S (curvature residual)
    + w h''(eta) J_eta^T J_eta (barrier), J_* = d(*)/dz by central differences."""
    prob = policy._problem(np.array(x0), TARGETS, 0.05)
    cp = prob.cost_params[0]  # the record the kernels read
    named = policy.cost_params
    z = _z()
    g, h = np.empty(16), np.empty((16, 16))
    objective_gn(z, prob, True, g, h)
    eps = 1e-6
    plus = [_sampled(prob, z + e) for e in np.eye(16) * eps]
    minus = [_sampled(prob, z - e) for e in np.eye(16) * eps]
    base = _sampled(prob, z)
    ref = np.zeros((16, 16))
    hu = np.empty((16, 16))
    effort_hessian(decode_inputs(z, prob.u_low, prob.u_high), prob.prev_delta, prob.prev_force,
                   cp, hu)
    scale = np.tile(0.5 * (prob.u_high - prob.u_low), 8)
    ref += hu * np.outer(scale, scale)
    r, dr = np.empty(N_RESIDUALS), np.empty((N_RESIDUALS, 6))
    k3 = np.empty((3, 3))
    for n in range(1, 17):
        jr = np.zeros((N_RESIDUALS, 16))
        sens = np.zeros((6, 16))
        for c in range(16):
            tracking_residuals(plus[c][n], cp, r, dr)
            rp = r.copy()
            tracking_residuals(minus[c][n], cp, r, dr)
            jr[:, c] = (rp - r) / (2 * eps)
            sens[:, c] = (plus[c][n] - minus[c][n]) / (2 * eps)
        ref += 2.0 * jr.T @ jr
        tracking_residuals(base[n], cp, r, dr)
        curvature_residual_hessian(base[n], cp, k3)
        ref += 2.0 * r[1] * sens[:3].T @ k3 @ sens[:3]
        for j in range(len(TARGETS)):
            eta = _eta(prob, base[n], n, j)
            d2h = barrier_curvature(eta, named.barrier_p, named.barrier_c, named.barrier_d)
            je = np.array([(_eta(prob, plus[c][n], n, j) - _eta(prob, minus[c][n], n, j))
                           / (2 * eps) for c in range(16)])
            ref += named.w_col * prob.col_w[n - 1] * max(d2h, 0.0) * np.outer(je, je)
    np.testing.assert_allclose(h, h.T, rtol=0, atol=1e-9 * np.max(np.abs(h)))
    assert np.max(np.abs(h - ref)) <= 1e-5 * np.max(np.abs(ref))


def test_barrier_curvature_is_the_derivative_of_its_slope() -> None:
    p, c, d = 5.0, 0.5, 0.1
    for eta in (0.05, 0.3, 0.5, 0.9, 1.0, 1.7, 3.0, 8.0):
        fd = (barrier(eta + 1e-7, p, c, d)[1] - barrier(eta - 1e-7, p, c, d)[1]) / 2e-7
        assert barrier_curvature(eta, p, c, d) == pytest.approx(fd, rel=1e-5)
    # Not convex everywhere (h'' < 0 for eta in (0.73, 1.05) with these P, c, d): the model
    # keeps max(h'', 0), see test_gauss_newton_model_is_built_from_exact_pieces.
    assert barrier_curvature(0.9, p, c, d) < 0.0 < barrier_curvature(1.7, p, c, d)


def test_curvature_residual_hessian_matches_finite_differences(policy: MPCPolicy) -> None:
    cp = policy.cost_params.record()[0]
    rng = np.random.default_rng(4)
    for _ in range(20):
        s = np.array([rng.uniform(0.0, 15.0), rng.uniform(-1, 1), rng.uniform(-1, 1),
                      rng.uniform(-3, 3), rng.uniform(-20, -2), 1.5])  # road zeta
        k3 = np.empty((3, 3))
        curvature_residual_hessian(s, cp, k3)
        fd = np.zeros((3, 3))
        for q in range(3):
            e = np.zeros(6)
            e[q] = 1e-6
            r = np.empty(N_RESIDUALS)
            dp, dm = np.empty((N_RESIDUALS, 6)), np.empty((N_RESIDUALS, 6))
            tracking_residuals(s + e, cp, r, dp)
            tracking_residuals(s - e, cp, r, dm)
            fd[:, q] = (dp[1, :3] - dm[1, :3]) / 2e-6
        np.testing.assert_allclose(k3, fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd)))


@pytest.mark.parametrize("steer_change", [False, True])
@pytest.mark.parametrize("input_terms", [False, True])
def test_effort_hessian_matches_finite_differences(policy: MPCPolicy, steer_change: bool,
                                                   input_terms: bool) -> None:
    """The effort's Hessian, and with ``input_terms`` the soft longitudinal-acceleration,
    jerk and steering-rate bounds (active on several blocks here: +-6 kN is +-5.4 m/s^2, the
    force and steer change by 1.6 kN and 0.1 rad per block, against 2.40 m/s^3 x 0.2 s and
    0.3 rad/s x 0.2 s), against central differences of the exact gradient."""
    named = policy.cost_params._replace(steer_change=steer_change)
    if input_terms:
        named = named._replace(w_lon_accel=10.0, lon_accel_min=-3.5, lon_accel_max=2.0,
                               w_lon_jerk=5.0, lon_jerk_max=2.4, w_steer_rate=100.0,
                               steer_rate=0.3)
    cp = named.record()[0]
    u = np.column_stack([np.linspace(-5000, 6000, 8), np.linspace(-0.4, 0.3, 8)])
    u[3] = [-6000.0, 0.2]  # a jump: both rate terms active on blocks 3 and 4
    prev_delta, prev_force = 0.05, -4000.0
    hu = np.empty((16, 16))
    effort_hessian(u, prev_delta, prev_force, cp, hu)
    fd = np.zeros((16, 16))
    steps = np.tile([1.0, 1e-4], 8)
    for c in range(16):
        up, um = u.copy().reshape(-1), u.copy().reshape(-1)
        up[c] += steps[c]
        um[c] -= steps[c]
        gp, gm = np.zeros((8, 2)), np.zeros((8, 2))
        effort_cost(up.reshape(8, 2), prev_delta, prev_force, cp, gp)
        effort_cost(um.reshape(8, 2), prev_delta, prev_force, cp, gm)
        fd[:, c] = (gp.reshape(-1) - gm.reshape(-1)) / (2 * steps[c])
    np.testing.assert_allclose(hu, fd, rtol=1e-6, atol=1e-12)
    # And the gradient against differences of the value.
    g = np.zeros((8, 2))
    effort_cost(u, prev_delta, prev_force, cp, g)
    for c in range(16):
        up, um = u.copy().reshape(-1), u.copy().reshape(-1)
        up[c] += steps[c]
        um[c] -= steps[c]
        fd_g = (effort_cost(up.reshape(8, 2), prev_delta, prev_force, cp, np.zeros((8, 2)))
                - effort_cost(um.reshape(8, 2), prev_delta, prev_force, cp, np.zeros((8, 2)))
                ) / (2 * steps[c])
        assert g.reshape(-1)[c] == pytest.approx(fd_g, rel=1e-6, abs=1e-9)


def test_box_qp_meets_the_kkt_conditions() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.normal(size=(16, 16))
        h = a @ a.T + 0.1 * np.eye(16)
        g = rng.normal(size=16) * 10
        lo, hi = -rng.uniform(0, 1, 16), rng.uniform(0, 1, 16)
        x = np.zeros(16)
        assert box_qp(h, g, lo, hi, x, 100) >= 0
        grad = g + h @ x
        assert np.all(x >= lo) and np.all(x <= hi)
        free = (x > lo + 1e-12) & (x < hi - 1e-12)
        assert np.all(np.abs(grad[free]) <= 1e-8 * np.max(np.abs(g)))
        assert np.all(grad[x <= lo + 1e-12] >= -1e-8) and np.all(grad[x >= hi - 1e-12] <= 1e-8)


def test_box_qp_reports_an_indefinite_matrix() -> None:
    h = np.diag([1.0, -1.0])
    assert box_qp(h, np.array([1.0, 1.0]), -np.ones(2), np.ones(2), np.zeros(2), 10) == -1


@pytest.mark.parametrize("x0", [STATES[0], STATES[3]])
def test_newton_converges_to_the_tolerance(policy: MPCPolicy, x0: list[float]) -> None:
    """From the coasting start, to ||z - P(z - g)|| <= gtol (a KKT point of the box problem:
    the problem is not convex, so which local minimum depends on the start), descending; with
    the default configuration. (STATES[1] and STATES[2] from this start end on a kink or jump
    of J where no solver here gets the projected gradient below 1: docs/mpc-solver.md; with the
    default barrier STATES[1]'s plan ends with a sample on v_cap's jump at C2, where J changes
    by 68 for a 1e-5 change of z.)"""
    if policy.config.braking_space != "directional":
        pytest.skip("the default configuration only")
    prob = policy._problem(np.array(x0), TARGETS[1:], 0.0)
    z0 = policy._initial_guess()
    f0, _, _ = objective(z0, prob, False)
    # 1e-5, ten times below the default gtol: at 1e-6 the last digits of J's rounding decide
    # whether the final steps are accepted (measured: 9e-7 to 2e-6 across refactorings).
    z, f, it, nfev, status, pg = newton_solve(z0, prob, 60, 1e-5, 1000)
    assert status == 0 and pg <= 1e-5 and 1 <= it <= 60 and nfev >= it
    assert np.all(np.abs(z) <= 1.0) and f < f0
    _, g, _ = objective(z, prob, True)
    assert projected_gradient(z, g) == pytest.approx(pg, rel=1e-6, abs=1e-12)
    assert f == pytest.approx(objective(z, prob, False)[0], rel=1e-12)


def test_overspeed_residual_matches_finite_differences(policy: MPCPolicy) -> None:
    """r_4 = sqrt(w_overspeed) max(0, |v| - v_limit) and d r_4 / d s, over and under 15 m/s
    on road gamma (the soft speed limit the Gauss-Newton model carries as a residual)."""
    cp = policy.cost_params.record()[0]
    r, dr = np.empty(N_RESIDUALS), np.empty((N_RESIDUALS, 6))
    rp, dp = np.empty(N_RESIDUALS), np.empty((N_RESIDUALS, 6))
    for v in (12.0, 15.5, 17.0):
        s = np.array([v, 0.3, 0.01, 20.0, 7.1, 0.0])
        tracking_residuals(s, cp, r, dr)
        over = max(0.0, math.hypot(v, 0.3) - 15.0)
        assert r[4] == pytest.approx(math.sqrt(policy.cost_params.w_overspeed) * over)
        for q in range(6):
            e = np.zeros(6)
            e[q] = 1e-6
            tracking_residuals(s + e, cp, rp, dp)
            hi = rp[4]
            tracking_residuals(s - e, cp, rp, dp)
            assert dr[4, q] == pytest.approx((hi - rp[4]) / 2e-6, rel=1e-6, abs=1e-6)
