"""docs/nodes.md's parameter tables are the ones generated from the nodes' specs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("shimmy_msgs.msg", reason="shimmy_msgs not built (scripts/build_msgs.sh)")

DOC = Path(__file__).resolve().parents[1] / "docs" / "nodes.md"
SECTIONS = {"chassis_sim: node settings": "shimmy_ros.nodes.chassis_sim",
            "shimmy_estimator": "shimmy_ros.nodes.shimmy_estimator",
            "steer_by_wire": "shimmy_ros.nodes.steer_by_wire"}


def doc_tables(text: str) -> dict[str, str]:
    """The first table after each '#### <title>' heading."""
    out = {}
    for m in re.finditer(r"^#### (.+)\n\n((?:\|.*\n)+)", text, re.M):
        out[m.group(1).strip()] = m.group(2)
    return out


def test_node_parameter_tables_are_generated() -> None:
    import importlib

    from shimmy_ros.nodes.parameters import parameter_markdown

    tables = doc_tables(DOC.read_text())
    for title, module in SECTIONS.items():
        specs = importlib.import_module(module).NODE_SPECS
        assert tables.get(title) == parameter_markdown(specs), (
            f"docs/nodes.md '#### {title}' differs from the specs: regenerate with "
            f"python -c 'from shimmy_ros.nodes.parameters import parameter_markdown; "
            f"from {module} import NODE_SPECS; print(parameter_markdown(NODE_SPECS))'")
