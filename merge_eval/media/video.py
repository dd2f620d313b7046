"""An episode as a GIF (pillow) or MP4 (needs imageio-ffmpeg), from ``env.render()`` frames.

The env's offscreen renderer (merge_env.rendering) draws the targets' 3-sigma ellipses, safe
regions and ``env.overlay["plan"]``; :func:`merge_eval.evaluation.episode.run_episode` fills
that overlay from the policy's ``last_solve.predicted_trajectory``, so an MPC video shows its plan.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from merge_eval.evaluation.episode import Trace

SCALE_BAR_M = 10.0  # [m] length of the frames' scale bar


def _world_to_frame(x: float, y: float) -> tuple[float, float]:
    """Pixel (column, row) of world point (x, y) [m] in merge_env.rendering's fixed camera (the
    frame is flipped vertically after drawing, so y grows upwards)."""
    from merge_env.rendering import HEIGHT, SCALE, VIEW_CENTRE, WIDTH

    return ((x - VIEW_CENTRE[0]) * SCALE + 0.5 * WIDTH,
            HEIGHT - 1 - ((y - VIEW_CENTRE[1]) * SCALE + 0.5 * HEIGHT))


def annotate_frames(frames: list[np.ndarray], trace: Trace, title: str = "") -> list[np.ndarray]:
    """The frames of :func:`merge_eval.evaluation.episode.run_episode` (frame k drawn at
    t = k dt, before step k, plus the final state) with the time, a label T1, T2, ... on each
    target, a legend of the renderer's colours and a 10 m scale bar. New arrays; the inputs
    are not changed."""
    from PIL import Image, ImageDraw

    from merge_env import rendering as rd
    from merge_env.traffic import T_X, T_Y

    dt = trace.time[0] if trace.time else 0.1
    legend = [(rd.EGO_COLOUR, "ego"), (rd.TARGET_COLOUR, "target"),
              (rd.UNCERTAINTY_COLOUR, "3-sigma (0.4 s steps)"),
              (rd.SAFE_COLOUR, "safe region (eta = 1)"), (rd.PLAN_COLOUR, "MPC plan")]
    ink = {"fill": (255, 255, 255), "stroke_width": 1, "stroke_fill": (0, 0, 0)}  # any ground
    out = []
    for k, frame in enumerate(frames):
        img = Image.fromarray(np.asarray(frame, dtype=np.uint8))
        draw = ImageDraw.Draw(img)
        w, h = img.size
        draw.text((8, 6), f"t = {k * dt:4.1f} s" + (f"   {title}" if title else ""), **ink)
        if 1 <= k <= len(trace.target_states):  # target states are recorded after each step
            for j, row in enumerate(trace.target_states[k - 1]):
                px, py = _world_to_frame(float(row[T_X]), float(row[T_Y]))
                if 0 <= px < w and 0 <= py < h:
                    draw.text((px - 6, py - 22), f"T{j + 1}", **ink)
        y0 = h - 14 * len(legend) - 8
        for i, (colour, name) in enumerate(legend):
            y = y0 + 14 * i
            draw.rectangle((8, y + 2, 18, y + 10), fill=colour)
            draw.text((24, y), name, **ink)
        bar = SCALE_BAR_M * rd.SCALE
        x1, yb = w - 12, h - 14
        draw.rectangle((x1 - bar - 1, yb - 2, x1 + 1, yb + 2), fill=(0, 0, 0))
        draw.line((x1 - bar, yb, x1, yb), fill=(255, 255, 255), width=2)
        draw.text((x1 - bar, yb - 16), f"{SCALE_BAR_M:g} m", **ink)
        out.append(np.asarray(img))
    return out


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
