"""One process supervisor: start child processes, pump their output, wait for readiness, stop
them in order with one escalation policy, collect their exit statuses.

Used by ``bringup`` (the node suite), ``shimmy run-experiment`` (:mod:`shimmy_ros.experiments`) and
the tests (``tests/rosproc.py``). Standard library only (no ROS, no numpy), so it can also
supervise processes that are not ROS nodes.

Output: each child's stdout and stderr (merged) are read line by line by a thread and, as
configured per child, written to a stream with a ``[name            ]`` prefix (``echo``), copied
to a log file (``log_path``), kept as the last ``tail_lines`` lines (``Child.tail()``) and handed to
a callback (``on_line``).

Stopping (:meth:`Child.stop`, :meth:`Supervisor.stop`): the documented escalation is

1. ``SIGINT`` (a ROS node's normal shutdown: it finishes its work, e.g. the recorder its bag),
   then wait up to ``Escalation.interrupt`` seconds (default 10);
2. ``SIGTERM``, then wait up to ``Escalation.terminate`` seconds (default 5);
3. ``SIGKILL``, then wait up to ``Escalation.kill`` seconds (default 10; a process survives
   SIGKILL only when stuck in the kernel).

A child that needed step 2 or 3 is marked ``forced``. Children run in their own session (process
group) by default, so a Ctrl-C in the terminal reaches them only through this ordered stop.

Exit statuses: :attr:`Child.returncode` is the raw ``Popen`` code (negative ``-N`` when the process
was ended by signal N); :func:`describe_status` words it ("exited with status 2",
"killed by SIGKILL").
"""

from __future__ import annotations

import collections
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

__all__ = ["Child", "Escalation", "Supervisor", "child_env", "describe_status", "python_module"]


@dataclass(frozen=True)
class Escalation:
    """Seconds to wait after SIGINT, after SIGTERM and after SIGKILL (module docstring)."""

    interrupt: float = 10.0
    terminate: float = 5.0
    kill: float = 10.0

    def steps(self) -> tuple[tuple[signal.Signals, float], ...]:
        return ((signal.SIGINT, self.interrupt), (signal.SIGTERM, self.terminate), (signal.SIGKILL, self.kill))


def describe_status(returncode: int | None) -> str:
    """'exited with status N', 'killed by SIGKILL' or 'still running'."""
    if returncode is None:
        return "still running"
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return f"killed by {name}"
    return f"exited with status {returncode}"


class Child:
    """One supervised process (started by :meth:`Supervisor.start` or directly)."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        *,
        env: Mapping[str, str] | None = None,
        cwd: str | Path | None = None,
        echo: Callable[[str, str], None] | None = None,
        log_path: Path | None = None,
        on_line: Callable[[str], None] | None = None,
        new_session: bool = True,
        tail_lines: int = 200,
        escalation: Escalation = Escalation(),
        say: Callable[[str], None] | None = None,
    ) -> None:
        self.name = name
        self.argv = [str(a) for a in argv]
        self.log_path = log_path
        self.escalation = escalation
        self.forced = False  # needed SIGTERM or SIGKILL to stop
        self.signals_sent: list[str] = []
        self._echo = echo
        self._on_line = on_line
        self._say = say
        self._lines: collections.deque[str] = collections.deque(maxlen=tail_lines)
        self._log: IO[str] | None = None
        if log_path is not None:
            self._log = open(log_path, "w", encoding="utf-8", errors="replace")  # closed by the pump
            self._log.write("$ " + " ".join(self.argv) + "\n")
            self._log.flush()
        self.proc: subprocess.Popen[bytes] = subprocess.Popen(
            self.argv, env=None if env is None else dict(env), cwd=None if cwd is None else str(cwd),
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=new_session)
        self._pump_thread = threading.Thread(target=self._pump, name=f"pump-{name}", daemon=True)
        self._pump_thread.start()

    # -- output ------------------------------------------------------------------------------
    def _pump(self) -> None:
        assert self.proc.stdout is not None
        try:
            for raw in iter(self.proc.stdout.readline, b""):
                line = raw.decode(errors="replace").rstrip("\n")
                self._lines.append(line)
                if self._log is not None:
                    self._log.write(line + "\n")
                    self._log.flush()
                if self._echo is not None:
                    self._echo(self.name, line)
                if self._on_line is not None:
                    self._on_line(line)
        finally:
            self.proc.stdout.close()

    def _close_log(self, note: str | None = None) -> None:
        self._pump_thread.join(timeout=5.0)
        if self._log is not None and not self._log.closed:
            if note:
                self._log.write(note + "\n")
            self._log.close()

    def tail(self, n: int = 15) -> str:
        """The last ``n`` output lines."""
        return "\n".join(list(self._lines)[-n:])

    def output(self) -> str:
        """All output so far: the log file if there is one, else the kept tail."""
        if self.log_path is not None:
            if self._log is not None and not self._log.closed:
                self._log.flush()
            return self.log_path.read_text(errors="replace")
        return "\n".join(self._lines)

    def wait_for_output(self, text: str, timeout: float) -> bool:
        """Readiness: wait until ``text`` appears in an output line (False on timeout or exit)."""
        deadline = time.monotonic() + timeout
        while True:
            if any(text in line for line in list(self._lines)):
                return True
            if self.proc.poll() is not None:
                self._pump_thread.join(timeout=2.0)
                return any(text in line for line in list(self._lines))
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)

    # -- state -------------------------------------------------------------------------------
    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        return self.proc.returncode

    def poll(self) -> int | None:
        return self.proc.poll()

    def wait(self, timeout: float | None = None) -> int | None:
        """Exit status after waiting up to ``timeout`` s (None: still running)."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def send_signal(self, sig: int) -> bool:
        """Send ``sig`` if the process is still running (False if it had ended)."""
        if self.proc.poll() is not None:
            return False
        try:
            self.proc.send_signal(sig)
        except ProcessLookupError:
            return False
        self.signals_sent.append(signal.Signals(sig).name)
        return True

    def stop(self, escalation: Escalation | None = None) -> int:
        """Stop with SIGINT → SIGTERM → SIGKILL (module docstring); returns the exit status.
        A process that already ended keeps its status."""
        esc = escalation or self.escalation
        for i, (sig, wait_s) in enumerate(esc.steps()):
            if self.proc.poll() is not None:
                break
            if i > 0:
                self.forced = True
                if self._say is not None:
                    self._say(f"{self.name} did not stop within {esc.steps()[i - 1][1]:g} s: {sig.name}")
            elif self._say is not None:
                self._say(f"stopping {self.name} (SIGINT)")
            if self.send_signal(sig) and self.wait(wait_s) is not None:
                break
        rc = self.proc.wait() if self.proc.poll() is None else self.proc.returncode
        self._close_log(f"[supervisor] {self.name} {describe_status(rc)}")
        return rc

    def status_text(self) -> str:
        return describe_status(self.returncode) + (" (forced)" if self.forced else "")


class Supervisor:
    """Children started in order, their output prefixed on ``out``, an ordered stop.

    ``name`` prefixes the supervisor's own lines (``[bringup         ] started chassis_sim``).
    """

    def __init__(self, name: str = "supervisor", out: IO[str] | None = None, width: int = 16,
                 escalation: Escalation = Escalation(), quiet: bool = False) -> None:
        self.name = name
        self.out = sys.stdout if out is None else out
        self.width = width
        self.escalation = escalation
        self.quiet = quiet
        self.children: list[Child] = []
        self._reported: set[str] = set()
        self._lock = threading.Lock()

    def say(self, line: str, name: str | None = None) -> None:
        """A prefixed line on ``out`` (thread-safe)."""
        if self.quiet and name is None:
            return
        with self._lock:
            self.out.write(f"[{(name or self.name):<{self.width}}] {line}\n")
            self.out.flush()

    def _echo(self, name: str, line: str) -> None:
        with self._lock:
            self.out.write(f"[{name:<{self.width}}] {line}\n")
            self.out.flush()

    def start(self, name: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
              cwd: str | Path | None = None, echo: bool = True, log_path: Path | None = None,
              on_line: Callable[[str], None] | None = None, new_session: bool = True) -> Child:
        """Start one child (after those started before: start order = call order)."""
        child = Child(name, argv, env=env, cwd=cwd, echo=self._echo if echo else None, log_path=log_path,
                      on_line=on_line, new_session=new_session, escalation=self.escalation, say=self.say)
        self.children.append(child)
        self.say(f"started {name} (pid {child.pid})")
        return child

    def get(self, name: str) -> Child | None:
        return next((c for c in self.children if c.name == name), None)

    def poll(self) -> Child | None:
        """The first child that has ended, if any (each is reported once)."""
        for c in self.children:
            if c.poll() is not None and c.name not in self._reported:
                self._reported.add(c.name)
                return c
        return None

    def stop(self, order: Iterable[str] = (), drain_after: Mapping[str, float] | None = None) -> dict[str, int]:
        """Stop every child: those named in ``order`` first, in that order, then the rest in reverse
        start order. ``drain_after[name]`` seconds are waited after stopping ``name`` (if another
        child is still running), e.g. for the messages in flight after the data source has ended.
        Returns {name: exit status} and reports each status."""
        names = list(order)
        ranked = sorted(self.children, key=lambda c: names.index(c.name) if c.name in names
                        else len(names) + (len(self.children) - self.children.index(c)))
        drain = dict(drain_after or {})
        for i, c in enumerate(ranked):
            c.stop()
            wait_s = drain.pop(c.name, 0.0)
            if wait_s > 0 and any(o.poll() is None for o in ranked[i + 1:]):
                time.sleep(wait_s)
        for c in ranked:
            self.say(f"{c.name} {c.status_text()}")
        return {c.name: c.returncode if c.returncode is not None else -1 for c in ranked}


def python_module(module: str, *args: str) -> list[str]:
    """argv that runs ``python -m module args`` with this interpreter."""
    return [sys.executable, "-m", module, *args]


def child_env(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """The current environment with unbuffered Python output (so prefixed lines come in order)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.update(extra or {})
    return env
