"""The analysis commands ``shimmy bifurcation``, ``shimmy nes-study``, ``shimmy analyse BAG`` and
``shimmy report``: one :class:`~shimmy_ros.cli_common.Command` each (``BIFURCATION``, ``NES_STUDY``,
``ANALYSE``, ``REPORT``), registered in ``shimmy_ros/cli.py``. Shared options and output come
from :mod:`shimmy_ros.cli_common`. Exit status 0 ok, 1 failure, 2 bad input."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.cli_common import Command, add_config_arguments, add_output_arguments, emit, load_cfg, show_progress


def _range(text: str) -> np.ndarray:
    """'LO:HI:STEP' (inclusive) or 'a,b,c'."""
    try:
        if ":" in text:
            lo, hi, step = (float(x) for x in text.split(":"))
            if step <= 0:
                raise ValueError
            return np.arange(lo, hi + 0.5 * step, step)
        return np.array([float(x) for x in text.split(",") if x.strip()])
    except ValueError as err:
        raise AnalysisError(f"{text!r} is not LO:HI:STEP (STEP > 0) or a comma list of numbers") from err


def _logrange(text: str) -> np.ndarray:
    """'LO:HI:N' log-spaced or 'a,b,c'."""
    if ":" in text:
        lo, hi, n = text.split(":")
        try:
            return np.logspace(np.log10(float(lo)), np.log10(float(hi)), int(n))
        except ValueError as err:
            raise AnalysisError(f"{text!r} is not LO:HI:N") from err
    return _range(text)


# --------------------------------------------------------------------------------------------
BIFURCATION_DESCRIPTION = (
    "Bifurcation diagrams from the model (no ROS): single wheel with/without NES (Fig. 4, 7a; IC set per "
    "speed + up/down continuation sweeps, branch clustering, ε vs speed) and, with --vehicle, the full "
    "vehicle (Fig. 14a-c). Writes CSV, JSON and PNG to --out.")


def _bifurcation_arguments(p: argparse.ArgumentParser) -> None:
    add_config_arguments(p)
    add_output_arguments(p, "out/bifurcation")
    p.add_argument("--speeds", default="8:36:1", help="speeds [m/s], LO:HI:STEP or a,b,c (default 8:36:1)")
    p.add_argument("--theta0", default="1e-4:0.3:8", help="initial steer angles [rad], LO:HI:N log-spaced")
    p.add_argument("--strokes", default="0,0.005", help="initial NES strokes [m] (default 0,0.005)")
    p.add_argument("--t-end", type=float, default=60.0, help="simulated time per fresh run [s]")
    p.add_argument("--window", type=float, default=20.0, help="final window for the statistics [s]")
    p.add_argument("--basin", type=int, default=8, help="bisection steps of the basin boundary (0: off)")
    p.add_argument("--vehicle", action="store_true", help="also the full vehicle (fewer speeds: --vehicle-speeds)")
    p.add_argument("--vehicle-speeds", default="10:34:2", help="full-vehicle speeds [m/s]")
    p.add_argument("--no-sws", action="store_true", help="skip the single wheel")
    p.add_argument("--vehicle-theta0", default="1e-3,0.02", help="full-vehicle initial angles on FL [rad] (a,b,c)")
    p.add_argument("--no-step-check", action="store_true",
                   help="skip the full vehicle's half-step check (every run again at dt/2)")
    from shimmy_ros.analysis.nes_optimise import add_engine_arguments

    add_engine_arguments(p)  # --serial / --workers / --scheduler / --resume / --cache (Dask sweep engine)


def _bifurcation(a: argparse.Namespace) -> int:
    from shimmy_ros.analysis import plots
    from shimmy_ros.analysis.bifurcation import SteadyStateRule, sws_bifurcation, vehicle_bifurcation

    cfg = load_cfg(a)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rule = SteadyStateRule(t_end=a.t_end, t_step=min(30.0, a.t_end), window=a.window,
                           t_extend=max(40.0, a.window))
    summary: dict[str, Any] = {"out": str(out), "files": []}
    lines = []
    from shimmy_ros.analysis.nes_optimise import engine_from_args

    eng = engine_from_args(a, out)
    if not a.no_sws:
        d = sws_bifurcation(cfg, _range(a.speeds), _logrange(a.theta0), _range(a.strokes), rule=rule,
                            basin_iterations=a.basin, progress=show_progress(a), engine=eng)
        summary["engine"] = {"describe": eng.describe, **eng.stats}
        files = [d.to_csv(out / "bifurcation_sws.csv"), d.to_json(out / "bifurcation_sws.json"),
                 d.epsilon().to_csv(out / "epsilon_vs_speed.csv"),
                 d.clusters.to_csv(out / "bifurcation_sws_clusters.csv"),
                 plots.plot_sws_bifurcation(d, out / "bifurcation_sws.png"),
                 plots.plot_epsilon_vs_speed(d, out / "epsilon_vs_speed.png")]
        summary["files"] += [str(f) for f in files]
        summary["branches"] = [b.to_dict() for b in d.branches]
        summary["hysteresis"] = d.hysteresis("nes") + d.hysteresis("no_nes")
        lines.append(f"single wheel: {len(d.runs)} runs over {len(np.unique(d.runs['speed']))} speeds "
                     f"({eng.describe}; tiles computed {eng.stats['computed']}, from the cache {eng.stats['cached']})")
        for b in d.branches:
            lines.append(f"  branch {b.variant}:{b.id} {b.kind:11} "
                         f"{b.speeds.min():5.1f}–{b.speeds.max():5.1f} m/s, "
                         f"A_θ max {b.amplitude.max():.4f} rad, ends {b.start}/{b.end}"
                         + (" (detached: isola-like)" if b.detached else ""))
        for h in summary["hysteresis"]:
            lines.append(f"  hysteresis {h['variant']} (chains from θ0 = {h['theta0']:g}): "
                         f"{h['u_start']:g}–{h['u_end']:g} m/s")
    if a.vehicle:
        before = dict(eng.stats)
        vb = vehicle_bifurcation(cfg, _range(a.vehicle_speeds), _range(a.vehicle_theta0), rule=rule,
                                 progress=show_progress(a), engine=eng, step_check=not a.no_step_check)
        files = [vb.to_csv(out / "bifurcation_fvm.csv"), vb.to_json(out / "bifurcation_fvm.json"),
                 plots.plot_vehicle_bifurcation(vb, out / "bifurcation_fvm.png")]
        summary["files"] += [str(f) for f in files]
        summary["engine"] = {"describe": eng.describe, **eng.stats}
        summary["vehicle_step_check"] = vb.settings.get("step_check")
        lines.append(f"full vehicle: {len(vb.runs)} runs, dt = {vb.settings['dt'] * 1e3:g} ms ({eng.describe}; "
                     f"tiles computed {eng.stats['computed'] - before['computed']}, "
                     f"from the cache {eng.stats['cached'] - before['cached']})")
        sc = vb.settings.get("step_check")
        if sc:
            th = sc["amp_theta_FL"]
            lines.append(f"  half step ({sc['dt_half'] * 1e3:g} ms): A_θ,FL differs by at most {th['max_abs']:.3g} rad "
                         f"({100 * th['max_rel_oscillating']:.2g} % of oscillating runs); {len(sc['changed'])} of "
                         f"{sc['n_runs']} runs change kind, convergence or attractor (JSON: step_check)")
    lines.append(f"written to {out}/: " + ", ".join(Path(f).name for f in summary["files"]))
    emit(a, summary, "\n".join(lines))
    return 0


# --------------------------------------------------------------------------------------------
NES_STUDY_DESCRIPTION = (
    "NES tuning and robustness on the single wheel: ε (Eq. 23) over ω_s² × ζ_s at one speed (Sect. 3.2.1, "
    "3.3) and vs the uncertainties δk_s, δζ_s of Eq. 25 (Sect. 3.4, Fig. 12). CSV, JSON, PNG to --out.")


def _nes_study_arguments(p: argparse.ArgumentParser) -> None:
    add_config_arguments(p)
    add_output_arguments(p, "out/nes_study")
    p.add_argument("--speed", type=float, default=20.0, help="speed [m/s] (default 20)")
    p.add_argument("--omega-s2", default="1e8:3.16e9:7", help="ω_s² = K_NES/m_s [1/(m s)²], LO:HI:N log-spaced")
    p.add_argument("--zeta-s", default="1,2,3.9,6,9,12,18", help="ζ_s = C_NES/m_s [1/s]")
    p.add_argument("--theta0", default="1e-3,3e-3,0.01", help="initial steer angles [rad]")
    p.add_argument("--delta-k", default="0:3000:250", help="δk_s values [1/s²], LO:HI:STEP")
    p.add_argument("--delta-zeta", default="-5:5:1",
                   help="δζ_s values [1/s], LO:HI:STEP (negative start: write --delta-zeta=-5:5:1)")
    from shimmy_ros.analysis.nes_optimise import add_engine_arguments

    add_engine_arguments(p)  # --serial / --workers / --scheduler / --resume / --cache (Dask sweep engine)


def _nes_study(a: argparse.Namespace) -> int:
    from shimmy_ros.analysis import plots
    from shimmy_ros.analysis.nes_study import nes_grid, robustness

    cfg = load_cfg(a)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    th = _range(a.theta0)
    from shimmy_ros.analysis.nes_optimise import engine_from_args

    g = nes_grid(cfg, _logrange(a.omega_s2), _range(a.zeta_s), a.speed, th, progress=show_progress(a),
                 engine=engine_from_args(a, out))
    r = robustness(cfg, _range(a.delta_k), _range(a.delta_zeta), a.speed, th[:1], progress=show_progress(a),
                   engine=engine_from_args(a, out))
    files = [g.to_csv(out / "nes_grid.csv"), g.to_json(out / "nes_grid.json"),
             plots.plot_nes_grid(g, out / "nes_grid.png"), r.to_csv(out / "robustness.csv"),
             r.to_json(out / "robustness.json"), plots.plot_robustness(r, out / "robustness.png")]
    b = g.best(0)
    tk, tz = r.tolerance("delta_k_s"), r.tolerance("delta_zeta_s")
    text = (f"ε grid at u = {a.speed:g} m/s (θ0 = {th[0]:g}): min ε = {b['epsilon']:.4f} at ω_s² = "
            f"{b['omega_s2']:.3g}, ζ_s = {b['zeta_s']:g} (paper: ε_min 0.09 at ω_s² 5.76e8, ζ_s 9)\n"
            f"robustness: ε < {r.eps_good:g} for δk_s in [{tk[0]:g}, {tk[1]:g}] 1/s² (paper < 1.75e3), "
            f"δζ_s in [{tz[0]:g}, {tz[1]:g}] 1/s (paper (-3.7, 5))\nwritten to {out}/")
    emit(a, {"best": b, "tolerance_delta_k_s": tk, "tolerance_delta_zeta_s": tz,
              "files": [str(f) for f in files]}, text)
    return 0


# --------------------------------------------------------------------------------------------
ANALYSE_DESCRIPTION = (
    "Analyse a recording (bag directory or .mcap): segments by speed plateau and NES state, steady amplitude "
    "(Eq. 24) and frequency per wheel after the transient, ε (Eq. 23) NES vs no NES, hysteresis up vs down.")


def _analyse_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="bag directory or .mcap file")
    p.add_argument("--schedule", help="the experiment runner's schedule.json (events: kicks, resets)")
    p.add_argument("--transient", type=float, default=5.0, help="seconds skipped after each step/kick")
    p.add_argument("--out", help="output folder (default out/analysis/<bag name>)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--json", action="store_true")


def _analyse(a: argparse.Namespace) -> int:
    from shimmy_ros.analysis.pipeline import analyse_bag
    from shimmy_ros.core.params import WHEELS

    out = Path(a.out) if a.out else Path("out") / "analysis" / Path(a.bag).name
    res = analyse_bag(a.bag, a.schedule, out, a.transient, not a.no_plots)
    s = res.segments
    lines = [f"{len(s)} segments; results in {out}/"]
    for i in range(len(s)):
        lines.append(f"  {s['run'][i] or '-':>14} u = {s['speed'][i]:5.1f} m/s {s['nes'][i]:>7} "
                     f"{s['direction'][i]:>4}: "
                     + " ".join(f"{w} {s[f'amp_{w}'][i]:.4f}" for w in WHEELS) + " rad, f_FL "
                     f"{s['freq_FL'][i]:.2f} Hz" + _unconverged(s, i))
    for h in res.hysteresis():
        lines.append(f"  hysteresis {h['run']} {h['nes']} {h['wheel']}: {h['u_start']:g}–{h['u_end']:g} m/s")
    emit(a, res.to_dict(), "\n".join(lines))
    return 0


# --------------------------------------------------------------------------------------------
def _unconverged(s: Any, i: int) -> str:
    from shimmy_ros.core.params import WHEELS

    bad = [w for w in WHEELS if not s[f"conv_{w}"][i]]
    return f" (not converged: {' '.join(bad)})" if bad else ""


REPORT_DESCRIPTION = (
    "Markdown report (out/report/report.md + PNGs + report.json): the model's Hopf speeds, LCO amplitudes, "
    "ε, coexisting solutions, NES optimum and robustness, front/rear behaviour, next to the paper's; with "
    "--experiment DIR also a recorded experiment's results.")


def _report_arguments(p: argparse.ArgumentParser) -> None:
    add_config_arguments(p)
    add_output_arguments(p, "out/report")
    p.add_argument("--experiment", metavar="DIR", help="results folder of `shimmy run-experiment` (out/<name>)")
    p.add_argument("--quick", action="store_true", help="coarse grids (a few seconds; for checks)")
    p.add_argument("--continuation-dir", default="out/continuation", metavar="DIR",
                   help="outputs of `shimmy continuation` (default out/continuation)")
    p.add_argument("--nes-optimise-dir", default="out/nes_optimise", metavar="DIR",
                   help="outputs of `shimmy nes-optimise` (default out/nes_optimise)")
    p.add_argument("--basins-dir", default="out/basins", metavar="DIR",
                   help="outputs of `shimmy basins` (default out/basins)")


def _report(a: argparse.Namespace) -> int:
    from shimmy_ros.analysis.report import ReportSettings, build_report

    exp = a.experiment
    if exp is None and Path("out/demo/summary.json").exists():
        exp = "out/demo"
    rep = build_report(load_cfg(a), a.out, ReportSettings.quick() if a.quick else None, exp,
                       progress=show_progress(a), continuation_dir=a.continuation_dir,
                       nes_optimise_dir=a.nes_optimise_dir, basins_dir=a.basins_dir)
    emit(a, {"report": str(rep.path), "seconds": rep.seconds, "numbers": rep.numbers},
          f"report written to {rep.path} ({len(rep.figures)} figures, {rep.seconds:.0f} s)")
    return 0


BIFURCATION = Command("bifurcation", "bifurcation diagrams from the model", _bifurcation_arguments, _bifurcation,
                      BIFURCATION_DESCRIPTION)
NES_STUDY = Command("nes-study", "NES tuning and robustness maps", _nes_study_arguments, _nes_study,
                    NES_STUDY_DESCRIPTION)
ANALYSE = Command("analyse", "analyse a recording (bag directory or .mcap)", _analyse_arguments, _analyse,
                  ANALYSE_DESCRIPTION)
REPORT = Command("report", "report: the project's numbers next to the paper's", _report_arguments, _report,
                 REPORT_DESCRIPTION)
