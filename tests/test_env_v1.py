"""The RightTurn-v1 env (issue 8): registration, action mapping and actuators, info keys,
friction and sensing options, and determinism / pickling / vector envs with every option on."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AsyncVectorEnv, SyncVectorEnv
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import merge_env
from merge_env import geometry as geo
from merge_env.actions import ActionMap
from merge_env.config import EnvConfig, SensorConfig, load_env_config
from merge_env.dynamics import VehicleParams, accelerations, v1_vehicle
from merge_env.observation import (
    ObservationLayout,
    build_observation,
    legacy_observation,
    non_finite_fields,
    observation_bounds,
)
from merge_env.registration import ENV_IDS, RIGHT_TURN_V0, RIGHT_TURN_V1
from merge_env.traffic import N_TARGET_COLS, T_HEADING, T_VMEAN, T_X, T_Y

ALL_OPTIONS = {
    "sensors": {"position_noise": 0.5, "velocity_noise": 0.3, "dropout": 0.2, "mu_noise": 0.05,
                "mu_bias": -0.1},
    "mu_range": [0.4, 1.0],
    "vehicle": {"cg_height": 0.55},
}
V1 = v1_vehicle()
MAP1 = ActionMap.from_vehicle(V1)


def _keeper(obs: np.ndarray, noise: np.ndarray, speed: float = 3.0) -> np.ndarray:
    """A lane keeper for v1's action mapping (slow, so that episodes last 200+ steps)."""
    v_l, offset, heading_err, kappa = obs[0], obs[6], obs[7], obs[8]
    steer = kappa * V1.wheelbase - 1.2 * heading_err - 0.25 * offset + 0.05 * noise[1]
    force = 1500.0 * (speed - v_l) + 400.0 + 1500.0 * noise[0]
    a = MAP1.to_normalised(np.array([force, steer]))
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def _rollout(env: gym.Env, seed: int, n_steps: int = 200) -> list:
    rng = np.random.default_rng(3)
    obs, info = env.reset(seed=seed)
    record = [("reset", obs, info)]
    for _ in range(n_steps):
        action = _keeper(obs, rng.uniform(-1, 1, 2))
        obs, reward, terminated, truncated, info = env.step(action)
        record.append(("step", action, obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = env.reset()
            record.append(("reset", obs, info))
    return record


# --------------------------------------------------------------------------- registration


def test_both_ids_are_registered_and_v1_is_the_honest_car():
    assert ENV_IDS[:2] == (RIGHT_TURN_V0, RIGHT_TURN_V1) and ENV_IDS == merge_env.ENV_IDS
    v0 = gym.make(RIGHT_TURN_V0).unwrapped
    v1 = gym.make(RIGHT_TURN_V1).unwrapped
    assert v0.config == EnvConfig() and v0.config.vehicle == VehicleParams()
    assert v1.config.vehicle == V1 and v1.version == 1
    # v1's observation is v0's plus the actuator state and mu_hat after the slots (issue 20).
    assert v0.observation_space.shape == (62,) and v1.observation_space.shape == (65,)
    np.testing.assert_array_equal(v1.observation_space.low[:62], v0.observation_space.low)
    np.testing.assert_array_equal(v1.observation_space.high[:62], v0.observation_space.high)
    assert v1.action_space == v0.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    doc = merge_env.RightTurnEnv.__doc__
    assert "{action_table" not in doc and MAP1.table().splitlines()[2] in doc


def test_v1_config_mappings_override_fields_of_the_v1_car():
    cfg = load_env_config({"vehicle": {"mu": 0.7}}, version=1)
    assert cfg.vehicle.tyre_model == "fiala" and cfg.vehicle.mu == 0.7
    assert cfg.vehicle.steer_rate == V1.steer_rate
    assert load_env_config(EnvConfig(), version=1).vehicle == V1
    assert load_env_config({"vehicle": {"mu": 0.7}}, version=0).vehicle.tyre_model == "linear"


@pytest.mark.parametrize(("change", "field"), [
    ({"sensors": {"dropout": 1.5}}, "env_config.sensors.dropout"),
    ({"sensors": {"lidar": 1}}, "env_config.sensors.lidar"),
    ({"mu_range": [0.9, 0.1]}, "env_config.mu_range"),
    ({"vehicle": {"tyre_model": "magic"}}, "env_config.vehicle.tyre_model"),
    ({"vehicle": {"steer_rate": -1.0}}, "env_config.vehicle.steer_rate"),
    ({"vehicle": {"mu": 5.0}}, "env_config.vehicle.mu"),
    ({"vehicle": {"brake_balance": 1.2}}, "env_config.vehicle.brake_balance"),
    ({"sensors": {"mu_noise": -0.1}}, "env_config.sensors.mu_noise"),
    ({"sensors": {"mu_noise": 2.0}}, "env_config.sensors.mu_noise"),
    ({"sensors": {"mu_bias": -1.0}}, "env_config.sensors.mu_bias"),
    ({"sensors": {"mu_bias": "high"}}, "env_config.sensors.mu_bias"),
])
def test_bad_v1_options_name_their_field(change, field):
    with pytest.raises(ValueError) as exc:
        load_env_config(change, version=1)
    assert field in str(exc.value)


@pytest.mark.parametrize("name", ["mu_noise", "mu_bias"])
def test_v0_rejects_the_friction_estimate_options(name):
    """v0 keeps the paper's observation: it has no mu_hat to make noisy."""
    with pytest.raises(ValueError, match=f"env_config.sensors.{name} must be 0 on RightTurn-v0"):
        gym.make(RIGHT_TURN_V0, env_config={"sensors": {name: 0.1}})
    with pytest.raises(ValueError, match=f"env_config.sensors.{name}"):
        load_env_config(EnvConfig(sensors=SensorConfig(**{name: 0.1})), version=0)


def test_v1_rejects_a_force_bound_its_observation_cannot_hold():
    with pytest.raises(ValueError, match=r"env_config.vehicle.force_min must be within ±50000 N"):
        gym.make(RIGHT_TURN_V1, env_config={"vehicle": {"force_min": -60000.0}})


def test_bad_scenario_mu_names_its_field():
    with pytest.raises(ValueError, match="scenario.mu"):
        gym.make(RIGHT_TURN_V1, scenario={"name": "x", "mu": 0.0})


# --------------------------------------------------------------------------- actions


def test_v1_action_maps_to_its_bounds_and_the_actuators_limit_what_is_applied():
    env = gym.make(RIGHT_TURN_V1, scenario="paper-1-empty")
    env.reset(seed=0)
    np.testing.assert_allclose(MAP1.to_physical(np.array([-1.0, -1.0])), [-11000.0, -0.6])
    np.testing.assert_allclose(MAP1.to_physical(np.array([1.0, 1.0])), [6000.0, 0.6])
    _, _, _, _, info = env.step(np.array([1.0, 1.0]))
    # 0.1 s at 0.6 rad/s and 55.5 kN/s from the reset's (0, 0).
    np.testing.assert_allclose(info["input"], [V1.force_rate * 0.1, V1.steer_rate * 0.1])
    steers = [info["input"][1]]
    for _ in range(15):
        _, _, _, _, info = env.step(np.array([1.0, -1.0]))
        steers.append(info["input"][1])
    assert np.abs(np.diff(steers)).max() <= V1.steer_rate * 0.1 + 1e-12
    assert steers[-1] == pytest.approx(-0.6)  # reached the commanded lock
    assert info["input"][0] == pytest.approx(6000.0)


def test_v0_applies_the_command_at_once():
    env = gym.make(RIGHT_TURN_V0, scenario="paper-1-empty")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, 1.0]))
    np.testing.assert_array_equal(info["input"], [8000.0, math.pi / 3])


# --------------------------------------------------------------------------- info


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_info_reports_accelerations_utilisation_and_mu(env_id):
    env = gym.make(env_id, scenario="random")
    _, info = env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(30):
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 2))
        for key in ("accel_lon", "accel_lat", "yaw_accel", "mu"):
            assert isinstance(info[key], float) and math.isfinite(info[key])
        util = info["tyre_utilisation"]
        assert isinstance(util, np.ndarray) and util.shape == (2,) and np.all(util >= 0)
        unwrapped = env.unwrapped
        acc = accelerations(unwrapped.ego_state, info["input"], unwrapped._params)
        assert (info["accel_lon"], info["accel_lat"], info["yaw_accel"]) == tuple(acc)
        if env_id == RIGHT_TURN_V1:
            assert util.max() <= 1.0 + 1e-12
        if term or trunc:
            break
    assert info["mu"] == 1.0


# --------------------------------------------------------------------------- options


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_wet_scenario_sets_mu(env_id):
    env = gym.make(env_id, scenario="random-wet")
    _, info = env.reset(seed=0)
    assert info["mu"] == 0.5


def test_mu_range_draws_per_episode_from_the_seed_and_the_scenario_wins():
    env = gym.make(RIGHT_TURN_V1, scenario="random", env_config={"mu_range": [0.4, 0.9]})
    mus = [env.reset(seed=s)[1]["mu"] for s in range(8)]
    assert all(0.4 <= m <= 0.9 for m in mus) and len(set(mus)) == 8
    assert env.reset(seed=3)[1]["mu"] == mus[3]
    wet = gym.make(RIGHT_TURN_V1, scenario="random-wet", env_config={"mu_range": [0.4, 0.9]})
    assert wet.reset(seed=3)[1]["mu"] == 0.5


def test_options_change_what_is_sensed_not_the_simulator():
    """Same seed, same open-loop actions, with and without sensor noise: identical simulator
    (the options draw from their own child of the seed), different observations."""
    plain = gym.make(RIGHT_TURN_V1, scenario="random")
    noisy = gym.make(RIGHT_TURN_V1, scenario="random", env_config={"sensors": ALL_OPTIONS[
        "sensors"]})
    actions = np.random.default_rng(1).uniform(-0.2, 0.2, (40, 2))
    o1, _ = plain.reset(seed=9)
    o2, _ = noisy.reset(seed=9)
    diffs, present = [], [0, 0]
    for a in actions:
        o1, *_ = plain.step(a)
        o2, *_ = noisy.step(a)
        np.testing.assert_array_equal(plain.unwrapped.target_states,
                                      noisy.unwrapped.target_states)
        np.testing.assert_array_equal(plain.unwrapped.ego_state, noisy.unwrapped.ego_state)
        np.testing.assert_array_equal(o1[:14], o2[:14])  # the ego's own state is not noisy
        np.testing.assert_array_equal(o1[62:64], o2[62:64])  # nor its actuators
        present[0] += int(o1[14:62:8].sum())
        present[1] += int(o2[14:62:8].sum())
        if o1[14] and o2[14]:
            diffs.append(o2[17:19] - o1[17:19])
    assert present[1] < present[0]  # dropouts
    if diffs:
        assert np.abs(np.array(diffs)).max() > 0.0


def test_sensed_targets_are_a_noisy_copy():
    from merge_env.config import SensorConfig
    from merge_env.observation import sense_targets

    rng = np.random.default_rng(0)
    targets = np.zeros((2000, N_TARGET_COLS))
    targets[:, T_VMEAN] = 10.0
    before = targets.copy()
    sensed = sense_targets(targets, SensorConfig(position_noise=0.5, velocity_noise=0.3,
                                                 dropout=0.25), rng)
    np.testing.assert_array_equal(targets, before)
    vy = sensed[:, T_VMEAN] * np.sin(sensed[:, T_HEADING])
    assert np.std(vy) == pytest.approx(0.3, rel=0.1)
    assert 0.70 < sensed.shape[0] / 2000 < 0.80
    assert np.std(sensed[:, T_X]) == pytest.approx(0.5, rel=0.1)
    assert np.std(sensed[:, T_Y]) == pytest.approx(0.5, rel=0.1)


# --------------------------------------------------------------------------- API contracts


@pytest.mark.parametrize("checker", [gym_check_env, sb3_check_env], ids=["gymnasium", "sb3"])
def test_checkers_pass_on_v1_with_every_option_on(checker):
    env = gym.make(RIGHT_TURN_V1, scenario="random", env_config=ALL_OPTIONS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        checker(env.unwrapped)


def test_v1_with_every_option_is_deterministic(assert_identical):
    make = lambda: gym.make(RIGHT_TURN_V1, scenario="random", env_config=ALL_OPTIONS)  # noqa: E731
    first = _rollout(make(), 2)
    second = _rollout(make(), 2)
    assert_identical(first, second, "rollout")
    assert sum(1 for r in first if r[0] == "step") == 200


def test_v1_with_every_option_pickles_mid_episode(assert_identical):
    env = gym.make(RIGHT_TURN_V1, scenario="random", env_config=ALL_OPTIONS)
    rng = np.random.default_rng(2)
    obs, _ = env.reset(seed=21)
    for _ in range(20):
        obs, *_ = env.step(_keeper(obs, rng.uniform(-1, 1, 2)))
    clone = pickle.loads(pickle.dumps(env))
    noise = rng.uniform(-1, 1, (200, 2))
    traces = []
    for e in (env, clone):
        o, trace = obs, []
        for n in noise:
            step = e.step(_keeper(o, n))
            trace.append(step)
            o = step[0]
            if step[2] or step[3]:
                o, info = e.reset()
                trace.append((o, info))
        traces.append(trace)
    assert_identical(traces[0], traces[1], "rollout")


def test_v1_vector_envs_with_every_option_match(assert_identical):
    seeds = [2, 3]
    fns = [lambda: gym.make(RIGHT_TURN_V1, scenario="random", env_config=ALL_OPTIONS)
           for _ in seeds]
    records = []
    for cls in (SyncVectorEnv, AsyncVectorEnv):
        vec = cls(fns)
        try:
            rng = np.random.default_rng(5)
            obs, info = vec.reset(seed=seeds)
            rec = [(obs, info)]
            for _ in range(120):
                noise = rng.uniform(-1, 1, (2, 2))
                actions = np.stack([_keeper(o, n) for o, n in zip(obs, noise, strict=True)])
                obs, rewards, terms, truncs, info = vec.step(actions)
                rec.append((actions, obs, rewards, terms, truncs, info))
            records.append(rec)
        finally:
            vec.close()
    assert_identical(records[0], records[1], "sync vs async")
    single = gym.make(RIGHT_TURN_V1, scenario="random", env_config=ALL_OPTIONS)
    obs, _ = single.reset(seed=seeds[0])
    np.testing.assert_array_equal(records[0][0][0][0], obs)


def test_target_positions_in_the_plain_observation_are_exact():
    env = gym.make(RIGHT_TURN_V1, scenario="paper-1")
    obs, _ = env.reset(seed=0)
    for _ in range(15):
        obs, *_ = env.step(np.zeros(2))
    t = env.unwrapped.target_states
    near = t[np.argmin(np.hypot(t[:, T_X] - obs[3], t[:, T_Y] - obs[4]))]
    assert obs[14] == 1.0
    np.testing.assert_allclose(obs[17:19], [near[T_X], near[T_Y]], rtol=1e-6)


@pytest.mark.parametrize("scenario", ["random", "random-wet"])
def test_random_actions_on_v1_never_corner_beyond_mu_g(scenario):
    env = gym.make(RIGHT_TURN_V1, scenario=scenario)
    rng = np.random.default_rng(6)
    _, info = env.reset(seed=1)
    peak = 0.0
    for k in range(300):
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 2))
        peak = max(peak, abs(info["accel_lat"]) / (info["mu"] * 9.81))
        if term or trunc:
            _, info = env.reset(seed=100 + k)
    assert 0.0 < peak <= 1.05


# --------------------------------------------------------------------------- tools


def test_cli_rejects_an_unknown_env_id(capsys):
    from merge_eval.cli import main

    assert main(["benchmark", "env", "--id", "merge_env/RightTurn-v9"]) == 2
    assert "--id" in capsys.readouterr().err
    assert main(["evaluate", "--policy", "idle", "--scenario", "paper-1", "--episodes", "1",
                 "--json", "x.json", "--env", "nope"]) == 2
    assert "--env" in capsys.readouterr().err


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_evaluation_records_its_env_id_and_gives_policies_the_worlds_car(env_id):
    from merge_eval.evaluation.fanout import evaluate
    from merge_eval.evaluation.runner import EpisodeRunner

    result = evaluate("rule", "paper-1-empty", episodes=1, env_id=env_id, progress=False)
    assert result["env_id"] == env_id
    runner = EpisodeRunner("rule", "paper-1-empty", env_id=env_id)
    assert runner.policy.vehicle == runner.env.unwrapped.config.vehicle
    runner.close()


# --------------------------------------------------------------------------- observation (issue 20)

LAYOUT1 = ObservationLayout(6, 1)
I_FORCE, I_STEER, I_MU = (LAYOUT1.index(n) for n in
                          ("actuator.force", "actuator.steer", "friction.mu_hat"))


def test_v1_observation_carries_the_applied_actuator_state_not_the_command():
    env = gym.make(RIGHT_TURN_V1, scenario="paper-1")
    obs, info = env.reset(seed=0)
    assert (I_FORCE, I_STEER, I_MU) == (62, 63, 64)
    assert obs[I_FORCE] == obs[I_STEER] == 0.0 and info["input"].tolist() == [0.0, 0.0]
    command = np.array([-1.0, 1.0], dtype=np.float32)  # full brake, full lock: rate-limited
    lagging = 0
    for _ in range(12):
        obs, _, _, _, info = env.step(command)
        np.testing.assert_allclose(obs[[I_FORCE, I_STEER]], info["input"], rtol=1e-6)
        dec = merge_env.decode_observation(obs)
        np.testing.assert_allclose(dec.applied_input, info["input"], rtol=1e-6)
        lagging += int(abs(info["input"][1]) < V1.steer_max - 1e-9)
    # 0.6 rad at 0.6 rad/s takes 1 s: the observed steer is the lagging state for 9 steps.
    assert lagging == 9 and obs[I_STEER] == pytest.approx(V1.steer_max)
    assert obs[I_FORCE] == pytest.approx(V1.force_min)


@pytest.mark.parametrize(("scenario", "config", "mu"), [
    ("paper-1", None, 1.0), ("random-wet", None, 0.5), ("random", {"mu_range": [0.3, 0.9]}, None),
])
def test_mu_hat_is_the_episodes_mu_with_the_options_off(scenario, config, mu):
    env = gym.make(RIGHT_TURN_V1, scenario=scenario, env_config=config)
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        assert obs[I_MU] == np.float32(info["mu"])
        if mu is not None:
            assert info["mu"] == mu
        obs, _, _, _, info = env.step(np.zeros(2))
        assert merge_env.decode_observation(obs).mu_hat == float(np.float32(info["mu"]))


def test_mu_hat_bias_and_noise_follow_the_options_from_the_seed():
    plain = gym.make(RIGHT_TURN_V1, scenario="random-wet")
    biased = gym.make(RIGHT_TURN_V1, scenario="random-wet",
                      env_config={"sensors": {"mu_bias": 0.2}})
    noisy = gym.make(RIGHT_TURN_V1, scenario="random-wet",
                     env_config={"sensors": {"mu_noise": 0.05, "mu_bias": 0.2}})
    runs = {}
    for name, env in (("plain", plain), ("biased", biased), ("noisy", noisy)):
        obs, _ = env.reset(seed=4)
        seq, states = [obs], []
        for _ in range(150):
            obs, _, term, trunc, _ = env.step(_keeper(obs, np.zeros(2)))
            seq.append(obs)
            states.append(env.unwrapped.target_states)
            assert not (term or trunc)
        runs[name] = (np.array(seq), np.array(states))
    assert np.all(runs["plain"][0][:, I_MU] == np.float32(0.5))
    assert np.all(runs["biased"][0][:, I_MU] == np.float32(0.6))  # 0.5 reported 20 % high
    mu_hat = runs["noisy"][0][:, I_MU].astype(np.float64)
    assert mu_hat.mean() == pytest.approx(0.6, abs=0.02)
    assert mu_hat.std() == pytest.approx(0.05, rel=0.2) and len(set(mu_hat)) == len(mu_hat)
    # Only mu_hat changes: the simulator and every other field of the observation are the same.
    for name in ("biased", "noisy"):
        np.testing.assert_array_equal(runs[name][1], runs["plain"][1])
        np.testing.assert_array_equal(runs[name][0][:, :I_MU], runs["plain"][0][:, :I_MU])
    # The noise is fixed by the seed.
    obs, _ = noisy.reset(seed=4)
    replay = [obs[I_MU]]
    for _ in range(150):
        obs = noisy.step(_keeper(obs, np.zeros(2)))[0]
        replay.append(obs[I_MU])
    np.testing.assert_array_equal(replay, runs["noisy"][0][:, I_MU])
    assert noisy.reset(seed=5)[0][I_MU] != replay[0]


def test_mu_hat_noise_leaves_the_target_sensor_noise_of_a_seed_alone():
    sensors = {"position_noise": 0.5, "dropout": 0.2}
    base = gym.make(RIGHT_TURN_V1, scenario="random", env_config={"sensors": sensors})
    more = gym.make(RIGHT_TURN_V1, scenario="random",
                    env_config={"sensors": {**sensors, "mu_noise": 0.1}})
    o1, _ = base.reset(seed=2)
    o2, _ = more.reset(seed=2)
    for _ in range(30):
        np.testing.assert_array_equal(o1[:I_MU], o2[:I_MU])
        o1, *_ = base.step(np.zeros(2))
        o2, *_ = more.step(np.zeros(2))


@pytest.mark.parametrize("env_id", [RIGHT_TURN_V0, RIGHT_TURN_V1])  # v2's: tests/test_env_v2.py
@pytest.mark.parametrize("scenario", ["paper-1", "random"])
def test_observation_before_the_tail_is_the_papers_layout(env_id, scenario):
    """v0's observation is the paper's layout (no tail); v1's first 62 entries are the same
    builder's output for v1's state, so every earlier index keeps its meaning."""
    env = gym.make(env_id, scenario=scenario)
    u = env.unwrapped
    obs, _ = env.reset(seed=1)
    low, high = observation_bounds(6, 0)
    for _ in range(25):
        obs, *_ = env.step(np.array([0.2, 0.1]))
        route = geo.route_features(u.ego_state[3], u.ego_state[4])
        paper = build_observation(u.ego_state, u.target_states, 6, 35.0, u._s_goal, low, high,
                                  route, np.zeros(0))
        np.testing.assert_array_equal(obs[:62], paper)
    assert obs.size == (62 if u.version == 0 else 65)
    dec = merge_env.decode_observation(obs)
    assert dec.version == u.version
    assert (dec.applied_input is None and dec.mu_hat is None) == (u.version == 0)


def test_layout_names_sizes_and_the_legacy_adapter():
    v0, v1 = ObservationLayout(6, 0), ObservationLayout(6, 1)
    assert (v0.size, v1.size, v1.tail_start) == (62, 65, 62)
    assert ObservationLayout.from_size(62) == v0 and ObservationLayout.from_size(65) == v1
    assert ObservationLayout.from_size(14 + 8 * 3 + 3) == ObservationLayout(3, 1)
    with pytest.raises(ValueError, match="observation of size 63 matches no layout"):
        ObservationLayout.from_size(63)
    assert [v1.field_name(i) for i in (0, 61, 62, 63, 64)] == [
        "ego.v_l", "target[5].heading", "actuator.force", "actuator.steer", "friction.mu_hat"]
    obs = np.zeros(65, dtype=np.float32)
    obs[[4, 64]] = np.nan
    assert non_finite_fields(obs) == ["ego.y", "friction.mu_hat"]
    with pytest.raises(ValueError,
                       match=r"size 63 does not match 6 slots: expected 62 \(v0\) or 65 \(v1\)"):
        merge_env.decode_observation(obs[:63], 6)
    batch = np.arange(2 * 65, dtype=np.float32).reshape(2, 65)
    np.testing.assert_array_equal(legacy_observation(batch, 62), batch[:, :62])
    assert legacy_observation(batch, 65) is batch
    with pytest.raises(ValueError, match="RightTurn-v1's observation gained 3 fields"):
        legacy_observation(batch, 70)
    with pytest.raises(ValueError, match="gained 3 fields"):
        legacy_observation(np.zeros(62), 65)  # a v0 observation for a new v1 consumer
    assert "friction.mu_hat" in merge_env.RightTurnEnv.__doc__
