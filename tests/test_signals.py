"""Signal analysis on synthetic signals with known amplitude and frequency."""

from __future__ import annotations

import numpy as np
import pytest

from shimmy_ros.core import signals as sg


def test_peaks_eq24_and_amplitude_of_a_sine() -> None:
    t = np.arange(0, 5, 1e-3)
    x = 0.03 * np.sin(2 * np.pi * 6.1 * t + 0.3)
    idx = sg.peak_indices(x)
    assert len(idx) == pytest.approx(2 * 6.1 * 5, abs=2)
    assert sg.amplitude(x) == pytest.approx(0.03, rel=1e-3)
    assert sg.dominant_frequency(x, 1e-3) == pytest.approx(6.1, abs=0.02)
    assert sg.energy_ratio(0.1 * x, x) == pytest.approx(0.1, rel=1e-6)
    assert sg.amplitude(np.zeros(100)) == 0.0


def test_trend_and_window_estimate() -> None:
    t = np.arange(0, 4, 1e-3)
    for rate, trend in ((0.5, sg.TREND_GROWING), (-0.5, sg.TREND_DECAYING), (0.0, sg.TREND_STEADY)):
        x = 0.01 * np.exp(rate * t) * np.sin(2 * np.pi * 6 * t)
        est = sg.estimate_window(t, x)
        assert est.trend == trend
        assert est.growth_rate == pytest.approx(rate, abs=0.02)


def test_online_estimator_equals_offline_and_hysteresis() -> None:
    e = sg.ShimmyEstimator(window=1.0, n_wheels=2, warn_amplitude=0.005, shimmy_amplitude=0.02)
    t = np.arange(0, 3, 1e-3)
    x = np.column_stack([0.03 * np.sin(2 * np.pi * 6 * t), 0.001 * np.sin(2 * np.pi * 6 * t)])
    for ti, xi in zip(t, x, strict=True):
        e.add(ti, xi)
    (est0, al0), (est1, al1) = e.estimate()
    w = t >= t[-1] - 1.0
    off = sg.estimate_window(t[w], x[w, 0])
    assert est0 == off
    assert al0 == sg.ALARM_SHIMMY and al1 == sg.ALARM_OK
    h = sg.AlarmHysteresis(0.005, 0.004, 0.02, 0.016)
    levels = [h.update(a) for a in (0.0, 0.006, 0.0045, 0.021, 0.017, 0.015, 0.003)]
    assert levels == [0, 1, 1, 2, 2, 1, 0]
