"""The recorder node as a real process, fed by publisher processes.

SIGINT and SIGTERM leave a finished file with every published message; SIGKILL leaves a file from
which recovery keeps exactly the messages of the complete chunks; a 1 kHz stream over 30 s is
recorded without loss (split by size into several files); a topic that appears late is recorded.

This file is also the publisher used by these tests:
    scripts/ros-python tests/test_recording_node.py publish --topic /wheel_states --rate 1000 --count 2000
It waits for a subscriber, publishes WheelStates (header.stamp.sec = index), waits until every
message is acknowledged and prints ``published N``.
"""

from __future__ import annotations

import argparse
import re
import signal
import struct
import sys
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # script mode
    sys.path.insert(0, str(ROOT))

PUBLISH_SCRIPT = str(Path(__file__).resolve())
WHEEL_TYPE = "shimmy_msgs/msg/WheelStates"


# ---------------------------------------------------------------------------------------------
# publisher (script mode)


def publish_main(argv: list[str]) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    p = argparse.ArgumentParser(prog="publish")
    p.add_argument("--topic", default="/wheel_states")
    p.add_argument("--type", choices=["wheel", "string"], default="wheel")
    p.add_argument("--rate", type=float, default=1000.0, help="messages per second")
    p.add_argument("--count", type=int, default=1000)
    p.add_argument("--best-effort", action="store_true")
    p.add_argument("--wait", type=float, default=30.0, help="max wait for a subscriber [s]")
    p.add_argument("--settle", type=float, default=0.3, help="pause after the subscriber appears [s]")
    args = p.parse_args(argv)

    rclpy.init()
    node = rclpy.create_node("test_publisher")
    if args.type == "wheel":
        from shimmy_msgs.msg import WheelStates

        msg_type: type = WheelStates
    else:
        from std_msgs.msg import String

        msg_type = String
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        reliability=ReliabilityPolicy.BEST_EFFORT if args.best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    pub = node.create_publisher(msg_type, args.topic, qos)
    deadline = time.monotonic() + args.wait
    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            print("no subscriber", flush=True)
            return 3
        time.sleep(0.02)
    time.sleep(args.settle)
    msg = msg_type()
    sent = 0
    t0 = time.perf_counter()
    while sent < args.count:
        due = min(args.count, int((time.perf_counter() - t0) * args.rate) + 1)
        while sent < due:
            if args.type == "wheel":
                msg.header.stamp.sec = sent
                msg.steer_angle[0] = sent * 1e-3
            else:
                msg.data = f"m{sent}"
            pub.publish(msg)
            sent += 1
        ahead = sent / args.rate - (time.perf_counter() - t0)
        if ahead > 0:
            time.sleep(ahead)
    elapsed = time.perf_counter() - t0
    acked = pub.wait_for_all_acked(Duration(seconds=10)) if not args.best_effort else True
    print(f"published {sent} in {elapsed:.3f} s ({sent / elapsed:.0f} msg/s) acked={acked}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "publish":
        sys.exit(publish_main(sys.argv[2:]))
    sys.exit(pytest.main([__file__, *sys.argv[1:]]))


# ---------------------------------------------------------------------------------------------
# tests

from mcap.reader import make_reader  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.rosbag2 import Reader as Rosbag2Reader  # noqa: E402

from shimmy_ros.recording.reader import Recording  # noqa: E402
from shimmy_ros.recording.recover import is_complete, recover_bag, recover_file  # noqa: E402

pytestmark = pytest.mark.ros

_PUBLISHED = re.compile(r"published (\d+) in")


def start_recorder(start, out: Path, *extra: str, name: str = "recorder"):
    args = ["-m", "shimmy_ros.nodes.recorder", "-o", str(out), *extra]
    return start(args, name=name, stop_timeout=20.0)


def start_publisher(start, *args: str, name: str = "publisher"):
    return start([PUBLISH_SCRIPT, "publish", *args], name=name, stop_timeout=20.0)


def published_count(proc, timeout: float) -> int:
    assert proc.wait(timeout) == 0, proc.output()
    m = _PUBLISHED.search(proc.output())
    assert m, proc.output()
    assert "acked=True" in proc.output(), proc.output()
    return int(m.group(1))


def bag_dir(out: Path) -> Path:
    dirs = [d for d in out.iterdir() if d.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


def stop_with(proc, sig: int, timeout: float = 20.0) -> int:
    proc.proc.send_signal(sig)
    rc = proc.wait(timeout)
    assert rc is not None, f"recorder did not exit after signal {sig}:\n{proc.output()}"
    return rc


def assert_all_stamps(rec: Recording, topic: str, n: int) -> None:
    a = rec.arrays(topic)
    assert len(a["t"]) == n
    assert sorted(a["header.stamp.sec"].tolist()) == list(range(n))


def complete_chunk_messages(path: Path) -> int:
    """Messages inside the complete chunk records of ``path`` (an independent, minimal parser)."""
    data = path.read_bytes()
    pos, n = 8, 0
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        body = pos + 9
        if body + length > len(data):
            break
        if op == 0x06:  # Chunk: start, end, uncompressed size, crc, compression, records
            (clen,) = struct.unpack_from("<I", data, body + 28)
            assert data[body + 32 : body + 32 + clen] == b""  # uncompressed (the recorder default)
            (rlen,) = struct.unpack_from("<Q", data, body + 32 + clen)
            r = body + 40 + clen
            end = r + rlen
            while r < end:
                iop, ilen = struct.unpack_from("<BQ", data, r)
                n += iop == 0x05
                r += 9 + ilen
        pos = body + length
    return n


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_finishes_file_with_every_message(start_ros_python, tmp_path: Path, sig: int) -> None:
    out = tmp_path / "bags"
    rec_proc = start_recorder(start_ros_python, out)
    pub = start_publisher(start_ros_python, "--rate", "1000", "--count", "2000")
    n = published_count(pub, 60)
    time.sleep(1.0)  # let the recorder take what is acknowledged
    assert stop_with(rec_proc, sig) == 0, rec_proc.output()
    log = rec_proc.output()
    assert "/wheel_states: received 2000, written 2000" in log, log
    assert re.search(r"recorder: received \d+, wrote \d+ messages on \d+ topics to ", log), log

    bag = bag_dir(out)
    files = sorted(bag.glob("*.mcap"))
    assert len(files) == 1 and is_complete(files[0])
    rec = Recording(bag)
    assert rec.complete
    assert rec.message_count("/wheel_states") == n == 2000
    assert_all_stamps(rec, "/wheel_states", n)
    with AnyReader([bag]) as reader:  # independent reader, metadata.yaml included
        conns = [c for c in reader.connections if c.topic == "/wheel_states"]
        assert conns and conns[0].msgtype == WHEEL_TYPE
        assert sum(1 for _ in reader.messages(connections=conns)) == n
        for c, _t, raw in reader.messages():
            reader.deserialize(raw, c.msgtype)  # every topic decodes


def test_sigkill_then_recover_keeps_complete_chunks(start_ros_python, tmp_path: Path) -> None:
    out = tmp_path / "bags"
    rec_proc = start_recorder(
        start_ros_python, out, "--topics", "/wheel_states", "--ros-args", "-p", "chunk_size:=16384"
    )
    pub = start_publisher(start_ros_python, "--rate", "1000", "--count", "1500")
    n = published_count(pub, 60)
    time.sleep(1.0)
    rec_proc.proc.send_signal(signal.SIGKILL)
    rec_proc.wait(10)
    bag = bag_dir(out)
    (src,) = sorted(bag.glob("*.mcap"))
    assert not is_complete(src)
    with pytest.raises(Exception):  # noqa: B017 - the indexed reader refuses it
        with open(src, "rb") as f:
            list(make_reader(f).iter_messages())
    expected = complete_chunk_messages(src)
    assert 0 < expected <= n

    rep = recover_file(src, tmp_path / "recovered.mcap")
    assert rep.scan.kept == {"/wheel_states": expected}
    assert rep.written == expected
    # what was in memory (the open chunk) never reached the disk; a torn tail would be counted
    assert rep.scan.bytes_discarded == src.stat().st_size - rep.scan.good_end
    with open(tmp_path / "recovered.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == expected
        assert sum(1 for _ in reader.iter_messages()) == expected
    stamps = Recording(tmp_path / "recovered.mcap").arrays("/wheel_states")["header.stamp.sec"]
    assert stamps.tolist() == list(range(expected))  # the oldest ones, in order, none twice

    # the reader copes with the killed file directly and says so
    rec = Recording(src)
    assert not rec.complete and rec.message_count("/wheel_states") == expected
    # the bag directory is repaired in place and then opens with rosbags
    brep = recover_bag(bag)
    assert len(brep.recovered) == 1 and is_complete(src)
    with AnyReader([bag]) as reader:
        assert sum(1 for _ in reader.messages()) == expected


def test_1khz_30s_no_loss_split_by_size(start_ros_python, tmp_path: Path) -> None:
    out = tmp_path / "bags"
    rec_proc = start_recorder(
        start_ros_python, out, "--max-bag-size", "2000000", "--exclude", "^/rosout$", "^/parameter_events$"
    )
    pub = start_publisher(start_ros_python, "--rate", "1000", "--count", "30000")
    n = published_count(pub, 90)
    time.sleep(1.0)
    assert stop_with(rec_proc, signal.SIGINT) == 0, rec_proc.output()
    assert f"/wheel_states: received {n}, written {n}" in rec_proc.output()
    bag = bag_dir(out)
    rec = Recording(bag)
    assert rec.complete and len(rec.files) >= 3
    assert "/rosout" not in rec.topics() and "/diagnostics" in rec.topics()
    assert rec.message_count("/wheel_states") == n == 30000
    assert_all_stamps(rec, "/wheel_states", n)
    # the recorder's own 1 Hz status, recorded like any other /diagnostics publication
    diag = rec.arrays("/diagnostics")
    assert 25 <= len(diag["t"]) <= 45
    written = []
    for statuses in diag["status"]:
        (status,) = [s for s in statuses if s["name"] == "recorder"]
        kv = {v["key"]: v["value"] for v in status["values"]}
        written.append(int(kv.get("/wheel_states written", 0)))
    assert written == sorted(written) and 0 < written[-1] <= n
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [f.name for f in rec.files]
    assert [f["path"] for f in info["files"]] == [f.name for f in rec.files]
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == rec.message_count()
    with Rosbag2Reader(bag) as reader:  # rosbags validates metadata.yaml and opens every file
        assert reader.message_count == rec.message_count()
        wheel = [c for c in reader.connections if c.topic == "/wheel_states"]
        assert sum(1 for _ in reader.messages(connections=wheel)) == n


def test_late_topic_is_recorded(start_ros_python, tmp_path: Path) -> None:
    out = tmp_path / "bags"
    rec_proc = start_recorder(start_ros_python, out, "--topics", "/wheel_states", "/late")
    pub = start_publisher(start_ros_python, "--rate", "500", "--count", "500")
    n = published_count(pub, 60)
    late = start_publisher(
        start_ros_python, "--topic", "/late", "--type", "string", "--rate", "200", "--count", "300", name="late"
    )
    m = published_count(late, 60)
    time.sleep(1.0)
    assert stop_with(rec_proc, signal.SIGINT) == 0
    rec = Recording(bag_dir(out))
    assert rec.topics() == ["/late", "/wheel_states"]
    assert rec.message_count("/wheel_states") == n
    assert rec.message_count("/late") == m
    assert rec.arrays("/late")["data"].tolist() == [f"m{i}" for i in range(m)]
