"""The recorder stopped by signals at every phase of its life, and killed at random moments.

* SIGINT/SIGTERM after a fixed-seed list of delays from the process start (0 ms included: during
  the interpreter's start-up, the imports, rclpy init, discovery, while writing) and a second
  signal while it finishes: exit status 0 and a finished bag (metadata.yaml, every .mcap file
  complete) that an independent reader (rosbags) opens, with the counts metadata.yaml states.
  The recorders are started the way a supervisor should start them: with SIGINT/SIGTERM blocked
  (``lifecycle.blocked_stop_signals``), so a signal that arrives before the interpreter has
  installed the handlers is delivered once they are (without it, Python's own start-up of
  0.05-0.3 s is a window in which SIGTERM kills and SIGINT raises KeyboardInterrupt).
* SIGKILL at seeded random moments while a 200 Hz stream is recorded with ``chunk_interval``
  0.5 s: ``shimmy recover`` (recording.recover.main) keeps everything the recorder received
  up to at most 1 s + chunk_interval before the kill (plus the delivery lag the recorder had).
  With chunks closed by size only (768 KiB, ~13 s of this stream), nearly everything was lost.

Several recorders run at once (one publisher), each with its own bag, so the test takes seconds.
``SHIMMY_FUZZ_LONG=1`` runs 4x as many delays.
"""

from __future__ import annotations

import os
import random
import re
import signal
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as Rosbag2Reader

from shimmy_ros.nodes.lifecycle import blocked_stop_signals
from shimmy_ros.recording.recover import is_complete
from shimmy_ros.recording.recover import main as recover_main

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
PUBLISH_SCRIPT = str(ROOT / "tests" / "test_recording_node.py")
LONG = os.environ.get("SHIMMY_FUZZ_LONG", "") not in ("", "0")
SEED = 8
FIXED_DELAYS = [0.0, 0.0, 0.05, 0.2, 0.4]  # s after the start: start-up, imports, rclpy init


def _delays(n_random: int) -> list[float]:
    rng = random.Random(SEED)
    return FIXED_DELAYS + [round(rng.uniform(0.0, 3.0), 3) for _ in range(n_random)]


def _start_recorder(start, out: Path, name: str, *extra: str):
    with blocked_stop_signals():  # inherited mask: a signal before the handlers waits for them
        return start(["-m", "shimmy_ros.nodes.recorder", "-o", str(out), "--topics", "/wheel_states",
                      *extra], name=name, stop_timeout=30.0)


def _bag(out: Path) -> Path:
    dirs = [d for d in out.iterdir() if d.is_dir()] if out.exists() else []
    assert len(dirs) == 1, f"{out}: {dirs}"
    return dirs[0]


def _check_finished_bag(bag: Path) -> int:
    """A finished bag: metadata.yaml, every file complete, rosbags agrees with the counts."""
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    files = sorted(bag.glob("*.mcap"))
    assert [f.name for f in files] == sorted(meta["relative_file_paths"]), (files, meta)
    assert all(is_complete(f) for f in files), files
    with Rosbag2Reader(bag) as reader:  # independent reader: validates metadata.yaml, opens every file
        n = sum(1 for _ in reader.messages())
        assert n == reader.message_count == meta["message_count"]
    return n


def test_signal_at_any_moment_leaves_a_finished_bag(start_ros_python, tmp_path: Path) -> None:
    delays = _delays(12 if LONG else 3)
    sigs = [signal.SIGINT, signal.SIGTERM]
    pub = start_ros_python([PUBLISH_SCRIPT, "publish", "--rate", "500", "--count", "4000", "--wait", "60"],
                           name="publisher", stop_timeout=20.0)
    runs = []
    for k, delay in enumerate(delays):
        out = tmp_path / f"bags{k}"
        second = k % 3 == 2  # every third run: a second signal while it finishes
        runs.append({"k": k, "delay": delay, "sig": sigs[k % 2], "out": out, "second": second,
                     "t0": time.monotonic(), "proc": _start_recorder(start_ros_python, out, f"rec{k}"), "sent": False})
    pending = sorted(runs, key=lambda r: r["delay"])
    while pending:  # send each run's signal at its delay
        r = pending[0]
        wait = r["t0"] + r["delay"] - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        r["proc"].proc.send_signal(r["sig"])
        if r["second"]:
            time.sleep(0.05)
            r["proc"].proc.send_signal(signal.SIGTERM if r["sig"] == signal.SIGINT else signal.SIGINT)
        pending.pop(0)
    for r in runs:
        rc = r["proc"].wait(60)
        log = r["proc"].output()
        what = f"run {r['k']} ({r['sig'].name} at {r['delay']:.3f} s, second signal {r['second']}): rc {rc}\n{log}"
        assert rc == 0, what
        assert "Traceback" not in log and "KeyboardInterrupt" not in log, what
        assert re.search(r"recorder: received \d+, wrote \d+ messages on \d+ topics to ", log), what
        n = _check_finished_bag(_bag(r["out"]))
        m = re.search(r"recorder: received (\d+), wrote (\d+) messages", log)
        assert m and int(m.group(2)) == n, what
    pub.stop()


def _last_kept(bag: Path) -> tuple[int, int, int]:
    """(messages, last log_time, its publish_time) [ns] of /wheel_states in the recovered bag."""
    n, last, pub = 0, 0, 0
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _schema, channel, msg in make_reader(fh).iter_messages():
                if channel.topic == "/wheel_states":
                    n += 1
                    if msg.log_time > last:
                        last, pub = msg.log_time, msg.publish_time
    return n, last, pub


@pytest.mark.parametrize("chunk_interval", [0.5])
def test_sigkill_loses_at_most_a_second_plus_the_chunk_interval(start_ros_python, tmp_path: Path,
                                                                chunk_interval: float) -> None:
    rng = random.Random(SEED + 1)
    kill_after = [round(rng.uniform(1.5, 4.0), 3) for _ in range(6 if LONG else 3)]
    pub = start_ros_python([PUBLISH_SCRIPT, "publish", "--rate", "200", "--count", "3000", "--wait", "60"],
                           name="publisher", stop_timeout=20.0)
    runs = []
    for k, after in enumerate(kill_after):
        out = tmp_path / f"bags{k}"
        proc = _start_recorder(start_ros_python, out, f"rec{k}", "--ros-args", "-p",
                               f"chunk_interval:={chunk_interval}")
        runs.append({"k": k, "after": after, "out": out, "proc": proc})
    for r in runs:  # the clock of each run starts when it records the topic
        assert r["proc"].wait_for_output("recording /wheel_states [", 60), r["proc"].output()
        r["t0"] = time.monotonic()
    for r in sorted(runs, key=lambda r: r["t0"] + r["after"]):
        wait = r["t0"] + r["after"] - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        r["kill_ns"] = time.time_ns()
        r["proc"].proc.send_signal(signal.SIGKILL)
    for r in runs:
        r["proc"].wait(30)
        bag = _bag(r["out"])
        assert not (bag / "metadata.yaml").exists() or not all(is_complete(f) for f in bag.glob("*.mcap"))
        assert recover_main([str(bag), "--quiet"]) == 0
        n, last, pub_time = _last_kept(bag)
        lag = max(0, last - pub_time) / 1e9 if n else 0.0
        lost = (r["kill_ns"] - last) / 1e9 if n else r["after"]
        print(f"SIGKILL {r['after']:.3f} s after recording started: kept {n}, last kept {lost:.3f} s before the "
              f"kill (delivery lag {lag:.3f} s)")
        assert n > 0 and lost <= 1.0 + chunk_interval + lag, (
            f"run {r['k']}: killed {r['after']} s after recording started, {n} messages kept, "
            f"last {lost:.3f} s before the kill (delivery lag {lag:.3f} s)\n{r['proc'].output()}")
        _check_finished_bag(bag)
    pub.stop()
