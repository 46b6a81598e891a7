"""Lazy public names of a package (PEP 562): each is imported from its module on first use.

A package's ``__init__`` lists its names and their modules, then sets
``__getattr__, __dir__ = lazy_exports(__name__, HOMES, __all__)``, so importing the package
imports none of them.  ``gmrules.rules``, ``gmrules.engine`` and ``gmrules.engine.run`` do.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, homes: Mapping[str, str], names: Sequence[str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package``.

    Args:
        package: the package's ``__name__``.
        homes: public name -> the module that defines it.
        names: the package's ``__all__``.
    """

    def get(name: str) -> Any:
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(home), name)
        setattr(sys.modules[package], name, value)  # the next use is a plain attribute
        return value

    def names_of() -> list[str]:
        return sorted([*vars(sys.modules[package]), *names])

    return get, names_of
