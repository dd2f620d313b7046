"""The paper's figures (docs/model.md §7) for any policy and episode, and trajectory overlays.

Headless (matplotlib's Agg backend), PNG. Every function takes
:class:`merge_eval.evaluation.episode.Trace` objects, so any policy's episode can be drawn:

* :func:`plot_snapshots`: scene snapshots with the targets' predicted 3-sigma ellipses (eqs
  19-21) and safe regions (Fig. 4), as in Figs 3, 6 and 8;
* :func:`plot_speed`: ego speed vs time, with the same controller's run on ``paper-1-empty``
  (Figs 7a, 9a) and the eq (17) cap along the ego's path;
* :func:`plot_eta`: eta vs time per target (Figs 7b, 9b);
* :func:`plot_inputs`: F_lf and delta_f vs time with their bounds (Figs 7c-d, 9c-d);
* :func:`plot_overlay`: several policies' trajectories on the same seed.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from merge_env import geometry as geo  # noqa: E402
from merge_env.config import EnvConfig, Scenario  # noqa: E402
from merge_env.scene import scene_shapes  # noqa: E402
from merge_eval.evaluation.episode import Trace  # noqa: E402
from merge_eval.io import atomic_output  # noqa: E402

ROAD_COLOUR = "#d9d9d9"
EGO_COLOUR = "#e6b800"
TARGET_COLOURS = ("#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#17becf", "#7f7f7f", "#bcbd22",
                  "#e377c2")
DPI = 110


# --------------------------------------------------------------------------- road and actors


def draw_road(ax: plt.Axes, x_range: tuple[float, float] = (-60.0, 50.0),
              y_min: float = -30.0) -> None:
    """Road zeta, the turn's lane (offset +-1.5 m from the arc) and road gamma, in grey."""
    half = 0.5 * geo.LANE_WIDTH
    ax.add_patch(Rectangle((-half, y_min), 2 * half, -y_min, color=ROAD_COLOUR, lw=0, zorder=0))
    ax.add_patch(Rectangle((x_range[0], geo.GAMMA_Y - half), x_range[1] - x_range[0],
                           2 * half, color=ROAD_COLOUR, lw=0, zorder=0))
    s = np.linspace(0.0, geo.ARC_LENGTH, 60)
    pts = np.array([geo.point_at_s(float(si)) for si in s])
    normal = np.stack([-np.sin(pts[:, 2]), np.cos(pts[:, 2])], axis=1)
    left = pts[:, :2] + half * normal
    right = pts[:, :2] - half * normal
    ax.add_patch(Polygon(np.vstack([left, right[::-1]]), closed=True, color=ROAD_COLOUR, lw=0,
                         zorder=0))
    ax.plot(pts[:, 0], pts[:, 1], color="white", lw=0.8, ls="--", zorder=1)
    ax.plot([0, 0], [y_min, 0], color="white", lw=0.8, ls="--", zorder=1)
    ax.plot(x_range, [geo.GAMMA_Y, geo.GAMMA_Y], color="white", lw=0.8, ls="--", zorder=1)
    for name, (cx, cy) in (("C1", geo.C1), ("C2", geo.C2)):
        ax.plot(cx, cy, "k+", ms=6, zorder=2)
        ax.annotate(name, (cx, cy), textcoords="offset points", xytext=(4, -10), fontsize=7)


def _fill(ax: plt.Axes, pts: np.ndarray, colour: str, z: int = 4) -> None:
    """A car's box (shapes from merge_env.scene, the one owner of the scene's geometry)."""
    ax.add_patch(Polygon(pts, closed=True, fc=colour, ec="black", lw=0.6, zorder=z))


def _outline(ax: plt.Axes, pts: np.ndarray, colour: str, ls: str = "-", lw: float = 0.9
             ) -> None:
    ax.add_patch(Polygon(pts, closed=True, fill=False, ec=colour, ls=ls, lw=lw, zorder=3))


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    try:
        with atomic_output(path) as tmp:  # an interrupted run leaves no half-written PNG
            fig.savefig(tmp, dpi=DPI)
    finally:
        plt.close(fig)
    return path


# --------------------------------------------------------------------------- snapshots


def snapshot_indices(trace: Trace, n: int = 6) -> list[int]:
    """Telling moments: shortly after the start, the closest approach (min eta), the merge onto
    road gamma, and the end; filled up with the steps farthest from those already picked, so
    that no two snapshots show nearly the same scene."""
    last = len(trace.time) - 1
    picks = {min(10, last), last}
    etas = [float(np.min(e)) if len(e) else math.inf for e in trace.eta]
    if np.isfinite(etas).any():
        picks.add(int(np.argmin(etas)))
    merge = next((i for i, r in enumerate(trace.region) if r == geo.REGION_TARGET_ROAD), None)
    if merge is not None:
        picks.add(merge)
    steps = np.arange(last + 1)
    while len(picks) < min(n, last + 1):
        gap = np.min(np.abs(steps[:, None] - np.array(sorted(picks))[None, :]), axis=1)
        picks.add(int(np.argmax(gap)))  # the middle of the widest stretch without a snapshot
    return sorted(picks)[:n]


def draw_scene(ax: plt.Axes, trace: Trace, i: int, scenario: Scenario, config: EnvConfig
               ) -> None:
    """Scene at step ``i``: the ego's path so far, its plan if any, the sensed targets with their
    predicted 3-sigma ellipses (0.4 s apart over the 1.6 s horizon) and safe regions."""
    ego = trace.ego[i]
    path = np.array([e[3:5] for e in trace.ego[: i + 1]])
    ax.plot(path[:, 0], path[:, 1], color=EGO_COLOUR, lw=1.5, zorder=2)
    # plans[i + 1] was computed from the state shown at step i (plans[i] from the one before).
    plan = trace.plans[i + 1] if i + 1 < len(trace.plans) else None
    if plan is not None and len(plan) > 1:
        plan = np.asarray(plan)
        ax.plot(plan[:, 0], plan[:, 1], color="magenta", lw=1.2, zorder=5,
                label="predicted path")
    scene = scene_shapes(ego, trace.target_states[i], scenario.traffic, config)
    ax.add_patch(plt.Circle(scene.sensing_centre, scene.sensing_radius, fill=False,
                            ec="#aaaaaa", lw=0.6, ls=":", zorder=1))
    for j, target in enumerate(scene.targets):
        colour = TARGET_COLOURS[j % len(TARGET_COLOURS)]  # its ellipses too: whose is whose
        for ellipse in target.uncertainty:
            _outline(ax, ellipse, colour, lw=0.7)
        if target.safe_region is not None:
            _outline(ax, target.safe_region, colour, ls="--")
        _fill(ax, target.box, colour)
        cx, cy = target.box.mean(axis=0)
        ax.annotate(f"T{j + 1}", (cx, cy), textcoords="offset points", xytext=(-4, 6),
                    fontsize=7, zorder=6)
    _fill(ax, scene.ego_box, EGO_COLOUR, z=5)
    ax.set_title(f"t = {trace.time[i]:.1f} s", fontsize=9)


def plot_snapshots(trace: Trace, path: str | Path, scenario: Scenario, config: EnvConfig,
                   title: str = "", indices: list[int] | None = None,
                   note: str | None = None) -> Path:
    """Figs 3/6/8: a row of scene snapshots; ``note`` (e.g. why the ego yields) under the
    title."""
    idx = indices if indices is not None else snapshot_indices(trace)
    cols = (len(idx) + 1) // 2
    fig, axes = plt.subplots(2, cols, figsize=(4.6 * cols, 6.4), squeeze=False)
    flat = axes.ravel()
    for ax, i in zip(flat, idx, strict=False):
        draw_road(ax)
        draw_scene(ax, trace, i, scenario, config)
        ax.set_xlim(-40, 40)
        ax.set_ylim(-22, 20)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    for ax in flat[len(idx):]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color="black", lw=0.8,
                          label="3σ uncertainty (0.4 s steps), target's colour"),
               plt.Line2D([], [], color="black", ls="--",
                          label="safe region (η = 1), target's colour"),
               plt.Line2D([], [], color=EGO_COLOUR, lw=1.5, label="ego path"),
               plt.Line2D([], [], color="magenta", lw=1.2, label="policy's predicted path"),
               plt.Line2D([], [], color="#aaaaaa", ls=":", label="sensing radius")]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.suptitle(title or "Scene snapshots", fontsize=11)
    if note:
        fig.text(0.5, 0.935, note, ha="center", fontsize=9, color="#b00020")
    fig.tight_layout(rect=(0, 0.04, 1, 0.92 if note else 0.96))
    return _save(fig, path)


# --------------------------------------------------------------------------- time series


def plot_speed(trace: Trace, path: str | Path, reference: Trace | None = None,
               config: EnvConfig | None = None, title: str = "") -> Path:
    """Figs 7a/9a: ego speed vs time; ``reference`` is the run without targets."""
    config = config or EnvConfig()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(trace.time, trace.speed, color="black", lw=1.6, label="with targets")
    if reference is not None:
        ax.plot(reference.time, reference.speed, color="#d62728", lw=1.2, ls="--",
                label="without targets (paper-1-empty)")
    ax.plot(trace.time, trace.v_cap, color="#7f7f7f", lw=0.9, ls=":",
            label="v_cap at ego position, eq (17)")
    ax.axhline(config.speed_limit, color="#7f7f7f", lw=0.6,
               label=f"speed limit {config.speed_limit:g} m/s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed √(v_l² + v_c²) [m/s]")
    ax.set_ylim(0, config.speed_limit * 1.15)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title or "Ego speed", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_eta(trace: Trace, path: str | Path, title: str = "") -> Path:
    """Figs 7b/9b: eta (squared normalised distance to each target's safe region) vs time."""
    fig, ax = plt.subplots(figsize=(7, 3.6))
    n = max((len(e) for e in trace.eta), default=0)
    t = np.asarray(trace.time)
    for j in range(n):
        vals = np.array([e[j] if j < len(e) else np.nan for e in trace.eta], dtype=float)
        ax.plot(t, vals, lw=1.3, color=TARGET_COLOURS[j % len(TARGET_COLOURS)],
                label=f"target {j + 1}")
    ax.axhline(1.0, color="#d62728", lw=1.0, ls="--", label="η = 1 (safe-region boundary)")
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("η [-] (log scale)")
    ax.grid(alpha=0.3, which="both")
    if n:
        ax.legend(fontsize=8, ncol=2)
    else:
        ax.text(0.5, 0.5, "no targets", transform=ax.transAxes, ha="center")
    ax.set_title(title or "η per target", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_inputs(trace: Trace, path: str | Path, config: EnvConfig | None = None,
                title: str = "") -> Path:
    """Figs 7c-d/9c-d: the applied F_lf and delta_f vs time, with their bounds."""
    veh = (config or EnvConfig()).vehicle
    u = np.array(trace.inputs) if trace.inputs else np.zeros((0, 2))
    fig, (ax_f, ax_d) = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True)
    # Inputs are held over each 0.1 s step: draw them as steps starting at the step's start.
    t0 = np.asarray(trace.time) - (trace.time[0] if trace.time else 0.0)
    ax_f.step(t0, u[:, 0], where="post", color="black", lw=1.2, label="F_lf")
    for b in (veh.force_min, veh.force_max):
        ax_f.axhline(b, color="#d62728", ls="--", lw=1.0)
    ax_f.set_ylabel("F_lf [N]")
    ax_f.set_ylim(veh.force_min * 1.12, veh.force_max * 1.25)
    # Bound labels above the axes, where no curve can run through them.
    ax_f.text(1.0, 1.01, f"bounds (dashed) [{veh.force_min:.0f}, {veh.force_max:.0f}] N",
              transform=ax_f.transAxes, fontsize=8, color="#d62728", ha="right", va="bottom")
    ax_d.step(t0, u[:, 1], where="post", color="black", lw=1.2, label="δ_f")
    for b in (-veh.steer_max, veh.steer_max):
        ax_d.axhline(b, color="#d62728", ls="--", lw=1.0)
    ax_d.set_ylabel("δ_f [rad]")
    ax_d.set_ylim(-veh.steer_max * 1.15, veh.steer_max * 1.15)
    ax_d.text(1.0, 1.01, f"bounds (dashed) ±{veh.steer_max:.3g} rad", transform=ax_d.transAxes,
              fontsize=8, color="#d62728", ha="right", va="bottom")
    ax_d.set_xlabel("time [s]")
    for ax in (ax_f, ax_d):
        ax.grid(alpha=0.3)
    fig.suptitle(title or "Control inputs", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_overlay(traces: dict[str, Trace], path: str | Path, title: str = "") -> Path:
    """Several policies' ego trajectories on the same seed (top), and their speeds (bottom)."""
    fig, (ax, ax_v) = plt.subplots(2, 1, figsize=(8, 8.5),
                                   gridspec_kw={"height_ratios": [2.2, 1]})
    draw_road(ax)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, tr) in enumerate(traces.items()):
        c = colours[k % len(colours)]
        xy = np.array([e[3:5] for e in tr.ego])
        ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.6, label=label)
        ax.plot(xy[-1, 0], xy[-1, 1], "o", color=c, ms=4)
        ax_v.plot(tr.time, tr.speed, color=c, lw=1.4, label=label)
    ax.set_xlim(-15, 50)
    ax.set_ylim(-28, 14)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title(title or "Ego trajectories", fontsize=10)
    ax_v.set_xlabel("time [s]")
    ax_v.set_ylabel("speed [m/s]")
    ax_v.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def paper_figures(trace: Trace, out_dir: str | Path, prefix: str, scenario: Scenario,
                  config: EnvConfig, reference: Trace | None = None, label: str = "",
                  note: str | None = None) -> list[Path]:
    """All of docs/model.md §7's figures for one episode, as ``{prefix}-{kind}.png``;
    ``note`` is written on the snapshots and the speed plot."""
    out = Path(out_dir)
    head = f"{label} on {scenario.name}" if label else scenario.name
    return [
        plot_snapshots(trace, out / f"{prefix}-snapshots.png", scenario, config,
                       title=f"{head}: scene snapshots (Figs 3, 6, 8)", note=note),
        plot_speed(trace, out / f"{prefix}-speed.png", reference, config,
                   title=f"{head}: ego speed (Figs 7a, 9a)" + (f"\n{note}" if note else "")),
        plot_eta(trace, out / f"{prefix}-eta.png", title=f"{head}: η per target (Figs 7b, 9b)"),
        plot_inputs(trace, out / f"{prefix}-inputs.png", config,
                    title=f"{head}: F_lf and δ_f with bounds (Figs 7c-d, 9c-d)"),
    ]
