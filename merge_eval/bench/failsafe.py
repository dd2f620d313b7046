"""Fail-safe verifier timing (docs/safety-core.md: check_action <= 0.2 ms median, verify <= 1 ms
p99):

    merge-env benchmark failsafe [--version 1] [--episodes 5] [--repeats 5]; also part of
    merge-env benchmark mpc's JSON (its "failsafe" entry)

States come from closed-loop episodes of RightTurn-v0, -v1 or -v2 on ``random`` (seeds 0..N-1)
driven by the verifier's own fail-safes (clear when verified, else stop), so they cover the
approach, the turn and road gamma with real traffic. The targets are the Kalman tracker's
estimates (merge_env/perception.py). Every recorded state is then timed ``repeats`` times, each
call alone (``time.perf_counter``), after a warm-up that compiles or loads the kernels:

* ``verify_kernel``: the compiled check alone, both fail-safes (what an njit caller pays);
* ``verify``: the Python API (:meth:`FailSafeVerifier.verify`, with the Verdict and actions);
* ``check_action``: one 0.1 s step of the world's dynamics plus ``verify``;
* ``tracker_update``: one Kalman step of all tracks;
* ``env_step``: one env step in the same run, as the machine's speed reference.

Prints JSON: per figure median, p95, p99, max in microseconds, the number of calls, the
number of targets per state, and the load average. :func:`run_failsafe_benchmark` is the
function the MPC benchmark can call.
"""

from __future__ import annotations

import os
import time

import numpy as np


def _figures(times_s: list[float]) -> dict:
    us = np.asarray(times_s, dtype=float) * 1e6
    return {"calls": int(us.size), "median_us": float(np.median(us)),
            "p95_us": float(np.percentile(us, 95)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max())}


def run_failsafe_benchmark(version: int = 2, episodes: int = 5, repeats: int = 5) -> dict:
    """Timing figures of the verifier on recorded closed-loop states (module docstring)."""
    import gymnasium as gym

    import merge_env  # noqa: F401  (registers the env ids)
    from merge_env.perception import TargetTracker, TrackerConfig
    from merge_env.registration import ENV_IDS
    from merge_env.safety import rollouts as ro
    from merge_env.safety.verifier import FailSafeVerifier

    env_id = ENV_IDS[version]
    env = gym.make(env_id, scenario="random")
    inner = env.unwrapped
    ver = FailSafeVerifier.from_env_config(inner.config, inner.scenario.traffic)
    tracker = TargetTracker(TrackerConfig.from_env(inner.config, inner.scenario.traffic))
    records, t_env, t_trk = [], [], []
    outcomes = {"clear_steps": 0, "stop_steps": 0, "none_steps": 0, "collisions": 0}
    for seed in range(episodes):
        obs, info = env.reset(seed=seed)
        tracker.reset()
        applied = np.zeros(2)
        mu_hat = float(info["mu"])
        for _ in range(200):
            t0 = time.perf_counter()
            tracker.update(obs)
            t_trk.append(time.perf_counter() - t0)
            targets = tracker.target_set()
            ego = inner.ego_state
            v = ver.verify(ego, applied, targets, mu_hat)
            if v.clear_safe:
                action, key = v.clear_action, "clear_steps"
            elif v.stop_safe:
                action, key = v.stop_action, "stop_steps"
            else:
                action, key = v.stop_action, "none_steps"
            outcomes[key] += 1
            records.append((ego, applied.copy(), targets, mu_hat, action))
            t0 = time.perf_counter()
            obs, _, term, trunc, info = env.step(action.astype(np.float32))
            t_env.append(time.perf_counter() - t0)
            applied = np.asarray(info["input"], dtype=np.float64)
            if term or trunc:
                outcomes["collisions"] += int(info["collision"])
                break
    env.close()
    sp, vp = ver.params, inner.config.vehicle.as_array()
    no_trace = np.empty((0, ro.TRACE_COLS))
    for ego, applied, targets, mu_hat, action in records[:3]:  # warm-up
        ver.verify(ego, applied, targets, mu_hat)
        ver.check_action(ego, applied, action, targets, mu_hat)
    t_kernel, t_verify, t_check = [], [], []
    for _ in range(repeats):
        for ego, applied, targets, mu_hat, action in records:
            t0 = time.perf_counter()
            tg = ver.with_phantom(ego, targets)
            ro.verify_kernel(ego, applied, tg.means, tg.covs, tg.headings, 0.0, mu_hat, True,
                             sp, vp, no_trace, no_trace)
            t1 = time.perf_counter()
            ver.verify(ego, applied, targets, mu_hat)
            t2 = time.perf_counter()
            ver.check_action(ego, applied, action, targets, mu_hat)
            t3 = time.perf_counter()
            t_kernel.append(t1 - t0)
            t_verify.append(t2 - t1)
            t_check.append(t3 - t2)
    n_targets = [len(r[2]) for r in records]
    return {
        "env": env_id, "scenario": "random", "episodes": episodes, "states": len(records),
        "targets_per_state_mean": float(np.mean(n_targets)),
        "targets_per_state_max": int(np.max(n_targets)),
        "verify_kernel": _figures(t_kernel), "verify": _figures(t_verify),
        "check_action": _figures(t_check), "tracker_update": _figures(t_trk),
        "env_step": _figures(t_env), "failsafe_driver": outcomes,
        "load_average_1min": os.getloadavg()[0],
    }
