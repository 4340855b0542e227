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
