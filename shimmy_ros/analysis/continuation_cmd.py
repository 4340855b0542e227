"""``shimmy continuation``: limit-cycle branches of the SWS with and without NES over the speed,
drawn over a brute-force diagram (PNG), every branch point as JSON and CSV, and the attractors of
the brute-force runs classified periodic / quasi-periodic (Poincaré section)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.continuation import (
    Attractor,
    Branch,
    ContinuationError,
    brute_force_attractors,
    continue_cycles,
    write_outputs,
)
from shimmy_ros.analysis.tables import Table
from shimmy_ros.cli_common import Command, add_config_arguments, add_output_arguments, emit, load_cfg

MARKERS = {"hopf": ("s", "tab:green"), "fold": ("^", "tab:red"), "PD": ("D", "tab:purple"), "NS": ("*", "tab:orange")}


def _floats(text: str, name: str) -> list[float]:
    try:
        if ":" in text:
            lo, hi, step = (float(x) for x in text.split(":"))
            if step <= 0:
                raise ValueError
            return [float(x) for x in np.arange(lo, hi + 0.5 * step, step)]
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError as err:
        raise ContinuationError(f"{name} = {text!r} is not LO:HI:STEP (STEP > 0) or a comma list of numbers") from err


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_config_arguments(p)
    add_output_arguments(p, "out/continuation")
    p.add_argument("--model", choices=("sws", "sws_nes", "both"), default="both",
                   help="SWS without NES (3 states), with NES (5 states) or both (default)")
    p.add_argument("--u-min", type=float, default=5.0, help="lowest speed [m/s] (default 5)")
    p.add_argument("--u-max", type=float, default=45.0, help="highest speed [m/s] (default 45)")
    p.add_argument("--seeds", default="auto", help="brute-force seed speeds: 'auto' (9 over the range), 'none', "
                   "LO:HI:STEP or a comma list [m/s]")
    p.add_argument("--seed-theta0", default="0.003,0.03,0.1,0.3", help="initial steer angles of the seeds [rad]")
    p.add_argument("--ds", type=float, default=0.02, help="first arclength step (scaled units, default 0.02)")
    p.add_argument("--ds-max", type=float, default=0.03, help="largest arclength step (default 0.03)")
    p.add_argument("--max-points", type=int, default=400, help="most points per branch direction (default 400)")
    p.add_argument("--step-scale", type=float, default=1.0, help="scale of the shooting's RK4 step (0.5: the "
                   "half-step check; default 1: 1 ms without NES, 0.25 ms with NES)")
    p.add_argument("--bf-speeds", default="6:44:2", help="speeds of the brute-force diagram drawn below "
                   "(LO:HI:STEP or list; 'none' to skip) [m/s]")
    p.add_argument("--bf-theta0", default="0.001,0.01,0.1",
                   help="initial steer angles of the brute-force diagram [rad]")
    p.add_argument("--bf-time", type=float, default=40.0, help="settling time of each brute-force run [s]")


def plot(results: dict[str, tuple[list[Branch], list[Attractor]]], path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 1, figsize=(9, 4.2 * len(results)), squeeze=False)
    for ax, (model, (brs, atts)) in zip(axes[:, 0], results.items(), strict=True):
        for a in atts:
            if a.kind == "periodic":
                ax.plot(a.u, a.amp_steer_angle, "o", color="0.55", ms=4, zorder=1)
            elif a.kind == "quasi-periodic":
                ax.plot(a.u, a.amp_steer_angle, "v", mfc="none", color="0.35", ms=5, zorder=1)
            elif a.kind == "equilibrium":
                ax.plot(a.u, 0.0, "o", color="0.55", ms=3, zorder=1)
        for k, b in enumerate(brs):
            col = f"C{k % 10}"
            st = b.stable
            i = 0
            while i < len(b):
                j = i
                while j + 1 < len(b) and st[j + 1] == st[i]:
                    j += 1
                sl = slice(i, min(j + 2, len(b)))
                ax.plot(b.u[sl], b.amp_steer_angle[sl], "-" if st[i] else "--", color=col, lw=1.6, zorder=2,
                        label=f"branch {k} ({b.origin}{', closed' if b.closed else ''})" if i == 0 else None)
                i = j + 1
            for s in b.special:
                m, c = MARKERS[s.type]
                ax.plot(s.u, s.amp_steer_angle, m, color=c, ms=8, zorder=3, mec="k")
                ax.annotate(f"{s.type} {s.u:.2f}", (s.u, s.amp_steer_angle), textcoords="offset points",
                            xytext=(4, 4), fontsize=7)
        for t, (m, c) in MARKERS.items():
            ax.plot([], [], m, color=c, mec="k", label=t)
        ax.plot([], [], "o", color="0.55", label="brute force: periodic")
        ax.plot([], [], "v", mfc="none", color="0.35", label="brute force: quasi-periodic (max |θ|)")
        ax.plot([], [], "k-", label="stable")
        ax.plot([], [], "k--", label="unstable")
        ax.set_xlabel("speed u [m/s]")
        ax.set_ylabel("amplitude max |θ| [rad]")
        names = {"sws_nes": "SWS with NES", "sws": "SWS without NES"}
        ax.set_title(f"{names.get(model, model)}{title}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def attractor_table(atts: list[Attractor]) -> Table:
    return Table({"u": [a.u for a in atts], "theta0": [a.theta0 for a in atts], "kind": [a.kind for a in atts],
                  "period_k": [a.period_k for a in atts], "n_section": [a.n_section for a in atts],
                  "section_spread": [a.section_spread for a in atts], "period": [a.period for a in atts],
                  "amp_steer_angle": [a.amp_steer_angle for a in atts]},
                 {"u": "m/s", "theta0": "rad", "period": "s", "amp_steer_angle": "rad"})


def summary(brs: list[Branch]) -> list[dict[str, Any]]:
    return [{"origin": b.origin, "points": len(b), "closed": b.closed, "ends": list(b.ends),
             "u_range": list(b.u_range), "max_amp_steer_angle": float(np.nanmax(b.amp_steer_angle)),
             "special": [{"type": s.type, "u": s.u, "amp_steer_angle": s.amp_steer_angle,
                          **{k: v for k, v in s.info.items() if k in ("l1", "criticality", "angle_rad")}}
                         for s in b.special]} for b in brs]


def main(args: argparse.Namespace) -> int:
    import time

    cfg = load_cfg(args)
    for name in ("u_min", "u_max", "ds", "ds_max", "bf_time"):
        v = getattr(args, name)
        if not math.isfinite(v):
            raise ContinuationError(f"--{name.replace('_', '-')} = {v!r} is not a finite number")
    if args.bf_time <= 0:
        raise ContinuationError(f"--bf-time = {args.bf_time!r} is out of range: allowed > 0 s")
    seeds: Any = "auto" if args.seeds == "auto" else (None if args.seeds == "none" else _floats(args.seeds, "--seeds"))
    theta0 = _floats(args.seed_theta0, "--seed-theta0")
    bf_speeds = [] if args.bf_speeds == "none" else _floats(args.bf_speeds, "--bf-speeds")
    bf_theta0 = _floats(args.bf_theta0, "--bf-theta0")
    models = ("sws", "sws_nes") if args.model == "both" else (args.model,)
    out = Path(args.out)
    verbose = not args.json and not getattr(args, "no_progress", False)

    def say(msg: str) -> None:
        if verbose:
            print(msg, flush=True)

    results: dict[str, tuple[list[Branch], list[Attractor]]] = {}
    data: dict[str, Any] = {"config_source": cfg.source, "u_range": [args.u_min, args.u_max], "models": {}}
    lines = []
    for m in models:
        nes = m == "sws_nes"
        say(f"[{m}] continuation over u = {args.u_min:g}..{args.u_max:g} m/s")
        t0 = time.perf_counter()
        brs = continue_cycles(cfg, nes, (args.u_min, args.u_max), seeds=seeds, ds=args.ds, ds_max=args.ds_max,
                              ds_min=min(1e-5, args.ds), max_points=args.max_points, seed_theta0=theta0,
                              step_scale=args.step_scale, progress=say)
        t_cont = time.perf_counter() - t0
        say(f"[{m}] brute-force diagram: {len(bf_speeds)} speeds x {len(bf_theta0)} theta0")
        t0 = time.perf_counter()
        atts = brute_force_attractors(cfg, nes, bf_speeds, bf_theta0, t_settle=args.bf_time) if bf_speeds else []
        t_bf = time.perf_counter() - t0
        results[m] = (brs, atts)
        files = write_outputs(brs, out, f"continuation_{m}", {"model": m, "config_source": cfg.source})
        if atts:
            files["attractors"] = attractor_table(atts).to_csv(out / f"attractors_{m}.csv")
        data["models"][m] = {"branches": summary(brs), "time_continuation_s": t_cont, "time_brute_force_s": t_bf,
                             "attractors": attractor_table(atts).to_dict() if atts else None,
                             "files": {k: str(v) for k, v in files.items()}}
        lines.append(f"{m}: {len(brs)} branch(es) in {t_cont:.1f} s (brute force {t_bf:.1f} s)")
        for b in summary(brs):
            lines.append(f"  {b['origin']}: {b['points']} points, u {b['u_range'][0]:.3f}..{b['u_range'][1]:.3f} m/s, "
                         f"{'closed loop' if b['closed'] else 'ends ' + '/'.join(b['ends'])}")
            for s in b["special"]:
                extra = f" l1 = {s['l1']:.4g} ({s['criticality']})" if "l1" in s else ""
                lines.append(f"    {s['type']:4} u = {s['u']:.4f} m/s, max|θ| = {s['amp_steer_angle']:.4g} rad{extra}")
        kinds: dict[str, int] = {}
        for a in atts:
            kinds[a.kind] = kinds.get(a.kind, 0) + 1
        if atts:
            lines.append(f"  brute-force attractors: {kinds}")
    png = plot(results, out / "continuation.png")
    data["png"] = str(png)
    lines.append(f"figure: {png}")
    emit(args, data, "\n".join(lines))
    return 0


CONTINUATION = Command("continuation", "limit-cycle continuation in the speed (Floquet, folds, NS, PD, isola) "
                       "over the brute-force diagram (PNG, JSON, CSV)", add_arguments, main,
                       description=__doc__)
