#!/usr/bin/env python
"""Train an RL agent (RightTurn-v2 by default): ``python train.py --config ppo``.

The same as ``merge-env train ...`` (see ``python train.py --help`` and docs/rl-training.md).
"""

from __future__ import annotations

import sys

from merge_eval.cli import run

if __name__ == "__main__":
    sys.argv[1:1] = ["train"]
    run()
