"""How deep an attribute rule's values nest once its ``let``\\ s are substituted.

A ``let`` only names a value: the back ends compile each store as one expression through the
lets it reads, and numba's analysis of that expression recurses once per operation.  So a
chain of lets each reading the one before is as deep as all of them together.  The checker
rejects a value deeper than :data:`MAX_INLINED_DEPTH` at the ``let`` (or statement) that
goes past it, instead of the run failing inside the compiler.

Code: ``E-too-deep``.
"""

from __future__ import annotations

from gmrules.rules import ast
from gmrules.rules.symbols import Symbols

__all__ = ["MAX_INLINED_DEPTH", "check_let_depth", "expression_depth"]

MAX_INLINED_DEPTH = 400
"""The deepest value accepted, counting the operations of the lets it reads (about 400
chained ``let a2 = a1 + 1``; numba's array analysis fails near 1,000)."""

_OPERATIONS = (ast.BinOp, ast.UnaryOp, ast.Call, ast.Attr, ast.OrbitSel, ast.Tuple)


def _kids(e: object) -> tuple[object, ...]:
    if isinstance(e, ast.BinOp):
        return (e.left, e.right)
    if isinstance(e, ast.UnaryOp):
        return (e.operand,)
    if isinstance(e, ast.Call):
        return (*e.args, *(v for _, v in e.kwargs))
    if isinstance(e, (ast.Attr, ast.OrbitSel)):
        return (e.base,)
    if isinstance(e, ast.Tuple):
        return e.items
    return ()


def expression_depth(expr: ast.Expr, lets: dict[str, int]) -> int:
    """The nesting depth of ``expr`` (operations on the way down), a bare name of ``lets``
    counting as that let's own depth.  Iterative (post-order)."""
    depth: dict[int, int] = {}
    stack: list[tuple[object, bool]] = [(expr, False)]
    while stack:
        e, done = stack.pop()
        kids = _kids(e)
        if not done and kids:
            stack.append((e, True))
            stack.extend((k, False) for k in kids)
            continue
        below = max((depth[id(k)] for k in kids), default=0)
        own = lets.get(e.id, 0) if isinstance(e, ast.Name) else 0
        depth[id(e)] = max(below + (1 if isinstance(e, _OPERATIONS) else 0), own)
    return depth[id(expr)]


def check_let_depth(rule: ast.AttributeRule, symbols: Symbols) -> None:
    """Report the first value of ``rule`` nested deeper than MAX_INLINED_DEPTH."""
    lets: dict[str, int] = {}
    for stmt in rule.body:
        d = expression_depth(stmt.value, lets)
        if d > MAX_INLINED_DEPTH:
            symbols.error(stmt.value.span, "E-too-deep",
                          f"this value nests {d} operations through the lets it reads (more "
                          f"than {MAX_INLINED_DEPTH})",
                          hint="a let names a value, it does not store it: shorten the chain "
                               "of lets that each read the one before", rule=rule.name)
            return
        if isinstance(stmt, ast.Let):
            lets[stmt.name] = d
