"""Range of validity and lateral stability of the full vehicle model (ROS-free).

The full vehicle model (paper Eq. 26-29) keeps the longitudinal speed constant (``v_x ≡ u``),
uses small-angle contact kinematics (Eq. 5, 27: ``Ẏ_i/u`` for the slip) and the Magic Formula
(Eq. 7) for the tyre force. A demand beyond the friction the tyres can carry makes the body slide
(sideslip grows without bound, since nothing slows the car down) and the state leaves the range
in which those equations mean anything. This module says when that happens:

* :func:`magic_formula_peak` — slip angle of the Magic Formula's peak and the peak's fraction of
  ``μF_z`` (``sin(C atan(φ)) = 1`` at ``φ = tan(π/(2C))`` when ``C > 1``; otherwise the force
  rises monotonically to an asymptote and there is no peak).
* :func:`lateral_acceleration_limit` — the largest steady lateral acceleration the four tyres can
  give the body: ``peak factor · μ · ΣF_z,i / m_v`` (= ``μ g`` with the static loads and ``C > 1``).
* :class:`ValidityChecker` — classifies each state sample as ``VALID``, ``NEAR_LIMIT``,
  ``SLIDING`` (lateral stability lost) or ``INVALID`` (outside the model's range of validity)
  with the documented limits of :class:`ValidityLimits`, a dwell before ``SLIDING`` (so the
  momentary slip peaks of a shimmy oscillation do not count) and a dwell before any status is
  lowered (so the status does not flap). All times are simulation times.

The limits (defaults in :class:`ValidityLimits`, docs/nodes.md "Validity"):

=================  ================================================================  ==========
status             condition (any wheel i / the body)                                 dwell
=================  ================================================================  ==========
``INVALID``        ``|α_i| > slip_valid`` (0.35 rad) or ``|β| > sideslip_valid``      none
                   (0.35 rad): small-angle kinematics (Eq. 5, 27) no longer hold
``SLIDING``        ``|α_i| ≥ α_peak`` (past the Magic Formula peak: the tyre force    ``dwell``
                   falls with more slip) or ``|β| > sideslip_max`` (0.2 rad) or        (0.1 s)
                   ``|β| > sideslip_warn`` and ``|β|`` growing faster than
                   ``sideslip_rate_max`` (0.05 rad/s)
``NEAR_LIMIT``     ``|α_i| ≥ slip_warn_fraction · α_peak`` (0.8), or ``|β| >             none
                   sideslip_warn`` (0.1 rad), or ``u |ω_z| > a_max`` (the yaw rate
                   needs more lateral acceleration than the tyres can give)
``VALID``          none of the above
=================  ================================================================  ==========

with ``β = atan(v_y / u)`` the body sideslip angle. A status is lowered only after the lower
condition held for ``clear_dwell`` (0.5 s).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from shimmy_ros.core.params import Config


class Validity(enum.IntEnum):
    """Status of the state; the values are the ``BodyState.STATUS_*`` constants."""

    VALID = 0
    NEAR_LIMIT = 1
    SLIDING = 2
    INVALID = 3


#: diagnostic level of each status
LEVELS = {Validity.VALID: "OK", Validity.NEAR_LIMIT: "WARN", Validity.SLIDING: "ERROR",
          Validity.INVALID: "ERROR"}


@dataclass(frozen=True)
class TyrePeak:
    """Peak of the Magic Formula: slip angle [rad] (``inf``: no peak) and ``max Fmf / (μF_z)``."""

    slip_angle: float
    factor: float


def _phi(alpha: float, B: float, E: float) -> float:
    ba = B * alpha
    return ba - E * (ba - math.atan(ba))


def magic_formula_peak(B: float, C: float, E: float) -> TyrePeak:
    """Peak of ``Fmf(α)/(μF_z) = sin(C atan(Bα − E(Bα − atan Bα)))`` (Eq. 7 with the outer arctan).

    For ``E ≤ 1`` the inner ``φ(α)`` increases monotonically, so the force peaks where
    ``C atan φ = π/2`` (``C > 1``) — found by bisection — and has no peak for ``C ≤ 1`` or when ``φ``
    stays below ``tan(π/(2C))`` (``E = 1``: ``φ → π/2``); then the factor is the asymptote.
    With the defaults (B = 13, C = 1.2, E = −1): α_peak = 0.189 rad, factor 1.
    """
    phi_sup = math.inf if E < 1.0 else math.pi / 2.0
    if C <= 1.0 or math.tan(min(math.pi / (2.0 * C), math.pi / 2 - 1e-12)) >= phi_sup:
        return TyrePeak(math.inf, math.sin(C * math.atan(phi_sup)) if math.isfinite(phi_sup) else
                        math.sin(C * math.pi / 2.0))
    target = math.tan(math.pi / (2.0 * C))
    lo, hi = 0.0, 1.0
    while _phi(hi, B, E) < target:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _phi(mid, B, E) < target:
            lo = mid
        else:
            hi = mid
    return TyrePeak(0.5 * (lo + hi), 1.0)


def lateral_acceleration_limit(cfg: Config) -> float:
    """Largest steady lateral acceleration of the body the tyres can carry [m/s²]:
    ``factor · μ · ΣF_z,i / m_v`` (Eq. 7, 28; ``μ g`` for the static loads)."""
    t = cfg.tyre
    peak = magic_formula_peak(t.B, t.C, t.E)
    return peak.factor * t.mu * sum(cfg.wheel_loads()) / cfg.vehicle.m_v


def friction_coefficient(cfg: Config) -> float:
    """The effective peak friction coefficient ``a_max / g`` of :func:`lateral_acceleration_limit`."""
    return lateral_acceleration_limit(cfg) / cfg.vehicle.g


@dataclass(frozen=True)
class ValidityLimits:
    """The documented limits of the checker (module docstring). Angles in rad, times in s."""

    slip_warn_fraction: float = 0.8
    slip_valid: float = 0.35
    sideslip_warn: float = 0.1
    sideslip_max: float = 0.2
    sideslip_valid: float = 0.35
    sideslip_rate_max: float = 0.05  # rad/s
    rate_time_constant: float = 0.1  # s: smoothing of dβ/dt
    dwell: float = 0.1
    clear_dwell: float = 0.5


@dataclass
class ValidityReport:
    status: Validity
    reason: str  # why (the first condition that holds), "" when VALID
    since: float  # simulation time the status began [s]
    sideslip: float  # β [rad]
    sideslip_rate: float  # dβ/dt, smoothed [rad/s]
    slip_ratio: float  # max_i |α_i| / α_peak
    lateral_demand: float  # u |ω_z| [m/s²]

    @property
    def level(self) -> str:
        return LEVELS[self.status]


@dataclass
class ValidityChecker:
    """Classifies state samples (module docstring); call :meth:`check` once per sample, in time order."""

    peak: TyrePeak
    a_max: float  # m/s²
    limits: ValidityLimits = field(default_factory=ValidityLimits)
    status: Validity = field(default=Validity.VALID, init=False)
    since: float = field(default=0.0, init=False)
    changes: int = field(default=0, init=False)
    counts: dict[str, int] = field(default_factory=lambda: {v.name: 0 for v in Validity}, init=False)
    _t: float | None = field(default=None, init=False)
    _beta: float = field(default=0.0, init=False)
    _rate: float = field(default=0.0, init=False)
    _cand: Validity = field(default=Validity.VALID, init=False)
    _cand_since: float = field(default=0.0, init=False)
    _last: ValidityReport | None = field(default=None, init=False)

    @classmethod
    def from_config(cls, cfg: Config, limits: ValidityLimits | None = None) -> ValidityChecker:
        t = cfg.tyre
        return cls(magic_formula_peak(t.B, t.C, t.E), lateral_acceleration_limit(cfg),
                   limits or ValidityLimits())

    def configure(self, cfg: Config) -> None:
        """New model parameters (e.g. ``tyre.mu`` changed at run time): peak and friction limit."""
        t = cfg.tyre
        self.peak = magic_formula_peak(t.B, t.C, t.E)
        self.a_max = lateral_acceleration_limit(cfg)

    def reset(self, t: float) -> None:
        """Start afresh at ``t`` (after a reset of the state): VALID, no history."""
        self.status, self.since = Validity.VALID, t
        self._t, self._rate, self._cand, self._cand_since = None, 0.0, Validity.VALID, t

    def raw(self, u: float, v_y: float, yaw_rate: float, slip_angle: np.ndarray,
            rate: float) -> tuple[Validity, str, float, float]:
        """The status of one sample without dwell: (status, reason, β, slip ratio)."""
        lim = self.limits
        beta = math.atan2(v_y, max(abs(u), 1e-9))
        # 4 values: plain floats are faster than numpy
        a = [abs(v) for v in (slip_angle.tolist() if isinstance(slip_angle, np.ndarray) else map(float, slip_angle))]
        a_max = max(a)
        ratio = a_max / self.peak.slip_angle if math.isfinite(self.peak.slip_angle) else 0.0
        if (ratio < min(lim.slip_warn_fraction, 1.0) and a_max <= lim.slip_valid and abs(u * yaw_rate) <= self.a_max
                and abs(beta) <= min(lim.sideslip_warn, lim.sideslip_max, lim.sideslip_valid)):
            return Validity.VALID, "", beta, ratio  # the common case, without the rest (NaN fails every test)
        i = a.index(a_max)
        wheel = ("FL", "FR", "RL", "RR")[i] if len(a) == 4 else str(i)
        if not (math.isfinite(beta) and math.isfinite(sum(a))):
            return Validity.INVALID, "non-finite state", beta, ratio
        if a_max > lim.slip_valid:
            return (Validity.INVALID, f"slip angle {wheel} = {slip_angle[i]:.3g} rad beyond the model's range "
                    f"|alpha| <= {lim.slip_valid:g} rad", beta, ratio)
        if abs(beta) > lim.sideslip_valid:
            return (Validity.INVALID, f"sideslip {beta:.3g} rad beyond the model's range |beta| <= "
                    f"{lim.sideslip_valid:g} rad", beta, ratio)
        if ratio >= 1.0:
            return (Validity.SLIDING, f"slip angle {wheel} = {slip_angle[i]:.3g} rad past the Magic Formula peak "
                    f"{self.peak.slip_angle:.3g} rad", beta, ratio)
        if abs(beta) > lim.sideslip_max:
            return Validity.SLIDING, f"sideslip {beta:.3g} rad above {lim.sideslip_max:g} rad", beta, ratio
        if abs(beta) > lim.sideslip_warn and beta * rate > 0 and abs(rate) > lim.sideslip_rate_max:
            return (Validity.SLIDING, f"sideslip {beta:.3g} rad growing at {rate:.3g} rad/s", beta, ratio)
        if ratio >= lim.slip_warn_fraction:
            return (Validity.NEAR_LIMIT, f"slip angle {wheel} = {slip_angle[i]:.3g} rad at {100 * ratio:.0f} % of "
                    "the Magic Formula peak", beta, ratio)
        if abs(beta) > lim.sideslip_warn:
            return Validity.NEAR_LIMIT, f"sideslip {beta:.3g} rad above {lim.sideslip_warn:g} rad", beta, ratio
        if abs(u * yaw_rate) > self.a_max:
            return (Validity.NEAR_LIMIT, f"u*yaw_rate = {abs(u * yaw_rate):.3g} m/s^2 above the friction limit "
                    f"{self.a_max:.3g} m/s^2", beta, ratio)
        return Validity.VALID, "", beta, ratio

    def check(self, t: float, u: float, v_y: float, yaw_rate: float, slip_angle: np.ndarray) -> ValidityReport:
        """Classify the sample at simulation time ``t`` [s] (speed, lateral speed [m/s], yaw rate
        [rad/s], slip angle per wheel [rad])."""
        lim = self.limits
        beta_now = math.atan2(v_y, max(abs(u), 1e-9))
        if self._t is None or t <= self._t:
            rate = self._rate if self._t is not None else 0.0
        else:
            dt = t - self._t
            inst = (beta_now - self._beta) / dt
            w = min(dt / lim.rate_time_constant, 1.0)
            rate = self._rate + w * (inst - self._rate) if math.isfinite(inst) else self._rate
        self._t, self._beta, self._rate = t, beta_now, rate
        raw, reason, beta, ratio = self.raw(u, v_y, yaw_rate, slip_angle, rate)
        if raw != self._cand:
            self._cand, self._cand_since = raw, t
        held = t - self._cand_since
        new = self.status
        if raw > self.status:
            if raw != Validity.SLIDING or held >= lim.dwell - 1e-12:
                new = raw
            elif self.status < Validity.NEAR_LIMIT:
                new = Validity.NEAR_LIMIT  # sliding not yet confirmed: at least near the limit
                reason = reason + " (not yet for the dwell time)"
        elif raw < self.status and held >= lim.clear_dwell - 1e-12:
            new = raw
        if new != self.status:
            self.status, self.since = new, t
            self.changes += 1
            self.counts[new.name] += 1
        if new != raw and new > raw and self._last is not None and self._last.reason:
            reason = self._last.reason  # keep saying why until the status clears
        self._last = ValidityReport(new, reason if new != Validity.VALID else "", self.since, beta, rate, ratio,
                                    abs(u * yaw_rate))
        return self._last


POLICIES = ("continue", "hold", "reset_after")


@dataclass
class ValidityMonitor:
    """The checker plus the policy of the simulation when lateral stability is lost (``SLIDING``)
    or the state is ``INVALID``:

    * ``continue`` — report only (the status on the body state, WARN/ERROR on /diagnostics);
    * ``hold`` — freeze the state (simulation time goes on, the frozen state is published) until
      the state is reset (``~/reset``); latched, so a frozen state that looks better does not resume;
    * ``reset_after`` — back to the initial state after ``reset_delay`` seconds (simulation time) in
      ``SLIDING``/``INVALID`` (0: at once).
    """

    checker: ValidityChecker
    policy: str = "continue"
    reset_delay: float = 2.0  # s
    held: bool = field(default=False, init=False)
    resets: int = field(default=0, init=False)
    holds: int = field(default=0, init=False)
    _bad_since: float | None = field(default=None, init=False)

    def observe(self, t: float, u: float, v_y: float, yaw_rate: float, slip_angle: np.ndarray) -> tuple[
            ValidityReport, str]:
        """Check the sample; returns the report and the action the simulation must take now:
        ``""`` (none), ``"hold"`` (start holding) or ``"reset"`` (reset the state, then call
        :meth:`after_reset`)."""
        rep = self.checker.check(t, u, v_y, yaw_rate, slip_angle)
        bad = rep.status >= Validity.SLIDING
        if not bad:
            self._bad_since = None
            return rep, ""
        if self._bad_since is None:
            self._bad_since = t
        if self.policy == "hold" and not self.held:
            self.held = True
            self.holds += 1
            return rep, "hold"
        if self.policy == "reset_after" and t - self._bad_since >= self.reset_delay - 1e-12:
            self.resets += 1
            return rep, "reset"
        return rep, ""

    def after_reset(self, t: float) -> None:
        """The state was reset at ``t`` (by the policy or ``~/reset``): release a hold, start afresh."""
        self.held = False
        self._bad_since = None
        self.checker.reset(t)
