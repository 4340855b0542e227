"""Recover MCAP files whose writer died (no summary, no footer) and fix up bag directories.

A writer killed mid-recording leaves a file that indexed readers refuse. Everything up to the
last complete chunk is still there: :func:`scan` reads the file record by record with
:class:`mcap.stream_reader.StreamReader`, keeps every message of every complete, CRC-valid chunk
(and unchunked message records), and stops at the first torn or unreadable record.
:func:`recover_file` writes what was kept to a new, indexed file; :func:`recover_bag` does that
for every incomplete file of a bag directory and rewrites its ``metadata.yaml``.

Command line::

    python -m shimmy_ros.recording.recover IN [-o OUT]
"""

from __future__ import annotations

import argparse
import io
import os
import re
import struct
import sys
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import EndOfFile, McapError, RecordLengthLimitExceeded
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk, get_chunk_data_stream
from mcap.writer import CompressionType, IndexType, Writer

from .errors import RecordingError, RecoveryError
from .writer import (
    DEFAULT_CHUNK_SIZE,
    METADATA_FILENAME,
    FileInfo,
    TopicInfo,
    build_metadata,
    parse_qos_profiles,
    write_metadata,
)

PathLike = str | os.PathLike[str]
MAGIC = b"\x89MCAP0\r\n"
_COMPRESSION = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


class _TrackingStream:
    """Sequential reader that remembers its position and whether a read came back short."""

    def __init__(self, f: io.BufferedReader):
        self._f = f
        self.pos = 0
        self.short = False

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        self.pos += len(data)
        if n is not None and n >= 0 and len(data) < n:
            self.short = True
        return data


@dataclass
class ScanReport:
    """What :func:`scan` found in one file."""

    path: Path
    file_size: int = 0
    complete: bool = False  #: a footer and the closing magic were read
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    kept: dict[str, int] = field(default_factory=dict)  #: messages kept per topic
    chunks_kept: int = 0
    chunks_discarded: int = 0
    records_discarded: int = 0
    bytes_discarded: int = 0
    good_end: int = 0  #: offset just past the last complete record
    stop_reason: str = ""
    problems: list[str] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)

    @property
    def messages_kept(self) -> int:
        return sum(self.kept.values())


MessageCallback = Callable[[Schema | None, Channel, Message], None]


def scan(path: PathLike, on_message: MessageCallback | None = None) -> ScanReport:
    """Read ``path`` record by record, calling ``on_message(schema, channel, message)`` for every
    message that can be trusted: unchunked messages and the messages of complete chunks whose CRC
    (when the writer stored one) and size check out. Never raises for damage after the header;
    raises :class:`RecoveryError` if the file is not MCAP at all."""
    path = Path(path)
    rep = ScanReport(path=path, file_size=path.stat().st_size)
    with open(path, "rb") as raw:
        if raw.read(len(MAGIC)) != MAGIC:
            raise RecoveryError(f"{path} is not an MCAP file (bad magic)")
        raw.seek(0)
        stream = _TrackingStream(raw)  # type: ignore[arg-type]
        reader = StreamReader(stream, emit_chunks=True, record_size_limit=rep.file_size)  # type: ignore[arg-type]
        last_end = len(MAGIC)

        def deliver(msg: Message) -> None:
            channel = rep.channels.get(msg.channel_id)
            if channel is None:
                rep.records_discarded += 1
                _note(rep, f"message on unknown channel {msg.channel_id} at offset {last_end}")
                return
            schema = rep.schemas.get(channel.schema_id) if channel.schema_id else None
            if channel.schema_id and schema is None:
                rep.records_discarded += 1
                _note(rep, f"channel {channel.topic} refers to unknown schema {channel.schema_id}")
                return
            rep.kept[channel.topic] = rep.kept.get(channel.topic, 0) + 1
            if on_message is not None:
                on_message(schema, channel, msg)

        def take(record: Any) -> None:
            if isinstance(record, Schema):
                if record.id != 0:
                    rep.schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                rep.channels.setdefault(record.id, record)
                rep.kept.setdefault(record.topic, 0)
            elif isinstance(record, Message):
                deliver(record)

        try:
            for record in reader.records:
                start, end = last_end, stream.pos
                if stream.short:  # a torn record (StreamReader normally raises first)
                    break
                last_end = end
                if isinstance(record, Header):
                    rep.header = record
                elif isinstance(record, Chunk):
                    inner = _open_chunk(record)
                    if isinstance(inner, str):
                        rep.chunks_discarded += 1
                        rep.records_discarded += 1
                        rep.bytes_discarded += end - start
                        _note(rep, f"chunk at offset {start} discarded: {inner}")
                        continue
                    rep.chunks_kept += 1
                    for r in inner:
                        take(r)
                elif isinstance(record, Schema | Channel | Message):
                    take(record)
                elif isinstance(record, Metadata):
                    rep.metadata.append(record)
                elif isinstance(record, Attachment):
                    rep.attachments.append(record)
                elif isinstance(record, Footer):
                    rep.complete = True
            rep.stop_reason = "footer" if rep.complete else "end of file"
            if stream.short:
                rep.stop_reason = f"torn record at offset {last_end}"
        except (EndOfFile, RecordLengthLimitExceeded, struct.error) as err:
            rep.stop_reason = f"torn record at offset {last_end}: the file ends inside it ({type(err).__name__})"
        except (McapError, ValueError, MemoryError) as err:
            rep.stop_reason = f"unreadable record at offset {last_end} ({type(err).__name__}: {err})"
        rep.good_end = last_end
        tail = rep.file_size - last_end
        if tail > 0 and not rep.complete:
            rep.bytes_discarded += tail
            rep.records_discarded += 1
    return rep


def _note(rep: ScanReport, text: str) -> None:
    if len(rep.problems) < 50:
        rep.problems.append(text)


def _open_chunk(chunk: Chunk) -> list[Any] | str:
    """The records of a chunk, or why it cannot be trusted."""
    try:
        if chunk.compression in ("", "none"):
            if len(chunk.data) != chunk.uncompressed_size:
                return f"{len(chunk.data)} bytes of data, header says {chunk.uncompressed_size}"
            if chunk.uncompressed_crc and zlib.crc32(chunk.data) != chunk.uncompressed_crc:
                return "CRC mismatch"
        else:
            stream, length = get_chunk_data_stream(chunk, validate_crc=True)
            if length != chunk.uncompressed_size:
                return f"decompressed to {length} bytes, header says {chunk.uncompressed_size}"
        return list(breakup_chunk(chunk, validate_crc=False))
    except Exception as err:  # decompression and parse errors of a damaged chunk
        return f"{type(err).__name__}: {err}"


def is_complete(path: PathLike) -> bool:
    """True when ``path`` ends with a readable footer and summary (an indexed reader can open it)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, io.SEEK_END)
            if f.tell() < 2 * len(MAGIC):
                return False
            f.seek(-len(MAGIC), io.SEEK_END)
            if f.read(len(MAGIC)) != MAGIC:
                return False
            f.seek(0)
            make_reader(f).get_summary()
        return True
    except (OSError, McapError, struct.error, ValueError):
        return False


@dataclass
class RecoveryReport:
    """Result of :func:`recover_file`."""

    source: Path
    output: Path | None
    scan: ScanReport
    written: int = 0

    @property
    def kept(self) -> dict[str, int]:
        return dict(self.scan.kept)

    def summary(self) -> str:
        s = self.scan
        lines = [
            f"{self.source}: {'complete' if s.complete else 'incomplete'} file, {s.file_size} bytes; "
            f"stopped at {s.stop_reason}",
        ]
        if self.output is not None:
            lines.append(f"  wrote {self.output} with {self.written} messages")
        lines.append(
            f"  kept {s.messages_kept} messages from {s.chunks_kept} chunks; discarded "
            f"{s.records_discarded} records ({s.chunks_discarded} chunks), {s.bytes_discarded} bytes"
        )
        for topic, n in sorted(s.kept.items()):
            lines.append(f"    {topic}: {n}")
        for p in s.problems[:10]:
            lines.append(f"  note: {p}")
        return "\n".join(lines)


def default_output(src: Path) -> Path:
    return src.with_name(src.stem + ".recovered" + src.suffix) if src.suffix else src.with_name(src.name + ".recovered")


def recover_file(
    src: PathLike,
    dst: PathLike | None = None,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    compression: str = "none",
    overwrite: bool = False,
) -> RecoveryReport:
    """Write every trustworthy message of ``src`` to a new, indexed MCAP file ``dst``
    (default ``<stem>.recovered.mcap`` beside it). Schemas, channels (with their metadata),
    message times and sequence numbers, metadata and attachment records are carried over."""
    src = Path(src)
    out_path = Path(dst) if dst is not None else default_output(src)
    if out_path.resolve() == src.resolve():
        raise RecoveryError(f"output {out_path} is the input file; choose another name")
    if out_path.exists() and not overwrite:
        raise RecoveryError(f"output {out_path} exists (use overwrite=True / --force)")
    if compression not in _COMPRESSION:
        raise RecoveryError(f"compression must be one of {', '.join(_COMPRESSION)}; got {compression!r}")
    tmp = out_path.with_name(out_path.name + ".tmp")
    with open(src, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise RecoveryError(f"{src} is not an MCAP file (bad magic)")
    header = _read_header(src)
    with open(tmp, "wb") as out:
        writer = Writer(
            out,
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
            index_types=IndexType.ALL,
            enable_crcs=True,
        )
        profile = header.profile if header else "ros2"
        library = (header.library if header else "") + " (recovered by shimmy_ros)"
        writer.start(profile=profile, library=library.strip())
        schema_map: dict[int, int] = {}
        channel_map: dict[int, int] = {}
        written = 0

        def ensure_channel(schema: Schema | None, channel: Channel) -> None:
            """Register the channel (and its schema) in the new file once."""
            if channel.id in channel_map:
                return
            sid = 0
            if schema is not None:
                if schema.id not in schema_map:
                    schema_map[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                sid = schema_map[schema.id]
            channel_map[channel.id] = writer.register_channel(
                channel.topic, channel.message_encoding, sid, dict(channel.metadata)
            )

        def on_message(schema: Schema | None, channel: Channel, msg: Message) -> None:
            nonlocal written
            ensure_channel(schema, channel)
            writer.add_message(
                channel_map[channel.id],
                log_time=msg.log_time,
                data=msg.data,
                publish_time=msg.publish_time,
                sequence=msg.sequence,
            )
            written += 1

        rep = scan(src, on_message)
        # Channels that had no message still belong in the file (their topic was recorded).
        for channel in rep.channels.values():
            schema = rep.schemas.get(channel.schema_id)
            if channel.schema_id and schema is None:
                continue
            ensure_channel(schema, channel)
        for m in rep.metadata:
            writer.add_metadata(m.name, dict(m.metadata))
        for a in rep.attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        writer.finish()
        out.flush()
        os.fsync(out.fileno())
    os.replace(tmp, out_path)
    return RecoveryReport(source=src, output=out_path, scan=rep, written=written)


def _read_header(path: Path) -> Header | None:
    try:
        with open(path, "rb") as f:
            rec = next(iter(StreamReader(f).records))
        return rec if isinstance(rec, Header) else None
    except (McapError, struct.error, StopIteration, ValueError):
        return None


# --------------------------------------------------------------------------------------------
# Bag directories

_INDEX_RE = re.compile(r"_(\d+)\.mcap$")


def bag_files(bag_dir: PathLike) -> list[Path]:
    """The ``.mcap`` files of a bag: ``relative_file_paths`` of its ``metadata.yaml`` when present
    (and all exist), else every ``*.mcap`` in it ordered by the ``_N`` index."""
    bag_dir = Path(bag_dir)
    meta = bag_dir / METADATA_FILENAME
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            files = [bag_dir / p for p in info.get("relative_file_paths") or []]
            if files and all(f.is_file() for f in files):
                return files
        except (yaml.YAMLError, KeyError, TypeError):
            pass

    def key(p: Path) -> tuple[int, str]:
        m = _INDEX_RE.search(p.name)
        return (int(m.group(1)) if m else 1 << 30, p.name)

    return sorted(bag_dir.glob("*.mcap"), key=key)


def file_info(path: Path) -> tuple[FileInfo, dict[str, TopicInfo]]:
    """Per-file statistics and topics of a complete (indexed) MCAP file."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    info = FileInfo(path=path, size=path.stat().st_size)
    topics: dict[str, TopicInfo] = {}
    if summary is None:
        return info, topics
    for ch in summary.channels.values():
        schema = summary.schemas.get(ch.schema_id)
        t = topics.get(ch.topic)
        if t is None:
            t = TopicInfo(
                name=ch.topic,
                type=schema.name if schema else "",
                schema="",
                offered_qos=tuple(parse_qos_profiles(ch.metadata.get("offered_qos_profiles", ""))),
                type_hash=ch.metadata.get("topic_type_hash", ""),
                serialization_format=ch.message_encoding,
            )
            topics[ch.topic] = t
        if summary.statistics is not None:
            t.message_count += summary.statistics.channel_message_counts.get(ch.id, 0)
    st = summary.statistics
    if st is not None and st.message_count:
        info.message_count = st.message_count
        info.start_ns, info.end_ns = st.message_start_time, st.message_end_time
        info.counts = {name: t.message_count for name, t in topics.items()}
    return info, topics


def rebuild_metadata(bag_dir: PathLike, files: Sequence[Path] | None = None) -> Path:
    """Rewrite ``metadata.yaml`` of a bag directory from the summaries of its (complete) files,
    keeping ``ros_distro`` and ``custom_data`` of an existing one."""
    bag_dir = Path(bag_dir)
    files = list(files) if files is not None else bag_files(bag_dir)
    ros_distro, custom = "kilted", dict[str, str]()
    meta = bag_dir / METADATA_FILENAME
    if meta.is_file():
        try:
            old = yaml.safe_load(meta.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            ros_distro = old.get("ros_distro") or ros_distro
            custom = old.get("custom_data") or {}
        except (yaml.YAMLError, KeyError, TypeError, AttributeError):
            pass
    infos: list[FileInfo] = []
    topics: dict[str, TopicInfo] = {}
    for path in files:
        info, file_topics = file_info(path)
        infos.append(info)
        for name, t in file_topics.items():
            if name in topics:
                topics[name].message_count += t.message_count
                if not topics[name].offered_qos:
                    topics[name].offered_qos = t.offered_qos
            else:
                topics[name] = t
    return write_metadata(
        bag_dir,
        build_metadata(topics.values(), infos, ros_distro=ros_distro, custom_data=custom, relative_to=bag_dir),
    )


@dataclass
class BagRecoveryReport:
    bag_dir: Path
    files: list[Path]
    recovered: list[RecoveryReport]
    metadata: Path

    def summary(self) -> str:
        lines = [f"{self.bag_dir}: {len(self.files)} files, {len(self.recovered)} recovered"]
        lines += [r.summary() for r in self.recovered]
        lines.append(f"  wrote {self.metadata}")
        return "\n".join(lines)


def recover_bag(bag_dir: PathLike, *, keep_original: bool = True, compression: str = "none") -> BagRecoveryReport:
    """Recover every incomplete file of a bag directory in place (the damaged original is kept as
    ``<name>.incomplete`` unless ``keep_original=False``) and rewrite ``metadata.yaml``."""
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise RecoveryError(f"{bag_dir} is not a directory")
    files = bag_files(bag_dir)
    if not files:
        raise RecoveryError(f"no .mcap files in {bag_dir}")
    reports: list[RecoveryReport] = []
    for path in files:
        if is_complete(path):
            continue
        tmp_out = path.with_name(path.name + ".recovering")
        rep = recover_file(path, tmp_out, compression=compression, overwrite=True)
        backup = path.with_name(path.name + ".incomplete")
        if keep_original:
            os.replace(path, backup)
        else:
            path.unlink()
        os.replace(tmp_out, path)
        rep.output = path
        reports.append(rep)
    meta = rebuild_metadata(bag_dir, files)
    return BagRecoveryReport(bag_dir=bag_dir, files=files, recovered=reports, metadata=meta)


# --------------------------------------------------------------------------------------------
# Command line


DESCRIPTION = (
    "Recover an MCAP recording whose writer was killed (no summary/footer): keep every "
    "message of every complete, CRC-valid chunk, write a new indexed file and report what "
    "was kept and discarded. Given a bag directory, recover each incomplete file in place "
    "(the original is kept as <file>.incomplete) and rewrite metadata.yaml."
)
EPILOG = (
    "exit status: 0 recovered (or nothing to do), 1 cannot recover (not MCAP, I/O error), "
    "2 bad usage. Example: shimmy recover bags/shimmy_2025_01_01-12_00_00"
)


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog or "python -m shimmy_ros.recording.recover", description=DESCRIPTION,
                                epilog=EPILOG)
    add_arguments(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``shimmy recover`` (registered in shimmy_ros/cli.py)."""
    p.add_argument("input", metavar="IN", help="an .mcap file or a bag directory")
    p.add_argument(
        "-o",
        "--output",
        metavar="OUT",
        help="output file (file input only; default: <IN stem>.recovered.mcap)",
    )
    p.add_argument(
        "-f",
        "--force",
        action="store_true",
        help="overwrite OUT; recover a file even when it is already complete",
    )
    p.add_argument(
        "--compression",
        choices=sorted(_COMPRESSION),
        default="none",
        help="chunk compression of the written file (default: none, like rosbag2)",
    )
    p.add_argument(
        "--no-backup",
        action="store_true",
        help="directory input: delete damaged originals instead of keeping <file>.incomplete",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="print only the one-line result")


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    return run(build_parser(prog).parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """Body of ``shimmy recover`` with parsed options (exit status: see EPILOG)."""
    src = Path(args.input)
    try:
        if src.is_dir():
            if args.output:
                print(
                    "error: -o/--output is for a file input; a directory is recovered in place",
                    file=sys.stderr,
                )
                return 2
            brep = recover_bag(src, keep_original=not args.no_backup, compression=args.compression)
            kept = sum(r.scan.messages_kept for r in brep.recovered)
            if not args.quiet:
                print(brep.summary())
            print(
                f"recovered {len(brep.recovered)} of {len(brep.files)} files in {src}: kept {kept} messages; "
                f"metadata: {brep.metadata}"
            )
            return 0
        if not src.is_file():
            print(f"error: {src}: no such file or directory", file=sys.stderr)
            return 1
        if is_complete(src) and not args.force:
            print(f"{src} is complete (has summary and footer); nothing to do (use --force to rewrite)")
            return 0
        rep = recover_file(src, args.output, compression=args.compression, overwrite=args.force)
        if not args.quiet:
            print(rep.summary())
        print(
            f"kept {rep.scan.messages_kept} messages; discarded {rep.scan.records_discarded} records, "
            f"{rep.scan.bytes_discarded} bytes; wrote {rep.output}"
        )
        return 0
    except (RecordingError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
