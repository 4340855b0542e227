"""Figures of the model commands `shimmy stability` and `shimmy simulate` (matplotlib, Agg backend).

Kept out of the physics core (which imports no matplotlib); the analysis figures are in
:mod:`shimmy_ros.analysis.plots`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shimmy_ros.core.stability import StabilityChart  # noqa: E402

LABELS = {"simulation.speed": "speed u [m/s]", "wheel.K_w": "K_w [N m/rad]", "wheel.C_w": "C_w [N m s/rad]",
          "tyre.sigma": "relaxation length σ [m]", "nes.l": "NES arm l [m]", "nes.C_NES": "C_NES [N s/m]",
          "nes.m_s": "NES mass m_s [kg]", "tyre.a": "half contact length a [m]"}


def plot_stability_chart(chart: StabilityChart, path: str | Path) -> Path:
    """Unstable (US) / stable (S) regions in the plane of two parameters (as Fig. 3 / Fig. 6)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=110)
    X, Y = np.meshgrid(chart.x, chart.y)
    ax.contourf(X, Y, chart.unstable.astype(float), levels=[-0.5, 0.5, 1.5], colors=["#d9ead3", "#f4cccc"])
    if np.any(chart.abscissa > 0) and np.any(chart.abscissa < 0):
        ax.contour(X, Y, chart.abscissa, levels=[0.0], colors="k", linewidths=1.5)
    ax.set_xlabel(LABELS.get(chart.x_key, chart.x_key))
    ax.set_ylabel(LABELS.get(chart.y_key, chart.y_key))
    ax.set_title(f"Stability chart ({chart.model}): red = unstable (US), green = stable (S)\n"
                 "black line: Hopf boundary (Re λ = 0)", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_time_history(histories: dict[str, tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]],
                      path: str | Path, title: str = "") -> Path:
    """Steer angle θ (top) and NES stroke e_y (bottom) per run and wheel."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), dpi=110, sharex=True)
    style: dict[str, Any] = {"no_nes": {"color": "tab:blue"}, "nes": {"color": "k"}}
    for name, (t, thetas, strokes) in histories.items():
        for j, (wn, th) in enumerate(thetas.items()):
            ls = ["-", "--", ":", "-."][j % 4]
            kw = dict(style.get(name, {}), lw=0.8, ls=ls)
            axes[0].plot(t, th, label=f"{name} {wn}", **kw)
            if name == "nes":
                axes[1].plot(t, strokes[wn] * 1e3, label=f"{wn}", **kw)
    axes[0].set_ylabel("steer angle θ [rad]")
    axes[1].set_ylabel("NES stroke e_y [mm]")
    axes[1].set_xlabel("time t [s]")
    axes[0].legend(fontsize=7, ncol=4, loc="upper right")
    if axes[1].lines:
        axes[1].legend(fontsize=7, ncol=4, loc="upper right")
    axes[0].set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
