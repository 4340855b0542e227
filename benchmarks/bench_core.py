"""Speed of the physics core against scipy's solve_ivp (prints figures and ratios; not a test).

    python benchmarks/bench_core.py [--quick]

1. Full vehicle with four NES (25 states), fixed-step RK4 at 0.5 ms (compiled, numba) against
   solve_ivp RK45 (rtol 1e-6, atol 1e-9) on the same problem — once with the plain-numpy reference
   right-hand side and once with the compiled right-hand side wrapped for solve_ivp.
2. Batched single wheel with NES, N = 1000 systems (numba prange, both cores), against solve_ivp
   RK45 on one such system. Figure of merit: wall seconds per simulated (system-)second.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from shimmy_ros.core import model as md
from shimmy_ros.core import reference as ref
from shimmy_ros.core.integrate import batch_sws, integrate_fvm, warm_up
from shimmy_ros.core.params import default_config


def best_of(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter runs (less precise)")
    args = ap.parse_args()
    warm_up()
    cfg = default_config()
    u = 20.0
    print(f"machine: {os.cpu_count()} CPUs; numba threads: {os.environ.get('NUMBA_NUM_THREADS', 'default')}")

    # --- 1. full vehicle -------------------------------------------------------------------
    # Three starts at u = 20 m/s (inside the unstable band), 10 s each: near equilibrium (the
    # default 1 mrad), a kick of 10 mrad (shimmy develops: the headline figure) and 50 mrad
    # (large start). RK45's step count grows as the oscillation grows, RK4's is fixed.
    p = md.fvm_params(cfg, u)
    T = 3.0 if args.quick else 10.0
    f_ref = ref.fvm_rhs(cfg, u)
    buf = np.zeros(25)

    def f_compiled(_t: float, x: np.ndarray) -> np.ndarray:
        md.fvm_rhs(x, p, buf)
        return buf.copy()

    print(f"\n[1] full vehicle, 4 NES, 25 states, u = {u:g} m/s, {T:g} s simulated per run")
    print(f"  {'start theta0_FL':>16} {'RK4 0.5 ms':>12} {'RK45 numpy RHS':>16} {'RK45 compiled RHS':>18} "
          f"{'ratio':>7} {'ratio (compiled)':>17}")
    for th in (0.001, 0.01, 0.05):
        x0 = md.fvm_initial(cfg)
        x0[5] = th
        x0[8] = cfg.nes.l * th
        t_rk4 = best_of(lambda x0=x0: integrate_fvm(x0, p, 5e-4, T, record_dt=5e-3), 3) / T
        t0 = time.perf_counter()
        sol = ref.solve_reference(f_ref, x0, T)
        t_ivp_ref = (time.perf_counter() - t0) / T
        t0 = time.perf_counter()
        ref.solve_reference(f_compiled, x0, T)
        t_ivp_cmp = (time.perf_counter() - t0) / T
        mark = "  <- headline (target >= 40x)" if th == 0.01 else ""
        print(f"  {th:>12g} rad {t_rk4 * 1e3:9.3f} ms {t_ivp_ref * 1e3:13.1f} ms {t_ivp_cmp * 1e3:15.1f} ms "
              f"{t_ivp_ref / t_rk4:6.1f}x {t_ivp_cmp / t_rk4:16.1f}x{mark}   ({sol.nfev} RHS calls)")
    print("  (wall ms per simulated second; RK4 real-time factor = 1000 / its figure)")

    # --- 2. batched single wheel ------------------------------------------------------------
    N = 1000
    T_b = 2.0 if args.quick else 10.0
    rng = np.random.default_rng(0)
    us = rng.uniform(12, 32, N)
    th = 10 ** rng.uniform(-4, -0.7, N)
    X0 = np.array([md.sws_initial(a, 0.0, 0.0, cfg.nes.l) for a in th])
    P = np.array([md.sws_params(cfg, v, nes=True) for v in us])
    t_b = best_of(lambda: batch_sws(X0, P, 5e-4, T_b, window=T_b / 2), 2) / (N * T_b)
    T_one = 2.0 if args.quick else 5.0
    f1 = ref.sws_rhs(cfg, 20.0, nes=True)
    t0 = time.perf_counter()
    s1 = ref.solve_reference(f1, md.sws_initial(0.05, 0, 0, cfg.nes.l), T_one)
    t_one = (time.perf_counter() - t0) / T_one
    print(f"\n[2] batched single wheel with NES, N = {N}, {T_b:g} s each")
    print(f"  batch_sws RK4 0.5 ms (numba, prange): {t_b * 1e6:9.2f} us wall per system-second "
          f"({N * T_b / (t_b * N * T_b):,.0f} system-seconds per wall second)")
    print(f"  solve_ivp RK45, one system:           {t_one * 1e6:9.0f} us wall per system-second "
          f"({s1.nfev} RHS calls in {T_one:g} s)")
    print(f"  ratio:                                {t_one / t_b:9.1f}x  (target >= 60x)")


if __name__ == "__main__":
    main()
