"""``shimmy run-experiment``: a scripted experiment end to end on the real ROS 2 nodes.

1. ``chassis_sim`` in fast mode (``config/shimmy.yaml`` + the experiment's ``sim`` and
   ``parameters``), publishing ``/clock``;
2. ``recorder`` (use_sim_time) into ``bags/<experiment>_YYYY_MM_DD-HH_MM_SS/``, recording
   ``/chassis/wheel_states``, ``/chassis/nes_states``, ``/chassis/body_state`` and ``/clock``;
3. ``experiment_runner`` (use_sim_time): waits for the services, ``/clock`` and the recorder's
   subscriptions, executes the schedule and writes ``out/<experiment>/schedule.json``;
4. stop: SIGINT to the recorder (it finishes the bag) and to chassis_sim, SIGKILL only after a
   timeout; every process's output is in ``out/<experiment>/logs/``;
5. analysis (:mod:`shimmy_ros.analysis.recording`) of the bag with the runner's events, the same
   events replayed on the model directly (:func:`shimmy_ros.analysis.experiment.simulate_offline`,
   the *model twin*: same integrator, same actions at the logged simulation times) and their
   comparison, written to ``out/<experiment>/``: ``segments.csv``,
   ``epsilon.csv``, ``analysis.json``, ``model_twin_segments.csv``, ``comparison.csv``,
   ``summary.json``, ``recording.png``, ``amplitudes.png``.

The processes run in their own ROS domain (``ROS_DOMAIN_ID``: the environment's if set, else one
derived from the process id) so that parallel runs on one machine do not see each other.
``--offline`` skips ROS and analyses the model twin alone (no bag).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from shimmy_ros.analysis.errors import AnalysisError, PipelineError
from shimmy_ros.analysis.experiment import DEFAULT_FILE, Experiment, load_experiment, schedule_text, simulate_offline
from shimmy_ros.analysis.recording import (
    TOPIC_BODY,
    TOPIC_NES,
    TOPIC_WHEELS,
    RecordingAnalysis,
    SegmentRule,
    analyse_arrays,
    analyse_recording,
)
from shimmy_ros.analysis.tables import Table, write_json
from shimmy_ros.core.errors import ShimmyError
from shimmy_ros.core.params import WHEELS, load_config

REPO = Path(__file__).resolve().parents[2]
DEFAULT_PARAMS = REPO / "config" / "shimmy.yaml"
RECORD_TOPICS = (TOPIC_WHEELS, TOPIC_NES, TOPIC_BODY, "/clock")


@dataclass
class PipelineResult:
    experiment: str
    out_dir: Path
    bag: Path | None
    analysis: RecordingAnalysis
    twin: RecordingAnalysis
    comparison: Table
    files: list[Path] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        c = self.comparison
        rel = np.abs(c["rel_diff"]) if len(c) else np.zeros(0)
        ok = c["both_converged"] if len(c) else np.zeros(0, bool)
        same = ok & (rel <= 0.5)  # |Δ| > 50 %: the two landed on different coexisting attractors
        return {"experiment": self.experiment, "out_dir": str(self.out_dir),
                "bag": None if self.bag is None else str(self.bag),
                "segments": len(self.analysis.segments), "timing_s": self.timing,
                "max_rel_diff_recording_vs_model": float(np.max(rel[same])) if np.any(same) else None,
                "median_rel_diff_recording_vs_model": float(np.median(rel[same])) if np.any(same) else None,
                "n_compared": int(np.count_nonzero(ok)),
                "lost_samples": self.analysis.settings.get("lost_samples", 0),
                "n_other_attractor": int(np.count_nonzero(ok & (rel > 0.5))),
                "hysteresis": self.analysis.hysteresis(), "files": [str(f) for f in self.files]}


def ros_available() -> tuple[bool, str]:
    """Whether rclpy and the shimmy_msgs interfaces import (in a fresh interpreter)."""
    r = subprocess.run([sys.executable, "-c", "import rclpy, shimmy_msgs.msg, shimmy_msgs.srv"],
                       capture_output=True, text=True, timeout=120)
    return r.returncode == 0, (r.stderr.strip().splitlines() or [""])[-1]


def _ros_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_ros_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


class _Proc:
    """A child process with its output copied to a log file (and scanned by ``on_line``)."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log_dir: Path,
                 on_line: Any = None) -> None:
        self.name = name
        self.cmd = cmd
        self.log_path = log_dir / f"{name}.log"
        self.log: IO[str] = self.log_path.open("w")
        self.log.write("$ " + " ".join(cmd) + "\n")
        self.log.flush()
        self.p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  bufsize=1, cwd=str(REPO), start_new_session=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._pump, args=(on_line,), daemon=True)
        self._t.start()

    def _pump(self, on_line: Any) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.log.write(line)
            self.log.flush()
            self.lines.append(line)
            if on_line is not None:
                on_line(line)

    def stop(self, timeout: float = 20.0) -> int:
        """SIGINT, then SIGTERM and SIGKILL after ``timeout`` each; returns the exit status."""
        if self.p.poll() is None:
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
                try:
                    self.p.send_signal(sig)
                except ProcessLookupError:
                    break
                try:
                    self.p.wait(timeout=timeout if sig != signal.SIGKILL else 10.0)
                    break
                except subprocess.TimeoutExpired:
                    self.log.write(f"[pipeline] {self.name} did not stop on {sig.name}\n")
        self._t.join(timeout=5.0)
        rc = self.p.wait()
        self.log.write(f"[pipeline] {self.name} exited with status {rc}\n")
        self.log.close()
        return rc

    def tail(self, n: int = 15) -> str:
        return "".join(self.lines[-n:])


def _compare(bag: RecordingAnalysis, twin: RecordingAnalysis) -> Table:
    """Per segment (matched by run, speed, direction) and wheel: recording vs model-twin amplitude."""
    rows = []
    s, m = bag.segments, twin.segments
    for i in range(len(s)):
        cand = [j for j in range(len(m)) if m["run"][j] == s["run"][i] and m["direction"][j] == s["direction"][i]
                and abs(m["speed"][j] - s["speed"][i]) <= 0.25 and m["nes"][j] == s["nes"][i]]
        if not cand:
            continue
        # the k-th such segment of the recording matches the k-th of the twin
        same = [k for k in range(i) if s["run"][k] == s["run"][i] and s["direction"][k] == s["direction"][i]
                and abs(s["speed"][k] - s["speed"][i]) <= 0.25]
        j = cand[min(len(same), len(cand) - 1)]
        for w in WHEELS:
            a, b = float(s[f"amp_{w}"][i]), float(m[f"amp_{w}"][j])
            rows.append({"run": str(s["run"][i]), "speed": float(s["speed"][i]), "direction": str(s["direction"][i]),
                         "nes": str(s["nes"][i]), "wheel": w, "amplitude_recording": a, "amplitude_model": b,
                         "rel_diff": (a - b) / b if b > 0 else float("nan"),
                         "freq_recording": float(s[f"freq_{w}"][i]), "freq_model": float(m[f"freq_{w}"][j]),
                         "both_converged": bool(s[f"conv_{w}"][i] and m[f"conv_{w}"][j])})
    return Table.from_rows(rows, {"speed": "m/s", "amplitude_recording": "rad", "amplitude_model": "rad",
                                  "freq_recording": "Hz", "freq_model": "Hz"})


def _write_outputs(out: Path, exp: Experiment, data: Any, res: RecordingAnalysis, twin: RecordingAnalysis,
                   cmp: Table, plots: bool) -> list[Path]:
    files = [res.to_csv(out / "segments.csv"), res.epsilon.to_csv(out / "epsilon.csv"),
             res.to_json(out / "analysis.json"), twin.to_csv(out / "model_twin_segments.csv"),
             cmp.to_csv(out / "comparison.csv")]
    if plots:
        from shimmy_ros.analysis.plots import plot_recording, plot_recording_amplitudes

        files.append(plot_recording(data, res.segments, out / "recording.png"))
        files.append(plot_recording_amplitudes(res.segments, out / "amplitudes.png"))
    return files


def run_experiment(experiment: str | None = None, experiment_file: str | Path | None = None,
                   params_file: str | Path | None = None, out_root: str | Path = "out",
                   bag_root: str | Path = "bags", offline: bool = False, timeout: float | None = None,
                   domain_id: int | None = None, plots: bool = True, progress: bool = True) -> PipelineResult:
    """Run experiment ``experiment`` of ``experiment_file`` (default ``config/experiment.yaml``)
    end to end (module docstring) and return the analysis; raises PipelineError when a process
    fails. ``offline``: no ROS, the model twin only."""
    exp = load_experiment(experiment_file, experiment)
    params = Path(params_file) if params_file is not None else DEFAULT_PARAMS
    cfg = load_config(params)
    out = Path(out_root) / exp.name
    out.mkdir(parents=True, exist_ok=True)
    rule = SegmentRule(t_transient=exp.transient)
    timing: dict[str, float] = {}
    bag: Path | None = None
    events: list[dict[str, Any]] | None = None
    if not offline:
        bag, events, timing_ros = _run_ros(exp, experiment_file, params, out, Path(bag_root), timeout, domain_id,
                                           progress)
        timing.update(timing_ros)
    t0 = time.monotonic()
    # the model twin replays the runner's events at the times the simulation applied them
    # (offline: the ideal schedule)
    data = None
    if bag is not None:
        from shimmy_ros.analysis.recording import align_events, load_recording

        data = load_recording(bag)
        events = align_events(events or [], data)
    twin_data, twin_events = simulate_offline(cfg, exp, events)
    twin = analyse_arrays(twin_data, rule, twin_events)
    timing["model_twin"] = time.monotonic() - t0
    if bag is None or data is None:
        res, data = twin, twin_data
    else:
        t1 = time.monotonic()
        res = analyse_arrays(data, rule, events or [])
        res.settings["recording"] = str(bag)
        timing["analysis"] = time.monotonic() - t1
    cmp = _compare(res, twin)
    files = _write_outputs(out, exp, data, res, twin, cmp, plots)
    result = PipelineResult(exp.name, out, bag, res, twin, cmp, files, timing)
    files.append(write_json(out / "summary.json", result.summary()))
    return result


def _run_ros(exp: Experiment, experiment_file: str | Path | None, params: Path, out: Path, bag_root: Path,
             timeout: float | None, domain_id: int | None,
             progress: bool) -> tuple[Path, list[dict[str, Any]], dict[str, float]]:
    ok, why = ros_available()
    if not ok:
        raise PipelineError(f"ROS 2 is not available in this environment ({why}); run `source scripts/env.sh` "
                            "first (after scripts/setup.sh), or use --offline for the model only")
    env = dict(os.environ)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    elif "ROS_DOMAIN_ID" not in env:
        env["ROS_DOMAIN_ID"] = str(1 + os.getpid() % 100)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    bag_root.mkdir(parents=True, exist_ok=True)
    schedule = out / "schedule.json"
    if schedule.exists():
        schedule.unlink()
    py = sys.executable
    sim_cmd = [py, "-m", "shimmy_ros.nodes.chassis_sim", "--fast", "--ros-args", "--params-file", str(params),
               "-p", f"publish_rate:={exp.publish_rate!r}", "-p", f"clock_rate:={exp.publish_rate!r}",
               "-p", f"max_real_time_factor:={exp.max_real_time_factor!r}"]
    for k, v in exp.parameters.items():
        sim_cmd += ["-p", f"{k}:={_ros_value(v)}"]
    before = {p.name for p in bag_root.iterdir()} if bag_root.exists() else set()
    rec_cmd = [py, "-m", "shimmy_ros.nodes.recorder", "-o", str(bag_root), "--prefix", exp.name, "--topics",
               *RECORD_TOPICS, "--ros-args", "-p", "use_sim_time:=true"]
    run_cmd = [py, "-m", "shimmy_ros.nodes.experiment_runner", "--ros-args", "-p", "use_sim_time:=true",
               "-p", f"experiment:={exp.name}", "-p", f"schedule_out:={schedule}",
               "-p", f"experiment_file:={Path(experiment_file) if experiment_file else DEFAULT_FILE}",
               "-p", f"wait_topics:=[{','.join(RECORD_TOPICS[:3])}]"]
    n_steps = len(exp.steps())
    bar: Any = None
    if progress:
        try:
            from tqdm import tqdm

            bar = tqdm(total=n_steps, desc=f"experiment {exp.name}", unit="step", leave=False, dynamic_ncols=True)
        except ImportError:  # pragma: no cover
            bar = None

    def on_runner_line(line: str) -> None:
        if bar is not None and "] step " in line and "/" in line:
            bar.update(1)

    rtf = exp.max_real_time_factor or 50.0
    limit = timeout if timeout is not None else 120.0 + 4.0 * exp.sim_duration / rtf
    timing: dict[str, float] = {}
    t0 = time.monotonic()
    procs: list[_Proc] = []
    runner: _Proc | None = None
    try:
        sim = _Proc("chassis_sim", sim_cmd, env, logs)
        procs.append(sim)
        rec = _Proc("recorder", rec_cmd, env, logs)
        procs.append(rec)
        runner = _Proc("experiment_runner", run_cmd, env, logs, on_runner_line)
        procs.append(runner)
        deadline = time.monotonic() + limit
        while runner.p.poll() is None:
            for p in (sim, rec):
                if p.p.poll() is not None:
                    raise PipelineError(f"{p.name} exited early with status {p.p.returncode}; its log "
                                        f"({p.log_path}) ends:\n{p.tail()}")
            if time.monotonic() > deadline:
                raise PipelineError(f"the experiment did not finish within {limit:.0f} s wall; runner log "
                                    f"({runner.log_path}) ends:\n{runner.tail()}")
            time.sleep(0.2)
        timing["experiment_wall"] = time.monotonic() - t0
        if runner.p.returncode != 0:
            raise PipelineError(f"experiment_runner failed with status {runner.p.returncode}; its log "
                                f"({runner.log_path}) ends:\n{runner.tail()}")
    finally:
        if bar is not None:
            bar.close()
        t_stop = time.monotonic()
        status = {}
        for p in reversed(procs):  # runner (done), then recorder (finishes the bag), then the simulation
            status[p.name] = p.stop()
        timing["shutdown_wall"] = time.monotonic() - t_stop
    if status.get("recorder", 1) != 0:
        raise PipelineError(f"the recorder exited with status {status.get('recorder')} (log: {logs / 'recorder.log'})")
    new = sorted((p for p in bag_root.iterdir() if p.name not in before and p.name.startswith(exp.name)
                  and p.is_dir()), key=lambda p: p.stat().st_mtime)
    if not new:
        raise PipelineError(f"no new bag directory {exp.name}_* in {bag_root}")
    sched = json.loads(schedule.read_text())
    return new[-1], list(sched["events"]), timing


def analyse_bag(bag: str | Path, schedule: str | Path | None = None, out_dir: str | Path | None = None,
                t_transient: float = 5.0, plots: bool = True) -> RecordingAnalysis:
    """Analyse an existing bag (with the runner's ``schedule.json`` if given) and write the tables
    (and plots) to ``out_dir``."""
    events: list[dict[str, Any]] = []
    if schedule is not None:
        s = json.loads(Path(schedule).read_text())
        events = list(s.get("events", []))
        t_transient = float(s.get("experiment", {}).get("transient", t_transient))
    res = analyse_recording(bag, SegmentRule(t_transient=t_transient), events)
    if out_dir is not None:
        out = Path(out_dir)
        res.to_csv(out / "segments.csv")
        res.epsilon.to_csv(out / "epsilon.csv")
        res.to_json(out / "analysis.json")
        if plots:
            from shimmy_ros.analysis.plots import plot_recording, plot_recording_amplitudes
            from shimmy_ros.analysis.recording import load_recording

            plot_recording(load_recording(bag), res.segments, out / "recording.png")
            plot_recording_amplitudes(res.segments, out / "amplitudes.png")
    return res


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="shimmy run-experiment",
        description="Run a scripted experiment (config/experiment.yaml) on the ROS 2 nodes — chassis_sim in fast "
                    "mode, recorder, experiment_runner — then analyse the recording. The bag goes to "
                    "bags/<experiment>_<date>/, the results (CSV, JSON, PNG) to out/<experiment>/.")
    p.add_argument("experiment", nargs="?", help="experiment name (default: the file's 'default')")
    p.add_argument("--experiment-file", help=f"experiments YAML (default {DEFAULT_FILE.relative_to(REPO)})")
    p.add_argument("--config", help="chassis_sim params file (default config/shimmy.yaml)")
    p.add_argument("--out", default="out", help="results root (default out/)")
    p.add_argument("--bags", default="bags", help="recordings root (default bags/)")
    p.add_argument("--offline", action="store_true", help="no ROS: run the schedule on the model only")
    p.add_argument("--timeout", type=float, help="wall-clock limit of the experiment [s]")
    p.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the processes (default: environment or pid)")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument("--list", action="store_true", help="list the experiments of the file and exit")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``shimmy run-experiment`` (exit 0 ok, 1 pipeline failure, 2 bad input)."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        if args.list:
            from shimmy_ros.analysis.experiment import experiment_names

            for n in experiment_names(args.experiment_file):
                print(schedule_text(load_experiment(args.experiment_file, n)))
            return 0
        exp = load_experiment(args.experiment_file, args.experiment)
        print(schedule_text(exp), flush=True)
        res = run_experiment(args.experiment, args.experiment_file, args.config, args.out, args.bags,
                             args.offline, args.timeout, args.domain_id, not args.no_plots)
    except PipelineError as err:
        print(f"shimmy run-experiment: error: {err}", file=sys.stderr)
        return 1
    except (ShimmyError, AnalysisError) as err:
        print(f"shimmy run-experiment: error: {err}", file=sys.stderr)
        return 2
    s = res.summary()
    if args.json:
        print(json.dumps(s, indent=1))
    else:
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


if __name__ == "__main__":
    sys.exit(main())
