"""Make docs/figures/rl-v1-curves.png: the evaluation callback's curves of every v1 training
run of 2026-12-14 (success, off-road and comfortable rate against env steps, 30 evaluation
seeds from 100000 each time), shipped and not.

Run from the repository root: ``python docs/figures/make_rl_curves.py``. It reads
``results/rl-runs/<run>.eval.csv`` (copies of each run's ``eval.csv``, docs/rl-training.md).
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).with_name("rl-v1-curves.png")
RUNS = {  # run -> (label, colour)
    "ppo-v1": ("PPO, rule terms", "#9ecae1"),
    "ppo-v1b": ("PPO, + speed preview", "#4292c6"),
    "ppo-v1c": ("PPO, + offroad 15", "#08519c"),
    "ppo-v1e": ("PPO, + tighter comfort terms", "#08306b"),
    "sac-v1": ("SAC, rule terms", "#fdae6b"),
    "sac-v1b": ("SAC, + speed preview", "#f16913"),
    "sac-v1c": ("SAC, + gSDE", "#d94801"),
    "sac-v1d": ("SAC, + offroad 15", "#7f2704"),
}
PANELS = (("success_rate", "success"), ("offroad_rate", "off-road"),
          ("comfortable_rate", "comfortable"))


def main() -> None:
    fig, axes = plt.subplots(1, len(PANELS), figsize=(15, 4.2), sharex=True)
    for run, (label, colour) in RUNS.items():
        path = ROOT / "results" / "rl-runs" / f"{run}.eval.csv"
        if not path.is_file():
            continue
        rows = list(csv.DictReader(path.open()))
        steps = [int(r["step"]) / 1e6 for r in rows]
        for ax, (key, _) in zip(axes, PANELS, strict=True):
            ax.plot(steps, [float(r[key]) for r in rows], color=colour, label=label,
                    marker="o", markersize=2.5, linewidth=1.4)
    for ax, (_, title) in zip(axes, PANELS, strict=True):
        ax.set_title(f"evaluation {title} rate (30 seeds)")
        ax.set_xlabel("env steps [millions]")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("RL on merge_env/RightTurn-v1 `random`: every training run of 2026-12-14")
    fig.tight_layout()
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
