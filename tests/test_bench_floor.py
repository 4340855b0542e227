"""benchmarks/bench_lockstep_floor.py keeps measuring what it says: a short run of every scenario
(real processes over DDS) in which every stand-in follower receives every message the stand-in
simulation published, and the lock-step scenarios do wait. Figures are printed, never asserted."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.ros


def test_floor_benchmark_short_run_delivers_everything() -> None:
    cycles = 200
    out = subprocess.run([str(ROOT / "scripts" / "ros-python"), str(ROOT / "benchmarks" / "bench_lockstep_floor.py"),
                          "--cycles", str(cycles), "--pings", "20"],
                         capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-3000:]
    lines = [ln for ln in text.splitlines() if "real-time factor" in ln]
    assert len(lines) == 3, text
    for ln in lines:
        assert "all arrived: yes" in ln, ln
        assert re.search(r"real-time factor\s+[0-9.]+x", ln), ln
    # the counts are the suite's: 4 topics every cycle, 3 every 4th cycle to the recorder
    assert f"rec {4 * cycles + 3 * cycles // 4}/{4 * cycles + 3 * cycles // 4}" in lines[0], lines[0]
    assert f"est {cycles}/{cycles}" in lines[1] and f"sbw {cycles}/{cycles}" in lines[2]
    waits = [int(m) for m in re.findall(r"(\d+) lock-step waits", text)]
    assert len(waits) == 2 and all(w > 0 for w in waits), text  # the lock-step scenarios held the simulation
    assert re.search(r"round trip .*median \d+ us", text), text
