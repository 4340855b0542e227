"""§1 of issue E through the node classes (private rclpy Context, own domain): the reproduction
(bringup at 20 m/s, /cmd_vel angular.z = 0.5) stays stable; a slide forced through
/steering/command is reported on /diagnostics at once; the policies; the estimator node on a
non-oscillating signal. The nodes are wired through their real callbacks and the real CDR bytes
chassis_sim publishes (deterministic: what arrived is compared, never when)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
msgs = pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")
pytest.importorskip("tf2_msgs.msg", reason="tf2_msgs not built (scripts/build_msgs.sh)")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Twist  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402

from shimmy_ros.nodes import convert  # noqa: E402

pytestmark = pytest.mark.ros
BodyState = msgs.BodyState


class Wired:
    """chassis_sim (+ optionally steer_by_wire) with their publishers captured."""

    def __init__(self, ctx: Context, chassis: dict[str, Any], sbw: dict[str, Any] | None) -> None:
        from shimmy_ros.nodes.chassis_sim import ChassisSim
        from shimmy_ros.nodes.steer_by_wire import SteerByWire

        self.sim = ChassisSim([Parameter(k, value=v) for k, v in chassis.items()], context=ctx)
        self.sbw = None if sbw is None else SteerByWire([Parameter(k, value=v) for k, v in sbw.items()],
                                                          context=ctx)
        self.bodies: list[Any] = []
        self.tf: list[Any] = []
        self.diag: list[DiagnosticArray] = []
        self.sbw_diag: list[DiagnosticArray] = []
        self.sim.pub_body.publish = self._on_body  # type: ignore[method-assign]
        self.sim.pub_tf.publish = lambda b: self.tf.append(deserialize_message(b, TFMessage))  # type: ignore
        self.sim.pub_diag.publish = self.diag.append  # type: ignore[method-assign]
        if self.sbw is not None:
            self.sbw.pub.publish = self.sim._on_command  # type: ignore[method-assign]
            self.sbw.pub_diag.publish = self.sbw_diag.append  # type: ignore[method-assign]

    def _on_body(self, b: bytes) -> None:
        msg = deserialize_message(b, BodyState)
        self.bodies.append(msg)
        if self.sbw is not None:
            self.sbw._on_body(msg)

    def run(self, seconds: float) -> None:
        t_end = self.sim.sim_time + seconds
        while self.sim.sim_time < t_end - 1e-9:
            self.sim.cycle()

    def destroy(self) -> None:
        self.sim.destroy_node()
        if self.sbw is not None:
            self.sbw.destroy_node()


def _status(arr: DiagnosticArray, name: str) -> DiagnosticStatus:
    return next(s for s in arr.status if s.name == name)


def _cmd_vel(z: float) -> Twist:
    tw = Twist()
    tw.angular.z = z
    return tw


def test_reproduction_cmd_vel_at_max_yaw_rate_stays_stable(ctx: Context) -> None:
    """bringup at 20 m/s (defaults, NES on), /cmd_vel angular.z = 0.5 for 6 s, then 0."""
    w = Wired(ctx, {}, {})
    assert w.sbw is not None
    try:
        w.sim._publish()
        w.sbw._on_cmd_vel(_cmd_vel(0.5))
        for _ in range(6):  # keep the demand fresh (cmd_vel_timeout 1 s)
            w.run(1.0)
            w.sbw._on_cmd_vel(_cmd_vel(0.5))
        w.sbw._diagnostics()
        w.sbw._on_cmd_vel(_cmd_vel(0.0))
        w.run(4.0)
        w.sbw._on_cmd_vel(_cmd_vel(float("nan")))
        w.sbw._on_cmd_vel(_cmd_vel(0.9))  # above max_yaw_rate: clamped and counted
        w.sbw._on_cmd_vel(_cmd_vel(0.0))
        w.sbw._diagnostics()
    finally:
        w.destroy()
    status = np.array([b.status for b in w.bodies])
    beta = np.array([math.atan2(b.v_y, b.v_x) for b in w.bodies])
    r = np.array([b.yaw_rate for b in w.bodies])
    t = np.array([convert.stamp_to_seconds(b.header.stamp) for b in w.bodies])
    assert len(w.bodies) >= 1990
    assert status.max() == BodyState.STATUS_VALID  # never near the limit, sliding or invalid
    assert np.max(np.abs(beta)) < 0.1
    a_max = w.sim.validity.checker.a_max
    assert np.max(np.abs(20.0 * r)) < a_max  # u·r below μg all the time
    assert 0.5 * a_max / 20.0 < r[(t > 4.0) & (t < 6.0)].mean()  # it does turn
    assert abs(r[-1]) < 0.02  # and comes back when the demand returns to 0
    # the limit is reported by steer_by_wire
    d1 = _status(w.sbw_diag[0], "steer_by_wire")
    v1 = convert.diagnostic_values(d1)
    assert d1.level == DiagnosticStatus.WARN and "limited by friction" in d1.message
    assert int(v1["friction_limited"]) > 200  # control periods (50 Hz) of the 6 s turn
    assert float(v1["yaw_rate_friction_limit"]) == pytest.approx(0.8 * a_max / 20.0, rel=1e-5)
    v2 = convert.diagnostic_values(_status(w.sbw_diag[1], "steer_by_wire"))
    assert (int(v2["cmd_vel_refused_nonfinite"]), int(v2["cmd_vel_clamped"])) == (1, 1)
    assert int(v2["cmd_vel_received"]) == 11
    assert "0.9" in v2["last_cmd_vel_issue"] and "max_yaw_rate" in v2["last_cmd_vel_issue"]
    # chassis_sim's validity diagnostics stayed OK; /tf carries the pose world -> base_link
    for arr in w.diag:
        assert _status(arr, "chassis_sim: validity").level == DiagnosticStatus.OK
    tr = w.tf[-1].transforms[0]
    assert (tr.header.frame_id, tr.child_frame_id) == ("world", "base_link")
    assert tr.transform.translation.x == pytest.approx(w.bodies[-1].x)
    assert convert.quaternion_to_yaw(tr.transform.rotation.x, tr.transform.rotation.y, tr.transform.rotation.z,
                                     tr.transform.rotation.w) == pytest.approx(w.bodies[-1].heading)


def test_slide_forced_through_the_command_is_reported_at_once(ctx: Context) -> None:
    """Front wheels at 0.1 rad at 20 m/s (needs ≈ 14 m/s² of the ≈ 4.9 the tyres give): the state
    slides; the first body state with status SLIDING comes with an ERROR on /diagnostics in the
    same publish period (well within 1 s of simulation time), not only at the 1 s period."""
    w = Wired(ctx, {"diagnostics_period": 60.0}, None)
    try:
        w.sim._publish()
        for _ in range(int(3.0 / 0.02)):
            w.sim._on_command(msgs.SteeringCommand(steer_reference=np.array([0.1, 0.1, 0.0, 0.0])))
            w.run(0.02)
    finally:
        w.destroy()
    status = np.array([b.status for b in w.bodies])
    t = np.array([convert.stamp_to_seconds(b.header.stamp) for b in w.bodies])
    assert status.max() >= BodyState.STATUS_SLIDING
    t_slide = t[np.argmax(status >= BodyState.STATUS_SLIDING)]
    assert t[np.argmax(status >= BodyState.STATUS_NEAR_LIMIT)] < t_slide
    errors = [(float(convert.diagnostic_values(s)["sim_time"]), s) for arr in w.diag for s in arr.status
              if s.name == "chassis_sim: validity" and s.level == DiagnosticStatus.ERROR]
    assert errors, "no ERROR on /diagnostics"
    t_err, first = errors[0]
    assert t_slide - 1e-5 <= t_err <= t_slide + 1.0  # (sim_time is printed with 6 digits)
    assert t_err == pytest.approx(t_slide, abs=1e-5)  # published in the same cycle
    assert "SLIDING" in first.message
    vals = convert.diagnostic_values(first)
    assert vals["status"] == "SLIDING" and vals["policy"] == "continue"
    # every published diagnostic array is stamped in wall time (one time base for /diagnostics)
    assert all(arr.header.stamp.sec > 1.6e9 for arr in w.diag)
    # heading is wrapped, the unwrapped one kept
    assert all(-math.pi < b.heading <= math.pi for b in w.bodies)
    assert any(abs(b.heading_unwrapped) > math.pi for b in w.bodies) or max(
        abs(b.heading_unwrapped) for b in w.bodies) == pytest.approx(max(abs(b.heading) for b in w.bodies))


@pytest.mark.parametrize("policy", ["hold", "reset_after"])
def test_validity_policies(ctx: Context, policy: str) -> None:
    from std_srvs.srv import Trigger

    w = Wired(ctx, {"validity_policy": policy, "validity_reset_delay": 0.5, "diagnostics_period": 60.0}, None)
    try:
        w.sim._publish()
        for _ in range(int(3.0 / 0.02)):
            w.sim._on_command(msgs.SteeringCommand(steer_reference=np.array([0.1, 0.1, 0.0, 0.0])))
            w.run(0.02)
        x_end = w.sim.stepper.x.copy()
        if policy == "hold":
            assert w.sim.validity.held and w.sim.validity.holds == 1
            w.run(0.5)
            np.testing.assert_array_equal(w.sim.stepper.x, x_end)  # frozen, time goes on
            assert w.sim.sim_time == pytest.approx(3.5)
            w.sim._on_reset(Trigger.Request(), Trigger.Response())
            assert not w.sim.validity.held
            w.run(0.1)
            assert not np.array_equal(w.sim.stepper.x, x_end)
        else:
            assert w.sim.validity.resets >= 1
    finally:
        w.destroy()
    status = np.array([b.status for b in w.bodies])
    beta = np.array([math.atan2(b.v_y, b.v_x) for b in w.bodies])
    if policy == "reset_after":
        # each slide is cut short: reset 0.5 s after SLIDING, the state never reaches INVALID
        assert status.max() == BodyState.STATUS_SLIDING
        assert np.max(np.abs(beta)) < 0.35
        vals = [convert.diagnostic_values(_status(a, "chassis_sim: validity")) for a in w.diag]
        assert int(vals[-1]["policy_resets"]) == w.sim.validity.resets


def test_estimator_node_on_a_non_oscillating_signal(ctx: Context) -> None:
    """Steer angles drifting like a slide with a tiny ripple: every estimate says 'no oscillation'
    (frequency 0), the alarm stays OK; /shimmy/estimate has frame_id base_link."""
    from shimmy_ros.nodes.shimmy_estimator import ShimmyEstimatorNode

    node = ShimmyEstimatorNode(context=ctx)
    published: list[Any] = []
    diag: list[DiagnosticArray] = []
    node.pub.publish = published.append  # type: ignore[method-assign]
    node.pub_diag.publish = diag.append  # type: ignore[method-assign]
    try:
        for k in range(int(8.0 * 200)):
            t = k / 200.0
            m = msgs.WheelStates()
            m.header.stamp = convert.seconds_to_stamp(t)
            m.steer_angle = np.array([-0.05 * t - 0.02 * t * t, -0.05 * t, 0.01 * t, 1e-5 * math.sin(0.4 * t)])
            node._on_wheels(m)
        node._diagnostics()
    finally:
        node.destroy_node()
    assert len(published) >= 79
    for msg in published:
        assert msg.header.frame_id == "base_link"
        np.testing.assert_array_equal(msg.frequency, 0.0)
        np.testing.assert_array_equal(msg.alarm_level, 0)
    st = diag[0].status[0]
    assert st.level == DiagnosticStatus.OK and diag[0].header.stamp.sec > 1.6e9
    assert float(convert.diagnostic_values(st)["sim_time"]) == pytest.approx(7.995)


def test_reproduction_through_the_node_processes(start_ros_python: Any, ctx: Context) -> None:
    """The issue's reproduction over DDS: chassis_sim (real time, 20 m/s, 8 s of simulation) and
    steer_by_wire as their own processes, /cmd_vel angular.z = 0.5 from this process for the first
    5 s of body-state time, then 0. Checked on what arrived: every body state is valid (no slide),
    steer_by_wire reports the friction limit, chassis_sim's validity diagnostics stay OK."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    sbw = start_ros_python(["-m", "shimmy_ros.nodes.steer_by_wire", "--ros-args", "-p", "diagnostics_period:=0.5"],
                           name="steer_by_wire")
    sim = start_ros_python(["-m", "shimmy_ros.nodes.chassis_sim", "--duration", "8", "--ros-args",
                            "-p", "wait_for_subscribers:=2", "-p", "wait_timeout:=60.0"], name="chassis_sim",
                           stop_timeout=40.0)
    node = rclpy.create_node("validity_probe", context=ctx)
    keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    bodies: list[Any] = []
    diags: list[DiagnosticArray] = []
    node.create_subscription(BodyState, "/chassis/body_state", bodies.append, keep_all)
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, keep_all)
    pub = node.create_publisher(Twist, "/cmd_vel", 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    import time

    try:
        deadline = time.monotonic() + 180.0  # a hang guard, not a timing check
        while sim.poll() is None and time.monotonic() < deadline:
            t_body = convert.stamp_to_seconds(bodies[-1].header.stamp) if bodies else 0.0
            pub.publish(_cmd_vel(0.5 if t_body < 5.0 else 0.0))
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
        assert sim.poll() == 0, sim.tail()
        end = time.monotonic() + 3.0
        while time.monotonic() < end:  # the last diagnostics of steer_by_wire
            ex.spin_once(timeout_sec=0.05)
    finally:
        ex.shutdown()
        node.destroy_node()
    assert sbw.poll() is None, sbw.tail()
    assert len(bodies) > 1200, len(bodies)  # 8 s at 200 Hz, less what was sent before discovery
    assert max(b.status for b in bodies) < BodyState.STATUS_SLIDING
    assert max(abs(math.atan2(b.v_y, b.v_x)) for b in bodies) < 0.1
    turn = [b.yaw_rate for b in bodies if 3.0 < convert.stamp_to_seconds(b.header.stamp) < 5.0]
    assert turn and 0.1 < float(np.mean(turn)) < 0.8 * 0.504 * 9.81 / 20.0 * 1.05
    sbw_status = [s for a in diags for s in a.status if s.name == "steer_by_wire"]
    assert sbw_status and max(int(convert.diagnostic_values(s)["friction_limited"]) for s in sbw_status) > 100
    validity = [s for a in diags for s in a.status if s.name == "chassis_sim: validity"]
    assert validity and all(s.level == DiagnosticStatus.OK for s in validity)
