"""A collision is recorded with the assumption its target broke (merge_env.safety.attribution,
docs/safety-core.md): lane, mean speed, sensing, or none."""

from __future__ import annotations

import numpy as np
import pytest

from merge_env import geometry as geo
from merge_env.safety.attribution import ASSUMPTIONS, broken_assumption
from merge_env.traffic import N_TARGET_COLS, T_VMEAN, T_WX, T_X, T_Y

DT, LIMIT, RADIUS = 0.1, 15.0, 150.0


def _world(n: int = 50, x0: float = -100.0, speed: float = 12.0) -> tuple[np.ndarray, ...]:
    """An ego standing at C1 and one target driving road gamma's centre line at ``speed``."""
    ego = np.zeros((n, 6))
    ego[:, 5] = 0.5 * np.pi
    tg = np.zeros((n, 1, N_TARGET_COLS))
    tg[:, 0, T_X] = x0 + speed * DT * np.arange(n)
    tg[:, 0, T_Y] = geo.GAMMA_Y
    tg[:, 0, T_VMEAN] = tg[:, 0, T_WX] = speed
    return ego, tg


def _attribute(ego: np.ndarray, tg: np.ndarray) -> str:
    name, detail = broken_assumption(ego, tg, 0, dt=DT, speed_limit=LIMIT,
                                     sensing_radius=RADIUS)
    assert name in ASSUMPTIONS and detail
    return name


def test_a_target_that_kept_every_assumption_leaves_the_collision_to_the_policy() -> None:
    assert _attribute(*_world()) == "none"


def test_a_target_that_left_its_lane_broke_assumption_a() -> None:
    ego, tg = _world()
    tg[30:, 0, T_Y] = geo.GAMMA_Y - 1.6  # its centre beyond the lane's 1.5 m half-width
    assert _attribute(ego, tg) == "(a) lane"


def test_a_target_above_the_speed_limit_broke_assumption_a() -> None:
    ego, tg = _world(speed=16.0)
    assert _attribute(ego, tg) == "(a) speed"
    # The noise around a legal mean speed is inside the occupancy: not a broken assumption.
    ego, tg = _world(speed=LIMIT)
    tg[:, 0, T_WX] = LIMIT + 2.0
    assert _attribute(ego, tg) == "none"


@pytest.mark.parametrize(("x0", "expected"), [(-100.0, "(b) sensing"), (-160.0, "none"),
                                               (-149.0, "none")])
def test_a_target_first_seen_deep_inside_the_radius_broke_assumption_b(x0: float,
                                                                      expected: str) -> None:
    ego, tg = _world(x0=-200.0)
    # It appears at x0 at step 10 (before that it is far away, out of sight).
    tg[10:, 0, T_X] = x0 + 12.0 * DT * np.arange(tg.shape[0] - 10)
    assert _attribute(ego, tg) == expected


def test_the_episode_record_carries_the_broken_assumption_of_every_contact() -> None:
    from merge_env.registration import DEFAULT_ENV_ID
    from merge_eval.evaluation.runner import EpisodeRunner

    runner = EpisodeRunner("random", "random", env_id=DEFAULT_ENV_ID)
    record, _ = runner.run(91000)  # the random policy drives into a target
    runner.close()
    assert record["collision"]
    (contact,) = record["collision_assumptions"]
    assert contact["assumption"] == "none" and contact["target"] >= 0 and contact["detail"]
    quiet, _ = EpisodeRunner("idle", "random", env_id=DEFAULT_ENV_ID).run(0)
    assert not quiet["collision"] and quiet["collision_assumptions"] is None


def test_the_wet_road_can_start_the_ego_outside_the_verified_set() -> None:
    """random-wet (mu = 0.5) draws some start states from which neither fail-safe is verified:
    the guarantee's precondition fails at reset, so a collision there breaks no target's
    assumption (docs/mpc-design.md, "Measured on v2"). Dry random starts are verified."""
    import gymnasium as gym

    import merge_env  # noqa: F401
    from merge_env.registration import DEFAULT_ENV_ID
    from merge_env.safety.verifier import FailSafeVerifier, TargetSet

    def start_verified(scenario: str, seed: int) -> bool:
        env = gym.make(DEFAULT_ENV_ID, scenario=scenario)
        base = env.unwrapped
        ver = FailSafeVerifier.from_env_config(base.config, base.scenario.traffic)
        obs, info = env.reset(seed=seed)
        mu = float(base.scenario.mu or 1.0)
        v = ver.verify(base.ego_state, np.asarray(info["input"]), TargetSet.from_observation(obs),
                       mu)
        env.close()
        return v.stop_safe or v.clear_safe

    assert not start_verified("random-wet", 1320018)
    assert start_verified("random", 1320018) and start_verified("random-wet", 1320019)
