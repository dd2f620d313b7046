"""Per-step safety and comfort metrics shared by every policy (reported in ``info``)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from merge_env import safety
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
