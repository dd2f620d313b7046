"""Run a sweep of MPC configurations (merge_eval.studies.sweep_spec) and reduce it to a Pareto
front.

Every point is one evaluation (merge_eval.evaluation.fanout.evaluate) on the same seeds, all on one
backend session, so a Ray instance starts once for the whole sweep. A point is scored by the
mean episode ``score`` when the episode records carry one, else by its success rate; its cost
is the median MPC solve time pooled over every step of its episodes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from merge_agents.registry import mpc_config_name
from merge_eval.studies.sweep_spec import SweepSpec


def paper_overrides_match(spec: SweepSpec, point: dict[str, Any]) -> bool:
    """True if the point is the paper's setting (configs/mpc/paper.yaml) on the swept keys."""
    from merge_agents.mpc.config import load_mpc_config, mpc_config_with

    paper = dataclasses.asdict(load_mpc_config(None))
    mine = dataclasses.asdict(mpc_config_with(mpc_config_name(spec.policy), point))
    return all(mine[k] == paper[k] for k, _ in spec.grid) and all(
        mine[k] == paper[k] for k, _ in spec.fixed)


def point_summary(spec: SweepSpec, point: dict[str, Any], result: dict[str, Any]
                  ) -> dict[str, Any]:
    eps = result["episodes"]
    rates = result["summary"]["rates"]
    scores = [e["score"] for e in eps if e.get("score") is not None]
    has_score = len(scores) == len(eps) and bool(eps)
    from merge_eval.evaluation.stats import mean_summary

    return {
        "overrides": point,
        "label": ", ".join(f"{k}={point[k]}" for k, _ in spec.grid),  # what varies
        "paper": paper_overrides_match(spec, point),
        "episodes": len(eps),
        "score": mean_summary(scores) if has_score else None,
        "success": rates["success"],
        "collision": rates["collision"],
        "solve_time_ms": result["timing"]["summary"]["solve_time_ms"],
        "wall_s": result["timing"]["summary"]["wall_s"],
    }


def objective(p: dict[str, Any]) -> float:
    """What the front maximises: the mean score, or the success rate without scores."""
    return float(p["score"]["mean"]) if p["score"] is not None else float(p["success"]["rate"])


def pareto_front(points: list[dict[str, Any]]) -> list[int]:
    """Indices of the points no other point beats on both objective (higher) and median solve
    time (lower), sorted by solve time."""
    front = []
    for i, p in enumerate(points):
        t, y = p["solve_time_ms"]["median"], objective(p)
        dominated = any(
            (q["solve_time_ms"]["median"] <= t and objective(q) >= y)
            and (q["solve_time_ms"]["median"] < t or objective(q) > y)
            for j, q in enumerate(points) if j != i)
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: points[i]["solve_time_ms"]["median"])


def run_sweep(spec: SweepSpec, backend: Any, workers: int, *, progress: bool | None = None,
              on_point: Callable[[dict[str, Any]], None] | None = None,
              journal: Any = None) -> dict[str, Any]:
    """Evaluate every point on ``backend`` (an open session); the sweep's JSON document.
    ``journal`` (merge_eval.evaluation.journal.Journal) keeps each point's finished episodes
    (cell: the point's overrides as JSON) and supplies those of an interrupted run."""
    import json

    from merge_eval.evaluation.fanout import evaluate

    points, results = [], []
    for point in spec.points():
        res = evaluate(spec.policy, spec.scenario, spec.episodes, spec.seed, workers,
                       progress=progress, backend=backend, mpc_overrides=point,
                       journal=journal, cell=json.dumps(point, sort_keys=True))
        res["mpc_overrides"] = point
        results.append(res)
        points.append(point_summary(spec, point, res))
        if on_point is not None:
            on_point(points[-1])
    has_score = all(p["score"] is not None for p in points)
    return {
        "sweep": {"policy": spec.policy, "scenario": spec.scenario, "episodes": spec.episodes,
                  "seed": spec.seed, "search": spec.search,
                  "grid": {k: list(v) for k, v in spec.grid}, "fixed": dict(spec.fixed),
                  "samples": spec.samples, "sample_seed": spec.sample_seed},
        "objective": "score" if has_score else "success_rate",
        "backend": getattr(backend, "name", str(backend)),
        "workers": workers,
        "points": points,
        "pareto_front": pareto_front(points),
        "results": results,
    }


def _rate(r: dict[str, Any]) -> str:
    lo, hi = r["ci95"]
    return f"{100 * r['rate']:.0f}% [{100 * lo:.0f}-{100 * hi:.0f}]"


def markdown_table(doc: dict[str, Any]) -> str:
    """One row per point; the Pareto-optimal ones and the paper's setting flagged."""
    keys = list(doc["sweep"]["grid"])
    front = set(doc["pareto_front"])
    head = keys + ["score", "success", "collision", "solve ms median", "p95", "max", "front"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for i, p in enumerate(doc["points"]):
        sc = p["score"]
        score = "-"
        if sc is not None:
            half = "" if sc["ci95"] is None else f"±{(sc['ci95'][1] - sc['ci95'][0]) / 2:.3f}"
            score = f"{sc['mean']:.3f}{half}"
        st = p["solve_time_ms"]
        flags = ("★" if i in front else "") + (" paper" if p["paper"] else "")
        cells = [str(p["overrides"][k]) for k in keys] + [
            score, _rate(p["success"]), _rate(p["collision"]), f"{st['median']:.1f}",
            f"{st['p95']:.1f}", f"{st['max']:.1f}", flags.strip()]
        lines.append("| " + " | ".join(cells) + " |")
    s = doc["sweep"]
    return (f"# Sweep: {s['policy']} on {s['scenario']}, {s['episodes']} episodes (seeds "
            f"{s['seed']}-{s['seed'] + s['episodes'] - 1}), backend {doc['backend']}\n\n"
            f"Objective: {doc['objective']}; ★ = Pareto-optimal (higher objective, lower median "
            "solve time).\n\n" + "\n".join(lines) + "\n")


_SYMBOLS = {"n_steps": "N", "n_blocks": "M", "n_samples": "K"}  # the paper's names


def _short(point: dict[str, Any], grid: dict[str, Any]) -> str:
    return " ".join(f"{_SYMBOLS.get(k, k)}={point[k]}" for k in grid)


def pareto_figure(doc: dict[str, Any], path: str | Path) -> Path:
    """Median solve time against the objective, the front joined, the paper's point starred."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from merge_eval.media.plots import _save

    pts = doc["points"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    xs = [p["solve_time_ms"]["median"] for p in pts]
    ys = [objective(p) for p in pts]
    ax.scatter(xs, ys, color="tab:blue", zorder=3, label="configuration")
    # Points often share an objective value (e.g. 100 % success): stagger their labels.
    seen: dict[float, int] = {}
    for p, x, y in zip(pts, xs, ys, strict=True):
        k = seen[y] = seen.get(y, -1) + 1
        ax.annotate(_short(p["overrides"], doc["sweep"]["grid"]), (x, y),
                    textcoords="offset points", xytext=(4, 4 - 9 * k), fontsize=7)
    front = doc["pareto_front"]
    ax.step([xs[i] for i in front], [ys[i] for i in front], where="post", color="tab:orange",
            zorder=2)
    ax.scatter([xs[i] for i in front], [ys[i] for i in front], s=140, facecolors="none",
               edgecolors="tab:orange", zorder=3, label="Pareto front")
    paper = [i for i, p in enumerate(pts) if p["paper"]]
    if paper:
        ax.scatter([xs[i] for i in paper], [ys[i] for i in paper], marker="*", s=260,
                   color="tab:red", zorder=4, label="paper setting (configs/mpc/paper.yaml)")
    ax.set_xlabel("median MPC solve time per step [ms]")
    ax.set_ylabel("mean score" if doc["objective"] == "score" else "success rate")
    s = doc["sweep"]
    ax.set_title(f"{s['policy']} on {s['scenario']}: {s['episodes']} seeds per point")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return _save(fig, path)
