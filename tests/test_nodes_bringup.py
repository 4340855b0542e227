"""Real-time pacing of chassis_sim, and the bringup command (start, prefixed output, ordered stop)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")

from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from shimmy_msgs.msg import WheelStates  # noqa: E402

from shimmy_ros.nodes.convert import stamp_to_seconds  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
ROOT = Path(__file__).resolve().parents[1]
ROS_PYTHON = str(ROOT / "scripts" / "ros-python")


def test_executables_help() -> None:
    for mod in ("shimmy_ros.nodes.chassis_sim", "shimmy_ros.nodes.shimmy_estimator",
                "shimmy_ros.nodes.steer_by_wire", "shimmy_ros.bringup"):
        r = subprocess.run([ROS_PYTHON, "-m", mod, "--help"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "usage:" in r.stdout
    r = subprocess.run([ROS_PYTHON, "-m", "shimmy_ros.nodes.chassis_sim", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert "/chassis/wheel_states" in r.stdout and "simulation.speed" in r.stdout and "~/kick" in r.stdout


def test_realtime_mode_paces_to_the_wall_clock(ros_env: dict[str, str],
                                               start_ros_python: Callable[..., object]) -> None:
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("rt_probe", context=ctx)
    got: list[tuple[float, float]] = []
    node.create_subscription(WheelStates, "/chassis/wheel_states",
                             lambda m: got.append((time.monotonic(), stamp_to_seconds(m.header.stamp))),
                             # keep-all like the publisher: a probe starved by a loaded machine loses nothing
                             QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        sim = start_ros_python(["-m", "shimmy_ros.nodes.chassis_sim", "--duration", "3", "--ros-args",
                                "-p", "wait_for_subscribers:=1"], name="chassis_sim")
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and sim.poll() is None:  # type: ignore[attr-defined]
            ex.spin_once(timeout_sec=0.05)
        assert sim.wait(10.0) == 0, sim.output()  # type: ignore[attr-defined]
        quiet = time.monotonic()
        while len(got) < 601 and time.monotonic() - quiet < 3.0:  # what is still in flight
            n = len(got)
            ex.spin_once(timeout_sec=0.05)
            if len(got) != n:
                quiet = time.monotonic()
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    a = np.array(got)
    assert len(a) == pytest.approx(601, abs=3)  # 3 s at 200 Hz, t = 0 included
    stamps = a[:, 1] - a[0, 1]
    assert stamps[-1] == pytest.approx(3.0)
    assert np.all(np.diff(stamps) == pytest.approx(0.005))
    # paced, judged from what arrived and what the node reports of its own deadlines, not from this
    # process's arrival times (late by varying amounts on a loaded machine; the jitter is measured by
    # benchmarks/bench_nodes.py): never ahead of the wall clock ...
    m = re.search(r"real-time factor ([0-9.]+)\), (\d+) overruns", sim.output())  # type: ignore[attr-defined]
    assert m, sim.output()  # type: ignore[attr-defined]
    rtf, overruns = float(m.group(1)), int(m.group(2))
    assert rtf <= 1.01
    # ... and when it fell behind (a loaded machine), it said so
    assert rtf >= 0.97 or overruns > 0, sim.output()  # type: ignore[attr-defined]


def test_bringup_fast_duration_then_ordered_stop(ros_env: dict[str, str],
                                                 start_ros_python: Callable[..., object]) -> None:
    p = start_ros_python(["-m", "shimmy_ros.bringup", "--fast", "--max-rtf", "5", "--duration", "5",
                          "--start-delay", "0.5"], name="bringup", stop_timeout=30.0)
    assert p.wait(90.0) == 0, p.output()  # type: ignore[attr-defined]
    out = p.output()  # type: ignore[attr-defined]
    for name in ("chassis_sim", "shimmy_estimator", "steer_by_wire"):
        assert f"[{name:<16}] [INFO]" in out, name  # prefixed output of each node
        assert f"{name} exited with status 0" in out
    assert "duration reached: t = 5.0000 s" in out and "chassis_sim finished" in out
    assert out.index("stopping steer_by_wire") < out.index("stopping shimmy_estimator")
    assert "subscribers: /shimmy_estimator, /steer_by_wire" in out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_bringup_stops_everything_on_a_signal(ros_env: dict[str, str], start_ros_python: Callable[..., object],
                                              sig: int) -> None:
    p = start_ros_python(["-m", "shimmy_ros.bringup", "--speed", "15", "--start-delay", "0.5"], name="bringup",
                         stop_timeout=30.0)
    assert p.wait_for_output("[chassis_sim     ] [INFO]", 60.0), p.output()  # type: ignore[attr-defined]
    time.sleep(1.0)
    p.proc.send_signal(sig)  # type: ignore[attr-defined]
    assert p.wait(30.0) == 0, p.output()  # type: ignore[attr-defined]
    out = p.output()  # type: ignore[attr-defined]
    assert f"{signal.Signals(sig).name} received: stopping the suite" in out
    for name in ("chassis_sim", "shimmy_estimator", "steer_by_wire"):
        assert f"{name} exited with status 0" in out
    assert out.index("stopping chassis_sim") < out.index("stopping steer_by_wire")
    assert "u = 15 m/s" in out and "Traceback" not in out


def test_bringup_reports_a_node_that_fails(ros_env: dict[str, str], start_ros_python: Callable[..., object]) -> None:
    p = start_ros_python(["-m", "shimmy_ros.bringup", "--speed", "-5", "--start-delay", "0.2",
                          "--no-estimator", "--no-steer-by-wire"], name="bringup")
    assert p.wait(60.0) == 2, p.output()  # type: ignore[attr-defined]
    out = p.output()  # type: ignore[attr-defined]
    assert "simulation.speed = -5.0 is out of range" in out and "ended unexpectedly (exited with status 2)" in out



def test_bringup_with_a_follower_killed_by_sigkill(ros_env: dict[str, str],
                                                   start_ros_python: Callable[..., object]) -> None:
    """A follower killed with SIGKILL: bringup stops the others in order and exits 1 (README's table)."""
    p = start_ros_python(["-m", "shimmy_ros.bringup", "--start-delay", "0.5", "--stop-timeout", "20"],
                         name="bringup", stop_timeout=60.0)
    assert p.wait_for_output("[chassis_sim     ] [INFO]", 60.0), p.output()  # type: ignore[attr-defined]
    m = re.search(r"started shimmy_estimator \(pid (\d+)\)", p.output())  # type: ignore[attr-defined]
    assert m, p.output()  # type: ignore[attr-defined]
    os.kill(int(m.group(1)), signal.SIGKILL)
    assert p.wait(90.0) == 1, p.output()  # type: ignore[attr-defined]
    out = p.output()  # type: ignore[attr-defined]
    assert "shimmy_estimator ended unexpectedly (killed by SIGKILL): stopping the suite" in out
    assert out.index("stopping chassis_sim") < out.index("stopping steer_by_wire")
    for name in ("chassis_sim", "steer_by_wire"):
        assert f"{name} exited with status 0" in out, name  # stopped cleanly by SIGINT, not forced
    assert "shimmy_estimator killed by SIGKILL" in out and "exit status 1" in out
    assert "Traceback" not in out

if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
