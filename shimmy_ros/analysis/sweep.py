"""Tile engine for the parameter maps: serial, or on Dask distributed, with an on-disk tile cache.

A map is cut into **tiles**; a tile is one call of a module-level function (named
``"package.module:function"``) with keyword arguments, and does one batched integration over all
its grid points (:func:`shimmy_ros.core.integrate.batch_sws` advances the whole tile per step).

* ``serial=True`` runs the tiles in this process (numba uses every core inside each batch).
* otherwise the tiles go to Dask distributed: a ``LocalCluster`` on all cores (``workers``
  processes, one thread each; numba is limited to one thread per worker so that the workers do not
  oversubscribe the cores), or an existing cluster at ``scheduler`` (``tcp://host:8786``) — the same
  command then runs on many machines.
* **cache**: every finished tile is written to ``cache_dir/<key>.pkl``; the key is the SHA-256 of
  the function name, its arguments and :func:`code_version` (the source of the modules that compute
  tiles), so a changed input or changed code never reuses a stale tile. With ``resume=True`` cached
  tiles are read back instead of recomputed: an interrupted map resumes where it stopped.
  ``stats`` counts computed and cached tiles.

Per system the batched integrator's result does not depend on the batch it ran in, so serial and
Dask runs, any tiling and any number of workers give identical numbers (a test checks it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import json
import os
import pickle
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shimmy_ros.analysis.errors import AnalysisError

CODE_MODULES = ("shimmy_ros.core.model", "shimmy_ros.core.integrate", "shimmy_ros.analysis.targets",
                "shimmy_ros.analysis.steady_state")
"""Modules whose source enters the tile keys (the physics and the measurement rules), plus the
module of the tile function itself (see :func:`tile_key`)."""


class SweepError(AnalysisError):
    """A sweep cannot run (bad grid, unreachable scheduler, failed tile)."""


_CODE_VERSION: dict[tuple[str, ...], str] = {}


def code_version(extra: Sequence[str] = ()) -> str:
    """SHA-256 (16 hex digits) of the source files of :data:`CODE_MODULES` and ``extra`` modules."""
    names = tuple(CODE_MODULES) + tuple(n for n in extra if n not in CODE_MODULES)
    if names not in _CODE_VERSION:
        h = hashlib.sha256()
        for name in names:
            spec = importlib.util.find_spec(name)
            if spec is not None and spec.origin and os.path.exists(spec.origin):
                h.update(name.encode())
                h.update(Path(spec.origin).read_bytes())
        _CODE_VERSION[names] = h.hexdigest()[:16]
    return _CODE_VERSION[names]


def _canonical(o: Any) -> Any:
    """JSON-able canonical form of tile arguments (configs, rules, arrays, floats)."""
    if hasattr(o, "flat") and callable(o.flat):  # shimmy_ros Config
        return {"config": {k: _canonical(v) for k, v in sorted(o.flat().items())}}
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        return {type(o).__name__: _canonical(dataclasses.asdict(o))}
    if isinstance(o, dict):
        return {str(k): _canonical(v) for k, v in sorted(o.items())}
    if isinstance(o, (list, tuple)):
        return [_canonical(v) for v in o]
    if isinstance(o, np.ndarray):
        return [_canonical(v) for v in o.tolist()]
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return repr(float(o))  # exact
    if o is None or isinstance(o, str):
        return o
    raise SweepError(f"tile argument of type {type(o).__name__} cannot be hashed")


def tile_key(fn: str, kwargs: dict[str, Any]) -> str:
    """Content address of a tile: SHA-256 of function, arguments and code version."""
    text = json.dumps({"fn": fn, "kwargs": _canonical(kwargs), "code": code_version((fn.partition(":")[0],))},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def resolve(fn: str) -> Callable[..., Any]:
    module, _, name = fn.partition(":")
    return getattr(importlib.import_module(module), name)  # type: ignore[no-any-return]


def run_tile(fn: str, kwargs: dict[str, Any], numba_threads: int = 0) -> Any:
    """Run one tile (in a worker or here). ``numba_threads`` > 0 limits numba's threads for this call."""
    if numba_threads > 0:
        import numba

        numba.set_num_threads(min(numba_threads, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    return resolve(fn)(**kwargs)


def _progress(total: int, desc: str, enabled: bool) -> Any:
    """The package's progress bar (tqdm on stderr when it is a terminal; off with ``enabled=False``)."""
    from shimmy_ros.analysis.progress import progress_bar

    return progress_bar(total, desc, None if enabled else False, unit="tile")


@dataclasses.dataclass
class SweepEngine:
    """Where and how tiles run (see the module docstring)."""

    serial: bool = False
    workers: int | None = None  # LocalCluster processes; None: all cores
    scheduler: str | None = None  # address of an existing Dask scheduler
    cache_dir: str | Path | None = None
    resume: bool = False
    progress: bool = True
    connect_timeout: float = 10.0
    stats: dict[str, int] = dataclasses.field(default_factory=lambda: {"computed": 0, "cached": 0})

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise SweepError(f"workers = {self.workers} is out of range: allowed >= 1")
        if self.resume and self.cache_dir is None:
            raise SweepError("resume needs a cache folder (cache_dir)")

    @property
    def describe(self) -> str:
        if self.serial:
            return "serial"
        if self.scheduler:
            return f"dask scheduler {self.scheduler}"
        return f"dask LocalCluster, {self.workers or os.cpu_count()} workers x 1 thread"

    # ------------------------------------------------------------------------------------------
    def _cache_path(self, key: str) -> Path | None:
        return None if self.cache_dir is None else Path(self.cache_dir) / f"{key}.pkl"

    def _store(self, key: str, value: Any) -> None:
        p = self._cache_path(key)
        if p is None:
            return
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_suffix(f".tmp{os.getpid()}")
        with open(tmp, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, p)

    def _load(self, key: str) -> tuple[bool, Any]:
        p = self._cache_path(key)
        if p is None or not self.resume or not p.exists():
            return False, None
        try:
            with open(p, "rb") as f:
                return True, pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError):
            return False, None  # a damaged entry is recomputed

    def map(self, fn: str, tiles: Sequence[dict[str, Any]], desc: str = "tiles",
            on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
        """Results of ``fn(**tiles[i])`` in tile order. ``on_result(i, value)`` is called as each
        tile finishes (cached ones first)."""
        if len(tiles) == 0:
            raise SweepError("the sweep has no tiles (empty grid)")
        resolve(fn)  # fail early on a bad name
        keys = [tile_key(fn, t) for t in tiles]
        out: list[Any] = [None] * len(tiles)
        todo: list[int] = []
        for i, k in enumerate(keys):
            hit, v = self._load(k)
            if hit:
                out[i] = v
                self.stats["cached"] += 1
                if on_result:
                    on_result(i, v)
            else:
                todo.append(i)
        bar = _progress(len(tiles), desc, self.progress)
        bar.update(len(tiles) - len(todo))

        def done(i: int, v: Any) -> None:
            out[i] = v
            self._store(keys[i], v)
            self.stats["computed"] += 1
            bar.update(1)
            if on_result:
                on_result(i, v)

        try:
            if todo and self.serial:
                for i in todo:
                    done(i, run_tile(fn, tiles[i]))
            elif todo:
                self._map_dask(fn, tiles, keys, todo, done)
        finally:
            bar.close()
        return out

    def _map_dask(self, fn: str, tiles: Sequence[dict[str, Any]], keys: list[str], todo: list[int],
                  done: Callable[[int, Any], None]) -> None:
        import logging

        try:
            from distributed import Client, LocalCluster, as_completed
        except ImportError as err:  # pragma: no cover
            raise SweepError("dask distributed is not installed: pip install -r requirements.lock, "
                             "or use --serial") from err
        cluster = None
        if self.scheduler:
            try:
                client = Client(self.scheduler, timeout=f"{self.connect_timeout}s")
            except (OSError, TimeoutError, ValueError) as err:
                raise SweepError(f"Dask scheduler {self.scheduler!r} is unreachable ({type(err).__name__}: "
                                 f"{err}); give a running scheduler's address (tcp://HOST:PORT) or use "
                                 "--serial") from err
            threads = 1
        else:
            n = self.workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                                   silence_logs=logging.ERROR)
            client = Client(cluster)
            threads = 1
        try:
            futs = {}
            for i in todo:
                f = client.submit(run_tile, fn, tiles[i], threads, key=f"tile-{keys[i][:24]}-{i}", pure=False)
                futs[f] = i
            for f in as_completed(list(futs)):
                i = futs[f]
                try:
                    v = f.result()
                except Exception as err:
                    raise SweepError(f"tile {i} ({fn}) failed: {type(err).__name__}: {err}") from err
                done(i, v)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
