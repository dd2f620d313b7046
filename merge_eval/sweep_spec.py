"""A sweep over MPC configuration fields, loaded from YAML (``configs/sweeps/*.yaml``).

```yaml
policy: mpc            # the base configuration: mpc or mpc:CONFIG
scenario: random
episodes: 50           # every point runs seeds seed .. seed + episodes - 1
seed: 0
search: grid           # grid: every combination; random: `samples` draws from the lists
grid:                  # field of merge_agents.mpc.MPCConfig -> candidate values
  n_steps: [160, 240, 320, 480]
  n_blocks: [4, 8, 16]
fixed: {}              # fields set at every point
```

Unknown keys (of the sweep or of MPCConfig) and bad values are ValueErrors naming the dotted
field; every point's configuration is validated (MPCConfig.__post_init__) before anything runs.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

SEARCHES = ("grid", "random")
_KEYS = ("policy", "scenario", "episodes", "seed", "search", "samples", "sample_seed", "grid",
         "fixed")


def _mpc_fields() -> tuple[str, ...]:
    from merge_agents.mpc.config import MPCConfig

    return tuple(f.name for f in dataclasses.fields(MPCConfig))


def mpc_config_with(policy_spec: str, overrides: dict[str, Any], path: str = "mpc") -> Any:
    """The MPCConfig of ``policy_spec`` (``mpc`` or ``mpc:CONFIG``) with ``overrides`` applied,
    validated like a YAML file (unknown field, bad type or range: ValueError naming it)."""
    from merge_agents.mpc.config import MPCConfig, load_mpc_config
    from merge_agents.registry import split_shield
    from merge_env.config import from_dict

    policy_spec = split_shield(policy_spec)[0]  # mpc:CONFIG+shield sweeps the shielded MPC
    if policy_spec != "mpc" and not policy_spec.startswith("mpc:"):
        raise ValueError(f"MPC overrides need an mpc policy, got {policy_spec!r}")
    base = load_mpc_config(policy_spec.split(":", 1)[1] if ":" in policy_spec else None)
    allowed = _mpc_fields()
    for key in overrides:
        if key not in allowed:
            raise ValueError(f"{path}.{key}: unknown MPC config field "
                             f"(allowed: {', '.join(allowed)})")
    return from_dict(MPCConfig, {**dataclasses.asdict(base), **overrides}, path)


@dataclass(frozen=True)
class SweepSpec:
    policy: str
    scenario: str
    episodes: int
    seed: int
    search: str
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    fixed: tuple[tuple[str, Any], ...] = ()
    samples: int | None = None
    sample_seed: int = 0

    def points(self) -> list[dict[str, Any]]:
        """The overrides of every point, in a fixed order (grid: row-major over ``grid``)."""
        keys = [k for k, _ in self.grid]
        values = [v for _, v in self.grid]
        combos = [dict(zip(keys, c, strict=True)) for c in itertools.product(*values)]
        if self.search == "random":
            assert self.samples is not None
            rng = np.random.default_rng(self.sample_seed)
            combos = [{k: v[int(rng.integers(len(v)))] for k, v in self.grid}
                      for _ in range(self.samples)]
        return [{**dict(self.fixed), **c} for c in combos]


def _err(path: str, msg: str) -> ValueError:
    return ValueError(f"{path}: {msg}")


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep YAML; every point's MPC config is checked here."""
    name = Path(path).stem
    with open(path) as fh:
        raw = yaml.safe_load(fh)
    if not isinstance(raw, dict):
        raise _err(name, "a sweep file must be a mapping")
    for key in raw:
        if key not in _KEYS:
            raise _err(f"{name}.{key}", f"unknown key (allowed: {', '.join(_KEYS)})")
    for key in ("scenario", "episodes", "grid"):
        if key not in raw:
            raise _err(f"{name}.{key}", "missing")
    policy = raw.get("policy", "mpc")
    if not isinstance(policy, str) or not (policy == "mpc" or policy.startswith("mpc:")):
        raise _err(f"{name}.policy", f"must be mpc or mpc:CONFIG, got {policy!r}")
    ints = {"episodes": (1, 100000), "seed": (0, 2**31), "samples": (1, 100000),
            "sample_seed": (0, 2**31)}
    for key, (lo, hi) in ints.items():
        v = raw.get(key)
        if v is not None and not (isinstance(v, int) and not isinstance(v, bool)
                                  and lo <= v <= hi):
            raise _err(f"{name}.{key}", f"must be an integer in [{lo}, {hi}], got {v!r}")
    search = raw.get("search", "grid")
    if search not in SEARCHES:
        raise _err(f"{name}.search", f"must be one of {list(SEARCHES)}, got {search!r}")
    if search == "random" and raw.get("samples") is None:
        raise _err(f"{name}.samples", "required with search: random")
    grid, fixed = raw["grid"], raw.get("fixed") or {}
    if not isinstance(grid, dict) or not grid:
        raise _err(f"{name}.grid", "must be a non-empty mapping of MPC field -> list of values")
    if not isinstance(fixed, dict):
        raise _err(f"{name}.fixed", "must be a mapping of MPC field -> value")
    allowed = _mpc_fields()
    for section, mapping in (("grid", grid), ("fixed", fixed)):
        for key, v in mapping.items():
            if key not in allowed:
                raise _err(f"{name}.{section}.{key}",
                           f"unknown MPC config field (allowed: {', '.join(allowed)})")
            if section == "grid" and (not isinstance(v, list) or not v):
                raise _err(f"{name}.grid.{key}", f"must be a non-empty list, got {v!r}")
    both = set(grid) & set(fixed)
    if both:
        raise _err(f"{name}.fixed.{sorted(both)[0]}", "is also in grid")
    spec = SweepSpec(policy=policy, scenario=str(raw["scenario"]), episodes=raw["episodes"],
                     seed=raw.get("seed", 0), search=search,
                     grid=tuple((k, tuple(v)) for k, v in grid.items()),
                     fixed=tuple(fixed.items()), samples=raw.get("samples"),
                     sample_seed=raw.get("sample_seed", 0))
    for k, point in enumerate(spec.points()):
        mpc_config_with(policy, point, path=f"{name}.point[{k}]({_label(point)})")
    return spec


def _label(point: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in point.items())
