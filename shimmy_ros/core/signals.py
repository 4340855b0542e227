"""Signal analysis shared by the online estimator node and the offline analysis.

* :func:`peak_indices` — the peak rule of Eq. 24: ``|θ_m| > max(|θ_{m−1}|, |θ_{m+1}|)``.
* :func:`amplitude` — mean of ``|A(t_k)|`` over the peaks (the averages in Eq. 23).
* :func:`energy_ratio` — ε of Eq. 23 (NES run over the run without NES).
* :func:`dominant_frequency` — FFT peak (Hann window, parabolic interpolation) [Hz].
* :func:`envelope_trend` — slope of ln(peak amplitude) over time → growing/steady/decaying.
* :func:`oscillation_frequency` — the dominant frequency only if the window holds an oscillation
  (module section below), else 0.
* :class:`ShimmyEstimator` — the online, sliding-window form of the same computations, per wheel,
  with alarm levels, hysteresis and a dwell before an alarm is lowered. Offline,
  :func:`estimate_window` gives the same numbers on the same samples (a test checks the two agree).

**What counts as an oscillation** (:func:`estimate_window`). The window holds an oscillation when
the signal minus its least-squares line crosses zero at least ``2·min_cycles`` times (2 cycles by
default), is more than round-off (1e-9 of the signal), and its dominant frequency — an interior
maximum of the spectrum of the detrended signal — lies in the plausible band
``[max(frequency_min, min_cycles/T), min(frequency_max, 0.4·f_sample)]`` (defaults 1 … 30 Hz,
window ``T``). Otherwise the estimate says "no oscillation":
frequency 0, amplitude 0, trend steady. A wheel that slides (steer angle drifting) or is at rest at a
steer angle is therefore not reported as shimmy, and the frequency is never negative or outside the
band.
"""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import dataclass, field

import numpy as np

TREND_DECAYING, TREND_STEADY, TREND_GROWING = -1, 0, 1
ALARM_OK, ALARM_WARN, ALARM_SHIMMY = 0, 1, 2


def peak_indices(x: np.ndarray) -> np.ndarray:
    """Indices m with |x_m| > max(|x_{m-1}|, |x_{m+1}|) (Eq. 24)."""
    a = np.abs(np.asarray(x, dtype=float))
    if a.size < 3:
        return np.zeros(0, dtype=int)
    m = (a[1:-1] > a[:-2]) & (a[1:-1] > a[2:])
    return np.nonzero(m)[0] + 1


def amplitude(x: np.ndarray) -> float:
    """Mean |peak| of ``x`` (Eq. 23/24); 0 when the signal has no peak."""
    idx = peak_indices(x)
    return float(np.mean(np.abs(np.asarray(x)[idx]))) if idx.size else 0.0


def energy_ratio(theta_nes: np.ndarray, theta_ref: np.ndarray) -> float:
    """ε = mean|A_nes| / mean|A_sws| (Eq. 23) over two steady-state signals."""
    a_ref = amplitude(theta_ref)
    if a_ref == 0.0:
        return float("nan")
    return amplitude(theta_nes) / a_ref


def dominant_frequency(x: np.ndarray, dt: float, f_min: float = 0.5) -> float:
    """Frequency of the largest spectral peak above ``f_min`` [Hz] (Hann window, parabolic
    interpolation of the log magnitude); 0 for a flat signal."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 8 or not np.any(x != x[0]):
        return 0.0
    X = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(n)))
    f = np.fft.rfftfreq(n, dt)
    valid = f >= f_min
    if not np.any(valid):
        return 0.0
    k0 = int(np.argmax(np.where(valid, X, -1.0)))
    if (0 < k0 < len(X) - 1 and X[k0 - 1] > 0 and X[k0 + 1] > 0 and X[k0] > 0
            and X[k0] >= X[k0 - 1] and X[k0] >= X[k0 + 1]):
        # interpolate only at a true local maximum (a band-edge bin next to a larger invalid bin
        # would extrapolate far outside the spectrum: negative frequencies)
        a, b, c = np.log(X[k0 - 1]), np.log(X[k0]), np.log(X[k0 + 1])
        den = a - 2 * b + c
        shift = 0.5 * (a - c) / den if den < 0 else 0.0
        return float((k0 + min(max(shift, -0.5), 0.5)) * (f[1] - f[0]))
    return float(f[k0])


def detrend(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` minus its least-squares line over ``t``."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.size < 2 or t[-1] == t[0]:
        return x - (x.mean() if x.size else 0.0)
    tc = t - t.mean()
    slope = float(np.dot(tc, x - x.mean()) / np.dot(tc, tc))
    return x - x.mean() - slope * tc


def zero_crossings(x: np.ndarray) -> int:
    """Number of sign changes of ``x`` (exact zeros skipped)."""
    s = np.sign(np.asarray(x, dtype=float))
    s = s[s != 0]
    return int(np.count_nonzero(s[1:] != s[:-1])) if s.size > 1 else 0


FREQUENCY_MIN = 1.0  # Hz: default lower end of the plausible band
FREQUENCY_MAX = 30.0  # Hz: default upper end
MIN_CYCLES = 2.0  # periods an oscillation must show in the window


def oscillation_frequency(t: np.ndarray, x: np.ndarray, frequency_min: float = FREQUENCY_MIN,
                          frequency_max: float = FREQUENCY_MAX, min_cycles: float = MIN_CYCLES) -> float:
    """Dominant frequency of the window [Hz] if it holds an oscillation (module docstring), else 0."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size < 8 or not t[-1] > t[0]:
        return 0.0
    span = float(t[-1] - t[0])
    dt = span / (t.size - 1)
    r = detrend(t, x)
    # the residual of a straight line is round-off: no oscillation below ~1e-9 of the signal
    if float(np.max(np.abs(r))) <= 1e-9 * float(np.max(np.abs(x))) + 1e-15:
        return 0.0
    if zero_crossings(r) < 2.0 * min_cycles:
        return 0.0
    lo = max(frequency_min, min_cycles / span)
    hi = min(frequency_max, 0.4 / dt)
    f = dominant_frequency(r, dt, f_min=0.5 * lo)
    return f if lo <= f <= hi else 0.0


def envelope_trend(t_peaks: np.ndarray, a_peaks: np.ndarray, rate_threshold: float = 0.05) -> tuple[int, float]:
    """Fit ln|A| = c + r t over the peaks; returns (trend, r [1/s]). |r| < threshold: steady."""
    a = np.abs(np.asarray(a_peaks, dtype=float))
    t = np.asarray(t_peaks, dtype=float)
    ok = a > 0
    if np.count_nonzero(ok) < 3:
        return TREND_STEADY, 0.0
    r = float(np.polyfit(t[ok], np.log(a[ok]), 1)[0])
    if r > rate_threshold:
        return TREND_GROWING, r
    if r < -rate_threshold:
        return TREND_DECAYING, r
    return TREND_STEADY, r


@dataclass(frozen=True)
class WindowEstimate:
    amplitude: float  # rad
    frequency: float  # Hz
    trend: int
    growth_rate: float  # 1/s
    n_peaks: int
    oscillating: bool = True  # False: "no oscillation" (frequency, amplitude 0)


def estimate_window(t: np.ndarray, x: np.ndarray, trend_threshold: float = 0.05,
                    frequency_min: float = FREQUENCY_MIN, frequency_max: float = FREQUENCY_MAX,
                    min_cycles: float = MIN_CYCLES) -> WindowEstimate:
    """Amplitude (Eq. 24 peaks), dominant frequency and trend of one window of samples (offline
    form); all 0 / steady with ``oscillating`` False when the window holds no oscillation in the
    plausible band (module docstring)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size < 3:
        return WindowEstimate(0.0, 0.0, TREND_STEADY, 0.0, 0, False)
    freq = oscillation_frequency(t, x, frequency_min, frequency_max, min_cycles)
    if freq <= 0.0:
        return WindowEstimate(0.0, 0.0, TREND_STEADY, 0.0, 0, False)
    idx = peak_indices(x)
    amp = float(np.mean(np.abs(x[idx]))) if idx.size else 0.0
    tr, r = envelope_trend(t[idx], x[idx], trend_threshold)
    return WindowEstimate(amp, freq, tr, r, int(idx.size))


@dataclass
class AlarmHysteresis:
    """Two thresholds each with a separate release level: raise at ``on``, clear below ``off``;
    a level is lowered only after the lower level held for ``dwell`` seconds (of the time passed to
    :meth:`update`, i.e. simulation time), so an amplitude that jumps about does not flap the alarm."""

    warn_on: float
    warn_off: float
    shimmy_on: float
    shimmy_off: float
    level: int = ALARM_OK
    dwell: float = 0.0
    _lower_since: float | None = None

    def update(self, amp: float, t: float | None = None) -> int:
        """New level for amplitude ``amp`` at time ``t`` [s] (``None``: no dwell)."""
        old = self.level
        new = self._target(amp)
        if new >= old or t is None or self.dwell <= 0.0:
            self._lower_since = None
            self.level = new
            return new
        if self._lower_since is None:
            self._lower_since = t
        if t - self._lower_since >= self.dwell - 1e-12:
            self._lower_since = None
            self.level = new
        return self.level

    def _target(self, amp: float) -> int:
        """The level hysteresis alone gives (without the dwell)."""
        level = self.level
        if level == ALARM_SHIMMY:
            if amp < self.shimmy_off:
                level = ALARM_WARN if amp >= self.warn_off else ALARM_OK
        elif level == ALARM_WARN:
            if amp >= self.shimmy_on:
                level = ALARM_SHIMMY
            elif amp < self.warn_off:
                level = ALARM_OK
        else:
            if amp >= self.shimmy_on:
                level = ALARM_SHIMMY
            elif amp >= self.warn_on:
                level = ALARM_WARN
        return level


@dataclass
class ShimmyEstimator:
    """Online per-wheel estimator over a sliding window of ``window`` seconds of steer angle."""

    window: float = 2.0
    n_wheels: int = 4
    warn_amplitude: float = 0.005  # rad
    shimmy_amplitude: float = 0.02  # rad
    hysteresis: float = 0.8  # release at this fraction of the raise threshold
    trend_threshold: float = 0.05  # 1/s
    frequency_min: float = FREQUENCY_MIN  # Hz: plausible band of an oscillation
    frequency_max: float = FREQUENCY_MAX  # Hz
    alarm_dwell: float = 1.0  # s (data time): an alarm is lowered only after this long below its release
    _t: deque[float] = field(default_factory=deque, init=False, repr=False)
    _x: deque[tuple[float, ...]] = field(default_factory=deque, init=False, repr=False)
    _alarms: list[AlarmHysteresis] = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._t = deque()
        self._x = deque()
        h = self.hysteresis
        self._alarms = [AlarmHysteresis(self.warn_amplitude, h * self.warn_amplitude, self.shimmy_amplitude,
                                        h * self.shimmy_amplitude, dwell=self.alarm_dwell)
                        for _ in range(self.n_wheels)]

    def add(self, t: float, steer_angle: np.ndarray) -> None:
        """Append one sample (time [s], steer angle per wheel [rad]); old samples leave the window."""
        if self._t and t < self._t[-1]:  # time jumped back (reset of the simulation): start anew
            self.reset()
        self._t.append(float(t))
        self._x.append(tuple(steer_angle))  # a copy; stacked only when an estimate is made
        while self._t and self._t[0] < t - self.window:
            self._t.popleft()
            self._x.popleft()

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        if not self._t:
            return np.zeros(0), np.zeros((0, self.n_wheels))
        n = len(self._t)
        x = np.fromiter(itertools.chain.from_iterable(self._x), float, n * self.n_wheels)
        return np.fromiter(self._t, float, n), x.reshape(n, self.n_wheels)

    def estimate(self) -> list[tuple[WindowEstimate, int]]:
        """Per wheel: the window estimate and the alarm level after hysteresis."""
        t, x = self.samples()
        out = []
        t_now = float(t[-1]) if t.size else None
        for i in range(self.n_wheels):
            est = estimate_window(t, x[:, i] if x.size else np.zeros(0), self.trend_threshold,
                                  self.frequency_min, self.frequency_max)
            out.append((est, self._alarms[i].update(est.amplitude, t_now)))
        return out
