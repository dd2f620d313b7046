"""How many `random` starts admit a longitudinal profile that is comfortable in the raw signal
(docs/metrics.md, "Comfort feasibility"): the braking half of the episode record's
`comfort_feasible`, per start, from the package's own computation.

    PYTHONPATH=$PWD python docs/analysis/comfort_onset_bound.py --seeds 0-1000 \
        [--lp] [--records results/pdm-random-0-999.json] [--json OUT]

Per seed: the start (route coordinate s0, speed v0, the reset sample's a_lon) and `raw`,
merge_env.comfort_feasibility.brake_feasible: some profile keeps the unfiltered a_lon within
nuPlan's box [-4.05, 2.40] m/s^2 and its jerk within +-4.13 m/s^3 from the reset sample on
(a = 0 before t = 0), and is down to the turn's caps in time. `--lp` also solves each start's
question as linear programmes (brake_feasible(..., lp=True); `raw_lp`) and counts
the starts where the two differ. `--records` (an evaluate --json of the same seeds) splits its
comfort-feasible episodes by the reading and counts the comfortable ones.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import merge_env  # noqa: F401  (registers the ids)
from merge_env import comfort_feasibility as cf
from merge_env.safety.route import ego_on_route


def rows(seeds: range, lp: bool = False, env_id: str = "merge_env/RightTurn-v1",
         horizon: int = cf.HORIZON) -> list[dict[str, Any]]:
    """One row per seed of the `random` scenario: the start and its readings (``horizon``:
    the samples after reset a profile may use)."""
    env = gym.make(env_id, scenario="random")
    base = env.unwrapped
    cfg = base.config
    out = []
    for seed in seeds:
        _, info = env.reset(seed=seed)
        ego = np.array(base.ego_state)
        s0 = float(ego_on_route(ego)[0])
        v0 = float(math.hypot(ego[0], ego[1]))
        a0 = float(info["accel_lon"])
        row: dict[str, Any] = {"seed": seed, "s0": s0, "v0": v0, "a_reset": a0,
                               "raw": cf.brake_feasible(s0, v0, a0, cfg.comfort_accel,
                                                        cfg.speed_limit, cfg.dt,
                                                        horizon=horizon)}
        if lp:
            row["raw_lp"] = cf.brake_feasible(s0, v0, a0, cfg.comfort_accel, cfg.speed_limit,
                                              cfg.dt, lp=True, horizon=horizon)
        out.append(row)
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-1000", help="A-B: seeds A..B-1")
    ap.add_argument("--lp", action="store_true", help="also solve every start as LPs")
    ap.add_argument("--records", type=Path, default=None,
                    help="an evaluate --json of the same seeds: split its comfort-feasible "
                         "episodes by the reading and count the comfortable ones")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    lo, hi = (int(x) for x in args.seeds.split("-"))
    table = rows(range(lo, hi), args.lp)
    out: dict[str, Any] = {"seeds": [lo, hi], "n": len(table),
                           "raw": sum(r["raw"] for r in table)}
    if args.lp:
        out["raw_lp"] = sum(r["raw_lp"] for r in table)
        out["differ"] = [r["seed"] for r in table if r["raw"] != r["raw_lp"]]
    if args.records is not None:
        eps = {e["seed"]: e for e in json.loads(args.records.read_text())["episodes"]}
        feas = [r for r in table if eps[r["seed"]]["comfort_feasible"]]
        kept = [r for r in feas if r["raw"]]
        out["records"] = {
            "comfort_feasible": len(feas),
            "comfortable": sum(eps[r["seed"]]["comfortable"] for r in feas),
            "raw": {"feasible": len(kept),
                    "comfortable": sum(eps[r["seed"]]["comfortable"] for r in kept)}}
    out["rows"] = table
    text = json.dumps(out, indent=1)
    if args.json is not None:
        tmp = args.json.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(args.json)
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
