"""The node classes in this process, each test with a private rclpy Context in its own ROS domain:
parameter declaration and validation, runtime changes, services, recovery, estimator agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
msgs = pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")

from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from shimmy_ros.core.errors import ConfigError  # noqa: E402
from shimmy_ros.core.integrate import integrate_fvm  # noqa: E402
from shimmy_ros.core.model import P_DREF4, P_NESON4, P_U, WHEEL_OFFSET, fvm_initial, fvm_params  # noqa: E402
from shimmy_ros.core.params import default_config  # noqa: E402
from shimmy_ros.core.signals import estimate_window  # noqa: E402

pytestmark = pytest.mark.ros


def _chassis(ctx: Context, **over: object):  # type: ignore[no-untyped-def]
    from shimmy_ros.nodes.chassis_sim import ChassisSim

    return ChassisSim([Parameter(k, value=v) for k, v in over.items()], context=ctx)


def test_bad_start_values_stop_with_the_core_message(ctx: Context) -> None:
    with pytest.raises(ConfigError, match=r"simulation.speed = -1.0 is out of range: allowed \(0, 150\] m/s"):
        _chassis(ctx, **{"simulation.speed": -1.0})
    with pytest.raises(ConfigError, match="did you mean 'simulation.speed'"):
        _chassis(ctx, **{"simulation.sped": 1.0})
    with pytest.raises(ConfigError, match="nes.enabled .* has 3 entries"):
        _chassis(ctx, **{"nes.enabled": [True, True, False]})


def test_integer_for_double_is_accepted(ctx: Context) -> None:
    node = _chassis(ctx, **{"simulation.speed": 15, "simulation.initial_steer_angle": [0, 0, 0, 0]})
    try:
        assert node.stepper.p[P_U] == 15.0
        assert node.get_parameter("simulation.speed").value == 15.0
        res = node.set_parameters([Parameter("simulation.speed", value=18)])[0]
        assert res.successful, res.reason
        assert node.stepper.p[P_U] == 18.0
    finally:
        node.destroy_node()


def test_runtime_changes_and_refusals(ctx: Context) -> None:
    node = _chassis(ctx, **{"nes.enabled": [False] * 4})
    try:
        x_before = node.stepper.x.copy()
        res = node.set_parameters([Parameter("simulation.speed", value=25.0)])[0]
        assert res.successful
        assert node.stepper.p[P_U] == 25.0
        np.testing.assert_array_equal(node.stepper.x, x_before)  # the state is kept
        # out of range: the node's own reason (screened before rclpy's descriptor checks)
        res = node.set_parameters([Parameter("simulation.speed", value=200.0)])[0]
        assert not res.successful
        assert res.reason == "simulation.speed = 200.0 is out of range: allowed (0, 150] m/s"
        # open bound: the core's reason
        res = node.set_parameters([Parameter("simulation.speed", value=0.0)])[0]
        assert not res.successful
        assert res.reason == "simulation.speed = 0.0 is out of range: allowed (0, 150] m/s"
        res = node.set_parameters([Parameter("nes.enabled", value=[True, False])])[0]
        assert not res.successful and "nes.enabled" in res.reason and "4 booleans" in res.reason
        res = node.set_parameters([Parameter("wheel.m_w", value=31.0)])[0]
        assert not res.successful and "read-only" in res.reason and "wheel.m_w" in res.reason
        assert node.stepper.p[P_U] == 25.0 and node.get_parameter("simulation.speed").value == 25.0
        assert node.params.refusals == 4  # every refusal is counted (and logged)
        assert "wheel.m_w" in node.params.last_refusal
        # NES on at runtime for two wheels
        res = node.set_parameters([Parameter("nes.enabled", value=[True, True, False, False])])[0]
        assert res.successful
        assert list(node.stepper.p[P_NESON4:P_NESON4 + 4]) == [1.0, 1.0, 0.0, 0.0]
        # another runtime model key: the parameter vector is rebuilt, NES flags and references kept
        node.stepper.p[P_DREF4] = 0.01
        res = node.set_parameters([Parameter("nes.C_NES", value=12.0)])[0]
        assert res.successful
        want = fvm_params(node.cfg, nes_enabled=(True, True, False, False), delta_ref=(0.01, 0, 0, 0))
        np.testing.assert_array_equal(node.stepper.p, want)
        res = node.set_parameters([Parameter("steer_limit", value=0.1)])[0]
        assert res.successful and node.gate.steer_limit == 0.1
    finally:
        node.destroy_node()


def test_kick_reset_and_recovery(ctx: Context) -> None:
    from shimmy_msgs.srv import Kick
    from std_srvs.srv import Trigger

    node = _chassis(ctx, **{"nes.enabled": [True] * 4})
    try:
        x0 = node.stepper.x.copy()
        for _ in range(20):
            node.cycle()
        t = node.sim_time
        assert t == pytest.approx(0.1)
        r = node._on_kick(Kick.Request(wheel=2, d_steer_angle=0.05, d_steer_rate=0.0), Kick.Response())
        assert r.success, r.message
        k = WHEEL_OFFSET + 10
        assert node.stepper.x[k + 3] - 0.3 * node.stepper.x[k] == pytest.approx(
            0.0, abs=1e-6)  # NES moved with the wheel
        for bad in (Kick.Request(wheel=7, d_steer_angle=0.01), Kick.Request(wheel=0, d_steer_angle=math.nan),
                    Kick.Request(wheel=0, d_steer_angle=2.0)):
            r = node._on_kick(bad, Kick.Response())
            assert not r.success and r.message
        assert "0..3" in node._on_kick(Kick.Request(wheel=7), Kick.Response()).message
        r = node._on_reset(Trigger.Request(), Trigger.Response())
        assert r.success and "time continues" in r.message
        np.testing.assert_array_equal(node.stepper.x, x0)
        assert node.sim_time == pytest.approx(t)
        # a kick that makes the integrator diverge: recovered, never published
        r = node._on_kick(Kick.Request(wheel=0, d_steer_angle=0.0, d_steer_rate=1e5), Kick.Response())
        assert r.success
        node.cycle()
        assert node.recoveries == 1 and "DIVERGED" in node.last_failure
        assert np.all(np.isfinite(node.stepper.x))
        assert np.max(np.abs(node.stepper.x[WHEEL_OFFSET::5][:4])) < 0.01
        assert node.sim_time == pytest.approx(t + 0.005)  # the cycle's time is kept
    finally:
        node.destroy_node()


def test_commands_through_the_gate(ctx: Context) -> None:
    node = _chassis(ctx)
    try:
        node._on_command(msgs.SteeringCommand(steer_reference=np.array([0.02, 0.02, 0.0, 0.0])))
        node._on_command(msgs.SteeringCommand(steer_reference=np.array([math.nan, 0.0, 0.0, 0.0])))
        node._on_command(msgs.SteeringCommand(steer_reference=np.array([0.0, 0.5, 0.0, 0.0])))
        node.cycle()
        np.testing.assert_array_equal(node.stepper.p[P_DREF4:P_DREF4 + 4], [0.02, 0.02, 0, 0])
        assert (node.gate.accepted, node.gate.refused_nonfinite, node.gate.refused_range) == (1, 1, 1)
        for _ in range(200):  # 1 s without commands: stale, ramped to 0 at 0.2 rad/s
            node.cycle()
        assert node.gate.stale
        np.testing.assert_array_equal(node.stepper.p[P_DREF4:P_DREF4 + 4], 0.0)
    finally:
        node.destroy_node()


def test_estimator_node_agrees_with_the_offline_computation(ctx: Context) -> None:
    """Wheel states of a core run fed to the node's callback: every published estimate equals
    estimate_window over the same window of samples."""
    from shimmy_ros.nodes import convert
    from shimmy_ros.nodes.shimmy_estimator import ShimmyEstimatorNode

    cfg = default_config().replace(**{"nes.enabled": (False,) * 4,
                                      "simulation.initial_steer_angle": (0.01, 0.0, 0.0, 0.0)})
    t, h, st = integrate_fvm(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt, 8.0, record_dt=0.005)
    assert st == 0
    node = ShimmyEstimatorNode(context=ctx)
    published: list[msgs.ShimmyEstimate] = []
    node.pub.publish = published.append  # type: ignore[method-assign]
    try:
        for ti, xi in zip(t, h, strict=True):
            m = msgs.WheelStates()
            m.header.stamp = convert.seconds_to_stamp(float(ti))
            m.steer_angle = np.array(xi[WHEEL_OFFSET::5][:4])
            node._on_wheels(m)
    finally:
        node.destroy_node()
    assert len(published) == pytest.approx(8.0 * 10, abs=2)
    theta = h[:, WHEEL_OFFSET::5][:, :4]
    t_stamps = np.array([convert.stamp_to_seconds(convert.seconds_to_stamp(float(x))) for x in t])
    for msg in published[5:]:
        e = convert.estimate_from_msg(msg)
        mask = (t_stamps >= e.t - 2.0) & (t_stamps <= e.t + 1e-12)
        for i in range(4):
            ref = estimate_window(t_stamps[mask], theta[mask, i])
            assert e.amplitude[i] == pytest.approx(ref.amplitude, rel=1e-12, abs=1e-15)
            assert e.frequency[i] == pytest.approx(ref.frequency, rel=1e-9)
            assert e.trend[i] == ref.trend


def test_steer_by_wire_node_commands_at_its_rate(ctx: Context) -> None:
    from geometry_msgs.msg import Twist

    from shimmy_ros.nodes import convert
    from shimmy_ros.nodes.steer_by_wire import SteerByWire

    node = SteerByWire(context=ctx)
    sent: list[msgs.SteeringCommand] = []
    node.pub.publish = sent.append  # type: ignore[method-assign]
    try:
        node._on_body(msgs.BodyState(v_x=20.0))
        node._on_cmd_vel(Twist())  # zero demand, registered at the body time
        tw = Twist()
        tw.angular.z = 0.1
        node._on_cmd_vel(tw)
        for k in range(1, 401):  # 2 s of body states at 200 Hz
            b = msgs.BodyState(v_x=20.0)
            b.header.stamp = convert.seconds_to_stamp(k * 0.005)
            node._on_body(b)
    finally:
        node.destroy_node()
    assert len(sent) == pytest.approx(2.0 * 50, abs=2)
    stamps = np.array([convert.stamp_to_seconds(m.header.stamp) for m in sent])
    np.testing.assert_allclose(np.diff(stamps), 0.02, atol=1e-9)  # 50 Hz of body-state time
    ref = np.asarray(sent[45].steer_reference)  # t = 0.9 s: demand 0.1 rad/s, feedforward L r / u
    assert ref[0] > ref[1] > 0.0 and ref[2] == 0.0
    assert ref[0] == pytest.approx(2.8 * 0.1 / 20.0 + 0.05 * 0.1, rel=0.1)
    # the cmd_vel is older than cmd_vel_timeout (1 s) from t = 1 s on: zero demand, the filtered
    # reference decays to 0
    assert np.max(np.abs(sent[-1].steer_reference)) < 1e-3


def test_pose_rate_publishes_the_mirror_topics_with_every_nth_state(ctx: Context) -> None:
    """/chassis/pose, /chassis/twist and /tf go with every round(publish_rate / pose_rate)-th state
    (from the initial state on), each the state of the body state with the same stamp; pose_rate
    is runtime-settable (at or above publish_rate: every state) and range-checked."""
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from rclpy.serialization import deserialize_message
    from tf2_msgs.msg import TFMessage

    node = _chassis(ctx, **{"nes.enabled": [False] * 4, "publish_rate": 200.0, "pose_rate": 50.0})
    sent: dict[str, list[bytes]] = {"body": [], "pose": [], "twist": [], "tf": []}
    try:
        for k in sent:
            getattr(node, f"pub_{k}").publish = sent[k].append
        node._publish()  # the initial state
        for _ in range(8):
            node.cycle()
        assert [len(sent[k]) for k in ("body", "pose", "twist", "tf")] == [9, 3, 3, 3]
        bodies = [deserialize_message(b, msgs.BodyState) for b in sent["body"]]
        poses = [deserialize_message(b, PoseStamped) for b in sent["pose"]]
        twists = [deserialize_message(b, TwistStamped) for b in sent["twist"]]
        tfs = [deserialize_message(b, TFMessage) for b in sent["tf"]]
        for i, pose, tw, tf in zip((0, 4, 8), poses, twists, tfs, strict=True):
            b = bodies[i]
            assert pose.header.stamp == b.header.stamp == tw.header.stamp == tf.transforms[0].header.stamp
            assert (pose.pose.position.x, pose.pose.position.y) == (b.x, b.y)
            assert tw.twist.angular.z == b.yaw_rate
        res = node.set_parameters([Parameter("pose_rate", value=500.0)])[0]
        assert res.successful and node.st.pose_every == 1
        for _ in range(3):
            node.cycle()
        assert [len(sent[k]) for k in ("body", "pose", "twist", "tf")] == [12, 6, 6, 6]
        res = node.set_parameters([Parameter("pose_rate", value=0.5)])[0]
        assert not res.successful and "pose_rate" in res.reason and "[1, 2000] Hz" in res.reason
    finally:
        node.destroy_node()
