"""ROS-free physics core (numpy/scipy/numba only; no rclpy, no matplotlib): parameters, models,
integrators, the full vehicle as an object (:mod:`.vehicle`), stability, the error tree (:mod:`.errors`)."""

import hashlib as _hashlib
import os as _os
from pathlib import Path as _Path


def _numba_cache_dir() -> None:
    """Key numba's on-disk cache by the core's source text.

    The compiled kernels inline module-level constants of other modules (the parameter-vector
    indices of :mod:`.model`); numba's cache only checks the timestamp of the file that defines a
    kernel, so after an edit of ``model.py`` a stale kernel of ``integrate.py`` would be loaded.
    A cache folder per hash of ``core/*.py`` makes every change of the core a fresh cache. Runs
    before numba is imported (numba reads ``NUMBA_CACHE_DIR`` once, at import).
    """
    if "numba" in __import__("sys").modules:
        return
    here = _Path(__file__).resolve().parent
    h = _hashlib.sha256()
    for f in sorted(here.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    base = _os.environ.get("NUMBA_CACHE_DIR") or str(_Path.home() / ".cache" / "shimmy_ros" / "numba")
    if _Path(base).name.startswith("core-"):  # already keyed (a child process of ours)
        base = str(_Path(base).parent)
    _os.environ["NUMBA_CACHE_DIR"] = str(_Path(base) / f"core-{h.hexdigest()[:16]}")


_numba_cache_dir()
