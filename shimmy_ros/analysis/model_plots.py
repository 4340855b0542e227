"""Figures of the model commands `shimmy stability` and `shimmy simulate` (matplotlib, Agg backend).

Kept out of the physics core (which imports no matplotlib); the analysis figures are in
:mod:`shimmy_ros.analysis.plots`.
"""

from __future__ import annotations

from pathlib import Path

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


WHEEL_STYLE = {"FL": ("tab:red", "-"), "FR": ("tab:orange", "--"), "RL": ("tab:blue", "-"),
               "RR": ("tab:cyan", "--"), "wheel": ("k", "-")}
RUN_LABEL = {"no_nes": "without NES", "nes": "with NES"}


def envelope(t: np.ndarray, x: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bin centres, min, max) of ``x`` over consecutive time bins of ``width`` s: the envelope of an
    oscillation when a bin holds at least one period."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size == 0:
        return t, x, x
    n = max(1, int(np.floor((t[-1] - t[0]) / width + 1e-9)))  # whole bins; the last takes the rest
    idx = np.minimum(np.floor((t - t[0]) / width).astype(int), n - 1)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    np.minimum.at(lo, idx, x)
    np.maximum.at(hi, idx, x)
    ok = np.isfinite(lo)
    centres = t[0] + (np.arange(n) + 0.5) * width
    return centres[ok], lo[ok], hi[ok]


def plot_time_history(histories: dict[str, tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]],
                      path: str | Path, title: str = "", zoom: float = 1.0) -> Path:
    """Steer angle θ per run and the NES stroke e_y of the run with NES, per wheel: on the left the
    envelope (min/max per bin of ≥ 3 shimmy periods) over the whole run, on the right the traces of
    the last ``zoom`` seconds (shaded on the left)."""
    rows: list[tuple[str, str, dict[str, np.ndarray], np.ndarray]] = []
    for name, (t, thetas, strokes) in histories.items():
        rows.append((name, "θ", thetas, t))
        if name == "nes":
            rows.append((name, "e_y", {k: v * 1e3 for k, v in strokes.items()}, t))
    fig = plt.figure(figsize=(10, 2.5 * len(rows) + 0.6), dpi=110)
    gs = fig.add_gridspec(len(rows), 2, width_ratios=(3.0, 1.25))
    for r, (name, what, sig, t) in enumerate(rows):
        ax_e = fig.add_subplot(gs[r, 0])
        ax_z = fig.add_subplot(gs[r, 1], sharey=ax_e)
        t_end = float(t[-1]) if t.size else 0.0
        width = max(0.5, t_end / 200.0)
        z0 = max(float(t[0]) if t.size else 0.0, t_end - zoom)
        zm = t >= z0
        for wn, x in sig.items():
            color, ls = WHEEL_STYLE.get(wn, ("k", "-"))
            tc, lo, hi = envelope(t, x, width)
            ax_e.fill_between(tc, lo, hi, color=color, alpha=0.18 if ls == "-" else 0.0, lw=0)
            ax_e.plot(tc, hi, color=color, ls=ls, lw=1.0, label=wn)
            ax_e.plot(tc, lo, color=color, ls=ls, lw=1.0)
            ax_z.plot(t[zm], x[zm], color=color, ls=ls, lw=1.0, label=wn)
        ax_e.axvspan(z0, t_end, color="gold", alpha=0.35, zorder=0)
        unit = "θ [rad]" if what == "θ" else "e_y [mm]"
        quantity = "steer angle" if what == "θ" else "NES stroke"
        ax_e.set_ylabel(f"{quantity} {unit}\n{RUN_LABEL.get(name, name)}", fontsize=9)
        ax_e.set_title(f"{quantity}, {RUN_LABEL.get(name, name)}: envelope (min/max per {width:g} s) over the "
                       "run", fontsize=9)
        ax_z.set_title(f"last {t_end - z0:g} s (yellow span on the left)", fontsize=9)
        ax_z.tick_params(labelleft=False)
        ax_e.grid(alpha=0.3)
        ax_z.grid(alpha=0.3)
        ax_e.legend(fontsize=8, ncol=len(sig), loc="upper left")
        if r == len(rows) - 1:
            ax_e.set_xlabel("time t [s]")
            ax_z.set_xlabel("time t [s]")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
