"""The one place where environment ids are registered (versioned, Gymnasium style).

* ``RIGHT_TURN_V0``: the paper's model (reproduction).
* ``RIGHT_TURN_V1``: the physically honest world (docs/model.md §8) at the paper's 35 m sight
  line, kept unchanged for comparison with earlier results.
* ``RIGHT_TURN_V2``: v1's physics with a 150 m sight line, every target in the observation and
  targets that brake within friction (docs/world-v2.md): the benchmark, the default
  of every tool.

An id's index in :data:`ENV_IDS` is its ``version`` (RightTurnEnv, merge_env.config).
"""

from __future__ import annotations

import warnings

import gymnasium as gym

RIGHT_TURN_V0 = "merge_env/RightTurn-v0"
RIGHT_TURN_V1 = "merge_env/RightTurn-v1"
RIGHT_TURN_V2 = "merge_env/RightTurn-v2"
ENV_IDS = (RIGHT_TURN_V0, RIGHT_TURN_V1, RIGHT_TURN_V2)
DEFAULT_ENV_ID = RIGHT_TURN_V2


def register_envs() -> None:
    # Gymnasium reads a higher version as an upgrade and warns on every make of v0 and v1;
    # here neither is deprecated: v0 is the paper's world, v1 the earlier results' one.
    warnings.filterwarnings("ignore", message=r".*RightTurn-v[01] is out of date",
                            category=DeprecationWarning)
    for version, env_id in enumerate(ENV_IDS):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="merge_env.env:RightTurnEnv",
                         kwargs={"scenario": "paper-1", "version": version})
