"""experiment_runner: executes a scripted experiment on chassis_sim (thin rclpy layer).

The schedule comes from :mod:`shimmy_ros.analysis.experiment` (``config/experiment.yaml``). The
node runs with ``use_sim_time`` (default true) and follows ``/clock`` from chassis_sim. It waits for
chassis_sim's services (``/chassis_sim/set_parameters``, ``/chassis_sim/kick``,
``/chassis_sim/reset``), for ``/clock``, and for a subscriber on each ``wait_topics`` entry (the
recorder), makes one harmless call of each service (a zero kick, an empty parameter set, a reset:
the first call of a new client can take long), then, for every step: optionally ``reset``, sets ``simulation.speed`` and
``nes.enabled`` in one ``rcl_interfaces/srv/SetParameters`` call, kicks, and waits ``dwell`` seconds of
simulation time. Every action is logged with its simulation time and written, with the experiment,
to ``schedule_out`` (JSON) at the end — the analysis uses those events to skip transients. The node
exits (status 0) when the schedule is done, 1 when a service call fails or times out, 2 on a bad
experiment or parameter.

    experiment_runner --ros-args -p experiment:=demo -p schedule_out:=out/demo/schedule.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import Executor
from rclpy.parameter import Parameter
from shimmy_msgs.srv import Kick
from std_srvs.srv import Trigger

from shimmy_ros.analysis.errors import ExperimentError
from shimmy_ros.analysis.experiment import Experiment, Step, load_experiment, schedule_text, steps_summary
from shimmy_ros.core.errors import ConfigError, ShimmyError
from shimmy_ros.nodes import lockstep
from shimmy_ros.nodes.lifecycle import StopFlag, run_node
from shimmy_ros.nodes.parameters import NodeParameters, ParameterNode, node_spec

NODE_NAME = "experiment_runner"
FREE_GRANT = 1e9  # s of simulation time: a grant that never holds the simulation


class StepFailed(ShimmyError, RuntimeError):
    """A step of the experiment failed (a service or parameter call refused or timed out)."""


NODE_SPECS = (
    node_spec("experiment_file", "", "", "YAML file of experiments; empty: the package's config/experiment.yaml",
              kind="str", runtime=False),
    node_spec("experiment", "", "", "name of the experiment; empty: the file's default", kind="str", runtime=False),
    node_spec("schedule_out", "", "", "JSON file for the executed schedule; empty: none", kind="str",
              runtime=False),
    node_spec("target", "chassis_sim", "", "node name of the simulation", kind="str", runtime=False),
    node_spec("wait_topics", ("",), "", "topics that must have a subscriber (the recorder) before the first step; "
              "[''] = none", kind="str_list", runtime=False),
    node_spec("service_timeout", 10.0, "s", "wall-clock timeout of each service call", 0.01, 3600.0,
              runtime=False),
    node_spec("start_timeout", 60.0, "s", "wall-clock timeout for services, /clock and subscribers to appear",
              0.01, 3600.0, runtime=False),
)


class ExperimentRunner(ParameterNode):
    def __init__(self, overrides: Sequence[Parameter] = ()) -> None:
        ov = list(overrides)
        if not any(p.name == "use_sim_time" for p in ov):
            ov.append(Parameter("use_sim_time", value=True))
        super().__init__(NODE_NAME, parameter_overrides=ov)
        self.params = NodeParameters(self, NODE_SPECS)
        v: dict[str, Any] = self.params.declare()
        try:
            self.exp: Experiment = load_experiment(v["experiment_file"] or None, v["experiment"] or None)
        except ExperimentError as err:
            raise ConfigError(str(err)) from err
        self.schedule_out = str(v["schedule_out"])
        target = str(v["target"]).strip("/")
        self.wait_topics = [t for t in v["wait_topics"] if t]
        self.service_timeout = float(v["service_timeout"])
        self.start_timeout = float(v["start_timeout"])
        self.cli_params: Any = self.create_client(SetParameters, f"/{target}/set_parameters")
        self.cli_kick: Any = self.create_client(Kick, f"/{target}/kick")
        self.cli_reset: Any = self.create_client(Trigger, f"/{target}/reset")
        self.events: list[dict[str, Any]] = []
        self.executor_: Executor | None = None
        # lock-step follower (docs/nodes.md, "Lock-step fast mode"): the runner grants chassis_sim
        # the simulation time up to its next action, so every reset, parameter change and kick
        # lands at the simulation time logged for it, however busy the machine is
        self.ack = lockstep.FollowerAck(self)
        self.get_logger().info(schedule_text(self.exp))

    # -- helpers -------------------------------------------------------------------------------
    def sim_time(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _spin_until(self, cond: Any, timeout: float, stop: StopFlag, what: str) -> None:
        assert self.executor_ is not None
        t_end = time.monotonic() + timeout
        while not cond():
            if stop:
                raise KeyboardInterrupt
            if time.monotonic() > t_end:
                raise StepFailed(f"timed out after {timeout:g} s waiting for {what}")
            self.executor_.spin_once(timeout_sec=0.005)

    def _call(self, client: Any, request: Any, stop: StopFlag, what: str) -> Any:
        fut = client.call_async(request)
        self._spin_until(fut.done, self.service_timeout, stop, what)
        if fut.exception() is not None:
            raise StepFailed(f"{what} failed: {fut.exception()}")
        return fut.result()

    def _grant(self, until: float) -> None:
        """Lock-step: chassis_sim may integrate up to ``until`` [s of simulation time] and then waits
        for the runner's next ack (its actions happen while the simulation is held there)."""
        self.ack.handled(lockstep.to_ns(self.sim_time()), next_s=until, output=True)

    def _event(self, kind: str, step: Step | None, **extra: Any) -> dict[str, Any]:
        e: dict[str, Any] = {"t": self.sim_time(), "wall": time.time(), "kind": kind}
        if step is not None:
            e.update({"run": step.run, "step": step.index})
        e.update(extra)
        self.events.append(e)
        return e

    # -- the schedule --------------------------------------------------------------------------
    def wait_ready(self, stop: StopFlag) -> None:
        for cli, name in ((self.cli_params, "set_parameters"), (self.cli_kick, "kick"), (self.cli_reset, "reset")):
            self._spin_until(cli.service_is_ready, self.start_timeout, stop, f"service {cli.srv_name}")
            self.get_logger().info(f"service {cli.srv_name} ready ({name})")
        self._spin_until(lambda: self.sim_time() > 0.0, self.start_timeout, stop, "/clock (simulation time)")
        # The first call of a fresh client can wait for discovery of the reply path (seconds of
        # simulation time in fast mode): pay that before the first step with harmless calls.
        t_w = time.monotonic()
        self._call(self.cli_params, SetParameters.Request(), stop, "set_parameters (warm-up)")
        self._call(self.cli_kick, Kick.Request(wheel=0, d_steer_angle=0.0, d_steer_rate=0.0), stop, "kick (warm-up)")
        self._call(self.cli_reset, Trigger.Request(), stop, "reset (warm-up)")
        self._event("warmup", None, wall_s=time.monotonic() - t_w)
        for topic in self.wait_topics:
            self._spin_until(lambda t=topic: self.count_subscribers(t) > 0, self.start_timeout, stop,
                             f"a subscriber on {topic}")
        if self.wait_topics:
            self.get_logger().info(f"subscribers present on {', '.join(self.wait_topics)}")
        self._grant(self.sim_time())  # hold the simulation for the first step's actions

    def run_step(self, k: int, n: int, step: Step, stop: StopFlag) -> None:
        log = self.get_logger()
        self._event("step", step, speed=step.speed, nes=list(step.nes), dwell=step.dwell)
        if step.reset:
            r = self._call(self.cli_reset, Trigger.Request(), stop, "reset")
            if not r.success:
                raise StepFailed(f"reset refused: {r.message}")
            self._event("reset", step)
        req = SetParameters.Request()
        req.parameters = [
            ParameterMsg(name="simulation.speed",
                         value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=step.speed)),
            ParameterMsg(name="nes.enabled",
                         value=ParameterValue(type=ParameterType.PARAMETER_BOOL_ARRAY,
                                              bool_array_value=list(step.nes))),
        ]
        res = self._call(self.cli_params, req, stop, "set_parameters")
        bad = [r.reason for r in res.results if not r.successful]
        if bad:
            raise StepFailed(f"parameters refused: {'; '.join(bad)}")
        t_start = self._event("params", step, speed=step.speed, nes=list(step.nes))["t"]
        kick_txt = ""
        if step.kick is not None:
            kr = Kick.Request(wheel=step.kick.wheel, d_steer_angle=step.kick.d_steer_angle,
                              d_steer_rate=step.kick.d_steer_rate)
            r = self._call(self.cli_kick, kr, stop, "kick")
            if not r.success:
                raise StepFailed(f"kick refused: {r.message}")
            t_start = self._event("kick", step, wheel=step.kick.wheel, d_steer_angle=step.kick.d_steer_angle,
                                  d_steer_rate=step.kick.d_steer_rate)["t"]
            kick_txt = f", kick {step.kick.d_steer_angle:g} rad"
        log.info(f"step {k + 1}/{n}: run {step.run}, u = {step.speed:g} m/s, NES "
                 f"{''.join('1' if x else '0' for x in step.nes)}{kick_txt}{' after reset' if step.reset else ''} "
                 f"at t = {t_start:.3f} s; dwell {step.dwell:g} s")
        self._grant(t_start + step.dwell)  # the next step's actions happen at exactly this time
        # dwell in simulation time; the wall-clock guard allows for a stalled simulation
        self._spin_until(lambda: self.sim_time() >= t_start + step.dwell, max(60.0, 10 * step.dwell), stop,
                         f"{step.dwell:g} s of simulation time (is /clock running?)")

    def execute(self, executor: Executor, stop: StopFlag) -> int:
        self.executor_ = executor
        log = self.get_logger()
        steps = self.exp.steps()
        wall0 = time.monotonic()
        rc = 0
        try:
            self.wait_ready(stop)
            t0 = self.sim_time()
            for k, s in enumerate(steps):
                self.run_step(k, len(steps), s, stop)
            self._event("done", None)
            self._grant(FREE_GRANT)  # the schedule is done: do not hold the simulation any more
            sim = self.sim_time() - t0
            wall = time.monotonic() - wall0
            log.info(f"experiment {self.exp.name!r} done: {len(steps)} steps, {sim:.1f} s of simulation time "
                     f"in {wall:.1f} s wall")
        except StepFailed as err:
            log.error(f"experiment {self.exp.name!r} aborted: {err}")
            rc = 1
        except KeyboardInterrupt:
            log.warning("experiment interrupted")
            rc = 1
        finally:
            self.write_schedule(rc == 0)
        return rc

    def write_schedule(self, complete: bool) -> None:
        if not self.schedule_out:
            return
        p = Path(self.schedule_out)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"experiment": self.exp.to_dict(), "steps": steps_summary(self.exp),
                                 "events": self.events, "complete": complete}, indent=1) + "\n")
        self.get_logger().info(f"schedule written to {p}")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=NODE_NAME, description="Execute a scripted experiment (config/experiment.yaml) on chassis_sim: "
        "speed steps, NES on/off, kicks; follows /clock (use_sim_time).",
        epilog="ROS parameters: experiment_file, experiment, schedule_out, target, wait_topics, service_timeout, "
               "start_timeout, use_sim_time (default true).\n  experiment_runner --experiment demo --ros-args "
               "-p schedule_out:=out/demo/schedule.json", formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--experiment", help="parameter experiment")
    ap.add_argument("--experiment-file", help="parameter experiment_file")
    ap.add_argument("--schedule-out", help="parameter schedule_out")
    return ap


def _overrides(a: argparse.Namespace) -> list[Parameter]:
    pairs = {"experiment": a.experiment, "experiment_file": a.experiment_file, "schedule_out": a.schedule_out}
    return [Parameter(k, value=v) for k, v in pairs.items() if v is not None]


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(NODE_NAME, argv, build_parser(), lambda a: ExperimentRunner(_overrides(a)),
                    lambda node, ex, stop: node.execute(ex, stop))


if __name__ == "__main__":
    sys.exit(main())
