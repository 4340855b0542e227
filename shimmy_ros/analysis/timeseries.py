"""Time histories of the model and what is drawn from them: θ and the NES stroke e_y (Fig. 7b),
phase planes and spectra (Fig. 4c, 14d-e), Poincaré points, energies (Fig. 8), vehicle paths
(Fig. 15f).

* :func:`sws_history` / :func:`vehicle_history` — one fixed-step RK4 run (the core integrators).
* :func:`spectrum` — one-sided amplitude spectrum (Hann window).
* :func:`poincare_section` — states where θ' crosses 0 downwards (θ at a maximum), interpolated
  linearly between samples; :func:`stroboscopic` — states sampled once per period ``T``
  (``T = 1/f`` of :func:`shimmy_ros.core.signals.dominant_frequency` by default). A periodic
  response gives one point, a quasi-periodic (modulated) one a closed curve or a cloud.
* :func:`sws_energy` — mechanical energy of the wheel and of the NES and the cumulative dissipation
  (:func:`shimmy_ros.core.energy.energy_terms`; ``d/dt(E_wheel + E_nes) = P_tyre − P_wheel_damper −
  P_nes_damper``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from shimmy_ros.analysis.bifurcation import vehicle_signals
from shimmy_ros.core.energy import energy_terms
from shimmy_ros.core.integrate import integrate_fvm, integrate_sws
from shimmy_ros.core.model import fvm_initial, fvm_params, sws_initial, sws_params
from shimmy_ros.core.params import Config
from shimmy_ros.core.signals import dominant_frequency


@dataclass
class SwsHistory:
    """One single-wheel run: ``states`` (n, 5) = [θ, θ', α, y, y'] at times ``t``."""

    t: np.ndarray
    states: np.ndarray
    speed: float
    nes: bool
    theta0: float
    status: int
    label: str = ""
    cfg: Config | None = field(default=None, repr=False)

    @property
    def theta(self) -> np.ndarray:
        return self.states[:, 0]

    @property
    def rate(self) -> np.ndarray:
        return self.states[:, 1]

    @property
    def stroke(self) -> np.ndarray:
        """NES stroke e_y = y − lθ (Eq. 17) [m]; 0 for a locked NES."""
        l = self.cfg.nes.l if self.cfg is not None else 0.3
        return self.states[:, 3] - l * self.states[:, 0]

    def after(self, t0: float) -> slice:
        i = int(np.searchsorted(self.t, t0))
        return slice(i, None)


def sws_history(cfg: Config, speed: float, theta0: float, nes: bool, t_end: float = 40.0,
                record_dt: float = 1e-3, stroke0: float = 0.0, label: str = "") -> SwsHistory:
    """Single wheel (Eq. 1, 6, 17-18) from θ(0) = θ0, θ'(0) = 0, e_y(0) = stroke0 (RK4, cfg dt)."""
    x0 = sws_initial(theta0, 0.0, stroke0 if nes else 0.0, cfg.nes.l)
    t, h, st = integrate_sws(x0, sws_params(cfg, speed, nes), cfg.simulation.dt, t_end, record_dt,
                             cfg.simulation.divergence_limit)
    return SwsHistory(t, h, float(speed), nes, float(theta0), int(st),
                      label or f"{'with' if nes else 'without'} NES, u = {speed:g} m/s, θ0 = {theta0:g} rad", cfg)


@dataclass
class VehicleHistory:
    """One full-vehicle run: states (n, 25) and named signals (θ per wheel, v_y, yaw rate, strokes)."""

    t: np.ndarray
    states: np.ndarray
    speed: float
    nes: bool
    status: int
    signals: dict[str, np.ndarray]
    label: str = ""

    @property
    def X(self) -> np.ndarray:
        return self.states[:, 2]

    @property
    def Y(self) -> np.ndarray:
        return self.states[:, 3]

    @property
    def theta(self) -> np.ndarray:
        """Front-left steer angle (the kicked wheel by default)."""
        return self.signals["theta_FL"]

    @property
    def rate(self) -> np.ndarray:
        return self.states[:, 6]

    def after(self, t0: float) -> slice:
        return slice(int(np.searchsorted(self.t, t0)), None)


def vehicle_history(cfg: Config, speed: float, theta0: Sequence[float] = (0.01, 0.0, 0.0, 0.0), nes: bool = True,
                    t_end: float = 40.0, record_dt: float = 1e-3, label: str = "") -> VehicleHistory:
    """Full vehicle (Eq. 26-29) from rest on the straight line with θ(0) per wheel = ``theta0``,
    all four NES on (``nes``) or locked."""
    c = cfg.replace(**{"simulation.initial_steer_angle": tuple(float(x) for x in theta0)})
    t, h, st = integrate_fvm(fvm_initial(c), fvm_params(cfg, speed, (nes,) * 4), cfg.simulation.dt, t_end,
                             record_dt, cfg.simulation.divergence_limit)
    return VehicleHistory(t, h, float(speed), nes, int(st), vehicle_signals(h, cfg.nes.l),
                          label or f"{'with' if nes else 'without'} NES, u = {speed:g} m/s")


def spectrum(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum of ``x`` (mean removed, Hann window, amplitude-corrected):
    a sine of amplitude A shows a peak of height ≈ A. Returns (f [Hz], |X|)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2:
        return np.zeros(0), np.zeros(0)
    w = np.hanning(n)
    X = np.abs(np.fft.rfft((x - x.mean()) * w)) * 2.0 / np.sum(w)
    return np.fft.rfftfreq(n, dt), X


def poincare_section(t: np.ndarray, states: np.ndarray, rate_index: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Times and states where ``states[:, rate_index]`` (θ') crosses 0 from + to − (θ at a maximum),
    linearly interpolated between the bracketing samples."""
    v = states[:, rate_index]
    i = np.nonzero((v[:-1] > 0) & (v[1:] <= 0))[0]
    if i.size == 0:
        return np.zeros(0), np.zeros((0, states.shape[1]))
    w = v[i] / (v[i] - v[i + 1])
    tc = t[i] + w * (t[i + 1] - t[i])
    xc = states[i] + w[:, None] * (states[i + 1] - states[i])
    return tc, xc


def stroboscopic(t: np.ndarray, states: np.ndarray, period: float | None = None, t0: float | None = None,
                 signal_index: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """States sampled at ``t0 + k·period`` (linear interpolation). ``period`` defaults to
    1/(dominant frequency of ``states[:, signal_index]``); ``t0`` to ``t[0]``."""
    if t.size < 8:
        return np.zeros(0), np.zeros((0, states.shape[1]))
    dt = float(t[1] - t[0])
    if period is None:
        f = dominant_frequency(states[:, signal_index], dt)
        if f <= 0:
            return np.zeros(0), np.zeros((0, states.shape[1]))
        period = 1.0 / f
    start = float(t[0] if t0 is None else t0)
    ts = np.arange(start, float(t[-1]), period)
    xs = np.column_stack([np.interp(ts, t, states[:, j]) for j in range(states.shape[1])])
    return ts, xs


@dataclass
class EnergyHistory:
    """Fig. 8 terms along a run [J]: mechanical energies and cumulative works."""

    t: np.ndarray
    E_wheel: np.ndarray
    E_nes: np.ndarray
    W_tyre: np.ndarray  # ∫ P_tyre dt: energy put in by the tyre
    D_wheel: np.ndarray  # ∫ P_wheel_damper dt: dissipated in the kingpin damper (and gyroscopic term)
    D_nes: np.ndarray  # ∫ P_nes_damper dt: dissipated in the NES damper

    @property
    def E_total(self) -> np.ndarray:
        return self.E_wheel + self.E_nes

    @property
    def residual(self) -> np.ndarray:
        """E(t) − E(0) − (W_tyre − D_wheel − D_nes): zero up to discretisation error."""
        return self.E_total - self.E_total[0] - (self.W_tyre - self.D_wheel - self.D_nes)


def _cumtrapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])


def sws_energy(h: SwsHistory) -> EnergyHistory:
    """Energies and cumulative works of a single-wheel run (Fig. 8) from
    :func:`shimmy_ros.core.energy.energy_terms`."""
    if h.cfg is None:
        raise ValueError("the history carries no configuration")
    e = energy_terms(h.cfg, h.speed, h.states, h.nes)
    return EnergyHistory(h.t, e.E_wheel, e.E_nes, _cumtrapz(e.P_tyre, h.t), _cumtrapz(e.P_wheel_damper, h.t),
                         _cumtrapz(e.P_nes_damper, h.t))


def paper_cases(cfg: Config, t_end: float = 60.0, case_iii_speed: float = 26.0) -> dict[str, SwsHistory]:
    """The three motions of Fig. 7b (with NES) and their no-NES counterparts: Case I (u = 20,
    small θ0 = 1e-3: low, modulated), Case II (u = 20, θ0 = 0.05: high LCO), Case III (u =
    ``case_iii_speed``, θ0 = 1e-3: low, periodic). Keys ``I``, ``II``, ``III``, ``I_no_nes``,
    ``III_no_nes``."""
    out = {
        "I": sws_history(cfg, 20.0, 1e-3, True, t_end, label="Case I: u = 20 m/s, θ0 = 1e-3 rad, NES"),
        "II": sws_history(cfg, 20.0, 0.05, True, t_end, label="Case II: u = 20 m/s, θ0 = 0.05 rad, NES"),
        "III": sws_history(cfg, case_iii_speed, 1e-3, True, t_end,
                           label=f"Case III: u = {case_iii_speed:g} m/s, θ0 = 1e-3 rad, NES"),
        "I_no_nes": sws_history(cfg, 20.0, 1e-3, False, t_end, label="u = 20 m/s, θ0 = 1e-3 rad, no NES"),
        "III_no_nes": sws_history(cfg, case_iii_speed, 1e-3, False, t_end,
                                  label=f"u = {case_iii_speed:g} m/s, θ0 = 1e-3 rad, no NES"),
    }
    return out
