"""Lock-step (synchronous) fast mode: chassis_sim advances only as fast as its followers.

Protocol (docs/nodes.md, "Lock-step fast mode"). Every follower — shimmy_estimator,
steer_by_wire (or an external controller), the recorder — publishes ``shimmy_msgs/StepAck`` on
its own topic ``~/step_ack`` (``/<node>/step_ack``): reliable, automatic liveliness with a
:data:`LEASE` lease. An ack says "I have handled every state up to ``stamp`` (and published what I
computed from it; ``commanded``: a steering command stamped ``stamp``); you may integrate from any
t < ``grant`` without hearing from me again". chassis_sim subscribes to every topic of that type,
and before it integrates the period that starts at the state it has just published (stamp t) it
waits until, for every live follower, ``t < grant`` and every announced command has arrived.

So a controller grants up to its next control instant (steer_by_wire: ``t + 1/rate``), the
estimator up to its next estimate, the recorder a window (:data:`RECORDER_WINDOW`) of simulation
time: the closed loop sees exactly the delays it sees in real time (a command computed from the
state at t is in force from t for one publish period), and no follower falls behind by more than
its grant. A follower acks again the first state it receives at or after its grant, so the
simulation never waits for an ack that will not come. A follower whose liveliness is lost (its
process died: no DDS liveliness within the lease) is dropped with a warning; one that acks again
rejoins.

The classes :class:`Barrier` (simulation side) and :class:`AckPolicy` (follower side) hold the
whole logic and are ROS-free; :class:`FollowerAck` and :class:`AckHub` are the thin rclpy layers.
Stamps are integer nanoseconds of simulation time; two stamps closer than :data:`EPS_NS` are the
same state (publish periods are at least 0.5 ms).
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Callable, Iterable
from contextlib import ExitStack
from dataclasses import dataclass
from typing import Any

EPS_NS = 1_000  # 1 µs: stamps closer than this are the same state
LEASE = 1.0  # s: liveliness lease of the ack publishers (a dead follower is noticed within it)
ACK_TOPIC = "~/step_ack"
ACK_TYPE = "shimmy_msgs/msg/StepAck"
RECORDER_SYNC_TOPIC = "/chassis/wheel_states"  # the recorder acks the messages of this topic
RECORDER_WINDOW = 0.25  # s of simulation time the simulation may run ahead of the recorder
DEAD_FLUSH = 1.0  # s: end-of-run flush once a follower is known dead (its reader never acks)


def to_ns(seconds: float) -> int:
    """Seconds -> integer nanoseconds, rounded as chassis_sim rounds its stamps."""
    return int(round(seconds * 1e9))


# ---------------------------------------------------------------------------------------------
# ROS-free logic
# ---------------------------------------------------------------------------------------------
@dataclass
class FollowerState:
    """What the simulation knows about one follower."""

    key: str  # the ack topic
    name: str = ""  # the follower's node name (from its acks)
    stamp_ns: int = -1  # newest state acked
    grant_ns: int = 0  # the simulation may integrate from t < grant_ns - EPS_NS
    commanded_ns: int | None = None  # newest stamp for which a steering command was announced
    acks: int = 0
    alive: bool = True
    expected: bool = False  # there at the start: waited for from t = 0 (before any ack)

    @property
    def label(self) -> str:
        return self.name or self.key


class Barrier:
    """The simulation side: which followers hold the period that starts at stamp t."""

    def __init__(self) -> None:
        self.followers: dict[str, FollowerState] = {}
        self.last_command_ns: int | None = None  # newest command stamp received
        self.dropped = 0  # followers dropped as dead (or never acking at the start)
        self.joined = 0
        self._hold_from: int | None = None  # cache: the first t at which a follower holds (None: stale)

    def expect(self, key: str) -> None:
        """A follower present at the start: the simulation waits for its first ack at t = 0."""
        f = self.followers.setdefault(key, FollowerState(key))
        f.expected = True
        self._hold_from = None

    def ack(self, key: str, name: str, stamp_ns: int, grant_ns: int, commanded: bool) -> bool:
        """Record an ack; True if it (re)joins a follower (first ack, or alive again)."""
        f = self.followers.get(key)
        new = f is None or f.acks == 0 or not f.alive
        if f is None:
            f = self.followers[key] = FollowerState(key)
        f.name = name or f.name
        f.stamp_ns = stamp_ns
        f.grant_ns = grant_ns
        if commanded:
            f.commanded_ns = stamp_ns
        elif f.commanded_ns is not None and f.commanded_ns > stamp_ns + EPS_NS:  # time went back
            f.commanded_ns = None
        f.acks += 1
        f.alive = True
        self._hold_from = None
        if new:
            self.joined += 1
        return new

    def command(self, stamp_ns: int) -> None:
        """A steering command stamped ``stamp_ns`` arrived (valid or not)."""
        if self.last_command_ns is None or stamp_ns > self.last_command_ns:
            self.last_command_ns = stamp_ns
            self._hold_from = None

    def holds(self, t_ns: int) -> bool:
        """Does any live follower hold the period starting at ``t_ns``? (O(1) between changes:
        the per-cycle check of the simulation.)"""
        if self._hold_from is None:
            live = [f for f in self.followers.values() if f.alive and (f.acks or f.expected)]
            bounds = [-(1 << 62) if not self.command_arrived(f) else f.grant_ns - EPS_NS for f in live]
            self._hold_from = min(bounds, default=1 << 62)
        return t_ns >= self._hold_from

    def waiting_for(self, t_ns: int) -> list[FollowerState]:
        """The live followers that hold the period starting at ``t_ns``: not granted that far,
        or a command they announced has not arrived yet."""
        out = []
        for f in self.followers.values():
            if not f.alive or (f.acks == 0 and not f.expected):
                continue
            if t_ns >= f.grant_ns - EPS_NS or not self.command_arrived(f):
                out.append(f)
        return out

    def command_arrived(self, f: FollowerState) -> bool:
        """Has the last command ``f`` announced arrived (a command stamped at least that, to EPS)?"""
        if f.commanded_ns is None:
            return True
        return self.last_command_ns is not None and self.last_command_ns >= f.commanded_ns - EPS_NS

    def give_up(self, key: str) -> bool:
        """Stop waiting for an expected follower that never acknowledged (it joins with its first
        ack); True if it was such a follower."""
        f = self.followers.get(key)
        if f is None or f.acks or not f.expected:
            return False
        f.expected = False
        self.dropped += 1
        self._hold_from = None
        return True

    def lost(self, key: str) -> FollowerState | None:
        """Liveliness of a follower lost: drop it; the state if it was live."""
        f = self.followers.get(key)
        if f is None or not f.alive:
            return None
        f.alive = False
        self.dropped += 1
        self._hold_from = None
        return f

    def live(self) -> list[FollowerState]:
        return [f for f in self.followers.values() if f.alive and (f.acks or f.expected)]

    def dead(self) -> list[FollowerState]:
        return [f for f in self.followers.values() if not f.alive]


class AckPolicy:
    """The follower side: when to ack, and what to grant.

    ``on_state(stamp_ns, next_ns, output)`` after handling a state returns the grant to send
    (an ack is due) or None. An ack is due on the first state, when time goes back, when the
    follower published an output for this state, when the state is at or past the last grant
    (the simulation waits there), and for observers every ``every_ns``. The grant is ``next_ns``
    (the follower's next output instant) if given, else ``stamp + window_ns``; never at or before
    the state itself (then the simulation waits for the next state's ack).
    """

    def __init__(self, window_ns: int = 0, every_ns: int | None = None) -> None:
        self.window_ns = window_ns
        self.every_ns = every_ns
        self.grant_ns: int | None = None
        self.last_ack_ns: int | None = None
        self.last_stamp_ns: int | None = None
        self.acks = 0

    def on_state(self, stamp_ns: int, next_ns: int | None = None, output: bool = False) -> int | None:
        due = (output or self.grant_ns is None or self.last_stamp_ns is None
               or stamp_ns < self.last_stamp_ns - EPS_NS or stamp_ns >= self.grant_ns - EPS_NS
               or (self.every_ns is not None and self.last_ack_ns is not None
                   and stamp_ns >= self.last_ack_ns + self.every_ns - EPS_NS))
        self.last_stamp_ns = stamp_ns
        if not due:
            return None
        grant = next_ns if next_ns is not None else stamp_ns + self.window_ns
        grant = max(grant, stamp_ns + 2 * EPS_NS)
        self.grant_ns = grant
        self.last_ack_ns = stamp_ns
        self.acks += 1
        return grant


def cdr_header(data: bytes) -> tuple[int, int, int] | None:
    """``(sec, nanosec, offset)`` of a serialized message that starts with a ``std_msgs/Header``
    in plain little-endian CDR (what rclpy and chassis_sim send): the stamp and the offset of the
    first float64 after ``frame_id`` (aligned to 8 from the end of the encapsulation header).
    None for another encapsulation or a truncated message (then deserialize it instead)."""
    if len(data) < 16 or data[0] != 0 or data[1] != 1:
        return None
    sec, nsec, n = _HEADER.unpack_from(data, 4)
    end = 16 + n
    if n == 0 or end > len(data):
        return None
    return sec, nsec, end + (-(end - 4)) % 8


_HEADER = struct.Struct("<iII")


def same_vehicle(ack_topic: str, namespace: str) -> bool:
    """Is ``ack_topic`` (``<follower namespace>/<follower>/step_ack``) a follower of the simulation
    in ``namespace``? Followers of one vehicle share its namespace (``-r __ns:=/car2`` on every node
    of that vehicle), so two namespaced simulations on one domain do not wait for each other's
    followers."""
    follower_ns = "/".join(ack_topic.rstrip("/").split("/")[:-2])
    return "/" + follower_ns.strip("/") == "/" + namespace.strip("/")


def cdr_stamp_ns(data: bytes) -> int | None:
    """The leading ``builtin_interfaces/Time`` (a Header's stamp, or Clock.clock) of a serialized
    message, in ns; None if too short."""
    if len(data) < 12:
        return None
    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nsec


# ---------------------------------------------------------------------------------------------
# rclpy layers
# ---------------------------------------------------------------------------------------------
def ack_qos() -> Any:
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE, liveliness=LivelinessPolicy.AUTOMATIC,
                      liveliness_lease_duration=Duration(nanoseconds=int(LEASE * 1e9)))


class FollowerAck:
    """A follower's ack publisher (``~/step_ack``) and policy. Call :meth:`handled` after each
    state (after publishing what was computed from it)."""

    def __init__(self, node: Any, window: float = 0.0, every: float | None = None) -> None:
        from shimmy_msgs.msg import StepAck

        self.policy = AckPolicy(to_ns(window), None if every is None else to_ns(every))
        self.pub = node.create_publisher(StepAck, ACK_TOPIC, ack_qos())
        self.msg = StepAck()
        self.msg.follower = node.get_fully_qualified_name()

    def handled(self, stamp_ns: int, next_s: float | None = None, output: bool = False,
                commanded: bool = False) -> bool:
        grant = self.policy.on_state(stamp_ns, None if next_s is None or not math.isfinite(next_s)
                                     else to_ns(next_s), output or commanded)
        if grant is None:
            return False
        m = self.msg
        m.stamp.sec, m.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        m.grant.sec, m.grant.nanosec = divmod(grant, 1_000_000_000)
        m.commanded = commanded
        self.pub.publish(m)
        return True

    def handled_stamp(self, stamp: Any, next_s: float | None = None, output: bool = False,
                      commanded: bool = False) -> bool:
        return self.handled(stamp.sec * 1_000_000_000 + stamp.nanosec, next_s, output, commanded)


def recorder_ack(node: Any, topic: str) -> Callable[[bytes], None] | None:
    """For the recorder: an ack callback taking each serialized message of ``topic`` once
    written, if ``topic`` is the sync topic (:data:`RECORDER_SYNC_TOPIC`); else None."""
    if topic != RECORDER_SYNC_TOPIC:
        return None
    ack = FollowerAck(node, window=RECORDER_WINDOW, every=RECORDER_WINDOW / 2)

    def written(data: bytes) -> None:
        ns = cdr_stamp_ns(data)
        if ns is not None:
            ack.handled(ns)
    return written


SERVICE_PERIOD = 0.05  # s of wall time between a FollowerLoop's executor passes (timers, services, events)


class FollowerLoop:
    """A follower's main loop in place of ``executor.spin``: its busy subscriptions (the 200 Hz
    state topics, x the real-time factor in fast mode) are served from a wait set of their own,
    the rest (timers, parameter services, events, other subscriptions) by an executor pass every
    :data:`SERVICE_PERIOD` of wall time or when a timer is due.

    Why: an rclpy executor pass costs ~170 µs of CPU whatever is ready (it rebuilds its wait set
    from every entity of the node), a wait set of a few subscriptions ~3 µs; in lock-step a
    follower is woken for nearly every state, so the executor pass per state was most of a
    follower's CPU and of each round trip's latency (benchmarks/bench_nodes.py, docs/nodes.md).
    Messages are taken and handed to the subscriptions' own callbacks exactly as the executor
    would (with the MessageInfo if the callback takes it), in order per subscription; the
    executor passes may serve the same subscriptions too.

    ``subs`` returns the busy subscriptions (asked again after each executor pass, so a list that
    grows, like the recorder's, is followed); ``until`` ends the loop when it returns True.
    """

    def __init__(self, node: Any, subs: Callable[[], Iterable[Any]], period: float = SERVICE_PERIOD) -> None:
        self.node = node
        self.subs_fn = subs
        self.period = period
        self.passes = 0  # executor passes
        self.wakes = 0  # wait-set wakes with a message
        self._subs: list[Any] = []
        self._by_ptr: dict[int, tuple[Any, Any, bool]] = {}
        self._ws: Any = None
        self._entered: list[Any] = []

    def _rebuild(self) -> None:
        subs = list(self.subs_fn())
        if self._ws is not None and len(subs) == len(self._subs) and all(
                a is b for a, b in zip(subs, self._subs, strict=True)):
            return
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.subscription import Subscription

        self._release()
        ctx = self.node.context.handle
        for h in (ctx, *(s.handle for s in subs)):
            h.__enter__()
            self._entered.append(h)
        self._subs = subs
        self._by_ptr = {s.handle.pointer: (s, s.handle, s._callback_type == Subscription.CallbackType.WithMessageInfo)
                        for s in subs}
        self._ws = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, ctx) if subs else None

    def _release(self) -> None:
        while self._entered:
            self._entered.pop().__exit__(None, None, None)
        self._ws = None
        self._subs = []
        self._by_ptr = {}

    def _service_delay(self) -> float:
        delay = self.period
        for tmr in self.node.timers:
            try:
                ns = tmr.time_until_next_call()
            except Exception:  # canceled or destroyed
                continue
            if ns is not None and not tmr.is_canceled():
                delay = min(delay, max(ns * 1e-9, 0.0))
        return delay

    def wait_and_take(self, timeout: float) -> int:
        """Wait up to ``timeout`` s for a message on the busy subscriptions; take one from each
        ready one and run its callback (a :class:`Drain` callback takes the rest); how many."""
        ws = self._ws
        if ws is None:
            return 0
        ws.clear_entities()
        for s in self._subs:
            ws.add_subscription(s.handle)
        ws.wait(int(timeout * 1e9))
        n = 0
        for ptr in ws.get_ready_entities("subscription"):
            entry = self._by_ptr.get(ptr)
            if entry is None:
                continue
            sub, handle, with_info = entry
            taken = handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                continue
            if with_info:
                sub.callback(taken[0], taken[1])
            else:
                sub.callback(taken[0])
            n += 1
        if n:
            self.wakes += 1
        return n

    def run(self, executor: Any, stop: Any, until: Callable[[], bool] | None = None) -> None:
        import time

        import rclpy

        from shimmy_ros.nodes.lifecycle import spin_ready

        context = self.node.context
        try:
            next_service = 0.0
            while not stop and (until is None or not until()):
                now = time.monotonic()
                if now >= next_service:
                    spin_ready(executor, limit=100)
                    self.passes += 1
                    if not rclpy.ok(context=context):
                        break
                    self._rebuild()
                    now = time.monotonic()
                    next_service = now + self._service_delay()
                if self._ws is None:  # nothing busy yet: the executor waits for everything
                    executor.spin_once(timeout_sec=max(next_service - now, 0.0))
                    continue
                self.wait_and_take(max(next_service - now, 0.0))
        finally:
            self._release()


def follower_loop(subs: Callable[[Any], Iterable[Any]]) -> Callable[[Any, Any, Any], int]:
    """A ``loop`` for :func:`shimmy_ros.nodes.lifecycle.run_node`: a :class:`FollowerLoop` over
    ``subs(node)`` until stopped; exit status 0."""
    def loop(node: Any, executor: Any, stop: Any) -> int:
        FollowerLoop(node, lambda: subs(node)).run(executor, stop)
        return 0
    return loop


class Drain:
    """A subscription callback that, after the message the executor handed over, takes up to
    ``limit`` more already waiting in the same subscription (one executor pass per batch instead
    of per message: what keeps a follower's CPU per state low in fast mode). Order is kept.

        cb = Drain(self._on_body)
        cb.sub = self.create_subscription(BodyState, "/chassis/body_state", cb, qos)
    """

    __slots__ = ("fn", "sub", "limit")

    def __init__(self, fn: Callable[[Any], None], limit: int = 100) -> None:
        self.fn = fn
        self.sub: Any = None
        self.limit = limit

    def __call__(self, msg: Any) -> None:
        self.fn(msg)
        sub = self.sub
        if sub is None:
            return
        for _ in range(self.limit):
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            self.fn(taken[0])


def take_and_dispatch(sub: Any, limit: int = 1000) -> int:
    """Take the messages waiting in ``sub`` and run its callback on each, as the executor would
    (with the MessageInfo if the callback takes it); returns how many."""
    n = 0
    handle = sub.handle
    with handle:
        taken = handle.take_message(sub.msg_type, sub.raw)
    if taken is None:  # the common case, once per cycle: nothing waiting
        return 0
    from rclpy.subscription import Subscription

    with_info = sub._callback_type == Subscription.CallbackType.WithMessageInfo
    while True:
        msg, info = taken
        if with_info:
            sub.callback(msg, info)
        else:
            sub.callback(msg)
        n += 1
        if n >= limit:
            return n
        with handle:
            taken = handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            return n


def wait_any(subs: Iterable[Any], context: Any, timeout: float, services: Iterable[Any] = ()) -> bool:
    """Block until one of ``subs`` has a message, one of ``services`` a request, or ``timeout`` s
    passed (a wait set of these entities only: much cheaper than an executor pass). Returns
    whether a service has a request (to be served by an executor pass)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    subs = list(subs)
    services = list(services)
    with ExitStack() as stack:
        for s in (*subs, *services):
            stack.enter_context(s.handle)
        stack.enter_context(context.handle)
        ws = _rclpy.WaitSet(len(subs), 0, 0, 0, len(services), 0, context.handle)
        ws.clear_entities()
        for s in subs:
            ws.add_subscription(s.handle)
        for s in services:
            ws.add_service(s.handle)
        ws.wait(int(timeout * 1e9))
        return bool(services) and bool(ws.get_ready_entities("service"))


class AckHub:
    """chassis_sim's side: one subscription per ack topic (found on the graph by type), the
    :class:`Barrier`, liveliness events -> dead followers."""

    def __init__(self, node: Any, log: Callable[[str, str], None]) -> None:
        self.node = node
        self.barrier = Barrier()
        self.subs: dict[str, Any] = {}
        self.log = log  # (level, text)
        self.dead_since: float | None = None

    def discover(self) -> list[str]:
        """Subscribe to ack topics that appeared; returns the new topic names."""
        from rclpy.event_handler import SubscriptionEventCallbacks
        from shimmy_msgs.msg import StepAck

        new: list[str] = []
        try:
            names = self.node.get_topic_names_and_types()
        except Exception:  # context shutting down
            return new
        ns = self.node.get_namespace()
        for name, types in names:
            if name in self.subs or ACK_TYPE not in types or not same_vehicle(name, ns):
                continue
            events = SubscriptionEventCallbacks(liveliness=functools.partial(self._on_liveliness, name))
            self.subs[name] = self.node.create_subscription(
                StepAck, name, functools.partial(self._on_ack, name), ack_qos(), event_callbacks=events)
            new.append(name)
        return new

    def matched(self) -> bool:
        """Every ack topic's publishers (graph) are matched by our subscription."""
        for name, sub in self.subs.items():
            if sub.get_publisher_count() < len(self.node.get_publishers_info_by_topic(name)):
                return False
        return True

    def publishing(self) -> list[str]:
        """Ack topics that have a publisher now."""
        return [n for n, s in self.subs.items() if s.get_publisher_count() > 0]

    def _on_ack(self, key: str, msg: Any) -> None:
        b = self.barrier
        if b.ack(key, msg.follower, msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec,
                 msg.grant.sec * 1_000_000_000 + msg.grant.nanosec, bool(msg.commanded)):
            f = b.followers[key]
            self.log("info", f"lock-step: follower {f.label} acknowledges (t = {f.stamp_ns * 1e-9:.4f} s)")

    def _on_liveliness(self, key: str, info: Any) -> None:
        if info.alive_count_change < 0 or (info.alive_count == 0 and info.not_alive_count > 0):
            f = self.barrier.lost(key)
            if f is not None:
                import time

                self.dead_since = time.monotonic()
                self.log("warn", f"follower {f.label} lost its liveliness (process gone?): "
                                 "continuing without it")

    def take(self) -> int:
        return sum(take_and_dispatch(s) for s in self.subs.values())
