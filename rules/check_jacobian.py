"""The check of a scene whose solver needs the step's force Jacobians.

An integrator that solves with the Jacobians of the force (:data:`JACOBIAN_INTEGRATORS`:
``implicit_euler``) gets them from the compiler, which differentiates each force item's
scalar code (:mod:`gmrules.rules.derivatives`).  A force item (an attribute rule or
assignment before ``integrate`` that writes ``force``) that calls a built-in without a
derivative (:func:`gmrules.rules.derivatives.no_derivative`: ``eigh``...) would stop the run,
so it is an error here: ``E-no-derivative``, at the call; so is a reduction of ``pos`` or
``vel`` over an orbit (``mean(f.<a0,a1>.pos)``), whose number of input cells is known only
at run time.
"""

from __future__ import annotations

from collections.abc import Iterator

from gmrules.rules import ast
from gmrules.rules.builtins import REDUCTIONS
from gmrules.rules.derivatives import no_derivative
from gmrules.rules.symbols import Symbols

__all__ = ["JACOBIAN_INTEGRATORS", "check_jacobian"]

JACOBIAN_INTEGRATORS = ("implicit_euler", "static")
"""The built-in integrators that need the force Jacobians: those whose record in
:data:`gmrules.physics.integrators.INTEGRATORS` has ``needs_jacobian`` set (``rules/`` does not
import ``physics/``; a test keeps the two in step)."""


def _calls(root: object) -> Iterator[ast.Call]:
    """Every call under an AST node, in source order."""
    stack = [root]
    while stack:
        node = stack.pop()
        if isinstance(node, tuple):
            stack.extend(reversed(node))
        elif hasattr(node, "__dataclass_fields__"):
            if isinstance(node, ast.Call):
                yield node
            stack.extend(reversed([getattr(node, f) for f in node.__dataclass_fields__
                                   if f != "span"]))


def _body(item: ast.StepItem, symbols: Symbols) -> tuple[str, object] | None:
    """(name, AST) of a step item that writes ``force``, or None."""
    if isinstance(item, ast.WholeAssign):
        return (f"{item.embedding} {item.op} ...", item.value) if item.embedding == "force" \
            else None
    rule = symbols.attributes.get(item.name) if isinstance(item, ast.CallRule) else None
    if rule is None or not any(isinstance(s, ast.Assign) and isinstance(s.target, ast.Attr)
                               and s.target.name == "force" for s in rule.body):
        return None
    return rule.name, (rule.guard, rule.body)


def _reduced_input(call: ast.Call) -> str | None:
    """``pos`` or ``vel`` when the call reduces it over an orbit (``mean(f.<a0,a1>.pos)``:
    the number of cells, so of input directions, is known only at run time)."""
    if call.func not in REDUCTIONS or len(call.args) != 1:
        return None
    arg = call.args[0]
    if isinstance(arg, ast.Attr) and isinstance(arg.base, ast.OrbitSel) \
            and arg.name in ("pos", "vel"):
        return arg.name
    return None


def check_jacobian(step: ast.Step, symbols: Symbols, scene: str) -> None:
    """Report the calls without a derivative in the force items of a step whose integrator
    needs the Jacobians; diagnostics go to ``symbols``."""
    where = next((k for k, i in enumerate(step.items) if isinstance(i, ast.Integrate)
                  and i.name in JACOBIAN_INTEGRATORS), None)
    if where is None:
        return
    integrator = step.items[where].name  # type: ignore[union-attr]
    lacking = no_derivative()
    for item in step.items[:where]:
        found = _body(item, symbols)
        if found is None:
            continue
        name, body = found
        for call in _calls(body):
            read = _reduced_input(call)
            if read is not None:
                symbols.error(call.span, "E-no-derivative",
                              f"{call.func}() of {read} over an orbit has no derivative, and "
                              f"'integrate {integrator}' needs the Jacobian of the force of "
                              f"{name}",
                              hint=f"read {read} at named cells (x.{read}, x.a0.{read}, ...) "
                                   "instead of reducing it", rule=scene)
            elif call.func in lacking:
                symbols.error(call.span, "E-no-derivative",
                              f"{call.func}() has no derivative, and 'integrate {integrator}' "
                              f"needs the Jacobian of the force of {name}",
                              hint=f"integrate with an explicit integrator (symplectic_euler), "
                                   f"or write the force without {call.func}()", rule=scene)
