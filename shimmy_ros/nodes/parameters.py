"""ROS parameters from the core schema: descriptors, validation, refusals (every node uses this).

A node derives from :class:`ParameterNode` and creates one :class:`NodeParameters` over its
:class:`~shimmy_ros.core.params.ParamSpec` list (the model's ``SCHEMA`` and/or the node's own
specs made with :func:`node_spec`). Every kind of the schema (float, int, bool, str, choice,
float4, bool4) is validated by ``ParamSpec.check`` in the core; the node's ``validate`` function
(e.g. ``Config.replace`` plus the node's cross-field rules) builds what the node runs with and
has no side effects.

**Whose reason a refused ``ros2 param set`` returns.** rclpy checks a parameter's descriptor
(read-only, type, ``FloatingPointRange``/``IntegerRange``) *before* any on-set callback and
answers with its own texts (``Wrong parameter type, expected '3' got '4'``, ``Parameter x out of
range Min: 0.0, Max: 150.0, value: -5.0``), and an unknown name raises
``ParameterNotDeclaredException`` in the parameter service. So :class:`ParameterNode` overrides
the public entry points ``set_parameters`` and ``set_parameters_atomically`` (the parameter
services ``~/set_parameters`` and ``~/set_parameters_atomically`` call the latter): every change
is screened here first — empty or unknown name, unset, read-only, wrong type, non-finite, out of
range (open bounds included), cross-field rules — and a refusal returns
``SetParametersResult(successful=False, reason=...)`` with the node's one line naming parameter,
value and allowed range with its unit; it is counted (``refusals``, ``last_refusal``) and logged.
Only changes that pass reach rclpy. Integers given for floating-point parameters (``ros2 param
set /chassis_sim simulation.speed 20``) are converted to floats.

**What ``ros2 param describe`` shows.** ``description`` with the unit (and "read-only: set at
start-up"), ``additional_constraints`` ``allowed <range>`` in the schema's notation (``(0, 150]
m/s``: open bounds are visible here), ``read_only``, and a ``FloatingPointRange``/``IntegerRange``
whose bounds are the smallest and largest *accepted* values (for an open bound the next float
inside it, e.g. ``Min value: 5e-324`` for ``(0, ...``). The rclpy range is kept because, with the
screening above, rclpy's check only ever sees values we accepted, all of which lie inside it: it
never refuses what we accept and never answers for us.

**Start-up.** Overrides (params file, ``-p``, command-line options) are read with public API only:
the node is created with ``automatically_declare_parameters_from_overrides``, the overrides are
read back, validated through the core (unknown keys refused with a "did you mean" hint), and
re-declared with their descriptors. A bad value raises ConfigError (the life cycle prints it as
one line and exits 2, see :mod:`shimmy_ros.nodes.lifecycle`).
"""

from __future__ import annotations

import array
import difflib
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from shimmy_ros.core.errors import ConfigError
from shimmy_ros.core.params import ParamSpec, show_value

# Parameters every rclpy node may receive that are not ours (rclpy validates them itself).
ROS_STANDARD = ("use_sim_time", "start_type_description_service", "start_parameter_event_publisher")
ROS_STANDARD_PREFIXES = ("qos_overrides.",)


def node_spec(key: str, default: Any, unit: str, description: str, lo: float | None = None,
              hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False, kind: str = "float",
              choices: tuple[str, ...] = (), runtime: bool = True) -> ParamSpec:
    """A node-level parameter (not a model key); runtime by default. Kinds: see ``core.params.KINDS``."""
    return ParamSpec(key, default, unit, description, lo, hi, lo_open, hi_open, kind=kind, choices=choices,
                     runtime=runtime)


def check_value(spec: ParamSpec, value: Any) -> Any:
    """Validated Python value of an rclpy value (ints for floats converted, lists as tuples)."""
    return spec.check(from_ros(spec, value))


_ROS_TYPES = {
    "float": ParameterType.PARAMETER_DOUBLE,
    "int": ParameterType.PARAMETER_INTEGER,
    "bool": ParameterType.PARAMETER_BOOL,
    "str": ParameterType.PARAMETER_STRING,
    "choice": ParameterType.PARAMETER_STRING,
    "float4": ParameterType.PARAMETER_DOUBLE_ARRAY,
    "bool4": ParameterType.PARAMETER_BOOL_ARRAY,
    "str_list": ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS descriptor of one spec (description with unit, range text, accepted bounds, read_only)."""
    desc = spec.description + (f" [{spec.unit}]" if spec.unit else "")
    if not spec.runtime:
        desc += " (read-only: set at start-up)"
    d = ParameterDescriptor(
        description=desc,
        type=_ROS_TYPES[spec.kind],
        additional_constraints="allowed " + spec.range_text(),
        read_only=not spec.runtime,
    )
    lo, hi = spec.smallest(), spec.largest()
    if spec.kind == "int" and lo is not None and hi is not None:
        d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    if spec.kind in ("float", "float4") and (lo is not None or hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if lo is None else lo, to_value=math.inf if hi is None else hi, step=0.0)]
    return d


def to_ros(spec: ParamSpec, value: Any) -> Any:
    """Python value -> value accepted by rclpy for the spec's type."""
    if spec.kind == "float4":
        return [float(v) for v in value]
    if spec.kind == "bool4":
        return [bool(v) for v in value]
    if spec.kind == "str_list":
        return [str(v) for v in value]
    if spec.kind == "float":
        return float(value)
    if spec.kind == "int":
        return int(value)
    return value


def from_ros(spec: ParamSpec, value: Any) -> Any:
    """Value of an rclpy Parameter -> Python value for the core (ints -> floats, arrays -> tuples)."""
    if isinstance(value, array.array):  # rclpy's double and integer arrays
        value = value.tolist()
    if spec.kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:
            return value  # ParamSpec.check refuses it with the range
    listy = not isinstance(value, (str, bytes)) and isinstance(value, Iterable)
    if spec.kind in ("float4", "bool4", "str_list") and listy:
        items = list(value)
        if spec.kind == "float4":
            items = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in items]
        return tuple(items)
    return value


def _is_standard(name: str) -> bool:
    return name in ROS_STANDARD or name.startswith(ROS_STANDARD_PREFIXES)


def unknown_name_text(name: str, known: Iterable[str], node_name: str) -> str:
    if name == "":
        return f"parameter name '' is empty: node {node_name} has no such parameter"
    close = difflib.get_close_matches(name, list(known), n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"unknown parameter {name!r} for node {node_name}{hint}"


class ParameterNode(Node):
    """An rclpy Node whose parameter changes are screened by its :class:`NodeParameters` first.

    The overrides of the constructor and of the ROS arguments are declared automatically (public
    rclpy option) so that :meth:`NodeParameters.declare` can read and validate them."""

    def __init__(self, node_name: str, *, parameter_overrides: Sequence[Parameter] = (),
                 context: Context | None = None, **kwargs: Any) -> None:
        self.parameter_screen: NodeParameters | None = None  # set by NodeParameters
        try:
            super().__init__(node_name, parameter_overrides=list(parameter_overrides), context=context,
                             automatically_declare_parameters_from_overrides=True, **kwargs)
            self.overrides_declared = True
        except ValueError:  # an override without a value (YAML null, empty list): rclpy cannot declare it
            try:
                self.destroy_node()  # a half-built node: what it has (publisher, services) ...
            except Exception:  # noqa: BLE001
                try:
                    self.handle.destroy_when_not_in_use()  # ... and at least the rcl node (rosout)
                except Exception:  # noqa: BLE001, S110
                    pass
            super().__init__(node_name, parameter_overrides=list(parameter_overrides), context=context, **kwargs)
            self.overrides_declared = False  # NodeParameters.declare reads them one by one

    def set_parameters(self, parameter_list: list[Parameter[Any]]) -> list[SetParametersResult]:
        screen = self.parameter_screen
        if screen is None or not screen.declared:
            return super().set_parameters(parameter_list)
        out = []
        for p in parameter_list:
            screened, refusal = screen.screen([p])
            out.append(refusal if refusal is not None else screen.result(super().set_parameters(screened)[0]))
        return out

    def set_parameters_atomically(self, parameter_list: list[Parameter[Any]]) -> SetParametersResult:
        screen = self.parameter_screen
        if screen is None or not screen.declared:
            return super().set_parameters_atomically(parameter_list)
        screened, refusal = screen.screen(parameter_list)
        if refusal is not None:
            return refusal
        return screen.result(super().set_parameters_atomically(screened))


class NodeParameters:
    """Declares, validates and applies the parameters of one node.

    ``validate(values)`` gets the complete candidate ``{name: value}`` and returns the object the
    node runs with (e.g. a ``Config``) or raises ConfigError; it must have no side effects.
    ``on_change(changed, built)`` is called after a successful change.
    """

    def __init__(self, node: ParameterNode, specs: Sequence[ParamSpec],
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
        self.declared = False
        node.parameter_screen = self

    # -- start-up ----------------------------------------------------------------------------
    def declare(self) -> Any:
        """Validate the overrides, declare every parameter, register the callbacks.

        Returns the built object; raises ConfigError with a one-line message on any bad value."""
        node = self.node
        if not node.overrides_declared:
            # one by one with dynamic typing: the override (of any type, or none) is taken as it is
            for k, s in self.specs.items():
                node.declare_parameter(k, to_ros(s, s.default), ParameterDescriptor(dynamic_typing=True))
        given = [n for n in node.list_parameters([], 0).names if not _is_standard(n)]
        values = dict(self.values)
        for name in given:
            if name not in self.specs:
                raise ConfigError(unknown_name_text(name, self.specs, node.get_name()))
            values[name] = check_value(self.specs[name], node.get_parameter(name).value)
        self.built = self._validate(values)
        self.values = values
        try:
            for name in given:  # declared by rclpy without our descriptor: declare again
                node.undeclare_parameter(name)
            node.declare_parameters("", [(k, to_ros(s, values[k]), descriptor(s)) for k, s in self.specs.items()],
                                    ignore_override=True)
        except ParameterException as err:  # should not happen after the validation above
            raise ConfigError(f"parameter declaration failed: {err}") from err
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        self.declared = True
        return self.built

    # -- runtime -----------------------------------------------------------------------------
    def _refuse(self, reason: str) -> SetParametersResult:
        self.refusals += 1
        self.last_refusal = reason
        self.node.get_logger().warning(f"parameter change refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    def result(self, res: SetParametersResult) -> SetParametersResult:
        """Count a refusal that came from rclpy or a callback after the screening (should not happen)."""
        if not res.successful:
            self.refusals += 1
            self.last_refusal = res.reason
        return res

    def _check_one(self, p: Parameter[Any]) -> Any:
        """Validated Python value of one change of ours; ConfigError otherwise."""
        spec = self.specs[p.name]
        if p.type_ == Parameter.Type.NOT_SET:
            raise ConfigError(f"{p.name}: cannot be unset: allowed {spec.range_text()}")
        value = check_value(spec, p.value)
        if not spec.runtime:
            raise ConfigError(f"{p.name} = {show_value(from_ros(spec, p.value))} refused: read-only "
                              f"(set at start-up only; allowed {spec.range_text()})")
        return value

    def screen(self, params: Sequence[Parameter[Any]]) -> tuple[list[Parameter[Any]], SetParametersResult | None]:
        """The changes as rclpy should store them (ints for doubles converted), or the refusal."""
        out: list[Parameter[Any]] = []
        candidate = dict(self.values)
        try:
            for p in params:
                if _is_standard(p.name):
                    out.append(p)
                    continue
                if p.name not in self.specs:
                    raise ConfigError(unknown_name_text(p.name, self.specs, self.node.get_name()))
                value = self._check_one(p)
                candidate[p.name] = value
                out.append(Parameter(p.name, value=to_ros(self.specs[p.name], value)))
            self._validate(candidate)
        except ConfigError as err:
            return out, self._refuse(str(err))
        return out, None

    def _candidate(self, params: list[Parameter[Any]]) -> tuple[dict[str, Any], Any]:
        """The complete new value set and what it builds; ConfigError if invalid."""
        candidate = dict(self.values)
        for p in params:
            if p.name in self.specs:
                candidate[p.name] = self._check_one(p)
        return candidate, self._validate(candidate)

    def _on_set(self, params: list[Parameter[Any]]) -> SetParametersResult:
        try:
            self._pending = self._candidate(params)
        except ConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _post_set(self, params: list[Parameter[Any]]) -> None:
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
        lines.append(f"  {s.key} = {_show(s.default)}   [{s.range_text()}; {flag}]")
        lines.append(f"      {s.description}")
    return "\n".join(lines)


def overrides_from_args(pairs: Mapping[str, Any]) -> list[Parameter[Any]]:
    """Command-line convenience options -> rclpy parameter overrides (None values skipped)."""
    return [Parameter(k, value=v) for k, v in pairs.items() if v is not None]


def parameter_markdown(specs: Iterable[ParamSpec]) -> str:
    """Markdown table of node parameters (docs/nodes.md; tests/test_parameters_docs.py keeps it in sync)."""
    rows = ["| parameter | default | allowed | runtime | meaning |", "|---|---|---|---|---|"]
    for s in specs:
        rows.append(f"| `{s.key}` | `{_show(s.default)}` | {s.range_text()} | {'yes' if s.runtime else 'no'} | "
                    f"{s.description.replace('|', chr(92) + '|')} |")
    return "\n".join(rows) + "\n"
