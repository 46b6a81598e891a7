"""Placements of new nodes and the values they give created cells (DESIGN.md §3.1).

A topological rule may place a new node as a weighted combination of matched nodes::

    m0 = mix(n0, n1, t)          # (1 - t) of n0, t of n1
    m1 = mean(n0.<a0,a1>)        # the mean over the distinct cells of the orbit <a0,a1>(n0)
    m2 = n0                      # n0 itself (weight 1)

A node argument is a left node, optionally followed by alphas (``n0.a0``).  For an embedding
``E`` whose declaration says what new cells get (``new interpolate|copy|default``), a
placement of ``m`` stands for the node expression ``m.E = value`` below, written on every
cell of ``E``'s orbit type that contains ``m``'s darts and only new darts:

- ``interpolate``: ``(1 - t) * x.E + t * y.E``, ``mean(x.<orbit>.E)``, ``x.E``;
- ``copy``: ``x.E``, where ``x`` is the first node the placement names;
- ``default``: nothing (the declared default).

:func:`policy_expr` builds that expression, so that placements are checked, lowered and
evaluated as the rule's own node expressions are (before the rewrite, once per row).

Example:
    >>> from gmrules.rules.parser import parse
    >>> from gmrules.rules.printer import format_expr
    >>> rule = parse('''rule s(n0: <a2>) { left { n0 -a0- n1:<a2> }
    ...     right { n0 -a0- m0:<a2> -a1- m1:<a2> -a0- n1 } m0 = mix(n0, n1, 0.5) }''').decls[0]
    >>> format_expr(policy_expr(rule.places[0].value, "rest", "interpolate"))
    '(1 - 0.5) * n0.rest + 0.5 * n1.rest'
"""

from __future__ import annotations

from gmrules.rules import ast

__all__ = ["PLACEMENT_CALLS", "is_node_path", "placement_problem", "policy_expr"]

PLACEMENT_CALLS = ("mix", "mean")
"""The functions a placement calls (``mix(n0, n1, t)``, ``mean(n0.<orbit>)``)."""


def is_node_path(e: ast.Expr) -> bool:
    """Whether ``e`` is a node, optionally followed by alphas (``n0``, ``n0.a0.a1``)."""
    while isinstance(e, ast.Attr):
        if not (e.name[:1] == "a" and e.name[1:].isdigit()):
            return False
        e = e.base
    return isinstance(e, ast.Name)


def placement_problem(value: ast.Expr) -> str | None:
    """What is wrong with a placement's form, or None: ``mix(x, y, t)``, ``mean(x.<...>)``
    or a node path ``x`` (the weight ``t`` is any float expression, checked later)."""
    if is_node_path(value):
        return None
    if isinstance(value, ast.Call) and value.func == "mix":
        if len(value.args) == 3 and all(is_node_path(a) for a in value.args[:2]):
            return None
        return "mix takes two nodes and a weight: mix(n0, n1, 0.5)"
    if isinstance(value, ast.Call) and value.func == "mean":
        arg = value.args[0] if len(value.args) == 1 else None
        if isinstance(arg, ast.OrbitSel) and is_node_path(arg.base):
            return None
        return "mean takes the orbit of a node: mean(n0.<a0,a1>)"
    return "a placement is mix(n0, n1, t), mean(n0.<orbit>) or a node"


def _first_node(value: ast.Expr) -> ast.Expr:
    if isinstance(value, ast.Call):
        first = value.args[0]
        return first.base if isinstance(first, ast.OrbitSel) else first
    return value


def policy_expr(value: ast.Expr, emb: str, policy: str) -> ast.Expr | None:
    """The node expression a placement ``value`` (a valid form) stands for, for an embedding
    ``emb`` with ``policy``; None for ``default``."""
    span = value.span
    if policy == "copy":
        return ast.Attr(_first_node(value), emb, span=span)
    if policy != "interpolate":
        return None
    if isinstance(value, ast.Call) and value.func == "mix":
        x, y, t = value.args
        one = ast.Num(1, "1", span=span)
        keep = ast.BinOp("*", ast.BinOp("-", one, t, span=span), ast.Attr(x, emb, span=span),
                         span=span)
        return ast.BinOp("+", keep, ast.BinOp("*", t, ast.Attr(y, emb, span=span), span=span),
                         span=span)
    if isinstance(value, ast.Call) and value.func == "mean":
        return ast.Call("mean", (ast.Attr(value.args[0], emb, span=span),), span=span)
    return ast.Attr(value, emb, span=span)
