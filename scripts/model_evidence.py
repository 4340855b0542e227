"""Print the numerical evidence for the corrections of the paper listed in docs/model.md.

    source scripts/env.sh && python scripts/model_evidence.py

Each check compares the printed form of an equation with the corrected one on the default
configuration (config/shimmy.yaml); the tests in tests/test_model.py and tests/test_stability.py
keep the corrected forms true.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.integrate import solve_ivp

from shimmy_ros.core import model as md
from shimmy_ros.core import reference as ref
from shimmy_ros.core import stability as st
from shimmy_ros.core.energy import energy_terms
from shimmy_ros.core.params import default_config


def main() -> None:
    c = default_config()
    w, t = c.wheel, c.tyre
    j_w = w.J_wz + w.m_w * w.r**2
    wn2 = (w.K_w + w.K_t * w.R * w.r * w.gamma**2) / j_w
    nu = t.mu * t.F_z * t.B * t.C * t.e / (j_w * wn2)
    sigma, a = t.sigma, t.a

    print("1. Eq. 1/8 sign of the tyre moment (printed -F_y d vs restoring +d Fmf):")
    flipped = dataclasses.replace(c, tyre=dataclasses.replace(c.tyre, mu=-c.tyre.mu))
    us = np.linspace(0.5, 80.0, 800)
    for name, cfg in (("corrected", c), ("printed", flipped)):
        ab = np.array([st.oscillatory_abscissa(st.sws_jacobian(cfg, u, nes=False))[0] for u in us])
        print(f"   {name:9}: {int(np.sum(np.diff(np.sign(ab)) != 0))} Hopf crossings for u in 0.5..80 m/s, "
              f"leading Re in [{ab.min():.3f}, {ab.max():.3f}] 1/s")

    print("2. Eq. 15, Gamma(omega), at the Hopf points of the Jacobian (Eq. 14 must return their speed):")
    for p in st.hopf_points(c, "sws"):
        om = 2 * np.pi * p.frequency
        delta = wn2 * nu - om**2 + wn2
        for name, gamma in (("corrected", om**2 * sigma - (sigma - a * nu) * wn2),
                            ("printed", om**2 * sigma - (a * nu - sigma) * wn2)):
            u14 = om * sigma * np.sqrt(gamma / (sigma * delta))
            print(f"   u_Hopf = {p.speed:.4f} m/s, {name:9}: Eq. 14 gives {u14:.4f} m/s")
        _, a2, a1, a0 = st.sws_char_poly(c, p.speed)
        print(f"   Eq. 12 corrected: a2 a1 / a0 = {a2 * a1 / a0:.12f}, omega^2 / a1 = {om**2 / a1:.9f}")

    print("3. Eq. 17 sign of the NES moment (damper only, no tyre, no other damping, 1 s from 0.05 rad):")
    cons = dataclasses.replace(c, tyre=dataclasses.replace(c.tyre, mu=0.0),
                               wheel=dataclasses.replace(c.wheel, C_w=0.0, J_wy=0.0),
                               nes=dataclasses.replace(c.nes, K_NES=0.0))
    x0 = md.sws_initial(0.05, 0.0, 0.0, c.nes.l)
    good = ref.sws_rhs(cons, 20.0)

    def printed(tt: float, x: np.ndarray) -> np.ndarray:
        d = good(tt, x)
        d[1] -= 2 * cons.nes.l * cons.nes.C_NES * (x[4] - cons.nes.l * x[1]) / cons.wheel.J_w
        return d

    for name, f in (("corrected +l F_NES", good), ("printed -l F_NES", printed)):
        sol = solve_ivp(f, (0, 1.0), x0, rtol=1e-10, atol=1e-12)
        e = energy_terms(cons, 20.0, sol.y.T).E_total
        print(f"   {name:18}: E(1 s) / E(0) = {e[-1] / e[0]:.4f}")

    print("4. Eq. 28 sign of the body force (F_y,i = -Fmf(alpha_i) vs the literal +Fmf), u = 20 m/s, no NES:")
    jac = st.fvm_jacobian(c, 20.0, nes=(False,) * 4)
    lit = jac.copy()
    for i in range(4):
        k = 5 + 5 * i + 2
        lit[0, k] *= -1
        lit[1, k] *= -1
    for name, m in (("corrected", jac), ("literal", lit)):
        ev = np.linalg.eigvals(m)
        real = ev[np.abs(ev.imag) < 1e-9].real
        print(f"   {name:9}: largest real eigenvalue {real.max():+.4f} 1/s (0: the position/heading integrators)")


if __name__ == "__main__":
    main()
