"""Closed-loop behaviour of the paper's MPC through the shared evaluation path
(merge_eval.episode.run_episode on gym.make("merge_env/RightTurn-v0", scenario=...)).

The real-time budget is raised here: these tests check what the controller does, and a
loaded CI machine must not turn a slow solve into a fallback. Timing is the benchmark's job
(merge_eval.bench_mpc).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from merge_agents.mpc import MPCPolicy, load_mpc_config

import merge_env  # noqa: F401  (registers merge_env/RightTurn-v0)
from merge_env import geometry as geo
from merge_eval.episode import run_episode

TIMING_FREE = {"time_budget": 2.0}


def _policy(config: str | None = None) -> MPCPolicy:
    return MPCPolicy(None, dataclasses.replace(load_mpc_config(config), **TIMING_FREE))


@pytest.fixture(scope="module")
def policy() -> MPCPolicy:
    return _policy()


def _run(policy: MPCPolicy, scenario: str, seed: int = 0):
    env = gym.make("merge_env/RightTurn-v0", scenario=scenario)
    record, trace = run_episode(env, policy, seed=seed, trace=True)
    env.close()
    return record, trace


@pytest.fixture(scope="module")
def paper1(policy: MPCPolicy):
    return _run(policy, "paper-1")


@pytest.fixture(scope="module")
def paper2(policy: MPCPolicy):
    return _run(policy, "paper-2")


def test_paper1_yields_to_both_and_recovers_speed(paper1) -> None:
    rec, tr = paper1
    assert rec["success"] and not rec["collision"]
    assert rec["min_eta"] > 1.0
    assert rec["targets_ahead_at_merge"] == 2
    assert rec["input_bound_violations"] == 0
    speed = np.asarray(tr.speed)
    # It slowed down to let the targets pass, then climbs back towards 15 m/s.
    assert speed.min() < 5.0
    last = speed[-10:]
    assert last[-1] >= 14.0 and last[-1] >= last[0] - 0.05


def test_paper2_yields_to_the_first_target_safely(paper2) -> None:
    """Success, no collision and eta > 1 hold. targets_ahead_at_merge == 1 does not with this
    (safe) config: see test_paper2_merging_between_needs_eta_below_one and docs/mpc-design.md."""
    rec, _ = paper2
    assert rec["success"] and not rec["collision"]
    assert rec["min_eta"] > 1.0
    assert rec["input_bound_violations"] == 0


def test_paper2_merging_between_needs_eta_below_one() -> None:
    """With the weaker barrier of configs/mpc/paper-merge.yaml the MPC merges between the two
    targets as in the paper (Fig. 8), without a collision, but eta to the first target then
    drops below 1: the 35 m gap cannot hold both safe regions (docs/mpc-design.md)."""
    rec, _ = _run(_policy(str(_config_path("paper-merge.yaml"))), "paper-2")
    assert rec["success"] and not rec["collision"]
    assert rec["targets_ahead_at_merge"] == 1
    assert rec["min_eta"] < 1.0


def _config_path(name: str):
    from merge_env.config import config_dir

    return config_dir() / "mpc" / name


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

    assert outcome(rec) == outcome(rec0)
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
