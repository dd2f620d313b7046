#!/usr/bin/env python
"""Train an RL agent on merge_env/RightTurn-v0: ``python train.py --config ppo``.

The same as ``merge-env train ...`` (see ``python train.py --help`` and docs/rl-training.md).
"""

from __future__ import annotations

import sys

from merge_eval.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
