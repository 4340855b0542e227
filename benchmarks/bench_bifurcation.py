"""Speed of the model bifurcation diagram against solve_ivp one run at a time (prints figures; not a test).

    python benchmarks/bench_bifurcation.py [--sample N] [--quick]

Problem: single wheel with NES, 40 speeds (8-36 m/s) × 8 initial steer angles (1e-4 … 0.3 rad,
log-spaced), 60 s simulated each (320 runs, 19 200 system-seconds).

1. ``batch_sws`` alone: the 320 runs as one batch (fixed-step RK4 at 0.5 ms, numba prange on every
   core) — the integration work of the diagram.
2. ``sws_bifurcation`` as the ``shimmy bifurcation`` command runs it for this problem: the same IC
   set per speed, the transient rule (two half-windows, extensions of unconverged runs), clustering
   and branches — once without and once with the four continuation chains.
3. ``solve_ivp`` (RK45, rtol 1e-6, atol 1e-9, the plain-numpy reference right-hand side), one run at
   a time, timed on a sample of N runs spread over the grid (deterministic) and extrapolated to the
   320 runs; the sample also gives the amplitude difference (Eq. 24 over the last 20 s) between
   the two integrators.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from shimmy_ros.analysis.bifurcation import DEFAULT_CHAINS, SteadyStateRule, sws_bifurcation
from shimmy_ros.core import reference as ref
from shimmy_ros.core.integrate import batch_sws, warm_up
from shimmy_ros.core.model import sws_initial, sws_params
from shimmy_ros.core.params import default_config
from shimmy_ros.core.signals import amplitude

N_SPEEDS, N_IC, T_END, WINDOW = 40, 8, 60.0, 20.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sample", type=int, default=4, help="solve_ivp runs timed (default 4)")
    ap.add_argument("--quick", action="store_true", help="10 s runs instead of 60 s for solve_ivp's sample")
    args = ap.parse_args()
    warm_up()
    cfg = default_config()
    speeds = np.linspace(8.0, 36.0, N_SPEEDS)
    th0 = np.logspace(-4, math.log10(0.3), N_IC)
    n_runs = N_SPEEDS * N_IC
    print(f"machine: {os.cpu_count()} CPUs (shared; timings vary with the load); numba threads: "
          f"{os.environ.get('NUMBA_NUM_THREADS', 'default')}")
    print(f"problem: SWS with NES, {N_SPEEDS} speeds x {N_IC} initial conditions = {n_runs} runs of {T_END:g} s "
          f"(RK4, dt = {cfg.simulation.dt * 1e3:g} ms)")

    # 1. one batch
    X = np.array([sws_initial(float(t), 0.0, 0.0, cfg.nes.l) for _u in speeds for t in th0])
    P = np.array([sws_params(cfg, float(u), True) for u in speeds for _t in th0])
    batch_sws(X[:2], P[:2], cfg.simulation.dt, 0.01, 0.01)  # compiled already (warm_up); touch once
    t0 = time.perf_counter()
    res = batch_sws(X, P, cfg.simulation.dt, T_END, WINDOW)
    t_batch = time.perf_counter() - t0
    print(f"1. batch_sws, one batch of {n_runs} runs:              {t_batch:7.2f} s wall "
          f"({t_batch / (n_runs * T_END) * 1e6:.1f} µs per system-second)")

    # 2. the diagram
    rule = SteadyStateRule(t_end=T_END, window=WINDOW)
    t0 = time.perf_counter()
    d0 = sws_bifurcation(cfg, speeds, th0, (0.0,), variants=("nes",), chains=(), rule=rule, progress=False)
    t_diag = time.perf_counter() - t0
    ext = int(np.count_nonzero(d0.runs["t_sim"] > T_END))
    print(f"2a. sws_bifurcation, IC set only (+{ext} extended runs):  {t_diag:7.2f} s wall")
    t0 = time.perf_counter()
    d1 = sws_bifurcation(cfg, speeds, th0, (0.0,), variants=("nes",), chains=DEFAULT_CHAINS, rule=rule,
                         progress=False)
    t_diag_c = time.perf_counter() - t0
    print(f"2b. sws_bifurcation, IC set + {len(DEFAULT_CHAINS)} continuation chains:    {t_diag_c:7.2f} s wall "
          f"({len(d1.runs)} runs)")

    # 3. solve_ivp sample
    T_ivp = 10.0 if args.quick else T_END
    # deterministic sample spread over speeds and initial conditions
    idx = [int(round((i + 0.5) / args.sample * (N_SPEEDS - 1))) * N_IC + (3 * i + 1) % N_IC
           for i in range(args.sample)]
    times, diffs = [], []
    for k in idx:
        u, th = float(speeds[k // N_IC]), float(th0[k % N_IC])
        f = ref.sws_rhs(cfg, u, True)
        t0 = time.perf_counter()
        sol = ref.solve_reference(f, X[k], T_ivp, method="RK45", rtol=1e-6, atol=1e-9, dense_output=True)
        dt_ivp = time.perf_counter() - t0
        times.append(dt_ivp * T_END / T_ivp)
        msg = f"   solve_ivp u = {u:5.2f} m/s, θ0 = {th:.2e} rad: {dt_ivp:6.2f} s for {T_ivp:g} s, {sol.t.size} steps"
        if not args.quick and sol.success:
            tt = np.arange(T_END - WINDOW, T_END, 1e-3)
            a_ivp = amplitude(sol.sol(tt)[0])
            a_rk4 = float(res.amplitude[k])
            rel = abs(a_rk4 - a_ivp) / a_ivp if a_ivp > 1e-6 else float("nan")
            diffs.append(rel)
            msg += f"; A_θ RK4 {a_rk4:.5f} vs RK45 {a_ivp:.5f} rad"
        print(msg)
    per_run = float(np.mean(times))
    est = per_run * n_runs
    print(f"3. solve_ivp RK45 one run at a time (estimated from {len(idx)} runs, {per_run:.2f} s per 60 s run): "
          f"{est:8.1f} s wall for {n_runs} runs")
    print(f"ratio solve_ivp / batch_sws:                 {est / t_batch:8.0f}x")
    print(f"ratio solve_ivp / sws_bifurcation (IC set):  {est / t_diag:8.0f}x")
    print(f"ratio solve_ivp / sws_bifurcation (+chains): {est / t_diag_c:8.0f}x")
    if diffs and np.any(np.isfinite(diffs)):
        print(f"amplitude difference RK4 (0.5 ms) vs RK45 on the sample: max {100 * np.nanmax(diffs):.2f} % "
              "(runs on an oscillating attractor)")


if __name__ == "__main__":
    main()
