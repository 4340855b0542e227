"""Recording package without a ROS graph: schemas, BagWriter, reader, recovery, foreign files.

Messages are serialized with rclpy (no DDS involved); everything else is the ROS-free package,
checked against independent readers (rosbags, mcap + mcap_ros2) and a minimal record parser.
"""

from __future__ import annotations

import random
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader

from shimmy_ros.recording import msgdefs
from shimmy_ros.recording.errors import BagReadError, BagWriterError, MessageDefinitionNotFound, RecordingError
from shimmy_ros.recording.reader import Recording
from shimmy_ros.recording.recover import ScanReport, is_complete, main, recover_file, scan
from shimmy_ros.recording.writer import BagWriter, QosProfile, parse_qos_profiles, qos_profiles_yaml

pytestmark = pytest.mark.ros

SHIMMY_TYPES = ["BodyState", "NesStates", "ShimmyEstimate", "SteeringCommand", "WheelStates"]
OTHER_TYPES = [
    "std_msgs/msg/String",
    "std_msgs/msg/Header",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/TwistStamped",
    "diagnostic_msgs/msg/DiagnosticArray",
    "rosgraph_msgs/msg/Clock",
]
ALL_TYPES = [f"shimmy_msgs/msg/{t}" for t in SHIMMY_TYPES] + OTHER_TYPES


def msg_class(type_name: str) -> Any:
    import importlib

    pkg, ns, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


# --- random messages and their flattened form ------------------------------------------------

_INT_RANGES = {
    "int8": (-128, 127),
    "uint8": (0, 255),
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1),
    "uint64": (0, 2**64 - 1),
}


def _value(t: str, rnd: random.Random) -> Any:
    if t in ("double", "float"):
        v = rnd.uniform(-1e3, 1e3)
        return float(np.float32(v)) if t == "float" else v
    if t in _INT_RANGES:
        return rnd.randint(*_INT_RANGES[t])
    if t == "boolean":
        return rnd.random() < 0.5
    if t == "octet":
        return bytes([rnd.randint(0, 3)])
    if t == "string":
        return "".join(rnd.choice("abcxyz_/ 019") for _ in range(rnd.randint(0, 12)))
    raise AssertionError(f"no sample for {t}")


def fill(msg: Any, rnd: random.Random) -> Any:
    """Fill every field of an rclpy message with random values (nested ones too)."""
    for name, t in msg.get_fields_and_field_types().items():
        cur = getattr(msg, name)
        if t.startswith("sequence<"):
            inner = t[len("sequence<") : -1].split(",")[0]
            n = rnd.randint(0, 3)
            if "/" in inner:
                setattr(msg, name, [fill(msg_class(inner.replace("/", "/msg/"))(), rnd) for _ in range(n)])
            else:
                setattr(msg, name, [_value(inner, rnd) for _ in range(n)])
        elif "[" in t:
            base, size = t[:-1].split("[")
            setattr(msg, name, [_value(base, rnd) for _ in range(int(size))])
        elif "/" in t:
            fill(cur, rnd)
        else:
            setattr(msg, name, _value(t, rnd))
    return msg


def _plain(v: Any) -> Any:
    if hasattr(v, "get_fields_and_field_types"):
        return {k: _plain(getattr(v, k)) for k in v.get_fields_and_field_types()}
    if isinstance(v, bytes):
        return v[0] if len(v) == 1 else v
    if isinstance(v, list | tuple | np.ndarray):
        return [_plain(x) for x in v]
    return v


def flatten(msg: Any, prefix: str = "") -> dict[str, Any]:
    """{dotted field: value} as the reader lays it out (message arrays as lists of dicts)."""
    out: dict[str, Any] = {}
    for name, t in msg.get_fields_and_field_types().items():
        v = getattr(msg, name)
        if "/" in t and not t.startswith("sequence<") and "[" not in t:
            out.update(flatten(v, prefix + name + "."))
        else:
            out[prefix + name] = _plain(v)
    return out


def assert_same(name: str, got: Any, want: Any) -> None:
    if isinstance(want, float):
        assert got == pytest.approx(want, rel=0, abs=0), name
    elif isinstance(want, list) and want and isinstance(want[0], dict):
        assert _normalise(got) == _normalise(want), name
    elif isinstance(want, list):
        assert np.asarray(got).tolist() == want, name
    else:
        assert (got.item() if isinstance(got, np.generic) else got) == want, name


def _normalise(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _normalise(x) for k, x in v.items()}
    if isinstance(v, list | tuple | np.ndarray):
        return [_normalise(x) for x in v]
    if isinstance(v, bytes) and len(v) == 1:
        return v[0]
    if isinstance(v, np.generic):
        return v.item()
    return v


def write_bag(
    tmp_path: Path, messages: dict[str, list[Any]], written: dict[str, list[bytes]] | None = None, **kw: Any
) -> BagWriter:
    """Write ``{type: [msg, ...]}`` on topics ``/<pkg>/<Type>``; log time 1 ms apart. The bytes
    written go to ``written`` (rclpy leaves padding bytes undefined: serializing twice differs)."""
    bag = BagWriter(tmp_path / "bags", "test", **kw)
    t = 1_000_000_000
    for type_name, msgs in messages.items():
        topic = "/" + type_name.replace("/msg/", "/")
        bag.add_topic(topic, type_name, offered_qos=[QosProfile(depth=7)])
        for m in msgs:
            t += 1_000_000
            data = serialize_message(m)
            bag.write(topic, data, log_time=t, publish_time=t - 500)
            if written is not None:
                written.setdefault(topic, []).append(data)
    bag.close()
    return bag


# --- msgdefs -----------------------------------------------------------------------------------


def test_schema_text_is_rosbag2s_concatenation() -> None:
    share = Path(msgdefs.find_definition("std_msgs/msg/Header")).parents[2]

    def text(t: str) -> str:
        pkg, name = t.split("/")
        return (share / pkg / "msg" / f"{name}.msg").read_text()

    sep = "\n" + "=" * 80 + "\nMSG: "
    want = (
        text("geometry_msgs/PoseStamped")
        + sep
        + "geometry_msgs/Pose\n"
        + text("geometry_msgs/Pose")
        + sep
        + "geometry_msgs/Point\n"
        + text("geometry_msgs/Point")
        + sep
        + "geometry_msgs/Quaternion\n"
        + text("geometry_msgs/Quaternion")
        + sep
        + "std_msgs/Header\n"
        + text("std_msgs/Header")
        + sep
        + "builtin_interfaces/Time\n"
        + text("builtin_interfaces/Time")
    )
    assert msgdefs.build_schema("geometry_msgs/msg/PoseStamped") == want
    # each dependency once, even when reached twice (Header via Array and via nothing else)
    diag = msgdefs.build_schema("diagnostic_msgs/msg/DiagnosticArray")
    assert [line for line in diag.splitlines() if line.startswith("MSG: ")] == [
        "MSG: diagnostic_msgs/DiagnosticStatus",
        "MSG: diagnostic_msgs/KeyValue",
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
    ]
    wheel = msgdefs.build_schema("shimmy_msgs/msg/WheelStates")
    assert wheel.startswith(msgdefs.read_definition("shimmy_msgs/WheelStates"))
    assert wheel.count("MSG: ") == 2


def test_missing_definition_names_type_and_paths(tmp_path: Path) -> None:
    (tmp_path / "share" / "demo_msgs" / "msg").mkdir(parents=True)
    (tmp_path / "share" / "demo_msgs" / "msg" / "Outer.msg").write_text("demo_msgs/Inner inner\nint32 x\n")
    with pytest.raises(MessageDefinitionNotFound) as exc:
        msgdefs.build_schema("demo_msgs/msg/Outer", [tmp_path])
    text = str(exc.value)
    assert "demo_msgs/msg/Inner" in text and "needed by demo_msgs/msg/Outer" in text
    assert str(tmp_path / "share" / "demo_msgs" / "msg" / "Inner.msg") in text
    assert isinstance(exc.value, RecordingError)
    (tmp_path / "share" / "demo_msgs" / "msg" / "Inner.msg").write_text("float64[3] v\n")
    assert "MSG: demo_msgs/Inner\nfloat64[3] v" in msgdefs.build_schema("demo_msgs/Outer", [tmp_path])
    with pytest.raises(msgdefs.MessageDefinitionError):
        msgdefs.split_type_name("not a type")


def test_parse_definition_fields_constants_arrays() -> None:
    spec = msgdefs.parse_definition(msgdefs.read_definition("shimmy_msgs/ShimmyEstimate"), "shimmy_msgs/ShimmyEstimate")
    assert [f.name for f in spec.fields] == ["header", "amplitude", "frequency", "trend", "alarm_level", "window"]
    assert spec.field("trend") == msgdefs.FieldSpec("trend", "int8", "fixed", 4)
    assert {c.name: c.value for c in spec.constants}["TREND_DECAYING"] == "-1"
    assert spec.has_header
    s = msgdefs.parse_definition("string<=5[<=3] a  # c\nuint8[] b\nFoo c 'x#y'\n", "p/T")
    assert s.fields[0] == msgdefs.FieldSpec("a", "string", "bounded", 3, 5)
    assert s.fields[1].array == "dynamic" and s.fields[2].base_type == "p/Foo"


def test_qos_yaml_int_form_round_trip() -> None:
    profiles = [QosProfile(), QosProfile(reliability=2, durability=1, depth=1, history=3)]
    text = qos_profiles_yaml(profiles)
    assert "reliability: 2" in text and "history: 1" in text
    assert parse_qos_profiles(text) == profiles
    assert parse_qos_profiles(yaml.safe_dump([p.to_dict(names=True) for p in profiles])) == profiles
    assert qos_profiles_yaml([]) == ""


# --- round trip ----------------------------------------------------------------------------------


def test_round_trip_every_type_field_by_field(tmp_path: Path) -> None:
    rnd = random.Random(7)
    msgs = {t: [fill(msg_class(t)(), rnd) for _ in range(25)] for t in ALL_TYPES}
    bag = write_bag(tmp_path, msgs)
    rec = Recording(bag.path)
    assert rec.complete and rec.topics() == sorted("/" + t.replace("/msg/", "/") for t in ALL_TYPES)
    for type_name, originals in msgs.items():
        topic = "/" + type_name.replace("/msg/", "/")
        assert rec.topic_type(topic) == type_name
        a = rec.arrays(topic)
        n = len(originals)
        assert all(len(v) == n for v in a.values()), topic
        for i, m in enumerate(originals):
            for name, want in flatten(m).items():
                assert_same(f"{topic} {name}[{i}]", a[name][i], want)
        if "header.stamp.sec" in a:
            np.testing.assert_array_equal(a["t"], a["header.stamp.sec"] + a["header.stamp.nanosec"] * 1e-9)
        else:
            np.testing.assert_array_equal(a["t"], a["log_time"])
        np.testing.assert_array_equal(a["publish_time_ns"], a["log_time_ns"] - 500)
    w = rec.arrays("/shimmy_msgs/WheelStates")
    assert w["steer_angle"].shape == (25, 4) and w["steer_angle"].dtype == np.float64
    assert rec.arrays("/shimmy_msgs/NesStates")["enabled"].dtype == np.bool_
    assert rec.arrays("/shimmy_msgs/ShimmyEstimate")["trend"].dtype == np.int8
    assert rec.arrays("/shimmy_msgs/BodyState")["v_y"].shape == (25,)
    assert rec.arrays("/geometry_msgs/PoseStamped")["pose.position.x"].shape == (25,)


def test_independent_readers_decode_every_message(tmp_path: Path) -> None:
    rnd = random.Random(3)
    msgs = {t: [fill(msg_class(t)(), rnd) for _ in range(10)] for t in ALL_TYPES}
    data: dict[str, list[bytes]] = {}
    bag = write_bag(tmp_path, msgs, data)
    # rosbags on the bag directory: metadata.yaml, schemas, CDR
    with AnyReader([bag.path]) as reader:
        assert reader.message_count == sum(len(v) for v in data.values())
        got: dict[str, list[bytes]] = {}
        for conn, _t, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            got.setdefault(conn.topic, []).append(bytes(raw))
        assert got == data
        qos = reader.connections[0].ext.offered_qos_profiles  # type: ignore[union-attr]
        assert len(qos) == 1 and qos[0].depth == 7
    with Rosbag2Reader(bag.path) as r2:
        assert r2.message_count == sum(len(v) for v in data.values())
        # the RIHS01 hashes came from the installed type descriptions; AnyReader above recomputed
        # and checked them from the schemas
        digests = {c.topic: c.digest for c in r2.connections}
        assert digests["/std_msgs/String"] == "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        assert all(d.startswith("RIHS01_") for d in digests.values())
    # mcap + mcap_ros2 on the file, header and channel metadata as rosbag2 writes them
    (path,) = bag.files
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2" and header.library
        summary = reader.get_summary()
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr" and ch.schema_id in summary.schemas
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert all(ci.compression == "" for ci in summary.chunk_indexes)
        n = sum(1 for _ in reader.iter_decoded_messages())
        assert n == sum(len(v) for v in data.values())


def test_split_by_size_and_duration(tmp_path: Path) -> None:
    rnd = random.Random(1)
    wheel = [fill(msg_class("shimmy_msgs/msg/WheelStates")(), rnd) for _ in range(3000)]
    bag = write_bag(tmp_path / "size", {"shimmy_msgs/msg/WheelStates": wheel}, max_bag_size=150_000)
    assert len(bag.files) >= 4
    sizes = [p.stat().st_size for p in bag.files]
    assert max(sizes) < 150_000 * 1.2
    names = [p.name for p in bag.files]
    assert names == [f"{bag.path.name}_{i}.mcap" for i in range(len(names))]
    info = yaml.safe_load((bag.path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == names
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == 3000
    assert info["topics_with_message_count"][0]["message_count"] == 3000
    assert all(is_complete(p) for p in bag.files)
    rec = Recording(bag.path)
    assert rec.message_count("/shimmy_msgs/WheelStates") == 3000
    assert rec.arrays("/shimmy_msgs/WheelStates")["steer_angle"][1234].tolist() == list(wheel[1234].steer_angle)
    with AnyReader([bag.path]) as reader:
        assert sum(1 for _ in reader.messages()) == 3000

    # 1 ms apart: 3000 messages over ~3 s -> files of 1 s
    bag = write_bag(tmp_path / "dur", {"shimmy_msgs/msg/WheelStates": wheel}, max_bag_duration=1.0)
    assert len(bag.files) == 3
    assert Recording(bag.path).message_count() == 3000


def test_writer_rejects_misuse(tmp_path: Path) -> None:
    bag = BagWriter(tmp_path, "x")
    bag.add_topic("/a", "std_msgs/msg/String")
    with pytest.raises(BagWriterError):
        bag.add_topic("/a", "std_msgs/msg/Header")
    with pytest.raises(BagWriterError):
        bag.write("/nope", b"", 1)
    with pytest.raises(BagWriterError):
        bag.write("/a", b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", -1)
    with pytest.raises(MessageDefinitionNotFound):
        bag.add_topic("/b", "nope_msgs/msg/Nope")
    bag.close()
    bag.close()
    with pytest.raises(BagWriterError):
        bag.write("/a", b"", 1)
    assert Recording(bag.path).message_count() == 0
    assert BagWriter(tmp_path, "x", bag_name=bag.path.name).path.name == bag.path.name + "_1"


# --- recovery --------------------------------------------------------------------------------------


def chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end offset, messages) of every chunk record, by a minimal independent parser."""
    data = path.read_bytes()
    pos, out = 8, []
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        body = pos + 9
        if op == 0x06:
            (clen,) = struct.unpack_from("<I", data, body + 28)
            (rlen,) = struct.unpack_from("<Q", data, body + 32 + clen)
            r, end, n = body + 40 + clen, body + 40 + clen + rlen, 0
            while r < end:
                iop, ilen = struct.unpack_from("<BQ", data, r)
                n += iop == 0x05
                r += 9 + ilen
            out.append((body + length, n))
        if op == 0x0F:  # DataEnd: the data section is over
            break
        pos = body + length
    return out


@pytest.fixture
def small_chunk_bag(tmp_path: Path) -> BagWriter:
    rnd = random.Random(5)
    wheel = [fill(msg_class("shimmy_msgs/msg/WheelStates")(), rnd) for _ in range(600)]
    for i, m in enumerate(wheel):
        m.header.stamp.sec = i
    return write_bag(tmp_path, {"shimmy_msgs/msg/WheelStates": wheel}, chunk_size=8192)


def test_recover_keeps_exactly_the_complete_chunks(small_chunk_bag: BagWriter, tmp_path: Path) -> None:
    (path,) = small_chunk_bag.files
    data = path.read_bytes()
    ends = chunk_ends(path)
    assert len(ends) > 10 and sum(n for _, n in ends) == 600
    cut_points = [ends[3][0], ends[3][0] + 1, ends[7][0] - 5, (ends[-1][0] + len(data)) // 2, len(data) - 3]
    for cut in cut_points:
        cut_file = tmp_path / f"cut_{cut}.mcap"
        cut_file.write_bytes(data[:cut])
        assert not is_complete(cut_file)
        expected = sum(n for end, n in ends if end <= cut)
        rep = recover_file(cut_file)
        assert rep.scan.kept == {"/shimmy_msgs/WheelStates": expected}, cut
        assert rep.written == expected
        assert rep.output is not None and is_complete(rep.output)
        with open(rep.output, "rb") as f:
            assert sum(1 for _ in make_reader(f).iter_messages()) == expected
        rec = Recording(rep.output)
        assert rec.arrays("/shimmy_msgs/WheelStates")["header.stamp.sec"].tolist() == list(range(expected))
        assert rep.scan.good_end <= cut
        assert rep.scan.bytes_discarded == (0 if rep.scan.complete else cut - rep.scan.good_end)


def test_recover_rejects_a_chunk_with_a_bad_crc(small_chunk_bag: BagWriter, tmp_path: Path) -> None:
    (path,) = small_chunk_bag.files
    data = bytearray(path.read_bytes())
    ends = chunk_ends(path)
    start_of_5, end_of_5 = ends[4][0], ends[5][0]
    data[(start_of_5 + end_of_5) // 2 + 40] ^= 0xFF  # inside the records of chunk 5 (index 5)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data[: ends[-1][0]]))
    rep: ScanReport = scan(damaged)
    assert rep.chunks_discarded == 1 and "CRC" in rep.problems[0]
    assert rep.messages_kept == 600 - ends[5][1]


def test_recover_bag_directory_and_command(small_chunk_bag: BagWriter, tmp_path: Path, capsys: Any) -> None:
    (path,) = small_chunk_bag.files
    data = path.read_bytes()
    ends = chunk_ends(path)
    path.write_bytes(data[: ends[9][0] + 100])
    (small_chunk_bag.path / "metadata.yaml").unlink()
    expected = sum(n for e, n in ends[:10])
    with pytest.raises(Exception):  # noqa: B017 - rosbags needs metadata.yaml and a summary
        with AnyReader([small_chunk_bag.path]):
            pass
    rec = Recording(small_chunk_bag.path)  # reader falls back to scanning and says so
    assert not rec.complete and rec.message_count() == expected and "incomplete" in rec.warnings[0]
    assert main([str(small_chunk_bag.path)]) == 0
    out = capsys.readouterr().out
    assert f"kept {expected} messages" in out
    assert path.with_name(path.name + ".incomplete").exists()
    with AnyReader([small_chunk_bag.path]) as reader:
        assert sum(1 for _ in reader.messages()) == expected
    info = yaml.safe_load((small_chunk_bag.path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == expected and info["relative_file_paths"] == [path.name]
    qos = info["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"]
    assert qos[0]["depth"] == 7 and qos[0]["reliability"] == "reliable"
    # file mode, -o, and a file that needs nothing
    assert main([str(path), "-o", str(tmp_path / "again.mcap"), "-q"]) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert main([str(path), "-o", str(tmp_path / "again.mcap"), "--force", "-q"]) == 0
    assert main([str(tmp_path / "missing.mcap")]) == 1
    (tmp_path / "junk.mcap").write_bytes(b"not mcap at all")
    assert main([str(tmp_path / "junk.mcap")]) == 1
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0 and "complete, CRC-valid chunk" in capsys.readouterr().out


# --- files from other writers ---------------------------------------------------------------------


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
def test_reads_rosbag2_style_files(tmp_path: Path, compression: CompressionType) -> None:
    """As rosbag2's storage presets write them: chunked, zstd/lz4/none, no CRCs, ids from 0."""
    rnd = random.Random(11)
    poses = [fill(msg_class("geometry_msgs/msg/PoseStamped")(), rnd) for _ in range(200)]
    path = tmp_path / "rosbag2_style.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4096, compression=compression, enable_crcs=False)
        w.start(profile="ros2", library="libmcap 1.4.0")
        sid = w.register_schema(
            "geometry_msgs/msg/PoseStamped", "ros2msg", msgdefs.build_schema("geometry_msgs/msg/PoseStamped").encode()
        )
        cid = w.register_channel("/pose", "cdr", sid, {"offered_qos_profiles": "", "topic_type_hash": ""})
        for i, m in enumerate(poses):
            w.add_message(cid, log_time=10**9 + i, data=serialize_message(m), publish_time=10**9 + i)
        w.finish()
    a = Recording(path).arrays("/pose")
    assert a["pose.orientation.w"].tolist() == [m.pose.orientation.w for m in poses]
    # cut off: still readable through the scanner (no CRCs: size checks only)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    rec = Recording(cut)
    assert not rec.complete and 0 < rec.message_count("/pose") < 200
    n = rec.message_count("/pose")
    assert rec.arrays("/pose")["pose.position.x"].tolist() == [m.pose.position.x for m in poses[:n]]


def test_reads_a_rosbags_written_bag(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as RosbagsWriter
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_KILTED)
    rnd = random.Random(2)
    twists = [fill(msg_class("geometry_msgs/msg/TwistStamped")(), rnd) for _ in range(50)]
    out = tmp_path / "rosbags_bag"
    writer = RosbagsWriter(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        conn = writer.add_connection("/twist", "geometry_msgs/msg/TwistStamped", typestore=store)
        for i, m in enumerate(twists):
            writer.write(conn, 10**9 + i * 1000, serialize_message(m))
    rec = Recording(out)
    a = rec.arrays("/twist")
    assert a["twist.angular.z"].tolist() == [m.twist.angular.z for m in twists]
    assert a["t"].tolist() == [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in twists]


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(BagReadError):
        Recording(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagReadError):
        Recording(tmp_path / "empty")
    bag = write_bag(tmp_path, {"std_msgs/msg/String": [msg_class("std_msgs/msg/String")(data="x")]})
    rec = Recording(bag.path)
    with pytest.raises(BagReadError, match="no topic /other"):
        rec.arrays("/other")
    shutil.rmtree(bag.path)


def test_recording_package_imports_no_ros(small_chunk_bag: BagWriter) -> None:
    """Import every module of shimmy_ros.recording and read a bag with ROS imports blocked."""
    import subprocess
    import sys

    code = f"""
import importlib.abc, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top.startswith(('rclpy', 'rosidl', 'rmw', 'rcl_', 'ament')) or top.endswith('_msgs') \\
                or top in ('builtin_interfaces', 'rosbags'):
            raise ImportError('blocked ROS import: ' + name)
sys.meta_path.insert(0, Block())
import shimmy_ros.recording.msgdefs, shimmy_ros.recording.writer, shimmy_ros.recording.reader
import shimmy_ros.recording.recover, shimmy_ros.recording.errors
from shimmy_ros.recording.reader import Recording
a = Recording({str(small_chunk_bag.path)!r}).arrays('/shimmy_msgs/WheelStates')
assert a['steer_angle'].shape == (600, 4)
print('ok')
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr
