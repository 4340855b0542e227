"""shimmy_estimator: online per-wheel shimmy estimate from the wheel states (thin layer over
:class:`shimmy_ros.core.signals.ShimmyEstimator`).

Every ``/chassis/wheel_states`` message adds one sample (header stamp, steer angle per wheel) to
the sliding window; that is all the callback does (a few microseconds, so 1 kHz input leaves no
backlog). The estimate — mean |peak| of the steer angle over the window (paper Eq. 24),
dominant frequency (FFT), envelope trend, alarm level with hysteresis — is computed only when the
stamps cross the next multiple of ``1/publish_rate`` and published on ``/shimmy/estimate``
stamped with the newest sample's time. The node therefore runs in the time base of the data
(simulation time) and needs neither ``/clock`` nor ``use_sim_time``; stamps going back (a restarted
simulation) restart the window. Detection delay: see docs/nodes.md (measured by
tests/test_nodes_logic.py::test_estimator_detection_delay).
"""

from __future__ import annotations

import argparse
import math
import struct
import time
from collections.abc import Mapping, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from shimmy_msgs.msg import ShimmyEstimate, WheelStates

from shimmy_ros.core.params import WHEELS, ParamSpec
from shimmy_ros.core.signals import ALARM_SHIMMY, ALARM_WARN, FREQUENCY_MAX, FREQUENCY_MIN, ShimmyEstimator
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

NODE_NAME = "shimmy_estimator"
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
# The input may be fast (1 kHz): a deep reader queue (1 s at 1 kHz) rides out scheduling stalls
# without losing samples (a lost sample would make the window non-uniform in time).
INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
ALARM_NAMES = ("OK", "WARN", "SHIMMY")
_STEER_ANGLE = struct.Struct("<4d")  # WheelStates after the header: steer_angle

NODE_SPECS: tuple[ParamSpec, ...] = (
    node_spec("publish_rate", 10.0, "Hz", "rate of /shimmy/estimate in the time base of the wheel-state "
              "stamps (simulation time)", 0.01, 1000.0),
    node_spec("window", 2.0, "s", "length of the sliding window", 0.0, 60.0, lo_open=True),
    node_spec("warn_amplitude", 0.005, "rad", "amplitude that raises the WARN alarm", 0.0, 1.0, lo_open=True),
    node_spec("shimmy_amplitude", 0.02, "rad", "amplitude that raises the SHIMMY alarm", 0.0, 1.0,
              lo_open=True),
    node_spec("hysteresis", 0.8, "", "an alarm clears below this fraction of its raise threshold", 0.0, 1.0,
              lo_open=True),
    node_spec("trend_threshold", 0.05, "1/s", "growth rate of ln(peak amplitude) below which (in magnitude) the "
              "trend is steady", 0.0, 100.0),
    node_spec("frequency_min", FREQUENCY_MIN, "Hz", "lower end of the plausible band: an oscillation below it "
              "(or with fewer than 2 cycles in the window) is reported as none (frequency 0)", 0.0, 1000.0,
              lo_open=True),
    node_spec("frequency_max", FREQUENCY_MAX, "Hz", "upper end of the plausible band (at most 0.4 x the sample "
              "rate is used)", 0.0, 1000.0, lo_open=True),
    node_spec("alarm_dwell", 1.0, "s", "an alarm is lowered only after its amplitude stayed below the release "
              "level this long (data time); raising is immediate", 0.0, 60.0),
    node_spec("diagnostics_period", 1.0, "s", "wall-clock period of /diagnostics", 0.01, 60.0),
    node_spec("body_frame", "base_link", "", "frame_id of /shimmy/estimate", kind="str", runtime=False),
)


def build(values: Mapping[str, Any]) -> dict[str, Any]:
    from shimmy_ros.core.errors import ConfigError

    v = dict(values)
    if v["frequency_min"] >= v["frequency_max"]:
        raise ConfigError(f"frequency_min = {v['frequency_min']!r} Hz must be below frequency_max = "
                          f"{v['frequency_max']!r} Hz")
    if v["warn_amplitude"] > v["shimmy_amplitude"]:
        raise ConfigError(f"warn_amplitude = {v['warn_amplitude']!r} rad must not exceed shimmy_amplitude = "
                          f"{v['shimmy_amplitude']!r} rad")
    return v


def make_estimator(v: Mapping[str, Any]) -> ShimmyEstimator:
    return ShimmyEstimator(window=v["window"], warn_amplitude=v["warn_amplitude"],
                           shimmy_amplitude=v["shimmy_amplitude"], hysteresis=v["hysteresis"],
                           trend_threshold=v["trend_threshold"], frequency_min=v["frequency_min"],
                           frequency_max=v["frequency_max"], alarm_dwell=v["alarm_dwell"])


class ShimmyEstimatorNode(ParameterNode):
    def __init__(self, overrides: Sequence[Parameter] = (), context: Context | None = None) -> None:
        super().__init__(NODE_NAME, parameter_overrides=overrides, context=context)
        self.params = NodeParameters(self, NODE_SPECS, build, self._on_change)
        self.v: dict[str, Any] = self.params.declare()
        self.est = make_estimator(self.v)
        self.pub = self.create_publisher(ShimmyEstimate, "shimmy/estimate", QOS)
        # lock-step fast mode: ~/step_ack after each estimate, granting up to the next one
        self.step_ack = lockstep.FollowerAck(self)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", QOS)
        # wheel states stay serialized (stamp and steer angles are read from the CDR); FollowerLoop
        # and Drain take them without an executor pass each
        wheels = lockstep.Drain(self._on_wheels_raw)
        self.sub_wheels = wheels.sub = self.create_subscription(WheelStates, "chassis/wheel_states", wheels,
                                                                INPUT_QOS, raw=True)
        self._diag_timer = self.create_timer(self.v["diagnostics_period"], self._diagnostics,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.received = 0
        self.published = 0
        self.time_jumps = 0
        self.missing = 0
        self._t_last: float | None = None
        self._dt_min = math.inf
        self._gap: tuple[float, int] | None = None  # (spacing, samples it would miss), not yet counted
        self._next_pub = -math.inf
        self._levels = [0, 0, 0, 0]
        self._compute_s = 0.0
        self._compute_max = 0.0
        self._computes = 0
        self.last: ShimmyEstimate | None = None
        self.get_logger().info(
            f"ready: window {self.v['window']:g} s, estimate at {self.v['publish_rate']:g} Hz (data time), "
            f"alarms WARN >= {self.v['warn_amplitude']:g} rad, SHIMMY >= {self.v['shimmy_amplitude']:g} rad "
            f"(release at x{self.v['hysteresis']:g})")

    def _on_change(self, changed: dict[str, Any], v: dict[str, Any]) -> None:
        self.v = v
        if any(k in changed for k in ("window", "warn_amplitude", "shimmy_amplitude", "hysteresis",
                                      "trend_threshold", "frequency_min", "frequency_max", "alarm_dwell")):
            t, x = self.est.samples()
            self.est = make_estimator(v)  # alarms restart at OK; the samples are kept
            for ti, xi in zip(t, x, strict=True):
                self.est.add(float(ti), xi)
        if "publish_rate" in changed:
            self._next_pub = -math.inf
        if "diagnostics_period" in changed:
            self._diag_timer.cancel()
            self._diag_timer = self.create_timer(v["diagnostics_period"], self._diagnostics,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    def busy_subscriptions(self) -> list[Any]:
        """What :class:`~shimmy_ros.nodes.lockstep.FollowerLoop` serves from its own wait set."""
        return [self.sub_wheels]

    def _on_wheels_raw(self, data: bytes) -> None:
        """A serialized wheel state: stamp and steer angles read straight from the CDR; a message in
        another encoding is deserialized."""
        head = lockstep.cdr_header(data)
        if head is None or len(data) < head[2] + _STEER_ANGLE.size:
            self._on_wheels(deserialize_message(data, WheelStates))
            return
        sec, nsec, off = head
        self._sample(sec + 1e-9 * nsec, sec * 1_000_000_000 + nsec, _STEER_ANGLE.unpack_from(data, off))

    def _on_wheels(self, msg: WheelStates) -> None:
        stamp = msg.header.stamp
        self._sample(convert.stamp_to_seconds(stamp), stamp.sec * 1_000_000_000 + stamp.nanosec, msg.steer_angle)

    def _sample(self, t: float, stamp_ns: int, steer_angle: Any) -> None:
        last = self._t_last
        if last is not None:
            dt = t - last
            if dt < 0.0:
                self.time_jumps += 1
                self._next_pub = -math.inf
                self._dt_min = math.inf
                self.get_logger().info(f"wheel-state time went back ({last:.3f} -> {t:.3f} s): window restarted")
            elif dt > 0.0:
                gap, self._gap = self._gap, None
                if gap is not None:  # a longer spacing that holds is a new input rate, not a loss
                    if abs(dt - gap[0]) <= 0.01 * gap[0]:
                        self._dt_min = dt
                    else:
                        self.missing += gap[1]
                if dt < self._dt_min:
                    self._dt_min = dt
                elif dt > 1.5 * self._dt_min:  # counted with the next sample (see above)
                    self._gap = (dt, int(round(dt / self._dt_min)) - 1)
        self._t_last = t
        self.est.add(t, steer_angle)
        self.received += 1
        published = t >= self._next_pub
        if published:
            self._publish(t)
            rate = self.v["publish_rate"]
            self._next_pub = (math.floor(t * rate + 1e-9) + 1) / rate
        self.step_ack.handled(stamp_ns, self._next_pub, output=published)

    def _publish(self, t: float) -> None:
        c0 = time.perf_counter()
        estimates = self.est.estimate()
        msg = convert.estimate_msg(t, self.est.window, estimates, self.v["body_frame"])
        self.pub.publish(msg)
        c = time.perf_counter() - c0
        self._compute_s += c
        self._compute_max = max(self._compute_max, c)
        self._computes += 1
        self.published += 1
        self.last = msg
        for i, (e, level) in enumerate(estimates):
            if level != self._levels[i]:
                text = (f"{WHEELS[i]}: alarm {ALARM_NAMES[self._levels[i]]} -> {ALARM_NAMES[level]} at t = "
                        f"{t:.3f} s (amplitude {e.amplitude:.4g} rad, {e.frequency:.3g} Hz)")
                if level > self._levels[i]:
                    self.get_logger().warning(text)
                else:
                    self.get_logger().info(text)
                self._levels[i] = level

    def _diagnostics(self) -> None:
        worst = max(self._levels)
        level = "ERROR" if worst >= ALARM_SHIMMY else "WARN" if worst >= ALARM_WARN else "OK"
        wheels = [f"{w}:{ALARM_NAMES[a]}" for w, a in zip(WHEELS, self._levels, strict=True)]
        values: dict[str, Any] = {
            "received": self.received, "published": self.published, "missing_samples": self.missing,
            "time_jumps": self.time_jumps, "samples_in_window": len(self.est.samples()[0]),
            "newest_stamp": self._t_last if self._t_last is not None else "none",
            "compute_mean_ms": 1e3 * self._compute_s / self._computes if self._computes else 0.0,
            "compute_max_ms": 1e3 * self._compute_max, "alarms": " ".join(wheels),
        }
        if self.last is not None:
            values["amplitude"] = list(self.last.amplitude)
            values["frequency"] = list(self.last.frequency)
        msg = "no wheel states yet" if self._t_last is None else "alarms " + " ".join(wheels)
        values["sim_time"] = values["newest_stamp"]
        arr = DiagnosticArray()
        convert.diagnostics_stamp(arr)
        arr.status = [convert.diagnostic_status(NODE_NAME, level, msg, values)]
        self.pub_diag.publish(arr)
        self._compute_max = 0.0


def build_parser() -> argparse.ArgumentParser:
    epilog = (
        "Topics (namespace-relative except /diagnostics: -r __ns:=/car2 gives /car2/chassis/wheel_states ...):\n"
        f"  /chassis/wheel_states  (shimmy_msgs/msg/WheelStates, subscribed, {qos_text(INPUT_QOS)})\n"
        f"  /shimmy/estimate       (shimmy_msgs/msg/ShimmyEstimate, {qos_text(QOS)}, rate: publish_rate "
        "of the data time)\n"
        f"  /diagnostics           (diagnostic_msgs/msg/DiagnosticArray, {qos_text(QOS)}, every "
        "diagnostics_period of wall time, stamped with wall time)\n"
        "\nParameters (all may be set while running):\n" + parameter_table(NODE_SPECS)
    )
    ap = argparse.ArgumentParser(prog=NODE_NAME, description="Online per-wheel shimmy estimator (ROS 2 node).",
                                 epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--publish-rate", type=float, help="publish_rate [Hz]")
    ap.add_argument("--window", type=float, help="window [s]")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(NODE_NAME, argv, build_parser(), lambda a: ShimmyEstimatorNode(
        overrides_from_args({"publish_rate": a.publish_rate, "window": a.window})),
        lockstep.follower_loop(lambda node: node.busy_subscriptions()))


if __name__ == "__main__":
    import sys

    sys.exit(main())
