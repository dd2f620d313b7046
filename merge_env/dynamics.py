"""Ego vehicle: the nonlinear dynamic bicycle of Huang & Panagou (2017), eqs (2)-(7), and the
saturating-tyre, actuator-limited variant of RightTurn-v1 (docs/model.md §8).

Pure functions of ``(state, input, params)``, compiled with numba so that the environment's
plant and the MPC's prediction model run the *same* code. One set of kernels serves both
worlds: the tyre model, friction, brake balance, load transfer and actuator rates are entries
of the parameter vector, not separate integrators.

State ``x = [v_l, v_c, omega, x_e, y_e, theta_e]``
    body-frame longitudinal speed [m/s], lateral speed [m/s], yaw rate [rad/s],
    global position [m], [m], heading [rad] (counter-clockwise from +x).
Input ``u = [F_l, delta_f]``
    longitudinal force command, per tyre-equivalent [N] (the axles' total is ``2 F_l``);
    front steering angle [rad]. Driving acts on the front tyres only. Braking (``F_l < 0``)
    is split by the brake balance ``beta``: ``beta F_l`` per front tyre and
    ``(1 - beta) F_l`` per rear tyre. The paper's vehicle has ``beta = 1`` (front only), so
    ``F_l`` is the paper's ``F_lf``.

Tyre models (``P_TYRE``):

* ``TYRE_LINEAR``: the paper's eq (5a), ``F_c = -C alpha``, no friction limit (RightTurn-v0).
* ``TYRE_FIALA``: the brush tyre (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., sec. 3.2;
  Hindiyeh & Gerdes 2014) with the same slope ``C`` at zero slip, friction ``mu`` and a
  friction ellipse: the longitudinal force is clipped to ``mu F_z`` and leaves the lateral
  capacity ``F_max = sqrt((mu F_z)^2 - F_l^2)``.

Departures from the printed paper (see docs/dynamics.md):

* (2c) is printed ``+ 2 b F_yr``; the rear axle sits behind the centre of gravity, so its lateral
  force yaws the car the other way. We use the textbook ``2 a F_yf - 2 b F_yr`` (Rajamani ch. 2).
* (4a) ``alpha = v_c*/v_l*`` is singular at ``v_l* -> 0``. The denominator is regularised as
  ``sqrt(v_l*^2 + V_SLIP^2)``: identical to (4a) within 0.5 % above 10 m/s, finite and damping
  (not driving) at a standstill.
* A braking force cannot push a car backwards: a negative ``F_l`` fades out as
  ``tanh(v_l / V_BRAKE)`` near a standstill, and the integrators clamp ``v_l >= 0`` (after every
  step and every RK4 stage).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

G = 9.81  # [m/s^2] gravitational acceleration

# Indices into the parameter vector handed to the compiled functions. The first eight are the
# paper's model (RightTurn-v0); the rest extend it for RightTurn-v1.
(P_A, P_B, P_I, P_M, P_CF, P_CR, P_VSLIP, P_VBRAKE,
 P_TYRE, P_MU, P_FZF, P_FZR, P_BRAKE_FRONT, P_HCG, P_STEER_RATE, P_FORCE_RATE) = range(16)
N_PARAMS = 16

TYRE_LINEAR = 0
TYRE_FIALA = 1
TYRE_MODELS = {"linear": TYRE_LINEAR, "fiala": TYRE_FIALA}

# State indices.
VL, VC, OMEGA, XE, YE, THETA = range(6)
N_STATE = 6
N_INPUT = 2

# Output of tyre_forces (per tyre, tyre frame: l along the wheel, c across it).
(TF_LF, TF_CF, TF_LR, TF_CR, TF_ZF, TF_ZR, TF_UTIL_F, TF_UTIL_R) = range(8)
N_TYRE_OUT = 8

# Smallest vertical load under load transfer, as a fraction of the static load.
_FZ_FLOOR = 0.05


@dataclass(frozen=True)
class VehicleParams:
    """Mercedes CLS 63 AMG, paper Sec. IV (per-tyre stiffness; see docs/model.md §2).

    The defaults are the paper's car in RightTurn-v0 (linear tyres, ideal actuators, all
    braking on the front axle, the paper's input bounds). :func:`v1_vehicle` gives
    RightTurn-v1's car; docs/dynamics.md cites the sources of its values."""

    a: float = 1.105  # [m] CoG to front axle (Fig. 2)
    b: float = 1.738  # [m] CoG to rear axle (Fig. 2)
    inertia: float = 1549.0  # [kg m^2] yaw inertia I, eq (2c)
    mass: float = 2220.0  # [kg] m, eq (2a-b)
    c_f: float = 26018.6  # [N/rad] front cornering stiffness per tyre C_f, eq (5a)
    c_r: float = 34704.6  # [N/rad] rear cornering stiffness per tyre C_r, eq (5a)
    half_length: float = 2.5  # [m] d_sl (Sec. IV)
    half_width: float = 1.0  # [m] d_sc (Sec. IV)
    force_min: float = -14000.0  # [N] lower bound on F_l, eq (11)
    force_max: float = 8000.0  # [N] upper bound on F_l, eq (11)
    steer_max: float = math.pi / 3  # [rad] |delta_f| bound, eq (11)
    v_slip: float = 1.0  # [m/s] slip-angle regularisation speed (our addition to (4a))
    v_brake: float = 0.1  # [m/s] speed below which braking fades out (no reversing)
    tyre_model: str = "linear"  # "linear" (paper eq 5a) or "fiala" (brush tyre, saturating)
    mu: float = 1.0  # tyre-road friction coefficient (dry asphalt; fiala only limits forces)
    brake_balance: float = 1.0  # front axle's share of the braking force (paper: all front)
    cg_height: float = 0.0  # [m] CoG height for longitudinal load transfer; 0 = static loads
    steer_rate: float | None = None  # [rad/s] |d delta / dt| limit; None = instantaneous
    force_rate: float | None = None  # [N/s] |d F_l / dt| limit; None = instantaneous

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
        if self.tyre_model not in TYRE_MODELS:
            raise ValueError(f"tyre_model must be one of {sorted(TYRE_MODELS)}, "
                             f"got {self.tyre_model!r}")
        _check_range("mu", self.mu, 0.05, 2.0)
        _check_range("brake_balance", self.brake_balance, 0.0, 1.0)
        _check_range("cg_height", self.cg_height, 0.0, 2.0)
        for name in ("steer_rate", "force_rate"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float))
                                          and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0 or null "
                                 f"(instantaneous), got {value!r}")

    @property
    def wheelbase(self) -> float:
        """L = a + b [m]."""
        return self.a + self.b

    @property
    def static_loads(self) -> tuple[float, float]:
        """Static vertical load per tyre, front and rear [N]: m g b / (2L), m g a / (2L)."""
        w = self.mass * G / (2.0 * self.wheelbase)
        return w * self.b, w * self.a

    @property
    def max_decel(self) -> float:
        """Largest deceleration the car can reach [m/s^2] (a_e,max): 2 |F_min| / m, and with
        saturating tyres at most mu g."""
        decel = 2.0 * -self.force_min / self.mass
        if self.tyre_model != "linear":
            decel = min(decel, self.mu * G)
        return decel

    @property
    def understeer_gradient(self) -> float:
        """K_us [rad/(m/s^2)] of the linear bicycle with two tyres per axle (Rajamani eq 3.15)."""
        return self.mass * (self.b / (2 * self.c_f) - self.a / (2 * self.c_r)) / self.wheelbase

    def as_array(self) -> np.ndarray:
        """Parameter vector for the compiled functions (order: P_A ... P_FORCE_RATE)."""
        fzf, fzr = self.static_loads
        return np.array(
            [self.a, self.b, self.inertia, self.mass, self.c_f, self.c_r, self.v_slip,
             self.v_brake, TYRE_MODELS[self.tyre_model], self.mu, fzf, fzr, self.brake_balance,
             self.cg_height, self.steer_rate or 0.0, self.force_rate or 0.0],
            dtype=np.float64,
        )

    @property
    def input_low(self) -> np.ndarray:
        return np.array([self.force_min, -self.steer_max])

    @property
    def input_high(self) -> np.ndarray:
        return np.array([self.force_max, self.steer_max])


def _check_range(name: str, value: float, lo: float, hi: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name} must be a finite number in [{lo}, {hi}], got {value!r}")


def v1_vehicle() -> VehicleParams:
    """RightTurn-v1's car: the paper's CLS 63 AMG with saturating tyres, transmittable forces
    and actuator limits. Values and their sources: docs/dynamics.md."""
    return VehicleParams(
        tyre_model="fiala", mu=1.0,
        brake_balance=0.65,  # front-biased, so the front axle locks first (stable under braking)
        force_min=-11000.0,  # total 22 kN = 1.01 m g: full braking saturates at about mu g
        force_max=6000.0,  # front drive, 12 kN total = 5.4 m/s^2, under the front's 2 mu F_zf
        steer_max=0.6,  # [rad] road-wheel angle at full lock
        steer_rate=0.6,  # [rad/s]
        force_rate=55500.0,  # [N/s] per tyre-equivalent: 50 m/s^3 of jerk, 0 -> full brake 0.2 s
    )


@nb.njit(cache=True)
def _fiala(c: float, z: float, f_max: float) -> float:
    """Brush-tyre lateral force for slip z = tan(alpha) and capacity f_max (Pacejka 3.2).

    f_max = 0 (a tyre that transmits mu F_z longitudinally) gives 0 through the saturated
    branch; for tiny f_max the polynomial's terms stay below c |z| (|z| < 3 f_max / c)."""
    z_sl = 3.0 * f_max / c
    if abs(z) >= z_sl:
        return -f_max if z > 0.0 else f_max
    return -c * z + c * c * z * abs(z) / (3.0 * f_max) - c * c * c * z * z * z / (
        27.0 * f_max * f_max)


@nb.njit(cache=True)
def _clip_abs(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


@nb.njit(cache=True, inline="always")
def _brake_fade(r: float) -> float:
    """tanh(r), r >= 0, without the call where it is 1.0: the C library's tanh returns exactly
    1.0 from 22 on (glibc: "|x| >= 22, return +-1"; tests/test_vector_env.py checks it), and at
    speed (v_l >= 2.2 m/s for v_brake = 0.1) the call was a tenth of the integration's time."""
    return 1.0 if r >= 22.0 else math.tanh(r)


# Inlined at the IR level: as separate calls returning tuples they made the linear (v0) path
# ~50 % slower than the paper-only kernel; inlined it is as fast as before (docs/dynamics.md).
@nb.njit(cache=True, inline="always")
def _tyres(x: np.ndarray, u: np.ndarray, p: np.ndarray, sd: float, cd: float
           ) -> tuple[float, float, float, float, float, float]:
    """Per-tyre forces in the tyre frame and loads: (F_lf, F_cf, F_lr, F_cr, F_zf, F_zr);
    ``sd, cd`` are sin and cos of the steer u[1] (computed once by the caller)."""
    v_l, v_c, omega = x[VL], x[VC], x[OMEGA]
    f_l = u[0]
    a, b = p[P_A], p[P_B]
    cf, cr, v_slip, v_brake = p[P_CF], p[P_CR], p[P_VSLIP], p[P_VBRAKE]

    # Braking holds a stopped car rather than reversing it.
    if f_l < 0.0:
        f_l = f_l * _brake_fade(max(v_l, 0.0) / v_brake)
    f_lf, f_lr = f_l, 0.0
    if f_l < 0.0:  # brake balance; driving is on the front axle only
        beta = p[P_BRAKE_FRONT]
        f_lf, f_lr = beta * f_l, (1.0 - beta) * f_l

    v_yf = v_c + a * omega  # (3b)
    v_yr = v_c - b * omega  # (3c)
    v_lf = v_yf * sd + v_l * cd  # (3d), delta_f
    v_cf = v_yf * cd - v_l * sd  # (3e), delta_f
    v_lr = v_l  # (3d), delta_r = 0
    v_cr = v_yr  # (3e), delta_r = 0
    alpha_f = v_cf / math.sqrt(v_lf * v_lf + v_slip * v_slip)  # (4a), regularised
    alpha_r = v_cr / math.sqrt(v_lr * v_lr + v_slip * v_slip)
    f_zf, f_zr = p[P_FZF], p[P_FZR]
    if p[P_TYRE] == TYRE_FIALA:
        mu = p[P_MU]
        h = p[P_HCG]
        if h > 0.0:
            # Quasi-static longitudinal load transfer from the transmittable force command
            # (static-load friction limit): an explicit estimate of m a_x, no algebraic loop.
            f_x = 2.0 * (_clip_abs(f_lf, mu * f_zf) * cd + _clip_abs(f_lr, mu * f_zr))
            dz = f_x * h / (2.0 * (a + b))
            f_zf, f_zr = max(f_zf - dz, _FZ_FLOOR * f_zf), max(f_zr + dz, _FZ_FLOOR * f_zr)
        cap_f, cap_r = mu * f_zf, mu * f_zr
        f_lf = _clip_abs(f_lf, cap_f)  # a tyre transmits at most mu F_z
        f_lr = _clip_abs(f_lr, cap_r)
        # Friction ellipse: the longitudinal force uses up lateral capacity.
        f_cf = _fiala(cf, alpha_f, math.sqrt(max(cap_f * cap_f - f_lf * f_lf, 0.0)))
        f_cr = _fiala(cr, alpha_r, math.sqrt(max(cap_r * cap_r - f_lr * f_lr, 0.0)))
    else:
        f_cf = -cf * alpha_f  # (5a)
        f_cr = -cr * alpha_r
    return f_lf, f_cf, f_lr, f_cr, f_zf, f_zr


@nb.njit(cache=True, inline="always")
def _body_forces(x: np.ndarray, u: np.ndarray, p: np.ndarray, sd: float, cd: float
                 ) -> tuple[float, float, float, float]:
    """Per-tyre forces in the body frame, (F_xf, F_yf, F_xr, F_yr), eqs (5b-c); ``sd, cd``
    are sin and cos of the steer u[1]."""
    f_lf, f_cf, f_lr, f_cr, _, _ = _tyres(x, u, p, sd, cd)
    f_xf = f_lf * cd - f_cf * sd  # (5b)
    f_yf = f_lf * sd + f_cf * cd  # (5c)
    return f_xf, f_yf, f_lr, f_cr  # rear: delta_r = 0


# A plain call (LLVM still inlines it): inlined at numba's IR level, the five calls in
# integrate_actuated_into cost 10 s of compilation (typing five copies of the tyre model).
@nb.njit(cache=True)
def derivatives_into(x: np.ndarray, u: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """:func:`derivatives` written into ``out`` (6,): no allocation, for kernels that integrate
    many trajectories (the ``pdm`` planner's proposals)."""
    derivatives_sc_into(x, u, p, math.sin(u[1]), math.cos(u[1]), out)


@nb.njit(cache=True)
def derivatives_sc_into(x: np.ndarray, u: np.ndarray, p: np.ndarray, sd: float, cd: float,
                        out: np.ndarray) -> None:
    """:func:`derivatives_into` with sin and cos of the steer given: the integrators hold the
    input over a substep's four RK4 stages and compute them once (the same values, so the
    same bits)."""
    v_l, v_c, omega, theta = x[VL], x[VC], x[OMEGA], x[THETA]
    a, b, inertia, mass = p[P_A], p[P_B], p[P_I], p[P_M]
    f_xf, f_yf, f_xr, f_yr = _body_forces(x, u, p, sd, cd)
    st, ct = math.sin(theta), math.cos(theta)
    out[VL] = v_c * omega + (2.0 * f_xf + 2.0 * f_xr) / mass  # (2a)
    out[VC] = -v_l * omega + (2.0 * f_yf + 2.0 * f_yr) / mass  # (2b)
    out[OMEGA] = (2.0 * a * f_yf - 2.0 * b * f_yr) / inertia  # (2c), sign corrected
    out[XE] = v_l * ct - v_c * st  # (6a)
    out[YE] = v_l * st + v_c * ct  # (6b)
    out[THETA] = omega  # (6c)


@nb.njit(cache=True, fastmath=False)
def derivatives(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Continuous-time model x_dot = f(x, u), eq (7), with the (2c) sign corrected."""
    out = np.empty(6)
    derivatives_into(x, u, p, out)
    return out


@nb.njit(cache=True)
def tyre_forces(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Per-tyre forces [N] in the tyre frame, loads [N] and friction utilisation, indexed by
    ``TF_*``: ``util = sqrt(F_l^2 + F_c^2) / (mu F_z)`` (> 1 only with linear tyres)."""
    f_lf, f_cf, f_lr, f_cr, f_zf, f_zr = _tyres(x, u, p, math.sin(u[1]), math.cos(u[1]))
    mu = p[P_MU]
    out = np.empty(N_TYRE_OUT)
    out[TF_LF], out[TF_CF], out[TF_LR], out[TF_CR] = f_lf, f_cf, f_lr, f_cr
    out[TF_ZF], out[TF_ZR] = f_zf, f_zr
    out[TF_UTIL_F] = math.sqrt(f_lf * f_lf + f_cf * f_cf) / (mu * f_zf)
    out[TF_UTIL_R] = math.sqrt(f_lr * f_lr + f_cr * f_cr) / (mu * f_zr)
    return out


@nb.njit(cache=True)
def accelerations(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Body-frame acceleration of the CoG from the tyre forces: [a_lon, a_lat] [m/s^2]
    (= (2F_xf + 2F_xr)/m, (2F_yf + 2F_yr)/m, what an accelerometer reads) and yaw
    acceleration [rad/s^2], eq (2c)."""
    a, b, inertia, mass = p[P_A], p[P_B], p[P_I], p[P_M]
    f_xf, f_yf, f_xr, f_yr = _body_forces(x, u, p, math.sin(u[1]), math.cos(u[1]))
    out = np.empty(3)
    out[0] = (2.0 * f_xf + 2.0 * f_xr) / mass
    out[1] = (2.0 * f_yf + 2.0 * f_yr) / mass
    out[2] = (2.0 * a * f_yf - 2.0 * b * f_yr) / inertia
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
def _actuate(applied: np.ndarray, command: np.ndarray, p: np.ndarray, dt: float) -> None:
    """One substep of the actuators, in place: ``applied`` moves towards ``command`` by at most
    ``P_FORCE_RATE dt`` (force) and ``P_STEER_RATE dt`` (steer); a rate of 0 is instantaneous."""
    force_rate, steer_rate = p[P_FORCE_RATE], p[P_STEER_RATE]
    if force_rate > 0.0:
        applied[0] += _clip_abs(command[0] - applied[0], force_rate * dt)
    else:
        applied[0] = command[0]
    if steer_rate > 0.0:
        applied[1] += _clip_abs(command[1] - applied[1], steer_rate * dt)
    else:
        applied[1] = command[1]


@nb.njit(cache=True)
def actuate(applied: np.ndarray, command: np.ndarray, p: np.ndarray, dt: float) -> np.ndarray:
    """The applied input after one substep of ``dt`` towards ``command`` (a new array)."""
    out = applied.copy()
    _actuate(out, command, p, dt)
    return out


@nb.njit(cache=True)
def integrate_actuated(
    x: np.ndarray, applied: np.ndarray, command: np.ndarray, p: np.ndarray, dt: float,
    n_steps: int, method: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Hold the *command* for ``n_steps`` substeps; every substep the actuators first move
    towards it within their rate limits (:func:`actuate`), then the state advances under the
    applied input. Returns the final state and applied input (new arrays). With no rate limits
    this is :func:`integrate` (the applied input equals the command)."""
    u = applied.copy()
    for _ in range(n_steps):
        _actuate(u, command, p, dt)
        if method == RK4:
            x = rk4_step(x, u, p, dt)
        else:
            x = euler_step(x, u, p, dt)
    return x, u


@nb.njit(cache=True)
def _stage_into(x: np.ndarray, k: np.ndarray, h: float, out: np.ndarray) -> None:
    """out = x + h k with v_l clamped to >= 0 (an RK4 stage state, as :func:`_forward`)."""
    for i in range(N_STATE):
        out[i] = x[i] + h * k[i]
    if out[VL] < 0.0:
        out[VL] = 0.0


@nb.njit(cache=True)
def integrate_actuated_into(
    x: np.ndarray, applied: np.ndarray, command: np.ndarray, p: np.ndarray, dt: float,
    n_steps: int, method: int, work: np.ndarray,
) -> None:
    """:func:`integrate_actuated` in place: ``x`` and ``applied`` are advanced, nothing is
    allocated (``work`` is a (5, 6) scratch array). The same operations in the same order, so
    the result equals :func:`integrate_actuated`'s (tests/test_pdm.py); for planners
    that simulate many candidate trajectories per control step."""
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    for _ in range(n_steps):
        _actuate(applied, command, p, dt)
        sd, cd = math.sin(applied[1]), math.cos(applied[1])
        if method == RK4:
            derivatives_sc_into(x, applied, p, sd, cd, k1)
            _stage_into(x, k1, 0.5 * dt, xs)
            derivatives_sc_into(xs, applied, p, sd, cd, k2)
            _stage_into(x, k2, 0.5 * dt, xs)
            derivatives_sc_into(xs, applied, p, sd, cd, k3)
            _stage_into(x, k3, dt, xs)
            derivatives_sc_into(xs, applied, p, sd, cd, k4)
            for i in range(N_STATE):
                x[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        else:
            derivatives_sc_into(x, applied, p, sd, cd, k1)
            for i in range(N_STATE):
                x[i] = x[i] + dt * k1[i]
        if x[VL] < 0.0:
            x[VL] = 0.0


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


# Output of vehicle_report.
(VR_A_LON, VR_A_LAT, VR_YAW_ACC, VR_UTIL_F, VR_UTIL_R) = range(5)


@nb.njit(cache=True)
def vehicle_report(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`accelerations` and the two axles' friction utilisation in one call (the env's
    per-step info), indexed by ``VR_*``."""
    acc = accelerations(x, u, p)
    tf = tyre_forces(x, u, p)
    out = np.empty(5)
    out[VR_A_LON], out[VR_A_LAT], out[VR_YAW_ACC] = acc[0], acc[1], acc[2]
    out[VR_UTIL_F], out[VR_UTIL_R] = tf[TF_UTIL_F], tf[TF_UTIL_R]
    return out
