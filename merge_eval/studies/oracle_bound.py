"""The oracle bound: in how many episodes does *some* verified merge exist within the time
limit (docs/safety-core.md, "The oracle bound")? The ceiling on any verified policy's success.

For each seed the stream is played out once with the ego braking to a stop on road zeta: it
never enters road gamma's lane, so no target reacts to it and the recorded states are the
stream's true future (the privilege only this bound has). At every control step from the
time ``t_ready`` on (the ego can have reached the stop line by then), the safety core's
verifier (``FailSafeVerifier.from_env_config``: the same occupancy, phantom and ego model every
verified policy uses) is asked whether *clear* is verified from each of three starts: at rest
1 m short of the stop line, at 3 m/s there, and at 6 m/s 10 m before it; the targets are the
true states of those within the sensing radius, with the sensor's covariance. A merge counts if
it also reaches the goal within the time limit (clear's own time to the lane, then the speed
limit to x_goal). The bound is the fraction of seeds with at least one such merge.

    python -m merge_eval.studies.oracle_bound --scenario random --seeds 960000:961000 \
        --json results/oracle-bound.json   (the default env: RightTurn-v2)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass

import numpy as np

from merge_eval.io import write_json_atomic

STARTS = {"rest": (0.0, 1.0), "3 m/s": (3.0, 1.0), "6 m/s, 10 m before": (6.0, 11.0)}
T_READY = 4.0  # [s] the episodes' ego reaches the stop line from its start by then


@dataclass(frozen=True)
class SeedBound:
    seed: int
    merge: bool  # some verified merge exists within the time limit
    first_time_s: float | None  # [s] the earliest verified start
    start: str | None  # which start gave it
    steps_checked: int


def _stream(env, seed: int) -> tuple[list[np.ndarray], float]:
    """The stream's states every control step with the ego off the lane, and the friction."""
    obs, info = env.reset(seed=seed)
    brake = np.array([-1.0, 0.0], dtype=np.float32)
    states = []
    done = False
    while not done:
        states.append(env.unwrapped.target_states.copy())
        _, _, term, trunc, info = env.step(brake)
        done = term or trunc
    return states, float(info["mu"])


def seed_bound(env, seed: int, t_ready: float = T_READY) -> SeedBound:
    """:class:`SeedBound` of one seed (the module docstring)."""
    from merge_env.safety.capability import stop_line_start
    from merge_env.safety.verifier import FailSafeVerifier, TargetSet
    from merge_env.traffic import T_HEADING, T_VMEAN, T_X, T_Y

    base = env.unwrapped
    states, mu = _stream(env, seed)
    cfg, traffic = base.config, base.scenario.traffic
    ver = FailSafeVerifier.from_env_config(cfg, traffic, mu=mu)
    sens = cfg.sensors
    cov = np.diag([sens.position_noise ** 2] * 2 + [sens.velocity_noise ** 2] * 2)
    starts = {name: stop_line_start(ver, v, before) for name, (v, before) in STARTS.items()}
    to_goal = {}
    for name, (ego, applied) in starts.items():
        rows = ver.trace(ego, applied, TargetSet.empty())["clear"]
        x_end, t_end = float(rows[-1, 4]), float(rows[-1, 0])
        to_goal[name] = t_end + max(cfg.x_goal - x_end, 0.0) / cfg.speed_limit
    limit = base.scenario.time_limit
    checked = 0
    for i, st in enumerate(states):
        t = i * cfg.dt
        if t < t_ready:
            continue
        for name, (ego, applied) in starts.items():
            if t + to_goal[name] > limit:
                continue
            near = np.hypot(st[:, T_X] - ego[3], st[:, T_Y] - ego[4]) <= cfg.sensing_radius
            s = st[near]
            means = np.column_stack([s[:, T_X], s[:, T_Y], s[:, T_VMEAN] * np.cos(s[:, T_HEADING]),
                                     s[:, T_VMEAN] * np.sin(s[:, T_HEADING])])
            tg = TargetSet.from_arrays(means, np.repeat(cov[None], len(s), axis=0),
                                       s[:, T_HEADING])
            checked += 1
            if ver.verify(ego, applied, tg, mu, need="both").clear_safe:
                return SeedBound(seed, True, round(t, 3), name, checked)
    return SeedBound(seed, False, None, None, checked)


def oracle_bound(env_id: str, scenario: str, seeds: range) -> dict:
    """The bound over ``seeds`` with every seed's result."""
    import gymnasium as gym

    import merge_env  # noqa: F401  (registers the ids)

    env = gym.make(env_id, scenario=scenario)
    rows = [seed_bound(env, s) for s in seeds]
    env.close()
    n = len(rows)
    return {"env": env_id, "scenario": scenario, "seeds": [seeds.start, seeds.stop],
            "episodes": n, "bound": sum(r.merge for r in rows) / n if n else math.nan,
            "no_verified_merge": [r.seed for r in rows if not r.merge],
            "per_seed": [r.__dict__ for r in rows]}


def _seeds(text: str) -> range:
    try:
        a, b = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seeds must be START:STOP, got {text!r}") from None
    if not 0 <= a < b:
        raise argparse.ArgumentTypeError(f"--seeds must have 0 <= START < STOP, got {text!r}")
    return range(a, b)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    from merge_env.registration import DEFAULT_ENV_ID

    p.add_argument("--env", default=DEFAULT_ENV_ID)
    p.add_argument("--scenario", default="random")
    p.add_argument("--seeds", type=_seeds, default=range(960000, 960100))
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    out = oracle_bound(a.env, a.scenario, a.seeds)
    if a.json:
        write_json_atomic(a.json, out)
    summary = {k: v for k, v in out.items() if k != "per_seed"}
    json.dump(summary, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
