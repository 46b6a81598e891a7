"""``gmrules check FILE... [--json]``: every static error and warning of `.rules` files.

Each FILE is checked as the main file of a program (with the files it uses).  Every error
and warning of every file is reported, not just the first; a file with a syntax error gets
that error and the other files are still checked.  The exit code is 1 if any error was
found, else 0 (warnings alone do not fail).

Text output: each diagnostic as ``file:line:col: severity: message``, the source line, a
caret and the hint, then a summary line on stderr.  ``--json`` prints one JSON list of
objects with the keys ``file``, ``line``, ``col``, ``severity``, ``code``, ``message`` and
``hint``.
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["HELP", "configure", "run"]

HELP = "check .rules files: report every error and warning, exit 1 if there is an error"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules check``."""
    parser.add_argument("files", metavar="FILE", nargs="+", help="a .rules file")
    parser.add_argument("--json", action="store_true",
                        help="print the diagnostics as one JSON list")


def _summary(errors: int, warnings: int) -> str:
    def plural(n: int, word: str) -> str:
        return f"{n} {word}{'' if n == 1 else 's'}"

    return f"{plural(errors, 'error')}, {plural(warnings, 'warning')}"


def run(args: argparse.Namespace) -> int:
    """Check the files and print what was found."""
    from gmrules.rules.check import check_files, errors_of

    diagnostics = check_files(args.files)
    errors = len(errors_of(diagnostics))
    if args.json:
        print(json.dumps([d.as_json() for d in diagnostics], indent=2))
    else:
        for d in diagnostics:
            print(d.format())
        print(_summary(errors, len(diagnostics) - errors), file=sys.stderr)
    return 1 if errors else 0
