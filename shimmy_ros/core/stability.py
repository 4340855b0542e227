"""Linear stability at the straight-running equilibrium (Sect. 2.2, 3.1, 4).

* Analytic Jacobians of the SWS (3 states without NES, 5 with: the compiled ``model.sws_jac`` at
  x = 0) and of the full vehicle (25 states, assembled from those wheel blocks) at θ = α = e_y = 0,
  v_y = ω_z = ψ = 0, δ_ref = 0 (tests check them against finite differences).
* Characteristic polynomial of the SWS: Eq. 10-11 (``a2, a1, a0``; exact with the restoring tyre
  moment, see :mod:`shimmy_ros.core.model`). With NES, the printed quartic Eq. 21-22 has spurious
  terms, so the polynomial is computed from the Jacobian (``numpy.poly``).
* Hopf speeds by root finding (``scipy.optimize.brentq``) of the Routh-Hurwitz function
  ``a2 a1 − a0`` (Eq. 12 corrected: ``a2 a1 = a0`` and ``ω² = a1``) for the SWS, and of the
  spectral abscissa of the oscillatory eigenvalues otherwise, over a bracketing grid.
* Stability charts over two parameters (as Fig. 3 and Fig. 6) as data (:class:`StabilityChart`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.model import P_MUFZ, sws_jac, sws_params
from shimmy_ros.core.params import Config

OSC_TOL = 1e-6  # |Im λ| [rad/s] below which an eigenvalue counts as real


def _wheel_blocks(cfg: Config, u: float, mufz: float, nes: bool) -> np.ndarray:
    """Jacobian of one wheel at x = 0 with load ``mufz`` [N]: the compiled
    :func:`shimmy_ros.core.model.sws_jac` (the one home of the SWS Jacobian, also used by the
    shooting kernels), 5×5 with NES, 3×3 without."""
    p = sws_params(cfg, u, nes=True)
    p[P_MUFZ] = mufz
    J = np.empty((5, 5) if nes else (3, 3))
    sws_jac(np.zeros(J.shape[0]), p, J)
    return J


def sws_jacobian(cfg: Config, u: float, nes: bool = True) -> np.ndarray:
    """Jacobian of the SWS at the trivial solution: 3×3 ``[θ, θ', α]`` or 5×5 with NES."""
    return _wheel_blocks(cfg, u, cfg.tyre.mu * cfg.tyre.F_z, nes)


def sws_char_poly(cfg: Config, u: float) -> np.ndarray:
    """``[1, a2, a1, a0]`` of Eq. 10-11 (SWS without NES)."""
    w, t = cfg.wheel, cfg.tyre
    J = w.J_w
    zeta = w.C_w / J
    zeta1 = w.J_wy * w.gamma / (J * w.R)
    wn2 = w.k_total / J
    nu = t.mu * t.F_z * t.B * t.C * t.arm(w) / (J * wn2)
    s = t.sigma
    a2 = u / s + zeta + u * zeta1
    a1 = (u * zeta + wn2 * s + u * u * zeta1 - t.a * wn2 * nu) / s
    a0 = (wn2 * u + wn2 * nu * u) / s
    return np.array([1.0, a2, a1, a0])


def char_poly(jac: np.ndarray) -> np.ndarray:
    """Characteristic polynomial coefficients of a Jacobian (highest power first)."""
    return np.real(np.poly(jac))


def fvm_jacobian(cfg: Config, u: float, nes: Sequence[bool] | None = None) -> np.ndarray:
    """Jacobian of the full vehicle (25 states, order of ``model.FVM_STATES``) at straight running."""
    v = cfg.vehicle
    enabled = cfg.nes.enabled if nes is None else nes
    loads = cfg.wheel_loads()
    J = np.zeros((25, 25))
    t = cfg.tyre
    s = t.sigma
    axle_x = (v.l_f, v.l_f, -v.l_r, -v.l_r)
    for i in range(4):
        k = 5 + 5 * i
        mufz = t.mu * loads[i]
        blk = _wheel_blocks(cfg, u, mufz, True)
        if not enabled[i]:  # locked NES: e_y stays 0, y follows l θ
            blk = blk.copy()
            b3 = _wheel_blocks(cfg, u, mufz, False)
            blk[:3, :] = 0.0
            blk[:3, :3] = b3
            blk[3, :] = 0.0
            blk[3, 4] = 1.0
            blk[4, :] = 0.0
            blk[4, :3] = cfg.nes.l * b3[1, :]
        J[k:k + 5, k:k + 5] = blk
        J[k + 2, 0] = 1.0 / s  # ∂α'/∂v_y
        J[k + 2, 1] = axle_x[i] / s  # ∂α'/∂ω_z
        Ky = mufz * t.B * t.C
        J[0, k + 2] = -Ky / v.m_v
        J[1, k + 2] = -axle_x[i] * Ky / v.J_v
    J[0, 1] = -u
    J[2, 4] = 0.0  # ∂X'/∂ψ = −u sin ψ − v_y cos ψ... at ψ = v_y = 0: 0; ∂X'/∂v_y = −sin ψ = 0
    J[3, 0] = 1.0  # ∂Y'/∂v_y = cos ψ
    J[3, 4] = u  # ∂Y'/∂ψ = u cos ψ
    J[4, 1] = 1.0
    return J


def numerical_jacobian(f: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """Central finite differences of ``f`` at ``x0``."""
    n = x0.size
    out = np.zeros((f(x0).size, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        out[:, j] = (f(x0 + e) - f(x0 - e)) / (2 * h)
    return out


def oscillatory_abscissa(jac: np.ndarray) -> tuple[float, float]:
    """Largest real part among eigenvalues with Im > 0, and that pair's angular frequency."""
    ev = np.linalg.eigvals(jac)
    osc = ev[np.imag(ev) > OSC_TOL]
    if osc.size == 0:
        return -np.inf, 0.0
    i = int(np.argmax(np.real(osc)))
    return float(np.real(osc[i])), float(np.imag(osc[i]))


@dataclass(frozen=True)
class HopfPoint:
    speed: float  # u at the crossing [m/s]
    frequency: float  # f = ω/2π of the crossing pair [Hz]
    direction: str  # "loss" (stable→unstable with increasing u) or "gain"


def _model_jac(cfg: Config, model: str) -> Callable[[float], np.ndarray]:
    if model == "sws":
        return lambda u: sws_jacobian(cfg, u, nes=False)
    if model == "sws_nes":
        return lambda u: sws_jacobian(cfg, u, nes=True)
    if model == "fvm":
        return lambda u: fvm_jacobian(cfg, u)
    if model == "fvm_no_nes":
        return lambda u: fvm_jacobian(cfg, u, nes=(False,) * 4)
    raise ConfigError(f"model = {model!r} is not allowed: one of 'sws', 'sws_nes', 'fvm', 'fvm_no_nes'")


def routh_hurwitz_sws(cfg: Config, u: float) -> float:
    """``a2 a1 − a0`` (> 0: stable for the cubic Eq. 10)."""
    _, a2, a1, a0 = sws_char_poly(cfg, u)
    return float(a2 * a1 - a0)


def hopf_points(cfg: Config, model: str = "sws", u_min: float = 0.5, u_max: float = 80.0,
                n_grid: int = 400) -> list[HopfPoint]:
    """Hopf speeds in ``[u_min, u_max]``: sign changes of the stability function on a grid,
    refined by ``brentq`` to 1e-10 m/s."""
    if not 0 < u_min < u_max:
        raise ConfigError(f"speed range [{u_min}, {u_max}] is invalid: need 0 < u_min < u_max")
    if model == "sws":
        def g(u: float) -> float:
            return -routh_hurwitz_sws(cfg, u)
    else:
        jf = _model_jac(cfg, model)

        def g(u: float) -> float:
            return oscillatory_abscissa(jf(u))[0]
    us = np.linspace(u_min, u_max, n_grid)
    gs = np.array([g(u) for u in us])
    out = []
    for i in range(n_grid - 1):
        if np.isfinite(gs[i]) and np.isfinite(gs[i + 1]) and np.sign(gs[i]) != np.sign(gs[i + 1]):
            u0 = brentq(g, us[i], us[i + 1], xtol=1e-10)
            jac = sws_jacobian(cfg, u0, nes=False) if model == "sws" else _model_jac(cfg, model)(u0)
            _, w = oscillatory_abscissa(jac)
            out.append(HopfPoint(float(u0), w / (2 * np.pi), "loss" if gs[i] < 0 else "gain"))
    return out


@dataclass
class StabilityChart:
    """Spectral abscissa of the oscillatory modes over a grid of two parameters."""

    x_key: str
    x: np.ndarray
    y_key: str
    y: np.ndarray
    abscissa: np.ndarray  # (len(y), len(x)); > 0 unstable
    model: str

    @property
    def unstable(self) -> np.ndarray:
        return self.abscissa > 0

    def to_dict(self) -> dict[str, object]:
        return {"x_key": self.x_key, "x": self.x.tolist(), "y_key": self.y_key, "y": self.y.tolist(),
                "abscissa": self.abscissa.tolist(), "model": self.model}


def stability_chart(cfg: Config, x_key: str, x_values: np.ndarray, y_key: str, y_values: np.ndarray,
                    model: str = "sws", progress: Callable[[int], None] | None = None) -> StabilityChart:
    """Grid of the spectral abscissa; ``x_key``/``y_key`` are configuration keys, or
    ``simulation.speed``. Keys are validated through the configuration (clear errors)."""
    A = np.zeros((len(y_values), len(x_values)))
    for j, yv in enumerate(y_values):
        for i, xv in enumerate(x_values):
            c = cfg.replace(**{x_key: float(xv), y_key: float(yv)})
            u = c.simulation.speed
            A[j, i] = oscillatory_abscissa(_model_jac(c, model)(u))[0]
        if progress is not None:
            progress(1)
    return StabilityChart(x_key, np.asarray(x_values, float), y_key, np.asarray(y_values, float), A, model)
