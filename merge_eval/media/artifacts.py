"""Figures and videos of chosen episodes (used by ``evaluate --plots/--video``, ``compare`` and
``demo``). Episodes are re-run from their seed, which reproduces them exactly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from merge_agents.registry import policy_label
from merge_env.config import EnvConfig, load_env_config, load_scenario
from merge_env.registration import ENV_IDS
from merge_eval.evaluation.episode import Trace
from merge_eval.evaluation.runner import ENV_ID, EpisodeRunner
from merge_eval.media.plots import paper_figures, plot_overlay
from merge_eval.media.video import annotate_frames, write_video

REFERENCE_SCENARIO = "paper-1-empty"  # the no-target run of Figs 7a/9a


def traced_episode(policy_spec: str, scenario: Any, seed: int, frames: bool = False,
                   env_id: str = ENV_ID) -> tuple[dict[str, Any], Trace, EnvConfig]:
    """One episode with its per-step :class:`Trace` (and rendered frames if asked)."""
    runner = EpisodeRunner(policy_spec, scenario, seed,
                           render_mode="rgb_array" if frames else None, env_id=env_id)
    try:
        record, trace = runner.run(seed, trace=True, frames=frames)
    finally:
        runner.close()
    return record, trace, runner.env.unwrapped.config


def episode_figures(policy_spec: str, scenario: str, seed: int, out_dir: str | Path,
                    trace: Trace | None = None, reference: Trace | None = None,
                    env_id: str = ENV_ID) -> list[Path]:
    """The docs/model.md §7 figures for one episode, with the same policy's no-target reference."""
    config = load_env_config(None, ENV_IDS.index(env_id))  # the world's car, for the bounds
    if trace is None:
        _, trace, config = traced_episode(policy_spec, scenario, seed, env_id=env_id)
    if reference is None:
        reference = traced_episode(policy_spec, REFERENCE_SCENARIO, seed, env_id=env_id)[1]
    scen = load_scenario(scenario)
    label = policy_label(policy_spec)
    return paper_figures(trace, out_dir, f"{label}-{scen.name}-seed{seed}", scen, config,
                         reference=reference, label=label)


def episode_video(policy_spec: str, scenario: Any, seed: int, out_dir: str | Path,
                  fmt: str = "gif", env_id: str = ENV_ID) -> tuple[Path, Trace]:
    """Render one episode to ``{policy}-{scenario}-seed{seed}.{fmt}`` in ``out_dir``
    (``scenario``: a name, YAML path or merge_env.config.Scenario)."""
    _, trace, _ = traced_episode(policy_spec, scenario, seed, frames=True, env_id=env_id)
    scen_name = load_scenario(scenario).name
    name = f"{policy_label(policy_spec)}-{scen_name}-seed{seed}.{fmt}"
    path = write_video(annotate_frames(trace.frames, trace, f"{policy_label(policy_spec)} on "
                                       f"{scen_name}"), Path(out_dir) / name)
    trace.frames = []
    return path, trace


def overlay_figure(policy_specs: list[str], scenario: str, seed: int, out_dir: str | Path,
                   env_id: str = ENV_ID) -> Path:
    """Every policy's trajectory on the same seed in one figure."""
    traces = {policy_label(p): traced_episode(p, scenario, seed, env_id=env_id)[1]
              for p in policy_specs}
    name = load_scenario(scenario).name
    return plot_overlay(traces, Path(out_dir) / f"overlay-{name}-seed{seed}.png",
                        title=f"{name}, seed {seed}: ego trajectories and speeds")
