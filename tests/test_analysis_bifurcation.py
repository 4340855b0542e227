"""Model bifurcation diagrams (no ROS): the diagram matches direct single runs, coexisting NES
solutions at u = 20 m/s, clustering/classification/hysteresis logic, the full vehicle."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from shimmy_ros.analysis.bifurcation import (
    ChainSpec,
    SteadyStateRule,
    classify,
    cluster_amplitudes,
    hysteresis_intervals,
    link_branches,
    sws_bifurcation,
    vehicle_bifurcation,
)
from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.analysis.tables import Table
from shimmy_ros.core.integrate import integrate_sws
from shimmy_ros.core.model import sws_initial, sws_params
from shimmy_ros.core.params import default_config
from shimmy_ros.core.signals import amplitude

RULE = SteadyStateRule()  # the documented default: 60 s runs, 20 s window, two 40 s extensions
SPEEDS = (16.0, 20.0, 24.0)


@pytest.fixture(scope="module")
def diagram():  # type: ignore[no-untyped-def]
    cfg = default_config()
    chains = (ChainSpec("up", 1e-3, 0.0, 1e-4), ChainSpec("down", 0.05, 0.0, 0.05))
    return sws_bifurcation(cfg, SPEEDS, (1e-3, 0.05), (0.0,), chains=chains, rule=RULE, progress=False)


def test_diagram_matches_direct_single_runs(diagram) -> None:  # type: ignore[no-untyped-def]
    """Independent path: integrate_sws history + core.signals.amplitude over the final window."""
    cfg = default_config()
    r = diagram.runs
    for variant, nes in (("no_nes", False), ("nes", True)):
        for u in SPEEDS:
            for th in (1e-3, 0.05):
                m = (r["variant"] == variant) & (r["source"] == "ic") & (r["speed"] == u) & (r["theta0"] == th)
                assert np.count_nonzero(m) == 1
                i = int(np.nonzero(m)[0][0])
                t, h, st = integrate_sws(sws_initial(th, 0.0, 0.0, cfg.nes.l), sws_params(cfg, u, nes),
                                         cfg.simulation.dt, float(r["t_sim"][i]))
                a_direct = amplitude(h[t >= t[-1] - RULE.window, 0])
                assert r["amplitude"][i] == pytest.approx(a_direct, rel=2e-3), (variant, u, th)


def test_two_coexisting_solutions_with_nes_at_20(diagram) -> None:  # type: ignore[no-untyped-def]
    a = diagram.amplitudes_at("nes", 20.0)
    assert a.size == 2
    assert 5e-4 < a[0] < 5e-3  # low (modulated) NES solution, ~0.0017 rad
    assert 0.05 < a[1] < 0.09  # high LCO, ~0.069 rad
    b = diagram.amplitudes_at("no_nes", 20.0)
    assert b.size == 1 and b[0] == pytest.approx(0.067, rel=0.03)
    e = diagram.epsilon()
    low = e["epsilon"][(e["speed"] == 20.0) & (e["epsilon"] < 0.5)]
    assert low.size == 1 and 0.01 < low[0] < 0.06  # Eq. 23 on the low solution
    # the two NES solutions belong to two different branches over the three speeds
    nes_br = [b for b in diagram.branches if b.variant == "nes" and b.kind != "equilibrium"]
    assert len(nes_br) == 2 and all(list(b.speeds) == list(SPEEDS) for b in nes_br)


def test_continuation_chains_follow_their_branch(diagram) -> None:  # type: ignore[no-untyped-def]
    r = diagram.runs
    up = (r["variant"] == "nes") & (r["source"] == "up")
    down = (r["variant"] == "nes") & (r["source"] == "down")
    assert np.all(r["amplitude"][up] < 5e-3)  # small start: stays on the low solution
    assert np.all(r["amplitude"][down] > 0.04)  # large start: stays on the high LCO
    steps = {RULE.t_step + k * RULE.t_extend for k in range(RULE.max_extend + 1)}
    assert set(r["t_sim"][up][1:]) <= steps  # carried over (t_step, not t_end), not restarted
    hy = diagram.hysteresis("nes", rtol=0.5)
    assert hy == []  # different starts, not an up/down pair: no hysteresis claimed


def test_classify_rule() -> None:
    r = SteadyStateRule()
    assert classify([1e-7, 1e-8], 1e-7, 0, r)[0] == "equilibrium"
    assert classify([0.05, 0.0501], 0.0505, 0, r)[:2] == ("periodic", "steady")
    assert classify([0.0017, 0.00171], 0.0026, 0, r)[0] == "modulated"
    assert classify([0.01, 0.009], 0.011, 0, r)[:2] == ("transient", "decaying")
    assert classify([0.01, 0.009, 0.008], 0.009, 0, r)[0] == "transient"  # monotone drift
    assert classify([0.0017, 0.0019, 0.0017], 0.0026, 0, r)[0] == "modulated"  # fluctuation
    assert classify([0.05, 0.05], 0.05, 2, r)[0] == "diverged"


def test_cluster_and_link() -> None:
    lab = cluster_amplitudes([0.0017, 0.069, 0.0018, 1e-9, 0.068], ["modulated", "periodic", "modulated",
                                                                      "equilibrium", "periodic"])
    assert list(lab) == [1, 2, 1, 0, 2]
    assert list(cluster_amplitudes([0.01, 0.011], ["transient", "periodic"])) == [-1, 0]
    ct = Table({"variant": np.array(["nes"] * 5), "speed": np.array([14.0, 16.0, 16.0, 18.0, 20.0]),
                "amplitude": np.array([0.05, 0.0017, 0.065, 0.07, 0.0016]),
                "kind": np.array(["periodic", "modulated", "periodic", "periodic", "modulated"])})
    b = link_branches(ct)
    assert b[0] == b[2] == b[3]  # the LCO family
    assert b[1] != b[0] and b[4] != b[1]  # 0.0016 at 20 is not adjacent to 16 (gap at 18): a new branch


def test_hysteresis_intervals_on_synthetic_sweeps() -> None:
    u = np.arange(10.0, 31.0, 2.0)
    up = np.where((u >= 14) & (u <= 26), 0.06, 0.0)  # jumps up late ...
    down = np.where((u >= 12) & (u <= 28), 0.06, 0.0)  # ... and down late: two hysteresis loops
    assert hysteresis_intervals(u, up, down) == [(12.0, 12.0), (28.0, 28.0)]
    assert hysteresis_intervals(u, up, up * 1.2) == []  # 20 % is within rtol = 0.5
    down2 = down.copy()
    down2[5] = np.nan  # a missing value never counts
    assert hysteresis_intervals(u[::-1], up[::-1], down2[::-1]) == [(12.0, 12.0), (28.0, 28.0)]
    assert hysteresis_intervals(u, np.full(u.size, 0.0017), np.full(u.size, 0.069)) == [(10.0, 30.0)]


def test_vehicle_diagram_front_and_rear() -> None:
    cfg = default_config()
    vb = vehicle_bifurcation(cfg, (20.0,), (0.01,), rule=SteadyStateRule(t_end=30.0, window=10.0),
                             progress=False)
    r = vb.runs
    no = int(np.nonzero(r["variant"] == "no_nes")[0][0])
    assert r["amp_theta_FL"][no] == pytest.approx(0.07, rel=0.08)
    assert r["amp_theta_RL"][no] == pytest.approx(0.02, rel=0.25)
    assert r["amp_v_y"][no] > 0.01 and r["amp_yaw_rate"][no] > 0.01
    nes = int(np.nonzero(r["variant"] == "nes")[0][0])
    assert r["amp_stroke_FL"][nes] > r["amp_stroke_RL"][nes] > 0  # front NES works harder (Sect. 4.2)


def test_diagram_on_dask_equals_serial(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """`shimmy bifurcation` on the tile engine: a 2-worker LocalCluster gives the numbers of the
    in-process loop (tiny diagram, short rule with one extension so that the chain steps, the
    extensions and the IC batches all differ in length); a resumed run recomputes no tile."""
    from shimmy_ros.analysis.bifurcation import ChainSpec, sws_bifurcation
    from shimmy_ros.analysis.sweep import SweepEngine

    cfg = default_config()
    rule = SteadyStateRule(t_end=6.0, t_step=4.0, window=2.0, t_extend=2.0, max_extend=1)
    kw = {"speeds": (16.0, 20.0, 26.0), "theta0s": (1e-3, 0.1), "strokes": (0.0,),
          "chains": (ChainSpec("up", 1e-3, 0.0, 1e-4), ChainSpec("down", 0.1, 0.0, 0.1)), "rule": rule,
          "progress": False}
    ref = sws_bifurcation(cfg, **kw)
    eng = SweepEngine(workers=2, progress=False, cache_dir=tmp_path)
    dask = sws_bifurcation(cfg, engine=eng, **kw)
    assert eng.stats == {"computed": 2 * 2 + 3, "cached": 0}
    assert len(dask.runs) == len(ref.runs) == 3 * (2 * 2 + 2 + 2 * 1)
    for k in ref.runs.keys():
        assert np.array_equal(dask.runs[k], ref.runs[k]), k
    assert np.array_equal(dask.clusters["amplitude"], ref.clusters["amplitude"])
    again = SweepEngine(serial=True, progress=False, cache_dir=tmp_path, resume=True)
    res = sws_bifurcation(cfg, engine=again, **kw)
    assert again.stats == {"computed": 0, "cached": 7}
    assert np.array_equal(res.runs["amplitude"], ref.runs["amplitude"])


def test_vehicle_diagram_on_dask_equals_serial(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """`shimmy bifurcation --vehicle` on the tile engine (one tile per speed: IC set × variants): a
    2-worker LocalCluster gives the numbers of the in-process loop, rows in its order; a resumed run
    recomputes no tile; the half-step check compares every run with itself at dt/2."""
    from shimmy_ros.analysis.sweep import SweepEngine

    cfg = default_config()
    kw: dict[str, Any] = {"speeds": (14.0, 22.0), "theta0s": (1e-3, 0.02),
                          "rule": SteadyStateRule(t_end=3.0, window=1.0), "progress": False}
    ref = vehicle_bifurcation(cfg, **kw)
    eng = SweepEngine(workers=2, progress=False, cache_dir=tmp_path)
    dask = vehicle_bifurcation(cfg, engine=eng, step_check=True, **kw)
    assert eng.stats == {"computed": 2 + 2, "cached": 0}  # two speeds, at dt and at dt/2
    assert len(dask.runs) == len(ref.runs) == 2 * 2 * 2
    assert list(dask.runs["variant"][:4]) == ["no_nes"] * 4 and list(dask.runs["speed"][:4]) == [14, 14, 22, 22]
    for k in ref.runs.keys():
        assert np.array_equal(dask.runs[k], ref.runs[k]), k
    sc = dask.settings["step_check"]
    assert sc["dt_half"] == 0.5 * sc["dt"] == 0.5 * cfg.simulation.dt and sc["n_runs"] == 8
    assert 0.0 < sc["amp_theta_FL"]["max_abs"] < 0.01  # a different step, not a different diagram
    again = SweepEngine(serial=True, progress=False, cache_dir=tmp_path, resume=True)
    res = vehicle_bifurcation(cfg, engine=again, **kw)
    assert again.stats == {"computed": 0, "cached": 2}
    assert np.array_equal(res.runs["amp_theta_FL"], ref.runs["amp_theta_FL"])
    with pytest.raises(AnalysisError, match="speeds \\(0\\)"):
        vehicle_bifurcation(cfg, (), (0.01,), progress=False)


def test_vehicle_step_check_flags_another_attractor() -> None:
    """Run 0 agrees at both steps; run 1 has the same wheel amplitude but another NES stroke (the
    coexisting-state switch seen at 14 m/s); run 2 loses convergence. A locked NES's 1e-13 m
    stroke noise is no reference for a relative difference."""
    from shimmy_ros.analysis.bifurcation import STEP_CHECK_SIGNALS, vehicle_step_check

    cols: dict[str, Any] = {"variant": np.array(["nes", "nes", "no_nes"]), "speed": np.array([14.0, 14.0, 20.0]),
                            "theta0": np.array([0.001, 0.02, 0.02]), "wheel": np.array(["FL"] * 3),
                            "kind_theta_FL": np.array(["periodic"] * 3), "converged": np.array([True, True, True])}
    base = {"amp_theta_FL": 0.0764, "amp_theta_RL": 0.0093, "amp_v_y": 0.053, "amp_yaw_rate": 0.04,
            "amp_stroke_FL": 0.0049}
    for c in STEP_CHECK_SIGNALS:
        cols[c] = np.array([base[c], base[c], 0.0 if c == "amp_stroke_FL" else base[c]])
    cols["amp_stroke_FL"][2] = 1e-13
    runs = Table(cols, {})
    half = [{c: float(cols[c][i]) for c in STEP_CHECK_SIGNALS} | {"kind_theta_FL": "periodic", "converged": True}
            for i in range(3)]
    half[1]["amp_theta_FL"] *= 0.997
    half[1]["amp_stroke_FL"] = 0.0027
    half[2]["amp_stroke_FL"] = 4e-13
    half[2]["converged"] = False
    sc = vehicle_step_check(runs, half, 5e-4)
    assert [(c["theta0"], c["converged_half"]) for c in sc["changed"]] == [(0.02, True), (0.02, False)]
    assert sc["changed"][0]["max_rel_difference"] == pytest.approx(1 - 0.0027 / 0.0049)
    assert sc["amp_theta_FL"]["max_abs"] == pytest.approx(0.003 * 0.0764)
    assert sc["amp_stroke_FL"]["max_rel_oscillating"] == pytest.approx(1 - 0.0027 / 0.0049)
    assert sc["half"]["converged"] == [True, True, False] and sc["dt_half"] == 2.5e-4
