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
import signal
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


# --- the workspace's install/shimmy_ros (scripts/setup.sh → scripts/build_package.sh) -------------


def test_setup_installed_the_package_where_ros2_run_finds_it(tmp_path: Path) -> None:
    """What `ros2 run shimmy_ros chassis_sim` does (ros2pkg's get_executable_path): the package prefix
    from the ament index on AMENT_PREFIX_PATH (scripts/env.sh), then <prefix>/lib/shimmy_ros/<exe>."""
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    prefix = Path(get_package_prefix("shimmy_ros"))
    assert prefix == ROOT / "install" / "shimmy_ros", f"{prefix}: run scripts/setup.sh (AMENT_PREFIX_PATH?)"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "shimmy_ros").is_file()
    share = Path(get_package_share_directory("shimmy_ros"))
    assert (share / "config" / "shimmy.yaml").read_text() == (ROOT / "config" / "shimmy.yaml").read_text()
    assert (share / "launch" / "shimmy.launch.py").read_text() == LAUNCH_FILE.read_text()
    lib = prefix / "lib" / "shimmy_ros"
    assert sorted(p.name for p in lib.iterdir()) == sorted(EXECUTABLES)
    for name in EXECUTABLES:
        assert os.access(lib / name, os.X_OK), name
    r = subprocess.run([str(lib / "chassis_sim"), "--help"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("usage: chassis_sim"), r.stdout + r.stderr
    r = subprocess.run([str(lib / "bringup"), "--dry-run"], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and "chassis_sim" in r.stdout, r.stderr


# --- launch file ----------------------------------------------------------------------------------


def test_launch_file_compiles(tmp_path: Path) -> None:
    py_compile.compile(str(LAUNCH_FILE), cfile=str(tmp_path / "launch.pyc"), doraise=True)


class _Recorded:
    """Stand-in for a launch / launch_ros class: records its arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args
        self.kwargs = kwargs

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and vars(self) == vars(other)

    def __hash__(self) -> int:
        return id(self)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.args}, {self.kwargs})"


class _LaunchConfiguration(_Recorded):
    def perform(self, context: dict[str, str]) -> str:
        return context[self.args[0]]


LAUNCH_API = {
    "launch": ["LaunchDescription"],
    "launch.actions": ["DeclareLaunchArgument", "EmitEvent", "LogInfo", "OpaqueFunction", "RegisterEventHandler",
                       "TimerAction"],
    "launch.event_handlers": ["OnProcessExit"],
    "launch.events": ["Shutdown", "matches_action"],
    "launch.events.process": ["SignalProcess"],
    "launch.substitutions": ["LaunchConfiguration"],
    "launch_ros": [],
    "launch_ros.actions": ["Node"],
}
"""The names the launch file imports: a fake of each (launch/launch_ros have no pip wheels)."""


@pytest.fixture
def fake_launch(monkeypatch: pytest.MonkeyPatch) -> tuple[Any, dict[str, Any]]:
    """The launch file's module, loaded against recording fakes of launch/launch_ros."""
    c: dict[str, Any] = {}
    for mod, names in LAUNCH_API.items():
        module = types.ModuleType(mod)
        for name in names:
            c[name] = _LaunchConfiguration if name == "LaunchConfiguration" else type(name, (_Recorded,), {})
            setattr(module, name, c[name])
        monkeypatch.setitem(sys.modules, mod, module)
    spec = importlib.util.spec_from_file_location("shimmy_launch_under_test", LAUNCH_FILE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module, c


def _expand(module: Any, c: dict[str, Any], **values: str) -> tuple[list[Any], list[Any], dict[str, Any]]:
    """generate_launch_description() evaluated with launch arguments ``values`` (others: defaults):
    (declared arguments, actions of the OpaqueFunction, {executable: Node})."""
    ld = module.generate_launch_description()
    (entities,) = ld.args
    declared = [e for e in entities if isinstance(e, c["DeclareLaunchArgument"])]
    (opaque,) = [e for e in entities if isinstance(e, c["OpaqueFunction"])]
    context = {e.args[0]: e.kwargs["default_value"] for e in declared} | values
    actions = opaque.kwargs["function"](context)
    nodes: dict[str, Any] = {}
    for a in actions:
        for n in [a] if isinstance(a, c["Node"]) else a.kwargs.get("actions", []):
            if isinstance(n, c["Node"]):
                nodes[n.kwargs["executable"]] = n
    return declared, actions, nodes


def test_launch_arguments_are_bringups_options(fake_launch: tuple[Any, dict[str, Any]]) -> None:
    from shimmy_ros import bringup, suite

    module, c = fake_launch
    declared, _, _ = _expand(module, c)
    assert [(e.args[0], e.kwargs["default_value"]) for e in declared] == [(n, d) for n, d, _ in suite.LAUNCH_ARGUMENTS]
    # every bringup option is a launch argument (same name with _), and the defaults agree
    options = {a.dest for a in bringup.build_parser()._actions} - {"help", "dry_run"}
    renamed = {"no_estimator": "estimator", "no_steer_by_wire": "steer_by_wire"}
    assert {renamed.get(o, o) for o in options} <= {n for n, _, _ in suite.LAUNCH_ARGUMENTS} | {"record"}
    assert suite.options_from_strings({n: d for n, d, _ in suite.LAUNCH_ARGUMENTS}) == suite.SuiteOptions()


@pytest.mark.parametrize("values, argv", [
    ({}, []),
    ({"fast": "true", "duration": "30", "record": "true", "record_dir": "/tmp/bags", "speed": "25",
      "max_rtf": "10"}, ["--fast", "--duration", "30", "--record", "/tmp/bags", "--speed", "25", "--max-rtf", "10"]),
    ({"sim_time": "true", "steer_by_wire": "false", "log_level": "warn"},
     ["--sim-time", "--no-steer-by-wire", "--log-level", "warn"]),
])
def test_launch_starts_what_bringup_starts(fake_launch: tuple[Any, dict[str, Any]], values: dict[str, str],
                                          argv: list[str]) -> None:
    """Same nodes, same start order, same command-line options and -p parameters as bringup."""
    from shimmy_ros import bringup, suite

    module, c = fake_launch
    _, actions, nodes = _expand(module, c, **values)
    params = str(ROOT / "config" / "shimmy.yaml")
    cmds = bringup.node_commands(bringup.build_parser().parse_args(argv), Path(params))
    assert list(nodes) == [name for name, _ in cmds]  # start order
    # followers started at once, chassis_sim after start_delay (a TimerAction), last
    followers = [a for a in actions if isinstance(a, c["Node"])]
    assert [n.kwargs["executable"] for n in followers] == [name for name, _ in cmds[:-1]]
    timer = actions[-1]
    assert isinstance(timer, c["TimerAction"]) and timer.kwargs["period"] == suite.SuiteOptions().start_delay
    assert timer.kwargs["actions"] == [nodes["chassis_sim"]]
    for name, cmd in cmds:
        kw = nodes[name].kwargs
        ros = cmd.index("--ros-args")
        assert kw["arguments"] == cmd[3:ros], name  # after `python -m module`
        ros_params = {cmd[i + 1].split(":=")[0]: cmd[i + 1].split(":=")[1] for i in range(ros, len(cmd))
                      if cmd[i] == "-p"}
        extra = kw["parameters"][1] if len(kw["parameters"]) > 1 else {}
        assert kw["parameters"][0] == params
        assert {k: suite.ros_value(v) for k, v in extra.items()} == ros_params, name
        assert ("--log-level" in cmd) == ("--log-level" in kw["ros_arguments"])
    assert nodes["chassis_sim"].kwargs["parameters"][1]["wait_for_subscribers"] == len(cmds) - 1


def test_launch_stops_in_the_suites_order(fake_launch: tuple[Any, dict[str, Any]]) -> None:
    """chassis_sim ends → drain → SIGINT to steer_by_wire, its exit → the estimator, … the recorder
    last, then Shutdown; a follower that dies first makes chassis_sim the first one stopped."""
    module, c = fake_launch

    def handlers(actions: list[Any]) -> dict[Any, Any]:
        return {h.args[0].kwargs["target_action"]: h.args[0].kwargs["on_exit"] for h in actions
                if isinstance(h, c["RegisterEventHandler"])}

    def exit_event(node: Any, rc: int) -> Any:
        return types.SimpleNamespace(action=node, returncode=rc)

    def signalled(actions: list[Any]) -> Any:
        (emit,) = [a for a in actions if isinstance(a, c["EmitEvent"])]
        ev = emit.kwargs["event"]
        assert isinstance(ev, c["SignalProcess"]) and ev.kwargs["signal_number"] == signal.SIGINT
        return ev.kwargs["process_matcher"].args[0]

    _, actions, nodes = _expand(module, c, record="true")
    on_exit = handlers(actions)
    assert set(on_exit) == set(nodes.values())
    out = on_exit[nodes["chassis_sim"]](exit_event(nodes["chassis_sim"], 0), None)
    (timer,) = [a for a in out if isinstance(a, c["TimerAction"])]
    assert timer.kwargs["period"] == 1.0  # drain
    stopped = [signalled(timer.kwargs["actions"])]
    while True:
        out = on_exit[stopped[-1]](exit_event(stopped[-1], 0), None)
        if any(isinstance(a, c["EmitEvent"]) and isinstance(a.kwargs["event"], c["Shutdown"]) for a in out):
            break
        stopped.append(signalled(out))
    names = {v: k for k, v in nodes.items()}
    assert [names[n] for n in stopped] == ["steer_by_wire", "shimmy_estimator", "recorder"]

    _, actions, nodes = _expand(module, c, record="true")
    on_exit = handlers(actions)
    out = on_exit[nodes["shimmy_estimator"]](exit_event(nodes["shimmy_estimator"], -9), None)
    assert signalled(out) is nodes["chassis_sim"]
    assert any(isinstance(a, c["LogInfo"]) and "ended unexpectedly" in a.kwargs["msg"] for a in out)
