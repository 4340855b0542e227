"""``shimmy run-experiment``: a scripted experiment end to end on the real ROS 2 nodes.

1. ``chassis_sim`` in fast mode (``config/shimmy.yaml`` + the experiment's ``sim`` and
   ``parameters``), publishing ``/clock``;
2. ``recorder`` (use_sim_time) into ``bags/<experiment>_YYYY_MM_DD-HH_MM_SS/``, recording
   ``/chassis/wheel_states``, ``/chassis/nes_states``, ``/chassis/body_state`` and ``/clock``;
3. ``experiment_runner`` (use_sim_time): waits for the services, ``/clock`` and the recorder's
   subscriptions, executes the schedule and writes ``out/<experiment>/schedule.json``;
4. stop, under the process supervisor (:mod:`shimmy_ros.supervisor`: SIGINT → SIGTERM → SIGKILL):
   the runner (done), the recorder (it finishes the bag), then chassis_sim; every process's
   output is in ``out/<experiment>/logs/``;
5. analysis, ROS-free (:func:`shimmy_ros.analysis.pipeline.analyse_run`): the bag against the
   model twin, results in ``out/<experiment>/``.

The processes run in their own ROS domain (``ROS_DOMAIN_ID``: the environment's if set, else one
derived from the process id) so that parallel runs on one machine do not see each other.
``--offline`` skips ROS and analyses the model twin alone (no bag).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from shimmy_ros.analysis.errors import PipelineError
from shimmy_ros.analysis.experiment import Experiment, experiment_names, load_experiment, schedule_text
from shimmy_ros.analysis.pipeline import RECORD_TOPICS, PipelineResult, analyse_run
from shimmy_ros.cli_common import EXIT_FAILURE, Command
from shimmy_ros.cli_common import progress as progress_bar
from shimmy_ros.core.params import WHEELS, load_config
from shimmy_ros.paths import default_experiment_file, default_params_file
from shimmy_ros.suite import ros_value
from shimmy_ros.supervisor import Child, Escalation, Supervisor, child_env, python_module

ESCALATION = Escalation(interrupt=20.0, terminate=20.0, kill=10.0)
"""The recorder may need a while to write the end of a long bag."""


def ros_available() -> tuple[bool, str]:
    """Whether rclpy and the shimmy_msgs interfaces import (in a fresh interpreter)."""
    r = subprocess.run([sys.executable, "-c", "import rclpy, shimmy_msgs.msg, shimmy_msgs.srv"],
                       capture_output=True, text=True, timeout=120)
    return r.returncode == 0, (r.stderr.strip().splitlines() or [""])[-1]


def run_experiment(experiment: str | None = None, experiment_file: str | Path | None = None,
                   params_file: str | Path | None = None, out_root: str | Path = "out",
                   bag_root: str | Path = "bags", offline: bool = False, timeout: float | None = None,
                   domain_id: int | None = None, plots: bool = True, progress: bool = True) -> PipelineResult:
    """Run experiment ``experiment`` of ``experiment_file`` (default ``config/experiment.yaml``)
    end to end (module docstring) and return the analysis; raises PipelineError when a process
    fails. ``offline``: no ROS, the model twin only."""
    exp = load_experiment(experiment_file, experiment)
    params = Path(params_file) if params_file is not None else default_params_file()
    cfg = load_config(params)
    out = Path(out_root) / exp.name
    out.mkdir(parents=True, exist_ok=True)
    timing: dict[str, float] = {}
    bag: Path | None = None
    events: list[dict[str, Any]] | None = None
    if not offline:
        exp_file = Path(experiment_file) if experiment_file else default_experiment_file()
        bag, events, timing_ros = _run_ros(exp, exp_file, params, out, Path(bag_root), timeout, domain_id,
                                           progress)
        timing.update(timing_ros)
    return analyse_run(exp, cfg, out, bag, events, plots, timing)


def _run_ros(exp: Experiment, experiment_file: Path, params: Path, out: Path, bag_root: Path,
             timeout: float | None, domain_id: int | None,
             show_progress: bool) -> tuple[Path, list[dict[str, Any]], dict[str, float]]:
    ok, why = ros_available()
    if not ok:
        raise PipelineError(f"ROS 2 is not available in this environment ({why}); run `source scripts/env.sh` "
                            "first (after scripts/setup.sh), or use --offline for the model only")
    extra = {}
    if domain_id is not None:
        extra["ROS_DOMAIN_ID"] = str(domain_id)
    elif "ROS_DOMAIN_ID" not in os.environ:
        extra["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
    env = child_env(extra)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    bag_root.mkdir(parents=True, exist_ok=True)
    schedule = out / "schedule.json"
    if schedule.exists():
        schedule.unlink()
    sim_cmd = python_module("shimmy_ros.nodes.chassis_sim", "--fast", "--ros-args", "--params-file", str(params),
                            "-p", f"publish_rate:={exp.publish_rate!r}", "-p", f"clock_rate:={exp.publish_rate!r}",
                            "-p", f"max_real_time_factor:={exp.max_real_time_factor!r}")
    for k, v in exp.parameters.items():
        sim_cmd += ["-p", f"{k}:={ros_value(v)}"]
    before = {p.name for p in bag_root.iterdir()}
    rec_cmd = python_module("shimmy_ros.nodes.recorder", "-o", str(bag_root), "--prefix", exp.name, "--topics",
                            *RECORD_TOPICS, "--ros-args", "-p", "use_sim_time:=true")
    run_cmd = python_module("shimmy_ros.nodes.experiment_runner", "--ros-args", "-p", "use_sim_time:=true",
                            "-p", f"experiment:={exp.name}", "-p", f"schedule_out:={schedule}",
                            "-p", f"experiment_file:={experiment_file}",
                            "-p", f"wait_topics:=[{','.join(RECORD_TOPICS[:3])}]")
    bar = progress_bar(len(exp.steps()), f"experiment {exp.name}") if show_progress else None

    def on_runner_line(line: str) -> None:
        if bar is not None and "] step " in line and "/" in line:
            bar.update(1)

    rtf = exp.max_real_time_factor or 50.0
    limit = timeout if timeout is not None else 120.0 + 4.0 * exp.sim_duration / rtf
    timing: dict[str, float] = {}
    t0 = time.monotonic()
    sup = Supervisor("run-experiment", escalation=ESCALATION, quiet=True)

    def start(name: str, cmd: list[str], on_line: Any = None) -> Child:
        return sup.start(name, cmd, env=env, echo=False, log_path=logs / f"{name}.log", on_line=on_line)

    def failure(c: Child, what: str) -> PipelineError:
        return PipelineError(f"{what}; its log ({c.log_path}) ends:\n{c.tail()}")

    try:
        sim = start("chassis_sim", sim_cmd)
        rec = start("recorder", rec_cmd)
        runner = start("experiment_runner", run_cmd, on_runner_line)
        deadline = time.monotonic() + limit
        while runner.poll() is None:
            for c in (sim, rec):
                if c.poll() is not None:
                    raise failure(c, f"{c.name} exited early ({c.status_text()})")
            if time.monotonic() > deadline:
                raise failure(runner, f"the experiment did not finish within {limit:.0f} s wall")
            time.sleep(0.2)
        timing["experiment_wall"] = time.monotonic() - t0
        if runner.returncode != 0:
            raise failure(runner, f"experiment_runner failed ({runner.status_text()})")
    finally:
        if bar is not None:
            bar.close()
        t_stop = time.monotonic()
        # runner (done), then recorder (finishes the bag), then the simulation
        status = sup.stop(("experiment_runner", "recorder", "chassis_sim"))
        timing["shutdown_wall"] = time.monotonic() - t_stop
    if status.get("recorder", 1) != 0:
        raise PipelineError(f"the recorder exited with status {status.get('recorder')} (log: {logs / 'recorder.log'})")
    new = sorted((p for p in bag_root.iterdir() if p.name not in before and p.name.startswith(exp.name)
                  and p.is_dir()), key=lambda p: p.stat().st_mtime)
    if not new:
        raise PipelineError(f"no new bag directory {exp.name}_* in {bag_root}")
    sched = json.loads(schedule.read_text())
    return new[-1], list(sched["events"]), timing


# -- the command ---------------------------------------------------------------------------------
def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("experiment", nargs="?", help="experiment name (default: the file's 'default')")
    p.add_argument("--experiment-file", help="experiments YAML (default config/experiment.yaml)")
    p.add_argument("--config", help="chassis_sim params file (default config/shimmy.yaml)")
    p.add_argument("--out", default="out", help="results root (default out/)")
    p.add_argument("--bags", default="bags", help="recordings root (default bags/)")
    p.add_argument("--offline", action="store_true", help="no ROS: run the schedule on the model only")
    p.add_argument("--timeout", type=float, help="wall-clock limit of the experiment [s]")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the processes (default: environment or pid)")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--list", action="store_true", help="list the experiments of the file and exit")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def _main(args: argparse.Namespace) -> int:
    """exit 0 ok, 1 pipeline failure, 2 bad input (a ShimmyError, turned into one line by the CLI)."""
    if args.list:
        for n in experiment_names(args.experiment_file):
            print(schedule_text(load_experiment(args.experiment_file, n)))
        return 0
    exp = load_experiment(args.experiment_file, args.experiment)
    print(schedule_text(exp), flush=True)
    try:
        res = run_experiment(args.experiment, args.experiment_file, args.config, args.out, args.bags,
                             args.offline, args.timeout, args.domain_id, not args.no_plots, not args.no_progress)
    except PipelineError as err:
        print(f"shimmy run-experiment: error: {err}", file=sys.stderr)
        return EXIT_FAILURE
    s = res.summary()
    if args.json:
        print(json.dumps(s, indent=1))
        return 0
    print(f"recording: {s['bag'] or '(offline: model twin only)'}")
    print(f"results:   {s['out_dir']}/ ({len(s['files'])} files)")
    seg = res.analysis.segments
    for i in range(len(seg)):
        amps = " ".join(f"{w} {seg[f'amp_{w}'][i]:.4f}" for w in WHEELS)
        bad = [w for w in WHEELS if not seg[f"conv_{w}"][i]]
        print(f"  {seg['run'][i]:>16} u = {seg['speed'][i]:5.1f} m/s {seg['direction'][i]:>4}: A_θ [rad] {amps}"
              f"{'  (not converged: ' + ' '.join(bad) + ')' if bad else ''}")
    if s["max_rel_diff_recording_vs_model"] is not None:
        print(f"recording vs model twin ({s['n_compared']} converged segment-wheel pairs): median |Δ| "
              f"{100 * s['median_rel_diff_recording_vs_model']:.2f} %, "
              f"max {100 * s['max_rel_diff_recording_vs_model']:.2f} %"
              + (f"; {s['n_other_attractor']} pairs on another coexisting attractor (|Δ| > 50 %)"
                 if s["n_other_attractor"] else ""))
    if s["lost_samples"]:
        print(f"warning: {s['lost_samples']} wheel-state samples were lost in transport (the recorder fell "
              "behind); windows with gaps are analysed block by block (column 'coverage')")
    print("timing [s]: " + ", ".join(f"{k} {v:.1f}" for k, v in s["timing_s"].items()))
    return 0


RUN_EXPERIMENT = Command(
    "run-experiment", "run a scripted experiment on the ROS nodes, record it, analyse it", _arguments, _main,
    description="Run a scripted experiment (config/experiment.yaml) on the ROS 2 nodes — chassis_sim in fast "
                "mode, recorder, experiment_runner — then analyse the recording. The bag goes to "
                "bags/<experiment>_<date>/, the results (CSV, JSON, PNG) to out/<experiment>/.")
