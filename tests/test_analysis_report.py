"""Figures and the report (no ROS): every figure is written, the report's numbers are the
computed ones (not typed in), and the paper's values stand next to them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shimmy_ros.analysis.report import ReportSettings, build_report
from shimmy_ros.analysis.timeseries import poincare_section, spectrum, stroboscopic, sws_energy, sws_history
from shimmy_ros.core.params import default_config
from shimmy_ros.core.stability import hopf_points


def test_spectrum_poincare_energy_on_known_signals() -> None:
    t = np.arange(0, 20, 1e-3)
    x = 0.03 * np.sin(2 * np.pi * 6.0 * t)
    f, X = spectrum(x, 1e-3)
    k = int(np.argmax(X))
    assert f[k] == pytest.approx(6.0, abs=0.05) and X[k] == pytest.approx(0.03, rel=0.05)
    st = np.column_stack([x, np.gradient(x, t)])
    tc, xc = poincare_section(t, st)
    assert len(tc) == pytest.approx(120, abs=1) and np.allclose(xc[:, 0], 0.03, rtol=5e-4)
    _, xs = stroboscopic(t, st)  # one point per period: a periodic response is a single point
    assert np.ptp(xs[:, 0]) < 2e-3 and np.ptp(xs[:, 1]) < 0.02
    h = sws_history(default_config(), 20.0, 1e-3, True, t_end=5.0, record_dt=5e-4)
    e = sws_energy(h)  # Fig. 8 bookkeeping closes: d/dt E = P_tyre − P_dampers
    assert np.max(np.abs(e.residual)) < 1e-3 * np.max(e.E_total) + 1e-9


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("report")
    return build_report(default_config(), out, ReportSettings.quick(), progress=False)


def test_report_files_and_figures(report) -> None:  # type: ignore[no-untyped-def]
    assert report.path.exists()
    assert len(report.figures) == 10
    for f in report.figures:
        assert f.stat().st_size > 10_000 and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
        assert f"({f.name})" in report.path.read_text()
    for name in ("bifurcation_sws.csv", "bifurcation_fvm.json", "nes_grid.csv", "robustness.json", "report.json"):
        assert (report.path.parent / name).exists()
    md = report.path.read_text()
    assert "## Global dynamics: limit-cycle continuation" in md and "## NES design against the global dynamics" in md


def test_report_numbers_are_computed(report) -> None:  # type: ignore[no-untyped-def]
    md = report.path.read_text()
    cfg = default_config()
    h = hopf_points(cfg, "sws")
    assert f"| SWS without NES | {h[0].speed:.2f} m/s, {h[0].frequency:.2f} Hz | {h[1].speed:.2f} m/s" in md
    assert "14 / 33 m/s" in md and "0.09" in md and "1750" in md
    num = json.loads((report.path.parent / "report.json").read_text())
    assert num["calibration"]["mu_Fz"] == pytest.approx(cfg.tyre.mu * cfg.tyre.F_z)
    assert num["calibration"]["is_default_lsq"] is True
    e = num["eps_u20"]
    assert 0.0 < e["low"] < 0.1 and e["high"] > 0.8 and e["n_solutions"] == 2
    assert f"**{e['low']:.3f}**" in md
    v = num["vehicle"]
    assert v["no_nes"]["amp_FL"] > v["no_nes"]["amp_RL"]  # the model's front/rear finding ...
    assert "Deviation: with the static wheel loads" in md  # ... reported as a deviation from Sect. 4.2


def test_report_changes_with_the_configuration(tmp_path: Path) -> None:
    cfg = default_config().replace(**{"tyre.mu": 0.55})
    s = ReportSettings.quick()
    s.speeds, s.theta0s, s.vehicle_speeds, s.basin_iterations = (20.0,), (1e-3,), (20.0,), 0
    s.omega_s2, s.zeta_s = (5.76e8,), (9.0,)
    rep = build_report(cfg, tmp_path, s, progress=False)
    md = rep.path.read_text()
    assert "**Not** the default least-squares calibration" in md
    assert f"{hopf_points(cfg, 'sws')[0].speed:.2f} m/s" in md


def test_report_global_dynamics_sections(tmp_path: Path) -> None:
    """The continuation and NES-design sections: filled from (tiny) outputs of `shimmy continuation`,
    and naming the commands that make them where those are missing."""
    from shimmy_ros.analysis.continuation import Attractor, Branch, SpecialPoint, write_outputs
    from shimmy_ros.analysis.continuation_cmd import attractor_table
    from shimmy_ros.analysis.report import _global_sections

    missing = "\n".join(_global_sections({"continuation": tmp_path / "c", "nes_optimise": tmp_path / "n",
                                          "basins": tmp_path / "b"}))
    assert "## Global dynamics: limit-cycle continuation" in missing and "## NES design" in missing
    for cmd in ("shimmy continuation", "shimmy nes-optimise", "shimmy basins"):
        assert cmd in missing, cmd
    # a tiny closed branch (isola) with two folds and a Hopf-born branch with l1 and an NS point
    u = np.array([15.0, 18.0, 22.0, 18.0, 15.0])
    mu = np.ones((5, 3), dtype=complex)
    iso = Branch("sws_nes", "seed@16", u, np.full(5, 0.17), np.array([0.05, 0.06, 0.07, 0.08, 0.05]),
                 np.full(5, 1e-3), mu, np.array([False, False, True, True, True]), np.zeros((5, 3)),
                 [SpecialPoint("fold", 14.7112, 0.17, 0.06, [1, 1], 0), SpecialPoint("fold", 22.1953, 0.17, 0.07,
                                                                                   [1, 1], 2)],
                 closed=True)
    low = Branch("sws_nes", "hopf@13.5", np.array([13.5, 20.0]), np.full(2, 0.16), np.array([1e-4, 3e-3]),
                 np.full(2, 1e-4), mu[:2], np.array([True, False]), np.zeros((2, 3)),
                 [SpecialPoint("hopf", 13.5152, 0.16, 0.0, [1, 1], 0, {"l1": -0.249, "criticality": "supercritical"}),
                  SpecialPoint("NS", 14.929, 0.16, 1e-3, [1, 1], 0, {"angle_rad": 0.416})], ends=("hopf", "hopf"))
    c = tmp_path / "c"
    write_outputs([low, iso], c, "continuation_sws_nes")
    attractor_table([Attractor(20.0, 1e-3, "quasi-periodic", 40, 0.3, 0.16, 0.003, 0, np.zeros(5)),
                     Attractor(20.0, 0.1, "periodic", 40, 0.0, 0.17, 0.07, 1, np.zeros(5))]
                    ).to_csv(c / "attractors_sws_nes.csv")
    md = "\n".join(_global_sections({"continuation": c, "nes_optimise": tmp_path / "n", "basins": tmp_path / "b"}))
    assert "fold 14.7112" in md and "fold 22.1953" in md and "yes (isola)" in md
    assert "hopf 13.5152 (l1 = -0.249, supercritical)" in md and "NS 14.9290" in md
    assert "15.00–22.00" in md  # stable part of the isola, from the points (not the whole range)
    assert "**quasi-periodic** at 20 m/s" in md and "**periodic** at 20 m/s" in md
    assert "14 / 33 m/s" in md  # the paper's numbers beside ours
    assert "No continuation results" not in md
