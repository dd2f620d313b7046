"""RightTurn-v1's vehicle physics (issue 8, SPEC section 7): saturating tyres, transmittable
forces, actuator limits, and a cross-check against CommonRoad's single-track drift model."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from merge_env.dynamics import (
    OMEGA,
    P_MU,
    RK4,
    TF_CF,
    TF_LF,
    TF_LR,
    TF_UTIL_F,
    TF_UTIL_R,
    TF_ZF,
    TF_ZR,
    VC,
    VL,
    VR_A_LAT,
    VR_A_LON,
    G,
    VehicleParams,
    accelerations,
    derivatives,
    integrate,
    integrate_actuated,
    rk4_step,
    tyre_forces,
    v1_vehicle,
    vehicle_report,
)

V1 = v1_vehicle()
P1 = V1.as_array()
DT = 0.005


def _params(mu: float = 1.0, **changes) -> np.ndarray:
    return dataclasses.replace(V1, mu=mu, **changes).as_array()


def _drive(x: np.ndarray, commands, p: np.ndarray, substeps: int = 20):
    """Run 0.1 s segments of held commands through the actuators; per substep record the state,
    the applied input and the vehicle report."""
    applied = np.zeros(2)
    states, inputs, reports = [], [], []
    for cmd in commands:
        for _ in range(substeps):
            x, applied = integrate_actuated(x, applied, np.asarray(cmd, float), p, DT, 1, RK4)
            states.append(x.copy())
            inputs.append(applied.copy())
            reports.append(vehicle_report(x, applied, p))
    return np.array(states), np.array(inputs), np.array(reports)


# --------------------------------------------------------------------------- the tyre


def test_fiala_has_the_paper_stiffness_at_zero_slip_and_saturates_at_mu_fz():
    fzf = V1.static_loads[0]
    for mu in (1.0, 0.5):
        p = _params(mu)
        x = np.array([15.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        small = tyre_forces(x, np.array([0.0, 1e-4]), p)
        z = -math.tan(1e-4) * 15 * math.cos(1e-4) / math.hypot(15 * math.cos(1e-4), 1.0)
        assert small[TF_CF] == pytest.approx(-V1.c_f * z, rel=1e-3)
        # tan(alpha_sl) = 3 mu F_z / C = 0.77 on the dry road (the paper's soft tyre); 45 deg of
        # front slip saturates it fully.
        slide = np.array([10.0, 10.0, 0.0, 0.0, 0.0, 0.0])
        big = tyre_forces(slide, np.array([0.0, 0.0]), p)
        assert big[TF_CF] == pytest.approx(-mu * fzf, rel=1e-12)
        assert big[TF_UTIL_F] == pytest.approx(1.0, rel=1e-12)


def test_friction_ellipse_longitudinal_force_uses_up_lateral_capacity():
    fzf = V1.static_loads[0]
    x = np.array([15.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    p = _params(brake_balance=1.0, force_min=-20000.0)
    f_l = -0.8 * fzf  # per front tyre (brake balance 1)
    tf = tyre_forces(x, np.array([f_l, 0.5]), p)
    assert tf[TF_LF] == pytest.approx(f_l * math.tanh(150.0))
    assert abs(tf[TF_CF]) == pytest.approx(math.sqrt(fzf**2 - tf[TF_LF] ** 2), rel=1e-9)
    # A force command beyond the friction limit is clipped to mu F_z and leaves no lateral force
    tf = tyre_forces(x, np.array([-20000.0, 0.5]), p)
    assert tf[TF_LF] == pytest.approx(-fzf) and tf[TF_CF] == 0.0


def test_static_loads_and_optional_load_transfer():
    fzf, fzr = V1.static_loads
    assert (fzf, fzr) == pytest.approx((6657.0, 4232.0), abs=1.0)  # SPEC section 7
    assert 2 * (fzf + fzr) == pytest.approx(V1.mass * G)
    x = np.array([15.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    static = tyre_forces(x, np.array([V1.force_min, 0.0]), P1)
    assert (static[TF_ZF], static[TF_ZR]) == (fzf, fzr)
    moved = tyre_forces(x, np.array([V1.force_min, 0.0]), _params(cg_height=0.55))
    assert moved[TF_ZF] > fzf and moved[TF_ZR] < fzr  # braking loads the front axle
    assert moved[TF_ZF] + moved[TF_ZR] == pytest.approx(fzf + fzr)


def test_brake_balance_splits_braking_and_driving_is_front_only():
    x = np.array([15.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    brake = tyre_forces(x, np.array([-4000.0, 0.0]), P1)
    assert brake[TF_LF] == pytest.approx(-4000.0 * V1.brake_balance)
    assert brake[TF_LR] == pytest.approx(-4000.0 * (1 - V1.brake_balance))
    drive = tyre_forces(x, np.array([4000.0, 0.0]), P1)
    assert drive[TF_LF] == 4000.0 and drive[TF_LR] == 0.0


# --------------------------------------------------------------------------- must hold


@pytest.mark.parametrize("mu", [1.0, 0.5])
def test_lateral_acceleration_from_random_states_and_actions_stays_below_mu_g(mu):
    rng = np.random.default_rng(8)
    p = _params(mu)
    peak_lat = peak_total = 0.0
    for _ in range(30):
        x = np.array([rng.uniform(0.0, 20.0), rng.uniform(-1.0, 1.0), rng.uniform(-0.5, 0.5),
                      0.0, 0.0, rng.uniform(-math.pi, math.pi)])
        cmds = np.column_stack([rng.uniform(V1.force_min, V1.force_max, 20),
                                rng.uniform(-V1.steer_max, V1.steer_max, 20)])
        _, _, rep = _drive(x, cmds, p)
        peak_lat = max(peak_lat, np.abs(rep[:, VR_A_LAT]).max())
        peak_total = max(peak_total, np.hypot(rep[:, VR_A_LAT], rep[:, VR_A_LON]).max())
    # Every tyre force is bounded by mu F_z and the loads sum to m g, so |a| <= mu g exactly.
    assert peak_lat <= 1.05 * mu * G and peak_total <= mu * G * (1 + 1e-9)
    assert peak_lat > 0.6 * mu * G  # the random inputs did reach the friction limit


@pytest.mark.parametrize("pattern", ["full-lock", "bang-bang"])
def test_full_lock_and_bang_bang_at_16_mps_respect_friction_and_steer_rate(pattern):
    x = np.array([16.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    n = 60
    if pattern == "full-lock":
        cmds = [[0.0, V1.steer_max]] * n
    else:  # lock to lock every 1 s: the actuator is always slewing at its limit
        cmds = [[0.0, V1.steer_max * (1 if (k // 10) % 2 == 0 else -1)] for k in range(n)]
    states, inputs, rep = _drive(x, cmds, P1)
    assert np.abs(rep[:, VR_A_LAT]).max() <= 1.05 * G
    rate = np.abs(np.diff(np.concatenate([[0.0], inputs[:, 1]]))) / DT
    assert rate.max() <= V1.steer_rate * (1 + 1e-9)
    assert np.abs(inputs[:, 1]).max() <= V1.steer_max
    assert rate.max() == pytest.approx(V1.steer_rate)  # the limit is what bounds the slew
    speed = np.hypot(states[:, VL], states[:, VC])
    a_c = np.abs(states[:, OMEGA] * speed)  # the paper's a_c = omega |v|
    if pattern == "full-lock":
        # Held lock, after the 1 s slew: omega |v| is the centripetal acceleration again.
        assert a_c[-200:].max() <= 1.05 * G


def test_ten_thousand_random_inputs_never_give_nan_or_inf():
    rng = np.random.default_rng(11)
    n = 10_000
    variants = [P1, _params(0.5), _params(cg_height=0.55), _params(0.3, cg_height=0.55)]
    states = np.column_stack([rng.uniform(0.0, 25.0, n), rng.uniform(-3.0, 3.0, n),
                              rng.uniform(-2.0, 2.0, n), rng.uniform(-50, 50, n),
                              rng.uniform(-50, 50, n), rng.uniform(-math.pi, math.pi, n)])
    states[: n // 5, VL] = 0.0  # standstill
    states[n // 5: n // 5 + 200, :3] = 0.0  # fully at rest
    inputs = np.column_stack([rng.uniform(V1.force_min, V1.force_max, n),
                              rng.uniform(-V1.steer_max, V1.steer_max, n)])
    inputs[:300] = [V1.force_min, V1.steer_max]
    inputs[300:600] = [V1.force_max, -V1.steer_max]
    for k in range(n):
        p = variants[k % len(variants)]
        x, u = states[k], inputs[k]
        applied = rng.uniform(V1.input_low, V1.input_high)
        x_next, a_next = integrate_actuated(x, applied, u, p, DT, 20, RK4)
        assert np.all(np.isfinite(x_next)) and np.all(np.isfinite(a_next)), (x, u)
        assert x_next[VL] >= 0.0
        assert np.all(np.isfinite(vehicle_report(x_next, a_next, p)))
        assert np.all(np.isfinite(derivatives(x, u, p)))


@pytest.mark.parametrize("mu", [1.0, 0.5])
def test_full_braking_from_15_mps_decelerates_at_mu_g_and_never_reverses(mu):
    p = _params(mu)
    x = np.array([15.0, 0.0, 0.0, 0.0, 0.0, math.pi / 2])
    states, _, _ = _drive(x, [[V1.force_min, 0.0]] * 50, p)
    v = states[:, VL]
    t = DT * np.arange(1, len(v) + 1)
    # Past the force ramp (0.2 s) and before the low-speed fade: a straight line in v(t).
    sel = (t > 0.3) & (v > 1.0)
    decel = -np.polyfit(t[sel], v[sel], 1)[0]
    assert decel == pytest.approx(mu * G, rel=0.15)
    assert v.min() >= 0.0 and v[-1] < 0.05  # stopped, and still stopped, never reversing
    assert np.all(np.diff(states[:, 4]) >= -1e-9)  # heading north: y never decreases


@pytest.mark.parametrize("speed", [10.0, 12.5, 15.0])
@pytest.mark.parametrize("delta", [0.01, 0.02])
def test_small_slip_cornering_matches_v0_and_the_understeer_formula(speed, delta):
    x = np.array([speed, 0.0, 0.0, 0.0, 0.0, 0.0])
    u = np.array([0.0, delta])
    x0 = integrate(x.copy(), u, VehicleParams().as_array(), DT, 1200, RK4)
    x1, _ = integrate_actuated(x.copy(), u.copy(), u, P1, DT, 1200, RK4)
    # Steady state (Rajamani eq 3.15): delta = (L + K_us v^2) / R, yaw rate = v / R.
    formula = speed * delta / (V1.wheelbase + V1.understeer_gradient * speed**2)
    assert x1[OMEGA] == pytest.approx(x0[OMEGA], rel=0.05)
    assert x1[OMEGA] == pytest.approx(formula, rel=0.05)


def test_wet_road_corners_at_no_more_than_half_the_dry_limit():
    x = np.array([16.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    cmds = [[0.0, V1.steer_max]] * 40
    _, _, dry = _drive(x, cmds, _params(1.0))
    _, _, wet = _drive(x, cmds, _params(0.5))
    dry_peak, wet_peak = np.abs(dry[:, VR_A_LAT]).max(), np.abs(wet[:, VR_A_LAT]).max()
    assert wet_peak <= 0.5 * 1.0 * G  # half the dry friction limit
    assert wet_peak < 0.56 * dry_peak  # measured 0.53: the wet car understeers less


def test_utilisation_never_exceeds_one_on_v1_but_does_on_v0():
    x = np.array([16.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    _, _, rep = _drive(x, [[V1.force_min, V1.steer_max]] * 20, P1)
    assert rep[:, 3:].max() <= 1.0 + 1e-12 and rep[:, 3].max() > 0.999
    p0 = VehicleParams().as_array()
    x_lock = integrate(x.copy(), np.array([0.0, math.pi / 3]), p0, DT, 60, RK4)
    tf = tyre_forces(x_lock, np.array([0.0, math.pi / 3]), p0)
    assert tf[TF_UTIL_F] > 1.5  # the paper's linear tyre asks for far more than friction gives
    assert tf[TF_UTIL_R] >= 0.0 and tf[TF_ZR] > 0


def test_accelerations_are_the_tyre_forces_over_mass():
    x = np.array([12.0, 0.3, 0.2, 0.0, 0.0, 0.4])
    u = np.array([-5000.0, 0.2])
    acc = accelerations(x, u, P1)
    dx = derivatives(x, u, P1)
    # Body frame: v_l' = v_c omega + a_lon, v_c' = -v_l omega + a_lat (eq 2a-b).
    assert acc[0] == pytest.approx(dx[VL] - x[VC] * x[OMEGA])
    assert acc[1] == pytest.approx(dx[VC] + x[VL] * x[OMEGA])
    assert acc[2] == pytest.approx(dx[OMEGA])


def test_mu_is_an_entry_of_the_parameter_vector():
    assert P1[P_MU] == 1.0 and _params(0.5)[P_MU] == 0.5


# --------------------------------------------------------------------------- cross-check

vm = pytest.importorskip("vehiclemodels", reason="commonroad-vehicle-models (the [dev] extra)")


def _commonroad():
    """CommonRoad's BMW 320i parameter set with the paper car's mass, inertia and axle
    positions, no CoG height (our static loads) and unlimited steering rate; and our v1 car
    with matching tyres: the Pacejka curve's slope at zero slip, K = -p_ky1 F_z, as cornering
    stiffness, and its peak, D = p_dy1 F_z, as mu F_z."""
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2

    p = parameters_vehicle2()
    paper = VehicleParams()
    p.a, p.b, p.m, p.I_z, p.h_s = paper.a, paper.b, paper.mass, paper.inertia, 0.0
    p.steering.v_max, p.steering.v_min = 10.0, -10.0
    fzf, fzr = paper.static_loads
    ky, mu = -p.tire.p_ky1, p.tire.p_dy1
    ours = dataclasses.replace(V1, c_f=ky * fzf, c_r=ky * fzr, mu=mu)
    return p, ours


def test_tyre_forces_match_commonroads_pacejka_tyre_at_small_slip():
    import vehiclemodels.utils.tire_model as tm

    p, ours = _commonroad()
    pp = ours.as_array()
    fzf = ours.static_loads[0]
    x = np.array([20.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    for delta, tol in [(1e-4, 0.005), (0.005, 0.04), (0.02, 0.10), (0.05, 0.10)]:
        tf = tyre_forces(x, np.array([0.0, delta]), pp)
        v_lf, v_cf = 20.0 * math.cos(delta), -20.0 * math.sin(delta)
        alpha = math.atan(v_cf / math.hypot(v_lf, 1.0))  # our regularised slip as an angle
        # CommonRoad's single track: one tyre per axle carrying the axle's load.
        ref = tm.formula_lateral(alpha, 0.0, 2.0 * fzf, p.tire)[0] / 2.0
        assert tf[TF_CF] == pytest.approx(ref, rel=tol), delta
    # Both saturate at mu F_z: the Pacejka curve's peak is D = p_dy1 F_z.
    peak = max(abs(tm.formula_lateral(-a, 0.0, 2.0 * fzf, p.tire)[0]) for a in
               np.linspace(0.0, 0.5, 2001)) / 2.0
    full = tyre_forces(x, np.array([0.0, 0.5]), pp)[TF_CF]
    assert full == pytest.approx(peak, rel=0.01)


def test_three_second_slalom_matches_commonroads_single_track_drift_model():
    from vehiclemodels.init_std import init_std
    from vehiclemodels.vehicle_dynamics_std import vehicle_dynamics_std

    p, ours = _commonroad()
    pp = ours.as_array()
    v0, amp, freq, dt = 12.0, 0.04, 0.5, 0.001

    def steer(t: float) -> float:
        return amp * math.sin(2 * math.pi * freq * t)

    def steer_rate(t: float) -> list[float]:
        return [amp * 2 * math.pi * freq * math.cos(2 * math.pi * freq * t), 0.0]

    def f(z: np.ndarray, t: float) -> np.ndarray:
        return np.array(vehicle_dynamics_std(list(z), steer_rate(t), p))

    ref = np.array(init_std([0.0, 0.0, 0.0, v0, 0.0, 0.0, 0.0], p))
    x = np.array([v0, 0.0, 0.0, 0.0, 0.0, 0.0])
    max_err = np.zeros(3)
    peak_yaw = 0.0
    for i in range(int(3.0 / dt)):
        t = i * dt
        k1 = f(ref, t)
        k2 = f(ref + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = f(ref + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = f(ref + dt * k3, t + dt)
        ref = ref + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x = rk4_step(x, np.array([0.0, steer(t + 0.5 * dt)]), pp, dt)
        err = [math.hypot(x[3] - ref[0], x[4] - ref[1]), abs(x[5] - ref[4]),
               abs(x[OMEGA] - ref[5])]
        max_err = np.maximum(max_err, err)
        peak_yaw = max(peak_yaw, abs(ref[5]))
    # 36 m of a +-0.04 rad slalom at 12 m/s (peak 0.17 rad/s, about 2 m/s^2, where the two
    # tyre curves differ by < 5 %): positions within 5 cm, heading within 3 mrad, yaw rate
    # within 3 % of its peak. The models differ in tyre shape, CommonRoad's wheel-spin states
    # and its atan slip angles, which bound the agreement.
    assert max_err[0] < 0.05 and max_err[1] < 3e-3 and max_err[2] < 0.03 * peak_yaw
    assert abs(ref[0]) > 35.0  # it did drive the 3 s
