"""The command line: :func:`main` and one module per sub-command (``check``, ``run``, ...).

The only room that prints and exits: it turns every ``GmrulesError`` into
``gmrules: error: ...`` and exit status 1 (see :mod:`gmrules.engine.cli.main`).
"""

from gmrules.engine.cli.main import SUBCOMMANDS, build_parser, main, version

__all__ = ["SUBCOMMANDS", "build_parser", "main", "version"]
