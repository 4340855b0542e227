"""ROS 2 ``.msg`` definitions: find them, concatenate them into rosbag2 ``ros2msg`` schemas, parse them.

No ROS import: definitions are read from ``share/<pkg>/msg/<Type>.msg`` under each prefix of an
explicit search path and of ``AMENT_PREFIX_PATH`` (the layout of every ROS 2 install space, of a
colcon ``install/<pkg>`` folder and of the pip-wheel venv).

The schema text is built the way rosbag2 does (``rosbag2_cpp`` ``LocalMessageDefinitionSource``):
the root ``.msg`` text unchanged, then every dependency once, depth first, the dependencies of
one file in sorted order, each preceded by ``"\\n" + "=" * 80 + "\\nMSG: pkg/Type\\n"``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .errors import MessageDefinitionError, MessageDefinitionNotFound

PathLike = str | os.PathLike[str]

#: Primitive field types of the ``.msg`` format (rosbag2's list plus ``wstring``).
PRIMITIVE_TYPES = frozenset(
    {
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    }
)

SEPARATOR = "=" * 80
MAX_DEPTH = 50

# Field types of a .msg text, exactly as rosbag2 matches them ("foo_msgs/Bar" in "foo_msgs/Bar[] bar").
_DEP_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_NAME = r"[A-Za-z][A-Za-z0-9_]*"
_TYPE_NAME_RE = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")
_FIELD_TYPE_RE = re.compile(
    rf"^(?P<base>{_NAME}(?:/{_NAME}){{0,2}})(?:<=(?P<sbound>\d+))?(?:\[(?P<arr>(?:<=)?\d*)\])?$"
)
_CONSTANT_RE = re.compile(rf"^({_NAME})\s*=\s*(.*)$")
_SECTION_SPLIT_RE = re.compile(r"^={3,}[ \t]*$", flags=re.MULTILINE)
_MSG_LINE_RE = re.compile(r"^MSG:[ \t]+(\S+)[ \t]*$", flags=re.MULTILINE)


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``(pkg, 'msg', Type)``; raises on anything else."""
    match = _TYPE_NAME_RE.match(type_name.strip())
    if not match:
        raise MessageDefinitionError(
            f"message type name {type_name!r} not understood: expected 'pkg/msg/Type' or 'pkg/Type'"
        )
    pkg, ns, name = match.groups()
    return pkg, ns or "msg", name


def full_type_name(type_name: str) -> str:
    """``'std_msgs/Header'`` -> ``'std_msgs/msg/Header'`` (the name rosbag2 uses for topics)."""
    pkg, ns, name = split_type_name(type_name)
    return f"{pkg}/{ns}/{name}"


def short_type_name(type_name: str) -> str:
    """``'std_msgs/msg/Header'`` -> ``'std_msgs/Header'`` (the form of ``MSG:`` lines)."""
    pkg, _, name = split_type_name(type_name)
    return f"{pkg}/{name}"


def search_path(extra: Iterable[PathLike] | None = None) -> list[Path]:
    """The prefixes searched for definitions: ``extra`` first, then ``AMENT_PREFIX_PATH``, no duplicates."""
    out: list[Path] = []
    seen: set[str] = set()
    entries: list[PathLike] = list(extra or [])
    entries += [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for entry in entries:
        p = Path(entry)
        key = str(p)
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out


def _candidates(prefix: Path, pkg: str, ns: str, name: str) -> list[Path]:
    # An install prefix holds share/<pkg>/...; a share folder itself (or a source tree of
    # packages) holds <pkg>/... directly.
    return [prefix / "share" / pkg / ns / f"{name}.msg", prefix / pkg / ns / f"{name}.msg"]


def find_definition(type_name: str, paths: Sequence[PathLike] | None = None, *, needed_by: str | None = None) -> Path:
    """Path of the ``.msg`` file of ``type_name`` (``pkg/msg/Type`` or ``pkg/Type``).

    ``paths`` are searched before ``AMENT_PREFIX_PATH``; each is an install prefix
    (``<p>/share/<pkg>/msg/<Type>.msg``) or a folder of packages (``<p>/<pkg>/msg/<Type>.msg``);
    ``AMENT_PREFIX_PATH`` entries are install prefixes. Raises :class:`MessageDefinitionNotFound`
    naming the type and every path looked at.
    """
    pkg, ns, name = split_type_name(type_name)
    looked: list[str] = []
    explicit = {str(Path(p)) for p in (paths or [])}
    for prefix in search_path(paths):
        cands = _candidates(prefix, pkg, ns, name)
        for cand in cands if str(prefix) in explicit else cands[:1]:
            looked.append(str(cand))
            if cand.is_file():
                return cand
    raise MessageDefinitionNotFound(full_type_name(type_name), looked, needed_by=needed_by)


def read_definition(type_name: str, paths: Sequence[PathLike] | None = None) -> str:
    """The raw text of the ``.msg`` file of ``type_name``."""
    path = find_definition(type_name, paths)
    with open(path, encoding="utf-8", newline="") as f:
        return f.read()


def definition_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, ``pkg/Type`` form, sorted, as rosbag2 finds them."""
    deps: set[str] = set()
    for match in _DEP_RE.finditer(text):
        typ = match.group(1)
        if typ in PRIMITIVE_TYPES:
            continue
        if "/" not in typ:
            typ = f"{package}/{typ}"
        else:
            try:
                typ = short_type_name(typ)
            except MessageDefinitionError:
                pass  # keep as written; lookup will report it
        deps.add(typ)
    return sorted(deps)


class MessageDefinitions:
    """Cached lookup of ``.msg`` texts and of the ``ros2msg`` schemas built from them."""

    def __init__(self, paths: Iterable[PathLike] | None = None):
        self.paths: list[Path] = [Path(p) for p in (paths or [])]
        self._texts: dict[str, str] = {}
        self._schemas: dict[str, str] = {}
        self._hashes: dict[str, str] = {}

    def text(self, type_name: str, *, needed_by: str | None = None) -> str:
        key = short_type_name(type_name)
        if key not in self._texts:
            path = find_definition(key, self.paths, needed_by=needed_by)
            with open(path, encoding="utf-8", newline="") as f:
                self._texts[key] = f.read()
        return self._texts[key]

    def type_hash(self, type_name: str) -> str:
        """The ``RIHS01_...`` type hash from the ``share/<pkg>/msg/<Type>.json`` type description
        that rosidl installs next to the ``.msg`` file; ``""`` when there is none."""
        key = short_type_name(type_name)
        if key in self._hashes:
            return self._hashes[key]
        value = ""
        try:
            path = find_definition(key, self.paths).with_suffix(".json")
            with open(path, encoding="utf-8") as f:
                doc = json.load(f)
            full = full_type_name(key)
            for entry in doc.get("type_hashes", []):
                if entry.get("type_name") == full:
                    value = str(entry.get("hash_string", ""))
                    break
        except (OSError, ValueError, AttributeError, MessageDefinitionError):
            value = ""
        self._hashes[key] = value
        return value

    def schema(self, type_name: str) -> str:
        """The rosbag2 ``ros2msg`` schema text of ``type_name`` with all its dependencies."""
        root = short_type_name(type_name)
        if root in self._schemas:
            return self._schemas[root]
        seen: set[str] = set()
        root_full = full_type_name(type_name)

        def append(name: str, depth: int) -> str:
            if depth <= 0:
                raise MessageDefinitionError(f"maximum nesting depth reached resolving {root_full}")
            text = self.text(name, needed_by=None if name == root else root_full)
            out = text
            for dep in definition_dependencies(text, split_type_name(name)[0]):
                if dep not in seen:
                    seen.add(dep)
                    out += "\n" + SEPARATOR + "\nMSG: " + dep + "\n" + append(dep, depth - 1)
            return out

        result = append(root, MAX_DEPTH)
        self._schemas[root] = result
        return result


def build_schema(type_name: str, paths: Iterable[PathLike] | None = None) -> str:
    """The rosbag2 ``ros2msg`` schema text of ``type_name`` (see :class:`MessageDefinitions`)."""
    return MessageDefinitions(paths).schema(type_name)


# --------------------------------------------------------------------------------------------
# Parsing (used by the reader to lay out arrays)


@dataclass(frozen=True)
class FieldSpec:
    """One field of a message definition.

    ``base_type`` is a primitive name or ``pkg/Type``; ``array`` is ``None`` (scalar), ``"fixed"``
    (``T[N]``, ``size`` = N), ``"bounded"`` (``T[<=N]``) or ``"dynamic"`` (``T[]``).
    """

    name: str
    base_type: str
    array: str | None = None
    size: int | None = None
    string_bound: int | None = None
    default: str | None = None

    @property
    def is_primitive(self) -> bool:
        return self.base_type in PRIMITIVE_TYPES


@dataclass(frozen=True)
class ConstantSpec:
    name: str
    base_type: str
    value: str


@dataclass(frozen=True)
class MessageSpec:
    """A parsed ``.msg`` definition (``type_name`` in ``pkg/Type`` form)."""

    type_name: str
    fields: tuple[FieldSpec, ...]
    constants: tuple[ConstantSpec, ...] = ()

    def field(self, name: str) -> FieldSpec | None:
        for f in self.fields:
            if f.name == name:
                return f
        return None

    @property
    def has_header(self) -> bool:
        """True when the first-level field ``header`` is a ``std_msgs/Header``."""
        f = self.field("header")
        return f is not None and f.base_type == "std_msgs/Header" and f.array is None


def _strip_comment(line: str) -> str:
    if "#" not in line:
        return line
    quote: str | None = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


def parse_definition(text: str, type_name: str) -> MessageSpec:
    """Parse one ``.msg`` text (no ``MSG:`` sections) of type ``type_name``."""
    pkg = split_type_name(type_name)[0]
    fields: list[FieldSpec] = []
    constants: list[ConstantSpec] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = _strip_comment(raw).strip()
        if not line:
            continue
        parts = line.split(None, 1)
        if len(parts) < 2:
            raise MessageDefinitionError(f"{type_name} line {lineno}: expected 'type name', got {raw!r}")
        type_str, rest = parts[0], parts[1].strip()
        m = _FIELD_TYPE_RE.match(type_str)
        if not m:
            raise MessageDefinitionError(f"{type_name} line {lineno}: bad field type {type_str!r}")
        base = m.group("base")
        if base not in PRIMITIVE_TYPES:
            base = short_type_name(base) if "/" in base else f"{pkg}/{base}"
        cm = _CONSTANT_RE.match(rest)
        if cm:
            constants.append(ConstantSpec(cm.group(1), base, cm.group(2).strip()))
            continue
        name_default = rest.split(None, 1)
        name = name_default[0]
        if not re.fullmatch(_NAME, name):
            raise MessageDefinitionError(f"{type_name} line {lineno}: bad field name {name!r}")
        arr = m.group("arr")
        array: str | None = None
        size: int | None = None
        if arr is not None:
            if arr == "":
                array = "dynamic"
            elif arr.startswith("<="):
                array, size = "bounded", int(arr[2:])
            else:
                array, size = "fixed", int(arr)
        sbound = int(m.group("sbound")) if m.group("sbound") else None
        default = name_default[1].strip() if len(name_default) > 1 else None
        fields.append(FieldSpec(name, base, array, size, sbound, default))
    return MessageSpec(short_type_name(type_name), tuple(fields), tuple(constants))


def split_schema(schema_name: str, schema_text: str) -> dict[str, str]:
    """Split a concatenated ``ros2msg`` schema into ``{'pkg/Type': text}``, the root first."""
    out: dict[str, str] = {}
    current = short_type_name(schema_name)
    for i, section in enumerate(_SECTION_SPLIT_RE.split(schema_text)):
        m = _MSG_LINE_RE.search(section)
        if m:
            current = short_type_name(m.group(1))
            section = section[: m.start()] + section[m.end() :]
        elif i > 0:
            raise MessageDefinitionError(f"schema of {schema_name}: section {i} has no 'MSG: pkg/Type' line")
        out.setdefault(current, section)
    return out


def parse_schema(schema_name: str, schema_text: str) -> dict[str, MessageSpec]:
    """Parse a concatenated ``ros2msg`` schema: ``{'pkg/Type': MessageSpec}`` for the root and deps."""
    return {name: parse_definition(text, name) for name, text in split_schema(schema_name, schema_text).items()}


def type_closure(root: str, specs: dict[str, MessageSpec]) -> Sequence[str]:
    """Names of ``root`` and every type it uses, checking that each has a spec."""
    order: list[str] = []
    todo = [short_type_name(root)]
    while todo:
        name = todo.pop()
        if name in order:
            continue
        if name not in specs:
            raise MessageDefinitionError(f"definition of {name} (used by {root}) missing from the schema")
        order.append(name)
        todo += [f.base_type for f in specs[name].fields if not f.is_primitive]
    return order
