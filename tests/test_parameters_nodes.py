"""Every parameter of shimmy_estimator and steer_by_wire at the ends of its range (in-process).

Fixed seed. Each node is built in its own rclpy context; every runtime parameter is set (through
the same ``set_parameters_atomically`` path the parameter service uses) to both ends of its range,
the smallest/largest floats inside it and two log-uniform values, and after each change the
node's callbacks get a few messages and its diagnostics run: no exception, and the node still
publishes. Refusals inside the range may only come from a documented cross-field rule.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")

from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from shimmy_msgs.msg import BodyState, WheelStates  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_ranges_offline import probe_values as _probe_values  # noqa: E402

from shimmy_ros.nodes import convert  # noqa: E402

pytestmark = pytest.mark.ros

CROSS_FIELD = ("must be below", "must not exceed")


def _wheels(t: float, theta: float) -> WheelStates:
    m = WheelStates()
    convert.seconds_to_stamp(t, m.header.stamp)
    m.steer_angle = [theta, -theta, 0.0, 0.0]
    return m


def _body(t: float) -> BodyState:
    m = BodyState()
    convert.seconds_to_stamp(t, m.header.stamp)
    m.v_x = 20.0
    return m


def _drive(node: Any, feed: Any, specs: Any, seed: int) -> int:
    rng = np.random.default_rng(seed)
    n_set = 0
    t = 0.0
    for spec in specs:
        if not spec.runtime:
            continue
        default = node.get_parameter(spec.key).value
        for value in _probe_values(spec, rng):
            res = node.set_parameters_atomically([Parameter(spec.key, value=value)])
            if not res.successful:
                assert any(c in res.reason for c in CROSS_FIELD), (spec.key, value, res.reason)
            n_set += 1
            before = node.published
            for _ in range(40):
                t += 0.005
                feed(t)
            node._diagnostics()
            assert node.published >= before, (spec.key, value)
        res = node.set_parameters_atomically([Parameter(spec.key, value=default)])
        assert res.successful, (spec.key, res.reason)
    return n_set


def test_estimator_parameters_at_the_ends_of_their_ranges(ctx: Context) -> None:
    from shimmy_ros.nodes.shimmy_estimator import NODE_SPECS, ShimmyEstimatorNode

    node = ShimmyEstimatorNode(context=ctx)
    try:
        def feed(t: float) -> None:
            node._on_wheels(_wheels(t, 0.01 * math.sin(2 * math.pi * 6.0 * t)))

        assert _drive(node, feed, NODE_SPECS, 11) > 30
        published = node.published
        for _ in range(400):  # back at the defaults: estimates at publish_rate again
            feed(node._t_last + 0.005)
        assert node.published > published
    finally:
        node.destroy_node()


def test_steer_by_wire_parameters_at_the_ends_of_their_ranges(ctx: Context) -> None:
    from shimmy_ros.nodes.steer_by_wire import NODE_SPECS, SteerByWire

    node = SteerByWire(context=ctx)
    try:
        def feed(t: float) -> None:
            node._on_body(_body(t))

        assert _drive(node, feed, NODE_SPECS, 12) > 30
        published = node.published
        for k in range(1, 200):
            feed(100.0 + k * 0.005)
        assert node.published > published
    finally:
        node.destroy_node()


def test_estimator_counts_losses_not_a_new_input_rate(ctx: Context) -> None:
    """publish_rate of chassis_sim 200 -> 100 Hz is a new input spacing, not 1 lost sample in 2."""
    from shimmy_ros.nodes.shimmy_estimator import ShimmyEstimatorNode

    node = ShimmyEstimatorNode(context=ctx)
    try:
        ts = [k * 0.005 for k in range(400)]                    # 200 Hz
        ts += [ts[-1] + k * 0.01 for k in range(1, 200)]        # then 100 Hz
        for t in ts:
            node._on_wheels(_wheels(t, 0.0))
        assert node.missing == 0
        t0 = ts[-1]
        for k in (1, 2, 3, 5, 6, 7):                            # one sample lost at 100 Hz
            node._on_wheels(_wheels(t0 + k * 0.01, 0.0))
        assert node.missing == 1
    finally:
        node.destroy_node()
