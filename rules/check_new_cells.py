"""The values a scene's rewrites give the cells they create (DESIGN.md §3.1).

A library rule (``std/topology2d``'s ``split_edge``) cannot name the embeddings of the files
that use it, so its own check cannot say whether a vertex it creates gets a sensible
``rest`` or ``vel``.  The scene that applies it can: for every ``apply r`` of a scene, every
new orbit of ``r`` that would get the default value of an embedding the scene reads (for
want of an expression in the rule or of a policy value: ``new interpolate`` or ``new copy``
with the node placed, or ``new default``) gets ``W-new-cell-default``, at the ``apply``.

What the scene reads: the embeddings read by its ``init`` and ``step`` items (attribute
rules, whole-embedding assignments, the guards and expressions of applied rules), its
``fix`` condition, its integrator's state and its outputs.

Likewise, an orbit that ``r`` merges gets the default value of such an embedding when the
rule has no expression for it (its file cannot see it): ``W-merge-default``, at the
``apply``, unless the embedding is declared ``new default`` (the default is right on the
cells rewrites make).
"""

from __future__ import annotations

from collections.abc import Iterable

from gmrules.rules import ast
from gmrules.rules.check_common import orbit_text
from gmrules.rules.check_topology import merge_defaults, new_orbit_defaults
from gmrules.rules.reads import expr_reads
from gmrules.rules.symbols import Symbols

__all__ = ["INTEGRATED", "check_new_cells", "scene_reads"]

INTEGRATED = ("pos", "vel", "force", "mass", "fixed")
"""What an integrator reads (the conventions of the README)."""


def _attribute_reads(rule: ast.AttributeRule, names: Iterable[str]) -> set[str]:
    out = expr_reads(rule.guard, names)
    for s in rule.body:
        out |= expr_reads(s.value, names)
        if isinstance(s, ast.Assign) and s.op != "=":
            out |= expr_reads(s.target, names)
    return out


def _item_reads(item: ast.StepItem, symbols: Symbols) -> set[str]:
    names = symbols.embeddings
    if isinstance(item, ast.CallRule) and item.name in symbols.attributes:
        return _attribute_reads(symbols.attributes[item.name], names)
    if isinstance(item, ast.WholeAssign):
        return expr_reads(item.value, names, whole=True)
    if isinstance(item, ast.Integrate):
        return {n for n in INTEGRATED if n in names}
    out: set[str] = set()
    for applied in ast.applies_of(item):
        rule = symbols.rules.get(applied.rule)
        if rule is None:
            continue
        out |= expr_reads(applied.at, names) | expr_reads(rule.guard, names)
        for a in rule.assigns:
            out |= expr_reads(a.value, names)
    return out


def scene_reads(scene: ast.Scene, symbols: Symbols) -> set[str]:
    """The embeddings a scene reads (see the module docstring)."""
    out: set[str] = set()
    for item in scene.items:
        if isinstance(item, (ast.Init, ast.Step)):
            for sub in item.items:
                out |= _item_reads(sub, symbols)
        elif isinstance(item, ast.Fix):
            out |= expr_reads(item.expr, symbols.embeddings)
        elif isinstance(item, ast.Run):
            out |= set(item.write) & set(symbols.embeddings)
    return out


def _applies(scene: ast.Scene) -> list[ast.Apply]:
    return [a for item in scene.items if isinstance(item, ast.Step)
            for sub in item.items for a in ast.applies_of(sub)]


def check_new_cells(scene: ast.Scene, symbols: Symbols) -> None:
    """Warn at each ``apply`` of ``scene`` whose new cells get read embeddings' defaults."""
    applies = [a for a in _applies(scene) if a.rule in symbols.rules]
    if not applies:
        return
    read = scene_reads(scene, symbols)
    done: set[str] = set()
    for item in applies:
        if item.rule in done:
            continue
        done.add(item.rule)
        for node, orbit, embs in new_orbit_defaults(symbols.rules[item.rule], symbols):
            hit = [e for e in embs if e in read]
            if not hit:
                continue
            names = ", ".join(hit)
            symbols.warning(
                item.span, "W-new-cell-default",
                f"apply {item.rule}: the new {orbit_text(orbit, symbols.dim)} orbit of "
                f"'{node}' gets the default value of {names}, which the scene reads",
                hint=f"declare {hit[0]} with 'new interpolate' (or 'new copy') to follow the "
                     "rule's placement of its new nodes, or 'new default' if the default is "
                     "right",
                rule=item.rule)
        _merged(item, symbols, read)


def _merged(item: ast.Apply, symbols: Symbols, read: set[str]) -> None:
    """``W-merge-default`` at an ``apply`` whose rule merges orbits of an embedding the scene
    reads without an expression for it (the rule's file cannot see the embedding)."""
    for first, other, orbit, embs in merge_defaults(symbols.rules[item.rule], symbols):
        hit = [e for e in embs if e in read and symbols.embeddings[e].decl.policy != "default"]
        if not hit:
            continue
        symbols.warning(
            item.span, "W-merge-default",
            f"apply {item.rule}: the {orbit_text(orbit, symbols.dim)} orbits of '{first}' "
            f"and '{other}' merge, and {', '.join(hit)}, which the scene reads, "
            f"{'gets its' if len(hit) == 1 else 'get their'} default value there",
            hint="the rule's file cannot name embeddings declared after it: recompute them "
                 "in the scene's init items (they re-run on the touched cells) and declare "
                 "them 'new default', or write the rule in your own file with an expression "
                 "for them",
            rule=item.rule)
