"""The node life cycle (shimmy_ros/nodes/lifecycle.py): signals at any moment, exit codes.

A node process stopped by SIGINT/SIGTERM at any moment of its life — while Python imports rclpy
and numba, while the node is built, while it runs — exits 0 with no traceback; a second signal
while it finishes does not change that; bad arguments and parameters exit 2 with one line.
The signal moments come from a fixed-seed RNG; each run only checks what the process printed
and returned (no timing is asserted).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rosproc import ROS_PYTHON, reserve_domain_id, ros_subprocess_env  # noqa: E402

from shimmy_ros.nodes import lifecycle  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]


def test_node_process_detection() -> None:
    assert lifecycle.is_node_process(["python", "-m", "shimmy_ros.nodes.chassis_sim", "--fast"])
    assert lifecycle.is_node_process(["/venv/bin/python", "/venv/bin/recorder", "-o", "x"])
    assert not lifecycle.is_node_process(["python", "-m", "pytest", "tests"])
    assert not lifecycle.is_node_process(["python", "-m", "shimmy_ros.nodes.convert"])


def test_exit_code_table_is_in_the_docstring() -> None:
    doc = lifecycle.__doc__ or ""
    for code in ("0 ", "1 ", "2 "):
        assert f"\n{code}" in doc


@pytest.fixture
def env(tmp_path: Path) -> Iterator[dict[str, str]]:
    lease = reserve_domain_id()
    yield ros_subprocess_env(lease.domain_id, tmp_path)
    lease.release()


def _run(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(ROS_PYTHON), *args], env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("args", [
    ["--publish-rate", "5e-324"],
    ["--ros-args", "-p", "simulation.dt:=1e-300", "-p", "publish_rate:=1e-12"],
    ["--ros-args", "-p", "simulation.sped:=20.0"],
    ["--no-such-option"],
])
def test_bad_start_arguments_exit_2_with_one_line(args: list[str], env: dict[str, str]) -> None:
    r = _run(["-m", "shimmy_ros.nodes.chassis_sim", *args], env)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    errors = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1, r.stderr


def test_help_exits_0(env: dict[str, str]) -> None:
    r = _run(["-m", "shimmy_ros.nodes.chassis_sim", "--help"], env)
    assert r.returncode == 0 and "publish_rate" in r.stdout


def _handlers_installed(pid: int) -> bool:
    """SIGINT and SIGTERM are caught by the process (Linux: SigCgt in /proc/PID/status)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(ln.split()[1] for ln in text.splitlines() if ln.startswith("SigCgt:")), 16)
    return all(caught & (1 << (s - 1)) for s in (signal.SIGINT, signal.SIGTERM))


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc (Linux)")
def test_signal_at_any_moment_exits_0(env: dict[str, str], tmp_path: Path) -> None:
    """SIGINT or SIGTERM once the handlers are installed (at ``import shimmy_ros.nodes``; then
    rclpy and numba load, the node is built, it runs), and once the node runs, sometimes followed
    by a second signal while finishing; with SHIMMY_LONG_TESTS=1 also at six fixed-seed moments
    from 0 to 4 s. The interpreter's own start-up before
    that import (a few ms) is the only moment no Python code can catch a signal."""
    # as soon as the handlers are there (before rclpy is imported), twice, and once the node runs (None)
    runs: list[tuple[float | None, int, bool]] = [(0.0, signal.SIGTERM, False), (0.0, signal.SIGINT, True),
                                                  (None, signal.SIGTERM, True)]
    if os.environ.get("SHIMMY_LONG_TESTS") == "1":  # and at random moments of the start-up
        rng = np.random.default_rng(20261216)
        runs += [(float(d), int(sig), bool(twice)) for d, sig, twice in
                 zip(rng.uniform(0.0, 4.0, 6), rng.choice([signal.SIGINT, signal.SIGTERM], 6), rng.integers(0, 2, 6),
                     strict=True)]
    for k, (delay, sig, twice) in enumerate(runs):
        log = tmp_path / f"run{k}.log"
        with open(log, "wb") as fh:
            p = subprocess.Popen([sys.executable, "-m", "shimmy_ros.nodes.chassis_sim", "--ros-args", "-p",
                                  "diagnostics_period:=0.5"], env=env, stdout=fh, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL)
            try:
                deadline = time.monotonic() + 60
                while not _handlers_installed(p.pid):
                    assert p.poll() is None and time.monotonic() < deadline, log.read_text()
                    time.sleep(0.001)
                if delay is None:
                    while b"ready:" not in log.read_bytes():
                        assert p.poll() is None and time.monotonic() < deadline, log.read_text()
                        time.sleep(0.01)
                else:
                    time.sleep(delay)
                p.send_signal(sig)
                if twice:
                    time.sleep(0.05)
                    p.send_signal(signal.SIGTERM)
                rc = p.wait(60.0)
            finally:
                if p.poll() is None:
                    p.kill()
                    p.wait()
        out = log.read_text()
        assert rc == 0, (delay, sig, twice, rc, out[-2000:])
        assert "Traceback" not in out and "KeyboardInterrupt" not in out, (delay, sig, out[-2000:])
