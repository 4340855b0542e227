"""Compiled shooting kernels for periodic orbits: RK4 flow with the variational equations.

:func:`flow_variational` integrates ``x' = f(x, p)`` over one period guess ``T`` with ``n`` fixed RK4
steps together with the variational equations ``Φ' = J(x) Φ`` (``Φ(0) = I``, giving the monodromy
matrix ``M = Φ(T)``) and the parameter sensitivity ``z' = J(x) z + ∂f/∂p_k`` (``z(0) = 0``). The
same RK4 stages are used for all three, so ``M`` is exactly the Jacobian of the discrete RK4 map.
``∂f/∂p_k`` is a central difference in the parameter (only the Newton matrix uses it).

The kernels are generic over the system: every kernel takes a system id and calls
:func:`system_rhs` / :func:`system_jac`, which dispatch to the compiled ``rhs(x, p, out)`` and
``jac(x, p, J)`` of that system (an integer dispatch rather than first-class function arguments,
so that numba caches the compiled kernels on disk). Systems:

* ``sws3``: the single-wheel system without NES, states ``[θ, θ', α]`` (Eq. 1, 6 with the
  corrections of :mod:`shimmy_ros.core.model`);
* ``sws5``: with NES, ``[θ, θ', α, y, y']`` (Eq. 17-18, 25, and the ``nes.damping_law`` variant;
  the parameter vector's NES switch ``P_NESON`` on, as ``sws_params(cfg, u, nes=True)`` sets it).

  Both are the model's own compiled ``sws_rhs`` and ``sws_jac`` (:mod:`shimmy_ros.core.model`,
  the one home of the SWS equations and their Jacobian; the state dimension selects 3 or 5);
* ``bautin_*``: the Hopf normal form with a quintic term, ``r' = r(λ + b r² − r⁴)``, ``φ' = ω``,
  whose periodic orbits, periods, multipliers, Hopf point and fold are known in closed form (the
  analytic check of the continuation code); parameters ``[λ, ω, b]``.

The Jacobians are analytic; tests compare them with finite differences of ``rhs``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from shimmy_ros.core.model import (
    P_GYRO,
    P_JW,
    P_SIGMA,
    P_U,
    sws_jac,
    sws_rhs,
)


@njit(cache=True)
def bautin_rhs(x: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Hopf normal form with quintic term: ``z' = (λ + iω) z + (b|z|² − |z|⁴) z``; p = [λ, ω, b]."""
    r2 = x[0] * x[0] + x[1] * x[1]
    g = p[0] + p[2] * r2 - r2 * r2
    out[0] = g * x[0] - p[1] * x[1]
    out[1] = p[1] * x[0] + g * x[1]


@njit(cache=True)
def bautin_jac(x: np.ndarray, p: np.ndarray, J: np.ndarray) -> None:
    r2 = x[0] * x[0] + x[1] * x[1]
    g = p[0] + p[2] * r2 - r2 * r2
    dg = p[2] - 2.0 * r2  # dg/d(r2)
    J[0, 0] = g + 2.0 * x[0] * x[0] * dg
    J[0, 1] = -p[1] + 2.0 * x[0] * x[1] * dg
    J[1, 0] = p[1] + 2.0 * x[0] * x[1] * dg
    J[1, 1] = g + 2.0 * x[1] * x[1] * dg


SYS_SWS3, SYS_SWS5, SYS_BAUTIN = 0, 1, 2
SYSTEM_IDS = {"sws3": SYS_SWS3, "sws5": SYS_SWS5, "bautin": SYS_BAUTIN}
"""Systems the kernels know (the first argument ``sys`` of :func:`system_rhs` / :func:`system_jac`)."""


@njit(cache=True)
def system_rhs(sys: int, x: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    """Right-hand side of system ``sys`` (one of :data:`SYSTEM_IDS`); add a system here."""
    if sys == SYS_SWS3 or sys == SYS_SWS5:
        sws_rhs(x, p, out)
    else:
        bautin_rhs(x, p, out)


@njit(cache=True)
def system_jac(sys: int, x: np.ndarray, p: np.ndarray, J: np.ndarray) -> None:
    """Analytic Jacobian ∂f/∂x of system ``sys``."""
    if sys == SYS_SWS3 or sys == SYS_SWS5:
        sws_jac(x, p, J)
    else:
        bautin_jac(x, p, J)


@njit(cache=True)
def _fp(sys: int, x: np.ndarray, p: np.ndarray, ipar: int, pw: np.ndarray, a: np.ndarray,
        b: np.ndarray, out: np.ndarray) -> None:
    """∂f/∂p_ipar into ``out``: analytic for the speed of the SWS (Eq. 1, 6: the gyroscopic damping
    and the slip kinematics) and for λ of the normal form, else a central difference (``pw``,
    ``a``, ``b`` are work arrays)."""
    if (sys == SYS_SWS3 or sys == SYS_SWS5) and ipar == P_U:
        for i in range(x.shape[0]):
            out[i] = 0.0
        out[1] = -p[P_GYRO] * x[1] / p[P_JW]
        out[2] = (-x[0] - x[2]) / p[P_SIGMA]
        return
    if sys == SYS_BAUTIN and ipar == 0:
        out[0] = x[0]
        out[1] = x[1]
        return
    h = 1e-6 * (1.0 + abs(p[ipar]))
    pw[ipar] = p[ipar] + h
    system_rhs(sys, x, pw, a)
    pw[ipar] = p[ipar] - h
    system_rhs(sys, x, pw, b)
    pw[ipar] = p[ipar]
    for i in range(x.shape[0]):
        out[i] = (a[i] - b[i]) / (2.0 * h)


@njit(cache=True)
def _stage(sys: int, x: np.ndarray, P: np.ndarray, zz: np.ndarray, c: float, kx: np.ndarray,
           KP: np.ndarray, kz: np.ndarray, p: np.ndarray, ipar: int, outx: np.ndarray, outP: np.ndarray,
           outz: np.ndarray, tmp: np.ndarray, Pt: np.ndarray, zt: np.ndarray, J: np.ndarray,
           pw: np.ndarray, wa: np.ndarray, wb: np.ndarray, fp: np.ndarray) -> None:
    """One RK stage at ``x + c kx`` (and ``P + c KP``, ``z + c kz``); ``c = 0`` for the first."""
    d = x.shape[0]
    m = P.shape[1]
    for i in range(d):
        tmp[i] = x[i] + c * kx[i]
        zt[i] = zz[i] + c * kz[i]
        for j in range(m):
            Pt[i, j] = P[i, j] + c * KP[i, j]
    system_rhs(sys, tmp, p, outx)
    system_jac(sys, tmp, p, J)
    for i in range(d):
        for j in range(m):
            acc = 0.0
            for k in range(d):
                acc += J[i, k] * Pt[k, j]
            outP[i, j] = acc
    if ipar >= 0:
        _fp(sys, tmp, p, ipar, pw, wa, wb, fp)
        for i in range(d):
            acc = fp[i]
            for k in range(d):
                acc += J[i, k] * zt[k]
            outz[i] = acc


@njit(cache=True)
def flow_variational(sys: int, x0: np.ndarray, p: np.ndarray, T: float, n: int, ipar: int,
                     xT: np.ndarray, M: np.ndarray, z: np.ndarray, orbit: np.ndarray) -> int:
    """RK4 over ``[0, T]`` in ``n`` steps of x, Φ (→ ``M``) and z (``ipar < 0``: z not computed).

    ``orbit`` (shape ``(n + 1, dim)`` or ``(0, dim)``) receives the states at the steps.
    Returns 0, or 1 if a state became non-finite."""
    d = x0.shape[0]
    h = T / n
    x = x0.copy()
    P = np.eye(d)
    zz = np.zeros(d)
    k1 = np.zeros(d)
    k2 = np.zeros(d)
    k3 = np.zeros(d)
    k4 = np.zeros(d)
    K1 = np.zeros((d, d))
    K2 = np.zeros((d, d))
    K3 = np.zeros((d, d))
    K4 = np.zeros((d, d))
    q1 = np.zeros(d)
    q2 = np.zeros(d)
    q3 = np.zeros(d)
    q4 = np.zeros(d)
    tmp = np.empty(d)
    Pt = np.empty((d, d))
    zt = np.empty(d)
    J = np.empty((d, d))
    fp = np.empty(d)
    pw = p.copy()
    wa = np.empty(d)
    wb = np.empty(d)
    rec = orbit.shape[0] > 0
    if rec:
        for i in range(d):
            orbit[0, i] = x[i]
    for s in range(n):
        _stage(sys, x, P, zz, 0.0, k1, K1, q1, p, ipar, k1, K1, q1, tmp, Pt, zt, J, pw, wa, wb, fp)
        _stage(sys, x, P, zz, 0.5 * h, k1, K1, q1, p, ipar, k2, K2, q2, tmp, Pt, zt, J, pw, wa, wb, fp)
        _stage(sys, x, P, zz, 0.5 * h, k2, K2, q2, p, ipar, k3, K3, q3, tmp, Pt, zt, J, pw, wa, wb, fp)
        _stage(sys, x, P, zz, h, k3, K3, q3, p, ipar, k4, K4, q4, tmp, Pt, zt, J, pw, wa, wb, fp)
        h6 = h / 6.0
        for i in range(d):
            x[i] += h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            zz[i] += h6 * (q1[i] + 2.0 * q2[i] + 2.0 * q3[i] + q4[i])
            for j in range(d):
                P[i, j] += h6 * (K1[i, j] + 2.0 * K2[i, j] + 2.0 * K3[i, j] + K4[i, j])
        if not np.isfinite(x[0]):
            return 1
        if rec:
            for i in range(d):
                orbit[s + 1, i] = x[i]
    xT[:] = x
    M[:, :] = P
    z[:] = zz
    return 0


@njit(cache=True)
def flow(sys: int, x0: np.ndarray, p: np.ndarray, T: float, n: int, orbit: np.ndarray) -> int:
    """Plain RK4 over ``[0, T]`` in ``n`` steps (states into ``orbit``, shape ``(n + 1, dim)``)."""
    d = x0.shape[0]
    h = T / n
    x = x0.copy()
    k1 = np.empty(d)
    k2 = np.empty(d)
    k3 = np.empty(d)
    k4 = np.empty(d)
    tmp = np.empty(d)
    for i in range(d):
        orbit[0, i] = x[i]
    for s in range(n):
        system_rhs(sys, x, p, k1)
        for i in range(d):
            tmp[i] = x[i] + 0.5 * h * k1[i]
        system_rhs(sys, tmp, p, k2)
        for i in range(d):
            tmp[i] = x[i] + 0.5 * h * k2[i]
        system_rhs(sys, tmp, p, k3)
        for i in range(d):
            tmp[i] = x[i] + h * k3[i]
        system_rhs(sys, tmp, p, k4)
        for i in range(d):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            orbit[s + 1, i] = x[i]
        if not np.isfinite(x[0]):
            return 1
    return 0
