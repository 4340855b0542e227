"""Physics against physics: compiled kernels vs reference, energy, convergence, limits."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from shimmy_ros.core import model as md
from shimmy_ros.core import reference as ref
from shimmy_ros.core.energy import energy_balance_residual, energy_terms
from shimmy_ros.core.integrate import (
    StepStatus,
    VehicleStepper,
    batch_sws,
    integrate_fvm,
    integrate_sws,
    rk4_fvm_steps,
)
from shimmy_ros.core.params import Config, default_config

RNG = np.random.default_rng(1234)


def cfg_variant() -> Config:
    """Non-default values everywhere so that no term can hide behind a zero."""
    return default_config().replace(**{
        "nes.delta_k_s": 300.0, "nes.delta_zeta_s": 1.5, "tyre.moment_arm": "e+R*gamma",
        "vehicle.wheel_loads": "static", "nes.enabled": [True, False, True, True]})


def random_sws_state() -> np.ndarray:
    return RNG.normal(size=5) * np.array([0.05, 0.5, 0.05, 0.02, 0.3])


def test_magic_formula_slope_and_shape() -> None:
    c = default_config()
    mufz = c.tyre.mu * c.tyre.F_z
    h = 1e-7
    slope = (md.magic_formula(h, mufz, 13.0, 1.2, -1.0) - md.magic_formula(-h, mufz, 13.0, 1.2, -1.0)) / (2 * h)
    assert slope == pytest.approx(c.tyre.cornering_stiffness, rel=1e-6)  # K_y = mu F_z B C
    # saturates at mu F_z and is odd
    a = np.linspace(-1, 1, 201)
    f = np.array([md.magic_formula(x, mufz, 13.0, 1.2, -1.0) for x in a])
    assert np.max(np.abs(f)) <= mufz * (1 + 1e-12)
    np.testing.assert_allclose(f, -f[::-1], atol=1e-9)


@pytest.mark.parametrize("nes", [True, False])
def test_compiled_sws_rhs_equals_reference(nes: bool) -> None:
    c = cfg_variant()
    for u in (5.0, 20.0, 40.0):
        p = md.sws_params(c, u, nes=nes, delta_ref=0.01)
        f = ref.sws_rhs(c, u, nes=nes, delta_ref=0.01)
        for _ in range(20):
            x = random_sws_state()
            out = np.zeros(5)
            md.sws_rhs(x, p, out)
            np.testing.assert_allclose(out, f(0.0, x), rtol=1e-13, atol=1e-12)


def test_compiled_fvm_rhs_equals_reference() -> None:
    c = cfg_variant()
    dref = (0.01, -0.02, 0.0, 0.005)
    p = md.fvm_params(c, 22.0, delta_ref=dref)
    f = ref.fvm_rhs(c, 22.0, delta_ref=dref)
    for _ in range(20):
        x = RNG.normal(size=25) * 0.05
        out = np.zeros(25)
        md.fvm_rhs(x, p, out)
        np.testing.assert_allclose(out, f(0.0, x), rtol=1e-13, atol=1e-12)


def test_power_balance_identity_to_round_off() -> None:
    """dE/dt = grad E . f(x) equals P_tyre - P_wheel - P_nes at any state, to round-off."""
    c = cfg_variant()
    u = 20.0
    w, n = c.wheel, c.nes
    f = ref.sws_rhs(c, u, nes=True)
    for _ in range(50):
        x = random_sws_state()
        th, thd, _al, y, yd = x
        d = f(0.0, x)
        ey, eyd = y - n.l * th, yd - n.l * thd
        dEdt = (w.J_w * thd * d[1] + w.k_total * th * thd + n.m_s * yd * d[4]
                + (n.K_NES * ey**3 + n.m_s * n.delta_k_s * ey) * eyd)
        e = energy_terms(c, u, x)
        net = (e.P_tyre - e.P_wheel_damper - e.P_nes_damper)[0]
        scale = abs(w.J_w * thd * d[1]) + abs(e.P_tyre[0]) + abs(e.P_wheel_damper[0]) + abs(e.P_nes_damper[0])
        assert abs(dEdt - net) <= 1e-12 * scale


def test_energy_balance_without_tyre_closes_and_nes_never_injects() -> None:
    c = default_config()
    notyre = dataclasses.replace(c, tyre=dataclasses.replace(c.tyre, mu=0.0))
    u = 20.0
    f = ref.sws_rhs(notyre, u, nes=True)
    x0 = md.sws_initial(0.05, 0.0, 0.004, c.nes.l)
    sol = solve_ivp(f, (0, 2.0), x0, method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)
    t = np.linspace(0, 2.0, 40001)
    X = sol.sol(t).T
    res = energy_balance_residual(notyre, u, t, X, nes=True)
    E0 = energy_terms(notyre, u, X[:1]).E_total[0]
    assert np.max(np.abs(res)) / E0 < 1e-7  # trapezoid error of the dissipation integral dominates
    e = energy_terms(notyre, u, X)
    assert np.all(e.P_nes_damper >= 0.0)
    assert np.all(np.diff(e.E_total) <= 1e-12 * E0)  # no tyre: energy only decreases
    # with every damper removed the energy is conserved to the solver's accuracy
    cons = dataclasses.replace(notyre, wheel=dataclasses.replace(c.wheel, C_w=0.0, J_wy=0.0),
                               nes=dataclasses.replace(c.nes, C_NES=0.0))
    sol = solve_ivp(ref.sws_rhs(cons, u), (0, 1.0), x0, method="DOP853", rtol=1e-12, atol=1e-14)
    E = energy_terms(cons, u, sol.y.T).E_total
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-9


def test_printed_nes_sign_would_inject_energy() -> None:
    """The paper's printed -F_NES l (Eq. 17) makes energy rise; ours closes (docs/model.md, correction 5)."""
    c = default_config()
    cons = dataclasses.replace(c, tyre=dataclasses.replace(c.tyre, mu=0.0),
                               wheel=dataclasses.replace(c.wheel, C_w=0.0, J_wy=0.0),
                               nes=dataclasses.replace(c.nes, K_NES=0.0))
    x0 = md.sws_initial(0.05, 0.0, 0.0, c.nes.l)
    good = ref.sws_rhs(cons, 20.0)

    def printed(t: float, x: np.ndarray) -> np.ndarray:
        d = good(t, x)
        fn = cons.nes.C_NES * (x[4] - cons.nes.l * x[1])
        d[1] -= 2 * cons.nes.l * fn / cons.wheel.J_w  # flip the sign of the NES moment
        return d

    for rhs, rises in ((good, False), (printed, True)):
        sol = solve_ivp(rhs, (0, 1.0), x0, rtol=1e-10, atol=1e-12)
        E = energy_terms(cons, 20.0, sol.y.T).E_total
        assert (E[-1] > 1.05 * E[0]) == rises


def test_compiled_rk4_equals_python_rk4_to_round_off() -> None:
    c = cfg_variant()
    p = md.fvm_params(c, 20.0)
    x0 = RNG.normal(size=25) * 0.02
    x = x0.copy()
    st, n = rk4_fvm_steps(x, p, 5e-4, 400, 1.5)
    assert st == 0 and n == 400
    xr = ref.rk4_reference(ref.fvm_rhs(c, 20.0), x0, 5e-4, 400)
    np.testing.assert_allclose(x, xr, rtol=1e-12, atol=1e-14)
    xs = md.sws_initial(0.03, 0.1, 0.002)
    _, h, st = integrate_sws(xs, md.sws_params(c, 20.0), 5e-4, 0.2)
    np.testing.assert_allclose(h[-1], ref.rk4_reference(ref.sws_rhs(c, 20.0), xs, 5e-4, 400), rtol=1e-12,
                               atol=1e-14)


def test_rk4_converges_at_fourth_order() -> None:
    c = default_config()
    u, T = 20.0, 0.5
    x0 = md.sws_initial(0.03, 0.0, 0.003, c.nes.l)
    exact = solve_ivp(ref.sws_rhs(c, u), (0, T), x0, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
    errs = []
    dts = [2e-3, 1e-3, 5e-4, 2.5e-4]
    for dt in dts:
        _, h, _ = integrate_sws(x0, md.sws_params(c, u), dt, T, record_dt=T)
        errs.append(np.max(np.abs(h[-1] - exact) / np.array([0.03, 1.0, 0.03, 0.01, 0.3])))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.6) and np.all(orders < 4.6), orders


def test_batched_equals_single_runs() -> None:
    c = default_config()
    us = np.array([15.0, 20.0, 25.0, 31.0])
    th0 = np.array([0.001, 0.05, 0.01, 0.2])
    X0 = np.array([md.sws_initial(t, 0, 0) for t in th0])
    P = np.array([md.sws_params(c, u, nes=bool(i % 2)) for i, u in enumerate(us)])
    res = batch_sws(X0, P, 5e-4, 3.0, 1.0)
    for i in range(4):
        single = batch_sws(X0[i:i + 1], P[i:i + 1], 5e-4, 3.0, 1.0)
        np.testing.assert_array_equal(res.final_state[i], single.final_state[0])
        assert res.amplitude[i] == single.amplitude[0]
        _, h, _ = integrate_sws(X0[i], P[i], 5e-4, 3.0)
        np.testing.assert_array_equal(h[-1], res.final_state[i])


def test_body_locked_symmetric_vehicle_is_four_single_wheels() -> None:
    c = default_config().replace(**{"vehicle.wheel_loads": "uniform"})
    u = 20.0
    p = md.fvm_params(c, u)
    p[md.P_MV] = p[md.P_JV] = 1e300  # body locked: no lateral or yaw motion
    x0 = md.fvm_initial(c)
    th0 = (0.02, -0.01, 0.005, 0.03)
    for i, th in enumerate(th0):
        x0[5 + 5 * i] = th
        x0[5 + 5 * i + 3] = c.nes.l * th
    _, h, st = integrate_fvm(x0, p, 5e-4, 3.0, record_dt=3.0)
    assert st == 0
    assert np.max(np.abs(h[-1, :2])) < 1e-290
    for i, th in enumerate(th0):
        _, hs, _ = integrate_sws(md.sws_initial(th, 0, 0, c.nes.l), md.sws_params(c, u), 5e-4, 3.0, record_dt=3.0)
        np.testing.assert_allclose(h[-1, 5 + 5 * i:10 + 5 * i], hs[-1], rtol=1e-12, atol=1e-15)


def test_diverging_run_reports_status_and_keeps_a_finite_state() -> None:
    c = default_config()
    p = md.fvm_params(c, 20.0)
    x0 = md.fvm_initial(c)
    x0[5] = 0.3
    s = VehicleStepper(x0, p, dt=0.02, limit=1.5)  # 20 ms: far too coarse for the stiff NES
    status = s.advance_steps(5000)
    assert status in (StepStatus.NONFINITE, StepStatus.DIVERGED)
    assert np.all(np.isfinite(s.x)) and np.all(np.abs(s.x[[5, 10, 15, 20]]) <= 1.5)
    assert s.steps < 5000
    ok = VehicleStepper(md.fvm_initial(c), p, dt=5e-4)
    assert ok.advance_steps(2000) == StepStatus.OK and ok.time == pytest.approx(1.0)


def test_disabled_nes_stays_locked_and_steer_reference_moves_equilibrium() -> None:
    c = default_config().replace(**{"simulation.speed": 5.0})  # stable speed
    dref = (0.02, 0.02, 0.0, 0.0)
    p = md.fvm_params(c, 5.0, nes_enabled=(False, True, False, True), delta_ref=dref)
    _, h, st = integrate_fvm(md.fvm_initial(c), p, 5e-4, 20.0, record_dt=0.5)
    assert st == 0
    ey_fl = h[:, 5 + 3] - c.nes.l * h[:, 5]
    assert np.max(np.abs(ey_fl)) < 1e-12
    assert h[-1, 5] > 0.005  # front wheels turned toward the reference
