"""Bursts and malformed messages on /steering/command, and a second simulation on the same domain.

* A burst of 10,000 commands at 5 kHz (a keep-last-10 reliable publisher, like a careless
  controller), every 20th one a truncated CDR payload and every 50th a NaN: chassis_sim's
  ``steering command`` status on /diagnostics accounts for every one — ``taken`` + the publisher
  sequence gaps (``lost_sequence_gaps``) = sent, ``malformed`` = the truncated ones, and the
  command gate saw the rest. The node keeps running (what is compared is what arrived).
* A second chassis_sim on the domain refuses to start (exit 2, one line naming the topics and
  the other publisher); one in its own namespace with ``allow_other_publishers:=true`` runs,
  publishes /car2/chassis/wheel_states, and the shared /clock is reported as ERROR
  (``chassis_sim: graph``, on its own /car2/diagnostics and on the first one's /diagnostics).

The second and the namespaced simulations start right after the first is up, so their start-ups
overlap the burst; every wait ends on what arrived (matches, diagnostics, exit), not on a sleep.
``SHIMMY_FUZZ_LONG=1`` sends 50,000 commands.
"""

from __future__ import annotations

import math
import os
import re
import signal
import time
from collections.abc import Callable
from typing import Any

import pytest

rclpy = pytest.importorskip("rclpy")
msgs = pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.fuzz]

LONG = os.environ.get("SHIMMY_FUZZ_LONG", "") not in ("", "0")
N_SENT = 50_000 if LONG else 10_000
RATE = 5000.0


def _spin_until(ex: SingleThreadedExecutor, cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
        if cond():
            return True
    return False


def _status(arrays: list[DiagnosticArray], name: str) -> list[tuple[int, str, dict[str, str]]]:
    return [(s.level if isinstance(s.level, int) else s.level[0], s.message, {kv.key: kv.value for kv in s.values})
            for a in arrays for s in a.status if s.name == name]


def test_burst_losses_and_malformed_payloads_are_counted_and_a_second_sim_refused(
        start_ros_python: Any, ros_env: dict[str, str]) -> None:
    sim = start_ros_python(["-m", "shimmy_ros.nodes.chassis_sim", "--ros-args", "-p", "diagnostics_period:=0.5"],
                           name="chassis_sim", stop_timeout=30.0)
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("burst_test", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    second = car2 = None
    try:
        diag: list[DiagnosticArray] = []  # the first simulation's (the second one refuses before it publishes)
        diag2: list[DiagnosticArray] = []  # the namespaced one's, remapped to /car2/diagnostics
        node.create_subscription(DiagnosticArray, "/diagnostics", diag.append, 100)
        node.create_subscription(DiagnosticArray, "/car2/diagnostics", diag2.append, 100)
        pub = node.create_publisher(msgs.SteeringCommand, "/steering/command",
                                    QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                               reliability=ReliabilityPolicy.RELIABLE))
        assert _spin_until(ex, lambda: pub.get_subscription_count() > 0 and bool(diag), 120), sim.output()

        # the namespaced second vehicle starts now: its start-up overlaps the burst and its accounting
        car2 = start_ros_python(["-m", "shimmy_ros.nodes.chassis_sim", "--ros-args", "-r", "__ns:=/car2",
                                 "-r", "/diagnostics:=/car2/diagnostics", "-p", "allow_other_publishers:=true",
                                 "-p", "diagnostics_period:=0.5"], name="car2", stop_timeout=30.0)

        msg = msgs.SteeringCommand()
        truncated = serialize_message(msg)[:20]
        n_trunc = n_nan = 0
        t0 = time.perf_counter()
        for i in range(N_SENT):
            if i % 20 == 7:
                pub.publish(truncated)
                n_trunc += 1
            else:
                msg.steer_reference = [math.nan if i % 50 == 3 else 1e-3, 0.0, 0.0, 0.0]
                n_nan += i % 50 == 3
                pub.publish(msg)
            ahead = (i + 1) / RATE - (time.perf_counter() - t0)
            if ahead > 0:
                time.sleep(ahead)
        rate = N_SENT / (time.perf_counter() - t0)
        n_diag = len(diag)

        def accounted() -> bool:
            st = _status(diag, "chassis_sim: steering command")
            if not st:
                return False
            v = st[-1][2]
            return int(v.get("taken", -1)) + int(v.get("lost_sequence_gaps", 0)) == N_SENT

        assert _spin_until(ex, accounted, 120), (_status(diag, "chassis_sim: steering command")[-1:], sim.output())
        level, text, v = _status(diag, "chassis_sim: steering command")[-1]
        taken, gaps = int(v["taken"]), int(v["lost_sequence_gaps"])
        assert v["sequence_numbers"] == "yes" and v["queue_depth"] == "100" and v["publishers_seen"] == "1"
        assert int(v["lost_before_node"]) >= gaps
        # what reached the node: each truncated payload counted as malformed, the rest went to the gate
        assert 0 < int(v["malformed"]) <= n_trunc and int(v["received"]) == taken - int(v["malformed"])
        assert int(v["refused_nonfinite"]) <= n_nan
        # a period with losses is a WARN naming the queue depth
        assert any("lost or malformed before the node" in t for lv, t, _ in
                   _status(diag, "chassis_sim: steering command")), [t for _, t, _ in
                                                                      _status(diag, "chassis_sim: steering command")]
        assert sim.poll() is None, sim.output()

        # a second simulation on the domain: refused, one line. It starts after the burst: its
        # start-up check reads the graph as discovered by then, and discovery under a 5 kHz burst on
        # two busy cores can take longer than its start-up (then it only logs the duplicate later)
        second = start_ros_python(["-m", "shimmy_ros.nodes.chassis_sim"], name="second", stop_timeout=30.0)
        rc = second.wait(180)
        lines = [ln for ln in second.output().splitlines() if "error" in ln]
        assert rc == 2, second.output()
        # which shared topic it names first depends on discovery order (car2 shares /clock); it must
        # name the first simulation (/chassis_sim, not only /car2/chassis_sim) as a publisher
        assert len(lines) == 1 and re.search(r"another publisher of (/chassis/\w+|/clock)[ ,]", lines[0]), lines
        assert re.search(r"(?<![\w])/chassis_sim\b", lines[0]), lines
        assert "Traceback" not in second.output()

        # a deliberate second vehicle in its own namespace: runs, its topics are its own, and the
        # shared /clock is an ERROR on both vehicles' diagnostics

        def clock_error(arrays: list[DiagnosticArray]) -> bool:
            return any(lv == 2 and "/clock" in t for lv, t, _ in _status(arrays, "chassis_sim: graph"))

        def car2_up() -> bool:
            names = dict(node.get_topic_names_and_types())
            return "/car2/chassis/wheel_states" in names and clock_error(diag2) and clock_error(diag[n_diag:])

        assert _spin_until(ex, car2_up, 180), (car2.output(), _status(diag2, "chassis_sim: graph")[-2:],
                                              _status(diag[n_diag:], "chassis_sim: graph")[-2:])
        infos = node.get_publishers_info_by_topic("/chassis/wheel_states")
        assert len(infos) == 1, infos  # the namespaced vehicle does not publish on the first one's topics
        assert not _status(diag2, "chassis_sim: steering command")[-1][2]["taken"].strip("0"), "car2 took commands"
        print(f"\ncommand fuzz: sent {N_SENT} at {rate:.0f}/s ({n_trunc} truncated, {n_nan} NaN): taken {taken} + "
              f"sequence gaps {gaps} = {taken + gaps} (exact), lost events {v['lost_middleware_events']}, malformed "
              f"{v['malformed']}, to the gate {v['received']}, refused non-finite {v['refused_nonfinite']}; "
              f"second chassis_sim refused (exit {rc}); /car2 runs, shared /clock an ERROR")
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for proc in (car2, sim):  # both stop at once (each flushes to its readers)
            if proc is not None:
                proc.send_signal(signal.SIGINT)
    assert car2 is not None and car2.stop() == 0, car2.output()
    assert sim.stop() == 0, sim.output()
