"""The recorder node in-process (private rclpy Context): what it reports, and sim time.

Mixed QoS offers, a publisher the subscription cannot match and a type without a ``.msg``
definition are reported (log + the ``recorder`` diagnostic status) instead of being ignored;
with ``use_sim_time`` the log time is the ``/clock`` time.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from shimmy_ros.nodes.recorder import Recorder
from shimmy_ros.recording.reader import Recording

pytestmark = pytest.mark.ros


@pytest.fixture
def ctx(ros_env: dict[str, str]) -> Iterator[Context]:
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def spin_until(executor: SingleThreadedExecutor, cond: Callable[[], bool], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        if cond():
            return True
    return False


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_reports_mixed_incompatible_and_missing_definitions(
    ctx: Context, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Definitions only for std_msgs/String (and its nothing): PoseStamped's is "missing".
    prefix = tmp_path / "prefix"
    (prefix / "share" / "std_msgs" / "msg").mkdir(parents=True)
    import shimmy_ros.recording.msgdefs as msgdefs

    shutil.copy(msgdefs.find_definition("std_msgs/msg/String"), prefix / "share" / "std_msgs" / "msg")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))

    executor = SingleThreadedExecutor(context=ctx)
    pubs = rclpy.create_node("pubs", context=ctx)
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    pubs.create_publisher(String, "/mixed", reliable)
    pubs.create_publisher(String, "/mixed", best_effort)
    strict = pubs.create_publisher(String, "/strict", reliable)
    pubs.create_publisher(PoseStamped, "/pose", reliable)
    diag: list[DiagnosticArray] = []
    pubs.create_subscription(DiagnosticArray, "/diagnostics", diag.append, 10)
    executor.add_node(pubs)
    rec = Recorder(
        context=ctx,
        parameter_overrides=[
            Parameter("output_dir", value=str(tmp_path / "bags")),
            Parameter("topics", value=["/mixed", "/strict", "/pose"]),
            Parameter("poll_period", value=0.1),
            Parameter("diagnostics_period", value=0.2),
        ],
    )
    executor.add_node(rec)
    try:
        assert spin_until(executor, lambda: {"/mixed", "/strict", "/pose"} <= set(rec._states))
        for _ in range(5):
            strict.publish(String(data="s"))
        assert spin_until(executor, lambda: rec._states["/strict"].written == 5)
        # a best-effort publisher appears on the reliable-only topic
        pubs.create_publisher(String, "/strict", best_effort)
        assert spin_until(executor, lambda: "incompatible" in rec._states["/strict"].problems)
        assert spin_until(executor, lambda: any(values(a.status[0]).get("/strict incompatible") for a in diag))

        status = rec.status()
        v = values(status)
        assert status.name == "recorder" and status.level == DiagnosticStatus.ERROR
        assert "mixed reliability: 1 reliable and 1 other" in v["/mixed mixed"]
        assert "best-effort" in v["/strict incompatible"] and "NOT recorded" in v["/strict incompatible"]
        assert "no message definition for geometry_msgs/msg/PoseStamped" in v["/pose definition"]
        assert str(prefix / "share" / "geometry_msgs" / "msg" / "PoseStamped.msg") in v["/pose definition"]
        assert v["/strict received"] == "5" and v["/strict written"] == "5"
        assert "/pose received" not in v  # not subscribed
        assert rec._states["/mixed"].qos is not None
        assert rec._states["/mixed"].qos.reliability == ReliabilityPolicy.BEST_EFFORT
        last = diag[-1].status[0]
        assert last.name == "recorder" and last.level == DiagnosticStatus.ERROR
    finally:
        summary = rec.close()
        executor.shutdown()
        rec.destroy_node()
        pubs.destroy_node()
    assert "wrote 5 messages on 2 topics" in summary
    r = Recording(rec.writer.path)
    assert r.topics() == ["/mixed", "/strict"] and r.message_count("/strict") == 5


def test_sim_time_is_the_log_time(ctx: Context, tmp_path: Path) -> None:
    executor = SingleThreadedExecutor(context=ctx)
    pubs = rclpy.create_node("sim", context=ctx)
    clock_pub = pubs.create_publisher(Clock, "/clock", 10)
    data_pub = pubs.create_publisher(String, "/data", 10)
    executor.add_node(pubs)
    rec = Recorder(
        context=ctx,
        parameter_overrides=[
            Parameter("output_dir", value=str(tmp_path / "bags")),
            Parameter("topics", value=["/data"]),
            Parameter("use_sim_time", value=True),
            Parameter("poll_period", value=0.1),
        ],
    )
    executor.add_node(rec)
    sim_t = 1_000_000_000_000  # 1000 s of simulation time

    def tick() -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(sim_t, 1_000_000_000)
        clock_pub.publish(msg)

    try:
        tick()
        assert spin_until(executor, lambda: "/data" in rec._subs and rec.get_clock().now().nanoseconds == sim_t)
        assert spin_until(executor, lambda: data_pub.get_subscription_count() > 0)
        sent: list[int] = []
        for i in range(5):
            sim_t += 10_000_000
            tick()
            assert spin_until(executor, lambda t=sim_t: rec.get_clock().now().nanoseconds == t)
            data_pub.publish(String(data=str(i)))
            sent.append(sim_t)
            assert spin_until(executor, lambda n=i + 1: rec._states["/data"].written == n)
    finally:
        rec.close()
        executor.shutdown()
        rec.destroy_node()
        pubs.destroy_node()
    a: dict[str, Any] = Recording(rec.writer.path).arrays("/data")
    assert a["log_time_ns"].tolist() == sent
    assert a["data"].tolist() == [str(i) for i in range(5)]
    assert (a["publish_time_ns"] > 1_500_000_000 * 10**9).all()  # source timestamp: wall clock
