"""Model configuration: one schema of every parameter, typed immutable objects, YAML loading.

Every physical value is SI and range-checked. The schema (``SCHEMA``) is the single source of
truth for defaults, units, bounds and descriptions: the YAML loader, the ``--set`` overrides of the
command line, the ROS parameter descriptors of the nodes and the README's parameter table all come
from it.

Defaults are Table 1 of the paper, plus what the paper leaves out (see ``docs/model.md``):

* ``tyre.mu`` and ``tyre.F_z`` are not given by the paper. ``tyre.F_z`` defaults to the static
  front-wheel load ``m_v g l_r / (2 (l_f + l_r))`` and ``tyre.mu`` to the value that
  ``shimmy calibrate`` computes (least-squares fit of the paper's Hopf speeds 14 and 33 m/s, see
  :mod:`shimmy_ros.core.calibrate`); a test checks that the default equals the calibration.
* ``vehicle.d_T`` (half track) defaults to 0.74 m, a B-class value.
* Units printed in the paper for C_w (N s/m), K_w and K_t (N m), ω_s and ζ_s are wrong; here C_w is
  N m s/rad, K_w N m/rad, K_t N/m, ω_s = sqrt(K_NES/m_s) in 1/(m s) and ζ_s = C_NES/m_s in 1/s.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from shimmy_ros.core.errors import ConfigError


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e4`` / ``5.76e8`` as floats (YAML 1.1 insists on ``1.0e+4``)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def _guarded(construct: Any) -> Any:
    """A scalar constructor whose ValueError/OverflowError (an integer beyond Python's 4300-digit
    limit, a timestamp such as 2001-13-45, bad base64) becomes a YAML error with the position."""

    def guarded(loader: yaml.SafeLoader, node: yaml.Node) -> Any:
        try:
            return construct(loader, node)
        except (ValueError, OverflowError) as err:
            value = str(node.value)
            shown = repr(value) if len(value) <= 40 else f"{value[:20]!r}... ({len(value)} characters)"
            raise yaml.constructor.ConstructorError(
                None, None, f"cannot read the {node.tag.rsplit(':', 1)[-1]} {shown}: {err}", node.start_mark
            ) from None

    return guarded


for _tag, _construct in (
    ("int", yaml.constructor.SafeConstructor.construct_yaml_int),
    ("float", yaml.constructor.SafeConstructor.construct_yaml_float),
    ("timestamp", yaml.constructor.SafeConstructor.construct_yaml_timestamp),
    ("binary", yaml.constructor.SafeConstructor.construct_yaml_binary),
):
    _Loader.add_constructor(f"tag:yaml.org,2002:{_tag}", _guarded(_construct))

if getattr(yaml, "__with_libyaml__", False):

    class _FastLoader(yaml.CSafeLoader):  # libyaml's parser, the same resolvers and constructors
        yaml_implicit_resolvers = _Loader.yaml_implicit_resolvers
        yaml_constructors = _Loader.yaml_constructors

    _LOADER: type = _FastLoader
else:  # pragma: no cover - PyYAML without libyaml
    _LOADER = _Loader

MAX_NESTING = 32
"""Deepest nesting of mappings/lists a configuration file may have (the schema needs 3)."""
MAX_NODES = 10_000
"""Most values a configuration file may expand to (aliases included: no "billion laughs")."""
MAX_FILE_BYTES = 4 * 2**20
"""Largest configuration file read [bytes]."""
MAX_INT_BITS = 1100
"""Larger integers (beyond every float) are refused while reading, with their key."""


def _one_line(text: str, limit: int = 400) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _yaml_problem(err: yaml.YAMLError) -> str:
    """A PyYAML error as one line: ``line L, column C: context, problem``."""
    if isinstance(err, yaml.MarkedYAMLError):
        mark = err.problem_mark or err.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        what = ", ".join(x for x in (err.context, err.problem) if x)
        return _one_line(where + (what or type(err).__name__))
    if isinstance(err, yaml.reader.ReaderError):
        return _one_line(f"character {err.position}: {err.reason} (#x{err.character:04x})"
                         if isinstance(err.character, int) else str(err))
    return _one_line(str(err))


def _where(ev: yaml.Event) -> str:
    mark = ev.start_mark
    return f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""


def _check_events(text: str) -> None:
    """Refuse nesting deeper than MAX_NESTING and an alias of a node that contains it (a recursive
    alias) before the recursive composer sees the document (it would raise RecursionError)."""
    depth = 0
    open_anchors: list[str | None] = []
    for ev in yaml.parse(text, Loader=_LOADER):  # noqa: S506 - events only, nothing constructed
        if isinstance(ev, yaml.CollectionStartEvent):
            depth += 1
            open_anchors.append(ev.anchor)
            if depth > MAX_NESTING:
                raise yaml.YAMLError(f"{_where(ev)}nesting deeper than {MAX_NESTING} levels")
        elif isinstance(ev, yaml.CollectionEndEvent):
            depth -= 1
            open_anchors.pop()
        elif isinstance(ev, yaml.AliasEvent) and ev.anchor in open_anchors:
            raise yaml.YAMLError(f"{_where(ev)}recursive alias *{ev.anchor} (refers to a node that contains it)")


def _check_tree(data: Any) -> None:
    """Walk the loaded document (iteratively): bounded size, no cycle, no giant integer."""
    stack: list[tuple[Any, str, int]] = [(data, "", 0)]
    seen = 0
    while stack:
        node, where, depth = stack.pop()
        seen += 1
        if seen > MAX_NODES:
            raise ConfigError(f"more than {MAX_NODES} values (aliases expanded)")
        if depth > MAX_NESTING:
            raise ConfigError(f"{where or 'document'}: nesting deeper than {MAX_NESTING} levels")
        if isinstance(node, int) and not isinstance(node, bool) and node.bit_length() > MAX_INT_BITS:
            raise ConfigError(f"{where or 'document'}: integer of {node.bit_length()} bits is out of every range")
        if isinstance(node, Mapping):
            stack.extend((v, f"{where}.{k}" if where else str(k), depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, f"{where}[{i}]", depth + 1) for i, v in enumerate(node))


def parse_yaml(text: str) -> Any:
    """Parse YAML with the project's loader (floats such as ``1e4`` included), safely: any problem
    (syntax, nesting beyond MAX_NESTING, recursive alias, unreadable scalar, oversized document) is
    a ConfigError with one line naming the line/column or key path. Nothing else is raised."""
    try:
        _check_events(text)
        data = yaml.load(text, Loader=_LOADER)  # noqa: S506 - SafeLoader subclass
    except yaml.YAMLError as err:
        raise ConfigError(f"not valid YAML: {_yaml_problem(err)}") from None
    except RecursionError:  # belt and braces: _check_events bounds the depth first
        raise ConfigError(f"not valid YAML: nesting too deep (more than {MAX_NESTING} levels)") from None
    _check_tree(data)
    return data


def yaml_load(text: str) -> Any:
    """Parse YAML with the project's loader (floats such as ``1e4`` included); see :func:`parse_yaml`."""
    return parse_yaml(text)


def read_yaml_file(path: str | Path, what: str = "configuration file") -> Any:
    """Read and parse a YAML file (see :func:`parse_yaml`); every problem (missing, unreadable,
    too large, not UTF-8, not valid YAML) is a ConfigError with one line naming the file and the
    place: ``<what> <path>: line 3, column 7: ...``."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as err:
        raise ConfigError(f"cannot read {what} {p}: {err.strerror or err}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(f"{what} {p} is larger than {MAX_FILE_BYTES // 2**20} MiB")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        line = raw[: err.start].count(b"\n") + 1
        raise ConfigError(f"{what} {p}: line {line} (byte {err.start}): not UTF-8 text "
                          f"(byte 0x{raw[err.start]:02x}: {err.reason})") from None
    try:
        return parse_yaml(text.removeprefix("\ufeff"))
    except ConfigError as err:
        raise ConfigError(f"{what} {p}: {err}") from None

WHEELS = ("FL", "FR", "RL", "RR")
"""Wheel order used in every per-wheel array of the project."""

MOMENT_ARMS = ("e", "e+R*gamma")
WHEEL_LOAD_MODELS = ("static", "uniform")

G_DEFAULT = 9.81
# Static front-wheel load with Table 1's vehicle: m_v g l_r / (2 (l_f + l_r)).
F_Z_FRONT_DEFAULT = 1230.0 * G_DEFAULT * 1.5 / (2.0 * (1.3 + 1.5))
# Output of `shimmy calibrate` (mu F_z = 1628.76 N fits the paper's Hopf speeds 14/33 m/s
# in the least-squares sense on log speed), divided by F_Z_FRONT_DEFAULT. Checked by
# tests/test_params.py::test_default_mu_is_the_calibration.
MU_DEFAULT = 0.503941
DT_MIN = 1e-5
"""Smallest integration step [s]: the step counts of every run stay small integers, and one publish
period of chassis_sim at its smallest rate (1 Hz) is at most 1e5 steps (≈ 0.1 s of computation)."""


KINDS = ("float", "int", "bool", "str", "choice", "float4", "bool4", "str_list")
"""Kinds of a :class:`ParamSpec` value: a number, an integer, a boolean, a string, one string of
``choices``, four numbers or four booleans (one per wheel, order :data:`WHEELS`), a list of strings."""


def show_value(value: Any) -> str:
    """A value for a message: ``repr`` (exact floats: ``5e-324``, ``nan``), huge values shortened."""
    if isinstance(value, float):
        return repr(value)  # exact: 5e-324, 0.1, nan
    if isinstance(value, (list, tuple)):
        text = "[" + ", ".join(show_value(v) for v in list(value)[:9]) + ("...]" if len(value) > 9 else "]")
        return text if len(text) <= 120 else text[:117] + "..."
    if isinstance(value, int) and value.bit_length() > 64:
        return f"<integer of {value.bit_length()} bits>"  # repr fails beyond 4300 digits
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: default, unit, allowed range and meaning, of one of the :data:`KINDS`.

    Numbers (``float``, ``int``, each entry of ``float4``) lie in ``[lo, hi]``, with an open end
    where ``lo_open``/``hi_open`` (``None``: unbounded, still finite). The range is the one the code
    can run (e.g. a smallest time step, a smallest publish rate), so that every value :meth:`check`
    accepts is safe to use. :meth:`check` validates every kind and raises ConfigError with one line
    naming the key, the value and the allowed range (:meth:`range_text`)."""

    key: str
    default: Any
    unit: str
    description: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    kind: str = "float"  # one of KINDS
    choices: tuple[str, ...] = ()
    runtime: bool = False  # may change while a simulation runs (ROS node)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"{self.key}: unknown parameter kind {self.kind!r}, expected one of {KINDS}")

    def range_text(self) -> str:
        """The allowed values, e.g. ``(0, 150] m/s``, ``true or false``, ``one of 'e', 'e+R*gamma'``."""
        if self.kind == "choice":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "bool":
            return "true or false"
        if self.kind == "str":
            return "a string"
        if self.kind == "str_list":
            return "a list of strings"
        if self.kind == "bool4":
            return "a list of 4 booleans (FL, FR, RL, RR)"
        if self.kind == "float" and self.lo is None and self.hi is None:
            return "any finite number" + (f" {self.unit}" if self.unit else "")
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        left = "(" if self.lo_open or self.lo is None else "["
        right = ")" if self.hi_open or self.hi is None else "]"
        txt = f"{left}{lo}, {hi}{right}"
        if self.unit:
            txt += f" {self.unit}"
        if self.kind == "int":
            txt = "integers in " + txt
        if self.kind == "float4":
            txt = "4 values (FL, FR, RL, RR), each in " + txt
        return txt

    def smallest(self) -> float | None:
        """Smallest accepted number (the next float above an open lower bound); None if unbounded."""
        if self.lo is None:
            return None
        if self.kind == "int":
            return float(math.floor(self.lo) + 1 if self.lo_open else math.ceil(self.lo))
        return math.nextafter(self.lo, math.inf) if self.lo_open else float(self.lo)

    def largest(self) -> float | None:
        """Largest accepted number (the next float below an open upper bound); None if unbounded."""
        if self.hi is None:
            return None
        if self.kind == "int":
            return float(math.ceil(self.hi) - 1 if self.hi_open else math.floor(self.hi))
        return math.nextafter(self.hi, -math.inf) if self.hi_open else float(self.hi)

    def check_number(self, value: Any, where: str = "") -> float:
        name = where or self.key
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name} = {show_value(value)} is not a number: allowed {self.range_text()}")
        try:
            v = float(value)
        except OverflowError:  # an int too large for a float
            raise ConfigError(f"{name} = {str(value)[:20]}... is out of range: allowed {self.range_text()}") from None
        bad = not math.isfinite(v)
        if self.lo is not None:
            bad = bad or (v <= self.lo if self.lo_open else v < self.lo)
        if self.hi is not None:
            bad = bad or (v >= self.hi if self.hi_open else v > self.hi)
        if bad:
            raise ConfigError(f"{name} = {show_value(value)} is out of range: allowed {self.range_text()}")
        return v

    def check(self, value: Any) -> Any:
        """Return the validated value (floats for ``float``, tuples for the lists), or raise
        ConfigError naming key, value and range. Integers are accepted for floats."""
        if self.kind == "float":
            return self.check_number(value)
        if self.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{self.key} = {show_value(value)} is not an integer: allowed {self.range_text()}")
            self.check_number(value)
            return value
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ConfigError(f"{self.key} = {show_value(value)} is not a boolean: allowed true or false")
            return value
        if self.kind == "str":
            if not isinstance(value, str):
                raise ConfigError(f"{self.key} = {show_value(value)} is not a string")
            return value
        if self.kind == "choice":
            if not isinstance(value, str) or value not in self.choices:
                raise ConfigError(f"{self.key} = {show_value(value)} is not allowed: {self.range_text()}")
            return value
        if self.kind == "str_list":
            if isinstance(value, (str, bytes)) or not isinstance(value, Iterable) or \
                    not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{self.key} = {show_value(value)} is not a list of strings")
            return tuple(value)
        # float4, bool4
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            raise ConfigError(f"{self.key} = {show_value(value)} is not a list: allowed {self.range_text()}")
        items = list(value)
        if len(items) != 4:
            raise ConfigError(
                f"{self.key} = {show_value(items)} has {len(items)} entries: allowed {self.range_text()}"
            )
        if self.kind == "bool4":
            for i, b in enumerate(items):
                if not isinstance(b, bool):
                    raise ConfigError(
                        f"{self.key}[{i}] = {show_value(b)} is not a boolean: allowed {self.range_text()}"
                    )
            return tuple(items)
        return tuple(self.check_number(x, f"{self.key}[{i}]") for i, x in enumerate(items))


def _f(key: str, default: float, unit: str, desc: str, lo: float | None = 0.0, hi: float | None = None,
       lo_open: bool = True, hi_open: bool = False, runtime: bool = False) -> ParamSpec:
    return ParamSpec(key, default, unit, desc, lo, hi, lo_open, hi_open, runtime=runtime)


SCHEMA: tuple[ParamSpec, ...] = (
    # --- wheel subsystem (Table 1 upper) -------------------------------------------------
    _f("wheel.m_w", 30.0, "kg", "unsprung wheel mass m_w", hi=1000.0),
    _f("wheel.J_wz", 6.0, "kg m^2", "wheel inertia about its axis z, J_w,z", hi=1000.0),
    _f("wheel.J_wy", 1.5, "kg m^2", "wheel spin inertia J_w,y (gyroscopic term)", lo=0.0, lo_open=False,
       hi=1000.0),
    _f("wheel.C_w", 36.0, "N m s/rad", "kingpin (steer actuator) rotational damping C_w", lo=0.0,
       lo_open=False, hi=1e5, runtime=True),
    _f("wheel.K_w", 8820.0, "N m/rad", "kingpin (steer actuator) rotational stiffness K_w", hi=1e7,
       runtime=True),
    _f("wheel.K_t", 40000.0, "N/m", "tyre vertical stiffness K_t (term K_t R r gamma^2)", lo=0.0,
       lo_open=False, hi=1e8),
    _f("wheel.R", 0.36, "m", "wheel radius R", hi=2.0),
    _f("wheel.r", 0.06, "m", "lateral offset wheel centre to kingpin r", lo=0.0, lo_open=False, hi=1.0),
    _f("wheel.gamma", 0.04, "rad", "kingpin inclination gamma", lo=-0.5, lo_open=False, hi=0.5),
    # --- tyre -----------------------------------------------------------------------------
    _f("tyre.sigma", 0.6, "m", "relaxation length sigma (stretched string)", hi=10.0),
    _f("tyre.a", 0.2, "m", "half contact length a", lo=0.0, lo_open=False, hi=2.0),
    _f("tyre.e", 0.1, "m", "pneumatic trail e", lo=-1.0, lo_open=False, hi=1.0),
    _f("tyre.B", 13.0, "1/rad", "Magic Formula stiffness factor B (Eq. 7)", hi=100.0),
    _f("tyre.C", 1.2, "", "Magic Formula shape factor C (Eq. 7)", hi=3.0),
    _f("tyre.E", -1.0, "", "Magic Formula curvature factor E (Eq. 7)", lo=-20.0, lo_open=False, hi=1.0),
    _f("tyre.mu", MU_DEFAULT, "", "tyre-road friction coefficient mu (calibrated, see `shimmy calibrate`)",
       hi=3.0, runtime=True),
    _f("tyre.F_z", F_Z_FRONT_DEFAULT, "N", "vertical load of the single-wheel system F_z "
       "(default: static front load)", hi=1e6),
    ParamSpec("tyre.moment_arm", "e", "", "lever of the lateral force about the kingpin: 'e' (Eq. 9) "
              "or 'e+R*gamma' (Eq. 1)", kind="choice", choices=MOMENT_ARMS),
    # --- NES (Eq. 17-18, 25) --------------------------------------------------------------
    _f("nes.m_s", 1.0, "kg", "NES mass m_s", hi=100.0),
    _f("nes.l", 0.3, "m", "NES arm length l", hi=2.0),
    _f("nes.K_NES", 5.76e8, "N/m^3", "NES cubic stiffness K_NES (= m_s omega_s^2)", lo=0.0, lo_open=False,
       hi=1e14, runtime=True),
    _f("nes.C_NES", 9.0, "N s/m", "NES linear damping C_NES (= m_s zeta_s)", lo=0.0, lo_open=False,
       hi=1e6, runtime=True),
    _f("nes.delta_k_s", 0.0, "1/s^2", "linear stiffness uncertainty delta k_s (Eq. 25)", lo=-1e6,
       lo_open=False, hi=1e8, runtime=True),
    _f("nes.delta_zeta_s", 0.0, "1/s", "linear damping uncertainty delta zeta_s (Eq. 25)", lo=-1e4,
       lo_open=False, hi=1e6, runtime=True),
    ParamSpec("nes.enabled", (True, True, True, True), "", "NES active per wheel (FL, FR, RL, RR)",
              kind="bool4", runtime=True),
    ParamSpec("nes.damping_law", "linear", "", "NES damping law: 'linear' (C_NES e_y', Eq. 18) or "
              "'piecewise_quadratic' (C_NES + C_2 (abs(e_y) - e_0)^2 above e_0; docs/global_dynamics.md)",
              kind="choice", choices=("linear", "piecewise_quadratic")),
    _f("nes.C_2", 0.0, "N s/m^3", "stroke-quadratic damping coefficient C_2 (damping_law piecewise_quadratic)",
       lo=0.0, lo_open=False, hi=1e12),
    _f("nes.e_0", 0.0, "m", "stroke threshold e_0 of the quadratic damping (damping_law piecewise_quadratic)",
       lo=0.0, lo_open=False, hi=1.0),
    # --- full vehicle (Table 1 lower) -----------------------------------------------------
    _f("vehicle.m_v", 1230.0, "kg", "vehicle mass m_v", hi=1e5),
    _f("vehicle.J_v", 2150.0, "kg m^2", "vehicle yaw inertia J_v", hi=1e6),
    _f("vehicle.l_f", 1.3, "m", "centre of gravity to front axle l_f", hi=10.0),
    _f("vehicle.l_r", 1.5, "m", "centre of gravity to rear axle l_r", hi=10.0),
    _f("vehicle.d_T", 0.74, "m", "half track d_T (left/right contact speeds u -/+ d_T omega_z); 0 gives "
       "the printed Eq. 27", lo=0.0, lo_open=False, hi=5.0),
    _f("vehicle.g", G_DEFAULT, "m/s^2", "gravity for the static wheel loads", hi=100.0),
    ParamSpec("vehicle.wheel_loads", "static", "", "per-wheel vertical load: 'static' (m_v g l_r / "
              "(2 L) front, m_v g l_f / (2 L) rear) or 'uniform' (tyre.F_z on each wheel)",
              kind="choice", choices=WHEEL_LOAD_MODELS),
    # --- simulation -----------------------------------------------------------------------
    _f("simulation.speed", 20.0, "m/s", "longitudinal speed u = v_x", hi=150.0, runtime=True),
    _f("simulation.dt", 5e-4, "s", "fixed RK4 step; at least 1e-5 s, so that one chassis_sim publish period "
       "at its smallest rate (1 Hz) is at most 1e5 steps", lo=DT_MIN, lo_open=False, hi=0.01),
    ParamSpec("simulation.initial_steer_angle", (0.001, 0.0, 0.0, 0.0), "rad",
              "initial steer angle theta(0) per wheel (FL, FR, RL, RR); small values reach the "
              "low-amplitude NES branch, large ones (>~0.01) the high LCO", -1.0, 1.0, kind="float4"),
    _f("simulation.divergence_limit", 1.5, "rad", "abs(theta) above which a run is declared diverged",
       hi=100.0),
)

SPEC: dict[str, ParamSpec] = {s.key: s for s in SCHEMA}
MODEL_SECTIONS = ("wheel", "tyre", "nes", "vehicle", "simulation")
ALIASES = {"nes.omega_s": "nes.K_NES", "nes.zeta_s": "nes.C_NES"}
"""Alternative keys: omega_s = sqrt(K_NES/m_s) [1/(m s)], zeta_s = C_NES/m_s [1/s]."""


@dataclass(frozen=True)
class WheelParams:
    """Single-wheel system (Eq. 1, 6, 9)."""

    m_w: float
    J_wz: float
    J_wy: float
    C_w: float
    K_w: float
    K_t: float
    R: float
    r: float
    gamma: float

    @property
    def J_w(self) -> float:
        """J_w = J_w,z + m_w r^2 (Eq. 9)."""
        return self.J_wz + self.m_w * self.r**2

    @property
    def k_total(self) -> float:
        """K_w + K_t R r gamma^2 (Eq. 1) [N m/rad]."""
        return self.K_w + self.K_t * self.R * self.r * self.gamma**2

    @property
    def omega_n(self) -> float:
        return math.sqrt(self.k_total / self.J_w)


@dataclass(frozen=True)
class TyreParams:
    sigma: float
    a: float
    e: float
    B: float
    C: float
    E: float
    mu: float
    F_z: float
    moment_arm: str

    def arm(self, wheel: WheelParams) -> float:
        """Moment arm d of the lateral force: e (Eq. 9) or e + R gamma (Eq. 1)."""
        return self.e if self.moment_arm == "e" else self.e + wheel.R * wheel.gamma

    @property
    def cornering_stiffness(self) -> float:
        """K_y = mu F_z B C (Sect. 2.2) [N/rad]."""
        return self.mu * self.F_z * self.B * self.C


@dataclass(frozen=True)
class NesParams:
    m_s: float
    l: float
    K_NES: float
    C_NES: float
    delta_k_s: float
    delta_zeta_s: float
    enabled: tuple[bool, bool, bool, bool]
    damping_law: str = "linear"
    C_2: float = 0.0
    e_0: float = 0.0

    @property
    def omega_s(self) -> float:
        """omega_s = sqrt(K_NES/m_s) (Eq. 20)."""
        return math.sqrt(self.K_NES / self.m_s)

    @property
    def zeta_s(self) -> float:
        """zeta_s = C_NES/m_s (Eq. 20) [1/s]."""
        return self.C_NES / self.m_s


@dataclass(frozen=True)
class VehicleParams:
    m_v: float
    J_v: float
    l_f: float
    l_r: float
    d_T: float
    g: float
    wheel_loads: str


@dataclass(frozen=True)
class SimulationParams:
    speed: float
    dt: float
    initial_steer_angle: tuple[float, float, float, float]
    divergence_limit: float


@dataclass(frozen=True)
class Config:
    """The whole configuration; immutable. Use :meth:`replace` for a modified copy."""

    wheel: WheelParams
    tyre: TyreParams
    nes: NesParams
    vehicle: VehicleParams
    simulation: SimulationParams
    source: str = field(default="built-in defaults", compare=False)

    def flat(self) -> dict[str, Any]:
        """All keys as ``section.name`` -> value."""
        out: dict[str, Any] = {}
        for sec in ("wheel", "tyre", "nes", "vehicle", "simulation"):
            for k, v in dataclasses.asdict(getattr(self, sec)).items():
                out[f"{sec}.{k}"] = v
        return out

    def replace(self, **overrides: Any) -> Config:
        """Copy with ``{"section.name": value}`` overrides (keys with dots passed via ``**{...}``)."""
        flat = self.flat()
        flat.update(_normalise(overrides, flat))
        return _build(flat, self.source)

    def wheel_loads(self) -> tuple[float, float, float, float]:
        """Vertical load per wheel (FL, FR, RL, RR) [N]."""
        v = self.vehicle
        if v.wheel_loads == "uniform":
            return (self.tyre.F_z,) * 4
        L = v.l_f + v.l_r
        front = v.m_v * v.g * v.l_r / (2 * L)
        rear = v.m_v * v.g * v.l_f / (2 * L)
        return (front, front, rear, rear)


def _normalise(overrides: Mapping[str, Any], current: Mapping[str, Any]) -> dict[str, Any]:
    """Check keys (suggest the closest on a typo) and translate alias keys."""
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        if key in ALIASES:
            target = ALIASES[key]
            m_s = overrides.get("nes.m_s", current.get("nes.m_s", SPEC["nes.m_s"].default))
            spec = ParamSpec(key, 0.0, "", "", 0.0, None, False)
            v = spec.check_number(value)
            if target in overrides:
                raise ConfigError(f"{key} and {target} both given: set only one of them")
            out[target] = m_s * v * v if key == "nes.omega_s" else m_s * v
            continue
        if key not in SPEC:
            close = difflib.get_close_matches(key, list(SPEC) + list(ALIASES), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"unknown configuration key {key!r}{hint}")
        out[key] = value
    return out


def _build(flat: Mapping[str, Any], source: str) -> Config:
    checked = {k: SPEC[k].check(v) for k, v in flat.items()}
    missing = set(SPEC) - set(checked)
    if missing:
        raise ConfigError(f"missing keys: {sorted(missing)}")

    def sec(name: str, cls: type) -> Any:
        pre = name + "."
        return cls(**{k[len(pre):]: v for k, v in checked.items() if k.startswith(pre)})

    cfg = Config(
        wheel=sec("wheel", WheelParams),
        tyre=sec("tyre", TyreParams),
        nes=sec("nes", NesParams),
        vehicle=sec("vehicle", VehicleParams),
        simulation=sec("simulation", SimulationParams),
        source=source,
    )
    # cross-field rules
    if cfg.wheel.k_total <= 0:
        raise ConfigError("wheel.K_w + wheel.K_t*R*r*gamma^2 must be > 0")
    return cfg


def default_config() -> Config:
    """Built-in defaults (identical to config/shimmy.yaml; a test checks it)."""
    return _build({s.key: s.default for s in SCHEMA}, "built-in defaults")


def flatten_yaml(data: Any, prefix: str = "") -> dict[str, Any]:
    """``{"wheel": {"m_w": 30}}`` -> ``{"wheel.m_w": 30}``; lists are values (iterative: any depth)."""
    out: dict[str, Any] = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix.rstrip('.') or 'configuration'} must be a mapping, got {show_value(data)}")
    stack: list[tuple[Mapping[Any, Any], str]] = [(data, prefix)]
    while stack:
        node, pre = stack.pop()
        for k, v in node.items():
            key = f"{pre}{k}"
            if isinstance(v, Mapping):
                if len(out) + len(stack) > MAX_NODES:
                    raise ConfigError(f"more than {MAX_NODES} keys")
                stack.append((v, key + "."))
            else:
                out[key] = v
    return out


ROS_PARAMETERS = "ros__parameters"
ROS_NON_MODEL_SECTIONS = ("qos_overrides",)
"""Dotted parameter prefixes of the ROS form that are neither model sections nor misspellings."""


def _ros_unwrap(data: Mapping[str, Any]) -> Mapping[str, Any]:
    """Accept a ROS params file (``node: {ros__parameters: {...}}``) as well as the plain form.

    Returns ``data`` itself for the plain form. In the ROS form every top-level entry must be a
    node section holding a ``ros__parameters`` mapping (null: none)."""
    nodes = [k for k, v in data.items() if isinstance(v, Mapping) and ROS_PARAMETERS in v]
    if not nodes:
        return data
    merged: dict[str, Any] = {}
    for k, v in data.items():
        if not isinstance(v, Mapping) or ROS_PARAMETERS not in v:
            raise ConfigError(f"{k}: a ROS params file (sections {', '.join(map(str, nodes[:3]))} hold "
                              f"{ROS_PARAMETERS}) may only hold '<node>: {{{ROS_PARAMETERS}: ...}}' sections")
        params = v[ROS_PARAMETERS]
        if params is None:
            continue
        if not isinstance(params, Mapping):
            raise ConfigError(f"{k}.{ROS_PARAMETERS} must be a mapping of parameters, got {show_value(params)}")
        other = [str(x) for x in v if x != ROS_PARAMETERS]
        if other:
            raise ConfigError(f"{k}.{other[0]}: a node section holds only {ROS_PARAMETERS}")
        merged.update(params)
    return merged


def _ros_model_keys(file_flat: Mapping[str, Any]) -> dict[str, Any]:
    """The model keys of a ROS-form file; node-specific keys (publish_rate, ...) are skipped, but a
    dotted key whose section resembles a model section (``tyres.mu``) is refused: it would
    otherwise be silently ignored and the default used."""
    out: dict[str, Any] = {}
    for k, v in file_flat.items():
        sec = k.split(".")[0]
        if sec in MODEL_SECTIONS:
            out[k] = v
        elif "." in k and sec not in ROS_NON_MODEL_SECTIONS:
            close = difflib.get_close_matches(sec, MODEL_SECTIONS, n=1, cutoff=0.6)
            if close:
                raise ConfigError(f"unknown section {sec!r} of key {k!r} (did you mean {close[0]!r}?)")
    return out


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> Config:
    """Defaults, then the YAML file (plain or ROS ``ros__parameters`` form), then overrides.

    Keys of the file that belong to a ROS node but not to the model (e.g. ``publish_rate``) are
    ignored only inside the ROS form; in the plain form every key must be a model key. Every
    problem of the file is a ConfigError with one line: ``<file>: <line or key>: <problem>``.
    """
    flat: dict[str, Any] = {s.key: s.default for s in SCHEMA}
    source = "built-in defaults"
    if path is not None:
        p = Path(path)
        data = read_yaml_file(p) or {}
        try:
            if not isinstance(data, Mapping):
                raise ConfigError(f"must hold a mapping, got {show_value(data)}")
            unwrapped = _ros_unwrap(data)
            file_flat = flatten_yaml(unwrapped)
            if unwrapped is not data:  # ROS form: node-specific keys (publish_rate, ...) are not model keys
                file_flat = _ros_model_keys(file_flat)
            flat.update(_normalise(file_flat, flat))
            source = str(p)
            return _build(_with_overrides(flat, overrides), source)
        except ConfigError as err:
            raise ConfigError(_one_line(f"configuration file {p}: {err}")) from None
        except RecursionError:  # pragma: no cover - every walk above is iterative
            raise ConfigError(f"configuration file {p}: nesting too deep") from None
    return _build(_with_overrides(flat, overrides), source)


def _with_overrides(flat: dict[str, Any], overrides: Mapping[str, Any] | None) -> dict[str, Any]:
    if overrides:
        flat.update(_normalise(overrides, flat))
    return flat


def parse_set(items: Iterable[str]) -> dict[str, Any]:
    """Parse ``key=value`` strings (values in YAML syntax: ``nes.enabled=[true,false,true,true]``)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set {show_value(item)}: expected key=value")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = parse_yaml(v)
        except ConfigError as err:
            raise ConfigError(f"--set {show_value(item)}: value is {err}") from None
    return out


def config_to_yaml(cfg: Config) -> str:
    """Plain nested YAML of a configuration (what `shimmy config --dump` prints)."""
    nested: dict[str, dict[str, Any]] = {}
    for k, v in cfg.flat().items():
        sec, name = k.split(".", 1)
        nested.setdefault(sec, {})[name] = list(v) if isinstance(v, tuple) else v
    return yaml.safe_dump(nested, sort_keys=False)
