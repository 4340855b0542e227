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
"""

from __future__ import annotations

import fcntl
import itertools
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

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
