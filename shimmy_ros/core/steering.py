"""Steer-by-wire logic without ROS: the steering law of the ``steer_by_wire`` node and the command
gate of the ``chassis_sim`` node (command validation and the stale-command policy).

Steering law (:class:`SteeringController`), evaluated at a fixed rate ``rate`` [Hz]:

1. Yaw-rate demand ``r_d``: from ``/cmd_vel`` (``angular.z``) in mode ``yaw_rate``; in mode
   ``lane_keeping`` from the lateral offset ``Y`` and heading ``ψ`` of the body, holding ``Y = 0``:
   ``ψ_d = −atan(Y / (T_la·u))``, ``r_d = k_ψ (ψ_d − ψ)`` (look-ahead time ``T_la``, heading gain
   ``k_ψ``; linearised this is ``Ÿ + k_ψ Ẏ + (k_ψ/T_la) Y = 0``). Clamped to ``±max_yaw_rate``
   and then to the **friction limit** ``|r_d| ≤ friction_fraction · μ g / u``: in a steady turn the
   lateral acceleration is ``u·r``, and the tyres can give at most ``μ g`` (the Magic Formula's
   peak ``μF_z`` on every wheel, :func:`shimmy_ros.core.validity.lateral_acceleration_limit`); a
   larger demand makes the body slide. ``μ`` is ``friction_mu`` (default: the model's ``tyre.mu``
   times the Magic Formula peak factor, 1 for the default tyre), ``friction_fraction`` 0.8 keeps a
   margin for the transient and the feedback.
2. Feedforward (kinematic bicycle with optional understeer gradient ``K_us``, rear angle
   ``δ_r = c·δ_f`` with ``c = rear_ratio``; ``c < 0`` counter-steers):
   ``δ_f,ff = g_ff (L/(u(1−c)) + K_us u/(1−c)) r_d``, ``L = l_f + l_r``. With the default
   parameters (equal μBC on all wheels, static loads) the vehicle is neutral-steer, ``K_us = 0``.
3. Yaw-rate feedback ``δ_f,fb = k_r (r_d − ω_z)``, split to the rear like the feedforward.
4. Per-wheel distribution (Ackermann on each axle, half track ``d_T``) and, per wheel, the
   feedback scaled by the shimmy alarm of that wheel: ``δ_i = δ_i,ff + s(alarm_i) δ_i,fb`` with
   ``s = 1`` (OK), ``warn_feedback_scale`` (WARN), ``shimmy_feedback_scale`` (SHIMMY).
5. Shimmy-aware shaping: each wheel's reference passes a 2nd-order Butterworth low-pass with the
   cut-off ``f_c = clamp(cutoff_ratio · f_shimmy, cutoff_min, cutoff_max)``, where ``f_shimmy`` is
   the estimator's dominant frequency of the wheel with the largest amplitude (if that amplitude
   is at least ``min_amplitude``), else ``nominal_shimmy_frequency``. With the defaults
   (ratio 0.25, f ≈ 6.2 Hz) the reference is attenuated ≈ 24 dB at the shimmy frequency, so the
   controller neither excites the shimmy band nor feeds the shimmy back through the yaw-rate loop.
6. Clamp to ``±max_steer``.

Command gate (:class:`CommandGate`) of the chassis: a command is refused (and counted by its
:class:`Refusal` kind) if it has not one value per wheel, any value is not finite or ``|δ| >
steer_limit``; a refused command changes nothing. A command is *stale* when no valid command was
received for more than ``timeout`` seconds of simulation time (the age is measured from the
reception, in simulation time, because the sender may not run on simulation time). While stale the
reference ramps to straight ahead (0) at ``ramp_rate`` rad/s per wheel and then holds 0, until the
next valid command, which takes effect at once. Before the first command the reference is 0.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from shimmy_ros.core.params import default_config
from shimmy_ros.core.validity import friction_coefficient

ALARM_OK, ALARM_WARN, ALARM_SHIMMY = 0, 1, 2
MODES = ("yaw_rate", "lane_keeping")
_FRICTION_MU = friction_coefficient(default_config())


# --------------------------------------------------------------------------------------------
# Steering law
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SteeringLawParams:
    """Parameters of :class:`SteeringController` (SI units)."""

    l_f: float = 1.3  # m
    l_r: float = 1.5  # m
    d_T: float = 0.74  # m
    mode: str = "yaw_rate"
    yaw_rate_gain: float = 0.05  # rad per rad/s
    feedforward_gain: float = 1.0
    understeer_gradient: float = 0.0  # rad/(m/s^2)
    rear_ratio: float = 0.0  # delta_rear / delta_front
    ackermann: bool = True
    max_steer: float = 0.2  # rad
    max_yaw_rate: float = 0.5  # rad/s
    friction_mu: float = _FRICTION_MU  # peak tyre-road friction coefficient of the friction limit
    friction_fraction: float = 0.8  # u |r_d| <= friction_fraction * friction_mu * gravity
    gravity: float = 9.81  # m/s^2
    min_speed: float = 1.0  # m/s: below it the law uses this speed (no division by ~0)
    lane_lookahead_time: float = 1.0  # s
    lane_heading_gain: float = 2.0  # 1/s
    filter_enabled: bool = True
    cutoff_ratio: float = 0.25
    cutoff_min: float = 0.2  # Hz
    cutoff_max: float = 3.0  # Hz
    nominal_shimmy_frequency: float = 6.0  # Hz
    min_amplitude: float = 5e-4  # rad
    warn_feedback_scale: float = 0.5
    shimmy_feedback_scale: float = 0.0

    @property
    def wheelbase(self) -> float:
        return self.l_f + self.l_r

    def friction_yaw_rate(self, u: float) -> float:
        """Largest yaw-rate demand the tyres carry at speed ``u``: ``fraction · μ g / max(|u|, min_speed)``."""
        return self.friction_fraction * self.friction_mu * self.gravity / max(abs(u), self.min_speed)


def lane_keeping_yaw_rate(y: float, heading: float, u: float, p: SteeringLawParams) -> float:
    """Yaw-rate demand holding the lateral position Y = 0 (look-ahead heading law)."""
    u = max(abs(u), p.min_speed)
    psi_d = -math.atan(y / (p.lane_lookahead_time * u))
    err = math.remainder(psi_d - heading, 2.0 * math.pi)  # the heading may be wrapped or not
    return p.lane_heading_gain * err


def axle_angles(r_demand: float, yaw_rate: float, u: float, p: SteeringLawParams) -> tuple[float, float, float,
                                                                                            float]:
    """Bicycle angles: (front feedforward, front feedback, rear feedforward, rear feedback) [rad]."""
    u = max(abs(u), p.min_speed)
    c = p.rear_ratio
    ff = p.feedforward_gain * (p.wheelbase / u + p.understeer_gradient * u) * r_demand / (1.0 - c)
    fb = p.yaw_rate_gain * (r_demand - yaw_rate)
    return ff, fb, c * ff, c * fb


def ackermann_split(delta: float, p: SteeringLawParams) -> tuple[float, float]:
    """(left, right) wheel angles of an axle whose bicycle angle is ``delta`` [rad]."""
    if not p.ackermann or delta == 0.0:
        return delta, delta
    t = math.tan(delta)
    k = p.d_T * t / p.wheelbase
    return math.atan(t / (1.0 - k)), math.atan(t / (1.0 + k))


def wheel_angles(front: float, rear: float, p: SteeringLawParams) -> np.ndarray:
    """Per-wheel angles (FL, FR, RL, RR) from the two bicycle angles."""
    fl, fr = ackermann_split(front, p)
    rl, rr = ackermann_split(rear, p)
    return np.array([fl, fr, rl, rr])


def feedback_scale(alarm: Sequence[int], p: SteeringLawParams) -> np.ndarray:
    """Per-wheel factor on the feedback part from the shimmy alarm levels."""
    table = {ALARM_OK: 1.0, ALARM_WARN: p.warn_feedback_scale, ALARM_SHIMMY: p.shimmy_feedback_scale}
    return np.array([table.get(int(a), p.shimmy_feedback_scale) for a in alarm], dtype=float)


def shimmy_frequency(amplitude: Sequence[float], frequency: Sequence[float], p: SteeringLawParams,
                     nyquist: float = math.inf) -> float:
    """Frequency the filter protects: the estimate of the wheel with the largest amplitude, if it is
    credible (amplitude ≥ min_amplitude, 0.5 Hz < f < nyquist), else the nominal one [Hz]."""
    a = np.asarray(amplitude, dtype=float)
    f = np.asarray(frequency, dtype=float)
    if a.size == 0 or not np.all(np.isfinite(a)):
        return p.nominal_shimmy_frequency
    i = int(np.argmax(a))
    if a[i] >= p.min_amplitude and 0.5 < f[i] < nyquist and math.isfinite(f[i]):
        return float(f[i])
    return p.nominal_shimmy_frequency


class LowPass2:
    """2nd-order Butterworth low-pass (bilinear transform, pre-warped), one channel per column."""

    def __init__(self, n: int, cutoff: float, fs: float) -> None:
        self.n = n
        self.fs = fs
        self.cutoff = 0.0
        self.b = (1.0, 0.0, 0.0)
        self.a = (0.0, 0.0)
        self.z1 = np.zeros(n)
        self.z2 = np.zeros(n)
        self.started = False
        self.set_cutoff(cutoff)

    def set_cutoff(self, cutoff: float) -> None:
        fc = min(max(cutoff, 1e-6), 0.45 * self.fs)
        if fc == self.cutoff:
            return
        k = math.tan(math.pi * fc / self.fs)
        norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
        b0 = k * k * norm
        self.b = (b0, 2.0 * b0, b0)
        self.a = (2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm)
        self.cutoff = fc

    def reset(self, value: np.ndarray | None = None) -> None:
        """Put the filter at rest at ``value`` (steady state, output = input)."""
        v = np.zeros(self.n) if value is None else np.asarray(value, dtype=float)
        b0, _, b2 = self.b
        self.z1 = v * (1.0 - b0)
        self.z2 = v * (b2 - self.a[1])
        self.started = True

    def step(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if not self.started:
            self.reset(x)
        b0, b1, b2 = self.b
        a1, a2 = self.a
        y = b0 * x + self.z1
        self.z1 = b1 * x - a1 * y + self.z2
        self.z2 = b2 * x - a2 * y
        return y


@dataclass
class SteeringOutput:
    reference: np.ndarray  # per wheel, after shaping and clamping [rad]
    raw: np.ndarray  # per wheel, before the low-pass [rad]
    yaw_rate_demand: float  # rad/s
    cutoff: float  # Hz (0 when the filter is off)
    shimmy_frequency: float  # Hz
    clamped: bool = False  # the demand was above max_yaw_rate
    friction_limited: bool = False  # the demand was above the friction limit (after the clamp)
    yaw_rate_limit: float = math.inf  # friction limit at this speed [rad/s]


@dataclass
class SteeringController:
    """The steer-by-wire law (see the module docstring), called once per control period."""

    params: SteeringLawParams = field(default_factory=SteeringLawParams)
    rate: float = 50.0  # Hz
    _filter: LowPass2 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._filter = LowPass2(4, self._cutoff(self.params.nominal_shimmy_frequency), self.rate)

    def _cutoff(self, f_shimmy: float) -> float:
        p = self.params
        return min(max(p.cutoff_ratio * f_shimmy, p.cutoff_min), p.cutoff_max)

    def set_params(self, params: SteeringLawParams) -> None:
        """New parameters; the filter state is kept (no jump of the reference)."""
        self.params = params

    def reset(self) -> None:
        self._filter.started = False

    def update(self, *, u: float, yaw_rate: float, y: float = 0.0, heading: float = 0.0,
               yaw_rate_command: float = 0.0, alarm: Sequence[int] = (0, 0, 0, 0),
               amplitude: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
               frequency: Sequence[float] = (0.0, 0.0, 0.0, 0.0)) -> SteeringOutput:
        p = self.params
        if p.mode == "lane_keeping":
            r_d = lane_keeping_yaw_rate(y, heading, u, p)
        else:
            r_d = yaw_rate_command
        clamped = abs(r_d) > p.max_yaw_rate
        r_d = min(max(r_d, -p.max_yaw_rate), p.max_yaw_rate)
        r_lim = p.friction_yaw_rate(u)
        friction_limited = abs(r_d) > r_lim
        r_d = min(max(r_d, -r_lim), r_lim)
        ff_f, fb_f, ff_r, fb_r = axle_angles(r_d, yaw_rate, u, p)
        ff = wheel_angles(ff_f, ff_r, p)
        total = wheel_angles(ff_f + fb_f, ff_r + fb_r, p)
        raw = ff + feedback_scale(alarm, p) * (total - ff)
        f_s = shimmy_frequency(amplitude, frequency, p, nyquist=0.5 * self.rate)
        if p.filter_enabled:
            self._filter.set_cutoff(self._cutoff(f_s))
            shaped = self._filter.step(raw)
            cutoff = self._filter.cutoff
        else:
            shaped = raw
            cutoff = 0.0
        ref = np.clip(shaped, -p.max_steer, p.max_steer)
        ref[np.abs(ref) < 1e-12] = 0.0  # no denormal tails of the filter on the wire
        return SteeringOutput(ref, raw, r_d, cutoff, f_s, clamped, friction_limited, r_lim)


# --------------------------------------------------------------------------------------------
# Command gate of the chassis
# --------------------------------------------------------------------------------------------
class Refusal(enum.Enum):
    """Why :meth:`CommandGate.offer` refused a command."""

    WRONG_LENGTH = "wrong_length"  # not one value per wheel
    NONFINITE = "nonfinite"  # NaN or ±inf
    OUT_OF_RANGE = "out_of_range"  # |δ| > steer_limit


@dataclass(frozen=True)
class GateRefusal:
    """A refused command: the kind and one line naming wheel, value and allowed range."""

    kind: Refusal
    text: str

    def __str__(self) -> str:
        return self.text


@dataclass
class CommandGate:
    """Validation and stale-command policy of the steering references (module docstring)."""

    steer_limit: float = 0.35  # rad
    timeout: float = 0.5  # s (simulation time)
    ramp_rate: float = 0.2  # rad/s
    n: int = 4
    received: int = 0
    accepted: int = 0
    refused_nonfinite: int = 0
    refused_range: int = 0
    refused_length: int = 0
    stale_events: int = 0
    last_refusal: str = ""
    current: np.ndarray = field(init=False)
    _t_last_valid: float | None = field(default=None, init=False)
    _t_update: float | None = field(default=None, init=False)
    _stale: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.current = np.zeros(self.n)

    @property
    def refused(self) -> int:
        return self.refused_nonfinite + self.refused_range + self.refused_length

    @property
    def stale(self) -> bool:
        return self._stale

    @property
    def has_command(self) -> bool:
        return self._t_last_valid is not None

    def check(self, ref: Sequence[float]) -> GateRefusal | None:
        """None if acceptable, else the refusal (its text names wheel, value and limit)."""
        values = [float(v) for v in ref]
        if len(values) != self.n:
            return GateRefusal(Refusal.WRONG_LENGTH,
                               f"steer_reference has {len(values)} values, expected {self.n}")
        names = ("FL", "FR", "RL", "RR")
        for i, v in enumerate(values):
            if not math.isfinite(v):
                return GateRefusal(Refusal.NONFINITE,
                                   f"steer_reference[{names[i] if i < 4 else i}] = {v!r} is not finite")
        for i, v in enumerate(values):
            if abs(v) > self.steer_limit:
                return GateRefusal(Refusal.OUT_OF_RANGE,
                                   f"steer_reference[{names[i] if i < 4 else i}] = {v!r} rad is out of range: "
                                   f"allowed [-{self.steer_limit:g}, {self.steer_limit:g}] rad (steer_limit)")
        return None

    def offer(self, t: float, ref: Sequence[float]) -> GateRefusal | None:
        """A received command at simulation time ``t``; returns None (accepted) or the refusal."""
        self.received += 1
        refusal = self.check(ref)
        if refusal is not None:
            if refusal.kind is Refusal.NONFINITE:
                self.refused_nonfinite += 1
            elif refusal.kind is Refusal.OUT_OF_RANGE:
                self.refused_range += 1
            else:
                self.refused_length += 1
            self.last_refusal = refusal.text
            return refusal
        self.accepted += 1
        self.current = np.array(ref, dtype=float)
        self._t_last_valid = t
        self._t_update = t
        self._stale = False
        return None

    def update(self, t: float) -> np.ndarray:
        """The reference in force at simulation time ``t`` (applies the stale policy)."""
        if self._t_last_valid is None:
            self._t_update = t
            return self.current
        t_prev = t if self._t_update is None else self._t_update
        self._t_update = t
        if t - self._t_last_valid > self.timeout:
            if not self._stale:
                self._stale = True
                self.stale_events += 1
                t_prev = max(t_prev, self._t_last_valid + self.timeout)
            step = self.ramp_rate * max(t - t_prev, 0.0)
            self.current = np.sign(self.current) * np.maximum(np.abs(self.current) - step, 0.0)
        return self.current

    def age(self, t: float) -> float:
        """Seconds (simulation time) since the last valid command; inf before the first."""
        return math.inf if self._t_last_valid is None else t - self._t_last_valid
