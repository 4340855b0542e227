"""Where the package's data files are: ``config/*.yaml`` and ``launch/*.py``.

They live outside the Python package, in the ROS layout ``share/shimmy_ros/{config,launch}``
(setup.py ``data_files``), so one helper finds them wherever shimmy_ros runs from:

1. the source checkout (``<repo>/config``, ``<repo>/launch``) when the package is imported from it
   (editable install, ``python -m`` in the checkout);
2. the ament share directory ``<prefix>/share/shimmy_ros`` of every prefix on
   ``AMENT_PREFIX_PATH`` that has the ament index marker (colcon's ``install/shimmy_ros``, a ROS
   install, a venv that holds the wheel);
3. the files installed with the wheel, located through the distribution's record
   (``importlib.metadata``: the wheel's ``data_files`` land in ``<prefix>/share/shimmy_ros``, also
   for ``--user``/``--prefix`` installs and a venv not on ``AMENT_PREFIX_PATH``).

Nothing depends on the working directory. ROS-free.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

from shimmy_ros.core.errors import ShimmyError

PACKAGE = "shimmy_ros"
_PKG_DIR = Path(__file__).resolve().parent


class DataFileNotFound(ShimmyError, FileNotFoundError):
    """A data file of the package is missing from every place looked at (named in the message)."""


def _source_share() -> Path | None:
    root = _PKG_DIR.parent
    if (root / "package.xml").is_file() and (root / "config").is_dir() and (root / "setup.py").is_file():
        return root
    return None


def _ament_shares() -> list[Path]:
    out = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if not prefix:
            continue
        marker = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
        if marker.is_file():
            out.append(Path(prefix) / "share" / PACKAGE)
    return out


@lru_cache(maxsize=1)
def _wheel_share() -> Path | None:
    from importlib import metadata

    try:
        dist = metadata.distribution(PACKAGE)
    except metadata.PackageNotFoundError:
        return None
    for f in dist.files or ():
        parts = Path(str(f)).parts
        if len(parts) >= 3 and parts[-3:-1] == (PACKAGE, "config") and "share" in parts:
            return Path(str(dist.locate_file(f))).resolve().parents[1]
    return None


def search_dirs() -> list[Path]:
    """The share directories looked at, in order (source tree, ament prefixes, wheel)."""
    dirs = [d for d in (_source_share(), *_ament_shares(), _wheel_share()) if d is not None]
    seen: list[Path] = []
    for d in dirs:
        if d not in seen:
            seen.append(d)
    return seen


def data_file(relative: str) -> Path:
    """The path of a data file, e.g. ``data_file("config/shimmy.yaml")``; DataFileNotFound names
    the places looked at."""
    dirs = search_dirs()
    for d in dirs:
        p = d / relative
        if p.is_file():
            return p
    where = ", ".join(str(d) for d in dirs) or "no source tree, no ament prefix, no installed wheel data"
    raise DataFileNotFound(f"data file {relative} of {PACKAGE} not found (looked in: {where})")


def default_params_file() -> Path:
    """``config/shimmy.yaml``: the default params file of the nodes, bringup and the CLI."""
    return data_file("config/shimmy.yaml")


def default_experiment_file() -> Path:
    """``config/experiment.yaml``: the scripted experiments."""
    return data_file("config/experiment.yaml")


def share_dir() -> Path:
    """The first share directory holding ``config/shimmy.yaml``."""
    return default_params_file().parents[1]
