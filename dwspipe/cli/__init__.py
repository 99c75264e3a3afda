"""Command line: ``dwspipe <command> ...`` and ``python -m dwspipe``.

The CLI only orchestrates library calls that users can also make from Python.
Each command lives in its own module of this package, exposing ``NAME``,
``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; command modules
import heavy dependencies inside ``run`` so that ``--help`` stays fast.

Bad input (:class:`dwspipe.errors.InputError`) is reported as one line on
stderr with exit code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from .._version import __version__
from ..errors import DwspipeWarning, InputError

#: command modules, in the order ``--help`` lists them
COMMANDS = (
    "process",
    "process-many",
    "synth",
    "density",
    "curves",
    "show-map",
    "simulate",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own convention)
        self.exit(2, f"dwspipe: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every command."""
    parser = _Parser(prog="dwspipe", description="Diffusing Wave Spectroscopy pipeline for hot spots.")
    parser.add_argument("--version", action="version", version=f"dwspipe {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        mod = importlib.import_module(f"{__name__}.{name.replace('-', '_')}")
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _format_warning(message, category, filename, lineno, line=None):
    return f"dwspipe: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    old = warnings.formatwarning
    warnings.formatwarning = _format_warning
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if getattr(args, "_run", None) is None:
            parser.print_help(sys.stderr)
            return 2
        with warnings.catch_warnings():
            warnings.simplefilter("always", DwspipeWarning)
            return int(args._run(args) or 0)
    except InputError as exc:
        print(f"dwspipe: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dwspipe: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`, which closed early
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    finally:
        warnings.formatwarning = old


def entry_point() -> None:  # console script
    sys.exit(main())
