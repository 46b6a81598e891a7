"""Random vertex rules mixing own-cell writes, later reads of them, navigation reads, orbit
reductions and reductions into shared cells, and a row-by-row reference interpreter of their
semantics (DESIGN.md §3.2), written from the definition and sharing no code with the
compiler (imported by test_own_cells).

The semantics the interpreter implements, row by row: a read of the row's own vertex cell
(``v.a``, ``v.a1.a``, ``v.a2.a1.b``: paths whose alphas all stay inside the vertex) after an
``=`` into it reads the new value; every other read (``v.a0.a``, ``v.a0.a1.a``, orbit
reductions) reads the state before the rule; ``+=`` and ``min=`` land after every row.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gmrules.engine.gmap import GMap
from hypothesis import strategies as st

PRELUDE = """gmap 2
embedding pos : vec3  on vertex
embedding a   : float on vertex
embedding b   : float on vertex
embedding p   : vec3  on vertex
embedding acc : float on vertex
embedding lo  : float on vertex
"""

VERTEX = (1, 2)
EMBEDDINGS = ("a", "b", "p", "acc", "lo")


@dataclass(frozen=True)
class Atom:
    """A read ``text`` of ``emb`` at the dart ``path`` from ``v`` (component ``comp`` of a
    vec3); ``own``: the path stays inside the row's vertex, so it reads the row's cell."""

    text: str
    emb: str
    path: tuple[int, ...]
    own: bool
    comp: int | None = None


ATOMS = (
    Atom("v.a", "a", (), True), Atom("v.a1.a", "a", (1,), True),
    Atom("v.a0.a", "a", (0,), False), Atom("v.a0.a1.a", "a", (0, 1), False),
    Atom("v.b", "b", (), True), Atom("v.a2.a1.b", "b", (2, 1), True),
    Atom("v.a1.a0.b", "b", (1, 0), False),
    Atom("v.p.x", "p", (), True, 0), Atom("v.a0.p.y", "p", (0,), False, 1),
    Atom("v.a2.p.z", "p", (2,), True, 2),
    Atom("v.acc", "acc", (), True), Atom("v.a0.lo", "lo", (0,), False),
)
REDUCTIONS = (("mean", (0, 1), "a"), ("sum", (1, 2), "b"), ("max", (0, 1), "acc"))
"""``kind(v.<orbit>.emb)``; ``sum(v.<a1,a2>.b)`` is the row's own cell, through a reduction."""

SET_TARGETS = {"a": ("v.a", "v.a2.a"), "b": ("v.b", "v.a1.b"), "p": ("v.p",)}
RED_TARGETS = (("v.acc", (), "acc", "+="), ("v.a0.acc", (0,), "acc", "+="),
               ("v.a1.a0.acc", (1, 0), "acc", "-="), ("v.a0.lo", (0,), "lo", "min="),
               ("v.lo", (), "lo", "min="))

Expr = tuple[Any, ...]


def text(e: Expr) -> str:
    """The `.rules` text of an expression."""
    tag = e[0]
    if tag == "const":
        return repr(e[1])
    if tag == "atom":
        return e[1].text
    if tag == "red":
        return f"{e[1]}(v.<{','.join(f'a{a}' for a in e[2])}>.{e[3]})"
    if tag == "let":
        return f"t{e[1]}"
    if tag == "bin":
        return f"({text(e[2])} {e[1]} {text(e[3])})"
    if tag == "min":
        return f"min({text(e[1])}, {text(e[2])})"
    return f"if({text(e[1])} > {text(e[2])}, {text(e[3])}, {text(e[4])})"


@st.composite
def expressions(draw: st.DrawFn, lets: int, depth: int = 3) -> Expr:
    """A float expression over the atoms, the reductions and lets ``t0..t{lets-1}``."""
    leaf = depth == 0 or draw(st.integers(0, 2)) == 0
    if leaf:
        kinds = ["const", "atom", "atom", "red"] + ["let"] * (lets > 0)
        kind = draw(st.sampled_from(kinds))
        if kind == "const":
            return ("const", draw(st.sampled_from((0.5, 2.0, -1.25, 3.0))))
        if kind == "atom":
            return ("atom", draw(st.sampled_from(ATOMS)))
        if kind == "red":
            return ("red", *draw(st.sampled_from(REDUCTIONS)))
        return ("let", draw(st.integers(0, lets - 1)))
    kind = draw(st.sampled_from(("+", "-", "*", "min", "if")))
    sub = [draw(expressions(lets, depth - 1)) for _ in range(4 if kind == "if" else 2)]
    if kind == "min":
        return ("min", *sub)
    if kind == "if":
        return ("if", *sub)
    return ("bin", kind, *sub)


@st.composite
def row_rules(draw: st.DrawFn) -> tuple[str, list[tuple[Any, ...]], Expr | None]:
    """(the rule's text, its statements, its guard) for a rule ``r(v: vertex)``."""
    stmts: list[tuple[Any, ...]] = []
    lets, assigned = 0, set()
    for _ in range(draw(st.integers(1, 7))):
        kind = draw(st.sampled_from(("let", "set", "set", "red")))
        free = [e for e in SET_TARGETS if e not in assigned]
        if kind == "set" and free:
            emb = draw(st.sampled_from(free))
            target = draw(st.sampled_from(SET_TARGETS[emb]))
            n = 3 if emb == "p" else 1
            stmts.append(("set", target, emb, [draw(expressions(lets)) for _ in range(n)]))
            assigned.add(emb)
        elif kind == "red":
            stmts.append(("red", *draw(st.sampled_from(RED_TARGETS)), draw(expressions(lets))))
        else:
            stmts.append(("let", lets, draw(expressions(lets))))
            lets += 1
    guard = draw(st.one_of(st.none(), expressions(0, 1)))
    body = "\n".join(f"    {_stmt_text(s)}" for s in stmts)
    when = "" if guard is None else f" when {text(guard)} > 0.5"
    return f"attribute r(v: vertex){when} {{\n{body}\n}}\n", stmts, guard


def _stmt_text(s: tuple[Any, ...]) -> str:
    if s[0] == "let":
        return f"let t{s[1]} = {text(s[2])}"
    if s[0] == "set":
        values = [text(e) for e in s[3]]
        value = f"vec3({', '.join(values)})" if s[2] == "p" else values[0]
        return f"{s[1]} = {value}"
    return f"{s[1]} {s[4]} {text(s[5])}"


# ------------------------------------------------------------------------ interpreter

class _Row:
    """One row's evaluation: the dart, its own new values and its lets."""

    def __init__(self, g: GMap, old: dict[str, np.ndarray], dart: int) -> None:
        self.g, self.old, self.dart = g, old, dart
        self.own: dict[str, Any] = {}
        self.lets: list[float] = []

    def cell(self, path: tuple[int, ...]) -> int:
        d = self.dart
        for a in path:
            d = int(self.g.alphas[a, d])
        return int(self.g.cell_index(VERTEX).labels[d])

    def value(self, e: Expr) -> float:
        tag = e[0]
        if tag == "const":
            return e[1]
        if tag == "atom":
            atom: Atom = e[1]
            if atom.own and atom.emb in self.own:
                v = self.own[atom.emb]
            else:
                v = self.old[atom.emb][self.cell(atom.path)]
            return float(v if atom.comp is None else v[atom.comp])
        if tag == "red":
            darts = self.g.darts_of_orbit(self.dart, e[2])
            cells = np.unique(self.g.cell_index(VERTEX).labels[darts])
            vals = self.old[e[3]][cells]
            return float({"mean": np.mean, "sum": np.sum, "max": np.max}[e[1]](vals))
        if tag == "let":
            return self.lets[e[1]]
        if tag == "bin":
            x, y = self.value(e[2]), self.value(e[3])
            return x + y if e[1] == "+" else x - y if e[1] == "-" else x * y
        if tag == "min":
            return min(self.value(e[1]), self.value(e[2]))
        return self.value(e[3]) if self.value(e[1]) > self.value(e[2]) else self.value(e[4])


def reference(g: GMap, stmts: list[tuple[Any, ...]], guard: Expr | None
              ) -> dict[str, np.ndarray]:
    """The embeddings after the rule, computed one row at a time from the definition."""
    old = {n: g.values(n).copy() for n in EMBEDDINGS}
    new = {n: v.copy() for n, v in old.items()}
    pending: list[tuple[str, str, int, float]] = []
    for dart in g.cell_index(VERTEX).reps:
        row = _Row(g, old, int(dart))
        if guard is not None and not row.value(guard) > 0.5:
            continue
        for s in stmts:
            if s[0] == "let":
                row.lets.append(row.value(s[2]))
            elif s[0] == "set":
                vals = [row.value(e) for e in s[3]]
                row.own[s[2]] = np.array(vals) if s[2] == "p" else vals[0]
                new[s[2]][row.cell(())] = row.own[s[2]]
            else:
                pending.append((s[3], s[4], row.cell(s[2]), row.value(s[5])))
    for emb, op, cell, val in pending:
        if op == "min=":
            new[emb][cell] = min(new[emb][cell], val)
        else:
            new[emb][cell] += val if op == "+=" else -val
    return new
