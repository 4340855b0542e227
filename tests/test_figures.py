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


def test_attractor_line_breaks_between_attractors_and_gaps() -> None:
    from shimmy_ros.analysis.plots import attractor_line

    grid = np.arange(10.0, 20.01, 1.0)
    sp = np.array([10.0, 11.0, 12.0, 13.0, 15.0, 16.0, 17.0])
    amp = np.array([0.0, 0.0, 0.05, 0.06, 0.06, 0.002, 0.0021])
    x, y = attractor_line(sp, amp, grid)
    # segments: rest 10-11 | LCO 12-13 | 15 (14 missing) | low 16-17 (×30 below: another attractor)
    pieces = [seg for seg in np.split(x, np.nonzero(np.isnan(x))[0]) if seg.size]
    pieces = [p[~np.isnan(p)] for p in pieces]
    assert [list(p) for p in pieces] == [[10.0, 11.0], [12.0, 13.0], [15.0], [16.0, 17.0]]
    np.testing.assert_array_equal(y[~np.isnan(y)], amp)


def test_epsilon_is_nan_where_both_runs_rest() -> None:
    from shimmy_ros.analysis.bifurcation import BifurcationDiagram
    from shimmy_ros.analysis.tables import Table

    rows = [("no_nes", 10.0, "equilibrium", 0.0), ("nes", 10.0, "equilibrium", 0.0),
            ("no_nes", 14.0, "periodic", 0.05), ("nes", 14.0, "equilibrium", 0.0),
            ("no_nes", 20.0, "periodic", 0.066), ("nes", 20.0, "modulated", 0.0017), ("nes", 20.0, "periodic", 0.068),
            ("no_nes", 40.0, "equilibrium", 0.0), ("nes", 40.0, "periodic", 0.01)]
    clusters = Table({"variant": [r[0] for r in rows], "speed": [r[1] for r in rows], "kind": [r[2] for r in rows],
                      "amplitude": [r[3] for r in rows], "branch": [0] * len(rows), "n_runs": [1] * len(rows)})
    e = BifurcationDiagram(Table(), clusters, [], {}, {}).epsilon()
    eps = dict(zip(zip(e["speed"], e["kind"], strict=True), e["epsilon"], strict=True))
    assert np.isnan(eps[(10.0, "equilibrium")])  # 0/0: undefined, not 0
    assert eps[(14.0, "equilibrium")] == 0.0  # the NES run rests, the wheel without NES oscillates
    assert eps[(20.0, "modulated")] == 0.0017 / 0.066 and eps[(20.0, "periodic")] == 0.068 / 0.066
    assert np.isinf(eps[(40.0, "periodic")])
    assert list(e["defined"]) == [False, True, True, True, False]
