"""Value checks the types do not see: integer constants that wrap around, and built-ins the
default (numba) back end cannot run.

- ``E-int-overflow``: ``+ - *`` of integer literals whose exact value is outside the 64-bit
  range that both back ends compute in (``3037000500 * 3037000500`` would wrap to a
  negative number);
- ``W-numba-unsupported``: a call of a built-in without a numba version (none today): a run
  with the default back end stops at that rule; ``--backend numpy`` runs it.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator

from gmrules.rules import ast
from gmrules.rules.builtins import BUILTINS
from gmrules.rules.symbols import Symbols

__all__ = ["INT_MAX", "INT_MIN", "check_values"]

INT_MAX = 2**63 - 1
INT_MIN = -(2**63)

_FOLD = {"+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b}


def _fields(node: object) -> Iterator[object]:
    if isinstance(node, tuple):
        yield from node
    elif hasattr(node, "__dataclass_fields__"):
        for name in node.__dataclass_fields__:
            if name != "span":
                yield getattr(node, name)


def _post_order(root: object) -> Iterator[object]:
    """Every AST node under ``root`` (tuples included), children before parents."""
    stack: list[tuple[object, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        if done:
            yield node
            continue
        stack.append((node, True))
        stack.extend((c, False) for c in _fields(node)
                     if isinstance(c, tuple) or hasattr(c, "__dataclass_fields__"))


@functools.cache
def _numba_less() -> frozenset[str]:
    """The built-ins without a numba expansion for any of their signatures."""
    return frozenset(name for name, b in BUILTINS.items()
                     if all(x is None for x in b.expand))


def check_values(decl: ast.Decl, symbols: Symbols) -> None:
    """Check the integer constants and built-in calls of one declaration."""
    value: dict[int, int] = {}
    no_numba = _numba_less()
    warned: set[str] = set()
    for node in _post_order(decl):
        if isinstance(node, ast.Num) and isinstance(node.value, int):
            value[id(node)] = node.value
        elif isinstance(node, ast.UnaryOp) and node.op == "-" and id(node.operand) in value:
            value[id(node)] = -value[id(node.operand)]
        elif isinstance(node, ast.BinOp) and node.op in _FOLD \
                and id(node.left) in value and id(node.right) in value:
            v = _FOLD[node.op](value[id(node.left)], value[id(node.right)])
            if INT_MIN <= v <= INT_MAX:
                value[id(node)] = v
            else:
                symbols.error(node.span, "E-int-overflow",
                              f"this integer is {v}, outside the 64-bit range: it would wrap "
                              "around", hint="write one of the numbers as a float (1.0e20) "
                                             "to compute in floating point")
        elif isinstance(node, ast.Call) and node.func in no_numba and node.func not in warned:
            warned.add(node.func)
            symbols.warning(node.span, "W-numba-unsupported",
                            f"{node.func}() has no numba version yet: with the default back "
                            "end, the rule that calls it runs on the numpy back end (slower)",
                            hint="nothing to do for correct results; `gmrules explain` shows "
                                 "each rule's back end")
