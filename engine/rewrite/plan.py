"""The resolved structure of a topological rule, as the matcher and the rewriter use it.

:func:`plan_rule` turns a parsed :class:`~gmrules.rules.ast.Rule` into a :class:`RulePlan`:
hook orbit types in header order, each node's label, a spanning tree of the left graph from
the hooks (the matcher computes a node's darts by following it), the left arcs that are not
in the tree (checked explicitly), the right arcs, and which nodes are preserved, deleted and
created.

Plans assume a rule that passed the static checker (:mod:`gmrules.rules.check_topology`);
shapes the engine cannot execute (a left node no hook reaches, a left arc between two hooks'
parts, a label of the wrong length...) raise :class:`~gmrules.rules.errors.CheckError` with a
positioned diagnostic rather than producing a wrong rewrite.

Example:
    >>> from gmrules.rules.parser import parse
    >>> rule = parse('''rule unsew_faces(n0: <a0>) {
    ...     left  { n0 -a2- n1:<a0> }
    ...     right { n0 -a2- n0  n1 -a2- n1 } }''').decls[0]
    >>> p = plan_rule(rule, 2)
    >>> p.tree, p.kept, p.right_arcs
    ((('n1', 'n0', 2),), ('n0', 'n1'), (('n0', 2, 'n0'), ('n1', 2, 'n1')))
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from gmrules.rules import ast
from gmrules.rules.errors import CheckError
from gmrules.rules.symbols import diagnostic_at

__all__ = ["Label", "RulePlan", "cached_plan", "plan_rule"]

Label = tuple[int | None, ...]
"""A node label: one alpha (or ``None`` for ``_``) per position of the hook's orbit type."""

Arc = tuple[str, int, str]
"""An explicit arc ``(x, i, y)``; ``x == y`` is a loop (``x`` is i-free)."""


@dataclass(frozen=True)
class RulePlan:
    """A topological rule resolved for one G-map dimension.

    Attributes:
        name: the rule's name.
        dim: the G-map dimension.
        hooks: hook node names, in header order.
        hook_types: per hook, its orbit type (t1..tk) in header order (not sorted: label
            position j corresponds to alpha ``hook_types[h][j]``).
        k: the number of label positions.
        left: left node names: hooks first, then in spanning-tree order.
        part: node -> index of the hook whose connected part it belongs to (left nodes).
        left_labels: left node -> label (a hook's label is its own type: the identity).
        tree: ``(node, parent, alpha)`` in an order where parents come first: the darts of
            ``node`` in a row are ``alpha[alpha, darts of parent]``.
        left_checks: left arcs not in the tree, loops included, checked explicitly.
        right: right node names in order of first mention.
        right_labels: right node -> label (a preserved node keeps its left label unless one
            is written on the right).
        right_arcs: right explicit arcs, each once, loops included.
        kept: preserved nodes (on both sides), in left order.
        deleted: left nodes absent on the right, in left order.
        new: created nodes, in order of first mention on the right (their darts are
            allocated in this order).
        assigns: ``(node, embedding, expression)`` of the rule's node expressions.
        places: ``(node, placement)`` of the rule's placements of new nodes
            (:mod:`gmrules.rules.placement`).
        guard: the guard expression or None.
        rule: the rule itself.
    """

    name: str
    dim: int
    hooks: tuple[str, ...]
    hook_types: tuple[tuple[int, ...], ...]
    k: int
    left: tuple[str, ...]
    part: dict[str, int]
    left_labels: dict[str, Label]
    tree: tuple[tuple[str, str, int], ...]
    left_checks: tuple[Arc, ...]
    right: tuple[str, ...]
    right_labels: dict[str, Label]
    right_arcs: tuple[Arc, ...]
    kept: tuple[str, ...]
    deleted: tuple[str, ...]
    new: tuple[str, ...]
    assigns: tuple[tuple[str, str, ast.Expr], ...]
    guard: ast.Expr | None
    rule: ast.Rule
    places: tuple[tuple[str, ast.Expr], ...] = ()

    @property
    def multi_hook(self) -> bool:
        """Whether the rule has several hooks (rows pair up by traversal)."""
        return len(self.hooks) > 1

    def label_frees(self, node: str) -> tuple[tuple[int, int], ...]:
        """``(position, alpha)`` of a preserved node's implicit links that the right removes.

        A position whose left label is an alpha and whose right label is ``_`` loses that
        link (the rule usually re-links the alpha by an explicit arc, written afterwards).
        """
        left, right = self.left_labels[node], self.right_labels[node]
        return tuple((j, a) for j, (a, b) in enumerate(zip(left, right, strict=True))
                     if a is not None and b is None)


def _fail(rule: ast.Rule, span: ast.Span, message: str, code: str = "E-rule-shape") -> CheckError:
    span = span if span.file != "<string>" or span.line != 1 or span.col != 1 else rule.span
    return CheckError((diagnostic_at(span, code, message, rule=rule.name),))


def _hook_type(rule: ast.Rule, hook: ast.Hook, dim: int) -> tuple[int, ...]:
    try:
        alphas = ast.resolve_orbit(hook.orbit, dim)
    except KeyError:
        raise _fail(rule, hook.span, f"rule {rule.name}: hook {hook.name} names a cell that "
                                     f"does not exist in a {dim}-G-map") from None
    if any(a is None for a in alphas) or len(set(alphas)) != len(alphas):
        raise _fail(rule, hook.span, f"rule {rule.name}: the orbit of hook {hook.name} must "
                                     "list distinct alphas and no '_'")
    bad = [a for a in alphas if a is not None and not 0 <= a <= dim]
    if bad:
        raise _fail(rule, hook.span, f"rule {rule.name}: a{bad[0]} does not exist in a "
                                     f"{dim}-G-map")
    return tuple(a for a in alphas if a is not None)


def _side(rule: ast.Rule, graph: ast.Graph, dim: int, k: int, what: str
          ) -> tuple[list[str], dict[str, Label], list[Arc]]:
    """Node names in order of first mention, labels written on this side, arcs."""
    names: list[str] = []
    labels: dict[str, Label] = {}
    arcs: list[Arc] = []
    for chain in graph.chains:
        for node in chain.nodes:
            if node.name not in labels and node.name not in names:
                names.append(node.name)
            if node.label is None:
                continue
            label = tuple(node.label.alphas)
            if len(label) != k:
                raise _fail(rule, node.span, f"rule {rule.name}: the label of {node.name} has "
                                             f"{len(label)} positions, the hook orbit has {k}")
            if any(a is not None and not 0 <= a <= dim for a in label):
                raise _fail(rule, node.span, f"rule {rule.name}: label of {node.name} names an "
                                             f"alpha outside a0..a{dim}")
            if node.name in labels and labels[node.name] != label:
                raise _fail(rule, node.span, f"rule {rule.name}: {node.name} has two labels "
                                             f"on the {what}")
            labels[node.name] = label
        for a, b, arc in zip(chain.nodes, chain.nodes[1:], chain.arcs, strict=False):
            if not 0 <= arc.alpha <= dim:
                raise _fail(rule, arc.span, f"rule {rule.name}: a{arc.alpha} does not exist "
                                            f"in a {dim}-G-map")
            x, y = sorted((a.name, b.name))
            if (x, arc.alpha, y) not in arcs:
                arcs.append((x, arc.alpha, y))
    return names, labels, arcs


def _spanning_tree(rule: ast.Rule, hooks: tuple[str, ...], names: list[str], arcs: list[Arc]
                   ) -> tuple[list[str], dict[str, int], list[tuple[str, str, int]], list[Arc]]:
    """BFS from every hook over the left arcs: (order, part, tree, non-tree arcs)."""
    adj: dict[str, list[tuple[int, str, int]]] = {n: [] for n in names}
    for idx, (x, i, y) in enumerate(arcs):
        adj[x].append((i, y, idx))
        if x != y:
            adj[y].append((i, x, idx))
    part: dict[str, int] = {}
    order: list[str] = []
    tree: list[tuple[str, str, int]] = []
    used: set[int] = set()
    for h, hook in enumerate(hooks):
        part[hook] = h
        order.append(hook)
        queue = deque([hook])
        while queue:
            x = queue.popleft()
            for i, y, idx in adj[x]:
                if y in part:
                    if part[y] != h:
                        raise _fail(rule, rule.left.span,
                                    f"rule {rule.name}: a left arc joins the parts of hooks "
                                    f"{hooks[part[y]]} and {hook}; arcs between parts may "
                                    "only appear on the right")
                    continue
                part[y] = h
                order.append(y)
                tree.append((y, x, i))
                used.add(idx)
                queue.append(y)
    lost = [n for n in names if n not in part]
    if lost:
        raise _fail(rule, rule.left.span, f"rule {rule.name}: left node {lost[0]} is not "
                                          "connected to a hook by explicit arcs")
    checks = [a for idx, a in enumerate(arcs) if idx not in used]
    return order, part, tree, checks


def plan_rule(rule: ast.Rule, dim: int) -> RulePlan:
    """Resolve a rule for a G-map dimension.

    Raises:
        CheckError: for a shape the engine cannot execute (see the module docstring).
    """
    if not rule.hooks:
        raise _fail(rule, rule.span, f"rule {rule.name} has no hook")
    hooks = tuple(h.name for h in rule.hooks)
    types = tuple(_hook_type(rule, h, dim) for h in rule.hooks)
    k = len(types[0])
    if any(len(t) != k for t in types):
        raise _fail(rule, rule.span, f"rule {rule.name}: all hooks need orbits of one length")
    lnames, llabels, larcs = _side(rule, rule.left, dim, k, "left")
    for h in hooks:
        if h not in lnames:
            lnames.insert(0, h)
    order, part, tree, checks = _spanning_tree(rule, hooks, lnames, larcs)
    left_labels: dict[str, Label] = {}
    for n in order:
        if n in hooks:
            left_labels[n] = types[hooks.index(n)]
        elif n in llabels:
            left_labels[n] = llabels[n]
        else:
            raise _fail(rule, rule.left.span, f"rule {rule.name}: left node {n} has no label")
    rnames, rlabels, rarcs = _side(rule, rule.right, dim, k, "right")
    right_labels: dict[str, Label] = {}
    for n in rnames:
        if n in rlabels:
            right_labels[n] = rlabels[n]
        elif n in left_labels:
            right_labels[n] = left_labels[n]
        else:
            raise _fail(rule, rule.right.span, f"rule {rule.name}: new node {n} has no label")
    kept = tuple(n for n in order if n in right_labels)
    deleted = tuple(n for n in order if n not in right_labels)
    new = tuple(n for n in rnames if n not in left_labels)
    assigns = []
    for a in rule.assigns:
        if a.node not in right_labels:
            raise _fail(rule, a.span, f"rule {rule.name}: {a.node}.{a.embedding} names no "
                                      "right-hand node")
        assigns.append((a.node, a.embedding, a.value))
    places = []
    for pl in rule.places:
        if pl.node not in new:
            raise _fail(rule, pl.span, f"rule {rule.name}: {pl.node} is not a new node: only "
                                       "new nodes are placed", "E-placement")
        places.append((pl.node, pl.value))
    return RulePlan(rule.name, dim, hooks, types, k, tuple(order), part, left_labels,
                    tuple(tree), tuple(checks), tuple(rnames), right_labels, tuple(rarcs),
                    kept, deleted, new, tuple(assigns), rule.guard, rule, tuple(places))


_CACHE: dict[tuple[int, int], tuple[ast.Rule, RulePlan]] = {}


def cached_plan(rule: ast.Rule, dim: int) -> RulePlan:
    """:func:`plan_rule`, memoised per rule object and dimension."""
    key = (id(rule), dim)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is rule:
        return hit[1]
    plan = plan_rule(rule, dim)
    if len(_CACHE) > 512:
        _CACHE.clear()
    _CACHE[key] = (rule, plan)
    return plan
