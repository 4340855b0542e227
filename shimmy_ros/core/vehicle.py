"""The full vehicle as one object: state, parameters, kicks, resets, parameter swaps, recovery.

:class:`VehicleSim` wraps :class:`~shimmy_ros.core.integrate.VehicleStepper` (fixed-step RK4 of the
full vehicle, Eq. 26-29 with four SWS+NES, Eq. 1/6/17/18/25) and is the only place that knows the
layout of the state and parameter vectors. The simulation node (``chassis_sim``), the offline
model twin of an experiment (:func:`shimmy_ros.analysis.experiment.simulate_offline`) and the CLI
use it, so that a kick, a reset, a parameter change or a recovery means the same everywhere:

* :meth:`VehicleSim.kick` adds to one wheel's steer angle θ and rate θ'; the NES mass moves with the
  wheel frame, so the NES stroke ``e_y = y − lθ`` (Eq. 17) is unchanged. A kick that would put
  ``|θ|`` above ``simulation.divergence_limit`` is refused (:class:`~shimmy_ros.core.errors.KickRefused`).
* :meth:`VehicleSim.reset` puts the state back to ``fvm_initial(cfg)``; the simulation time continues.
* :meth:`VehicleSim.apply_config` swaps the parameter vector for a new configuration and keeps the
  steering reference ``δ_ref`` and the NES on/off flags, except those ``nes.enabled`` changes; an NES
  switched on or off starts/stays at zero stroke (a disabled NES is locked to the wheel frame).
* :meth:`VehicleSim.advance` integrates ``n`` steps with the recovery policy: a non-finite or
  diverging step (``|θ| > divergence_limit``) is never kept; the vehicle restarts from the initial
  state at the same simulation time and integrates the rest of the steps; if that fails again the
  rest is skipped (the time still advances). Recoveries are reported as data
  (:attr:`VehicleSim.recoveries`, :attr:`VehicleSim.last_failure`), never raised.

Named, read-only views (``steer_angle``, ``nes_stroke``, ``v_y`` …) replace index arithmetic on
the state; :func:`state_views` gives the same names for a recorded history of shape ``(n, 25)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shimmy_ros.core.errors import KickRefused
from shimmy_ros.core.integrate import StepStatus, VehicleStepper
from shimmy_ros.core.layout import (  # the state layout (its home), re-exported
    HEADING,
    NES_Y,
    NES_Y_RATE,
    POS_X,
    POS_Y,
    SLIP_ANGLE,
    STEER_ANGLE,
    STEER_RATE,
    V_Y,
    YAW_RATE,
)
from shimmy_ros.core.model import (
    N_FVM,
    P_DREF4,
    P_L,
    P_NESON4,
    P_U,
    WHEEL_OFFSET,
    fvm_initial,
    fvm_outputs,
    fvm_params,
)
from shimmy_ros.core.params import WHEELS, Config


@dataclass(frozen=True)
class StateViews:
    """Named signals of one full-vehicle state ``(25,)`` or a history ``(n, 25)``; per-wheel arrays
    have a last axis of 4 (FL, FR, RL, RR)."""

    steer_angle: np.ndarray  # θ [rad]
    steer_rate: np.ndarray  # θ' [rad/s]
    slip_angle: np.ndarray  # α [rad]
    nes_stroke: np.ndarray  # e_y = y − lθ [m]
    nes_stroke_rate: np.ndarray  # e_y' [m/s]
    v_y: np.ndarray  # lateral velocity [m/s]
    yaw_rate: np.ndarray  # ω_z [rad/s]
    x: np.ndarray  # position X [m]
    y: np.ndarray  # position Y [m]
    heading: np.ndarray  # ψ [rad]


def state_views(states: np.ndarray, l: float) -> StateViews:
    """:class:`StateViews` of a state or history (``l``: NES lever arm ``nes.l`` [m])."""
    s = np.asarray(states, dtype=float)
    if s.shape[-1] != N_FVM:
        raise ValueError(f"states have {s.shape[-1]} columns: a full-vehicle state has {N_FVM}")
    th, thd = s[..., STEER_ANGLE], s[..., STEER_RATE]
    return StateViews(th, thd, s[..., SLIP_ANGLE], s[..., NES_Y] - l * th, s[..., NES_Y_RATE] - l * thd,
                      s[..., V_Y], s[..., YAW_RATE], s[..., POS_X], s[..., POS_Y], s[..., HEADING])


def initial_state(cfg: Config, steer_angle: Sequence[float] | None = None) -> np.ndarray:
    """Full-vehicle state at rest on the straight line, NES at zero stroke, with the steer angles
    ``steer_angle`` (default ``simulation.initial_steer_angle``) [rad]."""
    if steer_angle is not None:
        cfg = cfg.replace(**{"simulation.initial_steer_angle": tuple(float(a) for a in steer_angle)})
    return fvm_initial(cfg)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = a.view()
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Kick:
    """A kick that was applied (what :meth:`VehicleSim.kick` returns)."""

    wheel: int
    d_steer_angle: float  # rad
    d_steer_rate: float  # rad/s
    time: float  # simulation time [s]

    @property
    def message(self) -> str:
        return (f"kicked {WHEELS[self.wheel]} at t = {self.time:.4f} s: steer angle {self.d_steer_angle:+g} rad, "
                f"steer rate {self.d_steer_rate:+g} rad/s")


class VehicleSim:
    """The full vehicle of configuration ``cfg`` from ``fvm_initial(cfg)`` at t = 0 (module docstring)."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.stepper = VehicleStepper(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt,
                                      cfg.simulation.divergence_limit)
        self.recoveries = 0  # numerical failures recovered from (restarts from the initial state)
        self.last_failure = ""  # text of the last one ("" when none)
        self.kicks = 0
        self.resets = 0
        self._fy = np.zeros(4)
        self._fnes = np.zeros(4)

    # -- raw vectors (for the compiled kernels and the message encoder) ----------------------------
    @property
    def state(self) -> np.ndarray:
        """The state vector (read-only view; layout in :mod:`shimmy_ros.core.model`)."""
        return _frozen(self.stepper.x)

    @property
    def params(self) -> np.ndarray:
        """The parameter vector (read-only view)."""
        return _frozen(self.stepper.p)

    # -- named views -------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulation time [s] (steps × dt)."""
        return self.stepper.time

    @property
    def steps(self) -> int:
        return self.stepper.steps

    @property
    def dt(self) -> float:
        return self.stepper.dt

    @property
    def status(self) -> StepStatus:
        """Status of the last integration step (OK after a recovery's successful retry)."""
        return self.stepper.status

    @property
    def speed(self) -> float:
        """Longitudinal speed u [m/s]."""
        return float(self.stepper.p[P_U])

    @property
    def nes_lever(self) -> float:
        """NES lever arm l [m]."""
        return float(self.stepper.p[P_L])

    @property
    def nes_enabled(self) -> tuple[bool, bool, bool, bool]:
        e = self.stepper.p[P_NESON4:P_NESON4 + 4] > 0.5
        return bool(e[0]), bool(e[1]), bool(e[2]), bool(e[3])

    @property
    def steer_reference(self) -> np.ndarray:
        """δ_ref per wheel [rad] (read-only)."""
        return _frozen(self.stepper.p[P_DREF4:P_DREF4 + 4])

    @property
    def steer_angle(self) -> np.ndarray:
        """θ per wheel [rad] (read-only)."""
        return _frozen(self.stepper.x[STEER_ANGLE])

    @property
    def steer_rate(self) -> np.ndarray:
        return _frozen(self.stepper.x[STEER_RATE])

    @property
    def slip_angle(self) -> np.ndarray:
        return _frozen(self.stepper.x[SLIP_ANGLE])

    @property
    def nes_stroke(self) -> np.ndarray:
        """e_y = y − lθ per wheel [m] (Eq. 17; a new array)."""
        x = self.stepper.x
        return x[NES_Y] - self.nes_lever * x[STEER_ANGLE]

    @property
    def nes_stroke_rate(self) -> np.ndarray:
        x = self.stepper.x
        return x[NES_Y_RATE] - self.nes_lever * x[STEER_RATE]

    @property
    def v_y(self) -> float:
        return float(self.stepper.x[V_Y])

    @property
    def yaw_rate(self) -> float:
        return float(self.stepper.x[YAW_RATE])

    @property
    def heading(self) -> float:
        return float(self.stepper.x[HEADING])

    @property
    def position(self) -> tuple[float, float]:
        """(X, Y) [m] in the world frame."""
        return float(self.stepper.x[POS_X]), float(self.stepper.x[POS_Y])

    def views(self) -> StateViews:
        """Every named signal at once (copies)."""
        return state_views(self.stepper.x.copy(), self.nes_lever)

    # -- actions -----------------------------------------------------------------------------------
    def kick(self, wheel: int, d_steer_angle: float, d_steer_rate: float = 0.0) -> Kick:
        """Add to wheel ``wheel``'s θ and θ' (the NES stroke is unchanged); raises KickRefused with
        one line naming the value and the allowed range."""
        w = int(wheel)
        da, dr = float(d_steer_angle), float(d_steer_rate)
        if not 0 <= w < 4:
            raise KickRefused(f"wheel = {w} is not a wheel index: allowed 0..3 (FL, FR, RL, RR)")
        if not (math.isfinite(da) and math.isfinite(dr)):
            raise KickRefused(f"d_steer_angle = {da!r}, d_steer_rate = {dr!r}: both must be finite")
        k = WHEEL_OFFSET + 5 * w
        x = self.stepper.x
        limit = self.cfg.simulation.divergence_limit
        if abs(x[k] + da) > limit:
            raise KickRefused(f"d_steer_angle = {da!r} rad would put {WHEELS[w]} at {x[k] + da:g} rad: allowed "
                              f"|steer angle| <= simulation.divergence_limit = {limit:g} rad")
        l = self.nes_lever
        x[k] += da
        x[k + 1] += dr
        x[k + 3] += l * da  # the NES mass moves with the wheel frame: stroke unchanged
        x[k + 4] += l * dr
        self.kicks += 1
        return Kick(w, da, dr, self.time)

    def reset(self) -> None:
        """Back to the initial state ``fvm_initial(cfg)``; time, parameters and reference are kept."""
        self.stepper.x[:] = fvm_initial(self.cfg)
        self.stepper.status = StepStatus.OK
        self.resets += 1

    def apply_config(self, cfg: Config) -> None:
        """New model parameters (e.g. a runtime parameter change); the state, the steering reference
        and the NES flags are kept, except the wheels whose ``nes.enabled`` changes."""
        s = self.stepper
        old_on = s.p[P_NESON4:P_NESON4 + 4].copy()
        p_new = fvm_params(cfg, delta_ref=s.p[P_DREF4:P_DREF4 + 4].copy())
        p_new[P_NESON4:P_NESON4 + 4] = old_on
        s.p[:] = p_new
        s.limit = float(cfg.simulation.divergence_limit)
        self.cfg = cfg
        for i, on in enumerate(cfg.nes.enabled):
            if (old_on[i] > 0.5) != on:
                s.set_nes_enabled(i, on)

    def set_nes_enabled(self, wheel: int, enabled: bool) -> None:
        """Switch one wheel's NES; it starts (or is locked) at zero stroke."""
        self.stepper.set_nes_enabled(int(wheel), bool(enabled))

    def set_reference(self, delta_ref: Sequence[float] | np.ndarray) -> None:
        """Steering reference δ_ref per wheel (FL, FR, RL, RR) [rad]."""
        ref = np.asarray(delta_ref, dtype=float)
        if ref.shape != (4,):
            raise ValueError(f"delta_ref has shape {ref.shape}: one value per wheel (4) expected")
        self.stepper.p[P_DREF4:P_DREF4 + 4] = ref

    def recover(self, status: StepStatus, where: str) -> None:
        """Count a numerical failure and restart from the initial state (time continues)."""
        self.recoveries += 1
        self.last_failure = (f"{status.name} {where} at t = {self.time:.4f} s "
                             f"(u = {self.speed:g} m/s); restarted from the initial state")
        self.stepper.x[:] = fvm_initial(self.cfg)
        self.stepper.status = StepStatus.OK

    def advance(self, n_steps: int) -> int:
        """Integrate ``n_steps`` RK4 steps with the recovery policy (module docstring); returns the
        number of recoveries it took (0 normally). The time always advances by ``n_steps · dt``."""
        s = self.stepper
        n = int(n_steps)
        done = 0
        for _attempt in range(2):
            before = s.steps
            status = s.advance_steps(n)
            if status == StepStatus.OK:
                return done
            n -= s.steps - before
            self.recover(status, "in the integrator")
            done += 1
        s.steps += n  # failed twice from the initial state: skip the rest
        return done

    def hold(self, n_steps: int) -> None:
        """Let ``n_steps · dt`` of simulation time pass with the state frozen (no integration)."""
        self.stepper.steps += int(n_steps)

    def outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """(lateral tyre force on the body F_y,i = −Fmf(α_i) (Eq. 28), NES force F_NES (Eq. 18/25))
        per wheel [N]. Non-finite outputs count as a failure: recovered, then computed again."""
        x, p = self.stepper.x, self.stepper.p
        fvm_outputs(x, p, self._fy, self._fnes)
        if not (np.isfinite(self._fy).all() and np.isfinite(self._fnes).all()):
            self.recover(StepStatus.NONFINITE, "in the outputs")
            fvm_outputs(x, p, self._fy, self._fnes)
        return self._fy, self._fnes
