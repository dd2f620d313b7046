"""Build any policy from a short spec: ``mpc``, ``pdm``, ``rule``, ``idle``, ``random``, a
shipped RL model by name (``ppo``, ``sac``: ``models/NAME.zip``, found in a wheel too) or a
model path.

``mpc:CONFIG`` selects an MPC configuration by name (``configs/mpc/CONFIG.yaml``, e.g.
``mpc:paper-symmetric``) or YAML path; plain ``mpc`` is ``configs/mpc/paper.yaml``. Likewise
``pdm:CONFIG`` (``configs/pdm/CONFIG.yaml``); plain ``pdm`` is ``configs/pdm/default.yaml``.

Heavy back ends (the MPC's solver, torch for RL) are imported only when asked for, so the
evaluation tools start fast and work before those agents are installed.
"""

from __future__ import annotations

from pathlib import Path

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


def is_mpc_spec(spec: str) -> bool:
    """True for ``mpc`` and ``mpc:CONFIG``."""
    return spec == "mpc" or spec.startswith(MPC_PREFIX)


def mpc_config_name(spec: str) -> str | None:
    """The CONFIG of an ``mpc:CONFIG`` spec (None for plain ``mpc``); ValueError for a spec
    that is not an MPC's."""
    if not is_mpc_spec(spec):
        raise ValueError(f"MPC overrides need an mpc policy, got {spec!r}")
    return spec[len(MPC_PREFIX):] if spec.startswith(MPC_PREFIX) else None


def _pdm_config_of(spec: str) -> str | None:
    """The CONFIG of a ``pdm:CONFIG`` spec (None for plain ``pdm``)."""
    return spec.split(":", 1)[1] if spec.startswith("pdm:") else None


def check_policy_spec(spec: str) -> None:
    """Raise ValueError naming ``spec`` if it is neither a known policy nor an existing file."""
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
                vehicle: VehicleParams | None = None) -> Policy:
    """A fresh policy for ``spec``; ``seed`` seeds stochastic policies (``random``).
    ``vehicle`` is the env's car (its command bounds and geometry; default the paper's)."""
    check_policy_spec(spec)
    if spec == "rule":
        from merge_agents.rule import RulePolicy

        return RulePolicy(road_map, vehicle=vehicle)
    if spec == "idle":
        from merge_agents.base import IdlePolicy

        return IdlePolicy(road_map)
    if spec == "random":
        from merge_agents.base import RandomPolicy

        return RandomPolicy(road_map, seed=seed)
    if is_mpc_spec(spec):
        from merge_agents.mpc import MPCPolicy

        return MPCPolicy(road_map=road_map, config=mpc_config_name(spec), vehicle=vehicle)
    if spec == "pdm" or spec.startswith("pdm:"):
        from merge_agents.pdm import PDMPolicy

        return PDMPolicy(road_map=road_map, config=_pdm_config_of(spec), vehicle=vehicle)
    from merge_agents.rl import load_rl_policy

    shipped = shipped_model(spec)
    return load_rl_policy(str(shipped) if shipped is not None else spec)


def policy_label(spec: str) -> str:
    """Short name for tables and legends (a model path becomes its file stem)."""
    if (spec in POLICY_NAMES or is_mpc_spec(spec) or spec.startswith("pdm:")
            or shipped_model(spec) is not None):
        return spec
    return Path(spec).stem
