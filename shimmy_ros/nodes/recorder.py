"""Recorder node: records ROS 2 topics into a rosbag2-compatible MCAP bag (thin rclpy layer).

The work is done by :class:`shimmy_ros.recording.writer.BagWriter` (ROS-free). This node:

- polls the graph (``poll_period``, steady clock) and subscribes to every topic that matches
  ``topics`` (empty: all) and no ``exclude`` regex, including topics that appear after start;
- subscribes with ``raw=True`` (messages stay serialized) and with the QoS the publishers offer:
  reliable only if every publisher is reliable, transient-local only if every publisher is,
  keep-last ``qos_depth``; mixed offers, publishers that appear later with an offer the
  subscription cannot match, unknown or ambiguous types and missing ``.msg`` definitions are
  logged and reported on ``/diagnostics`` instead of being ignored;
- stamps ``log_time`` with the node clock (sim time with ``use_sim_time``), ``publish_time`` with
  the sender's source timestamp;
- publishes a ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` every ``diagnostics_period``
  (status ``recorder``, received/written counts per topic). If ``/diagnostics`` itself is recorded,
  the recorder's own status messages are recorded too, like any other publisher's; the counts in a
  status message are those at the moment it is built.

Life cycle, signals and exit status: :mod:`shimmy_ros.nodes.lifecycle` (handlers installed at
``import shimmy_ros.nodes``, before rclpy). A signal at any moment ends it with a finished bag:
during the start-up the node is still built (the bag created) and closed at once, empty; in the
loop the loop ends; while finishing it is only counted (exit 0). The bag is finished with plain
file I/O, the counts are logged and a final summary line is printed on stdout. A chunk is written
when it reaches ``chunk_size`` or when its first message is ``chunk_interval`` (1 s) old, so a
SIGKILL loses at most about that much (``shimmy recover`` repairs the file). Parameters:
:mod:`shimmy_ros.nodes.parameters` (a bad value: one line, exit 2). One thread: the recording
subscriptions are served from a wait set of their own and timers, services and events by an
executor pass every 50 ms (:class:`shimmy_ros.nodes.lockstep.FollowerLoop`); each topic's callback
also takes up to ``drain_batch`` messages already queued (see :class:`_TopicCallback`).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import re
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import QoSRequestedIncompatibleQoSInfo, SubscriptionEventCallbacks
from rclpy.executors import Executor
from rclpy.expand_topic_name import expand_topic_name
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_policy_name_from_kind,
)
from rclpy.subscription import MessageInfo
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.params import ParamSpec
from shimmy_ros.nodes import convert, lockstep
from shimmy_ros.nodes.lifecycle import EXIT_FAILURE, StopFlag, run_node
from shimmy_ros.nodes.parameters import NodeParameters, ParameterNode, node_spec, parameter_table
from shimmy_ros.nodes.qos import qos_text
from shimmy_ros.recording.errors import RecordingError
from shimmy_ros.recording.msgdefs import MessageDefinitions, split_type_name
from shimmy_ros.recording.writer import DEFAULT_CHUNK_INTERVAL, DEFAULT_CHUNK_SIZE, BagWriter, QosProfile

NODE_NAME = "recorder"
FULL_CHECK_POLLS = 4  # every 4th graph poll checks every recorded topic's publishers, changed or not
_STEADY = ClockType.STEADY_TIME


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters (all read-only: they shape the bag)."""

    topics: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()
    include_hidden: bool = False
    output_dir: str = "bags"
    prefix: str = "shimmy"
    max_bag_size: int = 0
    max_bag_duration: float = 0.0
    chunk_size: int = DEFAULT_CHUNK_SIZE
    chunk_interval: float = DEFAULT_CHUNK_INTERVAL
    compression: str = "none"
    qos_depth: int = 0
    poll_period: float = 0.5
    diagnostics_period: float = 1.0
    msgdef_paths: tuple[str, ...] = ()
    drain_batch: int = 100


_COMPRESSIONS = ("none", "zstd", "lz4")
_D = RecorderConfig()

RECORDER_SPECS: tuple[ParamSpec, ...] = (
    node_spec("topics", _D.topics, "", "topics to record (names are expanded in the node namespace); empty: "
              "every topic that appears on the graph", kind="str_list", runtime=False),
    node_spec("exclude", _D.exclude, "", "regular expressions (re.search); a topic matching any of them is not "
              "recorded, e.g. ['^/rosout$', '^/parameter_events$']", kind="str_list", runtime=False),
    node_spec("include_hidden", _D.include_hidden, "", "also record hidden topics (a name token starting with '_')",
              kind="bool", runtime=False),
    node_spec("output_dir", _D.output_dir, "", "folder in which the bag directory <prefix>_YYYY_MM_DD-HH_MM_SS is "
              "created", kind="str", runtime=False),
    node_spec("prefix", _D.prefix, "", "bag directory name prefix", kind="str", runtime=False),
    node_spec("max_bag_size", _D.max_bag_size, "bytes", "start a new .mcap file when the current one reaches this "
              "size; 0: never", 0, 2**62, kind="int", runtime=False),
    node_spec("max_bag_duration", _D.max_bag_duration, "s", "start a new .mcap file when the current one spans "
              "this much log time; 0: never", 0.0, 1e9, runtime=False),
    node_spec("chunk_size", _D.chunk_size, "bytes", "uncompressed MCAP chunk size (a chunk is written when it "
              "reaches this size or chunk_interval, whichever comes first)", 1024, 2**30, kind="int",
              runtime=False),
    node_spec("chunk_interval", _D.chunk_interval, "s", "longest time a received message stays in the open chunk "
              "(memory) before the chunk is written, so a SIGKILL loses at most about this much; 0: by size only",
              0.0, 3600.0, runtime=False),
    node_spec("compression", _D.compression, "", "MCAP chunk compression: none (rosbag2's default), zstd or lz4",
              kind="choice", choices=_COMPRESSIONS, runtime=False),
    node_spec("qos_depth", _D.qos_depth, "", "history of the recording subscriptions: 0 = keep-all (default; "
              "with chassis_sim's keep-all reliable publishers the simulation is paced by the recorder and nothing "
              "is lost), N = keep-last N", 0, 1_000_000, kind="int", runtime=False),
    node_spec("poll_period", _D.poll_period, "s", "period of the graph poll that finds new topics and publishers "
              "(steady clock)", 0.05, 60.0, runtime=False),
    node_spec("diagnostics_period", _D.diagnostics_period, "s", "period of the status on /diagnostics (steady "
              "clock); 0: off", 0.0, 3600.0, runtime=False),
    node_spec("drain_batch", _D.drain_batch, "", "messages a topic's callback takes from its queue after the one "
              "the executor handed over (fewer executor cycles under load); 0: one message per callback", 0,
              100_000, kind="int", runtime=False),
    node_spec("msgdef_paths", _D.msgdef_paths, "", "extra install prefixes searched for share/<pkg>/msg/<Type>.msg "
              "before AMENT_PREFIX_PATH", kind="str_list", runtime=False),
)


def build_config(values: Mapping[str, Any]) -> RecorderConfig:
    """The validated configuration (cross-field rules after each value's own check); ConfigError
    with one line naming parameter, value and rule."""
    for pattern in values.get("exclude", ()):
        try:
            re.compile(pattern)
        except re.error as err:
            raise ConfigError(f"exclude: {pattern!r} is not a valid regular expression ({err})") from None
    if not values.get("output_dir", _D.output_dir):
        raise ConfigError("output_dir = '' must not be empty")
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return RecorderConfig(**fields)


def qos_from_rclpy(q: QoSProfile) -> QosProfile:
    """rclpy QoSProfile -> the ROS-free profile stored in the bag."""
    return QosProfile(
        history=int(q.history),
        depth=int(q.depth),
        reliability=int(q.reliability),
        durability=int(q.durability),
        deadline_ns=int(q.deadline.nanoseconds),
        lifespan_ns=int(q.lifespan.nanoseconds),
        liveliness=int(q.liveliness),
        liveliness_lease_duration_ns=int(q.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(q.avoid_ros_namespace_conventions),
    )


def subscription_qos(infos: Sequence[TopicEndpointInfo], depth: int) -> tuple[QoSProfile, list[str]]:
    """The QoS to request from the publishers ``infos`` offer, and warnings about mixed offers."""
    notes: list[str] = []
    rel = [i.qos_profile.reliability for i in infos]
    dur = [i.qos_profile.durability for i in infos]
    n_rel = sum(r == ReliabilityPolicy.RELIABLE for r in rel)
    n_tl = sum(d == DurabilityPolicy.TRANSIENT_LOCAL for d in dur)
    reliability = ReliabilityPolicy.RELIABLE if infos and n_rel == len(infos) else ReliabilityPolicy.BEST_EFFORT
    durability = DurabilityPolicy.TRANSIENT_LOCAL if infos and n_tl == len(infos) else DurabilityPolicy.VOLATILE
    if 0 < n_rel < len(infos):
        notes.append(
            f"mixed reliability: {n_rel} reliable and {len(infos) - n_rel} other publishers; "
            "subscribed best-effort, so messages of reliable publishers may be dropped"
        )
    if 0 < n_tl < len(infos):
        notes.append(
            f"mixed durability: {n_tl} transient-local and {len(infos) - n_tl} other publishers; "
            "subscribed volatile, so messages published before the recorder started are not recorded"
        )
    if depth <= 0:  # keep-all: a reliable publisher that also keeps all is paced by the recorder, never lost
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=reliability, durability=durability)
    else:
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                         durability=durability)
    return qos, notes


def incompatible(sub: QoSProfile, pub: QoSProfile) -> str | None:
    """Why a publisher offering ``pub`` cannot deliver to a subscription requesting ``sub``."""
    if sub.reliability == ReliabilityPolicy.RELIABLE and pub.reliability == ReliabilityPolicy.BEST_EFFORT:
        return "publisher offers best-effort, subscription requests reliable"
    if sub.durability == DurabilityPolicy.TRANSIENT_LOCAL and pub.durability == DurabilityPolicy.VOLATILE:
        return "publisher offers volatile, subscription requests transient-local"
    return None


def import_message_type(type_name: str) -> Any:
    """``pkg/msg/Type`` -> the Python message class (raises ImportError/AttributeError)."""
    pkg, ns, name = split_type_name(type_name)
    module = importlib.import_module(f"{pkg}.{ns}")
    return getattr(module, name)


@dataclass
class TopicState:
    name: str
    type: str = ""
    subscribed: bool = False
    qos: QoSProfile | None = None
    received: int = 0
    written: int = 0
    lost: int = 0
    incompatible_events: int = 0
    problems: dict[str, str] = field(default_factory=dict)  # kind -> text
    level: int = 0  # 0 OK, 1 WARN, 2 ERROR
    gids: set[bytes] = field(default_factory=set)


class _TopicCallback:
    """Subscription callback of one topic: stamp, write, count. Takes ``(data, info)`` so rclpy
    passes the MessageInfo (source timestamp = publish time).

    After the message the executor handed over, it takes up to ``drain`` more that are already
    waiting in the subscription's queue (the executor's own ``take_message`` call), so a busy
    topic costs one wait-set cycle per batch instead of one per message; the cap keeps timers
    and other topics served.
    """

    __slots__ = ("node", "st", "write", "now", "sub", "drain", "ack")

    def __init__(self, node: Recorder, st: TopicState, drain: int):
        self.node, self.st = node, st
        self.write = node.writer.write
        self.now = node.log_time_ns
        self.sub: Any = None  # set once the subscription exists
        self.drain = drain
        self.ack: Any = None  # lock-step ack after each written message (nodes/lockstep.py)

    def __call__(self, data: bytes, info: MessageInfo) -> None:
        self._one(data, info)
        sub = self.sub
        if sub is None or not self.drain:
            return
        # Subscription.handle.take_message is what rclpy's executor itself calls; rclpy has no
        # public "take" (Kilted). Its price is measured (benchmarks/bench_recorder.py --compare,
        # WheelStates at 2,000 msg/s, three runs): with the public API only (drain_batch 0: one
        # executor wait-set cycle per message) the recorder needed 820-2,730 us of CPU per message
        # instead of 140-400 us and lost 39-85 % of the messages; with the drain, zero loss.
        for _ in range(self.drain):
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, True)
            if taken is None:
                return
            self._one(taken[0], taken[1])

    def _one(self, data: bytes, info: MessageInfo) -> None:
        st = self.st
        st.received += 1
        if self.node.write_error is not None:
            return
        try:
            self.write(st.name, data, self.now(), info.get("source_timestamp") or None)
        except RecordingError as err:
            self.node.write_error = str(err)
            self.node.report(st, "write", f"write failed, recording stopped: {err}", 2)
            return
        st.written += 1
        if self.ack is not None:
            self.ack(data)


class Recorder(ParameterNode):
    """The recorder node (see the module docstring)."""

    def __init__(self, **kwargs: Any):
        super().__init__(NODE_NAME, **kwargs)
        self.params = NodeParameters(self, RECORDER_SPECS, build_config)
        self.config: RecorderConfig = self.params.declare()
        self._steady = Clock(clock_type=_STEADY)
        self._node_clock = self.get_clock()
        self._ros_time_checked = -1.0  # monotonic time of the last look at use_sim_time
        self._ros_time_active = False
        self._defs = MessageDefinitions(self.config.msgdef_paths)
        self._exclude = [re.compile(p) for p in self.config.exclude]
        self._wanted = {expand_topic_name(t, self.get_name(), self.get_namespace()) for t in self.config.topics}
        self._states: dict[str, TopicState] = {}
        self._subs: dict[str, Any] = {}
        self._seen: dict[str, tuple[int, int]] = {}  # topic -> (publishers on the graph, matched) at the last poll
        self._polls = 0
        self.write_error: str | None = None
        self.stop_requested = False
        self._closed = False
        self.writer = BagWriter(
            self.config.output_dir,
            self.config.prefix,
            max_bag_size=self.config.max_bag_size,
            max_bag_duration=self.config.max_bag_duration,
            chunk_size=self.config.chunk_size,
            chunk_interval=self.config.chunk_interval,
            compression=self.config.compression,
            definitions=self._defs,
        )
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._poll_timer = self.create_timer(self.config.poll_period, self._poll, clock=self._steady)
        self._diag_timer = None
        if self.config.diagnostics_period > 0:
            self._diag_timer = self.create_timer(
                self.config.diagnostics_period, self._publish_diagnostics, clock=self._steady
            )
        self._chunk_timer = None
        if self.config.chunk_interval > 0:  # an old chunk is written also when no message follows
            self._chunk_timer = self.create_timer(
                min(max(self.config.chunk_interval / 4, 0.01), 0.25), self._flush_due, clock=self._steady
            )
        what = ", ".join(sorted(self._wanted)) if self._wanted else "all topics"
        self.get_logger().info(f"recording {what} to {self.writer.path}")
        self._poll()

    def log_time_ns(self) -> int:
        """The receive time of a message [ns]: the node clock (simulation time with use_sim_time),
        read as ``time.time_ns()`` while it is the system clock (rclpy's ``Clock.now()`` costs
        ~10 µs, a large part of a message's cost at 20k msg/s). Whether ROS time is active is
        looked up every 0.1 s of wall time (use_sim_time may be set while running)."""
        mono = time.monotonic()
        if mono - self._ros_time_checked >= 0.1:
            self._ros_time_checked = mono
            self._ros_time_active = bool(getattr(self._node_clock, "ros_time_is_active", False))
        if self._ros_time_active:
            return int(self._node_clock.now().nanoseconds)
        return time.time_ns()

    def busy_subscriptions(self) -> list[Any]:
        """What :class:`~shimmy_ros.nodes.lockstep.FollowerLoop` serves from its own wait set: every
        recording subscription."""
        return list(self._subs.values())

    def _flush_due(self) -> None:
        if self.write_error is not None or self._closed:
            return
        try:
            self.writer.flush_due()
        except RecordingError as err:
            self.write_error = str(err)
            self.get_logger().error(f"write failed, recording stopped: {err}")

    # -- graph --------------------------------------------------------------------------------

    def _selected(self, name: str) -> bool:
        if self._wanted and name not in self._wanted:
            return False
        if not self.config.include_hidden and topic_or_service_is_hidden(name):
            return False
        return not any(p.search(name) for p in self._exclude)

    def _state(self, name: str) -> TopicState:
        st = self._states.get(name)
        if st is None:
            st = self._states[name] = TopicState(name)
        return st

    def report(self, st: TopicState, kind: str, text: str | None, level: int = 1) -> None:
        """Set or clear (text None) one problem of a topic; log when it appears or changes."""
        old = st.problems.get(kind)
        if text is None:
            if old is not None:
                del st.problems[kind]
                self.get_logger().info(f"{st.name}: resolved: {old}")
        elif old != text:
            st.problems[kind] = text
            # (rclpy refuses one call site logging at two severities)
            if level >= 2:
                self.get_logger().error(f"{st.name}: {text}")
            else:
                self.get_logger().warning(f"{st.name}: {text}")
        st.level = max([0] + [2 if k in ("type", "definition", "import", "write") else 1 for k in st.problems])

    def _poll(self) -> None:
        try:
            names_types = self.get_topic_names_and_types()
        except Exception as err:  # the context may be shutting down
            self.get_logger().debug(f"graph query failed: {err}")
            return
        self._polls += 1
        full = self._polls % FULL_CHECK_POLLS == 0
        for name, _types in names_types:
            if not self._selected(name):
                continue
            sub = self._subs.get(name)
            try:
                # the publishers' details (QoS offers, types) only when their number changed, and
                # in every FULL_CHECK_POLLS-th poll: get_publishers_info_by_topic for every topic
                # every poll was a tenth of the recorder's CPU in a 20k msg/s run
                counts = (self.count_publishers(name), -1 if sub is None else sub.get_publisher_count())
                st_seen = self._seen.get(name)
                self._seen[name] = counts
                if counts[0] == 0 and sub is None or (not full and counts == st_seen and sub is not None):
                    continue
                infos = self.get_publishers_info_by_topic(name)
            except Exception:
                continue
            if sub is not None:
                self._check_publishers(self._states[name], infos)
                continue
            if not infos:
                continue  # only subscribers so far: nothing to record, no offer to match
            st = self._state(name)
            pub_types = sorted({i.topic_type for i in infos})
            if len(pub_types) > 1:
                self.report(st, "type", f"publishers use several types ({', '.join(pub_types)}); not recorded", 2)
                continue
            self.report(st, "type", None)
            self._subscribe(st, pub_types[0], infos)

    def _subscribe(self, st: TopicState, type_name: str, infos: list[TopicEndpointInfo]) -> None:
        st.type = type_name
        try:
            msg_type = import_message_type(type_name)
        except (ImportError, AttributeError, RecordingError) as err:
            self.report(st, "import", f"cannot import the Python type {type_name} ({err}); not recorded", 2)
            return
        self.report(st, "import", None)
        qos, notes = subscription_qos(infos, self.config.qos_depth)
        type_hash = str(infos[0].topic_type_hash) if getattr(infos[0], "topic_type_hash", None) else ""
        try:
            self.writer.add_topic(
                st.name,
                type_name,
                offered_qos=[qos_from_rclpy(i.qos_profile) for i in infos],
                type_hash=type_hash,
            )
        except RecordingError as err:
            self.report(st, "definition", f"{err}; not recorded", 2)
            return
        self.report(st, "definition", None)
        self.report(st, "mixed", "; ".join(notes) if notes else None)
        events = SubscriptionEventCallbacks(
            incompatible_qos=functools.partial(self._on_incompatible, st),
            message_lost=functools.partial(self._on_lost, st),
            incompatible_type=functools.partial(self._on_incompatible_type, st),
        )
        callback = _TopicCallback(self, st, self.config.drain_batch)
        callback.ack = lockstep.recorder_ack(self, st.name)  # a lock-step follower of chassis_sim
        self._subs[st.name] = callback.sub = self.create_subscription(
            msg_type, st.name, callback, qos, raw=True, event_callbacks=events
        )
        st.subscribed, st.qos = True, qos
        st.gids = {bytes(i.endpoint_gid) for i in infos}
        self.get_logger().info(
            f"recording {st.name} [{type_name}] ({qos_text(qos)}; "
            f"{len(infos)} publisher{'s' if len(infos) != 1 else ''})"
        )

    def _check_publishers(self, st: TopicState, infos: list[TopicEndpointInfo]) -> None:
        assert st.qos is not None
        reasons = []
        for i in infos:
            why = incompatible(st.qos, i.qos_profile)
            if why:
                reasons.append(f"{i.node_namespace.rstrip('/')}/{i.node_name}: {why}")
            if i.topic_type != st.type:
                reasons.append(
                    f"{i.node_namespace.rstrip('/')}/{i.node_name} publishes {i.topic_type}, recording {st.type}"
                )
        text = ("publishers whose messages are NOT recorded: " + "; ".join(reasons)) if reasons else None
        self.report(st, "incompatible", text)

    def _on_incompatible(self, st: TopicState, ev: QoSRequestedIncompatibleQoSInfo) -> None:
        st.incompatible_events = int(ev.total_count)
        policy = qos_policy_name_from_kind(ev.last_policy_kind)
        self.report(
            st,
            "incompatible_event",
            f"{ev.total_count} publisher(s) with incompatible QoS (last policy: {policy}); "
            "their messages are NOT recorded",
        )

    def _on_incompatible_type(self, st: TopicState, ev: Any) -> None:
        self.report(
            st,
            "incompatible_type",
            f"{ev.total_count} publisher(s) of another type on this topic; their messages are NOT recorded",
        )

    def _on_lost(self, st: TopicState, ev: Any) -> None:
        st.lost = int(ev.total_count)
        self.report(st, "lost", f"middleware reports {st.lost} lost messages")

    # -- diagnostics --------------------------------------------------------------------------

    def status(self) -> DiagnosticStatus:
        level = max([0] + [s.level for s in self._states.values()])
        if self.write_error:
            level = 2
        n_rec = sum(1 for s in self._states.values() if s.subscribed)
        total = sum(s.written for s in self._states.values())
        msg = self.write_error or f"recording {n_rec} topics, {total} messages written"
        problems = [f"{s.name}: {t}" for s in self._states.values() for t in s.problems.values()]
        if problems and not self.write_error:
            msg += f"; {len(problems)} problem(s)"
        values = [
            KeyValue(key="bag", value=str(self.writer.path)),
            KeyValue(key="file", value=str(self.writer.current_file or "")),
            KeyValue(key="messages written", value=str(total)),
        ]
        for s in sorted(self._states.values(), key=lambda s: s.name):
            if s.subscribed:
                values.append(KeyValue(key=f"{s.name} received", value=str(s.received)))
                values.append(KeyValue(key=f"{s.name} written", value=str(s.written)))
                if s.lost:
                    values.append(KeyValue(key=f"{s.name} lost", value=str(s.lost)))
            for kind, text in s.problems.items():
                values.append(KeyValue(key=f"{s.name} {kind}", value=text))
        levels = [DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR]
        return DiagnosticStatus(
            level=levels[level],
            name="recorder",
            message=msg,
            hardware_id=self.get_fully_qualified_name(),
            values=values,
        )

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        convert.diagnostics_stamp(arr)  # wall time, like every node (docs/nodes.md)
        arr.status = [self.status()]
        try:
            self._diag_pub.publish(arr)
        except Exception as err:  # context shutting down
            self.get_logger().debug(f"diagnostics not published: {err}")

    # -- shutdown -----------------------------------------------------------------------------

    def counts(self) -> dict[str, tuple[int, int]]:
        """``{topic: (received, written)}`` of every subscribed topic."""
        return {
            s.name: (s.received, s.written) for s in sorted(self._states.values(), key=lambda s: s.name) if s.subscribed
        }

    def close(self) -> str:
        """Finish the bag (idempotent: the first call also logs the counts of every topic and
        the problems still open, and prints the summary on stdout); returns the one-line summary."""
        counts = self.counts()
        first = not self._closed
        if first:
            self._closed = True
            try:
                self.writer.close()
            finally:
                log = self.get_logger()
                for name, (received, written) in counts.items():
                    log.info(f"{name}: received {received}, written {written}")
                for st in self._states.values():
                    for text in st.problems.values():
                        log.warning(f"{st.name}: {text}")
        received = sum(r for r, _ in counts.values())
        written = sum(w for _, w in counts.values())
        files = self.writer.files
        summary = (
            f"recorder: received {received}, wrote {written} messages on {len(counts)} topics to "
            f"{self.writer.path} ({len(files)} file{'s' if len(files) != 1 else ''})"
        )
        if first:
            print(summary, flush=True)
        return summary

    def finish(self) -> int:
        """Close the bag; the exit status: 0, or 1 after a write error (one line on stderr)."""
        try:
            self.close()
        except RecordingError as err:
            print(f"recorder: error finishing the bag: {err}", file=sys.stderr, flush=True)
            return EXIT_FAILURE
        if self.write_error:
            print(f"recorder: error: {self.write_error}", file=sys.stderr, flush=True)
            return EXIT_FAILURE
        return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="recorder",
        description=(
            "Record ROS 2 topics into a rosbag2-compatible MCAP bag directory\n"
            "<output_dir>/<prefix>_YYYY_MM_DD-HH_MM_SS/ (<name>_N.mcap files and metadata.yaml).\n"
            "Stop with Ctrl-C (SIGINT) or SIGTERM: every received message is written and the file\n"
            "finished. A file left by SIGKILL is repaired by: python -m shimmy_ros.recording.recover"
        ),
        epilog=(
            "ROS arguments pass through after --ros-args (node name, remappings, parameters), e.g.\n"
            "  python -m shimmy_ros.nodes.recorder --ros-args -p output_dir:=/tmp/bags \\\n"
            "      -p topics:=\"['/wheel_states']\" -p exclude:=\"['^/rosout$']\" \\\n"
            "      -p max_bag_size:=100000000 -p use_sim_time:=true\n"
            "  python -m shimmy_ros.nodes.recorder -o /tmp/bags --topics /wheel_states /body_state\n"
            "The options above set some parameters and win over --ros-args -p. A bad value stops the\n"
            "recorder with one line and exit status 2. Parameters (all read-only) and use_sim_time:\n"
            + parameter_table(RECORDER_SPECS)
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("-o", "--output-dir", metavar="DIR", help="parameter output_dir (default: bags)")
    p.add_argument("--prefix", help="parameter prefix (default: shimmy)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="parameter topics (default: all)")
    p.add_argument("--exclude", nargs="+", metavar="REGEX", help="parameter exclude")
    p.add_argument("--max-bag-size", type=int, metavar="BYTES", help="parameter max_bag_size")
    p.add_argument("--max-bag-duration", type=float, metavar="S", help="parameter max_bag_duration")
    p.add_argument("--compression", choices=_COMPRESSIONS, help="parameter compression")
    return p


def _overrides(args: argparse.Namespace) -> list[Parameter[Any]]:
    out: list[Parameter[Any]] = []
    pairs = [
        ("output_dir", args.output_dir),
        ("prefix", args.prefix),
        ("topics", args.topics),
        ("exclude", args.exclude),
        ("max_bag_size", args.max_bag_size),
        ("max_bag_duration", args.max_bag_duration),
        ("compression", args.compression),
    ]
    for name, value in pairs:
        if value is not None:
            out.append(Parameter(name, value=list(value) if isinstance(value, list) else value))
    return out


def _loop(node: Recorder, executor: Executor, stop: StopFlag) -> int:
    # the recording subscriptions from a wait set of their own, timers / services / graph events
    # by an executor pass every few ms (lockstep.FollowerLoop: one executor pass per message was
    # most of the recorder's CPU)
    lockstep.FollowerLoop(node, node.busy_subscriptions).run(
        executor, stop, until=lambda: node.write_error is not None)
    return node.finish()  # a signal from here on is only counted (lifecycle.StopFlag)


def main(argv: Sequence[str] | None = None) -> int:
    """The recorder process (life cycle, exit status: :mod:`shimmy_ros.nodes.lifecycle`). A signal
    at any moment after the interpreter started leaves a finished bag: before the node exists
    the start-up completes (the bag is created) and the bag is closed empty."""
    rc = run_node(NODE_NAME, argv, build_parser(), lambda a: Recorder(parameter_overrides=_overrides(a)),
                  _loop, start_when_stopped=True)
    if argv is None:  # the process's own main (console script, python -m)
        # The bag is finished and fsync'ed and rclpy is shut down: end the process now instead of in
        # the interpreter's teardown, which was seen to hang once in ~40 runs stopped by a signal
        # right after start-up (DDS participant destruction; cause not found). A stop must end it.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


if __name__ == "__main__":
    sys.exit(main())
