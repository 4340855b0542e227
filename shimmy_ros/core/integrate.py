"""Fixed-step RK4 integrators (compiled) for the full vehicle and for batches of single wheels.

* :class:`VehicleStepper` advances the full vehicle incrementally (the simulation node's engine).
  Each step is checked; a non-finite or diverging state is reported as a :class:`StepStatus`
  and the last finite state is kept — never NaN output.
* :func:`integrate_sws` / :func:`integrate_fvm` record decimated time histories of one run.
* :func:`batch_sws` advances many SWS+NES systems at once, each with its own parameter vector and
  initial condition (numba ``prange`` over the systems, both cores), and returns per-system
  steady-state statistics (Eq. 24 peaks) over a final window, plus optional decimated histories.

The adaptive reference path is :func:`shimmy_ros.core.reference.solve_reference` (``solve_ivp``).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from shimmy_ros.core.model import (
    N_FVM,
    N_SWS,
    P_DREF,
    P_L,
    P_MUFZ,
    P_NESON,
    P_U,
    WHEEL_OFFSET,
    fvm_rhs,
    wheel_deriv,
)

OK, NONFINITE, DIVERGED = 0, 1, 2


class StepStatus(enum.IntEnum):
    OK = OK
    NONFINITE = NONFINITE
    DIVERGED = DIVERGED


@njit(cache=True)
def _check(x: np.ndarray, limit: float, n_wheels: int, offset: int) -> int:
    for j in range(x.shape[0]):
        if not np.isfinite(x[j]):
            return NONFINITE
    for i in range(n_wheels):
        if abs(x[offset + 5 * i]) > limit:
            return DIVERGED
    return OK


@njit(cache=True)
def rk4_fvm_steps(x: np.ndarray, p: np.ndarray, dt: float, n: int, limit: float) -> tuple[int, int]:
    """Advance ``x`` in place by up to ``n`` RK4 steps; returns (status, steps_done).

    On a bad step the state before it is kept (``x`` stays finite)."""
    k1 = np.empty(N_FVM)
    k2 = np.empty(N_FVM)
    k3 = np.empty(N_FVM)
    k4 = np.empty(N_FVM)
    tmp = np.empty(N_FVM)
    new = np.empty(N_FVM)
    h2 = 0.5 * dt
    for s in range(n):
        fvm_rhs(x, p, k1)
        for j in range(N_FVM):
            tmp[j] = x[j] + h2 * k1[j]
        fvm_rhs(tmp, p, k2)
        for j in range(N_FVM):
            tmp[j] = x[j] + h2 * k2[j]
        fvm_rhs(tmp, p, k3)
        for j in range(N_FVM):
            tmp[j] = x[j] + dt * k3[j]
        fvm_rhs(tmp, p, k4)
        for j in range(N_FVM):
            new[j] = x[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        st = _check(new, limit, 4, WHEEL_OFFSET)
        if st != OK:
            return st, s
        for j in range(N_FVM):
            x[j] = new[j]
    return OK, n


@njit(cache=True, inline="always")
def _sws_f(th: float, thd: float, al: float, y: float, yd: float, p: np.ndarray):  # type: ignore[no-untyped-def]
    u = p[P_U]
    d0, d1, d2, d3, d4, _ = wheel_deriv(th, thd, al, y, yd, u, 0.0, p[P_MUFZ], p[P_NESON], p[P_DREF], p)
    return d0, d1, d2, d3, d4


@njit(cache=True)
def _sws_run(x: np.ndarray, p: np.ndarray, dt: float, n: int, stride: int, hist: np.ndarray,
             n_window: int, stats: np.ndarray, limit: float) -> int:
    """One SWS run in place (RK4 on scalar locals, the same arithmetic as ``sws_rhs``).

    Statistics over the last ``n_window`` steps (Eq. 24 peaks of θ):
    stats = [sum|peak|, n_peaks, max|θ|, max|e_y|, status, zero-crossing count]."""
    l = p[P_L]
    x0, x1, x2, x3, x4 = x[0], x[1], x[2], x[3], x[4]
    prev2 = abs(x0)
    prev1 = abs(x0)
    sum_pk = 0.0
    n_pk = 0
    max_th = 0.0
    max_ey = 0.0
    n_zero = 0
    prev_th = x0
    status = OK
    n_rec = hist.shape[0]
    if n_rec > 0:
        for j in range(N_SWS):
            hist[0, j] = x[j]
    start = n - n_window
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for s in range(n):
        a0, a1, a2, a3, a4 = _sws_f(x0, x1, x2, x3, x4, p)
        b0, b1, b2, b3, b4 = _sws_f(x0 + h2 * a0, x1 + h2 * a1, x2 + h2 * a2, x3 + h2 * a3, x4 + h2 * a4, p)
        c0, c1, c2, c3, c4 = _sws_f(x0 + h2 * b0, x1 + h2 * b1, x2 + h2 * b2, x3 + h2 * b3, x4 + h2 * b4, p)
        d0, d1, d2, d3, d4 = _sws_f(x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3, x4 + dt * c4, p)
        th = x0 + h6 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        if not np.isfinite(th) or abs(th) > limit:
            status = NONFINITE if not np.isfinite(th) else DIVERGED
            break
        x0 = th
        x1 = x1 + h6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        x2 = x2 + h6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x3 = x3 + h6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
        x4 = x4 + h6 * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
        a = abs(th)
        if s >= start:
            # |θ_m| > max(|θ_{m-1}|, |θ_{m+1}|): prev1 is θ_m, a is θ_{m+1}
            if s > start and prev1 > prev2 and prev1 > a:
                sum_pk += prev1
                n_pk += 1
            if a > max_th:
                max_th = a
            ey = abs(x3 - l * th)
            if ey > max_ey:
                max_ey = ey
            if (th > 0.0) != (prev_th > 0.0):
                n_zero += 1
        prev2 = prev1
        prev1 = a
        prev_th = th
        if stride > 0 and (s + 1) % stride == 0:
            r = (s + 1) // stride
            if r < n_rec:
                hist[r, 0] = x0
                hist[r, 1] = x1
                hist[r, 2] = x2
                hist[r, 3] = x3
                hist[r, 4] = x4
    x[0] = x0
    x[1] = x1
    x[2] = x2
    x[3] = x3
    x[4] = x4
    stats[0] = sum_pk
    stats[1] = n_pk
    stats[2] = max_th
    stats[3] = max_ey
    stats[4] = status
    stats[5] = n_zero
    return status


@njit(cache=True, parallel=True)
def _batch(X: np.ndarray, P: np.ndarray, dt: float, n: int, stride: int, H: np.ndarray, n_window: int,
           S: np.ndarray, limit: float) -> None:
    for i in prange(X.shape[0]):
        _sws_run(X[i], P[i], dt, n, stride, H[i], n_window, S[i], limit)


@dataclass
class BatchResult:
    """Per-system results of :func:`batch_sws` (arrays of length N)."""

    final_state: np.ndarray  # (N, 5)
    amplitude: np.ndarray  # mean |peak| of θ over the window (Eq. 24) [rad]; 0 when no peak
    max_steer_angle: np.ndarray  # max |θ| over the window [rad]
    max_stroke: np.ndarray  # max |e_y| over the window [m]
    n_peaks: np.ndarray
    frequency: np.ndarray  # zero crossings / (2 window) [Hz]
    status: np.ndarray  # StepStatus per system
    history: np.ndarray  # (N, n_rec, 5) decimated states, or (N, 0, 5)
    history_dt: float


def batch_sws(x0: np.ndarray, params: np.ndarray, dt: float, t_end: float, window: float,
              record_dt: float = 0.0, limit: float = 1.5) -> BatchResult:
    """Advance N single-wheel systems (own parameters ``params[i]``, own ``x0[i]``) for ``t_end``.

    ``window`` is the final time span over which the steady-state statistics are taken."""
    X = np.ascontiguousarray(np.array(x0, dtype=float, ndmin=2))
    P = np.ascontiguousarray(np.array(params, dtype=float, ndmin=2))
    if P.shape[0] == 1 and X.shape[0] > 1:
        P = np.repeat(P, X.shape[0], axis=0)
    if X.shape[0] == 1 and P.shape[0] > 1:
        X = np.repeat(X, P.shape[0], axis=0)
    if X.shape[0] != P.shape[0]:
        raise ValueError(f"x0 has {X.shape[0]} systems, params {P.shape[0]}")
    n = int(round(t_end / dt))
    n_window = min(n, int(round(window / dt)))
    stride = int(round(record_dt / dt)) if record_dt > 0 else 0
    n_rec = n // stride + 1 if stride else 0
    H = np.zeros((X.shape[0], n_rec, N_SWS))
    S = np.zeros((X.shape[0], 6))
    _batch(X, P, dt, n, stride, H, n_window, S, limit)
    npk = S[:, 1]
    amp = np.where(npk > 0, S[:, 0] / np.maximum(npk, 1), 0.0)
    win_t = n_window * dt
    return BatchResult(final_state=X, amplitude=amp, max_steer_angle=S[:, 2], max_stroke=S[:, 3],
                       n_peaks=npk.astype(int), frequency=S[:, 5] / (2 * win_t) if win_t > 0 else S[:, 5],
                       status=S[:, 4].astype(int), history=H, history_dt=stride * dt)


def integrate_sws(x0: np.ndarray, p: np.ndarray, dt: float, t_end: float, record_dt: float | None = None,
                  limit: float = 1.5) -> tuple[np.ndarray, np.ndarray, int]:
    """One SWS run; returns (t, states (n_rec, 5), status). ``record_dt`` defaults to ``dt``."""
    res = batch_sws(np.asarray(x0)[None, :], np.asarray(p)[None, :], dt, t_end, window=t_end,
                    record_dt=max(record_dt or dt, dt), limit=limit)  # at least every step recorded
    h = res.history[0]
    t = np.arange(h.shape[0]) * res.history_dt
    st = int(res.status[0])
    if st != OK:  # trim the zero rows after the failure
        last = int(np.max(np.nonzero(np.any(h != 0.0, axis=1))[0])) + 1
        h, t = h[:last], t[:last]
    return t, h, st


@njit(cache=True)
def _fvm_record(x: np.ndarray, p: np.ndarray, dt: float, n: int, stride: int, hist: np.ndarray,
                limit: float) -> tuple[int, int]:
    for j in range(N_FVM):
        hist[0, j] = x[j]
    done = 0
    r = 1
    while done < n:
        st, k = rk4_fvm_steps(x, p, dt, min(stride, n - done), limit)
        done += k
        if st != OK:
            return st, r
        if r < hist.shape[0]:
            for j in range(N_FVM):
                hist[r, j] = x[j]
        r += 1
    return OK, r


def integrate_fvm(x0: np.ndarray, p: np.ndarray, dt: float, t_end: float, record_dt: float | None = None,
                  limit: float = 1.5) -> tuple[np.ndarray, np.ndarray, int]:
    """One full-vehicle run; returns (t, states (n_rec, 25), status)."""
    n = int(round(t_end / dt))
    stride = max(1, int(round((record_dt or dt) / dt)))
    n_rec = -(-n // stride) + 1
    hist = np.zeros((n_rec, N_FVM))
    x = np.array(x0, dtype=float)
    st, r = _fvm_record(x, np.asarray(p, dtype=float), dt, n, stride, hist, limit)
    hist = hist[: min(r, n_rec)]
    return np.arange(hist.shape[0]) * stride * dt, hist, int(st)


class VehicleStepper:
    """Incremental full-vehicle integrator: owns the state and the simulated time.

    ``advance(seconds)`` runs whole RK4 steps; on a non-finite or diverging step it stops, keeps
    the last finite state and returns the status (it never raises for numerical failure).
    """

    def __init__(self, x0: np.ndarray, p: np.ndarray, dt: float, limit: float = 1.5) -> None:
        self.x = np.array(x0, dtype=float)
        self.p = np.array(p, dtype=float)
        self.dt = float(dt)
        self.limit = float(limit)
        self.steps = 0
        self.status = StepStatus.OK

    @property
    def time(self) -> float:
        """Simulated time [s] (steps × dt, no accumulated round-off)."""
        return self.steps * self.dt

    def advance_steps(self, n: int) -> StepStatus:
        st, k = rk4_fvm_steps(self.x, self.p, self.dt, int(n), self.limit)
        self.steps += int(k)
        self.status = StepStatus(int(st))
        return self.status

    def set_nes_enabled(self, wheel: int, enabled: bool) -> None:
        from shimmy_ros.core.model import P_NESON4, lock_nes

        if not enabled:
            lock_nes(self.x, wheel, float(self.p[P_L]))
        elif self.p[P_NESON4 + wheel] < 0.5:
            lock_nes(self.x, wheel, float(self.p[P_L]))  # start from zero stroke
        self.p[P_NESON4 + wheel] = 1.0 if enabled else 0.0


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel once, e.g. at node start-up."""
    from shimmy_ros.core.model import fvm_initial, fvm_params, sws_initial, sws_params
    from shimmy_ros.core.params import default_config

    cfg = default_config()
    rk4_fvm_steps(fvm_initial(cfg), fvm_params(cfg), 1e-3, 1, 10.0)
    batch_sws(sws_initial()[None, :], sws_params(cfg)[None, :], 1e-3, 2e-3, 1e-3, record_dt=1e-3)
