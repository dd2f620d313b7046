"""The training traffic mix (issue 21): per-episode streams, seeded, validated; the model choice
by the score, with a non-yielding evaluation suite."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from merge_env.registration import RIGHT_TURN_V1
from merge_eval.training.config import (
    EnvSection,
    EvalConfig,
    PaperPatternConfig,
    TrafficMixConfig,
    train_config_from_dict,
)
from merge_eval.training.envs import make_env_fn, nonreactive_scenario
from merge_eval.training.validation import evaluate_with_nonreactive, selection_score

MIX = TrafficMixConfig(idm=0.4, nonreactive=0.3, paper_pattern=0.2, wet=0.1, sensor_noise=0.25)


def _env(mix: TrafficMixConfig = MIX):
    return make_env_fn(EnvSection(), traffic_mix=mix)()


def test_mix_draws_every_stream_at_its_weight() -> None:
    env = _env()
    env.reset(seed=0)
    counts: Counter = Counter()
    noisy = 0
    for _ in range(400):
        _, info = env.reset()
        stream = info["training_stream"]
        noisy += stream.endswith("+noise")
        counts[stream.removesuffix("+noise")] += 1
        base = env.unwrapped
        sc = base.scenario
        if stream.startswith("nonreactive"):
            assert sc.traffic.behaviour == "paper" and sc.random_traffic is not None
        elif stream.startswith("paper_pattern"):
            assert sc.traffic.behaviour == "paper" and len(sc.targets) == 2
            x1, x2 = sc.targets[0].x, sc.targets[1].x
            assert -55.0 <= x1 <= -30.0 and 12.0 <= x1 - x2 <= 80.0
            assert all(12.0 <= t.speed <= 15.5 for t in sc.targets)
            assert sc.ego.randomize is not None  # the random scenario's ego ranges
        elif stream.startswith("wet"):
            assert sc.mu == 0.5 and sc.traffic.behaviour == "idm"
        else:
            assert sc.traffic.behaviour == "idm" and sc.mu is None
        # the sensor follows the draw, and a clean episode after a noisy one is clean again
        assert base.config.sensors.active == stream.endswith("+noise")
        if stream.endswith("+noise"):
            assert base.config.sensors.position_noise == 0.5
            assert base.config.sensors.dropout == 0.05
    env.close()
    # 400 draws: each share within 4.5 binomial standard deviations of its weight
    for name, w in zip(TrafficMixConfig.STREAMS, MIX.weights, strict=True):
        sd = (400 * w * (1 - w)) ** 0.5
        assert abs(counts[name] - 400 * w) < 4.5 * sd + 1, (name, counts)
    assert abs(noisy - 100) < 4.5 * (400 * 0.25 * 0.75) ** 0.5


def test_mix_stream_is_fixed_by_the_reset_seed() -> None:
    a, b = _env(), _env()
    for seed in (1, 7, 123):
        oa, ia = a.reset(seed=seed)
        b.reset(seed=999)  # a different history before the same seed
        ob, ib = b.reset(seed=seed)
        assert ia["training_stream"] == ib["training_stream"]
        np.testing.assert_array_equal(oa, ob)
        act = np.array([0.3, 0.0], dtype=np.float32)
        for _ in range(5):
            oa = a.step(act)[0]
            ob = b.step(act)[0]
        np.testing.assert_array_equal(oa, ob)
    a.close()
    b.close()


def test_no_mix_keeps_the_training_scenario() -> None:
    env = make_env_fn(EnvSection(), traffic_mix=TrafficMixConfig())()
    _, info = env.reset(seed=0)
    assert info["training_stream"] == "idm"
    assert env.unwrapped.scenario.name == "random"
    env.close()


@pytest.mark.parametrize(("data", "field"), [
    ({"traffic_mix": {"nonreactive": -1.0}}, "traffic_mix.nonreactive"),
    ({"traffic_mix": {"sensor_noise": 1.5}}, "traffic_mix.sensor_noise"),
    ({"traffic_mix": {"pattern": {"gap": [80.0, 12.0]}}}, "traffic_mix.paper_pattern.gap"),
    ({"traffic_mix": {"mixture": 1.0}}, "mixture"),
    ({"eval": {"nonreactive": "yes"}}, "eval.nonreactive"),
])
def test_mix_config_errors_name_the_field(data: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        train_config_from_dict({"algo": "ppo", "n_timesteps": 1000, **data})


def test_paper_pattern_defaults_cover_the_paper_scenes() -> None:
    p = PaperPatternConfig()
    for first, second in ((-43.0, -60.0), (-43.0, -78.0)):  # paper-1, paper-2
        assert p.first_x[0] <= first <= p.first_x[1]
        assert p.gap[0] <= first - second <= p.gap[1]
    assert p.speed[0] <= 15.0 <= p.speed[1]


def test_selection_is_by_the_score() -> None:
    head = {"success_rate": 1.0, "collision_rate": 0.5, "score_mean": 0.4}
    assert selection_score(head) == 0.4  # not success - 2 * collision (0.0)
    assert selection_score({**head, "nonreactive_score_mean": 0.2}) == pytest.approx(0.3)


def test_nonreactive_evaluation_runs_the_same_seeds_without_yielding() -> None:
    from merge_agents.registry import make_policy

    assert nonreactive_scenario("random").traffic.behaviour == "paper"
    assert EvalConfig().nonreactive is False
    policy = make_policy("rule", None, 0)
    head = evaluate_with_nonreactive(policy, "random", range(2), None,
                                     "merge_env/RightTurn-v1", nonreactive=True)
    assert head["episodes"] == 2
    for k in ("nonreactive_success_rate", "nonreactive_collision_rate",
              "nonreactive_score_mean"):
        assert 0.0 <= head[k] <= 1.0
    assert selection_score(head) == pytest.approx(
        0.5 * (head["score_mean"] + head["nonreactive_score_mean"]))


def test_sac_demonstrations_fill_the_replay_buffer_with_the_rule_policys_actions(tmp_path
                                                                                  ) -> None:
    """The first demonstrations.steps transitions are the rule policy's actions on the raw
    observations; afterwards the agent acts; the saved model carries no demonstrator."""
    from rl_helpers import tiny_config
    from stable_baselines3.common.save_util import load_from_pkl

    from merge_agents.registry import make_policy
    from merge_eval.training import latest_checkpoint, train

    cfg = tiny_config("sac", n_timesteps=256, eval={"freq": 0},
                      demonstrations={"policy": "rule", "steps": 128},
                      hyperparameters={"buffer_size": 1000, "learning_starts": 64,
                                       "batch_size": 32, "net_arch": [16, 16]})
    train(cfg, tmp_path / "run", quiet=True)
    ckpt, _ = latest_checkpoint(tmp_path / "run")
    buf = load_from_pkl(ckpt / "replay_buffer.pkl")
    n = 128 // cfg.n_envs  # vec steps of demonstration
    rule = make_policy("rule", None, 0, env_config=cfg.env.env_config)
    starts = np.ones(cfg.n_envs, dtype=bool)
    for i in range(n):
        want, _ = rule.predict(buf.observations[i], episode_start=starts)
        np.testing.assert_allclose(buf.actions[i], np.clip(want, -1, 1), atol=1e-6)
        starts = buf.dones[i].astype(bool)
    # after the demonstrations the agent's own (stochastic) actions differ from the rule's
    later, _ = rule.predict(buf.observations[n + 5], episode_start=np.ones(cfg.n_envs, bool))
    assert not np.allclose(buf.actions[n + 5], later, atol=1e-3)
    from stable_baselines3 import SAC

    loaded = SAC.load(tmp_path / "run" / "final" / "model.zip")
    assert not hasattr(loaded, "demonstrator")


def test_demonstrations_are_refused_for_ppo() -> None:
    with pytest.raises(ValueError, match="demonstrations.steps must be 0 for algo 'ppo'"):
        train_config_from_dict({"algo": "ppo", "n_timesteps": 1000,
                                "demonstrations": {"steps": 100}})


def test_warm_start_from_a_62_input_model_acts_as_it_did() -> None:
    """init_from: the v0 agent (62 inputs) started on v1's 65-input observation acts exactly
    as it did on the first 62 entries (the new inputs' weights are 0, the old entries keep
    their statistics); a network of another shape is refused, naming the layer."""
    from merge_agents.rl import load_rl_policy
    from merge_env.observation import legacy_observation
    from merge_eval.training.envs import make_vec_env, wrap_normalize
    from merge_eval.training.models import build_model, warm_start

    src = "models/ppo-v0.zip"
    cfg = train_config_from_dict({"algo": "ppo", "n_timesteps": 1000, "n_envs": 1,
                                  "env": {"id": RIGHT_TURN_V1},
                                  "hyperparameters": {"net_arch": [128, 128],
                                                      "activation_fn": "tanh"}})
    venv = wrap_normalize(cfg, make_vec_env(cfg, 0), None)
    model = build_model(cfg, venv)
    vn = model.get_vec_normalize_env()
    info = warm_start(model, vn, src, "ppo")
    assert info["inputs"] == [62, 65] and len(info["widened"]) == 2
    old = load_rl_policy(src)
    env = make_env_fn(EnvSection(id=RIGHT_TURN_V1))()
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        vn.training = False
        a_new, _ = model.predict(vn.normalize_obs(obs[None, :]), deterministic=True)
        a_old, _ = old.predict(legacy_observation(obs, 62), deterministic=True)
        np.testing.assert_allclose(a_new[0], a_old, atol=1e-5)
        obs, *_ = env.step(a_old)
    env.close()
    small = train_config_from_dict({"algo": "ppo", "n_timesteps": 1000, "n_envs": 1,
                                    "hyperparameters": {"net_arch": [32, 32]}})
    other = build_model(small, wrap_normalize(small, make_vec_env(small, 0), None))
    with pytest.raises(ValueError, match="same net_arch needed"):
        warm_start(other, other.get_vec_normalize_env(), src, "ppo")
    # The new entries' statistics come from their fields' names in the observation layout.
    np.testing.assert_array_equal(vn.obs_rms.mean[62:], [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(vn.obs_rms.var[62:], [3000.0 ** 2, 0.1 ** 2, 0.2 ** 2])


def test_warm_start_names_new_entries_that_are_not_the_observation_tail() -> None:
    from merge_eval.training.models import _new_entry_priors

    mean, var = _new_entry_priors(64, 65, "m.zip")  # only mu_hat is new
    assert list(mean) == [1.0] and list(var) == [0.2 ** 2]
    with pytest.raises(ValueError, match=r"60 observation entries do not end where .* "
                                         r"tail fields .* begin \(entry 62\)"):
        _new_entry_priors(60, 65, "m.zip")
