"""Wall time of a map of all six NES targets on Dask distributed, 1 vs 2 workers (prints figures; not a test).

    python benchmarks/bench_sweep.py [--n 30] [--workers 1,2] [--cache DIR]

Problem: the ``shimmy nes-optimise`` map with its default rule — ω_s² log-spaced 1e8 … 3e9
1/(m s)², ζ_s 1 … 18 1/s, n × n designs (default 30 × 30), at u = 20 m/s: per design a low and a high
run, the S-1..S-3 bisection along θ (9 steps) and the isola scan (5 speeds) with both ends bisected
to 0.25 m/s; RK4 at 0.5 ms, 30 s per run. One tile = one ω_s² row (n designs), so the map is n tiles.

For each worker count: a fresh ``LocalCluster`` (processes, one thread per worker, numba limited to
one thread per worker), cluster start-up included in the wall time; no tile cache. Parallel
efficiency = T(1) / (k · T(k)). The numbers of the runs are compared (they must be identical).
``--cache DIR`` stores the tiles of the last run there (``shimmy nes-optimise --resume --cache DIR``
then reuses them).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from shimmy_ros.analysis.nes_optimise import MAP_VALUES, target_maps
from shimmy_ros.analysis.sweep import SweepEngine
from shimmy_ros.analysis.targets import TargetRule
from shimmy_ros.core.params import default_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=30, help="grid points per axis (default 30)")
    ap.add_argument("--workers", default="1,2", help="worker counts (default 1,2)")
    ap.add_argument("--cache", default=None, help="tile cache of the last run (for nes-optimise --resume)")
    a = ap.parse_args()
    cfg = default_config()
    rule = TargetRule()
    w2 = np.logspace(8.0, np.log10(3e9), a.n)
    zs = np.linspace(1.0, 18.0, a.n)
    counts = [int(x) for x in a.workers.split(",")]
    print(f"map {a.n} x {a.n} = {a.n * a.n} designs, {a.n} tiles, dt = {rule.dt * 1e3:g} ms, t_end {rule.t_end:g} s; "
          f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start")
    times: dict[int, float] = {}
    first = None
    for k, w in enumerate(counts):
        eng = SweepEngine(workers=w, progress=False, cache_dir=a.cache if k == len(counts) - 1 else None)
        t0 = time.perf_counter()
        m = target_maps(cfg, w2, zs, 20.0, rule, eng)
        times[w] = time.perf_counter() - t0
        same = "" if first is None else (" identical to the first run" if all(
            np.array_equal(first.values[v], m.values[v], equal_nan=True) for v in MAP_VALUES) else " DIFFERENT")
        print(f"{w} worker(s): {times[w]:7.1f} s wall (load average {os.getloadavg()[0]:.1f}){same}")
        first = first or m
    base = counts[0]
    for w in counts[1:]:
        eff = times[base] * base / (w * times[w])
        print(f"speed-up {base} -> {w} workers: {times[base] / times[w]:.2f}x, parallel efficiency {100 * eff:.0f} % "
              f"(goal >= 80 %); goal <= 600 s: {'met' if times[w] <= 600 else 'not met'} with {w}")


if __name__ == "__main__":
    main()
