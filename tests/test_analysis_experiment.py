"""Experiment files and the model twin (no ROS): schedule, validation, offline run + analysis."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shimmy_ros.analysis.errors import ExperimentError
from shimmy_ros.analysis.experiment import (
    experiment_from_dict,
    experiment_names,
    load_experiment,
    schedule_events,
    simulate_offline,
)
from shimmy_ros.analysis.recording import SegmentRule, analyse_arrays
from shimmy_ros.core.params import default_config


def test_repository_file_and_schedule() -> None:
    assert {"demo", "sweep", "smoke"} <= set(experiment_names())
    exp = load_experiment()  # the file's default
    assert exp.name == "demo"
    sweep = load_experiment(name="sweep")
    assert sweep.speeds == tuple(float(u) for u in list(range(10, 33, 2)) + list(range(30, 9, -2)))
    steps = sweep.steps()
    assert len(steps) == 2 * 23 and sweep.sim_duration == 2 * 23 * 15.0
    assert all(s.kick is not None and s.kick.d_steer_angle == 0.02 and s.kick.wheel == 0 for s in steps)
    assert [s.reset for s in steps].count(True) == 2
    assert steps[0].nes == (True,) * 4 and steps[-1].nes == (False,) * 4


@pytest.mark.parametrize("bad, match", [
    ({"speeds": {"start": 10, "stop": 20}}, "step"),
    ({"speeds": [10, -1]}, "out of range"),
    ({"speeds": [10], "dwell": 5, "transient": 6}, "below dwell"),
    ({"speeds": [10], "kick": {"wheel": "XX"}}, "wheel"),
    ({"speeds": [10], "runs": [{"nes": [True, False]}]}, "4 booleans"),
    ({"speeds": [10], "parameters": {"nes": {"K_NES": -1.0}}}, "K_NES"),
    ({"speeds": [10], "dwel": 5}, "unknown keys"),
])
def test_validation_names_key_and_value(bad: dict, match: str) -> None:
    with pytest.raises(ExperimentError, match=match):
        experiment_from_dict("x", bad)


def test_missing_file_and_experiment(tmp_path: Path) -> None:
    with pytest.raises(ExperimentError, match="cannot read"):
        load_experiment(tmp_path / "nope.yaml")
    p = tmp_path / "e.yaml"
    p.write_text("experiments: {a: {speeds: [10]}}\n")
    with pytest.raises(ExperimentError, match="'b' is not in"):
        load_experiment(p, "b")
    assert load_experiment(p).name == "a"


def test_model_twin_of_the_smoke_experiment() -> None:
    exp = load_experiment(name="smoke")
    data, events = simulate_offline(default_config(), exp)
    t = data["/chassis/wheel_states"]["t"]
    assert t[-1] == pytest.approx(exp.sim_duration)
    assert np.allclose(np.diff(t), 1 / exp.publish_rate)
    res = analyse_arrays(data, SegmentRule(t_transient=exp.transient), events)
    s = res.segments
    assert list(s["run"]) == ["nes", "nes", "no_nes", "no_nes"]
    assert list(s["speed"]) == [18.0, 22.0, 18.0, 22.0]
    assert list(s["direction"]) == ["up"] * 4
    assert s["amp_FL"][1] < 5e-3 < 0.04 < s["amp_FL"][3]  # NES low solution vs LCO at 22 m/s
    # the replay of the ideal schedule's events is the ideal run itself
    data2, _ = simulate_offline(default_config(), exp, schedule_events(exp))
    assert np.array_equal(data2["/chassis/wheel_states"]["steer_angle"], data["/chassis/wheel_states"]["steer_angle"])


def test_analysis_package_imports_no_ros() -> None:
    import subprocess
    import sys

    code = ("import sys\nimport shimmy_ros.analysis.bifurcation, shimmy_ros.analysis.nes_study, "
            "shimmy_ros.analysis.recording, shimmy_ros.analysis.experiment, shimmy_ros.analysis.pipeline, "
            "shimmy_ros.analysis.plots, shimmy_ros.analysis.report, shimmy_ros.analysis.cli\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces', 'shimmy_msgs')]\n"
            "assert not bad, bad\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
