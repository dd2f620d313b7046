"""The safety core's capability and calibration: the distance a verified merge needs
(merge_env.safety.capability; docs/sensing-limit.md's table, issue 32 item 5) and the
occupancy's path-wise calibration against the world (merge_env.safety.calibration, item 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_env import geometry as geo
from merge_env.config import TrafficConfig, load_env_config
from merge_env.safety import capability as cap
from merge_env.safety.calibration import (
    EXIT_BAR,
    K_NON_YIELDING,
    exit_fraction,
    occupancy_exits,
    occupancy_sigmas,
    path_wise_k,
    simulate_deviations,
)
from merge_env.safety.verifier import FailSafeVerifier, TargetSet

# docs/sensing-limit.md's table: (start, target speed) -> distance [m] (v2's car, the paper's
# non-yielding targets, k = K_NON_YIELDING, no phantom)
TABLE = {
    ("rest", 10.0): 23.5, ("rest", 12.5): 31.0, ("rest", 15.0): 39.5,
    ("3 m/s", 10.0): 17.75, ("3 m/s", 12.5): 23.75, ("3 m/s", 15.0): 31.0,
    ("6 m/s, 10 m before", 10.0): 29.25, ("6 m/s, 10 m before", 12.5): 38.25,
    ("6 m/s, 10 m before", 15.0): 48.25,
}
STARTS = {"rest": (0.0, 0.0), "3 m/s": (3.0, 0.0), "6 m/s, 10 m before": (6.0, 10.0)}


@pytest.fixture(scope="module")
def verifier() -> FailSafeVerifier:
    return FailSafeVerifier.from_env_config(load_env_config(None, 2), TrafficConfig(),
                                            phantom=False)


def test_clear_runs_the_real_car_to_the_limit_on_the_road(verifier) -> None:
    """From rest at the stop line, with a follower far behind, clear reaches the speed limit
    in under 4 s (the car's 2 x 6000 N over 2220 kg, through the turn), never exceeds it by
    more than the deadbeat loop's overshoot, and keeps its centre in the lane."""
    ego, applied = cap.stop_line_start(verifier, 0.0)
    far = TargetSet.from_arrays([[float(ego[3]) - 250.0, geo.GAMMA_Y, 15.0, 0.0]])
    rows = verifier.trace(ego, applied, far)["clear"]
    speed = rows[:, 8]
    assert speed.max() <= 15.25 and speed[-1] >= 14.95
    assert rows[np.argmax(speed >= 14.95), 0] < 4.0
    offsets = [abs(geo.route_features(r[4], r[5])[0]) for r in rows]
    assert max(offsets) < 0.5 * geo.LANE_WIDTH


@pytest.mark.parametrize("key", sorted(TABLE))
def test_the_distance_table(verifier, key) -> None:
    start, speed = key
    ego, applied = cap.stop_line_start(verifier, *STARTS[start])
    assert cap.required_distance(verifier, ego, applied, speed) == TABLE[key]


def test_from_rest_a_merge_in_front_of_15_mps_needs_at_most_60_m(verifier) -> None:
    ego, applied = cap.stop_line_start(verifier, 0.0)
    assert cap.merge_holds(verifier, ego, applied, 60.0, 15.0)
    assert cap.required_distance(verifier, ego, applied, 15.0) <= 60.0


def test_the_merge_holds_beyond_the_distance_and_not_short_of_it(verifier) -> None:
    """required_distance bisects: holding is monotone in the distance (checked on a grid)."""
    ego, applied = cap.stop_line_start(verifier, 0.0)
    grid = [cap.merge_holds(verifier, ego, applied, d, 15.0) for d in np.arange(0, 150, 2.5)]
    first = grid.index(True)
    assert all(grid[first:]) and not any(grid[:first])
    assert abs(2.5 * first - TABLE[("rest", 15.0)]) <= 2.5


@pytest.mark.parametrize("speed_rate", [math.inf, 9.81, 4.905], ids=["v1", "v2", "v2-wet"])
def test_the_occupancy_holds_non_yielding_targets_path_wise(speed_rate: float) -> None:
    """At most 0.2 % of the targets leave the occupancy at any 0.1 s sample over 8 s, in the
    world's own traffic kernel, on seeds the constant was not calibrated on; and at the
    per-sample 3 sigma many more do."""
    along, across = simulate_deviations(20000, 80, 15.0, 3.0, 0.707, 1.0, speed_rate,
                                        np.random.default_rng(424242))
    s_l, s_c = occupancy_sigmas(80, 3.0, 0.707, 1.0)
    assert exit_fraction(along, across, s_l, s_c, K_NON_YIELDING) <= EXIT_BAR
    assert path_wise_k(along, across, s_l, s_c) <= K_NON_YIELDING
    assert exit_fraction(along, across, s_l, s_c, 3.0) > 0.05


@pytest.mark.parametrize("behaviour", [None, "paper"], ids=["idm", "nonyielding"])
def test_the_verifiers_occupancy_holds_the_worlds_targets_path_wise(behaviour) -> None:
    """The calibration bar on the world itself: tracked targets of v2 `random` (IDM) and of
    its non-yielding variant leave the verifier's occupancy at some 0.1 s sample over 8 s in
    at most 0.2 % of the cases (seeds the occupancy was not tuned on). v1 and the wet road:
    the slow test below, on 100 seeds each."""
    exits, n = occupancy_exits("merge_env/RightTurn-v2", range(930000, 930024), "random",
                               behaviour)
    assert n > 2000
    assert exits / n <= EXIT_BAR


@pytest.mark.slow
@pytest.mark.parametrize("env_id, scenario, behaviour", [
    ("merge_env/RightTurn-v2", "random", None), ("merge_env/RightTurn-v2", "random", "paper"),
    ("merge_env/RightTurn-v1", "random", None), ("merge_env/RightTurn-v1", "random", "paper"),
    ("merge_env/RightTurn-v2", "random-wet", None)])
def test_the_occupancy_holds_on_more_seeds(env_id: str, scenario: str, behaviour) -> None:
    exits, n = occupancy_exits(env_id, range(940000, 940100), scenario, behaviour)
    assert n > (8000 if env_id.endswith("v2") else 2000)  # v1 senses 35 m: fewer tracks
    assert exits / n <= EXIT_BAR
