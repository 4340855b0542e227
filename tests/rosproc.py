"""Helpers for tests that run ROS 2 code in separate processes.

- `reserve_domain_id()`: a ROS_DOMAIN_ID in 1..101 that no other test on this host holds at the
  same time (an flock'ed file per id in the temp dir), so parallel pytest runs do not see each
  other's nodes.
- `ros_subprocess_env()`: the environment for such a process (domain id, localhost discovery,
  a private ROS log directory, unbuffered output).
- `RosProcess`: starts `scripts/ros-python ARGS` (which sources scripts/env.sh, so the child
  finds rclpy and shimmy_msgs even where pytest itself was started without it) under the
  project's process supervisor (`shimmy_ros.supervisor.Child`), keeps its output in a file, and
  stops it with the supervisor's escalation SIGINT → SIGTERM → SIGKILL.
- `use_ros_env()` / `ros_test_domain()`: the same domain, discovery range and log directory for
  the test process itself, so that an rclpy Context it creates talks to those processes only.
- `ProbeNode`: a node of the test process on its own spin thread that records topics and does
  what `ros2 param set/get/describe` do (the parameter services of one node).

rclpy is imported only where a `ProbeNode` is made, so this module loads without ROS.
"""

from __future__ import annotations

import contextlib
import fcntl
import itertools
import math
import os
import re
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import pytest

from shimmy_ros.supervisor import Child, Escalation

ROOT = Path(__file__).resolve().parents[1]
ROS_PYTHON = ROOT / "scripts" / "ros-python"

DOMAIN_MIN = 1
DOMAIN_MAX = 101  # highest id that is safe on Linux with the default ephemeral port range

_counter = itertools.count()


class DomainIdLease:
    """An exclusive claim on one ROS_DOMAIN_ID, held until `release()`."""

    def __init__(self, domain_id: int, lock_file: IO[bytes]) -> None:
        self.domain_id = domain_id
        self._lock_file: IO[bytes] | None = lock_file

    def release(self) -> None:
        if self._lock_file is not None:
            fcntl.flock(self._lock_file, fcntl.LOCK_UN)
            self._lock_file.close()
            self._lock_file = None


def reserve_domain_id(lock_dir: Path | None = None) -> DomainIdLease:
    """Claim a domain id in DOMAIN_MIN..DOMAIN_MAX not claimed by any other live process.

    The search starts at a point derived from the pid and a per-process counter (so concurrent
    runs start apart) and takes the first id whose lock file can be flock'ed; the lock goes away
    with the process, also when it is killed.
    """
    lock_dir = lock_dir or Path(tempfile.gettempdir()) / "shimmy_ros_domain_ids"
    lock_dir.mkdir(parents=True, exist_ok=True)
    span = DOMAIN_MAX - DOMAIN_MIN + 1
    start = (os.getpid() * 7 + next(_counter) * 13) % span
    for offset in range(span):
        domain_id = DOMAIN_MIN + (start + offset) % span
        lock_file = open(lock_dir / f"{domain_id}.lock", "wb")  # held by the lease
        try:
            fcntl.flock(lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock_file.close()
            continue
        return DomainIdLease(domain_id, lock_file)
    raise RuntimeError(f"all ROS domain ids {DOMAIN_MIN}..{DOMAIN_MAX} are in use by other tests")


def ros_subprocess_env(domain_id: int, log_dir: Path, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a ROS process of one test: its own domain, discovery on this host only."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; conflicts with the discovery range
    env["ROS_LOG_DIR"] = str(log_dir)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


class RosProcess(Child):
    """A Python process started through scripts/ros-python, supervised by
    :class:`shimmy_ros.supervisor.Child`; use as a context manager.

    stdout and stderr go (merged) to `log_path`; `output()` reads it. Leaving the `with` block
    stops the process if it is still running with the supervisor's escalation: SIGINT, then
    SIGTERM after `stop_timeout` s, then SIGKILL after as long again.
    """

    def __init__(
        self,
        args: Sequence[str],
        env: Mapping[str, str],
        log_path: Path,
        *,
        cwd: Path = ROOT,
        stop_timeout: float = 10.0,
    ) -> None:
        self.stop_timeout = stop_timeout
        super().__init__(Path(log_path).stem, [str(ROS_PYTHON), *args], env=env, cwd=cwd, log_path=Path(log_path),
                         new_session=False, escalation=self._escalation(stop_timeout))

    @staticmethod
    def _escalation(timeout: float) -> Escalation:
        return Escalation(interrupt=timeout, terminate=timeout, kill=10.0)

    @property
    def killed(self) -> bool:
        """Whether the stop needed SIGTERM or SIGKILL."""
        return self.forced

    def stop(self, timeout: float | None = None) -> int:  # type: ignore[override]
        """Stop the process (SIGINT, SIGTERM, SIGKILL, `timeout` s apart). Returns the exit status;
        a process that already ended keeps its code."""
        return super().stop(self._escalation(self.stop_timeout if timeout is None else timeout))

    def __enter__(self) -> RosProcess:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()


def use_ros_env(mp: pytest.MonkeyPatch, env: Mapping[str, str]) -> None:
    """Give this process the ROS domain id, discovery range and log directory of `env` (from
    `ros_subprocess_env`) until `mp` is undone: an rclpy Context created meanwhile talks to the
    test's subprocesses and to nothing else."""
    for key in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR"):
        mp.setenv(key, env[key])
    mp.delenv("ROS_STATIC_PEERS", raising=False)
    mp.delenv("ROS_LOCALHOST_ONLY", raising=False)


@contextlib.contextmanager
def ros_test_domain(log_dir: Path) -> Iterator[dict[str, str]]:
    """For a module-scoped fixture (the function-scoped one is conftest's `ros_env`): a domain id
    held for the block, the environment for the block's ROS subprocesses, and the same settings
    in this process's environment (`use_ros_env`) for the block."""
    lease = reserve_domain_id()
    try:
        env = ros_subprocess_env(lease.domain_id, log_dir)
        with pytest.MonkeyPatch.context() as mp:
            use_ros_env(mp, env)
            yield env
    finally:
        lease.release()


_REPLY_TIME = re.compile(r"at t = ([0-9.]+) s")


def reply_time(message: str) -> float:
    """The simulation time a chassis_sim service reply names ('... at t = 1.234 s ...'), NaN if none."""
    m = _REPLY_TIME.search(message)
    return float(m.group(1)) if m else math.nan


class ProbeNode:
    """A node of the test process in its own rclpy Context, spun on a background thread.

    - records every message of `topics` (name -> type) raw, with its arrival time (`raw`,
      `count`), deserialized on demand and once each (`msgs`, `last`), and the latest status of a
      name on /diagnostics (`diag`);
    - calls the services of node `target` (`call`): ~/reset (`reset_reply`), further ones given in
      `services` (key -> (type, name)), and its parameter services, as `ros2 param set/get/describe`
      do (`set_param`, `set_params`, `set_param_msg`, `get_param`, `describe_param`);
    - `wait_until(pred, timeout, what)`: a hang guard, never a timing check.

    Make it once this process's environment names the test's domain (`ros_test_domain`);
    `close()` shuts it down. A subclass adds entities or nodes in `_setup` (before spinning).
    """

    def __init__(self, name: str, topics: Mapping[str, type], qos: Any, *, target: str = "chassis_sim",
                 services: Mapping[str, tuple[type, str]] | None = None, service_timeout: float = 10.0) -> None:
        import rclpy
        from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from std_srvs.srv import Trigger

        self.topics = dict(topics)
        self.service_timeout = service_timeout
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node(name, context=self.ctx)
        self.lock = threading.Lock()
        self.raw: dict[str, list[tuple[float, bytes]]] = defaultdict(list)
        self._decoded: dict[str, list[tuple[float, Any]]] = defaultdict(list)
        for topic, typ in self.topics.items():
            self.node.create_subscription(typ, topic, self._store(topic), qos, raw=True)
        wanted = {"set": (SetParameters, f"/{target}/set_parameters"),
                  "get": (GetParameters, f"/{target}/get_parameters"),
                  "describe": (DescribeParameters, f"/{target}/describe_parameters"),
                  "reset": (Trigger, f"/{target}/reset"), **(services or {})}
        self.clients: dict[str, Any] = {key: self.node.create_client(typ, srv) for key, (typ, srv) in wanted.items()}
        self.nodes = [self.node, *self._setup()]
        self.ex = SingleThreadedExecutor(context=self.ctx)
        for n in self.nodes:
            self.ex.add_node(n)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _setup(self) -> list[Any]:
        """Further publishers etc. on `self.node`, or further nodes (returned) to spin with it."""
        return []

    def _store(self, topic: str) -> Callable[[bytes], None]:
        def cb(data: bytes) -> None:
            with self.lock:
                self.raw[topic].append((time.monotonic(), data))
        return cb

    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self._stop = True
        self.thread.join(timeout=5.0)
        self.ex.shutdown(timeout_sec=1.0)
        for n in self.nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=self.ctx)

    # -- what arrived ---------------------------------------------------------------------------
    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.raw[topic])

    def msgs(self, topic: str) -> list[tuple[float, Any]]:
        """(arrival time, message) of every message so far (deserialized once, cached)."""
        from rclpy.serialization import deserialize_message

        with self.lock:
            new = self.raw[topic][len(self._decoded[topic]):]
        self._decoded[topic].extend((t, deserialize_message(b, self.topics[topic])) for t, b in new)
        return list(self._decoded[topic])

    def last(self, topic: str) -> Any:
        m = self.msgs(topic)
        return m[-1][1] if m else None

    def diag(self, name: str) -> tuple[Any, dict[str, str]] | None:
        """The latest status called `name` on /diagnostics and its key/values, None before one."""
        for _, arr in reversed(self.msgs("/diagnostics")):
            for st in arr.status:
                if st.name == name:
                    return st, {kv.key: kv.value for kv in st.values}
        return None

    def wait_until(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() >= deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.02)

    # -- services ---------------------------------------------------------------------------------
    def call(self, key: str, request: Any, timeout: float | None = None) -> Any:
        timeout = self.service_timeout if timeout is None else timeout
        cli = self.clients[key]
        assert cli.wait_for_service(timeout_sec=timeout), f"service {cli.srv_name} not available"
        fut = cli.call_async(request)
        self.wait_until(fut.done, timeout, f"response of {cli.srv_name}")
        return fut.result()

    def reset_reply(self) -> tuple[Any, float]:
        """Call the target's ~/reset: the response and the simulation time it names (NaN if none)."""
        from std_srvs.srv import Trigger

        r = self.call("reset", Trigger.Request())
        return r, reply_time(r.message)

    def set_param_msgs(self, msgs: Sequence[Any]) -> list[Any]:
        """`ros2 param set` with rcl_interfaces/Parameter messages: one SetParameters call, its results."""
        from rcl_interfaces.srv import SetParameters

        return list(self.call("set", SetParameters.Request(parameters=list(msgs))).results)

    def set_param_msg(self, msg: Any) -> Any:
        return self.set_param_msgs([msg])[0]

    def set_param(self, name: str, value: Any) -> Any:
        from rclpy.parameter import Parameter

        return self.set_param_msg(Parameter(name, value=value).to_parameter_msg())

    def set_params(self, **values: Any) -> list[Any]:
        """Several parameters in one call; `__` in a keyword stands for `.` (nes__enabled)."""
        from rclpy.parameter import Parameter

        return self.set_param_msgs([Parameter(k.replace("__", "."), value=v).to_parameter_msg()
                                    for k, v in values.items()])

    def get_param(self, name: str) -> Any:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        return parameter_value_to_python(self.call("get", GetParameters.Request(names=[name])).values[0])

    def describe_param(self, name: str) -> Any:
        from rcl_interfaces.srv import DescribeParameters

        return self.call("describe", DescribeParameters.Request(names=[name])).descriptors[0]
