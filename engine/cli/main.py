"""The ``gmrules`` command line.

``gmrules`` (the console script) and ``python -m gmrules.engine`` both call :func:`main`.
Tests call ``main([...])`` directly and read the exit code it returns.

Adding a sub-command
--------------------
Each sub-command lives in a module of its own, ``engine/cli/<name>.py`` (the meshio
pattern), which defines three things and no others are needed::

    HELP = "one line shown by gmrules --help"

    def configure(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("MESH", help="...")      # the sub-command's arguments

    def run(args: argparse.Namespace) -> int:
        ...                                          # do the work; print only here
        return 0                                     # the exit code

then imports it below and adds one line to :data:`SUBCOMMANDS`.  ``run`` raises
:class:`~gmrules.rules.errors.GmrulesError` (or a subclass) for every user error; ``main``
prints it as ``gmrules: error: <message>`` on stderr and exits 1.

Warnings of gmrules (:class:`~gmrules.engine.errors.GmrulesWarning`, e.g. a mesh whose
non-manifold vertex was split) are printed as ``gmrules: warning: <message>`` on stderr.

Exit codes: 0 success, 1 user error (bad file, bad mesh, bad spec: any ``GmrulesError``, or
an ``OSError`` on a path the user gave), 2 usage error (argparse), 130 interrupted, 141
when the reader of the output went away (``gmrules explain S | head``), silently.  Any other
exception is a bug in gmrules and is allowed to show its traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from importlib import metadata
from types import ModuleType

from gmrules.engine.cli import apply as cli_apply
from gmrules.engine.cli import bench as cli_bench
from gmrules.engine.cli import check as cli_check
from gmrules.engine.cli import compile as cli_compile
from gmrules.engine.cli import convert as cli_convert
from gmrules.engine.cli import explain as cli_explain
from gmrules.engine.cli import import_jme as cli_import_jme
from gmrules.engine.cli import info as cli_info
from gmrules.engine.cli import render as cli_render
from gmrules.engine.cli import run as cli_run
from gmrules.engine.cli import sweep as cli_sweep
from gmrules.engine.errors import GmrulesWarning
from gmrules.rules.errors import GmrulesError

__all__ = ["SUBCOMMANDS", "build_parser", "main", "version"]

PROG = "gmrules"

#: Sub-command name -> module defining ``HELP``, ``configure(parser)`` and ``run(args)``.
SUBCOMMANDS: dict[str, ModuleType] = {
    "info": cli_info,
    "check": cli_check,
    "run": cli_run,
    "explain": cli_explain,
    "compile": cli_compile,
    "apply": cli_apply,
    "bench": cli_bench,
    "sweep": cli_sweep,
    "convert": cli_convert,
    "import-jme": cli_import_jme,
    "render": cli_render,
}


def version() -> str:
    """The installed version of the ``gmrules`` distribution."""
    try:
        return metadata.version("gmrules")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        return "0+unknown"


class _VersionAction(argparse.Action):
    """``--version``: looks the version up only when asked (the lookup scans the installed
    distributions, ~0.1 s, which every other command would pay at start-up)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        parser._print_message(f"{PROG} {version()}\n", sys.stdout)  # as argparse's own
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered sub-command."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Deformable bodies simulated by rules on generalized maps.",
    )
    parser.add_argument("--version", action=_VersionAction, nargs=0,
                        help="show the program's version number and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.configure(p)
        p.set_defaults(run=module.run)
    return parser


def _parse(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace | int:
    """Parse ``argv``; an int is the exit code argparse asked for (``--help``, usage error)."""
    try:
        return parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits; main returns instead, so tests can call it
        return exc.code if isinstance(exc.code, int) else 2


def main(argv: list[str] | None = None) -> int:
    """Run the ``gmrules`` command.

    Args:
        argv: the arguments after the program name (``sys.argv[1:]`` when ``None``).

    Returns:
        The exit code: 0 success, 1 user error, 2 usage error.
    """
    parser = build_parser()
    args = _parse(parser, argv)
    if isinstance(args, int):
        return args
    if args.command is None:
        parser.print_usage(sys.stderr)
        print(f"{PROG}: error: a command is required (see {PROG} --help)", file=sys.stderr)
        return 2
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", GmrulesWarning)
            warnings.showwarning = _show_warning
            return int(args.run(args))
    except BrokenPipeError:  # the reader went away (gmrules ... | head): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's last flush cannot fail
        return 141
    except (GmrulesError, OSError) as exc:
        print(f"{PROG}: error: {_describe(exc)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: object = None, line: str | None = None) -> None:
    """``warnings.showwarning`` while a command runs: gmrules' own warnings as
    ``gmrules: warning: ...`` on stderr, others as Python prints them."""
    if issubclass(category, GmrulesWarning):
        print(f"{PROG}: warning: {message}", file=sys.stderr)
    else:
        print(warnings.formatwarning(message, category, filename, lineno, line),
              file=sys.stderr, end="")


def _describe(exc: BaseException) -> str:
    """The one-line message of a user error."""
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror or exc}"
    return str(exc) or type(exc).__name__
