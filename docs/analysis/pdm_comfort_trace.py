"""Where a `pdm` episode breaks nuPlan's comfort bounds: step-by-step traces (docs/pdm.md).

    PYTHONPATH=$PWD python docs/analysis/pdm_comfort_trace.py SEEDS [--scenario S] [--trace]

``SEEDS`` is ``A-B`` (A..B-1) or a comma list. Per episode one line: comfortable (C) or not
(-), comfort-feasible (F) or not (n), collision, the number of escape steps, and for each broken
a_lon / lon-jerk bound the time of its worst sample with the ego's speed, route s, the executed
gap mode (-2 yield, -1 go, k merge behind target k), whether it escaped and the value;
``--trace`` prints every step instead. The series are the env's a_lon through nuPlan's filters
(merge_env.scoring), as the episode score computes them.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from merge_env import scoring as sc
from merge_eval.evaluation.runner import EpisodeRunner

ENV_ID = "merge_env/RightTurn-v1"


def run(seed: int, scenario: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The episode's record and one row per step (the executed plan, the env's a_lon)."""
    runner = EpisodeRunner("pdm", scenario, seed, env_id=ENV_ID)
    policy, rows = runner.policy, []
    step = runner.env.step

    def traced_step(action: np.ndarray) -> Any:
        plan = policy.last_plan
        out = step(action)
        info = out[4]
        rows.append({"t": info["time"], "s": info["route_s"], "v": info["speed"],
                     "a": info["accel_lon"], "mode": plan.mode, "esc": plan.escape,
                     "score": plan.score, "n": plan.n_proposals})
        return out

    runner.env.step = traced_step
    record, _ = runner.run(seed)
    runner.close()
    a = np.array([r["a"] for r in rows])
    smooth = np.round(sc.savgol(a, sc.ACCEL_WINDOW, sc.ACCEL_POLY, 0, 0.1), 8)
    jerk = np.round(sc.savgol(smooth, sc.JERK_WINDOW, sc.JERK_POLY, 1, 0.1), 8)
    for r, sa, jk in zip(rows, smooth, jerk, strict=True):
        r["sa"], r["jk"] = float(sa), float(jk)
    return record, rows


def summary(seed: int, record: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    b = sc.COMFORT_BOUNDS
    sa = np.array([r["sa"] for r in rows])
    jk = np.array([r["jk"] for r in rows])

    def at(i: int, tag: str, value: float) -> str:
        r = rows[i]
        return (f"{tag}@{r['t']:.1f}(v{r['v']:.1f},s{r['s']:.1f},m{r['mode']},"
                f"e{int(r['esc'])},{value:.2f})")

    events = []
    if np.abs(jk).max() >= b["max_abs_lon_jerk"]:
        i = int(np.abs(jk).argmax())
        events.append(at(i, "J", jk[i]))
    if sa.max() >= b["max_lon_accel"]:
        i = int(sa.argmax())
        events.append(at(i, "AH", sa[i]))
    if sa.min() <= b["min_lon_accel"]:
        i = int(sa.argmin())
        events.append(at(i, "AL", sa[i]))
    terms = record["comfort_terms"]
    others = [k for k in ("max_abs_lat_accel", "max_abs_jerk", "max_abs_yaw_rate",
                          "max_abs_yaw_accel") if terms[k] >= b[k]]
    return " ".join([str(seed), "C" if record["comfortable"] else "-",
                     "F" if record["comfort_feasible"] else "n",
                     "COL" if record["collision"] else "",
                     f"esc{sum(r['esc'] for r in rows)}", *events, *others])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("seeds")
    ap.add_argument("--scenario", default="random")
    ap.add_argument("--trace", action="store_true")
    args = ap.parse_args()
    if "-" in args.seeds:
        lo, hi = (int(x) for x in args.seeds.split("-"))
        seeds = list(range(lo, hi))
    else:
        seeds = [int(x) for x in args.seeds.split(",")]
    for seed in seeds:
        record, rows = run(seed, args.scenario)
        print(summary(seed, record, rows), flush=True)
        if args.trace:
            for r in rows:
                print(f"  {r['t']:5.1f} s={r['s']:7.2f} v={r['v']:5.2f} a={r['a']:6.2f} "
                      f"sa={r['sa']:6.2f} jk={r['jk']:6.2f} mode={r['mode']:3d} "
                      f"esc={int(r['esc'])} score={r['score']:.2f} n={r['n']}")


if __name__ == "__main__":
    main()
