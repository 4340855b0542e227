"""ROS parameters from the core schema, and the start-up/shutdown plumbing shared by the nodes.

:class:`NodeParameters` declares one ROS parameter per :class:`~shimmy_ros.core.params.ParamSpec`
(the model's ``SCHEMA`` and each node's own specs) with a ``ParameterDescriptor``: description
with the unit, ``additional_constraints`` with the allowed range, a ``FloatingPointRange`` with the
SI bounds for numbers, ``read_only`` for keys that are not ``runtime``. Changes are validated
without side effects in the on-set callback by building the new configuration through the core
(the node's ``validate`` function, e.g. ``Config.replace``); a refusal returns
``SetParametersResult(successful=False, reason=<ConfigError text naming parameter, value and
range>)`` and the node keeps its values. Accepted changes are applied in the post-set callback.

Two refusals do not come from the core: rclpy itself checks the descriptor before any callback,
so a value outside the closed ``FloatingPointRange`` is refused with rclpy's reason (``Parameter
simulation.speed out of range Min: 0.0, Max: 150.0, value: 200.0``), and a read-only parameter
with ``Trying to set a read-only parameter: <name>.``. Both name the parameter and the value or
rule. So that every refusal is logged and counted (``refusals``, ``last_refusal``), the pre-set
callback, which rclpy runs before its own checks, does the same validation and logs. Integers given
for floating-point parameters (``speed: 20``, ``ros2 param set ... 20``) are converted to floats
there.

Start-up: the overrides (params file, ``-p``, command-line options) are validated through the core
before anything is declared; a bad value, an unknown key (with a "did you mean" hint) or a bad
params file stops the node with the message and exit status 2, not a traceback.
"""

from __future__ import annotations

import argparse
import difflib
import math
import signal
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import FrameType
from typing import Any

import rclpy
import rclpy.utilities
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.executors import (
    ConditionReachedException,
    Executor,
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.params import ParamSpec

# Parameters every rclpy node may receive that are not ours.
ROS_STANDARD = ("use_sim_time", "start_type_description_service", "start_parameter_event_publisher")
ROS_STANDARD_PREFIXES = ("qos_overrides.",)


def node_spec(key: str, default: Any, unit: str, description: str, lo: float | None = None,
              hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False, kind: str = "float",
              choices: tuple[str, ...] = (), runtime: bool = True) -> ParamSpec:
    """A node-level parameter (not a model key). Kinds: float, int, bool, str, choice, float4, bool4."""
    return ParamSpec(key, default, unit, description, lo, hi, lo_open, hi_open, kind=kind, choices=choices,
                     runtime=runtime)


def check_value(spec: ParamSpec, value: Any) -> Any:
    """Validated Python value (tuples for arrays), or ConfigError naming key, value and range."""
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{spec.key} = {value!r} is not a boolean: allowed true or false")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise ConfigError(f"{spec.key} = {value!r} is not a string")
        return value
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{spec.key} = {value!r} is not an integer: allowed {range_text(spec)}")
        spec.check_number(value)
        return value
    return spec.check(value)


def range_text(spec: ParamSpec) -> str:
    if spec.kind == "bool":
        return "true or false"
    if spec.kind == "str":
        return "a string"
    if spec.kind == "int":
        return f"integers in {spec.range_text()}"
    if spec.kind == "float" and spec.lo is None and spec.hi is None:
        return f"any finite number{' ' + spec.unit if spec.unit else ''}"
    return spec.range_text()


_ROS_TYPES = {
    "float": ParameterType.PARAMETER_DOUBLE,
    "int": ParameterType.PARAMETER_INTEGER,
    "bool": ParameterType.PARAMETER_BOOL,
    "str": ParameterType.PARAMETER_STRING,
    "choice": ParameterType.PARAMETER_STRING,
    "float4": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "bool4": ParameterType.PARAMETER_BOOL_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of one spec (description with unit, SI range, read_only)."""
    desc = spec.description + (f" [{spec.unit}]" if spec.unit else "")
    if not spec.runtime:
        desc += " (read-only: set at start-up)"
    d = ParameterDescriptor(
        description=desc,
        type=_ROS_TYPES[spec.kind],
        additional_constraints="allowed " + range_text(spec),
        read_only=not spec.runtime,
    )
    if spec.kind == "int" and spec.lo is not None and spec.hi is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    if spec.kind in ("float", "float4") and (spec.lo is not None or spec.hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if spec.lo is None else float(spec.lo),
            to_value=math.inf if spec.hi is None else float(spec.hi),
            step=0.0,
        )]
    return d


def to_ros(spec: ParamSpec, value: Any) -> Any:
    """Python value -> value accepted by rclpy for the spec's type."""
    if spec.kind == "float4":
        return [float(v) for v in value]
    if spec.kind == "bool4":
        return [bool(v) for v in value]
    if spec.kind == "float":
        return float(value)
    if spec.kind == "int":
        return int(value)
    return value


def from_ros(spec: ParamSpec, value: Any) -> Any:
    """Value of an rclpy Parameter -> Python value for the core (ints -> floats, lists -> tuples)."""
    if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if spec.kind in ("float4", "bool4") and not isinstance(value, (str, bytes)) and isinstance(value,
                                                                                              Iterable):
        items = list(value)
        if spec.kind == "float4":
            items = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in items]
        return tuple(items)
    return value


def _coerce_parameter(spec: ParamSpec, p: Parameter) -> Parameter:
    """An INTEGER (array) given for a DOUBLE (array) parameter becomes a DOUBLE (array) one."""
    if spec.kind == "float" and p.type_ == Parameter.Type.INTEGER:
        return Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
    if spec.kind == "float4" and p.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
    return p


def _is_standard(name: str) -> bool:
    return name in ROS_STANDARD or name.startswith(ROS_STANDARD_PREFIXES)


class NodeParameters:
    """Declares, validates and applies the parameters of one node.

    ``validate(values)`` gets the complete candidate ``{name: value}`` and returns the object the
    node runs with (e.g. a ``Config``) or raises ConfigError; it must have no side effects.
    ``on_change(changed, built)`` is called after a successful change.
    """

    def __init__(self, node: Node, specs: Sequence[ParamSpec],
                 validate: Callable[[Mapping[str, Any]], Any] | None = None,
                 on_change: Callable[[dict[str, Any], Any], None] | None = None) -> None:
        self.node = node
        self.specs = {s.key: s for s in specs}
        self._validate = validate or (lambda values: dict(values))
        self._on_change = on_change
        self.values: dict[str, Any] = {s.key: s.default for s in specs}
        self.built: Any = None
        self._pending: tuple[dict[str, Any], Any] | None = None
        self.refusals = 0
        self.last_refusal = ""

    # -- start-up ----------------------------------------------------------------------------
    def declare(self, overrides: Mapping[str, Parameter] | None = None) -> Any:
        """Validate the overrides, declare every parameter, register the callbacks.

        Returns the built object; raises ConfigError with a clean message on any bad value."""
        node = self.node
        ov: dict[str, Parameter] = dict(node._parameter_overrides if overrides is None else overrides)
        values = dict(self.values)
        for name, p in ov.items():
            if name in self.specs:
                spec = self.specs[name]
                ov[name] = _coerce_parameter(spec, p)
                values[name] = check_value(spec, from_ros(spec, ov[name].value))
            elif not _is_standard(name):
                close = difflib.get_close_matches(name, list(self.specs), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ConfigError(f"unknown parameter {name!r} for node {node.get_name()}{hint}")
        self.built = self._validate(values)
        self.values = values
        # The (coerced) overrides are what declare_parameters picks up; rclpy keeps them here.
        node._parameter_overrides.update({k: v for k, v in ov.items() if k in self.specs})
        try:
            node.declare_parameters("", [(k, to_ros(s, s.default), descriptor(s)) for k, s in self.specs.items()])
        except ParameterException as err:  # should not happen after the validation above
            raise ConfigError(f"parameter declaration failed: {err}") from err
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        return self.built

    # -- runtime -----------------------------------------------------------------------------
    def _candidate(self, params: list[Parameter]) -> tuple[dict[str, Any], Any]:
        """The complete new value set and what it builds; ConfigError if invalid."""
        candidate = dict(self.values)
        for p in params:
            if p.name in self.specs:
                spec = self.specs[p.name]
                candidate[p.name] = check_value(spec, from_ros(spec, p.value))
        return candidate, self._validate(candidate)

    def _pre_set(self, params: list[Parameter]) -> list[Parameter]:
        """Coerce integers for doubles; log and count every refusal here, because rclpy's own
        descriptor checks (range, read-only) refuse before the on-set callback runs."""
        params = [_coerce_parameter(self.specs[p.name], p) if p.name in self.specs else p for p in params]
        reason = ""
        read_only = [p.name for p in params if p.name in self.specs and not self.specs[p.name].runtime]
        if read_only:
            reason = f"{', '.join(read_only)}: read-only (set at start-up only)"
        else:
            try:
                self._candidate(params)
            except ConfigError as err:
                reason = str(err)
        if reason:
            self.refusals += 1
            self.last_refusal = reason
            self.node.get_logger().warning(f"parameter change refused: {reason}")
        return params

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        try:
            self._pending = self._candidate(params)
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter]) -> None:
        if self._pending is None:
            return
        candidate, built = self._pending
        self._pending = None
        changed = {k: v for k, v in candidate.items() if v != self.values.get(k)}
        self.values = candidate
        self.built = built
        if changed:
            self.node.get_logger().info(
                "parameters changed: " + ", ".join(f"{k} = {_show(v)}" for k, v in changed.items()))
            if self._on_change is not None:
                self._on_change(changed, built)


def _show(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ", ".join(_show(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v).lower() if isinstance(v, bool) else str(v)


def parameter_table(specs: Iterable[ParamSpec]) -> str:
    """Plain-text table of parameters (for ``--help`` and the docs)."""
    lines = []
    for s in specs:
        flag = "runtime" if s.runtime else "read-only"
        lines.append(f"  {s.key} = {_show(s.default)}   [{range_text(s)}; {flag}]")
        lines.append(f"      {s.description}")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Node start-up and shutdown
# --------------------------------------------------------------------------------------------
@dataclass
class StopFlag:
    """SIGINT/SIGTERM set ``requested`` (rclpy's own handlers are not installed, so no exception
    interrupts a callback half-way); the node's loop checks it and ends cleanly."""

    requested: int = 0

    def __post_init__(self) -> None:
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, _frame: FrameType | None) -> None:
        self.requested = signum

    def install(self) -> StopFlag:
        self._old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}

    def __bool__(self) -> bool:
        return bool(self.requested)


def spin_ready(executor: Executor, limit: int = 1000) -> int:
    """Run every callback that is ready now (no waiting), at most ``limit``; returns how many ran."""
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


def overrides_from_args(pairs: Mapping[str, Any]) -> list[Parameter]:
    """Command-line convenience options -> rclpy parameter overrides (None values skipped)."""
    return [Parameter(k, value=v) for k, v in pairs.items() if v is not None]


def _rcl_message(err: Exception) -> str:
    """rcl error text without its C source locations (``, at /project/src/...``)."""
    return str(err).split(", at /")[0]


def run_node(prog: str, argv: Sequence[str] | None, parser: argparse.ArgumentParser,
             make_node: Callable[[argparse.Namespace], Node],
             loop: Callable[[Any, Executor, StopFlag], int] | None = None) -> int:
    """The common ``main``: argparse in front of the ROS arguments, rclpy init without its signal
    handlers, build the node, spin (or run ``loop``), and shut down in ``finally``.

    Exit status: 0 normal end or signal, 2 configuration error, 1 other error."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    try:
        user = rclpy.utilities.remove_ros_args(args=[prog, *args_list])[1:]
    except Exception as err:  # rcl: bad --ros-args, unreadable or invalid params file
        print(f"{prog}: error: invalid ROS arguments: {_rcl_message(err)}", file=sys.stderr, flush=True)
        return 2
    args = parser.parse_args([a for a in user if a != "--"])
    try:
        rclpy.init(args=[prog, *args_list], signal_handler_options=SignalHandlerOptions.NO)
    except Exception as err:
        print(f"{prog}: error: cannot initialise ROS: {_rcl_message(err)}", file=sys.stderr, flush=True)
        return 2
    stop = StopFlag().install()
    executor = SingleThreadedExecutor()
    node: Node | None = None
    rc = 0
    try:
        node = make_node(args)
        executor.add_node(node)
        if loop is not None:
            rc = loop(node, executor, stop)
        else:
            while rclpy.ok() and not stop:
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as err:
        print(f"{prog}: error: {err}", file=sys.stderr, flush=True)
        rc = 2
    finally:
        for s in (signal.SIGINT, signal.SIGTERM):  # a second signal must not break the shutdown
            signal.signal(s, signal.SIG_IGN)
        if node is not None:
            closer = getattr(node, "close", None)
            if callable(closer):
                closer()
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown()
        stop.restore()
    if stop:
        print(f"{prog}: stopped by signal {signal.Signals(stop.requested).name}", flush=True)
    return rc
