"""Reward bookkeeping: the named terms sum to the reward, every term is present, the rule terms
penalise what the score checks, and v0's default reward is unchanged (rule weights 0)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401
from merge_env.config import RewardConfig, from_dict
from merge_env.registration import ENV_IDS, RIGHT_TURN_V0, RIGHT_TURN_V1, RIGHT_TURN_V2
from merge_env.reward import TERMS, reward_terms
from merge_eval.training.config import load_train_config

RULE_TERMS = ("overspeed", "accel_bounds", "tyre", "jerk")
BASE = dict(progress_m=1.0, speed=10.0, v_cap=10.0, speed_limit=15.0, lateral_offset=0.0,
            half_lane=1.5, lateral_accel=0.0, comfort_accel=3.0, min_eta=2.0, action_sq=0.0,
            collision=False, offroad=False, success=False)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_terms_sum_to_the_reward_and_are_all_named(env_id: str, algo: str) -> None:
    cfg = load_train_config(algo).env.env_config  # the shipped training weights
    env = gym.make(env_id, scenario="random", env_config=dataclasses.replace(
        cfg, vehicle=merge_env.config.default_vehicle(ENV_IDS.index(env_id))))
    rng = np.random.default_rng(5)
    seen = dict.fromkeys(TERMS, 0.0)
    for seed in (0, 1, 2):
        env.reset(seed=seed)
        done = False
        while not done:
            a = np.clip(rng.normal([0.6, 0.3], 0.5), -1, 1).astype(np.float32)
            _, r, term, trunc, info = env.step(a)
            terms = info["reward_terms"]
            assert tuple(terms) == TERMS
            assert all(isinstance(v, float) for v in terms.values())
            assert r == pytest.approx(sum(terms.values()), abs=1e-12)
            for k, v in terms.items():
                seen[k] = min(seen[k], v)
            done = term or trunc
    env.close()
    # aggressive random driving breaks the comfort box and jerk bound on both worlds
    assert seen["accel_bounds"] < 0 and seen["jerk"] < 0


def test_default_reward_has_the_rule_terms_off() -> None:
    """v0's default reward (the shipped v0 agents') is the one before the rule terms."""
    w = RewardConfig()
    assert all(getattr(w, k) == 0.0 for k in RULE_TERMS)
    env = gym.make(RIGHT_TURN_V0, scenario="random")
    env.reset(seed=3)
    for _ in range(30):
        _, _, term, trunc, info = env.step(np.array([1.0, 0.2], dtype=np.float32))
        assert all(info["reward_terms"][k] == 0.0 for k in RULE_TERMS)
        if term or trunc:
            break


def test_rule_terms_penalise_what_the_score_checks() -> None:
    w = RewardConfig(overspeed=1.0, accel_bounds=1.0, accel_margin=0.0, tyre=1.0,
                     tyre_threshold=0.9, jerk=1.0)
    calm = reward_terms(w, **BASE, accel_lon=1.0, accel_lat=2.0, tyre_utilisation=0.5,
                        jerk_lon=1.0)
    assert all(calm[k] == 0.0 for k in RULE_TERMS)
    t = reward_terms(w, **{**BASE, "speed": 15.0 + 2.23}, accel_lon=-5.05, accel_lat=5.89,
                     tyre_utilisation=1.0, jerk_lon=-8.26)
    assert t["overspeed"] == pytest.approx(-1.0)  # 2.23 m/s over: one overspeed norm
    assert t["accel_bounds"] == pytest.approx(-2.0)  # 1 m/s^2 below -4.05 and 1 above 4.89
    assert t["tyre"] == pytest.approx(-1.0)  # full saturation
    assert t["jerk"] == pytest.approx(-1.0)  # twice nuPlan's 4.13 m/s^3
    up = reward_terms(w, **BASE, accel_lon=3.40)
    assert up["accel_bounds"] == pytest.approx(-1.0)  # 1 m/s^2 above 2.40
    tol = reward_terms(dataclasses.replace(w, overspeed_tolerance=1.0),
                       **{**BASE, "speed": 15.5})
    assert tol["overspeed"] == 0.0


@pytest.mark.parametrize(("data", "field"), [
    ({"tyre_threshold": 1.0}, "tyre_threshold"),
    ({"accel_margin": 3.0}, "accel_margin"),
    ({"overspeed": -1.0}, "overspeed"),
])
def test_bad_rule_weights_name_the_field(data: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"reward.{field}"):
        from_dict(RewardConfig, data, "reward")


def test_v2_is_the_training_default_and_the_shipped_models_say_their_world() -> None:
    """Training's configs are v2's; the shipped ppo/sac are the v1 agents (until issue 35
    retrains them), ppo-v0/sac-v0 the first release's v0 agents."""
    import yaml

    from merge_env.resources import shipped_model

    for algo in ("ppo", "sac"):
        cfg = load_train_config(algo)
        assert cfg.env.id == RIGHT_TURN_V2
        assert cfg.env.env_config.vehicle == merge_env.config.default_vehicle(2)
        assert cfg.env.env_config.sensing_radius == 150.0
        assert all(getattr(cfg.env.env_config.reward, k) > 0 for k in RULE_TERMS)
        for name, world in ((algo, RIGHT_TURN_V1), (f"{algo}-v0", RIGHT_TURN_V0)):
            shipped = shipped_model(name)
            assert shipped is not None
            meta = yaml.safe_load(shipped.with_name(f"{name}.config.yaml").read_text())
            assert meta["env"]["id"] == world


def test_speed_preview_tracks_the_turns_entry_cap_on_the_approach() -> None:
    """With speed_preview_decel a, the `speed` term on road zeta tracks
    sqrt(v_cap(C1)^2 + 2 a |s|) (the speed from which braking at a reaches the turn's cap),
    not the printed limit; elsewhere (and with a = 0) the printed v_cap is unchanged."""
    from merge_env import geometry as geo
    from merge_env.reward import speed_target

    v_c1 = float(geo.v_cap(geo.arc_curvature(0.0), geo.REGION_TURN, 3.0, 15.0))
    assert speed_target(15.0, geo.REGION_APPROACH, -10.0, v_c1, 3.0) == pytest.approx(
        np.sqrt(v_c1 ** 2 + 60.0))
    assert speed_target(15.0, geo.REGION_APPROACH, -100.0, v_c1, 3.0) == 15.0  # far: the limit
    assert speed_target(15.0, geo.REGION_APPROACH, -10.0, v_c1, 0.0) == 15.0  # off: printed
    assert speed_target(15.0, geo.REGION_TARGET_ROAD, 20.0, v_c1, 3.0) == 15.0
    # In the env: the ego starts 15.5 m before C1 at 9.3 m/s; the printed target there is
    # 15 m/s, the preview's sqrt(v_c1^2 + 2 * 3 * 15.5) = 10.4 m/s.
    terms = []
    for a in (0.0, 3.0):
        env = gym.make(RIGHT_TURN_V1, scenario="paper-1-empty",
                       env_config={"reward": {"speed_preview_decel": a}})
        env.reset(seed=0)
        terms.append(env.step(np.zeros(2, dtype=np.float32))[4]["reward_terms"]["speed"])
    printed, preview = terms
    assert printed == pytest.approx(-0.1 * (15.0 - 9.3) / 15.0, abs=2e-3)
    assert preview == pytest.approx(-0.1 * (np.sqrt(v_c1 ** 2 + 6.0 * 15.4) - 9.3) / 15.0,
                                    abs=2e-3)
