"""A small column table (dict of equal-length numpy arrays) with CSV and JSON output."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _plain(v: Any) -> Any:
    """numpy scalars/arrays -> JSON-able Python values (NaN/inf -> None)."""
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if hasattr(v, "to_dict"):
        return _plain(v.to_dict())
    return v


def to_jsonable(v: Any) -> Any:
    """Public form of the converter used by every ``to_json`` of the package."""
    return _plain(v)


def write_json(path: str | Path, data: Any) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(_plain(data), indent=1) + "\n")
    return p


class Table:
    """Ordered columns of equal length. ``t["speed"]`` is a numpy array; ``len(t)`` the row count."""

    def __init__(self, columns: Mapping[str, Sequence[Any] | np.ndarray] | None = None,
                 units: Mapping[str, str] | None = None) -> None:
        self.columns: dict[str, np.ndarray] = {}
        self.units: dict[str, str] = dict(units or {})
        n: int | None = None
        for k, v in (columns or {}).items():
            a = np.asarray(v)
            if a.ndim != 1:
                raise ValueError(f"column {k!r} must be 1-D, got shape {a.shape}")
            if n is not None and a.shape[0] != n:
                raise ValueError(f"column {k!r} has {a.shape[0]} rows, expected {n}")
            n = a.shape[0]
            self.columns[k] = a

    @classmethod
    def from_rows(cls, rows: Sequence[Mapping[str, Any]], units: Mapping[str, str] | None = None) -> Table:
        if not rows:
            return cls({}, units)
        keys = list(rows[0].keys())
        return cls({k: np.array([r[k] for r in rows]) for k in keys}, units)

    def __len__(self) -> int:
        return 0 if not self.columns else len(next(iter(self.columns.values())))

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    def __contains__(self, key: object) -> bool:
        return key in self.columns

    def keys(self) -> list[str]:
        return list(self.columns)

    def select(self, mask: np.ndarray) -> Table:
        """Rows where ``mask`` is true (a new table)."""
        return Table({k: v[mask] for k, v in self.columns.items()}, self.units)

    def rows(self) -> Iterator[dict[str, Any]]:
        for i in range(len(self)):
            yield {k: _plain(v[i]) for k, v in self.columns.items()}

    def to_dict(self) -> dict[str, Any]:
        return {"columns": {k: _plain(v) for k, v in self.columns.items()}, "units": dict(self.units)}

    def to_csv(self, path: str | Path) -> Path:
        """Write the table as CSV with a header row; units, where known, as ``name [unit]``."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([f"{k} [{self.units[k]}]" if self.units.get(k) else k for k in self.columns])
            for r in self.rows():
                w.writerow(["" if v is None else (f"{v:.9g}" if isinstance(v, float) else v) for v in r.values()])
        return p

    def to_json(self, path: str | Path) -> Path:
        return write_json(path, self.to_dict())
