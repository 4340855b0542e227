"""Lateral stability and range of validity (core/validity.py), the friction limit of the steering
law, and the estimator on decaying and non-oscillating signals (offline, no ROS)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shimmy_ros.core.integrate import VehicleStepper
from shimmy_ros.core.model import fvm_initial, fvm_params, magic_formula
from shimmy_ros.core.params import default_config
from shimmy_ros.core.signals import (
    ALARM_OK,
    ALARM_SHIMMY,
    AlarmHysteresis,
    ShimmyEstimator,
    dominant_frequency,
    estimate_window,
)
from shimmy_ros.core.steering import SteeringController, SteeringLawParams
from shimmy_ros.core.validity import (
    Validity,
    ValidityChecker,
    ValidityMonitor,
    lateral_acceleration_limit,
    magic_formula_peak,
)
from shimmy_ros.core.vehicle import SLIP_ANGLE, STEER_ANGLE


def test_magic_formula_peak_is_the_maximum_of_the_force() -> None:
    t = default_config().tyre
    peak = magic_formula_peak(t.B, t.C, t.E)
    alphas = np.linspace(0.0, 1.0, 200001)
    force = np.array([magic_formula(a, 1.0, t.B, t.C, t.E) for a in alphas])
    assert peak.slip_angle == pytest.approx(alphas[np.argmax(force)], abs=1e-4)
    assert peak.slip_angle == pytest.approx(0.1891, abs=1e-3)
    assert peak.factor == 1.0
    # no peak: C <= 1 rises monotonically to sin(C pi/2)
    flat = magic_formula_peak(13.0, 0.9, -1.0)
    assert math.isinf(flat.slip_angle) and flat.factor == pytest.approx(math.sin(0.9 * math.pi / 2))


def test_lateral_acceleration_limit_is_mu_g_for_static_loads() -> None:
    cfg = default_config()
    assert lateral_acceleration_limit(cfg) == pytest.approx(cfg.tyre.mu * cfg.vehicle.g, rel=1e-12)
    uni = cfg.replace(**{"vehicle.wheel_loads": "uniform"})
    assert lateral_acceleration_limit(uni) == pytest.approx(cfg.tyre.mu * 4 * cfg.tyre.F_z / cfg.vehicle.m_v)


def _closed_loop(yaw_cmd: float, t_on: float, t_end: float, law: SteeringLawParams,
                 u: float = 20.0) -> tuple[np.ndarray, list[Validity]]:
    """The steering law (50 Hz) on the core's full vehicle, checked at 200 Hz."""
    cfg = default_config().replace(**{"simulation.speed": u})
    s = VehicleStepper(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt)
    ctl = SteeringController(law, rate=50.0)
    chk = ValidityChecker.from_config(cfg)
    from shimmy_ros.core.model import P_DREF4

    rows, status = [], []
    k = 0
    while s.time < t_end - 1e-9:
        if k % 4 == 0:
            out = ctl.update(u=u, yaw_rate=s.x[1], yaw_rate_command=yaw_cmd if s.time < t_on else 0.0)
            s.p[P_DREF4:P_DREF4 + 4] = out.reference
        k += 1
        assert s.advance_steps(10) == 0
        rep = chk.check(s.time, u, s.x[0], s.x[1], s.x[SLIP_ANGLE])
        rows.append([s.time, s.x[0], s.x[1], rep.sideslip, *s.x[SLIP_ANGLE]])
        status.append(rep.status)
    return np.array(rows), status


def test_friction_limit_keeps_the_full_demand_stable() -> None:
    """The issue's reproduction offline: 0.5 rad/s (= max_yaw_rate) at 20 m/s for 6 s, then 0."""
    h, status = _closed_loop(0.5, 6.0, 10.0, SteeringLawParams())
    assert max(status) <= Validity.VALID
    assert np.max(np.abs(h[:, 3])) < 0.1  # sideslip
    mu_g = default_config().tyre.mu * 9.81
    r_turn = h[(h[:, 0] > 4.0) & (h[:, 0] < 6.0), 2]
    assert 0.8 * 0.8 * mu_g / 20.0 < r_turn.mean() < 0.8 * mu_g / 20.0 * 1.02  # at the limit, not above
    assert abs(h[-1, 2]) < 0.02  # recovered after the demand returns to 0


def test_without_the_limit_the_same_demand_slides_and_is_detected() -> None:
    h, status = _closed_loop(0.5, 6.0, 4.0, SteeringLawParams(friction_mu=3.0))
    s = np.array([int(x) for x in status])
    t = h[:, 0]
    t_slide = t[np.argmax(s >= Validity.SLIDING)]
    assert np.any(s >= Validity.SLIDING) and t_slide < 1.5
    assert np.any(s == Validity.INVALID)
    assert t[np.argmax(s >= Validity.NEAR_LIMIT)] < t_slide  # warned first
    print(f"\nreproduction without the friction limit: NEAR_LIMIT at {t[np.argmax(s >= 1)]:.3f} s, SLIDING at "
          f"{t_slide:.3f} s, INVALID at {t[np.argmax(s >= 3)]:.3f} s; with it: max |beta| "
          f"{np.max(np.abs(_closed_loop(0.5, 6.0, 10.0, SteeringLawParams())[0][:, 3])):.3f} rad")
    # no flapping: the status only goes up during the slide
    assert np.all(np.diff(s) >= 0)


def test_checker_ignores_the_shimmy_limit_cycle() -> None:
    """At 20 m/s without NES the wheels shimmy at the limit cycle (≈ 0.07 rad): still VALID."""
    cfg = default_config().replace(**{"nes.enabled": (False,) * 4,
                                      "simulation.initial_steer_angle": (0.05, 0.0, 0.0, 0.0)})
    s = VehicleStepper(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt)
    chk = ValidityChecker.from_config(cfg)
    worst = Validity.VALID
    amp = 0.0
    for _ in range(int(8.0 / 0.005)):
        assert s.advance_steps(10) == 0
        worst = max(worst, chk.check(s.time, 20.0, s.x[0], s.x[1], s.x[SLIP_ANGLE]).status)
        amp = max(amp, float(np.max(np.abs(s.x[STEER_ANGLE]))))
    assert amp > 0.05  # it does shimmy
    assert worst == Validity.VALID


def test_dwell_and_clear_dwell() -> None:
    cfg = default_config()
    chk = ValidityChecker.from_config(cfg)
    a_peak = chk.peak.slip_angle
    past = np.array([1.1 * a_peak, 0, 0, 0])
    # a momentary excursion past the peak (shorter than the dwell) is only NEAR_LIMIT
    assert chk.check(0.0, 20.0, 0.0, 0.0, past).status == Validity.NEAR_LIMIT
    assert chk.check(0.05, 20.0, 0.0, 0.0, past).status == Validity.NEAR_LIMIT
    assert chk.check(0.1, 20.0, 0.0, 0.0, past).status == Validity.SLIDING
    # clears only after clear_dwell of a lower condition
    zero = np.zeros(4)
    assert chk.check(0.2, 20.0, 0.0, 0.0, zero).status == Validity.SLIDING
    assert chk.check(0.6, 20.0, 0.0, 0.0, zero).status == Validity.SLIDING
    assert chk.check(0.7, 20.0, 0.0, 0.0, zero).status == Validity.VALID
    # outside the range of validity at once
    assert chk.check(0.8, 20.0, 0.0, 0.0, np.array([0, 0, 0.4, 0])).status == Validity.INVALID
    rep = chk.check(0.805, 20.0, 0.0, 0.0, np.array([0, 0, 0.4, 0]))
    assert "RL" in rep.reason and "0.35" in rep.reason and rep.level == "ERROR"


def test_policies() -> None:
    cfg = default_config()
    past = np.array([0.5, 0, 0, 0])
    hold = ValidityMonitor(ValidityChecker.from_config(cfg), "hold")
    assert hold.observe(0.0, 20.0, 0.0, 0.0, past)[1] == "hold" and hold.held
    assert hold.observe(1.0, 20.0, 0.0, 0.0, np.zeros(4))[1] == "" and hold.held  # latched
    hold.after_reset(1.0)
    assert not hold.held
    ra = ValidityMonitor(ValidityChecker.from_config(cfg), "reset_after", reset_delay=0.5)
    actions = [ra.observe(0.1 * k, 20.0, 0.0, 0.0, past)[1] for k in range(7)]
    assert actions == ["", "", "", "", "", "reset", "reset"]
    cont = ValidityMonitor(ValidityChecker.from_config(cfg), "continue")
    assert all(cont.observe(0.1 * k, 20.0, 0.0, 0.0, past)[1] == "" for k in range(30))


# --- the estimator on decaying and non-oscillating signals ------------------------------------
FS = 200.0


def _t(seconds: float) -> np.ndarray:
    return np.arange(int(seconds * FS)) / FS


@pytest.mark.parametrize("name", ["ramp", "constant", "drift", "step", "slide"])
def test_no_oscillation_gives_frequency_zero(name: str) -> None:
    t = _t(2.0)
    x = {"ramp": -0.2 * t, "constant": np.full_like(t, 0.03), "drift": 0.01 * np.exp(1.5 * t),
         "step": np.where(t < 1.0, 0.0, 0.05),
         "slide": -0.1 - 0.3 * t**2 + 1e-4 * np.sin(2 * np.pi * 0.7 * t)}[name]
    e = estimate_window(t, x)
    assert e.frequency == 0.0 and e.amplitude == 0.0 and not e.oscillating


def test_decaying_oscillation_keeps_its_frequency_then_says_none() -> None:
    t = _t(2.0)
    e = estimate_window(t, 0.05 * np.exp(-1.0 * t) * np.sin(2 * np.pi * 6.26 * t))
    assert e.oscillating and e.frequency == pytest.approx(6.26, abs=0.05) and e.trend == -1
    # less than 2 cycles in the window, or below the plausible band: none
    e = estimate_window(t, np.sin(2 * np.pi * 0.6 * t))
    assert e.frequency == 0.0
    # above the band (frequency_max 30 Hz)
    e = estimate_window(t, 0.01 * np.sin(2 * np.pi * 45.0 * t))
    assert e.frequency == 0.0
    assert estimate_window(t, 0.01 * np.sin(2 * np.pi * 45.0 * t), frequency_max=60.0).frequency == \
        pytest.approx(45.0, abs=0.1)


def test_dominant_frequency_is_never_outside_the_spectrum() -> None:
    """The band-edge bin next to a larger excluded bin used to extrapolate (negative frequencies)."""
    t = _t(2.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = rng.normal() * t + rng.normal() * t**2 + 1e-3 * rng.normal(size=t.size)
        f = dominant_frequency(x, 1.0 / FS)
        assert 0.0 <= f <= FS / 2


def test_alarm_does_not_flap() -> None:
    """An amplitude that jumps between 0 and above the SHIMMY threshold at 10 Hz (as the Eq. 24
    peaks of a drifting signal did) raises the alarm once and keeps it."""
    a = AlarmHysteresis(0.005, 0.004, 0.02, 0.016, dwell=1.0)
    levels = [a.update(0.05 if k % 2 else 0.0, 0.1 * k) for k in range(100)]
    changes = int(np.count_nonzero(np.diff(levels)))
    assert changes == 0 or (changes == 1 and levels[-1] == ALARM_SHIMMY)
    # the alarm clears after the dwell once the amplitude stays low
    levels = [a.update(0.0, 10.0 + 0.1 * k) for k in range(20)]
    assert levels[0] == ALARM_SHIMMY and levels[-1] == ALARM_OK
    assert levels.index(ALARM_OK) == pytest.approx(10, abs=1)


def test_estimator_on_a_slide_signal_reports_no_shimmy() -> None:
    """The steer angles of the slide (core reproduction without the friction limit) through the
    online estimator: frequencies 0 or inside the band, never negative; the alarm changes at most
    once per wheel."""
    cfg = default_config()
    s = VehicleStepper(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt)
    ctl = SteeringController(SteeringLawParams(friction_mu=3.0), rate=50.0)
    from shimmy_ros.core.model import P_DREF4

    est = ShimmyEstimator()
    levels: list[list[int]] = []
    for k in range(int(10.0 * FS)):
        if k % 4 == 0:
            s.p[P_DREF4:P_DREF4 + 4] = ctl.update(u=20.0, yaw_rate=s.x[1], yaw_rate_command=0.5).reference
        assert s.advance_steps(10) == 0
        est.add(s.time, s.x[STEER_ANGLE])
        if k % 20 == 0:
            out = est.estimate()
            for e, _ in out:
                assert e.frequency == 0.0 or 1.0 <= e.frequency <= 30.0
            levels.append([lv for _, lv in out])
    lv = np.array(levels)
    assert np.all(np.count_nonzero(np.diff(lv, axis=0), axis=0) <= 2)


def test_lane_keeping_uses_the_wrapped_heading_error() -> None:
    """BodyState.heading is wrapped to (−π, π]: the lane-keeping law gives the same demand for ψ and
    ψ ± 2π (and the shorter way round near ±π)."""
    from shimmy_ros.core.steering import lane_keeping_yaw_rate

    p = SteeringLawParams(mode="lane_keeping")
    for psi in (0.1, -0.3, 3.0):
        r = lane_keeping_yaw_rate(0.2, psi, 20.0, p)
        assert lane_keeping_yaw_rate(0.2, psi + 2 * math.pi, 20.0, p) == pytest.approx(r)
        assert lane_keeping_yaw_rate(0.2, psi - 4 * math.pi, 20.0, p) == pytest.approx(r)
    assert lane_keeping_yaw_rate(0.0, math.pi - 0.01, 20.0, p) < 0.0 < lane_keeping_yaw_rate(0.0, -math.pi + 0.01,
                                                                                               20.0, p)
