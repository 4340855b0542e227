"""What happens to the steering commands before chassis_sim sees them, and who else publishes its topics.

:class:`CommandLink` sits between the ``/steering/command`` subscription and the node's command
gate. The subscription takes the *serialized* message (``raw=True``) and the link deserializes it
itself, so that every loss on the way is counted instead of being invisible:

* **Sequence gaps** — rmw gives every sample the publisher's sequence number
  (``MessageInfo.publication_sequence_number``, per publisher GID). A gap between two samples
  of one publisher is a message that was published but never reached the node: overwritten in
  the subscription's keep-last queue (depth :data:`COMMAND_QUEUE_DEPTH`) while the node was busy,
  or dropped by the publisher's own keep-last history before it was delivered. This is how the
  burst loss (10,000 sent at 5 kHz, ~3,400 taken) is counted exactly.
* **Middleware lost-sample events** — the subscription's ``message_lost`` event
  (``SubscriptionEventCallbacks``): what the DDS reader itself reports as lost (e.g. samples a
  best-effort publisher sent that never arrived).
* **Malformed payloads** — a payload that does not deserialize as SteeringCommand (truncated CDR,
  an empty payload, another type): with a typed subscription rmw drops it inside ``take`` with
  no count; here it is counted and logged, and the node keeps running.

:func:`other_publishers` lists publishers of topics a node should be the only one to publish
(chassis_sim: its state topics and ``/clock``): two simulations on one ROS domain interleave
their states (stamp reversals) and fight over ``/clock``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

COMMAND_QUEUE_DEPTH = 100
"""Keep-last depth of chassis_sim's /steering/command subscription (a stall of the loop of up to
this many commands loses none; beyond it the oldest are overwritten and counted as gaps)."""

# rmw's RMW_MESSAGE_INFO_SEQUENCE_NUMBER_UNSUPPORTED
_SEQ_UNSUPPORTED = 2**64 - 1


def _gid_key(info: Any) -> bytes:
    gid = info.get("publisher_gid") if isinstance(info, dict) else None
    if isinstance(gid, dict):
        data = gid.get("data")
        return bytes(data) if data is not None else b""
    return bytes(gid) if isinstance(gid, (bytes, bytearray, list, tuple)) else b""


@dataclass
class CommandLink:
    """Counts what the middleware dropped or could not decode (see the module docstring)."""

    msg_type: Any
    taken: int = 0  #: payloads taken from the subscription
    malformed: int = 0  #: payloads that did not deserialize
    gap_lost: int = 0  #: messages missing between two sequence numbers of one publisher
    out_of_order: int = 0  #: a sequence number at or below one already seen (reordered/duplicate)
    middleware_lost: int = 0  #: total of the subscription's message_lost events
    last_malformed: str = ""
    sequence_supported: bool | None = None  #: None until the first message says
    _last_seq: dict[bytes, int] = field(default_factory=dict)
    _period_mark: int = 0

    def decode(self, data: bytes, info: Any) -> Any | None:
        """The message, or None if the payload is malformed (counted). Also tracks sequence gaps."""
        from rclpy.serialization import deserialize_message

        self.taken += 1
        self._sequence(info)
        try:
            return deserialize_message(data, self.msg_type)
        except Exception as err:  # noqa: BLE001 - rmw raises RMWError/RuntimeError for bad CDR
            self.malformed += 1
            self.last_malformed = f"{len(data)}-byte payload: {' '.join(str(err).split())[:120]}"
            return None

    def _sequence(self, info: Any) -> None:
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        if seq is None or seq == _SEQ_UNSUPPORTED or seq <= 0:
            if self.sequence_supported is None:
                self.sequence_supported = False
            return
        self.sequence_supported = True
        key = _gid_key(info)
        last = self._last_seq.get(key)
        if last is not None:
            if seq > last + 1:
                self.gap_lost += seq - last - 1
            elif seq <= last:
                self.out_of_order += 1
                return
        self._last_seq[key] = seq

    def on_message_lost(self, event: Any) -> None:
        """``SubscriptionEventCallbacks(message_lost=...)``: the reader's lost-sample count."""
        self.middleware_lost = int(getattr(event, "total_count", self.middleware_lost))

    @property
    def lost(self) -> int:
        """Messages lost before the node (gaps and the middleware's own count; the two can
        overlap when the reader reports a sample it skipped, so this is the larger)."""
        return max(self.gap_lost, self.middleware_lost)

    @property
    def publishers_seen(self) -> int:
        return len(self._last_seq)

    def period_lost(self) -> int:
        """Lost + malformed since the previous call (for a per-period diagnostic level)."""
        total = self.lost + self.malformed
        n, self._period_mark = total - self._period_mark, total
        return n

    def values(self) -> dict[str, Any]:
        """Key/values for the steering-command diagnostic status."""
        return {
            "taken": self.taken,
            "lost_before_node": self.lost,
            "lost_sequence_gaps": self.gap_lost,
            "lost_middleware_events": self.middleware_lost,
            "malformed": self.malformed,
            "last_malformed": self.last_malformed or "none",
            "out_of_order": self.out_of_order,
            "publishers_seen": self.publishers_seen,
            "sequence_numbers": {None: "unknown", True: "yes", False: "not supported by the rmw"}[
                self.sequence_supported],
            "queue_depth": COMMAND_QUEUE_DEPTH,
        }


def other_publishers(node: Any, topics: Iterable[str], own: int = 1) -> dict[str, list[str]]:
    """``{topic: [node names]}`` for the ``topics`` (fully qualified) that have more than ``own``
    publishers: the node's own publisher(s) and at least one more. Endpoints not discovered yet do
    not count."""
    out: dict[str, list[str]] = {}
    for topic in topics:
        try:
            infos = node.get_publishers_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - the context may be shutting down
            continue
        if len(infos) > own:
            names = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)
            out[topic] = names
    return out


def duplicate_text(found: dict[str, list[str]]) -> str:
    topics = sorted(found)
    nodes = sorted({n for names in found.values() for n in names})
    return (f"another publisher of {', '.join(topics[:3])}{' ...' if len(topics) > 3 else ''} "
            f"(publishers: {', '.join(nodes)}): two simulations on one ROS domain interleave their states")
