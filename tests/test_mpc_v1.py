"""The default MPC on RightTurn-v1 (issue 10, Deliver 3): its prediction model (the world's
Fiala tyres, or the configured one), its actuator terms, and the paper scenarios' outcomes in
closed loop through the shared evaluation path.

As in tests/test_mpc_closed_loop.py the real-time budget is raised: a loaded machine must not
turn a slow solve into a fallback (timing is merge_eval.bench.mpc's job).
"""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401  (registers the env ids)
from merge_agents.mpc import MPCPolicy, load_mpc_config
from merge_env import geometry as geo
from merge_env.dynamics import P_TYRE, TYRE_FIALA, TYRE_LINEAR, euler_step, v1_vehicle
from merge_env.registration import RIGHT_TURN_V1
from merge_eval.evaluation.episode import run_episode
from merge_eval.studies.paper_check import merge_metrics

TIMING_FREE = {"time_budget": 2.0}


@pytest.fixture
def policy() -> MPCPolicy:
    cfg = dataclasses.replace(load_mpc_config(), **TIMING_FREE)
    return MPCPolicy(None, cfg, vehicle=v1_vehicle())


def test_prediction_tyre_is_the_plant_by_default_and_configurable() -> None:
    veh = v1_vehicle()
    default = MPCPolicy(None, load_mpc_config(), vehicle=veh)
    assert default._p[P_TYRE] == TYRE_FIALA
    assert default.prediction_vehicle == veh
    linear = MPCPolicy(None, dataclasses.replace(load_mpc_config(), prediction_tyre="linear"),
                       vehicle=veh)
    assert linear._p[P_TYRE] == TYRE_LINEAR
    # Everything but the tyre is v1's car: bounds, brake balance, mu, actuator rates.
    assert dataclasses.replace(linear.prediction_vehicle, tyre_model="fiala") == veh
    np.testing.assert_array_equal(linear._u_high, [veh.force_max, veh.steer_max])


def test_saturating_prediction_refuses_load_transfer() -> None:
    veh = dataclasses.replace(v1_vehicle(), cg_height=0.5)
    with pytest.raises(ValueError, match="prediction_tyre.*cg_height"):
        MPCPolicy(None, load_mpc_config(), vehicle=veh)
    MPCPolicy(None, dataclasses.replace(load_mpc_config(), prediction_tyre="linear"),
              vehicle=veh)  # the linear prediction has no loads


def test_bad_prediction_tyre_is_named() -> None:
    with pytest.raises(ValueError, match=r"prediction_tyre must be one of \['plant', 'linear'"):
        load_mpc_config({"prediction_tyre": "pacejka"})


def test_plan_respects_v1_steering_range_and_rate(policy: MPCPolicy) -> None:
    """Steering within +-0.6 rad (the box), and the plan's block-to-block steering changes
    within the 0.6 rad/s actuator rate (the soft term: within 0.01 rad) on a problem that wants
    a fast steering change: in the turn with the wheels straight."""
    x0 = np.array([4.5, 0.0, -0.6, 2.0, 4.4, 0.9])
    prob = policy._problem(x0, [], 0.0, 0.0)
    z0 = policy._initial_guess()
    res = policy._solve(prob, z0)
    u = policy._to_physical(res.z)
    assert np.all(np.abs(u[:, 1]) <= 0.6 + 1e-12)
    steps = np.diff(np.concatenate([[0.0], u[:, 1]]))
    limits = 0.6 * np.array([0.1] + [0.2] * (len(u) - 1))
    assert np.all(np.abs(steps) <= limits + 0.01), (steps, limits)
    # Without the term the same problem asks for more than the actuator can do.
    free = MPCPolicy(None, dataclasses.replace(load_mpc_config(), w_steer_rate=0.0,
                                               **TIMING_FREE), vehicle=v1_vehicle())
    uf = free._to_physical(free._solve(free._problem(x0, [], 0.0, 0.0), z0).z)
    stepsf = np.diff(np.concatenate([[0.0], uf[:, 1]]))
    assert np.max(np.abs(stepsf) - limits) > 0.05


def test_rollout_predicts_with_v1_tyres(policy: MPCPolicy) -> None:
    """The prediction is the v1 plant's own Euler step (Fiala tyres, brake balance)."""
    from merge_agents.mpc.model import rollout

    x0 = np.array([9.3, 0.01, 0.0, 0.3, -15.5, 0.5 * math.pi])
    u = np.column_stack([np.linspace(-11000, 6000, 8), np.linspace(-0.5, 0.5, 8)])
    states = np.zeros((321, 6))
    rollout(x0, u, policy._p, 0.005, 320, 40, states)
    x, p = x0.copy(), v1_vehicle().as_array()
    for i in range(320):
        x = euler_step(x, u[i // 40], p, 0.005)
    np.testing.assert_array_equal(states[-1], x)


def _run(policy: MPCPolicy, scenario: str):
    env = gym.make(RIGHT_TURN_V1, scenario=scenario)
    rec, tr = run_episode(env, policy, seed=0, trace=True)
    base = env.unwrapped
    veh, traffic = base.config.vehicle, base.scenario.traffic
    mm = merge_metrics(tr, veh.half_length, veh.half_width, traffic.half_length,
                       traffic.half_width)
    env.close()
    return rec, tr, mm


@pytest.mark.parametrize("scenario, ahead", [("paper-1", 2), ("paper-2", 1)])
def test_paper_outcomes_on_v1(policy: MPCPolicy, scenario: str, ahead: int) -> None:
    """Issue 10's Must hold on v1: success, no collision, no input-bound violation, the same
    targets ahead as on v0, final speed within 0.5 m/s of 15 m/s, |a_c| <= 3 m/s^2 + 10 % in
    the turn, and in paper-2 the bumper gap >= 2 m and the second target's DRAC <= 6 m/s^2.
    The nuPlan-style score is above 0.85 (measured 0.862 and 0.874); the episodes are not
    `comfortable` (docs/mpc-design.md, "RightTurn-v1": the merge needs more than 2.4 m/s^2)."""
    rec, tr, mm = _run(policy, scenario)
    assert rec["success"] and not rec["collision"]
    assert rec["targets_ahead_at_merge"] == ahead
    assert rec["input_bound_violations"] == 0
    assert abs(rec["final_speed_mps"] - 15.0) <= 0.5
    ego = np.asarray(tr.ego)
    region = np.array([geo.region_of(e[3], e[4]) for e in ego])
    lat = np.abs(np.asarray(tr.lateral_accel))
    assert lat[region == geo.REGION_TURN].max() <= 3.0 * 1.1
    assert rec["score"] > 0.85
    if scenario == "paper-2":
        assert min(mm.min_gap_m) >= 2.0
        assert mm.max_drac[1] <= 6.0


@pytest.mark.slow
def test_random_traffic_100_seeds_on_v1(policy: MPCPolicy) -> None:
    """Issue 10's Must hold on v1: random traffic, 100 seeds, no collision, >= 95 % success
    (measured 100 of 100)."""
    env = gym.make(RIGHT_TURN_V1, scenario="random")
    records = [run_episode(env, policy, seed=seed)[0] for seed in range(100)]
    env.close()
    assert sum(r["collision"] for r in records) == 0
    assert sum(r["success"] for r in records) >= 95


# --------------------------------------------------------------------------- v1's observation

def _v1_observation(scenario: str, sensors: dict | None = None) -> np.ndarray:
    env = gym.make(RIGHT_TURN_V1, scenario=scenario,
                   env_config={"sensors": sensors} if sensors else None)
    obs, _ = env.reset(seed=0)
    env.close()
    return obs


def test_prediction_uses_mu_hat_for_tyres_braking_space_and_v_cap(policy: MPCPolicy) -> None:
    """On the wet road (mu = 0.5, observed as mu_hat) the prediction's tyres have mu 0.5, the
    braking space brakes at mu_hat g, and v_cap's alpha and approach preview are at most
    friction_share mu_hat g (0.5 * 0.5 * 9.81 = 2.45 m/s^2 < 3)."""
    from merge_agents.mpc.params import CostParams
    from merge_env.dynamics import P_MU, G

    policy.act(_v1_observation("random-wet"), None)
    prob = policy.last_solve.problem
    share = policy.config.friction_share * 0.5 * G
    assert prob.params[P_MU] == 0.5 and policy._p[P_MU] == 1.0  # the car's own is untouched
    cp = CostParams(*prob.cost_params[0].tolist())  # the record the kernels read, named
    assert cp.ego_max_decel == pytest.approx(0.5 * G)
    assert cp.comfort_accel == pytest.approx(share) and share < 3.0
    assert cp.approach_decel == pytest.approx(share)
    assert cp.entry_v_cap == pytest.approx(geo.entry_v_cap(share, 15.0))
    assert cp.exit_v_cap == pytest.approx(geo.v_cap(
        geo.arc_curvature(geo.HALF_PI), geo.REGION_TURN, share, 15.0))
    assert cp.entry_v_cap < policy.cost_params.entry_v_cap
    # A biased estimate is what the MPC believes: mu_hat = 0.5 * 1.2.
    policy.act(_v1_observation("random-wet", {"mu_bias": 0.2}), None)
    assert policy.last_solve.problem.params[P_MU] == pytest.approx(0.6)
    # On the dry road mu_hat = 1 is the car's own mu: the constructor's parameters, unchanged.
    policy.act(_v1_observation("paper-1"), None)
    np.testing.assert_array_equal(policy.last_solve.problem.params, policy._p)
    assert policy.last_solve.problem.cost_params[0] == policy.cost_params.record()[0]


def test_rate_terms_start_from_the_applied_actuator_state(policy: MPCPolicy) -> None:
    """With v1's observation the effort and rate terms start from the actuators' applied state
    (what they hold after the rate limits), not from the policy's remembered command."""
    from merge_agents.mpc.policy import _Slot
    from merge_env.observation import ObservationLayout

    layout = ObservationLayout(6, 1)
    obs = _v1_observation("paper-1")
    obs[layout.index("actuator.force")] = -3000.0
    obs[layout.index("actuator.steer")] = 0.2
    slot = _Slot(prev_delta=-0.4, prev_force=5000.0)  # the last command, not yet reached
    policy.act(obs, slot)
    prob = policy.last_solve.problem
    assert (prob.prev_force, prob.prev_delta) == (-3000.0, pytest.approx(0.2))
    # v0's observation has no actuator state: the remembered command stays the reference.
    slot = _Slot(prev_delta=-0.4, prev_force=5000.0)
    policy.act(obs[:layout.base_size], slot)
    prob = policy.last_solve.problem
    assert (prob.prev_force, prob.prev_delta) == (5000.0, -0.4)
