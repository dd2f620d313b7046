"""The ego's clear at its real capability (merge_env.safety.capability) and the occupancy's
path-wise calibration against the world's traffic kernel (merge_env.safety.calibration):
issue 32's distance table and calibration bar, docs/safety-core.md."""

from __future__ import annotations

import math

import numpy as np
import pytest

from merge_env import geometry as geo
from merge_env.config import TrafficConfig, load_env_config
from merge_env.failsafe import FailSafeVerifier
from merge_env.safety import capability as cap
from merge_env.safety.calibration import (
    EXIT_BAR,
    K_NON_YIELDING,
    exit_fraction,
    occupancy_sigmas,
    path_wise_k,
    simulate_deviations,
)

# docs/safety-core.md's table: (start, target speed) -> distance [m] at K_NON_YIELDING
TABLE = {
    ("rest", 10.0): 25.75, ("rest", 12.5): 33.75, ("rest", 15.0): 43.0,
    ("3 m/s", 10.0): 18.75, ("3 m/s", 12.5): 25.0, ("3 m/s", 15.0): 32.5,
    ("6 m/s, 10 m before", 10.0): 32.0, ("6 m/s, 10 m before", 12.5): 41.25,
    ("6 m/s, 10 m before", 15.0): 52.0,
}
STARTS = {"rest": (0.0, 0.0), "3 m/s": (3.0, 0.0), "6 m/s, 10 m before": (6.0, 10.0)}


@pytest.fixture(scope="module")
def world():
    cfg = load_env_config(None, 2)
    verifier = FailSafeVerifier.from_env_config(cfg, TrafficConfig())
    rolls = {}
    for name, (speed, before) in STARTS.items():
        ego, applied = cap.stop_line_start(verifier, speed, before)
        rolls[name] = cap.clear_rollout(verifier, cfg.vehicle.as_array(), ego, applied, 1.0)
    return verifier, rolls


def test_clear_runs_the_real_car_within_the_margin_and_on_the_road(world) -> None:
    verifier, rolls = world
    for roll in rolls.values():
        # the road may be MU_MARGIN worse than estimated: the tyres never use all of that road
        assert roll.peak_utilisation < 1.0
        offsets = [abs(geo.route_features(e[3], e[4])[0]) for e in roll.ego]
        assert max(offsets) < 0.5 * geo.LANE_WIDTH  # the centre stays in the lane
        assert roll.speed.max() <= 15.25  # the deadbeat speed loop overshoots the limit by 0.11
        assert roll.speed[-1] > 14.9
    # from rest, 15 m/s in under 4 s: the car's 2 x 6000 N over 2220 kg, through the turn
    rest = rolls["rest"]
    assert rest.t[np.argmax(rest.speed >= 14.95)] < 4.0


@pytest.mark.parametrize("key", sorted(TABLE))
def test_the_distance_table(world, key) -> None:
    verifier, rolls = world
    start, speed = key
    d = cap.required_distance(rolls[start], speed, K_NON_YIELDING, **cap.occupancy_args(verifier))
    assert d == TABLE[key]


def test_from_rest_a_merge_in_front_of_15_mps_needs_at_most_60_m(world) -> None:
    assert TABLE[("rest", 15.0)] <= 60.0


def test_the_merge_holds_beyond_the_distance_and_not_short_of_it(world) -> None:
    """required_distance bisects: holding is monotone in the distance (checked on a grid)."""
    verifier, rolls = world
    occ = cap.occupancy_args(verifier)
    roll = rolls["rest"]
    x = float(roll.ego[0, 3])
    grid = [cap.merge_holds(roll, x - d, 15.0, K_NON_YIELDING, **occ)[0]
            for d in np.arange(0.0, 150.0, 2.5)]
    first = grid.index(True)
    assert all(grid[first:]) and not any(grid[:first])
    assert abs(2.5 * first - TABLE[("rest", 15.0)]) <= 2.5


def test_a_target_that_passes_first_is_not_a_merge_in_front_of_it(world) -> None:
    verifier, rolls = world
    roll = rolls["rest"]
    ok, _ = cap.merge_holds(roll, float(roll.ego[0, 3]) + 30.0, 15.0, 3.0,
                            **cap.occupancy_args(verifier))
    assert not ok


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


def _band_exits(env_id: str, scenario: str, seeds: range, k: float) -> tuple[float, float, int]:
    """(share outside the reachable band, share outside the constant-speed box, paths)."""
    from merge_env.occupancy import NOISE_STEP
    from merge_env.safety.calibration import idm_paths
    from merge_env.safety.reachable import band_edges

    paths = idm_paths(env_id, seeds, scenario)
    v0_max = load_env_config(None, 2).speed_limit
    times = NOISE_STEP * np.arange(1, paths.future.shape[1] + 1)
    sigma_x2 = TrafficConfig().sigma_x2
    reach = const = 0
    for x0, v0, future in zip(paths.x0, paths.v0, paths.future, strict=True):
        rear, front = band_edges(x0, v0, times, k, 0.0, sigma_x2, NOISE_STEP, paths.a_max,
                                 paths.delta, v0_max, paths.b_max)
        reach += bool(np.any((future > front) | (future < rear)))
        const += bool(np.any(np.abs(future - x0 - v0 * times)
                             > k * np.sqrt(sigma_x2 * NOISE_STEP * times)))
    return reach / len(paths.x0), const / len(paths.x0), len(paths.x0)


def test_the_reachable_band_holds_the_worlds_idm_targets_path_wise() -> None:
    """v2 `random`: IDM targets that follow each other stay inside the reachable band at
    K_NON_YIELDING along their whole 8 s paths (at most 0.2 %), where the constant-speed box
    that covers non-yielding targets loses several per cent of them."""
    reach, const, n = _band_exits("merge_env/RightTurn-v2", "random", range(910000, 910030),
                                  K_NON_YIELDING)
    assert n > 3000
    assert reach <= EXIT_BAR
    assert const > 0.02


@pytest.mark.slow
@pytest.mark.parametrize("env_id, scenario", [("merge_env/RightTurn-v1", "random"),
                                              ("merge_env/RightTurn-v2", "random-wet")])
def test_the_reachable_band_holds_idm_targets_on_v1_and_on_the_wet_road(env_id: str,
                                                                       scenario: str) -> None:
    reach, _, n = _band_exits(env_id, scenario, range(920000, 920100), K_NON_YIELDING)
    assert n > 10000 and reach <= EXIT_BAR
