"""Linearisation against eigenvalues, Hopf points against their definition."""

from __future__ import annotations

import numpy as np
import pytest

from shimmy_ros.core import reference as ref
from shimmy_ros.core import stability as st
from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.params import default_config


def _variant():  # type: ignore[no-untyped-def]
    return default_config().replace(**{"nes.delta_k_s": 200.0, "nes.delta_zeta_s": 2.0,
                                       "nes.enabled": [True, False, True, False]})


@pytest.mark.parametrize("u", [3.0, 20.0, 45.0])
def test_analytic_jacobians_match_finite_differences(u: float) -> None:
    c = _variant()
    for nes in (False, True):
        n = 5 if nes else 3
        f = ref.sws_rhs(c, u, nes=nes)

        def g(x: np.ndarray, f=f, n=n) -> np.ndarray:  # type: ignore[no-untyped-def]
            full = np.zeros(5)
            full[:n] = x
            return f(0.0, full)[:n]

        J = st.sws_jacobian(c, u, nes=nes)
        N = st.numerical_jacobian(g, np.zeros(n), 1e-7)
        np.testing.assert_allclose(J, N, rtol=1e-6, atol=1e-6 * np.max(np.abs(J)))
    f = ref.fvm_rhs(c, u)
    J = st.fvm_jacobian(c, u)
    N = st.numerical_jacobian(lambda x: f(0.0, x), np.zeros(25), 1e-7)
    np.testing.assert_allclose(J, N, rtol=1e-6, atol=1e-6 * np.max(np.abs(J)))


@pytest.mark.parametrize("u", [2.0, 12.0, 20.0, 35.0])
def test_char_poly_eq10_roots_equal_jacobian_eigenvalues(u: float) -> None:
    c = default_config().replace(**{"tyre.moment_arm": "e+R*gamma"})
    roots = np.sort_complex(np.roots(st.sws_char_poly(c, u)))
    eig = np.sort_complex(np.linalg.eigvals(st.sws_jacobian(c, u, nes=False)))
    np.testing.assert_allclose(roots, eig, rtol=1e-9)
    np.testing.assert_allclose(st.sws_char_poly(c, u), st.char_poly(st.sws_jacobian(c, u, nes=False)), rtol=1e-9)


def test_nes_system_has_one_zero_eigenvalue() -> None:
    ev = np.linalg.eigvals(st.sws_jacobian(default_config(), 20.0, nes=True))
    assert np.sum(np.abs(ev) < 1e-9) == 1
    # with a linear NES stiffness (Eq. 25) the zero eigenvalue moves off the origin
    ev = np.linalg.eigvals(st.sws_jacobian(default_config().replace(**{"nes.delta_k_s": 500.0}), 20.0))
    assert np.sum(np.abs(ev) < 1e-9) == 0


def test_hopf_points_cross_the_imaginary_axis_with_omega2_equal_a1() -> None:
    c = default_config()
    pts = st.hopf_points(c, "sws")
    assert [p.direction for p in pts] == ["loss", "gain"]
    for p in pts:
        for du, sign in ((-1e-4, -1), (1e-4, 1)):
            re, _ = st.oscillatory_abscissa(st.sws_jacobian(c, p.speed + du, nes=False))
            expected = sign if p.direction == "loss" else -sign
            assert np.sign(re) == expected
        _, a2, a1, a0 = st.sws_char_poly(c, p.speed)
        assert a2 * a1 == pytest.approx(a0, rel=1e-9)
        assert (2 * np.pi * p.frequency) ** 2 == pytest.approx(a1, rel=1e-7)
    # calibrated default: bracket the paper's 14 / 33 m/s from below
    assert 12.0 < pts[0].speed < 14.0 and 28.0 < pts[1].speed < 33.0


@pytest.mark.parametrize("model", ["sws_nes", "fvm", "fvm_no_nes"])
def test_hopf_points_of_other_models_have_zero_real_part(model: str) -> None:
    c = default_config()
    pts = st.hopf_points(c, model)
    assert len(pts) == 2
    jf = st._model_jac(c, model)
    for p in pts:
        re, w = st.oscillatory_abscissa(jf(p.speed))
        assert abs(re) < 1e-7 and w / (2 * np.pi) == pytest.approx(p.frequency)


def test_stability_chart_agrees_with_hopf_speeds() -> None:
    c = default_config()
    us = np.linspace(5, 40, 36)
    ch = st.stability_chart(c, "simulation.speed", us, "wheel.K_w", np.array([8820.0, 12000.0]))
    pts = st.hopf_points(c, "sws")
    inside = (us > pts[0].speed) & (us < pts[1].speed)
    np.testing.assert_array_equal(ch.unstable[0], inside)
    assert ch.unstable[1].sum() < ch.unstable[0].sum()  # a stiffer actuator shrinks the band (Fig. 3)
    with pytest.raises(ConfigError, match="wheel.K_w = -1.0 is out of range"):
        st.stability_chart(c, "simulation.speed", us, "wheel.K_w", np.array([-1.0]))
