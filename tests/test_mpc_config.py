"""MPC configuration: the paper file loads, bad values name the field and the range."""

from __future__ import annotations

import pytest

from merge_agents.mpc import MPCConfig, load_mpc_config


def test_paper_config_has_the_paper_horizon() -> None:
    cfg = load_mpc_config()
    assert (cfg.dt, cfg.n_steps, cfg.n_blocks, cfg.n_samples) == (0.005, 320, 8, 16)
    assert cfg.block_length == 40 and cfg.sample_every == 20 and cfg.steps_per_period == 20
    assert cfg.reaction_time == 0.7 and cfg.lateral_braking_space == 0.5


def test_unknown_key_is_named() -> None:
    with pytest.raises(ValueError, match=r"w_sped.*unknown key"):
        load_mpc_config({"w_sped": 1.0})


@pytest.mark.parametrize("field, value, pattern", [
    ("barrier_d", 0.0, r"barrier_d must be a finite number in \(0.0"),
    ("w_dist", -1.0, r"w_dist must be a finite number in \[0.0"),
    ("n_blocks", 7, "n_blocks must divide n_steps=320"),
    ("max_failures", 0, r"max_failures must be an integer in \[1, 1000\]"),
    ("steer_cost", "delta", "steer_cost must be one of"),
    ("solver", "fmincon", r"solver must be one of \['newton', 'bfgs'"),
    ("newton", {"gtol": 0.0}, r"mpc.newton.gtol must be a finite number in \(0.0, 1.0\]"),
    ("newton", {"max_iterations": 0},
     r"mpc.newton.max_iterations must be an integer in \[1, 10000\]"),
    ("newton", {"max_failed_steps": 0},
     r"mpc.newton.max_failed_steps must be an integer in \[1, 10000\]"),
    ("bfgs", {"ftol": 2.0}, r"mpc.bfgs.ftol must be a finite number in \(0.0, 1.0\]"),
    ("newton", {"gtl": 1e-3}, r"mpc.newton.gtl.*unknown key"),
    ("braking_space", "rss", "braking_space must be one of"),
    ("braking_switch_width", 0.0, r"braking_switch_width must be a finite number in \(0.0"),
    ("w_overspeed", -1.0, r"w_overspeed must be a finite number in \[0.0"),
    ("brake_force", 100.0, r"brake_force must be a finite number in \[-14000.0, 0.0\]"),
])
def test_bad_values_name_field_and_range(field: str, value: object, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        load_mpc_config({field: value})


def test_wrong_type_is_named() -> None:
    with pytest.raises(ValueError, match="mpc.n_steps: must be an integer"):
        load_mpc_config({"n_steps": "320"})


def test_missing_file() -> None:
    with pytest.raises(ValueError, match="not found"):
        load_mpc_config("/nonexistent/mpc.yaml")


def test_paper_config_selects_newton_and_keeps_bfgs_settings() -> None:
    cfg = load_mpc_config()
    assert cfg.solver == "newton"
    newton = cfg.newton
    assert (newton.max_iterations, newton.gtol, newton.max_failed_steps) == (40, 1e-4, 10)
    assert (cfg.bfgs.max_iterations, cfg.bfgs.ftol, cfg.bfgs.gtol) == (40, 1e-7, 1e-6)


def test_object_passes_through() -> None:
    cfg = MPCConfig(w_speed=2.0)
    assert load_mpc_config(cfg) is cfg


def test_dataclass_defaults_are_paper_yaml() -> None:
    import dataclasses

    from merge_agents.mpc.config import MPCConfig, load_mpc_config

    default, paper = MPCConfig(), load_mpc_config()
    differ = {f.name: (getattr(default, f.name), getattr(paper, f.name))
              for f in dataclasses.fields(MPCConfig)
              if getattr(default, f.name) != getattr(paper, f.name)}
    assert not differ, differ
