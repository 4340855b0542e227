"""Bring up the shimmy_ros suite on a full ROS 2 install (Jazzy/Kilted), as ``bringup`` does.

    ros2 launch shimmy_ros shimmy.launch.py
    ros2 launch shimmy_ros shimmy.launch.py fast:=true duration:=30 record:=true
    ros2 launch shimmy_ros shimmy.launch.py sim_time:=true params_file:=/path/to/my.yaml

The suite — nodes, start order, stop order, arguments — is :mod:`shimmy_ros.suite`, the same
description ``bringup`` uses; the launch arguments are bringup's options (``speed``, ``fast``,
``max_rtf``, ``duration``, ``record``, ``record_dir``, ``sim_time``, ``estimator``,
``steer_by_wire``, ``log_level``, ``start_delay``, ``drain``, ``stop_timeout``, ``params_file``;
``ros2 launch shimmy_ros shimmy.launch.py --show-args``).

- Start: the followers (recorder with ``record:=true``, shimmy_estimator, steer_by_wire) first,
  chassis_sim ``start_delay`` seconds later with ``wait_for_subscribers`` = the number of
  followers, so they (and the bag) see the run from t = 0.
- Stop: when chassis_sim ends (``duration``) or any node ends by itself, the others are stopped
  one after the other in the suite's stop order — chassis_sim, (``drain`` s), steer_by_wire,
  shimmy_estimator, the recorder last — each with SIGINT once the previous one has exited; then
  launch shuts down. A node that does not react to SIGINT is escalated by launch's own shutdown
  (``sigterm_timeout`` = ``sigkill_timeout`` = ``stop_timeout``).
- Ctrl-C: the terminal delivers SIGINT to every node at the same moment (launch's policy; bringup
  instead keeps its children in their own process groups and stops them in order). Each node
  still finishes cleanly, the recorder writes everything it has received.
- Exit status: launch's own (bringup's table in the README does not apply).

launch/launch_ros are not available from pip: on a pip-only machine use ``bringup``.
"""

# ruff: noqa: I001  (ruff takes the repository's launch/ folder for the first-party package `launch`)
import signal
from typing import Any

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    TimerAction,
)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown, matches_action
from launch.events.process import SignalProcess
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from shimmy_ros import suite
from shimmy_ros.paths import default_params_file


class OrderedStop:
    """On the first exit of a node: stop the others one by one in suite.STOP_ORDER (each after
    the previous one has exited), then shut launch down."""

    def __init__(self, nodes: dict[str, Any], drain: float) -> None:
        self.nodes = nodes  # name -> Node action
        self.drain = drain
        self.exited: set[str] = set()
        self.stopping = False

    def name_of(self, action: Any) -> str:
        return next(n for n, a in self.nodes.items() if a is action)

    def on_exit(self, event: Any, context: Any = None) -> list[Any]:
        name = self.name_of(event.action)
        self.exited.add(name)
        out: list[Any] = []
        if not self.stopping:
            self.stopping = True
            if name == suite.SOURCE and event.returncode == 0:
                out.append(LogInfo(msg="chassis_sim finished: stopping the suite"))
            else:
                out.append(LogInfo(msg=f"{name} ended unexpectedly (status {event.returncode}): stopping the suite"))
        running = [n for n in suite.STOP_ORDER if n in self.nodes and n not in self.exited]
        if not running:
            return [*out, EmitEvent(event=Shutdown(reason="the shimmy_ros suite has stopped"))]
        stop_next = EmitEvent(event=SignalProcess(signal_number=signal.SIGINT,
                                                  process_matcher=matches_action(self.nodes[running[0]])))
        if name == suite.SOURCE and self.drain > 0:
            return [*out, TimerAction(period=self.drain, actions=[stop_next])]
        return [*out, stop_next]


def launch_setup(context: Any) -> list[Any]:
    values = {name: LaunchConfiguration(name).perform(context) for name, _, _ in suite.LAUNCH_ARGUMENTS}
    opts = suite.options_from_strings(values)
    params_file = opts.params_file or str(default_params_file())
    nodes: dict[str, Any] = {}
    for nl in suite.plan(opts):
        nodes[nl.name] = Node(
            package=suite.PACKAGE,
            executable=nl.name,
            arguments=nl.arguments,
            parameters=[params_file, nl.parameters] if nl.parameters else [params_file],
            ros_arguments=["--log-level", opts.log_level] if opts.log_level else [],
            output="screen",
            emulate_tty=True,
            sigterm_timeout=str(opts.stop_timeout),
            sigkill_timeout=str(opts.stop_timeout),
        )
    stopper = OrderedStop(nodes, opts.drain)
    actions: list[Any] = [RegisterEventHandler(OnProcessExit(target_action=a, on_exit=stopper.on_exit))
                          for a in nodes.values()]
    actions += [a for n, a in nodes.items() if n != suite.SOURCE]  # the followers, in start order
    source = nodes[suite.SOURCE]
    actions.append(TimerAction(period=opts.start_delay, actions=[source]) if len(nodes) > 1 else source)
    return actions


def generate_launch_description() -> LaunchDescription:
    arguments = [DeclareLaunchArgument(name, default_value=default, description=description)
                 for name, default, description in suite.LAUNCH_ARGUMENTS]
    return LaunchDescription([*arguments, OpaqueFunction(function=launch_setup)])
