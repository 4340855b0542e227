"""The interface package shimmy_msgs: generated types, CDR round trips, two-process pub/sub.

Needs `bash scripts/build_msgs.sh` and `source scripts/env.sh` before pytest.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
import rclpy.serialization
import shimmy_msgs.msg
import shimmy_msgs.srv
from builtin_interfaces.msg import Time
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosproc import ROOT, ROS_PYTHON, RosProcess
from std_msgs.msg import Header

MSG_DIR = ROOT / "msg_defs" / "msg"
SRV_DIR = ROOT / "msg_defs" / "srv"
MSG_NAMES = sorted(p.stem for p in MSG_DIR.glob("*.msg"))
SRV_NAMES = sorted(p.stem for p in SRV_DIR.glob("*.srv"))

pytestmark = pytest.mark.ros


# --- the .msg sources, parsed just enough to compare with the generated types -------------------

_CONSTANT = re.compile(r"^(\S+)\s+([A-Z][A-Z0-9_]*)\s*=\s*(\S+)$")
_FIELD = re.compile(r"^(\S+)\s+([a-z][a-z0-9_]*)(\s+\S.*)?$")


def parse_section(lines: list[str]) -> tuple[list[str], dict[str, str]]:
    """(field names in order, {constant name: literal}) of one message section."""
    fields: list[str] = []
    constants: dict[str, str] = {}
    for raw in lines:
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if m := _CONSTANT.match(line):
            constants[m.group(2)] = m.group(3)
        elif m := _FIELD.match(line):
            fields.append(m.group(2))
        else:
            raise AssertionError(f"cannot parse interface line {raw!r}")
    return fields, constants


def interface_sections(path: Path) -> list[tuple[list[str], dict[str, str]]]:
    text = path.read_text()
    if path.suffix == ".srv":
        request, response = text.split("\n---\n")
        return [parse_section(request.splitlines()), parse_section(response.splitlines())]
    return [parse_section(text.splitlines())]


def message_classes() -> list[tuple[str, Any]]:
    classes: list[tuple[str, Any]] = [(name, getattr(shimmy_msgs.msg, name)) for name in MSG_NAMES]
    for name in SRV_NAMES:
        srv = getattr(shimmy_msgs.srv, name)
        classes += [(f"{name}.Request", srv.Request), (f"{name}.Response", srv.Response)]
    return classes


# --- non-default values, distinct per field, for every field type in the package ----------------


def sample_value(field_type: str, k: int) -> Any:
    """A non-default value for a field of `field_type`; `k` makes fields of one type differ."""
    if field_type == "std_msgs/Header":
        return Header(stamp=Time(sec=1_700_000_000 + k, nanosec=123_456_789), frame_id=f"frame_{k}")
    if field_type == "builtin_interfaces/Time":
        return Time(sec=1_600_000_000 + k, nanosec=987_654_321 - k)
    if field_type == "double[4]":
        return np.array([0.5, -1.25, 3.0e-3, 42.0]) + k
    if field_type == "int8[4]":
        return np.array([-1, 1, 0, -1], dtype=np.int8)
    if field_type == "uint8[4]":
        return np.array([2, 1, 0, 2], dtype=np.uint8)
    if field_type == "boolean[4]":
        return [True, False, True, True]
    if field_type == "double":
        return 0.75 + k
    if field_type == "uint8":
        return 3
    if field_type == "boolean":
        return True
    if field_type == "string":
        return f"text {k} äö"
    raise AssertionError(f"test_msgs has no sample value for field type {field_type!r}: add one")


def filled(cls: Any) -> Any:
    msg = cls()
    for k, (name, field_type) in enumerate(cls.get_fields_and_field_types().items()):
        setattr(msg, name, sample_value(field_type, k))
    return msg


def assert_field_equal(name: str, got: Any, want: Any) -> None:
    if isinstance(want, Time):
        assert isinstance(got, Time), name
        assert (got.sec, got.nanosec) == (want.sec, want.nanosec), name
    elif isinstance(want, Header):
        assert isinstance(got, Header), name
        assert (got.stamp.sec, got.stamp.nanosec, got.frame_id) == (
            want.stamp.sec,
            want.stamp.nanosec,
            want.frame_id,
        ), name
    elif isinstance(want, np.ndarray):
        assert isinstance(got, np.ndarray), name
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)
    else:
        assert type(got) is type(want), name
        assert got == want, name


# --- tests ---------------------------------------------------------------------------------------


def test_every_interface_is_generated() -> None:
    assert MSG_NAMES == ["BodyState", "NesStates", "ShimmyEstimate", "SteeringCommand", "StepAck", "WheelStates"]
    assert SRV_NAMES == ["Kick"]
    for name, cls in message_classes():
        assert cls.__name__ == name.replace(".", "_"), name
        # the C type support is loaded (rclpy needs it to publish/serialize)
        type(cls).__import_type_support__()
        assert type(cls)._TYPE_SUPPORT is not None, name


@pytest.mark.parametrize("name", MSG_NAMES + SRV_NAMES)
def test_generated_fields_and_constants_match_the_sources(name: str) -> None:
    """The built package is in sync with msg_defs/ (a stale install/ fails here)."""
    if name in SRV_NAMES:
        srv = getattr(shimmy_msgs.srv, name)
        classes = [srv.Request, srv.Response]
        sections = interface_sections(SRV_DIR / f"{name}.srv")
    else:
        classes = [getattr(shimmy_msgs.msg, name)]
        sections = interface_sections(MSG_DIR / f"{name}.msg")
    for cls, (fields, constants) in zip(classes, sections, strict=True):
        assert list(cls.get_fields_and_field_types()) == fields
        for constant, literal in constants.items():
            assert getattr(cls, constant) == int(literal), f"{cls.__name__}.{constant}"


def test_documented_constants() -> None:
    est = shimmy_msgs.msg.ShimmyEstimate
    assert (est.TREND_DECAYING, est.TREND_STEADY, est.TREND_GROWING) == (-1, 0, 1)
    assert (est.ALARM_OK, est.ALARM_WARN, est.ALARM_SHIMMY) == (0, 1, 2)
    req = shimmy_msgs.srv.Kick.Request
    assert (req.WHEEL_FL, req.WHEEL_FR, req.WHEEL_RL, req.WHEEL_RR) == (0, 1, 2, 3)


def test_wheel_arrays_have_exactly_four_entries() -> None:
    """Fixed-size wheel arrays. Note: rclpy checks assignments only with check_fields=True or
    ROS_PYTHON_CHECK_FIELDS=1; unchecked, a 3-element array is accepted and serialized with a
    4th value read past its end, a 5-element one silently truncated."""
    msg = shimmy_msgs.msg.WheelStates(check_fields=True)
    assert msg.steer_angle.shape == (4,)
    with pytest.raises(AssertionError):
        msg.steer_angle = [0.0, 0.0, 0.0]
    with pytest.raises(AssertionError):
        msg.steer_angle = np.zeros(5)
    msg.steer_angle = [0.1, 0.2, 0.3, 0.4]


@pytest.mark.parametrize("name", [name for name, _ in message_classes()])
def test_serialization_round_trip(name: str) -> None:
    cls: Any = dict(message_classes())[name]
    msg = filled(cls)
    default = cls()
    data = rclpy.serialization.serialize_message(msg)
    assert isinstance(data, bytes) and data
    back: Any = rclpy.serialization.deserialize_message(data, cls)
    assert isinstance(back, cls)
    for field in cls.get_fields_and_field_types():
        want = getattr(msg, field)
        assert_field_equal(field, getattr(back, field), want)
        # the sample really differs from the default, so a dropped field would be noticed
        with pytest.raises(AssertionError):
            assert_field_equal(field, getattr(default, field), want)
    assert back == msg
    # (no byte comparison of a second serialization: CDR alignment padding is not zeroed)


def test_fresh_process_imports_shimmy_msgs_through_ros_python(tmp_path: Path) -> None:
    """scripts/ros-python alone (no env.sh in the caller) gives a working shimmy_msgs + rclpy."""
    env = {"HOME": os.environ.get("HOME", str(tmp_path)), "PATH": "/usr/bin:/bin"}
    code = "import rclpy.serialization as s, shimmy_msgs.msg as m;print(len(s.serialize_message(m.WheelStates())))"
    out = subprocess.run(
        [str(ROS_PYTHON), "-c", code], env=env, capture_output=True, text=True, timeout=60, check=False
    )
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) > 4 * 5 * 8


@pytest.mark.parametrize("ignored, expected",
                         [(("SIGINT",), -signal.SIGTERM), (("SIGINT", "SIGTERM"), -signal.SIGKILL)])
def test_ros_process_stop_escalates(start_ros_python: Callable[..., RosProcess], ignored: tuple[str, ...],
                                    expected: int) -> None:
    """The supervisor's escalation: SIGINT, then SIGTERM, then SIGKILL."""
    code = ("import signal, time\n" + "".join(f"signal.signal(signal.{s}, signal.SIG_IGN)\n" for s in ignored)
            + "print('ready', flush=True)\ntime.sleep(60)")
    proc = start_ros_python(["-c", code], name="stubborn")
    assert proc.wait_for_output("ready", timeout=30), proc.output()
    rc = proc.stop(timeout=1.0)
    assert proc.killed
    assert rc == expected
    assert proc.signals_sent == ["SIGINT", "SIGTERM", "SIGKILL"][: len(ignored) + 1]


PUBLISHER = r"""
import sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from shimmy_msgs.msg import WheelStates

count, rate = int(sys.argv[1]), float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("wheel_states_publisher")
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(WheelStates, "wheel_states", qos)
try:
    deadline = time.monotonic() + 30.0
    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            print("no subscriber", flush=True)
            sys.exit(3)
        time.sleep(0.01)
    print("matched", flush=True)
    t0 = time.monotonic()
    for i in range(count):
        msg = WheelStates()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 10_000_000, 1_000_000_000)
        msg.header.frame_id = "base_link"
        msg.steer_angle = [1e-3 * i, -1e-3 * i, 0.5, -0.5]
        msg.lateral_force = [float(i), 2.0 * i, 3.0 * i, 4.0 * i]
        pub.publish(msg)
        time.sleep(max(0.0, t0 + (i + 1) / rate - time.monotonic()))
    print(f"sent {count}", flush=True)
    rclpy.spin(node)  # until SIGINT
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
"""


def test_wheel_states_between_two_processes(start_ros_python: Callable[..., RosProcess], ros_domain_id: int) -> None:
    count, rate = 300, 100.0
    received: list[shimmy_msgs.msg.WheelStates] = []
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        node = rclpy.create_node("wheel_states_listener", context=context)
        executor = SingleThreadedExecutor(context=context)
        try:
            executor.add_node(node)
            node.create_subscription(shimmy_msgs.msg.WheelStates, "wheel_states", received.append, qos)
            publisher = start_ros_python(["-c", PUBLISHER, str(count), str(rate)], name="publisher")

            # discovery: the publisher process shows up in this node's graph
            deadline = time.monotonic() + 30.0
            while node.count_publishers("/wheel_states") == 0:
                assert publisher.poll() is None, publisher.output()
                assert time.monotonic() < deadline, "publisher not discovered\n" + publisher.output()
                executor.spin_once(timeout_sec=0.05)

            deadline = time.monotonic() + count / rate + 30.0
            sent_at, n_seen = None, -1
            while len(received) < count and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
                if len(received) != n_seen:  # progress: restart the quiet period
                    n_seen, sent_at = len(received), None
                if sent_at is None and f"sent {count}" in publisher.output():
                    sent_at = time.monotonic()
                if sent_at is not None and time.monotonic() - sent_at > 3.0:
                    break  # all sent and nothing new for 3 s: whatever was going to arrive has arrived
                assert publisher.poll() is None, publisher.output()
            publisher.wait_for_output(f"sent {count}", timeout=10.0)
            rc = publisher.stop()
        finally:
            executor.shutdown()
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)

    log = publisher.output()
    assert "matched" in log and f"sent {count}" in log, log
    assert rc == 0 and not publisher.killed, f"publisher did not stop cleanly on SIGINT (rc={rc})\n{log}"
    assert len(received) >= 0.9 * count, f"received {len(received)} of {count}"
    indices = [int(round(m.lateral_force[0])) for m in received]
    assert indices == sorted(set(indices)), "duplicated or reordered messages"
    for i, msg in zip(indices, received, strict=True):
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(i * 10_000_000, 1_000_000_000)
        assert msg.header.frame_id == "base_link"
        np.testing.assert_array_equal(msg.steer_angle, [1e-3 * i, -1e-3 * i, 0.5, -0.5])
        np.testing.assert_array_equal(msg.lateral_force, [float(i), 2.0 * i, 3.0 * i, 4.0 * i])
        np.testing.assert_array_equal(msg.steer_rate, np.zeros(4))
