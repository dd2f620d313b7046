"""The rule baseline: an honest floor that drives the route and respects gaps."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401
from merge_agents.rule import RuleConfig, RulePolicy
from merge_eval.evaluation.episode import run_episode

ENV_ID = "merge_env/RightTurn-v0"


@pytest.fixture
def rule() -> RulePolicy:
    return RulePolicy()


def _run(scenario: str, policy: RulePolicy, seed: int = 0) -> dict:
    env = gym.make(ENV_ID, scenario=scenario)
    try:
        return run_episode(env, policy, seed)[0]
    finally:
        env.close()


def test_empty_road_tracks_line_and_respects_v_cap(rule: RulePolicy) -> None:
    rec = _run("paper-1-empty", rule)
    assert rec["success"] and not rec["collision"] and not rec["offroad"]
    assert rec["rms_lateral_offset_m"] < 0.3
    assert rec["max_lateral_accel_mps2"] <= 3.0  # the eq (17) cap with speed_margin < 1
    assert rec["comfort_violation_s"] == 0.0
    assert rec["input_bound_violations"] == 0


@pytest.mark.parametrize("scenario", ["paper-1", "paper-2"])
def test_paper_scenarios_yield_then_merge(rule: RulePolicy, scenario: str) -> None:
    rec = _run(scenario, rule)
    assert rec["success"] and not rec["collision"]
    assert rec["min_eta"] > 1.0
    # The gap between the two targets is too short for a standing start: both go first.
    assert rec["targets_ahead_at_merge"] == 2


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_random_traffic_without_collision(rule: RulePolicy, seed: int) -> None:
    rec = _run("random", rule, seed)
    assert not rec["collision"] and not rec["offroad"]


def test_random_traffic_succeeds_mostly(rule: RulePolicy) -> None:
    recs = [_run("random", rule, s) for s in range(100, 112)]
    assert sum(r["success"] for r in recs) >= 9
    assert not any(r["collision"] for r in recs)


def test_waits_at_the_line_for_a_close_target() -> None:
    """A target 2 s from the conflict zone blocks the ego, which holds short of road gamma."""
    policy = RulePolicy()
    env = gym.make(ENV_ID, scenario="paper-1")
    obs, _ = env.reset(seed=0)
    max_y = -np.inf
    decisions = []
    for k in range(30):  # until the first target has just passed (~3 s)
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        decisions.append(policy.last_decision.waiting)
        obs, _, term, trunc, _ = env.step(action)
        max_y = max(max_y, float(env.unwrapped.ego_state[4]))
        assert not (term or trunc)
    env.close()
    assert any(decisions)
    assert max_y < RuleConfig().commit_s + 0.5  # stopped near C1, never entered the turn


def test_acts_from_observation_only() -> None:
    """Same observation, same action: the policy reads nothing but obs (and its own slot)."""
    env = gym.make(ENV_ID, scenario="random")
    obs, _ = env.reset(seed=3)
    env.close()
    a1, _ = RulePolicy().predict(obs.copy(), episode_start=np.array([True]))
    a2, _ = RulePolicy().predict(obs.copy(), episode_start=np.array([True]))
    assert np.array_equal(a1, a2) and a1.shape == (2,) and np.all(np.abs(a1) <= 1.0)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="gap_time"):
        RuleConfig(gap_time=0.0)
    assert RulePolicy(gap_time=2.0).config.gap_time == 2.0
