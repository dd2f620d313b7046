"""The one place where environment ids are registered (versioned, Gymnasium style)."""

from __future__ import annotations

import gymnasium as gym

RIGHT_TURN_V0 = "merge_env/RightTurn-v0"
ENV_IDS = (RIGHT_TURN_V0,)


def register_envs() -> None:
    if RIGHT_TURN_V0 not in gym.registry:
        gym.register(id=RIGHT_TURN_V0, entry_point="merge_env.env:RightTurnEnv",
                     kwargs={"scenario": "paper-1"})
