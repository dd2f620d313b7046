"""Seeding, pickling and vectorisation give bit-identical rollouts (issue 2, "Must hold")."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv

from merge_env.registration import RIGHT_TURN_V0 as ENV_ID

N_STEPS = 250  # >= 200 steps, as the issue requires
INFO_ARRAYS = ("eta", "min_eta", "collision_probability", "ttc", "speed", "lateral_offset")
SLOW = 2.0  # [m/s] cruise speed of the lane keeper: one `random` episode then lasts 250 steps


def _rollout(env: gym.Env, seed: int, policy, n_steps: int = N_STEPS, action_seed: int = 7,
             speed: float = SLOW) -> list:
    """Reset with ``seed`` and step ``n_steps`` times with a seeded, obs-dependent action
    sequence; on episode end, reset without a seed (as the vector envs do). Returns every
    (obs, reward, terminated, truncated, info) and the reset results."""
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    record = [("reset", obs, info)]
    for _ in range(n_steps):
        action = policy(obs, rng.uniform(-1.0, 1.0, 2), speed)
        obs, reward, terminated, truncated, info = env.step(action)
        record.append(("step", action, obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = env.reset()
            record.append(("reset", obs, info))
    return record


def _first_episode_length(record: list) -> int:
    for i, entry in enumerate(record[1:], start=1):
        if entry[0] == "reset":
            return i - 1
    return len(record) - 1


def test_same_seed_gives_identical_episode(make_env, lane_keeping_action, assert_identical):
    # The first seed (from 2 on) whose first episode spans >= 200 steps (seed 2 today; the
    # search keeps the test meaningful if the traffic defaults change).
    for seed in range(2, 12):
        first = _rollout(make_env("random"), seed, lane_keeping_action)
        if _first_episode_length(first) >= 200:
            break
    assert _first_episode_length(first) >= 200, "no 200-step episode: the test needs one"
    second = _rollout(make_env("random"), seed, lane_keeping_action)
    assert len(first) == len(second)
    # info holds arrays (eta, input) and the reward_terms dict: compared exactly.
    assert_identical(first, second, "rollout")


def test_same_seed_is_identical_for_the_paper_scenario(make_env, lane_keeping_action,
                                                       assert_identical):
    first = _rollout(make_env("paper-1"), 5, lane_keeping_action, n_steps=200)
    second = _rollout(make_env("paper-1"), 5, lane_keeping_action, n_steps=200)
    assert_identical(first, second, "rollout")


def test_different_seeds_give_different_random_episodes(make_env):
    env = make_env("random")
    obs_a, _ = env.reset(seed=0)
    targets_a = env.unwrapped.target_states
    obs_b, _ = env.reset(seed=1)
    targets_b = env.unwrapped.target_states
    assert not np.array_equal(obs_a, obs_b)
    assert not np.array_equal(targets_a, targets_b)


def test_target_noise_depends_on_the_seed(make_env):
    """paper-1 has fixed initial conditions: only the seeded target noise can differ."""
    env = make_env("paper-1")
    runs = []
    for seed in (0, 1):
        env.reset(seed=seed)
        for _ in range(10):
            env.step(np.array([-1.0, 0.0], dtype=np.float32))
        runs.append(env.unwrapped.target_states)
    assert not np.array_equal(runs[0], runs[1])


def test_reset_with_the_same_seed_replays(make_env, lane_keeping_action, assert_identical):
    env = make_env("random")
    first = _rollout(env, 3, lane_keeping_action, n_steps=60)
    second = _rollout(env, 3, lane_keeping_action, n_steps=60)
    assert_identical(first, second, "rollout")


@pytest.mark.parametrize("unwrapped", [False, True], ids=["wrapped", "unwrapped"])
def test_pickled_env_continues_with_the_same_rollout(make_env, lane_keeping_action,
                                                     assert_identical, unwrapped):
    env = make_env("random")
    if unwrapped:
        env = env.unwrapped
    rng = np.random.default_rng(11)
    obs, _ = env.reset(seed=21)
    for _ in range(30):
        obs, *_ = env.step(lane_keeping_action(obs, rng.uniform(-1, 1, 2), SLOW))
    clone = pickle.loads(pickle.dumps(env))
    actions = rng.uniform(-1, 1, (200, 2))
    results = []
    for e in (env, clone):
        o, trace = obs, []
        for noise in actions:
            step = e.step(lane_keeping_action(o, noise, SLOW))
            trace.append(step)
            o = step[0]
            if step[2] or step[3]:
                o, info = e.reset()
                trace.append((o, info))
        results.append(trace)
    assert len(results[0]) >= 200
    assert_identical(results[0], results[1], "rollout")


def _vector_rollout(vec: gym.vector.VectorEnv, seeds: list[int], policy, n_steps: int) -> list:
    rng = np.random.default_rng(5)
    obs, info = vec.reset(seed=seeds)
    record = [(obs, info)]
    for _ in range(n_steps):
        noise = rng.uniform(-1, 1, (len(seeds), 2))
        actions = np.stack([policy(o, n, SLOW) for o, n in zip(obs, noise, strict=True)])
        obs, rewards, terms, truncs, info = vec.step(actions)
        record.append((actions, obs, rewards, terms, truncs, info))
    return record


def _single_like_vector(seed: int, index: int, policy, n_steps: int) -> list:
    """What sub-env ``index`` of a NEXT_STEP-autoreset vector env should produce: the same
    actions (same noise stream), and after an episode end one step that only resets."""
    env = gym.make(ENV_ID, scenario="random")
    rng = np.random.default_rng(5)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    pending_reset = False
    for _ in range(n_steps):
        noise = rng.uniform(-1, 1, (2, 2))[index]
        action = policy(obs, noise, SLOW)
        if pending_reset:
            obs, info = env.reset()
            reward, terminated, truncated = 0.0, False, False
        else:
            obs, reward, terminated, truncated, info = env.step(action)
        pending_reset = terminated or truncated
        out.append((action, obs, reward, terminated, truncated, info))
    env.close()
    return out


def test_sync_and_async_vector_envs_match_each_other_and_single_envs(lane_keeping_action,
                                                                     assert_identical):
    seeds, n_steps = [2, 3], 220  # seed 3 ends early (collision): exercises the autoreset
    fns = [lambda: gym.make(ENV_ID, scenario="random") for _ in seeds]
    sync = SyncVectorEnv(fns)
    try:
        sync_record = _vector_rollout(sync, seeds, lane_keeping_action, n_steps)
    finally:
        sync.close()
    async_env = AsyncVectorEnv(fns)
    try:
        async_record = _vector_rollout(async_env, seeds, lane_keeping_action, n_steps)
    finally:
        async_env.close()
    assert_identical(sync_record, async_record, "sync vs async")

    terminated_any = False
    for i, seed in enumerate(seeds):
        single = _single_like_vector(seed, i, lane_keeping_action, n_steps)
        np.testing.assert_array_equal(sync_record[0][0][i], single[0])
        for t in range(n_steps):
            actions, obs, rewards, terms, truncs, infos = sync_record[t + 1]
            s_action, s_obs, s_reward, s_term, s_trunc, s_info = single[t + 1]
            np.testing.assert_array_equal(actions[i], s_action, err_msg=f"env {i} step {t}")
            np.testing.assert_array_equal(obs[i], s_obs, err_msg=f"env {i} step {t}")
            assert rewards[i] == s_reward, f"env {i} step {t}"
            assert (terms[i], truncs[i]) == (s_term, s_trunc), f"env {i} step {t}"
            for key in INFO_ARRAYS:
                np.testing.assert_array_equal(infos[key][i], s_info[key],
                                              err_msg=f"env {i} step {t} info[{key!r}]")
            terminated_any |= bool(terms[i] or truncs[i])
    assert terminated_any, "the rollout should cross an episode boundary"
