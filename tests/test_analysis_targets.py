"""NES optimisation targets (Sect. 3.2-3.4), the tile engine (serial == Dask, resume), bad inputs, basins.

Every model test uses short runs (a rule of a few seconds): they check the *definitions* (each target
against direct runs of the same rule), not the paper's numbers (docs/nes_design.md has those)."""

from __future__ import annotations

import math
import os
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from shimmy_ros.analysis.basins import basin_section
from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.analysis.nes_optimise import MAP_VALUES, target_maps
from shimmy_ros.analysis.sweep import SweepEngine, SweepError, tile_key
from shimmy_ros.analysis.targets import (
    TargetRule,
    bisect,
    compute_targets,
    critical_uncertainty,
    design_config,
    is_high,
    n_speed_steps,
    settle,
)
from shimmy_ros.core.model import sws_initial, sws_params
from shimmy_ros.core.params import default_config

CFG = default_config()
# short but physical: 8 s runs, 3 s window; the low/high split at u = 20 is clear after ~5 s
RULE = TargetRule(t_end=8.0, window=3.0, n_bisect=6, u_scan=(12.0, 20.0, 28.0), u_tol=1.0)
TINY = TargetRule(t_end=3.0, window=1.0, n_bisect=2, u_scan=(15.0, 25.0), u_tol=5.0)


def _run(theta0: float, u: float, rule: TargetRule, cfg=CFG):  # type: ignore[no-untyped-def]
    return settle(sws_initial(theta0, 0.0, 0.0, cfg.nes.l)[None, :], sws_params(cfg, u, True)[None, :], rule)


# -- the bisection (S-1..S-3) on oracles with a known boundary -------------------------------------
def test_bisect_geometric_finds_a_known_boundary_to_one_percent() -> None:
    boundary = np.array([0.0123, 0.004, 0.05])
    lo, hi = bisect(lambda x: x > boundary, np.full(3, 1e-3), np.full(3, 0.1), 9)
    assert np.all(lo <= boundary) and np.all(hi >= boundary)
    assert np.all(hi / lo - 1 < 0.01)


def test_bisect_linear_for_speed_ends_either_direction() -> None:
    # the lower isola end: high above 14.3; the upper end: high below 27.6 (lo > hi is allowed)
    lo, hi = bisect(lambda u: (u > 14.3) & (u < 27.6), np.array([12.0, 32.0]), np.array([16.0, 24.0]), 6,
                    geometric=False)
    assert abs(hi[0] - 14.3) <= 4 / 2**6 and abs(hi[1] - 27.6) <= 8 / 2**6
    assert n_speed_steps(TargetRule()) == 5  # widest scan gap 8 m/s -> 0.25 m/s


# -- each target's definition on the model ----------------------------------------------------------
def test_targets_match_direct_runs_of_the_same_rule() -> None:
    r = compute_targets(CFG, [5.76e8], [9.0], 20.0, RULE)
    v = {k: float(a[0]) for k, a in r.values.items()}
    assert r.flags["low_exists"][0] and not r.flags["boa_censored"][0]
    # A_s is the Eq. 24 amplitude of the low run
    assert v["A_s"] == pytest.approx(float(_run(RULE.theta_low, 20.0, RULE).amplitude[0]), rel=1e-12)
    assert v["A_s"] < 0.2 * v["A_high"]
    # A_BOA: the boundary of the S-1..S-3 bisection: just inside ends low, the high bound ends high
    thr = max(RULE.a_floor, RULE.gap * v["A_s"])
    assert not is_high(_run(0.99 * v["A_BOA"], 20.0, RULE), thr, RULE)[0]
    step = (v["A_high"] / v["A_s"]) ** (1 / 2**RULE.n_bisect)
    assert is_high(_run(v["A_BOA"] * step * 1.001, 20.0, RULE), thr, RULE)[0]
    assert v["A_dis"] == pytest.approx(v["A_BOA"] - v["A_s"], rel=1e-12)
    # isola ends: no high attractor just below u_is,min / above u_is,max, one just inside
    assert v["u_is_min"] < 20.0 < v["u_is_max"]
    tol = 8.0 / 2 ** n_speed_steps(RULE)
    for u, expect in ((v["u_is_min"] - tol - 0.05, False), (v["u_is_min"] + 0.05, True),
                      (v["u_is_max"] - 0.05, True), (v["u_is_max"] + tol + 0.05, False)):
        assert bool(is_high(_run(RULE.theta_high, u, RULE), thr, RULE)[0]) is expect, u
    assert v["du_is"] == pytest.approx(v["u_is_max"] - v["u_is_min"])


def test_no_low_response_gives_zero_basin() -> None:
    # a very weak NES (ζ_s = 0.2, ω_s² = 1e6) does not suppress the LCO: ε ~ 1, A_BOA = A_dis = 0
    # (the "low" run starts at 0.03 rad, near the LCO, so that 8 s suffice)
    r = compute_targets(CFG, [1e6], [0.2], 20.0, replace(RULE, theta_low=0.03), which=("A_s",))
    assert not r.flags["low_exists"][0]
    assert r.values["epsilon"][0] > 0.5 and r.values["A_BOA"][0] == 0.0 and r.values["A_dis"][0] == 0.0


def test_critical_stiffness_uncertainty_bracket_is_one_percent() -> None:
    rule = TargetRule(t_end=20.0, window=5.0)
    row = critical_uncertainty(CFG, "delta_k_s", [20.0], rule, bracket=(0.0, 1e4))[0]
    assert row["found"]
    a, b = row["last_good"], row["first_bad"]
    assert 0 < a < b and (b - a) <= 0.01 * b
    ref = float(settle(sws_initial(rule.theta_high, 0, 0, CFG.nes.l)[None, :],
                       sws_params(CFG, 20.0, False)[None, :], rule).amplitude[0])
    eps = [float(_run(rule.theta_low, 20.0, rule, CFG.replace(**{"nes.delta_k_s": x})).amplitude[0]) / ref
           for x in (a, b)]
    assert eps[0] < rule.eps_good <= eps[1]


# -- engine: serial == Dask, resume, bad inputs -------------------------------------------------------
W2, ZS = np.array([3e8, 1.2e9]), np.array([3.0, 12.0])


def test_dask_two_workers_equals_serial() -> None:
    serial = target_maps(CFG, W2, ZS, 20.0, TINY, SweepEngine(serial=True, progress=False), tile_size=1)
    dask = target_maps(CFG, W2, ZS, 20.0, TINY, SweepEngine(workers=2, progress=False), tile_size=1)
    assert dask.tiles["computed"] == 4
    for k in MAP_VALUES:
        np.testing.assert_array_equal(serial.values[k], dask.values[k], err_msg=k)


def test_resume_after_interruption_recomputes_nothing_finished(tmp_path) -> None:  # type: ignore[no-untyped-def]
    full = target_maps(CFG, W2, ZS, 20.0, TINY, SweepEngine(serial=True, progress=False), tile_size=1)

    class Interrupt(Exception):
        pass

    eng = SweepEngine(serial=True, progress=False, cache_dir=tmp_path)
    orig = eng.map

    def interrupted(fn, tiles, desc="", on_result=None):  # type: ignore[no-untyped-def]
        def stop(i, v):  # type: ignore[no-untyped-def]
            if eng.stats["computed"] == 3:
                raise Interrupt
        return orig(fn, tiles, desc, stop)

    eng.map = interrupted  # type: ignore[method-assign]
    with pytest.raises(Interrupt):
        target_maps(CFG, W2, ZS, 20.0, TINY, eng, tile_size=1)
    assert len(list(tmp_path.glob("*.pkl"))) == 3
    again = SweepEngine(serial=True, progress=False, cache_dir=tmp_path, resume=True)
    res = target_maps(CFG, W2, ZS, 20.0, TINY, again, tile_size=1)
    assert again.stats == {"computed": 1, "cached": 3}
    for k in MAP_VALUES:
        np.testing.assert_array_equal(full.values[k], res.values[k], err_msg=k)
    # a changed input is a different tile
    assert tile_key("m:f", {"a": 1.0}) != tile_key("m:f", {"a": 1.0000001})


def test_bad_inputs_name_the_value() -> None:
    eng = SweepEngine(serial=True, progress=False)
    with pytest.raises(SweepError, match="omega_s2 grid is empty"):
        target_maps(CFG, np.array([]), ZS, 20.0, TINY, eng)
    with pytest.raises(SweepError, match=r"omega_s2 = -1 .*allowed > 0"):
        target_maps(CFG, np.array([-1.0, 5e8]), ZS, 20.0, TINY, eng)
    with pytest.raises(SweepError, match=r"zeta_s = -2 "):
        target_maps(CFG, W2, np.array([-2.0]), 20.0, TINY, eng)
    with pytest.raises(SweepError, match=r"'tcp://127\.0\.0\.1:9' is unreachable"):
        target_maps(CFG, W2, ZS, 20.0, TINY, SweepEngine(scheduler="tcp://127.0.0.1:9", connect_timeout=1.0,
                                                          progress=False))
    with pytest.raises(AnalysisError, match="omega_s2 = -3"):
        design_config(CFG, -3.0, 1.0)


def test_cli_bad_grid_exits_2(capsys, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from shimmy_ros.cli import main

    assert main(["nes-optimise", "--omega-s2=-1,5e8", "--serial", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "omega_s2 = -1" in err and "allowed > 0" in err and len(err.strip().splitlines()) == 1
    assert main(["basins", "--n", "1", "--serial", "--out", str(tmp_path)]) == 2
    assert "n = 1 is out of range" in capsys.readouterr().err


# -- basins ---------------------------------------------------------------------------------------------
def test_basin_section_is_point_symmetric_and_has_both_attractors() -> None:
    # the SWS with NES is odd (Fmf and F_NES odd): x0 -> -x0 gives -x(t), the same class
    kw: dict[str, Any] = {"box": ((-0.03, 0.03), (-0.6, 0.6)), "rule": TargetRule(t_end=6.0, window=2.0),
                          "rows_per_tile": 2, "boundary_rule": RULE}
    sec = basin_section(CFG, "theta_rate", 20.0, n=5, symmetric=False, check_every=2, **kw)
    h = sec.high
    assert not sec.mirrored and sec.step_check["n_points"] == 9
    np.testing.assert_array_equal(h, h[::-1, ::-1])
    np.testing.assert_array_equal(sec.amplitude, sec.amplitude[::-1, ::-1])  # bit for bit, not just the class
    assert 0.0 < sec.low_fraction < 1.0
    assert not h[2, 2]  # θ0 = θ'0 = 0 is the low response (at rest)
    assert math.isfinite(sec.A_BOA_1d) and sec.A_BOA_1d > sec.A_s
    # the default integrates the half θ0 <= 0 (3 of 5 rows) and mirrors it: the same section
    half = basin_section(CFG, "theta_rate", 20.0, n=5, check_every=2, **kw)
    assert half.mirrored and half.step_check["n_points"] == 2 * 3
    np.testing.assert_array_equal(half.high, sec.high)
    np.testing.assert_array_equal(half.amplitude, sec.amplitude)
    assert half.step_check["changed"] == 0 == sec.step_check["changed"]
    # an asymmetric box integrates every cell
    assert not basin_section(CFG, "theta_rate", 20.0, n=2, box=((-0.03, 0.02), (-0.6, 0.6)),
                             rule=TargetRule(t_end=2.0, window=1.0), boundary_rule=TINY).mirrored


def test_nes_study_grid_on_the_engine_equals_the_plain_grid() -> None:
    from shimmy_ros.analysis.nes_study import nes_grid
    from shimmy_ros.analysis.steady_state import SteadyStateRule

    rule = SteadyStateRule(t_end=4.0, t_step=4.0, window=2.0, t_extend=2.0, max_extend=0)
    plain = nes_grid(CFG, W2, ZS, 20.0, (1e-3, 0.05), rule, progress=False)
    tiled = nes_grid(CFG, W2, ZS, 20.0, (1e-3, 0.05), rule, progress=False,
                     engine=SweepEngine(serial=True, progress=False))
    np.testing.assert_array_equal(plain.amplitude, tiled.amplitude)
    np.testing.assert_array_equal(plain.kind, tiled.kind)
    with pytest.raises(SweepError, match="NES grid is empty"):
        nes_grid(CFG, [], ZS, 20.0, (1e-3,), rule, progress=False)


def test_boa_curve_at_every_speed() -> None:
    from shimmy_ros.analysis.targets import boa_curve

    rows = boa_curve(CFG, [8.0, 20.0], RULE)
    slow, mid = rows
    # 8 m/s: below the Hopf band, everything decays: the low response (rest) attracts the whole
    # θ range tried (censored at theta_high); 20 m/s: a finite basin between A_s and the high LCO
    assert slow["low_exists"] and slow["boa_censored"] and slow["A_BOA"] == RULE.theta_high
    assert mid["low_exists"] and not mid["boa_censored"] and mid["A_s"] < mid["A_BOA"] < mid["A_high"]


# -- the isola from the continuation beside the brute-force isola ----------------------------------
def test_isola_comparison_summary_counts_and_leaves_censored_ends_out() -> None:
    from shimmy_ros.analysis.nes_optimise import IsolaComparison, isola_summary_text

    nan = float("nan")
    cont = {"u_is_min": np.array([[12.65, 14.4, nan]]), "u_is_max": np.array([[29.39, 22.7, nan]])}
    bf = {"u_is_min": np.array([[12.875, 12.0, 13.0]]), "u_is_max": np.array([[29.25, 28.9, 28.0]]),
          "u_min_censored": np.array([[0.0, 1.0, 0.0]]), "u_max_censored": np.array([[0.0, 0.0, 0.0]])}
    s = IsolaComparison(np.array([5e8]), np.array([3.0, 9.0, 15.0]), cont, bf, 0.25, (20.0,)).summary()
    assert (s["both"], s["continuation_only"], s["bruteforce_only"], s["neither"]) == (2, 0, 1, 0)
    assert s["u_is_min"]["n_compared"] == 1 and s["u_is_min"]["n_censored"] == 1  # 12.0 is the scan edge
    assert s["u_is_min"]["max_abs_diff"] == pytest.approx(0.225)
    assert s["u_is_max"]["n_compared"] == 2 and s["u_is_max"]["max_abs_diff"] == pytest.approx(6.2)
    assert s["u_is_max"]["n_within_u_tol"] == 1
    text = isola_summary_text(s)  # the line of the command's output and of the report
    assert text.startswith("both find it at 2, continuation only 0, brute force only 1, neither 0;")
    assert "u_is_max: max difference 6.2 m/s, 1 of 2 within 0.25 m/s" in text


def test_isola_map_bad_sub_grid_names_the_value() -> None:
    from shimmy_ros.analysis.nes_optimise import isola_map

    maps = target_maps(CFG, np.array([5.76e8]), np.array([9.0]), 20.0, TINY)
    with pytest.raises(SweepError, match="every = 0 is out of range"):
        isola_map(CFG, maps, every=0)


LONG = os.environ.get("SHIMMY_LONG_TESTS") == "1"


@pytest.mark.skipif(not LONG, reason="SHIMMY_LONG_TESTS=1 runs the SWS+NES continuation (minutes)")
def test_isola_continuation_against_brute_force_at_the_default_design() -> None:
    """Where both find the isola, the brute-force speed range (high run from θ0 = 0.1 rad) lies inside
    the continuation's closed branches within u_tol, and the gap at the upper end is the brute
    force's transient rule: beyond its end a stable orbit of the outer branch exists, a run started
    on it stays on it, and the brute-force start reaches it too — after minutes, not within the
    rule's 30 s (there it is still decaying, so the rule finds no high attractor)."""
    from shimmy_ros.analysis import continuation as ct
    from shimmy_ros.analysis.targets import isola_continuation, isola_probe_speeds
    from shimmy_ros.core.integrate import batch_sws

    rule = TargetRule()
    bf = compute_targets(CFG, [5.76e8], [9.0], 20.0, rule)
    lo, hi = float(bf.values["u_is_min"][0]), float(bf.values["u_is_max"][0])
    r = isola_continuation(design_config(CFG, 5.76e8, 9.0), isola_probe_speeds(rule, 20.0), (rule.theta_high,))
    assert r["n_closed"] >= 1
    assert r["u_is_min"] - rule.u_tol <= lo and hi <= r["u_is_max"] + rule.u_tol
    assert r["u_stable_max"] > hi + rule.u_tol  # a stable large orbit exists beyond the brute-force end
    brs = ct.continue_cycles(CFG, True, (3.0, 60.0), seeds=[28.0], seed_theta0=(0.1,), from_hopf=False, ds_max=0.06)
    b = max(ct.closed_branches(brs), key=lambda q: q.u_range[1])
    m = b.stable & (b.u > hi + 0.2) & (b.u < r["u_is_max"] - 0.05)
    assert np.any(m)
    i = int(np.nonzero(m)[0][0])
    u = float(b.u[i])
    p = np.array([sws_params(CFG, u, True)] * 2)
    x0 = np.array([b.x0[i], sws_initial(rule.theta_high, 0.0, 0.0, CFG.nes.l)])
    res = batch_sws(x0, p, rule.dt, 240.0, rule.window)
    assert res.amplitude[0] == pytest.approx(b.amp_steer_angle[i], rel=0.02)  # stays on the stable orbit
    assert res.amplitude[1] == pytest.approx(b.amp_steer_angle[i], rel=0.03)  # the brute-force start, late
    st = settle(x0[1:], p[1:], rule)
    assert not is_high(st, max(rule.a_floor, rule.gap * float(bf.values["A_s"][0])), rule)[0]  # 30 s: decaying
