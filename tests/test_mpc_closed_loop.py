"""Closed-loop behaviour of the paper's MPC through the shared evaluation path
(merge_eval.evaluation.episode.run_episode on gym.make("merge_env/RightTurn-v0", scenario=...)).

The real-time budget is raised here: these tests check what the controller does, and a
loaded CI machine must not turn a slow solve into a fallback. Timing is the benchmark's job
(merge_eval.bench.mpc).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from frozen import frozen_episode, thawed

import merge_env  # noqa: F401  (registers merge_env/RightTurn-v0)
from merge_agents.mpc import MPCPolicy, load_mpc_config
from merge_env import geometry as geo
from merge_env.dynamics import VehicleParams
from merge_eval.evaluation.episode import run_episode
from merge_eval.studies.paper_check import MERGE_XS, YIELD_XS, MergeMetrics, merge_metrics

TIMING_FREE = {"time_budget": 2.0}


def _policy(config: str | None = None) -> MPCPolicy:
    return MPCPolicy(None, dataclasses.replace(load_mpc_config(config), **TIMING_FREE))


@pytest.fixture
def policy() -> MPCPolicy:
    return _policy()


def _run(policy: MPCPolicy, scenario, seed: int = 0):
    env = gym.make("merge_env/RightTurn-v0", scenario=scenario)
    record, trace = run_episode(env, policy, seed=seed, trace=True)
    env.close()
    return record, trace


# The two paper runs are shared by the module's tests, read-only.
@pytest.fixture(scope="module")
def paper1():
    return frozen_episode(*_run(_policy(), "paper-1"))


@pytest.fixture(scope="module")
def paper2():
    return frozen_episode(*_run(_policy(), "paper-2"))


def _paper_outcome(rec: dict, ahead: int) -> None:
    """Issue 10's "Must hold" for a paper scenario with the default MPC."""
    assert rec["success"] and not rec["collision"]
    assert rec["targets_ahead_at_merge"] == ahead
    assert rec["input_bound_violations"] == 0
    assert abs(rec["final_speed_mps"] - 15.0) <= 0.5


def test_paper1_yields_to_both_and_recovers_speed(paper1) -> None:
    rec, tr = paper1
    _paper_outcome(rec, ahead=2)
    speed = np.asarray(tr.speed)
    # It slowed down to let the targets pass, then climbs back towards 15 m/s.
    assert speed.min() < 5.0
    last = speed[-10:]
    assert last[-1] >= 14.0 and last[-1] >= last[0] - 0.05


def _merge_metrics(tr) -> MergeMetrics:
    veh, traffic = VehicleParams(), merge_env.load_scenario("paper-2").traffic
    return merge_metrics(tr, veh.half_length, veh.half_width, traffic.half_length,
                         traffic.half_width)


def test_paper2_merges_between_the_targets(paper2) -> None:
    """Fig. 8: yields to the first target, merges ahead of the second, with a margin: >= 2 m
    bumper to bumper to each target, and the second target never needs more than 6 m/s^2 to
    avoid the ego (DRAC, merge_eval.studies.paper_check.merge_metrics)."""
    rec, tr = paper2
    _paper_outcome(rec, ahead=1)
    mm = _merge_metrics(tr)
    assert min(mm.min_gap_m) >= 2.0
    assert 0.0 < mm.max_drac[1] <= 6.0
    assert mm.max_drac[0] == 0.0  # the first target never follows the ego


def test_symmetric_region_keeps_eta_above_one_and_yields_in_paper2() -> None:
    """configs/mpc/paper-symmetric.yaml (the paper's printed region in the controller) keeps
    eta > 1 and so lets both paper-2 targets pass: the 35 m gap cannot hold both symmetric
    regions (docs/mpc-design.md, "Finding")."""
    rec, _ = _run(_policy("paper-symmetric"), "paper-2")
    assert rec["success"] and not rec["collision"]
    assert rec["min_eta"] > 1.0
    assert rec["targets_ahead_at_merge"] == 2


def _sweep_case(policy: MPCPolicy, second_x: float) -> dict:
    sc = merge_env.load_scenario("paper-1").with_target(1, x=second_x)
    rec, _ = _run(policy, sc)
    return rec


@pytest.mark.parametrize("second_x, ahead", [(-50.0, 2), (-95.0, 1)])
def test_gap_decision_one_point_each_side(policy: MPCPolicy, second_x: float, ahead: int
                                          ) -> None:
    rec = _sweep_case(policy, second_x)
    assert rec["success"] and not rec["collision"]
    assert rec["targets_ahead_at_merge"] == ahead


@pytest.mark.slow
def test_gap_decision_is_monotone(policy: MPCPolicy) -> None:
    """Deliver 2 of issue 10: with the paper's speeds, yields to both for a second target at
    45-60 m and merges between them from 78 m to 120 m (merge_eval.studies.paper_check's
    positions)."""
    for x in YIELD_XS + MERGE_XS:
        rec = _sweep_case(policy, x)
        assert rec["success"] and not rec["collision"], x
        assert rec["targets_ahead_at_merge"] == (2 if x in YIELD_XS else 1), x


def test_paper1_empty_tracks_line_and_speed_caps(policy: MPCPolicy) -> None:
    rec, tr = _run(policy, "paper-1-empty")
    assert rec["success"] and not rec["collision"]
    assert rec["rms_lateral_offset_m"] < 0.3
    ego = np.asarray(tr.ego)
    region = np.array([geo.region_of(e[3], e[4]) for e in ego])
    lat = np.abs(np.asarray(tr.lateral_accel))
    assert lat[region == geo.REGION_TURN].max() <= 3.0 * 1.1  # alpha + 10 %
    speed = np.asarray(tr.speed)
    assert speed[region == geo.REGION_TARGET_ROAD].max() >= 14.9  # reaches 15 m/s on gamma
    assert rec["input_bound_violations"] == 0


def test_same_seed_same_closed_loop(policy: MPCPolicy, paper1) -> None:
    rec, tr = _run(policy, "paper-1")
    rec0, tr0 = paper1
    def outcome(r: dict) -> dict:  # everything but wall-clock figures
        return {k: v for k, v in r.items()
                if k == "time_to_goal_s" or not ("time" in k and k.endswith(("_s", "_ms")))}

    assert thawed(outcome(rec)) == thawed(outcome(rec0))
    assert "success" in outcome(rec) and "min_eta" in outcome(rec)
    np.testing.assert_array_equal(np.asarray(tr.ego), np.asarray(tr0.ego))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_traffic_few_seeds(policy: MPCPolicy, seed: int) -> None:
    rec, _ = _run(policy, "random", seed)
    assert not rec["collision"]
    assert rec["success"]


@pytest.mark.slow
def test_random_traffic_100_seeds(policy: MPCPolicy) -> None:
    records = [_run(policy, "random", seed)[0] for seed in range(100)]
    assert sum(r["collision"] for r in records) == 0
    assert sum(r["success"] for r in records) >= 95
