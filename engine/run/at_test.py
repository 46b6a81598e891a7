"""The ``at`` of an ``apply`` item, evaluated by a kernel of the step.

``apply r at EXPR`` selects the candidates of ``r`` (the cells of its hook's orbit type)
where ``EXPR`` holds on one of their darts.  When ``EXPR`` reads only the hook's own
embeddings (:func:`gmrules.rules.reads.reads_only_own`), and each of them lives on an orbit
that contains the hook's orbit, ``EXPR`` has one value per candidate: the value at the
candidate's representative dart.  It is then the attribute rule

    attribute r: at(n0: <hook orbit>) { n0.<test> = EXPR }

over the hook's orbit type, writing a hidden ``bool`` embedding (:data:`AT_PREFIX` + the
rule's name, on the hook's orbit) that the ``apply`` reads as its selection (the
``selected`` argument of :func:`gmrules.engine.rewrite.apply.apply_rule`).  The plan puts
that rule just before the ``apply``: it is compiled like any step item (numba or numpy), and
fused with the kernels before it (``spring_strain`` and the test run as one loop over the
edges in the tearing cloth), so a step where nothing tears pays one comparison per
candidate, inside the fused step, and no Python evaluation of ``EXPR``.

In ``apply { r1 at A; r2 at B }`` every such ``at`` is tested this way, before the program,
on the G-map as the step leaves it: r2's selection holds as long as r1 rewrote nothing
(an idle program then costs its tests only); once a rule of the program has rewritten the
G-map, the later ones evaluate their ``at`` when they run, on the G-map the earlier ones
left.  The k-th test of a program (k ≥ 1) writes ``at:<rule>#k``.
"""

from __future__ import annotations

from dataclasses import replace

from gmrules.engine.gmap import GMap
from gmrules.engine.rewrite import apply as rewrite_apply
from gmrules.engine.rewrite.plan import cached_plan
from gmrules.rules import ast
from gmrules.rules.reads import expr_reads, reads_only_own
from gmrules.rules.symbols import EmbeddingInfo, Symbols

__all__ = ["AT_PREFIX", "AtTest", "at_test"]

AT_PREFIX = "at:"
"""Prefix of the hidden embedding an ``at`` test writes (no ``.rules`` name has a colon)."""


class AtTest:
    """The attribute rule testing an ``apply`` item's ``at`` (see the module docstring).

    Attributes:
        rule: the synthesised attribute rule (its name ``"<rule>: at"``).
        embedding: the hidden ``bool`` embedding it writes, on the hook's orbit.
        orbit: the hook's orbit type (sorted alphas).
        symbols: the program's declarations with that embedding added.
    """

    def __init__(self, rule: ast.AttributeRule, embedding: str, orbit: tuple[int, ...],
                 symbols: Symbols) -> None:
        self.rule, self.embedding, self.orbit, self.symbols = rule, embedding, orbit, symbols

    def add_to(self, gmap: GMap) -> None:
        """Give ``gmap`` the hidden embedding (all False) if it has none."""
        if self.embedding not in gmap.embeddings:
            gmap.add_embedding(self.embedding, "bool", self.orbit, False)


def at_test(node: ast.Apply, rule: ast.Rule, symbols: Symbols, part: int = 0
            ) -> AtTest | None:
    """The ``at`` test of ``apply rule at EXPR`` (the ``part``-th rule of its program), or
    None when ``EXPR`` is not one value per candidate (see the module docstring), the rule
    has several hooks, or the rewriter's pre-filter is off
    (:data:`gmrules.engine.rewrite.apply.PREFILTER`)."""
    at = node.at
    if not rewrite_apply.PREFILTER or not isinstance(at, ast.Expr) or len(rule.hooks) != 1:
        return None
    plan = cached_plan(rule, symbols.dim)
    hook = plan.hooks[0]
    orbit = tuple(sorted(plan.hook_types[0]))
    embs = symbols.embeddings
    if not reads_only_own(at, hook, (*plan.left, *plan.new), embs):
        return None
    reads = expr_reads(at, embs.keys() | {"fixed"})
    if any(n not in embs or not set(orbit) <= set(embs[n].orbit) for n in reads):
        return None
    suffix = f"#{part}" if part else ""
    name = f"{AT_PREFIX}{rule.name}{suffix}"
    decl = ast.EmbeddingDecl(name, "bool", ast.OrbitLit(orbit), span=node.span)
    info = EmbeddingInfo(name, "bool", orbit, None, decl)
    body = (ast.Assign(ast.Attr(ast.Name(hook), name), "=", at, span=node.span),)
    test = ast.AttributeRule(f"{rule.name}: at{suffix}", hook, ast.OrbitLit(orbit), body,
                             span=node.span)
    return AtTest(test, name, orbit, replace(symbols, embeddings={**embs, name: info}))
