"""The MPC's prediction model and cost: same dynamics as the env, exact gradients."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from merge_agents.mpc import MPCPolicy, load_mpc_config
from merge_agents.mpc.cost import barrier, safe_region_eta
from merge_agents.mpc.model import derivative_jacobian, rollout
from merge_agents.mpc.params import CostParams
from merge_env import safety
from merge_env.dynamics import VehicleParams, derivatives, euler_step, v1_vehicle
from merge_env.road_map import RoadMap

P = VehicleParams().as_array()


@pytest.fixture(params=["directional", "symmetric"])
def policy(request: pytest.FixtureRequest) -> MPCPolicy:
    """The default MPC with each braking-space reading of the controller's safe region."""
    return MPCPolicy(None, dataclasses.replace(load_mpc_config(), braking_space=request.param))


def _fd_jacobian(x: np.ndarray, u: np.ndarray, p: np.ndarray = P
                 ) -> tuple[np.ndarray, np.ndarray]:
    jx, ju = np.zeros((6, 6)), np.zeros((6, 2))
    for k in range(6):
        h = 1e-6
        e = np.zeros(6)
        e[k] = h
        jx[:, k] = (derivatives(x + e, u, p) - derivatives(x - e, u, p)) / (2 * h)
    for k, h in ((0, 1e-3), (1, 1e-7)):
        e = np.zeros(2)
        e[k] = h
        ju[:, k] = (derivatives(x, u + e, p) - derivatives(x, u - e, p)) / (2 * h)
    return jx, ju


# The paper's car (linear tyres, front brakes), RightTurn-v1's (Fiala tyres, brake balance
# 0.65, mu = 1) and v1's car with the linear prediction tyre (prediction_tyre: linear).
VEHICLES = {"v0": VehicleParams(), "v1": v1_vehicle(),
            "v1-linear": dataclasses.replace(v1_vehicle(), tyre_model="linear")}


def _near_a_kink(x: np.ndarray, u: np.ndarray, veh: VehicleParams) -> bool:
    """Whether a front or rear braking demand is within 1 % of its tyre's mu F_z, where the
    Fiala tyre's longitudinal clip (a kink) and the vanishing lateral capacity (d F_max /
    d F_l -> inf) make central differences meaningless."""
    if veh.tyre_model != "fiala" or u[0] >= 0.0:
        return False
    fe = u[0] * math.tanh(max(x[0], 0.0) / veh.v_brake)
    fzf, fzr = veh.static_loads
    for share, fz in ((veh.brake_balance, fzf), (1.0 - veh.brake_balance, fzr)):
        if abs(abs(share * fe) - veh.mu * fz) < 0.01 * veh.mu * fz:
            return True
    return False


@pytest.mark.parametrize("name", sorted(VEHICLES))
def test_jacobian_matches_finite_differences_of_env_dynamics(name: str) -> None:
    veh = VEHICLES[name]
    p = veh.as_array()
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(300):
        # Includes the slow range (regularised slip, braking fade), braking forces and, on
        # v1, saturated tyres (large slip, full braking).
        x = np.array([rng.uniform(0.05, 16.0), rng.uniform(-1.5, 1.5), rng.uniform(-1.0, 1.0),
                      rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi)])
        u = np.array([rng.uniform(veh.force_min, veh.force_max),
                      rng.uniform(-veh.steer_max, veh.steer_max)])
        if _near_a_kink(x, u, veh):
            continue
        jx, ju = np.zeros((6, 6)), np.zeros((6, 2))
        derivative_jacobian(x, u, p, jx, ju)
        fx, fu = _fd_jacobian(x, u, p)
        np.testing.assert_allclose(jx, fx, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(ju, fu, rtol=1e-4, atol=1e-7)
        checked += 1
    assert checked >= 250


def test_rollout_is_the_env_euler_step() -> None:
    x0 = np.array([9.3, 0.01, 0.0, 0.3, -15.5, 0.5 * math.pi])
    u = np.column_stack([np.linspace(-6000, 6000, 8), np.linspace(-0.3, 0.2, 8)])
    states = np.zeros((321, 6))
    rollout(x0, u, P, 0.005, 320, 40, states)
    x = x0.copy()
    for i in range(320):
        x = euler_step(x, u[i // 40], P, 0.005)
    np.testing.assert_array_equal(states[-1], x)


@pytest.mark.parametrize("x0", [
    [9.3, 0.01, 0.0, 0.3, -15.5, 0.5 * math.pi],    # road zeta, approaching the turn
    [4.5, 0.0, -0.6, 2.0, 4.4, 0.9],                 # in the turn
    [8.0, 0.1, -0.2, 12.0, 7.3, 0.05],               # road gamma, just merged
    [0.3, 0.0, 0.0, 0.0, -1.0, 0.5 * math.pi],       # nearly stopped before C1
])
def test_objective_gradient_is_exact(policy: MPCPolicy, x0: list[float]) -> None:
    targets = [{"x": -8.0, "y": 7.0, "vx": 15.0, "vy": 0.0, "heading": 0.0},
               {"x": 20.0, "y": 7.1, "vx": 12.0, "vy": 0.0, "heading": 0.0}]
    args = policy._problem(np.array(x0), targets, 0.05)
    rng = np.random.default_rng(3)
    z = rng.uniform(-0.6, 0.6, 16)
    _, grad, _ = policy._objective(z, args, True)
    fd = np.zeros(16)
    for i in range(16):
        e = np.zeros(16)
        e[i] = 1e-6
        fd[i] = (policy._objective(z + e, args, False)[0]
                 - policy._objective(z - e, args, False)[0]) / 2e-6
    assert np.max(np.abs(grad - fd)) <= 1e-5 * max(1.0, np.max(np.abs(fd)))


def test_collision_term_uses_the_env_safe_region(policy: MPCPolicy) -> None:
    """The predicted eta is merge_env.safety's eta with the propagated 3-sigma axes (the
    symmetric reading; the directional one is checked by the tests below)."""
    if policy.config.braking_space != "symmetric":
        pytest.skip("symmetric region only")
    x0 = np.array([6.0, 0.0, 0.0, 0.0, -3.0, 0.5 * math.pi])
    target = {"x": -12.0, "y": 7.0, "vx": 15.0, "vy": 0.0, "heading": 0.0}
    args = policy._problem(x0, [target], 0.0)
    z = np.zeros(16)
    _, _, terms = policy._objective(z, args, False)
    states = policy._states[::20]
    cfg = policy.config
    etas = []
    for n in range(1, 17):
        p_ll, p_cc = 3.0 * n * 0.01, 0.707 * n * 0.01  # eq (20) with T = 0.1 s, P_0 = 0
        d_l, d_c = safety.safe_axes(p_ll, p_cc, 15.0, states[n, 0], cfg.target_half_length,
                                    cfg.target_half_width, cfg.ego_half_length,
                                    cfg.lateral_braking_space, cfg.reaction_time,
                                    policy.vehicle.max_decel, cfg.target_max_decel)
        etas.append(safety.eta(states[n, 3], states[n, 4], -12.0 + 1.5 * n, 7.0, 0.0, d_l, d_c))
    assert terms.min_eta == pytest.approx(min(etas), rel=1e-9)


def test_barrier_shape() -> None:
    p, c, d = 5.0, 0.5, 0.1
    values = [barrier(e, p, c, d)[0] for e in (0.01, 0.3, 1.0, 1.5, 2.0, 4.0)]
    assert all(a > b for a, b in zip(values, values[1:], strict=False))  # decreasing
    assert barrier(1.0, p, c, d)[0] == pytest.approx(p / ((0.5) ** 5 * 2 + 0.1))
    assert barrier(1e-4, p, c, d)[0] > 100 * barrier(1.0, p, c, d)[0]  # wall near eta = 0
    assert all(barrier(e, p, c, d)[1] < 0 for e in (0.2, 0.5, 1.0, 3.0))


def _cost_params(directional: bool, width: float = 1.0) -> np.void:
    # The paper's d_sl and a_e,max, so that the hand-computed lengths below hold.
    cfg = dataclasses.replace(load_mpc_config(),
                              braking_space="directional" if directional else "symmetric",
                              braking_switch_width=width, target_half_length=2.5,
                              ego_max_decel=12.6)
    cp = CostParams.build(cfg, RoadMap())
    assert cp.directional is directional and cp.braking_switch_width == width
    return cp.record()[0]  # the compiled form the kernels read


@pytest.mark.parametrize("directional", [True, False])
def test_safe_region_eta_gradient_is_exact(directional: bool) -> None:
    """d eta / d(v_l, x, y) against central differences, across the directional switch
    (dl near 0), on both sides of equal stopping distances, ahead of and behind the target."""
    cp = _cost_params(directional)
    rng = np.random.default_rng(7)
    for _ in range(300):
        v = rng.uniform(0.1, 20.0)
        x, y = rng.uniform(-30.0, 30.0), rng.uniform(4.0, 10.0)
        if rng.uniform() < 0.3:
            x = rng.uniform(-3.0, 3.0)  # inside the switch
        tx, ty, th = 0.0, 7.0, rng.uniform(-0.1, 0.1)
        vt = rng.uniform(5.0, 16.0)
        args = (tx, ty, th, vt, 0.02, 0.01, cp)
        _, de_v, de_x, de_y = safe_region_eta(v, x, y, *args)
        for k, (h, d) in enumerate(((1e-6, de_v), (1e-6, de_x), (1e-6, de_y))):
            e = np.zeros(3)
            e[k] = h
            hi = safe_region_eta(v + e[0], x + e[1], y + e[2], *args)[0]
            lo = safe_region_eta(v - e[0], x - e[1], y - e[2], *args)[0]
            fd = (hi - lo) / (2 * h)
            if k == 0 and abs(v * v - vt * vt) < 1e-3:
                continue  # the stopping-distance kink (equal speeds) is not differentiable
            assert d == pytest.approx(fd, rel=1e-5, abs=1e-7)


def test_directional_braking_space_is_on_the_side_of_whoever_brakes() -> None:
    """Far from the switch the directional d_l is the follower's RSS braking space: ahead of a
    15 m/s target at 5.9 m/s the target brakes (t_r 15 + (15^2 - 5.9^2) / 25.2 = 18.0 m), behind
    it the ego needs only t_r 5.9 = 4.1 m; the symmetric region needs 23.1 m on both sides."""
    cp_dir, cp_sym = _cost_params(True), _cost_params(False)
    v, vt = 5.9, 15.0
    sizes = 2.5 + 2.5
    for dl, d_bl in ((40.0, 0.7 * vt + (vt ** 2 - v ** 2) / 25.2), (-40.0, 0.7 * v)):
        eta = safe_region_eta(v, dl, 7.0, 0.0, 7.0, 0.0, vt, 0.0, 0.0, cp_dir)[0]
        assert math.sqrt(eta) * (sizes + d_bl) == pytest.approx(abs(dl), rel=1e-6)
        eta_sym = safe_region_eta(v, dl, 7.0, 0.0, 7.0, 0.0, vt, 0.0, 0.0, cp_sym)[0]
        d_sym = sizes + safety.braking_space(vt, v, 0.7, 12.6, 12.6)
        assert math.sqrt(eta_sym) * d_sym == pytest.approx(abs(dl), rel=1e-9)
    assert 0.7 * vt + (vt ** 2 - v ** 2) / 25.2 == pytest.approx(18.0, abs=0.05)


def test_directional_eta_grows_with_the_distance_on_both_sides() -> None:
    """The switch does not create a second minimum: eta increases with |dl| on each side."""
    cp = _cost_params(True)
    xs = np.linspace(-40.0, 40.0, 801)
    etas = np.array([safe_region_eta(5.9, x, 7.0, 0.0, 7.0, 0.0, 15.0, 0.0, 0.0, cp)[0]
                     for x in xs])
    assert np.all(np.diff(etas[xs > 0]) > 0) and np.all(np.diff(etas[xs < 0]) < 0)


def test_cost_params_are_built_from_the_config_the_road_and_the_car() -> None:
    """CostParams.build is the one place the compiled cost's parameters are made: the
    weights from MPCConfig, alpha / v_limit and the turn's caps from the road, the mass,
    steering rate and (unless configured) braking from the car."""
    cfg = dataclasses.replace(load_mpc_config(), w_dist=7.0, steer_cost="absolute",
                              braking_space="symmetric", ego_max_decel=None)
    road = RoadMap(speed_limit=12.0, comfort_accel=2.5)
    car = v1_vehicle()
    cp = CostParams.build(cfg, road, car)
    assert cp.w_dist == 7.0 and cp.steer_change is False and cp.directional is False
    assert (cp.speed_limit, cp.comfort_accel) == (12.0, 2.5)
    assert cp.entry_v_cap == pytest.approx(math.sqrt(2.5 / -cp.entry_curvature), rel=1e-12)
    assert cp.exit_v_cap == pytest.approx(math.sqrt(2.5 / -cp.exit_curvature), rel=1e-12)
    assert (cp.mass, cp.ego_max_decel) == (car.mass, car.max_decel)
    assert cp.steer_rate == (car.steer_rate or 0.0)
    assert cp.block_time == pytest.approx(cfg.block_length * cfg.dt, rel=1e-15)
    # One compiled type whatever the YAML held: floats, and the two flags as bools.
    assert all(type(v) is (bool if n in ("steer_change", "directional") else float)
               for n, v in cp._asdict().items())
    # The compiled form holds the same values under the same names, and cannot be changed.
    rec = cp.record()
    assert rec.dtype.names == CostParams._fields and not rec.flags.writeable
    assert all(rec[0][n] == v for n, v in cp._asdict().items())


def test_every_cost_parameter_is_read_by_a_kernel() -> None:
    """No packed-but-unread field (the old array carried one): each CostParams field is read
    as ``cp.<field>`` by the compiled cost (agents/mpc/cost.py, objective.py)."""
    import merge_agents.mpc.cost as cost
    import merge_agents.mpc.objective as objective

    source = "".join(open(m.__file__, encoding="utf-8").read() for m in (cost, objective))
    unread = [f for f in CostParams._fields if f"cp.{f}" not in source]
    assert not unread


def test_objective_terms_are_named_and_sum_to_j(policy: MPCPolicy) -> None:
    """Both kernels return the same CostTerms, and J is the sum of the four cost terms."""
    from merge_agents.mpc.objective import COST_TERM_NAMES, objective, objective_gn

    x0 = np.array([6.0, 0.0, 0.0, 0.0, -3.0, 0.5 * math.pi])
    target = {"x": -12.0, "y": 7.0, "vx": 15.0, "vy": 0.0, "heading": 0.0}
    args = policy._problem(x0, [target], 0.0)
    z = np.random.default_rng(5).uniform(-0.5, 0.5, 16)
    f_adj, _, terms = objective(z, args, False)
    f_gn, terms_gn = objective_gn(z, args, False, np.empty(0), np.empty((0, 0)))
    assert terms._fields == COST_TERM_NAMES + ("min_eta",)
    assert f_adj == pytest.approx(sum(getattr(terms, n) for n in COST_TERM_NAMES), rel=1e-12)
    assert f_gn == pytest.approx(f_adj, rel=1e-12)
    np.testing.assert_allclose(np.array(terms_gn), np.array(terms), rtol=1e-12)
    assert terms.collision > 0.0 and 0.0 < terms.min_eta < math.inf
