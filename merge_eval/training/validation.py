"""Scoring a policy during and after training, through the evaluation module's episode runner
(:func:`merge_eval.evaluation.episode.run_episode`,
:func:`merge_eval.evaluation.runner.prepare_policy`) and summary
(:func:`merge_eval.evaluation.fanout.summarize`): training's numbers are the benchmark's.

The callback and the export use the same :func:`headline` figures and :func:`selection_score`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from merge_env.config import EnvConfig
from merge_eval.training.config import DEFAULT_ENV_ID, load_run_config

VALIDATION_SEED_START = 200_000  # validation seeds: neither the eval callback's nor 0..199


def evaluate_suite(policy: Any, scenario: str, seeds: list[int] | range,
                   env_config: EnvConfig | None = None,
                   env_id: str = DEFAULT_ENV_ID) -> dict[str, Any]:
    """Run ``policy`` on ``scenario`` for each seed and summarise the episodes.

    Returns ``{"summary": evaluation.summarize(...), "headline": headline(...), "episodes":
    [record, ...]}``. Unlike ``evaluation.EpisodeRunner`` (which builds the benchmark env from
    a policy spec) this takes a live policy and the training env's id and ``env_config``, so
    the callback's returns are in the training reward's units; the episode loop and the
    summary are the evaluation module's own."""
    import gymnasium as gym

    import merge_env  # noqa: F401  (registers the env ids)
    from merge_eval.evaluation.episode import run_episode
    from merge_eval.evaluation.fanout import summarize
    from merge_eval.evaluation.runner import prepare_policy

    env = gym.make(env_id, scenario=scenario, env_config=env_config)
    records = []
    try:
        for s in seeds:
            prepare_policy(policy, int(s))
            rec, _ = run_episode(env, policy, int(s))
            records.append(rec)
    finally:
        env.close()
    summary = summarize(records)
    return {"summary": summary, "headline": headline(summary, records), "episodes": records}


def headline(summary: dict[str, Any], records: list[dict[str, Any]]) -> dict[str, Any]:
    """The flat figures of ``eval.csv``, TensorBoard ``eval/*`` and ``validation.json``, read
    from the evaluation summary (plus the median min_eta, which it does not carry)."""
    rates, means = summary["rates"], summary["means"]
    etas = [r["min_eta"] for r in records if r["min_eta"] is not None]
    return {
        "episodes": summary["episodes"],
        "success_rate": rates["success"]["rate"],
        "collision_rate": rates["collision"]["rate"],
        "offroad_rate": rates["offroad"]["rate"],
        "timeout_rate": rates["timeout"]["rate"],
        "min_eta_mean": means["min_eta"]["mean"],
        "min_eta_median": float(np.median(etas)) if etas else None,
        "time_to_goal_s_mean": means["time_to_goal_s"]["mean"],
        "return_mean": means["return"]["mean"],
        "steps_mean": means["steps"]["mean"],
        # what the v1 reward's rule terms aim at (docs/reward.md)
        "score_mean": means["score"]["mean"],
        "comfortable_rate": rates["comfortable"]["rate"],
        "speeding_s_mean": means["speeding_s"]["mean"],
    }


def selection_score(head: dict[str, Any]) -> float:
    """What best/ and the export's choice maximise: the benchmark's mean episode score
    (docs/metrics.md; issue 21: by the score, not by success - 2 * collision). With a
    ``nonreactive`` suite beside it, the mean over both sets of episodes."""
    nr = head.get("nonreactive_score_mean")
    return head["score_mean"] if nr is None else 0.5 * (head["score_mean"] + nr)


def evaluate_with_nonreactive(policy: Any, scenario: str, seeds: list[int] | range,
                              env_config: EnvConfig | None, env_id: str,
                              nonreactive: bool) -> dict[str, Any]:
    """:func:`evaluate_suite`'s headline, plus (``nonreactive``) the same seeds without
    yielding targets as ``nonreactive_{success,collision}_rate`` and
    ``nonreactive_score_mean``."""
    from merge_eval.training.envs import nonreactive_scenario

    head = evaluate_suite(policy, scenario, seeds, env_config, env_id)["headline"]
    if nonreactive:
        nr = evaluate_suite(policy, nonreactive_scenario(scenario), seeds, env_config,
                            env_id)["headline"]
        head.update(nonreactive_success_rate=nr["success_rate"],
                    nonreactive_collision_rate=nr["collision_rate"],
                    nonreactive_score_mean=nr["score_mean"])
    return head


def validate_candidates(run_dir: str | Path, episodes: int = 200,
                        seed_start: int = VALIDATION_SEED_START) -> dict[str, Any]:
    """Score RUN/best and RUN/final on ``episodes`` validation seeds of the benchmark scenario
    (the training env and scenario with the default env config), for choosing which to ship."""
    from merge_agents.rl import load_rl_policy

    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    seeds = range(seed_start, seed_start + episodes)
    out: dict[str, Any] = {"seeds": [seed_start, seed_start + episodes - 1],
                           "scenario": cfg.env.scenario}
    for which in ("best", "final"):
        path = run_dir / which / "model.zip"
        if path.exists():
            res = evaluate_with_nonreactive(load_rl_policy(str(path)), cfg.env.scenario,
                                            seeds, None, cfg.env.id, cfg.eval.nonreactive)
            res["score"] = selection_score(res)
            out[which] = res
    scored = [w for w in ("best", "final") if w in out]
    if not scored:
        raise ValueError(f"no best/ or final/ model in {run_dir}")
    out["chosen"] = max(scored, key=lambda w: out[w]["score"])
    return out
