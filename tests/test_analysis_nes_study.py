"""NES studies (no ROS): ε (Eq. 23) over K_NES × C_NES and robustness to δk_s, δζ_s (Eq. 25)."""

from __future__ import annotations

import numpy as np
import pytest

from shimmy_ros.analysis.nes_study import Robustness, nes_grid, robustness
from shimmy_ros.analysis.tables import Table
from shimmy_ros.core.params import default_config


def test_robustness_limits_bracket_the_papers() -> None:
    """Sect. 3.4: the NES fails for δk_s above ~1.75e3 1/s² and for δζ_s below ~−3.7 1/s."""
    rob = robustness(default_config(), (0.0, 1500.0, 2500.0), (-5.0, -2.0, 0.0, 5.0), progress=False)
    v, e = rob.curve("delta_k_s")
    assert list(v) == [0.0, 1500.0, 2500.0]
    assert e[0] < 0.1 and e[1] < 0.1 and e[2] > 0.5
    v, e = rob.curve("delta_zeta_s")
    assert e[0] > 0.5 and np.all(e[1:] < 0.1)
    assert rob.tolerance("delta_zeta_s") == (-2.0, 5.0)
    assert rob.critical("delta_k_s") == (1500.0, 2500.0)


def test_tolerance_logic_on_a_synthetic_table() -> None:
    t = Table({"parameter": np.array(["delta_k_s"] * 5), "value": np.array([-100.0, 0.0, 100.0, 200.0, 300.0]),
               "theta0": np.full(5, 1e-3), "epsilon": np.array([0.9, 0.02, 0.03, 0.9, 0.02])})
    r = Robustness(20.0, t, 0.067)
    assert r.tolerance("delta_k_s") == (0.0, 100.0)  # contiguous around 0, the later good value ignored
    assert r.critical("delta_k_s") == (100.0, 200.0)


def test_nes_grid_epsilon_and_basin_fraction() -> None:
    g = nes_grid(default_config(), omega_s2=(5.76e8,), zeta_s=(1.0, 9.0), theta0s=(1e-3, 0.05), progress=False)
    assert g.amplitude_ref == pytest.approx(0.067, rel=0.03)
    eps = g.epsilon
    assert eps.shape == (1, 2, 2)
    assert eps[0, 1, 0] < 0.06  # paper's parameters, small start: the low solution
    assert eps[0, 1, 1] > 0.8  # large start: the high LCO, the NES ineffective
    assert eps[0, 0, 0] > 0.8  # ζ_s = 1 is too little damping: no low solution
    assert list(g.low_fraction[0]) == [0.0, 0.5]
    assert g.best(0)["zeta_s"] == 9.0
    assert len(g.table()) == 4


def test_robustness_on_the_tile_engine_equals_in_process(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from shimmy_ros.analysis.steady_state import SteadyStateRule
    from shimmy_ros.analysis.sweep import SweepEngine

    rule = SteadyStateRule(t_end=6.0, t_step=4.0, window=2.0, t_extend=2.0, max_extend=1)
    kw = {"delta_k_s": (0.0, 2500.0), "delta_zeta_s": (-5.0,), "theta0s": (1e-3, 0.05), "rule": rule,
          "progress": False}
    ref = robustness(default_config(), **kw)  # type: ignore[arg-type]
    eng = SweepEngine(serial=True, progress=False, cache_dir=tmp_path)
    got = robustness(default_config(), engine=eng, **kw)  # type: ignore[arg-type]
    assert eng.stats["computed"] == 3
    for k in ref.runs.keys():
        assert np.array_equal(got.runs[k], ref.runs[k]), k
