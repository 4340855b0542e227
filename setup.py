"""setup.py for colcon: the ament_python build type needs one (colcon-core issue 208).

pyproject.toml is the single source of the metadata, packages and console scripts; this file
reads them from there (tomllib) and passes them to setup() explicitly, because
`colcon build --symlink-install` runs a symlink of this file from its build directory, where
pyproject.toml is absent and setuptools would not see it. Where setuptools does read
pyproject.toml, it sets the same values. Added here only: the ROS install layout (ament index
marker, package.xml, config and launch files under share/shimmy_ros); setup.cfg puts the
console scripts into lib/shimmy_ros, where `ros2 run shimmy_ros <exe>` looks for them.
Nothing here may print to stdout: colcon parses the output of a dry run of this file.
"""

from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

HERE = Path(__file__).resolve().parent  # the source tree, also when run through a symlink
PACKAGE = "shimmy_ros"

with open(HERE / "pyproject.toml", "rb") as f:
    pyproject = tomllib.load(f)
project = pyproject["project"]
include = pyproject["tool"]["setuptools"]["packages"]["find"]["include"]


def files(pattern: str) -> list[str]:
    return sorted(glob(pattern, root_dir=HERE))


setup(
    name=project["name"],
    version=project["version"],
    description=project["description"],
    packages=find_packages(where=str(HERE), include=include),
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in project["scripts"].items()],
    },
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", files("config/*.yaml")),
        (f"share/{PACKAGE}/launch", files("launch/*.py")),
    ],
)
