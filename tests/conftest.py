"""Shared fixtures for the ROS tests.

Run the tests with the project environment:  source scripts/env.sh && pytest
(in-process rclpy needs LD_LIBRARY_PATH from env.sh; subprocesses get it from scripts/ros-python).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rosproc import RosProcess, reserve_domain_id, ros_subprocess_env, use_ros_env  # noqa: E402


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """A ROS_DOMAIN_ID (1..101) held exclusively by this test among all tests on this host."""
    lease = reserve_domain_id()
    try:
        yield lease.domain_id
    finally:
        lease.release()


@pytest.fixture
def ros_env(ros_domain_id: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """Environment dict for ROS subprocesses of this test (its own domain, localhost discovery).

    The test process itself gets the same ROS_DOMAIN_ID, discovery range and log directory, so
    an in-test rclpy Context talks to the subprocesses and to nothing else.
    """
    log_dir = tmp_path / "ros_log"
    log_dir.mkdir()
    env = ros_subprocess_env(ros_domain_id, log_dir)
    use_ros_env(monkeypatch, env)
    return env


@pytest.fixture
def ctx(ros_env: dict[str, str]) -> Iterator[Any]:
    """A private rclpy Context, initialised in this test's own ROS domain (`ros_env`) and shut down
    when the test ends: node classes built with `context=ctx` run in this process, talking to
    nothing outside the test."""
    import rclpy
    from rclpy.context import Context

    c = Context()
    rclpy.init(context=c)
    try:
        yield c
    finally:
        rclpy.try_shutdown(context=c)


@pytest.fixture
def start_ros_python(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Callable[..., RosProcess]]:
    """Factory: start_ros_python(args, name=..., stop_timeout=...) -> RosProcess.

    Every process started through it is stopped (SIGINT, then SIGKILL) when the test ends.
    """
    started: list[RosProcess] = []

    def start(args: Sequence[str], *, name: str = "proc", stop_timeout: float = 10.0) -> RosProcess:
        proc = RosProcess(args, ros_env, tmp_path / f"{name}-{len(started)}.log", stop_timeout=stop_timeout)
        started.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in reversed(started):
            proc.stop()
