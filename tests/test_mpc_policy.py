"""MPCPolicy's contract: observation + static map only, SB3 evaluate_policy, failure handling."""

from __future__ import annotations

import ast
import math
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401  (registers merge_env/RightTurn-v0)
from merge_agents.mpc import MPCPolicy, load_mpc_config
from merge_agents.mpc.solver import SolveResult
from merge_env import geometry as geo
from merge_env.observation import N_EGO, N_ROUTE, N_TARGET, observation_size
from merge_env.road_map import RoadMap

MPC_DIR = Path(__file__).resolve().parent.parent / "agents" / "mpc"


def _config(**changes: object):
    import dataclasses

    return dataclasses.replace(load_mpc_config(), **changes)


@pytest.fixture
def policy() -> MPCPolicy:
    return MPCPolicy(RoadMap(), _config(time_budget=1.0))


def _hand_made_obs(x: float, y: float, v: float, theta: float,
                   targets: list[tuple[float, float, float]]) -> np.ndarray:
    """An observation built from the documented layout alone, without any env."""
    obs = np.zeros(observation_size(6), dtype=np.float32)
    obs[:N_EGO] = [v, 0.0, 0.0, x, y, theta]
    offset, _, heading, kappa, s, region = geo.route_features(x, y)
    obs[N_EGO:N_EGO + N_ROUTE] = [offset, theta - heading, kappa, 0.0, region, -s,
                                  geo.ARC_LENGTH - s, RoadMap().s_goal - s]
    for k, (tx, ty, tv) in enumerate(targets):
        base = N_EGO + N_ROUTE + N_TARGET * k
        obs[base:base + N_TARGET] = [1.0, tx - x, ty - y, tx, ty, tv, 0.0, 0.0]
    return obs


def test_hand_made_observation_is_the_envs() -> None:
    """The layout the tests build by hand is the env's (goal distance included: s_goal - s)."""
    from merge_env.registration import RIGHT_TURN_V0

    env = gym.make(RIGHT_TURN_V0, scenario="paper-1-empty")
    obs, _ = env.reset(seed=0)
    e = env.unwrapped.ego_state
    env.close()
    hand = _hand_made_obs(e[3], e[4], e[0], e[5], [])
    np.testing.assert_allclose(hand[N_EGO:N_EGO + N_ROUTE], obs[N_EGO:N_EGO + N_ROUTE],
                               rtol=0, atol=1e-5)


def test_acts_from_an_observation_array_and_the_map_alone(policy: MPCPolicy) -> None:
    obs = _hand_made_obs(0.3, -15.5, 9.3, 0.5 * math.pi, [(-20.0, 7.0, 15.0)])
    action, state = policy.predict(obs, episode_start=np.ones(1, dtype=bool))
    assert state is None and action.shape == (2,) and np.all(np.isfinite(action))
    assert np.all(np.abs(action) <= 1.0)
    ls = policy.last_solve
    assert ls.predicted_trajectory.shape == (17, 6)
    assert ls.plan.shape == (8, 2)
    assert set(ls.cost_terms) == {"effort", "following", "performance", "collision"}
    assert ls.iterations >= 1 and ls.solve_time_s > 0 and not ls.fallback
    # The plan starts at the observed state.
    np.testing.assert_allclose(ls.predicted_trajectory[0], [9.3, 0, 0, 0.3, -15.5, 0.5 * math.pi],
                               atol=1e-6)


def test_env_observation_gives_the_same_action_as_a_copy(policy: MPCPolicy) -> None:
    """Fed an env's observation or a detached copy of it, the policy acts the same: it has
    nothing but the array to go on."""
    env = gym.make("merge_env/RightTurn-v0", scenario="paper-1")
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([0.2, 0.0], dtype=np.float32))
    a1, _ = policy.predict(obs, episode_start=np.ones(1, dtype=bool))
    a2, _ = policy.predict(np.array(obs.tolist(), dtype=np.float32),
                           episode_start=np.ones(1, dtype=bool))
    np.testing.assert_array_equal(a1, a2)
    assert not any(isinstance(v, gym.Env) for v in vars(policy).values())


def test_mpc_package_never_imports_the_simulator() -> None:
    """Only the pure modules (dynamics, geometry, safety, traffic prediction, observation
    decoding, road map, config and its files, validators, Ctrl-C checks, and the shared safety
    components of docs/model.md §9: the fail-safe verifier, occupancy, speed profiles and the
    target tracker) may be used: never merge_env.env or its internals."""
    allowed = {"merge_env", "merge_env.dynamics", "merge_env.geometry", "merge_env.safety",
               "merge_env.safety.choice", "merge_env.safety.route",
               "merge_env.safety.occupancy", "merge_env.safety.verifier",
               "merge_env.speed_profile",
               "merge_env.perception",
               "merge_env.traffic", "merge_env.observation", "merge_env.road_map",
               "merge_env.config", "merge_env.numba_cache", "merge_env.validation",
               "merge_env.interrupt", "merge_env.resources", "merge_env.registration"}
    for path in MPC_DIR.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
                names = [n for n in names if n.startswith("merge_env")]
                bad = [n for n in names[:1] if n not in allowed]
                assert not bad, f"{path.name} imports {bad}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("merge_env"):
                        assert a.name in allowed, f"{path.name} imports {a.name}"
        assert "traffic_step" not in path.read_text()  # the targets' future noise


def test_sb3_evaluate_policy_runs_it() -> None:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    vec = make_vec_env("merge_env/RightTurn-v0", n_envs=1, seed=0,
                       env_kwargs={"scenario": "paper-1-empty"})
    pol = MPCPolicy(RoadMap(), _config(time_budget=1.0))
    mean, std = evaluate_policy(pol, vec, n_eval_episodes=1, deterministic=True)
    assert math.isfinite(mean) and mean > 0  # the success bonus dominates the return
    vec.close()


# ---------------------------------------------------------------- failure handling


def _obs_stream() -> list[np.ndarray]:
    return [_hand_made_obs(0.0, -15.5 + 0.93 * k, 9.3, 0.5 * math.pi, [(-40.0 + 1.5 * k, 7.0,
                                                                         15.0)])
            for k in range(8)]


def _faulty(kind: str, real):
    def solve(args, z0):
        if kind == "raise":
            raise RuntimeError("injected")
        if kind == "sleep":  # past the 0.25 s budget, which a real solve never nears even on a
            time.sleep(0.3)  # loaded machine (measured max 40 ms): the test does not race it
            return real(args, z0)
        r = real(args, z0)
        z = r.z.copy()
        if kind == "nan":
            z[3] = np.nan
            return SolveResult(z=z, cost=math.nan, iterations=r.iterations,
                               evaluations=r.evaluations, status="nan", success=True)
        if kind == "bounds":
            z[0] = 1.7
            return SolveResult(z=z, cost=r.cost, iterations=r.iterations,
                               evaluations=r.evaluations, status="oob", success=True)
        raise AssertionError(kind)
    return solve


@pytest.mark.parametrize("kind, reason", [
    ("raise", "solver error"), ("nan", "non-finite"), ("bounds", "out of bounds"),
    ("sleep", "time budget overrun"),
])
def test_fault_falls_back_to_previous_plan_then_brakes(kind: str, reason: str,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = _config(time_budget=0.25, max_failures=3) if kind == "sleep" else _config(
        time_budget=1.0, max_failures=3)
    pol = MPCPolicy(RoadMap(), cfg)
    stream = _obs_stream()
    first, _ = pol.predict(stream[0], episode_start=np.ones(1, dtype=bool))
    assert not pol.last_solve.fallback
    plan = pol.last_solve.plan.copy()
    monkeypatch.setattr(pol._solver, "solve", _faulty(kind, pol._solver.solve))
    actions = []
    for obs in stream[1:5]:
        a, _ = pol.predict(obs)
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        assert pol.last_solve.fallback and reason in pol.last_solve.fallback_reason
        actions.append((a, pol.last_solve.status))
    # Failures 1 and 2: the previous plan, 0.1 s and 0.2 s on (block 0's second half, block 1).
    u_expected = [plan[0], plan[1]]
    for (a, status), u in zip(actions[:2], u_expected, strict=True):
        assert status == "fallback: previous plan"
        np.testing.assert_allclose(a, pol._normalise(u), rtol=0, atol=1e-6)  # float32 action
    # Failure 3 onwards: brake, steering held.
    for a, status in actions[2:]:
        assert status == "fallback: braking"
        assert pol._to_physical(a)[0, 0] == pytest.approx(cfg.brake_force)
    # Recovery: a good solve clears the failure count.
    monkeypatch.undo()
    pol.predict(stream[5])
    assert not pol.last_solve.fallback


def test_failure_without_any_plan_brakes(monkeypatch: pytest.MonkeyPatch) -> None:
    pol = MPCPolicy(RoadMap(), _config(time_budget=1.0))
    monkeypatch.setattr(pol._solver, "solve", _faulty("raise", pol._solver.solve))
    a, _ = pol.predict(_obs_stream()[0], episode_start=np.ones(1, dtype=bool))
    assert pol.last_solve.status == "fallback: braking"
    assert np.all(np.isfinite(a))
    assert pol._to_physical(a)[0, 0] == pytest.approx(pol.config.brake_force)
    assert np.all(np.isfinite(pol.last_solve.predicted_trajectory))


def test_shift_of_a_plan(policy: MPCPolicy) -> None:
    z = np.arange(16, dtype=float) / 16.0
    shifted = policy._shift(z, 20).reshape(8, 2)
    blocks = z.reshape(8, 2)
    # Half a block later each new block straddles two old ones; the last holds the final one.
    np.testing.assert_allclose(shifted[:7], 0.5 * (blocks[:7] + blocks[1:]))
    np.testing.assert_allclose(shifted[7], blocks[7])
    np.testing.assert_allclose(policy._shift(z, 0), z)


def _with_iterations(solver: str, n: int):
    import dataclasses

    cfg = _config(solver=solver)
    return dataclasses.replace(cfg, newton=dataclasses.replace(cfg.newton, max_iterations=n),
                               bfgs=dataclasses.replace(cfg.bfgs, max_iterations=n))


@pytest.mark.parametrize("solver", ["newton", "bfgs", "scipy-lbfgsb", "scipy-slsqp"])
def test_every_configured_solver_solves_the_same_problem(solver: str) -> None:
    # The comparison of docs/mpc-solver.md runs all four; each must reach a feasible plan of
    # similar cost from the same cold start (a broken back end would show as a fallback or a
    # far worse cost).
    obs = _hand_made_obs(0.3, -15.5, 9.3, 0.5 * math.pi, [(-20.0, 7.0, 15.0)])
    ref = MPCPolicy(RoadMap(), _with_iterations("newton", 200))
    ref.predict(obs, episode_start=np.ones(1, dtype=bool))
    pol = MPCPolicy(RoadMap(), _with_iterations(solver, 200))
    action, _ = pol.predict(obs, episode_start=np.ones(1, dtype=bool))
    assert np.all(np.abs(action) <= 1.0) and not pol.last_solve.fallback
    assert pol.last_solve.solver == solver
    assert pol.last_solve.cost <= 1.05 * ref.last_solve.cost + 1e-6


def test_last_solve_reports_convergence_and_the_log_collects_every_call(
        policy: MPCPolicy) -> None:
    """Each solve records status, iterations, time and whether the tolerance was met; with
    ``solve_log`` set, every call's record is kept, with the problem to replay it."""
    policy.solve_log = []
    try:
        stream = _obs_stream()
        policy.predict(stream[0], episode_start=np.ones(1, dtype=bool))
        for obs in stream[1:4]:
            policy.predict(obs)
        log = policy.solve_log
    finally:
        policy.solve_log = None
    assert len(log) == 4 and log[-1] is policy.last_solve
    gtol = policy.config.newton.gtol
    for rec in log:
        assert rec.solver == "newton" and not rec.fallback
        assert rec.iterations >= 0 and rec.evaluations >= 1 and rec.solve_time_s > 0
        assert rec.converged == rec.status.startswith("converged")
        if rec.converged:
            assert rec.projected_gradient <= gtol
        assert rec.problem is not None and rec.warm_start.shape == (16,)
    # Warm-started from the shifted plan: later solves need few iterations.
    assert all(r.converged for r in log) and log[-1].iterations <= 15
    # Replaying a recorded problem from its warm start reproduces the solve.
    rec = log[-1]
    again = policy._solver.solve(rec.problem.copy(), rec.warm_start)
    np.testing.assert_allclose(again.z[:2], policy._normalise(rec.plan[0]), atol=1e-12)
