"""Ego vehicle: the nonlinear dynamic bicycle of Huang & Panagou (2017), eqs (2)-(7).

Pure functions of ``(state, input, params)``, compiled with numba so that the environment's
plant and the MPC's prediction model run the *same* code.

State ``x = [v_l, v_c, omega, x_e, y_e, theta_e]``
    body-frame longitudinal speed [m/s], lateral speed [m/s], yaw rate [rad/s],
    global position [m], [m], heading [rad] (counter-clockwise from +x).
Input ``u = [F_lf, delta_f]``
    front longitudinal tyre force, per tyre [N]; front steering angle [rad].

Departures from the printed paper (see docs/dynamics.md):

* (2c) is printed ``+ 2 b F_yr``; the rear axle sits behind the centre of gravity, so its lateral
  force yaws the car the other way. We use the textbook ``2 a F_yf - 2 b F_yr`` (Rajamani ch. 2).
* (4a) ``alpha = v_c*/v_l*`` is singular at ``v_l* -> 0``. The denominator is regularised as
  ``sqrt(v_l*^2 + V_SLIP^2)``: identical to (4a) within 0.5 % above 10 m/s, finite and damping
  (not driving) at a standstill.
* A braking force cannot push a car backwards: a negative ``F_lf`` fades out as
  ``tanh(v_l / V_BRAKE)`` near a standstill, and the integrators clamp ``v_l >= 0`` (after every
  step and every RK4 stage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

# Indices into the parameter vector handed to the compiled functions.
P_A, P_B, P_I, P_M, P_CF, P_CR, P_VSLIP, P_VBRAKE = range(8)
N_PARAMS = 8

# State indices.
VL, VC, OMEGA, XE, YE, THETA = range(6)
N_STATE = 6
N_INPUT = 2


@dataclass(frozen=True)
class VehicleParams:
    """Mercedes CLS 63 AMG, paper Sec. IV (per-tyre stiffness; see docs/model.md §2)."""

    a: float = 1.105  # [m] CoG to front axle (Fig. 2)
    b: float = 1.738  # [m] CoG to rear axle (Fig. 2)
    inertia: float = 1549.0  # [kg m^2] yaw inertia I, eq (2c)
    mass: float = 2220.0  # [kg] m, eq (2a-b)
    c_f: float = 26018.6  # [N/rad] front cornering stiffness per tyre C_f, eq (5a)
    c_r: float = 34704.6  # [N/rad] rear cornering stiffness per tyre C_r, eq (5a)
    half_length: float = 2.5  # [m] d_sl (Sec. IV)
    half_width: float = 1.0  # [m] d_sc (Sec. IV)
    force_min: float = -14000.0  # [N] lower bound on F_lf, eq (11)
    force_max: float = 8000.0  # [N] upper bound on F_lf, eq (11)
    steer_max: float = math.pi / 3  # [rad] |delta_f| bound, eq (11)
    v_slip: float = 1.0  # [m/s] slip-angle regularisation speed (our addition to (4a))
    v_brake: float = 0.1  # [m/s] speed below which braking fades out (no reversing)

    def __post_init__(self) -> None:
        for name in ("a", "b", "inertia", "mass", "c_f", "c_r", "half_length", "half_width",
                     "steer_max", "v_slip", "v_brake"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not self.force_min < 0 < self.force_max:
            raise ValueError(
                f"force_min < 0 < force_max required, got "
                f"{self.force_min!r}, {self.force_max!r}"
            )
        if self.steer_max >= math.pi / 2:
            raise ValueError(f"steer_max must be in (0, pi/2), got {self.steer_max!r}")

    @property
    def wheelbase(self) -> float:
        """L = a + b [m]."""
        return self.a + self.b

    @property
    def max_decel(self) -> float:
        """Largest deceleration the force bound allows, 2 |F_min| / m [m/s^2] (a_e,max)."""
        return 2.0 * -self.force_min / self.mass

    @property
    def understeer_gradient(self) -> float:
        """K_us [rad/(m/s^2)] of the linear bicycle with two tyres per axle (Rajamani eq 3.15)."""
        return self.mass * (self.b / (2 * self.c_f) - self.a / (2 * self.c_r)) / self.wheelbase

    def as_array(self) -> np.ndarray:
        """Parameter vector for the compiled functions (order: P_A ... P_VBRAKE)."""
        return np.array(
            [self.a, self.b, self.inertia, self.mass, self.c_f, self.c_r, self.v_slip,
             self.v_brake],
            dtype=np.float64,
        )

    @property
    def input_low(self) -> np.ndarray:
        return np.array([self.force_min, -self.steer_max])

    @property
    def input_high(self) -> np.ndarray:
        return np.array([self.force_max, self.steer_max])


@nb.njit(cache=True, fastmath=False)
def derivatives(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Continuous-time model x_dot = f(x, u), eq (7), with the (2c) sign corrected."""
    v_l, v_c, omega, theta = x[VL], x[VC], x[OMEGA], x[THETA]
    f_lf, delta = u[0], u[1]
    a, b, inertia, mass = p[P_A], p[P_B], p[P_I], p[P_M]
    cf, cr, v_slip, v_brake = p[P_CF], p[P_CR], p[P_VSLIP], p[P_VBRAKE]

    # Braking holds a stopped car rather than reversing it.
    if f_lf < 0.0:
        f_lf = f_lf * math.tanh(max(v_l, 0.0) / v_brake)

    sd, cd = math.sin(delta), math.cos(delta)
    v_yf = v_c + a * omega  # (3b)
    v_yr = v_c - b * omega  # (3c)
    v_lf = v_yf * sd + v_l * cd  # (3d), delta_f
    v_cf = v_yf * cd - v_l * sd  # (3e), delta_f
    v_lr = v_l  # (3d), delta_r = 0
    v_cr = v_yr  # (3e), delta_r = 0
    alpha_f = v_cf / math.sqrt(v_lf * v_lf + v_slip * v_slip)  # (4a), regularised
    alpha_r = v_cr / math.sqrt(v_lr * v_lr + v_slip * v_slip)
    f_cf = -cf * alpha_f  # (5a)
    f_cr = -cr * alpha_r
    f_xf = f_lf * cd - f_cf * sd  # (5b)
    f_yf = f_lf * sd + f_cf * cd  # (5c)
    f_xr = 0.0  # rear: F_lr = 0, delta_r = 0
    f_yr = f_cr

    st, ct = math.sin(theta), math.cos(theta)
    out = np.empty(6)
    out[VL] = v_c * omega + (2.0 * f_xf + 2.0 * f_xr) / mass  # (2a)
    out[VC] = -v_l * omega + (2.0 * f_yf + 2.0 * f_yr) / mass  # (2b)
    out[OMEGA] = (2.0 * a * f_yf - 2.0 * b * f_yr) / inertia  # (2c), sign corrected
    out[XE] = v_l * ct - v_c * st  # (6a)
    out[YE] = v_l * st + v_c * ct  # (6b)
    out[THETA] = omega  # (6c)
    return out


@nb.njit(cache=True)
def euler_step(x: np.ndarray, u: np.ndarray, p: np.ndarray, dt: float) -> np.ndarray:
    """Explicit Euler, eq (9): x_{i+1} = x_i + T f(x_i, u_i)."""
    x_next = x + dt * derivatives(x, u, p)
    if x_next[VL] < 0.0:
        x_next[VL] = 0.0
    return x_next


@nb.njit(cache=True)
def _forward(x: np.ndarray) -> np.ndarray:
    """``x`` with v_l clamped to >= 0, in place: a car does not reverse under these inputs."""
    if x[VL] < 0.0:
        x[VL] = 0.0
    return x


@nb.njit(cache=True)
def rk4_step(x: np.ndarray, u: np.ndarray, p: np.ndarray, dt: float) -> np.ndarray:
    """Classical 4th-order Runge-Kutta step (the plant's default integrator)."""
    # Each stage state is clamped to v_l >= 0 like the result: an unclamped stage at a standstill
    # (braking, or the drag of a steered, side-slipping front axle) would move the car backwards
    # within the step.
    k1 = derivatives(x, u, p)
    k2 = derivatives(_forward(x + 0.5 * dt * k1), u, p)
    k3 = derivatives(_forward(x + 0.5 * dt * k2), u, p)
    k4 = derivatives(_forward(x + dt * k3), u, p)
    x_next = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if x_next[VL] < 0.0:
        x_next[VL] = 0.0
    return x_next


EULER = 0
RK4 = 1


@nb.njit(cache=True)
def integrate(
    x: np.ndarray, u: np.ndarray, p: np.ndarray, dt: float, n_steps: int, method: int
) -> np.ndarray:
    """Hold ``u`` for ``n_steps`` substeps of ``dt`` and return the final state."""
    for _ in range(n_steps):
        if method == RK4:
            x = rk4_step(x, u, p, dt)
        else:
            x = euler_step(x, u, p, dt)
    return x


@nb.njit(cache=True)
def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def integrator_code(name: str) -> int:
    """Map the config's integrator name to the compiled functions' code."""
    codes = {"euler": EULER, "rk4": RK4}
    if name not in codes:
        raise ValueError(f"integrator must be one of {sorted(codes)}, got {name!r}")
    return codes[name]
