"""Evaluation of a topological rule's expressions (guards, node expressions, ``at``).

Every expression of a topological rule is evaluated on the state **before** the rewrite,
once per row, with the rule's left node variables bound to their darts in that row.  This
module is the one place that does it: :func:`evaluate` lowers the expression with
:func:`gmrules.rules.compile.lower_expression` (memoised) and runs it with
:func:`gmrules.engine.compile.kernels.evaluate`, the numpy back end of attribute rules, so both
follow DESIGN.md §3.2: ``x.a0`` follows an alpha, ``x.pos`` reads the value of the cell
holding the dart, ``mean(x.<a0,a1>.pos)`` reduces over the distinct cells in an orbit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from gmrules.engine.compile.kernels import evaluate as run_expression
from gmrules.engine.compile.kernels import item_shape
from gmrules.engine.gmap import GMap
from gmrules.rules import ast
from gmrules.rules.compile import constant_value, lower_expression
from gmrules.rules.errors import GmrulesError
from gmrules.rules.ir import ExprIR
from gmrules.rules.placement import policy_expr
from gmrules.rules.symbols import Symbols
from gmrules.rules.types import param_type

__all__ = ["evaluate", "param_values", "policy_assigns"]


_LOWERED: dict[tuple[int, int, tuple[str, ...], tuple[int, ...]],
               tuple[ast.Expr, Symbols, ExprIR]] = {}


def _lowered(expr: ast.Expr, symbols: Symbols, names: tuple[str, ...],
             orbit: tuple[int, ...]) -> ExprIR:
    """The lowered form of an expression (memoised).

    Raises:
        CheckError: if the expression does not type-check against the declarations.
    """
    key = (id(expr), id(symbols), names, orbit)
    hit = _LOWERED.get(key)
    if hit is not None and hit[0] is expr and hit[1] is symbols:
        return hit[2]
    before = len(symbols.diagnostics)
    try:
        low = lower_expression(expr, dict.fromkeys(names, orbit), symbols)
    finally:
        del symbols.diagnostics[before:]
    if len(_LOWERED) > 1024:
        _LOWERED.clear()
    _LOWERED[key] = (expr, symbols, low)
    return low


def evaluate(expr: ast.Expr, gmap: GMap, symbols: Symbols, params: dict[str, float],
             bindings: dict[str, np.ndarray], rows: int,
             orbit: tuple[int, ...] = ()) -> np.ndarray:
    """Evaluate an expression once per row.

    Args:
        expr: the expression.
        gmap: the G-map, before the rewrite.
        symbols: the program's declarations.
        params: parameter values by name.
        bindings: rule variable -> int array (rows,) of darts.
        rows: the number of rows (for expressions that bind no variable).
        orbit: the orbit type the variables stand for (the hook's).

    Returns:
        array (rows,), (rows, 3) or (rows, 3, 3).
    """
    darts = {k: np.asarray(v, dtype=np.int64) for k, v in bindings.items()}
    low = _lowered(expr, symbols, tuple(sorted(darts)), orbit)
    out = np.asarray(run_expression(low, gmap, darts, params))
    shape = (rows, *item_shape(low.type))
    return out if out.shape == shape else np.broadcast_to(out, shape).copy()


_POLICY: dict[tuple[int, str, str], tuple[ast.Expr, ast.Expr | None]] = {}


def policy_assigns(placements: tuple[tuple[str, ast.Expr], ...], names: Iterable[str],
                   symbols: Symbols) -> list[tuple[str, str, ast.Expr]]:
    """The node expressions the rule's placements stand for (DESIGN.md §3.1).

    Args:
        placements: ``(node, placement)`` of the rule.
        names: the embeddings of the G-map (those not declared in ``symbols`` follow the
            ``default`` policy).
        symbols: the program's declarations, with each embedding's policy.

    Returns:
        ``(node, embedding, expression)`` for every placement and every embedding whose
        policy is ``interpolate`` or ``copy``; the expressions are memoised, so that their
        lowered forms are too.
    """
    out = []
    for name in names:
        info = symbols.embeddings.get(name)
        if info is None or info.policy == "default":
            continue
        for node, value in placements:
            key = (id(value), name, info.policy)
            hit = _POLICY.get(key)
            if hit is None or hit[0] is not value:
                if len(_POLICY) > 1024:
                    _POLICY.clear()
                hit = _POLICY[key] = (value, policy_expr(value, name, info.policy))
            expr = hit[1]
            if expr is not None:
                out.append((node, name, expr))
    return out


def param_values(symbols: Symbols, overrides: Mapping[str, Any] | None = None
                 ) -> dict[str, Any]:
    """Every declared parameter's value, in declaration order, with ``overrides`` replacing
    declared values; a parameter defined from another one sees its override (as the scene's
    :func:`gmrules.engine.run.scene.resolve_params` does).  Parameters that are not constant
    expressions are left out; overrides of undeclared names are kept.  A vec3 parameter's
    value is three numbers (a tuple), kept as given."""
    env = {k: tuple(float(c) for c in v) if isinstance(v, tuple | list) else float(v)
           for k, v in (overrides or {}).items()}
    out: dict[str, Any] = {}
    for name, p in symbols.params.items():
        if name in env:
            out[name] = env[name]
            continue
        v = constant_value(p.value, symbols, env={**env, **out})
        if v is None and param_type(symbols, name) == "vec3":
            v = _vector_value(p.value, symbols, {**env, **out})
        if v is not None:
            out[name] = v
    return {**env, **out}


def _vector_value(expr: ast.Expr, symbols: Symbols, env: Mapping[str, Any]
                  ) -> tuple[float, ...] | None:
    """The value of a vec3 parameter's expression (``normalize(d)``), evaluated once with
    numpy; None when it reads what is not a constant."""
    try:
        lowered = lower_expression(expr, {}, symbols)
        value = np.asarray(run_expression(lowered, GMap(symbols.dim), {}, env))
    except GmrulesError:
        return None
    return tuple(float(c) for c in value.reshape(-1)[:3])
