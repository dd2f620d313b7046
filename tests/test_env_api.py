"""The Gymnasium API of RightTurn-v0: checkers, scenarios, actions, episode ends (issue 2)."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import merge_env
from merge_env import geometry as geo
from merge_env.config import load_scenario
from merge_env.traffic import T_V0, T_X, T_Y

SCENARIOS = merge_env.scenario_names()
INFO_KEYS = {"collision", "eta", "min_eta", "collision_probability", "ttc", "lateral_offset",
             "lateral_accel", "speed", "region", "input_clipped", "reward_terms",
             "accel_lon", "accel_lat", "yaw_accel", "tyre_utilisation", "mu"}


def test_every_documented_scenario_is_registered():
    assert {"paper-1", "paper-2", "paper-1-empty", "random"} <= set(SCENARIOS)
    assert "merge_env/RightTurn-v0" in merge_env.ENV_IDS
    for env_id in merge_env.ENV_IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("checker", [gym_check_env, sb3_check_env], ids=["gymnasium", "sb3"])
def test_env_checkers_pass_without_warnings(env_id, scenario, checker, make_env):
    env = make_env(scenario, env_id=env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning, from either checker, fails the test
        checker(env.unwrapped)


def test_env_checkers_pass_without_warnings_when_rendering(env_id, make_env):
    """With a render mode, Gymnasium's checker also exercises render()."""
    env = make_env("paper-2", env_id=env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_spaces_and_observations_are_consistent(scenario, make_env):
    env = make_env(scenario)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert isinstance(env.observation_space, gym.spaces.Box)
    assert env.observation_space.dtype == np.float32
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert INFO_KEYS <= set(info)
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
        assert env.observation_space.contains(obs)
        assert INFO_KEYS <= set(info)
        assert isinstance(reward, float) and math.isfinite(reward)
        if terminated or truncated:
            obs, info = env.reset()


def test_reward_is_the_sum_of_its_named_terms(make_env, lane_keeping_action):
    env = make_env("paper-1")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(
            lane_keeping_action(obs, rng.uniform(-1, 1, 2)))
        terms = info["reward_terms"]
        assert terms, "reward_terms must name the terms"
        assert reward == pytest.approx(sum(terms.values()), abs=1e-12)
        if terminated or truncated:
            break


def test_reset_option_switches_scenario(make_env):
    env = make_env("paper-1")
    env.reset(seed=0)
    np.testing.assert_array_equal(env.unwrapped.target_states[:, T_X], [-43.0, -56.0])

    env.reset(seed=0, options={"scenario": "paper-2"})
    assert env.unwrapped.scenario.name == "paper-2"
    np.testing.assert_array_equal(env.unwrapped.target_states[:, T_X], [-43.0, -78.0])
    env.reset(seed=0)  # the switch persists for later resets
    np.testing.assert_array_equal(env.unwrapped.target_states[:, T_X], [-43.0, -78.0])

    _, info = env.reset(seed=0, options={"scenario": "paper-1-empty"})
    assert env.unwrapped.target_states.shape[0] == 0
    assert info["eta"].shape == (0,)

    _, info = env.reset(seed=0, options={"scenario": "random"})
    assert env.unwrapped.target_states.shape[0] == 8
    assert info["eta"].shape == (8,)


def test_reset_option_accepts_scenario_objects_and_mappings(make_env):
    env = make_env("paper-1")
    env.reset(seed=0, options={"scenario": load_scenario("paper-1").with_target(0, x=-30.0)})
    np.testing.assert_array_equal(env.unwrapped.target_states[:, T_X], [-30.0, -56.0])
    env.reset(seed=0, options={"scenario": {"name": "one", "targets": [{"x": -20.0,
                                                                        "speed": 9.0}]}})
    np.testing.assert_array_equal(env.unwrapped.target_states[:, T_X], [-20.0])
    np.testing.assert_array_equal(env.unwrapped.target_states[:, T_V0], [9.0])


def test_reset_rejects_bad_scenarios_and_options(make_env):
    env = make_env("paper-1")
    with pytest.raises(ValueError, match="no-such-scenario"):
        env.reset(options={"scenario": "no-such-scenario"})
    with pytest.raises(ValueError, match="unknown"):
        env.reset(options={"scenery": "paper-2"})


def test_make_accepts_a_scenario_built_in_code(make_env):
    scenario = load_scenario("paper-1").with_target(1, x=-70.0)
    env = make_env(scenario)
    env.reset(seed=0)
    np.testing.assert_array_equal(env.unwrapped.target_states[:, T_X], [-43.0, -70.0])
    np.testing.assert_array_equal(env.unwrapped.target_states[:, T_Y], [geo.GAMMA_Y] * 2)
    # The original scenario is untouched (frozen dataclasses, copies).
    assert load_scenario("paper-1").targets[1].x == -56.0


def test_paper_scenarios_start_from_the_paper_initial_conditions(make_env):
    for name in ("paper-1", "paper-2", "paper-1-empty"):
        env = make_env(name)
        env.reset(seed=123)
        np.testing.assert_allclose(env.unwrapped.ego_state,
                                   [9.3, 0.01, 0.0, 0.3, -15.5, 0.5 * math.pi])


def test_random_scenario_start_lies_in_the_documented_range(make_env):
    env = make_env("random")
    starts = []
    for seed in range(20):
        env.reset(seed=seed)
        starts.append(env.unwrapped.ego_state)
    starts = np.array(starts)
    assert np.all((-0.3 <= starts[:, 3]) & (starts[:, 3] <= 0.3))
    assert np.all((-25.0 <= starts[:, 4]) & (starts[:, 4] <= -10.0))
    assert np.all((6.0 <= starts[:, 0]) & (starts[:, 0] <= 12.0))
    assert np.unique(starts[:, 4]).size == 20, "the start must actually be randomised"


@pytest.mark.parametrize("bad", [[math.nan, 0.0], [0.0, math.nan], [math.inf, 0.0],
                                 [0.0, -math.inf]])
def test_non_finite_action_raises(make_env, bad):
    env = make_env("paper-1")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array(bad, dtype=np.float32))


def test_wrong_action_shape_raises(make_env):
    env = make_env("paper-1")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.zeros(3, dtype=np.float32))


@pytest.mark.parametrize(("outside", "bound"), [
    ([5.0, -3.0], [1.0, -1.0]),
    ([-7.5, 1.0001], [-1.0, 1.0]),
    ([1e30, 0.25], [1.0, 0.25]),
])
def test_out_of_range_action_acts_exactly_like_the_bound(make_env, assert_identical, outside,
                                                         bound):
    clipped_env, bound_env = make_env("paper-1"), make_env("paper-1")
    clipped_env.reset(seed=4)
    bound_env.reset(seed=4)
    for _ in range(15):
        o1, r1, te1, tr1, info1 = clipped_env.step(np.array(outside))
        o2, r2, te2, tr2, info2 = bound_env.step(np.array(bound, dtype=np.float32))
        np.testing.assert_array_equal(clipped_env.unwrapped.ego_state,
                                      bound_env.unwrapped.ego_state)
        np.testing.assert_array_equal(clipped_env.unwrapped.target_states,
                                      bound_env.unwrapped.target_states)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, te1, tr1) == (r2, te2, tr2)
        assert info1["input_clipped"] is True
        assert info2["input_clipped"] is False
        info1.pop("input_clipped"), info2.pop("input_clipped")
        assert_identical(info1, info2, "info")
        if te1 or tr1:
            break


def test_action_maps_linearly_onto_the_input_bounds(make_env):
    env = make_env("paper-1-empty")
    vp = env.unwrapped.config.vehicle
    env.reset(seed=0)
    for action, expected in [([-1.0, -1.0], [vp.force_min, -vp.steer_max]),
                             ([1.0, 1.0], [vp.force_max, vp.steer_max]),
                             ([0.0, 0.0], [0.5 * (vp.force_min + vp.force_max), 0.0]),
                             ([0.5, -0.25], [vp.force_min + 0.75 * (vp.force_max - vp.force_min),
                                             -0.25 * vp.steer_max])]:
        env.reset(seed=0)
        *_, info = env.step(np.array(action, dtype=np.float32))
        np.testing.assert_allclose(info["input"], expected, rtol=1e-12, atol=1e-9)
        assert info["input_clipped"] is False


def test_time_limit_truncates(make_env):
    env = make_env(load_scenario("paper-1-empty").replace(time_limit=1.0))
    env.reset(seed=0)
    for step in range(1, 11):
        *_, terminated, truncated, info = env.step(np.array([-1.0, 0.0], dtype=np.float32))
        assert not terminated
        assert truncated == (step == 10), f"step {step}"
    assert info["time"] == pytest.approx(1.0)


def test_leaving_the_road_terminates(make_env):
    env = make_env("paper-1-empty")
    env.reset(seed=0)
    for _ in range(100):
        *_, terminated, truncated, info = env.step(np.array([0.5, 1.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and info["offroad"]
    assert abs(info["lateral_offset"]) > 0.5 * geo.LANE_WIDTH
    assert info["reward_terms"]["offroad"] < 0


def test_reaching_the_goal_terminates_as_success(make_env, lane_keeping_action):
    env = make_env("paper-1-empty")
    obs, _ = env.reset(seed=0)
    for _ in range(300):
        obs, _, terminated, truncated, info = env.step(lane_keeping_action(obs, np.zeros(2)))
        if terminated or truncated:
            break
    assert terminated and info["success"] and not info["collision"]
    assert env.unwrapped.ego_state[3] >= env.unwrapped.config.x_goal
    assert info["region"] == geo.REGION_TARGET_ROAD
    assert info["reward_terms"]["success"] > 0


def test_observation_decodes_to_the_simulator_state(make_env):
    env = make_env("paper-1")
    env.reset(seed=0)
    for _ in range(12):  # brake: the targets come within the 35 m sensing radius
        obs, *_ = env.step(np.array([-1.0, 0.0], dtype=np.float32))
    decoded = merge_env.decode_observation(obs)
    np.testing.assert_allclose(decoded.ego_state, env.unwrapped.ego_state, rtol=1e-6, atol=1e-5)
    ego = env.unwrapped.ego_state
    targets = env.unwrapped.target_states
    dist = np.hypot(targets[:, T_X] - ego[3], targets[:, T_Y] - ego[4])
    seen = targets[np.argsort(dist)][np.sort(dist) <= 35.0]
    assert len(decoded.targets) == len(seen) > 0
    for slot, target in zip(decoded.targets, seen, strict=True):
        assert slot["x"] == pytest.approx(target[T_X], abs=1e-4)
        assert slot["y"] == pytest.approx(target[T_Y], abs=1e-4)
        assert slot["rel_x"] == pytest.approx(target[T_X] - ego[3], abs=1e-4)
