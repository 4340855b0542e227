"""VehicleSim, the full vehicle as one object of the core: kick, reset, parameter swap, NES toggling,
the recovery policy and the named views."""

from __future__ import annotations

import numpy as np
import pytest

from shimmy_ros.core.errors import KickRefused, ShimmyError
from shimmy_ros.core.integrate import StepStatus, VehicleStepper
from shimmy_ros.core.model import N_FVM, fvm_initial, fvm_outputs, fvm_params
from shimmy_ros.core.params import default_config
from shimmy_ros.core.vehicle import VehicleSim, initial_state, state_views


@pytest.fixture
def cfg():  # type: ignore[no-untyped-def]
    return default_config().replace(**{"simulation.initial_steer_angle": (0.01, -0.005, 0.002, 0.0)})


def test_starts_like_the_stepper_and_advances_the_same(cfg) -> None:  # type: ignore[no-untyped-def]
    v = VehicleSim(cfg)
    s = VehicleStepper(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt, cfg.simulation.divergence_limit)
    assert v.advance(400) == 0
    assert s.advance_steps(400) == StepStatus.OK
    np.testing.assert_array_equal(v.state, s.x)
    assert v.time == pytest.approx(400 * cfg.simulation.dt) and v.steps == 400
    assert v.speed == cfg.simulation.speed and v.nes_enabled == cfg.nes.enabled


def test_views_equal_the_raw_state_slices(cfg) -> None:  # type: ignore[no-untyped-def]
    v = VehicleSim(cfg)
    v.advance(1000)
    x, l = v.state, cfg.nes.l
    np.testing.assert_array_equal(v.steer_angle, x[[5, 10, 15, 20]])
    np.testing.assert_array_equal(v.steer_rate, x[[6, 11, 16, 21]])
    np.testing.assert_array_equal(v.slip_angle, x[[7, 12, 17, 22]])
    np.testing.assert_array_equal(v.nes_stroke, x[[8, 13, 18, 23]] - l * x[[5, 10, 15, 20]])
    np.testing.assert_array_equal(v.nes_stroke_rate, x[[9, 14, 19, 24]] - l * x[[6, 11, 16, 21]])
    assert (v.v_y, v.yaw_rate, v.position, v.heading) == (x[0], x[1], (x[2], x[3]), x[4])
    assert v.nes_lever == l
    with pytest.raises(ValueError):
        v.steer_angle[0] = 1.0  # read-only views
    with pytest.raises(ValueError):
        v.state[0] = 1.0
    # the same names for a history
    h = np.vstack([x, 2 * x, 3 * x])
    sv = state_views(h, l)
    np.testing.assert_array_equal(sv.steer_angle[1], 2 * x[[5, 10, 15, 20]])
    np.testing.assert_array_equal(sv.nes_stroke[2], 3 * x[[8, 13, 18, 23]] - l * (3 * x[[5, 10, 15, 20]]))
    np.testing.assert_array_equal(sv.heading, [x[4], 2 * x[4], 3 * x[4]])
    with pytest.raises(ValueError, match="25"):
        state_views(np.zeros((3, 5)), l)


def test_outputs_are_the_kernel_outputs(cfg) -> None:  # type: ignore[no-untyped-def]
    v = VehicleSim(cfg)
    v.advance(200)
    fy, fn = np.zeros(4), np.zeros(4)
    fvm_outputs(v.stepper.x, v.stepper.p, fy, fn)
    got = v.outputs()
    np.testing.assert_array_equal(got[0], fy)
    np.testing.assert_array_equal(got[1], fn)
    assert np.any(fy != 0.0) and np.any(fn != 0.0)


def test_kick_keeps_the_nes_stroke_and_refuses_bad_values(cfg) -> None:  # type: ignore[no-untyped-def]
    v = VehicleSim(cfg)
    v.advance(300)
    before = v.views()
    k = v.kick(2, 0.05, -0.3)
    assert (k.wheel, k.d_steer_angle, k.d_steer_rate) == (2, 0.05, -0.3) and v.kicks == 1
    assert "RL" in k.message and f"{v.time:.4f}" in k.message
    after = v.views()
    assert after.steer_angle[2] == pytest.approx(before.steer_angle[2] + 0.05)
    assert after.steer_rate[2] == pytest.approx(before.steer_rate[2] - 0.3)
    np.testing.assert_allclose(after.nes_stroke, before.nes_stroke, atol=1e-15)
    np.testing.assert_allclose(after.nes_stroke_rate, before.nes_stroke_rate, atol=1e-15)
    np.testing.assert_array_equal(np.delete(after.steer_angle, 2), np.delete(before.steer_angle, 2))
    x = v.state.copy()
    for args, text in (((7, 0.01, 0.0), "0..3"), ((0, float("nan"), 0.0), "finite"),
                       ((0, 2.0, 0.0), "divergence_limit = 1.5")):
        with pytest.raises(KickRefused, match=text) as err:
            v.kick(*args)
        assert isinstance(err.value, ShimmyError)
    np.testing.assert_array_equal(v.state, x)  # a refused kick changes nothing
    assert v.kicks == 1


def test_reset_keeps_time_parameters_and_reference(cfg) -> None:  # type: ignore[no-untyped-def]
    v = VehicleSim(cfg)
    v.set_reference([0.01, 0.01, 0.0, 0.0])
    v.advance(500)
    p = v.params.copy()
    v.reset()
    np.testing.assert_array_equal(v.state, fvm_initial(cfg))
    assert v.time == pytest.approx(500 * cfg.simulation.dt) and v.resets == 1
    np.testing.assert_array_equal(v.params, p)
    np.testing.assert_array_equal(v.steer_reference, [0.01, 0.01, 0.0, 0.0])
    with pytest.raises(ValueError, match="4"):
        v.set_reference([0.0, 0.0])


def test_apply_config_keeps_reference_and_toggles_nes_at_zero_stroke(cfg) -> None:  # type: ignore[no-untyped-def]
    v = VehicleSim(cfg)
    v.set_reference([0.02, 0.0, -0.01, 0.0])
    v.advance(2000)
    assert np.any(np.abs(v.nes_stroke) > 0)
    x = v.state.copy()
    new = cfg.replace(**{"simulation.speed": 25.0, "nes.C_NES": 12.0, "nes.enabled": (True, False, True, True)})
    v.apply_config(new)
    want = fvm_params(new, delta_ref=(0.02, 0.0, -0.01, 0.0))
    np.testing.assert_array_equal(v.params, want)
    assert v.speed == 25.0 and v.nes_enabled == (True, False, True, True)
    assert v.nes_stroke[1] == pytest.approx(0.0, abs=1e-15) and v.nes_stroke_rate[1] == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_array_equal(v.steer_angle, x[[5, 10, 15, 20]])  # the wheel states are kept
    # switched on again: starts from zero stroke; the others keep theirs
    stroke_fl = v.nes_stroke[0]
    v.apply_config(new.replace(**{"nes.enabled": (True, True, True, True)}))
    assert v.nes_stroke[1] == pytest.approx(0.0, abs=1e-15) and v.nes_stroke[0] == stroke_fl
    v.set_nes_enabled(3, False)
    assert v.nes_enabled == (True, True, True, False) and v.nes_stroke[3] == pytest.approx(0.0, abs=1e-15)


def test_recovery_is_counted_and_keeps_the_time(cfg) -> None:  # type: ignore[no-untyped-def]
    v = VehicleSim(cfg)
    v.advance(100)
    v.kick(0, 0.0, 1e5)  # diverges at the next step
    assert v.advance(10) == 1
    assert v.recoveries == 1 and v.last_failure.startswith("DIVERGED in the integrator at t = 0.0500 s")
    assert "restarted from the initial state" in v.last_failure
    assert v.steps == 110 and v.status == StepStatus.OK
    assert np.all(np.isfinite(v.state)) and np.max(np.abs(v.steer_angle)) < 0.011
    # an initial state that fails at once: two recoveries, the time still advances
    bad = VehicleSim(cfg.replace(**{"simulation.divergence_limit": 0.001}))
    assert bad.advance(5) == 2 and bad.recoveries == 2 and bad.steps == 5
    assert np.array_equal(bad.state, fvm_initial(bad.cfg))


def test_initial_state(cfg) -> None:  # type: ignore[no-untyped-def]
    x = initial_state(cfg, (0.02, 0.0, 0.0, -0.01))
    sv = state_views(x, cfg.nes.l)
    np.testing.assert_array_equal(sv.steer_angle, [0.02, 0.0, 0.0, -0.01])
    np.testing.assert_allclose(sv.nes_stroke, 0.0, atol=1e-18)
    assert x.shape == (N_FVM,)
    np.testing.assert_array_equal(initial_state(cfg), fvm_initial(cfg))


def test_hold_lets_time_pass_with_the_state_frozen(cfg) -> None:  # type: ignore[no-untyped-def]
    v = VehicleSim(cfg)
    v.advance(10)
    x = v.state.copy()
    v.hold(90)
    assert v.steps == 100 and v.time == pytest.approx(100 * cfg.simulation.dt)
    np.testing.assert_array_equal(v.state, x)
