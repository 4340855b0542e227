"""The simulation's hand-written CDR equals what rclpy serializes, field by field."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from shimmy_msgs.msg import BodyState, NesStates, WheelStates
from tf2_msgs.msg import TFMessage

from shimmy_ros.nodes import convert


@pytest.mark.parametrize(("world", "body", "status"), [("odom", "base_link", 0), ("", "x", 2), ("world_frame_7", "", 3),
                                                      ("w", "base_link2", 1), ("ab", "abc", 0)])
def test_state_encoder_matches_rclpy(world: str, body: str, status: int) -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=25)
    x[4] = 15.6  # heading beyond pi: wrapped in the message, kept in heading_unwrapped
    fy, fnes, dref = rng.normal(size=4), rng.normal(size=4), rng.normal(size=4)
    enabled = (True, False, True, True)
    t, u, l = 12.345678901, 21.5, 0.3
    enc = convert.StateEncoder(world, body).encode(t, x, fy, dref, l, fnes, enabled, u, status)
    stamp = convert.seconds_to_stamp(t)

    msgs = {
        "wheels": convert.fill_wheel_states(WheelStates(), stamp, x, fy, dref),
        "nes": convert.fill_nes_states(NesStates(), stamp, x, l, fnes, enabled),
        "body": convert.fill_body_state(BodyState(), stamp, x, u, status),
        "pose": convert.fill_pose(PoseStamped(), stamp, x),
        "twist": convert.fill_twist(TwistStamped(), stamp, x, u),
        "clock": convert.clock_msg(t),
        "tf": convert.fill_tf(TFMessage(), stamp, x, world, body),
    }
    for k in ("wheels", "nes", "twist"):
        msgs[k].header.frame_id = body
    for k in ("body", "pose"):
        msgs[k].header.frame_id = world
    types = {"wheels": WheelStates, "nes": NesStates, "body": BodyState, "pose": PoseStamped,
             "twist": TwistStamped, "clock": Clock, "tf": TFMessage}
    for k, m in msgs.items():
        ours = deserialize_message(enc[k], types[k])
        assert ours == m, k
        assert len(enc[k]) == len(serialize_message(m)), k


def test_heading_is_wrapped() -> None:
    x = np.zeros(25)
    for psi in (0.0, 3.0, np.pi, -np.pi, 15.6, -15.6, 2 * np.pi, 1e3):
        x[4] = psi
        b = convert.body_state_from_msg(deserialize_message(
            convert.StateEncoder("world", "base_link").encode(0.0, x, np.zeros(4), np.zeros(4), 0.3, np.zeros(4),
                                                               (True,) * 4, 20.0)["body"], BodyState))
        assert -np.pi < b.heading <= np.pi
        assert b.heading_unwrapped == psi
        assert np.isclose(np.cos(b.heading), np.cos(psi)) and np.isclose(np.sin(b.heading), np.sin(psi))


def test_help_texts_state_the_qos_the_nodes_use() -> None:
    """The QoS words in --help come from the profile objects: keep-all state topics say so."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from shimmy_ros.nodes import chassis_sim, shimmy_estimator, steer_by_wire
    from shimmy_ros.nodes.qos import qos_text

    assert qos_text(chassis_sim.STATE_QOS) == "reliable, keep-all, volatile"
    assert qos_text(QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT)) == \
        "best-effort, keep-last 7, volatile"
    assert chassis_sim.STATE_QOS.history == HistoryPolicy.KEEP_ALL
    text = chassis_sim.topics_text()
    for line in text.splitlines():
        if line.strip().startswith(("/chassis/", "/clock")):
            assert "keep-all" in line and "keep-last" not in line, line
    assert "/tf  (tf2_msgs/msg/TFMessage, reliable, keep-last 100, volatile" in text
    assert "keep-last 1000" in shimmy_estimator.build_parser().format_help()
    assert "keep-last 200" in steer_by_wire.build_parser().format_help()


def test_recorder_finds_the_tf_schema() -> None:
    """/tf can be recorded to MCAP: the definition of tf2_msgs/TFMessage (system or vendored) and
    its dependencies are found on AMENT_PREFIX_PATH."""
    from shimmy_ros.recording.msgdefs import build_schema

    schema = build_schema("tf2_msgs/msg/TFMessage")
    assert schema.startswith("geometry_msgs/TransformStamped[] transforms")
    assert "MSG: geometry_msgs/TransformStamped" in schema and "MSG: geometry_msgs/Quaternion" in schema


def test_state_encoder_packs_only_what_is_published() -> None:
    """mirrors / clock False: pose, twist, tf / clock are neither packed nor returned; the state
    messages are the same bytes, and a later full call is the same as a fresh encoder's."""
    rng = np.random.default_rng(5)
    args = [(0.005 * k, rng.normal(size=25), rng.normal(size=4), rng.normal(size=4), 0.3, rng.normal(size=4),
             (True, True, False, True), 20.0, 0) for k in range(3)]
    enc = convert.StateEncoder("world", "base_link")
    part = enc.encode(*args[0], mirrors=False, clock=False)
    full = convert.StateEncoder("world", "base_link").encode(*args[0])
    assert set(part) == {"wheels", "nes", "body"}
    assert all(part[k] == full[k] for k in part)
    assert set(enc.encode(*args[1], mirrors=False)) == {"wheels", "nes", "body", "clock"}
    assert enc.encode(*args[2]) == convert.StateEncoder("world", "base_link").encode(*args[2])
