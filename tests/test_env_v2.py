"""RightTurn-v2 (SPEC 7b): the 150 m sight line, every target in the observation, targets that
brake within friction, and v0 and v1 left exactly as they were."""

from __future__ import annotations

import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from world_fingerprint import episode_fingerprint

import merge_env
from merge_env.config import load_env_config
from merge_env.dynamics import G
from merge_env.observation import N_TARGET, TARGET_INDEX, TARGETS_START, legacy_observation
from merge_env.registration import (
    DEFAULT_ENV_ID,
    ENV_IDS,
    RIGHT_TURN_V0,
    RIGHT_TURN_V1,
    RIGHT_TURN_V2,
)
from merge_env.traffic import (
    BEHAVIOUR_IDM,
    N_TARGET_COLS,
    T_HEADING,
    T_V0,
    T_VMEAN,
    T_WX,
    T_X,
    T_Y,
    traffic_step,
)

# Episodes of v0 and v1 recorded with the code before v2 existed (commit dd09f7f): a
# lane-keeping driver with seeded noise (tests/conftest.py), 200 steps or to the episode's end.
RECORDED = json.loads((Path(__file__).parent / "world_fingerprints.json").read_text())


def test_v2_is_registered_beside_v0_and_v1_and_is_the_default() -> None:
    assert ENV_IDS == (RIGHT_TURN_V0, RIGHT_TURN_V1, RIGHT_TURN_V2)
    assert DEFAULT_ENV_ID == RIGHT_TURN_V2
    for env_id in ENV_IDS:
        assert env_id in gym.registry
    env = gym.make(RIGHT_TURN_V2, scenario="random")
    cfg = env.unwrapped.config
    assert env.unwrapped.version == 2
    assert (cfg.sensing_radius, cfg.n_target_slots, cfg.targets_within_friction) == (
        150.0, 8, True)
    assert cfg.vehicle == load_env_config(None, 1).vehicle  # v1's car
    assert env.observation_space.shape == (TARGETS_START + N_TARGET * 8 + 3,)  # 81
    env.close()


# Gymnasium's and SB3's env checkers run on v2 with every scenario in tests/test_env_api.py
# (its env_id fixture covers every registered id).


def test_a_mapping_overrides_v2s_defaults_and_an_instance_keeps_them() -> None:
    assert load_env_config({"sensing_radius": 35.0}, 2).sensing_radius == 35.0
    assert load_env_config({"dt": 0.1}, 2).sensing_radius == 150.0
    inst = load_env_config(merge_env.EnvConfig(speed_limit=14.0), 2)
    assert (inst.sensing_radius, inst.n_target_slots, inst.speed_limit) == (150.0, 8, 14.0)
    assert load_env_config(None, 1).sensing_radius == 35.0
    assert not load_env_config(None, 1).targets_within_friction


@pytest.mark.parametrize("key", sorted(RECORDED))
def test_v0_and_v1_episodes_are_those_of_the_release_before_v2(key: str,
                                                               lane_keeping_action) -> None:
    env_id, scenario, seed = key.split("|")
    assert episode_fingerprint(env_id, scenario, int(seed), lane_keeping_action) == RECORDED[key]


def _slots(obs: np.ndarray, n_slots: int) -> np.ndarray:
    return obs[TARGETS_START:TARGETS_START + N_TARGET * n_slots].reshape(n_slots, N_TARGET)


def test_no_target_within_the_radius_is_dropped_over_1000_random_resets() -> None:
    env = gym.make(RIGHT_TURN_V2, scenario="random")
    radius = env.unwrapped.config.sensing_radius
    seen_max = 0
    for seed in range(1000):
        obs, _ = env.reset(seed=seed)
        ego, targets = env.unwrapped.ego_state, env.unwrapped.target_states
        dist = np.hypot(targets[:, T_X] - ego[3], targets[:, T_Y] - ego[4])
        inside = np.sort(dist[dist <= radius])
        slots = _slots(obs, 8)
        present = slots[slots[:, TARGET_INDEX["present"]] > 0.5]
        rel = np.hypot(present[:, TARGET_INDEX["rel_x"]], present[:, TARGET_INDEX["rel_y"]])
        assert len(present) == len(inside), seed
        # nearest first, each slot the target at that rank
        np.testing.assert_allclose(rel, inside, atol=1e-3)
        seen_max = max(seen_max, len(inside))
    assert seen_max >= 5  # 150 m holds most of the stream, not only the nearest few
    env.close()


def _idm_behind_standing_ego(mu: float, speed_rate: float, seed: int = 0) -> np.ndarray:
    """W_x of an IDM target from 15 m/s, 45 m behind an ego standing in road gamma's lane,
    over 8 s of the traffic kernel with the paper's noise; the cap as the env sets it."""
    targets = np.zeros((1, N_TARGET_COLS))
    targets[0, T_X], targets[0, T_Y], targets[0, T_HEADING] = -40.0, 7.0, 0.0
    targets[0, T_VMEAN] = targets[0, T_V0] = targets[0, T_WX] = 15.0
    max_decel = min(12.6, speed_rate)
    idm = np.array([1.5, 3.0, 1.2, 2.0, 4.0, max_decel])
    rng = np.random.default_rng(seed)
    wx = [15.0]
    for _ in range(80):
        traffic_step(targets, rng.standard_normal((1, 2)), 0.1, math.sqrt(3.0),
                     math.sqrt(0.707), 7.0, 1.0, BEHAVIOUR_IDM, idm, 5.0, 7.0, 0.0, True, 5.0,
                     speed_rate)
        wx.append(targets[0, T_WX])
    return np.array(wx)


@pytest.mark.parametrize("mu", [1.0, 0.5])
def test_an_idm_target_behind_a_standing_ego_brakes_within_mu_g(mu: float) -> None:
    for seed in range(5):
        wx = _idm_behind_standing_ego(mu, mu * G, seed)
        decel = -np.diff(wx) / 0.1
        assert decel.max() <= mu * G + 1e-9
        assert wx[-1] < 3.0  # it did brake (to a stop behind the ego, up to the noise)
    # without the bound (v1) the same stream brakes harder than any tyre allows
    assert (-np.diff(_idm_behind_standing_ego(mu, math.inf)) / 0.1).max() > mu * G


@pytest.mark.parametrize("scenario, mu", [("random", 1.0), ("random-wet", 0.5),
                                          ("paper-2", 1.0)])
def test_v2_targets_change_speed_within_mu_g_and_v1s_do_not(scenario: str, mu: float) -> None:
    worst = {}
    for env_id in (RIGHT_TURN_V1, RIGHT_TURN_V2):
        env = gym.make(env_id, scenario=scenario)
        env.reset(seed=7)
        prev = env.unwrapped.target_states[:, T_WX]
        rates = []
        for _ in range(60):
            env.step(np.zeros(2, dtype=np.float32))
            now = env.unwrapped.target_states[:, T_WX]
            rates.append(np.abs(now - prev) / 0.1)
            prev = now
        worst[env_id] = float(np.max(rates))
        assert env.unwrapped.step(np.zeros(2))[4]["mu"] == mu
        env.close()
    assert worst[RIGHT_TURN_V2] <= mu * G + 1e-9
    assert worst[RIGHT_TURN_V1] > mu * G


def test_a_v1_agent_reads_v2_through_its_own_sight_line() -> None:
    env = gym.make(RIGHT_TURN_V2, scenario="random")
    env1 = gym.make(RIGHT_TURN_V1, scenario="random")
    wider = 0
    for seed in range(30):
        obs2, _ = env.reset(seed=seed)
        obs1, _ = env1.reset(seed=seed)  # the same scene (v1 and v2 differ only in sensing)
        np.testing.assert_array_equal(legacy_observation(obs2, obs1.size, 35.0), obs1)
        np.testing.assert_array_equal(legacy_observation(obs2, obs1.size - 3, 35.0),
                                      obs1[:-3])
        present = TARGET_INDEX["present"]
        wider += int(_slots(obs2, 8)[:, present].sum() > _slots(obs1, 6)[:, present].sum())
    assert wider > 10  # v2 saw more than v1 in most of these scenes, so the adapter narrowed
    with pytest.raises(ValueError, match="sensing radius"):
        legacy_observation(obs2, obs1.size)
    env.close()
    env1.close()
