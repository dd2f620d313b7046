"""How many `random` starts admit *any* longitudinal profile that nuPlan's comfort filters pass,
when the filters see the reset sample too (docs/pdm.md, "Comfort: the start").

    PYTHONPATH=$PWD python docs/analysis/comfort_onset_bound.py --seeds 0-1000 \
        [--records results/pdm-random-0-999.json] [--json OUT]

The episode score (merge_env.scoring.comfort_terms) filters the accelerations *after* reset:
sample 0 is left out, so a step of the deceleration at t = 0 is invisible to it, and
`comfort_feasible` (merge_eval.evaluation.episode) accordingly lets the bound brake at
-4.05 m/s^2 from the first instant. This script asks, per start, whether a profile exists
that (a) brakes to the turn's speed cap in time and (b) passes the filters' lon-jerk and a_lon
bounds, in three readings: `without_reset`, the score as it is (sample 0 left out);
`with_reset`, the filters seeing the car's acceleration at reset as the series' first value
(nuPlan's history starts with the initial state); `raw`, the score as it is and, besides, the
unfiltered a_lon within nuPlan's a_lon bounds and its jerk, (a_k - a_{k-1}) / dt from the
reset value on, within the lon-jerk bound (``--raw-jerk`` sets another): a profile a
passenger would call comfortable without the filters' help (the filters can only pass more).

It is a linear programme per start and horizon, on a point mass along the centre line
(trapezoidal v and s, dt = 0.1 s, 8 s): the smoothed a_lon > -4.05 and the filtered lon jerk
within +-4.13 on every sample whose filter window lies inside the horizon (the same linear
maps as the score: merge_env.scoring's savgol operators), v >= 0; minimise the distance at
which the speed is down to the cap of a check point. The check points are C1 (s = 0) and
the turn's tightest cap (v_cap of eq 17 at the env's comfort_accel). The lateral bounds are
left out, so "no profile" is exact for these two necessary conditions (a relaxation), and
"a profile" is an upper bound on what any controller can do along the centre line.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from scipy.optimize import linprog

import merge_env  # noqa: F401  (registers the ids)
from merge_env import geometry as geo
from merge_env import scoring as sc
from merge_env.failsafe import ego_on_route
from merge_env.speed_profile import speed_caps

DT = 0.1
N = 100  # samples after reset (10 s)
LON_JERK = sc.COMFORT_BOUNDS["max_abs_lon_jerk"]
LON_MIN = sc.COMFORT_BOUNDS["min_lon_accel"]
LON_MAX = sc.COMFORT_BOUNDS["max_lon_accel"]


def filters(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(smooth, jerk): the score's linear maps on an n-sample a_lon series (rows: samples)."""
    smooth = sc._savgol_matrix(n, sc.ACCEL_WINDOW, sc.ACCEL_POLY, 0, DT)
    deriv = sc._savgol_matrix(n, sc.JERK_WINDOW, sc.JERK_POLY, 1, DT)
    return smooth, deriv @ smooth


def check_points(comfort_accel: float, speed_limit: float) -> list[tuple[float, float]]:
    """(s, v_cap) at C1 and at the turn's tightest cap."""
    s = np.linspace(0.0, geo.ARC_LENGTH, 2001)
    kappa = np.array([abs(geo.curvature_at_s(float(x))) for x in s])
    caps = speed_caps(kappa, comfort_accel, speed_limit)
    i = int(np.argmin(caps))
    return [(0.0, float(caps[0])), (float(s[i]), float(caps[i]))]


def reachable(s0: float, v0: float, a_reset: float, point: tuple[float, float],
              with_reset: bool, ops: tuple[np.ndarray, np.ndarray], raw: bool = False,
              raw_jerk: float = LON_JERK) -> bool:
    """Whether some profile from (s0, v0) is at most the point's cap by the point's s. With
    ``raw``, the unfiltered a_lon must stay within nuPlan's a_lon bounds and its jerk from the
    reset value on within ``raw_jerk`` (default nuPlan's lon-jerk bound) as well (the filters
    can only pass more)."""
    s_c, v_c = point
    if v0 <= v_c:
        return True
    n = N + 1 if with_reset else N
    smooth, jerk = ops[0][n], ops[1][n]
    off = 1 if with_reset else 0  # series index of the first free sample
    # variables: a_1 .. a_N (free); a_0 = a_reset (fixed) only in the with-reset series
    # v_k = v0 + dt * sum_{i<k} (a_i + a_{i+1}) / 2 with a_0 the reset value (both readings: the
    # car starts from its reset acceleration; only the filters' view differs)
    cum_v = np.zeros((N + 1, N))  # v_k - v0 - const_k = cum_v[k] @ a
    const_v = np.zeros(N + 1)
    for k in range(1, N + 1):
        cum_v[k] = cum_v[k - 1]
        const_v[k] = const_v[k - 1]
        # segment (k-1, k): a_{k-1} (a_reset if k-1 == 0) and a_k
        if k - 1 == 0:
            const_v[k] += 0.5 * DT * a_reset
        else:
            cum_v[k, k - 2] += 0.5 * DT
        cum_v[k, k - 1] += 0.5 * DT
    cum_s = np.zeros((N + 1, N))
    const_s = np.zeros(N + 1)
    for k in range(1, N + 1):
        cum_s[k] = cum_s[k - 1] + 0.5 * DT * (cum_v[k - 1] + cum_v[k])
        const_s[k] = const_s[k - 1] + 0.5 * DT * (2 * v0 + const_v[k - 1] + const_v[k])
    # the filtered series as affine maps of the free samples
    series_of = np.zeros((n, N))
    series_const = np.zeros(n)
    series_of[off:, :] = np.eye(N)
    if with_reset:
        series_const[0] = a_reset
    sm_a, sm_c = smooth @ series_of, smooth @ series_const
    jk_a, jk_c = jerk @ series_of, jerk @ series_const
    inner = np.arange(n - (sc.JERK_WINDOW // 2 + sc.ACCEL_WINDOW // 2))  # windows inside
    inner_a = np.arange(n - sc.ACCEL_WINDOW // 2)
    a_ub = [-sm_a[inner_a], sm_a[inner_a], jk_a[inner], -jk_a[inner], -cum_v]
    b_ub = [sm_c[inner_a] - LON_MIN - 1e-6, LON_MAX - 1e-6 - sm_c[inner_a],
            LON_JERK - 1e-6 - jk_c[inner], LON_JERK - 1e-6 + jk_c[inner], v0 + const_v]
    if raw:  # |a_k - a_{k-1}| <= J dt, a_0 the reset value
        diff = np.eye(N) - np.eye(N, k=-1)
        first = np.zeros(N)
        first[0] = a_reset
        a_ub += [diff, -diff]
        b_ub += [raw_jerk * DT + first, raw_jerk * DT - first]
    a_ub, b_ub = np.vstack(a_ub), np.concatenate(b_ub)
    # v1's car: mu g of braking, its full drive; raw: nuPlan's a_lon bounds on the raw signal
    bounds = [(LON_MIN, LON_MAX) if raw else (-9.8, 5.4)] * N
    best = math.inf
    # only horizons whose samples all lie under constrained filter windows (the free tail
    # after the last window must not do the braking)
    for k in range(5, N - sc.JERK_WINDOW - sc.ACCEL_WINDOW + 1, 2):
        # v_K <= v_c, minimise s_K
        res = linprog(cum_s[k], A_ub=np.vstack([a_ub, cum_v[k]]),
                      b_ub=np.concatenate([b_ub, [v_c - v0 - const_v[k]]]), bounds=bounds,
                      method="highs")
        if res.status == 0:
            best = min(best, s0 + const_s[k] + float(res.fun))
            if best <= s_c:
                return True
    return best <= s_c


# (name, the filters see the reset sample, the raw signal is bounded too)
READINGS = (("without_reset", False, False), ("with_reset", True, False), ("raw", False, True))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-1000", help="A-B: seeds A..B-1")
    ap.add_argument("--records", type=Path, default=None,
                    help="an evaluate --json of the same seeds: split its comfort-feasible "
                         "episodes by the bound and count the comfortable ones")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--raw-jerk", type=float, default=LON_JERK,
                    help="the raw reading's bound on (a_k - a_{k-1}) / dt [m/s^3], in (0, 100]; "
                         "default nuPlan's lon-jerk bound 4.13")
    args = ap.parse_args()
    if not 0.0 < args.raw_jerk <= 100.0:
        ap.error(f"--raw-jerk must be in (0, 100] m/s^3, got {args.raw_jerk}")
    lo, hi = (int(x) for x in args.seeds.split("-"))
    env = gym.make("merge_env/RightTurn-v1", scenario="random")
    base = env.unwrapped
    points = check_points(base.config.comfort_accel, base.config.speed_limit)
    ops = ({n: filters(n)[0] for n in (N, N + 1)}, {n: filters(n)[1] for n in (N, N + 1)})
    rows = []
    for seed in range(lo, hi):
        _, info = env.reset(seed=seed)
        ego = np.array(base.ego_state)
        s0 = float(ego_on_route(ego)[0])
        v0 = float(math.hypot(ego[0], ego[1]))
        a0 = float(info["accel_lon"])
        row = {"seed": seed, "s0": s0, "v0": v0, "a_reset": a0}
        for key, with_reset, raw in READINGS:
            row[key] = bool(s0 > 0.0 or all(
                reachable(s0, v0, a0, p, with_reset, ops, raw, args.raw_jerk) for p in points))
        rows.append(row)
    env.close()
    out: dict = {"seeds": [lo, hi], "check_points": points, "raw_jerk": args.raw_jerk,
                 "n": len(rows),
                 **{key: sum(r[key] for r in rows) for key, _, _ in READINGS}}
    if args.records is not None:
        eps = {e["seed"]: e for e in json.loads(args.records.read_text())["episodes"]}
        feas = [r for r in rows if eps[r["seed"]]["comfort_feasible"]]
        out["records"] = {"comfort_feasible": len(feas),
                          "comfortable": sum(eps[r["seed"]]["comfortable"] for r in feas)}
        for key, _, _ in READINGS:
            kept = [r for r in feas if r[key]]
            out["records"][key] = {
                "feasible": len(kept),
                "comfortable": sum(eps[r["seed"]]["comfortable"] for r in kept)}
    out["rows"] = rows
    text = json.dumps(out, indent=1)
    if args.json is not None:
        tmp = args.json.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(args.json)
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
