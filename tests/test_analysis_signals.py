"""Recording analysis on synthetic signals with known amplitude and frequency (no ROS):
peak refinement (Eq. 24), segmentation by speed plateaus and NES state, transient skipping,
frequency, ε (Eq. 23), up/down directions and hysteresis, errors."""

from __future__ import annotations

import numpy as np
import pytest

from shimmy_ros.analysis.errors import RecordingAnalysisError
from shimmy_ros.analysis.recording import (
    SegmentRule,
    align_events,
    analyse_arrays,
    lost_samples,
    peak_amplitude,
    segment_by_speed,
    window_stats,
)
from shimmy_ros.core.params import WHEELS

RATE = 100.0  # Hz, the default experiment's publish rate


def test_peak_refinement_removes_the_sampling_bias() -> None:
    t = np.arange(0, 10, 1 / RATE)
    x = 0.05 * np.sin(2 * np.pi * 6.2 * t + 0.3)
    raw, n = peak_amplitude(x, refine=False)
    ref, _ = peak_amplitude(x, refine=True)
    assert n == pytest.approx(2 * 6.2 * 10, abs=2)  # two |peaks| per period
    assert abs(raw / 0.05 - 1) > 2e-3  # plain Eq. 24 on 100 Hz samples is biased low ...
    assert ref == pytest.approx(0.05, rel=5e-4)  # ... the parabolic vertex is not


def test_window_stats_frequency_and_convergence() -> None:
    t = np.arange(0, 12, 1 / RATE)
    steady = window_stats(t, 0.02 * np.cos(2 * np.pi * 5.9 * t), SegmentRule())
    assert steady["amplitude"] == pytest.approx(0.02, rel=1e-3)
    assert steady["frequency"] == pytest.approx(5.9, abs=0.02)
    assert steady["converged"]
    growing = window_stats(t, 0.02 * np.exp(0.1 * t) * np.cos(2 * np.pi * 5.9 * t), SegmentRule())
    assert not growing["converged"]  # a 0.1 1/s drift is a transient
    # a slow, irregular ±8 % modulation is a steady (modulated) state
    env = 1 + 0.08 * np.sin(2 * np.pi * 0.23 * t) * np.cos(2 * np.pi * 0.07 * t)
    assert window_stats(t, 0.002 * env * np.sin(2 * np.pi * 6 * t), SegmentRule())["converged"]


def _synthetic(plan: list[tuple[float, bool, float, float]], dwell: float = 20.0, tau: float = 0.8,
               rate: float = RATE) -> tuple[dict[str, dict[str, np.ndarray]], list[dict]]:
    """A recording: per step (speed, nes, amplitude, frequency); each step starts with a transient
    (decaying extra oscillation at 3× the frequency, time constant ``tau``) and a kick event."""
    ts, vx, en, th = [], [], [], []
    events = []
    t0 = 0.0
    for k, (u, nes, a, f) in enumerate(plan):
        t = t0 + np.arange(0, dwell, 1 / rate)
        x = a * np.sin(2 * np.pi * f * (t - t0)) + 0.05 * np.exp(-(t - t0) / tau) * np.sin(6 * np.pi * f * t)
        ts.append(t)
        vx.append(np.full(t.size, u))
        en.append(np.repeat([[nes] * 4], t.size, axis=0))
        th.append(np.column_stack([x * s for s in (1.0, 0.9, 0.3, 0.3)]))
        run = "nes" if nes else "no_nes"
        # logged late, as the runner does on a loaded machine: align_events moves them back
        events += [{"t": t0 + 0.7, "kind": "params", "run": run, "step": k, "speed": u, "nes": [nes] * 4},
                   {"t": t0 + 0.72, "kind": "kick", "run": run, "step": k}]
        t0 += dwell
    t = np.concatenate(ts)
    steer = np.vstack(th)
    data = {"/chassis/body_state": {"t": t, "v_x": np.concatenate(vx), "v_y": 0.1 * steer[:, 0],
                                    "yaw_rate": 0.05 * steer[:, 0]},
            "/chassis/wheel_states": {"t": t, "steer_angle": steer},
            "/chassis/nes_states": {"t": t, "enabled": np.vstack(en), "stroke": 1e-3 * steer}}
    return data, events


PLAN = [(14.0, True, 0.002, 6.0), (18.0, True, 0.002, 6.1), (22.0, True, 0.06, 6.3), (18.0, True, 0.07, 6.1),
        (14.0, True, 0.002, 6.0), (14.0, False, 0.05, 6.0), (18.0, False, 0.065, 6.1), (22.0, False, 0.062, 6.3),
        (18.0, False, 0.066, 6.1), (14.0, False, 0.05, 6.0)]


def test_segmentation_directions_and_transient() -> None:
    data, events = _synthetic(PLAN)
    b, n = data["/chassis/body_state"], data["/chassis/nes_states"]
    aligned = align_events(events, data)
    assert "t_logged" not in aligned[0]  # the first step changes nothing visible: not aligned
    assert [round(e["t"] - e["t_logged"], 6) for e in aligned[2:4]] == [-0.71, -0.71]
    assert align_events(aligned, data) == aligned  # idempotent
    segs = segment_by_speed(b["t"], b["v_x"], n["t"], n["enabled"], SegmentRule(t_transient=6.0), aligned)
    assert [s.speed for s in segs] == [p[0] for p in PLAN]
    assert [s.nes for s in segs] == ["nes"] * 5 + ["no_nes"] * 5
    assert [s.direction for s in segs] == ["up", "up", "up", "down", "down"] * 2
    assert [s.run for s in segs] == ["nes"] * 5 + ["no_nes"] * 5
    for k, s in enumerate(segs):
        assert s.t_start == pytest.approx(20.0 * k, abs=0.011)
        # the kick (aligned by its step's parameter offset; the first step changes nothing visible
        # and keeps its logged time), then the transient
        kick = 0.72 if k == 0 else 0.02
        assert s.t_measure == pytest.approx(20.0 * k + kick + 6.0, abs=0.011)


def test_amplitude_frequency_epsilon_from_a_synthetic_recording() -> None:
    data, events = _synthetic(PLAN)
    res = analyse_arrays(data, SegmentRule(t_transient=8.0), events)
    s = res.segments
    for k, (_u, _nes, a, f) in enumerate(PLAN):
        for w, scale in zip(WHEELS, (1.0, 0.9, 0.3, 0.3), strict=True):
            assert s[f"amp_{w}"][k] == pytest.approx(a * scale, rel=2e-3), (k, w)
        assert s["freq_FL"][k] == pytest.approx(f, abs=0.03)
        assert s["converged"][k]
        assert s["amp_v_y"][k] == pytest.approx(0.1 * a, rel=2e-3)
    e = res.epsilon
    assert len(e) == 5  # every NES segment has a no-NES partner at the same speed and direction
    for i in range(len(e)):
        k_nes = int(e["segment_nes"][i])
        k_ref = int(e["segment_no_nes"][i])
        assert s["direction"][k_nes] == s["direction"][k_ref]
        assert e["eps_FL"][i] == pytest.approx(PLAN[k_nes][2] / PLAN[k_ref][2], rel=5e-3)


def test_without_transient_skip_the_kick_spoils_the_amplitude() -> None:
    data, events = _synthetic(PLAN)
    res = analyse_arrays(data, SegmentRule(t_transient=0.0), ())
    # the 0.05 rad decaying kick response inflates the low-amplitude steps
    assert res.segments["amp_FL"][0] > 1.2 * PLAN[0][2]


def test_hysteresis_between_up_and_down_sweeps() -> None:
    data, events = _synthetic(PLAN)
    res = analyse_arrays(data, SegmentRule(t_transient=8.0), events)
    hy = res.hysteresis()
    nes = [h for h in hy if h["nes"] == "nes" and h["wheel"] == "FL"]
    assert nes == [{"run": "nes", "nes": "nes", "wheel": "FL", "u_start": 18.0, "u_end": 18.0}]
    assert not [h for h in hy if h["nes"] == "no_nes"]  # 0.065 vs 0.066: within the tolerance


def test_missing_topic_is_reported() -> None:
    data, _ = _synthetic(PLAN[:2])
    del data["/chassis/wheel_states"]
    with pytest.raises(RecordingAnalysisError, match="wheel_states"):
        analyse_arrays(data)


def test_no_plateau_is_reported() -> None:
    t = np.arange(0, 5, 0.01)
    data = {"/chassis/body_state": {"t": t, "v_x": 10 + t},  # a ramp: no plateau
            "/chassis/wheel_states": {"t": t, "steer_angle": np.zeros((t.size, 4))}}
    with pytest.raises(RecordingAnalysisError, match="no speed plateau"):
        analyse_arrays(data)


def test_lost_samples_are_not_interpolated() -> None:
    t = np.arange(0, 12, 1 / RATE)
    x = 0.03 * np.sin(2 * np.pi * 6.0 * t)
    keep = np.ones(t.size, bool)
    keep[300:373] = False  # 0.73 s lost, as a recorder that fell behind
    keep[800:815] = False
    assert lost_samples(t[keep]) == 88
    st = window_stats(t[keep], x[keep], SegmentRule())
    assert st["amplitude"] == pytest.approx(0.03, rel=1e-3)
    assert st["frequency"] == pytest.approx(6.0, abs=0.03)
    assert st["coverage"] == pytest.approx(keep.mean(), abs=0.01)
    assert st["converged"]
