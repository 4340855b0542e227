"""QoS profiles described in words, from the profile objects themselves (so help texts, logs and
docs cannot drift from what a node really uses)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

_RELIABILITY = {ReliabilityPolicy.RELIABLE: "reliable", ReliabilityPolicy.BEST_EFFORT: "best-effort",
                ReliabilityPolicy.SYSTEM_DEFAULT: "system-default reliability"}
_DURABILITY = {DurabilityPolicy.VOLATILE: "volatile", DurabilityPolicy.TRANSIENT_LOCAL: "transient-local",
               DurabilityPolicy.SYSTEM_DEFAULT: "system-default durability"}


def history_text(qos: QoSProfile) -> str:
    """``keep-all`` or ``keep-last N``."""
    if qos.history == HistoryPolicy.KEEP_ALL:
        return "keep-all"
    if qos.history == HistoryPolicy.KEEP_LAST:
        return f"keep-last {int(qos.depth)}"
    return f"system-default history (depth {int(qos.depth)})"


def qos_text(qos: QoSProfile) -> str:
    """E.g. ``reliable, keep-all, volatile`` or ``best-effort, keep-last 10, volatile``."""
    rel = _RELIABILITY.get(qos.reliability, str(qos.reliability).lower())
    dur = _DURABILITY.get(qos.durability, str(qos.durability).lower())
    return f"{rel}, {history_text(qos)}, {dur}"
