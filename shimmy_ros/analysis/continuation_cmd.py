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

MARKERS = {"hopf": ("s", "tab:green"), "fold": ("^", "tab:red"), "PD": ("D", "tab:purple"), "NS": ("*", "tab:orange"),
           "BP": ("P", "tab:brown")}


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
    p.add_argument("--bf-theta0", default="0.003,0.1,0.3",
                   help="initial steer angles of the brute-force diagram [rad]")
    p.add_argument("--bf-time", type=float, default=40.0, help="settling time of each brute-force run [s]")
    p.add_argument("--bf-record", type=float, default=20.0, help="recorded time of each brute-force run, "
                   "classified by its Poincaré section [s] (a slowly modulated response needs >= 2 modulation periods)")
    p.add_argument("--switch-bp", action="store_true",
                   help="at every branch point of cycles (BP: the symmetry-breaking pitchfork where a pair of "
                        "mirror-image orbits meets the symmetric one) also trace the symmetric branch")
    p.add_argument("--compare-damping", metavar="C2_LIST", default=None,
                   help="instead: the NES damping-law study (docs/global_dynamics.md): the isola with the linear "
                        "law and with nes.damping_law=piecewise_quadratic for each C_2 of the list [N s/m^3] "
                        "(0 = linear), same C_NES; writes damping_variants.{png,csv,json}")
    p.add_argument("--e0", type=float, default=0.003, help="stroke threshold e_0 of --compare-damping [m] "
                   "(default 3 mm: above the low response's stroke, below the isola's)")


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


def damping_study(cfg: Any, c2s: list[float], e0: float, seeds: list[float], theta0: list[float],
                  bf_speeds: list[float], bf_time: float, out: Path,
                  say: Any = print) -> tuple[Table, dict[str, tuple[list[Branch], list[Attractor]]]]:
    """Isola and attractors per damping law (linear for C_2 = 0, else piecewise quadratic), equal C_NES."""
    from shimmy_ros.analysis.continuation import branch_extremes, closed_branches

    rows = []
    results: dict[str, tuple[list[Branch], list[Attractor]]] = {}
    ref = brute_force_attractors(cfg, False, [20.0], [0.05], t_settle=bf_time)[0]
    for c2 in c2s:
        ov: dict[str, Any] = {} if c2 == 0 else {"nes.damping_law": "piecewise_quadratic", "nes.C_2": c2,
                                                  "nes.e_0": e0}
        c = cfg.replace(**ov)
        name = "linear" if c2 == 0 else f"piecewise quadratic C_2 = {c2:g}, e_0 = {e0:g}"
        say(f"damping: {name}")
        brs = continue_cycles(c, True, (5.0, 45.0), seeds=seeds, seed_theta0=theta0, from_hopf=False)
        atts = brute_force_attractors(c, True, bf_speeds, [0.003] + list(theta0), t_settle=bf_time)
        results[name] = (brs, atts)
        loops = closed_branches(brs)
        ext = [branch_extremes(b) for b in loops]
        hi = [(b.u[i], b.amp_steer_angle[i]) for b in brs for i in range(len(b)) if b.stable[i]
              and b.amp_steer_angle[i] > 0.01]
        low20 = [a.amp_steer_angle for a in atts if a.u == 20.0 and a.theta0 == 0.003]
        high = [a for a in atts if a.theta0 != 0.003 and a.amp_steer_angle > 0.01]
        rows.append({"law": "linear" if c2 == 0 else "piecewise_quadratic", "C_2": c2,
                     "e_0": 0.0 if c2 == 0 else e0,
                     "n_closed": len(loops), "u_is_min": min((e[0] for e in ext), default=float("nan")),
                     "u_is_max": max((e[1] for e in ext), default=float("nan")),
                     "max_amp_closed": max((float(np.max(b.amp_steer_angle)) for b in loops), default=float("nan")),
                     "stable_high_u_min": min((h[0] for h in hi), default=float("nan")),
                     "stable_high_u_max": max((h[0] for h in hi), default=float("nan")),
                     "epsilon_low_20": (low20[0] / ref.amp_steer_angle) if low20 else float("nan"),
                     "high_periodic": sum(a.kind == "periodic" for a in high),
                     "high_quasi_periodic": sum(a.kind == "quasi-periodic" for a in high)})
    tab = Table.from_rows(rows, {"C_2": "N s/m^3", "e_0": "m", "u_is_min": "m/s", "u_is_max": "m/s",
                                 "max_amp_closed": "rad", "stable_high_u_min": "m/s", "stable_high_u_max": "m/s"})
    tab.to_csv(out / "damping_variants.csv")
    plot(results, out / "damping_variants.png")
    write_outputs([b for v in results.values() for b in v[0]], out, "damping_variants",
                  {"table": tab.to_dict(), "variants": list(results)})
    return tab, results


def main(args: argparse.Namespace) -> int:
    import time

    cfg = load_cfg(args)
    if args.compare_damping is not None:
        c2s = _floats(args.compare_damping, "--compare-damping")
        if any(c < 0 or not math.isfinite(c) for c in c2s) or not c2s:
            raise ContinuationError(f"--compare-damping = {args.compare_damping!r}: "
                                    "need C_2 values >= 0 N s/m^3")
        if not (math.isfinite(args.e0) and 0 <= args.e0 <= 1):
            raise ContinuationError(f"--e0 = {args.e0!r} is out of range: allowed [0, 1] m")
        seeds_d = [16.0, 24.0, 28.0] if args.seeds in ("auto", "none") else _floats(args.seeds, "--seeds")
        bf = [] if args.bf_speeds == "none" else _floats(args.bf_speeds, "--bf-speeds")
        tab, _ = damping_study(cfg, c2s, args.e0, seeds_d, [0.1, 0.3], bf, args.bf_time, Path(args.out),
                               say=(lambda m: None) if args.json else print)
        emit(args, {"table": tab.to_dict(), "png": str(Path(args.out) / "damping_variants.png")},
             "\n".join(", ".join(f"{k} = {v}" for k, v in r.items()) for r in tab.rows()))
        return 0
    for name in ("u_min", "u_max", "ds", "ds_max", "bf_time", "bf_record"):
        v = getattr(args, name)
        if not math.isfinite(v):
            raise ContinuationError(f"--{name.replace('_', '-')} = {v!r} is not a finite number")
    if args.bf_time <= 0 or args.bf_record <= 0:
        raise ContinuationError(f"--bf-time = {args.bf_time!r}, --bf-record = {args.bf_record!r}: "
                                "allowed > 0 s")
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
                              step_scale=args.step_scale, progress=say, switch_branch_points=args.switch_bp)
        t_cont = time.perf_counter() - t0
        say(f"[{m}] brute-force diagram: {len(bf_speeds)} speeds x {len(bf_theta0)} theta0")
        t0 = time.perf_counter()
        atts = brute_force_attractors(cfg, nes, bf_speeds, bf_theta0, t_settle=args.bf_time,
                                      t_record=args.bf_record) if bf_speeds else []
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
