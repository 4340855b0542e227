"""The node suite as data: which nodes, in which order, with which arguments.

One description used by both ways of starting the suite — ``bringup`` (:mod:`shimmy_ros.bringup`,
processes under :mod:`shimmy_ros.supervisor`) and ``ros2 launch shimmy_ros shimmy.launch.py``
(``launch/shimmy.launch.py``) — so the two cannot drift apart. ROS-free (no rclpy, no launch).

- :data:`NODES`: every node of the suite in **start order**: the followers (recorder, estimator,
  steer-by-wire) first, the simulation (the data source and clock) last, ``start_delay`` seconds
  later; chassis_sim also waits (``wait_for_subscribers`` = number of followers) until they are
  matched, so they and the bag see the run from t = 0.
- :data:`STOP_ORDER`: chassis_sim first (the source), ``drain`` seconds for the messages in
  flight, then steer_by_wire, shimmy_estimator, and the recorder last, so it writes everything.
- :class:`SuiteOptions`: the options (the same for both: ``bringup --speed 25`` is
  ``ros2 launch shimmy_ros shimmy.launch.py speed:=25``), :func:`plan` turns them into one
  :class:`NodeLaunch` per node to start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

PACKAGE = "shimmy_ros"


@dataclass(frozen=True)
class SuiteNode:
    """A node of the suite: its name (= executable = section of the params file), module, role."""

    name: str
    module: str
    role: str  # "source": chassis_sim (simulation time, /clock); "follower": the others
    optional: str  # SuiteOptions field that switches it on/off


NODES: tuple[SuiteNode, ...] = (
    SuiteNode("recorder", "shimmy_ros.nodes.recorder", "follower", "record"),
    SuiteNode("shimmy_estimator", "shimmy_ros.nodes.shimmy_estimator", "follower", "estimator"),
    SuiteNode("steer_by_wire", "shimmy_ros.nodes.steer_by_wire", "follower", "steer_by_wire"),
    SuiteNode("chassis_sim", "shimmy_ros.nodes.chassis_sim", "source", ""),
)
"""Start order."""

START_ORDER: tuple[str, ...] = tuple(n.name for n in NODES)
STOP_ORDER: tuple[str, ...] = ("chassis_sim", "steer_by_wire", "shimmy_estimator", "recorder")
SOURCE = "chassis_sim"
LOG_LEVELS = ("debug", "info", "warn", "error", "fatal")


@dataclass
class SuiteOptions:
    """Options of the suite (bringup's command line, the launch file's arguments)."""

    params_file: str | None = None  # None: the installed/source config/shimmy.yaml
    speed: float | None = None  # simulation.speed [m/s]
    fast: bool = False  # chassis_sim mode fast
    max_rtf: float | None = None  # fast mode: max_real_time_factor
    free_running: bool = False  # fast mode without lock-step (chassis_sim sync: free)
    duration: float | None = None  # stop after this many seconds of simulation time
    record: bool = False  # start the recorder
    record_dir: str = ""  # recorder -o (empty: its output_dir)
    sim_time: bool = False  # followers with use_sim_time:=true
    estimator: bool = True
    steer_by_wire: bool = True
    log_level: str | None = None
    start_delay: float = 1.5  # s between the followers and chassis_sim
    drain: float = 1.0  # s between the end of chassis_sim and stopping the followers
    stop_timeout: float = 10.0  # s after SIGINT before escalating (supervisor.Escalation.interrupt)

    def check(self) -> None:
        """ValueError naming the option, the value and the allowed range. Only the supervisor's own
        options: speed, max_rtf and duration are the nodes' parameters, checked by the node against
        its schema (a refusal makes it exit 2, and bringup with it)."""
        for key in ("start_delay", "drain", "stop_timeout"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{key} = {v!r} is out of range: allowed [0, inf)")
        if self.log_level is not None and self.log_level not in LOG_LEVELS:
            raise ValueError(f"log_level = {self.log_level!r}: allowed one of {', '.join(LOG_LEVELS)}")

    def enabled(self, node: SuiteNode) -> bool:
        return True if not node.optional else bool(getattr(self, node.optional))


@dataclass
class NodeLaunch:
    """One node to start: executable, its own command-line options, ROS parameters (``-p``)."""

    name: str
    module: str
    arguments: list[str] = field(default_factory=list)  # before --ros-args
    parameters: dict[str, Any] = field(default_factory=dict)  # after the params file

    def ros_args(self, params_file: str | None, log_level: str | None) -> list[str]:
        """``--ros-args --params-file P -p k:=v ... --log-level L`` for a process command line."""
        out = ["--ros-args"]
        if params_file is not None:
            out += ["--params-file", str(params_file)]
        for k, v in self.parameters.items():
            out += ["-p", f"{k}:={ros_value(v)}"]
        if log_level:
            out += ["--log-level", log_level]
        return out


def ros_value(v: Any) -> str:
    """A Python value as a ``-p name:=value`` literal (YAML: true/false, [a,b], repr of floats)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(ros_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def plan(opts: SuiteOptions) -> list[NodeLaunch]:
    """The nodes to start, in start order (followers first, chassis_sim last)."""
    out: list[NodeLaunch] = []
    followers = [n for n in NODES if n.role == "follower" and opts.enabled(n)]
    for n in followers:
        nl = NodeLaunch(n.name, n.module)
        if n.name == "recorder" and opts.record_dir:
            nl.arguments += ["-o", opts.record_dir]
        if opts.sim_time:
            nl.parameters["use_sim_time"] = True
        out.append(nl)
    sim = NodeLaunch(SOURCE, next(n.module for n in NODES if n.name == SOURCE))
    if opts.speed is not None:
        sim.arguments += ["--speed", repr(float(opts.speed))]
    if opts.fast:
        sim.arguments += ["--fast"]
    if opts.duration is not None:
        sim.arguments += ["--duration", repr(float(opts.duration))]
    if opts.max_rtf is not None:
        sim.parameters["max_real_time_factor"] = float(opts.max_rtf)
    if opts.fast and opts.free_running:  # default: lock-step with the followers (docs/nodes.md)
        sim.parameters["sync"] = "free"
    # start integrating only once the followers subscribe to the state topics (and are matched)
    if followers:
        sim.parameters["wait_for_subscribers"] = len(followers)
    out.append(sim)
    return out


def options_from_strings(values: Mapping[str, str]) -> SuiteOptions:
    """SuiteOptions from launch-argument strings (``speed:=25``, ``record:=true``; empty = unset)."""
    o = SuiteOptions()
    types = {f: type(getattr(o, f)) for f in vars(o)}
    for key, text in values.items():
        if key not in types:
            raise ValueError(f"unknown suite option {key!r}: allowed {', '.join(sorted(types))}")
        text = str(text).strip()
        if key in ("speed", "max_rtf", "duration", "start_delay", "drain", "stop_timeout"):
            if text == "":
                continue
            try:
                setattr(o, key, float(text))
            except ValueError:
                raise ValueError(f"{key} = {text!r} is not a number") from None
        elif types[key] is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"{key} = {text!r}: allowed true or false")
            setattr(o, key, text.lower() in ("true", "1"))
        else:
            setattr(o, key, (text or None) if key in ("params_file", "log_level") else text)
    o.check()
    return o


LAUNCH_ARGUMENTS: tuple[tuple[str, str, str], ...] = (
    ("params_file", "", "ROS params file for every node (empty: the installed config/shimmy.yaml)"),
    ("speed", "", "chassis_sim simulation.speed [m/s] (empty: the params file's)"),
    ("fast", "false", "chassis_sim in fast mode (as fast as possible)"),
    ("max_rtf", "", "fast mode: cap on the real-time factor (max_real_time_factor)"),
    ("free_running", "false", "fast mode without lock-step: chassis_sim does not wait for its followers"),
    ("duration", "", "stop everything after this many seconds of simulation time"),
    ("record", "false", "also start the MCAP recorder"),
    ("record_dir", "", "recorder output folder (empty: its output_dir)"),
    ("sim_time", "false", "followers with use_sim_time:=true (they follow /clock of chassis_sim)"),
    ("estimator", "true", "start shimmy_estimator"),
    ("steer_by_wire", "true", "start steer_by_wire"),
    ("log_level", "", "ROS log level of every node (debug, info, warn, error, fatal)"),
    ("start_delay", "1.5", "seconds between starting the followers and chassis_sim"),
    ("drain", "1.0", "seconds between the end of chassis_sim and stopping the others"),
    ("stop_timeout", "10.0", "seconds after SIGINT before SIGTERM, then SIGKILL"),
)
"""(name, default, description) of the launch file's arguments = bringup's options."""

# Exit statuses of bringup (documented in the README's exit-code table).
EXIT_OK = 0  # chassis_sim finished (--duration) or the suite was stopped by SIGINT/SIGTERM, all nodes 0
EXIT_FAILURE = 1  # a node failed at runtime: non-zero status, killed by a signal, or had to be forced
EXIT_USAGE = 2  # bad bringup option / params file, or a node refused its configuration (exit 2)


def suite_exit_status(statuses: Mapping[str, int | None], forced: Mapping[str, bool],
                      first_failure: str | None = None) -> int:
    """bringup's exit status from the nodes' exit statuses (0, 1 or 2; see EXIT_*)."""
    if first_failure is not None and statuses.get(first_failure) == EXIT_USAGE:
        return EXIT_USAGE
    if any(rc != 0 for rc in statuses.values()) or any(forced.values()):
        return EXIT_FAILURE
    return EXIT_OK
