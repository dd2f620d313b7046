"""merge_env: the Huang & Panagou (ACC 2017) right-turn / merge benchmark for Gymnasium.

``import merge_env`` registers the environment ids (all in :mod:`merge_env.registration`).
"""

from merge_env.config import (
    EnvConfig,
    RewardConfig,
    Scenario,
    TargetSpec,
    TrafficConfig,
    load_scenario,
    scenario_names,
)
from merge_env.dynamics import VehicleParams
from merge_env.env import RightTurnEnv
from merge_env.observation import DecodedObservation, decode_observation
from merge_env.registration import ENV_IDS, register_envs

register_envs()

__all__ = [
    "ENV_IDS",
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
