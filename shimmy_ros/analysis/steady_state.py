"""Steady-state detection of the model sweeps: the transient rule, run classification, batched runs
with the half-window convergence check (no ROS).

Transient rule (:class:`SteadyStateRule`): a fresh run lasts ``t_end`` (60 s), a continuation step
``t_step`` (30 s); everything before the final ``window`` (20 s) is discarded as transient. The
window is split in two halves with Eq. 24 amplitudes ``A1``, ``A2``. The run is *converged* when
``|A1 − A2| ≤ rtol_trend · max(A1, A2)`` (3 %). Otherwise it is continued by ``t_extend`` (40 s)
and measured again, at most ``max_extend`` (2) times; it is then also converged when its last three
half-window amplitudes are not monotone and agree within ``rtol`` (20 %). Classification
(:func:`classify`): ``diverged`` (integrator status), ``equilibrium`` (``A2 < a_eq`` = 1e-5 rad),
``transient`` (not converged after the extensions), ``periodic`` (``max|θ| / A − 1 <
modulation_tol`` = 5 %) or ``modulated``.

:func:`run_batch` runs a batch of single-wheel systems (:func:`shimmy_ros.core.integrate.batch_sws`,
numba ``prange``) and measures both halves of the final window; :func:`settle` adds the extensions.
Used by :mod:`shimmy_ros.analysis.bifurcation` and :mod:`shimmy_ros.analysis.nes_study`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from shimmy_ros.analysis.errors import AnalysisError
from shimmy_ros.core.integrate import OK, batch_sws
from shimmy_ros.core.params import Config

FloatSeq = Sequence[float] | np.ndarray
"""A sequence of floats or a 1-D numpy array."""
KINDS = ("equilibrium", "periodic", "modulated", "transient", "diverged")
STEADY_KINDS = ("equilibrium", "periodic", "modulated")


@dataclass(frozen=True)
class SteadyStateRule:
    """Transient rule of the model sweeps (see the module docstring). Times in s, amplitudes in rad."""

    t_end: float = 60.0
    t_step: float = 30.0
    window: float = 20.0
    rtol: float = 0.2
    rtol_trend: float = 0.03
    a_eq: float = 1e-5
    max_extend: int = 2
    t_extend: float = 40.0
    modulation_tol: float = 0.05
    dt: float | None = None  # integrator step; None: cfg.simulation.dt

    def __post_init__(self) -> None:
        if not 0 < self.window <= min(self.t_end, self.t_step):
            raise AnalysisError(f"window = {self.window} s must be in (0, min(t_end, t_step)] "
                                f"= (0, {min(self.t_end, self.t_step)}] s")
        if self.t_extend < self.window:
            raise AnalysisError(f"t_extend = {self.t_extend} s must be >= window = {self.window} s")
        if self.rtol <= 0 or self.rtol_trend <= 0 or self.a_eq <= 0:
            raise AnalysisError("rtol, rtol_trend and a_eq must be > 0")

    def step(self, cfg: Config) -> float:
        return float(self.dt if self.dt is not None else cfg.simulation.dt)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def classify(halves: Sequence[float], max_steer: float, status: int,
             rule: SteadyStateRule) -> tuple[str, str, bool]:
    """(kind, trend, converged) of one run (the transient rule of the module docstring).

    ``halves`` are the Eq. 24 amplitudes of the half-windows measured so far, oldest first (two per
    measurement; an extended run has four, six, ...), ``max_steer`` the max |θ| of the last window.
    Steady when the last two halves agree within ``rule.rtol_trend``, or when the last three are not
    monotone (the envelope fluctuates instead of drifting) and agree within ``rule.rtol``."""
    if status != OK:
        return "diverged", "growing", False
    s = [float(x) for x in halves]
    a1, a2 = s[-2], s[-1]
    hi = max(a1, a2)
    if hi < rule.a_eq or (a2 < rule.a_eq and a2 <= a1):
        return "equilibrium", "steady" if hi < rule.a_eq else "decaying", True
    steady = abs(a1 - a2) <= rule.rtol_trend * hi
    if not steady and len(s) >= 3:
        d1, d2 = s[-2] - s[-3], s[-1] - s[-2]
        steady = d1 * d2 < 0 and max(s[-3:]) <= (1 + rule.rtol) * min(s[-3:])
    if not steady:
        return "transient", "growing" if a2 > a1 else "decaying", False
    a = 0.5 * (a1 + a2)
    mod = max_steer / a - 1.0 if a > 0 else 0.0
    return ("periodic" if mod < rule.modulation_tol else "modulated"), "steady", True


# ---------------------------------------------------------------------------------------------
# batched runs with the half-window convergence check
# ---------------------------------------------------------------------------------------------
@dataclass
class RunStats:
    """Per-run statistics of a batch (arrays of length N): Eq. 24 amplitude over the final window and
    over its two halves (``a1``, ``a2``), max |θ|, max |e_y|, frequency, peaks, integrator status,
    final state, simulated time."""

    amplitude: np.ndarray
    a1: np.ndarray
    a2: np.ndarray
    max_steer: np.ndarray
    max_stroke: np.ndarray
    frequency: np.ndarray
    n_peaks: np.ndarray
    status: np.ndarray
    final: np.ndarray
    t_sim: np.ndarray

    def take(self, idx: np.ndarray | slice) -> RunStats:
        """The statistics of the runs ``idx`` (an index array or a slice)."""
        return RunStats(*(getattr(self, f)[idx] for f in ("amplitude", "a1", "a2", "max_steer", "max_stroke",
                                                            "frequency", "n_peaks", "status", "final", "t_sim")))


def run_batch(X: np.ndarray, P: np.ndarray, t_run: float, rule: SteadyStateRule, dt: float,
              limit: float) -> RunStats:
    """Run ``t_run`` seconds; statistics over the two halves of the final window ``rule.window``."""
    return half_window_stats(X, P, t_run, rule.window, dt, limit)


def half_window_stats(X: np.ndarray, P: np.ndarray, t_run: float, window: float, dt: float,
                      limit: float) -> RunStats:
    """Run a batch of SWS systems ``t_run`` seconds (step ``dt``, divergence ``limit``) and measure
    the final ``window`` in two halves: Eq. 24 amplitudes ``a1``, ``a2`` and their peak-weighted
    mean ``amplitude``, max |θ|, max |e_y|, frequency, status. The one home of the
    two-half-window statistics (the model sweeps here, the NES targets of
    :mod:`shimmy_ros.analysis.targets` with their own times and thresholds)."""
    h = 0.5 * window
    r1 = batch_sws(X, P, dt, t_run - h, h, limit=limit)
    r2 = batch_sws(r1.final_state, P, dt, h, h, limit=limit)
    n1, n2 = r1.n_peaks.astype(float), r2.n_peaks.astype(float)
    amp = np.where(n1 + n2 > 0, (r1.amplitude * n1 + r2.amplitude * n2) / np.maximum(n1 + n2, 1), 0.0)
    status = np.where(r1.status != OK, r1.status, r2.status)
    return RunStats(amp, r1.amplitude, r2.amplitude, np.maximum(r1.max_steer_angle, r2.max_steer_angle),
                  np.maximum(r1.max_stroke, r2.max_stroke), 0.5 * (r1.frequency + r2.frequency),
                  (n1 + n2).astype(int), status.astype(int), r2.final_state, np.full(X.shape[0], t_run))


def settle(X: np.ndarray, P: np.ndarray, t_run: float, rule: SteadyStateRule, dt: float,
           limit: float) -> tuple[RunStats, list[tuple[str, str, bool]]]:
    """Run a batch of SWS systems (states ``X``, parameter vectors ``P``) for ``t_run`` s, then extend
    the unconverged runs (at most ``rule.max_extend`` times); returns the statistics and per run
    (kind, trend, converged) of :func:`classify`."""
    st = run_batch(X, P, t_run, rule, dt, limit)
    halves = [[float(st.a1[i]), float(st.a2[i])] for i in range(len(X))]
    cls = [classify(halves[i], st.max_steer[i], st.status[i], rule) for i in range(len(X))]
    for _ in range(rule.max_extend):
        redo = np.array([i for i, c in enumerate(cls) if c[0] == "transient"], dtype=int)
        if redo.size == 0:
            break
        s2 = run_batch(st.final[redo], P[redo], rule.t_extend, rule, dt, limit)
        for name in ("amplitude", "a1", "a2", "max_steer", "max_stroke", "frequency", "n_peaks", "status"):
            getattr(st, name)[redo] = getattr(s2, name)
        st.final[redo] = s2.final
        st.t_sim[redo] += rule.t_extend
        for j, i in enumerate(redo):
            halves[i] += [float(s2.a1[j]), float(s2.a2[j])]
            cls[i] = classify(halves[i], s2.max_steer[j], s2.status[j], rule)
    return st, cls
