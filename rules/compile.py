"""Lowering: checked AST → IR (:mod:`gmrules.rules.ir`), and invariant hoisting.

- :func:`lower_attribute` turns an attribute rule into a :class:`~gmrules.rules.ir.KernelIR`
  (statements in order: a read of the row's own cell after an ``=`` into it becomes a let of
  the written value, see :mod:`gmrules.rules.own_cells`);
- :func:`lower_whole_assign` turns a scene's ``force = vec3(0,-9.81,0) * mass`` into the same
  form: a rule over ``force``'s own orbit in which bare embedding names read the row's cell;
- :func:`lower_expression` lowers a guard, a node assignment or a ``fix`` expression over
  named dart variables into an :class:`~gmrules.rules.ir.ExprIR`;
- :func:`hoist` marks the subexpressions that only depend on unwritten embeddings.

Every function raises :class:`~gmrules.rules.errors.CheckError` with every diagnostic found
when the input does not type-check.  Nothing here touches G-map arrays.

Example:
    >>> from gmrules.rules.parser import parse
    >>> from gmrules.rules.symbols import collect
    >>> f = parse("gmap 2\\nembedding pos : vec3 on vertex\\n"
    ...           "attribute lift(v: vertex) { v.pos = v.pos + vec3(0, 0, 1) }")
    >>> ir = lower_attribute(collect([f]).attributes["lift"], collect([f]))
    >>> sorted(ir.reads), sorted(ir.writes)
    (['pos'], ['pos'])
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from gmrules.rules import ast, ir
from gmrules.rules.errors import CheckError
from gmrules.rules.symbols import Symbols
from gmrules.rules.types import (
    Elaborator,
    VarInfo,
    elaborate_attribute,
    elaborate_whole_assign,
)

__all__ = ["constant_value", "hoist", "lower_attribute", "lower_expression",
           "lower_whole_assign"]


def constant_value(expr: ast.Expr, symbols: Symbols, _depth: int = 0,
                   env: Mapping[str, float] | None = None) -> float | None:
    """The value of a constant expression (numbers, + - * / ^, other parameters), or None.

    ``env`` gives values that replace parameters' declared ones (overrides, and parameters
    already evaluated in declaration order)."""
    if _depth > 32:
        return None
    if isinstance(expr, ast.Num):
        return float(expr.value)
    if isinstance(expr, ast.UnaryOp) and expr.op == "-":
        v = constant_value(expr.operand, symbols, _depth + 1, env)
        return None if v is None else -v
    if isinstance(expr, ast.Name) and env is not None and expr.id in env:
        value = env[expr.id]
        return float(value) if isinstance(value, int | float) else None  # a vec3: not folded
    if isinstance(expr, ast.Name) and expr.id in symbols.params:
        return constant_value(symbols.params[expr.id].value, symbols, _depth + 1, env)
    if isinstance(expr, ast.BinOp) and expr.op in ("+", "-", "*", "/", "^"):
        a = constant_value(expr.left, symbols, _depth + 1, env)
        b = constant_value(expr.right, symbols, _depth + 1, env)
        if a is None or b is None:
            return None
        try:
            return {"+": a + b, "-": a - b, "*": a * b,
                    "/": a / b if b != 0 else None, "^": a ** b}[expr.op]  # type: ignore[return-value]
        except (OverflowError, ZeroDivisionError, TypeError):
            return None
    return None


def _raise_if_errors(symbols: Symbols, before: int) -> None:
    new = symbols.diagnostics[before:]
    if any(d.severity == "error" for d in new):
        raise CheckError(tuple(new))


def _default(param: str, symbols: Symbols) -> float | None:
    """The declared value of a parameter (a component of a vec3 one when its value is a
    ``vec3(x, y, z)`` of constants); the clock's is 0 (its value outside a run)."""
    if param in ir.CLOCK_PARAMS:
        return 0.0
    part = ir.split_component(param)
    if part is None:
        return constant_value(symbols.params[param].value, symbols)
    value = symbols.params[part[0]].value
    if isinstance(value, ast.Call) and value.func == "vec3" and len(value.args) == 3:
        return constant_value(value.args[part[1]], symbols)
    return None


def _defaults(params: list[str], symbols: Symbols) -> tuple[float | None, ...]:
    return tuple(_default(p, symbols) for p in params)


def _embeddings(el: Elaborator) -> tuple[tuple[str, str, tuple[int, ...]], ...]:
    return tuple((n, t, o) for n, (t, o) in sorted(el.embeddings.items()))


def lower_expression(expr: ast.Expr, variables: dict[str, tuple[int, ...]],
                     symbols: Symbols) -> ir.ExprIR:
    """Lower an expression over dart variables.

    Args:
        expr: the expression (``n0.strain > 0.3``, ``(n0.pos + n1.pos) / 2``, ``v.pos.y >
            0.999``).
        variables: each dart variable and the orbit type it stands for (may be ``()``).
        symbols: the program's declarations.

    Raises:
        CheckError: if the expression does not type-check.
    """
    before = len(symbols.diagnostics)
    scope = {v: VarInfo("dart", orbit=tuple(o)) for v, o in variables.items()}
    el = Elaborator(symbols, scope)
    node = el.value(expr)
    _raise_if_errors(symbols, before)
    assert node is not None
    return ir.ExprIR(node, node.type, tuple(el.paths), tuple(el.params),
                    _defaults(el.params, symbols), _embeddings(el))


def lower_attribute(rule: ast.AttributeRule, symbols: Symbols) -> ir.KernelIR:
    """Lower an attribute rule to a kernel IR.

    Raises:
        CheckError: if the rule does not type-check.
    """
    before = len(symbols.diagnostics)
    el, orbit, guard, stores = elaborate_attribute(rule, symbols)
    _raise_if_errors(symbols, before)
    assert orbit is not None
    return ir.KernelIR(rule.name, rule.var, orbit, symbols.dim, tuple(el.paths), tuple(el.lets),
                      guard, tuple(stores), tuple(el.params), _defaults(el.params, symbols),
                      _embeddings(el))


def lower_whole_assign(item: ast.WholeAssign, symbols: Symbols) -> ir.KernelIR:
    """Lower ``emb op expr`` (a scene step item) to a kernel over ``emb``'s orbit.

    Raises:
        CheckError: if the assignment does not type-check.
    """
    before = len(symbols.diagnostics)
    el, orbit, store = elaborate_whole_assign(item, symbols)
    _raise_if_errors(symbols, before)
    assert orbit is not None and store is not None
    return ir.KernelIR(f"{item.embedding} {item.op}", el.paths[0].root, orbit, symbols.dim,
                      tuple(el.paths), (), None, (store,), tuple(el.params),
                      _defaults(el.params, symbols), _embeddings(el))


# ---------------------------------------------------------------------------- hoisting

class _Hoister:
    """Replaces maximal invariant subexpressions by :class:`~gmrules.rules.ir.HoistRef`."""

    def __init__(self, kernel: ir.KernelIR, invariant: frozenset[str]) -> None:
        self.kernel = kernel
        self.invariant = invariant
        self.hoisted: list[ir.Node] = []
        self.let_invariant: list[bool] = []
        self.let_reads: list[bool] = []  # per let: its value reads embeddings (via lets too)

    def is_invariant(self, node: ir.Node) -> bool:
        for n in ir.walk(node):
            if isinstance(n, ir.Read | ir.Reduce) and n.emb not in self.invariant:
                return False
            if isinstance(n, ir.LetRef) and not self.let_invariant[n.index]:
                return False
            if isinstance(n, ir.ParamRef) and self.kernel.params[n.index] in ir.CLOCK_PARAMS:
                return False  # t and step change every step
        return True

    def reads_embeddings(self, node: ir.Node) -> bool:
        """Whether ``node`` reads an embedding, directly or through the lets it uses."""
        return any(isinstance(n, ir.Read | ir.Reduce)
                   or (isinstance(n, ir.LetRef) and self.let_reads[n.index])
                   for n in ir.walk(node))

    def worth_hoisting(self, node: ir.Node) -> bool:
        """Hoist real computations that read embeddings, directly or through invariant lets
        (``let Jit = transpose(inv(J))`` with J from rest); never a bare read, a let or a
        constant."""
        if isinstance(node, ir.Read | ir.Const | ir.ParamRef | ir.LetRef | ir.HoistRef):
            return False
        if isinstance(node, ir.Component) and isinstance(node.arg, ir.Read | ir.LetRef):
            return False
        return self.reads_embeddings(node)

    def transform(self, node: ir.Node) -> ir.Node:
        if self.is_invariant(node):
            if self.worth_hoisting(node):
                if node not in self.hoisted:
                    self.hoisted.append(node)
                return ir.HoistRef(node.type, self.hoisted.index(node))
            return node
        kids = ir.children(node)
        if not kids:
            return node
        new = tuple(self.transform(k) for k in kids)
        if isinstance(node, ir.Component | ir.Unary):
            return replace(node, arg=new[0])
        if isinstance(node, ir.Binary):
            return replace(node, left=new[0], right=new[1])
        if isinstance(node, ir.Call):
            return replace(node, args=new)
        assert isinstance(node, ir.Cond)
        return replace(node, cond=new[0], a=new[1], b=new[2])


def hoist(kernel: ir.KernelIR, invariant: frozenset[str]) -> ir.KernelIR:
    """Mark the subexpressions that only read embeddings in ``invariant``.

    Each maximal such subexpression that computes something from embeddings (not a bare read)
    becomes a :class:`~gmrules.rules.ir.HoistRef` into ``hoisted``; the engine computes them
    once per topology version (and parameter values).  What reads the clock (``t``,
    ``step``) is not invariant.  A let whose value is invariant is kept
    (its value becomes a HoistRef) and makes later uses invariant too.  Embeddings the rule
    writes are never invariant.

    Args:
        kernel: a kernel without hoisting.
        invariant: embeddings that no rule of the step writes (from the scheduler).
    """
    inv = frozenset(invariant) - kernel.writes
    h = _Hoister(kernel, inv)
    lets: list[ir.Node] = []
    for value in kernel.lets:
        h.let_invariant.append(False)
        h.let_reads.append(False)
        invariant_let = h.is_invariant(value)
        reads = h.reads_embeddings(value)
        lets.append(h.transform(value))
        h.let_invariant[-1], h.let_reads[-1] = invariant_let, reads
    # A hoisted expression may use an invariant let: it refers to the transformed let, whose
    # own hoisted parts come earlier in ``hoisted``, so evaluating in order works.
    guard = None if kernel.guard is None else h.transform(kernel.guard)
    stores = tuple(replace(w, value=h.transform(w.value)) for w in kernel.stores)
    return replace(kernel, lets=tuple(lets), guard=guard, stores=stores,
                   hoisted=tuple(h.hoisted), invariant=inv)
