"""merge_env: the Huang & Panagou (ACC 2017) right-turn / merge benchmark for Gymnasium.

``import merge_env`` registers the environment ids (all in :mod:`merge_env.registration`):
``merge_env/RightTurn-v0`` (the paper's model) and ``merge_env/RightTurn-v1`` (the benchmark).
"""

from pathlib import Path

from merge_env.numba_cache import purge_stale_cache

purge_stale_cache(Path(__file__).parent)

from merge_env.actions import ActionMap  # noqa: E402
from merge_env.config import (  # noqa: E402
    EnvConfig,
    RewardConfig,
    Scenario,
    TargetSpec,
    TrafficConfig,
    load_scenario,
    scenario_names,
)
from merge_env.dynamics import VehicleParams  # noqa: E402
from merge_env.env import RightTurnEnv  # noqa: E402
from merge_env.observation import DecodedObservation, decode_observation  # noqa: E402
from merge_env.registration import ENV_IDS, register_envs  # noqa: E402

register_envs()

__all__ = [
    "ENV_IDS",
    "ActionMap",
    "DecodedObservation",
    "EnvConfig",
    "RewardConfig",
    "RightTurnEnv",
    "Scenario",
    "TargetSpec",
    "TrafficConfig",
    "VehicleParams",
    "decode_observation",
    "load_scenario",
    "scenario_names",
]
__version__ = "0.1.0"
