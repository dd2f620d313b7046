"""The rule baseline: an honest floor that drives the route and respects gaps."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401
from merge_agents.rule import RuleConfig, RulePolicy
from merge_eval.evaluation.episode import run_episode

ENV_ID = "merge_env/RightTurn-v2"


def _rule(env: gym.Env) -> RulePolicy:
    return RulePolicy(env_config=env.unwrapped.config, traffic=env.unwrapped.scenario.traffic)


@pytest.fixture
def rule() -> RulePolicy:
    return RulePolicy()  # the default world's (v2) verifier, the paper's traffic


def _run(scenario: str, policy: RulePolicy | None = None, seed: int = 0) -> dict:
    env = gym.make(ENV_ID, scenario=scenario)
    try:
        return run_episode(env, policy or _rule(env), seed)[0]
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
def test_paper_scenarios_yield_then_merge(scenario: str) -> None:
    rec = _run(scenario)
    assert rec["success"] and not rec["collision"]
    # The verified merge may follow a leader as close as the leader's stopping distance
    # allows, a little inside the paper's symmetric region (eta 0.975 on paper-1).
    assert rec["min_eta"] > 0.9
    # The gap between the two targets is too short for a verified merge: both go first.
    assert rec["targets_ahead_at_merge"] == 2


def test_random_traffic_without_collision() -> None:
    recs = [_run("random", seed=s) for s in range(100, 112)]
    assert not any(r["collision"] or r["offroad"] for r in recs)
    assert sum(r["success"] for r in recs) >= 6


def test_the_verifier_gates_every_step_it_takes() -> None:
    """Each executed action leaves a verified fail-safe (its step checked from the
    observation the rule acted on), or is the core's fail-safe choice."""
    from merge_env.observation import decode_observation
    from merge_env.safety.verifier import TargetSet

    env = gym.make(ENV_ID, scenario="random")
    policy = _rule(env)
    ver = policy._verifier  # noqa: SLF001 - the rule's own verifier, checked from outside
    obs, _ = env.reset(seed=7)
    checked = 0
    for k in range(120):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        d = decode_observation(obs)
        if policy.last_decision.failsafe == "":
            targets = TargetSet.from_slots(d.targets)
            assert ver.check_action(d.ego_state, d.applied_input, action, targets,
                                    d.mu_hat).safe
            checked += 1
        else:
            assert policy.last_decision.failsafe in ("stop", "clear")
        obs, _, term, trunc, info = env.step(action)
        assert not info["collision"]
        if term or trunc:
            break
    env.close()
    assert checked > 0


def test_waits_at_the_line_for_a_close_target() -> None:
    """A target 2 s from the conflict zone blocks the ego, which holds short of road gamma."""
    env = gym.make(ENV_ID, scenario="paper-1")
    policy = _rule(env)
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
    assert max_y < RuleConfig().stop_s + 0.5  # stopped near C1, never entered the turn


def test_acts_from_observation_only() -> None:
    """Same observation, same action: the policy reads nothing but obs (and its own slot)."""
    env = gym.make(ENV_ID, scenario="random")
    obs, _ = env.reset(seed=3)
    env.close()
    a1, _ = RulePolicy().predict(obs.copy(), episode_start=np.array([True]))
    a2, _ = RulePolicy().predict(obs.copy(), episode_start=np.array([True]))
    assert np.array_equal(a1, a2) and a1.shape == (2,) and np.all(np.abs(a1) <= 1.0)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="rule.stop_decel"):
        RuleConfig(stop_decel=0.0)
    with pytest.raises(ValueError, match="rule.phantom"):
        RuleConfig(phantom="yes")
    assert RulePolicy(stop_decel=2.0).config.stop_decel == 2.0
