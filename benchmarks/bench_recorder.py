"""Sustained recording rate of the recorder node with zero loss.

For each target rate a fresh recorder process records ``/bench`` while a publisher process sends
WheelStates (reliable, keep-last 1000) for ``--duration`` seconds, paced, then waits until every
message is acknowledged. After the recorder has drained it is stopped with SIGINT and its own
count of received and written messages is compared with the publisher's count.

    scripts/ros-python benchmarks/bench_recorder.py                    # 2k, 5k, 8k msg/s, 5 s each
    scripts/ros-python benchmarks/bench_recorder.py --rates 1000 10000 --duration 10

Prints one line per rate and the highest rate recorded with zero loss (target: >= 5000 msg/s).

``--compare`` runs every rate with three recorder configurations and prints the recorder's CPU
time per message, the price of each choice:

* ``default``: ``chunk_interval`` 1 s (a chunk is written at least every second, so a SIGKILL
  loses at most about 1 s) and ``drain_batch`` 100 (the callback takes queued messages itself);
* ``size-only``: ``chunk_interval`` 0 (chunks written only when 768 KiB are full);
* ``public-API``: ``drain_batch`` 0 (one message per executor callback: only public rclpy API).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOPIC = "/bench"


def publish(rate: float, duration: float, wait: float) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from shimmy_msgs.msg import WheelStates

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    pub = node.create_publisher(WheelStates, TOPIC, qos)
    deadline = time.monotonic() + wait
    while pub.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            print("no subscriber", flush=True)
            return 3
        time.sleep(0.02)
    time.sleep(0.5)
    count = int(rate * duration)
    msg = WheelStates()
    sent = 0
    t0 = time.perf_counter()
    while sent < count:
        due = min(count, int((time.perf_counter() - t0) * rate) + 1)
        while sent < due:
            msg.header.stamp.sec = sent
            msg.steer_angle[0] = float(sent)
            pub.publish(msg)
            sent += 1
        ahead = sent / rate - (time.perf_counter() - t0)
        if ahead > 0:
            time.sleep(ahead)
    elapsed = time.perf_counter() - t0
    acked = pub.wait_for_all_acked(Duration(seconds=20))
    print(f"published {sent} in {elapsed:.3f} s acked={acked}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


VARIANTS = {
    "default": [],
    "size-only": ["--ros-args", "-p", "chunk_interval:=0.0"],
    "public-API": ["--ros-args", "-p", "drain_batch:=0"],
}


def run_rate(rate: float, duration: float, out: Path, env: dict[str, str], variant: str = "default"
             ) -> dict[str, float]:
    rec_log = out / f"recorder_{int(rate)}_{variant}.log"
    with open(rec_log, "wb") as log:
        rec = subprocess.Popen(
            [sys.executable, "-m", "shimmy_ros.nodes.recorder", "-o", str(out / f"bag_{int(rate)}_{variant}"),
             "--topics", TOPIC, *VARIANTS[variant]],
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )
        try:
            pub = subprocess.Popen(
                [sys.executable, __file__, "--publish", "--rate", str(rate), "--duration", str(duration)],
                cwd=ROOT,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            deadline = time.monotonic() + 60
            while f"recording {TOPIC} [" not in rec_log.read_text(errors="replace"):
                if time.monotonic() > deadline or pub.poll() is not None:
                    break
                time.sleep(0.01)
            cpu_start = cpu_seconds(rec.pid)  # subscribed; the publisher waits 0.5 s before sending
            pub_out, pub_err = pub.communicate(timeout=duration * 4 + 60)
            cpu_end = cpu_seconds(rec.pid)
            time.sleep(1.5)  # let the recorder take what is acknowledged
        finally:
            rec.send_signal(signal.SIGINT)
            try:
                rec.wait(30)
            except subprocess.TimeoutExpired:
                rec.kill()
                rec.wait()
    m = re.search(r"published (\d+) in ([\d.]+) s acked=(\w+)", pub_out)
    if not m:
        raise RuntimeError(f"publisher failed:\n{pub_out}\n{pub_err}")
    text = rec_log.read_text(errors="replace")
    r = re.search(rf"\]: {re.escape(TOPIC)}: received (\d+), written (\d+)", text)
    if not r:
        raise RuntimeError(f"recorder printed no count:\n{text}")
    published, elapsed = int(m.group(1)), float(m.group(2))
    return {
        "rate": rate,
        "published": published,
        "pub_rate": published / elapsed,
        "received": int(r.group(1)),
        "written": int(r.group(2)),
        "acked": m.group(3) == "True",
        "recorder_cpu": cpu_end,
        "recording_cpu": cpu_end - cpu_start,
    }


class _Clock:
    """Stands in for the writer's ``time`` module: ``monotonic()`` follows the message stamps."""

    def __init__(self) -> None:
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now

    def strftime(self, *a: object) -> str:
        return time.strftime(*a)  # type: ignore[arg-type]

    def localtime(self, *a: object) -> time.struct_time:
        return time.localtime(*a)  # type: ignore[arg-type]

    def time(self) -> float:
        return time.time()


def writer_cost(n: int = 50_000, rate: float = 1000.0, repeat: int = 3) -> list[tuple[str, float, int]]:
    """BagWriter alone (no ROS): CPU per message of 300-byte messages stamped as if they came at
    ``rate`` msg/s, for chunks by size only and for several ``chunk_interval`` values. The
    intervals are simulated by advancing the writer's clock (time.monotonic) with the stamps, so
    the number of chunks is the one a real run at that rate gets. Best of ``repeat``."""
    out = []
    data = bytes(300)
    for label, interval in (("size only (768 KiB)", 0.0), ("chunk_interval 1 s", 1.0),
                            ("chunk_interval 0.1 s", 0.1), ("chunk_interval 0.01 s", 0.01)):
        best = math.inf
        for _ in range(repeat):
            us, chunks = _write_once(n, rate, interval, data)
            best = min(best, us)
        out.append((label, best, chunks))
    return out


def _write_once(n: int, rate: float, interval: float, data: bytes) -> tuple[float, int]:
    import unittest.mock

    from mcap.reader import make_reader

    from shimmy_ros.recording.writer import BagWriter

    with tempfile.TemporaryDirectory(prefix="bench_writer_") as tmp:
        clock = _Clock()
        with unittest.mock.patch("shimmy_ros.recording.writer.time", clock):
            w = BagWriter(tmp, "w", chunk_interval=interval)
            w.add_topic("/bench", "std_msgs/msg/String", schema="string data\n")
            t0 = time.process_time()
            for i in range(n):
                clock.now = i / rate
                w.write("/bench", data, i * 1000)
            w.close()
            cpu = time.process_time() - t0
        with open(w.files[0], "rb") as f:
            summary = make_reader(f).get_summary()
            chunks = summary.statistics.chunk_count if summary and summary.statistics else 0
    return 1e6 * cpu / n, chunks


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rates", type=float, nargs="+", default=[2000, 5000, 8000], help="msg/s to try")
    p.add_argument("--duration", type=float, default=5.0, help="seconds of publishing per rate")
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "57")))
    p.add_argument("--keep", metavar="DIR", help="keep bags and logs in DIR (default: a temporary folder)")
    p.add_argument("--writer-only", action="store_true", help="only the BagWriter cost of chunk_interval (no ROS)")
    p.add_argument("--compare", action="store_true",
                   help="run each rate with the default, size-only and public-API recorder configurations")
    p.add_argument("--publish", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--rate", type=float, default=1000.0, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.publish:
        return publish(args.rate, args.duration, wait=30.0)
    rows = writer_cost()
    base = rows[0][1]
    print("BagWriter alone, 50,000 messages of 300 bytes at 1,000 msg/s (CPU per message, best of 3; no ROS):")
    for label, us, chunks in rows:
        print(f"  {label:<22} {us:6.2f} us/msg  {chunks:5d} chunks  ({100 * (us / base - 1):+.1f} % vs size only)")
    if args.writer_only:
        return 0

    env = dict(
        os.environ, ROS_DOMAIN_ID=str(args.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1"
    )
    tmp = None if args.keep else tempfile.TemporaryDirectory(prefix="bench_recorder_")
    out = Path(args.keep) if args.keep else Path(tmp.name)  # type: ignore[union-attr]
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"recorder benchmark: WheelStates on {TOPIC}, {args.duration:g} s per rate, domain {args.domain_id}, "
        f"{os.cpu_count()} CPUs"
    )
    print(
        f"{'variant':>10} {'target':>8} {'sent/s':>8} {'published':>10} {'received':>9} {'written':>8} {'lost':>6} "
        f"{'rec. CPU':>9} {'us/msg':>7}  result   (rec. CPU: recorder process total, start-up included; "
        "us/msg: recorder CPU while the stream ran / written)"
    )
    best = 0.0
    results: list[tuple[float, bool]] = []
    variants = list(VARIANTS) if args.compare else ["default"]
    try:
        for rate in sorted(args.rates):
            for variant in variants:
                res = run_rate(rate, args.duration, out, env, variant)
                lost = res["published"] - res["written"]
                ok = lost == 0 and res["received"] == res["written"] and res["acked"]
                per_msg = 1e6 * res["recording_cpu"] / max(res["written"], 1)
                print(
                    f"{variant:>10} {rate:8.0f} {res['pub_rate']:8.0f} {res['published']:10d} {res['received']:9d} "
                    f"{res['written']:8d} {lost:6d} {res['recorder_cpu']:8.1f}s {per_msg:7.1f}  "
                    f"{'zero loss' if ok else 'LOSS'}",
                    flush=True,
                )
                if variant != "default":
                    continue
                results.append((res["pub_rate"], ok))
                if ok:
                    best = max(best, res["pub_rate"])
    finally:
        if tmp is not None:
            tmp.cleanup()
    sustained = 0.0
    for sent_rate, ok in results:  # ascending: the highest rate with no loss at it or below it
        if not ok:
            break
        sustained = sent_rate
    print(
        f"highest zero-loss rate: {best:.0f} msg/s; zero loss at every rate up to {sustained:.0f} msg/s "
        f"(target >= 5000 msg/s: {'met' if sustained >= 5000 else 'NOT met'})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
