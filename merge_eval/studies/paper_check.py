"""The paper's decision, checked in one command: paper-1, paper-2 and the gap sweep (issue 10).

    merge-env paper-check [--config paper] [--set KEY=VALUE] [--seed 0] [--workers 2]
                          [--quick] [--env merge_env/RightTurn-v1]

runs the MPC on RightTurn-v0 (or ``--env``) in paper-1, paper-2 and paper-1 with the second
target moved to x = -45 ... -120 m (the paper's speeds), and prints one row per run: the targets
ahead at the merge, success, collision, input-bound violations, final speed, the smallest
bumper-to-bumper gap to each target once they share the lane, the largest DRAC of the
target behind the ego, the score, and the comfort figures (a_lon's range and the largest lon
jerk, starred when nuPlan-comfortable; reported, not checked: docs/comfort.md). The exit
status is 1 if any requirement of docs/mpc-design.md ("Checks") fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from merge_env import safety
from merge_env import surrogate_safety as ss
from merge_env.registration import RIGHT_TURN_V0
from merge_env.traffic import T_HEADING, T_VMEAN, T_X, T_Y

# Second-target positions [m]: yield to both at -45 ... -60, merge between at -78 ... -120.
YIELD_XS = (-45.0, -50.0, -55.0, -60.0)
MERGE_XS = (-78.0, -85.0, -90.0, -95.0, -100.0, -110.0, -120.0)
QUICK_XS = (-50.0, -95.0)
MIN_GAP_M = 2.0  # bumper-to-bumper, paper-2
MAX_DRAC = 6.0  # [m/s^2] of the second target, paper-2
SPEED_TOL = 0.5  # [m/s] final speed against 15 m/s


@dataclass(frozen=True)
class MergeMetrics:
    """Per target: the smallest bumper gap while the two share the lane, and the largest
    deceleration rate to avoid a crash (DRAC) the target needed while following the ego."""

    min_gap_m: tuple[float, ...]
    max_drac: tuple[float, ...]


def merge_metrics(trace: Any, ego_half_length: float, ego_half_width: float,
                  target_half_length: float, target_half_width: float) -> MergeMetrics:
    """From an episode trace (merge_eval.evaluation.episode.Trace): bumper gaps along each
    target's axis while the footprints overlap laterally, and DRAC = (v_f - v_l)^2 / (2 s) of a
    target following the ego while it closes (merge_env.surrogate_safety.drac; v_f the target's
    mean speed W', v_l the ego's velocity along the target's axis, s the bumper gap). The mean
    speed, not the 10 Hz redrawn W, is the speed the target's driver holds; a gap s <= 0 counts
    as DRAC = inf."""
    n = trace.target_states[0].shape[0] if trace.target_states else 0
    gaps = [math.inf] * n
    dracs = [0.0] * n
    for ego, ts in zip(trace.ego, trace.target_states, strict=True):
        evx = ego[0] * math.cos(ego[5]) - ego[1] * math.sin(ego[5])
        evy = ego[0] * math.sin(ego[5]) + ego[1] * math.cos(ego[5])
        for j in range(n):
            th = ts[j, T_HEADING]
            gap, dl, beside = safety.bumper_gap(ego, ts[j, T_X], ts[j, T_Y], th, ego_half_length,
                                                ego_half_width, target_half_length,
                                                target_half_width)
            if not beside:
                continue
            gaps[j] = min(gaps[j], gap)
            v_ego = evx * math.cos(th) + evy * math.sin(th)
            v_t = ts[j, T_VMEAN]
            if dl > 0.0 and v_t > v_ego:  # the target follows the ego and closes on it
                drac = math.inf if gap <= 0.0 else ss.drac(gap, v_t, v_ego)
                dracs[j] = max(dracs[j], drac)
    return MergeMetrics(tuple(gaps), tuple(dracs))


def run_case(config: str | None, scenario: str, second_x: float | None, seed: int = 0,
             env_id: str = RIGHT_TURN_V0) -> dict[str, Any]:
    """One closed-loop episode of the MPC in ``env_id`` (the MPC gets that world's vehicle);
    ``second_x`` moves paper-1's second target."""
    import gymnasium as gym

    import merge_env
    from merge_eval.evaluation.episode import run_episode

    sc: Any = scenario
    if second_x is not None:
        sc = merge_env.load_scenario(scenario).with_target(1, x=second_x)
    env = gym.make(env_id, scenario=sc)
    policy = _policy(config, env.unwrapped.config.vehicle)
    record, trace = run_episode(env, policy, seed=seed, trace=True)
    base = env.unwrapped
    veh, tr = base.config.vehicle, base.scenario.traffic
    mm = merge_metrics(trace, veh.half_length, veh.half_width, tr.half_length, tr.half_width)
    env.close()
    x2 = second_x if second_x is not None else float(base.scenario.targets[1].x)
    return {"scenario": scenario, "second_x": x2, "sweep": second_x is not None, "seed": seed,
            "env_id": env_id,
            **record,
            "min_gap_m": mm.min_gap_m, "max_drac": mm.max_drac}


_POLICIES: dict[tuple[str | None, Any], Any] = {}


def _policy(config: str | None, vehicle: Any = None) -> Any:
    """One MPCPolicy per config, vehicle and process (its compile and warm-up are paid once).
    ``config``: a name or YAML path, optionally followed by ``|key=value,...`` overrides."""
    from merge_agents.mpc import MPCPolicy

    key = (config, vehicle)
    if key not in _POLICIES:
        _POLICIES[key] = MPCPolicy(None, _config(config), vehicle=vehicle)
    return _POLICIES[key]


def _config(spec: str | None) -> Any:
    """An MPCConfig from ``NAME`` or ``NAME|key=value,...`` (values parsed as YAML), the
    overrides validated as a sweep's (merge_agents.mpc.config.mpc_config_with)."""
    import yaml

    from merge_agents.mpc.config import load_mpc_config, mpc_config_with

    name, _, sets = (spec or "").partition("|")
    if not sets:
        return load_mpc_config(name or None)
    changes = {}
    for item in sets.split(","):
        key, eq, value = item.partition("=")
        if not eq:
            raise ValueError(f"--set expects key=value, got {item!r}")
        changes[key.strip()] = yaml.safe_load(value)
    return mpc_config_with(name or None, changes)


def expected_ahead(row: dict[str, Any]) -> int | None:
    """2 (yield to both) for a second target at x >= -60 m, 1 (merge between) at x <= -78 m;
    None in between (not specified)."""
    x = row["second_x"]
    return 2 if x >= -60.0 else 1 if x <= -78.0 else None


def failures(row: dict[str, Any]) -> list[str]:
    """The requirements this run misses (empty: it passes)."""
    bad = []
    want = expected_ahead(row)
    if want is not None and row["targets_ahead_at_merge"] != want:
        bad.append(f"ahead={row['targets_ahead_at_merge']} (want {want})")
    if row["collision"] or not row["success"]:
        bad.append("collision" if row["collision"] else "no success")
    if row["input_bound_violations"]:
        bad.append("input bound")
    paper = not row.get("sweep", False)  # the two paper scenarios as shipped
    if paper and abs(row["final_speed_mps"] - 15.0) > SPEED_TOL:
        bad.append("final speed")
    if paper and row["scenario"] == "paper-2":
        if min(row["min_gap_m"]) < MIN_GAP_M:
            bad.append("gap < 2 m")
        if row["max_drac"][1] > MAX_DRAC:
            bad.append("DRAC > 6")
    return bad


def cases(quick: bool) -> list[tuple[str, float | None]]:
    xs = QUICK_XS if quick else YIELD_XS + MERGE_XS
    return [("paper-1", None), ("paper-2", None)] + [("paper-1", x) for x in xs]


def _run(args: tuple[str | None, str, float | None, int, str]) -> dict[str, Any]:
    return run_case(*args)


def format_row(row: dict[str, Any]) -> str:
    gaps = "/".join(f"{g:5.1f}" if math.isfinite(g) else "  inf" for g in row["min_gap_m"])
    dracs = "/".join(f"{d:4.1f}" if math.isfinite(d) else " inf" for d in row["max_drac"])
    name = row["scenario"] + (f" x2={row['second_x']:.0f}" if row.get("sweep") else "")
    bad = failures(row)
    return (f"{name:<16} {row['targets_ahead_at_merge']!s:>5} {row['success']!s:>7} "
            f"{row['collision']!s:>9} {row['input_bound_violations']:>5} "
            f"{row['final_speed_mps']:>6.2f} {row['min_eta']:>6.2f} {gaps:>11} {dracs:>9} "
            f"{row['time_to_goal_s'] or float('nan'):>6.1f} {row['score']:>5.3f} "
            f"{comfort_text(row):>20}  {'ok' if not bad else '; '.join(bad)}")


def comfort_text(row: dict[str, Any]) -> str:
    """a_lon's range [m/s^2] and the largest |lon jerk| [m/s^3], starred when the episode is
    nuPlan-comfortable (reported, not checked: docs/comfort.md shows why paper-2 cannot be)."""
    ct = row["comfort_terms"]
    return (f"{ct['min_lon_accel']:5.2f}..{ct['max_lon_accel']:4.2f} {ct['max_abs_lon_jerk']:4.2f}"
            f"{'*' if row['comfortable'] else ' '}")


HEADER = (f"{'case':<16} {'ahead':>5} {'success':>7} {'collision':>9} {'bound':>5} "
          f"{'v_end':>6} {'min_eta':>6} {'min gap m':>11} {'DRAC':>9} {'t_goal':>6} {'score':>5} "
          f"{'a_lon, lon jerk':>20}  check")


def run_paper_check(config: str | None = None, sets: tuple[str, ...] = (), workers: int = 2,
                    quick: bool = False, seed: int = 0, env_id: str = RIGHT_TURN_V0) -> bool:
    """Run every case (``quick``: paper-1, paper-2 and two sweep points), print the table as it
    comes and return True if every check passes. ``sets`` are ``KEY=VALUE`` overrides of the
    MPC config. ValueError (naming the field) for a bad config, override or env id, before any
    episode runs."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    spec = (config or "") + ("|" + ",".join(sets) if sets else "") or None
    _config(spec)  # a bad config or override fails here, naming the field
    import gymnasium as gym

    import merge_env  # noqa: F401 - registers the env ids
    try:
        gym.spec(env_id)
    except gym.error.Error as exc:
        raise ValueError(f"env: {exc}") from None
    jobs = [(spec, sc, x, seed, env_id) for sc, x in cases(quick)]
    print(HEADER, flush=True)
    ok = True
    from merge_eval.evaluation.backends.local import process_map

    for row in process_map(_run, jobs, workers):
        print(format_row(row), flush=True)
        ok = ok and not failures(row)
    print("all checks pass" if ok else "SOME CHECKS FAIL", flush=True)
    return ok
