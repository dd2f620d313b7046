"""The batched env (merge_env.vector): world i after reset(seed=s) plays gym.make(id)'s episode
of seed s byte for byte, through autoresets, for any batch size and thread count; its
generator is numpy's; the options it cannot reproduce are refused."""

from __future__ import annotations

import gymnasium as gym
import numba
import numpy as np
import pytest

import merge_env  # noqa: F401
from merge_env.registration import ENV_IDS, RIGHT_TURN_V1, RIGHT_TURN_V2
from merge_env.vector import RightTurnVectorEnv
from merge_env.vector.env import INFO_KEYS
from merge_env.vector.rng import N_RNG, entropy_words, next_double, seed_into, standard_normal


@numba.njit
def _draws(r: np.ndarray, n: int, normal: bool) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        out[i] = standard_normal(r) if normal else next_double(r)
    return out


@pytest.mark.parametrize("seed", [0, 1, 7, 2**32 - 1, 2**32, 2**63 - 1, 2**100 + 3])
def test_compiled_generator_draws_numpys_numbers(seed: int) -> None:
    w = entropy_words(seed)
    r = np.zeros(N_RNG, dtype=np.uint64)
    seed_into(r, w, len(w), -1)
    g = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    assert np.array_equal(_draws(r, 64, False), g.random(64))
    # enough normals that the ziggurat's rare branches (tail, wedges) are taken
    assert np.array_equal(_draws(r, 20000, True), g.standard_normal(20000))
    for k in (0, 1):  # SeedSequence.spawn's children (the env's option generators)
        seed_into(r, w, len(w), k)
        child = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed).spawn(2)[k]))
        assert np.array_equal(_draws(r, 50, True), child.standard_normal(50))


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
    a[:, 0] = 0.35 + 0.4 * a[:, 0]  # mostly forward, so episodes end both ways
    a[0] *= 1.5  # world 0 also sends out-of-range actions (input_clipped)
    return a


def _same_info(batched: dict, i: int, single: dict) -> None:
    for key in INFO_KEYS:
        if key == "reward_terms":
            if single[key]:
                assert batched["_reward_terms"][i]
                got = {t: batched[key][t][i] for t in single[key]}
                assert got == single[key]
            else:
                assert not batched["_reward_terms"][i]
            continue
        want, got = single[key], batched[key][i]
        if key == "eta":
            got = got[:len(want)]
        assert np.array_equal(np.asarray(got), np.asarray(want)), key
        assert type(got.item() if hasattr(got, "item") and np.ndim(got) == 0 else got) in (
            type(want), np.ndarray) or isinstance(want, np.ndarray), key


def _run_pair(env_id: str, scenario: str, n: int, seed: int, steps: int,
              env_config: dict | None = None, threads: int | None = None,
              min_episodes: int = 0) -> tuple[list, RightTurnVectorEnv]:
    """Step a batch and n single envs side by side, asserting equality; returns the batch's
    per-step (obs, reward, terminated, truncated)."""
    venv = RightTurnVectorEnv(n, env_id, scenario=scenario, env_config=env_config,
                              threads=threads)
    singles = [gym.make(env_id, scenario=scenario, env_config=env_config) for _ in range(n)]
    obs, info = venv.reset(seed=seed)
    for i, env in enumerate(singles):
        o, inf = env.reset(seed=seed + i)
        assert np.array_equal(obs[i], o)
        _same_info(info, i, inf)
    rng = np.random.default_rng(seed)
    done = np.zeros(n, dtype=bool)
    episodes = np.zeros(n, dtype=int)
    trace = []
    for _ in range(steps):
        a = _actions(rng, n)
        obs, rew, term, trunc, info = venv.step(a)
        trace.append((obs, rew, term, trunc))
        for i, env in enumerate(singles):
            if done[i]:  # next-step autoreset: gymnasium resets without a seed
                o, inf = env.reset()
                r, te, tr = 0.0, False, False
                episodes[i] += 1
            else:
                o, r, te, tr, inf = env.step(a[i])
            assert np.array_equal(obs[i], o) and obs[i].tobytes() == o.tobytes()
            assert rew[i] == r and np.float64(rew[i]).tobytes() == np.float64(r).tobytes()
            assert (term[i], trunc[i]) == (te, tr)
            _same_info(info, i, inf)
            done[i] = te or tr
    assert episodes.min() >= min_episodes, "every world should have been autoreset"
    return trace, venv


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_worlds_play_the_single_envs_episodes_through_autoresets(env_id: str) -> None:
    # 260 steps: past the 250-step time limit, so every world is autoreset at least once
    _run_pair(env_id, "random", 3, 40, 260, min_episodes=1)


def test_paper_scenario_and_per_episode_friction_match_the_single_env() -> None:
    _run_pair(RIGHT_TURN_V1, "paper-2", 2, 5, 120)
    # v2: the targets' braking follows each episode's mu
    _run_pair(RIGHT_TURN_V2, "random", 2, 11, 120,
              env_config={"mu_range": [0.3, 1.0], "sensors": {"mu_bias": 0.1}})


def test_results_do_not_depend_on_batch_size_or_threads() -> None:
    before = numba.get_num_threads()
    try:
        small, _ = _run_pair(RIGHT_TURN_V1, "random", 2, 40, 60, threads=1)
        venv = RightTurnVectorEnv(5, RIGHT_TURN_V1, scenario="random", threads=before,
                                  info_metrics=False)
        venv.reset(seed=40)
        rng = np.random.default_rng(40)
        for obs, rew, term, trunc in small:
            a = np.zeros((5, 2), dtype=np.float32)
            a[:2] = _actions(rng, 2)
            o, r, te, tr, info = venv.step(a)
            assert info == {}
            assert np.array_equal(o[:2], obs) and np.array_equal(r[:2], rew)
            assert np.array_equal(te[:2], term) and np.array_equal(tr[:2], trunc)
    finally:
        numba.set_num_threads(before)


def test_vector_env_api_reset_mask_and_queued_seeds() -> None:
    venv = RightTurnVectorEnv(3, RIGHT_TURN_V1, scenario="random")
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert venv.observation_space.shape == (3, 65) and venv.action_space.shape == (3, 2)
    obs0, _ = venv.reset(seed=[3, 4, 5])
    single = gym.make(RIGHT_TURN_V1, scenario="random")
    obs, _ = venv.reset(seed=[None, 9, None],
                        options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(obs[1], single.reset(seed=9)[0])
    assert np.array_equal(obs[[0, 2]], obs0[[0, 2]])  # the others untouched
    # A queued seed is used by the world's next reset (an autoreset included).
    venv.queue_seeds([21], mask=np.array([False, False, True]))
    obs, _ = venv.reset(options={"reset_mask": np.array([False, False, True])})
    assert np.array_equal(obs[2], single.reset(seed=21)[0])
    with pytest.raises(ValueError, match="finite"):
        venv.step(np.full((3, 2), np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 2)))


def test_sensor_noise_options_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="sensors.position_noise"):
        RightTurnVectorEnv(2, RIGHT_TURN_V1, scenario="random",
                           env_config={"sensors": {"position_noise": 0.5}})


def test_compiled_glue_rounds_as_cpython() -> None:
    """merge_env.pyfloat: math.hypot and ** 2 as CPython computes them (the step glue moved
    from Python into merge_env.world), and the brake fade's tanh shortcut is exact."""
    import math

    from merge_env.dynamics import _brake_fade
    from merge_env.pyfloat import py_hypot, py_pow

    rng = np.random.default_rng(3)
    xs = rng.normal(size=(4000, 2)) * rng.choice([1e-3, 1.0, 30.0], size=(4000, 2))
    assert all(py_hypot(a, b) == math.hypot(a, b) for a, b in xs.tolist())
    assert all(py_pow(a, 2.0) == a ** 2 for a in xs[:, 0].tolist())

    @numba.njit
    def fade(r: float) -> float:
        return _brake_fade(r)

    @numba.njit
    def tanh(r: float) -> float:
        return math.tanh(r)

    for r in np.concatenate([np.linspace(0.0, 30.0, 3001), np.geomspace(22.0, 1e6, 200)]):
        assert fade(r) == tanh(r)
