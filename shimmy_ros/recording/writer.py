"""rosbag2-compatible MCAP bag writer (no ROS import).

A bag is a directory ``<output_dir>/<prefix>_YYYY_MM_DD-HH_MM_SS/`` holding ``<dirname>_0.mcap``,
``<dirname>_1.mcap`` ... (a new file when ``max_bag_size`` or ``max_bag_duration`` is reached) and a
``metadata.yaml`` (``rosbag2_bagfile_information``, version 9, as rosbag2 Kilted writes it).

Each file: profile ``ros2``, ``ros2msg`` schemas (see :mod:`.msgdefs`), ``cdr`` channels with
``offered_qos_profiles`` and ``topic_type_hash`` metadata, chunks (768 KiB by default, chunk CRCs
on), message indexes and a summary. Messages are passed as already-serialized CDR bytes.

The file is written unbuffered: every finished chunk is in the operating system's hands as soon
as it is written, so a process killed with SIGKILL leaves every complete chunk on disk
(see :mod:`.recover`). A chunk is finished when it reaches ``chunk_size`` bytes or when its first
message is ``chunk_interval`` seconds (monotonic clock) old, whichever comes first, so what a
SIGKILL can lose is bounded in time at any message rate; :meth:`BagWriter.flush_due` finishes an
old chunk also when no further message arrives (the recorder calls it from a timer).
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, IndexType, Writer

from .errors import BagWriterError
from .msgdefs import MessageDefinitions, full_type_name

try:
    from importlib.metadata import version as _pkg_version

    _MCAP_VERSION = _pkg_version("mcap")
except Exception:  # pragma: no cover - metadata missing in odd installs
    _MCAP_VERSION = "unknown"

PathLike = str | os.PathLike[str]

METADATA_VERSION = 9
METADATA_FILENAME = "metadata.yaml"
DEFAULT_CHUNK_SIZE = 768 * 1024
DEFAULT_CHUNK_INTERVAL = 1.0
"""Longest time [s] a message waits in the open chunk (in memory) before the chunk is written."""
LIBRARY = f"shimmy_ros recorder (mcap-python {_MCAP_VERSION})"
#: RMW_DURATION_INFINITE in nanoseconds (what rclpy reports for an unset deadline/lifespan).
INFINITE_NS = 0x7FFFFFFFFFFFFFFF
# Bytes a message adds to a file: its record (opcode 1 + length 8 + channel 2 + sequence 4 + two
# times 8) and its message index entry (time 8 + offset 8).
_MESSAGE_OVERHEAD = 31 + 16

HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
LIVELINESS = {
    0: "system_default",
    1: "automatic",
    2: "manual_by_node",
    3: "manual_by_topic",
    4: "unknown",
    5: "best_available",
}
_COMPRESSION = {
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
}


def _rmw_time(ns: int) -> dict[str, int]:
    return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}


@dataclass(frozen=True)
class QosProfile:
    """A QoS profile as rosbag2 stores it; policies are the rmw enum values (rclpy's too).

    Defaults are rclpy's default publisher offer: keep-last 10, reliable, volatile, automatic.
    """

    history: int = 1
    depth: int = 10
    reliability: int = 1
    durability: int = 2
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: int = 1
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self, names: bool = False) -> dict[str, Any]:
        """rosbag2's YAML mapping: enum ints (``names=False``, readable back to Humble) or the
        lower-case names metadata version 9 uses (``names=True``)."""

        def enum(table: Mapping[int, str], value: int) -> int | str:
            return table.get(int(value), "unknown") if names else int(value)

        return {
            "history": enum(HISTORY, self.history),
            "depth": int(self.depth),
            "reliability": enum(RELIABILITY, self.reliability),
            "durability": enum(DURABILITY, self.durability),
            "deadline": _rmw_time(self.deadline_ns),
            "lifespan": _rmw_time(self.lifespan_ns),
            "liveliness": enum(LIVELINESS, self.liveliness),
            "liveliness_lease_duration": _rmw_time(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> QosProfile:
        """Inverse of :meth:`to_dict` (accepts both the int and the name form)."""

        def enum(table: Mapping[int, str], value: Any) -> int:
            if isinstance(value, int):
                return value
            inverse = {v: k for k, v in table.items()}
            return inverse.get(str(value).lower(), 3)

        def ns(t: Mapping[str, Any] | None) -> int:
            if not t:
                return INFINITE_NS
            return int(t.get("sec", 0)) * 1_000_000_000 + int(t.get("nsec", 0))

        return cls(
            history=enum(HISTORY, d.get("history", 1)),
            depth=int(d.get("depth", 0)),
            reliability=enum(RELIABILITY, d.get("reliability", 1)),
            durability=enum(DURABILITY, d.get("durability", 2)),
            deadline_ns=ns(d.get("deadline")),
            lifespan_ns=ns(d.get("lifespan")),
            liveliness=enum(LIVELINESS, d.get("liveliness", 1)),
            liveliness_lease_duration_ns=ns(d.get("liveliness_lease_duration")),
            avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions", False)),
        )


def qos_profiles_yaml(profiles: Sequence[QosProfile]) -> str:
    """The ``offered_qos_profiles`` channel metadata string: a YAML list, int form ("" if none)."""
    if not profiles:
        return ""
    return yaml.safe_dump([p.to_dict(names=False) for p in profiles], sort_keys=False, default_flow_style=False).strip()


def parse_qos_profiles(text: str | list[Any] | None) -> list[QosProfile]:
    """Parse an ``offered_qos_profiles`` value (YAML string or list, int or name form)."""
    if not text:
        return []
    items = yaml.safe_load(text) if isinstance(text, str) else text
    return [QosProfile.from_dict(d) for d in items or []]


@dataclass
class TopicInfo:
    """A topic of the bag: name, type (``pkg/msg/Type``), offered QoS, type hash, schema text."""

    name: str
    type: str
    schema: str
    offered_qos: tuple[QosProfile, ...] = ()
    type_hash: str = ""
    serialization_format: str = "cdr"
    message_count: int = 0

    def channel_metadata(self) -> dict[str, str]:
        return {
            "offered_qos_profiles": qos_profiles_yaml(self.offered_qos),
            "topic_type_hash": self.type_hash,
        }


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_OPCODE = int(Opcode.MESSAGE)


class _FastAppend:
    """What :meth:`mcap.writer.Writer.add_message` does for a chunked writer (statistics, chunk
    time range, message index, the Message record), without the per-call ``Message`` object and
    the record builder's one ``write`` per field: ~4x less CPU per message, which is what the
    recorder spends most of its time on at 20k msg/s. It uses the writer's private state, so it
    is only used with the mcap versions it was checked against (:meth:`for_writer` returns None
    otherwise and the writer's own ``add_message`` is used); tests/test_recording_format.py reads
    the files back.
    """

    __slots__ = ("stats", "chunk", "chunk_size", "finalize")

    def __init__(self, writer: Writer) -> None:
        self.stats = writer._Writer__statistics  # type: ignore[attr-defined]
        self.chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
        self.chunk_size = int(writer._Writer__chunk_size)  # type: ignore[attr-defined]
        self.finalize = writer._Writer__maybe_finalize_chunk  # type: ignore[attr-defined]

    @classmethod
    def for_writer(cls, writer: Writer) -> _FastAppend | None:
        try:
            fast = cls(writer)
            if fast.chunk is None:  # an unchunked writer
                return None
            ok = (hasattr(fast.chunk.record_writer._buffer, "tell") and hasattr(fast.chunk, "message_indices")
                  and hasattr(fast.stats, "channel_message_counts"))
        except (AttributeError, TypeError, ValueError):
            return None
        return fast if ok else None

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        st = self.stats
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        cb = self.chunk
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buf = cb.record_writer._buffer
        pos = buf.tell()
        index.records.append((log_time, pos))
        cb.num_messages += 1
        buf.write(_MESSAGE_HEAD.pack(_MESSAGE_OPCODE, 22 + len(data), channel_id, 0, log_time, publish_time))
        buf.write(data)
        if pos + 31 + len(data) > self.chunk_size:
            self.finalize()


@dataclass
class FileInfo:
    """One finished or open ``.mcap`` file of the bag."""

    path: Path
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    size: int = 0
    counts: dict[str, int] = field(default_factory=dict)

    def note(self, topic: str, log_time: int) -> None:
        self.message_count += 1
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if self.start_ns is None or log_time < self.start_ns:
            self.start_ns = log_time
        if self.end_ns is None or log_time > self.end_ns:
            self.end_ns = log_time


class _RawFile:
    """Unbuffered, position-counting output for :class:`mcap.writer.Writer` (not a RawIOBase,
    so the writer does not wrap it in a BufferedWriter)."""

    def __init__(self, path: Path):
        self.path = path
        self._f = open(path, "xb", buffering=0)
        self.pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            if n is None:  # pragma: no cover - only for non-blocking files
                continue
            view = view[n:]
            self.pos += n
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def close(self, sync: bool = True) -> None:
        if self._f.closed:
            return
        try:
            if sync:
                os.fsync(self._f.fileno())
        finally:
            self._f.close()


def bag_dir_name(prefix: str, when: float | None = None) -> str:
    """rosbag2-like directory name: ``<prefix>_YYYY_MM_DD-HH_MM_SS`` (local time)."""
    stamp = time.strftime("%Y_%m_%d-%H_%M_%S", time.localtime(time.time() if when is None else when))
    return f"{prefix}_{stamp}" if prefix else stamp


def build_metadata(
    topics: Iterable[TopicInfo],
    files: Sequence[FileInfo],
    *,
    ros_distro: str = "kilted",
    custom_data: Mapping[str, str] | None = None,
    relative_to: Path | None = None,
) -> dict[str, Any]:
    """The ``metadata.yaml`` mapping (``rosbag2_bagfile_information``, version 9)."""
    topics = list(topics)
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    duration = (max(ends) - start) if ends else 0

    def rel(p: Path) -> str:
        return p.name if relative_to is None else os.path.relpath(p, relative_to)

    info = {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": int(duration)},
        "starting_time": {"nanoseconds_since_epoch": int(start)},
        "message_count": int(sum(f.message_count for f in files)),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [q.to_dict(names=True) for q in t.offered_qos],
                    "type_description_hash": t.type_hash,
                },
                "message_count": int(t.message_count),
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [rel(f.path) for f in files],
        "files": [
            {
                "path": rel(f.path),
                "starting_time": {"nanoseconds_since_epoch": int(f.start_ns or 0)},
                "duration": {"nanoseconds": int((f.end_ns or 0) - (f.start_ns or 0))},
                "message_count": int(f.message_count),
            }
            for f in files
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ros_distro,
    }
    return {"rosbag2_bagfile_information": info}


def write_metadata(bag_dir: PathLike, metadata: Mapping[str, Any]) -> Path:
    """Write ``metadata.yaml`` atomically (temporary file + rename)."""
    path = Path(bag_dir) / METADATA_FILENAME
    tmp = path.with_name(METADATA_FILENAME + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        yaml.safe_dump(dict(metadata), f, sort_keys=False, default_flow_style=False)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


class BagWriter:
    """Write a rosbag2-compatible MCAP bag directory from serialized CDR messages.

    >>> with BagWriter("bags", "shimmy") as bag:                       # doctest: +SKIP
    ...     bag.add_topic("/wheel_states", "shimmy_msgs/msg/WheelStates")
    ...     bag.write("/wheel_states", cdr_bytes, log_time=t_ns, publish_time=t_ns)

    :param output_dir: parent folder of the bag directory (created if missing).
    :param prefix: bag directory name prefix; the name is ``<prefix>_YYYY_MM_DD-HH_MM_SS``
        (``_1``, ``_2`` ... appended if that exists). ``bag_name`` overrides the whole name.
    :param max_bag_size: start a new file when the current one reaches this many bytes (0: never).
    :param max_bag_duration: start a new file when the current one spans this many seconds of
        log time (0: never).
    :param chunk_size: uncompressed chunk size in bytes.
    :param chunk_interval: finish the open chunk once its first message is this many seconds old
        (monotonic clock; checked at each write and by :meth:`flush_due`); 0: by size only.
    :param compression: chunk compression, ``"none"`` (rosbag2's default), ``"zstd"`` or ``"lz4"``.
    :param definitions: where ``.msg`` definitions are looked up (default: ``AMENT_PREFIX_PATH``
        plus ``msgdef_paths``).
    """

    def __init__(
        self,
        output_dir: PathLike = "bags",
        prefix: str = "shimmy",
        *,
        bag_name: str | None = None,
        max_bag_size: int = 0,
        max_bag_duration: float = 0.0,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        chunk_interval: float = 0.0,
        compression: str = "none",
        definitions: MessageDefinitions | None = None,
        msgdef_paths: Sequence[PathLike] | None = None,
        library: str = LIBRARY,
        ros_distro: str | None = None,
        custom_data: Mapping[str, str] | None = None,
    ):
        if max_bag_size < 0:
            raise BagWriterError(f"max_bag_size must be >= 0 bytes, got {max_bag_size}")
        if max_bag_duration < 0:
            raise BagWriterError(f"max_bag_duration must be >= 0 s, got {max_bag_duration}")
        if chunk_size < 1:
            raise BagWriterError(f"chunk_size must be >= 1 byte, got {chunk_size}")
        if not chunk_interval >= 0:
            raise BagWriterError(f"chunk_interval must be >= 0 s, got {chunk_interval}")
        if compression not in _COMPRESSION:
            raise BagWriterError(f"compression must be one of none, zstd, lz4; got {compression!r}")
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(round(max_bag_duration * 1e9))
        self.chunk_size = int(chunk_size)
        self.chunk_interval = float(chunk_interval)
        self.chunks_by_time = 0  #: chunks finished because of chunk_interval
        self.compression = compression or "none"
        self.definitions = definitions or MessageDefinitions(msgdef_paths)
        self.library = library
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or "kilted"
        self.custom_data = dict(custom_data or {})

        parent = Path(output_dir)
        parent.mkdir(parents=True, exist_ok=True)
        base = bag_name or bag_dir_name(prefix)
        path = parent / base
        n = 0
        while True:
            try:
                path.mkdir()
                break
            except FileExistsError:
                n += 1
                path = parent / f"{base}_{n}"
        self.path = path
        self._topics: dict[str, TopicInfo] = {}
        self._files: list[FileInfo] = []
        self._writer: Writer | None = None
        self._fast: _FastAppend | None = None
        self._out: _RawFile | None = None
        self._channel_ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._pending = 0
        self._last_pos = 0
        self._chunk_t0: float | None = None  # monotonic time of the open chunk's first message
        self._closed = False
        self._open_file()

    # -- public API ---------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def files(self) -> list[Path]:
        """Every ``.mcap`` file of the bag so far (the last one open until :meth:`close`)."""
        return [f.path for f in self._files]

    @property
    def current_file(self) -> Path | None:
        return None if self._closed or not self._files else self._files[-1].path

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic (every topic added, zero included)."""
        return {name: t.message_count for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self._topics.values())

    @property
    def topics(self) -> dict[str, TopicInfo]:
        return dict(self._topics)

    def add_topic(
        self,
        name: str,
        type_name: str,
        *,
        offered_qos: Sequence[QosProfile] = (),
        type_hash: str = "",
        schema: str | None = None,
    ) -> TopicInfo:
        """Declare a topic (idempotent for the same type). ``schema`` defaults to the ``ros2msg``
        text built from the installed ``.msg`` files (raises :class:`MessageDefinitionNotFound`,
        a :class:`RecordingError`, if there is none); ``type_hash`` to the ``RIHS01_`` hash of
        the installed type description (``""`` if none)."""
        self._check_open()
        full = full_type_name(type_name)
        if name in self._topics:
            topic = self._topics[name]
            if topic.type != full:
                raise BagWriterError(f"topic {name} already recorded as {topic.type}, cannot add it as {full}")
            return topic
        text = schema if schema is not None else self.definitions.schema(full)
        if not type_hash and schema is None:
            type_hash = self.definitions.type_hash(full)
        topic = TopicInfo(name, full, text, tuple(offered_qos), type_hash or "")
        self._topics[name] = topic
        self._register(topic)
        return topic

    def write(
        self, topic: str, data: bytes | bytearray | memoryview, log_time: int, publish_time: int | None = None
    ) -> None:
        """Write one serialized message. ``log_time``: receive time [ns]; ``publish_time``: send
        time [ns] if known (else ``log_time``)."""
        if self._closed:
            raise BagWriterError(f"bag {self.path} is closed; cannot write to {topic}")
        info = self._topics.get(topic)
        if info is None:
            raise BagWriterError(f"topic {topic} was not added to bag {self.path}")
        log_time = int(log_time)
        publish_time = log_time if publish_time is None else int(publish_time)
        if not (0 <= log_time < 2**64 and 0 <= publish_time < 2**64):
            raise BagWriterError(
                f"{topic}: times must be 0 <= t < 2**64 ns, got log_time={log_time}, publish_time={publish_time}"
            )
        current = self._files[-1]
        if current.message_count and self._should_split(current, log_time):
            self.split()
            current = self._files[-1]
        assert self._writer is not None and self._out is not None
        try:
            if self._fast is not None:
                self._fast.add(self._channel_ids[topic], log_time, bytes(data), publish_time)
            else:
                self._writer.add_message(
                    self._channel_ids[topic], log_time=log_time, data=bytes(data), publish_time=publish_time
                )
        except OSError as err:
            raise BagWriterError(f"cannot write to {current.path}: {err}") from err
        info.message_count += 1
        current.note(topic, log_time)
        pos = self._out.pos
        if pos != self._last_pos:  # the writer finished a chunk (by size), this message included
            self._last_pos = pos
            self._pending = 0
            self._chunk_t0 = None
        else:
            self._pending += len(data) + _MESSAGE_OVERHEAD
            if self.chunk_interval:
                now = time.monotonic()
                if self._chunk_t0 is None:
                    self._chunk_t0 = now
                elif now - self._chunk_t0 >= self.chunk_interval:
                    self._flush_chunk()

    def flush_due(self, now: float | None = None) -> bool:
        """Finish the open chunk if its first message is ``chunk_interval`` s old (monotonic);
        True if a chunk was written. Cheap: call it periodically."""
        t0 = self._chunk_t0
        if t0 is None or not self.chunk_interval or self._closed:
            return False
        if (time.monotonic() if now is None else now) - t0 < self.chunk_interval:
            return False
        self._flush_chunk()
        return True

    def _flush_chunk(self) -> None:
        assert self._writer is not None and self._out is not None
        try:
            self._writer.flush()
        except OSError as err:
            raise BagWriterError(f"cannot write to {self._files[-1].path}: {err}") from err
        self.chunks_by_time += 1
        self._last_pos = self._out.pos
        self._pending = 0
        self._chunk_t0 = None

    def split(self) -> Path:
        """Finish the current file and start the next one; returns the new file's path."""
        self._check_open()
        self._finish_file()
        self._open_file()
        self._write_metadata()
        return self._files[-1].path

    def flush(self) -> None:
        """Write the chunk in progress now (a smaller chunk; use sparingly)."""
        if self._writer is not None and self._out is not None and not self._closed:
            self._writer.flush()
            self._last_pos = self._out.pos
            self._pending = 0
            self._chunk_t0 = None

    def metadata(self) -> dict[str, Any]:
        """The ``metadata.yaml`` mapping for the bag as it is now."""
        return build_metadata(
            self._topics.values(), self._files, ros_distro=self.ros_distro, custom_data=self.custom_data
        )

    def close(self) -> None:
        """Finish the open file (summary, footer) and write ``metadata.yaml``. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._finish_file()
        finally:
            self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriterError(f"bag {self.path} is closed")

    def _should_split(self, current: FileInfo, log_time: int) -> bool:
        if self.max_bag_duration_ns and current.start_ns is not None:
            if log_time - current.start_ns >= self.max_bag_duration_ns:
                return True
        if self.max_bag_size and self._out is not None:
            if self._out.pos + self._pending >= self.max_bag_size:
                return True
        return False

    def _open_file(self) -> None:
        index = len(self._files)
        path = self.path / f"{self.path.name}_{index}.mcap"
        try:
            out = _RawFile(path)
        except OSError as err:
            raise BagWriterError(f"cannot create {path}: {err}") from err
        writer = Writer(
            out,  # type: ignore[arg-type]
            chunk_size=self.chunk_size,
            compression=_COMPRESSION[self.compression],
            index_types=IndexType.ALL,
            repeat_channels=True,
            repeat_schemas=True,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
            enable_crcs=True,
        )
        writer.start(profile="ros2", library=self.library)
        self._out, self._writer = out, writer
        self._fast = _FastAppend.for_writer(writer)
        self._files.append(FileInfo(path))
        self._channel_ids = {}
        self._schema_ids = {}
        self._pending = 0
        self._last_pos = out.pos
        self._chunk_t0 = None
        for topic in self._topics.values():
            self._register(topic)

    def _register(self, topic: TopicInfo) -> None:
        assert self._writer is not None
        sid = self._schema_ids.get(topic.type)
        if sid is None:
            sid = self._writer.register_schema(name=topic.type, encoding="ros2msg", data=topic.schema.encode("utf-8"))
            self._schema_ids[topic.type] = sid
        self._channel_ids[topic.name] = self._writer.register_channel(
            topic=topic.name,
            message_encoding=topic.serialization_format,
            schema_id=sid,
            metadata=topic.channel_metadata(),
        )

    def _finish_file(self) -> None:
        writer, out = self._writer, self._out
        self._writer = self._out = None
        if writer is None or out is None:
            return
        try:
            writer.finish()
        except OSError as err:
            raise BagWriterError(f"cannot finish {out.path}: {err}") from err
        finally:
            try:
                out.close()
            finally:
                self._files[-1].size = out.pos

    def _write_metadata(self) -> None:
        try:
            write_metadata(self.path, self.metadata())
        except OSError as err:
            raise BagWriterError(f"cannot write {self.path / METADATA_FILENAME}: {err}") from err


__all__ = [
    "BagWriter",
    "FileInfo",
    "QosProfile",
    "TopicInfo",
    "build_metadata",
    "bag_dir_name",
    "parse_qos_profiles",
    "qos_profiles_yaml",
    "write_metadata",
    "DEFAULT_CHUNK_SIZE",
    "DEFAULT_CHUNK_INTERVAL",
    "METADATA_VERSION",
    "INFINITE_NS",
]
