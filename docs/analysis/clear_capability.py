"""The distance table and the cost of *clear* at the car's real capability
(docs/safety-core.md; merge_env.safety.capability). Prints JSON:

    PYTHONPATH=$PWD python docs/analysis/clear_capability.py [--repeats 30] [--json OUT]

For each start of the table (at rest at the stop line, 3 m/s there, 6 m/s 10 m before it):
the rollout's largest offset from the route, peak tyre utilisation and time to 15 m/s, and the
distance a merge in front of a non-yielding 10, 12.5 and 15 m/s target needs at today's k = 3
and at the path-wise K_NON_YIELDING. Then the rollout's time per call for each integration
substep and horizon (median and p99 of ``--repeats`` calls after compilation).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from merge_env import geometry as geo
from merge_env.config import TrafficConfig, load_env_config
from merge_env.failsafe import FailSafeVerifier
from merge_env.safety import capability as cap
from merge_env.safety.calibration import K_NON_YIELDING

STARTS = {"at rest at the stop line": (0.0, 0.0), "3 m/s at the stop line": (3.0, 0.0),
          "6 m/s, 10 m before the line": (6.0, 10.0)}
SPEEDS = (10.0, 12.5, 15.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    cfg = load_env_config(None, 2)
    ver = FailSafeVerifier.from_env_config(cfg, TrafficConfig())
    params = cfg.vehicle.as_array()
    occ = cap.occupancy_args(ver)
    out: dict = {"k_path": K_NON_YIELDING, "starts": {}, "timing": []}
    for name, (speed, before) in STARTS.items():
        ego, applied = cap.stop_line_start(ver, speed, before)
        roll = cap.clear_rollout(ver, params, ego, applied, 1.0)
        offsets = [abs(geo.route_features(e[3], e[4])[0]) for e in roll.ego]
        out["starts"][name] = {
            "max_offset_m": max(offsets), "peak_utilisation": roll.peak_utilisation,
            "time_to_15_s": float(roll.t[np.argmax(roll.speed >= 14.95)]),
            "distance_m": {f"{v:g}": {"k3": cap.required_distance(roll, v, 3.0, **occ),
                                      "k_path": cap.required_distance(roll, v, K_NON_YIELDING,
                                                                      **occ)}
                           for v in SPEEDS}}
    ego, applied = cap.stop_line_start(ver, 0.0, 0.0)
    for substep in (0.005, 0.01, 0.025, 0.05):
        for horizon in (10.0, 5.0):
            cap.clear_rollout(ver, params, ego, applied, 1.0, substep=substep, horizon=horizon)
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                roll = cap.clear_rollout(ver, params, ego, applied, 1.0, substep=substep,
                                         horizon=horizon)
                times.append(time.perf_counter() - t0)
            out["timing"].append({
                "substep_s": substep, "horizon_s": horizon,
                "median_ms": 1e3 * float(np.median(times)),
                "p99_ms": 1e3 * float(np.percentile(times, 99)),
                "distance_15_m": cap.required_distance(roll, 15.0, K_NON_YIELDING, **occ)})
    text = json.dumps(out, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")


if __name__ == "__main__":
    main()
