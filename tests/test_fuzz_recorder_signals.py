"""The recorder stopped by signals at every phase of its life, and killed at random moments.

* SIGINT/SIGTERM after a fixed-seed list of delays from the process start (0 ms included: during
  the interpreter's start-up, the imports, rclpy init, discovery), at seeded moments after the
  recorder reported that it records the topic (writing), and a second signal 50 ms after the
  first in every third run and in the first writing run: exit status 0 and a finished bag
  (metadata.yaml, every .mcap file complete) that an independent reader (rosbags) opens, with the
  counts metadata.yaml states and the recorder's last line reports.
  The recorders are started the way a supervisor should start them: with SIGINT/SIGTERM blocked
  (``lifecycle.blocked_stop_signals``), so a signal that arrives before the interpreter has
  installed the handlers is delivered once they are (without it, Python's own start-up of
  0.05-0.3 s is a window in which SIGTERM kills and SIGINT raises KeyboardInterrupt).
* SIGKILL at seeded random moments while a 200 Hz stream is recorded with ``chunk_interval``
  0.5 s: ``shimmy recover`` (recording.recover.main) keeps everything the recorder received
  up to at most 1 s + chunk_interval before the kill (plus the delivery lag the recorder had).
  With chunks closed by size only (768 KiB, ~13 s of this stream), nearly everything was lost.

All the recorders of both tests run at once (one module fixture, one publisher, each recorder
its own bag; the long run 13 at a time); each signal is sent when its moment comes (a moment
"after recording" counts from when that recorder printed it), so the module lasts about as long
as its slowest recorder. ``SHIMMY_FUZZ_LONG=1`` runs 4x as many random delays, twice the
writing-phase signals and twice the kills.
"""

from __future__ import annotations

import os
import random
import re
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosproc import RosProcess, reserve_domain_id, ros_subprocess_env

from shimmy_ros.nodes.lifecycle import blocked_stop_signals
from shimmy_ros.recording.recover import is_complete
from shimmy_ros.recording.recover import main as recover_main

ROOT = Path(__file__).resolve().parents[1]
PUBLISH_SCRIPT = str(ROOT / "tests" / "test_recording_node.py")
LONG = os.environ.get("SHIMMY_FUZZ_LONG", "") not in ("", "0")
# setup of the module fixture included: 13 recorders at once take up to ~2 min on a loaded 2-core VM
pytestmark = [pytest.mark.ros, pytest.mark.fuzz, pytest.mark.timeout(1200 if LONG else 600)]
SEED = 8
FIXED_DELAYS = [0.0, 0.0, 0.05, 0.2, 0.4]  # s after the start: start-up, imports, rclpy init
N_RANDOM = 12 if LONG else 3  # seeded delays in 0-3 s after the start
N_WRITING = 4 if LONG else 2  # seeded moments 0.1-1 s after "recording /wheel_states"
N_KILL = 6 if LONG else 3  # SIGKILL 1.5-4 s after "recording /wheel_states"
CHUNK_INTERVAL = 0.5  # s, of the recorders that are killed
RATE = 200.0  # messages per second of the one publisher
RECORDING = "recording /wheel_states ["
BATCH = 13  # recorders at once (the default run: all of them)


def _delays(n_random: int) -> list[float]:
    rng = random.Random(SEED)
    return FIXED_DELAYS + [round(rng.uniform(0.0, 3.0), 3) for _ in range(n_random)]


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


class Run:
    """One recorder and what happens to it: ``signals`` [(offset s, signal)] counted from its
    start (``anchor`` "start") or from its RECORDING line (``anchor`` "recording")."""

    def __init__(self, k: int, kind: str, anchor: str, signals: list[tuple[float, signal.Signals]],
                 proc: RosProcess, out: Path) -> None:
        self.k, self.kind, self.anchor, self.signals, self.proc, self.out = k, kind, anchor, signals, proc, out
        self.t_start = time.monotonic()
        self.t_anchor: float | None = self.t_start if anchor == "start" else None
        self.sent: list[tuple[float, str]] = []  # (s after the anchor, signal name)
        self.kill_ns = 0
        self.rc: int | None = None

    def due(self) -> float | None:
        """Monotonic time of the next signal, None when not known yet (or none left)."""
        if self.t_anchor is None or len(self.sent) == len(self.signals):
            return None
        return self.t_anchor + self.signals[len(self.sent)][0]

    def describe(self) -> str:
        sigs = ", ".join(f"{name} at {t:.3f} s" for t, name in self.sent)
        return f"run {self.k} ({self.kind}; {sigs} after the {self.anchor}): rc {self.rc}"


Plan = list[tuple[str, str, list[tuple[float, signal.Signals]], tuple[str, ...]]]


def _plan() -> Plan:
    """(kind, anchor, signals, extra recorder arguments) of every run, from the fixed seeds."""
    INT, TERM, KILL = signal.SIGINT, signal.SIGTERM, signal.SIGKILL
    other = {INT: TERM, TERM: INT}
    plan: Plan = []
    for k, delay in enumerate(_delays(N_RANDOM)):
        sig = (INT, TERM)[k % 2]
        sigs = [(delay, sig)] + ([(delay + 0.05, other[sig])] if k % 3 == 2 else [])
        plan.append(("signal", "start", sigs, ()))
    rng = random.Random(SEED + 2)
    for j in range(N_WRITING):
        at = round(rng.uniform(0.1, 1.0), 3)
        sig = (TERM, INT)[j % 2]
        plan.append(("signal", "recording", [(at, sig)] + ([(at + 0.05, other[sig])] if j % 2 == 0 else []), ()))
    rng = random.Random(SEED + 1)
    for _ in range(N_KILL):
        plan.append(("kill", "recording", [(round(rng.uniform(1.5, 4.0), 3), KILL)],
                     ("--ros-args", "-p", f"chunk_interval:={CHUNK_INTERVAL}")))
    return plan


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[list[Run]]:
    """Every run of this module, BATCH recorders at a time (all of the default run at once): one
    publisher, each signal sent at its moment; yields the runs once every recorder has ended."""
    lease = reserve_domain_id()
    tmp = tmp_path_factory.mktemp("fuzz_recorder")
    env = ros_subprocess_env(lease.domain_id, tmp)
    procs: list[RosProcess] = []
    try:
        pub = RosProcess([PUBLISH_SCRIPT, "publish", "--rate", f"{RATE:g}", "--count", str(int(RATE * 900)),
                          "--wait", "240"], env, tmp / "publisher.log", stop_timeout=20.0)
        procs.append(pub)
        out: list[Run] = []
        plan = _plan()
        for first in range(0, len(plan), BATCH):
            batch: list[Run] = []
            for k, (kind, anchor, sigs, extra) in enumerate(plan[first:first + BATCH], start=first):
                bags = tmp / f"bags{k}"
                with blocked_stop_signals():  # inherited mask: a signal before the handlers waits for them
                    proc = RosProcess(["-m", "shimmy_ros.nodes.recorder", "-o", str(bags), "--topics",
                                       "/wheel_states", *extra], env, tmp / f"rec{k}.log", stop_timeout=30.0)
                procs.append(proc)
                batch.append(Run(k, kind, anchor, sigs, proc, bags))
            _drive(batch)
            out += batch
        yield out
    finally:
        for proc in reversed(procs):
            proc.stop()
        lease.release()


def _drive(batch: list[Run]) -> None:
    """Send every signal of the batch at its moment, then wait for each recorder's end."""
    deadline = time.monotonic() + 240.0  # a hang bound: 13 recorders start in 50-110 s at load 20-30
    while any(r.due() is not None or r.t_anchor is None for r in batch):
        now = time.monotonic()
        assert now < deadline, [(r.describe(), r.proc.output()[-500:]) for r in batch if r.t_anchor is None]
        for r in batch:
            if r.t_anchor is None and r.proc.wait_for_output(RECORDING, 0):
                r.t_anchor = now
            due = r.due()
            if due is not None and due <= now:
                _t, sig = r.signals[len(r.sent)]
                if sig == signal.SIGKILL:
                    r.kill_ns = time.time_ns()
                r.proc.send_signal(sig)
                r.sent.append((now - (r.t_anchor or now), sig.name))
        time.sleep(0.005)
    for r in batch:
        r.rc = r.proc.wait(60)


def test_signal_at_any_moment_leaves_a_finished_bag(runs: list[Run]) -> None:
    signal_runs = [r for r in runs if r.kind == "signal"]
    kept = []
    for r in signal_runs:
        log = r.proc.output()
        what = f"{r.describe()}\n{log}"
        assert r.rc == 0, what
        assert "Traceback" not in log and "KeyboardInterrupt" not in log, what
        m = re.search(r"recorder: received (\d+), wrote (\d+) messages on \d+ topics to ", log)
        assert m, what
        n = _check_finished_bag(_bag(r.out))
        assert int(m.group(2)) == n, what
        kept.append(n)
    # the writing phase was reached: messages in the bags of the runs signalled after "recording"
    assert any(n > 0 for r, n in zip(signal_runs, kept, strict=True) if r.anchor == "recording"), kept
    n_second = sum(len(r.sent) == 2 for r in signal_runs)
    n_start = sum(r.anchor == "start" for r in signal_runs)
    print(f"\nrecorder signal fuzz (seed {SEED}): {len(signal_runs)} runs ({n_start} at 0-3 s after the start, "
          f"{len(signal_runs) - n_start} while writing; "
          f"{n_second} with a second signal): every one exit 0, bag finished, rosbags count = metadata.yaml = the "
          f"recorder's; messages per bag {kept}")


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


def test_sigkill_loses_at_most_a_second_plus_the_chunk_interval(runs: list[Run]) -> None:
    rows = []
    for r in (r for r in runs if r.kind == "kill"):
        after = r.signals[0][0]
        bag = _bag(r.out)
        assert r.sent and r.rc == -signal.SIGKILL, r.describe()
        assert not (bag / "metadata.yaml").exists() or not all(is_complete(f) for f in bag.glob("*.mcap"))
        assert recover_main([str(bag), "--quiet"]) == 0
        n, last, pub_time = _last_kept(bag)
        lag = max(0, last - pub_time) / 1e9 if n else 0.0
        lost = (r.kill_ns - last) / 1e9 if n else after
        rows.append(f"{after:.3f} s: kept {n}, last {lost:.3f} s before the kill (lag {lag:.3f} s)")
        assert n > 0 and lost <= 1.0 + CHUNK_INTERVAL + lag, (
            f"run {r.k}: killed {after} s after recording started, {n} messages kept, "
            f"last {lost:.3f} s before the kill (delivery lag {lag:.3f} s)\n{r.proc.output()}")
        _check_finished_bag(bag)
    assert len(rows) == N_KILL
    print(f"\nrecorder SIGKILL fuzz (seed {SEED + 1}, chunk_interval {CHUNK_INTERVAL} s, {RATE:g} msg/s): "
          f"{len(rows)} runs, each within 1 s + chunk_interval + delivery lag: " + "; ".join(rows))
