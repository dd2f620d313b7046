"""The ego's dynamic bicycle (SPEC section 2): F/m, no reversing, understeer, finiteness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_env.dynamics import (
    EULER,
    OMEGA,
    RK4,
    THETA,
    VC,
    VL,
    XE,
    YE,
    VehicleParams,
    derivatives,
    euler_step,
    integrate,
    integrator_code,
    rk4_step,
)

VP = VehicleParams()
P = VP.as_array()
DT = 0.005  # [s] the plant's substep T
METHODS = [pytest.param(EULER, id="euler"), pytest.param(RK4, id="rk4")]
STEP_FUNCTIONS = {EULER: euler_step, RK4: rk4_step}


def _north(v_l: float, v_c: float = 0.0, omega: float = 0.0) -> np.ndarray:
    return np.array([v_l, v_c, omega, 0.0, 0.0, 0.5 * math.pi])


def test_paper_parameters():
    assert (VP.a, VP.b, VP.inertia, VP.mass) == (1.105, 1.738, 1549.0, 2220.0)
    assert (VP.c_f, VP.c_r) == (26018.6, 34704.6)
    assert (VP.force_min, VP.force_max, VP.steer_max) == (-14000.0, 8000.0, math.pi / 3)
    assert (VP.half_length, VP.half_width) == (2.5, 1.0)
    assert integrator_code("rk4") == RK4 and integrator_code("euler") == EULER
    with pytest.raises(ValueError, match="integrator"):
        integrator_code("midpoint")


@pytest.mark.parametrize("force", [500.0, 4000.0, 8000.0, -3000.0])
def test_straight_line_acceleration_is_two_front_tyre_forces_over_mass(force):
    """v_dot_l = 2 F_lf / m (eq 2a, two driven front tyres) at zero steer and zero slip."""
    x = _north(2.0)
    xdot = derivatives(x, np.array([force, 0.0]), P)
    # Braking at 2 m/s is not faded (tanh(2 / 0.1) = 1 - 8e-18).
    assert xdot[VL] == pytest.approx(2.0 * force / VP.mass, rel=1e-12)
    np.testing.assert_allclose(xdot[[VC, OMEGA, THETA]], 0.0, atol=1e-12)
    assert xdot[YE] == pytest.approx(2.0) and xdot[XE] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("v0", [0.0, 0.5])
def test_integrated_straight_line_acceleration_matches_f_over_m(method, v0):
    force, t = 4000.0, 2.0
    accel = 2.0 * force / VP.mass
    n = int(round(t / DT))
    x = integrate(_north(v0), np.array([force, 0.0]), P, DT, n, method)
    assert x[VL] == pytest.approx(v0 + accel * t, rel=1e-9)
    # Euler lags the exact distance by accel * t * dt / 2 (sum of v_i dt); RK4 is exact.
    tol = 0.5 * accel * t * DT + 1e-9
    assert x[YE] == pytest.approx(v0 * t + 0.5 * accel * t * t, abs=tol)
    assert x[XE] == pytest.approx(0.0, abs=1e-12)
    assert x[OMEGA] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("v0", [15.0, 9.3, 1.0, 0.05, 0.0])
def test_full_braking_stops_without_reversing(method, v0):
    step = STEP_FUNCTIONS[method]
    x = _north(v0)
    u = np.array([VP.force_min, 0.0])
    ys, vs = [x[YE]], [x[VL]]
    for _ in range(int(4.0 / DT)):  # 4 s: from 15 m/s the car stops in about 1.2 s
        x = step(x, u, P, DT)
        ys.append(x[YE])
        vs.append(x[VL])
    ys, vs = np.array(ys), np.array(vs)
    assert vs.min() >= 0.0
    assert np.all(np.diff(ys) >= 0.0), "the car moved backwards while braking"
    assert vs[-1] < 1e-6, "full braking should bring the car to a stop"
    # It stops roughly where v^2 / (2 a_max) says (the fade only acts below ~0.3 m/s).
    assert ys[-1] == pytest.approx(v0 ** 2 / (2.0 * VP.max_decel), abs=0.05)
    # ... and stays there: holding the brake for 2 more seconds does not creep or reverse.
    y_stop = x[YE]
    x = integrate(x, u, P, DT, 400, method)
    assert x[VL] >= 0.0 and x[YE] == pytest.approx(y_stop, abs=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_braking_while_steering_never_gives_negative_speed(method):
    """Braking at full lock while side-slipping: the steered front tyres' lateral force also
    pulls backwards (-F_c sin delta in 5b), which must not reverse the car at a standstill."""
    step = STEP_FUNCTIONS[method]
    for delta in (-VP.steer_max, -0.3, 0.2, VP.steer_max):
        x = _north(12.0, 0.3, 0.2)
        backwards = 0.0
        for _ in range(600):
            x_next = step(x, np.array([VP.force_min, delta]), P, DT)
            assert x_next[VL] >= 0.0
            # Displacement along the mid-step body axis (the sideslip of a rotating car adds
            # only O(v_c omega dt^3) to it): never backwards beyond round-off-level amounts.
            mid = 0.5 * (x[THETA] + x_next[THETA])
            along = np.array([math.cos(mid), math.sin(mid)]) @ (x_next[[XE, YE]] - x[[XE, YE]])
            assert along >= -1e-7, f"moved {along:.2e} m backwards in one substep"
            backwards += min(along, 0.0)
            x = x_next
        assert backwards > -1e-6
        assert np.all(np.isfinite(x)) and x[VL] < 1e-6


def _steady_state_yaw_rate(speed: float, delta: float, method: int, duration: float = 15.0
                           ) -> tuple[float, float]:
    """Hold v_l at ``speed`` with a P-controller on F_lf at constant steer; return the final
    yaw rate and the final v_l."""
    step = STEP_FUNCTIONS[method]
    x = _north(speed)
    for _ in range(int(duration / DT)):
        force = min(max(3000.0 * (speed - x[VL]), VP.force_min), VP.force_max)
        x = step(x, np.array([force, delta]), P, DT)
    return x[OMEGA], x[VL]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("speed", "delta"), [(10.0, 0.01), (12.0, 0.015), (15.0, 0.02),
                                              (13.0, -0.02)])
def test_steady_state_cornering_matches_linear_understeer_formula(method, speed, delta):
    """Linear bicycle with per-tyre cornering stiffness C and two tyres per axle (axle
    stiffness 2C). Steady state, small angles, lateral speed v_y, yaw rate r, speed u:
      force balance:  2 C_f a_f + 2 C_r a_r = m u r,
      moment balance: a (2 C_f a_f) = b (2 C_r a_r)
    give the axle forces F_f = m u r b / L and F_r = m u r a / L (L = a + b). With the slip
    angles a_f = delta - (v_y + a r) / u and a_r = -(v_y - b r) / u, a_f - a_r = delta - L r / u,
    so delta = L r / u + F_f / (2 C_f) - F_r / (2 C_r) = (L + K_us u^2) r / u with
      K_us = (m / L) (b / (2 C_f) - a / (2 C_r))
    (Rajamani, Vehicle Dynamics and Control, eq 3.15 with 2 C per axle): the factor 2 belongs in
    the denominators because C_f, C_r are per tyre. Hence r = u delta / (L + K_us u^2). This is
    what VehicleParams.understeer_gradient returns (checked below, independently).
    """
    k_us = (VP.mass / VP.wheelbase) * (VP.b / (2 * VP.c_f) - VP.a / (2 * VP.c_r))
    assert VP.understeer_gradient == pytest.approx(k_us, rel=1e-12)
    assert k_us > 0, "the CLS 63 parameters make an understeering car"
    omega, v_l = _steady_state_yaw_rate(speed, delta, method)
    assert v_l == pytest.approx(speed, rel=0.01)
    expected = v_l * delta / (VP.wheelbase + k_us * v_l ** 2)
    assert omega == pytest.approx(expected, rel=0.05)


def test_yaw_mode_is_stable_with_the_corrected_sign_of_2c():
    """A yaw-rate kick at constant speed and zero steer decays (with the printed '+ 2 b F_yr' it
    grows without bound)."""
    x = integrate(_north(15.0, 0.0, 0.5), np.array([0.0, 0.0]), P, DT, 1000, RK4)
    assert abs(x[OMEGA]) < 1e-3 and abs(x[VC]) < 1e-3


def test_rear_lateral_force_yaws_the_car_against_the_front():
    """Eq (2c) corrected: a pure sideslip (v_c > 0, no yaw, no steer) loads both axles to the
    right; the front force yaws the car clockwise (a F_yf < 0), the rear counter-clockwise."""
    xdot = derivatives(_north(10.0, 0.5, 0.0), np.array([0.0, 0.0]), P)
    # Per-axle forces from (4a)-(5c) with the regularised slip denominator.
    alpha = 0.5 / math.sqrt(10.0 ** 2 + VP.v_slip ** 2)
    f_yf, f_yr = -VP.c_f * alpha, -VP.c_r * alpha
    assert xdot[OMEGA] == pytest.approx((2 * VP.a * f_yf - 2 * VP.b * f_yr) / VP.inertia,
                                        rel=1e-12)
    assert xdot[OMEGA] > 0  # b C_r > a C_f: the rear wins, the car yaws into the slip


@pytest.mark.parametrize("method", METHODS)
def test_random_in_bound_inputs_never_give_nan_or_inf(method):
    rng = np.random.default_rng(20170524)
    n = 10_000
    states = np.column_stack([
        rng.uniform(0.0, 25.0, n), rng.uniform(-3.0, 3.0, n), rng.uniform(-2.0, 2.0, n),
        rng.uniform(-100.0, 100.0, n), rng.uniform(-100.0, 100.0, n),
        rng.uniform(-math.pi, math.pi, n),
    ])
    states[: n // 5, VL] = 0.0  # standstill
    states[n // 5: 2 * n // 5, VL] = 10.0 ** rng.uniform(-9.0, 0.0, n // 5)  # crawling
    states[n // 10: n // 5, [VC, OMEGA]] = 0.0  # at rest
    inputs = np.column_stack([rng.uniform(VP.force_min, VP.force_max, n),
                              rng.uniform(-VP.steer_max, VP.steer_max, n)])
    inputs[:200] = [VP.force_min, -VP.steer_max]  # the corners of the input box
    inputs[200:400] = [VP.force_max, VP.steer_max]
    inputs[400:600] = [VP.force_min, VP.steer_max]
    for x0, u in zip(states, inputs, strict=True):
        xdot = derivatives(x0, u, P)
        x1 = integrate(x0, u, P, DT, 20, method)  # one env step of 0.1 s
        assert np.all(np.isfinite(xdot)), (x0, u)
        assert np.all(np.isfinite(x1)), (x0, u)
        assert x1[VL] >= 0.0, (x0, u)


@pytest.mark.parametrize("method", METHODS)
def test_long_low_speed_manoeuvres_stay_finite_and_physical(method):
    """Creeping at full lock and braking to a halt, 1000 times a 2 s random input."""
    rng = np.random.default_rng(3)
    for _ in range(1000):
        x = np.array([rng.uniform(0.0, 1.0), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5),
                      0.0, 0.0, rng.uniform(-math.pi, math.pi)])
        u = np.array([rng.uniform(VP.force_min, VP.force_max),
                      rng.uniform(-VP.steer_max, VP.steer_max)])
        x = integrate(x, u, P, DT, 400, method)
        assert np.all(np.isfinite(x)) and x[VL] >= 0.0
        assert abs(x[VC]) < 20.0 and abs(x[OMEGA]) < 10.0, (x, u)
