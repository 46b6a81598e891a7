"""The static conditions of topological rules (DESIGN.md §3.1).

These are the conditions of the Jerboa editor (Poudret et al., ICGT 2008; Bellet et al.,
2017): a rule that passes them turns any valid G-map into a valid G-map.  They are checked in
stages, and a stage that fails stops the later ones for that rule, so that one mistake gets
one message:

1. well-formedness — hooks (``E-unknown-cell``, ``E-hook-underscore``, ``E-hook-length``,
   ``E-duplicate-hook``, ``E-hook-not-left``), labels and arcs in range (``E-alpha-range``),
   label lengths (``E-label-length``), one label per node (``E-node-relabel``,
   ``E-missing-label``), one hook per connected part of the left graph (``E-no-hook``,
   ``E-hooks-connected``);
2. no alpha twice on one node, per side (``E-alpha-twice``);
3. arc incidence (``E-incidence-created``, ``E-incidence-deleted``,
   ``E-incidence-preserved``);
4. the ijij cycle condition for |i−j| ≥ 2 (``E-ijij-cycle``).

Independently of these stages: the embedding conditions (``W-default-embedding``,
``E-merge-needs-expression``, or ``W-merge-default`` for an embedding the rule's file
cannot see, ``E-duplicate-expression``), run once stage 1 passes, and the
expressions (guard: ``E-type``; node expressions: ``E-unknown-node``,
``E-assign-deleted``, ``E-unknown-embedding``, ``E-created-node-read``,
``E-type``; placements: ``E-placement``, ``E-created-node-read``, ``E-type``), always.
A new orbit that a placement covers (a placed node in it) gets, for an embedding declared
``new interpolate`` or ``new copy``, the placement's value; one declared ``new default``
gets its default without a warning; any other gets ``W-default-embedding``.

Rows.  The hook orbit is matched dart by dart; label position p links a node's dart in row e
to its dart in row α_{t_p}(e).  A walk along arcs is therefore a node plus a word over the
positions; two positions commute when their hook alphas differ by 2 or more (α_iα_j is an
involution in a valid G-map), every position is an involution, and nothing else is known
statically.  The word is the identity exactly when it reduces to nothing in that
right-angled Coxeter group (:func:`is_identity`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from gmrules.rules import ast
from gmrules.rules.check_common import (
    did_you_mean,
    expression_type,
    label_text,
    names_in,
    orbit_text,
    type_accepts,
)
from gmrules.rules.placement import placement_problem
from gmrules.rules.symbols import Symbols

__all__ = ["Link", "NodeInfo", "RuleGraphs", "check_rule", "is_identity", "new_orbit_defaults"]


# ------------------------------------------------------------------------------- model


@dataclass
class NodeInfo:
    """A node of one side of a rule.

    Attributes:
        name: the node variable.
        span: where it is first mentioned on this side (the hook, in the header, on the left
            until the left graph mentions it).
        label: its label (None until one is written).
        label_span: where the label is written.
        hook: whether it is a hook.
        mentioned: whether the graph of this side mentions it.
    """

    name: str
    span: ast.Span
    label: tuple[int | None, ...] | None = None
    label_span: ast.Span | None = None
    hook: bool = False
    mentioned: bool = False


@dataclass(frozen=True)
class Link:
    """How a node is linked by one alpha on one side.

    ``kind`` is ``"arc"`` (to ``target``), ``"loop"`` (the alpha is free) or ``"implicit"``
    (through label position ``position``).
    """

    kind: str
    target: str | None = None
    position: int | None = None
    span: ast.Span = field(default=ast.NOSPAN, compare=False)


@dataclass
class Side:
    """One graph of a rule: its nodes, in order of mention, and its explicit arcs."""

    which: str
    nodes: dict[str, NodeInfo] = field(default_factory=dict)
    arcs: list[tuple[str, str, int, ast.Span]] = field(default_factory=list)

    def graph(self, alphas: Iterable[int] | None = None) -> dict[str, set[str]]:
        """The nodes and the explicit arcs between distinct nodes (all alphas, or those
        given), as node -> neighbours, nodes in source order."""
        keep = None if alphas is None else set(alphas)
        g: dict[str, set[str]] = {n: set() for n in self.nodes}
        for a, b, alpha, _ in self.arcs:
            if a != b and (keep is None or alpha in keep):
                g[a].add(b)
                g[b].add(a)
        return g

    def uses(self, name: str) -> list[tuple[int, Link]]:
        """Every alpha a node uses on this side: its label positions, then its arcs."""
        node = self.nodes[name]
        out = [(a, Link("implicit", position=p, span=node.label_span or node.span))
               for p, a in enumerate(node.label or ()) if a is not None]
        for a, b, alpha, span in self.arcs:
            if a == b == name:
                out.append((alpha, Link("loop", span=span)))
            elif name in (a, b):
                out.append((alpha, Link("arc", target=b if a == name else a, span=span)))
        return out

    def alphas(self, name: str) -> set[int]:
        """The set of alphas a node uses on this side."""
        return {a for a, _ in self.uses(name)}

    def link(self, name: str, alpha: int) -> Link | None:
        """How ``alpha`` links the node on this side (after the alpha-twice check)."""
        for a, link in self.uses(name):
            if a == alpha:
                return link
        return None


@dataclass
class RuleGraphs:
    """The analysed form of a rule: hooks and both sides."""

    rule: ast.Rule
    dim: int
    hooks: list[tuple[str, tuple[int, ...], ast.Span]] = field(default_factory=list)
    left: Side = field(default_factory=lambda: Side("left"))
    right: Side = field(default_factory=lambda: Side("right"))

    @property
    def length(self) -> int | None:
        """The length of the hook labels (that of the first hook)."""
        return len(self.hooks[0][1]) if self.hooks else None

    def kind(self, name: str) -> str:
        """``preserved``, ``created`` or ``deleted``."""
        if name in self.left.nodes and name in self.right.nodes:
            return "preserved"
        return "created" if name in self.right.nodes else "deleted"

    def commute(self, p: int, q: int) -> bool:
        """Whether label positions p and q commute as row moves (|t_p − t_q| ≥ 2 in a hook)."""
        return p != q and any(abs(t[p] - t[q]) >= 2 for _, t, _ in self.hooks)


def is_identity(word: Sequence[int], commute: object) -> bool:
    """Whether a word over involutions is the identity in a right-angled Coxeter group.

    Two equal letters cancel when every letter between them commutes with them (Tits' solution
    of the word problem); the word is the identity exactly when this empties it.

    Args:
        word: the letters.
        commute: ``commute(p, q) -> bool`` for distinct letters.

    >>> is_identity([0, 1, 0, 1], lambda p, q: True)
    True
    >>> is_identity([0, 1, 0, 1], lambda p, q: False)
    False
    """
    w = list(word)
    changed = True
    while changed:
        changed = False
        for i in range(len(w)):
            for j in range(i + 1, len(w)):
                if w[j] == w[i]:
                    if all(commute(w[i], w[m]) for m in range(i + 1, j)):  # type: ignore[operator]
                        del w[j], w[i]
                        changed = True
                    break
            if changed:
                break
    return not w


# ------------------------------------------------------------------------------ checker


class _Checker:
    """The checks of one rule; diagnostics go to ``symbols``."""

    def __init__(self, rule: ast.Rule, symbols: Symbols) -> None:
        self.rule = rule
        self.symbols = symbols
        self.dim = symbols.dim
        self.g = RuleGraphs(rule, symbols.dim)
        self.errors = 0
        self.bad_labels: set[tuple[str, str]] = set()  # reported already: no second message

    def error(self, span: ast.Span, code: str, message: str, hint: str | None = None) -> None:
        self.errors += 1
        self.symbols.error(span, code, message, hint=hint, rule=self.rule.name)

    def warning(self, span: ast.Span, code: str, message: str, hint: str | None = None) -> None:
        self.symbols.warning(span, code, message, hint=hint, rule=self.rule.name)

    def alphas_hint(self) -> str:
        return f"alphas are a0..a{self.dim}"

    # -- stage 1: hooks, labels, names

    def hooks(self) -> None:
        seen: set[str] = set()
        for hook in self.rule.hooks:
            if hook.name in seen:
                self.error(hook.span, "E-duplicate-hook", f"hook '{hook.name}' is declared twice")
                continue
            seen.add(hook.name)
            orbit = self.hook_orbit(hook)
            if orbit is not None:
                self.g.hooks.append((hook.name, orbit, hook.span))
            self.g.left.nodes[hook.name] = NodeInfo(hook.name, hook.span, orbit,
                                                     hook.orbit.span, hook=True)
        lengths = {len(t) for _, t, _ in self.g.hooks}
        if len(lengths) > 1:
            first_name, first, _ = self.g.hooks[0]
            for name, t, span in self.g.hooks[1:]:
                if len(t) != len(first):
                    self.error(span, "E-hook-length",
                               f"hook '{name}' has {len(t)} alphas but hook '{first_name}' "
                               f"has {len(first)}",
                               "all hooks of a rule have orbits of the same length: their rows "
                               "pair up one to one")
        if not self.rule.hooks:
            self.error(self.rule.span, "E-no-hook", f"rule '{self.rule.name}' has no hook",
                       "name the orbit the rule matches in its header, e.g. "
                       f"rule {self.rule.name}(n0: <a0>)")

    def hook_orbit(self, hook: ast.Hook) -> tuple[int, ...] | None:
        try:
            alphas = ast.resolve_orbit(hook.orbit, self.dim)
        except KeyError:
            self.error(hook.orbit.span, "E-unknown-cell",
                       f"there is no {getattr(hook.orbit, 'name', '?')} in a {self.dim}-G-map")
            return None
        if any(a is None for a in alphas):
            self.error(hook.orbit.span, "E-hook-underscore",
                       f"the label of hook '{hook.name}' contains '_'",
                       "a hook matches a whole orbit: write its alphas only, e.g. <a0,a1>")
            return None
        if not self.in_range(alphas, hook.orbit.span):
            return None
        if len(set(alphas)) != len(alphas):
            self.error(hook.orbit.span, "E-alpha-twice",
                       f"the orbit of hook '{hook.name}' names an alpha twice",
                       "write each alpha of the orbit once")
            return None
        return tuple(a for a in alphas if a is not None)

    def in_range(self, alphas: Iterable[int | None], span: ast.Span) -> bool:
        for a in alphas:
            if a is not None and not 0 <= a <= self.dim:
                self.error(span, "E-alpha-range",
                           f"a{a} does not exist in a {self.dim}-G-map", self.alphas_hint())
                return False
        return True

    def sides(self) -> None:
        self.side(self.rule.left, self.g.left)
        self.side(self.rule.right, self.g.right)
        for hook in self.g.left.nodes.values():
            if hook.hook and not hook.mentioned:
                self.error(hook.span, "E-hook-not-left",
                           f"hook '{hook.name}' does not appear in the left graph",
                           f"every hook is a node of the left graph: left {{ {hook.name} }}")
        self.labels()

    def side(self, graph: ast.Graph, side: Side) -> None:
        for chain in graph.chains:
            for node in chain.nodes:
                self.mention(node, side)
            for (a, b), arc in zip(zip(chain.nodes, chain.nodes[1:], strict=False), chain.arcs,
                                   strict=False):
                if self.in_range([arc.alpha], arc.span):
                    side.arcs.append((a.name, b.name, arc.alpha, arc.span))

    def mention(self, ref: ast.NodeRef, side: Side) -> None:
        label = None
        if ref.label is not None:
            if self.label_ok(ref.label, ref.name):
                label = ref.label.alphas
            else:
                self.bad_labels.add((side.which, ref.name))
        node = side.nodes.get(ref.name)
        if node is None:
            side.nodes[ref.name] = NodeInfo(ref.name, ref.span, label,
                                            ref.label.span if ref.label else None,
                                            mentioned=True)
            return
        if not node.mentioned:  # a hook, first mentioned in the left graph
            node.mentioned, node.span = True, ref.span
        if label is None:
            return
        if node.label is None:
            node.label, node.label_span = label, ref.label.span if ref.label else None
        elif node.label != label:
            where = "in the header" if node.hook else f"at line {node.span.line}"
            self.error(ref.label.span if ref.label else ref.span, "E-node-relabel",
                       f"node '{ref.name}' is labelled {label_text(label)} here but "
                       f"{label_text(node.label)} {where}",
                       "a node has one label per side: write it where the node is first "
                       "mentioned and leave it out after")

    def label_ok(self, label: ast.OrbitLit, name: str) -> bool:
        if not self.in_range(label.alphas, label.span):
            return False
        k = self.g.length
        if k is not None and len(label.alphas) != k:
            hook = self.g.hooks[0]
            self.error(label.span, "E-label-length",
                       f"label {label_text(label.alphas)} of '{name}' has {len(label.alphas)} "
                       f"positions but hook '{hook[0]}' {label_text(hook[1])} has {k}",
                       "a label has one position per alpha of the hook's orbit; write '_' "
                       "where a position has no implicit arc")
            return False
        return True

    def labels(self) -> None:
        for node in self.g.left.nodes.values():
            if node.label is None and not node.hook and ("left", node.name) not in self.bad_labels:
                self.error(node.span, "E-missing-label",
                           f"node '{node.name}' has no label on the left",
                           f"write it where the node is first mentioned, e.g. "
                           f"{node.name}:{self.example_label()}")
        for node in self.g.right.nodes.values():
            if node.label is not None or ("right", node.name) in self.bad_labels:
                continue
            old = self.g.left.nodes.get(node.name)
            if old is not None:
                node.label, node.label_span = old.label, node.span
            else:
                self.error(node.span, "E-missing-label",
                           f"new node '{node.name}' has no label",
                           f"write it where the node is first mentioned, e.g. "
                           f"{node.name}:{self.example_label()}")

    def example_label(self) -> str:
        return label_text(self.g.hooks[0][1]) if self.g.hooks else "<a0>"

    def components(self) -> None:
        g = self.g.left.graph()
        for comp in _components(g):
            nodes = [n for n in self.g.left.nodes if n in comp]  # source order
            hooks = [n for n in nodes if self.g.left.nodes[n].hook]
            if not hooks:
                self.error(self.g.left.nodes[nodes[0]].span, "E-no-hook",
                           f"this part of the left graph ({', '.join(nodes)}) has no hook",
                           "each connected part of the left graph has exactly one hook: link it "
                           "to a hook with an arc, or add a hook for it to the rule's header")
            for extra in hooks[1:]:
                self.error(self.g.left.nodes[extra].span, "E-hooks-connected",
                           f"hooks '{hooks[0]}' and '{extra}' are in the same connected part "
                           "of the left graph",
                           "each connected part of the left graph has exactly one hook; arcs "
                           "between the parts of several hooks go on the right only")

    # -- stage 2: no alpha twice

    def alpha_twice(self) -> None:
        for side in (self.g.left, self.g.right):
            for name in side.nodes:
                first: dict[int, Link] = {}
                for alpha, link in side.uses(name):
                    if alpha not in first:
                        first[alpha] = link
                        continue
                    self.error(link.span, "E-alpha-twice",
                               f"node '{name}' has a{alpha} twice on the {side.which}: "
                               f"{self.describe(first[alpha], alpha)} and "
                               f"{self.describe(link, alpha)}",
                               "each alpha links a node once per side")

    def describe(self, link: Link, alpha: int) -> str:
        if link.kind == "implicit":
            return "in its label"
        where = f"line {link.span.line}:{link.span.col}"
        if link.kind == "loop":
            return f"a loop -a{alpha}- at {where}"
        return f"an arc -a{alpha}- to '{link.target}' at {where}"

    # -- stage 3: arc incidence

    def incidence(self) -> None:
        every = set(range(self.dim + 1))
        for name in {**self.g.left.nodes, **self.g.right.nodes}:
            kind = self.g.kind(name)
            if kind == "preserved":
                self.preserved_incidence(name)
                continue
            side = self.g.right if kind == "created" else self.g.left
            missing = sorted(every - side.alphas(name))
            if missing:
                self.error(side.nodes[name].span, f"E-incidence-{kind}",
                           f"{kind} node '{name}' must carry every alpha a0..a{self.dim}; "
                           f"{_alphas(missing)} {'is' if len(missing) == 1 else 'are'} missing",
                           self.incidence_hint(kind, name, missing))

    def incidence_hint(self, kind: str, name: str, missing: list[int]) -> str:
        a = missing[0]
        if kind == "created":
            return (f"a new dart needs all its links: add a{a} to its label, an arc -a{a}-, "
                    f"or a loop {name} -a{a}- {name} to leave it free")
        return (f"a deleted dart must be matched with all its links, so that no remaining dart "
                f"points to it: add a{a} to its label or an arc -a{a}-")

    def preserved_incidence(self, name: str) -> None:
        before, after = self.g.left.alphas(name), self.g.right.alphas(name)
        if before == after:
            return
        lost, gained = sorted(before - after), sorted(after - before)
        parts = []
        if lost:
            parts.append(f"loses {_alphas(lost)}")
        if gained:
            parts.append(f"gains {_alphas(gained)}")
        a = (lost or gained)[0]
        hint = (f"a preserved node keeps its set of alphas: give it a{a} on the right too "
                f"(in its label, an arc, or a loop {name} -a{a}- {name} to free it)" if lost else
                f"a preserved node keeps its set of alphas: an alpha that is not matched on the "
                f"left cannot be linked on the right; add a{a} to the left graph")
        self.error(self.g.right.nodes[name].span, "E-incidence-preserved",
                   f"preserved node '{name}' {' and '.join(parts)} "
                   f"({label_alphas(before)} on the left, {label_alphas(after)} on the right)",
                   hint)

    # -- stage 4: ijij cycles

    def cycles(self) -> None:
        pairs = [(i, j) for i in range(self.dim + 1) for j in range(i + 2, self.dim + 1)]
        reported: set[tuple[str, int, int]] = set()
        for name in self.g.right.nodes:
            for i, j in pairs:
                if (name, i, j) in reported:
                    continue
                problem = self.cycle_problem(name, i, j)
                if problem is not None:
                    reported.update((n, i, j) for n in self.walked(name, (i, j, i, j)))
                    self.error(self.g.right.nodes[name].span, "E-ijij-cycle",
                               f"a{i}a{j}a{i}a{j} is not a cycle at '{name}' on the right: "
                               f"{problem}",
                               f"for |i-j| >= 2, following a{i}, a{j}, a{i}, a{j} (arcs or "
                               f"labels) from a node must come back to it: link the a{j} "
                               f"neighbours of its a{i} neighbours to each other too")

    def cycle_problem(self, name: str, i: int, j: int) -> str | None:
        """Why the ij cycle at a right node is not guaranteed, or None."""
        right = self.g.right
        if self.g.kind(name) == "preserved":
            left = self.g.left
            li, lj = right.link(name, i), right.link(name, j)
            if li == left.link(name, i) and lj == left.link(name, j):
                return None  # untouched here: the input G-map had the cycle
            if li is None or lj is None:
                changed, other = (i, j) if lj is None else (j, i)
                return (f"its a{changed} link changes but a{other} is not in the rule, so where "
                        f"a{other} leads is unknown")
        return self.walk(name, (i, j, i, j))

    def walked(self, start: str, alphas: Sequence[int]) -> set[str]:
        """The nodes a walk on the right visits (one broken cycle gets one message)."""
        node, seen = start, {start}
        for alpha in alphas:
            link = self.g.right.link(node, alpha)
            if link is None:
                break
            if link.kind == "arc" and link.target is not None:
                node = link.target
                seen.add(node)
        return seen

    def walk(self, start: str, alphas: Sequence[int]) -> str | None:
        node, word = start, []
        for alpha in alphas:
            link = self.g.right.link(node, alpha)
            if link is None:
                return f"'{node}' has no a{alpha} in the rule"
            if link.kind == "arc":
                node = link.target or node
            elif link.kind == "implicit" and link.position is not None:
                word.append(link.position)
        if node != start:
            return f"it ends at '{node}'"
        if not is_identity(word, self.g.commute):
            return "it ends at another dart of the same node (through its label)"
        return None

    # -- embeddings

    def embeddings(self) -> None:
        """Each orbit type of an embedding once (not each embedding: a program may declare
        thousands): expressions, new orbits and merges of its embeddings."""
        assigned: dict[str, list[ast.NodeAssign]] = {}
        for a in self.rule.assigns:
            assigned.setdefault(a.embedding, []).append(a)
        for orbit, names in self.symbols.embeddings_by_orbit().items():
            self.orbit_embeddings(orbit, names, assigned)

    def orbit_embeddings(self, orbit: tuple[int, ...], names: list[str],
                         assigned: dict[str, list[ast.NodeAssign]]) -> None:
        """The embeddings ``names`` of one orbit type, ``assigned`` the rule's node
        assignments by embedding."""
        left_of = _component_ids(self.g.left.graph(orbit))
        with_exprs = [n for n in names if n in assigned] if assigned else []
        for comp in _components(self.g.right.graph(orbit)):
            nodes = [n for n in self.g.right.nodes if n in comp]
            set_here = set()
            for emb in with_exprs:
                exprs = [a for a in assigned[emb] if a.node in comp]
                if exprs:
                    set_here.add(emb)
                    self.duplicate_expressions(emb, orbit, exprs)
            kept = [n for n in nodes if self.g.kind(n) == "preserved"]
            if kept and len({left_of[n] for n in kept}) <= 1:
                continue
            placed = any(n in self._placed for n in nodes)
            for emb in names:
                if emb in set_here:
                    continue
                if not kept:
                    if not self.policy_covers(emb, placed):
                        self.new_orbit(emb, orbit, nodes)
                else:
                    first = kept[0]
                    other = next(n for n in kept if left_of[n] != left_of[first])
                    self._merges.setdefault((orbit, first, other), []).append(emb)

    def duplicate_expressions(self, emb: str, orbit: tuple[int, ...],
                              exprs: list[ast.NodeAssign]) -> None:
        for extra in exprs[1:]:
            self.error(extra.span, "E-duplicate-expression",
                       f"'{emb}' of the {orbit_text(orbit, self.dim)} orbit of "
                       f"'{extra.node}' is already set by {exprs[0].node}.{emb} at line "
                       f"{exprs[0].span.line}",
                       "nodes linked by the alphas of an embedding's orbit share one value: "
                       "set it once")

    def policy_covers(self, emb: str, placed: bool) -> bool:
        """Whether a new orbit gets ``emb`` from its declared policy: ``new default`` said
        explicitly, or ``new interpolate``/``new copy`` with a placed node in the orbit."""
        policy = self.symbols.embeddings[emb].decl.policy
        return policy == "default" or (placed and policy in ("interpolate", "copy"))

    def new_orbit(self, emb: str, orbit: tuple[int, ...], nodes: list[str]) -> None:
        info = self.symbols.embeddings[emb]
        default = "declared" if info.default is not None else "zero"
        self._new_orbits.setdefault((orbit, tuple(nodes)), []).append((emb, default))

    def report_new_orbits(self) -> None:
        for (orbit, nodes), embs in self._new_orbits.items():
            names = ", ".join(e for e, _ in embs)
            node = self.g.right.nodes[nodes[0]]
            with_ = f" (with {', '.join(nodes[1:])})" if nodes[1:] else ""
            self.warning(node.span, "W-default-embedding",
                         f"the new {orbit_text(orbit, self.dim)} orbit of '{nodes[0]}'{with_} "
                         f"has no expression for {names}: "
                         + ("it gets its" if len(embs) == 1 else "they get their")
                         + " default value",
                         f"set it in the rule, e.g. {nodes[0]}.{embs[0][0]} = ..., or place the "
                         f"node (e.g. {nodes[0]} = mix(n0, n1, 0.5)) and declare the embedding "
                         "'new interpolate', or 'new default' if the default is what you want")

    def visible(self, emb: str) -> bool:
        """Whether the rule's file can see an embedding: declared in that file or in one
        loaded before it (files come in dependency order).  A library rule cannot name the
        embeddings of the files that use it."""
        order = list(self.symbols.sources)
        here, there = self.rule.span.file, self.symbols.embeddings[emb].decl.span.file
        if here not in order or there not in order:
            return True
        return order.index(there) <= order.index(here)

    def report_merges(self) -> None:
        for (orbit, first, other), embs in self._merges.items():
            seen = [e for e in embs if self.visible(e)]
            unseen = [e for e in embs if not self.visible(e)]
            span = self.g.right.nodes[other].span
            what = f"the {orbit_text(orbit, self.dim)} orbits of '{first}' and '{other}' merge"
            if seen:
                names = ", ".join(f"'{e}'" for e in seen)
                self.error(span, "E-merge-needs-expression",
                           f"{what} into one, and {names} "
                           f"{'has' if len(seen) == 1 else 'have'} no expression for it",
                           "two old orbits may hold different values: say which the merged "
                           f"one gets, e.g. {first}.{seen[0]} = ({first}.{seen[0]} + "
                           f"{other}.{seen[0]}) / 2")
            if unseen:
                self.warning(span, "W-merge-default",
                             f"{what} into one: {', '.join(unseen)} (declared after this "
                             "rule's file) get their default value there",
                             "the rule cannot name embeddings its file does not see; recompute "
                             "them in the scene's init rules if the default is wrong")

    # -- expressions

    def scope(self) -> dict[str, tuple[int, ...]]:
        orbit = self.g.hooks[0][1] if self.g.hooks else ()
        return dict.fromkeys(sorted(self.rule_left_names()), orbit)

    def guard(self) -> None:
        if self.rule.guard is None:
            return
        t = expression_type(self.rule.guard, self.scope(), self.symbols,
                            self.rule.name)
        if t is not None and t != "bool":
            self.error(self.rule.guard.span, "E-type",
                       f"the guard of rule '{self.rule.name}' is a {t}, not a bool",
                       "a guard is a condition such as n0.strain > 0.3")

    def assigns(self) -> None:
        right, left = self.rule_right_names(), self.rule_left_names()
        for a in self.rule.assigns:
            if a.node not in right:
                if a.node in left:
                    self.error(a.span, "E-assign-deleted",
                               f"node '{a.node}' is deleted by the rule: it has no "
                               f"'{a.embedding}' to set",
                               "node expressions set embeddings of right-hand nodes")
                else:
                    self.error(a.span, "E-unknown-node",
                               f"'{a.node}' is not a node of the right graph",
                               did_you_mean(a.node, right, what="right-hand nodes"))
                continue
            emb = self.symbols.embeddings.get(a.embedding)
            if emb is None:
                self.error(a.span, "E-unknown-embedding", f"unknown embedding '{a.embedding}'",
                           did_you_mean(a.embedding, self.symbols.embeddings,
                                        what="embeddings"))
                continue
            if self.reads_created(a.value, right - left):
                continue
            t = expression_type(a.value, self.scope(), self.symbols, self.rule.name)
            if t is not None and not type_accepts(emb.type, t):
                self.error(a.value.span, "E-type",
                           f"'{a.embedding}' is a {emb.type} but this expression is a {t}",
                           f"give {a.node}.{a.embedding} a {emb.type} value")

    def places(self) -> None:
        """Each placement: a new node, placed once, in a valid form, reading left nodes,
        with a float weight."""
        right, left = self.rule_right_names(), self.rule_left_names()
        seen: dict[str, ast.NodePlace] = {}
        for p in self.rule.places:
            problem = self.place_problem(p, right, left, seen)
            if problem is not None:
                self.error(p.span, "E-placement", problem[0], problem[1])
                continue
            seen[p.node] = p
            if self.reads_created(p.value, right - left):
                continue
            if isinstance(p.value, ast.Call) and p.value.func == "mix":
                t = expression_type(p.value.args[2], self.scope(), self.symbols, self.rule.name)
                if t is not None and not type_accepts("float", t):
                    self.error(p.value.args[2].span, "E-type",
                               f"the weight of {p.node}'s placement is a {t}, not a float",
                               "mix(n0, n1, t) takes (1 - t) of n0 and t of n1")
        self._placed = set(seen)

    def place_problem(self, p: ast.NodePlace, right: set[str], left: set[str],
                      seen: dict[str, ast.NodePlace]) -> tuple[str, str] | None:
        """(message, hint) of what is wrong with a placement's node or form, or None."""
        if p.node not in right or p.node in left:
            what = "a preserved node" if p.node in right else (
                "deleted by the rule" if p.node in left else "not a node of the right graph")
            return (f"'{p.node}' is {what}: only a new node is placed",
                    "a placement gives the cells of a created node values, e.g. "
                    "m0 = mix(n0, n1, 0.5); set an old node's embedding with n0.name = ...")
        if p.node in seen:
            return (f"'{p.node}' is already placed at line {seen[p.node].span.line}",
                    "place each new node once")
        problem = placement_problem(p.value)
        if problem is not None:
            return (f"'{p.node}' cannot be placed so: {problem}",
                    "the weights combine matched nodes, e.g. m0 = mix(n0, n1, 0.5) or "
                    "m1 = mean(n0.<a0,a1>)")
        return None

    def reads_created(self, expr: ast.Expr, created: set[str]) -> bool:
        for name in names_in(expr):
            if name.id in created:
                self.error(name.span, "E-created-node-read",
                           f"'{name.id}' is a new node: it has no values before the rewrite",
                           "node expressions read the left-hand nodes (the state before the "
                           "rewrite)")
                return True
        return False

    def rule_right_names(self) -> set[str]:
        return {n.name for c in self.rule.right.chains for n in c.nodes}

    def rule_left_names(self) -> set[str]:
        return {n.name for c in self.rule.left.chains for n in c.nodes} | {
            h.name for h in self.rule.hooks}

    # -- driver

    def run(self) -> None:
        self._new_orbits: dict[tuple[tuple[int, ...], tuple[str, ...]], list[tuple[str, str]]]
        self._new_orbits = {}
        self._merges: dict[tuple[tuple[int, ...], str, str], list[str]] = {}
        self._placed: set[str] = set()
        self.hooks()
        self.sides()
        if self.errors == 0:
            self.components()
        well_formed = self.errors == 0
        self.guard()
        self.assigns()
        self.places()
        if not well_formed:
            return
        before = self.errors
        self.embeddings()
        self.report_new_orbits()
        self.report_merges()
        before = self.errors
        for stage in (self.alpha_twice, self.incidence, self.cycles):
            stage()
            if self.errors != before:
                return


def _components(g: dict[str, set[str]]) -> list[set[str]]:
    """The connected components of a graph (node -> neighbours), in the order of their
    first node."""
    seen: set[str] = set()
    out: list[set[str]] = []
    for start in g:
        if start in seen:
            continue
        comp, stack = {start}, [start]
        while stack:
            for y in g[stack.pop()] - comp:
                comp.add(y)
                stack.append(y)
        seen |= comp
        out.append(comp)
    return out


def _component_ids(g: dict[str, set[str]]) -> dict[str, int]:
    return {n: i for i, comp in enumerate(_components(g)) for n in comp}


def _alphas(alphas: Iterable[int]) -> str:
    return ", ".join(f"a{a}" for a in alphas)


def label_alphas(alphas: Iterable[int]) -> str:
    """``{a0,a2}``: a set of alphas as the messages show it."""
    return "{" + ",".join(f"a{a}" for a in sorted(alphas)) + "}"


def check_rule(rule: ast.Rule, symbols: Symbols) -> RuleGraphs:
    """Check one topological rule; diagnostics are appended to ``symbols.diagnostics``.

    Returns:
        The analysed graphs of the rule (for tools that want them, e.g. ``explain``).
    """
    checker = _Checker(rule, symbols)
    checker.run()
    return checker.g


class _Probe(_Checker):
    """A rule's analysis without its diagnostics (they are reported by its own check)."""

    def error(self, span: ast.Span, code: str, message: str, hint: str | None = None) -> None:
        self.errors += 1

    def warning(self, span: ast.Span, code: str, message: str, hint: str | None = None) -> None:
        pass


def _probe(rule: ast.Rule, symbols: Symbols) -> _Probe | None:
    """The embedding analysis of ``rule`` against every embedding of ``symbols``, or None
    for a rule that is not well formed (its own check reports why)."""
    probe = _Probe(rule, symbols)
    probe._new_orbits, probe._merges = {}, {}
    probe._placed = {p.node for p in rule.places}
    probe.hooks()
    probe.sides()
    if probe.errors == 0:
        probe.components()
    if probe.errors:
        return None
    probe.embeddings()
    return probe


def new_orbit_defaults(rule: ast.Rule, symbols: Symbols
                       ) -> list[tuple[str, tuple[int, ...], list[str]]]:
    """The new orbits of a rule that get embeddings' default values for want of an
    expression or a policy value (what ``W-default-embedding`` names), against every
    embedding of ``symbols`` (a scene's program, where a library rule's file sees fewer).

    Returns:
        ``(first node, orbit type, embedding names)`` per such orbit; ``[]`` for a rule
        that is not well formed (its own check reports why).
    """
    probe = _probe(rule, symbols)
    if probe is None:
        return []
    return [(nodes[0], orbit, [e for e, _ in embs])
            for (orbit, nodes), embs in probe._new_orbits.items()]


def merge_defaults(rule: ast.Rule, symbols: Symbols
                   ) -> list[tuple[str, str, tuple[int, ...], list[str]]]:
    """The orbits a rule merges whose embeddings get their default value for want of an
    expression (what ``W-merge-default`` names), against every embedding of ``symbols``.

    Returns:
        ``(first node, other node, orbit type, embedding names)`` per merge; ``[]`` for a
        rule that is not well formed.
    """
    probe = _probe(rule, symbols)
    if probe is None:
        return []
    return [(first, other, orbit, embs)
            for (orbit, first, other), embs in probe._merges.items()]
