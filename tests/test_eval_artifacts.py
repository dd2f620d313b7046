"""Figures and videos are produced headless and are real images, not blank canvases."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from frozen import frozen_episode

from merge_eval.media.artifacts import (
    episode_figures,
    episode_video,
    overlay_figure,
    traced_episode,
)
from merge_eval.media.video import write_video


def _assert_real_image(img: np.ndarray, min_h: int = 200, min_w: int = 300,
                       min_colours: int = 20) -> None:
    assert img.ndim == 3 and img.shape[0] >= min_h and img.shape[1] >= min_w
    rgb = img[..., :3].astype(float)
    assert rgb.std() > 5.0  # not a constant canvas
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) >= min_colours  # lines, text, patches


@pytest.fixture(scope="module")
def rule_trace():
    """Shared by the module's tests, read-only."""
    record, trace, config = traced_episode("rule", "paper-1", 0)
    return (*frozen_episode(record, trace), config)


def test_paper_figures(tmp_path: Path, rule_trace) -> None:
    _, trace, _ = rule_trace
    paths = episode_figures("rule", "paper-1", 0, tmp_path, trace=trace)
    assert [p.name.rsplit("-", 1)[1] for p in paths] == ["snapshots.png", "speed.png",
                                                         "eta.png", "inputs.png"]
    for p in paths:
        assert p.stat().st_size > 10_000
        _assert_real_image(iio.imread(p))


def test_overlay_figure(tmp_path: Path) -> None:
    path = overlay_figure(["rule", "idle"], "paper-2", 0, tmp_path)
    _assert_real_image(iio.imread(path))


def test_video_gif_shows_the_episode(tmp_path: Path) -> None:
    import dataclasses

    from merge_env.config import load_scenario

    # The first 3 s of the episode (30 frames, a third of the whole: the GIF encoder's cost).
    short = dataclasses.replace(load_scenario("paper-1-empty"), time_limit=3.0)
    path, trace = episode_video("rule", short, 0, tmp_path)
    assert path.name == "rule-paper-1-empty-seed0.gif"
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == len(trace.time) + 1  # the reset frame plus one per step
    # A flat-shaded scene: road grey, markings, sensing circle, ego (GIF keeps few colours).
    _assert_real_image(frames[len(frames) // 2], min_colours=4)
    # The ego moves: the first and last frames differ.
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0


def test_plan_overlay_reaches_the_renderer(tmp_path: Path) -> None:
    """A policy exposing last_solve.predicted_trajectory gets it drawn (as the MPC does)."""
    import gymnasium as gym

    import merge_env  # noqa: F401
    from merge_agents.rule import RulePolicy
    from merge_eval.evaluation.episode import run_episode

    class Solve:
        def __init__(self, traj: np.ndarray) -> None:
            self.predicted_trajectory = traj

    class Planner(RulePolicy):
        def act(self, obs, slot):
            traj = np.zeros((17, 6))
            traj[:, 3] = obs[3]
            traj[:, 4] = obs[4] + np.linspace(0.0, 15.0, 17)
            self.last_solve = Solve(traj)
            return super().act(obs, slot)

    import dataclasses

    from merge_env.config import load_scenario

    short = dataclasses.replace(load_scenario("paper-1-empty"), time_limit=1.0)  # 10 frames
    env = gym.make("merge_env/RightTurn-v0", scenario=short, render_mode="rgb_array")
    _, trace = run_episode(env, Planner(), 0, frames=True)
    env.close()
    assert trace.plans[0].shape == (17, 2)
    plain = gym.make("merge_env/RightTurn-v0", scenario=short, render_mode="rgb_array")
    _, trace_plain = run_episode(plain, RulePolicy(), 0, frames=True)
    plain.close()
    assert not np.array_equal(trace.frames[1], trace_plain.frames[1])


def test_write_video_rejects_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="gif"):
        write_video([np.zeros((4, 4, 3), np.uint8)], tmp_path / "x.avi")
    assert not list(tmp_path.iterdir())
