"""The ``shimmy`` command line: one registry of commands (:data:`COMMANDS`).

Each command is an object with ``name``, ``help``, ``add_arguments(parser)`` and
``main(args) -> int`` (:class:`shimmy_ros.cli_common.Command`, as ros2cli verbs); the shared options
(``--config FILE``, repeated ``--set key=value``, ``--json``, ``--out``, ``--no-progress``), the
output and the progress bar are in :mod:`shimmy_ros.cli_common`. A new command is one line in
:data:`COMMANDS` (docs/architecture.md, "Adding a command"). ``shimmy config`` lists every
configuration key with its unit and range. ROS-free except ``run-experiment`` (and ``demo``,
which runs it), which start the node suite.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.cli_common import (
    Command,
    CommandLike,
    add_config_arguments,
    add_output_arguments,
    emit,
    load_cfg,
    make_parser,
    progress,
    run,
)
from shimmy_ros.core.errors import ShimmyError
from shimmy_ros.core.params import SCHEMA, config_to_yaml

DEFAULT_OUT = Path("out")


# ---------------------------------------------------------------------------------------------
def cmd_config(args: argparse.Namespace) -> int:
    cfg = load_cfg(args)
    if args.dump:
        sys.stdout.write(config_to_yaml(cfg))
        return 0
    if args.markdown:
        sys.stdout.write(parameter_table_markdown())
        return 0
    flat = cfg.flat()
    rows = [{"key": s.key, "value": flat[s.key], "default": s.default, "unit": s.unit,
             "range": s.range_text(), "runtime": s.runtime, "description": s.description} for s in SCHEMA]
    lines = [f"configuration: {cfg.source}", f"{'key':32} {'value':>14}  {'unit':10} range / meaning"]
    for r in rows:
        v = r["value"]
        vs = (",".join(str(x) for x in v) if isinstance(v, tuple) else f"{v:g}" if isinstance(v, float)
              else str(v))
        lines.append(f"{r['key']:32} {vs:>14}  {r['unit']:10} {r['range']}; {r['description']}"
                     + (" [runtime]" if r["runtime"] else ""))
    emit(args, {"source": cfg.source, "parameters": rows}, "\n".join(lines))
    return 0


def parameter_table_markdown() -> str:
    """The README's parameter table, generated from the schema (a test keeps the README in sync)."""
    out = ["| key | default | unit | allowed | runtime | meaning |", "|---|---|---|---|---|---|"]
    for s in SCHEMA:
        v = s.default
        vs = ("[" + ", ".join(str(x).lower() for x in v) + "]" if isinstance(v, tuple)
              else f"{v:.6g}" if isinstance(v, float) else str(v))
        out.append(f"| `{s.key}` | {vs} | {s.unit} | {s.range_text().replace('|', '/')} | "
                   f"{'yes' if s.runtime else ''} | {s.description} |")
    return "\n".join(out) + "\n"


def cmd_calibrate(args: argparse.Namespace) -> int:
    from shimmy_ros.core.calibrate import calibrate

    cfg = load_cfg(args)
    cal = calibrate(cfg, args.method)
    text = (f"calibration ({cal.method}): mu*F_z = {cal.mu_Fz:.2f} N -> tyre.mu = {cal.mu:.6f} "
            f"for tyre.F_z = {cal.F_z:.1f} N\n"
            f"  model Hopf speeds: {', '.join(f'{u:.2f}' for u in cal.hopf_speeds)} m/s "
            f"(paper: {cal.paper_hopf_speeds[0]:g}, {cal.paper_hopf_speeds[1]:g} m/s)\n"
            f"  model Hopf frequencies: {', '.join(f'{f:.3f}' for f in cal.hopf_frequencies)} Hz "
            f"(paper band: {cal.paper_band_hz[0]}-{cal.paper_band_hz[1]} Hz)\n"
            f"  use it: --set tyre.mu={cal.mu:.6f}")
    emit(args, cal.to_dict(), text)
    return 0


def _parse_axis(text: str) -> tuple[str, np.ndarray]:
    try:
        key, lo, hi, n = text.split(":")
        return key, np.linspace(float(lo), float(hi), int(n))
    except ValueError as err:
        raise ShimmyError(f"axis {text!r}: expected KEY:LO:HI:N, e.g. simulation.speed:1:50:60") from err


def cmd_stability(args: argparse.Namespace) -> int:
    from shimmy_ros.core import stability as st

    cfg = load_cfg(args)
    models = args.model or ["sws", "sws_nes", "fvm_no_nes", "fvm"]
    result: dict[str, Any] = {"config": cfg.source, "speed_range": [args.u_min, args.u_max], "models": {}}
    lines = [f"Hopf bifurcations for u in [{args.u_min:g}, {args.u_max:g}] m/s ({cfg.source}):"]
    for m in models:
        pts = st.hopf_points(cfg, m, args.u_min, args.u_max)
        result["models"][m] = [vars(p) for p in pts]
        desc = ", ".join(f"u = {p.speed:.3f} m/s ({p.direction}, {p.frequency:.3f} Hz)" for p in pts) or "none"
        lines.append(f"  {m:11} {desc}")
    u = cfg.simulation.speed
    ab, w = st.oscillatory_abscissa(st.sws_jacobian(cfg, u, nes=False))
    lines.append(f"  at u = {u:g} m/s (SWS): leading pair Re = {ab:+.4f} 1/s, f = {w / 2 / np.pi:.3f} Hz")
    if args.chart or args.default_chart:
        axes = args.chart or ["simulation.speed:1:50:80", "wheel.K_w:4410:17640:50"]
        if len(axes) != 2:
            raise ShimmyError("--chart needs exactly two axes: --chart X_KEY:LO:HI:N --chart Y_KEY:LO:HI:N")
        (xk, xv), (yk, yv) = (_parse_axis(a) for a in axes)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        chart_model = models[0]
        with progress(len(yv), "stability chart", args) as bar:
            chart = st.stability_chart(cfg, xk, xv, yk, yv, chart_model, progress=bar.update)
        from shimmy_ros.analysis.model_plots import plot_stability_chart

        png = plot_stability_chart(chart, out / "stability_chart.png")
        (out / "stability_chart.json").write_text(json.dumps(chart.to_dict()))
        result["chart"] = {"png": str(png), "json": str(out / "stability_chart.json")}
        lines.append(f"  chart ({chart_model}, {xk} x {yk}): {png}")
    emit(args, result, "\n".join(lines))
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from shimmy_ros.analysis.model_plots import plot_time_history
    from shimmy_ros.core import model as md
    from shimmy_ros.core import signals
    from shimmy_ros.core.integrate import integrate_fvm, integrate_sws
    from shimmy_ros.core.vehicle import initial_state, state_views

    cfg = load_cfg(args)
    u = cfg.simulation.speed
    dt = cfg.simulation.dt
    T = args.duration
    window = min(args.window, T / 2)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cases = {"no_nes": False, "nes": True} if args.nes == "both" else {args.nes: args.nes == "nes"}
    result: dict[str, Any] = {"model": args.model, "speed": u, "dt": dt, "duration": T, "window": window,
                              "config": cfg.source, "runs": {}}
    lines = [f"{args.model.upper()} at u = {u:g} m/s, dt = {dt * 1e3:g} ms, {T:g} s "
             f"(steady state over the last {window:g} s):"]
    histories = {}
    for name, nes in cases.items():
        if args.model == "sws":
            th0 = args.theta0 if args.theta0 is not None else cfg.simulation.initial_steer_angle[0]
            x0 = md.sws_initial(th0, 0.0, 0.0, cfg.nes.l)
            t, h, status = integrate_sws(x0, md.sws_params(cfg, u, nes), dt, T, args.record_dt,
                                         cfg.simulation.divergence_limit)
            thetas = {"wheel": h[:, 0]}
            strokes = {"wheel": h[:, 3] - cfg.nes.l * h[:, 0]}
            cols = {"t": t, "steer_angle": h[:, 0], "steer_rate": h[:, 1], "slip_angle": h[:, 2],
                    "nes_stroke": strokes["wheel"]}
        else:
            th_init = cfg.simulation.initial_steer_angle
            x0 = initial_state(cfg, th_init if args.theta0 is None else (args.theta0, *th_init[1:]))
            en = cfg.nes.enabled if nes else (False,) * 4
            t, h, status = integrate_fvm(x0, md.fvm_params(cfg, u, en), dt, T, args.record_dt,
                                         cfg.simulation.divergence_limit)
            sv = state_views(h, cfg.nes.l)
            thetas, strokes = {}, {}
            cols = {"t": t, "v_y": sv.v_y, "yaw_rate": sv.yaw_rate, "x": sv.x, "y": sv.y, "heading": sv.heading}
            for i, wn in enumerate(("FL", "FR", "RL", "RR")):
                thetas[wn] = sv.steer_angle[:, i]
                strokes[wn] = sv.nes_stroke[:, i]
                cols[f"{wn}.steer_angle"] = thetas[wn]
                cols[f"{wn}.nes_stroke"] = strokes[wn]
        steady = t >= t[-1] - window
        run: dict[str, Any] = {"status": ["ok", "non-finite", "diverged"][status], "wheels": {}}
        for wn, th in thetas.items():
            est = signals.estimate_window(t[steady], th[steady])
            run["wheels"][wn] = {"amplitude_rad": est.amplitude, "frequency_hz": est.frequency,
                                 "max_stroke_m": float(np.max(np.abs(strokes[wn][steady]))) if nes else 0.0}
        if args.model == "fvm":
            run["body"] = {"v_y_amplitude": signals.amplitude(cols["v_y"][steady]),
                           "yaw_rate_amplitude": signals.amplitude(cols["yaw_rate"][steady]),
                           "final_lateral_offset_m": float(cols["y"][-1])}
        csv = out / f"simulate_{args.model}_{name}.csv"
        np.savetxt(csv, np.column_stack(list(cols.values())), delimiter=",", header=",".join(cols),
                   comments="")
        run["csv"] = str(csv)
        histories[name] = (t, thetas, strokes)
        result["runs"][name] = run
        w = "; ".join(f"{wn} A = {v['amplitude_rad']:.5f} rad at {v['frequency_hz']:.2f} Hz"
                      + (f", max |e_y| = {v['max_stroke_m'] * 1e3:.2f} mm" if nes else "")
                      for wn, v in run["wheels"].items())
        lines.append(f"  {name:7} [{run['status']}] {w}")
    if "nes" in result["runs"] and "no_nes" in result["runs"]:
        ratios = {}
        for wn in result["runs"]["nes"]["wheels"]:
            a0 = result["runs"]["no_nes"]["wheels"][wn]["amplitude_rad"]
            a1 = result["runs"]["nes"]["wheels"][wn]["amplitude_rad"]
            ratios[wn] = a1 / a0 if a0 > 0 else float("nan")
        result["energy_ratio_eps"] = ratios
        lines.append("  eps (Eq. 23, NES / no NES): " + ", ".join(f"{k} {v:.3f}" for k, v in ratios.items()))
    png = plot_time_history(histories, out / f"simulate_{args.model}.png",
                            title=f"{args.model.upper()} at u = {u:g} m/s")
    result["png"] = str(png)
    lines.append(f"  time history: {png}; CSV: {', '.join(r['csv'] for r in result['runs'].values())}")
    emit(args, result, "\n".join(lines))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Main job: stability summary, SWS with and without NES, then the default experiment."""
    base = ["--out", args.out] + sum((["--set", s] for s in args.set), []) + (
        ["--config", args.config] if args.config else [])
    rc = main(["stability", "--default-chart"] + base)
    rc = rc or main(["simulate", "--model", "sws", "--nes", "both", "--duration", "40"] + base)
    rc = rc or main(["simulate", "--model", "fvm", "--nes", "both", "--duration", "40"] + base)
    if rc == 0 and not args.no_experiment:
        rc = main(["run-experiment", "--out", args.out])
    if rc == 0:
        report_args = ["--out", str(Path(args.out) / "report")]
        if not args.no_experiment:
            report_args += ["--experiment", str(Path(args.out) / "demo")]
        rc = main(["report", *report_args])
    if rc == 0:
        print(f"\ndemo done: results in {args.out}/ (report: {args.out}/report/report.md), recordings in bags/")
    return rc


# -- the commands of this module -------------------------------------------------------------------
def _config_arguments(c: argparse.ArgumentParser) -> None:
    add_config_arguments(c)
    add_output_arguments(c, out=None, progress_option=False)
    c.add_argument("--dump", action="store_true", help="print the effective configuration as plain YAML")
    c.add_argument("--markdown", action="store_true", help="print the parameter table of the README")


def _calibrate_arguments(c: argparse.ArgumentParser) -> None:
    add_config_arguments(c)
    add_output_arguments(c, out=None, progress_option=False)
    c.add_argument("--method", choices=("lsq", "lower"), default="lsq",
                   help="lsq: least-squares fit of both speeds on log u (default); lower: hit 14 m/s exactly")


def _stability_arguments(c: argparse.ArgumentParser) -> None:
    add_config_arguments(c)
    add_output_arguments(c, str(DEFAULT_OUT))
    c.add_argument("--model", action="append", choices=("sws", "sws_nes", "fvm", "fvm_no_nes"),
                   help="model(s) to analyse (repeatable; default all four)")
    c.add_argument("--u-min", type=float, default=0.5, help="lowest speed [m/s] (default 0.5)")
    c.add_argument("--u-max", type=float, default=80.0, help="highest speed [m/s] (default 80)")
    c.add_argument("--chart", action="append", metavar="KEY:LO:HI:N",
                   help="two axes of a stability chart, e.g. --chart simulation.speed:1:50:80 "
                        "--chart wheel.K_w:4000:18000:50 (first --model is charted)")
    c.add_argument("--default-chart", action="store_true", help="the chart u x K_w (as Fig. 3c)")


def _simulate_arguments(c: argparse.ArgumentParser) -> None:
    add_config_arguments(c)
    add_output_arguments(c, str(DEFAULT_OUT), progress_option=False)
    c.add_argument("--model", choices=("sws", "fvm"), default="sws", help="single wheel or full vehicle")
    c.add_argument("--nes", choices=("nes", "no_nes", "both"), default="both", help="NES on, off or both runs")
    c.add_argument("--duration", type=float, default=60.0, help="simulated seconds (default 60)")
    c.add_argument("--window", type=float, default=10.0, help="final window for steady amplitudes [s]")
    c.add_argument("--theta0", type=float, default=None, help="initial steer angle (FL for fvm) [rad]")
    c.add_argument("--record-dt", type=float, default=1e-3, help="sampling of the written history [s]")


def _demo_arguments(c: argparse.ArgumentParser) -> None:
    add_config_arguments(c)
    add_output_arguments(c, str(DEFAULT_OUT), json_output=False, progress_option=False)
    c.add_argument("--no-experiment", action="store_true", help="skip the ROS experiment")


def _recover_arguments(c: argparse.ArgumentParser) -> None:
    from shimmy_ros.recording import recover

    c.description, c.epilog = recover.DESCRIPTION, recover.EPILOG
    recover.add_arguments(c)


def _recover(args: argparse.Namespace) -> int:
    from shimmy_ros.recording import recover

    return recover.run(args)


CONFIG = Command("config", "list every configuration key with value, unit and range", _config_arguments,
                 cmd_config)
CALIBRATE = Command("calibrate", "calibrate mu*F_z against the paper's Hopf speeds (14, 33 m/s)",
                    _calibrate_arguments, cmd_calibrate)
STABILITY = Command("stability", "Hopf speeds and frequencies; stability chart (PNG + JSON)", _stability_arguments,
                    cmd_stability)
SIMULATE = Command("simulate", "simulate SWS or full vehicle with/without NES: amplitudes, CSV, PNG",
                   _simulate_arguments, cmd_simulate)
RECOVER = Command("recover", "recover a recording cut off by a crash", _recover_arguments, _recover)
DEMO = Command("demo", "the main job: stability, simulations, default experiment and report", _demo_arguments,
               cmd_demo)


# -- the registry ----------------------------------------------------------------------------------
COMMANDS: dict[str, str] = {
    "config": "shimmy_ros.cli:CONFIG",
    "calibrate": "shimmy_ros.cli:CALIBRATE",
    "stability": "shimmy_ros.cli:STABILITY",
    "simulate": "shimmy_ros.cli:SIMULATE",
    "bifurcation": "shimmy_ros.analysis.cli:BIFURCATION",
    "nes-study": "shimmy_ros.analysis.cli:NES_STUDY",
    "nes-optimise": "shimmy_ros.analysis.nes_optimise:NES_OPTIMISE",
    "basins": "shimmy_ros.analysis.basins:BASINS",
    "continuation": "shimmy_ros.analysis.continuation_cmd:CONTINUATION",
    "analyse": "shimmy_ros.analysis.cli:ANALYSE",
    "report": "shimmy_ros.analysis.cli:REPORT",
    "run-experiment": "shimmy_ros.experiments:RUN_EXPERIMENT",
    "recover": "shimmy_ros.cli:RECOVER",
    "demo": "shimmy_ros.cli:DEMO",
}
"""``shimmy NAME`` → ``"module:ATTRIBUTE"`` of its command object (imported only when needed)."""


def load_command(name: str) -> CommandLike:
    """The command object registered as ``name``."""
    module, attr = COMMANDS[name].split(":")
    cmd: CommandLike = getattr(importlib.import_module(module), attr)
    if cmd.name != name:
        raise RuntimeError(f"COMMANDS[{name!r}] = {COMMANDS[name]} is the command {cmd.name!r}")
    return cmd


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``shimmy`` parser with a subparser per registered command (``only``: just that one,
    so that ``shimmy NAME`` imports only NAME's module)."""
    p = argparse.ArgumentParser(
        prog="shimmy",
        description="Wheel shimmy of a by-wire chassis with nonlinear energy sinks (NES): stability, "
                    "simulation, calibration, recordings and analysis. The ROS 2 nodes are separate "
                    "executables (chassis_sim, shimmy_estimator, steer_by_wire, recorder, bringup).",
        epilog="Examples:\n  shimmy stability --default-chart\n"
               "  shimmy simulate --model fvm --nes both --set simulation.speed=20\n"
               "  shimmy calibrate --json\n  shimmy config\n"
               "Units are SI; `shimmy config` lists every key, its unit and allowed range. "
               "`shimmy COMMAND --help` for each command.\n"
               "Exit status: 0 ok, 1 failure at run time, 2 bad input.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in ([only] if only is not None else COMMANDS):
        cmd = load_command(name)
        make_parser(cmd, parser=sub.add_parser(name, help=cmd.help))
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    return run(load_command(args.command), args, f"shimmy {args.command}")


if __name__ == "__main__":
    sys.exit(main())
