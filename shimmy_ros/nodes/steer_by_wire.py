"""steer_by_wire: per-wheel steering references from a driving demand and the body state (thin
layer over :class:`shimmy_ros.core.steering.SteeringController`; the law is documented there and
in docs/nodes.md).

Inputs: ``/cmd_vel`` (``geometry_msgs/Twist``: ``angular.z`` = yaw-rate demand [rad/s];
``linear.x`` is not used — the speed is the chassis' ``simulation.speed``), ``/chassis/body_state``
(speed, yaw rate, Y, heading) and ``/shimmy/estimate`` (alarm levels and dominant frequency).
Output: ``/steering/command`` (``shimmy_msgs/SteeringCommand``) at ``rate`` Hz of the body-state
time: a command is computed when a body-state stamp crosses the next multiple of ``1/rate`` and is
stamped with that body-state time (simulation time), so the node follows the simulation whether
or not it runs with ``use_sim_time``, and it stops commanding when the body state stops (the
chassis then treats the command as stale). ``cmd_vel`` older than ``cmd_vel_timeout`` and
estimates older than ``estimate_timeout`` (both in body-state time since reception) are ignored.
The yaw-rate demand is clamped to ``max_yaw_rate`` and limited by the friction the tyres carry
(``u·|r_d| ≤ friction.fraction · friction.mu · g``, :class:`~shimmy_ros.core.steering.SteeringController`);
refused (non-finite) and clamped ``/cmd_vel`` values and the control periods limited by friction are
counted and reported on ``/diagnostics`` (WARN).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import struct
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rcl_interfaces.msg import ParameterEvent
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_parameter_events
from rclpy.serialization import deserialize_message
from shimmy_msgs.msg import BodyState, ShimmyEstimate, SteeringCommand

from shimmy_ros.core.params import ParamSpec, default_config
from shimmy_ros.core.steering import MODES, SteeringController, SteeringLawParams, SteeringOutput
from shimmy_ros.nodes import convert, lockstep
from shimmy_ros.nodes.lifecycle import run_node
from shimmy_ros.nodes.parameters import (
    NodeParameters,
    ParameterNode,
    node_spec,
    overrides_from_args,
    parameter_table,
)
from shimmy_ros.nodes.qos import qos_text

NODE_NAME = "steer_by_wire"
_BODY_FIELDS = struct.Struct("<6d")  # BodyState after the header: v_x, v_y, yaw_rate, x, y, heading
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
# body states come at the chassis' publish rate (x the real-time factor in fast mode): a deeper
# reader queue so that a stall does not skip a control period
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
_D = SteeringLawParams()
_V = default_config().vehicle
# chassis_sim parameters that the friction limit depends on (core.validity.friction_coefficient)
FRICTION_KEYS = ("tyre.mu", "tyre.B", "tyre.C", "tyre.E", "tyre.F_z", "vehicle.m_v", "vehicle.l_f", "vehicle.l_r",
                 "vehicle.g", "vehicle.wheel_loads")

# ROS parameter name -> SteeringLawParams field
LAW_FIELDS = {
    "mode": "mode", "geometry.l_f": "l_f", "geometry.l_r": "l_r", "geometry.d_T": "d_T",
    "yaw_rate_gain": "yaw_rate_gain", "feedforward_gain": "feedforward_gain",
    "understeer_gradient": "understeer_gradient", "rear_ratio": "rear_ratio", "ackermann": "ackermann",
    "max_steer": "max_steer", "max_yaw_rate": "max_yaw_rate", "min_speed": "min_speed",
    "lane.lookahead_time": "lane_lookahead_time", "lane.heading_gain": "lane_heading_gain",
    "filter.enabled": "filter_enabled", "filter.cutoff_ratio": "cutoff_ratio",
    "filter.cutoff_min": "cutoff_min", "filter.cutoff_max": "cutoff_max",
    "filter.nominal_frequency": "nominal_shimmy_frequency", "filter.min_amplitude": "min_amplitude",
    "alarm.warn_feedback_scale": "warn_feedback_scale", "alarm.shimmy_feedback_scale": "shimmy_feedback_scale",
    "friction.mu": "friction_mu", "friction.fraction": "friction_fraction",
}

NODE_SPECS: tuple[ParamSpec, ...] = (
    node_spec("rate", 50.0, "Hz", "command rate in the body-state time base (simulation time)", 0.1, 1000.0,
              runtime=False),
    node_spec("mode", _D.mode, "", "'yaw_rate': follow /cmd_vel angular.z; 'lane_keeping': hold Y = 0",
              kind="choice", choices=MODES),
    node_spec("geometry.l_f", _V.l_f, "m", "CG to front axle (must match the chassis' vehicle.l_f)", 0.0, 10.0,
              lo_open=True),
    node_spec("geometry.l_r", _V.l_r, "m", "CG to rear axle (must match vehicle.l_r)", 0.0, 10.0, lo_open=True),
    node_spec("geometry.d_T", _V.d_T, "m", "half track for the Ackermann split (vehicle.d_T)", 0.0, 5.0),
    node_spec("yaw_rate_gain", _D.yaw_rate_gain, "rad/(rad/s)", "yaw-rate feedback gain k_r", 0.0, 10.0),
    node_spec("feedforward_gain", _D.feedforward_gain, "", "scale of the kinematic feedforward", 0.0, 10.0),
    node_spec("understeer_gradient", _D.understeer_gradient, "rad/(m/s^2)", "K_us of the feedforward "
              "(0: neutral steer, right for the default model)", -1.0, 1.0),
    node_spec("rear_ratio", _D.rear_ratio, "", "rear/front steer ratio (negative: counter-steer; 0: rear "
              "wheels straight)", -1.0, 0.9),
    node_spec("ackermann", _D.ackermann, "", "split each axle's angle to left/right by Ackermann geometry",
              kind="bool"),
    node_spec("max_steer", _D.max_steer, "rad", "clamp of every wheel reference (keep <= the chassis' "
              "steer_limit)", 0.0, 1.0, lo_open=True),
    node_spec("max_yaw_rate", _D.max_yaw_rate, "rad/s", "clamp of the yaw-rate demand", 0.0, 10.0, lo_open=True),
    node_spec("friction.mu", _D.friction_mu, "", "peak tyre-road friction coefficient of the friction limit "
              "(must match the chassis' tyre.mu; default: tyre.mu times the Magic Formula peak factor)", 0.0, 3.0,
              lo_open=True),
    node_spec("friction.source", "chassis_sim", "", "node whose tyre parameters (tyre.mu, B, C, E, loads) the "
              "friction limit follows while running, through its /parameter_events (a relative name is in this "
              "node's namespace); '': friction.mu only", kind="str", runtime=False),
    node_spec("friction.fraction", _D.friction_fraction, "", "the yaw-rate demand is limited to u*|r_d| <= "
              "friction.fraction * friction.mu * g", 0.0, 1.0, lo_open=True),
    node_spec("min_speed", _D.min_speed, "m/s", "speed used by the law below this speed", 0.0, 100.0,
              lo_open=True),
    node_spec("lane.lookahead_time", _D.lane_lookahead_time, "s", "lane keeping: look-ahead time T_la", 0.0,
              100.0, lo_open=True),
    node_spec("lane.heading_gain", _D.lane_heading_gain, "1/s", "lane keeping: heading gain k_psi", 0.0, 100.0),
    node_spec("filter.enabled", _D.filter_enabled, "", "low-pass the references below the shimmy band",
              kind="bool"),
    node_spec("filter.cutoff_ratio", _D.cutoff_ratio, "", "cut-off / shimmy frequency", 0.0, 1.0, lo_open=True),
    node_spec("filter.cutoff_min", _D.cutoff_min, "Hz", "lower clamp of the cut-off", 0.0, 100.0, lo_open=True),
    node_spec("filter.cutoff_max", _D.cutoff_max, "Hz", "upper clamp of the cut-off", 0.0, 100.0, lo_open=True),
    node_spec("filter.nominal_frequency", _D.nominal_shimmy_frequency, "Hz", "shimmy frequency assumed "
              "without a credible estimate", 0.0, 100.0, lo_open=True),
    node_spec("filter.min_amplitude", _D.min_amplitude, "rad", "smallest estimated amplitude whose frequency "
              "is trusted", 0.0, 1.0),
    node_spec("alarm.warn_feedback_scale", _D.warn_feedback_scale, "", "feedback gain factor on a wheel in "
              "WARN", 0.0, 1.0),
    node_spec("alarm.shimmy_feedback_scale", _D.shimmy_feedback_scale, "", "feedback gain factor on a wheel "
              "in SHIMMY", 0.0, 1.0),
    node_spec("cmd_vel_timeout", 1.0, "s", "a /cmd_vel older than this (body-state time) counts as zero demand",
              0.0, 1e4, lo_open=True),
    node_spec("estimate_timeout", 1.0, "s", "a /shimmy/estimate older than this is ignored", 0.0, 1e4,
              lo_open=True),
    node_spec("diagnostics_period", 1.0, "s", "wall-clock period of /diagnostics", 0.01, 60.0),
    node_spec("body_frame", "base_link", "", "frame_id of /steering/command (the references are body-frame "
              "steer angles)", kind="str", runtime=False),
)


def build(values: Mapping[str, Any]) -> dict[str, Any]:
    from shimmy_ros.core.errors import ConfigError

    v = dict(values)
    if v["filter.cutoff_min"] > v["filter.cutoff_max"]:
        raise ConfigError(f"filter.cutoff_min = {v['filter.cutoff_min']!r} Hz must not exceed filter.cutoff_max = "
                          f"{v['filter.cutoff_max']!r} Hz")
    if v["filter.cutoff_max"] >= 0.45 * v["rate"]:
        raise ConfigError(f"filter.cutoff_max = {v['filter.cutoff_max']!r} Hz must be below 0.45 * rate = "
                          f"{0.45 * v['rate']:g} Hz")
    v["law"] = SteeringLawParams(**{f: v[k] for k, f in LAW_FIELDS.items()})
    return v


class SteerByWire(ParameterNode):
    def __init__(self, overrides: Sequence[Parameter] = (), context: Context | None = None) -> None:
        super().__init__(NODE_NAME, parameter_overrides=overrides, context=context)
        self.params = NodeParameters(self, NODE_SPECS, build, self._on_change)
        self.v: dict[str, Any] = self.params.declare()
        self.ctl = SteeringController(self.v["law"], rate=self.v["rate"])
        # the friction limit follows the simulation's tyre parameters (friction.source)
        self._friction_mu: float | None = None  # from the source's parameters; None: friction.mu
        self._source_params: dict[str, Any] = {}
        self.friction_updates = 0
        source = self.v["friction.source"]
        ns = self.get_namespace().rstrip("/")
        self.friction_source = "" if not source else source if source.startswith("/") else f"{ns}/{source}"
        if self.friction_source:
            self.sub_parameter_events = self.create_subscription(
                ParameterEvent, "/parameter_events", self._on_parameter_event, qos_profile_parameter_events)
        self.pub = self.create_publisher(SteeringCommand, "steering/command", QOS)
        # lock-step fast mode: ~/step_ack after each command, granting up to the next control instant
        self.step_ack = lockstep.FollowerAck(self)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", QOS)
        # body states stay serialized: only the stamp is read, except at the control instants
        # (1 in 4 at the defaults); FollowerLoop + Drain take them without an executor pass each
        body = lockstep.Drain(self._on_body_raw)
        self.sub_body = body.sub = self.create_subscription(BodyState, "chassis/body_state", body, INPUT_QOS,
                                                            raw=True)
        self.sub_cmd_vel = self.create_subscription(Twist, "cmd_vel", self._on_cmd_vel, QOS)
        self.sub_estimate = self.create_subscription(ShimmyEstimate, "shimmy/estimate", self._on_estimate, QOS)
        self._diag_timer = self.create_timer(self.v["diagnostics_period"], self._diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._t_body: float | None = None
        self._next = -math.inf
        self._yaw_cmd = 0.0
        self._t_cmd = -math.inf
        self._est: convert.EstimateSample | None = None
        self._t_est = -math.inf
        self.published = 0
        self.last_output: SteeringOutput | None = None
        # /cmd_vel accounting (like chassis_sim's steering-command gate) and the friction limit
        self.cmd_vel_received = 0
        self.cmd_vel_refused = 0
        self.cmd_vel_clamped = 0
        self.friction_limited = 0  # control periods in which the demand was limited by friction
        self.last_cmd_vel_issue = ""
        self._period = {"refused": 0, "clamped": 0, "friction_limited": 0}
        self.get_logger().info(
            f"ready: mode {self.v['mode']}, commands at {self.v['rate']:g} Hz (body-state time), yaw-rate gain "
            f"{self.v['yaw_rate_gain']:g}, rear ratio {self.v['rear_ratio']:g}, shimmy low-pass "
            f"{'on' if self.v['filter.enabled'] else 'off'} (cut-off {self.v['filter.cutoff_ratio']:g} x shimmy "
            "frequency)")

    def _law(self) -> SteeringLawParams:
        law: SteeringLawParams = self.v["law"]
        return law if self._friction_mu is None else dataclasses.replace(law, friction_mu=self._friction_mu)

    def friction_mu(self) -> float:
        """The μ of the friction limit in use: from friction.source's parameters once it has
        published them, else the parameter friction.mu."""
        return self.v["friction.mu"] if self._friction_mu is None else self._friction_mu

    def _on_parameter_event(self, msg: ParameterEvent) -> None:
        """friction.source declared or changed tyre / vehicle parameters: the friction limit uses
        μ = core.validity.friction_coefficient of them (the defaults for keys not seen)."""
        if msg.node != self.friction_source:
            return
        values = {p.name: parameter_value_to_python(p.value) for p in (*msg.new_parameters, *msg.changed_parameters)
                  if p.name in FRICTION_KEYS}
        if not values:
            return
        from shimmy_ros.core.errors import ConfigError
        from shimmy_ros.core.validity import friction_coefficient

        seen = {**self._source_params, **values}
        try:
            mu = friction_coefficient(default_config().replace(**seen))
        except (ConfigError, ValueError, TypeError) as err:
            self.get_logger().warning(f"friction limit: parameters of {self.friction_source} not used ({err})")
            return
        self._source_params = seen
        if mu != self._friction_mu:
            self._friction_mu = mu
            self.friction_updates += 1
            self.ctl.set_params(self._law())
            self.get_logger().info(
                f"friction limit follows {self.friction_source}: "
                + ", ".join(f"{k} = {v!r}" for k, v in values.items())
                + f" -> mu = {mu:.6g} (|r_d| <= {self.v['friction.fraction']:g} x mu x g / u)")

    def _on_change(self, changed: dict[str, Any], v: dict[str, Any]) -> None:
        self.v = v
        self.ctl.set_params(self._law())
        if "diagnostics_period" in changed:
            self._diag_timer.cancel()
            self._diag_timer = self.create_timer(v["diagnostics_period"], self._diagnostics,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _now(self) -> float:
        return -math.inf if self._t_body is None else self._t_body

    def _on_cmd_vel(self, msg: Twist) -> None:
        r = float(msg.angular.z)
        self.cmd_vel_received += 1
        if not math.isfinite(r):
            self.cmd_vel_refused += 1
            self._period["refused"] += 1
            self.last_cmd_vel_issue = f"/cmd_vel angular.z = {r!r} refused: not finite"
            self.get_logger().warning(f"{self.last_cmd_vel_issue} ({self.cmd_vel_refused} so far)",
                                      throttle_duration_sec=1.0)
            return
        lim = self.v["max_yaw_rate"]
        if abs(r) > lim:
            self.cmd_vel_clamped += 1
            self._period["clamped"] += 1
            self.last_cmd_vel_issue = (f"/cmd_vel angular.z = {r!r} rad/s clamped to the allowed "
                                       f"[-{lim:g}, {lim:g}] rad/s (max_yaw_rate)")
            self.get_logger().warning(f"{self.last_cmd_vel_issue} ({self.cmd_vel_clamped} so far)",
                                      throttle_duration_sec=1.0)
        self._yaw_cmd = r
        self._t_cmd = self._now()

    def _on_estimate(self, msg: ShimmyEstimate) -> None:
        self._est = convert.estimate_from_msg(msg)
        self._t_est = self._now()

    def busy_subscriptions(self) -> list[Any]:
        """What :class:`~shimmy_ros.nodes.lockstep.FollowerLoop` serves from its own wait set."""
        return [self.sub_body, self.sub_cmd_vel, self.sub_estimate]

    def _on_body_raw(self, data: bytes) -> None:
        """A serialized body state: the stamp (and, at a control instant, the fields the law uses)
        read straight from the CDR; a message in another encoding is deserialized."""
        head = lockstep.cdr_header(data)
        if head is None or len(data) < head[2] + _BODY_FIELDS.size:
            self._on_body(deserialize_message(data, BodyState))
            return
        sec, nsec, off = head
        t = sec + 1e-9 * nsec  # as convert.stamp_to_seconds
        if self._t_body is not None and t < self._t_body or t >= self._next:
            v_x, v_y, yaw_rate, x, y, heading = _BODY_FIELDS.unpack_from(data, off)
            self._body(convert.BodySample(t, v_x, v_y, yaw_rate, x, y, heading), sec * 1_000_000_000 + nsec)
            return
        self._t_body = t
        self.step_ack.handled(sec * 1_000_000_000 + nsec, self._next)

    def _on_body(self, msg: BodyState) -> None:
        self._body(convert.body_state_from_msg(msg), msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    def _body(self, b: convert.BodySample, stamp_ns: int) -> None:
        if self._t_body is not None and b.t < self._t_body:
            self.get_logger().info("body-state time went back: controller restarted")
            self._next = -math.inf
            self.ctl.reset()
            self._t_cmd = self._t_est = -math.inf
        self._t_body = b.t
        if b.t < self._next:
            self.step_ack.handled(stamp_ns, self._next)
            return
        rate = self.v["rate"]
        self._next = (math.floor(b.t * rate + 1e-9) + 1) / rate
        yaw_cmd = self._yaw_cmd if b.t - self._t_cmd <= self.v["cmd_vel_timeout"] else 0.0
        est = self._est if self._est is not None and b.t - self._t_est <= self.v["estimate_timeout"] else None
        zeros = (0.0, 0.0, 0.0, 0.0)
        out = self.ctl.update(
            u=b.v_x, yaw_rate=b.yaw_rate, y=b.y, heading=b.heading, yaw_rate_command=yaw_cmd,
            alarm=tuple(int(a) for a in est.alarm_level) if est is not None else (0, 0, 0, 0),
            amplitude=tuple(est.amplitude) if est is not None else zeros,
            frequency=tuple(est.frequency) if est is not None else zeros)
        self.pub.publish(convert.steering_command(b.t, out.reference, self.v["body_frame"]))
        self.published += 1
        self.step_ack.handled(stamp_ns, self._next, commanded=True)
        if out.friction_limited:
            if not (self.last_output is not None and self.last_output.friction_limited):
                self.get_logger().warning(
                    f"yaw-rate demand limited by friction at t = {b.t:.3f} s: |r_d| <= {out.yaw_rate_limit:.4g} rad/s "
                    f"at u = {b.v_x:g} m/s (friction.fraction {self.v['friction.fraction']:g} x mu "
                    f"{self.friction_mu():g} x g)", throttle_duration_sec=1.0)
            self.friction_limited += 1
            self._period["friction_limited"] += 1
        self.last_output = out

    def _diagnostics(self) -> None:
        out = self.last_output
        per = self._period
        values: dict[str, Any] = {
            "published": self.published, "mode": self.v["mode"],
            "sim_time": self._t_body if self._t_body is not None else "none",
            "cmd_vel_received": self.cmd_vel_received, "cmd_vel_refused_nonfinite": self.cmd_vel_refused,
            "cmd_vel_clamped": self.cmd_vel_clamped, "friction_limited": self.friction_limited,
            "last_cmd_vel_issue": self.last_cmd_vel_issue or "none", "max_yaw_rate": self.v["max_yaw_rate"],
            "friction_mu": self.friction_mu(),
            "friction_mu_from": (f"{self.friction_source} ({self.friction_updates} updates)"
                                 if self._friction_mu is not None else "parameter friction.mu")}
        if out is not None:
            values.update(reference=list(out.reference), yaw_rate_demand=out.yaw_rate_demand,
                          yaw_rate_friction_limit=out.yaw_rate_limit,
                          cutoff_hz=out.cutoff, shimmy_frequency_hz=out.shimmy_frequency)
        if self._est is not None:
            values["alarm_level"] = [int(a) for a in self._est.alarm_level]
        arr = DiagnosticArray()
        convert.diagnostics_stamp(arr)
        level = "OK" if out is not None else "WARN"
        msg = "commanding" if out is not None else "waiting for /chassis/body_state"
        notes = []
        if per["friction_limited"]:
            notes.append(f"yaw-rate demand limited by friction in {per['friction_limited']} control periods "
                         f"(|r_d| <= {out.yaw_rate_limit if out is not None else math.nan:.4g} rad/s)")
        if per["refused"]:
            notes.append(f"{per['refused']} /cmd_vel refused (not finite)")
        if per["clamped"]:
            notes.append(f"{per['clamped']} /cmd_vel clamped to max_yaw_rate")
        if notes:
            level = "WARN"
            msg += "; " + "; ".join(notes)
        if self._est is not None and np.any(self._est.alarm_level >= 2):
            msg += "; feedback reduced on wheels in shimmy alarm"
        self._period = {k: 0 for k in per}
        arr.status = [convert.diagnostic_status(NODE_NAME, level, msg, values)]
        self.pub_diag.publish(arr)


def build_parser() -> argparse.ArgumentParser:
    epilog = (
        "Topics (namespace-relative except /diagnostics: -r __ns:=/car2 gives /car2/cmd_vel ...):\n"
        "  /cmd_vel            (geometry_msgs/msg/Twist, subscribed: angular.z = yaw-rate demand)\n"
        "  /chassis/body_state (shimmy_msgs/msg/BodyState, subscribed)\n"
        "  /shimmy/estimate    (shimmy_msgs/msg/ShimmyEstimate, subscribed)\n"
        "  /steering/command   (shimmy_msgs/msg/SteeringCommand, published at `rate` of body-state time)\n"
        "  /diagnostics        (diagnostic_msgs/msg/DiagnosticArray, every diagnostics_period of wall time, "
        "stamped with wall time)\n"
        f"QoS: /chassis/body_state {qos_text(INPUT_QOS)}; all others {qos_text(QOS)}.\n"
        "\nParameters:\n" + parameter_table(NODE_SPECS)
    )
    ap = argparse.ArgumentParser(prog=NODE_NAME, description="Steer-by-wire controller (ROS 2 node): "
                                 "yaw-rate / lane-keeping law with shimmy-aware shaping.",
                                 epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=MODES, help="mode")
    ap.add_argument("--rate", type=float, help="rate [Hz]")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(NODE_NAME, argv, build_parser(), lambda a: SteerByWire(
        overrides_from_args({"mode": a.mode, "rate": a.rate})),
        lockstep.follower_loop(lambda node: node.busy_subscriptions()))


if __name__ == "__main__":
    import sys

    sys.exit(main())

