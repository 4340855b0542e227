"""bringup: start the whole shimmy_ros suite with one command (no ros2 launch needed).

Each node runs in its own process (``python -m shimmy_ros.nodes.<node>``), configured from the
params file (``--ros-args --params-file config/shimmy.yaml``; each node reads its own section).
Output lines are prefixed with the node name. The followers start first and the simulation last,
after ``--start-delay`` seconds, so that they (and the recorder) see its first messages.

Stopping: Ctrl-C or SIGTERM stops the children in order — chassis_sim first (the data source),
then, after ``--drain`` seconds for the messages in flight, steer_by_wire and shimmy_estimator,
the recorder last so it writes everything it received — each with SIGINT, waiting up to
``--stop-timeout`` seconds before SIGKILL. The children run in
their own process groups, so a Ctrl-C in the terminal reaches them only through this ordered
shutdown. When chassis_sim ends by itself (``--duration``) the others are stopped the same way and
the exit status is chassis_sim's; a node that dies makes the whole suite stop with status 1.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import IO

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PARAMS = ROOT / "config" / "shimmy.yaml"
NODES = ("chassis_sim", "shimmy_estimator", "steer_by_wire", "recorder")


def default_params_file() -> Path | None:
    """config/shimmy.yaml of the source tree, else the installed share/shimmy_ros/config one."""
    if DEFAULT_PARAMS.is_file():
        return DEFAULT_PARAMS
    try:
        from ament_index_python.packages import get_package_share_directory

        p = Path(get_package_share_directory("shimmy_ros")) / "config" / "shimmy.yaml"
        return p if p.is_file() else None
    except Exception:  # ament_index not available or package not installed
        return None


@dataclass
class Child:
    name: str
    args: list[str]
    proc: subprocess.Popen[bytes] | None = None
    reader: threading.Thread | None = None
    returncode: int | None = None
    killed: bool = False


def node_commands(args: argparse.Namespace, params: Path | None) -> list[tuple[str, list[str]]]:
    """(name, argv) of every process to start, in start order (followers first, simulation last)."""
    py = [sys.executable, "-m"]

    def ros_args(extra: Sequence[str] = ()) -> list[str]:
        out = ["--ros-args"]
        if params is not None:
            out += ["--params-file", str(params)]
        out += list(extra)
        if args.log_level:
            out += ["--log-level", args.log_level]
        return out

    follower_extra = ["-p", "use_sim_time:=true"] if args.sim_time else []
    cmds: list[tuple[str, list[str]]] = []
    if args.record is not None:
        rec = [*py, "shimmy_ros.nodes.recorder"]
        if args.record:
            rec += ["-o", args.record]
        cmds.append(("recorder", rec + ros_args(follower_extra)))
    if not args.no_estimator:
        cmds.append(("shimmy_estimator", [*py, "shimmy_ros.nodes.shimmy_estimator"] + ros_args(follower_extra)))
    if not args.no_steer_by_wire:
        cmds.append(("steer_by_wire", [*py, "shimmy_ros.nodes.steer_by_wire"] + ros_args(follower_extra)))
    sim = [*py, "shimmy_ros.nodes.chassis_sim"]
    if args.speed is not None:
        sim += ["--speed", repr(args.speed)]
    if args.fast:
        sim += ["--fast"]
    if args.duration is not None:
        sim += ["--duration", repr(args.duration)]
    sim_extra = []
    if args.max_rtf is not None:
        sim_extra += ["-p", f"max_real_time_factor:={float(args.max_rtf)!r}"]
    # Start integrating only once the followers subscribe to the state topics (and are matched),
    # so that they (and the bag) get the run from t = 0.
    n_followers = (args.record is not None) + (not args.no_estimator) + (not args.no_steer_by_wire)
    if n_followers:
        sim_extra += ["-p", f"wait_for_subscribers:={n_followers}"]
    cmds.append(("chassis_sim", sim + ros_args(sim_extra)))
    return cmds


class Suite:
    """The running processes; thread-safe prefixed output; ordered shutdown."""

    STOP_ORDER = ("chassis_sim", "steer_by_wire", "shimmy_estimator", "recorder")

    def __init__(self, out: IO[str] = sys.stdout, width: int = 16) -> None:
        self.children: list[Child] = []
        self.out = out
        self.width = width
        self._print_lock = threading.Lock()

    def say(self, name: str, line: str) -> None:
        with self._print_lock:
            self.out.write(f"[{name:<{self.width}}] {line}\n")
            self.out.flush()

    def start(self, name: str, argv: list[str], env: dict[str, str] | None = None) -> Child:
        child = Child(name, argv)
        child.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, env=env, start_new_session=True)
        child.reader = threading.Thread(target=self._pump, args=(child,), daemon=True)
        child.reader.start()
        self.children.append(child)
        self.say("bringup", f"started {name} (pid {child.proc.pid})")
        return child

    def _pump(self, child: Child) -> None:
        assert child.proc is not None and child.proc.stdout is not None
        for raw in iter(child.proc.stdout.readline, b""):
            self.say(child.name, raw.decode(errors="replace").rstrip("\n"))

    def poll(self) -> Child | None:
        """The first child that has ended, if any."""
        for c in self.children:
            if c.proc is not None and c.returncode is None and c.proc.poll() is not None:
                c.returncode = c.proc.returncode
                return c
        return None

    def stop(self, timeout: float, drain: float = 0.0) -> None:
        """SIGINT to each child in STOP_ORDER, waiting for each; ``drain`` s after the simulation
        (the source) has ended, so that the followers and the recorder take what is in flight."""
        order = sorted(self.children, key=lambda c: self.STOP_ORDER.index(c.name)
                       if c.name in self.STOP_ORDER else len(self.STOP_ORDER))
        for i, c in enumerate(order):
            p = c.proc
            if p is None:
                continue
            if i > 0 and order[0].name == "chassis_sim" and drain > 0 and p.poll() is None:
                time.sleep(drain)
                drain = 0.0
            if p.poll() is None:
                self.say("bringup", f"stopping {c.name} (SIGINT)")
                try:
                    p.send_signal(signal.SIGINT)
                    p.wait(timeout=timeout)
                except subprocess.TimeoutExpired:
                    self.say("bringup", f"{c.name} did not stop within {timeout:g} s: SIGKILL")
                    c.killed = True
                    p.kill()
                    p.wait(timeout=10.0)
            c.returncode = p.returncode
            if c.reader is not None:
                c.reader.join(timeout=2.0)
        for c in order:
            self.say("bringup", f"{c.name} exited with status {c.returncode}" + (" (killed)" if c.killed else ""))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="bringup",
        description="Start the shimmy_ros suite: chassis_sim, shimmy_estimator, steer_by_wire (and the MCAP "
                    "recorder with --record), each in its own process, configured from one params file.",
        epilog=(
            "examples:\n"
            "  bringup                                  # real time, config/shimmy.yaml, Ctrl-C to stop\n"
            "  bringup --fast --duration 30 --record    # 30 s of simulation as fast as possible, recorded\n"
            "  bringup --speed 25 --params-file my.yaml\n"
            "  bringup --no-steer-by-wire               # drive /steering/command from your own controller\n"
            "\nNodes and topics: docs/nodes.md. Each node also runs alone: chassis_sim --help, "
            "shimmy_estimator --help,\nsteer_by_wire --help, recorder --help."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--params-file", type=Path, help="ROS params file for every node (default: "
                    "config/shimmy.yaml of the source tree or of the installed package)")
    ap.add_argument("--speed", type=float, help="chassis_sim simulation.speed [m/s]")
    ap.add_argument("--fast", action="store_true", help="chassis_sim in fast mode (as fast as possible)")
    ap.add_argument("--max-rtf", type=float, metavar="FACTOR",
                    help="fast mode: cap on the real-time factor (chassis_sim max_real_time_factor)")
    ap.add_argument("--duration", type=float, metavar="S",
                    help="stop everything after S seconds of simulation time")
    ap.add_argument("--record", nargs="?", const="", metavar="DIR",
                    help="also start the recorder (bag directory under DIR, default: the recorder's output_dir)")
    ap.add_argument("--sim-time", action="store_true",
                    help="start the followers with use_sim_time:=true (they follow /clock of chassis_sim)")
    ap.add_argument("--no-estimator", action="store_true", help="do not start shimmy_estimator")
    ap.add_argument("--no-steer-by-wire", action="store_true", help="do not start steer_by_wire")
    ap.add_argument("--start-delay", type=float, default=1.5, metavar="S",
                    help="seconds between starting the followers and chassis_sim (default 1.5)")
    ap.add_argument("--drain", type=float, default=1.0, metavar="S",
                    help="seconds between the end of chassis_sim and stopping the others (default 1)")
    ap.add_argument("--stop-timeout", type=float, default=10.0, metavar="S",
                    help="seconds to wait for each node after SIGINT before SIGKILL (default 10)")
    ap.add_argument("--log-level", choices=("debug", "info", "warn", "error", "fatal"),
                    help="ROS log level of every node")
    ap.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    params = args.params_file if args.params_file is not None else default_params_file()
    if params is not None and not params.is_file():
        print(f"bringup: error: params file {params} does not exist", file=sys.stderr)
        return 2
    cmds = node_commands(args, params)
    if args.dry_run:
        for name, argv_ in cmds:
            print(f"{name}: {' '.join(argv_)}")
        return 0

    stop = {"signal": 0}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    suite = Suite()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    rc = 0
    try:
        for name, argv_ in cmds:
            if name == "chassis_sim" and len(cmds) > 1:
                deadline = time.monotonic() + args.start_delay
                while time.monotonic() < deadline and not stop["signal"]:
                    time.sleep(0.05)
                if stop["signal"]:
                    break
            suite.start(name, argv_, env)
        while not stop["signal"]:
            ended = suite.poll()
            if ended is not None:
                if ended.name == "chassis_sim" and ended.returncode == 0:
                    suite.say("bringup", "chassis_sim finished: stopping the suite")
                else:
                    suite.say("bringup", f"{ended.name} ended unexpectedly with status {ended.returncode}: "
                                         "stopping the suite")
                    rc = ended.returncode or 1
                break
            time.sleep(0.1)
        if stop["signal"]:
            suite.say("bringup", f"{signal.Signals(stop['signal']).name} received: stopping the suite")
    finally:
        for s in old:
            signal.signal(s, signal.SIG_IGN)  # the ordered shutdown must not be interrupted
        suite.stop(args.stop_timeout, args.drain)
        for s, h in old.items():
            signal.signal(s, h)
    if rc == 0 and any(c.killed or c.returncode not in (0, None) for c in suite.children):
        rc = 1
    return rc


if __name__ == "__main__":
    sys.exit(main())
