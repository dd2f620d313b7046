"""One-row-per-policy metrics tables, as aligned text (terminal) or Markdown."""

from __future__ import annotations

from typing import Any

COLUMNS = (
    "policy", "scenario", "episodes", "score", "success", "collision", "offroad", "timeout",
    "comfortable", "speeding_s", "min_ttc_s (worst)", "pet_s (worst)", "min_eta (worst)",
    "ahead_at_merge", "bound_viol", "time_to_goal_s", "max_lat_accel",
    "shield", "shield cost", "compute_ms median/p95", "overhead",
)


def _pct(rate: dict[str, Any]) -> str:
    """A rate in percent with its interval; one decimal when a whole percent would hide counts
    (1 collision in 200 is 0.5 %, not "0%")."""
    lo, hi = rate["ci95"]
    value = 100 * rate["rate"]
    d = 0 if abs(value - round(value)) < 1e-9 else 1
    return f"{value:.{d}f}% [{100 * lo:.{d}f}-{100 * hi:.{d}f}]"


def _mean(m: dict[str, Any], fmt: str = ".2f") -> str:
    if m["mean"] is None:
        return "-"
    if m["ci95"] is None:
        return f"{m['mean']:{fmt}}"
    half = (m["ci95"][1] - m["ci95"][0]) / 2
    return f"{m['mean']:{fmt}}±{half:{fmt}}"


def _mean_worst(m: dict[str, Any]) -> str:
    """Mean (worst = smallest episode value), for figures where small is dangerous."""
    return "-" if m["mean"] is None else f"{m['mean']:.2f} ({m['min']:.2f})"


def summary_row(result: dict[str, Any]) -> dict[str, str]:
    """The table row of one ``evaluate`` result."""
    s, t = result["summary"], result["timing"]["summary"]
    rates, means = s["rates"], s["means"]
    st = t["solve_time_ms"]
    return {
        "policy": result["policy"], "scenario": result["scenario"],
        "episodes": str(s["episodes"]),
        "success": _pct(rates["success"]), "collision": _pct(rates["collision"]),
        "offroad": _pct(rates["offroad"]), "timeout": _pct(rates["timeout"]),
        "score": _mean(means["score"], ".3f"),
        "comfortable": _pct(rates["comfortable"]),
        "speeding_s": _mean(means["speeding_s"], ".2f"),
        "min_ttc_s (worst)": _mean_worst(means["min_ttc_s"]),
        "pet_s (worst)": _mean_worst(means["pet_s"]),
        "min_eta (worst)": _mean_worst(means["min_eta"]),
        "ahead_at_merge": _mean(means["targets_ahead_at_merge"], ".1f"),
        "bound_viol": _mean(means["input_bound_violations"], ".1f"),
        "time_to_goal_s": _mean(means["time_to_goal_s"], ".1f"),
        "max_lat_accel": _mean(means["max_lateral_accel_mps2"], ".2f"),
        "shield": _share(means["shield_intervention_fraction"]),
        "shield cost": "-",  # filled in by table_rows, which sees the unshielded row
        "compute_ms median/p95": f"{st['median']:.2f}/{st['p95']:.2f}",
        "overhead": f"{100 * t['overhead_fraction']:.0f}%",
    }


def _share(m: dict[str, Any]) -> str:
    """The shield's interventions as a share of steps (mean over episodes); '-' unshielded."""
    return "-" if m["mean"] is None else f"{100 * m['mean']:.1f}%"


def shield_cost(success: dict[str, Any], score: dict[str, Any], base_success: dict[str, Any],
                base_score: dict[str, Any]) -> str:
    """What the shield costs a policy on the same seeds: its success in percentage points and
    its mean score, shielded minus unshielded (negative: the shield costs). The arguments are
    the summaries' rate and mean entries (an evaluation's or a robustness cell's)."""
    d_success = 100 * (success["rate"] - base_success["rate"])
    return f"{d_success:+.1f} pts, {score['mean'] - base_score['mean']:+.3f}"


def table_rows(results: list[dict[str, Any]]) -> list[dict[str, str]]:
    """:func:`summary_row` of each result; a ``<spec>+shield`` row whose ``<spec>`` ran in the
    same table gets its shield cost."""
    from merge_agents.registry import split_shield

    by_spec = {r.get("policy_spec", r["policy"]): r for r in results}
    rows = []
    for r in results:
        row = summary_row(r)
        base, shielded = split_shield(r.get("policy_spec", r["policy"]))
        if shielded and base in by_spec:
            a, b = r["summary"], by_spec[base]["summary"]
            row["shield cost"] = shield_cost(a["rates"]["success"], a["means"]["score"],
                                             b["rates"]["success"], b["means"]["score"])
        rows.append(row)
    return rows


def text_table(rows: list[dict[str, str]], columns: tuple[str, ...] = COLUMNS) -> str:
    """Aligned text; ``columns`` selects and orders them (e.g. the demo's ``world`` first)."""
    widths = {c: max(len(c), *(len(r[c]) for r in rows)) for c in columns}
    lines = ["  ".join(c.ljust(widths[c]) for c in columns),
             "  ".join("-" * widths[c] for c in columns)]
    lines += ["  ".join(r[c].ljust(widths[c]) for c in columns) for r in rows]
    return "\n".join(lines)


def markdown_table(rows: list[dict[str, str]], columns: tuple[str, ...] = COLUMNS) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(r[c] for c in columns) + " |" for r in rows]
    note = ("\nRates: value [95 % Wilson interval]. Means: value ± half-width of the 95 % t "
            "interval. min_ttc_s, pet_s, min_eta: mean (worst episode), over the episodes where "
            "they are defined. score: nuPlan-style closed-loop score (docs/metrics.md). "
            "shield: share of steps where the shield replaced the action (docs/shield.md). "
            "shield cost: success (percentage points) and score, shielded minus unshielded, "
            "on the same seeds. compute_ms: policy time per step. overhead: wall time not "
            "spent in the policy (docs/evaluation.md).\n")
    return "\n".join(lines) + "\n" + note
