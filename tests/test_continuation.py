"""Periodic-orbit continuation (analysis/continuation.py, core/shooting.py) and the NES damping law.

Fast by default (< 30 s once the kernels are compiled); the SWS+NES isola checks run with
SHIMMY_LONG_TESTS=1 (a few minutes)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from shimmy_ros.analysis import continuation as ct
from shimmy_ros.core import reference as ref
from shimmy_ros.core import shooting as sh
from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.integrate import batch_sws
from shimmy_ros.core.model import P_U, sws_initial, sws_params, sws_rhs
from shimmy_ros.core.params import default_config
from shimmy_ros.core.stability import numerical_jacobian

LONG = os.environ.get("SHIMMY_LONG_TESTS") == "1"
RNG = np.random.default_rng(7)
PQ = {"nes.damping_law": "piecewise_quadratic", "nes.C_2": 2e5, "nes.e_0": 0.005}


@pytest.fixture(scope="module")
def cfg():  # type: ignore[no-untyped-def]
    return default_config()


@pytest.fixture(scope="module")
def sws_branches(cfg):  # type: ignore[no-untyped-def]
    return ct.continue_cycles(cfg, False, (5.0, 45.0), seeds=None)


# --- the analytic case: Hopf normal form with a quintic term (Bautin) --------------------------
def _bautin_branch(b: float = 1.0, omega: float = 2.0) -> ct.Branch:
    s = ct.bautin_system(omega, b)
    Y0, t0 = ct._hopf_start(s, 0.0, 0.05)
    return ct._continue(s, Y0 + 0.02 * t0, t0, (-1.0, 1.0), 0.02, 1e-6, 0.05, 200, "hopf@0", 1e-3, [0.0],
                        close_loop=False)


def test_bautin_orbits_periods_multipliers_and_fold_are_exact() -> None:
    b, om = 1.0, 2.0
    br = _bautin_branch(b, om)
    rho = br.amp_steer_angle**2  # r² of the circle (amplitude of x = r)
    np.testing.assert_allclose(br.u, rho**2 - b * rho, atol=2e-7)  # λ = ρ² − bρ
    np.testing.assert_allclose(br.period, 2 * math.pi / om, rtol=1e-9)
    np.testing.assert_allclose(np.abs(br.multipliers[:, 0] - 1.0), 0.0, atol=1e-9)  # trivial multiplier
    mu = np.real(br.multipliers[:, 1])
    np.testing.assert_allclose(mu, np.exp(br.period * (2 * b * rho - 4 * rho**2)), rtol=1e-6)
    folds = br.folds()
    assert len(folds) == 1
    assert folds[0].u == pytest.approx(-b * b / 4, abs=1e-7)  # fold of cycles at λ = −b²/4
    assert folds[0].amp_steer_angle == pytest.approx(math.sqrt(b / 2), rel=1e-5)
    assert list(br.stable[rho > b / 2 + 0.01]) == [True] * int(np.sum(rho > b / 2 + 0.01))
    assert not np.any(br.stable[rho < b / 2 - 0.01])


@pytest.mark.parametrize("b", [1.0, -0.5])
def test_bautin_lyapunov_coefficient_sign_and_square_root_law(b: float) -> None:
    s = ct.bautin_system(2.0, b)
    r = ct.lyapunov_coefficient(s, 0.0)
    assert (r["l1"] > 0) == (b > 0)
    assert r["criticality"] == ("subcritical" if b > 0 else "supercritical")
    assert r["sqrt_law_coefficient"] == pytest.approx(-1.0 / b, rel=1e-4)  # r² = −λ/b near λ = 0


def test_bautin_fold_where_brute_force_jumps() -> None:
    """Direct runs from r = 1 decay to rest below the fold and stay on the cycle above it."""
    s = ct.bautin_system(2.0, 1.0)
    lam = np.arange(-0.40, -0.10, 0.02)
    final = []
    for la in lam:
        orb = np.zeros((4001, 2))
        sh.flow(s.sys_id, np.array([1.0, 0.0]), np.array([la, 2.0, 1.0]), 200.0, 4000, orb)
        final.append(math.hypot(*orb[-1]))
    on = np.array(final) > 0.3
    k = int(np.argmax(on))  # first grid value that stays oscillating
    assert not on[:k].any() and on[k:].all()
    fold = _bautin_branch().folds()[0].u
    assert lam[k - 1] < fold <= lam[k]


# --- the SWS without NES --------------------------------------------------------------------
def test_sws_branch_hopf_to_hopf(cfg, sws_branches) -> None:  # type: ignore[no-untyped-def]
    assert len(sws_branches) == 1
    br = sws_branches[0]
    assert br.ends[1] == "hopf" and len(br) >= 100
    hopf = [s for s in br.special if s.type == "hopf"]
    assert len(hopf) == 2 and all(s.info["criticality"] == "supercritical" for s in hopf)
    assert np.all(br.stable)
    np.testing.assert_allclose(np.abs(br.multipliers[:, 0] - 1.0), 0.0, atol=1e-8)


def test_sws_square_root_law_near_hopf(sws_branches) -> None:  # type: ignore[no-untyped-def]
    br = sws_branches[0]
    h = br.special[0]
    m = (br.amp_steer_angle < 0.012) & (np.abs(br.u - h.u) < 0.5)
    assert np.sum(m) >= 3
    ratio = br.amp_steer_angle[m] ** 2 / (br.u[m] - h.u)
    np.testing.assert_allclose(ratio, h.info["sqrt_law_coefficient"], rtol=0.06)


def test_sws_stable_branch_matches_brute_force(cfg, sws_branches) -> None:  # type: ignore[no-untyped-def]
    br = sws_branches[0]
    us = np.array([16.0, 20.0, 26.0])
    res = batch_sws(np.array([sws_initial(0.05, 0.0, 0.0, cfg.nes.l)] * 3),
                    np.array([sws_params(cfg, float(u), False) for u in us]), 5e-4, 60.0, 5.0)
    for u, a_bf in zip(us, res.amplitude, strict=True):
        order = np.argsort(br.u)
        a = np.interp(u, br.u[order], br.amp_steer_angle[order])
        assert a == pytest.approx(a_bf, rel=0.01), u


def test_multipliers_match_finite_difference_monodromy(cfg, sws_branches) -> None:  # type: ignore[no-untyped-def]
    br = sws_branches[0]
    i = len(br) // 3
    s = ct.sws_system(cfg, False)
    x0, T, u = br.x0[i], br.period[i], br.u[i]
    n = s.steps(T)
    p = s.with_par(u)

    def phi(x: np.ndarray) -> np.ndarray:
        orb = np.zeros((n + 1, 3))
        sh.flow(s.sys_id, x, p, T, n, orb)
        return orb[-1]

    M_fd = numerical_jacobian(phi, x0, 1e-6)
    xT, M, z = np.empty(3), np.empty((3, 3)), np.empty(3)
    sh.flow_variational(s.sys_id, x0, p, T, n, P_U, xT, M, z, np.zeros((0, 3)))
    np.testing.assert_allclose(M, M_fd, atol=1e-6 * np.max(np.abs(M)))
    mu_fd = np.sort_complex(np.linalg.eigvals(M_fd))
    np.testing.assert_allclose(mu_fd, np.sort_complex(br.multipliers[i]), atol=1e-5)


@pytest.mark.parametrize("nes,law", [(False, {}), (True, {}), (True, PQ)])
def test_analytic_jacobians_match_finite_differences(cfg, nes, law) -> None:  # type: ignore[no-untyped-def]
    c = cfg.replace(**law)
    s = ct.sws_system(c, nes, 20.0)
    for _ in range(5):
        x = RNG.normal(size=s.dim) * s.scale * 0.5
        np.testing.assert_allclose(s.jac(x, 20.0), numerical_jacobian(lambda v: s.f(v, 20.0), x, 1e-7),
                                   rtol=1e-5, atol=1e-5)


# --- the NES damping law ----------------------------------------------------------------------
def test_piecewise_quadratic_damping_compiled_equals_reference(cfg) -> None:  # type: ignore[no-untyped-def]
    c = cfg.replace(**PQ)
    p = sws_params(c, 20.0, True)
    f_ref = ref.sws_rhs(c, 20.0, True)
    out = np.empty(5)
    big = 0
    for _ in range(50):
        x = RNG.normal(size=5) * np.array([0.05, 2.0, 0.05, 0.02, 1.0])
        sws_rhs(x, p, out)
        np.testing.assert_allclose(out, f_ref(0.0, x), rtol=1e-12, atol=1e-12)
        big += abs(x[3] - c.nes.l * x[0]) > c.nes.e_0
    assert big > 10  # the quadratic part was exercised
    lin = sws_params(cfg, 20.0, True)
    x = np.array([0.0, 0.0, 0.0, 0.002, 0.5])  # |e_y| < e_0: both laws agree
    a, b = np.empty(5), np.empty(5)
    sws_rhs(x, p, a)
    sws_rhs(x, lin, b)
    np.testing.assert_array_equal(a, b)


def test_damping_law_key_is_validated(cfg) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigError, match="nes.damping_law"):
        cfg.replace(**{"nes.damping_law": "cubic"})
    with pytest.raises(ConfigError, match="nes.C_2"):
        cfg.replace(**{"nes.C_2": -1.0})


# --- Poincaré classification -------------------------------------------------------------------
def test_poincare_tells_periodic_from_quasi_periodic() -> None:
    dt = 1e-3
    t = np.arange(0, 20, dt)
    per = np.column_stack((0.05 * np.cos(6 * t), -0.3 * np.sin(6 * t)))
    a = ct.poincare_classify(per, dt, 20.0, 0.1)
    assert a.kind == "periodic" and a.period_k == 1 and a.period == pytest.approx(2 * math.pi / 6, rel=1e-4)
    env = 1 + 0.3 * np.cos(math.sqrt(2) * t)
    qp = np.column_stack((0.05 * env * np.cos(6 * t), np.gradient(0.05 * env * np.cos(6 * t), dt)))
    assert ct.poincare_classify(qp, dt, 20.0, 0.1).kind == "quasi-periodic"
    decay = np.exp(-0.05 * t)
    tr = np.column_stack((0.05 * decay * np.cos(6 * t), np.gradient(0.05 * decay * np.cos(6 * t), dt)))
    assert ct.poincare_classify(tr, dt, 20.0, 0.1).kind == "transient"


# --- bad inputs ------------------------------------------------------------------------------
def test_bad_inputs_name_the_value(cfg) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ct.ContinuationError, match=r"u_range = \(20.0, 20.0\) is empty"):
        ct.continue_cycles(cfg, False, (20.0, 20.0), seeds=None)
    with pytest.raises(ct.ContinuationError, match="nan"):
        ct.continue_cycles(cfg, False, (float("nan"), 30.0), seeds=None)
    with pytest.raises(ct.ContinuationError, match="seed speed 50.0 is outside"):
        ct.continue_cycles(cfg, False, (10.0, 30.0), seeds=[50.0])
    with pytest.raises(ConfigError, match=r"nes.omega_s = -1"):
        cfg.replace(**{"nes.omega_s": -1.0})
    with pytest.raises(ConfigError, match=r"nes.K_NES = -5"):
        cfg.replace(**{"nes.K_NES": -5.0})


def test_cli_bad_range_exit_2(capsys) -> None:  # type: ignore[no-untyped-def]
    from shimmy_ros.cli import main

    assert main(["continuation", "--u-min", "30", "--u-max", "20", "--bf-speeds", "none", "--seeds", "none"]) == 2
    err = capsys.readouterr().err
    assert "u_range = (30.0, 20.0)" in err and len(err.strip().splitlines()) == 1


# --- SWS + NES (long) -----------------------------------------------------------------------
@pytest.mark.skipif(not LONG, reason="SHIMMY_LONG_TESTS=1 runs the NES isola checks")
def test_nes_isola_stable_part_matches_brute_force(cfg) -> None:  # type: ignore[no-untyped-def]
    brs = ct.continue_cycles(cfg, True, (5.0, 45.0), seeds=[16.0], seed_theta0=(0.1,), from_hopf=False)
    loops = ct.closed_branches(brs)
    assert loops
    u_lo, u_hi = ct.branch_extremes(loops[0])
    assert 10.0 < u_lo < u_hi < 35.0
    b = loops[0]
    res = batch_sws(np.array([sws_initial(0.1, 0.0, 0.0, cfg.nes.l)]), np.array([sws_params(cfg, 18.0, True)]),
                    5e-4, 60.0, 5.0)
    m = b.stable & (np.abs(b.u - 18.0) < 0.3)
    assert np.any(m)
    assert np.min(np.abs(b.amp_steer_angle[m] / res.amplitude[0] - 1)) < 0.01


@pytest.mark.parametrize("name,nes", [("sws3", False), ("sws5", True)])
def test_parameter_derivative_matches_finite_difference(cfg, name, nes) -> None:  # type: ignore[no-untyped-def]
    s = ct.sws_system(cfg, nes, 20.0)
    d = s.dim
    for _ in range(3):
        x = RNG.normal(size=d) * s.scale
        out = np.empty(d)
        sh._fp(s.sys_id, x, s.p, P_U, s.p.copy(), np.empty(d), np.empty(d), out)
        fd = (s.f(x, 20.0 + 1e-5) - s.f(x, 20.0 - 1e-5)) / 2e-5
        np.testing.assert_allclose(out, fd, rtol=1e-6, atol=1e-8)


def test_cli_compare_damping_bad_values_exit_2(capsys) -> None:  # type: ignore[no-untyped-def]
    from shimmy_ros.cli import main

    assert main(["continuation", "--compare-damping", "0,-5", "--bf-speeds", "none"]) == 2
    assert "--compare-damping = '0,-5'" in capsys.readouterr().err
    assert main(["continuation", "--compare-damping", "0", "--e0", "2", "--bf-speeds", "none"]) == 2
    assert "--e0 = 2.0 is out of range" in capsys.readouterr().err


@pytest.mark.skipif(not LONG, reason="SHIMMY_LONG_TESTS=1 runs the NES isola checks")
def test_branch_points_at_the_outer_isola_ends_and_the_symmetric_branch(cfg) -> None:  # type: ignore[no-untyped-def]
    """The outer closed branch (seeded at 28 m/s) is a pair of mirror-image orbits: its speed extremes
    are branch points of cycles (BP: t_u turns, no multiplier crosses +1) on a symmetric orbit;
    switching there traces the symmetric branch, whose orbits are their own mirror image and which
    reaches beyond the pair's ends (its own folds)."""
    brs = ct.continue_cycles(cfg, True, (3.0, 60.0), seeds=[28.0], seed_theta0=(0.1,), from_hopf=False,
                             ds_max=0.06, switch_branch_points=True)
    pair = [b for b in brs if b.origin.startswith("seed@")]
    sym = [b for b in brs if b.origin.startswith("bp@")]
    assert len(pair) == 1 and pair[0].closed and len(sym) == 1 and sym[0].closed
    lo, hi = ct.branch_extremes(pair[0])
    bps = [s for s in pair[0].special if s.type == "BP"]
    assert len(bps) == 2 and all(any(abs(s.u - e) <= 0.01 for s in bps) for e in (lo, hi))
    assert all(s.info["symmetry_defect"] < 1e-2 for s in bps)
    assert not any(s.type == "NS" and any(abs(s.u - b.u) < 0.01 for b in bps) for s in pair[0].special)
    s5 = ct.sws_system(cfg, True)
    i = len(pair[0]) // 4
    assert ct.symmetry_defect(s5, pair[0].x0[i], pair[0].period[i], pair[0].u[i]) > 1e-2  # asymmetric
    j = len(sym[0]) // 3
    assert ct.symmetry_defect(s5, sym[0].x0[j], sym[0].period[j], sym[0].u[j]) < 1e-5  # symmetric
    s_lo, s_hi = ct.branch_extremes(sym[0])
    assert s_lo < lo - 0.01 and s_hi > hi + 0.01
