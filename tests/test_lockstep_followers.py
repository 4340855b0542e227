"""The followers' fast paths (shimmy_ros/nodes/lockstep.py follower half, steer_by_wire,
shimmy_estimator, the recorder's bag writer): they must give exactly what the plain paths give.

- the CDR header reader against rclpy's serializer;
- steer_by_wire and the estimator fed serialized states (what their subscriptions now take) publish
  the same commands / estimates and the same acks as when fed message objects;
- FollowerLoop hands every message to the subscription's callback, in order, and still runs the
  node's timers;
- the bag writer's fast append writes the same bytes as mcap's own ``add_message``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shimmy_ros.nodes.lockstep import cdr_header


def _stamped(cls: Any, t: float, frame: str = "") -> Any:
    from shimmy_ros.nodes.convert import seconds_to_stamp

    m = cls()
    seconds_to_stamp(t, m.header.stamp)
    m.header.frame_id = frame
    return m


@pytest.mark.parametrize("frame", ["", "a", "abc", "base_link", "world", "x" * 9, "frame/with/slashes_"])
def test_cdr_header_reads_what_rclpy_serializes(frame: str) -> None:
    import struct

    from rclpy.serialization import serialize_message
    from shimmy_msgs.msg import BodyState, WheelStates

    b = _stamped(BodyState, 1234.567890123, frame)
    b.v_x, b.v_y, b.yaw_rate, b.x, b.y, b.heading = 20.0, -0.5, 0.1, 3.0, -4.0, 1.5
    head = cdr_header(serialize_message(b))
    assert head is not None
    sec, nsec, off = head
    assert (sec, nsec) == (b.header.stamp.sec, b.header.stamp.nanosec)
    assert struct.unpack_from("<6d", serialize_message(b), off) == (20.0, -0.5, 0.1, 3.0, -4.0, 1.5)

    w = _stamped(WheelStates, 7.005, frame)
    w.steer_angle = np.array([0.1, -0.2, 0.3, -0.4])
    data = serialize_message(w)
    head = cdr_header(data)
    assert head is not None
    assert struct.unpack_from("<4d", data, head[2]) == (0.1, -0.2, 0.3, -0.4)


def test_cdr_header_refuses_what_it_cannot_read() -> None:
    from rclpy.serialization import serialize_message
    from shimmy_msgs.msg import BodyState

    data = serialize_message(_stamped(BodyState, 1.0, "base_link"))
    assert cdr_header(data[:15]) is None  # truncated
    assert cdr_header(b"\x00\x00" + data[2:]) is None  # big endian: not read here
    assert cdr_header(data[:4] + data[4:12] + b"\xff\xff\x00\x00" + data[16:]) is None  # string past the end


def _capture(node: Any) -> tuple[list[Any], list[tuple[Any, ...]]]:
    """Replace the node's output and ack publishers by lists: (messages sent, acks as
    (stamp s, ns, grant s, ns, commanded))."""
    sent: list[Any] = []
    acks: list[tuple[Any, ...]] = []
    node.pub.publish = sent.append
    node.step_ack.pub.publish = lambda m: acks.append(
        (m.stamp.sec, m.stamp.nanosec, m.grant.sec, m.grant.nanosec, m.commanded))
    return sent, acks


def _typed_and_serialized(make_node: Any, inputs: list[Any], on_typed: str, on_raw: str,
                          summary: Any) -> list[tuple[list[Any], list[tuple[Any, ...]]]]:
    """Feed the same messages to a fresh node twice, typed (``on_typed``) and serialized
    (``on_raw``); per run (summary of each message sent, acks)."""
    from rclpy.serialization import serialize_message

    runs = []
    for raw in (False, True):
        node = make_node()
        sent, acks = _capture(node)
        try:
            for item in inputs:
                if callable(item):  # an action between messages (e.g. a /cmd_vel)
                    item(node)
                elif raw:
                    getattr(node, on_raw)(serialize_message(item))
                else:
                    getattr(node, on_typed)(item)
        finally:
            node.destroy_node()
        runs.append(([summary(m) for m in sent], acks))
    return runs


def test_steer_by_wire_serialized_states_give_the_same_commands_and_acks(ctx: Any) -> None:
    from geometry_msgs.msg import Twist
    from shimmy_msgs.msg import BodyState

    from shimmy_ros.nodes.steer_by_wire import SteerByWire

    def cmd_vel(node: Any) -> None:
        tw = Twist()
        tw.angular.z = 0.1
        node._on_cmd_vel(tw)

    inputs: list[Any] = []
    for k in range(600):  # 3 s at 200 Hz; the simulation restarts at k = 400
        t = (k if k < 400 else k - 400) * 0.005
        if k in (10, 420):
            inputs.append(cmd_vel)
        b = _stamped(BodyState, t, "world")
        b.v_x, b.yaw_rate, b.y, b.heading = 20.0, 0.02 * math.sin(t), 0.01 * t, 0.001 * k
        inputs.append(b)
    runs = _typed_and_serialized(lambda: SteerByWire(context=ctx), inputs, "_on_body", "_on_body_raw",
                                 lambda m: (m.header.stamp.sec, m.header.stamp.nanosec, tuple(m.steer_reference)))
    assert len(runs[0][0]) > 100 and len(runs[0][1]) > 100
    assert runs[1] == runs[0]


def test_estimator_serialized_states_give_the_same_estimates_and_acks(ctx: Any) -> None:
    from shimmy_msgs.msg import WheelStates

    from shimmy_ros.nodes.shimmy_estimator import ShimmyEstimatorNode

    inputs = []
    for k in range(1000):
        t = k * 0.005
        w = _stamped(WheelStates, t, "base_link")
        a = 0.03 * math.exp(-0.2 * t) * math.sin(2 * math.pi * 7.0 * t)
        w.steer_angle = np.array([a, -a, 0.5 * a, 0.0])
        inputs.append(w)
    runs = _typed_and_serialized(lambda: ShimmyEstimatorNode(context=ctx), inputs, "_on_wheels", "_on_wheels_raw",
                                 lambda m: (m.header.stamp.sec, m.header.stamp.nanosec, tuple(m.amplitude),
                                            tuple(m.frequency), tuple(m.trend), tuple(m.alarm_level)))
    assert len(runs[0][0]) == 50 and any(f > 0 for e in runs[0][0] for f in e[3])
    assert runs[1] == runs[0]


def test_follower_loop_takes_every_message_in_order_and_runs_the_timers(ctx: Any) -> None:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile
    from std_msgs.msg import Int32

    from shimmy_ros.nodes.lockstep import Drain, FollowerLoop

    node = Node("follower_loop_test", context=ctx)
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL)
    got: list[int] = []
    infos: list[Any] = []
    ticks: list[int] = []
    drain = Drain(lambda m: got.append(m.data))
    drain.sub = node.create_subscription(Int32, "/loop_test", drain, qos)
    other = node.create_subscription(Int32, "/loop_test", lambda m, i: infos.append(i), qos)  # with info
    node.create_timer(0.02, lambda: ticks.append(1))
    pub = node.create_publisher(Int32, "/loop_test", qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    n = 500

    class Stop:
        deadline = time.monotonic() + 30.0

        def __bool__(self) -> bool:
            return (len(got) >= n and len(infos) >= n and len(ticks) >= 3) or time.monotonic() > self.deadline

    try:
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        for k in range(n):
            pub.publish(Int32(data=k))
        loop = FollowerLoop(node, lambda: [drain.sub, other])
        loop.run(ex, Stop())
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    assert got == list(range(n))
    assert len(infos) == n and all("source_timestamp" in i for i in infos)
    assert len(ticks) >= 3
    assert loop.wakes > 0


def test_bag_writer_fast_append_writes_what_mcap_writes(tmp_path: Path) -> None:
    from shimmy_ros.recording.writer import BagWriter

    files = []
    for fast in (True, False):
        bag = BagWriter(tmp_path, "x", bag_name=f"bag{int(fast)}", chunk_size=4096, max_bag_size=200_000)
        bag.add_topic("/a", "std_msgs/msg/String", schema="string data")
        bag.add_topic("/b", "std_msgs/msg/String", schema="string data")
        if not fast:
            bag._fast = None
        assert (bag._fast is not None) == fast  # the fast path is in use with the installed mcap
        for i in range(3000):  # out-of-order log times, several chunks and files
            if not fast:
                bag._fast = None
            bag.write("/a" if i % 3 else "/b", b"\x00\x01\x00\x00" + bytes(60 + i % 7), 1000 + 10 * i - i % 5, 500 + i)
        bag.close()
        files.append([p.read_bytes() for p in sorted(bag.path.glob("*.mcap"))])
    assert len(files[0]) > 1
    assert files[0] == files[1]


def test_followers_topics_are_namespace_relative(ros_env: dict[str, str]) -> None:
    """``-r __ns:=/car2`` moves steer_by_wire's and the estimator's topics under /car2 (a second
    vehicle); /diagnostics stays global; in the root namespace the names are the documented ones."""
    import rclpy
    from rclpy.context import Context

    from shimmy_ros.nodes.shimmy_estimator import ShimmyEstimatorNode
    from shimmy_ros.nodes.steer_by_wire import SteerByWire

    for ns, prefix in ((None, ""), ("/car2", "/car2")):
        c = Context()
        rclpy.init(context=c, args=[] if ns is None else ["--ros-args", "-r", f"__ns:={ns}"])
        try:
            sbw, est = SteerByWire(context=c), ShimmyEstimatorNode(context=c)
            try:
                assert sbw.sub_body.topic_name == f"{prefix}/chassis/body_state"
                assert sbw.sub_cmd_vel.topic_name == f"{prefix}/cmd_vel"
                assert sbw.sub_estimate.topic_name == f"{prefix}/shimmy/estimate"
                assert sbw.pub.topic_name == f"{prefix}/steering/command"
                assert est.sub_wheels.topic_name == f"{prefix}/chassis/wheel_states"
                assert est.pub.topic_name == f"{prefix}/shimmy/estimate"
                assert sbw.pub_diag.topic_name == est.pub_diag.topic_name == "/diagnostics"
                assert sbw.step_ack.pub.topic_name == f"{prefix}/steer_by_wire/step_ack"
            finally:
                sbw.destroy_node()
                est.destroy_node()
        finally:
            rclpy.try_shutdown(context=c)


def _event(node: str, **values: float) -> Any:
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.parameter import Parameter

    return ParameterEvent(node=node, changed_parameters=[
        ParameterMsg(name=k, value=Parameter(k, value=v).get_parameter_value()) for k, v in values.items()])


def test_steer_by_wire_friction_limit_follows_the_simulations_tyre_mu(ctx: Any) -> None:
    """A tyre.mu change of chassis_sim (its /parameter_events) moves the friction limit; events of
    other nodes and other keys do not; friction.source '' keeps friction.mu."""
    from rclpy.parameter import Parameter

    from shimmy_ros.core.params import default_config
    from shimmy_ros.core.validity import friction_coefficient
    from shimmy_ros.nodes.steer_by_wire import SteerByWire

    node = SteerByWire(context=ctx)
    fixed = SteerByWire([Parameter("friction.source", value="")], context=ctx)
    try:
        mu0 = node.friction_mu()
        assert node.friction_source == "/chassis_sim" and mu0 == node.v["friction.mu"]
        limit0 = node.ctl.params.friction_yaw_rate(20.0)
        node._on_parameter_event(_event("/other_node", **{"tyre.mu": 0.2}))
        node._on_parameter_event(_event("/chassis_sim", **{"simulation.speed": 30.0}))
        assert node.friction_mu() == mu0 and node.friction_updates == 0
        node._on_parameter_event(_event("/chassis_sim", **{"tyre.mu": 0.25}))
        expected = friction_coefficient(default_config().replace(**{"tyre.mu": 0.25}))
        assert node.friction_mu() == expected and node.friction_updates == 1
        assert node.ctl.params.friction_mu == expected
        assert node.ctl.params.friction_yaw_rate(20.0) == pytest.approx(limit0 * expected / mu0, rel=1e-12)
        # another law parameter set at runtime keeps the followed mu
        assert node.set_parameters([Parameter("yaw_rate_gain", value=0.5)])[0].successful
        assert node.ctl.params.friction_mu == expected
        assert fixed.friction_source == "" and not hasattr(fixed, "sub_parameter_events")
    finally:
        node.destroy_node()
        fixed.destroy_node()


def test_steer_by_wire_follows_a_tyre_mu_set_on_a_running_chassis_sim(ctx: Any) -> None:
    """Through DDS: set tyre.mu on an in-process chassis_sim; steer_by_wire's limit follows."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from shimmy_ros.core.params import default_config
    from shimmy_ros.core.validity import friction_coefficient
    from shimmy_ros.nodes.chassis_sim import ChassisSim
    from shimmy_ros.nodes.steer_by_wire import SteerByWire

    sbw = SteerByWire(context=ctx)
    sim = ChassisSim(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(sbw)
    ex.add_node(sim)
    expected = friction_coefficient(default_config().replace(**{"tyre.mu": 0.3}))
    try:
        deadline = time.monotonic() + 10.0
        while sbw.sub_parameter_events.get_publisher_count() < 2 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert sim.set_parameters([Parameter("tyre.mu", value=0.3)])[0].successful
        deadline = time.monotonic() + 10.0
        while sbw.friction_mu() != expected and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown(timeout_sec=1.0)
        sim.destroy_node()
        sbw.destroy_node()
    assert sbw.friction_mu() == expected
