"""``--max-memory SIZE``: the option of the commands that build meshes or apply rules.

Without it, a mesh or a rewrite round is refused when its estimated memory exceeds the
available memory; with it, when it exceeds SIZE (``2G``, ``512M``, a number of bytes).
See :mod:`gmrules.engine.gmap.budget` for the estimates.
"""

from __future__ import annotations

import argparse

from gmrules.engine.gmap.budget import MemoryBudget, parse_size

__all__ = ["add_memory_argument", "budget_of"]


def _size(text: str) -> int:
    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_memory_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--max-memory SIZE`` to a sub-command."""
    parser.add_argument("--max-memory", type=_size, metavar="SIZE", default=None,
                        help="refuse a mesh or a rewrite round whose estimated memory exceeds "
                             "SIZE (e.g. 2G, 512M; default: the available memory)")


def budget_of(args: argparse.Namespace) -> MemoryBudget:
    """The :class:`MemoryBudget` of ``--max-memory``."""
    return MemoryBudget(getattr(args, "max_memory", None))
