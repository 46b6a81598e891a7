"""Forward-mode derivatives of the scalar code that built-ins expand into.

The numba back end expands vec3/mat3 arithmetic and every built-in into straight-line scalar
statements ``tN = <expression>`` (:data:`gmrules.rules.builtins.Emit`).  This module gives
the tangent of such an expression in each input direction, as expression text, from the
tangents of the names it uses: the rules of the elementary operations (``+ - * / **``,
``math.sqrt exp log sin cos tan acos asin atan atan2 floor``, ``float``, ``abs``) and, for a
conditional ``a if c else b`` (``min``, ``max``, ``clamp``, ``if``), the tangent of the branch
taken, as automatic-differentiation tools do.  Comparisons and boolean operators have no
tangent.  So a built-in whose expansion is made of these operations is differentiable for
free; :func:`differentiable` says which ones are (those without a numba expansion are not).

A built-in may instead bring a rule of its own (:func:`call_rule`: the closed-form tangent of
``polar`` and ``eigvalsh``, :mod:`gmrules.rules.spectral_tangents`): the derivative kernels
then emit its value by its expansion without tangents and its tangent by the rule, rather
than differentiate every statement of the expansion (the unrolled Jacobi sweeps of
``polar`` gave a kernel whose compile did not finish in 10 minutes).

The expression text is generated code from fixed templates (never user text); it is parsed
with :mod:`ast` to be differentiated, never evaluated here.

Tangents are sparse: a ``dict`` direction -> expression text, a missing direction being an
exact zero, so that code is only generated for the directions a value depends on.
"""

from __future__ import annotations

import ast as pyast
import functools
from collections.abc import Callable

from gmrules.rules.builtins import BUILTINS
from gmrules.rules.spectral_tangents import CALL_RULES, CallRule

__all__ = ["CallRule", "NotDifferentiable", "Tangent", "call_rule", "derive", "differentiable",
           "no_derivative"]

Tangent = dict[int, str]
"""Direction -> the tangent's expression text; a missing direction is 0."""

Leaf = Callable[[str], Tangent | None]
"""The tangent of a name or subscript (``t12``, ``v3[c1, 0]``), or None if it has none."""


class NotDifferentiable(Exception):  # noqa: N818 - a reason, not an error of the user
    """An expression holds an operation this module has no derivative rule for."""


def _p(text: str) -> str:
    return text if text.replace("_", "").isalnum() else f"({text})"


def _neg(t: str) -> str:
    if t == "1.0":
        return "-1.0"
    if t == "-1.0":
        return "1.0"
    return f"-{_p(t)}"


def _scale(t: str, factor: str) -> str:
    """``t * factor`` with the unit tangents folded."""
    if t == "1.0":
        return _p(factor)
    if t == "-1.0":
        return f"-{_p(factor)}"
    return f"{_p(t)} * {_p(factor)}"


def _add(*terms: Tangent) -> Tangent:
    out: dict[int, list[str]] = {}
    for t in terms:
        for d, e in t.items():
            out.setdefault(d, []).append(e)
    return {d: " + ".join(_p(e) for e in es) if len(es) > 1 else es[0]
            for d, es in out.items()}


def _map(t: Tangent, f: Callable[[str], str]) -> Tangent:
    return {d: f(e) for d, e in t.items()}


_UNARY: dict[str, Callable[[str], str]] = {
    # d f(x) = f'(x) dx, with x the argument's text
    "math.sqrt": lambda x: f"0.5 / math.sqrt({x})",
    "math.exp": lambda x: f"math.exp({x})",
    "math.log": lambda x: f"1.0 / ({x})",
    "math.sin": lambda x: f"math.cos({x})",
    "math.cos": lambda x: f"-math.sin({x})",
    "math.tan": lambda x: f"1.0 / (math.cos({x}) * math.cos({x}))",
    "math.acos": lambda x: f"-1.0 / math.sqrt(1.0 - ({x}) * ({x}))",
    "math.asin": lambda x: f"1.0 / math.sqrt(1.0 - ({x}) * ({x}))",
    "math.atan": lambda x: f"1.0 / (1.0 + ({x}) * ({x}))",
}


class _Deriver:
    def __init__(self, leaf: Leaf) -> None:
        self.leaf = leaf

    def tangent(self, node: pyast.expr) -> Tangent:
        if isinstance(node, pyast.Constant):
            return {}
        if isinstance(node, pyast.Name | pyast.Subscript):
            got = self.leaf(pyast.unparse(node))
            return {} if got is None else got
        if isinstance(node, pyast.Attribute):  # math.inf, math.nan
            return {}
        if isinstance(node, pyast.Compare | pyast.BoolOp):
            return {}
        if isinstance(node, pyast.UnaryOp):
            if isinstance(node.op, pyast.Not):
                return {}
            if isinstance(node.op, pyast.USub):
                return _map(self.tangent(node.operand), _neg)
            if isinstance(node.op, pyast.UAdd):
                return self.tangent(node.operand)
        if isinstance(node, pyast.BinOp):
            return self.binary(node)
        if isinstance(node, pyast.IfExp):
            a, b = self.tangent(node.body), self.tangent(node.orelse)
            c = pyast.unparse(node.test)
            return {d: f"{_p(a.get(d, '0.0'))} if {c} else {_p(b.get(d, '0.0'))}"
                    for d in sorted(a.keys() | b.keys())}
        if isinstance(node, pyast.Call):
            return self.call(node)
        raise NotDifferentiable(pyast.unparse(node))

    def binary(self, node: pyast.BinOp) -> Tangent:
        a, b = pyast.unparse(node.left), pyast.unparse(node.right)
        da, db = self.tangent(node.left), self.tangent(node.right)
        op = node.op
        if isinstance(op, pyast.Add):
            return _add(da, db)
        if isinstance(op, pyast.Sub):
            return _add(da, _map(db, _neg))
        if isinstance(op, pyast.Mult):
            return _add(_map(da, lambda t: _scale(t, b)), _map(db, lambda t: _scale(t, a)))
        if isinstance(op, pyast.Div):
            return _add(_map(da, lambda t: f"{_p(t)} / {_p(b)}"),
                        _map(db, lambda t: f"-{_p(t)} * {_p(a)} / ({_p(b)} * {_p(b)})"))
        if isinstance(op, pyast.Pow):
            base = _map(da, lambda t: _scale(t, f"{_p(b)} * {_p(a)} ** ({_p(b)} - 1.0)"))
            expo = _map(db, lambda t: _scale(t, f"math.log({a}) * {_p(a)} ** {_p(b)}"))
            return _add(base, expo)
        raise NotDifferentiable(pyast.unparse(node))

    def call(self, node: pyast.Call) -> Tangent:
        fn = pyast.unparse(node.func)
        args = [pyast.unparse(a) for a in node.args]
        if node.keywords:
            raise NotDifferentiable(pyast.unparse(node))
        if fn == "float" and len(args) == 1:
            return self.tangent(node.args[0])
        if fn == "math.floor":
            return {}
        if fn == "abs" and len(args) == 1:
            x = args[0]
            return _map(self.tangent(node.args[0]),
                        lambda t: f"{_p(t)} if {_p(x)} >= 0 else -{_p(t)}")
        if fn in _UNARY and len(args) == 1:
            f = _UNARY[fn](args[0])
            return _map(self.tangent(node.args[0]), lambda t: _scale(t, f))
        if fn == "math.atan2" and len(args) == 2:
            y, x = args
            r2 = f"(({x}) * ({x}) + ({y}) * ({y}))"
            dy, dx = self.tangent(node.args[0]), self.tangent(node.args[1])
            return _add(_map(dy, lambda t: _scale(t, f"({x}) / {r2}")),
                        _map(dx, lambda t: _scale(t, f"-({y}) / {r2}")))
        raise NotDifferentiable(pyast.unparse(node))


def derive(expr: str, leaf: Leaf) -> Tangent:
    """The tangent of generated expression ``expr``.

    Args:
        expr: one expression of generated scalar code (the right side of ``tN = ...``).
        leaf: the tangent of each name or subscript it reads (None: a constant).

    Raises:
        NotDifferentiable: it holds an operation without a derivative rule here.
    """
    try:
        tree = pyast.parse(expr, mode="eval")
    except SyntaxError as exc:  # generated code always parses; be safe all the same
        raise NotDifferentiable(expr) from exc
    return _Deriver(leaf).tangent(tree.body)


def call_rule(name: str, sig: int) -> CallRule | None:
    """The tangent rule of signature ``sig`` of built-in ``name`` as a whole, or None when its
    derivative is that of its expansion's statements."""
    rule = CALL_RULES.get(name)
    return rule if rule is not None and len(BUILTINS[name].sigs) == 1 and sig == 0 else None


def _probe(name: str, sig: int) -> bool:
    """Whether the expansion of signature ``sig`` of built-in ``name`` differentiates, with
    every argument component an input direction of its own."""
    b = BUILTINS[name]
    expand = b.expand[sig]
    if expand is None:
        return False
    sizes = {"bool": 1, "int": 1, "float": 1, "vec3": 3, "mat3": 9}
    args, count = [], 0
    for type_ in b.sigs[sig][0]:
        args.append([f"t{count + j}" for j in range(sizes[type_])])
        count += sizes[type_]
    tangents: dict[str, Tangent] = {f"t{j}": {j: "1.0"} for j in range(count)}
    made = [count]

    def emit(expr: str) -> str:
        made[0] += 1
        out = f"t{made[0]}"
        # each tangent by a name of its own, as the derivative kernels write them: the text
        # of a long expansion (unrolled Jacobi sweeps) inlined would grow exponentially
        tangents[out] = {d: f"{out}_{d}" for d in derive(expr, tangents.get)}
        return out

    def plain(expr: str) -> str:  # a statement that is not differentiated
        made[0] += 1
        return f"t{made[0]}"

    rule = call_rule(name, sig)
    try:
        if rule is None:
            expand(args, emit)
        else:
            rule(args, [[tangents[c] for c in a] for a in args], plain)
    except NotDifferentiable:
        return False
    return True


@functools.cache
def differentiable(name: str) -> bool:
    """Whether every signature of built-in ``name`` has a scalar expansion made of
    differentiable operations (so a force that calls it has a Jacobian)."""
    b = BUILTINS[name]
    return all(_probe(name, s) for s in range(len(b.sigs)))


@functools.cache
def no_derivative() -> frozenset[str]:
    """The built-ins without a derivative (:func:`differentiable` is False)."""
    return frozenset(n for n in BUILTINS if not differentiable(n))
