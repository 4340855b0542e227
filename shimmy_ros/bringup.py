"""bringup: start the whole shimmy_ros suite with one command (no ros2 launch needed).

The suite — which nodes, their start and stop order, their arguments — is described once in
:mod:`shimmy_ros.suite` (the launch file ``launch/shimmy.launch.py`` uses the same description).
Each node runs in its own process (``python -m shimmy_ros.nodes.<node>``) under the process
supervisor :mod:`shimmy_ros.supervisor`, configured from the params file
(``--ros-args --params-file config/shimmy.yaml``; each node reads its own section). Output lines
are prefixed with the node name. The followers start first and the simulation last, after
``--start-delay`` seconds, and chassis_sim waits until the followers are subscribed
(``wait_for_subscribers``), so that they (and the recorder) see its first messages.

Stopping: Ctrl-C or SIGTERM stops the children in order — chassis_sim first (the data source),
then, after ``--drain`` seconds for the messages in flight, steer_by_wire and shimmy_estimator,
the recorder last so it writes everything it received. Each child gets SIGINT, then SIGTERM after
``--stop-timeout`` seconds, then SIGKILL (the supervisor's escalation). The children run in their
own process groups, so a Ctrl-C in the terminal reaches them only through this ordered shutdown.
When chassis_sim ends by itself (``--duration``) the others are stopped the same way. A node that
ends by itself otherwise (crash, killed by a signal) makes the whole suite stop in the same order.

Exit status (README, "Exit codes"): 0 chassis_sim finished or the suite was stopped by
SIGINT/SIGTERM and every node exited 0; 1 a node failed at runtime (non-zero status, killed by a
signal, or had to be stopped with SIGTERM/SIGKILL); 2 bad bringup options or params file, or a
node refused its configuration at start-up (its status 2).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from shimmy_ros import suite
from shimmy_ros.paths import DataFileNotFound, default_params_file
from shimmy_ros.supervisor import Escalation, Supervisor, child_env, describe_status, python_module

NODES = suite.START_ORDER


def _default_params() -> Path | None:
    try:
        return default_params_file()
    except DataFileNotFound:
        return None


DEFAULT_PARAMS = _default_params()
"""config/shimmy.yaml of the source tree or of the installed package (:mod:`shimmy_ros.paths`)."""


def options(args: argparse.Namespace, params: Path | None) -> suite.SuiteOptions:
    """The suite options of bringup's command line."""
    return suite.SuiteOptions(
        params_file=None if params is None else str(params), speed=args.speed, fast=args.fast,
        max_rtf=args.max_rtf, free_running=args.free_running, duration=args.duration,
        record=args.record is not None,
        record_dir=args.record or "", sim_time=args.sim_time, estimator=not args.no_estimator,
        steer_by_wire=not args.no_steer_by_wire, log_level=args.log_level, start_delay=args.start_delay,
        drain=args.drain, stop_timeout=args.stop_timeout)


def node_commands(args: argparse.Namespace, params: Path | None) -> list[tuple[str, list[str]]]:
    """(name, argv) of every process to start, in start order (followers first, simulation last)."""
    opts = options(args, params)
    return [(n.name, python_module(n.module, *n.arguments) + n.ros_args(opts.params_file, opts.log_level))
            for n in suite.plan(opts)]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="bringup",
        description="Start the shimmy_ros suite: chassis_sim, shimmy_estimator, steer_by_wire (and the MCAP "
                    "recorder with --record), each in its own process, configured from one params file.",
        epilog=(
            "examples:\n"
            "  bringup                                  # real time, config/shimmy.yaml, Ctrl-C to stop\n"
            "  bringup --fast --duration 30 --record    # 30 s of simulation in lock-step (as fast as the\n"
            "                                           # followers), recorded\n"
            "  bringup --fast --free-running            # as fast as possible, followers may lose messages\n"
            "  bringup --speed 25 --params-file my.yaml\n"
            "  bringup --no-steer-by-wire               # drive /steering/command from your own controller\n"
            "\nexit status: 0 finished or stopped by SIGINT/SIGTERM, 1 a node failed (crashed, killed, or had to\n"
            "be forced to stop), 2 bad options/params file or a node refused its configuration.\n"
            "\nNodes and topics: docs/nodes.md. Each node also runs alone: chassis_sim --help, "
            "shimmy_estimator --help,\nsteer_by_wire --help, recorder --help."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    d = suite.SuiteOptions()
    ap.add_argument("--params-file", type=Path, help="ROS params file for every node (default: "
                    "config/shimmy.yaml of the source tree or of the installed package)")
    ap.add_argument("--speed", type=float, help="chassis_sim simulation.speed [m/s]")
    ap.add_argument("--fast", action="store_true", help="chassis_sim in fast mode: lock-step with the "
                    "followers (as fast as the slowest of them, nothing lost; docs/nodes.md)")
    ap.add_argument("--free-running", action="store_true",
                    help="with --fast: do not wait for the followers (chassis_sim sync:=free; they may lose data)")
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
    ap.add_argument("--start-delay", type=float, default=d.start_delay, metavar="S",
                    help=f"seconds between starting the followers and chassis_sim (default {d.start_delay:g})")
    ap.add_argument("--drain", type=float, default=d.drain, metavar="S",
                    help=f"seconds between the end of chassis_sim and stopping the others (default {d.drain:g})")
    ap.add_argument("--stop-timeout", type=float, default=d.stop_timeout, metavar="S",
                    help=f"seconds to wait for each node after SIGINT before SIGTERM, then as long again "
                         f"before SIGKILL (default {d.stop_timeout:g})")
    ap.add_argument("--log-level", choices=suite.LOG_LEVELS, help="ROS log level of every node")
    ap.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(list(sys.argv[1:] if argv is None else argv))
    params = args.params_file if args.params_file is not None else DEFAULT_PARAMS
    if params is not None and not params.is_file():
        print(f"bringup: error: params file {params} does not exist", file=sys.stderr)
        return suite.EXIT_USAGE
    try:
        options(args, params).check()
    except ValueError as err:
        print(f"bringup: error: {err}", file=sys.stderr)
        return suite.EXIT_USAGE
    cmds = node_commands(args, params)
    if args.dry_run:
        for name, argv_ in cmds:
            print(f"{name}: {' '.join(argv_)}")
        return suite.EXIT_OK

    stop = {"signal": 0}

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    sup = Supervisor("bringup", escalation=Escalation(interrupt=args.stop_timeout, terminate=args.stop_timeout))
    env = child_env()
    failed: str | None = None
    try:
        for name, argv_ in cmds:
            if name == suite.SOURCE and len(cmds) > 1:
                deadline = time.monotonic() + args.start_delay
                while time.monotonic() < deadline and not stop["signal"]:
                    time.sleep(0.05)
                if stop["signal"]:
                    break
            sup.start(name, argv_, env=env)
        while not stop["signal"]:
            ended = sup.poll()
            if ended is not None:
                if ended.name == suite.SOURCE and ended.returncode == 0:
                    sup.say("chassis_sim finished: stopping the suite")
                else:
                    sup.say(f"{ended.name} ended unexpectedly ({describe_status(ended.returncode)}): "
                            f"stopping the suite")
                    failed = ended.name
                break
            time.sleep(0.1)
        if stop["signal"]:
            sup.say(f"{signal.Signals(stop['signal']).name} received: stopping the suite")
    finally:
        for s in old:
            signal.signal(s, signal.SIG_IGN)  # the ordered shutdown must not be interrupted
        statuses = sup.stop(suite.STOP_ORDER, drain_after={suite.SOURCE: args.drain})
        for s, h in old.items():
            signal.signal(s, h)
    rc = suite.suite_exit_status(statuses, {c.name: c.forced for c in sup.children}, failed)
    sup.say(f"exit status {rc}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
