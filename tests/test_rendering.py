"""Rendering: offscreen frames show the scene; human mode is safe without a display."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import merge_env  # noqa: F401


def _frame(scenario: str, steps: int = 20, **overlay) -> np.ndarray:
    env = gym.make("merge_env/RightTurn-v0", scenario=scenario, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(steps):
        env.step(np.zeros(2, dtype=np.float32))
    if overlay:
        env.unwrapped.overlay = overlay
    frame = env.render()
    env.close()
    return frame


def test_rgb_frame_shape_and_content():
    frame = _frame("paper-1")
    assert frame.shape == (500, 800, 3) and frame.dtype == np.uint8
    # Not a blank canvas: road background, white lane lines, blue targets, yellow ego.
    colours = {tuple(c) for c in frame.reshape(-1, 3)[::7]}
    assert len(colours) > 5
    assert (frame == np.array([60, 130, 240], np.uint8)).all(axis=2).sum() > 100  # targets
    assert (frame == np.array([240, 200, 40], np.uint8)).all(axis=2).sum() > 100  # ego


def test_north_is_up():
    frame = _frame("paper-1-empty", steps=1)
    ego_rows = np.nonzero((frame == np.array([240, 200, 40], np.uint8)).all(axis=2))[0]
    white_rows = np.nonzero((frame == 255).all(axis=2))[0]
    # The ego (south of road gamma) is drawn below the road-gamma lane lines.
    assert ego_rows.mean() > np.percentile(white_rows, 5)
    assert ego_rows.mean() > frame.shape[0] / 2


def test_plan_overlay_is_drawn():
    plain = _frame("paper-1-empty", steps=1)
    path = np.stack([np.zeros(10), np.linspace(-14.0, -4.0, 10)], axis=1)
    with_plan = _frame("paper-1-empty", steps=1, plan=path)
    magenta = np.array([230, 60, 230], np.uint8)
    assert (with_plan == magenta).all(axis=2).sum() > 20
    assert (plain == magenta).all(axis=2).sum() == 0


def test_human_mode_runs_headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    env = gym.make("merge_env/RightTurn-v0", scenario="paper-1", render_mode="human")
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(2, dtype=np.float32))
    assert env.render() is None
    env.close()


@pytest.mark.filterwarnings("ignore:.*render_mode='ansi'.*:UserWarning")
def test_bad_render_mode_is_rejected():
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("merge_env/RightTurn-v0", render_mode="ansi")
