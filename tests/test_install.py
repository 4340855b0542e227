"""The package works when installed from a wheel, outside the source checkout.

A wheel of the checkout (``pip wheel --no-deps``) is installed into a fresh virtual environment in
a temporary directory; its heavy dependencies (numpy, scipy, numba, rclpy, ...) are not
reinstalled but taken from the project's ``.venv``: a ``.pth`` file appends the ``.venv``'s
site-packages *after* the fresh one's (plain path, so the ``.venv``'s own ``.pth`` files — the
editable install of the checkout among them — are not run). Every command runs with the
temporary directory as working directory and without the checkout on ``PYTHONPATH`` or
``AMENT_PREFIX_PATH``, so the data files (config/*.yaml, launch/) must come from the wheel
(``shimmy_ros.paths``). About 20 s (the wheel build).
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest
from rosproc import ROOT

pytestmark = pytest.mark.timeout(300)
SOURCES = ("pyproject.toml", "setup.py", "setup.cfg", "package.xml", "README.md", "resource", "config", "launch",
           "shimmy_ros")


def _clean_env(venv: Path) -> dict[str, str]:
    env = dict(os.environ)
    root = str(ROOT.resolve())
    for var in ("PYTHONPATH", "AMENT_PREFIX_PATH"):
        # keep the built interface packages (install/shimmy_msgs, ...), drop the checkout itself
        parts = [p for p in env.get(var, "").split(os.pathsep) if p and (not p.startswith(root)
                 or "/install/shimmy_msgs" in p or "/install/tf2_msgs" in p)]
        parts = [p for p in parts if p.rstrip("/") != root]
        env[var] = os.pathsep.join(parts)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(venv)
    env.pop("SHIMMY_ROOT", None)
    return env


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("install")
    # build from a copy of the package's files (setuptools writes build/ and *.egg-info in-tree)
    src = tmp / "src"
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            src.mkdir(exist_ok=True)
            shutil.copy2(p, src / name)
    wheels = tmp / "wheels"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "-w", str(wheels), str(src)], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    (wheel,) = wheels.glob("shimmy_ros-*.whl")
    v = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(v)], check=True, timeout=120)
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(v / "bin" / "python"), "install", "-q",
                        "--no-deps", "--no-index", str(wheel)], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    (fresh_site,) = v.glob("lib/python3*/site-packages")
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    (fresh_site / "zz_project_deps.pth").write_text("\n".join(deps) + "\n")
    return v


def run_in(venv: Path, *argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(argv), cwd=cwd, env=_clean_env(venv), capture_output=True, text=True, timeout=120)


def test_installed_package_is_the_wheel_and_finds_its_data(venv: Path, tmp_path: Path) -> None:
    code = ("import shimmy_ros, shimmy_ros.paths as p\n"
            "print(shimmy_ros.__file__)\nprint(p.default_params_file())\nprint(p.default_experiment_file())\n"
            "print(p.data_file('launch/shimmy.launch.py'))")
    r = run_in(venv, str(venv / "bin" / "python"), "-c", code, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    pkg, params, experiments, launch = (Path(x) for x in r.stdout.split())
    assert pkg.is_relative_to(venv) and not pkg.resolve().is_relative_to(ROOT.resolve()), pkg
    share = venv / "share" / "shimmy_ros"
    assert params == share / "config" / "shimmy.yaml"
    assert params.read_text() == (ROOT / "config" / "shimmy.yaml").read_text()
    assert experiments == share / "config" / "experiment.yaml"
    assert launch == share / "launch" / "shimmy.launch.py"
    assert (venv / "share" / "ament_index" / "resource_index" / "packages" / "shimmy_ros").is_file()


def test_installed_commands_run_outside_the_checkout(venv: Path, tmp_path: Path) -> None:
    bin_ = venv / "bin"
    r = run_in(venv, str(bin_ / "shimmy"), "config", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert '"key": "simulation.speed"' in r.stdout
    r = run_in(venv, str(bin_ / "shimmy"), "config", "--config", str(venv / "share/shimmy_ros/config/shimmy.yaml"),
               cwd=tmp_path)
    assert r.returncode == 0 and "shimmy.yaml" in r.stdout, r.stderr
    # the default experiment file and params file come from the wheel's share/
    r = run_in(venv, str(bin_ / "shimmy"), "run-experiment", "--list", cwd=tmp_path)
    assert r.returncode == 0 and "smoke" in r.stdout, r.stdout + r.stderr
    r = run_in(venv, str(bin_ / "bringup"), "--dry-run", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert f"--params-file {venv / 'share/shimmy_ros/config/shimmy.yaml'}" in r.stdout, r.stdout
    r = run_in(venv, str(bin_ / "shimmy"), "--help", cwd=tmp_path)
    assert r.returncode == 0 and "run-experiment" in r.stdout, r.stderr


def test_installed_node_help(venv: Path, tmp_path: Path) -> None:
    pytest.importorskip("rclpy")
    r = run_in(venv, str(venv / "bin" / "chassis_sim"), "--help", cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("usage: chassis_sim") and "/chassis/wheel_states" in r.stdout
