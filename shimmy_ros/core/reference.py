"""Reference right-hand sides in plain Python/numpy, written from the equations independently of
the compiled kernels in :mod:`shimmy_ros.core.model` (same corrections, see that module's
docstring). They are the oracle of the tests and the problem handed to ``scipy.integrate.solve_ivp``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp

from shimmy_ros.core.params import Config


def fmf(alpha: float, mufz: float, cfg: Config) -> float:
    """Magic Formula (Eq. 7, outer arctan restored)."""
    t = cfg.tyre
    ba = t.B * alpha
    phi = ba - t.E * (ba - math.atan(ba))
    return mufz * math.sin(t.C * math.atan(phi))


def _wheel(cfg: Config, u: float, th: float, thd: float, al: float, y: float, yd: float,
           xdot_c: float, ydot_c: float, mufz: float, nes_on: bool, dref: float) -> tuple[list[float], float]:
    w, t, n = cfg.wheel, cfg.tyre, cfg.nes
    J = w.J_wz + w.m_w * w.r**2
    f = fmf(al, mufz, cfg)
    F_nes = 0.0
    if nes_on:
        ey, eyd = y - n.l * th, yd - n.l * thd
        c_nes = n.C_NES
        if n.damping_law == "piecewise_quadratic" and abs(ey) > n.e_0:
            c_nes = n.C_NES + n.C_2 * (abs(ey) - n.e_0) ** 2  # docs/global_dynamics.md
        F_nes = (c_nes * eyd + n.K_NES * ey**3 + n.m_s * n.delta_k_s * ey
                 + n.m_s * n.delta_zeta_s * eyd)
    damping = w.C_w + w.J_wy * w.gamma * u / w.R
    thdd = (-damping * thd - w.K_w * (th - dref) - w.K_t * w.R * w.r * w.gamma**2 * th
            + t.arm(w) * f + n.l * F_nes) / J
    ald = (-xdot_c * th + ydot_c + t.a * thd - xdot_c * al) / t.sigma
    ydd = -F_nes / n.m_s if nes_on else n.l * thdd
    return [thd, thdd, ald, yd, ydd], f


def sws_rhs(cfg: Config, u: float, nes: bool = True, delta_ref: float = 0.0) -> Callable[..., np.ndarray]:
    """``f(t, x)`` of the SWS ``[θ, θ', α, y, y']`` at speed ``u``."""
    mufz = cfg.tyre.mu * cfg.tyre.F_z

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        d, _ = _wheel(cfg, u, x[0], x[1], x[2], x[3], x[4], u, 0.0, mufz, nes, delta_ref)
        return np.array(d)

    return f


def fvm_rhs(cfg: Config, u: float, nes: Sequence[bool] | None = None,
            delta_ref: Sequence[float] = (0.0, 0.0, 0.0, 0.0)) -> Callable[..., np.ndarray]:
    """``f(t, x)`` of the full vehicle (25 states)."""
    v = cfg.vehicle
    loads = cfg.wheel_loads()
    enabled = cfg.nes.enabled if nes is None else nes
    axle_x = (v.l_f, v.l_f, -v.l_r, -v.l_r)
    side = (1.0, -1.0, 1.0, -1.0)

    def f(_t: float, x: np.ndarray) -> np.ndarray:
        vy, wz, _X, _Y, psi = x[:5]
        out = np.zeros(25)
        forces = []
        for i in range(4):
            k = 5 + 5 * i
            th, thd, al, y, yd = x[k:k + 5]
            d, fm = _wheel(cfg, u, th, thd, al, y, yd, u - side[i] * v.d_T * wz, vy + axle_x[i] * wz,
                           cfg.tyre.mu * loads[i], bool(enabled[i]), float(delta_ref[i]))
            out[k:k + 5] = d
            forces.append(-fm)
        out[0] = sum(forces) / v.m_v - u * wz
        out[1] = ((forces[0] + forces[1]) * v.l_f - (forces[2] + forces[3]) * v.l_r) / v.J_v
        out[2] = u * math.cos(psi) - vy * math.sin(psi)
        out[3] = u * math.sin(psi) + vy * math.cos(psi)
        out[4] = wz
        return out

    return f


def rk4_reference(f: Callable[..., np.ndarray], x0: np.ndarray, dt: float, n_steps: int) -> np.ndarray:
    """Classical RK4 in plain Python (the oracle for the compiled RK4)."""
    x = np.array(x0, dtype=float)
    t = 0.0
    for _ in range(n_steps):
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    return x


def solve_reference(f: Callable[..., np.ndarray], x0: np.ndarray, t_end: float,
                    t_eval: np.ndarray | None = None, method: str = "RK45", rtol: float = 1e-6,
                    atol: float = 1e-9, **kw: object):  # type: ignore[no-untyped-def]
    """Adaptive reference path: ``scipy.integrate.solve_ivp`` (returns its result object)."""
    return solve_ivp(f, (0.0, t_end), np.asarray(x0, dtype=float), method=method, rtol=rtol, atol=atol,
                     t_eval=t_eval, **kw)
