"""The training callback: curriculum updates, progress lines, periodic evaluation (best/),
checkpoints and the wall-clock budget, as one stable-baselines3 ``BaseCallback``.

Importing this module imports stable-baselines3 (and torch); the training loop imports it
only when it trains, so loading or validating a config stays fast.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from merge_agents.rl import normalize_stats
from merge_env.config import load_scenario
from merge_eval.training.config import TrainConfig
from merge_eval.training.rundir import (
    save_checkpoint,
    save_policy_dir,
    vec_normalize_of,
    write_eval_csv,
)
from merge_eval.training.validation import evaluate_with_nonreactive, selection_score

RATE_KEYS = ("success", "collision", "offroad", "timeout")
EPISODE_WINDOW = 100  # rollout rates are over the last this many finished training episodes


class TrainingCallback(BaseCallback):
    """Checkpoints, the evaluation callback, episode stats and steps_per_s.

    ``eval_rows`` (the rows of ``eval.csv`` so far) and ``best_score`` (of ``best/``) carry
    over from a resumed checkpoint; the loop reads both back after ``learn``."""

    def __init__(self, cfg: TrainConfig, run_dir: Path, log: Callable[[str], None],
                 session_start_step: int, eval_rows: list[dict[str, Any]] | None = None,
                 best_score: float = -math.inf) -> None:
        super().__init__()
        self.cfg, self.run_dir, self.log = cfg, Path(run_dir), log
        self.session_start_step = session_start_step
        self.eval_rows: list[dict[str, Any]] = list(eval_rows or [])
        self.best_score = best_score
        self.t0 = time.perf_counter()
        self.last_log_t = self.t0
        self.last_log_step = session_start_step
        self.eval_time = 0.0
        self.next_ckpt = (session_start_step // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq
        f = cfg.eval.freq
        self.next_eval = (session_start_step // f + 1) * f if f else None
        self.episodes: list[dict[str, float]] = []
        self.stopped_by_budget = False
        self.next_curriculum = session_start_step
        self.margin: float | None = None
        self.traffic_count: int | None = None
        self._random_traffic = load_scenario(cfg.env.scenario).random_traffic

    # ---- curriculum
    def _curriculum(self, n: int) -> None:
        cfg, cur = self.cfg, self.cfg.curriculum
        m = cur.margin(n, cfg.env.env_config.offroad_margin)
        if m != self.margin:
            self.training_env.env_method("set_offroad_margin", m)
            self.margin = m
        self.logger.record("train/offroad_margin", m)
        rt = self._random_traffic
        if cur.traffic_count_start is not None and rt is not None:
            c = cur.traffic_count(n, rt.count)
            if c != self.traffic_count:
                self.training_env.env_method("set_traffic_count", c)
                self.traffic_count = c
            self.logger.record("train/traffic_count", c)
        self.next_curriculum = (n // cur.update_every + 1) * cur.update_every

    def _on_training_start(self) -> None:
        self._curriculum(self.num_timesteps)

    # ---- per step
    def _on_step(self) -> bool:
        cfg = self.cfg
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for i, info in enumerate(infos):
            ep = info.get("episode")
            if ep is not None or (i < len(dones) and dones[i]):
                if ep is not None:
                    self.episodes.append({
                        "r": float(ep["r"]), "l": float(ep["l"]),
                        "success": float(info.get("success", False)),
                        "collision": float(info.get("collision", False)),
                        "offroad": float(info.get("offroad", False)),
                        "timeout": float(info.get("TimeLimit.truncated", False)
                                         or not (info.get("success") or info.get("collision")
                                                 or info.get("offroad"))),
                    })
        self.episodes = self.episodes[-2 * EPISODE_WINDOW:]
        n = self.num_timesteps
        if n >= self.next_curriculum:
            self._curriculum(n)
        now = time.perf_counter()
        if now - self.last_log_t >= cfg.log_interval_s:
            self._log_progress(now)
        if self.next_eval is not None and n >= self.next_eval:
            self.evaluate()
            self.next_eval = (n // cfg.eval.freq + 1) * cfg.eval.freq
        if n >= self.next_ckpt:
            self.save_checkpoint()
            self.next_ckpt = (n // cfg.checkpoint_freq + 1) * cfg.checkpoint_freq
        if cfg.max_minutes is not None and (now - self.t0) > 60.0 * cfg.max_minutes:
            self.log(f"step {n} wall-clock budget of {cfg.max_minutes} min reached: stopping")
            self.stopped_by_budget = True
            return False
        return True

    def steps_per_s(self, now: float | None = None) -> float:
        now = time.perf_counter() if now is None else now
        wall = now - self.t0
        return (self.num_timesteps - self.session_start_step) / wall if wall > 0 else 0.0

    def _rollout_rates(self) -> dict[str, float]:
        last = self.episodes[-EPISODE_WINDOW:]
        return {k: float(np.mean([e[k] for e in last])) for k in RATE_KEYS} if last else {}

    def _log_progress(self, now: float) -> None:
        n = self.num_timesteps
        window = (n - self.last_log_step) / max(now - self.last_log_t, 1e-9)
        sps = self.steps_per_s(now)
        self.logger.record("train/steps_per_s", sps)
        self.logger.record("train/steps_per_s_window", window)
        msg = f"step {n} steps_per_s {sps:.0f} (window {window:.0f})"
        if self.cfg.curriculum.offroad_margin_start is not None:
            msg += f" offroad_margin {self.margin:.2f}"
        if self.traffic_count is not None:
            msg += f" traffic_count {self.traffic_count}"
        if self.episodes:
            for k, v in self._rollout_rates().items():
                self.logger.record(f"rollout/{k}_rate", v)
                msg += f" {k} {v:.2f}"
            last = self.episodes[-EPISODE_WINDOW:]
            msg += f" ep_rew {np.mean([e['r'] for e in last]):.2f}"
        self.log(msg)
        self.last_log_t, self.last_log_step = now, n

    def _on_rollout_end(self) -> None:
        for k, v in self._rollout_rates().items():
            self.logger.record(f"rollout/{k}_rate", v)
        self.logger.record("train/steps_per_s", self.steps_per_s())

    # ---- evaluation
    def evaluate(self) -> None:
        """Deterministic episodes of the current policy and normalisation on the eval seeds:
        a row of eval.csv, TensorBoard ``eval/*``, and best/ when the score improves."""
        from merge_agents.rl import RLPolicy

        cfg = self.cfg
        t = time.perf_counter()
        vn = vec_normalize_of(self.model)
        policy = RLPolicy(self.model, normalize_stats(vn), name=cfg.algo)
        seeds = range(cfg.eval.seed_start, cfg.eval.seed_start + cfg.eval.episodes)
        res = evaluate_with_nonreactive(policy, cfg.eval.scenario or cfg.env.scenario, seeds,
                                        cfg.env.env_config, cfg.env.id, cfg.eval.nonreactive)
        dt = time.perf_counter() - t
        self.eval_time += dt
        n = self.num_timesteps
        row = {"step": n, "wall_s": round(time.perf_counter() - self.t0, 2),
               "success_rate": res["success_rate"], "collision_rate": res["collision_rate"],
               "offroad_rate": res["offroad_rate"], "timeout_rate": res["timeout_rate"],
               "min_eta_mean": res["min_eta_mean"], "min_eta_median": res["min_eta_median"],
               "time_to_goal_s_mean": res["time_to_goal_s_mean"],
               "return_mean": res["return_mean"], "score_mean": res["score_mean"],
               "comfortable_rate": res["comfortable_rate"],
               "speeding_s_mean": res["speeding_s_mean"]}
        for k in ("nonreactive_success_rate", "nonreactive_collision_rate",
                  "nonreactive_score_mean"):
            if k in res:
                row[k] = res[k]
        row["selection_score"] = selection_score(res)
        row["eval_s"] = round(dt, 2)
        self.eval_rows.append(row)
        write_eval_csv(self.run_dir / "eval.csv", self.eval_rows)
        for k in ("success_rate", "collision_rate", "offroad_rate", "timeout_rate",
                  "return_mean", "score_mean", "comfortable_rate", "speeding_s_mean"):
            self.logger.record(f"eval/{k}", res[k])
        if res["min_eta_mean"] is not None:
            self.logger.record("eval/min_eta", res["min_eta_mean"])
            self.logger.record("eval/min_eta_median", res["min_eta_median"])
        score = selection_score(res)
        best = score > self.best_score
        if best:
            self.best_score = score
            save_policy_dir(self.model, cfg, self.run_dir / "best",
                            {"eval": row, "score": score})
        self.log(f"step {n} eval success {res['success_rate']:.3f} collision "
                 f"{res['collision_rate']:.3f} offroad {res['offroad_rate']:.3f} timeout "
                 f"{res['timeout_rate']:.3f} min_eta {res['min_eta_mean']} return "
                 f"{res['return_mean']:.2f} comfortable {res['comfortable_rate']:.3f} "
                 f"speeding_s {res['speeding_s_mean']:.2f}"
                 + (f" nonreactive success {res['nonreactive_success_rate']:.3f} collision "
                    f"{res['nonreactive_collision_rate']:.3f}" if "nonreactive_score_mean" in res
                    else "")
                 + f" score {row['selection_score']:.3f}"
                 f"{' (new best)' if best else ''} [{dt:.1f}s]")
        self.logger.dump(n)

    # ---- checkpoints
    def save_checkpoint(self) -> Path:
        return save_checkpoint(self.model, self.cfg, self.run_dir, self.eval_rows,
                               self.best_score, self.log)
