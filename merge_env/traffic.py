"""Target vehicles: kinematics (1), the stochastic velocity model and its Gaussian prediction
(eqs 19-21).

Each target keeps to the centre of road gamma. Its velocity in its own lane frame,
W = [v_x, v_y], is redrawn every environment step (0.1 s) as W ~ N(W', Q), Q = diag(sigma_x^2,
sigma_y^2), and held over the step (zero-order hold). The mean W' is

* ``paper`` behaviour: v_x' = the target's nominal speed, constant, regardless of the ego;
* ``idm`` behaviour: v_x' follows the Intelligent Driver Model behind the nearest vehicle ahead
  in its lane (another target, or the ego once it is in the lane), braking at most
  ``max_decel``;

and v_y' = -k_lat * e_y, a lane-keeping pull towards the centre line (k_lat = 0 gives the
paper's pure random walk). The prediction below uses the same step T = 0.1 s, so the
propagated covariance is that of the simulated process (see docs/traffic-noise.md).

With a finite ``speed_rate`` (RightTurn-v2: mu g of the episode's road) the driven speed
W_x moves by at most ``speed_rate * dt`` a step, up or down: a car brakes within friction.
The bound is symmetric because a one-sided one would bias the paper's noise upwards (+0.76 m/s
on the mean speed, docs/world-v2.md); the IDM mean brakes at most min(max_decel, speed_rate),
which the env passes in ``idm[5]``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

BEHAVIOUR_PAPER = 0
BEHAVIOUR_IDM = 1
BEHAVIOURS = {"paper": BEHAVIOUR_PAPER, "idm": BEHAVIOUR_IDM}

# Columns of the target state array (one row per target).
T_X, T_Y, T_HEADING, T_VMEAN, T_V0, T_WX, T_WY = range(7)
N_TARGET_COLS = 7


@nb.njit(cache=True)
def idm_acceleration(v: float, v0: float, gap: float, v_lead: float, a_max: float,
                     b_comf: float, headway: float, s0: float, delta: float,
                     max_decel: float) -> float:
    """The Intelligent Driver Model (Treiber, Hennecke & Helbing 2000) as the world's targets
    drive it [m/s^2]: a_max (1 - (v / v0)^delta - (s* / s)^2), s* = s0 + max(0, v T +
    v (v - v_lead) / (2 sqrt(a_max b))), the bumper gap s floored at 0.1 m (``gap`` = inf or
    1e9: free road), braking at most ``max_decel``. The one IDM kernel: the traffic, the
    occupancy's IDM class and the policies that follow a leader use it."""
    free = 1.0 - (v / v0) ** delta if v0 > 0.0 else -1.0
    s_star = s0 + max(
        0.0, v * headway + v * (v - v_lead) / (2.0 * math.sqrt(a_max * b_comf)))
    gap = max(gap, 0.1)
    acc = a_max * (free - (s_star / gap) ** 2)
    return max(acc, -max_decel)


@nb.njit(cache=True)
def traffic_step(
    targets: np.ndarray,
    noise: np.ndarray,
    dt: float,
    sigma_x: float,
    sigma_y: float,
    lane_y: float,
    k_lat: float,
    behaviour: int,
    idm: np.ndarray,
    ego_x: float,
    ego_y: float,
    ego_speed: float,
    ego_in_lane: bool,
    vehicle_length: float,
    speed_rate: float,
) -> None:
    """Advance every target by one environment step, in place.

    ``noise`` holds standard normal draws, shape (n, 2); ``idm`` = [a_max, b_comf, T_headway,
    s0, delta, max_decel]; ``speed_rate`` [m/s^2] bounds the driven speed's change per second
    (``math.inf``: no bound, v0 and v1).
    """
    n = targets.shape[0]
    if behaviour == BEHAVIOUR_IDM:
        a_max, b_comf, headway, s0, delta = idm[0], idm[1], idm[2], idm[3], idm[4]
        max_decel = idm[5]
        new_v = np.empty(n)
        for j in range(n):
            xj, v = targets[j, T_X], targets[j, T_VMEAN]
            gap, v_lead = 1e9, 0.0
            for k in range(n):
                if k != j and targets[k, T_X] > xj:
                    g = targets[k, T_X] - xj - vehicle_length
                    if g < gap:
                        gap, v_lead = g, targets[k, T_VMEAN]
            if ego_in_lane and ego_x > xj:
                g = ego_x - xj - vehicle_length
                if g < gap:
                    gap, v_lead = g, ego_speed
            acc = idm_acceleration(v, targets[j, T_V0], gap, v_lead, a_max, b_comf, headway,
                                   s0, delta, max_decel)
            new_v[j] = max(v + acc * dt, 0.0)
        for j in range(n):
            targets[j, T_VMEAN] = new_v[j]
    for j in range(n):
        heading = targets[j, T_HEADING]
        e_y = targets[j, T_Y] - lane_y
        wx = targets[j, T_VMEAN] + sigma_x * noise[j, 0]
        wy = -k_lat * e_y + sigma_y * noise[j, 1]
        if wx < 0.0:
            wx = 0.0  # a stopped target does not jitter backwards
        if speed_rate < math.inf:  # within friction (v2); W_x >= 0 stays so
            step = speed_rate * dt
            wx = min(max(wx, targets[j, T_WX] - step), targets[j, T_WX] + step)
        c, s = math.cos(heading), math.sin(heading)
        targets[j, T_X] += (c * wx - s * wy) * dt  # eq (1a), W rotated by R
        targets[j, T_Y] += (s * wx + c * wy) * dt  # eq (1b)
        targets[j, T_WX] = wx
        targets[j, T_WY] = wy


@nb.njit(cache=True)
def predict_gaussian(
    x: float,
    y: float,
    heading: float,
    w_mean_x: float,
    w_mean_y: float,
    sigma_x2: float,
    sigma_y2: float,
    dt: float,
    n_samples: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Propagate the target's position Gaussian, eqs (19)-(21).

    The mean advances with R W' T, the covariance with P_{i+1} = P_i + R Q R^T T^2, starting
    from a perfectly measured position (P_0 = 0). Heading is the (straight) lane tangent, so
    R is constant. Returns means (n_samples+1, 2) and covariances (n_samples+1, 2, 2); index i is
    time i*dt.
    """
    c, s = math.cos(heading), math.sin(heading)
    vx = c * w_mean_x - s * w_mean_y
    vy = s * w_mean_x + c * w_mean_y
    # R Q R^T
    q00 = c * c * sigma_x2 + s * s * sigma_y2
    q01 = c * s * (sigma_x2 - sigma_y2)
    q11 = s * s * sigma_x2 + c * c * sigma_y2
    means = np.empty((n_samples + 1, 2))
    covs = np.zeros((n_samples + 1, 2, 2))
    means[0, 0], means[0, 1] = x, y
    t2 = dt * dt
    for i in range(n_samples):
        means[i + 1, 0] = means[i, 0] + vx * dt  # eq (19)
        means[i + 1, 1] = means[i, 1] + vy * dt
        covs[i + 1, 0, 0] = covs[i, 0, 0] + q00 * t2  # eq (20)
        covs[i + 1, 0, 1] = covs[i, 0, 1] + q01 * t2
        covs[i + 1, 1, 0] = covs[i + 1, 0, 1]
        covs[i + 1, 1, 1] = covs[i, 1, 1] + q11 * t2
    return means, covs


def covariance_ellipse(cov: np.ndarray, n_sigma: float = 3.0) -> tuple[float, float, float]:
    """Semi-axes and orientation [rad] of the n-sigma ellipse of a 2x2 covariance."""
    vals, vecs = np.linalg.eigh(np.asarray(cov, dtype=float))
    vals = np.clip(vals, 0.0, None)
    major = int(np.argmax(vals))
    angle = math.atan2(vecs[1, major], vecs[0, major])
    return n_sigma * math.sqrt(vals[major]), n_sigma * math.sqrt(vals[1 - major]), angle
