"""Energy bookkeeping of the single-wheel system with NES (Fig. 8).

Mechanical energy (by-wire reference δ_ref = 0):

* wheel: ``E_wheel = ½ J_w θ'² + ½ (K_w + K_t R r γ²) θ²``
* NES: ``E_nes = ½ m_s y'² + ¼ K_NES e_y⁴ + ½ m_s δk_s e_y²`` (Eq. 17-18, 25)

Powers: wheel damper ``P_wheel = (C_w + J_wy γ u/R) θ'²`` (the gyroscopic term acts as damping
in Eq. 1), NES damper ``P_nes = (C_NES + m_s δζ_s) e_y'²``, and the tyre's power on the wheel
``P_tyre = d·Fmf(α)·θ'``. With the corrected signs (docs/model.md, correction 5: ``+l F_NES`` on the wheel)
``d/dt (E_wheel + E_nes) = P_tyre − P_wheel − P_nes`` exactly; the NES never injects energy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shimmy_ros.core.params import Config


@dataclass
class EnergyTerms:
    E_wheel: np.ndarray  # J
    E_nes: np.ndarray  # J
    P_wheel_damper: np.ndarray  # W (dissipated, >= 0)
    P_nes_damper: np.ndarray  # W (dissipated, >= 0 when C_NES + m_s δζ_s >= 0)
    P_tyre: np.ndarray  # W (input from the tyre; either sign)

    @property
    def E_total(self) -> np.ndarray:
        return self.E_wheel + self.E_nes


def energy_terms(cfg: Config, u: float, states: np.ndarray, nes: bool = True) -> EnergyTerms:
    """Energy and power terms for SWS states ``(N, 5)`` ``[θ, θ', α, y, y']`` at speed ``u``."""
    x = np.atleast_2d(np.asarray(states, dtype=float))
    th, thd, al, y, yd = x.T
    w, t, n = cfg.wheel, cfg.tyre, cfg.nes
    E_w = 0.5 * w.J_w * thd**2 + 0.5 * w.k_total * th**2
    ey = y - n.l * th
    eyd = yd - n.l * thd
    if nes:
        E_n = 0.5 * n.m_s * yd**2 + 0.25 * n.K_NES * ey**4 + 0.5 * n.m_s * n.delta_k_s * ey**2
        P_n = (n.C_NES + n.m_s * n.delta_zeta_s) * eyd**2
    else:
        E_n = np.zeros_like(th)
        P_n = np.zeros_like(th)
    P_w = (w.C_w + w.J_wy * w.gamma * u / w.R) * thd**2
    ba = t.B * al
    fmf = t.mu * t.F_z * np.sin(t.C * np.arctan(ba - t.E * (ba - np.arctan(ba))))
    P_t = t.arm(w) * fmf * thd
    return EnergyTerms(E_w, E_n, P_w, P_n, P_t)


def energy_balance_residual(cfg: Config, u: float, t: np.ndarray, states: np.ndarray,
                            nes: bool = True) -> np.ndarray:
    """``E(t) − E(0) − ∫(P_tyre − P_wheel − P_nes) dt`` (trapezoid) — zero for an exact solution."""
    e = energy_terms(cfg, u, states, nes)
    net = e.P_tyre - e.P_wheel_damper - e.P_nes_damper
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (net[1:] + net[:-1]) * np.diff(t))])
    return e.E_total - e.E_total[0] - integral
