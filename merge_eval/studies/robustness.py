"""Robustness suite: every policy on the same seeds under each condition of a YAML file
(``configs/robustness/default.yaml``; docs/robustness.md).

A condition is the base scenario with some fields replaced (``scenario``, then
``scenario_overrides`` merged onto it) and/or EnvConfig overrides (``env_config``, merged onto
the env id's defaults by :func:`merge_env.config.load_env_config`). Everything is resolved and
validated when the file is loaded, so a bad field is one error naming its dotted path before
any episode runs. Episodes run through :func:`merge_eval.evaluation.fanout.evaluate`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from merge_env.config import (
    Scenario,
    _merge,  # the config loader's override rule (one owner)
    from_dict,
    load_env_config,
    load_scenario,
)
from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS
from merge_env.resources import config_file, config_names

_FILE_KEYS = ("env", "scenario", "episodes", "seed", "conditions")
_CONDITION_KEYS = ("name", "description", "scenario", "scenario_overrides", "env_config")


@dataclass(frozen=True)
class Condition:
    """One resolved condition: the scenario object and the env-config overrides (or None)."""

    name: str
    description: str
    scenario: Scenario
    env_config: dict[str, Any] | None = dataclasses.field(default=None, hash=False)


@dataclass(frozen=True)
class RobustnessSpec:
    env_id: str
    episodes: int
    seed: int
    conditions: tuple[Condition, ...]
    source: str = ""

    def seeds(self) -> list[int]:
        return [self.seed + k for k in range(self.episodes)]


def _int(path: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{path} must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def _keys(path: str, data: Any, allowed: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise ValueError(f"{path}: must be a mapping, got {type(data).__name__}")
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        where = ", ".join(f"{path}.{k}" if path else k for k in unknown)
        raise ValueError(f"{where}: unknown key(s) (allowed: {list(allowed)})")
    return data


def _condition(i: int, data: Any, base: str, version: int) -> Condition:
    path = f"conditions[{i}]"
    data = _keys(path, data, _CONDITION_KEYS)
    name = data.get("name")
    if not isinstance(name, str) or not name.strip() or "," in name:
        raise ValueError(f"{path}.name must be a non-empty string without commas, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ValueError(f"{path}.description must be a string, got {description!r}")
    scen_name = data.get("scenario", base)
    try:
        scenario = load_scenario(scen_name) if isinstance(scen_name, str) else None
    except ValueError as exc:
        raise ValueError(f"{path}.scenario: {exc}") from None
    if scenario is None:
        raise ValueError(f"{path}.scenario must be a scenario name or YAML path, "
                         f"got {scen_name!r}")
    overrides = data.get("scenario_overrides")
    if overrides is not None:
        opath = f"{path}.scenario_overrides"
        if not isinstance(overrides, dict):
            raise ValueError(f"{opath}: must be a mapping, got {type(overrides).__name__}")
        if "name" in overrides:
            raise ValueError(f"{opath}.name: not overridable (the condition names it)")
        merged = _merge(dataclasses.asdict(scenario), overrides)
        scenario = from_dict(Scenario, merged, opath)
    if scenario.name != name:
        # The condition's name travels with the scenario into every result and episode row.
        scenario = scenario.replace(name=f"{scenario.name}+{name}" if overrides else
                                    scenario.name)
    env_config = data.get("env_config")
    if env_config is not None:
        if not isinstance(env_config, dict):
            raise ValueError(f"{path}.env_config: must be a mapping, "
                             f"got {type(env_config).__name__}")
        try:
            load_env_config(env_config, version)
        except ValueError as exc:
            raise ValueError(f"{path}.{exc}") from None  # exc names env_config.FIELD
    return Condition(name, description, scenario, env_config)


def conditions_from_dict(data: Any, source: str = "conditions") -> RobustnessSpec:
    """Validate a conditions mapping; errors name ``source`` and the dotted field."""
    try:
        data = _keys("", data, _FILE_KEYS)
        env_id = data.get("env", DEFAULT_ENV_ID)
        if env_id not in ENV_IDS:
            raise ValueError(f"env must be one of {list(ENV_IDS)}, got {env_id!r}")
        base = data.get("scenario", "random")
        if not isinstance(base, str):
            raise ValueError(f"scenario must be a scenario name or YAML path, got {base!r}")
        try:
            load_scenario(base)
        except ValueError as exc:
            raise ValueError(f"scenario: {exc}") from None
        episodes = _int("episodes", data.get("episodes", 100), 1, 100_000)
        seed = _int("seed", data.get("seed", 0), 0, 2**31 - 1)
        raw = data.get("conditions")
        if not isinstance(raw, list) or not raw:
            raise ValueError(f"conditions must be a non-empty list, got {raw!r}")
        version = ENV_IDS.index(env_id)
        conds = tuple(_condition(i, c, base, version) for i, c in enumerate(raw))
        names = [c.name for c in conds]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"conditions: duplicate name(s) {dup}")
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None
    return RobustnessSpec(env_id, episodes, seed, conds, source)


def conditions_path(spec: str | Path) -> Path:
    """A conditions file by name (``configs/robustness/NAME.yaml``) or path."""
    path = config_file("robustness", spec)
    if path is None:
        raise ValueError(f"conditions must be one of {config_names('robustness')} or a YAML "
                         f"file, got {str(spec)!r}")
    return path


def load_conditions(spec: str | Path = "default") -> RobustnessSpec:
    path = conditions_path(spec)
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    return conditions_from_dict(data, str(path))


# --------------------------------------------------------------------------- running


def cell_summary(policy: str, cond: Condition, result: dict[str, Any]) -> dict[str, Any]:
    """One (policy, condition) cell: the headline figures and the per-episode outcomes."""
    s = result["summary"]
    return {
        "policy": result["policy"], "policy_spec": policy, "condition": cond.name,
        "scenario": cond.scenario.name, "episodes": s["episodes"],
        "score": s["means"]["score"], "success": s["rates"]["success"],
        "collision": s["rates"]["collision"], "comfortable": s["rates"]["comfortable"],
        "offroad": s["rates"]["offroad"], "timeout": s["rates"]["timeout"],
        "speeding_s": s["means"]["speeding_s"],
        # Share of steps the shield replaced the action (mean None for an unshielded policy).
        "shield_intervention_fraction": s["means"]["shield_intervention_fraction"],
        "seeds": [e["seed"] for e in result["episodes"]],
        "outcomes": [{k: e[k] for k in ("seed", "success", "collision", "score")}
                     for e in result["episodes"]],
    }


def run_robustness(spec: RobustnessSpec, policies: list[str], backend: Any, workers: int = 1,
                   *, on_cell: Callable[[dict[str, Any]], None] | None = None,
                   progress: bool | None = None, journal: Any = None) -> dict[str, Any]:
    """Evaluate every policy under every condition on ``spec.seeds()``; the result document.
    ``journal`` (merge_eval.evaluation.journal.Journal) keeps each cell's finished episodes
    under "CONDITION|POLICY" and supplies those of an interrupted run."""
    from merge_eval.evaluation.fanout import evaluate

    cells = []
    for cond in spec.conditions:
        for pol in policies:
            res = evaluate(pol, cond.scenario, spec.episodes, spec.seed, workers,
                           backend=backend, env_id=spec.env_id, env_config=cond.env_config,
                           progress=progress, journal=journal, cell=f"{cond.name}|{pol}")
            cell = cell_summary(pol, cond, res)
            cells.append(cell)
            if on_cell is not None:
                on_cell(cell)
    return {
        "env_id": spec.env_id, "episodes": spec.episodes, "seed": spec.seed,
        "conditions_file": spec.source,
        "conditions": [{"name": c.name, "description": c.description,
                        "scenario": dataclasses.asdict(c.scenario), "env_config": c.env_config}
                       for c in spec.conditions],
        "policies": [c["policy"] for c in cells[:len(policies)]],
        "cells": cells,
    }


# --------------------------------------------------------------------------- outputs


def _pct(rate: dict[str, Any]) -> str:
    return f"{100 * rate['rate']:.0f} % [{100 * rate['ci95'][0]:.0f}, {100 * rate['ci95'][1]:.0f}]"


def markdown_table(doc: dict[str, Any]) -> str:
    """One row per (policy, condition): score, success, collision (95 % intervals), and for a
    shielded policy its intervention share and what the shield costs it."""
    from merge_agents.registry import split_shield
    from merge_eval.evaluation.report import shield_cost

    last = doc["seed"] + doc["episodes"] - 1
    lines = [f"Robustness on {doc['env_id']}, {doc['episodes']} episodes per cell "
             f"(seeds {doc['seed']}..{last}, the same in every cell; 95 % intervals).", "",
             "| policy | condition | score | success | collision | comfortable | shield | "
             "shield cost |",
             "|---|---|---|---|---|---|---|---|"]
    cells = {(c["policy_spec"], c["condition"]): c for c in doc["cells"]}
    for c in doc["cells"]:
        sc = c["score"]
        score = (f"{sc['mean']:.3f} [{sc['ci95'][0]:.3f}, {sc['ci95'][1]:.3f}]"
                 if sc["ci95"] is not None else f"{sc['mean']:.3f}")
        share = c.get("shield_intervention_fraction") or {"mean": None}
        shield = "-" if share["mean"] is None else f"{100 * share['mean']:.1f} %"
        base, shielded = split_shield(c["policy_spec"])
        cost = "-"
        if shielded and (base, c["condition"]) in cells:
            b = cells[(base, c["condition"])]
            cost = shield_cost(c["success"], c["score"], b["success"], b["score"])
        lines.append(f"| {c['policy']} | {c['condition']} | {score} | {_pct(c['success'])} | "
                     f"{_pct(c['collision'])} | {_pct(c['comfortable'])} | {shield} | {cost} |")
    lines += ["", "shield: share of steps where the shield replaced the action. shield cost: "
              "success (percentage points) and score, shielded minus unshielded, same cell "
              "seeds.", "", "Conditions:", ""]
    lines += [f"- `{c['name']}`: {c['description']}" for c in doc["conditions"]]
    return "\n".join(lines) + "\n"


def heatmap_figure(doc: dict[str, Any], path: str | Path) -> Path:
    """Heat maps (policy x condition) of score, success rate and collision rate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from merge_eval.io import atomic_output

    pols, conds = doc["policies"], [c["name"] for c in doc["conditions"]]
    grid = {(c["policy"], c["condition"]): c for c in doc["cells"]}
    panels = (("score", "mean score", lambda c: c["score"]["mean"], "viridis"),
              ("success", "success rate", lambda c: c["success"]["rate"], "viridis"),
              ("collision", "collision rate", lambda c: c["collision"]["rate"], "magma_r"))
    fig, axes = plt.subplots(1, 3, figsize=(4.2 * 3, 0.6 * len(pols) + 2.2), squeeze=False)
    for ax, (_, title, get, cmap) in zip(axes[0], panels, strict=True):
        z = np.array([[get(grid[(p, c)]) for c in conds] for p in pols], dtype=float)
        im = ax.imshow(z, vmin=0.0, vmax=1.0, cmap=cmap, aspect="auto")
        for i in range(len(pols)):
            for j in range(len(conds)):
                ax.text(j, i, f"{z[i, j]:.2f}", ha="center", va="center", fontsize=8,
                        color="white" if (z[i, j] < 0.5) == (cmap == "viridis") else "black")
        ax.set_xticks(range(len(conds)), conds, rotation=35, ha="right", fontsize=8)
        ax.set_yticks(range(len(pols)), pols, fontsize=8)
        ax.set_title(title, fontsize=10)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.suptitle(f"Robustness on {doc['env_id']}, {doc['episodes']} seeds per cell",
                 fontsize=10)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
    return Path(path)
