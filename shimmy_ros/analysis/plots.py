"""PNG figures of the analysis (matplotlib, Agg backend). Every function takes the data object(s) and
an output path, writes the PNG and returns its path; axes carry units, every panel a legend.

Paper figures: :func:`plot_sws_bifurcation` (Fig. 4a, 7a), :func:`plot_epsilon_vs_speed`,
:func:`plot_time_histories` (Fig. 7b), :func:`plot_dynamics` (Fig. 4c, 14d-e: time history, spectrum,
Poincaré points, phase plane), :func:`plot_energy` (Fig. 8), :func:`plot_nes_grid` (Figs. 10-11, ε),
:func:`plot_robustness` (Fig. 12), :func:`plot_vehicle_bifurcation` (Fig. 14a-c),
:func:`plot_vehicle_path` (Fig. 15f); recordings: :func:`plot_recording`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shimmy_ros.analysis.bifurcation import BifurcationDiagram, VehicleBifurcation  # noqa: E402
from shimmy_ros.analysis.nes_study import NesGrid, Robustness  # noqa: E402
from shimmy_ros.analysis.tables import Table  # noqa: E402
from shimmy_ros.analysis.timeseries import (  # noqa: E402
    SwsHistory,
    VehicleHistory,
    poincare_section,
    spectrum,
    stroboscopic,
    sws_energy,
)
from shimmy_ros.core.params import WHEELS  # noqa: E402

COLORS = {"no_nes": "tab:blue", "nes": "k"}
LABEL = {"no_nes": "without NES", "nes": "with NES"}
WHEEL_COLORS = dict(zip(WHEELS, ("tab:red", "tab:orange", "tab:blue", "tab:cyan"), strict=True))


def _save(fig: Any, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(p, bbox_inches="tight")  # legends placed outside the axes stay in the picture
    plt.close(fig)
    return p


KIND_MARKER = {"periodic": "o", "modulated": "D", "mixed": "s"}
VARIANT_DX = {"no_nes": -0.2, "nes": 0.2}  # speed offsets [m/s] so that the variants do not overlap


def _legend_above(ax: Any, handles: Sequence[Any] | None = None, labels: Sequence[str] | None = None) -> None:
    """Legend in one row above the axes (right-aligned), where it covers no data."""
    if handles is None:
        handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles, labels, fontsize=8, loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=max(1, len(handles)),
              frameon=False, borderaxespad=0.1)


def plot_sws_bifurcation(diag: BifurcationDiagram, path: str | Path,
                         recording_points: Table | None = None, title: str = "") -> Path:
    """Single-wheel bifurcation diagram (Fig. 4a / 7a): steady amplitude A_θ (Eq. 24) vs speed.

    Top panel linear (as the paper), bottom panel logarithmic (the NES's low branch is ~40× below
    the LCO). One marker per coexisting solution (a cluster of converged runs of the IC set and the
    up/down sweeps; ○ periodic, ◇ modulated; bars: min–max of the cluster), offset by ±0.2 m/s per
    variant so that they do not overlap; lines join a branch only between adjacent grid speeds
    (never across attractors); equilibria are drawn at 0 (linear) and at the floor ``a_eq`` (log,
    ▽, said in the legend); runs that did not converge (near a Hopf speed) are not in the clusters
    and only marked (+) on the log panel; dashed verticals: linear Hopf speeds; red dotted: θ0 on
    the basin boundary (unstable solution estimate) if computed; stars: recording points
    (``recording_points`` with columns speed, amplitude, variant, direction)."""
    fig, axes = plt.subplots(2, 1, figsize=(8.0, 9.6), dpi=110, sharex=True)
    r, c = diag.runs, diag.clusters
    a_eq = float(diag.settings["rule"]["a_eq"])
    grid = np.unique(np.asarray(diag.settings["speeds"], dtype=float))
    for ax, log in zip(axes, (False, True), strict=True):
        for v in diag.settings["variants"]:
            col, dx = COLORS[v], VARIANT_DX.get(v, 0.0)
            mv = c["variant"] == v if len(c) else np.zeros(0, dtype=bool)
            eq = mv & (c["kind"] == "equilibrium") if len(c) else mv
            if np.any(eq):
                ax.plot(c["speed"][eq] + dx, np.full(int(np.sum(eq)), a_eq if log else 0.0), "v" if log else "_",
                        ms=6, color=col, mfc="none",
                        label=f"{LABEL[v]}: equilibrium (A_θ < {a_eq:g} rad, at the floor)" if log else None)
            for b in np.unique(c["branch"][mv & ~eq]) if np.any(mv & ~eq) else []:
                mb = mv & ~eq & (c["branch"] == b)
                ax.plot(grid + dx, _gapped(grid, c["speed"][mb], c["amplitude"][mb]), "-", color=col, lw=0.9)
            for kind, mk in KIND_MARKER.items():
                mk_ = mv & (c["kind"] == kind)
                if not np.any(mk_):
                    continue
                amp = c["amplitude"][mk_]
                err = np.vstack([amp - c["amplitude_min"][mk_], c["amplitude_max"][mk_] - amp])
                ax.errorbar(c["speed"][mk_] + dx, amp, yerr=err, fmt=mk, ms=4.5, color=col,
                            mfc=col if kind == "periodic" else "white", elinewidth=0.8, capsize=0,
                            label=f"{LABEL[v]}: {kind}")
            tr = (r["variant"] == v) & ~r["converged"]
            if log and np.any(tr):
                ax.plot(r["speed"][tr] + dx, np.maximum(r["amplitude"][tr], a_eq), "+", ms=5, color=col, alpha=0.45,
                        label=f"{LABEL[v]}: run not converged (not used)")
            for k, h in enumerate(diag.hopf.get(v, [])):
                ax.axvline(h["speed"], ls="--", lw=0.8, color=col, alpha=0.6,
                           label=f"{LABEL[v]}: linear Hopf speed" if k == 0 else None)
        if diag.basin is not None and np.any(diag.basin["found"]):
            b = diag.basin.select(diag.basin["found"])
            ax.plot(grid, _gapped(grid, b["speed"], b["boundary"]), ":", color="tab:red", lw=1.5,
                    label="basin boundary θ0 (unstable solution estimate)")
        if recording_points is not None and len(recording_points):
            rp = recording_points
            for v in np.unique(rp["variant"]):
                for d, mk in (("up", "*"), ("down", "P"), ("hold", "D")):
                    mm = (rp["variant"] == v) & (rp["direction"] == d)
                    if np.any(mm):
                        y = np.maximum(rp["amplitude"][mm], a_eq) if log else rp["amplitude"][mm]
                        ax.plot(rp["speed"][mm], y, mk, ms=9, color="tab:green" if v == "nes" else "tab:purple",
                                mec="k", mew=0.5, label=f"recording {LABEL.get(str(v), v)}, {d}")
        ax.set_ylabel("steady amplitude A_θ [rad]" + (f" (log; equilibria at {a_eq:g})" if log else ""))
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("speed u [m/s]")
    uniq: dict[str, Any] = {}
    for ax in axes:
        h, lab = ax.get_legend_handles_labels()
        for hh, ll in zip(h, lab, strict=True):
            uniq.setdefault(ll, hh)
    order = [LABEL[v] for v in diag.settings["variants"]]
    cats = ("periodic", "modulated", "mixed", "equilibrium", "not converged", "Hopf")

    def rank(label: str) -> tuple[int, int]:
        vi = next((i for i, o in enumerate(order) if label.startswith(o + ":")), len(order))
        return vi, next((i for i, k in enumerate(cats) if k in label), len(cats))

    uniq = {k: uniq[k] for k in sorted(uniq, key=rank)}
    axes[1].legend(uniq.values(), uniq.keys(), fontsize=8, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.12),
                   frameon=False)
    axes[0].set_title(title or "Single-wheel bifurcation diagram: one marker per coexisting solution", fontsize=10)
    return _save(fig, path)


def _gapped(grid: np.ndarray, speeds: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` on the speed ``grid`` with NaN where a speed has none: a line drawn through it
    breaks there instead of joining points across the gap."""
    out = np.full(grid.size, np.nan)
    for u, v in zip(speeds, values, strict=True):
        out[np.argmin(np.abs(grid - u))] = v
    return out


def plot_epsilon_vs_speed(diag: BifurcationDiagram, path: str | Path) -> Path:
    """ε (Eq. 23) of each coexisting NES solution vs speed (log scale). The low solution is joined
    only between adjacent grid speeds where ε is defined and > 0; ε = 0 (the NES run comes to rest,
    the wheel without NES oscillates) is drawn at the axis floor and said so; where both runs come
    to rest ε = 0/0 is undefined: no point (a gap), the speeds shaded."""
    e = diag.epsilon()
    fig, ax = plt.subplots(figsize=(8.0, 5.6), dpi=110)
    grid = np.unique(np.asarray(diag.settings["speeds"], dtype=float))
    step = float(np.min(np.diff(grid))) if grid.size > 1 else 1.0
    if len(e):
        eps = e["epsilon"]
        pos = np.isfinite(eps) & (eps > 0)
        floor = 10 ** np.floor(np.log10(np.min(eps[pos]) / 3.0)) if np.any(pos) else 1e-3
        low = pos & (eps < 0.5)
        ax.semilogy(grid, _gapped(grid, e["speed"][low], eps[low]), "o-", color="k", ms=4,
                    label="low-amplitude NES solution")
        high = pos & (eps >= 0.5)
        ax.semilogy(e["speed"][high], eps[high], "s", color="tab:red", ms=5, mfc="none",
                    label="high-amplitude NES solution (LCO)")
        zero = eps == 0.0
        if np.any(zero):
            ax.plot(e["speed"][zero], np.full(int(np.sum(zero)), floor), "v", color="tab:blue", ms=7,
                    label=f"ε = 0: NES run at rest, no-NES LCO (drawn at the floor {floor:g})")
        und = np.unique(e["speed"][~e["defined"] & ~np.isinf(eps)])
        for k, u in enumerate(und):
            ax.axvspan(u - step / 2, u + step / 2, color="0.88", lw=0, zorder=0,
                       label="ε undefined (0/0): both runs at rest" if k == 0 else None)
        ax.set_ylim(bottom=floor / 1.5)
    ax.axhline(0.09, ls=":", color="tab:green", label="paper: ε_min ≈ 0.09 at u = 20 m/s")
    ax.set_xlabel("speed u [m/s]")
    ax.set_ylabel("ε = A_nes / A_sws (Eq. 23) [-]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    ax.set_title("Energy ratio ε of the coexisting NES solutions", fontsize=10)
    return _save(fig, path)


def plot_time_histories(histories: Sequence[SwsHistory], path: str | Path, t_max: float | None = None) -> Path:
    """θ(t) and the NES stroke e_y(t) of each run (Fig. 7b), one row per run."""
    n = len(histories)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.3 * n + 0.4), dpi=110, squeeze=False)
    for ax, h in zip(axes[:, 0], histories, strict=True):
        m = slice(None) if t_max is None else h.t <= t_max
        ax.plot(h.t[m], h.theta[m], color="tab:blue", lw=0.7, label="θ [rad]")
        ax.set_ylabel("θ [rad]")
        ax.set_title(h.label, fontsize=9, loc="left")
        if h.nes:
            ax2 = ax.twinx()
            ax2.plot(h.t[m], h.stroke[m] * 1e3, color="tab:red", lw=0.6, alpha=0.7, label="e_y [mm]")
            ax2.set_ylabel("NES stroke e_y [mm]", color="tab:red")
            l1, n1 = ax.get_legend_handles_labels()
            l2, n2 = ax2.get_legend_handles_labels()
            _legend_above(ax, l1 + l2, n1 + n2)
        else:
            _legend_above(ax)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time t [s]")
    return _save(fig, path)


def plot_dynamics(histories: Sequence[SwsHistory | VehicleHistory], path: str | Path, t_transient: float = 20.0,
                  poincare: str = "strobe") -> Path:
    """Per run (rows): time history of θ, amplitude spectrum, Poincaré points and phase plane
    (θ, θ') after ``t_transient`` (Fig. 4c, 14d-e). ``poincare``: 'strobe' (θ, θ') sampled once per
    dominant period, or 'section' (θ' = 0 downward: return map θ_n → θ_n+1)."""
    n = len(histories)
    fig, axes = plt.subplots(n, 4, figsize=(14, 2.8 * n + 0.4), dpi=100, squeeze=False)
    for row, h in zip(axes, histories, strict=True):
        sl = h.after(t_transient)
        t, th, rate = h.t[sl], h.theta[sl], h.rate[sl]
        row[0].plot(h.t, h.theta, lw=0.6, color="tab:blue")
        row[0].axvspan(h.t[0], t_transient, color="0.9")
        row[0].set_xlabel("time t [s]")
        row[0].set_ylabel("θ [rad]")
        row[0].set_title(f"{h.label}\n(grey: transient, discarded)", fontsize=9)
        row[1].set_title("amplitude spectrum |Θ(f)|", fontsize=9)
        row[2].set_title("Poincaré: θ' = 0 return map" if poincare == "section"
                         else "Poincaré: stroboscopic, once per period", fontsize=9)
        row[3].set_title("phase plane (after the transient)", fontsize=9)
        dt = float(h.t[1] - h.t[0]) if h.t.size > 1 else 1.0
        f, X = spectrum(th, dt)
        row[1].semilogy(f, np.maximum(X, 1e-12), lw=0.8, color="tab:purple", label="|Θ(f)|")
        row[1].set_xlim(0, 20)
        row[1].set_xlabel("frequency f [Hz]")
        row[1].set_ylabel("amplitude spectrum [rad]")
        st = np.column_stack([th, rate])
        if poincare == "section":
            _, xc = poincare_section(t, st, 1)
            if xc.shape[0] > 1:
                row[2].plot(xc[:-1, 0], xc[1:, 0], ".", ms=3, color="k", label="θ' = 0 section")
            row[2].set_xlabel("θ_n [rad]")
            row[2].set_ylabel("θ_n+1 [rad]")
        else:
            _, xs = stroboscopic(t, st)
            row[2].plot(xs[:, 0], xs[:, 1], ".", ms=3, color="k", label="stroboscopic (1/f)")
            row[2].set_xlabel("θ [rad]")
            row[2].set_ylabel("θ' [rad/s]")
        row[3].plot(th, rate, lw=0.4, color="tab:green", label="trajectory")
        row[3].set_xlabel("θ [rad]")
        row[3].set_ylabel("θ' [rad/s]")
        for ax in row:
            ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_energy(pairs: Mapping[str, tuple[SwsHistory, SwsHistory]], path: str | Path) -> Path:
    """Fig. 8: per case (column), mechanical energy without and with NES (same initial condition,
    hence the same input energy), the NES's share and the cumulative dissipation."""
    n = len(pairs)
    fig, axes = plt.subplots(2, n, figsize=(6.5 * n, 6.5), dpi=100, squeeze=False)
    for j, (name, (h_no, h_nes)) in enumerate(pairs.items()):
        e0, e1 = sws_energy(h_no), sws_energy(h_nes)
        ax = axes[0, j]
        ax.semilogy(e0.t, np.maximum(e0.E_total, 1e-12), color="tab:blue", lw=0.7, label="without NES: E_wheel")
        ax.semilogy(e1.t, np.maximum(e1.E_total, 1e-12), color="k", lw=0.7,
                    label="with NES: E_wheel + E_nes")
        ax.semilogy(e1.t, np.maximum(e1.E_nes, 1e-12), color="tab:red", lw=0.5, alpha=0.7,
                    label="with NES: E_nes")
        ax.set_ylabel("mechanical energy [J]")
        ax.set_title(f"{name}: mechanical energy", fontsize=9)
        ax = axes[1, j]
        ax.plot(e0.t, e0.D_wheel, color="tab:blue", label="without NES: dissipated, wheel damper")
        ax.plot(e1.t, e1.D_wheel, color="k", label="with NES: dissipated, wheel damper")
        ax.plot(e1.t, e1.D_nes, color="tab:red", label="with NES: dissipated, NES damper")
        ax.plot(e0.t, e0.W_tyre, "--", color="tab:blue", lw=0.8, label="without NES: tyre input ∫P_tyre")
        ax.plot(e1.t, e1.W_tyre, "--", color="k", lw=0.8, label="with NES: tyre input ∫P_tyre")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("cumulative energy [J]")
        ax.set_title(f"{name}: dissipation and input", fontsize=9)
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    return _save(fig, path)


def plot_nes_grid(grid: NesGrid, path: str | Path) -> Path:
    """Heatmaps of ε (Eq. 23) over ω_s² × ζ_s for each θ0, and the fraction of θ0 reaching the low
    solution (Figs. 10-11 analogue). The paper's points are marked."""
    n = len(grid.theta0s) + 1
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.9), dpi=100, squeeze=False)
    X, Y = np.meshgrid(grid.zeta_s, grid.omega_s2)
    eps = grid.epsilon
    for k in range(n):
        ax = axes[0, k]
        if k < len(grid.theta0s):
            z = np.log10(np.clip(eps[:, :, k], 1e-3, 10))
            pc = ax.pcolormesh(X, Y, z, shading="nearest", cmap="viridis", vmin=-2.5, vmax=0.2)
            fig.colorbar(pc, ax=ax, label="log10 ε [-]")
            ax.set_title(f"ε at u = {grid.speed:g} m/s, θ0 = {grid.theta0s[k]:g} rad", fontsize=9)
        else:
            pc = ax.pcolormesh(X, Y, grid.low_fraction, shading="nearest", cmap="magma", vmin=0, vmax=1)
            fig.colorbar(pc, ax=ax, label=f"fraction of θ0 with ε < {grid.eps_good:g}")
            ax.set_title("low-solution fraction (basin proxy)", fontsize=9)
        ax.set_yscale("log")
        ax.plot([9.0], [2.4e4**2], "r*", ms=10, label="paper Sect. 3.2.1 (ζ_s 9, ω_s 2.4e4)")
        ax.plot([3.9, 12.0], [556e6, 556e6], "wo", mec="k", ms=6, label="paper Sect. 3.3 (ω_s² 556e6)")
        ax.set_xlabel("ζ_s = C_NES/m_s [1/s]")
        ax.set_ylabel("ω_s² = K_NES/m_s [1/(m s)²]")
        ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def plot_robustness(rob: Robustness, path: str | Path) -> Path:
    """ε (Eq. 23) vs δk_s and δζ_s (Eq. 25), as Fig. 12, with the paper's tolerance limits."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9), dpi=100)
    r = rob.runs
    for ax, p, unit, lims in ((axes[0], "delta_zeta_s", "1/s", (-3.7, 5.0)),
                              (axes[1], "delta_k_s", "1/s²", (None, 1.75e3))):
        for th in np.unique(r["theta0"]):
            v, e = rob.curve(p, float(th))
            ax.semilogy(v, np.maximum(e, 1e-4), "o-", ms=4, label=f"model, θ0 = {th:g} rad")
        for x in lims:
            if x is not None:
                ax.axvline(x, ls=":", color="tab:red")
        ax.axvline(np.nan, ls=":", color="tab:red", label="paper tolerance limit")
        ax.axhline(rob.eps_good, ls="--", color="0.5", lw=0.8, label=f"ε = {rob.eps_good:g}")
        ax.set_xlabel(f"{'δζ_s' if p == 'delta_zeta_s' else 'δk_s'} [{unit}]")
        ax.set_ylabel(f"ε at u = {rob.speed:g} m/s [-] (ε < 1e-4 drawn at 1e-4)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[0].set_title("(a) damping uncertainty", fontsize=9)
    axes[1].set_title("(b) stiffness uncertainty", fontsize=9)
    return _save(fig, path)


def attractor_line(speeds: np.ndarray, amps: np.ndarray, grid: np.ndarray, link_factor: float = 2.5,
                   a_eq: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of a line through converged points ``(speeds, amps)`` that joins two of them only at
    adjacent speeds of ``grid`` and on the same attractor (both at rest, or both oscillating with
    amplitudes within ``link_factor``); elsewhere a NaN breaks the line."""
    o = np.argsort(speeds)
    sp, am = np.asarray(speeds, dtype=float)[o], np.asarray(amps, dtype=float)[o]
    gi = np.searchsorted(grid, sp - 1e-9)
    xs: list[float] = []
    ys: list[float] = []
    for k in range(sp.size):
        if k > 0:
            rest0, rest1 = am[k - 1] < a_eq, am[k] < a_eq
            same = rest0 and rest1 or (not rest0 and not rest1 and
                                       max(am[k], am[k - 1]) <= link_factor * min(am[k], am[k - 1]))
            if gi[k] - gi[k - 1] != 1 or not same:
                xs.append(float("nan"))
                ys.append(float("nan"))
        xs.append(float(sp[k]))
        ys.append(float(am[k]))
    return np.array(xs), np.array(ys)


def plot_vehicle_bifurcation(vb: VehicleBifurcation, path: str | Path) -> Path:
    """Fig. 14a-c: amplitudes (Eq. 24) of the front and rear steer angles, the lateral speed v_y
    and the yaw rate vs speed, with and without NES (one fresh run per speed and θ0).

    Converged points only are joined, and only at adjacent speeds on the same attractor
    (:func:`attractor_line`); runs whose signal did not converge (steer angles: that wheel; v_y, ω_z:
    any wheel) are marked + and not joined. Variants and initial angles are offset in speed so
    that markers do not overlap."""
    r = vb.runs
    grid = np.unique(r["speed"])
    th0s = np.unique(r["theta0"])
    a_eq = float(vb.settings["rule"]["a_eq"])
    steady = ("equilibrium", "periodic", "modulated")
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), dpi=100)
    panels = ((axes[0], "amp_theta_FL", "kind_theta_FL", "-", True),
              (axes[0], "amp_theta_RL", "kind_theta_RL", "--", False),
              (axes[1], "amp_v_y", None, "-", True), (axes[2], "amp_yaw_rate", None, "-", True))
    for v in vb.settings["variants"]:
        c = COLORS[v]
        for ti, th in enumerate(th0s):
            m = (r["variant"] == v) & (r["theta0"] == th)
            dx = VARIANT_DX.get(v, 0.0) + (ti - 0.5 * (th0s.size - 1)) * 0.08
            mk = "o" if ti == 0 else "s"
            lab = f"{LABEL[v]}, θ0 = {th:g} rad"
            for ax, col, kind_col, ls, filled in panels:
                ok = m & (np.isin(r[kind_col], steady) if kind_col else r["converged"])
                x, y = attractor_line(r["speed"][ok], r[col][ok], grid, a_eq=a_eq)
                ax.plot(x + dx, y, ls=ls, marker=mk, color=c, ms=4.5, lw=0.9, mfc=c if filled else "white",
                        label=lab if filled else None)
                bad = m & ~ok
                if np.any(bad):
                    ax.plot(r["speed"][bad] + dx, r[col][bad], "+", color=c, ms=6, alpha=0.5)
        for k, h in enumerate(vb.hopf.get(v, [])):
            for ax in axes:
                ax.axvline(h["speed"], ls=":", lw=0.8, color=c, alpha=0.6,
                           label=f"{LABEL[v]}: linear Hopf speed" if k == 0 else None)
    axes[0].plot([], [], "+", color="0.4", ms=6, label="+: run not converged (not used)")
    axes[0].plot([], [], "k-", label="(a) solid, filled: front wheel FL")
    axes[0].plot([], [], "k--", marker="o", mfc="white", label="(a) dashed, hollow: rear wheel RL")
    for ax, yl, t in zip(axes, ("steer amplitude A_θ [rad]", "lateral speed amplitude [m/s]",
                                "yaw-rate amplitude [rad/s]"), ("(a) wheel angle", "(b) lateral speed v_y",
                                                               "(c) yaw rate ω_z"), strict=True):
        ax.set_xlabel("speed u [m/s]")
        ax.set_ylabel(yl)
        ax.set_title(t, fontsize=10)
        ax.grid(alpha=0.3)
    uniq: dict[str, Any] = {}
    for ax in axes:
        h, lab = ax.get_legend_handles_labels()
        for hh, ll in zip(h, lab, strict=True):
            uniq.setdefault(ll, hh)
    fig.legend(uniq.values(), uniq.keys(), fontsize=8, ncol=4, loc="upper center", bbox_to_anchor=(0.5, 0.0),
               frameon=False)
    st = vb.settings
    title = f"full vehicle, RK4 dt = {float(st.get('dt', 0.0)) * 1e3:g} ms, runs of {st['rule']['t_end']:g} s"
    sc = st.get("step_check")
    if sc:
        th = sc["amp_theta_FL"]
        title += (f"; half step {sc['dt_half'] * 1e3:g} ms: A_θ,FL within {th['max_abs']:.2g} rad, "
                  f"{len(sc['changed'])}/{sc['n_runs']} runs change kind/attractor")
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def plot_vehicle_path(histories: Sequence[VehicleHistory], path: str | Path) -> Path:
    """Fig. 15f: lateral position Y against the travelled X, with and without NES, plus the
    steer angles of the front and rear left wheels."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), dpi=100)
    extra = iter(("tab:orange", "tab:green", "tab:purple", "tab:brown"))
    used: set[str] = set()
    for h in histories:
        c = COLORS["nes" if h.nes else "no_nes"]
        c = next(extra, c) if c in used else c  # a second run of the same variant gets its own colour
        used.add(c)
        axes[0].plot(h.X, h.Y * 1e3, color=c, lw=0.8, label=h.label)
        axes[1].plot(h.t, h.signals["theta_FL"], color=c, lw=0.5, label=f"FL, {h.label}")
        axes[1].plot(h.t, h.signals["theta_RL"], color=c, lw=0.5, ls="--", alpha=0.7, label=f"RL, {h.label}")
    axes[0].set_xlabel("X [m]")
    axes[0].set_ylabel("lateral position Y [mm]")
    axes[0].set_title("Vehicle path (lane keeping)", fontsize=9)
    axes[1].set_xlabel("time t [s]")
    axes[1].set_ylabel("steer angle θ [rad]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return _save(fig, path)


def plot_recording(data: Mapping[str, Mapping[str, np.ndarray]], segments: Table, path: str | Path) -> Path:
    """Overview of a recording: v_x with the analysed windows shaded, θ per wheel, NES stroke."""
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), dpi=100, sharex=True)
    b = data.get("/chassis/body_state")
    if b is not None:
        axes[0].plot(b["t"], b["v_x"], color="k", lw=1, label="v_x")
    for i in range(len(segments)):
        c = "tab:green" if segments["nes"][i] == "nes" else "tab:purple"
        axes[0].axvspan(segments["t_measure"][i], segments["t_end"][i], color=c, alpha=0.2)
    axes[0].plot([], [], color="tab:green", alpha=0.3, lw=6, label="analysed window, NES")
    axes[0].plot([], [], color="tab:purple", alpha=0.3, lw=6, label="analysed window, no NES")
    axes[0].set_ylabel("speed v_x [m/s]")
    w = data.get("/chassis/wheel_states")
    if w is not None:
        for i, name in enumerate(WHEELS):
            axes[1].plot(w["t"], w["steer_angle"][:, i], lw=0.4, color=WHEEL_COLORS[name], label=name)
    axes[1].set_ylabel("steer angle θ [rad]")
    n = data.get("/chassis/nes_states")
    if n is not None:
        for i, name in enumerate(WHEELS):
            axes[2].plot(n["t"], n["stroke"][:, i] * 1e3, lw=0.4, color=WHEEL_COLORS[name], label=name)
    axes[2].set_ylabel("NES stroke e_y [mm]")
    axes[2].set_xlabel("simulation time t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return _save(fig, path)


def plot_recording_amplitudes(seg: Table, path: str | Path, diag: BifurcationDiagram | None = None) -> Path:
    """Steady amplitude per wheel and segment vs speed (▲ up, ▼ down; green NES, purple no NES),
    over the model's single-wheel diagram when given."""
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8), dpi=100, sharey=True)
    for j, name in enumerate(WHEELS):
        ax = axes[j]
        if diag is not None:
            c = diag.clusters
            for v in ("no_nes", "nes"):
                m = c["variant"] == v
                ax.plot(c["speed"][m], np.maximum(c["amplitude"][m], 1e-5), ".", color=COLORS[v], ms=3,
                        label=f"model SWS {LABEL[v]}")
        for v, col in (("nes", "tab:green"), ("no_nes", "tab:purple")):
            for d, mk in (("up", "^"), ("down", "v"), ("hold", "D")):
                m = (seg["nes"] == v) & (seg["direction"] == d)
                if np.any(m):
                    ax.plot(seg["speed"][m], np.maximum(seg[f"amp_{name}"][m], 1e-5), mk, color=col, ms=6,
                            mec="k", mew=0.4, label=f"recording {LABEL[v]}, {d}")
        ax.set_yscale("log")
        ax.set_xlabel("speed u [m/s]")
        ax.set_title(f"wheel {name}", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("steady amplitude A_θ [rad] (log; below 1e-5 drawn at 1e-5)")
    axes[-1].legend(fontsize=8)
    return _save(fig, path)
