"""The simulation's hand-written CDR equals what rclpy serializes, field by field."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from shimmy_msgs.msg import BodyState, NesStates, WheelStates

from shimmy_ros.nodes import convert


@pytest.mark.parametrize(("world", "body"), [("odom", "base_link"), ("", "x"), ("world_frame_7", "")])
def test_state_encoder_matches_rclpy(world: str, body: str) -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=25)
    fy, fnes, dref = rng.normal(size=4), rng.normal(size=4), rng.normal(size=4)
    enabled = (True, False, True, True)
    t, u, l = 12.345678901, 21.5, 0.3
    enc = convert.StateEncoder(world, body).encode(t, x, fy, dref, l, fnes, enabled, u)
    stamp = convert.seconds_to_stamp(t)

    msgs = {
        "wheels": convert.fill_wheel_states(WheelStates(), stamp, x, fy, dref),
        "nes": convert.fill_nes_states(NesStates(), stamp, x, l, fnes, enabled),
        "body": convert.fill_body_state(BodyState(), stamp, x, u),
        "pose": convert.fill_pose(PoseStamped(), stamp, x),
        "twist": convert.fill_twist(TwistStamped(), stamp, x, u),
        "clock": convert.clock_msg(t),
    }
    for k in ("wheels", "nes", "twist"):
        msgs[k].header.frame_id = body
    for k in ("body", "pose"):
        msgs[k].header.frame_id = world
    types = {"wheels": WheelStates, "nes": NesStates, "body": BodyState, "pose": PoseStamped,
             "twist": TwistStamped, "clock": Clock}
    for k, m in msgs.items():
        ours = deserialize_message(enc[k], types[k])
        assert ours == m, k
        assert len(enc[k]) == len(serialize_message(m)), k
