"""Speed of the limit-cycle continuation against the brute-force diagram (prints figures; not a test).

    python benchmarks/bench_continuation.py [--quick]

1. ``continue_cycles`` for the SWS without NES: the whole branch from the lower Hopf point to the
   upper one (default settings: ds ≤ 0.03 scaled, ≥ 100 points), Floquet multipliers, test functions
   and the Lyapunov coefficients included; the kernels compiled beforehand (numba cache).
2. ``sws_bifurcation`` (``shimmy bifurcation``'s engine) without NES over the same speed range at
   1 m/s steps: the brute-force diagram of the same branch (default IC set and chains).
3. For the SWS with NES: the closed branch reached from a seed at 16 m/s (the isola), for scale.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from shimmy_ros.analysis.bifurcation import sws_bifurcation
from shimmy_ros.analysis.continuation import closed_branches, continue_cycles
from shimmy_ros.core.params import default_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the brute-force diagram and the NES isola")
    a = ap.parse_args()
    cfg = default_config()
    continue_cycles(cfg, False, (5, 45), seeds=None, max_points=5)  # compile / load the kernels
    t0, c0 = time.perf_counter(), time.process_time()
    brs = continue_cycles(cfg, False, (5, 45), seeds=None)
    t_cont, c_cont = time.perf_counter() - t0, time.process_time() - c0
    b = brs[0]
    hopf = [s.u for s in b.special if s.type == "hopf"]
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    print(f"SWS continuation, Hopf {hopf[0]:.3f} -> Hopf {hopf[-1]:.3f} m/s: {len(b)} points in {t_cont:.2f} s "
          f"wall, {c_cont:.2f} s CPU ({1e3 * c_cont / len(b):.1f} ms CPU/point; single-threaded, so the CPU time "
          f"is the wall time on an idle core; goal <= 2 s for >= 100 points)")
    if a.quick:
        return
    us = np.arange(math.ceil(hopf[0]), math.floor(hopf[-1]) + 0.5, 1.0)
    t0, c0 = time.perf_counter(), time.process_time()
    diag = sws_bifurcation(cfg, speeds=us, variants=("no_nes",), progress=False)
    t_bf, c_bf = time.perf_counter() - t0, time.process_time() - c0
    print(f"brute-force diagram (sws_bifurcation, no NES) {us[0]:g}..{us[-1]:g} m/s step 1 "
          f"({len(diag.runs)} runs): {t_bf:.1f} s wall, {c_bf:.1f} s CPU (both cores)  -> continuation "
          f"is {t_bf / t_cont:.0f}x faster in wall time, {c_bf / c_cont:.0f}x in CPU time, "
          f"and gives {len(b) / len(us):.1f} points per brute-force speed")
    t0 = time.perf_counter()
    nb = continue_cycles(cfg, True, (5, 45), seeds=[16.0], seed_theta0=(0.1,), from_hopf=False)
    t_nes = time.perf_counter() - t0
    loops = closed_branches(nb)
    n_pts = sum(len(x) for x in nb)
    print(f"SWS + NES from a seed at 16 m/s: {len(nb)} branch(es), {len(loops)} closed, {n_pts} points "
          f"in {t_nes:.1f} s (brute-force seed included)")


if __name__ == "__main__":
    main()
