"""The life of a node process: signals, arguments, rclpy init, spin, shutdown, exit status.

Every node's ``main`` is ``lifecycle.run_node(prog, argv, parser, make_node, loop)``:

1. SIGINT/SIGTERM handlers are installed first — when the process is a node process (``python -m
   shimmy_ros.nodes.<node>`` or a console script), already by ``import shimmy_ros.nodes``, i.e.
   before rclpy, numpy, numba and the node module are imported (:func:`install_early`). A handler
   only records the signal (:class:`StopFlag`); rclpy's own handlers are not installed, so no
   ``KeyboardInterrupt`` can interrupt a callback or the shutdown half-way. A signal at any moment
   therefore ends the process cleanly: before the node exists the start-up is skipped, during the
   node's loop the loop ends at its next check (every loop checks the flag at least every 0.1 s of
   wall time), while finishing it is ignored.
2. The command line: ROS arguments (``--ros-args ...``) are split off, the node's options parsed.
3. ``rclpy.init`` without rclpy's signal handlers; the node is built (parameters validated).
4. ``loop(node, executor, stop)`` runs (default: spin until stopped); then the node's ``close()``
   (if any), ``destroy_node``, executor and rclpy shutdown — always, in ``finally``.

Exit status (the same for every node, the recorder and the experiment runner):

====  =====================================================================================
code  meaning
====  =====================================================================================
0     done (duration reached, experiment finished) or stopped by SIGINT/SIGTERM — also when a
      second signal arrives while finishing; ``--help``
1     runtime failure (an error while running; the message and the traceback are printed)
2     bad arguments or parameters: unknown option, bad ``--ros-args``/params file, a value out of
      its range, an unknown parameter name — one line ``<prog>: error: ...``, no traceback
====  =====================================================================================

A ``loop`` may return another code (e.g. the experiment runner's 1 for a failed experiment).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from types import FrameType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the heavy imports happen in run_node, after the handlers are installed
    import argparse

    from rclpy.executors import Executor
    from rclpy.node import Node

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

# Programs whose process installs the handlers at ``import shimmy_ros.nodes``.
NODE_PROGRAMS = ("chassis_sim", "shimmy_estimator", "steer_by_wire", "recorder", "experiment_runner")


class StopFlag:
    """SIGINT/SIGTERM set ``requested`` (the first signal's number); later signals are counted only.

    ``bool(flag)`` is True once a signal arrived. One flag per process (:func:`install`)."""

    def __init__(self) -> None:
        self.requested = 0
        self.count = 0
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, _frame: FrameType | None) -> None:
        self.count += 1
        if not self.requested:
            self.requested = signum

    def install(self) -> StopFlag:
        if not self._old:
            self._old = {s: signal.signal(s, self._handler) for s in STOP_SIGNALS}
            # A launcher may start the process with these signals blocked (see
            # blocked_stop_signals): one sent before this moment is pending and arrives now.
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        return self

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}

    @property
    def installed(self) -> bool:
        return bool(self._old)

    @property
    def name(self) -> str:
        return signal.Signals(self.requested).name if self.requested else ""

    def __bool__(self) -> bool:
        return bool(self.requested)


_FLAG: StopFlag | None = None
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def blocked_stop_signals() -> Iterator[None]:
    """Block SIGINT/SIGTERM in the calling thread while the body starts child processes.

    A child inherits the signal mask: a stop signal sent to it before its interpreter has run
    :func:`install` (Python's start-up takes 0.05-0.3 s, during which a SIGTERM would kill it
    and a SIGINT raise KeyboardInterrupt) stays pending and is delivered to the StopFlag once
    the handlers are in place. Signals to this process in the meantime are delivered on exit."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def install() -> StopFlag:
    """The process's stop flag, its handlers installed (idempotent). Main thread only."""
    global _FLAG
    if _FLAG is None:
        _FLAG = StopFlag()
    return _FLAG.install()


def is_node_process(argv: Sequence[str] | None = None) -> bool:
    """True when this interpreter runs one of :data:`NODE_PROGRAMS` (``-m shimmy_ros.nodes.X`` or
    the console script X)."""
    args = list(getattr(sys, "orig_argv", sys.argv) if argv is None else argv)
    for i, a in enumerate(args[:-1]):
        if a == "-m":
            mod = args[i + 1]
            return mod.startswith("shimmy_ros.nodes.") and mod.rsplit(".", 1)[1] in NODE_PROGRAMS
    return any(os.path.basename(a) in NODE_PROGRAMS for a in args[:2])


def install_early() -> None:
    """Install the handlers now if this is a node process (called by ``shimmy_ros/nodes/__init__``)."""
    if is_node_process():
        import threading

        if threading.current_thread() is threading.main_thread():
            install()


def _rcl_message(err: BaseException) -> str:
    """rcl error text without its C source locations (``, at /project/src/...``), one line."""
    return " ".join(str(err).split(", at /")[0].split())


def _stopped(prog: str, stop: StopFlag, rc: int) -> int:
    if stop:
        print(f"{prog}: stopped by signal {stop.name}", flush=True)
    return rc


def usage_error(prog: str, message: str) -> int:
    """Print the one-line message of a bad argument/parameter; returns :data:`EXIT_USAGE`."""
    print(f"{prog}: error: {' '.join(message.split())}", file=sys.stderr, flush=True)
    return EXIT_USAGE


def spin_ready(executor: Executor, limit: int = 1000) -> int:
    """Run every callback that is ready now (no waiting), at most ``limit``; returns how many ran."""
    from rclpy.executors import ConditionReachedException, ShutdownException, TimeoutException

    n = 0
    while n < limit:
        try:
            handler, _entity, _node = executor.wait_for_ready_callbacks(timeout_sec=0.0)
        except (TimeoutException, ShutdownException, ConditionReachedException):
            break
        handler()
        exc = handler.exception()
        if exc is not None:
            raise exc
        n += 1
    return n


def run_node(prog: str, argv: Sequence[str] | None, parser: argparse.ArgumentParser,
             make_node: Callable[[argparse.Namespace], Node],
             loop: Callable[[Any, Executor, StopFlag], int] | None = None, *,
             start_when_stopped: bool = False) -> int:
    """The common ``main`` (see the module docstring for the steps and the exit status).

    ``start_when_stopped``: build the node even when a signal arrived during the start-up (the
    loop is still skipped), for a node whose ``close()`` leaves a result, e.g. the recorder's
    empty but valid bag.

    When it returns, SIGINT and SIGTERM are ignored in a node process: the interpreter's finalisation (DDS teardown
    included) resets Python-level handlers to the defaults, and a late second signal would then
    turn a clean exit into 130/143."""
    try:
        return _run_node(prog, argv, parser, make_node, loop, start_when_stopped)
    finally:
        if is_node_process():
            for s in (signal.SIGINT, signal.SIGTERM):
                signal.signal(s, signal.SIG_IGN)
        elif _FLAG is not None:  # run in another program (a test): its handlers come back
            _FLAG.restore()


def _run_node(prog: str, argv: Sequence[str] | None, parser: argparse.ArgumentParser,
              make_node: Callable[[argparse.Namespace], Node],
              loop: Callable[[Any, Executor, StopFlag], int] | None, start_when_stopped: bool) -> int:
    stop = install()
    if stop and not start_when_stopped:
        return _stopped(prog, stop, EXIT_OK)
    args_list = list(sys.argv[1:] if argv is None else argv)

    import rclpy
    import rclpy.utilities
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from shimmy_ros.core.errors import ConfigError

    try:
        user = rclpy.utilities.remove_ros_args(args=[prog, *args_list])[1:]
    except Exception as err:  # rcl: bad --ros-args, unreadable or invalid params file
        return usage_error(prog, f"invalid ROS arguments: {_rcl_message(err)}")
    try:
        args = parser.parse_args([a for a in user if a != "--"])
    except SystemExit as ex:  # --help (0) or a bad option (2, argparse printed the line)
        return ex.code if isinstance(ex.code, int) else EXIT_USAGE
    if stop and not start_when_stopped:
        return _stopped(prog, stop, EXIT_OK)
    try:
        rclpy.init(args=[prog, *args_list], signal_handler_options=SignalHandlerOptions.NO)
    except Exception as err:
        return usage_error(prog, f"cannot initialise ROS: {_rcl_message(err)}")
    executor = SingleThreadedExecutor()
    node: Node | None = None
    rc = EXIT_OK
    try:
        if not stop or start_when_stopped:  # a signal during the start-up skips the rest of it
            node = make_node(args)
            executor.add_node(node)
        if node is not None and not stop:
            if loop is not None:
                rc = loop(node, executor, stop)
            else:
                while rclpy.ok() and not stop:
                    executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as err:
        rc = usage_error(prog, str(err))
    except Exception as err:  # noqa: BLE001 - reported, exit status 1
        from rclpy.exceptions import InvalidParameterValueException, ParameterException

        if node is None and isinstance(err, (ParameterException, InvalidParameterValueException)):
            rc = usage_error(prog, f"bad parameter: {_rcl_message(err)}")
        else:
            rc = _failure(prog, err)
    # The finish: a signal from here on is only counted by the StopFlag, so it runs to its end.
    try:
        if node is not None:
            closer = getattr(node, "close", None)
            if callable(closer):
                closer()
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
    except Exception as err:  # noqa: BLE001
        rc = _failure(prog, err)
    finally:
        rclpy.try_shutdown()
    return _stopped(prog, stop, rc)


def _failure(prog: str, err: BaseException) -> int:
    print(f"{prog}: error: {type(err).__name__}: {err}", file=sys.stderr, flush=True)
    traceback.print_exc()
    return EXIT_FAILURE
