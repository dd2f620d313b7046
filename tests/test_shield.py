"""The fail-safe shield for any policy (merge_agents.shield, issue 21): spec grammar, the
decision on constructed scenes, the episode record and the training wrapper's reward term."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401  (registers the ids)
from merge_agents.base import IdlePolicy
from merge_agents.registry import check_policy_spec, make_policy, policy_label, split_shield
from merge_agents.rl import missing_rl_modules
from merge_agents.rule import RulePolicy
from merge_agents.shield import Shield, ShieldConfig, ShieldedPolicy, ShieldWrapper
from merge_env.observation import TARGET_INDEX, TARGETS_START, decode_observation
from merge_env.registration import RIGHT_TURN_V1, RIGHT_TURN_V2
from merge_env.road_map import RoadMap
from merge_eval.evaluation.episode import EPISODE_FIELDS, run_episode
from merge_eval.evaluation.fanout import evaluate
from merge_eval.training.config import ShieldTrainConfig, load_train_config
from merge_eval.training.envs import make_env_fn

HAS_RL = not missing_rl_modules()


# --------------------------------------------------------------------------- spec grammar


@pytest.mark.parametrize("spec", ["rule+shield", "random+shield", "idle+shield",
                                  "mpc+shield", "mpc:paper+shield"])
def test_shield_specs_are_accepted_everywhere(spec: str) -> None:
    check_policy_spec(spec)
    assert split_shield(spec) == (spec[: -len("+shield")], True)
    assert policy_label(spec) == spec


@pytest.mark.skipif(not HAS_RL, reason="the [rl] extra is not installed")
def test_shipped_model_with_shield() -> None:
    check_policy_spec("ppo+shield")
    assert policy_label("ppo+shield") == "ppo+shield"


@pytest.mark.parametrize("spec, needle", [
    ("nope+shield", "nope+shield"),
    ("rule+shield+shield", "rule+shield+shield"),
    ("+shield", "+shield"),
    ("rule+fast", "rule+fast"),
    ("mpc:no-such-config+shield", "mpc:no-such-config+shield"),
])
def test_bad_specs_name_the_spec(spec: str, needle: str) -> None:
    with pytest.raises(ValueError) as exc:
        check_policy_spec(spec)
    assert needle in str(exc.value)


def test_evaluate_rejects_a_bad_shield_spec_before_running() -> None:
    with pytest.raises(ValueError, match="nope\\+shield"):
        evaluate("nope+shield", "random", 1)


def test_make_policy_wraps_the_named_policy() -> None:
    env = gym.make(RIGHT_TURN_V1, scenario="random")
    cfg = env.unwrapped.config
    pol = make_policy("rule+shield", RoadMap.from_env_config(cfg), vehicle=cfg.vehicle,
                      env_config=cfg, traffic=env.unwrapped.scenario.traffic)
    assert isinstance(pol, ShieldedPolicy) and isinstance(pol.inner, RulePolicy)
    assert pol.name == "rule+shield"
    assert pol.inner.vehicle is cfg.vehicle


# --------------------------------------------------------------------------- the decision


def _put_target(obs: np.ndarray, x: float, vx: float) -> np.ndarray:
    """``obs`` with target slot 0 in road gamma's lane at ``x`` driving at ``vx``."""
    o = obs.copy()
    fields = {"present": 1.0, "rel_x": x - o[3], "rel_y": 7.0 - o[4], "x": x, "y": 7.0,
              "vx": vx, "vy": 0.0, "heading": 0.0}
    for k, v in fields.items():
        o[TARGETS_START + TARGET_INDEX[k]] = v
    return o


@pytest.fixture(scope="module")
def near_line() -> tuple[gym.Env, np.ndarray]:
    """v2, empty road, the ego driven by the rule to 1.9 m before C1 at about 6.3 m/s."""
    env = gym.make(RIGHT_TURN_V2, scenario="paper-1-empty")
    obs, info = env.reset(seed=0)
    rule = RulePolicy(RoadMap.from_env_config(env.unwrapped.config),
                      env_config=env.unwrapped.config)
    while info["route_s"] < -2.0:
        action, _ = rule.predict(obs)
        obs, _, _, _, info = env.step(action)
    return env, obs


def test_unsafe_action_is_replaced_by_the_fail_safe(near_line) -> None:
    env, obs = near_line
    base = env.unwrapped
    shield = Shield.for_env(base.config, base.scenario.traffic)
    scene = _put_target(obs, -20.0, 14.0)  # 14 m/s, 1.5 s from the ego's path
    d = decode_observation(scene)
    targets = shield.targets(scene)
    full_throttle = np.array([1.0, 0.0])
    check = shield.verifier.check_action(d.ego_state, d.applied_input, full_throttle, targets,
                                         d.mu_hat)
    assert not check.safe  # the scene is what the test claims
    now = shield.verifier.verify(d.ego_state, d.applied_input, targets, d.mu_hat)
    assert now.stop_safe

    shield.reset()
    dec = shield.decide(scene, full_throttle)
    assert dec.intervened and dec.mode == "stop" and dec.verified
    assert "no fail-safe after the step" in dec.reason
    np.testing.assert_allclose(dec.action, now.stop_action)
    np.testing.assert_allclose(dec.proposed, full_throttle)
    assert shield.stats == {"shield_interventions": 1, "shield_intervention_fraction": 1.0}


def test_safe_action_is_left_alone(near_line) -> None:
    env, obs = near_line
    base = env.unwrapped
    shield = Shield.for_env(base.config, base.scenario.traffic)
    brake = np.array([-0.5, 0.0])
    for scene in (obs, _put_target(obs, -20.0, 14.0)):
        shield.reset()
        dec = shield.decide(scene, brake)
        assert not dec.intervened and dec.mode == "policy" and dec.reason == "ok"
        np.testing.assert_array_equal(dec.action, brake)


def test_non_finite_proposal_is_never_executed(near_line) -> None:
    env, obs = near_line
    base = env.unwrapped
    shield = Shield.for_env(base.config, base.scenario.traffic)
    dec = shield.decide(obs, np.array([np.nan, 0.0]))
    assert dec.intervened and dec.reason.startswith("invalid action")
    assert np.all(np.isfinite(dec.action))


def test_v0_keeps_the_last_executed_command() -> None:
    env = gym.make("merge_env/RightTurn-v0", scenario="paper-1-empty")
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    assert decode_observation(obs).applied_input is None  # v0: no actuator state observed
    shield = Shield.for_env(base.config, base.scenario.traffic)
    dec = shield.decide(obs, np.array([0.4, 0.1]))
    assert not dec.intervened
    np.testing.assert_allclose(shield._last_command,
                               shield.action_map.to_physical(np.array([0.4, 0.1])))


def test_bad_shield_config_names_the_field() -> None:
    with pytest.raises(ValueError, match="shield.prefer"):
        ShieldConfig(prefer="go")
    with pytest.raises(ValueError, match="shield.penalty"):
        ShieldTrainConfig(penalty=-1.0)


# --------------------------------------------------------------------------- the record


def test_record_fields_shielded_and_not() -> None:
    assert EPISODE_FIELDS[-2:] == ("shield_interventions", "shield_intervention_fraction")
    env = gym.make(RIGHT_TURN_V1, scenario="paper-1")
    cfg = env.unwrapped.config
    road_map = RoadMap.from_env_config(cfg)
    plain, _ = run_episode(env, IdlePolicy(road_map), seed=3)
    assert plain["shield_interventions"] is None
    assert plain["shield_intervention_fraction"] is None
    pol = make_policy("rule+shield", road_map, vehicle=cfg.vehicle, env_config=cfg,
                      traffic=env.unwrapped.scenario.traffic)
    rec, trace = run_episode(env, pol, seed=3, trace=True)
    assert isinstance(rec["shield_interventions"], int)
    assert rec["shield_intervention_fraction"] == pytest.approx(
        rec["shield_interventions"] / rec["steps"])
    assert len(trace.shield) == rec["steps"]
    assert sum(s["intervened"] for s in trace.shield) == rec["shield_interventions"]
    assert pol.last_shield is not None and pol.last_shield.reason


def test_evaluate_summarises_the_intervention_rate() -> None:
    res = evaluate("idle+shield", "paper-1", 2, seed=0, progress=False)
    assert res["policy"] == "idle+shield"
    ep = res["episodes"][0]
    assert ep["shield_interventions"] is not None
    mean = res["summary"]["means"]["shield_intervention_fraction"]
    assert mean["n"] == 2 and 0.0 <= mean["mean"] <= 1.0


# --------------------------------------------------------------------------- training wrapper


def test_wrapper_reward_term_and_info() -> None:
    env = ShieldWrapper(gym.make(RIGHT_TURN_V1, scenario="paper-1"), penalty=2.5)
    env.reset(seed=1)
    seen = {True: 0, False: 0}
    for _ in range(250):
        # Full throttle straight into the turn: the shield must take over at some point.
        _, reward, terminated, truncated, info = env.step(np.array([1.0, -0.3], np.float32))
        terms = info["reward_terms"]
        assert "shield" in terms
        intervened = info["shield"]["intervened"]
        assert terms["shield"] == (-2.5 if intervened else 0.0)
        assert reward == pytest.approx(sum(terms.values()))
        seen[intervened] += 1
        assert not info["collision"]
        if terminated or truncated:
            break
    assert seen[True] > 0 and seen[False] > 0


def test_training_config_wraps_the_env() -> None:
    cfg = load_train_config("ppo")
    assert not cfg.shield.enabled
    plain = make_env_fn(cfg.env, shield=cfg.shield)()
    assert not any(isinstance(e, ShieldWrapper) for e in _chain(plain))
    shielded = make_env_fn(cfg.env, shield=ShieldTrainConfig(enabled=True, penalty=0.5))()
    wrappers = [e for e in _chain(shielded) if isinstance(e, ShieldWrapper)]
    assert len(wrappers) == 1 and wrappers[0].penalty == 0.5



def test_wrapper_keeps_its_verifier_across_equal_episodes_of_the_training_mix() -> None:
    """The traffic mix hands every episode a new scenario object: the shield is rebuilt only
    when the traffic model or the env config differs by value (a noisy sensor), not per
    episode (which had cut training with the shield to 417 env steps/s)."""
    from merge_eval.training.config import TrafficMixConfig

    mix = TrafficMixConfig(idm=0.5, nonreactive=0.5, sensor_noise=0.5)
    env = make_env_fn(load_train_config("ppo").env,
                      shield=ShieldTrainConfig(enabled=True), traffic_mix=mix)()
    wrapper = [e for e in _chain(env) if isinstance(e, ShieldWrapper)][0]
    prev_key, prev_shield, kept = None, None, 0
    for seed in range(16):
        env.reset(seed=seed)
        key = (env.unwrapped.config, env.unwrapped.scenario.traffic)
        same = prev_key is not None and key == prev_key
        # the same shield exactly when the config and the traffic equal the last episode's
        assert (wrapper._shield is prev_shield) == same
        assert wrapper._shield.position_noise == key[0].sensors.position_noise
        kept += same
        prev_key, prev_shield = key, wrapper._shield
    env.close()
    assert kept > 0  # equal consecutive episodes happened, and kept their shield


def _chain(env: gym.Env) -> list[gym.Env]:
    out = [env]
    while hasattr(out[-1], "env"):
        out.append(out[-1].env)
    return out


# --------------------------------------------------------------------------- slow


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["random+shield", "ppo+shield"])
def test_shielded_policies_never_collide_on_200_seeds(spec: str) -> None:
    if spec.startswith("ppo") and not HAS_RL:
        pytest.skip("the [rl] extra is not installed")
    res = evaluate(spec, "random", 200, seed=500_000, progress=False)
    collisions = [e["seed"] for e in res["episodes"] if e["collision"]]
    assert collisions == []
