"""The training loop: a new run or a resumed one (``--resume RUN``), one session at a time.

A run that died (even under ``kill -9``) continues from its newest checkpoint: the step count,
the normalisation statistics and, for SAC/TD3, the replay buffer are loaded, ``eval.csv`` rows
after the checkpoint are dropped, and the envs are seeded with ``seed + step``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from merge_agents.rl import algo_class
from merge_eval.io import write_json_atomic, write_text_atomic
from merge_eval.training.config import OFF_POLICY, TrainConfig, dump_config, load_run_config
from merge_eval.training.envs import make_vec_env, wrap_normalize
from merge_eval.training.models import build_model, set_initial_action, warm_start
from merge_eval.training.rundir import (
    TrainLog,
    command_record,
    latest_checkpoint,
    read_eval_csv,
    save_checkpoint,
    save_policy_dir,
    vec_normalize_of,
)


def _session_config(cfg: TrainConfig | None, run_dir: Path, resume: bool
                    ) -> tuple[TrainConfig, tuple[Path, dict[str, Any]] | None]:
    """The config this session runs and, on resume, the checkpoint it starts from."""
    if resume:
        if not (run_dir / "config.yaml").exists():
            raise ValueError(f"--resume {run_dir}: no config.yaml there (not a training run)")
        saved = load_run_config(run_dir)
        if cfg is not None and cfg != saved:
            raise ValueError(f"--resume {run_dir}: the given config differs from the run's "
                             f"config.yaml (resume uses the run's own config)")
        return saved, latest_checkpoint(run_dir)
    if cfg is None:
        raise ValueError("train: a config is required unless resuming")
    if (run_dir / "config.yaml").exists():
        raise ValueError(f"run directory {run_dir} already holds a run; use --resume {run_dir} "
                         f"or a new directory")
    return cfg, None


def train(cfg: TrainConfig | None, run_dir: str | Path, *, resume: bool = False,
          n_timesteps: int | None = None, max_minutes: float | None = None,
          argv: list[str] | None = None,
          quiet: bool = False) -> dict[str, Any]:
    """Train (or, with ``resume``, continue) one run in ``run_dir``; returns the summary.

    With ``resume`` the run's own ``config.yaml`` is used (``cfg`` must be None or equal) and
    training continues from the newest checkpoint; ``n_timesteps`` may raise the total and
    ``max_minutes`` bounds this session's wall time."""
    import torch
    from stable_baselines3.common.logger import configure

    # Imported here: the callback module imports stable-baselines3 at its top.
    from merge_eval.training.callbacks import TrainingCallback

    run_dir = Path(run_dir)
    cfg, ckpt = _session_config(cfg, run_dir, resume)
    if n_timesteps is not None:
        cfg = cfg.replace(n_timesteps=n_timesteps)
    if max_minutes is not None:
        cfg = cfg.replace(max_minutes=max_minutes)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run_dir / "config.yaml", dump_config(cfg))
    log = TrainLog(run_dir / "train.log", quiet=quiet)

    torch.set_num_threads(cfg.torch_threads)
    start_step = 0
    eval_rows: list[dict[str, Any]] = []
    best_score = -math.inf
    if ckpt is not None:
        path, meta = ckpt
        start_step = int(meta["num_timesteps"])
        bs = meta.get("best_score")
        best_score = float(bs) if bs is not None else -math.inf
        # evaluations after the checkpoint belong to the lost future: drop them
        eval_rows = [r for r in read_eval_csv(run_dir / "eval.csv") if r["step"] <= start_step]
    session = len(list(run_dir.glob("command*.json")))
    write_json_atomic(run_dir / f"command-{session}.json",
                      command_record(argv, start_step if resume else None))
    # the env stream after a resume must not replay the first episodes
    venv = make_vec_env(cfg, cfg.seed + start_step)
    if ckpt is not None:
        path, _ = ckpt
        venv = wrap_normalize(cfg, venv, path / "vecnormalize.pkl")
        model = algo_class(cfg.algo).load(str(path / "model.zip"), env=venv, device=cfg.device)
        if cfg.algo in OFF_POLICY:
            rb = path / "replay_buffer.pkl"
            if not rb.exists():
                raise ValueError(f"checkpoint {path} has no replay_buffer.pkl")
            model.load_replay_buffer(str(rb))
        log(f"resumed from {path.name} at step {start_step}"
            + (f" with a replay buffer of {model.replay_buffer.size()} transitions"
               if cfg.algo in OFF_POLICY else ""))
    else:
        venv = wrap_normalize(cfg, venv, None)
        model = build_model(cfg, venv)
        if cfg.init_from is not None:
            info = warm_start(model, vec_normalize_of(model), cfg.init_from, cfg.algo)
            log(f"warm start from {info['init_from']} ({info['source_steps']} steps; inputs "
                f"{info['inputs'][0]} -> {info['inputs'][1]}, widened {info['widened']})")
        elif cfg.initial_action is not None:
            set_initial_action(model, cfg.algo, cfg.initial_action)
        if resume:
            log("resume: no checkpoint yet, starting from step 0")
        else:
            log(f"new run {cfg.algo} seed {cfg.seed} n_envs {cfg.n_envs} ({cfg.vec_env})")
    logdir = run_dir / "logs" / f"session_{session}"
    model.set_logger(configure(str(logdir), ["csv", "tensorboard"]))
    cb = TrainingCallback(cfg, run_dir, log, start_step, eval_rows, best_score)
    remaining = cfg.n_timesteps - start_step
    t0 = time.perf_counter()
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=False,
                        log_interval=1 if cfg.algo == "ppo" else 10, progress_bar=False)
        wall = time.perf_counter() - t0
        eval_time = cb.eval_time
        steps = int(model.num_timesteps) - start_step
        final_ckpt = save_checkpoint(model, cfg, run_dir, cb.eval_rows, cb.best_score, log)
        complete = model.num_timesteps >= cfg.n_timesteps
        save_policy_dir(model, cfg, run_dir / "final")
        if cfg.eval.freq and (not cb.eval_rows or cb.eval_rows[-1]["step"] < model.num_timesteps):
            cb.evaluate()
        summary = {
            "algo": cfg.algo, "seed": cfg.seed, "num_timesteps": int(model.num_timesteps),
            "n_timesteps": cfg.n_timesteps, "complete": bool(complete),
            "stopped_by_budget": cb.stopped_by_budget,
            "session_start_step": start_step, "session_steps": steps,
            "session_wall_s": round(wall, 2),
            "steps_per_s": round(steps / wall, 1) if wall > 0 else None,
            "steps_per_s_excluding_eval": (round(steps / (wall - eval_time), 1)
                                           if wall - eval_time > 0 else None),
            "last_checkpoint": final_ckpt.name,
            "best_score": cb.best_score if math.isfinite(cb.best_score) else None,
            "last_eval": cb.eval_rows[-1] if cb.eval_rows else None,
        }
        log(f"done: step {model.num_timesteps} steps_per_s {summary['steps_per_s']} "
            f"(excluding eval {summary['steps_per_s_excluding_eval']}) wall {wall:.0f}s")
        write_json_atomic(run_dir / "summary.json", summary)
        return summary
    finally:
        venv.close()
