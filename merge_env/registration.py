"""The one place where environment ids are registered (versioned, Gymnasium style).

* ``RIGHT_TURN_V0``: the paper's model (reproduction).
* ``RIGHT_TURN_V1``: the benchmark's physically honest world (docs/model.md §8), the default of
  the evaluation tools.
"""

from __future__ import annotations

import warnings

import gymnasium as gym

RIGHT_TURN_V0 = "merge_env/RightTurn-v0"
RIGHT_TURN_V1 = "merge_env/RightTurn-v1"
ENV_IDS = (RIGHT_TURN_V0, RIGHT_TURN_V1)
DEFAULT_ENV_ID = RIGHT_TURN_V1


def register_envs() -> None:
    # Gymnasium reads a higher version as an upgrade and warns on every make of v0; here v0 is
    # not deprecated but the paper's world, kept for reproduction. Silence only that message.
    warnings.filterwarnings("ignore", message=r".*RightTurn-v0 is out of date",
                            category=DeprecationWarning)
    for version, env_id in enumerate(ENV_IDS):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="merge_env.env:RightTurnEnv",
                         kwargs={"scenario": "paper-1", "version": version})
