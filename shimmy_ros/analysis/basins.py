"""``shimmy basins``: two-dimensional sections of the basin of attraction of the low NES response.

The paper computes only a 1-D section along θ (Sect. 3.2.3: "entirely obtaining them is
computationally expensive"). With the batched integrator a 200 × 200 section is one tiled sweep:

* section ``theta_rate``: initial conditions (θ0, θ'0) with e_y(0) = 0 (y = lθ), α(0) = 0;
* section ``theta_stroke``: (θ0, e_y0) with θ'(0) = 0.

Each initial condition runs ``rule.t_end`` and is classified with the high-attractor test of
:mod:`shimmy_ros.analysis.targets` (A2 ≥ max(a_floor, gap · A_s), not decaying, or diverged): high,
otherwise low. The **2-D A_BOA** is the fraction of the section's box that reaches the low response
(it depends on the box, which is stated with it). The 1-D bisection boundary ±A_BOA of the same
design (S-1..S-3 on the line θ'0 = 0, e_y0 = 0) is drawn on top. The section is recomputed on a
sub-grid at half the step and the share of cells that change class is reported. On a box symmetric
about 0 only the half θ0 ≤ 0 is integrated: the model is odd, so the other half is its exact mirror
image (:func:`basin_section`).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.analysis.sweep import SweepEngine, SweepError
from shimmy_ros.analysis.tables import write_json
from shimmy_ros.analysis.targets import (
    TargetRule,
    compute_targets,
    high_threshold,
    is_high,
    reference_amplitude,
    settle,
)
from shimmy_ros.cli_common import (
    Command,
    add_config_arguments,
    add_output_arguments,
    emit,
    load_cfg,
    standalone_main,
)
from shimmy_ros.core.model import sws_initial, sws_params
from shimmy_ros.core.params import Config

SECTIONS = {"theta_rate": ("θ0 [rad]", "θ'0 [rad/s]"), "theta_stroke": ("θ0 [rad]", "e_y0 [m]")}
DEFAULT_BOX = {"theta_rate": ((-0.012, 0.012), (-0.25, 0.25)), "theta_stroke": ((-0.012, 0.012), (-0.01, 0.01))}
BASIN_RULE = TargetRule(t_end=15.0, window=5.0)
"""Shorter runs than the maps: only low/high is decided (checked against 30 s in the docs)."""


def _states(section: str, x: np.ndarray, y: np.ndarray, l: float) -> np.ndarray:
    if section == "theta_rate":
        return np.array([sws_initial(float(a), float(b), 0.0, l) for a, b in zip(x, y, strict=True)])
    return np.array([sws_initial(float(a), 0.0, float(b), l) for a, b in zip(x, y, strict=True)])


def basin_tile(cfg: Config, speed: float, section: str, x: list[float], y: list[float], rule: dict[str, Any],
               thr: float) -> dict[str, np.ndarray]:
    """Classify the initial conditions (x[i], y[i]) of one tile: high (True) or low; amplitudes."""
    r = TargetRule.from_dict(rule)
    X = _states(section, np.asarray(x), np.asarray(y), cfg.nes.l)
    P = np.repeat(sws_params(cfg, speed, True)[None, :], X.shape[0], axis=0)
    st = settle(X, P, r)
    return {"high": is_high(st, thr, r), "amplitude": st.amplitude}


@dataclass
class BasinSection:
    """One section: ``high[i, j]`` for x[i] (θ0) × y[j] (θ'0 or e_y0)."""

    section: str
    speed: float
    omega_s2: float
    zeta_s: float
    x: np.ndarray
    y: np.ndarray
    high: np.ndarray
    amplitude: np.ndarray
    A_s: float
    A_BOA_1d: float
    threshold: float
    rule: TargetRule
    seconds: float = 0.0
    engine: str = ""
    step_check: dict[str, Any] = field(default_factory=dict)
    mirrored: bool = False  # rows θ0 > 0 are the mirror images of θ0 < 0 (see basin_section)
    seconds_total: float = 0.0  # wall time of the whole section: 1-D boundary, tiles, half-step check

    @property
    def low_fraction(self) -> float:
        """2-D A_BOA: share of the box that reaches the low response."""
        return float(np.mean(~self.high))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "basin_section", "section": self.section, "axes": SECTIONS[self.section],
                "speed": self.speed, "omega_s2": self.omega_s2, "zeta_s": self.zeta_s, "x": self.x, "y": self.y,
                "box": [[float(self.x.min()), float(self.x.max())], [float(self.y.min()), float(self.y.max())]],
                "shape": list(self.high.shape), "low_fraction": self.low_fraction, "A_s": self.A_s,
                "A_BOA_1d": self.A_BOA_1d, "threshold": self.threshold, "dt": self.rule.dt,
                "rule": self.rule.to_dict(), "seconds": self.seconds, "engine": self.engine,
                "seconds_total": self.seconds_total, "mirrored": self.mirrored, "step_check": self.step_check}

    def to_csv(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        X, Y = np.meshgrid(self.x, self.y, indexing="ij")
        unit = "rad/s" if self.section == "theta_rate" else "m"
        data = np.c_[X.ravel(), Y.ravel(), self.high.ravel().astype(int), self.amplitude.ravel()]
        np.savetxt(p, data, delimiter=",", header=f"theta0 [rad],{'theta_rate0' if unit == 'rad/s' else 'stroke0'} "
                   f"[{unit}],high,amplitude [rad]", comments="", fmt=["%.6g", "%.6g", "%d", "%.6g"])
        return p


def _axis(lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` points from ``lo`` to ``hi``; on a box symmetric about 0 exactly antisymmetric
    (``a[n-1-i] == -a[i]`` bit for bit), so that mirrored initial conditions are exact negatives."""
    a = np.linspace(lo, hi, n)
    return 0.5 * (a - a[::-1]) if lo == -hi else a


def basin_section(cfg: Config, section: str = "theta_rate", speed: float = 20.0, n: int = 200,
                  box: tuple[tuple[float, float], tuple[float, float]] | None = None,
                  rule: TargetRule | None = None, engine: SweepEngine | None = None, rows_per_tile: int = 4,
                  check_every: int = 0, boundary_rule: TargetRule | None = None,
                  symmetric: bool = True) -> BasinSection:
    """The ``n × n`` section ``section`` at ``speed`` for the configuration's NES; ``check_every`` > 0
    recomputes every ``check_every``-th cell (both directions) at half the step. The 1-D boundary
    (A_s, A_BOA) uses ``boundary_rule`` (default: the maps' rule at the section's step).

    ``symmetric`` (default) and a box symmetric about 0 on both axes: only the rows θ0 ≤ 0 are
    integrated and the others are their mirror images, ``high[i, j] = high[n-1-i, n-1-j]``. This is
    exact, not an approximation: the SWS with NES (Eq. 1, 6, 17, 18) is odd, f(−x) = −f(x) (Fmf of
    Eq. 7 and the NES force are odd; IEEE arithmetic negates exactly), and the grid is exactly
    antisymmetric (:func:`_axis`), so the run from −x0 is −x(t) bit for bit (a test compares it with
    the full computation). It halves the cost; ``symmetric=False`` integrates every cell."""
    if section not in SECTIONS:
        raise AnalysisError(f"section {section!r} is not one of {tuple(SECTIONS)}")
    if n < 2:
        raise SweepError(f"n = {n} is out of range: allowed >= 2 (an n × n grid of initial conditions)")
    if check_every < 0:
        raise SweepError(f"check_every = {check_every} is out of range: allowed >= 0 (0: no half-step check)")
    rule = rule or BASIN_RULE
    (x0, x1), (y0, y1) = box or DEFAULT_BOX[section]
    if not (x0 < x1 and y0 < y1):
        raise AnalysisError(f"box {((x0, x1), (y0, y1))}: need LO < HI on both axes")
    engine = engine or SweepEngine(serial=True, progress=False)
    t_start = time.perf_counter()
    m_s = cfg.nes.m_s
    w2, zs = cfg.nes.K_NES / m_s, cfg.nes.C_NES / m_s
    br = boundary_rule or TargetRule(dt=rule.dt)
    a_ref = reference_amplitude(cfg, speed, br)
    tr = compute_targets(cfg, [w2], [zs], speed, br, a_ref, which=("A_s", "A_dis", "A_BOA"))
    A_s = float(tr.values["A_s"][0])
    low = bool(tr.flags["low_exists"][0])
    thr = float(high_threshold(A_s, low, a_ref, rule))
    x = _axis(x0, x1, n)
    y = _axis(y0, y1, n)
    mirror = bool(symmetric and x0 == -x1 and y0 == -y1)
    n_rows = (n + 1) // 2 if mirror else n  # rows integrated (the middle row of an odd n included)
    X, Y = np.meshgrid(x, y, indexing="ij")
    tiles = []
    for s in range(0, n_rows, rows_per_tile):
        e = min(s + rows_per_tile, n_rows)
        tiles.append({"cfg": cfg, "speed": float(speed), "section": section,
                      "x": X[s:e].ravel().tolist(), "y": Y[s:e].ravel().tolist(),
                      "rule": rule.to_dict(), "thr": float(thr)})
    t0 = time.perf_counter()
    res = engine.map("shimmy_ros.analysis.basins:basin_tile", tiles, desc=f"basin {section}")
    high = np.zeros((n, n), dtype=bool)
    amp = np.zeros((n, n))
    high[:n_rows] = np.concatenate([r["high"] for r in res]).reshape(n_rows, n)
    amp[:n_rows] = np.concatenate([r["amplitude"] for r in res]).reshape(n_rows, n)
    if mirror:
        high[n_rows:] = high[: n - n_rows][::-1, ::-1]
        amp[n_rows:] = amp[: n - n_rows][::-1, ::-1]
    sec = BasinSection(section, float(speed), w2, zs, x, y, high, amp, A_s, float(tr.values["A_BOA"][0]),
                       float(thr), rule, time.perf_counter() - t0, engine.describe)
    sec.mirrored = mirror
    if check_every > 0:
        ii = np.arange(0, n_rows, check_every)
        jj = np.arange(0, n, check_every)
        I, J = np.meshgrid(ii, jj, indexing="ij")
        half = rule.half_step()
        t1 = time.perf_counter()
        r = basin_tile(cfg, speed, section, X[I, J].ravel().tolist(), Y[I, J].ravel().tolist(), half.to_dict(), thr)
        ref = sec.high[I, J].ravel()
        changed = int(np.sum(r["high"] != ref))
        sec.step_check = {"dt": rule.dt, "dt_half": half.dt, "every": int(check_every), "n_points": int(ref.size),
                          "changed": changed, "changed_fraction": changed / ref.size,
                          "low_fraction_full": float(np.mean(~ref)), "low_fraction_half": float(np.mean(~r["high"])),
                          "seconds": time.perf_counter() - t1}
    sec.seconds_total = time.perf_counter() - t_start
    return sec


def plot_section(sec: BasinSection, path: str | Path) -> Path:
    from shimmy_ros.analysis.nes_optimise import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 5.6), constrained_layout=True)
    from matplotlib.colors import ListedColormap

    ax.pcolormesh(sec.x, sec.y, sec.high.T.astype(float), shading="nearest",
                  cmap=ListedColormap(["#9ecae1", "#de2d26"]), vmin=0, vmax=1)
    b = sec.A_BOA_1d
    ax.plot([-b, b], [0, 0], "k-", lw=2, label=f"1-D bisection (S-1..S-3): ±A_BOA = ±{b:.4g} rad")
    ax.plot([-b, b], [0, 0], "k|", ms=16, mew=2)
    ax.plot([-sec.A_s, sec.A_s], [0, 0], "wo", ms=5, label=f"±A_s = {sec.A_s:.4g} rad (low response)")
    ax.plot([], [], "s", color="#9ecae1", label=f"→ low response: {100 * sec.low_fraction:.1f} % (2-D A_BOA)")
    ax.plot([], [], "s", color="#de2d26", label="→ high LCO (isola)")
    xl, yl = SECTIONS[sec.section]
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    sc = sec.step_check
    chk = (f"; half step {sc['dt_half'] * 1e3:g} ms: {sc['changed']}/{sc['n_points']} cells change" if sc else "")
    ax.set_title(f"basin of the low response, u = {sec.speed:g} m/s, ω_s² = {sec.omega_s2:.3g}, "
                 f"ζ_s = {sec.zeta_s:.3g}\n"
                 f"{sec.high.shape[0]} × {sec.high.shape[1]}, dt = {sec.rule.dt * 1e3:g} ms, "
                 f"t_end {sec.rule.t_end:g} s{chk}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right", framealpha=0.85)
    return save_figure(fig, path)


# ---------------------------------------------------------------------------------------------
def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``shimmy basins``."""
    from shimmy_ros.analysis.nes_optimise import add_engine_arguments

    add_config_arguments(p)
    add_output_arguments(p, "out/basins")
    p.add_argument("--speeds", default="20", help="speeds [m/s], comma list (default 20)")
    p.add_argument("--section", action="append", choices=tuple(SECTIONS),
                   help="section(s) (repeatable; default both)")
    p.add_argument("--n", type=int, default=200, help="grid points per axis (default 200: 200 × 200)")
    p.add_argument("--theta-box", default=None, help="θ0 range LO:HI [rad] (default -0.012:0.012)")
    p.add_argument("--rate-box", default=None, help="θ'0 range LO:HI [rad/s] (default -0.25:0.25)")
    p.add_argument("--stroke-box", default=None, help="e_y0 range LO:HI [m] (default -0.01:0.01)")
    p.add_argument("--dt", type=float, default=BASIN_RULE.dt, help="integrator step [s] (default 5e-4)")
    p.add_argument("--t-end", type=float, default=BASIN_RULE.t_end, help="simulated time per run [s] (default 15)")
    p.add_argument("--window", type=float, default=BASIN_RULE.window, help="final window [s] (default 5)")
    p.add_argument("--check-every", type=int, default=5, help="half-step check on every k-th cell (0: off)")
    p.add_argument("--no-symmetry", action="store_true",
                   help="integrate every cell (default on a box symmetric about 0: the rows θ0 > 0 are the exact "
                        "mirror images of θ0 < 0, half the cost)")
    add_engine_arguments(p)


def _pair(text: str | None, name: str) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(":"))
    except ValueError as err:
        raise AnalysisError(f"{name} = {text!r} is not LO:HI") from err
    return lo, hi


def main(a: argparse.Namespace) -> int:
    """``shimmy basins``."""
    from shimmy_ros.analysis.nes_optimise import engine_from_args

    cfg = load_cfg(a)
    out = Path(a.out)
    try:
        speeds = [float(s) for s in a.speeds.split(",") if s.strip()]
    except ValueError as err:
        raise AnalysisError(f"--speeds {a.speeds!r} is not a comma list of numbers [m/s]") from err
    if not speeds:
        raise SweepError("--speeds is empty: give at least one speed [m/s]")
    engine = engine_from_args(a, out)
    rule = TargetRule(dt=a.dt, t_end=a.t_end, window=a.window)
    out.mkdir(parents=True, exist_ok=True)
    sections = a.section or list(SECTIONS)
    th = _pair(a.theta_box, "--theta-box")
    results, files, lines = [], [], []
    for u in speeds:
        for s in sections:
            dflt = DEFAULT_BOX[s]
            other = _pair(a.rate_box if s == "theta_rate" else a.stroke_box, "--rate-box/--stroke-box")
            box = (th or dflt[0], other or dflt[1])
            sec = basin_section(cfg, s, u, a.n, box, rule, engine, check_every=a.check_every,
                                symmetric=not a.no_symmetry)
            stem = f"basin_{s}_u{u:g}"
            files += [write_json(out / f"{stem}.json", sec.to_dict()), sec.to_csv(out / f"{stem}.csv"),
                      plot_section(sec, out / f"{stem}.png")]
            d = sec.to_dict()
            d.pop("x")
            d.pop("y")
            results.append(d)
            sc = sec.step_check
            lines.append(f"{s} at u = {u:g} m/s ({a.n} × {a.n}{', mirrored half' if sec.mirrored else ''}, dt = "
                         f"{rule.dt * 1e3:g} ms, {sec.seconds_total:.0f} s): "
                         f"low response from {100 * sec.low_fraction:.1f} % of the box (2-D A_BOA); 1-D A_BOA = "
                         f"{sec.A_BOA_1d:.4g} rad" + (f"; half step: {sc['changed']}/{sc['n_points']} cells change"
                                                     if sc else ""))
    emit(a, {"sections": results, "files": [str(f) for f in files], "tiles": engine.stats},
          "\n".join(lines) + f"\nwritten to {out}/")
    return 0


DESCRIPTION = (
    "2-D sections of the basin of attraction of the low NES response ((θ0, θ'0) and (θ0, e_y0)) on n × n grids, "
    "with the 1-D bisection boundary on top and the 2-D A_BOA; tiled on Dask. PNG, JSON, CSV to --out.")
BASINS = Command("basins", "2-D basins of attraction of the low NES response (Dask)", add_arguments, main,
                 DESCRIPTION)
"""The ``shimmy basins`` command (registered in ``shimmy_ros/cli.py``)."""


def run(argv: Sequence[str] | None = None) -> int:
    """``python -m shimmy_ros.analysis.basins ARGS`` (same as ``shimmy basins ARGS``)."""
    return standalone_main(BASINS, argv)  # type: ignore[arg-type]


if __name__ == "__main__":
    sys.exit(run())
