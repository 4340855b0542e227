"""ROS-free reader: a recording (``.mcap`` file or bag directory) as per-topic numpy arrays.

Messages are decoded with ``mcap_ros2`` from the ``ros2msg`` schemas stored in the file itself,
so no ROS install and no message package is needed. Works on files of this package's
:class:`~shimmy_ros.recording.writer.BagWriter` and on rosbag2's (chunked, uncompressed or
zstd/lz4). A file cut off by a crash (no summary/footer) is read with the recovery scanner of
:mod:`.recover` and listed in :attr:`Recording.incomplete`.

>>> rec = Recording("bags/shimmy_2025_01_01-12_00_00")            # doctest: +SKIP
>>> a = rec.arrays("/wheel_states")                               # doctest: +SKIP
>>> a["t"].shape, a["steer_angle"].shape                          # doctest: +SKIP
((30000,), (30000, 4))

Array layout (:meth:`Recording.arrays`):

- ``t``: header stamp [s] when the message has a first-level ``std_msgs/Header header``, else
  the log (receive) time [s]; ``log_time``/``publish_time`` [s] (float64) and
  ``log_time_ns``/``publish_time_ns`` (int64);
- every primitive field flattened with dotted names (``header.stamp.sec``, ``pose.position.x``):
  scalars shape ``(N,)``, fixed arrays ``T[K]`` shape ``(N, K)``, variable arrays ``(N, K)`` when
  every message has the same length, else an object array of 1-D arrays; strings are ``str``
  arrays; numeric dtypes follow the ``.msg`` types;
- arrays of nested messages (``DiagnosticStatus[] status``) are object arrays holding, per
  message, a list of dicts.
"""

from __future__ import annotations

import logging
import operator
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap_ros2.decoder import DecoderFactory

from .errors import BagReadError, MessageDefinitionError
from .msgdefs import MessageSpec, parse_schema, short_type_name, type_closure
from .recover import ScanReport, bag_files, is_complete, scan

log = logging.getLogger(__name__)
PathLike = str | os.PathLike[str]

DTYPES: dict[str, Any] = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.int8,
    "float32": np.float32,
    "float64": np.float64,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
}
RESERVED = ("t", "log_time", "publish_time", "log_time_ns", "publish_time_ns")


@dataclass
class _Raw:
    """Undecoded messages of one topic: times, bytes and the schema each was written with."""

    log_ns: list[int] = field(default_factory=list)
    pub_ns: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)
    schemas: list[Schema | None] = field(default_factory=list)


@dataclass
class _Topic:
    name: str
    type: str
    message_encoding: str
    count: int = 0


class _IndexedFile:
    """A complete file: read per topic through its index."""

    def __init__(self, path: Path):
        self.path = path
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        if summary is None:
            raise BagReadError(f"{path} has no summary")
        self.schemas = dict(summary.schemas)
        self.channels = dict(summary.channels)
        stats = summary.statistics
        self.counts: dict[int, int] = dict(stats.channel_message_counts) if stats else {}

    def collect(self, topic: str, raw: _Raw) -> None:
        with open(self.path, "rb") as f:
            reader = make_reader(f)
            for schema, _channel, msg in reader.iter_messages(topics=[topic], log_time_order=True):
                raw.log_ns.append(msg.log_time)
                raw.pub_ns.append(msg.publish_time)
                raw.data.append(msg.data)
                raw.schemas.append(schema)


class _ScannedFile:
    """A file without summary: read once with the recovery scanner, messages kept in memory."""

    def __init__(self, path: Path):
        self.path = path
        self.by_topic: dict[str, _Raw] = {}

        def keep(schema: Schema | None, channel: Channel, msg: Message) -> None:
            raw = self.by_topic.setdefault(channel.topic, _Raw())
            raw.log_ns.append(msg.log_time)
            raw.pub_ns.append(msg.publish_time)
            raw.data.append(msg.data)
            raw.schemas.append(schema)

        self.report: ScanReport = scan(path, keep)
        self.schemas = dict(self.report.schemas)
        self.channels = dict(self.report.channels)
        self.counts = {
            ch.id: len(self.by_topic[ch.topic].data) if ch.topic in self.by_topic else 0
            for ch in self.channels.values()
        }

    def collect(self, topic: str, raw: _Raw) -> None:
        mine = self.by_topic.get(topic)
        if mine is None:
            return
        raw.log_ns += mine.log_ns
        raw.pub_ns += mine.pub_ns
        raw.data += mine.data
        raw.schemas += mine.schemas


class Recording:
    """A recording: one ``.mcap`` file, a bag directory (split files included) or a list of files.

    :attr files: the ``.mcap`` files read, in order.
    :attr incomplete: files without summary/footer (cut off by a crash), read by stream scanning,
        mapped to their :class:`~shimmy_ros.recording.recover.ScanReport`.
    :attr warnings: human-readable notes (incomplete files, skipped damage).
    """

    def __init__(self, path: PathLike | list[PathLike]):
        paths = [Path(p) for p in path] if isinstance(path, list) else [Path(path)]
        files: list[Path] = []
        for p in paths:
            if p.is_dir():
                found = bag_files(p)
                if not found:
                    raise BagReadError(f"no .mcap files in {p}")
                files += found
            elif p.is_file():
                files.append(p)
            else:
                raise BagReadError(f"{p}: no such file or directory")
        self.path = paths[0] if len(paths) == 1 else None
        self.files = files
        self.incomplete: dict[Path, ScanReport] = {}
        self.warnings: list[str] = []
        self._sources: list[_IndexedFile | _ScannedFile] = []
        for f in files:
            self._sources.append(self._open(f))
        self._topics: dict[str, _Topic] = {}
        for src in self._sources:
            for ch in src.channels.values():
                schema = src.schemas.get(ch.schema_id)
                type_name = schema.name if schema else ""
                t = self._topics.get(ch.topic)
                if t is None:
                    t = self._topics[ch.topic] = _Topic(ch.topic, type_name, ch.message_encoding)
                elif type_name and t.type and short_type_name(t.type) != short_type_name(type_name):
                    self.warnings.append(f"{ch.topic}: recorded as {t.type} and as {type_name} in {src.path}")
                t.count += src.counts.get(ch.id, 0)
        self._cache: dict[str, dict[str, np.ndarray]] = {}

    def _open(self, path: Path) -> _IndexedFile | _ScannedFile:
        try:
            if is_complete(path):
                return _IndexedFile(path)
        except (McapError, OSError, ValueError) as err:
            log.warning("%s: index unreadable (%s); scanning it", path, err)
        try:
            src = _ScannedFile(path)
        except Exception as err:
            raise BagReadError(f"cannot read {path}: {err}") from err
        rep = src.report
        self.incomplete[path] = rep
        text = (
            f"{path} is incomplete (no summary/footer, writer probably killed): read "
            f"{rep.messages_kept} messages from {rep.chunks_kept} complete chunks; discarded "
            f"{rep.records_discarded} records, {rep.bytes_discarded} bytes ({rep.stop_reason})"
        )
        self.warnings.append(text)
        log.warning("%s", text)
        return src

    # -- queries -------------------------------------------------------------------------------

    @property
    def complete(self) -> bool:
        """False if any file had to be read without its index."""
        return not self.incomplete

    def topics(self) -> list[str]:
        """Topic names, sorted."""
        return sorted(self._topics)

    def topic_type(self, topic: str) -> str:
        return self._topic(topic).type

    def topic_types(self) -> dict[str, str]:
        return {name: t.type for name, t in sorted(self._topics.items())}

    def message_count(self, topic: str | None = None) -> int:
        if topic is None:
            return sum(t.count for t in self._topics.values())
        return self._topic(topic).count

    def _topic(self, topic: str) -> _Topic:
        try:
            return self._topics[topic]
        except KeyError:
            raise BagReadError(f"no topic {topic} in recording; topics: {', '.join(self.topics())}") from None

    def _raw(self, topic: str) -> _Raw:
        self._topic(topic)
        raw = _Raw()
        for src in self._sources:
            src.collect(topic, raw)
        if raw.log_ns:
            order = np.argsort(np.asarray(raw.log_ns, dtype=np.uint64), kind="stable")
            if np.any(order[1:] < order[:-1]):
                raw = _Raw(
                    [raw.log_ns[i] for i in order],
                    [raw.pub_ns[i] for i in order],
                    [raw.data[i] for i in order],
                    [raw.schemas[i] for i in order],
                )
        return raw

    def raw_messages(self, topic: str) -> Iterator[tuple[int, int, bytes]]:
        """``(log_time_ns, publish_time_ns, cdr_bytes)`` in log-time order."""
        raw = self._raw(topic)
        yield from zip(raw.log_ns, raw.pub_ns, raw.data, strict=True)

    def messages(self, topic: str) -> Iterator[tuple[int, int, Any]]:
        """``(log_time_ns, publish_time_ns, decoded)`` in log-time order; ``decoded`` is an
        ``mcap_ros2`` object with the message's fields as attributes."""
        raw = self._raw(topic)
        decoders = _Decoders(topic)
        for log_ns, pub_ns, data, schema in zip(raw.log_ns, raw.pub_ns, raw.data, raw.schemas, strict=True):
            yield log_ns, pub_ns, decoders.decoder(schema)(data)

    def arrays(self, topic: str) -> dict[str, np.ndarray]:
        """Per-field numpy arrays of ``topic`` (see the module docstring for the layout)."""
        if topic in self._cache:
            return self._cache[topic]
        raw = self._raw(topic)
        decoders = _Decoders(topic)
        schema = next((s for s in raw.schemas if s is not None), None)
        if schema is None:
            if raw.data:
                raise BagReadError(f"{topic}: messages have no schema; cannot decode")
            # no message: build the columns from any schema of this topic's channels
            schema = self._any_schema(topic)
        if schema is None:
            raise BagReadError(f"{topic}: no schema in the recording")
        flattener = decoders.flattener(schema)
        decoded = []
        for data, s in zip(raw.data, raw.schemas, strict=True):
            if s is not None and s is not schema and (s.name, s.data) != (schema.name, schema.data):
                raise BagReadError(
                    f"{topic}: recorded with different definitions of {schema.name}; read the files separately"
                )
            decoded.append(decoders.decoder(schema)(data))
        out = flattener.columns(decoded)
        log_ns = np.asarray(raw.log_ns, dtype=np.int64)
        pub_ns = np.asarray(raw.pub_ns, dtype=np.int64)
        out["log_time_ns"] = log_ns
        out["publish_time_ns"] = pub_ns
        out["log_time"] = log_ns * 1e-9
        out["publish_time"] = pub_ns * 1e-9
        if flattener.spec.has_header:
            out["t"] = out["header.stamp.sec"].astype(np.float64) + out["header.stamp.nanosec"] * 1e-9
        else:
            out["t"] = out["log_time"].copy()
        self._cache[topic] = out
        return out

    def _any_schema(self, topic: str) -> Schema | None:
        for src in self._sources:
            for ch in src.channels.values():
                if ch.topic == topic and ch.schema_id in src.schemas:
                    return src.schemas[ch.schema_id]
        return None

    def __repr__(self) -> str:
        state = "complete" if self.complete else f"{len(self.incomplete)} incomplete file(s)"
        where = self.path or self.files
        return f"Recording({where!s}, {len(self.files)} files, {len(self._topics)} topics, {state})"


def read_recording(path: PathLike | list[PathLike]) -> Recording:
    """Open a recording (file, bag directory or list of files)."""
    return Recording(path)


# --------------------------------------------------------------------------------------------
# Decoding and flattening


class _Decoders:
    def __init__(self, topic: str):
        self.topic = topic
        self._decoders: dict[tuple[str, bytes], Callable[[bytes], Any]] = {}
        self._flatteners: dict[tuple[str, bytes], _Flattener] = {}

    def decoder(self, schema: Schema | None) -> Callable[[bytes], Any]:
        if schema is None:
            raise BagReadError(f"{self.topic}: message without schema; cannot decode")
        key = (schema.name, schema.data)
        dec = self._decoders.get(key)
        if dec is None:
            if schema.encoding != "ros2msg":
                raise BagReadError(
                    f"{self.topic}: schema encoding {schema.encoding!r} of {schema.name} "
                    "is not supported (only ros2msg)"
                )
            try:
                found = DecoderFactory().decoder_for("cdr", schema)
            except Exception as err:
                raise BagReadError(f"{self.topic}: cannot build a decoder for {schema.name}: {err}") from err
            if found is None:
                raise BagReadError(f"{self.topic}: no decoder for {schema.name}")
            dec = found
            self._decoders[key] = dec
        return dec

    def flattener(self, schema: Schema) -> _Flattener:
        key = (schema.name, schema.data)
        fl = self._flatteners.get(key)
        if fl is None:
            try:
                specs = parse_schema(schema.name, schema.data.decode("utf-8"))
                type_closure(schema.name, specs)
            except (MessageDefinitionError, UnicodeDecodeError) as err:
                raise BagReadError(f"{self.topic}: schema of {schema.name} not understood: {err}") from err
            fl = self._flatteners[key] = _Flattener(short_type_name(schema.name), specs)
        return fl


@dataclass
class _Column:
    name: str
    getter: Callable[[Any], Any]
    kind: str  # "scalar", "string", "fixed", "var", "objects"
    dtype: Any = None
    size: int | None = None


class _Flattener:
    def __init__(self, root: str, specs: dict[str, MessageSpec]):
        self.spec = specs[root]
        self.specs = specs
        self.cols: list[_Column] = []
        self._walk(self.spec, "")
        names = [c.name for c in self.cols]
        for c in self.cols:
            if c.name in RESERVED:
                c.name = "msg." + c.name
        assert len(set(names)) == len(names)

    def _walk(self, spec: MessageSpec, prefix: str) -> None:
        for f in spec.fields:
            name = prefix + f.name
            getter = operator.attrgetter(name)
            if f.is_primitive:
                string = f.base_type in ("string", "wstring")
                if f.array is None:
                    self.cols.append(_Column(name, getter, "string" if string else "scalar", DTYPES.get(f.base_type)))
                elif string:
                    self.cols.append(_Column(name, getter, "objects"))
                elif f.array == "fixed":
                    self.cols.append(_Column(name, getter, "fixed", DTYPES[f.base_type], f.size))
                else:
                    self.cols.append(_Column(name, getter, "var", DTYPES[f.base_type]))
            elif f.array is None:
                self._walk(self.specs[f.base_type], name + ".")
            else:
                self.cols.append(_Column(name, getter, "objects"))

    def columns(self, msgs: list[Any]) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {}
        n = len(msgs)
        for c in self.cols:
            values = [c.getter(m) for m in msgs]
            if c.kind == "scalar":
                out[c.name] = np.array(values, dtype=c.dtype)
            elif c.kind == "string":
                out[c.name] = np.array(values, dtype=str) if n else np.zeros(0, dtype="<U1")
            elif c.kind == "fixed":
                out[c.name] = _stack(values, c.dtype, c.size)
            elif c.kind == "var":
                rows = [_as_1d(v, c.dtype) for v in values]
                lengths = {len(r) for r in rows}
                if len(lengths) <= 1:
                    k = lengths.pop() if lengths else 0
                    out[c.name] = np.stack(rows) if n else np.zeros((0, k), dtype=c.dtype)
                else:
                    obj = np.empty(n, dtype=object)
                    for i, r in enumerate(rows):
                        obj[i] = r
                    out[c.name] = obj
            else:
                obj = np.empty(n, dtype=object)
                for i, v in enumerate(values):
                    obj[i] = _to_python(v)
                out[c.name] = obj
        return out


def _as_1d(v: Any, dtype: Any) -> np.ndarray:
    if isinstance(v, bytes | bytearray | memoryview):
        return np.frombuffer(bytes(v), dtype=np.uint8).astype(dtype, copy=False)
    return np.asarray(v, dtype=dtype).reshape(-1)


def _stack(values: list[Any], dtype: Any, size: int | None) -> np.ndarray:
    if not values:
        return np.zeros((0, size or 0), dtype=dtype)
    if isinstance(values[0], bytes | bytearray | memoryview):
        return np.stack([_as_1d(v, dtype) for v in values])
    return np.array(values, dtype=dtype).reshape(len(values), -1)


def _to_python(v: Any) -> Any:
    """Decoded message (or list of them) -> plain dicts/lists."""
    if isinstance(v, list | tuple):
        return [_to_python(x) for x in v]
    slots = getattr(type(v), "__slots__", None)
    if slots and not isinstance(v, str | bytes):
        return {s: _to_python(getattr(v, s)) for s in slots}
    if isinstance(v, bytes | bytearray):
        return bytes(v)
    return v


__all__ = ["Recording", "read_recording", "DTYPES"]
