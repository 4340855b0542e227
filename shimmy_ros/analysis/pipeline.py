"""Analysis of a scripted experiment (ROS-free): the recording against the model twin.

The processes (chassis_sim in fast mode, recorder, experiment_runner) are run by
:mod:`shimmy_ros.experiments` (``shimmy run-experiment``) under the process supervisor; this
module analyses what they left:

5. analysis (:mod:`shimmy_ros.analysis.recording`) of the bag with the runner's events, the same
   events replayed on the model directly (:func:`shimmy_ros.analysis.experiment.simulate_offline`,
   the *model twin*: same integrator, same actions at the logged simulation times) and their
   comparison, written to ``out/<experiment>/``: ``segments.csv``,
   ``epsilon.csv``, ``analysis.json``, ``model_twin_segments.csv``, ``comparison.csv``,
   ``summary.json``, ``recording.png``, ``amplitudes.png`` (:func:`analyse_run`);
6. any existing bag, with or without a schedule (:func:`analyse_bag`, ``shimmy analyse``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.experiment import Experiment, simulate_offline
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
from shimmy_ros.core.params import WHEELS, Config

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


def analyse_run(exp: Experiment, cfg: Config, out: Path, bag: Path | None, events: list[dict[str, Any]] | None,
                plots: bool = True, timing: dict[str, float] | None = None) -> PipelineResult:
    """Analyse one run of experiment ``exp`` (module docstring, step 5) and write the results to
    ``out``: the recording ``bag`` with the runner's ``events`` (None: offline, the model twin
    alone), the model twin replaying the same events, and their comparison."""
    timing = dict(timing or {})
    out.mkdir(parents=True, exist_ok=True)
    rule = SegmentRule(t_transient=exp.transient)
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
