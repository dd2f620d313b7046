"""Random search over the MPC's comfort knobs on RightTurn-v1's paper-1 and paper-2 (seed 0),
the measurement behind docs/mpc-design.md "RightTurn-v1" (the search of 2026-12-14).

Run from the repository root: ``python docs/analysis/comfort_search.py [N] [SEED] [OUT]``
(defaults 80, 1, results/comfort-search.jsonl). Each draw sets the fields of :data:`SPACE` on
top of configs/mpc/paper.yaml and runs both scenarios; one JSON line per draw, the file
written atomically at the end. ``--summary OUT`` prints the counts the docs quote.
``--random [KEY=VALUE,...]`` runs `random` seeds 0-99 on v1 with those fields set (none: the
default) and prints the comfortable rate, the colliding seeds and the mean score.
"""

from __future__ import annotations

import json
import random
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
SPACE: dict[str, list[float]] = {
    "w_lon_accel": [0, 10, 30, 100],
    "lon_accel_max": [2.0, 2.2],
    "w_lon_jerk": [10, 30, 100],
    "lon_jerk_max": [3.0, 3.5, 4.0],
    "approach_decel": [2.0, 2.5, 3.0],
    "exit_cap_blend": [0.0, 5.0, 10.0, 20.0],
    "target_half_length": [3.5, 4.0, 4.5],
}


def _runner(scenario: str, combo: dict[str, Any]) -> Any:
    """The default MPC with ``combo`` set, on v1 (merge_eval's runner, as `merge-env sweep`)."""
    from merge_env.registration import RIGHT_TURN_V1
    from merge_eval.evaluation.runner import EpisodeRunner

    return EpisodeRunner("mpc", scenario, env_id=RIGHT_TURN_V1, mpc_overrides=combo or None)


def run(combo: dict[str, float]) -> dict[str, Any]:
    from merge_eval.evaluation.runner import EpisodeRunner

    first = _runner("paper-1", combo)
    # paper-2 with the same policy (built, and compiled, once)
    second = EpisodeRunner("mpc", "paper-2", env_id=first.env_id, policy=first.policy)
    out: dict[str, Any] = {"combo": combo}
    for scenario, runner in (("paper-1", first), ("paper-2", second)):
        rec, _ = runner.run(0)
        ct = rec["comfort_terms"]
        out[scenario] = {"ahead": rec["targets_ahead_at_merge"], "collision": rec["collision"],
                         "success": rec["success"], "score": round(rec["score"], 3),
                         "comfortable": rec["comfortable"],
                         "ttc_within_bound": rec["score_terms"]["ttc_within_bound"],
                         "min_lon_accel": round(ct["min_lon_accel"], 2),
                         "max_lon_accel": round(ct["max_lon_accel"], 2),
                         "max_abs_lon_jerk": round(ct["max_abs_lon_jerk"], 2)}
    return out


def keeps_outcomes(row: dict[str, Any]) -> bool:
    p1, p2 = row["paper-1"], row["paper-2"]
    return (p1["ahead"] == 2 and p2["ahead"] == 1 and p1["success"] and p2["success"]
            and not p1["collision"] and not p2["collision"])


def summary(rows: list[dict[str, Any]]) -> dict[str, int]:
    comfy = [r for r in rows if r["paper-1"]["comfortable"]]
    return {"draws": len(rows), "keep_both_outcomes": sum(map(keeps_outcomes, rows)),
            "paper1_comfortable": len(comfy),
            "paper1_comfortable_and_outcomes_kept": sum(map(keeps_outcomes, comfy)),
            "paper1_comfortable_with_ttc_term_1": sum(
                r["paper-1"]["ttc_within_bound"] == 1.0 for r in comfy),
            "paper1_comfortable_paper2_collides": sum(r["paper-2"]["collision"] for r in comfy)}


def random_seeds(combo: dict[str, Any], workers: int = 2) -> list[tuple[int, bool, bool, float]]:
    """(seed, collision, comfortable, score) of `random` seeds 0-99 on v1 with ``combo`` set:
    merge_eval's evaluation (the local backend's workers), as `merge-env sweep` runs a point."""
    from merge_env.registration import RIGHT_TURN_V1
    from merge_eval.evaluation.fanout import evaluate

    result = evaluate("mpc", "random", 100, 0, workers, env_id=RIGHT_TURN_V1,
                      mpc_overrides=combo or None, progress=False)
    return [(e["seed"], bool(e["collision"]), bool(e["comfortable"]), float(e["score"]))
            for e in result["episodes"]]


def main(argv: list[str]) -> int:
    import yaml

    from merge_eval.io import write_text_atomic

    if argv[:1] == ["--random"]:
        combo = {k: yaml.safe_load(v) for k, v in
                 (kv.split("=") for kv in (argv[1] if len(argv) > 1 else "").split(",") if kv)}
        rows = random_seeds(combo)
        print(json.dumps({"set": combo, "comfortable": sum(r[2] for r in rows) / len(rows),
                          "collision_seeds": [r[0] for r in rows if r[1]],
                          "mean_score": round(sum(r[3] for r in rows) / len(rows), 3)}))
        return 0
    if argv[:1] == ["--summary"]:
        rows = [json.loads(line) for line in Path(argv[1]).read_text().splitlines() if line]
        print(json.dumps(summary(rows), indent=2))
        return 0
    n = int(argv[0]) if argv else 80
    rng = random.Random(int(argv[1]) if len(argv) > 1 else 1)
    out = Path(argv[2]) if len(argv) > 2 else ROOT / "results/comfort-search.jsonl"
    combos = [{k: rng.choice(v) for k, v in SPACE.items()} for _ in range(n)]
    from merge_eval.evaluation.backends.local import process_map

    rows = list(process_map(run, combos, 2))
    write_text_atomic(out, "".join(json.dumps(r) + "\n" for r in rows))
    print(json.dumps(summary(rows), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
