"""Measured training throughput (``train.py --config ppo --benchmark STEPS``)."""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from merge_eval.training.config import TrainConfig
from merge_eval.training.envs import make_vec_env
from merge_eval.training.loop import train


def benchmark_throughput(cfg: TrainConfig, steps: int,
                         vec_envs: tuple[str, ...] = ("dummy", "subproc")) -> dict[str, Any]:
    """Measured env steps/s of ``cfg``'s training (no evaluation, no checkpoints) and of the
    bare vec env under random actions, for each vec env class. Nothing is kept on disk."""
    results: dict[str, Any] = {"algo": cfg.algo, "env_id": cfg.env.id, "n_envs": cfg.n_envs,
                               "steps": steps, "shield": cfg.shield.enabled,
                               "cpus": os.cpu_count(),
                               "load_avg_before": os.getloadavg()[0]}
    for kind in vec_envs:
        c = cfg.replace(vec_env=kind, n_timesteps=steps, checkpoint_freq=10**10,
                        eval=dataclasses.replace(cfg.eval, freq=0), max_minutes=None)
        venv = make_vec_env(c, c.seed)
        try:
            venv.reset()
            rng = np.random.default_rng(0)
            n_vec = max(1, steps // (2 * c.n_envs))
            acts = rng.uniform(-1, 1, size=(n_vec, c.n_envs, 2)).astype(np.float32)
            t = time.perf_counter()
            for a in acts:
                venv.step(a)
            env_sps = n_vec * c.n_envs / (time.perf_counter() - t)
        finally:
            venv.close()
        with tempfile.TemporaryDirectory() as tmp:
            summary = train(c, Path(tmp) / "run", quiet=True)
        results[kind] = {"env_only_steps_per_s": round(env_sps, 1),
                         "train_steps_per_s": summary["steps_per_s"]}
    return results
