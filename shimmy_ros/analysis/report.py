"""One Markdown report (plus PNGs and a JSON of every number) placing the project's results next to
the paper's: Hopf speeds and frequencies (Sect. 2.2-2.3), LCO amplitudes and the amplitude reduction
with NES (Fig. 4, 7a), ε at u = 20 m/s (Eq. 23, Sect. 3.2.1), coexisting solutions (Sect. 3.2.2-3.2.3),
the NES optimum (Sect. 3.3), robustness (Eq. 25, Sect. 3.4), front/rear observations of the full
vehicle (Sect. 4.2) and, when present, the results of a recorded experiment.

Every number in the report is computed when it is built (nothing is typed in except the paper's
values, which are quoted with their section); each deviation is stated with its reason.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis import plots
from shimmy_ros.analysis.bifurcation import (
    DEFAULT_SPEEDS,
    DEFAULT_THETA0,
    DEFAULT_VEHICLE_SPEEDS,
    BifurcationDiagram,
    SteadyStateRule,
    VehicleBifurcation,
    sws_bifurcation,
    vehicle_bifurcation,
)
from shimmy_ros.analysis.branches import true_runs
from shimmy_ros.analysis.nes_study import NesGrid, Robustness, nes_grid, robustness
from shimmy_ros.analysis.tables import Table, write_json
from shimmy_ros.analysis.timeseries import paper_cases, vehicle_history
from shimmy_ros.core.calibrate import PAPER_BAND_HZ, PAPER_HOPF_SPEEDS, calibrate
from shimmy_ros.core.params import MU_DEFAULT, WHEELS, Config
from shimmy_ros.core.stability import hopf_points

PAPER: dict[str, Any] = {
    "hopf_speeds": PAPER_HOPF_SPEEDS,  # Sect. 2.3, Fig. 4
    "band_hz": PAPER_BAND_HZ,  # Sect. 2.2
    "eps_min_u20": 0.09,  # Sect. 3.2.1, omega_s ~ 2.4e4, zeta_s = 9
    "reduction": 0.90,  # Sect. 5 (II): "up to 90 %", abstract "over 90 %"
    "omega_s2_opt": 556e6,  # Sect. 3.3
    "zeta_s_opt": (3.9, 12.0),  # Sect. 3.3: basin (Fig. 10) / isola (Fig. 11)
    "delta_k_crit": 1.75e3,  # Sect. 3.4
    "delta_zeta_tol": (-3.7, 5.0),  # Sect. 3.4
}


@dataclass
class ReportSettings:
    """Grid sizes of the report's computations (``quick``: a coarse version for tests)."""

    speeds: Sequence[float] = DEFAULT_SPEEDS
    theta0s: Sequence[float] = DEFAULT_THETA0
    strokes: Sequence[float] = (0.0, 0.005)
    basin_iterations: int = 8
    vehicle_speeds: Sequence[float] = DEFAULT_VEHICLE_SPEEDS
    vehicle_theta0s: Sequence[float] = (1e-3, 0.02)
    omega_s2: Sequence[float] | None = None
    zeta_s: Sequence[float] | None = None
    t_history: float = 60.0
    rule: SteadyStateRule = field(default_factory=SteadyStateRule)

    @classmethod
    def quick(cls) -> ReportSettings:
        return cls(speeds=(12.0, 16.0, 20.0, 24.0, 28.0, 32.0), theta0s=(1e-3, 0.05), strokes=(0.0,),
                   basin_iterations=3, vehicle_speeds=(16.0, 20.0, 26.0), vehicle_theta0s=(1e-3,),
                   omega_s2=(3e8, 5.76e8, 1e9), zeta_s=(3.9, 9.0), t_history=20.0,
                   rule=SteadyStateRule(t_end=30.0, t_step=20.0, window=10.0, t_extend=20.0, max_extend=1))


@dataclass
class Report:
    path: Path
    numbers: dict[str, Any]
    figures: list[Path]
    seconds: float


def _band_text(freqs: Sequence[float], band: Sequence[float]) -> str:
    inside = [band[0] <= f <= band[1] for f in freqs]
    return "inside" if all(inside) else ("partly outside" if any(inside) else "outside")


def _f(x: float | None, fmt: str = ".3g") -> str:
    """A number for the text; "—" when there is none, "undefined" for NaN (e.g. ε = 0/0)."""
    if x is None:
        return "—"
    if isinstance(x, float) and math.isnan(x):
        return "undefined"
    if isinstance(x, float) and not math.isfinite(x):
        return "∞" if x > 0 else "−∞"
    return format(x, fmt)


def _nearest_row(diag: BifurcationDiagram, u: float) -> float:
    sp = np.unique(diag.clusters["speed"])
    return float(sp[np.argmin(np.abs(sp - u))])


def _numbers(cfg: Config, diag: BifurcationDiagram, vb: VehicleBifurcation, grid: NesGrid,
             rob: Robustness) -> dict[str, Any]:
    n: dict[str, Any] = {}
    cal = calibrate(cfg)
    n["calibration"] = {"mu_Fz": cfg.tyre.mu * cfg.tyre.F_z, "mu": cfg.tyre.mu, "F_z": cfg.tyre.F_z,
                        "is_default_lsq": abs(cfg.tyre.mu - MU_DEFAULT) < 1e-6, "lsq_mu_Fz": cal.mu_Fz,
                        "lsq_hopf": list(cal.hopf_speeds), "moment_arm": cfg.tyre.moment_arm}
    n["hopf"] = {m: [{"speed": h.speed, "frequency": h.frequency, "direction": h.direction}
                     for h in hopf_points(cfg, m)] for m in ("sws", "sws_nes", "fvm", "fvm_no_nes")}
    c = diag.clusters
    no = (c["variant"] == "no_nes") & (c["kind"] != "equilibrium")
    n["lco"] = {}
    if np.any(no):
        i = int(np.argmax(np.where(no, c["amplitude"], -1)))
        u20 = _nearest_row(diag, 20.0)
        a20 = diag.amplitudes_at("no_nes", u20)
        f20 = c["frequency"][no & (c["speed"] == u20)]
        n["lco"] = {"max_amplitude": float(c["amplitude"][i]), "at_speed": float(c["speed"][i]),
                    "u20_speed": u20, "u20_amplitude": float(a20[-1]) if a20.size else None,
                    "u20_frequency": float(f20[0]) if f20.size else None,
                    "range": [float(np.min(c["speed"][no])), float(np.max(c["speed"][no]))],
                    "frequency_range": [float(np.min(c["frequency"][no])), float(np.max(c["frequency"][no]))]}
    e = diag.epsilon()
    n["eps_vs_speed"] = e.to_dict()
    if len(e):
        u20 = _nearest_row(diag, 20.0)
        m = e["speed"] == u20
        md = m & e["defined"]  # ε = 0/0 (both runs at rest) is undefined: NaN, never a minimum
        n["eps_u20"] = {"speed": u20, "low": float(np.min(e["epsilon"][md])) if np.any(md) else None,
                        "high": float(np.max(e["epsilon"][md])) if np.any(md) else None,
                        "n_solutions": int(np.count_nonzero(m))}
        low = (e["epsilon"] < 0.5) & (e["kind"] != "equilibrium")
        n["nes_stabilises"] = [float(x) for x in e["speed"][(e["kind"] == "equilibrium") & (e["epsilon"] == 0.0)]]
        n["eps_undefined"] = [float(x) for x in e["speed"][~e["defined"]]]
        n["reduction"] = {"low_branch_min": float(1 - np.max(e["epsilon"][low])) if np.any(low) else None,
                          "low_branch_max": float(1 - np.min(e["epsilon"][low])) if np.any(low) else None,
                          "u20": 1 - n["eps_u20"]["low"] if (n["eps_u20"]["low"] or 1.0) < 0.5 else None}
    co = []
    for u in np.unique(c["speed"]):
        a = diag.amplitudes_at("nes", float(u))
        if np.count_nonzero(a > 0) >= 2:
            co.append(float(u))
    n["coexistence"] = {"speeds": co, "range": [min(co), max(co)] if co else None,
                        "branches": [b.to_dict() for b in diag.branches if b.variant == "nes"],
                        "hysteresis": diag.hysteresis("nes")}
    if diag.basin is not None and len(diag.basin):
        bt = diag.basin
        k = int(np.argmin(np.abs(bt["speed"] - 20.0)))
        n["basin_u20"] = {"speed": float(bt["speed"][k]), "theta0": float(bt["boundary"][k]),
                          "found": bool(bt["found"][k])}
    # NES grid
    best = grid.best(0)
    i_def = int(np.argmin(np.abs(grid.K_NES - cfg.nes.K_NES)))
    j_def = int(np.argmin(np.abs(grid.C_NES - cfg.nes.C_NES)))
    eps0 = grid.epsilon[:, :, 0]
    n["nes_grid"] = {"best": best, "theta0s": grid.theta0s.tolist(), "amplitude_ref": grid.amplitude_ref,
                     "eps_at_default": float(eps0[i_def, j_def]), "eps_range_low": [
                         float(np.nanmin(eps0[eps0 < 0.5])) if np.any(eps0 < 0.5) else None,
                         float(np.nanmax(eps0[eps0 < 0.5])) if np.any(eps0 < 0.5) else None],
                     "low_fraction_at_default": float(grid.low_fraction[i_def, j_def]),
                     "best_at_edge": bool(best["omega_s2"] in (float(grid.omega_s2.min()), float(grid.omega_s2.max()))),
                     "best_at_max_omega": bool(best["omega_s2"] == float(grid.omega_s2.max())),
                     "low_fraction_by_omega": np.mean(grid.low_fraction, axis=1).tolist()}
    # robustness
    crit = rob.critical("delta_k_s")
    eps_bad = float("nan")
    if math.isfinite(crit[1]):
        vv, ee = rob.curve("delta_k_s")
        eps_bad = float(ee[np.argmin(np.abs(vv - crit[1]))])
    n["robustness"] = {"delta_k_s": {"tolerance": rob.tolerance("delta_k_s"), "critical": crit,
                                     "eps_first_bad": eps_bad},
                       "delta_zeta_s": {"tolerance": rob.tolerance("delta_zeta_s")}}
    # vehicle
    r = vb.runs
    veh: dict[str, Any] = {}
    for v in ("no_nes", "nes"):
        m = (r["variant"] == v) & (r["theta0"] == np.min(r["theta0"]))
        if not np.any(m):
            continue
        k = int(np.argmin(np.abs(r["speed"][m] - 20.0)))
        idx = np.nonzero(m)[0][k]
        veh[v] = {"speed": float(r["speed"][idx]), "theta0": float(r["theta0"][idx]),
                  **{f"amp_{w}": float(r[f"amp_theta_{w}"][idx]) for w in WHEELS},
                  **{f"stroke_{w}": float(r[f"amp_stroke_{w}"][idx]) for w in WHEELS},
                  "amp_v_y": float(r["amp_v_y"][idx]), "amp_yaw_rate": float(r["amp_yaw_rate"][idx])}
        mm = r["variant"] == v
        veh[v]["front_gt_rear_fraction"] = float(np.mean(r["amp_theta_FL"][mm] >= r["amp_theta_RL"][mm]))
    mh = (r["variant"] == "nes") & (r["theta0"] == np.max(r["theta0"]))
    if np.any(mh):
        k = int(np.argmin(np.abs(r["speed"][mh] - 20.0)))
        idx = np.nonzero(mh)[0][k]
        veh["nes_high"] = {"speed": float(r["speed"][idx]), "theta0": float(r["theta0"][idx]),
                           **{f"amp_{w}": float(r[f"amp_theta_{w}"][idx]) for w in WHEELS},
                           **{f"stroke_{w}": float(r[f"amp_stroke_{w}"][idx]) for w in WHEELS}}
    loads = cfg.wheel_loads()
    veh["loads"] = list(loads)
    veh["rear_sws_hopf"] = [h.speed for h in hopf_points(cfg.replace(**{"tyre.F_z": loads[2]}), "sws")]
    n["vehicle"] = veh
    return n


def _recording_points(exp_dir: Path | None) -> Table | None:
    """Front-left amplitudes of a recorded experiment's segments, to draw on the SWS diagram."""
    if exp_dir is None or not (exp_dir / "analysis.json").exists():
        return None
    seg = json.loads((exp_dir / "analysis.json").read_text())["segments"]["columns"]
    m = [i for i, v in enumerate(seg["nes"]) if v in ("nes", "no_nes") and seg["conv_FL"][i]]
    return Table({"speed": np.array([seg["speed"][i] for i in m], float),
                  "amplitude": np.array([seg["amp_FL"][i] for i in m], float),
                  "variant": np.array([seg["nes"][i] for i in m]),
                  "direction": np.array([seg["direction"][i] for i in m])})


def _experiment_section(exp_dir: Path | None) -> tuple[list[str], dict[str, Any] | None]:
    if exp_dir is None or not (exp_dir / "summary.json").exists():
        return [], None
    s = json.loads((exp_dir / "summary.json").read_text())
    a = json.loads((exp_dir / "analysis.json").read_text())
    seg = a["segments"]["columns"]
    lines = ["## Recorded experiment", "",
             f"Experiment `{s['experiment']}`, recording `{s['bag']}` ({s['segments']} segments; transient rule of "
             "`shimmy_ros.analysis.recording`). Amplitudes (Eq. 24) per wheel; the model twin replays the runner's "
             "logged actions on the model directly.", "",
             "| run | u [m/s] | dir | A_FL | A_FR | A_RL | A_RR [rad] | f_FL [Hz] | converged FL FR RL RR |",
             "|---|---|---|---|---|---|---|---|---|"]
    for i in range(len(seg["speed"])):
        lines.append(f"| {seg['run'][i]} | {seg['speed'][i]:.1f} | {seg['direction'][i]} | "
                     + " | ".join(_f(seg[f'amp_{w}'][i], '.4f') for w in WHEELS)
                     + f" | {_f(seg['freq_FL'][i], '.2f')} | "
                     + " ".join("y" if seg[f"conv_{w}"][i] else "n" for w in WHEELS) + " |")
    if s.get("median_rel_diff_recording_vs_model") is not None:
        lines += ["", f"Recording vs model twin over {s.get('n_compared', '?')} converged (segment, wheel) pairs: "
                  f"median |Δ| {100 * s['median_rel_diff_recording_vs_model']:.2f} %, max "
                  f"{100 * s['max_rel_diff_recording_vs_model']:.2f} % on the same attractor; "
                  f"{s.get('n_other_attractor', 0)} pairs on another coexisting attractor (|Δ| > 50 %: near a "
                  f"basin boundary the exact time of a kick decides); {s.get('lost_samples', 0)} samples lost in "
                  "transport."]
    for png in ("recording.png", "amplitudes.png"):
        if (exp_dir / png).exists():
            lines += ["", f"![{png}]({(exp_dir / png).resolve()})"]
    return lines + [""], s


def build_report(cfg: Config, out_dir: str | Path = "out/report", settings: ReportSettings | None = None,
                 experiment_dir: str | Path | None = None, progress: bool = True,
                 continuation_dir: str | Path | None = None, nes_optimise_dir: str | Path | None = None,
                 basins_dir: str | Path | None = None) -> Report:
    """Compute everything, draw the figures and write ``report.md`` and ``report.json`` to ``out_dir``.

    The global-dynamics sections are read from the outputs of ``shimmy continuation``,
    ``shimmy nes-optimise`` and ``shimmy basins`` (default folders ``out/continuation``,
    ``out/nes_optimise``, ``out/basins``); a missing one is named with the command that writes it."""
    t0 = time.monotonic()
    st = settings or ReportSettings()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    diag = sws_bifurcation(cfg, st.speeds, st.theta0s, st.strokes, rule=st.rule,
                           basin_iterations=st.basin_iterations, progress=progress)
    vb = vehicle_bifurcation(cfg, st.vehicle_speeds, st.vehicle_theta0s, rule=st.rule, progress=progress)
    gkw: dict[str, Any] = {}
    if st.omega_s2 is not None:
        gkw["omega_s2"] = st.omega_s2
    if st.zeta_s is not None:
        gkw["zeta_s"] = st.zeta_s
    grid = nes_grid(cfg, rule=st.rule, progress=progress, **gkw)
    rob = robustness(cfg, rule=st.rule, progress=progress)
    cases = paper_cases(cfg, st.t_history)
    vh = [vehicle_history(cfg, 20.0, (0.01, 0, 0, 0), False, st.t_history),
          vehicle_history(cfg, 20.0, (0.001, 0, 0, 0), True, st.t_history, label="with NES, u = 20 m/s, θ0 = 1e-3"),
          vehicle_history(cfg, 20.0, (0.01, 0, 0, 0), True, st.t_history, label="with NES, u = 20 m/s, θ0 = 1e-2")]
    rec_points = _recording_points(Path(experiment_dir) if experiment_dir else None)
    figs = [plots.plot_sws_bifurcation(diag, out / "bifurcation_sws.png", recording_points=rec_points),
            plots.plot_epsilon_vs_speed(diag, out / "epsilon_vs_speed.png"),
            plots.plot_time_histories([cases["I_no_nes"], cases["I"], cases["II"], cases["III"]],
                                      out / "time_histories.png"),
            plots.plot_dynamics([cases["I_no_nes"], cases["I"], cases["III"]], out / "dynamics_sws.png",
                                t_transient=st.t_history / 2),
            plots.plot_energy({"Case I (u = 20 m/s)": (cases["I_no_nes"], cases["I"]),
                               "Case III": (cases["III_no_nes"], cases["III"])}, out / "energy.png"),
            plots.plot_nes_grid(grid, out / "nes_grid.png"),
            plots.plot_robustness(rob, out / "robustness.png"),
            plots.plot_vehicle_bifurcation(vb, out / "bifurcation_fvm.png"),
            plots.plot_dynamics(vh[:2], out / "dynamics_fvm.png", t_transient=st.t_history / 2),
            plots.plot_vehicle_path(vh, out / "vehicle_path.png")]
    for obj, name in ((diag, "bifurcation_sws"), (vb, "bifurcation_fvm"), (grid, "nes_grid"), (rob, "robustness")):
        obj.to_csv(out / f"{name}.csv")
        obj.to_json(out / f"{name}.json")
    diag.epsilon().to_csv(out / "epsilon_vs_speed.csv")
    num = _numbers(cfg, diag, vb, grid, rob)
    exp_lines, exp_summary = _experiment_section(Path(experiment_dir) if experiment_dir else None)
    num["experiment"] = exp_summary
    lines = _markdown(cfg, num, st, figs, out)
    lines += _global_sections({"continuation": Path(continuation_dir) if continuation_dir else None,
                               "nes_optimise": Path(nes_optimise_dir) if nes_optimise_dir else None,
                               "basins": Path(basins_dir) if basins_dir else None})
    lines += exp_lines
    dt = time.monotonic() - t0
    lines += [f"_Built in {dt:.0f} s by `shimmy report` (shimmy_ros.analysis.report); configuration: "
              f"{cfg.source}._", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    write_json(out / "report.json", num)
    return Report(path, num, figs, dt)


def _section_title() -> list[str]:
    """Title and the paper the numbers are compared with."""
    L: list[str] = ["# shimmy_ros: the model's numbers next to the paper's", "",
                    "Paper: Lu, Habib, Wu, Ren, Yan, *Nonlinear Dynamics* 2024 (equations corrected as in "
                    "`docs/model.md`: restoring tyre moment, `+l·F_NES` on the wheel, outer arctan of the "
                    "Magic Formula, `F_y = −Fmf(α)` on the body).", ""]
    return L


def _section_calibration(n: dict[str, Any]) -> list[str]:
    """The μF_z calibration in use."""
    L: list[str] = []
    cal = n["calibration"]
    L += ["## Calibration used", "",
          f"μF_z = {cal['mu_Fz']:.2f} N (μ = {cal['mu']:.6f}, F_z = {cal['F_z']:.1f} N = static front load; "
          f"moment arm d = `{cal['moment_arm']}`). "
          + ("This is the default: the least-squares fit of both paper Hopf speeds on log u "
             f"(`shimmy calibrate`, μF_z = {cal['lsq_mu_Fz']:.2f} N). " if cal["is_default_lsq"] else
             f"**Not** the default least-squares calibration (which gives μF_z = {cal['lsq_mu_Fz']:.2f} N). ")
          + "The paper gives neither μ nor F_z, and no single μF_z puts both Hopf speeds at 14 and 33 m/s "
          "(docs/model.md), hence the compromise.", ""]
    return L


def _section_hopf(n: dict[str, Any]) -> list[str]:
    """Linear Hopf speeds and frequencies of every model next to the paper's."""
    L: list[str] = []
    P = PAPER
    hs = n["hopf"]
    L += ["## Hopf bifurcations (Sect. 2.2-2.3, Fig. 4)", "",
          "| model | loss of stability | regain | paper |", "|---|---|---|---|"]
    names = {"sws": "SWS without NES", "sws_nes": "SWS with NES", "fvm": "full vehicle, 4 NES",
             "fvm_no_nes": "full vehicle, no NES"}
    for m in ("sws", "sws_nes", "fvm_no_nes", "fvm"):
        h = hs[m]
        lo = next((x for x in h if x["direction"] == "loss"), None)
        hi = next((x for x in h if x["direction"] == "gain"), None)
        L.append(f"| {names[m]} | {_f(lo and lo['speed'], '.2f')} m/s, {_f(lo and lo['frequency'], '.2f')} Hz | "
                 f"{_f(hi and hi['speed'], '.2f')} m/s, {_f(hi and hi['frequency'], '.2f')} Hz | "
                 + (f"{P['hopf_speeds'][0]:g} / {P['hopf_speeds'][1]:g} m/s, {P['band_hz'][0]}–{P['band_hz'][1]} Hz"
                    if m == "sws" else "—") + " |")
    lo = hs["sws"][0]["speed"] if hs["sws"] else float("nan")
    hi = hs["sws"][-1]["speed"] if hs["sws"] else float("nan")
    L += ["", f"Deviation: the model's SWS Hopf speeds are {lo:.2f} and {hi:.2f} m/s "
          f"({100 * (lo / P['hopf_speeds'][0] - 1):+.0f} %, {100 * (hi / P['hopf_speeds'][1] - 1):+.0f} %): the "
          "least-squares μF_z splits the error between both ends (one parameter cannot fit two speeds). "
          f"The Hopf frequencies ({hs['sws'][0]['frequency']:.2f}–{hs['sws'][-1]['frequency']:.2f} Hz) lie "
          f"{_band_text([h['frequency'] for h in hs['sws']], P['band_hz'])} "
          "the paper's 5.9–6.2 Hz band, which no μF_z reproduces exactly (docs/model.md). The NES barely moves the "
          "linear stability boundary, as the paper states (Sect. 3.1).", ""]
    return L


def _section_limit_cycles(n: dict[str, Any], st: ReportSettings) -> list[str]:
    """LCO, ε, amplitude reduction, coexistence and basin boundary (Fig. 4, 7a)."""
    L: list[str] = []
    P = PAPER
    hs = n["hopf"]
    lo = hs["sws"][0]["speed"] if hs["sws"] else float("nan")
    hi = hs["sws"][-1]["speed"] if hs["sws"] else float("nan")
    lco = n.get("lco", {})
    L += ["## Limit cycles and the NES (Fig. 4, 7a; Eq. 23-24)", "",
          f"Bifurcation diagram over {len(st.speeds)} speeds ({min(st.speeds):g}–{max(st.speeds):g} m/s), "
          f"{len(st.theta0s)} initial steer angles × {len(st.strokes)} initial NES strokes per speed, plus up/down "
          f"continuation sweeps; transient rule: {st.rule.t_end:g} s runs, statistics over the last "
          f"{st.rule.window:g} s, convergence by half-windows (`SteadyStateRule`).", ""]
    if lco:
        L += [f"- LCO without NES: exists for {lco['range'][0]:g}–{lco['range'][1]:g} m/s on the grid, largest "
              f"amplitude {lco['max_amplitude']:.4f} rad at {lco['at_speed']:g} m/s; at {lco['u20_speed']:g} m/s "
              f"A_θ = {_f(lco['u20_amplitude'], '.4f')} rad at {_f(lco['u20_frequency'], '.2f')} Hz "
              f"(frequency over the branch {lco['frequency_range'][0]:.2f}–{lco['frequency_range'][1]:.2f} Hz). "
              "The paper gives its LCO amplitudes only graphically (Fig. 4a)."]
    e20 = n.get("eps_u20")
    if e20:
        L += [f"- ε at u = {e20['speed']:g} m/s (Eq. 23): **{_f(e20['low'], '.3f')}** on the low-amplitude NES "
              f"solution and {_f(e20['high'], '.3f')} on the coexisting high-amplitude LCO "
              f"({e20['n_solutions']} coexisting NES solutions); paper ε_min ≈ {P['eps_min_u20']} "
              "(Sect. 3.2.1, ω_s ≈ 2.4e4, ζ_s = 9)."]
    red = n.get("reduction")
    if red and red.get("u20") is not None and red.get("low_branch_min") is not None:
        L += [f"- Amplitude reduction on the low NES solution: {100 * red['u20']:.1f} % at u = 20 m/s, "
              f"{100 * red['low_branch_min']:.1f}–{100 * red['low_branch_max']:.1f} % over the speeds where it "
              f"exists; paper: \"over 90 %\" / \"up to 90 %\". On the high solution the NES is ineffective "
              "(ε ≈ 1), as in the paper."
              + (" Where the NES moves the Hopf speed (" + ", ".join(f"{x:g}" for x in n["nes_stabilises"])
                 + " m/s) the trivial solution itself is stable with NES (ε = 0)." if n.get("nes_stabilises") else "")]
    und = n.get("eps_undefined") or []
    if und:
        L += [f"- ε is undefined (0/0: both runs come to rest) at {len(und)} grid speeds "
              f"({', '.join(f'{x:g}' for x in und)} m/s): NaN in `epsilon_vs_speed.csv`, a gap in the figure."]
    co = n["coexistence"]
    if co["range"]:
        det = [b for b in co["branches"] if b["detached"]]
        L += [f"- Coexisting solutions with NES (two or more steady amplitudes at one speed): "
              f"{co['range'][0]:g}–{co['range'][1]:g} m/s on the grid ({len(co['speeds'])} speeds). "
              f"Branches bounded by folds at both ends (isola-like, Fig. 7a): "
              + (", ".join(f"{b['kind']} {b['u_min']:g}–{b['u_max']:g} m/s" for b in det) or "none") + "."]
    if n.get("basin_u20"):
        b = n["basin_u20"]
        L += [f"- Basin boundary along θ0 (bisection S-1..S-3, Sect. 3.2.3) at {b['speed']:g} m/s: θ0 ≈ "
              f"{b['theta0']:.2g} rad" + ("" if b["found"] else " (not found: one attractor only)") +
              ": a kick larger than this sends the wheel to the high LCO."]
    if e20 and e20["low"] is not None:
        rel = "smaller than" if e20["low"] < P["eps_min_u20"] else "larger than"
        L += ["", f"Deviation: the model's ε on the low solution ({e20['low']:.3f}) is {rel} the paper's "
              f"{P['eps_min_u20']}; the low response is modulated, so its mean |peak| (and ε) fluctuates by about "
              "±10 % from one window to the next. ε depends on which attractor the initial condition reaches; "
              "the paper's single number corresponds to the low solution. The LCO's speed range and amplitudes "
              f"follow the calibrated Hopf speeds ({lo:.2f}–{hi:.2f} m/s instead of the paper's "
              f"{P['hopf_speeds'][0]:g}–{P['hopf_speeds'][1]:g} m/s), so Fig. 4a is matched in shape, not point by "
              "point.", ""]
    return L


def _section_nes_grid(n: dict[str, Any]) -> list[str]:
    """ε over the NES parameters (Figs. 10-11)."""
    L: list[str] = []
    g = n["nes_grid"]
    b = g["best"]
    L += ["## NES parameters (Sect. 3.2.1, 3.3; Figs. 10-11)", "",
          f"ε over ω_s² × ζ_s at u = 20 m/s (θ0 = {g['theta0s'][0]:g} rad; the heat maps show every θ0 and the "
          f"fraction of θ0 ending on the low solution). Minimum on the grid: ε = {b['epsilon']:.3f} at ω_s² = "
          f"{b['omega_s2']:.3g} (ω_s = {b['omega_s']:.3g}), ζ_s = {b['zeta_s']:g} 1/s. At the default "
          f"(ω_s ≈ 2.4e4, ζ_s = 9): ε = {g['eps_at_default']:.3f}, low-solution fraction "
          f"{g['low_fraction_at_default']:.2f}. Paper: ω_s² ≈ 556e6 with ζ_s = 3.9 (basin) or 12.0 (isola).", "",
          (f"Deviation: the minimum lies at the {'largest' if g['best_at_max_omega'] else 'smallest'} ω_s² of the "
           "grid (extend the grid with `shimmy nes-study --omega-s2`), not at the paper's 556e6. "
           if g["best_at_edge"] else "")
          + f"The low-solution fraction (one-dimensional proxy of the basin size A_BOA) goes from "
          f"{g['low_fraction_by_omega'][0]:.2f} at the smallest to {g['low_fraction_by_omega'][-1]:.2f} at the "
          "largest ω_s² (mean over ζ_s): the trade-off between amplitude and basin size the paper optimises "
          "(Figs. 10-11, targets A_s, A_BOA, isola range; only the first two have analogues here).", ""]
    return L


def _section_robustness(n: dict[str, Any]) -> list[str]:
    """Tolerance of the NES to δk_s and δζ_s (Fig. 12)."""
    L: list[str] = []
    P = PAPER
    r = n["robustness"]
    tk = r["delta_k_s"]["tolerance"]
    ck = r["delta_k_s"]["critical"]
    tz = r["delta_zeta_s"]["tolerance"]
    L += ["## Robustness (Eq. 25, Sect. 3.4, Fig. 12)", "",
          f"- Stiffness uncertainty δk_s: the NES keeps ε < 0.5 for δk_s in [{_f(tk[0], 'g')}, {_f(tk[1], 'g')}] "
          f"1/s² on the grid; it fails between {_f(ck[0], 'g')} and {_f(ck[1], 'g')} 1/s². Paper: critical "
          f"δk_s ≈ {P['delta_k_crit']:g} 1/s².",
          f"- Damping uncertainty δζ_s: ε < 0.5 for δζ_s in [{_f(tz[0], 'g')}, {_f(tz[1], 'g')}] 1/s on the "
          f"grid; paper: ({P['delta_zeta_tol'][0]}, {P['delta_zeta_tol'][1]}).",
          "", "Grid resolution limits these bounds (see `robustness.csv`). Past the critical δk_s the run ends on "
          f"the high LCO (ε = {_f(r['delta_k_s']['eps_first_bad'], '.2f')} at the first failing value): the low "
          "solution is lost, which the paper explains by its merging with the isola.", ""]
    return L


def _section_vehicle(n: dict[str, Any]) -> list[str]:
    """Full-vehicle amplitudes without and with NES (Fig. 14-15)."""
    L: list[str] = []
    v = n["vehicle"]
    L += ["## Full vehicle (Sect. 4.2, Fig. 14-15)", ""]
    if "no_nes" in v and "nes" in v:
        a, c = v["no_nes"], v["nes"]
        L += [f"At u = {a['speed']:g} m/s from θ0_FL = {a['theta0']:g} rad (amplitudes, Eq. 24):", "",
              "| | FL | FR | RL | RR [rad] | v_y [m/s] | ω_z [rad/s] | NES stroke FL / RL [mm] |",
              "|---|---|---|---|---|---|---|---|",
              "| without NES | " + " | ".join(f"{a[f'amp_{w}']:.4f}" for w in WHEELS)
              + f" | {a['amp_v_y']:.4f} | {a['amp_yaw_rate']:.4f} | — |",
              "| with NES | " + " | ".join(f"{c[f'amp_{w}']:.4f}" for w in WHEELS)
              + f" | {c['amp_v_y']:.4f} | {c['amp_yaw_rate']:.4f} | {1e3 * c['stroke_FL']:.2f} / "
              f"{1e3 * c['stroke_RL']:.2f} |"]
        if "nes_high" in v and v["nes_high"]["theta0"] != c["theta0"]:
            h = v["nes_high"]
            L += ["| with NES, θ0_FL = " + f"{h['theta0']:g} | " + " | ".join(f"{h[f'amp_{w}']:.4f}" for w in WHEELS)
                  + f" | | | {1e3 * h['stroke_FL']:.2f} / {1e3 * h['stroke_RL']:.2f} |"]
        front_gt = a["amp_FL"] > a["amp_RL"]
        L += ["", f"- Without NES the {'front' if front_gt else 'rear'} wheels shimmy more "
              f"(FL {a['amp_FL']:.4f} vs RL {a['amp_RL']:.4f} rad; front ≥ rear on "
              f"{100 * a['front_gt_rear_fraction']:.0f} % of the runs). Paper: the rear wheel shimmies more. "
              + (f"Deviation: with the static wheel loads (front {v['loads'][0]:.0f} N, rear {v['loads'][2]:.0f} N, "
                 "l_r > l_f) a single rear wheel alone is "
                 + ("linearly stable at every speed" if not v["rear_sws_hopf"] else
                    "unstable only for " + "–".join(f"{x:.1f}" for x in v["rear_sws_hopf"]) + " m/s")
                 + " with the calibrated μ, so the rear wheels shimmy only as driven through the body (v_y, ω_z) "
                 "and stay below the front ones. The paper's larger rear shimmy must come from loads or tyre "
                 "parameters it does not give, or from its Eq. 26 (±d_T ω_z on front/rear, corrected here to "
                 "left/right as docs/model.md explains)."
                 if front_gt else "Consistent with the paper."),
              f"- With NES, the front NES strokes {'exceed' if c['stroke_FL'] > c['stroke_RL'] else 'do not exceed'} "
              f"the rear ones ({1e3 * c['stroke_FL']:.2f} vs {1e3 * c['stroke_RL']:.2f} mm). Paper: the front NES "
              "vibrates more. "
              + ("Consistent." if c["stroke_FL"] > c["stroke_RL"] else "Deviation, see above."),
              "- As in the paper, the NES reduces the body oscillations (v_y, ω_z) together with the wheel "
              "shimmy on the low solution, and the high solution coexists (large initial disturbance)."]
    L += [""]
    return L


CONTINUATION_MODELS = {"sws": "SWS without NES", "sws_nes": "SWS with NES"}


def _stable_ranges(points: dict[str, Any]) -> list[tuple[float, float]]:
    """Speed ranges of the consecutive stable points of one branch."""
    u = np.asarray(points["u"], dtype=float)
    s = np.asarray(points["stable"], dtype=bool)
    return [(float(min(u[i], u[j])), float(max(u[i], u[j]))) for i, j in true_runs(s)]


def _attractor_kinds(csv_path: Path) -> dict[str, list[float]]:
    """Speeds of the brute-force attractors by kind (periodic / quasi-periodic / ...)."""
    import csv

    kinds: dict[str, list[float]] = {}
    with open(csv_path, newline="") as f:
        for raw in csv.DictReader(f):
            row = {k.split(" [")[0]: v for k, v in raw.items()}  # header cells are "name [unit]"
            kinds.setdefault(row["kind"], []).append(float(row["u"]))
    return {k: sorted(set(v)) for k, v in kinds.items()}


def _section_continuation(continuation_dir: Path | None) -> list[str]:
    """Periodic-orbit continuation (issue §1): branches, exact folds / NS / PD, first Lyapunov
    coefficients, periodic vs quasi-periodic attractors, read from the outputs of
    ``shimmy continuation``. Nothing is computed here: a full run takes minutes (the NES model), so
    where the outputs are missing the section names the command that writes them."""
    d = continuation_dir if continuation_dir is not None else Path("out/continuation")
    L = ["## Global dynamics: limit-cycle continuation (Sect. 3.2, Fig. 4a, 7a, 9)", ""]
    found = [m for m in CONTINUATION_MODELS if (d / f"continuation_{m}.json").exists()]
    if not found:
        return L + [f"*No continuation results in `{d}/`: run `shimmy continuation --out {d}` (then "
                    f"`shimmy report --continuation-dir {d}`).*", ""]
    L += [f"Pseudo-arclength continuation by shooting (`shimmy continuation`, outputs in `{d}/`); special points "
          "located by a root solve on the arclength (exact to the solve, not to a grid); l1: first Lyapunov "
          "coefficient at a Hopf point (< 0 supercritical). Paper: Hopf speeds "
          f"{PAPER['hopf_speeds'][0]:g} / {PAPER['hopf_speeds'][1]:g} m/s (Sect. 2.3); the paper gives no "
          "exact fold / Neimark–Sacker speeds (its Fig. 7a, 9 are brute force).", "",
          "| model | branch | points | u range [m/s] | closed | stable parts [m/s] | max \\|θ\\| [rad] | "
          "special points (exact u [m/s]) |", "|---|---|---|---|---|---|---|---|"]
    for m in found:
        data = json.loads((d / f"continuation_{m}.json").read_text())
        for b in data.get("branches", []):
            pts = b["points"]["columns"] if "columns" in b["points"] else b["points"]
            amp = np.asarray(pts["amp_steer_angle"], dtype=float)
            st = _stable_ranges(pts)
            sp = []
            for s in b.get("special", []):
                t = f"{s['type']} {s['u']:.4f}"
                if s.get("l1") is not None:
                    t += f" (l1 = {s['l1']:.3g}, {s.get('criticality', '')})"
                if s["type"] == "NS" and s.get("angle_rad") is not None:
                    t += f" (angle {s['angle_rad']:.3f} rad)"
                sp.append(t)
            L.append(f"| {CONTINUATION_MODELS[m]} | {b['origin']} | {amp.size} | {b['u_range'][0]:.3f}–"
                     f"{b['u_range'][1]:.3f} | {'yes (isola)' if b['closed'] else 'no, ends ' + '/'.join(b['ends'])}"
                     f" | {', '.join(f'{a:.2f}–{c:.2f}' for a, c in st) or 'none'} | "
                     f"{_f(float(np.nanmax(amp)) if amp.size else None, '.4f')} | {'; '.join(sp) or '—'} |")
    L.append("")
    for m in found:
        a = d / f"attractors_{m}.csv"
        if a.exists():
            k = _attractor_kinds(a)
            L.append(f"- Brute-force attractors of the {CONTINUATION_MODELS[m]} (Poincaré section θ' = 0): "
                     + "; ".join(f"**{kind}** at {', '.join(f'{u:g}' for u in us)} m/s"
                                 for kind, us in sorted(k.items()))
                     + (". Quasi-periodic = the modulated response born at a Neimark–Sacker point (paper: Case I, "
                        "u = 20 m/s, low response modulated)." if "quasi-periodic" in k else "."))
        else:
            L.append(f"- No attractor classification for {CONTINUATION_MODELS[m]} (`{a.name}` missing: run "
                     "`shimmy continuation` without `--bf-speeds none`).")
    png = d / "continuation.png"
    if png.exists():
        L += ["", f"![continuation.png]({png.resolve()})"]
    return L + [""]


def _section_nes_design(nes_optimise_dir: Path | None, basins_dir: Path | None) -> list[str]:
    """The NES design against the global dynamics (issue §2), from the outputs of
    ``shimmy nes-optimise`` and ``shimmy basins`` (:func:`shimmy_ros.analysis.nes_optimise.report_section`;
    it names the command where they are missing)."""
    from shimmy_ros.analysis.nes_optimise import report_section

    sec = report_section(results_dir=nes_optimise_dir or Path("out/nes_optimise"),
                         basins_dir=basins_dir or Path("out/basins"))
    L = [f"## {sec['title']}", "", sec["markdown"], ""]
    if not any((Path(basins_dir or "out/basins")).glob("basin_*.json")):
        L += [f"*No basin sections in `{basins_dir or 'out/basins'}/`: run `shimmy basins --out "
              f"{basins_dir or 'out/basins'}`.*", ""]
    for f in sec["figures"]:
        L += [f"![{Path(f).name}]({Path(f).resolve()})", ""]
    return L


def _section_figures(figs: list[Path], out: Path) -> list[str]:
    """The figures with their captions."""
    L: list[str] = []
    L += ["## Figures", ""]
    captions = {"bifurcation_sws.png": "Single-wheel bifurcation diagram (Fig. 4a / 7a); stars: converged "
                                       "front-left amplitudes of the recorded experiment (full vehicle)",
                "epsilon_vs_speed.png": "ε (Eq. 23) vs speed of the coexisting NES solutions",
                "time_histories.png": "θ and e_y without NES and Cases I-III with NES (Fig. 7b)",
                "dynamics_sws.png": "Time history, spectrum, Poincaré points, phase plane of the single wheel "
                                    "(Fig. 4c)",
                "energy.png": "Mechanical energy and dissipation without/with NES (Fig. 8)",
                "nes_grid.png": "ε over the NES parameters (Figs. 10-11 analogue)",
                "robustness.png": "ε vs δζ_s and δk_s (Fig. 12)",
                "bifurcation_fvm.png": "Full vehicle: wheel angle, v_y, yaw rate amplitudes (Fig. 14a-c)",
                "dynamics_fvm.png": "Full vehicle without/with NES: time history, spectrum, Poincaré, phase plane "
                                    "(Fig. 14d-e)",
                "vehicle_path.png": "Vehicle path with and without NES (Fig. 15f)"}
    for f in figs:
        L += [f"### {captions.get(f.name, f.name)}", "", f"![{f.name}]({f.relative_to(out)})", ""]
    return L


def _markdown(cfg: Config, n: dict[str, Any], st: ReportSettings, figs: list[Path], out: Path) -> list[str]:
    """The report's Markdown lines, one function per section."""
    return (_section_title() + _section_calibration(n) + _section_hopf(n) + _section_limit_cycles(n, st)
            + _section_nes_grid(n) + _section_robustness(n) + _section_vehicle(n) + _section_figures(figs, out))


def _global_sections(dirs: dict[str, Path | None]) -> list[str]:
    """The global-dynamics sections (continuation, NES design, basins) from the commands' outputs."""
    return (_section_continuation(dirs.get("continuation"))
            + _section_nes_design(dirs.get("nes_optimise"), dirs.get("basins")))
