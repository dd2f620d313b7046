"""The safety core (docs/safety-core.md): one owner for each safety concept.

* :mod:`merge_env.safety.route`: the route tables, the ego's route coordinates, "is this target
  in road gamma's lane", the stop line and the end of the conflict zone.
* :mod:`merge_env.safety.pursuit`: the one pure-pursuit kernel.
* :mod:`merge_env.safety.occupancy`: where a sensed target can be, for each behaviour class.
* :mod:`merge_env.safety.calibration`: the occupancy's k, calibrated path-wise by Monte Carlo.
* :mod:`merge_env.safety.rollouts`: the *stop* and *clear* fail-safes at the car's real
  capability, checked against the occupancy.
* :mod:`merge_env.safety.verifier`: ``FailSafeVerifier`` (one constructor, ``from_env_config``),
  ``TargetSet``, ``Verdict``, the phantom, "can the ego still stop before the line".
* :mod:`merge_env.safety.choice`: which fail-safe to execute, and what to do when none is
  verified.
* :mod:`merge_env.safety.capability`: the distance a verified merge needs.
* :mod:`merge_env.safety.region`: the paper's safe region (Fig. 4, eq 22), rectangle overlap and
  separation, collision probability and time to collision, as the metrics and the MPC use them
  (re-exported here: ``from merge_env import safety; safety.eta(...)``).

The IDM kernel is the traffic's own (:func:`merge_env.traffic.idm_acceleration`).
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
