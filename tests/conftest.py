"""Shared helpers for the environment test suite.

Helpers are exposed as fixtures (``lane_keeping_action``, ``assert_identical``, ``make_env``) so
that the test modules need not import this file.
"""

from __future__ import annotations

import atexit
import compileall
import contextlib
import fcntl
import math
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import merge_env
from merge_env.dynamics import VehicleParams

ENV_ID = "merge_env/RightTurn-v0"
_VP = VehicleParams()


def _lane_keeping_action(obs: np.ndarray, noise: np.ndarray, target_speed: float = 8.0
                         ) -> np.ndarray:
    """A deterministic function of the observation plus seeded noise, that keeps the ego on the
    road long enough for 200-step rollouts (random steering leaves the road within seconds).

    ``noise`` is a pair of uniform draws in [-1, 1]: it perturbs the force by up to 30 % of the
    action range and the steer by up to 0.05 rad, so the rollout still exercises the inputs.
    """
    v_l, offset, heading_err, kappa = obs[0], obs[6], obs[7], obs[8]
    steer = kappa * _VP.wheelbase - 1.2 * heading_err - 0.25 * offset + 0.05 * noise[1]
    force = 1500.0 * (target_speed - v_l) + 400.0
    a_force = (2.0 * (force - _VP.force_min) / (_VP.force_max - _VP.force_min) - 1.0
               + 0.3 * noise[0])
    a_steer = steer / _VP.steer_max
    return np.clip(np.array([a_force, a_steer]), -1.0, 1.0).astype(np.float32)


def _assert_identical(a: Any, b: Any, where: str = "value") -> None:
    """Exact, recursive equality of rollout data (arrays, dicts, floats incl. inf and NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict), f"{where}: dict vs {type(b).__name__}"
        assert a.keys() == b.keys(), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            _assert_identical(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), f"{where}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_identical(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a_arr, b_arr = np.asarray(a), np.asarray(b)
        assert a_arr.shape == b_arr.shape, f"{where}: shape {a_arr.shape} != {b_arr.shape}"
        assert a_arr.dtype == b_arr.dtype, f"{where}: dtype {a_arr.dtype} != {b_arr.dtype}"
        assert np.array_equal(a_arr, b_arr, equal_nan=a_arr.dtype.kind == "f"), (
            f"{where}: {a_arr} != {b_arr}")
    elif isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        assert math.isnan(b), f"{where}: nan != {b}"
    else:
        assert type(a) is type(b), f"{where}: type {type(a).__name__} != {type(b).__name__}"
        assert a == b, f"{where}: {a!r} != {b!r}"


@pytest.fixture
def lane_keeping_action() -> Callable[..., np.ndarray]:
    return _lane_keeping_action


@pytest.fixture
def assert_identical() -> Callable[..., None]:
    return _assert_identical


@pytest.fixture
def make_env() -> Callable[..., gym.Env]:
    """``make_env(scenario, **kwargs)``: gym.make on the registered id; closes what it made."""
    made: list[gym.Env] = []

    def factory(scenario: Any = "paper-1", env_id: str = ENV_ID, **kwargs: Any) -> gym.Env:
        env = gym.make(env_id, scenario=scenario, **kwargs)
        made.append(env)
        return env

    yield factory
    for env in made:
        env.close()


@pytest.fixture(params=merge_env.ENV_IDS)
def env_id(request: pytest.FixtureRequest) -> str:
    return request.param


# --------------------------------------------------------------------------- bytecode
#
# Where PYTHONDONTWRITEBYTECODE is set (this machine's environment sets it), no process writes
# the packages' .pyc files, so every process the suite starts (the xdist workers, the CLI runs,
# the Ctrl-C checks, pool workers and Ray actors) compiled the packages' ~100 modules from
# source again (measured: importing merge_eval.cli and the agents takes 3.3 s from source, 2.4 s
# from bytecode). The controller writes them once, before
# it starts the workers; reading a .pyc is allowed under PYTHONDONTWRITEBYTECODE, and Python
# recompiles one whose source changed, as always.

_PACKAGES = ("merge_env", "merge_agents", "merge_eval")


def _rewrite_test_modules(config: pytest.Config) -> None:
    """The test modules' assertion-rewritten code, written once where pytest caches it (each
    worker rewrote every module itself; measured, collection with two workers took 15.1-15.4 s
    before and 13.0-13.5 s after). pytest's own cache format and functions; on any failure the
    workers rewrite as before."""
    try:
        from _pytest.assertion.rewrite import (
            PYC_TAIL,
            _read_pyc,
            _rewrite_test,
            _write_pyc,
            assertstate_key,
            get_cache_dir,
        )

        state = config.stash[assertstate_key]
        for fn in sorted(Path(__file__).parent.glob("test_*.py")):
            cache = get_cache_dir(fn)
            pyc = cache / (fn.name[:-3] + PYC_TAIL)
            if _read_pyc(fn, pyc, state.trace) is not None:
                continue  # cached and current
            cache.mkdir(exist_ok=True)
            source_stat, code = _rewrite_test(fn, config)
            _write_pyc(state, code, source_stat, pyc)
    except Exception:  # noqa: BLE001  (an optimisation only)
        return


# --------------------------------------------------------------------------- the end
#
# After its last test an xdist worker spent about 4 s before the controller could report
# (measured with stack samples at session end, two workers, the whole suite): pytest's
# unraisable-exception check runs gc.collect() five times over the worker's large heap (torch,
# numba, Ray; 1.2-1.6 s), and the interpreter's finalisation after the exit handlers (module
# teardown, C++ destructors) took another 2 s. A worker has sent every report by then.


def _end_workers_quickly(config: pytest.Config) -> None:
    try:  # one collection, not five (pytest's own knob, a stash key, for its pytester)
        from _pytest.unraisableexception import gc_collect_iterations_key

        config.stash[gc_collect_iterations_key] = 1
    except Exception:  # noqa: BLE001  (an optimisation only)
        pass

    # Registered at configure, so it runs after the exit handlers of everything imported later
    # (the tests' torch, Ray, numba, tensorboard); the few registered before it (pytest's own,
    # logging's) are skipped, with nothing left to do in a worker whose reports are sent.
    def exit_now() -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)

    atexit.register(exit_now)


def pytest_configure(config: pytest.Config) -> None:
    if hasattr(config, "workerinput"):  # an xdist worker: the controller did the rest
        _end_workers_quickly(config)
        return
    import importlib.util

    for name in _PACKAGES:
        spec = importlib.util.find_spec(name)
        for location in (spec.submodule_search_locations or []) if spec else []:
            compileall.compile_dir(location, quiet=2)  # a read-only install: nothing written
    _rewrite_test_modules(config)


# --------------------------------------------------------------------------- numba's cache
#
# merge_env/numba_cache.py empties the on-disk cache whenever a source file changes, so after an
# edit or a merge the suite starts cold. Each pytest-xdist worker would then compile the same
# kernels on its own (measured with an empty NUMBA_CACHE_DIR, one process: env 20 s, fail-safe
# verifier 21 s, MPC 25 s, PDM 23 s, an episode's record 4 s of wall time), and both workers' first
# tests would wait for it.
# Instead the workers split the compilation: each takes the pieces in its own order, one lock
# per piece, so one worker compiles a piece and writes the cache while the other compiles
# another; whoever comes second to a piece loads it from the cache. With a warm cache this only
# loads what the tests would load at their first call anyway.

_WARM_UP_MIN_FILES = 10  # a single file's run does not pay for every piece


def _warm_env() -> None:
    from merge_env.registration import RIGHT_TURN_V0, RIGHT_TURN_V1

    for env_id in (RIGHT_TURN_V0, RIGHT_TURN_V1):
        env = gym.make(env_id, scenario="random")
        env.reset(seed=0)
        for _ in range(3):
            env.step(np.zeros(2, dtype=np.float32))
        env.close()


def _warm_failsafe() -> None:
    from merge_env.config import load_env_config
    from merge_env.safety.choice import choose_failsafe
    from merge_env.safety.verifier import FailSafeVerifier, TargetSet

    ego, applied = np.array([6.0, 0.0, 0.0, 0.0, -10.0, 0.5 * math.pi]), np.zeros(2)
    targets = TargetSet.from_arrays([[-31.0, 7.0, 15.0, 0.0]])
    ver = FailSafeVerifier.from_env_config(load_env_config(None, 2))
    ver.verify(ego, applied, targets)
    ver.trace(ego, applied, targets)
    ver.check_action(ego, applied, np.zeros(2), targets)
    ver.stop_action(ego)
    ver.clear_action(ego, targets)
    ver.can_stop(ego, applied)
    choose_failsafe(ver, ego, applied, targets, 1.0, False)


def _warm_mpc() -> None:
    from merge_agents.mpc import MPCPolicy, load_mpc_config
    from merge_agents.mpc.cost import effort_hessian
    from merge_agents.mpc.newton import box_qp
    from merge_agents.mpc.objective import decode_inputs, objective

    policy = MPCPolicy(None, load_mpc_config())  # its constructor compiles the control loop
    # What the tests call from Python besides (a kernel inlined into a cached caller is not
    # cached as its own entry point): the exact objective (BFGS, gradient checks), the
    # effort's Hessian and the box QP.
    prob = policy._problem(np.array([9.3, 0.0, 0.0, 0.0, -15.5, 0.5 * math.pi]),
                           [{"x": -20.0, "y": 7.0, "vx": 15.0, "vy": 0.0, "heading": 0.0}], 0.0)
    z = np.zeros(2 * policy.config.n_blocks)
    objective(z, prob, True)
    effort_hessian(decode_inputs(z, prob.u_low, prob.u_high), prob.prev_delta, prob.prev_force,
                   prob.cost_params[0], np.empty((z.size, z.size)))
    box_qp(np.eye(2), np.ones(2), -np.ones(2), np.ones(2), np.zeros(2), 10)


def _warm_pdm() -> None:
    from merge_agents.pdm import PDMPolicy
    from merge_env.dynamics import v1_vehicle
    from merge_env.road_map import RoadMap

    PDMPolicy(RoadMap(), vehicle=v1_vehicle())  # its constructor plans once


def _warm_episode_record() -> None:
    from merge_eval.evaluation.runner import EpisodeRunner

    # The record's metrics (scoring, surrogate safety, the merge-window bound): compiled at an
    # episode's end, by every process that evaluates (xdist workers, Ray actors, CLI runs).
    runner = EpisodeRunner("rule", "random", 0, env_id="merge_env/RightTurn-v1")
    try:
        runner.run(0)
    finally:
        runner.close()


_WARM_UPS: dict[str, Callable[[], None]] = {
    "env": _warm_env, "mpc": _warm_mpc, "failsafe": _warm_failsafe, "pdm": _warm_pdm,
    "record": _warm_episode_record}


@contextlib.contextmanager
def _lock(path: Path) -> Iterator[None]:
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@pytest.fixture(scope="session", autouse=True)
def _numba_kernels_compiled_once(request: pytest.FixtureRequest,
                                 tmp_path_factory: pytest.TempPathFactory) -> None:
    if len({item.path for item in request.session.items}) < _WARM_UP_MIN_FILES:
        return
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    # the run's temporary root, shared by its workers (each has its own basetemp below it)
    locks = tmp_path_factory.getbasetemp()
    locks = locks.parent if worker else locks
    names = list(_WARM_UPS)
    index = int(worker.removeprefix("gw")) if worker else 0
    start = (index * len(names) // max(count, 1)) % len(names)
    for name in names[start:] + names[:start]:
        with _lock(locks / f"numba-warm-up-{name}.lock"):
            try:
                _WARM_UPS[name]()
            except Exception:  # noqa: BLE001  (the tests that use the piece report the error)
                pass
