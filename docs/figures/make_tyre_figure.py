"""Make docs/figures/tyre-curves.png: lateral force per tyre vs slip angle, the paper's linear
tyre (RightTurn-v0) against v1's Fiala brush tyre (dry and wet), front and rear axle.

Run from the repository root: ``PYTHONPATH=. python docs/figures/make_tyre_figure.py``. The
curves come from ``merge_env.dynamics.tyre_forces`` itself (a straight-running car with lateral
speed v_c has the same slip on both axles), so the figure shows the simulator's tyres.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from merge_env.dynamics import (  # noqa: E402
    P_VSLIP,
    TF_CF,
    TF_CR,
    VehicleParams,
    tyre_forces,
    v1_vehicle,
)

OUT = Path(__file__).with_name("tyre-curves.png")
SPEED = 15.0  # [m/s]


def curves(vehicle: VehicleParams, alphas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|F_c| per tyre [N], front and rear, at the slip angles ``alphas`` [rad]."""
    p = vehicle.as_array()
    norm = math.hypot(SPEED, p[P_VSLIP])  # the regularised slip of (4a): z = v_c / norm
    front, rear = [], []
    for a in alphas:
        x = np.array([SPEED, math.tan(a) * norm, 0.0, 0.0, 0.0, 0.0])
        tf = tyre_forces(x, np.zeros(2), p)
        front.append(-tf[TF_CF])
        rear.append(-tf[TF_CR])
    return np.array(front), np.array(rear)


def main() -> Path:
    alphas = np.radians(np.linspace(0.0, 45.0, 451))
    deg = np.degrees(alphas)
    v1 = v1_vehicle()
    worlds = [("v0: −C tan α (paper eqs 4a, 5a)", VehicleParams(), "k", "--"),
              ("v1 Fiala, μ = 1.0 (dry)", v1, "C0", "-"),
              ("v1 Fiala, μ = 0.5 (wet)", dataclasses.replace(v1, mu=0.5), "C1", "-")]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    loads = v1.static_loads
    for k, (ax, axle) in enumerate(zip(axes, ("front", "rear"), strict=True)):
        for label, veh, colour, style in worlds:
            f = curves(veh, alphas)[k]
            ax.plot(deg, f / 1000.0, color=colour, ls=style, label=label)
        for mu, colour in ((1.0, "C0"), (0.5, "C1")):
            ax.axhline(mu * loads[k] / 1000.0, color=colour, lw=0.7, ls=":")
        c = v1.c_f if axle == "front" else v1.c_r
        ax.set_title(f"{axle} tyre: C = {c:.0f} N/rad, F_z = {loads[k]:.0f} N", fontsize=10)
        ax.set_xlabel("slip angle α [deg]")
        ax.set_xlim(0, 45)
        ax.set_ylim(0, 16)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("lateral force per tyre |F_c| [kN]")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[1].text(44, 0.5, "dotted: μ F_z", ha="right", fontsize=8)
    fig.suptitle("Lateral tyre force vs slip: linear (v0) and saturating brush tyre (v1)",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(OUT, dpi=120)
    plt.close(fig)
    return OUT


if __name__ == "__main__":
    print(main())
