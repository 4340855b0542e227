"""Speed and timing of the nodes over real DDS (prints figures; not a test).

    scripts/ros-python benchmarks/bench_nodes.py [--quick]

1. chassis_sim in fast mode, all state topics and /clock at 200 Hz (simulation time): real-time
   factor (a) with no subscriber, (b) with one subscriber process taking every topic (raw, like the
   recorder), (c) with the estimator and steer_by_wire running. The factor is the node's own
   (simulated / wall seconds of its loop, from its last log line).
2. chassis_sim in real time at 200 Hz: publish-period jitter p99 |Δt − 5 ms| measured by this
   process as a subscriber (arrival times, monotonic clock) and by the node itself (monotonic time
   stamps taken right after each wheel-state publish, reported on /diagnostics); the node's CPU
   use from os.wait4 rusage of the child (user + system time over its lifetime / wall time).
3. shimmy_estimator fed 1 kHz wheel states (chassis_sim in real time, publish_rate 1000): lag
   between a wheel state arriving here and the estimate with that stamp arriving here (the
   estimator stamps each estimate with its newest sample), the estimator's count of missing
   samples, its compute time per estimate and its CPU use.
4. The whole suite as ``bringup --fast --record`` starts it (recorder of every topic,
   shimmy_estimator, steer_by_wire, chassis_sim fast), in lock-step (the default) and
   free-running: the simulation's real-time factor, the recorded count of each topic against
   the published count, messages the middleware reports lost, stale-command events and the
   largest gap between steering commands (in simulation time). ``--lockstep-only`` runs only this.

Every run uses a ROS_DOMAIN_ID of its own (tests/rosproc.py) and localhost discovery. What the
suite's messages and lock-step protocol allow with no work at all: benchmarks/bench_lockstep_floor.py.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from rosproc import reserve_domain_id, ros_subprocess_env  # noqa: E402

PY = [str(ROOT / "scripts" / "ros-python"), "-m"]


class Child:
    """A node process; output to a file; CPU time from os.wait4 when it ends."""

    def __init__(self, name: str, args: list[str], env: dict[str, str], log_dir: Path) -> None:
        self.name = name
        self.log = log_dir / f"{name}.log"
        self._f = open(self.log, "wb")  # noqa: SIM115 - closed in finish()
        self.t0 = time.monotonic()
        self.proc = subprocess.Popen(PY + args, env=env, stdout=self._f, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)
        self.cpu = 0.0
        self.wall = 0.0
        self.rc: int | None = None

    def running(self) -> bool:
        """Still running? (waitid with WNOWAIT: the child is not reaped, so wait4 still gets its
        rusage later.)"""
        if self.rc is not None:
            return False
        info = os.waitid(os.P_PID, self.proc.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
        return info is None

    def wait(self, timeout: float = 600.0) -> None:
        deadline = time.monotonic() + timeout
        while self.running() and time.monotonic() < deadline:
            time.sleep(0.02)

    def finish(self, timeout: float = 20.0) -> None:
        """Stop (SIGINT) if still running, reap with os.wait4 and keep the child's CPU time."""
        if self.rc is None:
            if self.running():
                self.proc.send_signal(signal.SIGINT)
            self.wait(timeout)
            if self.running():
                self.proc.kill()
            _pid, status, ru = os.wait4(self.proc.pid, 0)
            self.rc = os.waitstatus_to_exitcode(status)
            self.proc.returncode = self.rc
            self.cpu = ru.ru_utime + ru.ru_stime
            self.wall = time.monotonic() - self.t0
            self._f.close()

    def output(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for(self, text: str, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.output():
                return
            if not self.running():
                break
            time.sleep(0.05)
        raise RuntimeError(f"{self.name}: no {text!r} in its output:\n{self.output()[-2000:]}")


def node_rtf(out: str) -> float:
    m = re.findall(r"real-time factor ([0-9.]+)\)", out)
    return float(m[-1]) if m else float("nan")


class Listener:
    """rclpy subscriber in this process: arrival times per topic, last diagnostics per status."""

    def __init__(self, topics: dict[str, Any], raw: bool = False) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile

        self.rclpy = rclpy
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("bench_listener", context=self.ctx)
        self.arrivals: dict[str, list[float]] = {k: [] for k in topics}
        self.msgs: dict[str, list[Any]] = {k: [] for k in topics}
        self.diag: dict[str, dict[str, str]] = {}
        self.diag_history: dict[str, list[dict[str, str]]] = {}
        for name, typ in topics.items():
            keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL)
            self.node.create_subscription(typ, name, self._cb(name, raw), keep_all, raw=raw)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, QoSProfile(depth=100))
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _cb(self, name: str, raw: bool):  # type: ignore[no-untyped-def]
        arr, keep = self.arrivals[name], self.msgs[name]

        def cb(msg: Any) -> None:
            arr.append(time.monotonic())
            if not raw:
                keep.append(msg)
        return cb

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            self.diag[st.name] = {kv.key: kv.value for kv in st.values}
            self.diag_history.setdefault(st.name, []).append(self.diag[st.name])

    def spin_while(self, cond: Any, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while cond() and time.monotonic() < deadline:
            self.ex.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.ex.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def sim_args(*extra: str) -> list[str]:
    return ["shimmy_ros.nodes.chassis_sim", *extra]


# ---------------------------------------------------------------------------------------------
def bench_fast(env: dict[str, str], log: Path, duration: float) -> None:
    from geometry_msgs.msg import PoseStamped, TwistStamped
    from rosgraph_msgs.msg import Clock
    from shimmy_msgs.msg import BodyState, NesStates, WheelStates

    print(f"1. chassis_sim fast mode, free-running (sync: free), state topics and /clock at 200 Hz, "
          f"{duration:g} s simulated")
    base = ["--fast", "--duration", str(duration), "--ros-args", "-p", "publish_rate:=200.0",
            "-p", "clock_rate:=200.0", "-p", "nes.enabled:=[false,false,false,false]", "-p", "sync:=free"]
    sim = Child("fast_alone", sim_args(*base), env, log)
    sim.wait()
    sim.finish()
    print(f"   (a) no subscriber:                 real-time factor {node_rtf(sim.output()):6.1f}x   "
          f"(node CPU {sim.cpu / sim.wall * 100:.0f}% of one core)")

    topics = {"/chassis/wheel_states": WheelStates, "/chassis/nes_states": NesStates,
              "/chassis/body_state": BodyState, "/chassis/pose": PoseStamped, "/chassis/twist": TwistStamped,
              "/clock": Clock}
    lis = Listener(topics, raw=True)
    try:
        sim = Child("fast_sink", sim_args(*base, "-p", "wait_for_subscribers:=1"), env, log)
        lis.spin_while(sim.running, 10 * duration)
        lis.spin_while(lambda: True, 0.3)
        sim.finish()
        n = int(duration * 200) + 1
        m = re.search(r"pose/twist/tf at ([0-9.]+) Hz", sim.output())  # pose_rate (the node's ready line)
        n_pose = int(round(duration * float(m.group(1)))) + 1 if m else n
        want = {k: n_pose if k in ("/chassis/pose", "/chassis/twist") else n for k in lis.arrivals}
        frac = min(len(v) / want[k] for k, v in lis.arrivals.items())
        print(f"   (b) one subscriber of every topic: real-time factor {node_rtf(sim.output()):6.1f}x   "
              f"(subscriber got {frac * 100:.0f}% of the messages of each topic: {n} per state topic, {n_pose} "
              "per pose/twist; keep-all, raw)")
    finally:
        lis.close()

    est = Child("fast_est", ["shimmy_ros.nodes.shimmy_estimator"], env, log)
    sbw = Child("fast_sbw", ["shimmy_ros.nodes.steer_by_wire"], env, log)
    est.wait_for("ready")
    sbw.wait_for("ready")
    sim = Child("fast_suite", sim_args(*base, "-p", "wait_for_subscribers:=2"), env, log)
    sim.wait()
    sim.finish()
    time.sleep(0.3)
    est.finish()
    sbw.finish()
    print(f"   (c) with estimator + steer_by_wire: real-time factor {node_rtf(sim.output()):6.1f}x   "
          f"(CPU: sim {sim.cpu / sim.wall * 100:.0f}%, estimator {est.cpu / est.wall * 100:.0f}%, "
          f"steer_by_wire {sbw.cpu / sbw.wall * 100:.0f}% of one core)")


def bench_realtime(env: dict[str, str], log: Path, duration: float) -> None:
    from shimmy_msgs.msg import WheelStates

    print(f"2. chassis_sim real time, 200 Hz, {duration:g} s (all state topics and /clock at 200 Hz)")
    lis = Listener({"/chassis/wheel_states": WheelStates}, raw=True)
    try:
        sim = Child("realtime", sim_args("--duration", str(duration), "--ros-args", "-p", "publish_rate:=200.0",
                                         "-p", "wait_for_subscribers:=1", "-p", "diagnostics_period:=1.0"),
                    env, log)
        lis.spin_while(sim.running, duration + 60)
        lis.spin_while(lambda: True, 0.2)
        sim.finish()
    finally:
        lis.close()
    a = np.array(lis.arrivals["/chassis/wheel_states"])
    d = np.diff(a[len(a) // 20:])  # skip the first 5 % (start-up)
    dev = np.abs(d - 0.005) * 1e3
    periods = lis.diag_history.get("chassis_sim: timing", [])[:-1]  # the last one is the partial period at exit
    p99s = [float(t["publish_jitter_p99_ms"]) for t in periods if int(t.get("jitter_samples", "0")) > 100]
    rtfs = [float(t["real_time_factor"]) for t in periods[1:]]  # the first one includes the start wait
    print(f"   subscriber (arrival times): mean period {d.mean() * 1e3:.3f} ms, jitter p50 {np.percentile(dev, 50):.3f}"
          f" ms, p99 {np.percentile(dev, 99):.3f} ms, max {dev.max():.3f} ms ({d.size} intervals)")
    if p99s:
        print(f"   node (own publish times, per 1 s diagnostics period): jitter p99 median {np.median(p99s):.3f} ms, "
              f"worst {max(p99s):.3f} ms over {len(p99s)} periods; real-time factor {min(rtfs, default=0):.4f}.."
              f"{max(rtfs, default=0):.4f}; "
              f"overruns {periods[-1].get('overruns', '?')}")
        cpus = [float(t["cpu_percent"]) for t in periods[1:]]
        if cpus:
            print(f"   node CPU in steady state (process time per diagnostics period): median {np.median(cpus):.1f}%, "
                  f"max {max(cpus):.1f}% of one core")
    print(f"   node CPU over its whole life (os.wait4 rusage): {sim.cpu:.2f} s in {sim.wall:.1f} s wall = "
          f"{sim.cpu / sim.wall * 100:.1f}% of one core (includes start-up: imports, numba cache)")


def bench_estimator(env: dict[str, str], log: Path, duration: float) -> None:
    from shimmy_msgs.msg import ShimmyEstimate, WheelStates

    from shimmy_ros.nodes.convert import stamp_to_seconds

    print(f"3. shimmy_estimator fed 1 kHz wheel states, {duration:g} s (chassis_sim real time, "
          "publish_rate 1000 Hz)")
    lis = Listener({"/chassis/wheel_states": WheelStates, "/shimmy/estimate": ShimmyEstimate})
    try:
        est = Child("est_1khz", ["shimmy_ros.nodes.shimmy_estimator"], env, log)
        est.wait_for("ready")
        sim = Child("sim_1khz", sim_args("--duration", str(duration), "--ros-args", "-p", "publish_rate:=1000.0",
                                         "-p", "clock_rate:=100.0", "-p",
                                         "nes.enabled:=[false,false,false,false]",
                                         "-p", "simulation.initial_steer_angle:=[0.05,0.0,0.0,0.0]",
                                         "-p", "wait_for_subscribers:=2"), env, log)
        lis.spin_while(sim.running, duration + 60)
        lis.spin_while(lambda: True, 1.5)  # the estimator's last diagnostics
        sim.finish()
        est.finish()
    finally:
        lis.close()
    arrive = {round(stamp_to_seconds(m.header.stamp), 6): t
              for t, m in zip(lis.arrivals["/chassis/wheel_states"], lis.msgs["/chassis/wheel_states"], strict=True)}
    lags = []
    for t, m in zip(lis.arrivals["/shimmy/estimate"], lis.msgs["/shimmy/estimate"], strict=True):
        k = round(stamp_to_seconds(m.header.stamp), 6)
        if k in arrive:
            lags.append((t - arrive[k]) * 1e3)
    lag = np.array(lags)
    d = lis.diag.get("shimmy_estimator", {})
    n_sent = int(duration * 1000) + 1
    print(f"   wheel states published {n_sent}, received by the estimator {d.get('received', '?')}, missing "
          f"(stamp gaps) {d.get('missing_samples', '?')}; received here {len(lis.arrivals['/chassis/wheel_states'])}")
    if lag.size:
        print(f"   lag wheel state -> its estimate (both as seen here): p50 {np.percentile(lag, 50):.2f} ms, "
              f"p99 {np.percentile(lag, 99):.2f} ms, max {lag.max():.2f} ms over {lag.size} estimates")
    hist = lis.diag_history.get("shimmy_estimator", [])
    cmax = max((float(h.get("compute_max_ms", "0")) for h in hist), default=float("nan"))
    print(f"   estimator compute per estimate (4 wheels, 2 s window = 2000 samples): mean "
          f"{float(d.get('compute_mean_ms', 'nan')):.2f} ms, max {cmax:.2f} ms; CPU over the whole life "
          f"(os.wait4): estimator {est.cpu / est.wall * 100:.1f}%, sim {sim.cpu / sim.wall * 100:.1f}% of one core")


def bench_suite(env: dict[str, str], log: Path, duration: float, sync: str) -> dict[str, Any]:
    """The whole suite (recorder, estimator, steer_by_wire, chassis_sim --fast with sync) as in
    ``bringup --fast --record``: real-time factor, and what the recorder wrote against what was
    published; stale commands and gaps in /steering/command."""
    from shimmy_ros.recording.reader import Recording

    params = str(ROOT / "config" / "shimmy.yaml")
    bag = log / f"bag_{sync}"
    rec = Child(f"suite_{sync}_recorder", ["shimmy_ros.nodes.recorder", "-o", str(bag)], env, log)
    est = Child(f"suite_{sync}_est", ["shimmy_ros.nodes.shimmy_estimator", "--ros-args", "--params-file", params],
                env, log)
    sbw = Child(f"suite_{sync}_sbw", ["shimmy_ros.nodes.steer_by_wire", "--ros-args", "--params-file", params],
                env, log)
    for c in (rec, est, sbw):
        c.wait_for("recording" if c is rec else "ready")
    sim = Child(f"suite_{sync}_sim", sim_args("--fast", "--duration", str(duration), "--ros-args", "--params-file",
                                              params, "-p", f"sync:={sync}", "-p", "wait_for_subscribers:=3"),
                env, log)
    sim.wait()
    sim.finish()
    time.sleep(1.0)  # bringup's drain
    sbw.finish()
    est.finish()
    rec.finish()
    out, rec_out = sim.output(), rec.output()
    r = Recording(next(bag.iterdir()))
    n_state = int(round(duration * 200)) + 1
    n_cmd = int(round(duration * 50)) + 1
    m = re.search(r"pose/twist/tf at ([0-9.]+) Hz", out)  # the node's pose_rate (its ready line)
    n_pose = int(round(duration * float(m.group(1)))) + 1 if m else n_state
    expected = {"/chassis/wheel_states": n_state, "/chassis/nes_states": n_state, "/chassis/body_state": n_state,
                "/chassis/pose": n_pose, "/chassis/twist": n_pose, "/clock": n_state, "/tf": n_pose,
                "/steering/command": n_cmd, "/shimmy/estimate": int(round(duration * 10)) + 1}
    got = {k: (r.message_count(k) if k in r.topics() else 0) for k in expected}
    lost = sum(int(m) for m in re.findall(r"middleware reports (\d+) lost", rec_out))
    cmd_t = r.arrays("/steering/command")["t"] if "/steering/command" in r.topics() else np.zeros(0)
    gaps = np.diff(cmd_t) if cmd_t.size > 1 else np.zeros(0)
    res = {"rtf": node_rtf(out), "expected": expected, "got": got, "lost": lost,
           "stale": out.count("steering command stale"), "max_gap": float(gaps.max()) if gaps.size else float("nan"),
           "cpu": {c.name: c.cpu / c.wall * 100 for c in (sim, est, sbw, rec)}}
    m = re.search(r"lock-step: (\d+) waits, ([0-9.]+) s", out)
    res["waits"] = (int(m.group(1)), float(m.group(2))) if m else None
    return res


def print_suite(res: dict[str, Any], label: str) -> None:
    short = {k.rsplit("/", 1)[-1]: f"{res['got'][k]}/{v}" for k, v in res["expected"].items()}
    equal = all(res["got"][k] == v for k, v in res["expected"].items())
    print(f"   {label}: real-time factor {res['rtf']:6.1f}x; recorded/published "
          + ", ".join(f"{k} {v}" for k, v in short.items()))
    print(f"      recorded == published: {'yes' if equal else 'NO'}; lost (middleware) {res['lost']}; stale events "
          f"{res['stale']}; largest /steering/command gap {res['max_gap'] * 1e3:.0f} ms of simulation time"
          + (f"; waited {res['waits'][1]:.2f} s in {res['waits'][0]} lock-step waits" if res["waits"] else ""))
    print("      CPU (% of one core over each life): " + ", ".join(f"{k.split('_')[-1]} {v:.0f}%"
                                                           for k, v in res["cpu"].items())
          + "; load average (1/5/15 min) {:.1f} / {:.1f} / {:.1f}".format(*os.getloadavg()))


def bench_lockstep(env: dict[str, str], log: Path, duration: float, repeat: int) -> None:
    print(f"4. the whole suite (recorder of every topic, estimator, steer_by_wire, chassis_sim --fast), "
          f"{duration:g} s simulated, as bringup --fast --record")
    for i in range(repeat):
        print_suite(bench_suite(env, log, duration, "lockstep"), f"lock-step #{i + 1}  ")
    print_suite(bench_suite(env, log, duration, "free"), "free-running")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--lockstep-only", action="store_true", help="only 4. (the whole suite in lock-step)")
    ap.add_argument("--repeat", type=int, default=2, help="lock-step runs in 4.")
    args = ap.parse_args()
    lease = reserve_domain_id()
    log = Path(tempfile.mkdtemp(prefix="bench_nodes_"))
    env = ros_subprocess_env(lease.domain_id, log)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR")})
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    print(f"bench_nodes: {os.cpu_count()} CPUs, ROS_DOMAIN_ID {lease.domain_id}, logs in {log}")
    try:
        if not args.lockstep_only:
            bench_fast(env, log, 30.0 if args.quick else 60.0)
            bench_realtime(env, log, 5.0 if args.quick else 10.0)
            bench_estimator(env, log, 5.0 if args.quick else 10.0)
        bench_lockstep(env, log, 20.0 if args.quick else 60.0, args.repeat)
    finally:
        lease.release()


if __name__ == "__main__":
    main()
