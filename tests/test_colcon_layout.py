"""The ROS 2 package layout: colcon finds both packages, builds shimmy_ros into the layout that
`ros2 run` / `ros2 launch` use, and the launch file is well-formed.

colcon (from the venv) builds the ament_python package at the repository root into tmp_path; the
interface package (msg_defs/) is not rebuilt here (scripts/build_msgs.sh does that).
"""

from __future__ import annotations

import importlib.util
import os
import py_compile
import shutil
import subprocess
import sys
import types
from pathlib import Path
from typing import Any

import pytest
import tomllib  # Python >= 3.11 (the project venv)
from rosproc import ROOT

EXECUTABLES = {
    "chassis_sim": "shimmy_ros.nodes.chassis_sim:main",
    "shimmy_estimator": "shimmy_ros.nodes.shimmy_estimator:main",
    "steer_by_wire": "shimmy_ros.nodes.steer_by_wire:main",
    "recorder": "shimmy_ros.nodes.recorder:main",
    "bringup": "shimmy_ros.bringup:main",
    "experiment_runner": "shimmy_ros.nodes.experiment_runner:main",
    "shimmy": "shimmy_ros.cli:main",
}
LAUNCH_FILE = ROOT / "launch" / "shimmy.launch.py"
COLCON = shutil.which("colcon") or str(Path(sys.executable).with_name("colcon"))


def colcon(args: list[str], cwd: Path, tmp: Path, timeout: float = 120.0) -> str:
    """Run colcon with logs under `tmp`, no user defaults; return stdout+stderr (assert rc 0)."""
    env = dict(os.environ)
    env["COLCON_HOME"] = str(tmp / "colcon_home")  # no ~/.colcon/defaults.yaml
    env.pop("COLCON_DEFAULTS_FILE", None)
    out = subprocess.run(
        [COLCON, "--log-base", str(tmp / "log"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert out.returncode == 0, f"colcon {' '.join(args)} failed:\n{out.stdout}\n{out.stderr}"
    return out.stdout + out.stderr


def listed(output: str) -> dict[str, str]:
    """{package name: path} from `colcon list` output."""
    packages = {}
    for line in output.splitlines():
        parts = line.split("\t")
        if len(parts) == 3:
            packages[parts[0]] = parts[1]
    return packages


# --- discovery ------------------------------------------------------------------------------------


def test_plain_colcon_at_root_finds_both_packages(tmp_path: Path) -> None:
    """colcon_defaults.yaml at the root adds msg_defs/ as a base path."""
    packages = listed(colcon(["list"], ROOT, tmp_path))
    assert packages == {"shimmy_msgs": "msg_defs", "shimmy_ros": "."}


def test_explicit_base_paths_find_both_packages(tmp_path: Path) -> None:
    """The command documented for use without the defaults file (other working directory)."""
    packages = listed(colcon(["list", "--base-paths", str(ROOT), str(ROOT / "msg_defs")], tmp_path, tmp_path))
    assert set(packages) == {"shimmy_msgs", "shimmy_ros"}
    # why the second base path is needed: colcon stops crawling below the root package
    packages = listed(colcon(["list", "--base-paths", str(ROOT)], tmp_path, tmp_path))
    assert set(packages) == {"shimmy_ros"}


def test_package_manifests_are_valid() -> None:
    from catkin_pkg.package import parse_package

    ros = parse_package(str(ROOT / "package.xml"))
    ros.validate()
    assert (ros.name, ros.package_format, ros.get_build_type()) == ("shimmy_ros", 3, "ament_python")
    exec_deps = {d.name for d in ros.exec_depends}
    assert {
        "rclpy",
        "std_msgs",
        "geometry_msgs",
        "diagnostic_msgs",
        "rosgraph_msgs",
        "std_srvs",
        "shimmy_msgs",
        "python3-numpy",
        "python3-scipy",
    } <= exec_deps
    msgs = parse_package(str(ROOT / "msg_defs" / "package.xml"))
    msgs.validate()
    assert (msgs.name, msgs.get_build_type()) == ("shimmy_msgs", "ament_cmake")
    assert "rosidl_interface_packages" in [g.name for g in msgs.member_of_groups]
    assert {"std_msgs", "builtin_interfaces"} <= {d.name for d in msgs.build_depends}
    with open(ROOT / "pyproject.toml", "rb") as f:
        pyproject = tomllib.load(f)["project"]
    assert pyproject["name"] == ros.name
    assert pyproject["version"] == ros.version == msgs.version


def test_console_scripts_are_declared_once_in_pyproject() -> None:
    with open(ROOT / "pyproject.toml", "rb") as f:
        pyproject = tomllib.load(f)
    assert pyproject["project"]["scripts"] == EXECUTABLES
    # colcon-python-setup-py literal_evals repr(Distribution); a SpecifierSet breaks that
    assert "requires-python" not in pyproject["project"]


# --- colcon build of shimmy_ros -------------------------------------------------------------------


@pytest.fixture(scope="module", params=["copy", "symlink"])
def installed(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """install/shimmy_ros of a colcon build of the root package (plain and --symlink-install)."""
    tmp = tmp_path_factory.mktemp(f"colcon_{request.param}")
    args = [
        "build",
        "--paths",
        str(ROOT),
        "--build-base",
        str(tmp / "build"),
        "--install-base",
        str(tmp / "install"),
        "--event-handlers",
        "status-",
        "console_start_end-",
    ]
    if request.param == "symlink":
        args.append("--symlink-install")
    colcon(args, tmp, tmp)
    return tmp / "install" / "shimmy_ros"


def test_executables_where_ros2_run_looks(installed: Path) -> None:
    lib = installed / "lib" / "shimmy_ros"
    assert sorted(p.name for p in lib.iterdir()) == sorted(EXECUTABLES)
    for name in EXECUTABLES:
        exe = lib / name
        assert exe.is_file(), name
        assert os.access(exe, os.X_OK), f"{exe} is not executable"
        lines = exe.read_text().splitlines()
        assert lines[0].startswith("#!") and "python" in lines[0], lines[0]
        assert any(f"'console_scripts', '{name}'" in line for line in lines), exe.read_text()
    assert not (installed / "bin").exists(), "console scripts must go to lib/shimmy_ros, not bin"


def test_share_files_and_ament_index(installed: Path) -> None:
    share = installed / "share" / "shimmy_ros"
    marker = installed / "share" / "ament_index" / "resource_index" / "packages" / "shimmy_ros"
    assert marker.is_file()
    assert (share / "package.xml").read_text() == (ROOT / "package.xml").read_text()
    config = sorted(p.name for p in (share / "config").iterdir())
    assert config == sorted(p.name for p in (ROOT / "config").glob("*.yaml"))
    assert "shimmy.yaml" in config  # the default params file of the launch file
    assert (share / "config" / "shimmy.yaml").read_text() == (ROOT / "config" / "shimmy.yaml").read_text()
    launch = sorted(p.name for p in (share / "launch").iterdir())
    assert launch == sorted(p.name for p in (ROOT / "launch").glob("*.py"))
    assert "shimmy.launch.py" in launch


def test_python_package_is_installed(installed: Path) -> None:
    site = installed / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    if (site / "shimmy_ros").exists():  # plain install: a copy
        assert (site / "shimmy_ros" / "__init__.py").is_file()
    else:  # --symlink-install: setup.py develop, an egg-link to the build directory
        egg_link = site / "shimmy-ros.egg-link"
        assert egg_link.is_file(), sorted(p.name for p in site.iterdir())
        build_dir = Path(egg_link.read_text().split()[0])
        assert (build_dir / "shimmy_ros").resolve() == (ROOT / "shimmy_ros").resolve()


# --- launch file ----------------------------------------------------------------------------------


def test_launch_file_compiles(tmp_path: Path) -> None:
    py_compile.compile(str(LAUNCH_FILE), cfile=str(tmp_path / "launch.pyc"), doraise=True)


class _Recorded:
    """Stand-in for launch / launch_ros classes: records its arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args
        self.kwargs = kwargs

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and vars(self) == vars(other)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.args}, {self.kwargs})"


def _stub_classes() -> dict[str, Any]:
    names = [
        "LaunchDescription",
        "DeclareLaunchArgument",
        "LaunchConfiguration",
        "PathJoinSubstitution",
        "Node",
        "FindPackageShare",
        "ParameterValue",
    ]
    return {name: type(name, (_Recorded,), {}) for name in names}


def test_launch_description_structure(monkeypatch: pytest.MonkeyPatch) -> None:
    """Run generate_launch_description() against stand-ins of launch/launch_ros (not on pip)."""
    c = _stub_classes()
    modules = {
        "launch": {"LaunchDescription": c["LaunchDescription"]},
        "launch.actions": {"DeclareLaunchArgument": c["DeclareLaunchArgument"]},
        "launch.substitutions": {
            "LaunchConfiguration": c["LaunchConfiguration"],
            "PathJoinSubstitution": c["PathJoinSubstitution"],
        },
        "launch_ros": {},
        "launch_ros.actions": {"Node": c["Node"]},
        "launch_ros.substitutions": {"FindPackageShare": c["FindPackageShare"]},
        "launch_ros.parameter_descriptions": {"ParameterValue": c["ParameterValue"]},
    }
    for name, attrs in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("shimmy_launch_under_test", LAUNCH_FILE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    ld: Any = module.generate_launch_description()
    assert isinstance(ld, c["LaunchDescription"])
    (entities,) = ld.args
    arguments = {e.args[0]: e.kwargs for e in entities if isinstance(e, c["DeclareLaunchArgument"])}
    nodes = [e for e in entities if isinstance(e, c["Node"])]

    assert arguments["use_sim_time"]["default_value"] == "false"
    params_file = c["LaunchConfiguration"]("params_file")
    assert arguments["params_file"]["default_value"] == c["PathJoinSubstitution"](
        [c["FindPackageShare"]("shimmy_ros"), "config", "shimmy.yaml"]
    )
    assert (ROOT / "config" / "shimmy.yaml").is_file()

    by_exe = {n.kwargs["executable"]: n.kwargs for n in nodes}
    assert len(nodes) == 4
    assert set(by_exe) == {"chassis_sim", "shimmy_estimator", "steer_by_wire", "recorder"}
    use_sim_time = c["LaunchConfiguration"]("use_sim_time")
    sim_time = {"use_sim_time": c["ParameterValue"](use_sim_time, value_type=bool)}
    for exe, kwargs in by_exe.items():
        assert kwargs["package"] == "shimmy_ros"
        assert kwargs["parameters"][0] == params_file, exe
        expected = [params_file] if exe == "chassis_sim" else [params_file, sim_time]
        assert kwargs["parameters"] == expected, exe
