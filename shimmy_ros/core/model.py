"""Equations of motion: tyre, single-wheel system (SWS) with NES, full vehicle model (FVM).

The compiled kernels (numba ``@njit``) take a flat float64 parameter vector built by
:func:`sws_params` / :func:`fvm_params`; :mod:`shimmy_ros.core.reference` holds an independent,
plain-numpy transcription of the same equations used as the test oracle.

Equations (paper numbers; corrections of the printed equations and their evidence: docs/model.md):

* Magic Formula, Eq. 7 *with its outer arctan restored*:
  ``Fmf(α) = μF_z sin(C atan(Bα − E(Bα − atan Bα)))``, slope at 0 ``K_y = μF_z B C``.
* SWS, Eq. 1 and 6, with the tyre moment *restoring* (the printed sign of Eq. 1/8 has no Hopf
  bifurcation at all): ``J_w θ'' + (C_w + J_wy γ u/R) θ' + K_w (θ − δ_ref) + K_t R r γ² θ
  = d·Fmf(α) + l·F_NES``, ``σ α' + u α = a θ' − u θ``.
  By-wire: ``K_w``/``C_w`` are the actuator's position loop around the reference ``δ_ref``.
* NES, Eq. 17-18 and 25: ``e_y = y − lθ``, ``F_NES = C_NES e_y' + K_NES e_y³ + m_s δk_s e_y
  + m_s δζ_s e_y'``, ``m_s y'' = −F_NES``; the moment on the wheel is ``+l·F_NES`` (the printed
  ``−F_NES l`` makes a pure damper inject energy). A *disabled* NES is locked to the wheel frame
  (``e_y = e_y' = 0`` kept, no force, no added inertia): the paper's SWS without NES.
* FVM, Eq. 26-29: per-wheel contact velocity ``Ẋ_i = u − s_i d_T ω_z`` (``s = +1`` left,
  ``−1`` right; the printed Eq. 26 puts ±d_T ω_z on front/rear, ``d_T = 0`` gives the printed
  Eq. 27), ``Ẏ_i = v_y + x_i ω_z`` (``x = +l_f`` front, ``−l_r`` rear), the generalised
  tyre kinematics Eq. 5 ``σα' = −Ẋ_i θ + Ẏ_i + aθ' − Ẋ_i α``, body forces
  ``F_y,i = −Fmf(α_i)`` (Eq. 28 read with the sign of the wheel moment), and the planar kinematics
  Eq. 29.

States: SWS ``[θ, θ', α, y, y']`` (``SWS_STATES``); FVM ``[v_y, ω_z, X, Y, ψ]`` then per wheel
(FL, FR, RL, RR) ``[θ, θ', α, y, y']`` — 25 states (``FVM_STATES``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shimmy_ros.core.layout import N_FVM, N_SWS, WHEEL_OFFSET  # the state layout's home
from shimmy_ros.core.params import Config

SWS_STATES = ("steer_angle", "steer_rate", "slip_angle", "nes_y", "nes_y_rate")
BODY_STATES = ("v_y", "yaw_rate", "x", "y", "heading")
FVM_STATES = BODY_STATES + tuple(
    f"{w}.{s}" for w in ("FL", "FR", "RL", "RR") for s in SWS_STATES
)

# --- parameter vector layout ----------------------------------------------------------------
P_JW, P_CW, P_GYRO, P_KW, P_KTY, P_D, P_MUFZ, P_B, P_C, P_E, P_SIGMA, P_A = range(12)
P_MS, P_L, P_KNES, P_CNES, P_DK, P_DC, P_NESON, P_U, P_DREF = range(12, 21)
P_DLAW, P_C2, P_E0 = range(21, 24)  # NES damping law (0 linear, 1 piecewise quadratic), C_2, e_0
N_P_SWS = 24
P_MV, P_JV, P_LF, P_LR, P_DT = range(24, 29)
P_MUFZ4 = 29  # 29..32
P_NESON4 = 33  # 33..36
P_DREF4 = 37  # 37..40
N_P_FVM = 41
DAMPING_LAWS = ("linear", "piecewise_quadratic")
SPEED_INDEX = P_U  # where the speed u sits in sws_params/fvm_params vectors (continuation in u outside the core)

LEFT_SIGN = np.array([1.0, -1.0, 1.0, -1.0])
AXLE_X_SIGN = np.array([1.0, 1.0, -1.0, -1.0])  # front +l_f, rear -l_r


def _common(cfg: Config, u: float) -> np.ndarray:
    w, t, n = cfg.wheel, cfg.tyre, cfg.nes
    p = np.zeros(N_P_FVM)
    p[P_JW] = w.J_w
    p[P_CW] = w.C_w
    p[P_GYRO] = w.J_wy * w.gamma / w.R
    p[P_KW] = w.K_w
    p[P_KTY] = w.K_t * w.R * w.r * w.gamma**2
    p[P_D] = t.arm(w)
    p[P_MUFZ] = t.mu * t.F_z
    p[P_B], p[P_C], p[P_E] = t.B, t.C, t.E
    p[P_SIGMA], p[P_A] = t.sigma, t.a
    p[P_MS], p[P_L] = n.m_s, n.l
    p[P_KNES], p[P_CNES] = n.K_NES, n.C_NES
    p[P_DK] = n.m_s * n.delta_k_s
    p[P_DC] = n.m_s * n.delta_zeta_s
    p[P_DLAW] = float(DAMPING_LAWS.index(n.damping_law))
    p[P_C2], p[P_E0] = n.C_2, n.e_0
    p[P_U] = u
    return p


def sws_params(cfg: Config, u: float | None = None, nes: bool = True, delta_ref: float = 0.0) -> np.ndarray:
    """Parameter vector of the single-wheel system at speed ``u`` (default: simulation.speed)."""
    p = _common(cfg, cfg.simulation.speed if u is None else u)[:N_P_SWS].copy()
    p[P_NESON] = 1.0 if nes else 0.0
    p[P_DREF] = delta_ref
    return p


def fvm_params(cfg: Config, u: float | None = None, nes_enabled: tuple[bool, ...] | None = None,
               delta_ref: tuple[float, ...] | np.ndarray = (0.0, 0.0, 0.0, 0.0)) -> np.ndarray:
    """Parameter vector of the full vehicle (per-wheel loads from ``cfg.wheel_loads()``)."""
    p = _common(cfg, cfg.simulation.speed if u is None else u)
    v = cfg.vehicle
    p[P_MV], p[P_JV], p[P_LF], p[P_LR], p[P_DT] = v.m_v, v.J_v, v.l_f, v.l_r, v.d_T
    loads = cfg.wheel_loads()
    enabled = cfg.nes.enabled if nes_enabled is None else nes_enabled
    for i in range(4):
        p[P_MUFZ4 + i] = cfg.tyre.mu * loads[i]
        p[P_NESON4 + i] = 1.0 if enabled[i] else 0.0
        p[P_DREF4 + i] = float(delta_ref[i])
    return p


@njit(cache=True, fastmath=False)
def magic_formula(alpha: float, mufz: float, B: float, C: float, E: float) -> float:
    """Fmf(α) = μF_z sin(C atan(Bα − E(Bα − atan Bα))) (Eq. 7 with the outer arctan) [N]."""
    ba = B * alpha
    return mufz * math.sin(C * math.atan(ba - E * (ba - math.atan(ba))))


@njit(cache=True)
def magic_formula_slope(alpha: float, mufz: float, B: float, C: float, E: float) -> float:
    """dFmf/dα of :func:`magic_formula` (Eq. 7, outer arctan restored) [N/rad]; ``μF_z B C`` at α = 0."""
    ba = B * alpha
    phi = ba - E * (ba - math.atan(ba))
    dphi = B - E * (B - B / (1.0 + ba * ba))
    return mufz * math.cos(C * math.atan(phi)) * C / (1.0 + phi * phi) * dphi


@njit(cache=True)
def nes_damping(ey: float, p: np.ndarray) -> float:
    """Damping coefficient of the NES [N s/m]: ``C_NES + m_s δζ_s`` (Eq. 18, 25; ``nes.damping_law``
    linear), plus ``C_2 (|e_y| − e_0)²`` where ``|e_y| > e_0`` for the piecewise-quadratic law."""
    c = p[P_CNES] + p[P_DC]
    if p[P_DLAW] > 0.5:
        ex = abs(ey) - p[P_E0]
        if ex > 0.0:
            c += p[P_C2] * ex * ex
    return c


@njit(cache=True)
def nes_force(ey: float, eyd: float, p: np.ndarray) -> float:
    """F̃_NES = c(e_y) e_y' + K_NES e_y³ + m_s δk_s e_y (Eq. 18, 25; c from :func:`nes_damping`) [N]."""
    return nes_damping(ey, p) * eyd + p[P_KNES] * ey * ey * ey + p[P_DK] * ey


@njit(cache=True)
def nes_force_partials(ey: float, eyd: float, p: np.ndarray) -> tuple[float, float]:
    """(∂F̃_NES/∂e_y, ∂F̃_NES/∂e_y') of :func:`nes_force` (for Jacobians and monodromy matrices)."""
    fe = 3.0 * p[P_KNES] * ey * ey + p[P_DK]
    if p[P_DLAW] > 0.5:
        ex = abs(ey) - p[P_E0]
        if ex > 0.0:
            fe += 2.0 * p[P_C2] * ex * (1.0 if ey > 0.0 else -1.0) * eyd
    return fe, nes_damping(ey, p)


@njit(cache=True)
def wheel_deriv(th: float, thd: float, al: float, y: float, yd: float, xc: float, yc: float,
                mufz: float, nes_on: float, dref: float, p: np.ndarray):  # type: ignore[no-untyped-def]
    """Right-hand side of one wheel (Eq. 1/17 and Eq. 5); returns (derivs..., Fmf)."""
    fmf = magic_formula(al, mufz, p[P_B], p[P_C], p[P_E])
    u = p[P_U]
    l = p[P_L]
    if nes_on > 0.5:
        fn = nes_force(y - l * th, yd - l * thd, p)
    else:
        fn = 0.0
    moment = (-(p[P_CW] + p[P_GYRO] * u) * thd - p[P_KW] * (th - dref) - p[P_KTY] * th
              + p[P_D] * fmf + l * fn)
    thdd = moment / p[P_JW]
    ald = (-xc * th + yc + p[P_A] * thd - xc * al) / p[P_SIGMA]
    if nes_on > 0.5:
        ydd = -fn / p[P_MS]
    else:
        ydd = l * thdd  # locked: e_y'' = 0
    return thd, thdd, ald, yd, ydd, fmf


@njit(cache=True)
def sws_rhs(x: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """SWS with NES, Eq. 1, 6, 17, 18, 25: out = dx/dt for x = [θ, θ', α, y, y'] (NES on or locked
    by ``p[P_NESON]``); a 3-element ``x = [θ, θ', α]`` is the SWS without NES (Eq. 1, 6)."""
    u = p[P_U]
    if x.shape[0] < N_SWS:
        d0, d1, d2, _, _, _ = wheel_deriv(x[0], x[1], x[2], 0.0, 0.0, u, 0.0, p[P_MUFZ], 0.0, p[P_DREF], p)
        out[0] = d0
        out[1] = d1
        out[2] = d2
        return
    d0, d1, d2, d3, d4, _ = wheel_deriv(x[0], x[1], x[2], x[3], x[4], u, 0.0, p[P_MUFZ], p[P_NESON],
                                        p[P_DREF], p)
    out[0] = d0
    out[1] = d1
    out[2] = d2
    out[3] = d3
    out[4] = d4


@njit(cache=True)
def sws_jac(x: np.ndarray, p: np.ndarray, J: np.ndarray) -> None:
    """Analytic Jacobian ∂f/∂x of :func:`sws_rhs` (Eq. 1, 6, 17, 18, 25) into ``J``: 5×5 for
    ``[θ, θ', α, y, y']`` (NES on, or locked when ``p[P_NESON]`` is 0: ``y'' = lθ''``), 3×3 for
    ``[θ, θ', α]`` (no NES). The one home of the SWS Jacobian: the shooting kernels
    (:mod:`shimmy_ros.core.shooting`) and the linear stability (:mod:`shimmy_ros.core.stability`,
    at x = 0) use it."""
    d = J.shape[0]
    u = p[P_U]
    jw = p[P_JW]
    s = p[P_SIGMA]
    for i in range(d):
        for j in range(d):
            J[i, j] = 0.0
    dF = magic_formula_slope(x[2], p[P_MUFZ], p[P_B], p[P_C], p[P_E])
    J[0, 1] = 1.0
    J[1, 0] = (-p[P_KW] - p[P_KTY]) / jw
    J[1, 1] = -(p[P_CW] + p[P_GYRO] * u) / jw
    J[1, 2] = p[P_D] * dF / jw
    J[2, 0] = -u / s
    J[2, 1] = p[P_A] / s
    J[2, 2] = -u / s
    if d < N_SWS:
        return
    l = p[P_L]
    J[3, 4] = 1.0
    if p[P_NESON] > 0.5:
        ms = p[P_MS]
        fe, fv = nes_force_partials(x[3] - l * x[0], x[4] - l * x[1], p)
        J[1, 0] = (-p[P_KW] - p[P_KTY] - l * l * fe) / jw
        J[1, 1] = (-(p[P_CW] + p[P_GYRO] * u) - l * l * fv) / jw
        J[1, 3] = l * fe / jw
        J[1, 4] = l * fv / jw
        J[4, 0] = l * fe / ms
        J[4, 1] = l * fv / ms
        J[4, 3] = -fe / ms
        J[4, 4] = -fv / ms
    else:  # locked: y'' = l θ''
        for j in range(3):
            J[4, j] = l * J[1, j]


@njit(cache=True)
def fvm_rhs(x: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Full vehicle, Eq. 26-29 with four SWS+NES (corrections in the module docstring)."""
    u = p[P_U]
    vy = x[0]
    wz = x[1]
    psi = x[4]
    fy_sum = 0.0
    mz = 0.0
    for i in range(4):
        k = WHEEL_OFFSET + 5 * i
        left = 1.0 if (i % 2) == 0 else -1.0
        front = i < 2
        xi = p[P_LF] if front else -p[P_LR]
        xc = u - left * p[P_DT] * wz
        yc = vy + xi * wz
        d0, d1, d2, d3, d4, fmf = wheel_deriv(x[k], x[k + 1], x[k + 2], x[k + 3], x[k + 4], xc, yc,
                                              p[P_MUFZ4 + i], p[P_NESON4 + i], p[P_DREF4 + i], p)
        out[k] = d0
        out[k + 1] = d1
        out[k + 2] = d2
        out[k + 3] = d3
        out[k + 4] = d4
        fy = -fmf
        fy_sum += fy
        mz += xi * fy
    out[0] = fy_sum / p[P_MV] - u * wz
    out[1] = mz / p[P_JV]
    out[2] = u * math.cos(psi) - vy * math.sin(psi)
    out[3] = u * math.sin(psi) + vy * math.cos(psi)
    out[4] = wz


@njit(cache=True)
def fvm_outputs(x: np.ndarray, p: np.ndarray, fmf: np.ndarray, fnes: np.ndarray) -> None:
    """Lateral tyre force on the body F_y,i = −Fmf(α_i) and NES force per wheel [N]."""
    for i in range(4):
        k = WHEEL_OFFSET + 5 * i
        fmf[i] = -magic_formula(x[k + 2], p[P_MUFZ4 + i], p[P_B], p[P_C], p[P_E])
        if p[P_NESON4 + i] > 0.5:
            fnes[i] = nes_force(x[k + 3] - p[P_L] * x[k], x[k + 4] - p[P_L] * x[k + 1], p)
        else:
            fnes[i] = 0.0


def sws_initial(steer_angle: float = 0.01, steer_rate: float = 0.0, nes_stroke: float = 0.0,
                l: float = 0.3) -> np.ndarray:
    """SWS state with the NES at stroke ``nes_stroke`` (y = lθ + e_y, y' = lθ')."""
    return np.array([steer_angle, steer_rate, 0.0, l * steer_angle + nes_stroke, l * steer_rate])


def fvm_initial(cfg: Config) -> np.ndarray:
    """FVM state at rest on the straight line with ``simulation.initial_steer_angle`` per wheel."""
    x = np.zeros(N_FVM)
    for i, th in enumerate(cfg.simulation.initial_steer_angle):
        k = WHEEL_OFFSET + 5 * i
        x[k] = th
        x[k + 3] = cfg.nes.l * th
    return x


def lock_nes(x: np.ndarray, wheel: int, l: float) -> None:
    """Put a wheel's NES at zero stroke relative to the wheel frame (used when it is disabled)."""
    k = WHEEL_OFFSET + 5 * wheel
    x[k + 3] = l * x[k]
    x[k + 4] = l * x[k + 1]
