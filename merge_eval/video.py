"""An episode as a GIF (pillow) or MP4 (needs imageio-ffmpeg), from ``env.render()`` frames.

The env's offscreen renderer (merge_env.rendering) draws the targets' 3-sigma ellipses, safe
regions and ``env.overlay["plan"]``; :func:`merge_eval.episode.run_episode` fills that overlay
from the policy's ``last_solve.predicted_trajectory``, so an MPC video shows its plan.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from merge_eval.episode import Trace


def write_video(frames: list[np.ndarray], path: str | Path, fps: int = 10) -> Path:
    """Write RGB frames (H x W x 3 uint8) atomically; the suffix picks GIF or MP4."""
    import imageio.v3 as iio

    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"video must end in .gif or .mp4, got {path.name!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{suffix}")
    stack = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    try:
        if suffix == ".gif":
            # duration is per frame in ms; loop=0 repeats forever.
            iio.imwrite(tmp, stack, extension=".gif", duration=int(round(1000 / fps)), loop=0)
        else:
            try:
                import imageio_ffmpeg  # noqa: F401
            except ImportError as exc:
                raise ValueError("MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg); "
                                 "use a .gif path instead") from exc
            iio.imwrite(tmp, stack, extension=".mp4", fps=fps, codec="libx264")
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def record_episode(policy_spec: str, scenario: str, seed: int, path: str | Path,
                   fps: int = 10) -> tuple[dict[str, Any], Trace, Path]:
    """Run one episode with ``render_mode="rgb_array"`` and write its video to ``path``."""
    from merge_eval.evaluation import EpisodeRunner

    runner = EpisodeRunner(policy_spec, scenario, seed, render_mode="rgb_array")
    try:
        record, trace = runner.run(seed, trace=True, frames=True)
    finally:
        runner.close()
    out = write_video(trace.frames, path, fps=fps)
    trace.frames = []  # the frames are on disk; do not keep hundreds of MB around
    return record, trace, out
