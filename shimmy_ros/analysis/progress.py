"""The one progress bar of the package (tqdm on stderr), shared by the analyses and the CLI."""

from __future__ import annotations

import os
import sys
from types import TracebackType
from typing import Any


class _Null:
    """Stands in for a tqdm bar when progress is off."""

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass


class ProgressBar:
    """A tqdm bar on stderr, or a no-op when disabled (or tqdm is missing); usable as a context
    manager (``with progress_bar(n, "runs") as bar: bar.update()``)."""

    def __init__(self, total: int, desc: str, enabled: bool | None = None, unit: str = "step") -> None:
        if enabled is None:  # automatic: a terminal, or SHIMMY_PROGRESS set
            enabled = sys.stderr.isatty() or bool(os.environ.get("SHIMMY_PROGRESS"))
        self.bar: Any = _Null()
        if enabled:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                                dynamic_ncols=True)
            except ImportError:  # pragma: no cover
                pass

    def update(self, n: int = 1) -> None:
        self.bar.update(n)

    def set_postfix_str(self, s: str) -> None:
        self.bar.set_postfix_str(s)

    def close(self) -> None:
        self.bar.close()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def progress_bar(total: int, desc: str, enabled: bool | None = None, unit: str = "step") -> ProgressBar:
    """A :class:`ProgressBar`: ``enabled`` True/False, or None for automatic (stderr is a terminal
    or the environment variable ``SHIMMY_PROGRESS`` is set)."""
    return ProgressBar(total, desc, enabled, unit)
