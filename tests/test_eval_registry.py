"""merge_agents.registry.make_policy: every policy spec, and clear errors for bad ones."""

from __future__ import annotations

import numpy as np
import pytest

from merge_agents.registry import POLICY_NAMES, make_policy, policy_label
from merge_env.road_map import RoadMap


@pytest.mark.parametrize("name", ["rule", "idle", "random"])
def test_builtin_policies_follow_the_predict_contract(name: str) -> None:
    policy = make_policy(name, RoadMap(), seed=1)
    action, state = policy.predict(np.zeros(62, dtype=np.float32),
                                   episode_start=np.array([True]))
    assert action.shape == (2,) and np.all(np.isfinite(action)) and state is None


def test_random_policy_is_seeded() -> None:
    obs = np.zeros(62, dtype=np.float32)
    a = make_policy("random", RoadMap(), seed=5).predict(obs)[0]
    b = make_policy("random", RoadMap(), seed=5).predict(obs)[0]
    c = make_policy("random", RoadMap(), seed=6).predict(obs)[0]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_unknown_name_lists_the_allowed_ones() -> None:
    with pytest.raises(ValueError) as err:
        make_policy("nope", RoadMap())
    for name in POLICY_NAMES:
        assert name in str(err.value)
    assert "nope" in str(err.value)


def test_missing_model_path_is_named(tmp_path) -> None:
    missing = tmp_path / "models" / "ppo.zip"
    with pytest.raises(ValueError, match="ppo.zip"):
        make_policy(str(missing), RoadMap())


def test_labels() -> None:
    assert policy_label("mpc") == "mpc"
    assert policy_label("models/ppo-best.zip") == "ppo-best"


def test_mpc_config_spec_selects_the_config() -> None:
    plain = make_policy("mpc", RoadMap())
    symmetric = make_policy("mpc:paper-symmetric", RoadMap())
    assert plain.config != symmetric.config
    assert plain.config.braking_space == "directional"
    assert symmetric.config.braking_space == "symmetric"
    assert policy_label("mpc:paper-symmetric") == "mpc:paper-symmetric"


def test_mpc_config_spec_with_a_bad_name_is_named() -> None:
    with pytest.raises(ValueError, match="no-such-config"):
        make_policy("mpc:no-such-config", RoadMap())


def test_default_mpc_has_no_wall_clock_budget() -> None:
    # Reproducible evaluations: a slow solve on a loaded machine must not change the result.
    assert make_policy("mpc", RoadMap()).config.time_budget is None
