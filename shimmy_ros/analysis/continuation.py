"""Pseudo-arclength continuation of limit cycles in the speed u (beyond the paper's Fig. 7a, Fig. 9).

Method (details and numbers in ``docs/global_dynamics.md``)
------------------------------------------------------------
* **Shooting** on the compiled RK4 of :mod:`shimmy_ros.core.shooting`: unknowns ``X = (x0, T, u)``;
  the periodicity residual ``φ_T(x0; u) − x0`` with the monodromy matrix ``M = ∂φ_T/∂x0`` from the
  variational equations (``n`` fixed RK4 steps per period, ``n = max(n_min, ⌈T / h_max⌉)``).
* **Phase condition** (Poincaré type): ``⟨f(x̂0), x0 − x̂0⟩ = 0`` with ``x̂0`` the previous point.
* **Pseudo-arclength**: ``⟨t, W (X − X_pred)⟩ = 0`` with the unit tangent ``t`` (null vector of the
  Newton matrix without that row, computed by SVD in the scaled variables ``W X``), predictor
  ``X + ds t``, Newton corrector; step control: ``ds`` grows ×1.4 after ≤ 3 iterations, halves after
  a failure, bounded by ``ds_min``/``ds_max``.
* **Floquet multipliers** = eigenvalues of ``M``; the trivial one (eigenvector ∥ ``f(x0)``) is
  reported separately; stable when every other multiplier has ``|μ| < 1``.
* **Test functions** between consecutive points: fold of cycles ``t_u`` (u-component of the
  tangent), period doubling ``∏(μ_i + 1)``, Neimark–Sacker ``∏_{i<j}(μ_i μ_j − 1)`` (non-trivial
  multipliers). A sign change is located by ``scipy.optimize.brentq`` on the arclength step (every
  evaluation a converged corrector), so a special point's ``u`` is exact to the solver tolerance,
  not a grid value. A NS root whose pair is real (a neutral saddle) is dropped.
* **Starts**: every Hopf point (:func:`shimmy_ros.core.stability.hopf_points`): the branch starts on
  the equilibrium with tangent along the critical eigenvector; and **brute-force seeds**: direct
  runs (:func:`shimmy_ros.core.integrate.batch_sws`) at many speeds and initial conditions, whose
  attractor is classified periodic / quasi-periodic by its Poincaré section (θ' = 0, θ maximal);
  periodic ones are converged by Newton at fixed ``u`` and continued both ways, which reaches the
  **isolated branches (the isola)**; a branch that returns to its first point is a closed loop.
* **First Lyapunov coefficient** at each Hopf point: Kuznetsov's invariant formula with the second
  and third derivatives of the right-hand side by central differences (polarisation identities).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.analysis.tables import Table, write_json
from shimmy_ros.core.integrate import OK, batch_sws
from shimmy_ros.core.model import SPEED_INDEX, sws_initial, sws_params
from shimmy_ros.core.params import Config
from shimmy_ros.core.shooting import SYSTEM_IDS, flow, flow_variational, system_jac, system_rhs
from shimmy_ros.core.stability import hopf_points

SPECIAL_TYPES = ("hopf", "fold", "PD", "NS", "BP")


class ContinuationError(AnalysisError, ValueError):
    """Bad input to the continuation (names the value and the allowed range)."""


# ---------------------------------------------------------------------------------------------
# systems
# ---------------------------------------------------------------------------------------------
@dataclass
class System:
    """A compiled system for the continuation: kernel id, parameter vector, continued parameter."""

    name: str
    dim: int
    p: np.ndarray
    ipar: int
    scale: np.ndarray  # typical size of each state (scaling of the arclength and Newton steps)
    h_max: float  # largest RK4 step [time unit]
    n_min: int = 200
    par_scale: float = 1.0
    amp_funcs: dict[str, Callable[[np.ndarray], np.ndarray]] = field(default_factory=dict)

    @property
    def sys_id(self) -> int:
        return SYSTEM_IDS[self.name]

    def with_par(self, u: float) -> np.ndarray:
        q = self.p.copy()
        q[self.ipar] = u
        return q

    def f(self, x: np.ndarray, u: float) -> np.ndarray:
        out = np.empty(self.dim)
        system_rhs(self.sys_id, np.ascontiguousarray(x, dtype=float), self.with_par(u), out)
        return out

    def jac(self, x: np.ndarray, u: float) -> np.ndarray:
        out = np.empty((self.dim, self.dim))
        system_jac(self.sys_id, np.ascontiguousarray(x, dtype=float), self.with_par(u), out)
        return out

    def steps(self, T: float) -> int:
        return max(self.n_min, int(math.ceil(abs(T) / self.h_max)))


def _check_cfg(cfg: Config) -> None:
    n = cfg.nes
    for name, v in (("nes.K_NES", n.K_NES), ("nes.C_NES", n.C_NES), ("nes.m_s", n.m_s)):
        if not math.isfinite(v) or v < 0:
            raise ContinuationError(f"{name} = {v!r} is out of range: allowed [0, inf)")
    w2 = n.K_NES / n.m_s
    if w2 < 0:
        raise ContinuationError(f"nes.omega_s^2 = {w2!r} is negative: allowed [0, inf) 1/(m s)^2")


def sws_system(cfg: Config, nes: bool, u: float = 20.0, step_scale: float = 1.0) -> System:
    """SWS (3 states) or SWS + NES (5 states) with the speed ``u`` [m/s] as continued parameter.

    ``step_scale`` multiplies the RK4 step (0.5: half the step, twice the steps per period)."""
    _check_cfg(cfg)
    if not (math.isfinite(step_scale) and 0.01 <= step_scale <= 10.0):
        raise ContinuationError(f"step_scale = {step_scale!r} is out of range: allowed [0.01, 10]")
    p = sws_params(cfg, u, nes)
    l = cfg.nes.l
    amp: dict[str, Callable[[np.ndarray], np.ndarray]] = {"steer_angle": lambda o: o[:, 0]}
    if nes:
        amp["nes_stroke"] = lambda o: o[:, 3] - l * o[:, 0]
        return System("sws5", 5, p, SPEED_INDEX, np.array([0.05, 2.0, 0.05, 0.02, 1.0]), 2.5e-4 * step_scale,
                      int(round(400 / step_scale)), 10.0, amp)
    return System("sws3", 3, p, SPEED_INDEX, np.array([0.05, 2.0, 0.05]), 1e-3 * step_scale,
                  int(round(200 / step_scale)), 10.0, amp)


def bautin_system(omega: float = 1.0, b: float = 1.0) -> System:
    """Analytic check case ``z' = (λ + iω) z + (b|z|² − |z|⁴) z`` with λ continued.

    Periodic orbits ``r² = ρ`` with ``λ = ρ² − bρ``, period ``2π/ω``, non-trivial multiplier
    ``exp(T (2bρ − 4ρ²))``; Hopf at λ = 0 (``l1 = b/ω``), fold of cycles at ``λ = −b²/4``, ``ρ = b/2``."""
    return System("bautin", 2, np.array([0.0, omega, b]), 0, np.array([1.0, 1.0]), 2 * math.pi / omega / 400,
                  200, 1.0, {"x": lambda o: o[:, 0]})


# ---------------------------------------------------------------------------------------------
# branch data
# ---------------------------------------------------------------------------------------------
@dataclass
class SpecialPoint:
    type: str  # 'hopf' | 'fold' | 'PD' | 'NS' | 'BP' (branch point of cycles)
    u: float
    period: float
    amp_steer_angle: float
    multipliers: list[complex]
    index: int  # branch point after which it lies
    info: dict[str, Any] = field(default_factory=dict)
    x0: np.ndarray | None = field(default=None, repr=False)  # a point of the orbit (not written out)

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.type, "u": self.u, "period": self.period, "amp_steer_angle": self.amp_steer_angle,
                "multipliers_re": [m.real for m in self.multipliers],
                "multipliers_im": [m.imag for m in self.multipliers], "index": self.index, **self.info}


@dataclass
class Branch:
    """One continued family of limit cycles. Arrays have one entry per branch point."""

    system: str
    origin: str  # 'hopf@U' or 'seed@U'
    u: np.ndarray
    period: np.ndarray
    amp_steer_angle: np.ndarray  # max |θ| over the orbit [rad] (first amplitude function)
    amp_nes_stroke: np.ndarray  # max |e_y| over the orbit [m] (NaN without NES)
    multipliers: np.ndarray  # (n, dim) complex, trivial one first
    stable: np.ndarray  # bool
    x0: np.ndarray  # (n, dim) a point of each orbit
    special: list[SpecialPoint]
    closed: bool = False
    ends: tuple[str, str] = ("", "")

    def __len__(self) -> int:
        return int(self.u.size)

    @property
    def u_range(self) -> tuple[float, float]:
        return float(np.min(self.u)), float(np.max(self.u))

    def folds(self) -> list[SpecialPoint]:
        return [s for s in self.special if s.type == "fold"]

    def table(self) -> Table:
        cols: dict[str, Any] = {"u": self.u, "period": self.period, "amp_steer_angle": self.amp_steer_angle,
                                "amp_nes_stroke": self.amp_nes_stroke, "stable": self.stable}
        mu = self.multipliers
        for j in range(mu.shape[1]):
            cols[f"mu{j}_re"] = mu[:, j].real
            cols[f"mu{j}_im"] = mu[:, j].imag
        cols["max_abs_mu"] = np.max(np.abs(mu[:, 1:]), axis=1) if mu.shape[1] > 1 else np.zeros(len(self))
        return Table(cols, {"u": "m/s", "period": "s", "amp_steer_angle": "rad", "amp_nes_stroke": "m"})

    def to_dict(self) -> dict[str, Any]:
        return {"system": self.system, "origin": self.origin, "closed": self.closed, "ends": list(self.ends),
                "u_range": list(self.u_range), "special": [s.to_dict() for s in self.special],
                "points": self.table().to_dict()}


# ---------------------------------------------------------------------------------------------
# shooting
# ---------------------------------------------------------------------------------------------
@dataclass
class _Shot:
    xT: np.ndarray
    M: np.ndarray
    z: np.ndarray
    fT: np.ndarray


def _shoot(sysm: System, x0: np.ndarray, T: float, u: float, with_z: bool = True) -> _Shot:
    d = sysm.dim
    xT, M, z = np.empty(d), np.empty((d, d)), np.zeros(d)
    st = flow_variational(sysm.sys_id, np.ascontiguousarray(x0, dtype=float), sysm.with_par(u), float(T),
                          sysm.steps(T), sysm.ipar if with_z else -1, xT, M, z, np.zeros((0, d)))
    if st != 0:
        raise FloatingPointError("orbit became non-finite")
    return _Shot(xT, M, z, sysm.f(xT, u))


def orbit_samples(sysm: System, x0: np.ndarray, T: float, u: float) -> np.ndarray:
    """States along one period (``n + 1`` RK4 points)."""
    n = sysm.steps(T)
    orb = np.zeros((n + 1, sysm.dim))
    flow(sysm.sys_id, np.ascontiguousarray(x0, dtype=float), sysm.with_par(u), float(T), n, orb)
    return orb


def _amplitudes(sysm: System, x0: np.ndarray, T: float, u: float) -> dict[str, float]:
    orb = orbit_samples(sysm, x0, T, u)
    out = {}
    for k, fn in sysm.amp_funcs.items():
        s = fn(orb)
        i = int(np.argmax(np.abs(s)))
        a = abs(s[i])
        if 0 < i < s.size - 1:  # parabola through the sampled maximum
            y0, y1, y2 = abs(s[i - 1]), a, abs(s[i + 1])
            den = y0 - 2 * y1 + y2
            if den < 0:
                a = y1 - 0.125 * (y2 - y0) ** 2 / den
        out[k] = float(a)
    return out


def _multipliers(sysm: System, M: np.ndarray, x0: np.ndarray, u: float) -> np.ndarray:
    """Eigenvalues of M, the trivial one (eigenvector ∥ f(x0)) first."""
    w, V = np.linalg.eig(M)
    f0 = sysm.f(x0, u)
    nf = np.linalg.norm(f0)
    if nf > 0:
        cos = np.abs(f0 @ V) / (np.linalg.norm(V, axis=0) * nf)
        i = int(np.argmax(cos - 1e-3 * np.abs(w - 1.0)))
    else:
        i = int(np.argmin(np.abs(w - 1.0)))
    rest = np.delete(w, i)
    rest = rest[np.argsort(-np.abs(rest))]
    return np.concatenate(([w[i]], rest))


class _Cont:
    """State of one continuation run (scaled variables ``Y = X / S``)."""

    def __init__(self, sysm: System, tol: float = 1e-9, max_iter: int = 8) -> None:
        self.s = sysm
        self.S = np.concatenate((sysm.scale, [1.0, sysm.par_scale]))
        self.tol = tol
        self.max_iter = max_iter
        self.n_flows = 0

    def split(self, Y: np.ndarray) -> tuple[np.ndarray, float, float]:
        X = Y * self.S
        d = self.s.dim
        return X[:d], float(X[d]), float(X[d + 1])

    def newton_matrix(self, Y: np.ndarray, xref: np.ndarray, fref: np.ndarray,
                      z: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, _Shot]:
        """Rows: periodicity (n), phase (1); columns in scaled variables. Returns (A, residual, shot).

        ``z`` given: that parameter sensitivity is used (chord column), not recomputed."""
        x0, T, u = self.split(Y)
        d = self.s.dim
        sh = _shoot(self.s, x0, T, u, with_z=z is None)
        if z is not None:
            sh.z = z
        self.n_flows += 1
        A = np.zeros((d + 1, d + 2))
        A[:d, :d] = sh.M - np.eye(d)
        A[:d, d] = sh.fT
        A[:d, d + 1] = sh.z
        A[d, :d] = fref
        A = A * self.S[None, :]
        r = np.concatenate((sh.xT - x0, [fref @ (x0 - xref)]))
        return A, r, sh

    @staticmethod
    def tangent(A: np.ndarray, t_old: np.ndarray | None) -> np.ndarray:
        _, _, Vt = np.linalg.svd(A)
        t = Vt[-1]
        if t_old is not None and t @ t_old < 0:
            t = -t
        return t / np.linalg.norm(t)

    def correct(self, Yp: np.ndarray, t: np.ndarray, xref: np.ndarray, fref: np.ndarray,
                fix_par: bool = False) -> tuple[np.ndarray, int, np.ndarray, _Shot] | None:
        """Newton on periodicity + phase + (arclength or fixed parameter). None if it fails."""
        Y = Yp.copy()
        d = self.s.dim
        z: np.ndarray | None = None
        for it in range(1, self.max_iter + 1):
            try:
                A, r, sh = self.newton_matrix(Y, xref, fref, z)
            except FloatingPointError:
                return None
            z = sh.z
            if fix_par:
                row = np.zeros(d + 2)
                row[d + 1] = 1.0
                g = Y[d + 1] - Yp[d + 1]
            else:
                row = t
                g = t @ (Y - Yp)
            G = np.vstack((A, row[None, :]))
            res = np.concatenate((r, [g]))
            try:
                dY = np.linalg.solve(G, -res)
            except np.linalg.LinAlgError:
                return None
            Y = Y + dY
            if not np.all(np.isfinite(Y)) or Y[d] * self.S[d] <= 0:
                return None
            err = np.max(np.abs(dY))
            resn = np.max(np.abs(r[:d] / self.s.scale))
            if err < self.tol and resn < 1e-6:
                A, r, sh = self.newton_matrix(Y, xref, fref)
                return Y, it, A, sh
            if err > 10.0:
                return None
        return None


@dataclass
class _Pt:
    Y: np.ndarray
    t: np.ndarray
    mu: np.ndarray
    amps: dict[str, float]
    tests: np.ndarray  # fold, PD, NS


def _tests(t: np.ndarray, mu: np.ndarray, d: int) -> np.ndarray:
    """Test functions: fold ``t_u``, PD ``∏(μ_i + 1)``, NS ``∏_{i<j}(μ_i μ_j − 1)``, and the branch-point
    function ``∏(μ_i − 1)`` (non-trivial multipliers): at a fold both ``t_u`` and ``∏(μ_i − 1)``
    change sign; at a branch point of cycles (a real multiplier through +1 that is not a fold,
    e.g. the symmetry-breaking pitchfork of the odd-symmetric SWS) only one of them does."""
    nt = mu[1:]
    pd = float(np.real(np.prod(nt + 1.0))) if nt.size else 1.0
    bp = float(np.real(np.prod(nt - 1.0))) if nt.size else 1.0
    ns = 1.0
    for i in range(nt.size):
        for j in range(i + 1, nt.size):
            ns *= nt[i] * nt[j] - 1.0
    return np.array([t[d + 1], pd, float(np.real(ns)), bp])


# ---------------------------------------------------------------------------------------------
# continuation driver
# ---------------------------------------------------------------------------------------------
def _continue(sysm: System, Y0: np.ndarray, t0: np.ndarray, u_range: tuple[float, float], ds: float,
              ds_min: float, ds_max: float, max_points: int, origin: str, amp_min: float,
              hopf_us: Sequence[float], close_loop: bool = True) -> Branch:
    c = _Cont(sysm)
    d = sysm.dim
    first_key = next(iter(sysm.amp_funcs))

    def make_pt(Y: np.ndarray, A: np.ndarray, sh: _Shot, t_old: np.ndarray | None) -> _Pt:
        t = c.tangent(A, t_old)
        x0, T, u = c.split(Y)
        mu = _multipliers(sysm, sh.M, x0, u)
        return _Pt(Y, t, mu, _amplitudes(sysm, x0, T, u), _tests(t, mu, d))

    x0, T0, u0 = c.split(Y0)
    fref0 = sysm.f(x0, u0)
    pts: list[_Pt] = []
    special: list[SpecialPoint] = []
    res = c.correct(Y0, t0, x0, fref0, fix_par=False)
    if res is None:
        raise AnalysisError(f"continuation start at u = {u0:g} did not converge")
    Y, _, A, sh = res
    pts.append(make_pt(Y, A, sh, t0))
    end = ("start", "max_points")
    step = ds
    while len(pts) < max_points:
        cur = pts[-1]
        xc, _, _ = c.split(cur.Y)
        fref = sysm.f(xc, c.split(cur.Y)[2])
        Yp = cur.Y + step * cur.t
        res = c.correct(Yp, cur.t, xc, fref)
        if res is None:
            step *= 0.5
            if step < ds_min:
                end = (end[0], "no_convergence")
                break
            continue
        Y, it, A, sh = res
        new = make_pt(Y, A, sh, cur.t)
        if new.t @ cur.t < 0.9 and step > ds_min:  # sharp turn: the step may have jumped or turned back
            step = max(0.5 * step, ds_min)
            continue
        # special points between cur and new
        tiny = min(new.amps[first_key], cur.amps[first_key]) < 0.4 * amp_min
        flips = [bool(np.sign(cur.tests[k]) != np.sign(new.tests[k]) and np.isfinite(cur.tests[k])
                      and np.isfinite(new.tests[k])) and not tiny for k in range(4)]
        for k, typ in enumerate(("fold", "PD", "NS")):
            if not flips[k]:
                continue
            if k == 0 and not flips[3] and d > 2:
                # t_u turns but no multiplier crosses +1: the branch passes a branch point of cycles
                # (on a pair of mirror-image orbits: the pitchfork where they meet the symmetric one)
                special.append(_branch_point(c, sysm, cur, new, step, 0, len(pts) - 1))
                continue
            sp = _locate(c, sysm, cur, step, k, typ, len(pts) - 1)
            if sp is not None:
                special.append(sp)
        if flips[3] and not flips[0] and d > 2:  # a real multiplier through +1 without a fold
            special.append(_branch_point(c, sysm, cur, new, step, 3, len(pts) - 1))
        pts.append(new)
        xn, Tn, un = c.split(Y)
        if un < u_range[0] or un > u_range[1]:
            end = (end[0], "u_range")
            break
        shrinking = new.amps[first_key] < cur.amps[first_key]
        near_h = min((abs(h - un) for h in hopf_us), default=np.inf)
        if shrinking and len(pts) > 3 and (new.amps[first_key] < 0.4 * amp_min or (
                new.amps[first_key] < amp_min and near_h < 0.05)):
            end = (end[0], "hopf")
            hu = min(hopf_us, key=lambda h: abs(h - un)) if len(hopf_us) else un
            special.append(SpecialPoint("hopf", float(hu), Tn, 0.0, [], len(pts) - 1,
                                        {"note": "branch reaches the equilibrium"}))
            break
        if close_loop and len(pts) > 8:
            dist = np.max(np.abs(pts[0].Y - Y))
            if dist < 1.5 * step and pts[0].t @ new.t > 0:
                end = ("loop", "loop")
                break
        if it <= 3:
            step = min(step * 1.4, ds_max)
        elif it >= 6:
            step = max(step * 0.6, ds_min)
    uniq: list[SpecialPoint] = []
    for sp in special:  # a closed loop may pass a point twice
        if not any(o.type == sp.type and abs(o.u - sp.u) < 1e-5 * max(1.0, abs(sp.u))
                   and abs(o.amp_steer_angle - sp.amp_steer_angle) < 1e-4 * max(sp.amp_steer_angle, 1e-9)
                   for o in uniq):
            uniq.append(sp)
    # a branch point has a double multiplier +1; round-off splits it into a complex pair of tiny angle,
    # whose NS test root is no torus birth: dropped where a BP lies next to it
    bps = [sp.u for sp in uniq if sp.type == "BP"]
    special = [sp for sp in uniq if not (sp.type == "NS" and sp.info.get("angle_rad", 1.0) < 0.02
                                         and any(abs(sp.u - b) < 0.01 for b in bps))]
    n = len(pts)
    Ys = np.array([q.Y for q in pts]) * c.S[None, :]
    mu = np.array([q.mu for q in pts])
    stable = np.all(np.abs(mu[:, 1:]) < 1.0 - 1e-9, axis=1) if d > 1 else np.ones(n, bool)
    amp_stroke = np.array([q.amps.get("nes_stroke", np.nan) for q in pts])
    return Branch(sysm.name, origin, Ys[:, d + 1], Ys[:, d], np.array([q.amps[first_key] for q in pts]),
                  amp_stroke, mu, stable, Ys[:, :d], special, closed=end[1] == "loop", ends=end)


def _branch_point(c: _Cont, sysm: System, cur: _Pt, new: _Pt, step: float, k: int, index: int) -> SpecialPoint:
    """A branch point of cycles (type ``BP``) between ``cur`` and ``new``: located by a root of test
    function ``k`` (``t_u`` on the mirror-image pair, ``∏(μ_i − 1)`` on the symmetric branch) where
    the corrector converges there (``info["located"] = True``); the Newton matrix is singular at a
    branch point, so where it does not the point is the linear interpolation of the test function
    between the two branch points (``located`` False, accurate to the step). ``info`` has the
    symmetry defect ``|φ_{T/2}(x0) + x0|`` (scaled) of the orbit: ≈ 0 for an orbit of the
    odd-symmetric branch."""
    sp = _locate(c, sysm, cur, step, k, "BP", index)
    if sp is not None:
        sp.info["located"] = True
    else:
        a, b = float(cur.tests[k]), float(new.tests[k])
        w = a / (a - b) if a != b else 0.5
        x0, T, u = c.split(cur.Y + w * (new.Y - cur.Y))
        mu = cur.mu if w < 0.5 else new.mu
        amps = {kk: cur.amps[kk] + w * (new.amps[kk] - cur.amps[kk]) for kk in cur.amps}
        sp = SpecialPoint("BP", u, T, amps[next(iter(sysm.amp_funcs))], [complex(m) for m in mu], index,
                          {"located": False, **amps}, x0=x0.copy())
    if sp.x0 is not None:
        sp.info["symmetry_defect"] = symmetry_defect(sysm, sp.x0, sp.period, sp.u)
    return sp


def symmetry_defect(sysm: System, x0: np.ndarray, T: float, u: float) -> float:
    """``max_i |φ_{T/2}(x0) + x0|_i / scale_i``: 0 for an orbit of the odd-symmetric SWS that is its
    own mirror image (``x(t + T/2) = −x(t)``), order of the amplitude for an asymmetric one."""
    half = orbit_samples(sysm, x0, 0.5 * T, u)[-1]
    return float(np.max(np.abs(half + x0) / sysm.scale))


def _locate(c: _Cont, sysm: System, cur: _Pt, step: float, k: int, typ: str, index: int) -> SpecialPoint | None:
    """Root of test function ``k`` on the arclength step from ``cur`` (brentq, every value converged)."""
    d = sysm.dim
    xc, _, uc = c.split(cur.Y)
    fref = sysm.f(xc, uc)
    cache: dict[float, tuple[np.ndarray, np.ndarray, _Shot, float]] = {}

    def g(s: float) -> float:
        if s == 0.0:
            return float(cur.tests[k])
        res = c.correct(cur.Y + s * cur.t, cur.t, xc, fref)
        if res is None:
            raise FloatingPointError
        Y, _, A, sh = res
        t = c.tangent(A, cur.t)
        x0, _, u = c.split(Y)
        mu = _multipliers(sysm, sh.M, x0, u)
        val = float(_tests(t, mu, d)[k])
        cache[s] = (Y, mu, sh, val)
        return val

    try:
        s_root = brentq(g, 0.0, step, xtol=1e-10 * max(step, 1e-12), rtol=1e-12, maxiter=60)
        g(s_root)
    except (ValueError, FloatingPointError, RuntimeError):
        return None
    if s_root not in cache:  # the root is the previous point itself (its test value is 0)
        return None
    Y, mu, _, _ = cache[s_root]
    x0, T, u = c.split(Y)
    nt = mu[1:]
    info: dict[str, Any] = {}
    if typ == "NS":
        cpx = nt[np.abs(nt.imag) > 1e-6]
        if cpx.size == 0 or np.min(np.abs(np.abs(cpx) - 1.0)) > 1e-3:
            return None  # neutral saddle (real pair with μ_i μ_j = 1)
        j = int(np.argmin(np.abs(np.abs(cpx) - 1.0)))
        info["angle_rad"] = float(abs(np.angle(cpx[j])))
    if typ == "PD" and (nt.size == 0 or np.min(np.abs(nt + 1.0)) > 1e-3):
        return None
    amps = _amplitudes(sysm, x0, T, u)
    info.update({k2: v for k2, v in amps.items()})
    return SpecialPoint(typ, u, T, amps[next(iter(sysm.amp_funcs))], [complex(m) for m in mu], index, info,
                        x0=x0.copy())


# ---------------------------------------------------------------------------------------------
# starts: Hopf points and seeds
# ---------------------------------------------------------------------------------------------
def _hopf_start(sysm: System, u_h: float, amp0: float) -> tuple[np.ndarray, np.ndarray]:
    """(Y0, t0) on the equilibrium at a Hopf point: predictor along the critical eigenvector."""
    c = _Cont(sysm)
    J = sysm.jac(np.zeros(sysm.dim), u_h)
    w, V = np.linalg.eig(J)
    i = int(np.argmin(np.abs(w.real) + 1e9 * (w.imag <= 1e-9)))
    q = V[:, i]
    q = q / q[0] if abs(q[0]) > 1e-12 else q / np.linalg.norm(q)
    xr = np.real(q) * amp0  # θ = amp0 at t = 0
    T = 2 * math.pi / abs(w[i].imag)
    X = np.concatenate((xr, [T, u_h]))
    t = np.zeros(sysm.dim + 2)
    t[:sysm.dim] = xr
    t = t / c.S
    t /= np.linalg.norm(t)
    return X / c.S, t


def lyapunov_coefficient(sysm: System, u: float, h: float = 1e-4) -> dict[str, Any]:
    """First Lyapunov coefficient ``l1`` at the equilibrium x = 0 for parameter ``u`` (a Hopf point).

    Kuznetsov (Elements of Applied Bifurcation Theory, 3rd ed., Eq. 3.20 and Sect. 8.7):
    ``l1 = Re[⟨p, C(q,q,q̄)⟩ − 2⟨p, B(q, A⁻¹B(q,q̄))⟩ + ⟨p, B(q̄, (2iωI − A)⁻¹B(q,q))⟩] / (2ω)``
    with ``Aq = iωq``, ``Aᵀp = −iωp``, ``⟨p, q⟩ = p̄ᵀq = 1``, ``⟨q, q⟩ = 1``. B and C are the second and
    third derivatives of f at 0, by central differences of the compiled right-hand side on real
    directions and the polarisation identities (complex arguments by multilinearity). A singular A
    (the NES's structural zero eigenvalue) is handled by least squares; its B-term vanishes for the
    odd-symmetric SWS. ``l1 < 0``: supercritical (stable small cycles), ``> 0``: subcritical."""
    d = sysm.dim
    x0 = np.zeros(d)
    A = sysm.jac(x0, u)
    w, V = np.linalg.eig(A)
    i = int(np.argmin(np.abs(w.real) + 1e9 * (w.imag <= 1e-9)))
    om = float(w[i].imag)
    q = V[:, i] / np.linalg.norm(V[:, i])
    wl, U = np.linalg.eig(A.T)
    j = int(np.argmin(np.abs(wl - (-1j * om))))
    pv = U[:, j]
    pv = pv / np.conj(np.conj(pv) @ q)  # p̄ᵀ q = 1
    sc = sysm.scale
    f0 = sysm.f(x0, u)

    def Q(v: np.ndarray) -> np.ndarray:  # D²f[v, v]
        if not np.any(v):
            return np.zeros(d)
        e = h / np.max(np.abs(v / sc))
        return (sysm.f(e * v, u) - 2 * f0 + sysm.f(-e * v, u)) / e**2

    def K(v: np.ndarray) -> np.ndarray:  # D³f[v, v, v]
        if not np.any(v):
            return np.zeros(d)
        e = h / np.max(np.abs(v / sc))
        return (sysm.f(2 * e * v, u) - 2 * sysm.f(e * v, u) + 2 * sysm.f(-e * v, u) - sysm.f(-2 * e * v, u)) / (
            2 * e**3)

    def Br(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (Q(x + y) - Q(x - y)) / 4.0

    def Cr(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        out = np.zeros(d)
        for s1 in (1, -1):
            for s2 in (1, -1):
                for s3 in (1, -1):
                    out += s1 * s2 * s3 * K(s1 * x + s2 * y + s3 * z)
        return out / 48.0

    def Bc(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        xr, xi, yr, yi = x.real, x.imag, y.real, y.imag
        return Br(xr, yr) - Br(xi, yi) + 1j * (Br(xr, yi) + Br(xi, yr))

    def Cc(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        parts = [(x.real, 1.0), (x.imag, 1j)]
        out = np.zeros(d, complex)
        for a, ca in parts:
            for b, cb in ((y.real, 1.0), (y.imag, 1j)):
                for cc, cz in ((z.real, 1.0), (z.imag, 1j)):
                    out += ca * cb * cz * Cr(a, b, cc)
        return out

    qb = np.conj(q)
    b11 = Bc(q, qb)
    b20 = Bc(q, q)
    term = np.conj(pv) @ Cc(q, q, qb)
    a_norm = float(np.linalg.norm(A))
    if float(np.linalg.norm(b11)) > 1e-12 * max(1.0, a_norm):
        h11 = np.linalg.lstsq(A, b11, rcond=None)[0]
        term -= 2 * (np.conj(pv) @ Bc(q, h11))
    if float(np.linalg.norm(b20)) > 1e-12 * max(1.0, a_norm):
        h20 = np.linalg.solve(2j * om * np.eye(d) - A, b20)
        term += np.conj(pv) @ Bc(qb, h20)
    l1 = float(np.real(term) / (2 * om))
    # transversality dRe λ/du and the normal-form amplitude law A_θ² = c_sqrt (u − u_H)
    du = 1e-5 * max(1.0, abs(u))
    wp = np.linalg.eigvals(sysm.jac(x0, u + du))
    wm = np.linalg.eigvals(sysm.jac(x0, u - du))
    lam_p = wp[np.argmin(np.abs(wp - w[i]))]
    lam_m = wm[np.argmin(np.abs(wm - w[i]))]
    dmu = float((lam_p.real - lam_m.real) / (2 * du))
    c_sqrt = 4 * abs(q[0]) ** 2 * (-dmu) / (om * l1) if l1 != 0 else float("nan")
    return {"u": float(u), "omega": om, "l1": l1, "dre_lambda_du": dmu,
            "criticality": "supercritical" if l1 < 0 else "subcritical", "sqrt_law_coefficient": c_sqrt}


def converge_seed(sysm: System, x0: np.ndarray, T: float, u: float) -> tuple[np.ndarray, float] | None:
    """Newton at fixed u from a guess of a periodic orbit; returns (x0, T) or None."""
    c = _Cont(sysm, max_iter=20)
    Y = np.concatenate((x0, [T, u])) / c.S
    res = c.correct(Y, np.zeros(sysm.dim + 2), x0.copy(), sysm.f(x0, u), fix_par=True)
    if res is None:
        return None
    xs, Ts, _ = c.split(res[0])
    return xs, Ts


def _seed_tangent(sysm: System, x0: np.ndarray, T: float, u: float, direction: float) -> tuple[np.ndarray, np.ndarray]:
    c = _Cont(sysm)
    Y = np.concatenate((x0, [T, u])) / c.S
    A, _, _ = c.newton_matrix(Y, x0, sysm.f(x0, u))
    t = c.tangent(A, None)
    if np.sign(t[-1]) != np.sign(direction) and t[-1] != 0:
        t = -t
    return Y, t


# ---------------------------------------------------------------------------------------------
# Poincaré section of brute-force runs
# ---------------------------------------------------------------------------------------------
@dataclass
class Attractor:
    """Steady attractor of one brute-force run, classified by its Poincaré section θ' = 0 (θ max)."""

    u: float
    theta0: float
    kind: str  # 'equilibrium' | 'periodic' | 'quasi-periodic' | 'transient' | 'diverged'
    n_section: int
    section_spread: float  # (max − min)/mean of θ on the section
    period: float  # time between returns (× k for period-k) [s]
    amp_steer_angle: float
    period_k: int
    x_section: np.ndarray  # a state on the section


def poincare_classify(hist: np.ndarray, dt: float, u: float, theta0: float, tol: float = 2e-3,
                      max_k: int = 6, a_eq: float = 1e-5) -> Attractor:
    """Periodic (period-k, k ≤ ``max_k``: the section values repeat after k returns within ``tol``
    relative) vs quasi-periodic (they fill a band, going up and down at least three times) vs
    transient (they drift, at most two turns: not settled) from the section θ' = 0, θ' decreasing,
    of a history ``hist``."""
    th, thd = hist[:, 0], hist[:, 1]
    amp = float(np.max(np.abs(th))) if th.size else 0.0
    if amp < a_eq:
        return Attractor(u, theta0, "equilibrium", 0, 0.0, float("nan"), amp, 0, hist[-1].copy())
    idx = np.nonzero((thd[:-1] > 0) & (thd[1:] <= 0))[0]
    if idx.size < 2 * max_k + 2:
        return Attractor(u, theta0, "transient", int(idx.size), float("nan"), float("nan"), amp, 0,
                         hist[-1].copy())
    a = thd[idx] / (thd[idx] - thd[idx + 1])
    xs = hist[idx] + a[:, None] * (hist[idx + 1] - hist[idx])
    ts = (idx + a) * dt
    vals = xs[:, 0]
    spread = float((np.max(vals) - np.min(vals)) / max(np.mean(np.abs(vals)), 1e-300))
    for k in range(1, max_k + 1):
        dv = np.abs(vals[k:] - vals[:-k])
        if np.max(dv) <= tol * np.mean(np.abs(vals)):
            period = float(np.mean(ts[k:] - ts[:-k]))
            return Attractor(u, theta0, "periodic", int(idx.size), spread, period, amp, k, xs[-1 - k].copy())
    dv = np.diff(vals)
    turns = int(np.sum(dv[1:] * dv[:-1] < 0))
    # an envelope going up and down (at least one and a half modulation cycles) is an attractor;
    # a monotone drift (decay or growth, at most one turn) is a run not yet settled
    kind = "quasi-periodic" if turns >= 3 else "transient"
    return Attractor(u, theta0, kind, int(idx.size), spread, float(np.mean(np.diff(ts))), amp, 0, xs[-1].copy())


def brute_force_attractors(cfg: Config, nes: bool, speeds: Sequence[float], theta0s: Sequence[float],
                           t_settle: float = 40.0, t_record: float = 20.0, dt: float | None = None) -> list[Attractor]:
    """Direct runs (batched) at every (speed, θ0), θ'(0) = 0, e_y(0) = 0; the final ``t_record``
    seconds are classified by :func:`poincare_classify`."""
    dt = float(dt or cfg.simulation.dt)
    l = cfg.nes.l
    combos = [(float(u), float(th)) for u in speeds for th in theta0s]
    if not combos:
        return []
    X = np.array([sws_initial(th, 0.0, 0.0, l) for _, th in combos])
    P = np.array([sws_params(cfg, u, nes) for u, _ in combos])
    lim = cfg.simulation.divergence_limit
    r1 = batch_sws(X, P, dt, t_settle, min(1.0, t_settle), limit=lim)
    r2 = batch_sws(r1.final_state, P, dt, t_record, t_record, record_dt=dt, limit=lim)
    out = []
    for i, (u, th) in enumerate(combos):
        if r1.status[i] != OK or r2.status[i] != OK:
            out.append(Attractor(u, th, "diverged", 0, float("nan"), float("nan"), float("nan"), 0,
                                 np.zeros(5)))
            continue
        out.append(poincare_classify(r2.history[i], dt, u, th))
    return out


# ---------------------------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------------------------
def _check_range(u_range: Sequence[float]) -> tuple[float, float]:
    if len(u_range) != 2:
        raise ContinuationError(f"u_range = {tuple(u_range)!r} must be (u_lo, u_hi)")
    lo, hi = float(u_range[0]), float(u_range[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or not 0 < lo < hi:
        raise ContinuationError(f"u_range = ({lo!r}, {hi!r}) is empty or invalid: need 0 < u_lo < u_hi (finite) m/s")
    return lo, hi


def _same_branch(br: Branch, u: float, amp: float, rtol: float = 0.01) -> bool:
    """Does branch ``br`` pass through (u, amp)? (linear interpolation between adjacent points)."""
    uu, aa = br.u, br.amp_steer_angle
    for i in range(len(uu) - 1):
        lo, hi = sorted((uu[i], uu[i + 1]))
        if lo - 1e-9 <= u <= hi + 1e-9:
            w = 0.0 if hi == lo else (u - uu[i]) / (uu[i + 1] - uu[i])
            a = aa[i] + w * (aa[i + 1] - aa[i])
            if abs(a - amp) <= rtol * max(amp, 1e-12):
                return True
    return False


def continue_cycles(cfg: Config, nes: bool, u_range: Sequence[float] = (5.0, 45.0),
                    seeds: Sequence[float] | str | None = "auto", ds: float = 0.02, ds_min: float = 1e-5,
                    ds_max: float = 0.03, max_points: int = 400, seed_theta0: Sequence[float] = (0.003, 0.03, 0.1, 0.3),
                    from_hopf: bool = True, amp_min: float = 2.5e-3, step_scale: float = 1.0,
                    progress: Callable[[str], None] | None = None,
                    switch_branch_points: bool = False) -> list[Branch]:
    """Every branch of limit cycles of the SWS (``nes=False``, 3 states) or SWS + NES (5 states)
    over ``u_range`` [m/s]: from each Hopf point and from brute-force seeds at the speeds ``seeds``
    (``"auto"``: 9 speeds over the range; ``None``/empty: no seeds) × ``seed_theta0`` [rad].

    ``ds``, ``ds_min``, ``ds_max`` are arclength steps in the scaled variables (states over their
    typical size, u over 10 m/s). Each branch carries its special points (fold / PD / NS / hopf with
    exact u). A seed whose orbit already lies on a traced branch (1 %) is skipped. ``step_scale``
    scales the RK4 step of the shooting (:func:`sws_system`; 0.5 for a half-step check).
    ``switch_branch_points``: at every branch point of cycles (type ``BP``) also trace the symmetric
    branch through it (:func:`_switch_branch`; origin ``bp@U``)."""
    lo, hi = _check_range(u_range)
    if max_points < 2:
        raise ContinuationError(f"max_points = {max_points!r} is out of range: allowed >= 2")
    if not (0 < ds_min <= ds <= ds_max) or not all(math.isfinite(v) for v in (ds, ds_min, ds_max)):
        raise ContinuationError(f"ds = {ds!r}, ds_min = {ds_min!r}, ds_max = {ds_max!r}: "
                                "need 0 < ds_min <= ds <= ds_max")
    if isinstance(seeds, str):
        if seeds != "auto":
            raise ContinuationError(f"seeds = {seeds!r} is not allowed: 'auto', None or a list of speeds")
        seed_us: list[float] = list(np.linspace(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), 9))
    else:
        seed_us = [float(s) for s in (seeds or [])]
    for s in seed_us:
        if not math.isfinite(s) or not lo <= s <= hi:
            raise ContinuationError(f"seed speed {s!r} is outside u_range [{lo:g}, {hi:g}] m/s")
    sysm = sws_system(cfg, nes, 0.5 * (lo + hi), step_scale)
    say = progress or (lambda s: None)
    hopf = [h.speed for h in hopf_points(cfg, "sws_nes" if nes else "sws", 0.5, 80.0)]
    branches: list[Branch] = []
    l1 = {uh: lyapunov_coefficient(sysm, uh) for uh in hopf if lo <= uh <= hi}
    if from_hopf:
        for uh in hopf:
            if not lo <= uh <= hi:
                continue
            if any(any(abs(s.u - uh) < 1e-3 for s in b.special if s.type == "hopf") for b in branches):
                continue  # reached already from the other end
            Y0, t0 = _hopf_start(sysm, uh, 5e-4)
            c = _Cont(sysm)
            Y0 = Y0 + ds * t0  # step off the equilibrium
            say(f"branch from Hopf u = {uh:.4f} m/s")
            try:
                br = _continue(sysm, Y0, t0, (lo, hi), ds, ds_min, ds_max, max_points, f"hopf@{uh:.6g}",
                               amp_min, hopf, close_loop=False)
            except AnalysisError as err:
                say(f"  skipped: {err}")
                continue
            del c
            br.special.insert(0, SpecialPoint("hopf", float(uh), float(br.period[0]), 0.0, [], 0, {}))
            branches.append(br)
    for br in branches:
        for sp in br.special:
            if sp.type == "hopf":
                near = min(l1, key=lambda h: abs(h - sp.u)) if l1 else None
                if near is not None and abs(near - sp.u) < 1e-6:
                    sp.info.update(l1[near])
    if seed_us:
        say(f"brute-force seeds: {len(seed_us)} speeds x {len(seed_theta0)} theta0")
        atts = brute_force_attractors(cfg, nes, seed_us, seed_theta0)
        for a in atts:
            if a.kind != "periodic" or a.period_k != 1:
                continue
            if any(_same_branch(b, a.u, a.amp_steer_angle) for b in branches):
                continue
            x0 = a.x_section[:sysm.dim]
            conv = converge_seed(sysm, x0, a.period, a.u)
            if conv is None:
                continue
            xs, Ts = conv
            amp = _amplitudes(sysm, xs, Ts, a.u)["steer_angle"]
            if any(_same_branch(b, a.u, amp) for b in branches):
                continue
            say(f"branch from seed u = {a.u:.3f} m/s, amplitude {amp:.4g} rad")
            parts = []
            for direction in (1.0, -1.0):
                Y0, t0 = _seed_tangent(sysm, xs, Ts, a.u, direction)
                try:
                    parts.append(_continue(sysm, Y0, t0, (lo, hi), ds, ds_min, ds_max, max_points,
                                           f"seed@{a.u:.6g}", amp_min, hopf))
                except AnalysisError:
                    continue
                if parts[-1].closed:
                    break
            if parts:
                branches.append(_join(parts))
    if switch_branch_points:
        for br in list(branches):
            for sp in [q for q in br.special if q.type == "BP"]:
                if sp.x0 is None or any(b is not br and _same_branch(b, sp.u, sp.amp_steer_angle, 0.02)
                                        for b in branches if b.origin.startswith("bp@")):
                    continue
                say(f"branch switching at the branch point u = {sp.u:.4f} m/s")
                sym = _switch_branch(sysm, br, sp, (lo, hi), ds, ds_min, ds_max, max_points, amp_min, hopf)
                if sym is not None:
                    branches.append(sym)
    return branches


def _switch_branch(sysm: System, br: Branch, sp: SpecialPoint, u_range: tuple[float, float], ds: float,
                   ds_min: float, ds_max: float, max_points: int, amp_min: float,
                   hopf: Sequence[float], du: float = 0.02) -> Branch | None:
    """The symmetric branch through a branch point ``sp`` reached on a pair of mirror-image orbits
    (the symmetry-breaking pitchfork of cycles of the odd-symmetric SWS, x → −x). At the pitchfork
    the orbit is its own mirror image, so ``(x(t) − x(t + T/2)) / 2`` is a symmetric orbit there;
    it is converged by Newton at a speed ``du`` beyond the branch's extreme (where only the symmetric
    orbit exists nearby, so the Newton matrix is regular; at the pitchfork itself it is singular)
    and continued both ways."""
    assert sp.x0 is not None
    half = orbit_samples(sysm, sp.x0, 0.5 * sp.period, sp.u)[-1]
    xs = 0.5 * (sp.x0 - half)
    u_lo, u_hi = br.u_range
    outward = -1.0 if abs(sp.u - u_lo) < abs(sp.u - u_hi) else 1.0
    u_s = sp.u + outward * du
    conv = converge_seed(sysm, xs, sp.period, u_s)
    if conv is None:
        return None
    x0, T = conv
    if symmetry_defect(sysm, x0, T, u_s) > 1e-3:
        return None  # converged onto an asymmetric orbit, not the symmetric branch
    parts = []
    for direction in (1.0, -1.0):
        Y0, t0 = _seed_tangent(sysm, x0, T, u_s, direction)
        try:
            parts.append(_continue(sysm, Y0, t0, u_range, ds, ds_min, ds_max, max_points, f"bp@{sp.u:.6g}",
                                   amp_min, hopf))
        except AnalysisError:
            continue
        if parts[-1].closed:
            break
    return _join(parts) if parts else None


def _join(parts: list[Branch]) -> Branch:
    """One branch from the two directions of a seed (the second reversed in front of the first)."""
    if len(parts) == 1:
        return parts[0]
    a, b = parts
    n_b = len(b)

    def cat(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.concatenate((y[::-1][:-1], x))

    special = []
    for s in b.special:
        s.index = n_b - 2 - s.index
        special.append(s)
    for s in a.special:
        s.index = s.index + n_b - 1
        special.append(s)
    return Branch(a.system, a.origin, cat(a.u, b.u), cat(a.period, b.period), cat(a.amp_steer_angle, b.amp_steer_angle),
                  cat(a.amp_nes_stroke, b.amp_nes_stroke), np.concatenate((b.multipliers[::-1][:-1], a.multipliers)),
                  cat(a.stable, b.stable), np.concatenate((b.x0[::-1][:-1], a.x0)), special, closed=False,
                  ends=(b.ends[1], a.ends[1]))


def isola_range(cfg: Config, u_probe: Sequence[float] = (18.0,), u_range: Sequence[float] = (3.0, 60.0),
                theta0: Sequence[float] = (0.1,), nes: bool = True, **kw: Any) -> tuple[float, float]:
    """(u_is,min, u_is,max) [m/s]: the extreme speeds (folds of cycles) of the isola — a closed branch
    of limit cycles not connected to a Hopf point — on which the brute-force attractors from
    ``theta0`` at the speeds ``u_probe`` lie (the widest if several); (NaN, NaN) when none of them
    is periodic on a closed branch (e.g. the high response is quasi-periodic there, or none exists).
    ``kw`` go to :func:`continue_cycles` (default here ``ds_max = 0.06``: fewer points, same folds)."""
    kw.setdefault("ds_max", 0.06)
    brs = continue_cycles(cfg, nes, u_range, seeds=list(u_probe), seed_theta0=theta0, from_hopf=False, **kw)
    best: tuple[float, float] = (float("nan"), float("nan"))
    for b in closed_branches(brs):
        lo_hi = branch_extremes(b)
        if math.isnan(best[0]) or lo_hi[1] - lo_hi[0] > best[1] - best[0]:
            best = lo_hi
    return best


def closed_branches(branches: Sequence[Branch]) -> list[Branch]:
    """The branches that are closed loops (isolas: not connected to a Hopf point)."""
    return [b for b in branches if b.closed and "hopf" not in b.ends]


def branch_extremes(b: Branch) -> tuple[float, float]:
    """(u_min, u_max) of a branch: the located folds (or located branch points) at its ends where
    they are the extremes, else the vertex of the parabola through the three points around the extreme."""
    out = []
    for pick in (np.argmin, np.argmax):
        i = int(pick(b.u))
        ue = float(b.u[i])
        f = [s.u for s in b.special if (s.type == "fold" or (s.type == "BP" and s.info.get("located")))
             and abs(s.u - ue) < 0.05]
        if f:
            ue = float(min(f)) if pick is np.argmin else float(max(f))
        elif 0 < i < len(b) - 1 or b.closed:
            j = [(i - 1) % len(b), i, (i + 1) % len(b)]
            s = np.array([-1.0, 0.0, 1.0])
            cf = np.polyfit(s, b.u[j], 2)
            if cf[0] != 0:
                sv = -cf[1] / (2 * cf[0])
                if abs(sv) <= 1:
                    ue = float(np.polyval(cf, sv))
        out.append(ue)
    return out[0], out[1]


# ---------------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------------
def branches_table(branches: Sequence[Branch]) -> Table:
    """Every branch point, one row each (branch index, u, period, amplitudes, multipliers, stable)."""
    rows: list[dict[str, Any]] = []
    for k, b in enumerate(branches):
        t = b.table()
        for i in range(len(b)):
            row = {"branch": k, "system": b.system, "origin": b.origin}
            row.update({c: t[c][i] for c in t.keys()})
            rows.append(row)
    if not rows:
        return Table({})
    keys = list(dict.fromkeys(k for r in rows for k in r))
    return Table({k: np.array([r.get(k, np.nan) for r in rows]) for k in keys},
                 {"u": "m/s", "period": "s", "amp_steer_angle": "rad", "amp_nes_stroke": "m"})


def write_outputs(branches: Sequence[Branch], out: str | Path, stem: str,
                  extra: dict[str, Any] | None = None) -> dict[str, Path]:
    """``STEM.json`` (branches with special points) and ``STEM.csv`` (every branch point)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    j = write_json(out / f"{stem}.json", {"branches": [b.to_dict() for b in branches], **(extra or {})})
    c = branches_table(branches).to_csv(out / f"{stem}.csv")
    return {"json": j, "csv": c}
