"""The safety core (docs/safety-core.md): one owner for each safety concept.

* :mod:`merge_env.safety.region`: the paper's safe region (Fig. 4, eq 22), rectangle overlap and
  separation, collision probability and time to collision, as the metrics and the MPC use them
  (re-exported here: ``from merge_env import safety; safety.eta(...)``).
* :mod:`merge_env.safety.capability`: the ego's *clear* at its real capability, rolled out with
  the world's own dynamics and actuator limits at mu_hat with one stated margin, and the
  distance a merge in front of a non-yielding target needs (issue 32, items 2 and 5).
* :mod:`merge_env.safety.calibration`: the occupancy's k, calibrated path-wise by Monte Carlo
  against the world's own traffic kernel (non-yielding targets) and episodes (IDM targets).
* :mod:`merge_env.safety.reachable`: the IDM class's occupancy, the band of positions its mean
  speed can reach.

The shared fail-safe verifier (*stop* / *clear*, ``TargetSet``, ``Verdict``, the phantom) is still
:mod:`merge_env.failsafe`; docs/safety-core.md says what moves here next and in which order.
"""

from merge_env.safety.region import (
    braking_space,
    bumper_gap,
    collision_probability,
    eta,
    follower_braking_space,
    rectangle_separation,
    rectangles_overlap,
    safe_axes,
    time_to_collision,
)

__all__ = [
    "braking_space",
    "bumper_gap",
    "collision_probability",
    "eta",
    "follower_braking_space",
    "rectangle_separation",
    "rectangles_overlap",
    "safe_axes",
    "time_to_collision",
]
