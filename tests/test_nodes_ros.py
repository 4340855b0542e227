"""The node suite as real processes over real DDS (own ROS_DOMAIN_ID, localhost discovery).

One module-scoped suite — chassis_sim (fast mode, capped at 4x real time, state topics at
100 Hz, NES off, u = 20 m/s, default initial steer angle 0.001 rad), shimmy_estimator (with
use_sim_time) and steer_by_wire — serves the checks in file order; the simulation runs on between
them, and each check works on the simulation time it reads from the topics. The test process holds
a probe node that records every message (raw, deserialized on demand), calls the services and sets
parameters through the parameter services.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from shimmy_msgs.msg import (  # noqa: E402
    BodyState,
    NesStates,
    ShimmyEstimate,
    SteeringCommand,
    WheelStates,
)
from shimmy_msgs.srv import Kick  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rosproc import ProbeNode, RosProcess, reply_time, ros_test_domain  # noqa: E402

from shimmy_ros.core.integrate import integrate_fvm  # noqa: E402
from shimmy_ros.core.model import WHEEL_OFFSET, fvm_initial, fvm_params  # noqa: E402
from shimmy_ros.core.params import default_config  # noqa: E402
from shimmy_ros.core.signals import TREND_DECAYING, TREND_GROWING, estimate_window  # noqa: E402
from shimmy_ros.nodes.convert import stamp_to_seconds  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[1]
PARAMS = str(ROOT / "config" / "shimmy.yaml")
RTF = 4.0
RATE = 100.0
POSE_RATE = 50.0  # pose_rate of config/shimmy.yaml
SHIMMY_HZ = 6.26
TOPICS: dict[str, type] = {
    "/chassis/wheel_states": WheelStates, "/chassis/nes_states": NesStates, "/chassis/body_state": BodyState,
    "/chassis/pose": PoseStamped, "/chassis/twist": TwistStamped, "/clock": Clock,
    "/shimmy/estimate": ShimmyEstimate, "/steering/command": SteeringCommand, "/diagnostics": DiagnosticArray,
}


class Probe(ProbeNode):
    """A node of this test process (ProbeNode): records every message of TOPICS, calls services,
    sets parameters; a second node with use_sim_time and a publisher of steering commands."""

    def __init__(self) -> None:
        super().__init__("test_probe", TOPICS, QoSProfile(depth=1000),
                         services={"kick": (Kick, "/chassis_sim/kick")})

    def _setup(self) -> list[Node]:
        self.cmd_pub = self.node.create_publisher(SteeringCommand, "/steering/command",
                                                  QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.sim_node = Node("test_sim_time", context=self.ctx,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
        return [self.sim_node]

    def sim_time(self) -> float:
        with self.lock:
            raw = self.raw["/chassis/wheel_states"][-1:] if self.raw["/chassis/wheel_states"] else []
        return stamp_to_seconds(deserialize_message(raw[0][1], WheelStates).header.stamp) if raw else -1.0

    def wait_sim(self, t: float, timeout: float | None = None) -> None:
        # a hang guard, not a timing check: generous for a machine loaded by other jobs
        self.wait_until(lambda: self.sim_time() >= t, timeout or 60.0 + (t - self.sim_time()) / RTF * 10,
                        f"simulation time {t}")

    def kick(self, wheel: int, d_angle: float, d_rate: float = 0.0) -> tuple[Any, float]:
        r = self.call("kick", Kick.Request(wheel=wheel, d_steer_angle=d_angle, d_steer_rate=d_rate))
        return r, reply_time(r.message)

    def reset(self) -> float:
        r, t = self.reset_reply()
        assert r.success, r.message
        assert not math.isnan(t), r.message
        return t

    def estimates(self, t_from: float = -1.0) -> list[Any]:
        return [m for _, m in self.msgs("/shimmy/estimate") if stamp_to_seconds(m.header.stamp) > t_from]


@dataclass
class Suite:
    probe: Probe
    procs: dict[str, RosProcess]
    env: dict[str, str]
    log_dir: Path


@pytest.fixture(scope="module")
def suite(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Suite]:
    tmp = tmp_path_factory.mktemp("nodes_ros")
    with ros_test_domain(tmp) as env:
        procs: dict[str, RosProcess] = {}
        probe = None
        try:
            probe = Probe()
            procs["shimmy_estimator"] = RosProcess(
                ["-m", "shimmy_ros.nodes.shimmy_estimator", "--ros-args", "--params-file", PARAMS,
                 "-p", "use_sim_time:=true", "-p", "diagnostics_period:=0.5"], env, tmp / "estimator.log")
            procs["steer_by_wire"] = RosProcess(
                ["-m", "shimmy_ros.nodes.steer_by_wire", "--ros-args", "--params-file", PARAMS], env,
                tmp / "steer_by_wire.log")
            procs["chassis_sim"] = RosProcess(
                ["-m", "shimmy_ros.nodes.chassis_sim", "--fast", "--ros-args", "--params-file", PARAMS,
                 "-p", f"max_real_time_factor:={RTF}", "-p", f"publish_rate:={RATE}", "-p", "clock_rate:=50.0",
                 "-p", "nes.enabled:=[false,false,false,false]", "-p", "diagnostics_period:=0.5",
                 "-p", "wait_for_subscribers:=3"], env, tmp / "chassis_sim.log")
            for name, p in procs.items():
                assert p.wait_for_output("ready", 60.0), f"{name} did not start:\n{p.output()}"
            probe.wait_until(lambda: probe is not None and probe.sim_time() > 0.5, 60.0, "first wheel states")
            yield Suite(probe, procs, env, tmp)
        finally:
            codes = {name: p.stop() for name, p in procs.items()}
            if probe is not None:
                probe.close()
            for name, p in procs.items():
                out = p.output()
                assert "Traceback" not in out, f"{name}:\n{out}"
                assert codes[name] == 0 and not p.killed, f"{name} exited with {codes[name]}:\n{out[-3000:]}"


def _stamps(msgs: list[tuple[float, Any]]) -> np.ndarray:
    return np.array([stamp_to_seconds(m.header.stamp) for _, m in msgs])


def _core_theta(t_end: float, **over: Any) -> tuple[np.ndarray, np.ndarray]:
    cfg = default_config().replace(**{"nes.enabled": (False,) * 4, **over})
    t, h, st = integrate_fvm(fvm_initial(cfg), fvm_params(cfg), cfg.simulation.dt, t_end, record_dt=1 / RATE)
    assert st == 0
    return t, h[:, WHEEL_OFFSET::5][:, :4]


# ---------------------------------------------------------------------------------------------
def test_topics_rates_and_contents(suite: Suite) -> None:
    p = suite.probe
    p.wait_sim(4.0)
    # discovery between the probe and the followers' publishers may finish later than chassis_sim's
    p.wait_until(lambda: len(p.msgs("/steering/command")) > 20 and len(p.estimates()) > 5
                 and p.diag("steer_by_wire") is not None and p.diag("shimmy_estimator") is not None, 30.0,
                 "commands, estimates and diagnostics of the followers")
    # the geometry_msgs mirrors at pose_rate (config/shimmy.yaml: 50 Hz = every 2nd state at 100 Hz)
    for name, rate in (("/chassis/wheel_states", RATE), ("/chassis/nes_states", RATE), ("/chassis/body_state", RATE),
                       ("/chassis/pose", POSE_RATE), ("/chassis/twist", POSE_RATE)):
        m = p.msgs(name)
        s = _stamps(m)
        d = np.diff(s)
        assert s.size > 3.5 * rate, name
        assert np.mean(np.abs(d - 1 / rate) < 1e-9) > 0.99, f"{name}: stamps not every {1 / rate} s"
        assert s[0] <= 0.02, f"{name}: first stamp {s[0]}"  # wait_for_subscribers: seen from t = 0
    # the same state in both: each pose is the body state with its stamp
    bodies = {round(stamp_to_seconds(b.header.stamp), 6): b for _, b in list(p.msgs("/chassis/body_state"))}
    for _, pose in list(p.msgs("/chassis/pose"))[:50]:
        b = bodies.get(round(stamp_to_seconds(pose.header.stamp), 6))
        assert b is not None and (pose.pose.position.x, pose.pose.position.y) == (b.x, b.y)
    clock = np.array([stamp_to_seconds(m.clock) for _, m in p.msgs("/clock")])
    assert np.all(np.diff(clock) > 0) and np.median(np.diff(clock)) == pytest.approx(0.02)
    # (the cap on the real-time factor: test_no_nonfinite_or_diverged_state_was_published, over the
    # whole run, where the first message's delivery delay does not matter)
    body, pose, twist = p.last("/chassis/body_state"), p.last("/chassis/pose"), p.last("/chassis/twist")
    assert body.v_x == 20.0 and body.header.frame_id == "world" and pose.header.frame_id == "world"
    assert twist.twist.linear.x == 20.0 and twist.header.frame_id == "base_link"
    q = pose.pose.orientation
    assert q.x**2 + q.y**2 + q.z**2 + q.w**2 == pytest.approx(1.0)
    nes = p.last("/chassis/nes_states")
    assert list(nes.enabled) == [False] * 4 and np.all(np.asarray(nes.force) == 0.0)
    est = _stamps([(0, m) for m in p.estimates()])
    assert np.median(np.diff(est)) == pytest.approx(0.1)
    cmd = _stamps(p.msgs("/steering/command"))
    assert np.median(np.diff(cmd)) == pytest.approx(0.02)
    for name in ("chassis_sim: integrator", "chassis_sim: timing", "chassis_sim: steering command",
                 "shimmy_estimator", "steer_by_wire"):
        assert p.diag(name) is not None, name
    st, v = p.diag("chassis_sim: steering command")  # type: ignore[misc]
    assert int(v["accepted"]) > 0
    # whether the last command is stale depends on how fast steer_by_wire got CPU; what is checked is
    # that the report agrees with what was sent: stale iff the age it reports exceeds the timeout
    assert (v["stale"] == "True") == (float(v["age"]) > float(v["command_timeout"])), v


def test_clock_drives_use_sim_time_nodes(suite: Suite) -> None:
    p = suite.probe

    def node_clock() -> int:
        return p.sim_node.get_clock().now().nanoseconds

    def clock_received() -> set[int]:
        return {m.clock.sec * 1_000_000_000 + m.clock.nanosec for _, m in p.msgs("/clock")}

    # A use_sim_time node's clock is the last /clock message it received: every value read must be
    # exactly one that chassis_sim published (and this probe received on its own reliable /clock
    # subscription). Compared: values received, never two clocks read at different moments.
    samples = []
    for _ in range(3):
        c = node_clock()
        p.wait_until(lambda c=c: max(clock_received(), default=-1) >= c, 60.0, f"/clock reaching {c} ns")
        samples.append(c)
        t = p.sim_time()
        p.wait_until(lambda c=c, t=t: node_clock() > c and p.sim_time() > t + 0.5, 120.0, "the clock to advance")
    received = clock_received()
    assert all(c in received for c in samples), (samples, sorted(received)[-5:])
    assert samples == sorted(samples) and len(set(samples)) == 3  # it advances with /clock
    assert samples[-1] * 1e-9 < 1e5  # simulation time (seconds since the start), not the wall clock (~1.7e9)
    # /diagnostics has one time base, the wall clock, in every node: the estimator (with
    # use_sim_time), steer_by_wire (without) and chassis_sim; the simulation time is a value
    stamps, sim = {}, {}
    for _, arr in p.msgs("/diagnostics"):
        for st in arr.status:
            stamps[st.name] = stamp_to_seconds(arr.header.stamp)
            sim[st.name] = {kv.key: kv.value for kv in st.values}.get("sim_time")
    assert stamps["shimmy_estimator"] > 1e9 and stamps["steer_by_wire"] > 1e9
    assert stamps["chassis_sim: integrator"] > 1e9
    assert float(sim["shimmy_estimator"]) < 1e5 and float(sim["chassis_sim: integrator"]) < 1e5


def test_shimmy_grows_without_nes_to_the_core_limit_cycle(suite: Suite) -> None:
    p = suite.probe
    p.wait_sim(30.5)
    ests = p.estimates()
    t_e = np.array([stamp_to_seconds(m.header.stamp) for m in ests])
    amp = np.array([np.asarray(m.amplitude) for m in ests])
    last = ests[int(np.searchsorted(t_e, 30.0))]
    t_last = stamp_to_seconds(last.header.stamp)
    t, th = _core_theta(t_last + 0.05)
    mask = (t >= t_last - 2.0) & (t <= t_last + 1e-9)
    core_fl = estimate_window(t[mask], th[mask, 0]).amplitude
    core_rl = estimate_window(t[mask], th[mask, 2]).amplitude
    assert core_fl == pytest.approx(0.07, rel=0.1)  # the limit cycle the core predicts
    assert last.amplitude[0] == pytest.approx(core_fl, rel=0.15)
    assert last.amplitude[2] == pytest.approx(core_rl, rel=0.35)
    assert last.alarm_level[0] == ShimmyEstimate.ALARM_SHIMMY
    assert last.frequency[0] == pytest.approx(SHIMMY_HZ, rel=0.05)
    a10 = amp[np.searchsorted(t_e, 10.0), 0]
    assert a10 < 0.5 * last.amplitude[0]  # it grew
    growing = [m.trend[0] for m, te in zip(ests, t_e, strict=True) if 5.0 < te < 25.0]
    assert growing.count(TREND_GROWING) > len(growing) // 2
    suite.probe.phase_a_amplitude = float(last.amplitude[0])  # type: ignore[attr-defined]


def test_nes_switched_on_at_runtime_keeps_shimmy_low(suite: Suite) -> None:
    p = suite.probe
    res = p.set_param("nes.enabled", [True, True, True, True])
    assert res.successful, res.reason
    t_r = p.reset()
    p.wait_sim(t_r + 10.0)
    last = p.estimates()[-1]
    high = getattr(p, "phase_a_amplitude", 0.07)
    assert last.amplitude[0] < 0.01 and last.amplitude[0] < 0.2 * high
    assert last.alarm_level[0] == ShimmyEstimate.ALARM_OK
    nes = [m for _, m in p.msgs("/chassis/nes_states") if stamp_to_seconds(m.header.stamp) > t_r + 1.0]
    assert all(list(m.enabled) == [True] * 4 for m in nes)
    assert max(abs(m.stroke[0]) for m in nes) > 0.0 and max(abs(m.force[0]) for m in nes) > 0.0


def test_speed_change_and_kick(suite: Suite) -> None:
    p = suite.probe
    res = p.set_params(nes__enabled=[False] * 4, simulation__speed=10.0)
    assert all(r.successful for r in res), [r.reason for r in res]
    r, t_k = p.kick(0, 0.05)
    assert r.success, r.message
    p.wait_sim(t_k + 8.0)
    after = [m for m in p.estimates(t_k + 2.0)]
    assert p.last("/chassis/body_state").v_x == 10.0
    assert after[-1].amplitude[0] < 0.02  # below the Hopf speed (12.8 m/s): decays
    assert [m.trend[0] for m in after].count(TREND_DECAYING) > len(after) // 2
    # back to 20 m/s: a kick onto the limit cycle is sustained; detection delay in periods
    assert p.set_param("simulation.speed", 20.0).successful
    t_r = p.reset()
    p.wait_sim(t_r + 2.5)  # the window forgets the decayed oscillation
    r, t_k = p.kick(0, 0.07)
    assert r.success, r.message
    p.wait_sim(t_k + 5.0)
    ests = p.estimates(t_k)
    first = next(m for m in ests if m.alarm_level[0] == ShimmyEstimate.ALARM_SHIMMY)
    delay = (stamp_to_seconds(first.header.stamp) - t_k) * SHIMMY_HZ
    print(f"node detection delay after a kick: {delay:.2f} periods")
    assert delay <= 5.0
    assert ests[-1].amplitude[0] > 0.05  # sustained above the Hopf speed


def test_refused_parameters_keep_the_old_values(suite: Suite) -> None:
    p = suite.probe
    r = p.set_param("simulation.speed", 200.0)
    assert not r.successful and "simulation.speed" in r.reason and "200" in r.reason and "150" in r.reason
    r = p.set_param("simulation.speed", 0.0)
    assert not r.successful and r.reason == "simulation.speed = 0.0 is out of range: allowed (0, 150] m/s"
    r = p.set_param("nes.enabled", [True, False, True])
    assert not r.successful and "nes.enabled" in r.reason and "3 entries" in r.reason
    r = p.set_param("wheel.m_w", 40.0)
    assert not r.successful and "wheel.m_w" in r.reason and "read-only" in r.reason
    r = p.set_param("nes.C_NES", -1.0)
    assert not r.successful and "nes.C_NES" in r.reason and "-1" in r.reason
    assert p.get_param("simulation.speed") == 20.0
    assert suite.procs["chassis_sim"].poll() is None
    t0 = p.sim_time()
    p.wait_sim(t0 + 1.0)
    assert p.last("/chassis/body_state").v_x == 20.0
    p.wait_until(lambda: int((p.diag("chassis_sim: integrator") or (None, {"parameter_refusals": "0"}))[1]
                             ["parameter_refusals"]) >= 2, 30.0, "parameter refusals on /diagnostics")
    assert "parameter change refused" in suite.procs["chassis_sim"].output()


def test_nan_and_out_of_range_commands_are_refused(suite: Suite) -> None:
    p = suite.probe

    def refused() -> bool:
        d = p.diag("chassis_sim: steering command")
        return d is not None and int(d[1]["refused_nonfinite"]) >= 2 and int(d[1]["refused_out_of_range"]) >= 1

    # keep-last 10 on a loaded machine may overwrite one in the queue: offer them until counted
    deadline = time.monotonic() + 60.0
    while not refused() and time.monotonic() < deadline:
        for ref in ([math.nan, 0.0, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0], [0.0, 0.0, math.inf, 0.0]):
            msg = SteeringCommand()
            msg.steer_reference = np.array(ref)
            p.cmd_pub.publish(msg)
            time.sleep(0.05)
        time.sleep(0.5)
    assert refused(), "refused commands not reported on /diagnostics"
    _, v = p.diag("chassis_sim: steering command")  # type: ignore[misc]
    assert "steer_reference" in v["last_refusal"]
    assert "steering command refused" in suite.procs["chassis_sim"].output()
    assert suite.procs["chassis_sim"].poll() is None
    t0 = p.sim_time()
    p.wait_sim(t0 + 0.5)


def test_divergence_is_recovered_and_never_published(suite: Suite) -> None:
    p = suite.probe
    r, t_k = p.kick(1, 0.0, 1e5)
    assert r.success, r.message
    bad = p.kick(7, 0.01)[0]
    assert not bad.success and "0..3" in bad.message
    bad = p.kick(0, math.nan)[0]
    assert not bad.success and "finite" in bad.message

    def recovered() -> bool:
        d = p.diag("chassis_sim: integrator")
        return d is not None and int(d[1]["recoveries"]) >= 1

    p.wait_until(recovered, 30.0, "a recovery on /diagnostics")
    assert "numerical failure" in suite.procs["chassis_sim"].output()
    p.wait_sim(t_k + 1.0)  # still running


def test_external_controller_drives_the_wheels(suite: Suite) -> None:
    p = suite.probe
    assert suite.procs["steer_by_wire"].stop() == 0  # our controller out, a minimal one in
    assert p.set_param("simulation.speed", 10.0).successful
    # the controller publishes at 100 Hz of wall time, the simulation runs at 4x: 4 s of simulation
    # time (1 s wall) without a command before it is stale, so a loaded machine does not make the
    # reference ramp away while it is measured
    assert p.set_param("command_timeout", 4.0).successful
    p.reset()
    ctl = RosProcess([str(Path(__file__).resolve().parent / "minimal_controller.py"), "--reference", "0.02",
                      "0.02", "0", "0", "--rate", "100"], suite.env, suite.log_dir / "minimal_controller.log")
    try:
        assert ctl.wait_for_output("publishing", 30.0), ctl.output()
        p.wait_until(lambda: np.asarray(p.last("/chassis/wheel_states").steer_reference)[0] == 0.02, 60.0,
                     "the external reference in force")
        t0 = p.sim_time()
        p.wait_sim(t0 + 4.0)
        w = [m for _, m in p.msgs("/chassis/wheel_states") if stamp_to_seconds(m.header.stamp) > t0 + 3.0]
        theta = np.array([np.asarray(m.steer_angle) for m in w]).mean(axis=0)
        ref = np.array([np.asarray(m.steer_reference) for m in w])
        assert np.all(ref == np.array([0.02, 0.02, 0.0, 0.0]))
        cfg = default_config()
        gain = cfg.wheel.K_w / cfg.wheel.k_total  # actuator static gain, ~1; the tyre moment costs more
        assert 0.5 * gain * 0.02 < theta[0] < 1.05 * gain * 0.02
        assert 0.5 * gain * 0.02 < theta[1] < 1.05 * gain * 0.02
        assert abs(theta[2]) < 0.2 * theta[0] and abs(theta[3]) < 0.2 * theta[0]
        assert p.last("/chassis/body_state").yaw_rate > 0.0  # left turn
    finally:
        assert ctl.stop() == 0, ctl.output()
    # commands stop: stale after command_timeout, then the reference ramps to 0 and it is reported

    def stale() -> bool:
        d = p.diag("chassis_sim: steering command")
        return d is not None and d[1]["stale"] == "True"

    def ramped_to_zero() -> bool:
        return bool(np.all(np.asarray(p.last("/chassis/wheel_states").steer_reference) == 0.0))

    # what was received: the reference ramps to 0 (0.02 rad at 0.2 rad/s) after command_timeout of
    # simulation time without commands, and stays there; then the report says so
    p.wait_until(ramped_to_zero, 60.0, "the reference ramped to 0 after the commands stopped")
    p.wait_until(stale, 60.0, "stale command on /diagnostics")
    p.wait_sim(p.sim_time() + 1.0)
    assert ramped_to_zero()
    assert "stale" in suite.procs["chassis_sim"].output()


def test_no_nonfinite_or_diverged_state_was_published(suite: Suite) -> None:
    p = suite.probe
    w = p.msgs("/chassis/wheel_states")
    assert len(w) > 5000
    arr = np.array([np.concatenate([m.steer_angle, m.steer_rate, m.slip_angle, m.lateral_force,
                                    m.steer_reference]) for _, m in w])
    assert np.all(np.isfinite(arr))
    assert np.max(np.abs(arr[:, :4])) <= 1.5
    assert np.max(np.abs(arr[:, 16:20])) <= 0.35
    nes = np.array([np.concatenate([m.stroke, m.stroke_velocity, m.force]) for _, m in p.msgs("/chassis/nes_states")])
    assert np.all(np.isfinite(nes))
    body = np.array([[m.v_y, m.yaw_rate, m.x, m.y, m.heading] for _, m in p.msgs("/chassis/body_state")])
    assert np.all(np.isfinite(body))
    s = _stamps(w)
    assert np.all(np.diff(s) > 0)  # simulation time never went back (reset keeps the time)
    # capped at RTF: over the whole run (tens of seconds of wall time) the delivery delay of the first
    # message is negligible; a loaded machine only makes it slower
    wall = np.array([t for t, _ in w])
    assert (s[-1] - s[0]) / (wall[-1] - wall[0]) < 1.1 * RTF
