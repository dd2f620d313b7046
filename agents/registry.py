"""Build any policy from a short spec: ``mpc``, ``pdm``, ``rule``, ``idle``, ``random``, a
shipped RL model by name (``ppo``, ``sac``: ``models/NAME.zip``, found in a wheel too) or a
model path.

``mpc:CONFIG`` selects an MPC configuration by name (``configs/mpc/CONFIG.yaml``, e.g.
``mpc:paper-symmetric``) or YAML path; plain ``mpc`` is ``mpc:safe`` (``configs/mpc/safe.yaml``:
the paper's NMPC inside the gap decision, the tracker and the safety core) and ``mpc:paper``
the paper's plain NMPC (``configs/mpc/paper.yaml``, for reproduction). Likewise
``pdm:CONFIG`` (``configs/pdm/CONFIG.yaml``); plain ``pdm`` is ``configs/pdm/default.yaml``.

``<spec>+shield`` (``ppo+shield``, ``rule+shield``, ``mpc:CONFIG+shield``, ...) wraps any of
them in the fail-safe shield (merge_agents.shield, docs/model.md §9). This module is the one
owner of the spec grammar: evaluate, compare, robustness, sweep and the Python API call it.

Heavy back ends (the MPC's solver, torch for RL) are imported only when asked for, so the
evaluation tools start fast and work before those agents are installed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from merge_agents.base import Policy
from merge_env.dynamics import VehicleParams
from merge_env.resources import shipped_model, shipped_model_names
from merge_env.road_map import RoadMap

POLICY_NAMES = ("mpc", "pdm", "rule", "idle", "random")


def is_model_path(spec: str) -> bool:
    """True if ``spec`` names a file rather than a built-in policy."""
    return spec not in POLICY_NAMES and (
        "/" in spec or "\\" in spec or spec.endswith((".zip", ".pt", ".pth")) or Path(spec).exists()
    )


MPC_PREFIX = "mpc:"  # ``mpc:CONFIG``: this module is the one owner of that grammar
# The configuration plain ``mpc`` names: the safe MPC (docs/mpc-design.md). ``mpc:safe`` stays
# an explicit name for it.
DEFAULT_MPC_CONFIG = "safe"


def is_mpc_spec(spec: str) -> bool:
    """True for ``mpc`` and ``mpc:CONFIG``."""
    return spec == "mpc" or spec.startswith(MPC_PREFIX)


def mpc_config_name(spec: str) -> str | None:
    """The CONFIG of an ``mpc:CONFIG`` spec (:data:`DEFAULT_MPC_CONFIG` for plain ``mpc``),
    shielded or not (``mpc:CONFIG+shield`` sweeps the shielded MPC); ValueError for a spec that
    is not an MPC's."""
    spec = split_shield(spec)[0]
    if not is_mpc_spec(spec):
        raise ValueError(f"MPC overrides need an mpc policy, got {spec!r}")
    return spec[len(MPC_PREFIX):] if spec.startswith(MPC_PREFIX) else DEFAULT_MPC_CONFIG


def _pdm_config_of(spec: str) -> str | None:
    """The CONFIG of a ``pdm:CONFIG`` spec (None for plain ``pdm``)."""
    return spec.split(":", 1)[1] if spec.startswith("pdm:") else None


def split_shield(spec: str) -> tuple[str, bool]:
    """The wrapped spec and whether ``spec`` asks for the shield (``"ppo+shield"`` ->
    ``("ppo", True)``)."""
    from merge_agents.shield import split_shield_spec

    return split_shield_spec(spec)


def check_policy_spec(spec: str) -> None:
    """Raise ValueError naming ``spec`` if it is neither a known policy nor an existing file
    (optionally with the ``+shield`` suffix)."""
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"policy spec must be a non-empty string, got {spec!r}")
    inner, shielded = split_shield(spec)
    if shielded:
        if not inner or inner.endswith("+shield"):
            raise ValueError(f"policy {spec!r}: '+shield' wraps one policy spec, e.g. "
                             "'ppo+shield'")
        try:
            check_policy_spec(inner)
        except ValueError as exc:
            raise ValueError(f"policy {spec!r}: {exc}") from None
        return
    if "+" in spec and not Path(spec).exists():
        raise ValueError(f"policy {spec!r}: the only suffix is '+shield' (e.g. 'ppo+shield')")
    if spec in POLICY_NAMES:
        return
    if shipped_model(spec) is not None:
        from merge_agents.rl import require_rl_extra

        require_rl_extra(f"the shipped model {spec!r}")
        return
    if spec.startswith(MPC_PREFIX):
        from merge_agents.mpc import load_mpc_config

        load_mpc_config(mpc_config_name(spec))  # raises ValueError naming a bad config
        return
    if spec.startswith("pdm:"):
        from merge_agents.pdm.config import load_pdm_config

        load_pdm_config(_pdm_config_of(spec))  # raises ValueError naming a bad config
        return
    if is_model_path(spec):
        if not Path(spec).exists():
            raise ValueError(f"policy model file not found: {spec}")
        from merge_agents.rl import require_rl_extra

        require_rl_extra(f"the RL model {spec!r}")  # MissingExtraError (an ImportError)
        return
    names = ", ".join((*POLICY_NAMES, *shipped_model_names()))
    raise ValueError(f"unknown policy {spec!r} (allowed: {names} "
                     "or a path to a trained RL model)")


def make_policy(spec: str, road_map: RoadMap, seed: int = 0,
                vehicle: VehicleParams | None = None, *, env_config: Any = None,
                traffic: Any = None, inner: Policy | None = None) -> Policy:
    """A fresh policy for ``spec``; ``seed`` seeds stochastic policies (``random``).
    ``vehicle`` is the env's car (its command bounds and geometry; default the paper's).
    A ``+shield`` spec needs the env's ``EnvConfig`` (``env_config``: its car, step and sensors;
    default the default world's) and the scenario's ``TrafficConfig`` (``traffic``: the noise
    model the occupancy follows; default the paper's); ``inner`` is an already built policy to
    shield (e.g. an MPC with overrides)."""
    check_policy_spec(spec)
    base_spec, shielded = split_shield(spec)
    if shielded:
        from merge_agents.shield import ShieldedPolicy
        from merge_env.config import load_env_config
        from merge_env.registration import DEFAULT_ENV_ID, ENV_IDS

        cfg = (env_config if env_config is not None
               else load_env_config(None, ENV_IDS.index(DEFAULT_ENV_ID)))
        wrapped = inner if inner is not None else make_policy(
            base_spec, road_map, seed, vehicle=vehicle or cfg.vehicle, env_config=cfg,
            traffic=traffic)
        return ShieldedPolicy(wrapped, cfg, traffic, road_map=road_map)
    if spec == "rule":
        from merge_agents.rule import RulePolicy

        return RulePolicy(road_map, vehicle=vehicle, env_config=env_config, traffic=traffic)
    if spec == "idle":
        from merge_agents.base import IdlePolicy

        return IdlePolicy(road_map)
    if spec == "random":
        from merge_agents.base import RandomPolicy

        return RandomPolicy(road_map, seed=seed)
    if is_mpc_spec(spec):
        from merge_agents.mpc import MPCPolicy

        return MPCPolicy(road_map=road_map, config=mpc_config_name(spec), vehicle=vehicle,
                         env_config=env_config, traffic=traffic)
    if spec == "pdm" or spec.startswith("pdm:"):
        from merge_agents.pdm import PDMPolicy

        tracker = None
        if env_config is not None:  # forecast: kalman filters with this env's sensor noise
            from merge_env.perception import TrackerConfig

            tracker = TrackerConfig.from_env(env_config, traffic)
        return PDMPolicy(road_map=road_map, config=_pdm_config_of(spec), vehicle=vehicle,
                         tracker=tracker)
    from merge_agents.rl import load_rl_policy

    shipped = shipped_model(spec)
    return load_rl_policy(str(shipped) if shipped is not None else spec)


def policy_label(spec: str) -> str:
    """Short name for tables and legends (a model path becomes its file stem)."""
    base_spec, shielded = split_shield(spec)
    if shielded:
        return policy_label(base_spec) + "+shield"
    if (spec in POLICY_NAMES or is_mpc_spec(spec) or spec.startswith("pdm:")
            or shipped_model(spec) is not None):
        return spec
    return Path(spec).stem
