"""End to end on the real ROS 2 nodes (chassis_sim fast mode + recorder + experiment_runner): the
amplitudes from the recording agree with the model.

Tolerances (stated): against the *model twin* (the runner's logged actions replayed on the model
with the same integrator, at the logged simulation times) every (segment, wheel) amplitude within
5 % (measured: < 2 %); against the model's full-vehicle bifurcation diagram (fresh runs at the same
speeds, 60 s, statistics over the last 20 s) the front-wheel amplitude of every converged segment
within 10 % of one of the model's coexisting solutions for the LCO, within 30 % for the NES's
low, modulated solution (its mean |peak| over a 12 s window fluctuates by 10-20 %); the
recording's short window and its history (continuation from the previous speed) make the
difference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shimmy_ros.analysis.bifurcation import SteadyStateRule, vehicle_bifurcation
from shimmy_ros.core.params import load_config
from shimmy_ros.experiments import ros_available, run_experiment

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]


@pytest.fixture(scope="module")
def ros_ok() -> None:
    ok, why = ros_available()
    if not ok:
        pytest.skip(f"ROS 2 / shimmy_msgs not importable: {why}")


def test_recording_agrees_with_the_model(ros_ok: None, tmp_path: Path, ros_domain_id: int) -> None:
    res = run_experiment("smoke", out_root=tmp_path / "out", bag_root=tmp_path / "bags", domain_id=ros_domain_id,
                         plots=False, progress=False)
    assert res.bag is not None and res.bag.parent == tmp_path / "bags" and any(res.bag.glob("*.mcap"))
    assert (res.out_dir / "schedule.json").exists() and (res.out_dir / "segments.csv").exists()
    s = res.analysis.segments
    assert list(s["run"]) == ["nes", "nes", "no_nes", "no_nes"]
    assert list(s["speed"]) == [18.0, 22.0, 18.0, 22.0]
    # (a) the model twin
    c = res.comparison
    assert len(c) == 4 * 4
    # a machine loaded by other jobs can make the recorder lose messages: compare the windows with
    # (nearly) all samples, and require most of them
    cov = {(str(s["run"][i]), float(s["speed"][i])): float(s["coverage"][i]) for i in range(len(s))}
    full = np.array([cov[(str(r), float(u))] >= 0.95 for r, u in zip(c["run"], c["speed"], strict=True)])
    if np.count_nonzero(full) < 8:
        pytest.skip(f"the recording lost {res.analysis.settings['lost_samples']} samples (machine overloaded)")
    assert np.max(np.abs(c["rel_diff"][full])) < 0.05
    # (b) the model's bifurcation diagram at the same speeds
    cfg = load_config(Path(__file__).resolve().parents[1] / "config" / "shimmy.yaml").replace(
        **{"simulation.initial_steer_angle": (0.0, 0.0, 0.0, 0.0)})
    vb = vehicle_bifurcation(cfg, (18.0, 22.0), (2e-3, 0.02), rule=SteadyStateRule(), progress=False)
    r = vb.runs
    checked = 0
    for i in range(len(s)):
        for w in ("FL", "FR"):
            if not s[f"conv_{w}"][i] or s["coverage"][i] < 0.95:
                continue
            m = (r["variant"] == s["nes"][i]) & (r["speed"] == s["speed"][i])
            model = r[f"amp_theta_{w}"][m]
            rel = np.min(np.abs(s[f"amp_{w}"][i] / model - 1))
            tol = 0.10 if s[f"amp_{w}"][i] > 0.01 else 0.30
            assert rel < tol, (s["run"][i], s["speed"][i], w, s[f"amp_{w}"][i], model)
            checked += 1
    assert checked >= 2
