"""The MPC's decision layer (agents/mpc/decision.py, docs/mpc-design.md "Decision layer"):
gap enumeration and ranking on constructed scenes, hysteresis, the lock at commitment, the
fail-safe substituted for a first action that fails the verifier, and mpc:paper."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401  (registers the envs)
from merge_agents.mpc.config import MPCConfig, load_mpc_config
from merge_agents.mpc.decision import DecisionConfig, GapDecision
from merge_agents.mpc.solver import SolveResult
from merge_agents.registry import make_policy
from merge_env.config import load_scenario
from merge_env.road_map import RoadMap
from merge_env.safety.verifier import TargetSet

START = (-15.5, 9.3)  # paper scenes: route coordinate [m] and speed [m/s] of the ego


def _scene(xs: list[float], speeds: list[float] | None = None, var: float = 0.0):
    n = len(xs)
    v = speeds or [15.0] * n
    means = np.array([[x, 7.0, s, 0.0] for x, s in zip(xs, v, strict=True)]).reshape(-1, 4)
    covs = np.repeat(np.diag([var, var, 0.0, 0.0])[None], n, axis=0).reshape(-1, 4, 4)
    return np.arange(n), means, covs, np.zeros(n)


def _rank(dec: GapDecision, xs: list[float], committed: bool = False):
    ids, means, covs, heads = _scene(xs)
    return dec.rank(*START, dec.lane_targets(ids, means, covs, heads), committed)


def test_gaps_enumerated_in_arrival_order_and_passed_targets_left_out():
    dec = GapDecision()
    ids, means, covs, heads = _scene([-56.0, 30.0, -43.0])  # listed out of order; one passed
    lane = dec.lane_targets(ids, means, covs, heads)
    assert [t[0] for t in lane] == [2, 0]  # x = -43 reaches the zone first; x = 30 is past
    ranks = dec.rank(*START, lane, False)
    assert [(r.index, r.leader, r.follower) for r in ranks] == [
        (0, None, 2), (1, 2, 0), (2, 0, None)]


def test_paper_scenes_ranked_as_the_paper_decides():
    dec = GapDecision()
    p1 = _rank(dec, [-43.0, -56.0])
    assert [r.reachable for r in p1] == [False, False, True]  # 13 m apart: yield to both
    wide = _rank(dec, [-43.0, -120.0])
    assert wide[1].reachable and not wide[0].reachable  # a 77 m gap: merge between
    assert wide[2].slack_m == np.inf


def test_ranking_is_monotone_in_the_gap():
    dec = GapDecision()
    slacks = [_rank(dec, [-43.0, -x])[1].slack_m for x in (45, 56, 60, 78, 90, 120)]
    assert all(b > a for a, b in zip(slacks, slacks[1:], strict=False))


def test_a_faster_follower_closes_the_gap():
    dec = GapDecision()
    ids, means, covs, heads = _scene([-43.0, -120.0], [15.0, 15.0])
    slow = dec.rank(*START, dec.lane_targets(ids, means, covs, heads), False)[1].slack_m
    ids, means, covs, heads = _scene([-43.0, -120.0], [15.0, 20.0])
    fast = dec.rank(*START, dec.lane_targets(ids, means, covs, heads), False)[1].slack_m
    assert fast < slow


def test_tracking_uncertainty_shrinks_the_slack():
    dec = GapDecision()
    ids, means, covs, heads = _scene([-43.0, -120.0])
    sure = dec.rank(*START, dec.lane_targets(ids, means, covs, heads), False)[1].slack_m
    ids, means, covs, heads = _scene([-43.0, -120.0], var=4.0)
    unsure = dec.rank(*START, dec.lane_targets(ids, means, covs, heads), False)[1].slack_m
    assert unsure < sure


def _slack_x(dec: GapDecision, target: float) -> float:
    """The follower position whose gap-1 slack is ``target`` (bisection on the monotone
    ranking)."""
    lo, hi = -300.0, -45.0  # slack decreases as x rises (the follower comes closer)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rank(dec, [-43.0, mid])[1].slack_m > target else (lo, mid)
    return 0.5 * (lo + hi)


def test_hysteresis_keeps_the_later_gap_until_the_earlier_one_is_clearly_reachable():
    cfg = DecisionConfig(keep_margin=1.0, switch_margin=2.0)
    dec = GapDecision(cfg)
    ids, means, covs, heads = _scene([-43.0, -56.0])
    first = dec.update(*START, ids, means, covs, heads, committed=False)
    assert first.gap.index == 2 and first.yield_all  # yield to both
    # Gap 1 now reachable, but only by 1 m (< switch_margin): keep yielding.
    _, means, covs, heads = _scene([-43.0, _slack_x(dec, 1.0)])
    kept = dec.update(*START, ids, means, covs, heads, committed=False)
    assert kept.gap.index == 2 and not kept.switched
    # By 3 m (>= switch_margin): switch to the earlier gap.
    _, means, covs, heads = _scene([-43.0, _slack_x(dec, 3.0)])
    moved = dec.update(*START, ids, means, covs, heads, committed=False)
    assert moved.gap.index == 1 and moved.gap.follower == 1 and moved.switched
    assert not moved.yield_all
    # Slack down to -0.5 m (>= -keep_margin): kept; to -2 m: dropped for the later gap.
    _, means, covs, heads = _scene([-43.0, _slack_x(dec, -0.5)])
    assert dec.update(*START, ids, means, covs, heads, committed=False).gap.index == 1
    _, means, covs, heads = _scene([-43.0, _slack_x(dec, -2.0)])
    assert dec.update(*START, ids, means, covs, heads, committed=False).gap.index == 2


def test_choice_locked_at_commitment():
    dec = GapDecision()
    ids, means, covs, heads = _scene([-43.0, _slack_x(dec, 3.0)])
    assert dec.update(*START, ids, means, covs, heads, committed=False).gap.index == 1
    # The follower turns out much closer (slack -20 m): committed, the choice stays.
    _, means, covs, heads = _scene([-43.0, _slack_x(dec, -20.0)])
    locked = dec.update(*START, ids, means, covs, heads, committed=True)
    assert locked.gap.index == 1 and locked.locked
    # Uncommitted, the same scene drops the gap.
    dec2 = GapDecision()
    dec2.update(*START, ids, *_scene([-43.0, _slack_x(dec2, 3.0)])[1:], committed=False)
    assert dec2.update(*START, ids, means, covs, heads, committed=False).gap.index == 2


def test_decision_config_errors_name_the_field():
    with pytest.raises(ValueError, match="decision.k_sigma"):
        DecisionConfig(k_sigma=-1.0)
    with pytest.raises(ValueError, match="decision_switch_margin"):
        MPCConfig(decision_switch_margin=-1.0)
    with pytest.raises(ValueError, match="decision"):
        MPCConfig(decision="yes")


def _env_and_policy(scenario, spec="mpc:safe"):
    env = gym.make("merge_env/RightTurn-v2", scenario=scenario)
    base = env.unwrapped
    pol = make_policy(spec, RoadMap.from_env_config(base.config), vehicle=base.config.vehicle,
                      env_config=base.config, traffic=base.scenario.traffic)
    return env, base, pol


def test_failsafe_substituted_when_the_first_action_fails_the_check():
    # The ego 3 m before the turn at 7 m/s, a target crossing just ahead: full drive would
    # take it past the point from which stop is feasible, into the target's occupancy.
    sc = load_scenario("paper-1")
    sc = dataclasses.replace(sc, ego=dataclasses.replace(sc.ego, y=-3.0, v_l=7.0),
                             targets=(dataclasses.replace(sc.targets[0], x=-12.0),))
    env, base, pol = _env_and_policy(sc)
    obs, info = env.reset(seed=0)
    full = np.tile([1.0, 0.0], pol.config.n_blocks)
    pol._solve = lambda args, z0: SolveResult(  # noqa: SLF001 - the solver's result, forced
        z=full.copy(), cost=0.0, iterations=1, success=True, status="forced",
        converged=True, evaluations=1, projected_gradient=0.0)
    # No gentler verified action (tested below): the fail-safe runs.
    pol._substitute = lambda *args: None  # noqa: SLF001
    action, _ = pol.predict(obs, episode_start=np.ones(1, dtype=bool))
    ls = pol.last_solve
    assert ls.failsafe and "fails the check" in ls.failsafe_reason
    assert not ls.committed
    ego = base.ego_state
    expected = pol.verifier.verify(ego, np.asarray(info["input"]),
                                   TargetSet.from_observation(obs), 1.0).stop_action
    np.testing.assert_allclose(action, expected, atol=0.05)
    assert action[0] < 0.0  # it brakes


def test_failsafe_when_the_solve_fails():
    env, base, pol = _env_and_policy("paper-1")
    obs, _ = env.reset(seed=0)

    def broken(args, z0):
        raise FloatingPointError("forced")

    pol._solve = broken  # noqa: SLF001
    action, _ = pol.predict(obs, episode_start=np.ones(1, dtype=bool))
    ls = pol.last_solve
    # No plan: a gentler verified action (the comfortable brake here) or the fail-safe.
    assert "solver error" in ls.failsafe_reason
    assert ls.failsafe or ls.substitute == "comfortable brake"
    assert ls.status in ("failsafe", "substitute: comfortable brake") and action[0] < 0.0


def test_decision_fields_in_the_solve_log_and_the_record():
    from merge_eval.evaluation.episode import run_episode

    env, _, pol = _env_and_policy("paper-1")
    pol.solve_log = []
    record, trace = run_episode(env, pol, seed=0, trace=True)
    log = pol.solve_log
    # The trace carries the decision of every step: gap, committed, what was applied and why.
    assert len(trace.decision) == len(log)
    for d, r in zip(trace.decision, log, strict=True):
        assert d["gap"] == r.gap and d["committed"] == r.committed
        assert d["applied"] == ("failsafe: " + str(r.failsafe_mode) if r.failsafe else
                                "substitute: " + r.substitute if r.substitute else "plan")
        assert (r.failsafe_mode in ("stop", "clear")) == r.failsafe
        assert (d["why"] is None) == (not (r.failsafe or r.substitute))
    assert all(r.gap_ranking is not None and r.gap is not None for r in log[1:])
    assert record["failsafe_steps"] == sum(r.failsafe for r in log)
    assert record["comfort_feasible"] is True  # yields to both: a comfortable run exists
    assert not record["collision"] and record["targets_ahead_at_merge"] == 2
    # Yielding to every target: held at the stop line, the paper's symmetric region, so
    # eta > 1 throughout (SPEC §9, the paper's Fig. 7b).
    assert any(r.holding for r in log) and record["min_eta"] > 1.0
    assert log[-1].committed


def test_late_sensed_target_after_commitment_stops_if_stop_is_verified():
    # A target close to the crossing that *clear* would meet, seen from far enough back to stop.
    sc = load_scenario("paper-1")
    sc = dataclasses.replace(sc, targets=(dataclasses.replace(sc.targets[0], x=-25.0),))
    env, base, pol = _env_and_policy(sc)
    obs, info = env.reset(seed=0)
    pol.predict(obs, episode_start=np.ones(1, dtype=bool))
    slot = pol._slots[0]  # noqa: SLF001 - the episode's memory, set as after a commitment
    slot.committed = True
    # The fail-safe of a committed ego whose clear fails (the target's occupancy) while stop is
    # verified must be the stop, and it un-commits.
    ego = base.ego_state
    tset = TargetSet.from_observation(obs)
    v = pol.verifier.verify(ego, np.asarray(info["input"]), tset, 1.0)
    assert v.stop_safe and not v.clear_safe
    action, mode = pol._failsafe_action(ego, np.asarray(info["input"]), tset, 1.0, slot)  # noqa: SLF001
    assert mode == "stop"
    np.testing.assert_allclose(action, v.stop_action)
    assert not slot.committed


def test_plain_mpc_is_the_safe_design_and_mpc_paper_the_plain_nmpc():
    from merge_agents.registry import mpc_config_name

    paper, safe = load_mpc_config("paper"), load_mpc_config(mpc_config_name("mpc"))
    assert mpc_config_name("mpc") == "safe" and mpc_config_name("mpc:paper") == "paper"
    assert not paper.decision and not paper.tracker and paper == load_mpc_config(None)
    # The same controller inside the decision: the same cost, barrier, horizon, prediction and
    # solver; only the layer's switches and the comfort terms' weights and bounds differ.
    differ = {f.name for f in dataclasses.fields(paper)
              if getattr(paper, f.name) != getattr(safe, f.name)}
    assert differ == {"decision", "tracker", "w_lon_jerk", "lon_jerk_max", "w_lon_accel",
                      "lon_accel_min", "lon_accel_max", "hold_decel", "stop_line_margin"}
    env, _, pol = _env_and_policy("paper-1", "mpc:paper")
    obs, _ = env.reset(seed=0)
    pol.predict(obs, episode_start=np.ones(1, dtype=bool))
    assert pol.last_solve.gap is None and not pol.last_solve.failsafe


def test_a_gentler_verified_action_replaces_the_fail_safe_where_one_exists():
    # Far from the intersection every brake leaves stop verified: a plan that fails is replaced
    # by the previous plan's action, or without one by the comfortable brake, each verified.
    env, base, pol = _env_and_policy("paper-1")
    obs, info = env.reset(seed=0)
    slot = pol.new_slot()
    ego, applied = base.ego_state, np.asarray(info["input"])
    tset = TargetSet.from_observation(obs)
    name, action = pol._substitute(ego, applied, tset, 1.0, slot)  # noqa: SLF001
    assert name == "comfortable brake"
    force = pol._to_physical(action)[0, 0]  # noqa: SLF001
    assert force == pytest.approx(0.5 * pol.vehicle.mass * pol.config.lon_accel_min, rel=1e-6)
    assert pol.verifier.check_action(ego, applied, action, tset, 1.0).safe
    slot.plan = np.tile(pol._normalise(np.array([-500.0, 0.0])), pol.config.n_blocks)  # noqa: SLF001
    name, action = pol._substitute(ego, applied, tset, 1.0, slot)  # noqa: SLF001
    assert name == "previous plan"
    np.testing.assert_allclose(pol._to_physical(action)[0], [-500.0, 0.0], atol=1e-6)  # noqa: SLF001


def test_a_yielding_ego_at_the_stop_line_gets_no_drive():
    _, _, pol = _env_and_policy("paper-1")
    drive = pol._normalise(np.array([2000.0, 0.1]))  # noqa: SLF001
    held = pol._to_physical(pol._held(drive, 0.0))[0]  # noqa: SLF001
    assert held[0] <= 0.0 and held[1] == pytest.approx(0.1)
    moving = pol._to_physical(pol._held(drive, 5.0))[0]  # noqa: SLF001
    assert moving[0] == pytest.approx(-0.5 * pol.vehicle.mass * pol.config.hold_decel)
