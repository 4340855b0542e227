"""Helpers behind the figures (values, not pixels): the envelope of the simulate figure, ε undefined
where both runs decay, the points a bifurcation diagram draws."""

from __future__ import annotations

import numpy as np

from shimmy_ros.analysis.model_plots import envelope


def test_envelope_of_a_growing_sine() -> None:
    t = np.arange(0.0, 10.0 + 1e-9, 1e-3)
    a = 0.01 * (1.0 + t)
    x = a * np.sin(2 * np.pi * 6.0 * t)
    tc, lo, hi = envelope(t, x, 0.5)
    assert tc.size == 20  # whole bins; the last sample joins the last bin
    # the last peak inside each bin: between one period before the bin's end and its end
    end = 0.01 * (1.0 + tc + 0.25)
    assert np.all(hi <= end + 1e-12) and np.all(hi >= end - 0.01 / 6.0)
    assert np.all(-lo <= end + 1e-12) and np.all(-lo >= end - 0.01 / 6.0)
    assert np.all(np.diff(hi) > 0)
