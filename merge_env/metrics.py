"""Per-step safety and comfort metrics shared by every policy (reported in ``info``)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import safety
from merge_env.dynamics import (
    OMEGA,
    P_A,
    P_B,
    P_CF,
    P_CR,
    P_M,
    P_VBRAKE,
    P_VSLIP,
    VC,
    VL,
    derivatives,
)
from merge_env.traffic import T_HEADING, T_VMEAN, T_X, T_Y

# Layout of the packed metric parameters handed to the compiled kernel. M_NPRED (the
# prediction length of the MPC-style 3-sigma ellipses the renderer draws) is not used by the
# kernel: collision_probability is a one-step quantity (docs/metrics.md).
(M_EGO_L, M_EGO_W, M_T_L, M_T_W, M_TR, M_DBC, M_A_EGO, M_A_T, M_SX2, M_SY2, M_DT, M_NPRED,
 M_TTC_H) = range(13)
N_METRIC_PARAMS = 13


@nb.njit(cache=True)
def safety_metrics(ego: np.ndarray, targets: np.ndarray, mp: np.ndarray
                   ) -> tuple[np.ndarray, bool, float, float, int]:
    """eta per target, collision, collision probability, time to collision, targets ahead.

    eta uses the current (perfectly known) target position, so d_u = 0; targets ahead counts
    the targets whose centre is further along road gamma (+x) than the ego's.
    """
    n = targets.shape[0]
    etas = np.empty(n)
    collided = False
    p_max = 0.0
    ttc = math.inf
    ahead = 0
    ex, ey, eth = ego[3], ego[4], ego[5]
    v_ego = max(ego[0], 0.0)
    for j in range(n):
        tx, ty, th, v = targets[j, T_X], targets[j, T_Y], targets[j, T_HEADING], targets[j, T_VMEAN]
        d_l, d_c = safety.safe_axes(0.0, 0.0, v, v_ego, mp[M_T_L], mp[M_T_W], mp[M_EGO_L],
                                    mp[M_DBC], mp[M_TR], mp[M_A_EGO], mp[M_A_T])
        etas[j] = safety.eta(ex, ey, tx, ty, th, d_l, d_c)
        if tx > ex:
            ahead += 1
        if safety.rectangles_overlap(ex, ey, eth, mp[M_EGO_L], mp[M_EGO_W], tx, ty, th,
                                     mp[M_T_L], mp[M_T_W]):
            collided = True
        vx, vy = v * math.cos(th), v * math.sin(th)
        # The probability that the footprints overlap within the current control step: now
        # (the ground truth, 0 or 1) or at its end, the target at the tracker's one-step
        # prediction N(x + R W' dt, R Q R^T dt^2) (eq 20 from P_0 = 0), the ego at constant
        # velocity (docs/metrics.md). Far targets cannot reach the ego within a step: skip them.
        if math.hypot(tx - ex, ty - ey) < (v + v_ego) * mp[M_DT] + 15.0:
            p = safety.collision_probability(ego, tx, ty, th, vx, vy, mp[M_SX2], mp[M_SY2],
                                             mp[M_DT], 1, mp[M_EGO_L], mp[M_EGO_W],
                                             mp[M_T_L], mp[M_T_W])
            p_max = max(p_max, p)
        t = safety.time_to_collision(ego, tx, ty, th, vx, vy, mp[M_EGO_L], mp[M_EGO_W],
                                     mp[M_T_L], mp[M_T_W], mp[M_TTC_H])
        ttc = min(ttc, t)
    return etas, collided, p_max, ttc, ahead


# --------------------------------------------------------------------------- vehicle metrics

G = 9.81  # [m/s^2]
# v0's linear tyres have no friction limit of their own; tyre utilisation is reported against
# dry asphalt (docs/metrics.md). RightTurn-v1 reports its own configured mu.
MU_V0 = 1.0


@nb.njit(cache=True)
def vehicle_metrics(ego: np.ndarray, u: np.ndarray, p: np.ndarray, mu: float
                    ) -> tuple[float, float, float, float, float]:
    """Body-frame accelerations and tyre utilisation of the v0 (linear-tyre) bicycle.

    Returns ``(a_lon, a_lat, yaw_accel, util_front, util_rear)``: a_lon = v_l' - v_c omega and
    a_lat = v_c' + v_l omega [m/s^2] (the acceleration of the centre of gravity in the body
    frame, from eq (7)'s derivatives, i.e. from the state and the tyre forces), omega'
    [rad/s^2], and per axle the combined tyre force over mu F_z with static loads
    F_z,f = m g b / (2 L), F_z,r = m g a / (2 L) per tyre.
    """
    d = derivatives(ego, u, p)
    v_l, v_c, omega = ego[VL], ego[VC], ego[OMEGA]
    a_lon = d[VL] - v_c * omega
    a_lat = d[VC] + v_l * omega
    # Tyre forces of eqs (3)-(5), as dynamics.derivatives forms them (with its brake fade).
    a, b, mass = p[P_A], p[P_B], p[P_M]
    f_lf, delta = u[0], u[1]
    if f_lf < 0.0:
        f_lf = f_lf * math.tanh(max(v_l, 0.0) / p[P_VBRAKE])
    sd, cd = math.sin(delta), math.cos(delta)
    v_yf = v_c + a * omega
    v_lf = v_yf * sd + v_l * cd
    v_cf = v_yf * cd - v_l * sd
    alpha_f = v_cf / math.sqrt(v_lf * v_lf + p[P_VSLIP] * p[P_VSLIP])
    alpha_r = (v_c - b * omega) / math.sqrt(v_l * v_l + p[P_VSLIP] * p[P_VSLIP])
    f_cf = -p[P_CF] * alpha_f
    f_cr = -p[P_CR] * alpha_r
    wheelbase = a + b
    fz_f = mass * G * b / (2.0 * wheelbase)
    fz_r = mass * G * a / (2.0 * wheelbase)
    util_f = math.hypot(f_lf, f_cf) / (mu * fz_f)
    util_r = abs(f_cr) / (mu * fz_r)
    return a_lon, a_lat, d[OMEGA], util_f, util_r


def vehicle_info(ego: np.ndarray, u: np.ndarray, p: np.ndarray, mu: float = MU_V0
                 ) -> dict[str, object]:
    """The info keys ``accel_lon``, ``accel_lat``, ``yaw_accel``, ``tyre_utilisation`` (front,
    rear) and ``mu`` of the shared contract (HELPERS.md), for the state after a step under the
    applied input ``u`` (held over the step)."""
    a_lon, a_lat, yaw_acc, u_f, u_r = vehicle_metrics(ego, np.asarray(u, dtype=np.float64), p, mu)
    return {"accel_lon": float(a_lon), "accel_lat": float(a_lat), "yaw_accel": float(yaw_acc),
            "tyre_utilisation": np.array([u_f, u_r]), "mu": float(mu)}
