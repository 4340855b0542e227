"""Layering rules checked on the source: the state/parameter layout lives only in the core, and the
core imports neither ROS nor matplotlib."""

from __future__ import annotations

import ast
import re
from pathlib import Path

from shimmy_ros.core import model

PKG = Path(__file__).resolve().parents[1] / "shimmy_ros"
LAYOUT_NAMES = sorted(n for n in vars(model) if re.fullmatch(r"P_[A-Z0-9_]+", n)) + ["WHEEL_OFFSET"]


def _py_files(root: Path) -> list[Path]:
    return sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)


def layout_uses(root: Path, core: Path) -> list[str]:
    """``file:line`` of every use of a parameter-vector index (``P_*``) or ``WHEEL_OFFSET`` outside ``core``."""
    pattern = re.compile(r"\b(" + "|".join(map(re.escape, LAYOUT_NAMES)) + r")\b")
    hits = []
    for path in _py_files(root):
        if core in path.parents:
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            m = pattern.search(line)
            if m:
                hits.append(f"{path.relative_to(root.parent)}:{i}: {m.group(1)}")
    return hits


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_the_layout_names_are_known() -> None:
    assert "P_U" in LAYOUT_NAMES and "P_DREF4" in LAYOUT_NAMES and len(LAYOUT_NAMES) > 30


def test_no_parameter_index_or_state_offset_outside_the_core() -> None:
    hits = layout_uses(PKG, PKG / "core")
    assert not hits, "use shimmy_ros.core.vehicle (VehicleSim, state_views) instead of:\n" + "\n".join(hits)


def test_the_check_finds_a_use(tmp_path: Path) -> None:
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "ok.py").write_text("k = WHEEL_OFFSET + 5\n")
    (tmp_path / "nodes").mkdir()
    (tmp_path / "nodes" / "bad.py").write_text("x = 1\nu = p[P_U]\n")
    assert layout_uses(tmp_path, tmp_path / "core") == [f"{tmp_path.name}/nodes/bad.py:2: P_U"]


def test_the_core_imports_no_ros_and_no_matplotlib() -> None:
    banned = ("rclpy", "matplotlib", "shimmy_msgs", "rosbag2_py", "std_msgs", "geometry_msgs")
    bad = []
    for path in _py_files(PKG / "core"):
        for mod in imported_modules(path):
            if mod.split(".")[0] in banned or mod.startswith(("shimmy_ros.nodes", "shimmy_ros.analysis")):
                bad.append(f"{path.relative_to(PKG.parent)} imports {mod}")
    assert not bad, "\n".join(bad)


def test_no_module_imports_another_modules_private_names() -> None:
    bad = []
    for path in _py_files(PKG):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("shimmy_ros"):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        bad.append(f"{path.relative_to(PKG.parent)}:{node.lineno} imports {node.module}.{a.name}")
    assert not bad, "\n".join(bad)


def test_reading_nodes_start_without_the_compiler() -> None:
    """The recorder and the message conversion only read states: importing them must not load numba
    (about half of a recorder's start-up CPU; the state layout's home is core/layout.py)."""
    import subprocess
    import sys

    code = ("import sys, shimmy_ros.nodes.recorder, shimmy_ros.nodes.convert; "
            "print(sorted(m for m in sys.modules if m == 'numba' or m.startswith('numba.'))[:3])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]", f"numba loaded by the recorder's imports: {out.stdout.strip()}"
