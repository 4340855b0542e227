"""The README stays true: parameter table generated from the schema, CI runs the README's test command."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_parameter_table_is_current() -> None:
    spec = importlib.util.spec_from_file_location("upd", ROOT / "scripts" / "update_readme_params.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = (ROOT / "README.md").read_text()
    assert mod.render(text) == text, "run: python scripts/update_readme_params.py"
    assert "`nes.K_NES`" in text


def test_ci_runs_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    ci = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()
          if ln.strip() and not ln.startswith("#") and not ln.startswith("set ") and not ln.startswith("cd ")]
    assert ci == ["make test"]
    assert "make test    #" in readme and "make demo    #" in readme
