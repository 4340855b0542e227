"""``shimmy nes-optimise``: the paper's NES design against the global dynamics (Sect. 3.2-3.4).

* ε minimisation at u = 20 m/s over (ω_s, ζ_s) by Nelder-Mead from several starts (Sect. 3.2.1;
  paper: ε_min = 0.09 at ω_s ≈ 2.4e4, ζ_s = 9);
* maps of the six targets A_s, A_dis, A_BOA, u_is,min, u_is,max, Δu_is over (ω_s², ζ_s)
  (Figs. 10-11; paper: optimum ω_s² ≈ 556e6 with ζ_s = 3.9 (Fig. 10) and 12.0 (Fig. 11)), tiled on
  the sweep engine (:mod:`shimmy_ros.analysis.sweep`), each grid optimum refined by Nelder-Mead;
* the step check: the targets at the grid optima and on a sub-grid recomputed at half the step;
* robustness (Eq. 25, Fig. 12): critical δk_s and δζ_s at several speeds by bisection to 1 %.

Definitions of the targets: :mod:`shimmy_ros.analysis.targets` and docs/nes_design.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.analysis.sweep import SweepEngine, SweepError
from shimmy_ros.analysis.tables import Table, write_json
from shimmy_ros.analysis.targets import (
    ISOLA_CONT_FIELDS,
    PAPER_OPTIMA,
    SENSE,
    TARGET_UNITS,
    TARGETS,
    TargetRule,
    boa_curve,
    compute_targets,
    critical_uncertainty,
    design_config,
    isola_continuation,
    isola_probe_speeds,
    minimise_epsilon,
    reference_amplitude,
    refine_target,
)
from shimmy_ros.cli_common import (
    Command,
    add_config_arguments,
    add_output_arguments,
    emit,
    load_cfg,
    standalone_main,
)
from shimmy_ros.core.params import Config

DEFAULT_OMEGA_S2 = (1e8, 3.0e9)  # 1/(m s)^2, log-spaced
DEFAULT_ZETA_S = (1.0, 18.0)  # 1/s, linear
DEFAULT_STARTS = ((2.4e4, 9.0), (1.5e4, 4.0), (3.5e4, 14.0), (2.0e4, 2.0))  # (ω_s, ζ_s)
DEFAULT_ROBUST_SPEEDS = (16.0, 20.0, 24.0)
MAP_VALUES = TARGETS + ("epsilon", "A_high")
MAP_FLAGS = ("low_exists", "boa_censored", "u_min_censored", "u_max_censored")


def check_axes(omega_s2: np.ndarray, zeta_s: np.ndarray) -> None:
    """One clear error for an empty or out-of-range map axis."""
    if omega_s2.size == 0:
        raise SweepError("omega_s2 grid is empty: give at least one value > 0 [1/(m s)^2]")
    if zeta_s.size == 0:
        raise SweepError("zeta_s grid is empty: give at least one value >= 0 [1/s]")
    bad = omega_s2[~(np.isfinite(omega_s2) & (omega_s2 > 0))]
    if bad.size:
        raise SweepError(f"omega_s2 = {bad[0]:g} 1/(m s)^2 is out of range: allowed > 0")
    bad = zeta_s[~(np.isfinite(zeta_s) & (zeta_s >= 0))]
    if bad.size:
        raise SweepError(f"zeta_s = {bad[0]:g} 1/s is out of range: allowed >= 0")


def target_tile(cfg: Config, omega_s2: list[float], zeta_s: list[float], speed: float,
                rule: dict[str, Any], a_ref: float) -> dict[str, np.ndarray]:
    """One tile of the map (a module-level function, so that Dask workers can import it)."""
    r = compute_targets(cfg, omega_s2, zeta_s, speed, TargetRule.from_dict(rule), a_ref)
    return r.to_arrays()


def isola_tile(cfg: Config, omega_s2: list[float], zeta_s: list[float], u_probe: list[float],
               theta0: list[float], u_range: list[float], ds_max: float, code: str = "") -> dict[str, np.ndarray]:
    """One tile of the continuation-based isola map (:func:`~shimmy_ros.analysis.targets.isola_continuation`
    per design). ``code`` (the continuation's source version) only enters the tile cache key."""
    rows = [isola_continuation(design_config(cfg, w, z), u_probe, theta0, u_range, ds_max)
            for w, z in zip(omega_s2, zeta_s, strict=True)]
    return {k: np.array([r[k] for r in rows]) for k in ISOLA_CONT_FIELDS}


@dataclass
class IsolaComparison:
    """u_is,min / u_is,max / Δu_is from the continuation on a sub-grid of a target map, beside the
    brute-force values of the same designs (arrays (nW, nZ))."""

    omega_s2: np.ndarray
    zeta_s: np.ndarray
    continuation: dict[str, np.ndarray]
    bruteforce: dict[str, np.ndarray]
    u_tol: float
    u_probe: tuple[float, ...]
    engine: str = ""
    seconds: float = 0.0

    def summary(self) -> dict[str, Any]:
        """Where both find the isola: the differences of both ends (censored brute-force ends left
        out); counts of the designs where only one of them finds it."""
        c, b = self.continuation, self.bruteforce
        fc, fb = np.isfinite(c["u_is_min"]), np.isfinite(b["u_is_min"])
        out: dict[str, Any] = {"n_designs": int(fc.size), "both": int(np.sum(fc & fb)),
                               "continuation_only": int(np.sum(fc & ~fb)), "bruteforce_only": int(np.sum(~fc & fb)),
                               "neither": int(np.sum(~fc & ~fb)), "u_tol": self.u_tol}
        for end, flag in (("u_is_min", "u_min_censored"), ("u_is_max", "u_max_censored")):
            m = fc & fb & ~b[flag].astype(bool)
            d = c[end][m] - b[end][m]
            out[end] = {"n_compared": int(m.sum()), "max_abs_diff": float(np.max(np.abs(d))) if d.size else 0.0,
                        "median_diff": float(np.median(d)) if d.size else 0.0,
                        "n_within_u_tol": int(np.sum(np.abs(d) <= self.u_tol)),
                        "n_censored": int(np.sum(fc & fb & b[flag].astype(bool)))}
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"omega_s2": self.omega_s2, "zeta_s": self.zeta_s, "continuation": self.continuation,
                "bruteforce": self.bruteforce, "u_tol": self.u_tol, "u_probe": list(self.u_probe),
                "engine": self.engine, "seconds": self.seconds, "summary": self.summary()}

    def table(self) -> Table:
        rows = []
        for i, w in enumerate(self.omega_s2):
            for j, z in enumerate(self.zeta_s):
                row: dict[str, Any] = {"omega_s2": float(w), "zeta_s": float(z)}
                row.update({f"{k}_cont": float(v[i, j]) for k, v in self.continuation.items()})
                row.update({f"{k}_bf": float(v[i, j]) for k, v in self.bruteforce.items()})
                rows.append(row)
        return Table.from_rows(rows, {"omega_s2": "1/(m s)^2", "zeta_s": "1/s"})


def isola_summary_text(sm: Mapping[str, Any]) -> str:
    """One line of :meth:`IsolaComparison.summary` (the command's output and the report)."""
    ends = "; ".join(f"{e}: max difference {sm[e]['max_abs_diff']:.3g} m/s, {sm[e]['n_within_u_tol']} of "
                     f"{sm[e]['n_compared']} within {sm['u_tol']:g} m/s" for e in ("u_is_min", "u_is_max"))
    return (f"both find it at {sm['both']}, continuation only {sm['continuation_only']}, brute force only "
            f"{sm['bruteforce_only']}, neither {sm['neither']}; {ends}")


def isola_map(cfg: Config, maps: TargetMaps, every: int = 4, engine: SweepEngine | None = None,
              theta0: Sequence[float] | None = None, u_range: Sequence[float] = (3.0, 60.0),
              ds_max: float = 0.06, tile_size: int = 4) -> IsolaComparison:
    """The isola targets from the continuation (§1) on every ``every``-th design of ``maps`` in both
    directions (a coarser grid: one continuation per design), on the sweep engine, beside the
    brute-force values of the same designs (taken from ``maps``)."""
    if every < 1:
        raise SweepError(f"every = {every} is out of range: allowed >= 1")
    if tile_size < 1:
        raise SweepError(f"tile_size = {tile_size} is out of range: allowed >= 1")
    from shimmy_ros.analysis.sweep import code_version

    engine = engine or SweepEngine(serial=True, progress=False)
    i = np.arange(0, maps.omega_s2.size, every)
    j = np.arange(0, maps.zeta_s.size, every)
    I, J = np.meshgrid(i, j, indexing="ij")
    fw, fz = maps.omega_s2[I.ravel()], maps.zeta_s[J.ravel()]
    probes = list(isola_probe_speeds(maps.rule, maps.speed))
    th = [maps.rule.theta_high] if theta0 is None else [float(t) for t in theta0]
    code = code_version(("shimmy_ros.analysis.continuation", "shimmy_ros.core.shooting"))
    tiles = [{"cfg": cfg, "omega_s2": fw[s:s + tile_size].tolist(), "zeta_s": fz[s:s + tile_size].tolist(),
              "u_probe": probes, "theta0": th, "u_range": [float(u) for u in u_range], "ds_max": float(ds_max),
              "code": code} for s in range(0, fw.size, tile_size)]
    t0 = time.perf_counter()
    res = engine.map("shimmy_ros.analysis.nes_optimise:isola_tile", tiles, desc="isola by continuation")
    seconds = time.perf_counter() - t0
    cont = {k: np.concatenate([r[k] for r in res]).reshape(I.shape) for k in ISOLA_CONT_FIELDS}
    bf = {k: maps.values[k][I, J] for k in ("u_is_min", "u_is_max", "du_is", "u_min_censored", "u_max_censored")}
    return IsolaComparison(maps.omega_s2[i], maps.zeta_s[j], cont, bf, maps.rule.u_tol, tuple(probes),
                           engine.describe, seconds)


def plot_isola_comparison(cmp: IsolaComparison, path: str | Path) -> Path:
    """Continuation-based u_is,min / u_is,max / Δu_is (top) and continuation − brute force (bottom;
    hatched: brute-force end censored at the scan edge)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5), constrained_layout=True)
    for k, t in enumerate(("u_is_min", "u_is_max", "du_is")):
        for row, (v, title, cmap) in enumerate((
                (cmp.continuation[t], f"{t} from the continuation [m/s]", "viridis"),
                (cmp.continuation[t] - cmp.bruteforce[t], f"{t}: continuation − brute force [m/s]", "coolwarm"))):
            ax = axes[row, k]
            vm = np.ma.masked_invalid(v)
            kw: dict[str, Any] = {"shading": "nearest", "cmap": cmap}
            if row == 1:
                lim = float(np.nanmax(np.abs(v))) if np.isfinite(v).any() else 1.0
                kw.update(vmin=-max(lim, cmp.u_tol), vmax=max(lim, cmp.u_tol))
            m = ax.pcolormesh(cmp.zeta_s, cmp.omega_s2, vm, **kw)
            fig.colorbar(m, ax=ax)
            for r_ in range(v.shape[0]):  # the value in every cell (a coarse grid)
                for c_ in range(v.shape[1]):
                    ax.text(cmp.zeta_s[c_], cmp.omega_s2[r_], "-" if not np.isfinite(v[r_, c_]) else
                            f"{v[r_, c_]:.2f}", ha="center", va="center", fontsize=7)
            if row == 1 and t != "du_is":
                flag = cmp.bruteforce["u_min_censored" if t == "u_is_min" else "u_max_censored"].astype(bool)
                ii, jj = np.nonzero(flag)
                ax.plot(cmp.zeta_s[jj], cmp.omega_s2[ii], "kx", ms=6, label="brute force censored")
                if ii.size:
                    ax.legend(fontsize=7)
            ax.set_yscale("log")
            ax.set_title(title, fontsize=10)
            ax.set_xlabel("ζ_s [1/s]")
            ax.set_ylabel("ω_s² [1/(m s)²]")
    fig.suptitle(f"isola from the continuation vs brute force ({cmp.omega_s2.size} × {cmp.zeta_s.size} designs; "
                 f"seeds at {', '.join(f'{u:g}' for u in cmp.u_probe)} m/s; brute-force bisection u_tol = "
                 f"{cmp.u_tol:g} m/s)")
    return _save(fig, path)


@dataclass
class TargetMaps:
    """The six targets (and ε, A_high, flags) on the grid ω_s² (rows) × ζ_s (columns)."""

    speed: float
    omega_s2: np.ndarray
    zeta_s: np.ndarray
    values: dict[str, np.ndarray]  # (nW, nZ) each
    rule: TargetRule
    a_ref: float
    engine: str = ""
    seconds: float = 0.0
    tiles: dict[str, int] = field(default_factory=dict)
    refined: dict[str, dict[str, Any]] = field(default_factory=dict)
    step_check: dict[str, Any] = field(default_factory=dict)

    def best(self, target: str) -> dict[str, Any]:
        """Grid optimum of ``target`` (sense of :data:`SENSE`; NaN cells never win)."""
        v = self.values[target]
        key = np.where(np.isfinite(v), v if SENSE[target] == "min" else -v, np.inf)
        i, j = np.unravel_index(int(np.argmin(key)), v.shape)
        return {"target": target, "omega_s2": float(self.omega_s2[i]), "zeta_s": float(self.zeta_s[j]),
                "value": float(v[i, j]), "i": int(i), "j": int(j),
                "on_edge": bool(i in (0, v.shape[0] - 1) or j in (0, v.shape[1] - 1))}

    def table(self) -> Table:
        rows = []
        for i, w in enumerate(self.omega_s2):
            for j, z in enumerate(self.zeta_s):
                row: dict[str, Any] = {"omega_s2": float(w), "zeta_s": float(z)}
                for k, a in self.values.items():
                    row[k] = float(a[i, j])
                rows.append(row)
        return Table.from_rows(rows, {k: u for k, u in TARGET_UNITS.items() if u} | {"A_high": "rad"})

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "nes_target_maps", "speed": self.speed, "omega_s2": self.omega_s2, "zeta_s": self.zeta_s,
                "values": self.values, "rule": self.rule.to_dict(), "dt": self.rule.dt, "a_ref": self.a_ref,
                "engine": self.engine, "seconds": self.seconds, "tiles": self.tiles,
                "best": {t: self.best(t) for t in TARGETS}, "refined": self.refined,
                "step_check": self.step_check, "paper": PAPER_OPTIMA, "units": TARGET_UNITS}


def target_maps(cfg: Config, omega_s2: np.ndarray, zeta_s: np.ndarray, speed: float = 20.0,
                rule: TargetRule | None = None, engine: SweepEngine | None = None,
                tile_size: int | None = None) -> TargetMaps:
    """All six targets on the grid ``omega_s2 × zeta_s``; one tile = ``tile_size`` grid points
    (default: one ω_s² row)."""
    rule = rule or TargetRule()
    w2 = np.asarray(omega_s2, dtype=float).ravel()
    zs = np.asarray(zeta_s, dtype=float).ravel()
    check_axes(w2, zs)
    engine = engine or SweepEngine(serial=True, progress=False)
    a_ref = reference_amplitude(cfg, speed, rule)
    W, Z = np.meshgrid(w2, zs, indexing="ij")
    fw, fz = W.ravel(), Z.ravel()
    ts = int(tile_size or zs.size)
    if ts < 1:
        raise SweepError(f"tile_size = {ts} is out of range: allowed >= 1")
    tiles = [{"cfg": cfg, "omega_s2": fw[s:s + ts].tolist(), "zeta_s": fz[s:s + ts].tolist(), "speed": float(speed),
              "rule": rule.to_dict(), "a_ref": a_ref} for s in range(0, fw.size, ts)]
    t0 = time.perf_counter()
    before = dict(engine.stats)
    res = engine.map("shimmy_ros.analysis.nes_optimise:target_tile", tiles, desc="NES target map")
    seconds = time.perf_counter() - t0
    values = {}
    for k in MAP_VALUES + MAP_FLAGS:
        values[k] = np.concatenate([r[k] for r in res]).reshape(W.shape)
    return TargetMaps(float(speed), w2, zs, values, rule, a_ref, engine.describe, seconds,
                      {k: engine.stats[k] - before.get(k, 0) for k in engine.stats})


def refine_all(cfg: Config, maps: TargetMaps, targets: Sequence[str] = TARGETS, max_eval: int = 24) -> None:
    """Nelder-Mead refinement of every grid optimum (inside the map's bounds); into ``maps.refined``."""
    bounds = ((float(maps.omega_s2.min()), float(maps.omega_s2.max())),
              (float(maps.zeta_s.min()), float(maps.zeta_s.max())))
    for t in targets:
        b = maps.best(t)
        if not math.isfinite(b["value"]):
            maps.refined[t] = {**b, "refined": False}
            continue
        r = refine_target(cfg, t, b["omega_s2"], max(b["zeta_s"], 1e-3), maps.speed, maps.rule, max_eval, bounds)
        maps.refined[t] = {**r, "grid": b}


def step_check(cfg: Config, maps: TargetMaps, every: int = 6) -> dict[str, Any]:
    """Targets recomputed at half the step on a sub-grid (every ``every``-th cell in both
    directions) and at the refined optima; the largest differences per target."""
    i = np.arange(0, maps.omega_s2.size, every)
    j = np.arange(0, maps.zeta_s.size, every)
    I, J = np.meshgrid(i, j, indexing="ij")
    w2 = maps.omega_s2[I.ravel()]
    zs = maps.zeta_s[J.ravel()]
    opt = [(r["omega_s2"], r["zeta_s"]) for r in maps.refined.values() if "value" in r and "omega_s2" in r]
    w2x = np.r_[w2, [o[0] for o in opt]]
    zsx = np.r_[zs, [o[1] for o in opt]]
    full = compute_targets(cfg, w2x, zsx, maps.speed, maps.rule, maps.a_ref)
    half_rule = maps.rule.half_step()
    half = compute_targets(cfg, w2x, zsx, maps.speed, half_rule, reference_amplitude(cfg, maps.speed, half_rule))
    out: dict[str, Any] = {"dt": maps.rule.dt, "dt_half": half_rule.dt, "n_points": int(w2x.size), "targets": {}}
    for t in TARGETS + ("epsilon",):
        a, b = full.values[t], half.values[t]
        both = np.isfinite(a) & np.isfinite(b)
        d = np.abs(a[both] - b[both])
        rel = d / np.maximum(np.abs(b[both]), 1e-12)
        out["targets"][t] = {"max_abs_diff": float(d.max()) if d.size else 0.0,
                             "median_rel_diff": float(np.median(rel)) if rel.size else 0.0,
                             "max_rel_diff": float(rel.max()) if rel.size else 0.0,
                             "n_nan_mismatch": int(np.sum(np.isfinite(a) != np.isfinite(b))),
                             "unit": TARGET_UNITS[t]}
    low_a = full.flags["low_exists"]
    low_b = half.flags["low_exists"]
    out["attractor_mismatch"] = int(np.sum(low_a != low_b))
    maps.step_check = out
    return out


# ---------------------------------------------------------------------------------------------
def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (imported only when a figure is drawn)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | Path) -> Path:
    """Write ``fig`` as PNG (folders created) and close it."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=100)
    pyplot().close(fig)
    return p


_plt, _save = pyplot, save_figure  # the module's own short names


def plot_maps(maps: TargetMaps, path: str | Path, eps_optima: Sequence[dict[str, Any]] = ()) -> Path:
    """Six panels (Figs. 10-11) over (ω_s², ζ_s): grid optimum (white circle), refined optimum (white
    star), the paper's optima (Sect. 3.3: red x at ζ_s 3.9 and 12.0; Sect. 3.2.1: red + at ε_min)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5), constrained_layout=True)
    titles = {"A_s": "A_s: low response [rad] (min)", "A_dis": "A_dis = A_BOA - A_s [rad] (max)",
              "A_BOA": "A_BOA: basin range along θ [rad] (max)", "u_is_min": "u_is,min [m/s] (max)",
              "u_is_max": "u_is,max [m/s] (min)", "du_is": "Δu_is [m/s] (min)"}
    for ax, t in zip(axes.ravel(), TARGETS, strict=True):
        v = maps.values[t]
        m = ax.pcolormesh(maps.zeta_s, maps.omega_s2, np.ma.masked_invalid(v), shading="nearest", cmap="viridis")
        fig.colorbar(m, ax=ax)
        ax.set_yscale("log")
        b = maps.best(t)
        ax.plot(b["zeta_s"], b["omega_s2"], "o", mfc="none", mec="w", ms=10, mew=2, label="grid optimum")
        r = maps.refined.get(t)
        if r and "omega_s2" in r:
            ax.plot(r["zeta_s"], r["omega_s2"], "*", color="w", mec="k", ms=14, label="refined")
        p10, p11, pe = PAPER_OPTIMA["fig10"], PAPER_OPTIMA["fig11"], PAPER_OPTIMA["eps"]
        ax.plot([p10["zeta_s"], p11["zeta_s"]], [p10["omega_s2"], p11["omega_s2"]], "x", color="r", ms=10, mew=2,
                label="paper Sect. 3.3")
        ax.plot(pe["zeta_s"], pe["omega_s2"], "+", color="r", ms=12, mew=2, label="paper ε_min")
        for e in eps_optima:
            ax.plot(e["zeta_s"], e["omega_s"] ** 2, "^", color="orange", mec="k", ms=7)
        ax.set_title(titles[t], fontsize=10)
        ax.set_xlabel("ζ_s [1/s]")
        ax.set_ylabel("ω_s² [1/(m s)²]")
    axes[0, 0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"NES targets at u = {maps.speed:g} m/s ({maps.omega_s2.size} × {maps.zeta_s.size}, "
                 f"dt = {maps.rule.dt * 1e3:g} ms, t_end {maps.rule.t_end:g} s, window {maps.rule.window:g} s); "
                 "orange ▲: Nelder-Mead ε optima")
    return _save(fig, path)


def plot_robustness_bisection(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for ax, p, paper, unit in ((axes[0], "delta_k_s", (1.75e3,), "1/s²"), (axes[1], "delta_zeta_s", (-3.7,), "1/s")):
        r = [x for x in rows if x["parameter"] == p]
        ax.plot([x["speed"] for x in r], [x["critical"] for x in r], "o-", label="critical (bisection, 1 %)")
        for v in paper:
            ax.axhline(v, color="r", ls=":", label=f"paper (u = 20): {v:g}")
        ax.set_xlabel("u [m/s]")
        ax.set_ylabel(f"{p} [{unit}]")
        ax.legend(fontsize=8)
        ax.set_title(f"critical {p} (Eq. 25), dt = {r[0]['dt'] * 1e3:g} ms" if r else p)
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------
# command
# ---------------------------------------------------------------------------------------------
def add_engine_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("sweep engine (Dask distributed)")
    g.add_argument("--serial", action="store_true", help="run the tiles in this process (small jobs; same numbers)")
    g.add_argument("--workers", type=int, default=None, help="LocalCluster worker processes (default: all cores)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="use an existing Dask scheduler, e.g. tcp://host:8786")
    g.add_argument("--resume", action="store_true", help="reuse finished tiles from the cache (OUT/tiles/)")
    g.add_argument("--cache", metavar="DIR", help="tile cache folder (default OUT/tiles)")


def engine_from_args(a: argparse.Namespace, out: Path) -> SweepEngine:
    return SweepEngine(serial=a.serial, workers=a.workers, scheduler=a.scheduler,
                       cache_dir=Path(a.cache) if a.cache else out / "tiles", resume=a.resume,
                       progress=not a.no_progress)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``shimmy nes-optimise``."""
    add_config_arguments(p)
    add_output_arguments(p, "out/nes_optimise")
    p.add_argument("--speed", type=float, default=20.0, help="design speed u [m/s] (default 20)")
    p.add_argument("--omega-s2", default="1e8:3e9:30", help="ω_s² axis [1/(m s)²], LO:HI:N log-spaced")
    p.add_argument("--zeta-s", default="1:18:30", help="ζ_s axis [1/s], LO:HI:N linear (default 1:18:30)")
    p.add_argument("--dt", type=float, default=TargetRule.dt, help="integrator step [s] (default 5e-4)")
    p.add_argument("--t-end", type=float, default=TargetRule.t_end, help="simulated time per run [s] (default 30)")
    p.add_argument("--window", type=float, default=TargetRule.window, help="final window [s] (default 10)")
    p.add_argument("--starts", default=";".join(f"{w:g},{z:g}" for w, z in DEFAULT_STARTS),
                   help="Nelder-Mead starts 'omega_s,zeta_s;...' for the ε minimisation")
    p.add_argument("--robust-speeds", default=",".join(f"{u:g}" for u in DEFAULT_ROBUST_SPEEDS),
                   help="speeds [m/s] of the critical δk_s, δζ_s bisection")
    p.add_argument("--boa-speeds", default="14,16,18,20,22,24,26,28",
                   help="speeds [m/s] of A_s / A_BOA / A_dis for the configuration's NES ('' : none)")
    p.add_argument("--no-refine", action="store_true", help="do not refine the grid optima")
    p.add_argument("--refine-evals", type=int, default=24, help="Nelder-Mead evaluations per refined optimum")
    p.add_argument("--no-step-check", action="store_true", help="skip the half-step check")
    p.add_argument("--step-check-every", type=int, default=6, help="sub-grid of the half-step check (default 6)")
    p.add_argument("--tile-size", type=int, default=None, help="grid points per tile (default: one ω_s² row)")
    p.add_argument("--no-continuation", action="store_true",
                   help="skip the isola range by periodic-orbit continuation at the paper's designs")
    p.add_argument("--isola", choices=("bruteforce", "continuation"), default="bruteforce",
                   help="'continuation': also map u_is,min/u_is,max/Δu_is from the periodic-orbit continuation "
                        "on a coarser sub-grid (--isola-every) and compare with the brute-force map there")
    p.add_argument("--isola-every", type=int, default=4,
                   help="sub-grid of the continuation isola map: every N-th design in both directions (default 4)")
    add_engine_arguments(p)


def _axis(text: str, log: bool, name: str, unit: str) -> np.ndarray:
    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            k = int(n)
            if k < 1:
                raise SweepError(f"{name} = {text!r}: N = {k} is out of range, allowed >= 1 (the grid would be empty)")
            if log:
                if float(lo) <= 0 or float(hi) <= 0:
                    raise SweepError(f"{name} = {text!r}: LO and HI must be > 0 [{unit}] for a log axis")
                return np.logspace(math.log10(float(lo)), math.log10(float(hi)), k)
            return np.linspace(float(lo), float(hi), k)
        return np.array([float(x) for x in text.split(",") if x.strip()])
    except ValueError as err:
        raise SweepError(f"{name} = {text!r} is not LO:HI:N or a comma list of numbers [{unit}]") from err


def _starts(text: str) -> list[tuple[float, float]]:
    try:
        out = []
        for s in text.split(";"):
            if s.strip():
                w, z = (float(x) for x in s.split(","))
                out.append((w, z))
        return out
    except ValueError as err:
        raise AnalysisError(f"--starts {text!r} is not 'omega_s,zeta_s;omega_s,zeta_s;...'") from err


def main(a: argparse.Namespace) -> int:
    """``shimmy nes-optimise``: ε minimisation, six target maps, refinement, step check, robustness."""
    cfg = load_cfg(a)
    out = Path(a.out)
    w2 = _axis(a.omega_s2, True, "omega_s2", "1/(m s)^2")
    zs = _axis(a.zeta_s, False, "zeta_s", "1/s")
    check_axes(w2, zs)
    rule = TargetRule(dt=a.dt, t_end=a.t_end, window=a.window)
    engine = engine_from_args(a, out)
    out.mkdir(parents=True, exist_ok=True)
    starts = _starts(a.starts)
    eps = minimise_epsilon(cfg, starts, a.speed, rule)
    maps = target_maps(cfg, w2, zs, a.speed, rule, engine, a.tile_size)
    if not a.no_refine:
        refine_all(cfg, maps, max_eval=a.refine_evals)
    if not a.no_step_check:
        step_check(cfg, maps, a.step_check_every)
    iso = isola_map(cfg, maps, a.isola_every, engine) if a.isola == "continuation" else None
    rob: list[dict[str, Any]] = []
    speeds = [float(x) for x in a.robust_speeds.split(",") if x.strip()]
    if speeds:
        rob = critical_uncertainty(cfg, "delta_k_s", speeds, rule) + critical_uncertainty(
            cfg, "delta_zeta_s", speeds, rule)
    data = maps.to_dict()
    data["epsilon_minimisation"] = [e.to_dict() for e in eps]
    data["robustness"] = rob
    data["isola_check"] = [] if a.no_continuation else isola_check(cfg, a.speed, rule)
    if iso is not None:
        data["isola_continuation"] = iso.to_dict()
    boa_speeds = [float(x) for x in a.boa_speeds.split(",") if x.strip()]
    data["boa_curve"] = boa_curve(cfg, boa_speeds, rule) if boa_speeds else []
    files = [write_json(out / "nes_optimise.json", data), maps.table().to_csv(out / "nes_targets.csv"),
             Table.from_rows(rob, {"speed": "m/s"}).to_csv(out / "robustness_critical.csv") if rob else None,
             Table.from_rows(data["boa_curve"], {"speed": "m/s", "A_s": "rad", "A_BOA": "rad", "A_dis": "rad",
                                                 "A_high": "rad"}).to_csv(out / "boa_vs_speed.csv")
             if data["boa_curve"] else None,
             plot_maps(maps, out / "nes_targets.png", data["epsilon_minimisation"]),
             plot_robustness_bisection(rob, out / "robustness_critical.png") if rob else None]
    if iso is not None:
        files += [iso.table().to_csv(out / "isola_continuation.csv"),
                  plot_isola_comparison(iso, out / "isola_continuation.png")]
    summary = summary_text(data)
    emit(a, {**data, "files": [str(f) for f in files if f]}, summary + f"\nwritten to {out}/")
    return 0


def isola_check(cfg: Config, speed: float, rule: TargetRule) -> list[dict[str, Any]]:
    """u_is,min/u_is,max at the paper's three designs: brute force (this module's definition) beside
    the continuation's folds of cycles (:mod:`shimmy_ros.analysis.continuation`)."""
    from shimmy_ros.analysis.targets import isola_range_continuation

    rows = []
    for name, d in PAPER_OPTIMA.items():
        bf = compute_targets(cfg, [d["omega_s2"]], [d["zeta_s"]], speed, rule)
        try:
            cont = isola_range_continuation(design_config(cfg, d["omega_s2"], d["zeta_s"]))
        except AnalysisError as err:
            cont, note = None, str(err)
        else:
            note = "" if cont is not None else "continuation module not available"
        rows.append({"design": name, "omega_s2": d["omega_s2"], "zeta_s": d["zeta_s"],
                     "bruteforce": [float(bf.values["u_is_min"][0]), float(bf.values["u_is_max"][0])],
                     "continuation": list(cont) if cont else [float("nan"), float("nan")], "note": note,
                     "A_s": float(bf.values["A_s"][0]), "A_BOA": float(bf.values["A_BOA"][0]),
                     "epsilon": float(bf.values["epsilon"][0])})
    return rows


def summary_text(data: dict[str, Any]) -> str:
    """Plain-text summary (also the core of the report section)."""
    lines = []
    e = min(data["epsilon_minimisation"], key=lambda x: x["epsilon"]) if data["epsilon_minimisation"] else None
    if e:
        lines.append(f"ε minimisation at u = {data['speed']:g} m/s (Nelder-Mead, {len(data['epsilon_minimisation'])} "
                     f"starts): ε_min = {e['epsilon']:.4f} at ω_s = {e['omega_s']:.4g} (ω_s² = {e['omega_s2']:.4g}), "
                     f"ζ_s = {e['zeta_s']:.3g} 1/s (paper: 0.09 at 2.4e4, 9)")
    lines.append(f"maps {len(data['omega_s2'])} × {len(data['zeta_s'])} at dt = {data['dt'] * 1e3:g} ms, "
                 f"{data['engine']}, {data['seconds']:.0f} s, tiles {data['tiles']}")
    for t in TARGETS:
        b = data["best"][t]
        r = data["refined"].get(t, {})
        ref = (f"; refined {r['value']:.4g} at ω_s² = {r['omega_s2']:.4g}, ζ_s = {r['zeta_s']:.3g}"
               if "n_eval" in r else "")
        lines.append(f"  {t:9s} ({SENSE[t]}) grid {b['value']:.4g} {TARGET_UNITS[t]} at ω_s² = {b['omega_s2']:.4g}, "
                     f"ζ_s = {b['zeta_s']:.3g}{' (grid edge)' if b['on_edge'] else ''}{ref}")
    sc = data.get("step_check") or {}
    if sc:
        lines.append(f"half-step check ({sc['dt'] * 1e3:g} vs {sc['dt_half'] * 1e3:g} ms, {sc['n_points']} points): "
                     + ", ".join(f"{t} max {v['max_abs_diff']:.3g}" for t, v in sc["targets"].items())
                     + f"; attractor mismatches {sc['attractor_mismatch']}")
    for r in data.get("isola_check", []):
        lines.append(f"  isola at the paper's {r['design']} design (ω_s² = {r['omega_s2']:.4g}, "
                     f"ζ_s = {r['zeta_s']:g}): "
                     f"brute force {r['bruteforce'][0]:.2f}–{r['bruteforce'][1]:.2f} m/s, continuation folds "
                     f"{r['continuation'][0]:.2f}–{r['continuation'][1]:.2f} m/s; ε = {r['epsilon']:.3f}, "
                     f"A_BOA = {r['A_BOA']:.4g} rad")
    ic = data.get("isola_continuation")
    if ic:
        sm = ic["summary"]
        lines.append(f"  isola from the continuation on {sm['n_designs']} designs ({ic['engine']}, "
                     f"{ic['seconds']:.0f} s): {isola_summary_text(sm)}")
    if data.get("boa_curve"):
        lines.append("  A_BOA vs speed (configuration's NES): " + ", ".join(
            f"{r['speed']:g}: {r['A_BOA']:.4g}" for r in data["boa_curve"]) + " rad")
    for r in data.get("robustness", []):
        lines.append(f"  critical {r['parameter']} at u = {r['speed']:g}: {r['critical']:.4g} "
                     f"(bracket {r['last_good']:.4g} .. {r['first_bad']:.4g})")
    return "\n".join(lines)


def report_section(results_dir: str | Path = "out/nes_optimise", basins_dir: str | Path = "out/basins"
                   ) -> dict[str, Any]:
    """The report's section "NES design against the global dynamics" from the outputs of
    ``shimmy nes-optimise`` and ``shimmy basins``: ``{"title", "markdown", "figures"}`` (figure paths
    exist). Missing outputs are named with the command that makes them."""
    import json

    res, bas = Path(results_dir), Path(basins_dir)
    md: list[str] = []
    figs: list[str] = []
    j = res / "nes_optimise.json"
    if not j.exists():
        md.append(f"*No results in `{res}/`: run `shimmy nes-optimise --out {res}`.*")
    else:
        d = json.loads(j.read_text())
        d["speed"] = d.get("speed", 20.0)
        eps = sorted(d.get("epsilon_minimisation", []), key=lambda x: x["epsilon"] if x["epsilon"] is not None
                     else math.inf)
        md.append("| quantity | paper | this model |\n|---|---|---|")
        if eps:
            e = eps[0]
            md.append(f"| ε_min at u = {d['speed']:g} m/s (Nelder-Mead, {len(eps)} starts) | 0.09 at ω_s ≈ 2.4e4, "
                      f"ζ_s = 9 | {e['epsilon']:.4f} at ω_s = {e['omega_s']:.4g}, ζ_s = {e['zeta_s']:.3g} |")
        for t in TARGETS:
            r = d.get("refined", {}).get(t) or d["best"][t]
            paper = "ω_s² ≈ 556e6, ζ_s = 3.9 (Fig. 10)" if t in ("A_s", "A_dis", "A_BOA") else \
                "ω_s² ≈ 556e6, ζ_s = 12.0 (Fig. 11)"
            v = r.get("value")
            md.append(f"| optimum of {t} ({SENSE[t]}) | {paper} | "
                      f"{'-' if v is None else f'{v:.4g}'} {TARGET_UNITS[t]} at ω_s² = {r['omega_s2']:.4g}, "
                      f"ζ_s = {r['zeta_s']:.3g} |")
        for r in d.get("robustness", []):
            paper = "δk_s < 1.75e3 1/s²" if r["parameter"] == "delta_k_s" else "δζ_s > −3.7 1/s"
            crit = r["critical"]
            md.append(f"| critical {r['parameter']} at u = {r['speed']:g} m/s (bisection, 1 %) | {paper} (u = 20) | "
                      f"{'not found' if crit is None else f'{crit:.4g}'} |")
        for r in d.get("isola_check", []):
            bf, co = r["bruteforce"], r["continuation"]
            md.append(f"| isola u_is,min–u_is,max at the paper's {r['design']} design | - | brute force "
                      f"{_fmt(bf[0])}–{_fmt(bf[1])} m/s; continuation folds {_fmt(co[0])}–{_fmt(co[1])} m/s |")
        ic = d.get("isola_continuation")
        if ic:
            sm = ic["summary"]
            md.append(f"| isola from the continuation on {sm['n_designs']} designs (`--isola continuation`) | - | "
                      f"{isola_summary_text(sm)} |")
        sc = d.get("step_check") or {}
        if sc:
            md.append(f"\nStep check: {sc['n_points']} designs at dt = {sc['dt'] * 1e3:g} ms and "
                      f"{sc['dt_half'] * 1e3:g} ms; "
                      "largest differences: " + ", ".join(f"{t} {v['max_abs_diff']:.3g} {v['unit']}"
                                                          for t, v in sc["targets"].items())
                      + f"; designs whose low response changes: {sc['attractor_mismatch']}.")
        md.append(f"\nMaps: {len(d['omega_s2'])} × {len(d['zeta_s'])} designs, dt = {d['dt'] * 1e3:g} ms, "
                  f"{d['engine']}, {d['seconds']:.0f} s. Definitions: docs/nes_design.md.")
        for f in ("nes_targets.png", "robustness_critical.png", "isola_continuation.png"):
            if (res / f).exists():
                figs.append(str(res / f))
    for j2 in sorted(bas.glob("basin_*.json")) if bas.exists() else []:
        b = json.loads(j2.read_text())
        md.append(f"\nBasin section {b['section']} at u = {b['speed']:g} m/s ({b['shape'][0]} × {b['shape'][1]}, "
                  f"dt = {b['dt'] * 1e3:g} ms): {100 * b['low_fraction']:.1f} % of the box "
                  f"{b['box']} reaches the low response (2-D A_BOA); 1-D A_BOA = {b['A_BOA_1d']:.4g} rad"
                  + (f"; at half the step {b['step_check']['changed']} of {b['step_check']['n_points']} sampled "
                     "cells change" if b.get("step_check") else "") + ".")
        png = j2.with_suffix(".png")
        if png.exists():
            figs.append(str(png))
    return {"title": "NES design against the global dynamics (Sect. 3.2-3.4)", "markdown": "\n".join(md),
            "figures": figs}


def _fmt(x: Any) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.2f}"


DESCRIPTION = (
    "NES design against the global dynamics (Sect. 3.2-3.4): ε minimisation (Nelder-Mead), maps of A_s, A_dis, "
    "A_BOA, u_is,min, u_is,max, Δu_is over (ω_s², ζ_s) on Dask, refined optima, half-step check, critical "
    "δk_s/δζ_s. PNG, JSON, CSV to --out.")
NES_OPTIMISE = Command("nes-optimise", "NES design vs global dynamics: ε minimisation, six target maps, robustness",
                       add_arguments, main, DESCRIPTION)
"""The ``shimmy nes-optimise`` command (registered in ``shimmy_ros/cli.py``)."""


def run(argv: Sequence[str] | None = None) -> int:
    """``python -m shimmy_ros.analysis.nes_optimise ARGS`` (same as ``shimmy nes-optimise ARGS``)."""
    return standalone_main(NES_OPTIMISE, argv)  # type: ignore[arg-type]


if __name__ == "__main__":
    sys.exit(run())
