"""Which of the guarantee's assumptions a collision's target broke (docs/safety-core.md).

The verifier's guarantee rests on (a) a sensed target staying in road gamma's lane with its
mean speed within the speed limit, inside its behaviour's occupancy, and (b) an unsensed one
being no nearer than the sensing radius. A collision that happens anyway is recorded with the
assumption its target broke, read from the world's truth over the episode:

* ``"(a) lane"``: the target's centre left road gamma's lane (the occupancy's lane band takes
  its lateral spread inside the lane);
* ``"(a) speed"``: its mean speed exceeded the speed limit;
* ``"(b) sensing"``: it was first inside the sensing radius more than one step's travel inside
  the radius's edge (it appeared within sight, where the phantom assumes nobody is);
* ``"none"``: none of these; the target stayed within what the verifier assumes of it as far as
  the truth shows, so the collision is the policy's (no verifier, or an action it did not
  check) or a deviation inside the occupancy's calibrated tail.
"""

from __future__ import annotations

import math

import numpy as np

from merge_env import geometry as geo
from merge_env.traffic import T_VMEAN, T_X, T_Y

ASSUMPTIONS = ("(a) lane", "(a) speed", "(b) sensing", "none")
SPEED_TOLERANCE = 1e-6  # [m/s] a mean speed at the limit itself keeps the assumption


def broken_assumption(ego: np.ndarray, targets: np.ndarray, target: int, *, dt: float,
                      speed_limit: float, sensing_radius: float,
                      lane_half_width: float = 0.5 * geo.LANE_WIDTH) -> tuple[str, str]:
    """``(assumption, detail)`` for the collision of the ego with ``target``: ego (N, 6) and
    targets (N, n, 7) the world's states from reset to the contact (merge_env.traffic's
    columns), the first broken assumption of :data:`ASSUMPTIONS` in that order."""
    tr = np.asarray(targets, dtype=np.float64)[:, target]
    eg = np.asarray(ego, dtype=np.float64)
    off = np.abs(tr[:, T_Y] - geo.GAMMA_Y)
    k = int(np.argmax(off))
    if off[k] > lane_half_width:
        return "(a) lane", (f"its centre was {off[k] - lane_half_width:.2f} m outside road "
                            f"gamma's lane at t = {k * dt:.1f} s")
    k = int(np.argmax(tr[:, T_VMEAN]))
    if tr[k, T_VMEAN] > speed_limit + SPEED_TOLERANCE:
        return "(a) speed", (f"its mean speed was {tr[k, T_VMEAN]:.2f} m/s > {speed_limit:.2f} "
                             f"m/s at t = {k * dt:.1f} s")
    dist = np.hypot(tr[:, T_X] - eg[:, 3], tr[:, T_Y] - eg[:, 4])
    inside = np.flatnonzero(dist <= sensing_radius)
    if inside.size and inside[0] > 0:
        j = int(inside[0])
        depth = sensing_radius - float(dist[j])
        step = speed_limit * dt + math.hypot(eg[j, 0], eg[j, 1]) * dt
        if depth > step:
            return "(b) sensing", (f"first within sight {depth:.1f} m inside the "
                                   f"{sensing_radius:.0f} m radius at t = {j * dt:.1f} s")
    return "none", "lane, mean speed and sensing held: not a broken assumption of the target"


__all__ = ["ASSUMPTIONS", "broken_assumption"]
