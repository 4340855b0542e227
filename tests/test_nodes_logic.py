"""Logic of the nodes without any DDS traffic: steering law, command gate, estimator delay,
message conversion round trips, parameter descriptors, bringup command lines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shimmy_ros.core.integrate import VehicleStepper
from shimmy_ros.core.model import P_DREF4, WHEEL_OFFSET, fvm_initial, fvm_params
from shimmy_ros.core.params import SCHEMA, default_config
from shimmy_ros.core.signals import ALARM_SHIMMY, ALARM_WARN, ShimmyEstimator
from shimmy_ros.core.steering import (
    CommandGate,
    LowPass2,
    Refusal,
    SteeringController,
    SteeringLawParams,
    ackermann_split,
    axle_angles,
    shimmy_frequency,
)

SHIMMY_HZ = 6.26  # full vehicle at u = 20 m/s without NES


# --- steering law -------------------------------------------------------------------------------
def test_feedforward_is_the_kinematic_bicycle() -> None:
    p = SteeringLawParams()
    ff, fb, ffr, fbr = axle_angles(0.1, 0.1, 20.0, p)
    assert ff == pytest.approx(2.8 * 0.1 / 20.0)
    assert fb == 0.0 and ffr == 0.0 and fbr == 0.0
    # counter-steering rear wheels: the front needs less angle for the same yaw rate
    q = SteeringLawParams(rear_ratio=-0.5)
    ffq, _, ffrq, _ = axle_angles(0.1, 0.0, 10.0, q)
    assert ffq == pytest.approx(2.8 * 0.1 / 10.0 / 1.5)
    assert ffrq == pytest.approx(-0.5 * ffq)


def test_ackermann_inner_wheel_steers_more() -> None:
    p = SteeringLawParams()
    left, right = ackermann_split(0.05, p)
    assert left > 0.05 > right > 0  # left turn: the left (inner) wheel steers more
    assert ackermann_split(-0.05, p) == pytest.approx((-right, -left))
    assert ackermann_split(0.05, SteeringLawParams(ackermann=False)) == (0.05, 0.05)


def test_lowpass_dc_gain_and_cutoff() -> None:
    fs, fc = 50.0, 1.5
    lp = LowPass2(1, fc, fs)
    n = 2000
    t = np.arange(n) / fs
    for f, want in ((0.0, 1.0), (fc, 1 / math.sqrt(2)), (SHIMMY_HZ, (fc / SHIMMY_HZ) ** 2)):
        lp.reset()
        x = np.cos(2 * np.pi * f * t)
        y = np.array([lp.step(np.array([xi]))[0] for xi in x])
        gain = np.max(np.abs(y[n // 2:]))
        assert gain == pytest.approx(want, rel=0.12), f


def _steer_response(ctl: SteeringController, alarm: tuple[int, ...] = (0, 0, 0, 0)) -> np.ndarray:
    """Controller output while the measured yaw rate carries a shimmy-frequency oscillation."""
    t = np.arange(0, 10, 1 / ctl.rate)
    out = []
    for ti in t:
        r = 0.02 * math.sin(2 * math.pi * SHIMMY_HZ * ti)
        out.append(ctl.update(u=20.0, yaw_rate=r, alarm=alarm, amplitude=(0.07, 0.07, 0.02, 0.02),
                              frequency=(SHIMMY_HZ,) * 4).reference)
    return np.array(out)[len(t) // 2:]


def test_shimmy_shaping_keeps_the_shimmy_out_of_the_reference() -> None:
    """The low-pass keeps a shimmy-frequency yaw-rate oscillation out of the reference (>= 10x less
    than without it), and a SHIMMY alarm removes the feedback on that wheel altogether."""
    raw = _steer_response(SteeringController(SteeringLawParams(filter_enabled=False)))
    shaped = _steer_response(SteeringController(SteeringLawParams()))
    a_raw = np.ptp(raw[:, 0])
    a_shaped = np.ptp(shaped[:, 0])
    assert a_raw == pytest.approx(2 * 0.05 * 0.02, rel=0.05)  # k_r * 0.02 rad/s, peak to peak
    assert a_shaped < a_raw / 10
    alarmed = _steer_response(SteeringController(SteeringLawParams(filter_enabled=False)), (2, 0, 0, 0))
    assert np.ptp(alarmed[:, 0]) == pytest.approx(0.0, abs=1e-12)  # FL in SHIMMY: feedforward only
    assert np.ptp(alarmed[:, 1]) == pytest.approx(a_raw, rel=1e-6)
    warn = _steer_response(SteeringController(SteeringLawParams(filter_enabled=False)), (1, 1, 1, 1))
    assert np.ptp(warn[:, 0]) == pytest.approx(0.5 * a_raw, rel=1e-6)


def test_cutoff_follows_the_estimated_frequency() -> None:
    p = SteeringLawParams()
    assert shimmy_frequency((0.07, 0.06, 0.02, 0.0), (5.0, 5.1, 5.2, 0.0), p) == 5.0
    assert shimmy_frequency((0.0, 0.0, 0.0, 0.0), (9.0,) * 4, p) == p.nominal_shimmy_frequency
    ctl = SteeringController(p, rate=50.0)
    out = ctl.update(u=20.0, yaw_rate=0.0, amplitude=(0.07, 0, 0, 0), frequency=(5.0, 0, 0, 0))
    assert out.cutoff == pytest.approx(0.25 * 5.0)
    out = ctl.update(u=20.0, yaw_rate=0.0)
    assert out.cutoff == pytest.approx(0.25 * 6.0)


def _closed_loop(params: SteeringLawParams, u: float, t_end: float, y0: float = 0.0,
                 yaw_cmd: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The steering law driving the core's full vehicle (NES on), sampled at the control rate."""
    cfg = default_config().replace(**{"simulation.speed": u, "simulation.initial_steer_angle": (0.0,) * 4})
    s = VehicleStepper(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt)
    s.x[3] = y0
    ctl = SteeringController(params, rate=50.0)
    steps = round(1 / (50.0 * cfg.simulation.dt))
    hist, refs = [], []
    while s.time < t_end:
        x = s.x
        out = ctl.update(u=u, yaw_rate=x[1], y=x[3], heading=x[4], yaw_rate_command=yaw_cmd)
        s.p[P_DREF4:P_DREF4 + 4] = out.reference
        assert s.advance_steps(steps) == 0
        hist.append(s.x.copy())
        refs.append(out.reference)
    return np.array(hist), np.array(refs)


def test_lane_keeping_brings_the_vehicle_back_to_the_line() -> None:
    h, _ = _closed_loop(SteeringLawParams(mode="lane_keeping"), u=10.0, t_end=12.0, y0=0.5)
    y = h[:, 3]
    assert np.max(np.abs(y)) < 0.6
    assert abs(y[-1]) < 0.03
    assert np.max(np.abs(h[-50:, 4])) < 0.01  # heading back to 0


def test_yaw_rate_demand_is_followed() -> None:
    h, refs = _closed_loop(SteeringLawParams(), u=10.0, t_end=6.0, yaw_cmd=0.1)
    r = h[-50:, 1].mean()
    assert 0.07 < r < 0.12  # feedforward + feedback; the tyre aligning moment costs some
    assert refs[-1, 0] > refs[-1, 1] > 0 and refs[-1, 2] == 0.0  # Ackermann, rear straight


# --- command gate of the chassis -----------------------------------------------------------------
def test_gate_refuses_nan_and_out_of_range() -> None:
    g = CommandGate(steer_limit=0.3, timeout=0.5, ramp_rate=0.2)
    assert g.offer(0.0, [0.1, 0.1, 0.0, 0.0]) is None
    r = g.offer(0.1, [float("nan"), 0.0, 0.0, 0.0])
    assert r is not None and "FL" in r.text and "nan" in r.text and r.kind is Refusal.NONFINITE
    r = g.offer(0.2, [0.0, 0.0, 0.5, 0.0])
    assert r is not None and "RL" in r.text and "0.5" in r.text and "0.3" in r.text
    assert r.kind is Refusal.OUT_OF_RANGE
    r = g.offer(0.2, [0.0, float("inf"), 0.0, 0.0])
    assert r is not None and "FR" in r.text and r.kind is Refusal.NONFINITE
    assert (g.received, g.accepted, g.refused_nonfinite, g.refused_range) == (4, 1, 2, 1)
    r = g.offer(0.2, [0.0, 0.0])
    assert r is not None and r.kind is Refusal.WRONG_LENGTH and "2 values, expected 4" in r.text
    assert (g.refused_length, g.refused, g.last_refusal) == (1, 4, r.text)
    np.testing.assert_array_equal(g.update(0.3), [0.1, 0.1, 0.0, 0.0])  # refused ones changed nothing


def test_gate_stale_command_ramps_to_zero() -> None:
    g = CommandGate(steer_limit=0.3, timeout=0.5, ramp_rate=0.2)
    np.testing.assert_array_equal(g.update(0.0), 0.0)  # before the first command
    assert not g.stale
    g.offer(1.0, [0.1, -0.05, 0.0, 0.0])
    np.testing.assert_allclose(g.update(1.5), [0.1, -0.05, 0, 0])
    assert not g.stale
    np.testing.assert_allclose(g.update(1.75), [0.05, -0.0, 0, 0], atol=1e-12)  # 0.25 s at 0.2 rad/s
    assert g.stale and g.stale_events == 1
    np.testing.assert_allclose(g.update(3.0), 0.0)
    g.offer(3.1, [0.02, 0.02, 0, 0])
    assert not g.stale
    np.testing.assert_allclose(g.update(3.2), [0.02, 0.02, 0, 0])


# --- estimator: offline detection delay (documented in docs/nodes.md) -------------------------
def _delay_periods(theta0: float, kick: float | None) -> float:
    cfg = default_config().replace(**{"nes.enabled": (False,) * 4,
                                      "simulation.initial_steer_angle": (theta0, 0.0, 0.0, 0.0)})
    s = VehicleStepper(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt)
    est = ShimmyEstimator()
    t_kick, t_start = 3.0, None
    prev = [0.0, 0.0]
    next_pub = 0.0
    while s.time < 40.0:
        if kick is not None and abs(s.time - t_kick) < 1e-9:
            s.x[WHEEL_OFFSET] += kick
            s.x[WHEEL_OFFSET + 3] += cfg.nes.l * kick
            t_start = s.time
        s.advance_steps(10)  # 200 Hz wheel states
        t, a = s.time, abs(s.x[WHEEL_OFFSET])
        if kick is None and t_start is None and prev[1] > prev[0] and prev[1] > a and prev[1] >= 0.02:
            t_start = t - 0.005  # first peak above shimmy_amplitude
        prev = [prev[1], a]
        est.add(t, s.x[WHEEL_OFFSET::5][:4].copy())
        if t >= next_pub - 1e-12:  # estimates at 10 Hz
            next_pub += 0.1
            level = est.estimate()[0][1]
            if t_start is not None and level >= ALARM_SHIMMY:
                return (t - t_start) * SHIMMY_HZ
    raise AssertionError("no shimmy alarm")


def test_estimator_detection_delay() -> None:
    """SHIMMY alarm delay in periods of the shimmy: after a kick onto the limit cycle, and after the
    first steer-angle peak above shimmy_amplitude of a growing oscillation (10 Hz estimates)."""
    kicked = _delay_periods(0.001, 0.07)
    grown = _delay_periods(0.01, None)
    print(f"detection delay: kick {kicked:.2f} periods, growth {grown:.2f} periods")
    assert kicked <= 5.0
    assert grown <= 8.0


def test_estimator_warn_before_shimmy() -> None:
    est = ShimmyEstimator()
    t = np.arange(0, 4, 0.005)
    levels = []
    for ti in t:
        est.add(ti, np.full(4, 0.01 * math.sin(2 * math.pi * 6 * ti)))
        levels.append(est.estimate()[0][1] if int(round(ti / 0.005)) % 20 == 0 else None)
    seen = [lv for lv in levels if lv is not None]
    assert seen[-1] == ALARM_WARN


# --- conversions -------------------------------------------------------------------------------
msgs = pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")


def test_convert_round_trips() -> None:
    from geometry_msgs.msg import PoseStamped, TwistStamped

    from shimmy_ros.core.signals import WindowEstimate
    from shimmy_ros.nodes import convert

    rng = np.random.default_rng(1)
    x = rng.normal(size=25)
    fy, dref, fn = rng.normal(size=4), rng.normal(size=4), rng.normal(size=4)
    t = 12.345678901
    w = convert.wheel_states_from_msg(convert.fill_wheel_states(msgs.WheelStates(), t, x, fy, dref))
    assert w.t == pytest.approx(t, abs=1e-9)
    np.testing.assert_array_equal(w.steer_angle, x[5::5])
    np.testing.assert_array_equal(w.steer_rate, x[6::5])
    np.testing.assert_array_equal(w.slip_angle, x[7::5])
    np.testing.assert_array_equal(w.lateral_force, fy)
    np.testing.assert_array_equal(w.steer_reference, dref)
    n = convert.nes_states_from_msg(convert.fill_nes_states(msgs.NesStates(), t, x, 0.3, fn,
                                                            [True, False, True, False]))
    np.testing.assert_allclose(n.stroke, x[8::5] - 0.3 * x[5::5])
    np.testing.assert_allclose(n.stroke_velocity, x[9::5] - 0.3 * x[6::5])
    np.testing.assert_array_equal(n.force, fn)
    assert n.enabled == (True, False, True, False)
    b = convert.body_state_from_msg(convert.fill_body_state(msgs.BodyState(), t, x, 20.0))
    assert (b.v_x, b.v_y, b.yaw_rate, b.x, b.y, b.heading) == (20.0, *x[:5])
    pose = convert.fill_pose(PoseStamped(), t, x)
    o = pose.pose.orientation
    assert convert.quaternion_to_yaw(o.x, o.y, o.z, o.w) == pytest.approx(math.remainder(x[4], 2 * math.pi))
    assert (pose.pose.position.x, pose.pose.position.y) == (x[2], x[3])
    tw = convert.fill_twist(TwistStamped(), t, x, 20.0)
    assert (tw.twist.linear.x, tw.twist.linear.y, tw.twist.angular.z) == (20.0, x[0], x[1])
    ts, ref = convert.steering_from_msg(convert.steering_command(t, dref))
    assert ts == pytest.approx(t, abs=1e-9)
    np.testing.assert_array_equal(ref, dref)
    ests = [(WindowEstimate(0.01 * i, 6.0 + i, i - 1 if i < 3 else 0, 0.0, 5), i % 3) for i in range(4)]
    e = convert.estimate_from_msg(convert.estimate_msg(t, 2.0, ests))
    np.testing.assert_array_equal(e.amplitude, [0.0, 0.01, 0.02, 0.03])
    np.testing.assert_array_equal(e.frequency, [6, 7, 8, 9])
    np.testing.assert_array_equal(e.trend, [-1, 0, 1, 0])
    np.testing.assert_array_equal(e.alarm_level, [0, 1, 2, 0])
    assert e.window == 2.0


def test_stamps() -> None:
    from shimmy_ros.nodes import convert

    for t in (0.0, 0.0005, 1.9999999999, 123456.789):
        s = convert.seconds_to_stamp(t)
        assert 0 <= s.nanosec < 1_000_000_000
        assert convert.stamp_to_seconds(s) == pytest.approx(t, abs=1e-9)
    assert convert.clock_msg(2.5).clock.sec == 2


# --- parameters --------------------------------------------------------------------------------
def test_descriptors_from_the_schema() -> None:
    from rcl_interfaces.msg import ParameterType

    from shimmy_ros.nodes.chassis_sim import ALL_SPECS
    from shimmy_ros.nodes.parameters import descriptor

    by_key = {s.key: descriptor(s) for s in ALL_SPECS}
    assert set(by_key) >= {s.key for s in SCHEMA}
    d = by_key["simulation.speed"]
    assert d.type == ParameterType.PARAMETER_DOUBLE and not d.read_only and "[m/s]" in d.description
    # the rclpy range holds the smallest/largest accepted values; the text shows the open bound
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (5e-324, 150.0)
    assert d.additional_constraints == "allowed (0, 150] m/s"
    assert by_key["wheel.m_w"].read_only
    assert by_key["nes.enabled"].type == ParameterType.PARAMETER_BOOL_ARRAY and not by_key["nes.enabled"].read_only
    assert by_key["simulation.initial_steer_angle"].type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert by_key["mode"].type == ParameterType.PARAMETER_STRING and by_key["mode"].read_only
    assert "'fast'" in by_key["mode"].additional_constraints
    assert by_key["wait_for_subscribers"].type == ParameterType.PARAMETER_INTEGER
    for s in ALL_SPECS:  # every runtime flag of the core schema is kept
        assert by_key[s.key].read_only == (not s.runtime)


def test_value_checks_and_coercion() -> None:
    from shimmy_ros.core.errors import ConfigError
    from shimmy_ros.nodes.chassis_sim import NODE_SPECS, build
    from shimmy_ros.nodes.parameters import check_value, from_ros

    specs = {s.key: s for s in SCHEMA + NODE_SPECS}
    assert from_ros(specs["simulation.speed"], 20) == 20.0
    assert from_ros(specs["simulation.initial_steer_angle"], [0, 0, 0, 0]) == (0.0, 0.0, 0.0, 0.0)
    assert from_ros(specs["nes.enabled"], [True, False, True, True]) == (True, False, True, True)
    with pytest.raises(ConfigError, match="wait_for_subscribers = 1.5 is not an integer"):
        check_value(specs["wait_for_subscribers"], 1.5)
    values = {s.key: s.default for s in SCHEMA + NODE_SPECS}
    cfg, st = build(values)
    assert st.steps_per_publish == 10 and cfg.simulation.speed == 20.0
    with pytest.raises(ConfigError, match=r"simulation.speed = 0.0 is out of range: allowed \(0, 150\] m/s"):
        build({**values, "simulation.speed": 0.0})
    with pytest.raises(ConfigError, match="publish_rate"):
        build({**values, "publish_rate": 4000.0})


def test_help_texts_name_every_parameter() -> None:
    from shimmy_ros.nodes import chassis_sim, shimmy_estimator, steer_by_wire

    for mod, specs in ((chassis_sim, chassis_sim.ALL_SPECS), (shimmy_estimator, shimmy_estimator.NODE_SPECS),
                       (steer_by_wire, steer_by_wire.NODE_SPECS)):
        text = mod.build_parser().format_help()
        for s in specs:
            assert s.key in text, (mod.__name__, s.key)
    assert "/chassis/wheel_states" in chassis_sim.build_parser().format_help()


def test_bringup_commands() -> None:
    from shimmy_ros import bringup

    ap = bringup.build_parser()
    cmds = dict(bringup.node_commands(ap.parse_args(["--fast", "--speed", "25", "--duration", "3", "--record",
                                                     "/tmp/x"]), bringup.DEFAULT_PARAMS))
    assert list(cmds) == ["recorder", "shimmy_estimator", "steer_by_wire", "chassis_sim"]
    sim = cmds["chassis_sim"]
    assert sim[sim.index("--speed") + 1] == "25.0" and "--fast" in sim and "--duration" in sim
    assert "wait_for_subscribers:=3" in sim
    assert sim[sim.index("--params-file") + 1] == str(bringup.DEFAULT_PARAMS)
    assert cmds["recorder"][cmds["recorder"].index("-o") + 1] == "/tmp/x"
    cmds = dict(bringup.node_commands(ap.parse_args(["--no-steer-by-wire", "--sim-time"]), None))
    assert list(cmds) == ["shimmy_estimator", "chassis_sim"]
    assert "use_sim_time:=true" in cmds["shimmy_estimator"] and "use_sim_time:=true" not in cmds["chassis_sim"]
