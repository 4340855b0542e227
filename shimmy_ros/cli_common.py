"""What every ``shimmy`` command shares: the command interface, the common options, output.

A command (as a ros2cli verb) is an object with

- ``name`` (``shimmy NAME``) and ``help`` (one line for ``shimmy --help``),
- ``add_arguments(parser)``: its options, added to the ``argparse`` parser made for it,
- ``main(args) -> int``: runs it with the parsed namespace and returns the exit status.

:class:`Command` builds one from two functions. Commands are registered by one line each in
``shimmy_ros/cli.py`` (``COMMANDS``; see docs/architecture.md). This module also holds the
shared options and helpers, so that no command redefines them:

- :func:`add_config_arguments`: ``--config FILE`` and repeated ``--set key=value``;
  :func:`load_cfg` turns them into a :class:`~shimmy_ros.core.params.Config`;
- :func:`add_output_arguments`: ``--out DIR``, ``--json``, ``--no-progress``;
- :func:`emit`: the JSON document (``--json``, through ``analysis.tables.to_jsonable``) or the text;
- :func:`progress`: the progress bar (:mod:`shimmy_ros.analysis.progress`, tqdm on stderr);
- :func:`run`: parse, call, and turn a :class:`~shimmy_ros.core.errors.ShimmyError` into one
  line ``PROG: error: ...`` with exit status 2.

Exit statuses of every command: 0 done, 1 failure at run time (e.g. a ROS process failed),
2 bad input (option, configuration key/value/file) — README, "Exit codes".
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

from shimmy_ros.core.errors import ShimmyError

if TYPE_CHECKING:
    from shimmy_ros.analysis.progress import ProgressBar
    from shimmy_ros.core.params import Config

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


class CommandLike(Protocol):
    name: str
    help: str

    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def main(self, args: argparse.Namespace) -> int: ...


@dataclass(frozen=True)
class Command:
    """A ``shimmy`` command from its options and its body (module docstring)."""

    name: str
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    body: Callable[[argparse.Namespace], int]
    description: str | None = None  # longer text for ``shimmy NAME --help`` (default: help)
    epilog: str | None = None

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        self.arguments(parser)

    def main(self, args: argparse.Namespace) -> int:
        return int(self.body(args) or 0)


def make_parser(command: CommandLike, prog: str | None = None,
                parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The parser of one command (standalone, or ``parser`` made by the registry's subparsers)."""
    if parser is None:
        parser = argparse.ArgumentParser(prog=prog or f"shimmy {command.name}")
    parser.description = getattr(command, "description", None) or command.help
    epilog = getattr(command, "epilog", None)
    if epilog:
        parser.epilog = epilog
        parser.formatter_class = argparse.RawDescriptionHelpFormatter
    command.add_arguments(parser)
    return parser


def run(command: CommandLike, args: argparse.Namespace, prog: str) -> int:
    """Call ``command.main(args)``; a ShimmyError becomes one line on stderr and status 2."""
    try:
        return int(command.main(args) or 0)
    except ShimmyError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return EXIT_USAGE


def standalone_main(command: CommandLike, argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Run one command as its own program (``python -m module ARGS`` / tests)."""
    prog = prog or f"shimmy {command.name}"
    args = make_parser(command, prog).parse_args(list(sys.argv[1:] if argv is None else argv))
    return run(command, args, prog)


# -- shared options --------------------------------------------------------------------------------
def add_config_arguments(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` and repeated ``--set KEY=VALUE``."""
    g = p.add_argument_group("configuration")
    g.add_argument("--config", metavar="FILE", help="YAML configuration (plain, or the ROS params file "
                   "config/shimmy.yaml); default: built-in defaults (= config/shimmy.yaml)")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override one key, e.g. --set simulation.speed=25 (repeatable; see `shimmy config`)")


def add_output_arguments(p: argparse.ArgumentParser, out: str | None = "out", json_output: bool = True,
                         progress_option: bool = True) -> None:
    """``--out DIR`` (when ``out`` is given), ``--json``, ``--no-progress``."""
    if out is not None:
        p.add_argument("--out", default=out, help=f"output folder (default {out}/)")
    if json_output:
        p.add_argument("--json", action="store_true", help="print machine-readable JSON on stdout")
    if progress_option:
        p.add_argument("--no-progress", action="store_true", help="no progress bar")


def load_cfg(args: argparse.Namespace) -> Config:
    """The configuration of ``--config`` and ``--set`` (ConfigError names key, value and range)."""
    from shimmy_ros.core.params import load_config, parse_set

    return load_config(getattr(args, "config", None), parse_set(getattr(args, "set", []) or []))


# -- output ----------------------------------------------------------------------------------------
def emit(args: argparse.Namespace, data: dict[str, Any], text: str) -> None:
    """``data`` as JSON on stdout with ``--json``, else ``text``."""
    if getattr(args, "json", False):
        from shimmy_ros.analysis.tables import to_jsonable  # the package's one JSON converter

        json.dump(to_jsonable(data), sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        print(text)


def progress(total: int, desc: str, args: argparse.Namespace | None = None) -> ProgressBar:
    """The progress bar (off with ``--no-progress``; else on a terminal or with SHIMMY_PROGRESS)."""
    from shimmy_ros.analysis.progress import progress_bar

    enabled = False if args is not None and getattr(args, "no_progress", False) else None
    return progress_bar(total, desc, enabled)


def show_progress(args: argparse.Namespace) -> bool:
    """For library functions taking ``progress=``: False with ``--no-progress``."""
    return not getattr(args, "no_progress", False)
