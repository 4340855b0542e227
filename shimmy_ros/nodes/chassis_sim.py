"""chassis_sim: the full-vehicle shimmy simulation as a ROS 2 node (thin layer over the core).

The node owns the simulation time. It integrates the full vehicle with NES
(:class:`~shimmy_ros.core.integrate.VehicleStepper`, fixed-step RK4 at ``simulation.dt``) in
cycles of one publish period (``round(1 / (publish_rate · dt))`` steps), publishes the state
stamped with the simulation time (the geometry_msgs mirrors ``/chassis/pose``, ``/chassis/twist``
and ``/tf`` with every ``round(publish_rate / pose_rate)``-th state), and ``/clock``:

* ``mode: realtime`` — cycles follow a monotonic-clock deadline schedule ``t0 + k·period`` (no
  drift); between cycles the executor serves subscriptions, services and parameters until the
  next deadline. A cycle later than its deadline by more than one period is an *overrun*; when
  the node falls more than 0.25 s behind, the schedule is re-anchored (a *resync*), i.e. the
  simulation runs slower than real time instead of bursting.
* ``mode: fast`` — no timers: the loop advances and publishes as fast as possible or capped at
  ``max_real_time_factor``; steering commands are taken from their subscription every cycle, the
  other callbacks (services, parameters, events) run every 10 ms of wall time (``FAST_SERVE_PERIOD``).

Steering command (``/steering/command``) policy, see :class:`~shimmy_ros.core.steering.CommandGate`:
non-finite or ``|δ| > steer_limit`` commands are refused, counted, logged and reported on
``/diagnostics``; a command older than ``command_timeout`` (simulation seconds since reception)
is *stale* and the reference ramps to 0 at ``stale_ramp_rate``. Services: ``~/reset`` puts the
state back to the initial state (simulation time continues, steering command and counters are
kept); ``~/kick`` adds to one wheel's steer angle and rate (the NES mass moves with the wheel frame,
so the NES stroke is unchanged). Numerical failure (non-finite or ``|θ| > divergence_limit``) is
never published: the node logs it, reports it on ``/diagnostics`` (ERROR) and restarts from the
initial state at the same simulation time.
"""

from __future__ import annotations

import argparse
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import Executor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import MessageInfo
from rosgraph_msgs.msg import Clock
from shimmy_msgs.msg import BodyState, NesStates, SteeringCommand, WheelStates
from shimmy_msgs.srv import Kick
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from shimmy_ros.core.errors import ConfigError, KickRefused
from shimmy_ros.core.integrate import VehicleStepper
from shimmy_ros.core.params import SCHEMA, SPEC, WHEELS, Config, ParamSpec, default_config
from shimmy_ros.core.steering import CommandGate
from shimmy_ros.core.validity import POLICIES, Validity, ValidityChecker, ValidityMonitor, ValidityReport
from shimmy_ros.core.vehicle import VehicleSim
from shimmy_ros.nodes import convert, lockstep
from shimmy_ros.nodes.command_link import COMMAND_QUEUE_DEPTH, CommandLink, duplicate_text, other_publishers
from shimmy_ros.nodes.lifecycle import StopFlag, run_node, spin_ready
from shimmy_ros.nodes.parameters import (
    NodeParameters,
    ParameterNode,
    node_spec,
    overrides_from_args,
    parameter_table,
)
from shimmy_ros.nodes.qos import qos_text

NODE_NAME = "chassis_sim"
MODES = ("realtime", "fast")
SYNC_MODES = ("lockstep", "free")
# Rates the loop can run: at 1 Hz and the smallest simulation.dt (1e-5 s) one period is 1e5 steps
# (≈ 0.1 s of computation, so a parameter change or a signal is served within that); above
# 1/simulation.dt a period would be shorter than one step (refused by build()).
MIN_RATE = 1.0
MAX_RATE = 2000.0
MIN_CAP = 0.01  # smallest max_real_time_factor other than 0 (no cap)

NODE_SPECS: tuple[ParamSpec, ...] = (
    node_spec("mode", "realtime", "", "'realtime': paced to the wall clock; 'fast': as fast as possible "
              "(or up to max_real_time_factor)", kind="choice", choices=MODES, runtime=False),
    node_spec("publish_rate", 200.0, "Hz", "rate (simulation time) of the state topics (wheel, NES, body), at most "
              "1/simulation.dt; rounded to a whole number of integration steps", MIN_RATE, MAX_RATE),
    node_spec("pose_rate", 50.0, "Hz", "rate (simulation time) of the geometry_msgs mirror topics /chassis/pose, "
              "/chassis/twist and /tf (RViz, Foxglove need no more; the shimmy_msgs state topics carry the same "
              "values at publish_rate): every round(publish_rate / pose_rate)-th state, at most every state",
              MIN_RATE, MAX_RATE),
    node_spec("clock_rate", 200.0, "Hz", "rate (simulation time) of /clock, at most 1/simulation.dt; rounded to a "
              "whole number of integration steps", MIN_RATE, MAX_RATE),
    node_spec("max_real_time_factor", 0.0, "", "fast mode: cap on simulated/wall time (0: no cap; a cap is at "
              "least 0.01)", 0.0, 1e6),
    node_spec("sync", "lockstep", "", "fast mode: 'lockstep': advance a period only when every follower "
              "(a node publishing shimmy_msgs/StepAck on ~/step_ack) has acknowledged the previous one and "
              "the controller's command for it has arrived; 'free': free-running", kind="choice",
              choices=SYNC_MODES, runtime=False),
    node_spec("command_timeout", 0.5, "s", "a steering command older than this (simulation time since "
              "reception) is stale: the reference ramps to 0", 0.0, 1e4, lo_open=True),
    node_spec("steer_limit", 0.35, "rad", "steering commands with an absolute reference above this are refused",
              0.0, 1.0, lo_open=True),
    node_spec("stale_ramp_rate", 0.2, "rad/s", "rate at which a stale reference ramps to 0", 0.0, 100.0,
              lo_open=True),
    node_spec("diagnostics_period", 1.0, "s", "wall-clock period of /diagnostics", 0.01, 60.0),
    node_spec("duration", 0.0, "s", "stop after this much simulation time (0: run until stopped)", 0.0, 1e7,
              runtime=False),
    node_spec("wait_for_subscribers", 0, "", "before the first step, wait until this many nodes subscribe to the "
              "state topics (all matched), e.g. 3 for estimator, steer_by_wire and recorder", 0, 100, kind="int",
              runtime=False),
    node_spec("wait_timeout", 10.0, "s", "longest wait for wait_for_subscribers (wall clock); then start anyway",
              0.0, 3600.0, runtime=False),
    node_spec("world_frame", "world", "", "frame_id of the pose (and of body_state)", kind="str",
              runtime=False),
    node_spec("body_frame", "base_link", "", "frame_id of the body-frame twist and of the wheel/NES states",
              kind="str", runtime=False),
    node_spec("allow_other_publishers", False, "", "false: refuse to start (exit 2) when another node already "
              "publishes the state topics or /clock (a second simulation on the ROS domain would interleave its "
              "states), and report one that appears later as an ERROR on /diagnostics; true: report only, for "
              "deliberate multi-vehicle set-ups (each vehicle in its own namespace, -r __ns:=/car1: its topics "
              "are then /car1/chassis/..., /clock stays global)", kind="bool", runtime=False),
    node_spec("validity_policy", "continue", "", "when the state loses lateral stability or leaves the model's "
              "range of validity (BodyState.status SLIDING/INVALID): 'continue' (report only), 'hold' (freeze "
              "the state until ~/reset), 'reset_after' (initial state after validity_reset_delay)", kind="choice",
              choices=POLICIES),
    node_spec("validity_reset_delay", 2.0, "s", "validity_policy reset_after: simulation time in SLIDING/INVALID "
              "before the reset", 0.0, 1e4),
)
ALL_SPECS = SCHEMA + NODE_SPECS

# Sensor-like state: reliable, keep-all, volatile. Reliable so that the recorder gets every
# message; keep-all so that a reliable writer never drops a sample a slow reader has not yet
# acknowledged: in fast mode, keep-all reliable subscribers (the recorder) pace the simulation
# instead of losing messages. Best-effort and keep-last subscribers (viewers) match too.
STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
# Commands: a deeper reader queue, so that a stall of the loop loses none (each is validated).
# Messages lost before the node (queue overflow, publisher history, malformed payloads) are counted
# by nodes/command_link.py (publisher sequence gaps, lost-sample events, own deserialization).
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=COMMAND_QUEUE_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# Lock-step fast mode: keep-last (deep) instead of keep-all. The followers' acks bound how far any
# of them lags (a few grants), so nothing they have not received is overwritten (a non-following
# reader, e.g. a test probe, may lag 5000 samples); and a reader whose
# process died (it stays matched until its DDS lease ends, 20 s) cannot fill a keep-all history,
# which makes publish() fail after 5000 samples.
LOCKSTEP_STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
# /clock: reliable publisher (matches rclpy's best-effort clock subscription and reliable recorders).
CLOCK_QOS = STATE_QOS
# /tf: what tf2's TransformBroadcaster uses (reliable, keep-last 100, volatile).
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

TOPICS = (
    ("/chassis/wheel_states", "shimmy_msgs/msg/WheelStates", "publish_rate"),
    ("/chassis/nes_states", "shimmy_msgs/msg/NesStates", "publish_rate"),
    ("/chassis/body_state", "shimmy_msgs/msg/BodyState", "publish_rate"),
    ("/chassis/pose", "geometry_msgs/msg/PoseStamped", "pose_rate"),
    ("/chassis/twist", "geometry_msgs/msg/TwistStamped", "pose_rate"),
    ("/tf", "tf2_msgs/msg/TFMessage", "pose_rate"),
    ("/clock", "rosgraph_msgs/msg/Clock", "clock_rate"),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "1/diagnostics_period (wall clock) and at once on "
     "a validity change"),
)
MAX_LAG = 0.25  # s behind schedule before a real-time resync
FAST_SPIN_PERIOD = 2e-3  # s of wall time: longest single wait of the lock-step wait loop
# fast mode: s of wall time between executor passes (services, parameters, QoS events) while the
# simulation runs; steering commands and acks are taken straight from their subscriptions every
# cycle / wait (an executor pass costs ≈ 0.1 ms of Python, half the cost of a 200 Hz cycle)
FAST_SERVE_PERIOD = 10e-3
DISCOVER_PERIOD = 0.5  # s of wall time between graph queries for new followers' ack topics
WAIT_SETTLE = 0.5  # s the wait_for_subscribers condition must hold before the start
DUPLICATE_SETTLE = 1.5  # s of wall time the start-up looks for another simulation on the domain


@dataclass(frozen=True)
class SimSettings:
    """Node-level settings (everything that is not a model key)."""

    mode: str
    sync: str
    publish_rate: float
    pose_rate: float
    clock_rate: float
    max_real_time_factor: float
    command_timeout: float
    steer_limit: float
    stale_ramp_rate: float
    diagnostics_period: float
    duration: float
    wait_for_subscribers: int
    wait_timeout: float
    world_frame: str
    body_frame: str
    allow_other_publishers: bool
    validity_policy: str
    validity_reset_delay: float
    steps_per_publish: int
    steps_per_clock: int
    pose_every: int  # /chassis/pose, /chassis/twist, /tf with every pose_every-th state publication


def build(values: Mapping[str, Any]) -> tuple[Config, SimSettings]:
    """Validate a complete parameter set through the core; raises ConfigError (no side effects)."""
    cfg = default_config().replace(**{k: v for k, v in values.items() if k in SPEC})
    dt = cfg.simulation.dt
    node = {s.key: values[s.key] for s in NODE_SPECS}
    for key in ("publish_rate", "clock_rate"):
        if node[key] * dt > 1.0 + 1e-9:
            raise ConfigError(f"{key} = {node[key]!r} is above 1/simulation.dt = {1.0 / dt:g} Hz: "
                              f"allowed [{MIN_RATE:g}, {min(MAX_RATE, 1.0 / dt):g}] Hz")
    cap = node["max_real_time_factor"]
    if 0.0 < cap < MIN_CAP:
        raise ConfigError(f"max_real_time_factor = {cap!r} is too small a cap: allowed 0 (no cap) or "
                          f"[{MIN_CAP:g}, 1e+06]")
    spp = max(1, round(1.0 / (node["publish_rate"] * dt)))
    spc = max(1, round(1.0 / (node["clock_rate"] * dt)))
    every = max(1, round(1.0 / (spp * dt * node["pose_rate"])))
    return cfg, SimSettings(steps_per_publish=spp, steps_per_clock=spc, pose_every=every, **node)


class ChassisSim(ParameterNode):
    def __init__(self, overrides: Sequence[Parameter] = (), context: Context | None = None) -> None:
        super().__init__(NODE_NAME, parameter_overrides=overrides, context=context)
        self.params = NodeParameters(self, ALL_SPECS, build, self._on_change)
        self.cfg, self.st = self.params.declare()
        cfg, st = self.cfg, self.st
        self.vehicle = VehicleSim(cfg)  # state, kick, reset, parameter swap, recovery (core)
        self.gate = CommandGate(st.steer_limit, st.command_timeout, st.stale_ramp_rate)
        # range of validity / lateral stability of the state and the policy (core/validity.py)
        self.validity = ValidityMonitor(ValidityChecker.from_config(cfg), st.validity_policy,
                                        st.validity_reset_delay)
        self._validity: ValidityReport | None = None
        self._warm_up()

        # The hot publishers get no QoS-event handlers: each one would add two entities to every
        # executor wait set (the dominant cost of a spin in fast mode). Their QoS (reliable,
        # volatile, keep-last) is compatible with every subscriber QoS except transient-local.
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        state_qos = LOCKSTEP_STATE_QOS if st.mode == "fast" and st.sync == "lockstep" else STATE_QOS
        self.pub_wheels = self.create_publisher(WheelStates, "chassis/wheel_states", state_qos,
                                                event_callbacks=quiet)
        self.pub_nes = self.create_publisher(NesStates, "chassis/nes_states", state_qos, event_callbacks=quiet)
        self.pub_body = self.create_publisher(BodyState, "chassis/body_state", state_qos, event_callbacks=quiet)
        self.pub_pose = self.create_publisher(PoseStamped, "chassis/pose", state_qos, event_callbacks=quiet)
        self.pub_twist = self.create_publisher(TwistStamped, "chassis/twist", state_qos, event_callbacks=quiet)
        self.pub_clock = self.create_publisher(Clock, "/clock", state_qos, event_callbacks=quiet)
        self.pub_tf = self.create_publisher(TFMessage, "/tf", TF_QOS, event_callbacks=quiet)
        self._state_pubs = (self.pub_wheels, self.pub_nes, self.pub_body, self.pub_pose, self.pub_twist)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", STATE_QOS)
        # raw: the node deserializes (nodes/command_link.py), so malformed payloads and lost messages
        # are counted instead of being dropped inside rmw without a trace
        self.cmd_link = CommandLink(SteeringCommand)
        self._cmd_sub = self.create_subscription(
            SteeringCommand, "steering/command", self._on_command_raw, COMMAND_QOS, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=self.cmd_link.on_message_lost))
        self._other_publishers: dict[str, list[str]] = {}
        # lock-step: the followers' acks (one subscription per ~/step_ack topic), see nodes/lockstep.py
        self.hub = lockstep.AckHub(self, self._log_lockstep)
        self._lockstep = st.mode == "fast" and st.sync == "lockstep"
        self.lockstep_waits = 0
        self.lockstep_wait_s = 0.0  # wall time spent waiting for followers
        self.lockstep_held_by: dict[str, int] = {}  # follower -> wait passes it held
        self._next_spin = 0.0  # monotonic time of the next executor pass (fast mode)
        self._next_discover = 0.0  # monotonic time of the next graph query for ack topics (lock-step)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(Kick, "~/kick", self._on_kick)

        self.encoder = convert.StateEncoder(self.st.world_frame, self.st.body_frame)

        # statistics
        self.cycles = 0
        self._states_published = 0  # state publications so far (the mirror topics go with every pose_every-th)
        self.overruns = 0
        self.resyncs = 0
        self._period_recoveries = 0
        self._period_overruns = 0
        self._period_refused = 0
        self._pub_times: deque[float] = deque(maxlen=4096)
        self._diag_wall = time.monotonic()
        self._diag_sim = 0.0
        self._diag_cpu = time.process_time()
        self._next_diag = self._diag_wall + st.diagnostics_period
        self._reschedule = True
        self._next_state = self.vehicle.steps + st.steps_per_publish  # step counts of the next publications
        self._next_clock = self.vehicle.steps + st.steps_per_clock
        self._last_stale = False
        self.done = False
        self.get_logger().info(self._summary())

    # -- helpers -------------------------------------------------------------------------------
    def _warm_up(self) -> None:
        """Load the compiled kernels (numba cache) before the first timed cycle."""
        t0 = time.perf_counter()
        probe = VehicleSim(self.cfg)
        probe.advance(1)
        probe.outputs()
        self.get_logger().debug(f"kernels ready in {time.perf_counter() - t0:.2f} s")

    def _summary(self) -> str:
        cfg, st = self.cfg, self.st
        nes = " ".join(f"{w}:{'on' if e else 'off'}" for w, e in zip(WHEELS, self.nes_enabled(), strict=True))
        rate = 1.0 / (st.steps_per_publish * cfg.simulation.dt)
        cap = f", cap {st.max_real_time_factor:g}x" if st.mode == "fast" and st.max_real_time_factor else ""
        return (f"ready: mode {st.mode}{cap}, u = {self.vehicle.speed:g} m/s, dt = {cfg.simulation.dt * 1e3:g} ms, "
                f"state topics at {rate:g} Hz ({st.steps_per_publish} steps), pose/twist/tf at "
                f"{rate / st.pose_every:g} Hz, /clock at "
                f"{1.0 / (st.steps_per_clock * cfg.simulation.dt):g} Hz, NES {nes}, "
                f"initial steer angle {list(cfg.simulation.initial_steer_angle)} rad"
                + (f", duration {st.duration:g} s" if st.duration else ""))

    def nes_enabled(self) -> list[bool]:
        return list(self.vehicle.nes_enabled)

    @property
    def sim_time(self) -> float:
        return self.vehicle.time

    @property
    def stepper(self) -> VehicleStepper:
        """The integrator under :attr:`vehicle` (raw state/parameter vectors, for tests)."""
        return self.vehicle.stepper

    @property
    def recoveries(self) -> int:
        return self.vehicle.recoveries

    @property
    def last_failure(self) -> str:
        return self.vehicle.last_failure

    @property
    def resets(self) -> int:
        return self.vehicle.resets

    @property
    def kicks(self) -> int:
        return self.vehicle.kicks

    # -- parameters ----------------------------------------------------------------------------
    def _on_change(self, changed: dict[str, Any], built: tuple[Config, SimSettings]) -> None:
        cfg, st = built
        if any(k in SPEC for k in changed):
            self.vehicle.apply_config(cfg)  # keeps the steering reference and untouched NES flags
            self.validity.checker.configure(cfg)
        self.validity.policy, self.validity.reset_delay = st.validity_policy, st.validity_reset_delay
        self.gate.steer_limit = st.steer_limit
        self.gate.timeout = st.command_timeout
        self.gate.ramp_rate = st.stale_ramp_rate
        if abs(self.gate.current).max(initial=0.0) > st.steer_limit:
            self.gate.current = np.clip(self.gate.current, -st.steer_limit, st.steer_limit)
        if (st.steps_per_publish, st.steps_per_clock, st.max_real_time_factor) != \
                (self.st.steps_per_publish, self.st.steps_per_clock, self.st.max_real_time_factor):
            # a new rate takes effect with the next cycle: the next publication is due at most one
            # new period from now, and the real-time schedule is re-anchored
            steps = self.vehicle.steps
            self._next_state = min(self._next_state, steps + st.steps_per_publish)
            self._next_clock = min(self._next_clock, steps + st.steps_per_clock)
            self._reschedule = True
        self.cfg, self.st = cfg, st

    # -- subscriptions and services -----------------------------------------------------------
    def _on_command_raw(self, data: bytes, info: MessageInfo) -> None:
        """The subscription's callback: count what was lost or malformed, then :meth:`_on_command`."""
        msg = self.cmd_link.decode(data, info)
        if msg is None:
            self.get_logger().warning(f"malformed steering command dropped ({self.cmd_link.malformed} so far): "
                                      f"{self.cmd_link.last_malformed}", throttle_duration_sec=1.0)
            return
        self._on_command(msg)

    def _on_command(self, msg: SteeringCommand) -> None:
        self.hub.barrier.command(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        refusal = self.gate.offer(self.sim_time, msg.steer_reference)
        if refusal is not None:
            self._period_refused += 1
            self.get_logger().warning(f"steering command refused ({self.gate.refused} so far): {refusal.text}",
                                      throttle_duration_sec=1.0)
            return
        if self._last_stale:
            self._last_stale = False
            self.get_logger().info(f"steering command fresh again at t = {self.sim_time:.3f} s")

    def _on_reset(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        self.vehicle.reset()
        self.validity.after_reset(self.sim_time)
        resp.success = True
        resp.message = (f"state reset to the initial state at t = {self.sim_time:.4f} s "
                        "(simulation time continues)")
        self.get_logger().info(resp.message)
        return resp

    def _on_kick(self, req: Kick.Request, resp: Kick.Response) -> Kick.Response:
        try:
            resp.message = self.vehicle.kick(req.wheel, req.d_steer_angle, req.d_steer_rate).message
            resp.success = True
        except KickRefused as err:
            resp.success, resp.message = False, str(err)
        if resp.success:
            self.get_logger().info(resp.message)
        else:
            self.get_logger().warning("kick refused: " + resp.message)
        return resp

    # -- simulation ----------------------------------------------------------------------------
    def _note_recoveries(self, n: int) -> None:
        """Log and count ``n`` recoveries the vehicle just made (policy in core/vehicle.py)."""
        if n:
            self._period_recoveries += n
            self.get_logger().error(f"numerical failure: {self.vehicle.last_failure}"
                                    + (f" ({n} in this cycle)" if n > 1 else ""))

    def cycle(self) -> bool:
        """One cycle: apply the steering reference, integrate to the next publication that is due
        (state topics every ``steps_per_publish`` steps, /clock every ``steps_per_clock``), publish
        what is due. Returns whether the state topics were published."""
        v = self.vehicle
        t = v.time
        ref = self.gate.update(t)
        if self.gate.stale and not self._last_stale:
            self._last_stale = True
            self.get_logger().warning(
                f"steering command stale at t = {t:.3f} s (none valid for {self.gate.timeout:g} s): "
                f"reference ramps to 0 at {self.gate.ramp_rate:g} rad/s")
        v.set_reference(ref)
        n = max(1, min(self._next_state, self._next_clock) - v.steps)
        if self.validity.held:
            v.hold(n)  # validity_policy hold: the state is frozen, the time goes on
        else:
            self._note_recoveries(v.advance(n))
        states = v.steps >= self._next_state
        clock = v.steps >= self._next_clock
        if states:
            self.cycles += 1
            self._next_state = v.steps + self.st.steps_per_publish
        if clock:
            self._next_clock = v.steps + self.st.steps_per_clock
        self._publish(states=states, clock=clock)
        if self.st.duration and v.time >= self.st.duration - 1e-12:
            self.done = True
        return states

    def _publish(self, states: bool = True, clock: bool = True) -> None:
        v = self.vehicle
        if not states:
            if clock:
                self.pub_clock.publish(convert.clock_msg(v.time))
            return
        status = self._check_validity(v.time)  # (may reset the state: validity_policy reset_after)
        n_rec = v.recoveries
        fy, fnes = v.outputs()
        self._note_recoveries(v.recoveries - n_rec)
        t = v.time
        # hand-written CDR (convert.StateEncoder): publishing bytes skips building message objects
        mirrors = self._states_published % self.st.pose_every == 0  # pose_rate (from the initial state on)
        b = self.encoder.encode(t, v.state, fy, v.steer_reference, v.nes_lever, fnes, v.nes_enabled, v.speed,
                                status, mirrors=mirrors, clock=clock)
        # the body state first: steer_by_wire computes its command from it (the lock-step round trip
        # starts while the rest is published); then the wheel states (the estimator, the recorder's acks)
        self.pub_body.publish(b["body"])
        self.pub_wheels.publish(b["wheels"])
        self._pub_times.append(time.monotonic())
        self.pub_nes.publish(b["nes"])
        if mirrors:
            self.pub_pose.publish(b["pose"])
            self.pub_twist.publish(b["twist"])
            self.pub_tf.publish(b["tf"])
        self._states_published += 1
        if clock:
            self.pub_clock.publish(b["clock"])

    def _check_validity(self, t: float) -> int:
        """Classify the state (core/validity.py), apply validity_policy, and on a change of the
        status log it and publish /diagnostics at once. Returns the BodyState.STATUS_* value."""
        v = self.vehicle
        prev = self._validity.status if self._validity is not None else Validity.VALID
        rep, action = self.validity.observe(t, v.speed, v.v_y, v.yaw_rate, v.slip_angle)
        self._validity = rep
        if rep.status != prev:
            text = f"state {prev.name} -> {rep.status.name} at t = {t:.3f} s" + (f": {rep.reason}" if rep.reason
                                                                                    else "")
            if rep.status >= Validity.SLIDING:
                self.get_logger().error(text)
            elif rep.status > prev:
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
        if action == "hold":
            self.get_logger().error(f"validity_policy hold: state frozen at t = {t:.3f} s until ~/reset")
        elif action == "reset":
            self.get_logger().error(f"validity_policy reset_after: state reset to the initial state at t = {t:.3f} s "
                                    f"after {self.validity.reset_delay:g} s in {rep.status.name}")
            v.reset()
            self.validity.after_reset(t)
        if rep.status != prev or action:
            self.publish_diagnostics(time.monotonic())  # promptly, not only every diagnostics_period
        return int(self.validity.checker.status)

    def _validity_status(self, t: float) -> Any:
        rep, mon = self._validity, self.validity
        chk = mon.checker
        values: dict[str, Any] = {
            "sim_time": t, "status": rep.status.name if rep else "VALID", "since": rep.since if rep else 0.0,
            "sideslip": rep.sideslip if rep else 0.0, "sideslip_rate": rep.sideslip_rate if rep else 0.0,
            "slip_ratio_to_peak": rep.slip_ratio if rep else 0.0,
            "lateral_demand": rep.lateral_demand if rep else 0.0, "friction_limit": chk.a_max,
            "slip_angle_peak": chk.peak.slip_angle, "policy": mon.policy, "held": mon.held,
            "policy_resets": mon.resets, "holds": mon.holds, "status_changes": chk.changes,
            **{f"entered_{k.lower()}": n for k, n in chk.counts.items() if k != "VALID"}}
        if rep is None or rep.status == Validity.VALID:
            level, msg = "OK", "inside the model's range of validity, laterally stable"
        else:
            level = rep.level
            msg = f"{rep.status.name} since t = {rep.since:.3f} s: {rep.reason}"
        if mon.held:
            msg += "; state held (validity_policy hold) until ~/reset"
        return convert.diagnostic_status(f"{NODE_NAME}: validity", level, msg, values)

    # -- diagnostics ---------------------------------------------------------------------------
    def jitter(self) -> tuple[float, float, int]:
        """(mean period, p99 |period − nominal|) [s] of the wheel-state publish times kept."""
        ts = np.fromiter(self._pub_times, float, len(self._pub_times))
        if ts.size < 3:
            return 0.0, 0.0, 0
        d = np.diff(ts)
        nominal = self.st.steps_per_publish * self.cfg.simulation.dt
        return float(d.mean()), float(np.percentile(np.abs(d - nominal), 99)), int(d.size)

    def publish_diagnostics(self, now: float) -> None:
        wall = now - self._diag_wall
        rtf = (self.sim_time - self._diag_sim) / wall if wall > 0 else 0.0
        st, g = self.st, self.gate
        t = self.sim_time
        integ_level = "ERROR" if self._period_recoveries else "OK"
        integ_msg = (f"recovered from a numerical failure: {self.last_failure}" if self._period_recoveries
                     else "integrating")
        cpu = time.process_time()
        cpu_frac = (cpu - self._diag_cpu) / wall if wall > 0 else 0.0
        self._diag_cpu = cpu
        timing: dict[str, Any] = {"mode": st.mode, "real_time_factor": rtf, "cycles": self.cycles,
                                  "cpu_percent": 100.0 * cpu_frac,
                                  "publish_rate": 1.0 / (st.steps_per_publish * self.cfg.simulation.dt),
                                  "pose_rate": 1.0 / (st.steps_per_publish * st.pose_every * self.cfg.simulation.dt),
                                  "clock_rate": 1.0 / (st.steps_per_clock * self.cfg.simulation.dt),
                                  "overruns": self.overruns, "resyncs": self.resyncs}
        if st.mode == "fast":
            timing.update(self.lockstep_status())
        timing_level, timing_msg = "OK", f"real-time factor {rtf:.3g}"
        if st.mode == "realtime":
            mean, p99, n = self.jitter()
            timing.update(publish_period_mean_ms=mean * 1e3, publish_jitter_p99_ms=p99 * 1e3, jitter_samples=n)
            if self._period_overruns:
                timing_level, timing_msg = "WARN", f"{self._period_overruns} overruns in the last period"
            self._pub_times.clear()
        lost = self.cmd_link.period_lost()
        if g.stale:
            n_pub = self._cmd_sub.get_publisher_count()
            cmd_level, cmd_msg = "WARN", (f"stale: no valid command for {g.age(t):.3g} s, reference ramps to 0"
                                          + (f" ({n_pub} publisher(s) matched but silent)" if n_pub else ""))
        elif lost:
            cmd_level, cmd_msg = "WARN", (f"{lost} commands lost or malformed before the node in the last period "
                                          f"(queue depth {COMMAND_QUEUE_DEPTH})")
        elif self._period_refused:
            cmd_level, cmd_msg = "WARN", f"{self._period_refused} commands refused: {g.last_refusal}"
        elif not g.has_command:
            cmd_level, cmd_msg = "OK", "no command received yet (reference 0)"
        else:
            cmd_level, cmd_msg = "OK", "fresh"
        arr = DiagnosticArray()
        convert.diagnostics_stamp(arr)  # wall clock, like every node (docs/nodes.md "Time bases")
        others = self.check_other_publishers()
        arr.status = [
            self._validity_status(t),
            convert.diagnostic_status(f"{NODE_NAME}: integrator", integ_level, integ_msg, {
                "sim_time": t, "steps": self.vehicle.steps, "status": self.vehicle.status.name,
                "recoveries": self.recoveries, "last_failure": self.last_failure or "none",
                "resets": self.resets, "kicks": self.kicks, "speed": self.vehicle.speed,
                "nes_enabled": self.nes_enabled(), "parameter_refusals": self.params.refusals,
                "last_parameter_refusal": self.params.last_refusal or "none"}),
            convert.diagnostic_status(f"{NODE_NAME}: timing", timing_level, timing_msg, timing),
            convert.diagnostic_status(f"{NODE_NAME}: steering command", cmd_level, cmd_msg, {
                "received": g.received, "accepted": g.accepted, "refused": g.refused,
                "refused_nonfinite": g.refused_nonfinite, "refused_out_of_range": g.refused_range,
                "refused_wrong_length": g.refused_length,
                "last_refusal": g.last_refusal or "none", "stale": g.stale, "stale_events": g.stale_events,
                "age": g.age(t), "command_timeout": g.timeout, "steer_limit": g.steer_limit,
                "reference": list(g.current), **self.cmd_link.values()}),
            convert.diagnostic_status(f"{NODE_NAME}: graph", "ERROR" if others else "OK",
                                      duplicate_text(others) if others else "the only publisher of its topics",
                                      {"other_publishers": sorted({n for v in others.values() for n in v})}),
        ]
        self.pub_diag.publish(arr)
        self._diag_wall, self._diag_sim = now, t
        self._period_recoveries = self._period_overruns = self._period_refused = 0
        self._next_diag = now + st.diagnostics_period

    # -- main loops ----------------------------------------------------------------------------
    def subscriber_nodes(self) -> tuple[set[str], bool]:
        """Nodes subscribed to any state topic (graph), and whether every one of those
        subscriptions is matched by our publisher already, as well as every steering-command
        publisher by our subscription. Endpoints whose node is not known yet are not counted."""
        nodes: set[str] = set()
        matched = True
        for pub in self._state_pubs:
            infos = self.get_subscriptions_info_by_topic(pub.topic_name)
            nodes.update(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
                         if "_UNKNOWN_" not in i.node_name)
            matched = matched and pub.get_subscription_count() >= len(infos)
        n_cmd = len(self.get_publishers_info_by_topic(self._cmd_sub.topic_name))
        matched = matched and self._cmd_sub.get_publisher_count() >= n_cmd
        return nodes, matched

    def wait_for_subscribers(self, executor: Executor, stop: StopFlag) -> None:
        n = self.st.wait_for_subscribers
        if n <= 0:
            return
        self.get_logger().info(f"waiting for {n} subscriber nodes on the state topics "
                               f"(at most {self.st.wait_timeout:g} s)")
        deadline = time.monotonic() + self.st.wait_timeout
        since: float | None = None
        while not stop and rclpy.ok():
            nodes, matched = self.subscriber_nodes()
            now = time.monotonic()
            if len(nodes) >= n and matched:
                # hold for WAIT_SETTLE: a recorder subscribes to the topics one after the other
                since = now if since is None else since
                if now - since >= WAIT_SETTLE:
                    self.get_logger().info(f"subscribers: {', '.join(sorted(nodes))}")
                    break
            else:
                since = None
            if time.monotonic() > deadline:
                self.get_logger().warning(
                    f"only {len(nodes)} of {n} subscriber nodes ({', '.join(sorted(nodes)) or 'none'}) after "
                    f"{self.st.wait_timeout:g} s: starting anyway")
                break
            executor.spin_once(timeout_sec=0.05)

    def state_topics(self) -> list[str]:
        """Fully qualified names of the topics only this simulation should publish."""
        return [p.topic_name for p in (*self._state_pubs, self.pub_clock)]

    def check_other_publishers(self, startup: bool = False) -> dict[str, list[str]]:
        """Topics of :meth:`state_topics` that another node publishes too. At start-up (unless
        ``allow_other_publishers``) that is a ConfigError (exit 2); later it is logged (once per
        change) and reported as ERROR on /diagnostics."""
        found = other_publishers(self, self.state_topics())
        if found and startup and not self.st.allow_other_publishers:
            raise ConfigError(duplicate_text(found) + ": not starting; stop the other one, use another "
                              "ROS_DOMAIN_ID, or run each vehicle in its own namespace with "
                              "allow_other_publishers:=true")
        if found != self._other_publishers:
            if found:
                self.get_logger().error(duplicate_text(found))
            self._other_publishers = found
        return found

    def refuse_duplicate_at_start(self, executor: Executor, stop: StopFlag) -> None:
        """The start-up check of :meth:`check_other_publishers`, repeated for ``DUPLICATE_SETTLE`` s
        of wall time while the executor runs discovery: a simulation already on the domain is found
        once DDS has discovered it, which on a busy machine takes longer than this node's own
        start-up (then the check at one instant missed it and the second simulation only logged it)."""
        if self.st.allow_other_publishers:
            self.check_other_publishers(startup=True)
            return
        end = time.monotonic() + DUPLICATE_SETTLE
        while True:
            self.check_other_publishers(startup=True)  # raises ConfigError (exit 2) when found
            if stop or time.monotonic() >= end:
                return
            executor.spin_once(timeout_sec=0.1)

    def run(self, executor: Executor, stop: StopFlag) -> int:
        self.refuse_duplicate_at_start(executor, stop)
        self.wait_for_subscribers(executor, stop)
        self.wait_for_followers(executor, stop)
        self._publish()  # the initial state at t = 0
        loop = self._run_fast if self.st.mode == "fast" else self._run_realtime
        wall0, sim0 = time.monotonic(), self.sim_time
        loop(executor, stop)
        wall = time.monotonic() - wall0
        rtf = (self.sim_time - sim0) / wall if wall > 0 else 0.0
        self.get_logger().info(
            f"{'duration reached' if self.done else 'stopping'}: t = {self.sim_time:.4f} s after {self.cycles} "
            f"cycles in {wall:.3f} s wall (real-time factor {rtf:.4g}), {self.overruns} overruns, "
            f"{self.recoveries} recoveries, {self.gate.refused} refused commands"
            + (f"; lock-step: {self.lockstep_waits} waits, {self.lockstep_wait_s:.3f} s, held by "
               f"{self.lockstep_status()['lockstep_held_by'] or 'none'}" if self._lockstep else ""))
        self.publish_diagnostics(time.monotonic())
        self.flush(executor=executor)
        return 0

    def flush(self, timeout: float = 30.0, executor: Executor | None = None) -> bool:
        """Wait until every reliable subscriber acknowledged what was published (so that the last
        messages are not lost when the node goes away); False after ``timeout`` s.

        A reader in a process that died (SIGKILL) never acknowledges, and DDS keeps it matched
        until the participant's lease ends (20 s with Fast DDS). The wait is therefore bounded by
        the followers still alive: in slices of 0.1 s, serving liveliness events in between, and
        once a follower is known dead (lost liveliness) at most ``lockstep.DEAD_FLUSH`` s more."""
        start = time.monotonic()
        deadline = start + timeout
        pending = [*self._state_pubs, self.pub_clock, self.pub_diag]
        while pending:
            now = time.monotonic()
            if self.hub.dead_since is not None:
                deadline = min(deadline, max(self.hub.dead_since, start) + lockstep.DEAD_FLUSH)
            if now >= deadline:
                break
            slice_ns = int(min(0.1, deadline - now) * 1e9)
            pending = [p for p in pending if not p.wait_for_all_acked(Duration(nanoseconds=slice_ns))]
            if executor is not None and pending:
                spin_ready(executor)  # liveliness events of the followers
        if pending:
            dead = ", ".join(f.label for f in self.hub.barrier.dead())
            why = (f"follower(s) {dead} died: not waiting for their acknowledgements" if dead
                   else f"not every subscriber acknowledged the last messages within {timeout:g} s")
            self.get_logger().warning(f"end of run: {why} ({len(pending)} topics unacknowledged after "
                                      f"{time.monotonic() - start:.2f} s)")
        return not pending

    # -- lock-step ------------------------------------------------------------------------------
    def _log_lockstep(self, level: str, text: str) -> None:
        log = self.get_logger()
        if level == "warn":
            log.warning(text)
        else:
            log.info(text)

    def wait_for_followers(self, executor: Executor, stop: StopFlag) -> None:
        """Lock-step: find the followers' ack topics and wait until our subscriptions match their
        publishers (held for WAIT_SETTLE, at most wait_timeout); those are waited for from t = 0."""
        self.hub.discover()
        if not self._lockstep:
            return
        deadline = time.monotonic() + self.st.wait_timeout
        since: float | None = None
        while not stop and rclpy.ok() and time.monotonic() < deadline:
            self.hub.discover()
            now = time.monotonic()
            if self.hub.matched():
                since = now if since is None else since
                if now - since >= (WAIT_SETTLE if self.hub.subs else 0.0):
                    break
            else:
                since = None
            executor.spin_once(timeout_sec=0.05)
        for key in self.hub.publishing():
            self.hub.barrier.expect(key)
        names = ", ".join(sorted(self.hub.publishing())) or "none (free-running until one acknowledges)"
        self.get_logger().info(f"lock-step followers: {names}")

    def lockstep_status(self) -> dict[str, Any]:
        b = self.hub.barrier
        return {"sync": self.st.sync if self._lockstep else "free",
                "lockstep_followers": " ".join(sorted(f.label for f in b.live())) or "none",
                "lockstep_waits": self.lockstep_waits, "lockstep_wait_s": self.lockstep_wait_s,
                "lockstep_held_by": " ".join(f"{k}:{v}" for k, v in sorted(self.lockstep_held_by.items())),
                "lockstep_dropped": b.dropped}

    def _hold(self, executor: Executor, stop: StopFlag) -> None:
        """Lock-step: return when no live follower holds the period that starts now (acks and
        commands are taken straight from their subscriptions; a service or parameter request is
        served as soon as it arrives, liveliness events every FAST_SERVE_PERIOD while waiting)."""
        hub, barrier = self.hub, self.hub.barrier
        t_ns = lockstep.to_ns(self.sim_time)
        if not barrier.holds(t_ns):  # granted: nothing to take (acks are taken when it holds)
            return
        hub.take()
        if not barrier.waiting_for(t_ns):
            return
        self.lockstep_waits += 1
        subs = [*hub.subs.values(), self._cmd_sub]
        first = t_ns == 0
        start = time.monotonic()
        # No executor pass at the start of a wait: the acks come through the wait set at once. While
        # waiting, a service request (~/reset, ~/kick, parameters: e.g. the experiment runner's
        # step) wakes the wait and is served at once; other callbacks (QoS events) every
        # FAST_SERVE_PERIOD. (An executor pass on every wake-up took CPU from the very followers
        # the simulation waits for, on two cores.)
        services = list(self.services)
        requested = False
        while not stop and rclpy.ok():
            lockstep.take_and_dispatch(self._cmd_sub)
            hub.take()
            waiting = barrier.waiting_for(t_ns)
            if not waiting:
                self.lockstep_wait_s += time.monotonic() - start
                return
            for f in waiting:
                self.lockstep_held_by[f.label] = self.lockstep_held_by.get(f.label, 0) + 1
            now = time.monotonic()
            if requested or now >= self._next_spin:
                spin_ready(executor)
                self._next_spin = now + FAST_SERVE_PERIOD
            if now >= self._next_discover:  # new ack topics (a follower started later joins with its first ack)
                if hub.discover():
                    subs = [*hub.subs.values(), self._cmd_sub]
                self._next_discover = now + DISCOVER_PERIOD
            if now >= self._next_diag:
                self.publish_diagnostics(now)
            if first and now - start > self.st.wait_timeout:
                for f in waiting:
                    if barrier.give_up(f.key):
                        self.get_logger().warning(f"lock-step: follower {f.label} has not acknowledged the "
                                                  f"initial state within {self.st.wait_timeout:g} s: "
                                                  "starting without it (it joins with its first ack)")
                first = False
                continue
            requested = lockstep.wait_any(subs, self.context, min(FAST_SPIN_PERIOD, max(self._next_spin - now, 1e-4)),
                                          services)

    def _run_fast(self, executor: Executor, stop: StopFlag) -> None:
        self._next_spin = 0.0
        wall0, sim0 = time.monotonic(), self.sim_time
        cmd_sub = self._cmd_sub
        while not stop and not self.done and rclpy.ok():
            if self._reschedule:
                wall0, sim0 = time.monotonic(), self.sim_time
                self._reschedule = False
            if self._lockstep:
                self._hold(executor, stop)
                if stop:
                    break
            lockstep.take_and_dispatch(cmd_sub)  # the commands that arrived: in force from this cycle on
            self.cycle()
            now = time.monotonic()
            cap = self.st.max_real_time_factor
            if cap > 0.0:
                target = wall0 + (self.sim_time - sim0) / cap
                if now - target > MAX_LAG:  # cannot keep the cap: re-anchor instead of bursting
                    wall0, sim0 = now, self.sim_time
                    target = now
                if now < target:
                    while now < target and not stop and not self._reschedule:  # a new cap applies now
                        executor.spin_once(timeout_sec=min(target - now, 0.1))
                        now = time.monotonic()
                    self._next_spin = now + FAST_SERVE_PERIOD
            if now >= self._next_spin:
                spin_ready(executor)
                self._next_spin = now + FAST_SERVE_PERIOD
            if now >= self._next_diag:
                self.publish_diagnostics(now)

    def _run_realtime(self, executor: Executor, stop: StopFlag) -> None:
        # deadline of a cycle: the wall time at which its simulation time is due (t0 + t_sim - t_sim0)
        wall0, sim0 = time.monotonic(), self.sim_time
        while not stop and not self.done and rclpy.ok():
            if self._reschedule:  # a rate change: the new schedule starts now
                wall0, sim0 = time.monotonic(), self.sim_time
                self._reschedule = False
            t_before = self.sim_time
            self.cycle()
            period = self.sim_time - t_before
            deadline = wall0 + (self.sim_time - sim0)
            now = time.monotonic()
            late = now - deadline
            if late > period:
                self.overruns += 1
                self._period_overruns += 1
                if late > MAX_LAG:
                    self.resyncs += 1
                    wall0, sim0 = now, self.sim_time
                    deadline = now
                    self.get_logger().warning(f"{late:.3f} s behind real time: schedule re-anchored",
                                              throttle_duration_sec=5.0)
            if now >= self._next_diag:
                self.publish_diagnostics(now)
            spin_ready(executor)
            while not stop and not self._reschedule:  # a rate change ends the wait: it applies now
                rem = deadline - time.monotonic()
                if rem <= 0.0:
                    break
                if rem > 1.5e-3:
                    executor.spin_once(timeout_sec=min(rem - 1e-3, 0.1))  # signals, changes: within 0.1 s
                else:
                    time.sleep(rem)
                    break


# --------------------------------------------------------------------------------------------
def topics_text() -> str:
    qos = {"/tf": TF_QOS, "/clock": CLOCK_QOS}
    rows = [f"  {name}  ({typ}, {qos_text(qos.get(name, STATE_QOS))}, rate: {rate})" for name, typ, rate in TOPICS]
    rows.append(f"  /steering/command  (shimmy_msgs/msg/SteeringCommand, subscribed, {qos_text(COMMAND_QOS)})")
    return "\n".join(rows)


def build_parser() -> argparse.ArgumentParser:
    epilog = (
        "ROS arguments follow --ros-args, e.g.\n"
        "  chassis_sim --fast --ros-args --params-file config/shimmy.yaml -p nes.enabled:=[false,false,false,false]\n"
        "\nTopics:\n" + topics_text() +
        "\n\nServices:\n  ~/reset  (std_srvs/srv/Trigger: back to the initial state; simulation time continues)\n"
        "  ~/kick   (shimmy_msgs/srv/Kick: add to one wheel's steer angle/rate)\n"
        "\nParameters (model keys: see config/shimmy.yaml; runtime ones may be set while running):\n"
        + parameter_table(ALL_SPECS)
    )
    ap = argparse.ArgumentParser(prog=NODE_NAME, description="Full-vehicle shimmy simulation (ROS 2 node); "
                                 "owns the simulation time and publishes /clock.",
                                 epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speed", type=float, help="simulation.speed [m/s]")
    ap.add_argument("--fast", action="store_true", help="mode fast (as fast as possible)")
    ap.add_argument("--duration", type=float, help="stop after this many seconds of simulation time")
    ap.add_argument("--publish-rate", type=float, help="publish_rate [Hz]")
    return ap


def _overrides(args: argparse.Namespace) -> list[Parameter]:
    return overrides_from_args({"simulation.speed": args.speed, "mode": "fast" if args.fast else None,
                                "duration": args.duration, "publish_rate": args.publish_rate})


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(NODE_NAME, argv, build_parser(), lambda a: ChassisSim(_overrides(a)),
                    lambda node, ex, stop: node.run(ex, stop))


if __name__ == "__main__":
    import sys

    sys.exit(main())
