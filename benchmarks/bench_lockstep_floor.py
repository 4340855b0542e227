"""The floor of the lock-step suite on this machine: the suite's messages and protocol, no work.

    scripts/ros-python benchmarks/bench_lockstep_floor.py [--cycles 8000] [--repeat 1]

What bounds ``bringup --fast --record`` in lock-step is not the physics (chassis_sim alone runs
≈ 18× real time, most of it in Python around the compiled integrator) but the cost of moving the
suite's messages between Python processes over rmw_fastrtps, and the round trip the lock-step
protocol makes per control period. This script measures that floor directly: stand-in processes
that do nothing but what the suite's processes do on the wire, with the same rates, sizes, QoS and
readers, and no computation at all (no integration, no estimate, no control law, no MCAP file):

- ``sim``: per cycle (5 ms of simulation time at publish_rate 200 Hz) it publishes what chassis_sim
  publishes: body state, wheel states, NES states and /clock every cycle, pose, twist and /tf every
  4th cycle (pose_rate 50 Hz), as serialized payloads of the suite's sizes (188, 128, 88, 12, 84,
  76, 100 bytes, measured from a recording), reliable keep-last 5000 as in lock-step mode. In
  lock-step it then waits, as chassis_sim does, until every follower's grant lies beyond the next
  period and the steering command of the last control instant has arrived.
- ``rec`` (the recorder's role): takes every one of those topics, acks a window of 0.25 s
  (``lockstep.RECORDER_WINDOW``) every half window.
- ``est`` (the estimator's role): takes the wheel states, acks up to its next estimate (10 Hz).
- ``sbw`` (the steer-by-wire's role): takes the body states; at each control instant (50 Hz) it
  publishes a 60-byte command for that instant and acks up to the next instant.

The readers use the cheapest path rclpy offers (one wait set of their own, ``take_message`` of the
serialized payload, as the suite's FollowerLoop and recorder do). Scenarios:

1. free-running: the whole pattern, nobody waits: the delivery cost alone.
2. lock-step: the whole pattern with the lock-step protocol.
3. lock-step, controller only: ``sim`` and ``sbw``, no other reader (the best a Python closed loop
   in lock-step can do here).
4. round trip: one 64-byte message there and back between two idle processes (median, p90, p99).

Each line gives the real-time factor (simulated / wall time of the publishing loop), what arrived
against what was sent (it must be all of it), the CPU per cycle of each process (its own rusage over
the loop) and the lock-step waits. The suite itself is measured by ``bench_nodes.py --lockstep-only``;
the ratio of the two says how much of the floor the real suite reaches.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

PERIOD = 0.005  # s of simulation time per cycle (publish_rate 200 Hz)
SIZES = {"body_state": 88, "wheel_states": 188, "nes_states": 128, "clock": 12, "pose": 84, "twist": 76, "tf": 100}
EVERY_CYCLE = ("body_state", "wheel_states", "nes_states", "clock")
EVERY_4TH = ("pose", "twist", "tf")  # pose_rate 50 Hz
READS = {"rec": tuple(SIZES), "est": ("wheel_states",), "sbw": ("body_state",)}
SYNC = {"rec": "wheel_states", "est": "wheel_states", "sbw": "body_state"}  # the topic a follower acks
CONTROL = 4  # cycles per control instant (steer_by_wire rate 50 Hz)
ACK_EVERY = {"rec": 25, "est": 20, "sbw": CONTROL}  # cycles between acks (half window, 10 Hz, 50 Hz)
GRANT = {"rec": 50, "est": 20, "sbw": CONTROL}  # cycles granted ahead of the acked state


def _window_cycles() -> int:
    from shimmy_ros.nodes.lockstep import RECORDER_WINDOW

    return int(round(RECORDER_WINDOW / PERIOD))


def payload(cycle: int, size: int) -> bytes:
    """A serialized payload: a 4-byte CDR header, the cycle index, padding to ``size``."""
    return bytes(4) + struct.pack("<q", cycle) + bytes(size - 12)


def cycle_of(raw: bytes) -> int:
    return int(struct.unpack_from("<q", raw, 4)[0])


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def expected(topics: tuple[str, ...], cycles: int) -> int:
    return sum(cycles if t in EVERY_CYCLE else (cycles + CONTROL - 1) // CONTROL for t in topics)


class Reader:
    """Serialized takes from a wait set of its own (what FollowerLoop does)."""

    def __init__(self, node: Any, topics: list[str], qos: Any) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from std_msgs.msg import UInt8MultiArray

        self.subs = [node.create_subscription(UInt8MultiArray, t, lambda _m: None, qos, raw=True) for t in topics]
        self.ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, 0, 0, node.context.handle)
        self._stack = contextlib.ExitStack()
        for s in self.subs:
            self._stack.enter_context(s.handle)
        self._stack.enter_context(self.ws)

    def take(self, timeout_ns: int) -> list[tuple[int, bytes]]:
        """Wait up to ``timeout_ns`` (0: do not wait) and take everything waiting: (index, payload)."""
        out = []
        if timeout_ns:
            self.ws.clear_entities()
            for s in self.subs:
                self.ws.add_subscription(s.handle)
            self.ws.wait(timeout_ns)
        for i, s in enumerate(self.subs):
            while (m := s.handle.take_message(s.msg_type, True)) is not None:
                out.append((i, m[0]))
        return out


def _qos() -> tuple[Any, Any]:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from shimmy_ros.nodes.lockstep import ack_qos

    state = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    return state, ack_qos()


def role_sim(node: Any, cycles: int, lock: bool, followers: list[str]) -> str:
    from std_msgs.msg import UInt8MultiArray

    state_qos, ack_qos = _qos()
    pubs = {t: node.create_publisher(UInt8MultiArray, f"/floor/{t}", state_qos) for t in SIZES}
    acks = Reader(node, [f"/floor/ack_{f}" for f in followers] + ["/floor/command"], ack_qos)
    readers = {t: sum(t in READS[f] for f in followers) for t in SIZES}
    deadline = time.monotonic() + 60.0
    while (any(pubs[t].get_subscription_count() < n for t, n in readers.items())
           or any(s.get_publisher_count() < 1 for s in acks.subs)):
        if time.monotonic() > deadline:
            raise SystemExit("sim: followers not discovered within 60 s")
        time.sleep(0.05)
    time.sleep(1.0)
    grant = [0] * len(followers)
    command = -1
    n_cmd = len(followers)
    waits = 0

    def absorb(taken: list[tuple[int, bytes]]) -> None:
        nonlocal command
        for i, raw in taken:
            if i == n_cmd:
                command = max(command, cycle_of(raw))
            else:
                grant[i] = max(grant[i], cycle_of(raw))

    def free(k: int) -> bool:  # may period k be integrated?
        return min(grant) > k and ("sbw" not in followers or command >= (k // CONTROL) * CONTROL)

    c0, w0 = cpu_s(), time.perf_counter()
    for k in range(cycles):
        for t in EVERY_CYCLE:
            pubs[t].publish(payload(k, SIZES[t]))
        if k % CONTROL == 0:
            for t in EVERY_4TH:
                pubs[t].publish(payload(k, SIZES[t]))
        absorb(acks.take(0))
        held_since = time.monotonic()
        while lock and not free(k):
            waits += 1
            absorb(acks.take(1_000_000_000))
            if time.monotonic() - held_since > 60.0:
                raise SystemExit(f"sim: held 60 s at cycle {k} (grants {grant}, command {command}): a follower is gone")
    wall, cpu = time.perf_counter() - w0, cpu_s() - c0
    return f"rtf {cycles * PERIOD / wall:.2f} cpu_us {1e6 * cpu / cycles:.0f} waits {waits}"


def role_follower(node: Any, role: str, cycles: int) -> str:
    from std_msgs.msg import UInt8MultiArray

    state_qos, ack_qos = _qos()
    topics = READS[role]
    reader = Reader(node, [f"/floor/{t}" for t in topics], state_qos)
    ack = node.create_publisher(UInt8MultiArray, f"/floor/ack_{role}", ack_qos)
    command = node.create_publisher(UInt8MultiArray, "/floor/command", ack_qos) if role == "sbw" else None
    while ack.get_subscription_count() < 1:
        time.sleep(0.05)
    ack.publish(payload(GRANT[role], 48))  # the first grant (what a follower's first ack gives)
    want, got = expected(topics, cycles), 0
    sync = topics.index(SYNC[role])
    c0: float | None = None
    deadline = time.monotonic() + 600.0
    while got < want and time.monotonic() < deadline:
        for i, raw in reader.take(1_000_000_000):
            if c0 is None:
                c0 = cpu_s()
            got += 1
            if i != sync:
                continue
            k = cycle_of(raw)
            if command is not None and k % CONTROL == 0:
                command.publish(payload(k, 60))
            if k % ACK_EVERY[role] == 0:
                ack.publish(payload(k + GRANT[role], 48))
    cpu = cpu_s() - (c0 if c0 is not None else cpu_s())
    return f"got {got} of {want} cpu_us {1e6 * cpu / cycles:.0f}"


def role_ping(node: Any, side: str, n: int) -> str:
    from std_msgs.msg import UInt8MultiArray

    _state, qos = _qos()
    src, dst = ("/floor/pong", "/floor/ping") if side == "ping" else ("/floor/ping", "/floor/pong")
    pub = node.create_publisher(UInt8MultiArray, dst, qos)
    reader = Reader(node, [src], qos)
    while pub.get_subscription_count() < 1 or reader.subs[0].get_publisher_count() < 1:
        time.sleep(0.05)
    time.sleep(0.5)

    def one() -> bytes:
        for _ in range(10):  # 10 s without an answer: the other side is gone
            if got := reader.take(1_000_000_000):
                return got[-1][1]
        return b""

    if side == "pong":
        while len(one()) > 1:
            pub.publish(bytes(64))
        return "done"
    rtt = []
    for _ in range(n):
        t0 = time.perf_counter()
        pub.publish(bytes(64))
        one()
        rtt.append(time.perf_counter() - t0)
    pub.publish(bytes(1))  # the end
    time.sleep(0.5)
    rtt.sort()
    q = {k: 1e6 * rtt[min(int(p * n), n - 1)] for k, p in (("median", 0.5), ("p90", 0.9), ("p99", 0.99))}
    return " ".join(f"{k}_us {v:.0f}" for k, v in q.items())


def child_main(argv: list[str]) -> None:
    import rclpy
    from rclpy.node import Node

    role, arg, mode = argv[0], int(argv[1]), argv[2]
    rclpy.init()
    node = Node(f"floor_{role}")
    try:
        if role == "sim":
            out = role_sim(node, arg, mode.startswith("lock"), argv[3].split(","))
        elif role in ("ping", "pong"):
            out = role_ping(node, role, arg)
        else:
            out = role_follower(node, role, arg)
        print(f"RESULT {role} {out}", flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def parse(line: str) -> dict[str, str]:
    words = line.split()
    return {words[i]: words[i + 1] for i in range(0, len(words) - 1, 2)}


def run_scenario(env: dict[str, str], roles: list[str], cycles: int, mode: str, log: Path) -> dict[str, dict[str, str]]:
    """Start the follower roles, then the sim role; wait; the RESULT line of each."""
    py = [str(ROOT / "scripts" / "ros-python"), str(Path(__file__).resolve()), "--child"]
    followers = [r for r in roles if r != "sim"]
    procs = {}
    for r in roles:
        extra = [",".join(followers)] if r == "sim" else []
        f = open(log / f"{mode}_{r}.log", "w")  # noqa: SIM115 - closed below
        procs[r] = (subprocess.Popen(py + [r, str(cycles), mode, *extra], env=env, stdout=f, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL), f)
    out: dict[str, dict[str, str]] = {}
    for r, (p, f) in procs.items():
        try:
            p.wait(timeout=900)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        f.close()
        text = (log / f"{mode}_{r}.log").read_text(errors="replace")
        lines = [ln for ln in text.splitlines() if ln.startswith("RESULT ")]
        if not lines:
            raise RuntimeError(f"{mode}/{r}: no result (exit {p.returncode}):\n{text[-1500:]}")
        out[r] = parse(lines[-1].split(" ", 2)[2])
    return out


def report(label: str, res: dict[str, dict[str, str]], cycles: int) -> float:
    sim = res["sim"]
    rtf = float(sim["rtf"])
    arrived = all(v["got"] == v["of"] for k, v in res.items() if k != "sim")
    cpu = {k: int(v["cpu_us"]) for k, v in res.items()}
    per_sim_s = sum(cpu.values()) / PERIOD / 1e3  # ms of CPU per simulated second, all processes
    waits = int(sim["waits"])
    print(f"   {label}: real-time factor {rtf:5.1f}x; all arrived: {'yes' if arrived else 'NO'} "
          + ", ".join(f"{k} {v['got']}/{v['of']}" for k, v in res.items() if k != "sim"))
    print("      CPU per cycle: " + ", ".join(f"{k} {v} us" for k, v in cpu.items())
          + f"; all processes {per_sim_s:.0f} ms of CPU per simulated second"
          + (f"; {waits} lock-step waits in {cycles // CONTROL} control periods" if waits else ""))
    return rtf


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child_main(sys.argv[2:])
        return
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=8000, help="cycles of 5 ms of simulation time (default 8000 = 40 s)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each scenario")
    ap.add_argument("--pings", type=int, default=2000, help="round trips in 4.")
    args = ap.parse_args()
    from rosproc import reserve_domain_id, ros_subprocess_env

    assert _window_cycles() == GRANT["rec"], "the recorder's window changed: update GRANT"
    lease = reserve_domain_id()
    log = Path(tempfile.mkdtemp(prefix="bench_floor_"))
    env = ros_subprocess_env(lease.domain_id, log)
    print(f"bench_lockstep_floor: {os.cpu_count()} CPUs, ROS_DOMAIN_ID {lease.domain_id}, "
          f"{args.cycles} cycles = {args.cycles * PERIOD:g} s simulated, logs in {log}")
    try:
        for i in range(args.repeat):
            tag = f" #{i + 1}" if args.repeat > 1 else ""
            report(f"1. free-running{tag}        ", run_scenario(env, ["rec", "est", "sbw", "sim"], args.cycles,
                                                                "free", log), args.cycles)
            report(f"2. lock-step{tag}           ", run_scenario(env, ["rec", "est", "sbw", "sim"], args.cycles,
                                                                "lock", log), args.cycles)
            report(f"3. lock-step, sbw only{tag} ", run_scenario(env, ["sbw", "sim"], args.cycles, "lock_sbw", log),
                   args.cycles)
        res = run_scenario(env, ["pong", "ping"], args.pings, "ping", log)["ping"]
        print(f"   4. round trip (two idle processes, {args.pings}): median {res['median_us']} us, "
              f"p90 {res['p90_us']} us, p99 {res['p99_us']} us")
        print("      load average (1/5/15 min) {:.1f} / {:.1f} / {:.1f}".format(*os.getloadavg()))
    finally:
        lease.release()


if __name__ == "__main__":
    main()
