"""Parameters as the ROS tools meet them: a running chassis_sim process, a client in this process.

The client does what ``ros2 param set/get/describe`` do (services ``/chassis_sim/set_parameters``,
``get_parameters``, ``describe_parameters``). Checked: every kind of bad value is refused with the
node's own one-line reason (name, value, allowed range with unit), counted in
``parameter_refusals`` on /diagnostics; ``describe`` shows the true range; a rate change takes
effect (messages counted per simulation time, never per wall time); and a property test drives
every parameter of chassis_sim to the ends of its range and the smallest/largest floats inside it
with the node still publishing after each change.
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from shimmy_msgs.msg import WheelStates  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from rosproc import ProbeNode, RosProcess, ros_test_domain  # noqa: E402
from test_ranges_offline import probe_values  # noqa: E402

from shimmy_ros.nodes.convert import stamp_to_seconds  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

TOPICS: dict[str, type] = {"/clock": Clock, "/chassis/wheel_states": WheelStates, "/diagnostics": DiagnosticArray}


class Client(ProbeNode):
    """What `ros2 param` does (ProbeNode), plus raw subscriptions to count messages by their stamps."""

    def __init__(self, target: str = "chassis_sim") -> None:
        # keep-all reliable, as the publisher: nothing is dropped on our side either
        super().__init__("test_param_client", TOPICS,
                         QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE),
                         target=target, service_timeout=30.0)
        self._stamps: dict[str, list[float]] = defaultdict(list)

    def node_time(self) -> float:
        """The node's simulation time now (from the reply of ~/reset, which keeps the time):
        what the client has received may lag behind it."""
        r, t = self.reset_reply()
        assert not math.isnan(t), r.message
        return t

    def stamps(self, name: str) -> np.ndarray:
        """Simulation times of the messages received so far on a topic (decoded once each)."""
        done = self._stamps[name]
        with self.lock:
            new = self.raw[name][len(done):]
        typ = TOPICS[name]
        for _, b in new:
            m = deserialize_message(b, typ)
            done.append(stamp_to_seconds(m.clock if typ is Clock else m.header.stamp))
        return np.array(done)

    def last_diag(self) -> dict[str, str]:
        d = self.diag("chassis_sim: integrator")
        return d[1] if d else {}

    def sim_time(self) -> float:
        s = self.stamps("/chassis/wheel_states")
        return float(s.max()) if s.size else -1.0

    def wait_sim(self, seconds: float, timeout: float = 120.0) -> float:
        """Wait until the state topics advanced by ``seconds`` of simulation time; returns the new time."""
        t0 = self.sim_time()
        self.wait_until(lambda: self.sim_time() >= t0 + seconds, timeout, f"{seconds} s of simulation time")
        return self.sim_time()


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Client, RosProcess]]:
    tmp = tmp_path_factory.mktemp("parameters_ros")
    with ros_test_domain(tmp) as env:
        client = Client()
        # fast mode, free-running, capped: keep-all reliable state topics, so nothing is lost; the
        # checks count messages per simulation time
        proc = RosProcess(["-m", "shimmy_ros.nodes.chassis_sim", "--fast", "--ros-args", "-p", "sync:=free",
                           "-p", "max_real_time_factor:=2.0", "-p", "diagnostics_period:=0.2",
                           "-p", "nes.enabled:=[false,false,false,false]"], env, tmp / "chassis_sim.log")
        try:
            client.wait_until(lambda: client.count("/chassis/wheel_states") > 10 or proc.poll() is not None, 90,
                              "chassis_sim to publish")
            assert proc.poll() is None, proc.output()
            yield client, proc
        finally:
            client.close()  # first: the node's end-of-run flush then waits for no reader of ours
            rc = proc.stop()
            print(proc.output()[-3000:])
            assert rc == 0 and not proc.killed, proc.output()


RANGE_SPEED = "allowed (0, 150] m/s"

# (name, value, the exact reason, or the fragments it must hold)
BAD_VALUES: list[tuple[str, Any, str | tuple[str, ...]]] = [
    ("simulation.speed", "fast", f"simulation.speed = 'fast' is not a number: {RANGE_SPEED}"),
    ("simulation.speed", True, f"simulation.speed = True is not a number: {RANGE_SPEED}"),
    ("simulation.speed", -5.0, f"simulation.speed = -5.0 is out of range: {RANGE_SPEED}"),
    ("simulation.speed", 200, f"simulation.speed = 200.0 is out of range: {RANGE_SPEED}"),
    ("simulation.speed", 0.0, f"simulation.speed = 0.0 is out of range: {RANGE_SPEED}"),  # open bound
    ("simulation.speed", math.nextafter(150.0, math.inf),
     f"simulation.speed = {math.nextafter(150.0, math.inf)!r} is out of range: {RANGE_SPEED}"),
    ("simulation.speed", math.nan, f"simulation.speed = nan is out of range: {RANGE_SPEED}"),
    ("simulation.speed", math.inf, f"simulation.speed = inf is out of range: {RANGE_SPEED}"),
    ("simulation.speed", [20.0, 20.0], f"simulation.speed = [20.0, 20.0] is not a number: {RANGE_SPEED}"),
    ("publish_rate", 0.5, "publish_rate = 0.5 is out of range: allowed [1, 2000] Hz"),
    ("publish_rate", 5e-324, "publish_rate = 5e-324 is out of range: allowed [1, 2000] Hz"),
    ("clock_rate", 1e-300, "clock_rate = 1e-300 is out of range: allowed [1, 2000] Hz"),
    ("wheel.m_w", 31.0, ("wheel.m_w = 31.0", "read-only", "(0, 1000] kg")),
    ("mode", "fast", ("mode = 'fast'", "read-only", "one of 'realtime', 'fast'")),
    ("wait_for_subscribers", 1.5, ("wait_for_subscribers = 1.5 is not an integer", "[0, 100]")),
    ("nes.enabled", [True, False], ("nes.enabled = [True, False] has 2 entries", "4 booleans")),
    ("nes.enabled", [1, 0, 1, 1], ("nes.enabled", "is not a boolean", "4 booleans")),
    ("tyre.mu", "high", ("tyre.mu = 'high' is not a number", "(0, 3]")),
    ("simulation.initial_steer_angle", [0.0, 0.0, 2.0, 0.0],
     ("simulation.initial_steer_angle[2] = 2.0 is out of range", "each in [-1, 1] rad")),
    ("simulation.initial_steer_angle", [0.0, 0.0, 0.0, 0.0],
     ("simulation.initial_steer_angle = [0.0, 0.0, 0.0, 0.0] refused: read-only", "each in [-1, 1] rad")),
    ("no_such_parameter", 1.0, "unknown parameter 'no_such_parameter' for node chassis_sim"),
    ("simulation.sped", 20.0, "unknown parameter 'simulation.sped' for node chassis_sim "
                               "(did you mean 'simulation.speed'?)"),
    ("", 1.0, "parameter name '' is empty: node chassis_sim has no such parameter"),
]


def test_refusals_return_the_nodes_reason_and_are_counted(sim: tuple[Client, RosProcess]) -> None:
    client, _proc = sim
    before = client.get_param("simulation.speed")
    client.wait_until(lambda: "parameter_refusals" in client.last_diag(), 60, "diagnostics")
    n0 = int(client.last_diag()["parameter_refusals"])
    for name, value, want in BAD_VALUES:
        res = client.set_param(name, value) if name else client.set_param_msg(
            ParameterMsg(name="", value=Parameter("x", value=value).get_parameter_value()))
        assert not res.successful, (name, value)
        if isinstance(want, str):
            assert res.reason == want, (name, value)
        else:
            for fragment in want:
                assert fragment in res.reason, (name, value, res.reason)
        assert "\n" not in res.reason
    assert client.get_param("simulation.speed") == before
    # every refusal counted, the unknown names and the empty name included
    want_n = n0 + len(BAD_VALUES)
    client.wait_until(lambda: int(client.last_diag().get("parameter_refusals", -1)) >= want_n, 60, "the refusal count")
    assert int(client.last_diag()["parameter_refusals"]) == want_n
    # an integer for a double is accepted as a double
    res = client.set_param("simulation.speed", 21)
    assert res.successful, res.reason
    assert client.get_param("simulation.speed") == 21.0
    assert client.set_param("simulation.speed", before).successful


def test_describe_shows_the_true_range(sim: tuple[Client, RosProcess]) -> None:
    client, _ = sim
    d = client.describe_param("simulation.speed")
    assert d.additional_constraints == RANGE_SPEED and "[m/s]" in d.description and not d.read_only
    # the rclpy range holds the smallest and largest accepted values (the open bound: next float above 0)
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (5e-324, 150.0)
    d = client.describe_param("wheel.m_w")
    assert d.read_only and d.additional_constraints == "allowed (0, 1000] kg"
    d = client.describe_param("publish_rate")
    assert d.additional_constraints == "allowed [1, 2000] Hz"
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (1.0, 2000.0)
    d = client.describe_param("wait_for_subscribers")
    assert d.read_only and (d.integer_range[0].from_value, d.integer_range[0].to_value) == (0, 100)


def _rate(stamps: np.ndarray, t0: float, t1: float) -> float:
    """Messages per simulation second with stamps in (t0, t1]."""
    n = int(np.count_nonzero((stamps > t0 + 1e-9) & (stamps <= t1 + 1e-9)))
    return n / (t1 - t0)


def test_rate_changes_take_effect(sim: tuple[Client, RosProcess]) -> None:
    client, _ = sim
    steps = [({"clock_rate": 400.0}, 400.0, 200.0), ({"publish_rate": 100.0}, 400.0, 100.0),
             ({"clock_rate": 50.0}, 50.0, 100.0), ({"publish_rate": 200.0, "clock_rate": 200.0}, 200.0, 200.0)]
    for change, clock_hz, state_hz in steps:
        for k, v in change.items():
            res = client.set_param(k, v)
            assert res.successful, res.reason
        t_set = client.node_time() + 0.01  # the change applies from here at the latest
        t_end = t_set + 1.0
        for topic in ("/chassis/wheel_states", "/clock"):
            client.wait_until(lambda topic=topic, t_end=t_end: client.stamps(topic).max() >= t_end, 120,
                        f"{topic} up to {t_end}")
        clk, st = client.stamps("/clock"), client.stamps("/chassis/wheel_states")
        assert _rate(clk, t_set, t_end) == pytest.approx(clock_hz, abs=1.5 / (t_end - t_set)), change
        assert _rate(st, t_set, t_end) == pytest.approx(state_hz, abs=1.5 / (t_end - t_set)), change
    # no gap in simulation time across all the changes: consecutive /clock stamps at most one
    # (largest) period apart
    clk = np.unique(client.stamps("/clock"))
    assert np.diff(clk).max() <= 1.0 / 50.0 + 1e-9


# -- property test: every runtime parameter to the ends of its range --------------------------
_probe_values = probe_values


def test_every_runtime_parameter_at_the_ends_of_its_range(sim: tuple[Client, RosProcess]) -> None:
    """Fixed seed. Each value is accepted (or refused with the node's range message when a
    cross-field rule forbids it) and the node still publishes afterwards; then the default is back."""
    from shimmy_ros.nodes.chassis_sim import ALL_SPECS

    client, proc = sim
    rng = np.random.default_rng(20261216)
    n_set = 0
    for spec in ALL_SPECS:
        if not spec.runtime:
            continue
        default = client.get_param(spec.key)
        for value in _probe_values(spec, rng):
            res = client.set_param(spec.key, value)
            if not res.successful:  # only a cross-field rule may refuse a value inside the range
                assert ("1/simulation.dt" in res.reason and spec.key in ("publish_rate", "clock_rate")) or \
                    ("too small a cap" in res.reason and spec.key == "max_real_time_factor"), \
                    (spec.key, value, res.reason)
            n_set += 1
            n0 = client.count("/chassis/wheel_states")
            client.wait_until(lambda n0=n0: client.count("/chassis/wheel_states") > n0 + 1 or proc.poll() is not None,
                        60, f"a state after {spec.key} = {value!r}")
            assert proc.poll() is None, (spec.key, value, proc.output()[-2000:])
        res = client.set_param(spec.key, default)
        assert res.successful, (spec.key, res.reason)
    assert n_set > 60
    assert "Traceback" not in proc.output()
