"""A slow reference rewriter for topological rules, in plain Python: an oracle for the
vectorised one in ``engine/rewrite``.

It shares no code with the engine's matcher, plan or rewriter: it reads the rule's AST
(``gmrules.rules.ast``), works on plain lists and dicts, and applies one match at a time.
Its semantics are the text of DESIGN.md §3.1 and the rewriter's documented rules:

- **Matching** (row semantics).  The hook's orbit ⟨T⟩(d) is matched dart by dart, each dart
  e a row; a node reached from the hook by explicit arcs matches path(e) in row e.  A node
  label (l1..lk) requires α_lj(x_e) = x_{α_tj(e)}; an arc x -ai- y requires αi(x_e) = y_e, a
  loop that x_e is ai-free; the match is injective and on live darts.
- **Selection** (mode "all").  Candidates are the T-orbits in ascending order of their
  smallest dart; a candidate that matches, whose guard holds at its smallest hook dart and
  whose darts overlap no taken match is taken.
- **Rewriting**, one taken match after the other, the match found again on the current
  state: fresh darts for each new node (new nodes in order of first mention on the right,
  rows in ascending hook dart), deleted darts removed (their neighbours become free), the
  links of a label position that becomes ``_`` freed, then every right label and every
  right arc written.
- **Embeddings**, evaluated on the state before the batch: a cell of the result takes the
  rule's expression when a node assigned it has a dart in the cell (the first such row, in
  application order; a later assignment of the same embedding wins); else, when it has
  darts that existed and lived before, the value of the old cell that gave it most of
  them, ties going to the old cell with the smallest dart; else the embedding's default.
- **Placements** (``m0 = mix(n0, n1, t)``, ``m1 = mean(n0.<a0,a1>)``, ``m2 = n0``): a cell
  of the result made only of darts created by the batch, holding a dart of a placed node,
  takes, for an embedding whose policy is ``interpolate``, (1 − t)·n0 + t·n1, the mean over
  the distinct cells of that orbit, or n0's value; for ``copy`` the value of the first node
  the placement names; before the rule's own expressions, which win.

Expressions: numbers, booleans, node names, alpha steps (``n0.a0``), embedding reads,
``+ - * /``, ``and or not``, comparisons, and ``sum``/``mean``/``min``/``max``/``count`` over
the distinct cells of an orbit (``mean(n0.<a0,a1>.pos)``) — what the std rules use.
Anything else raises ``NotImplementedError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from gmrules.rules import ast

__all__ = ["Dicts", "Shape", "apply_reference", "dicts_of", "shape_of"]


@dataclass
class Dicts:
    """A G-map as plain Python data.

    Attributes:
        dim: the dimension.
        alpha: alpha[i][d], one list per alpha, over every dart slot below the high-water
            mark.
        alive: alive[d].
        orbits: embedding name -> its orbit type (alpha indices).
        defaults: embedding name -> its default value.
        values: embedding name -> {alive dart: value} (floats, ints, bools or tuples).
        cells: orbit type -> {dart: smallest dart of its orbit}, filled on demand by the
            expressions, which read only the state before a batch (it never changes).
    """

    dim: int
    alpha: list[list[int]]
    alive: list[bool]
    orbits: dict[str, tuple[int, ...]] = field(default_factory=dict)
    defaults: dict[str, object] = field(default_factory=dict)
    values: dict[str, dict[int, object]] = field(default_factory=dict)
    cells: dict[tuple[int, ...], dict[int, int]] = field(default_factory=dict)


def _plain(v: object) -> object:
    """Nested lists to nested tuples; numpy scalars were already made Python by tolist."""
    if isinstance(v, list):
        return tuple(_plain(x) for x in v)
    return v


def dicts_of(gmap) -> Dicts:
    """Plain data of a GMap (the only place the reference touches the engine's objects)."""
    out = Dicts(gmap.dim, [list(row) for row in gmap.alphas.tolist()], gmap.alive.tolist())
    live = [d for d, a in enumerate(out.alive) if a]
    for name in sorted(gmap.embeddings):
        emb = gmap.embedding(name)
        out.orbits[name] = tuple(emb.orbit)
        default = emb.default
        out.defaults[name] = _plain(default.tolist() if hasattr(default, "tolist") else default)
        vals = gmap.dart_values(name, live).tolist() if live else []
        out.values[name] = {d: _plain(v) for d, v in zip(live, vals, strict=True)}
    return out


# ------------------------------------------------------------------ orbits and cells


def orbit(g: Dicts, d: int, alphas: tuple[int, ...]) -> list[int]:
    """The darts of ⟨alphas⟩(d), ascending."""
    seen, todo = {d}, [d]
    while todo:
        x = todo.pop()
        for i in alphas:
            y = g.alpha[i][x]
            if y not in seen:
                seen.add(y)
                todo.append(y)
    return sorted(seen)


def cell_of(g: Dicts, alphas: tuple[int, ...]) -> dict[int, int]:
    """Every live dart -> the smallest dart of its ⟨alphas⟩ orbit."""
    out: dict[int, int] = {}
    for d, a in enumerate(g.alive):
        if a and d not in out:
            darts = orbit(g, d, alphas)
            for x in darts:
                out[x] = darts[0]
    return out


# ------------------------------------------------------------------ the rule's shape


@dataclass
class Shape:
    """What the reference needs of a rule, read from its AST."""

    name: str
    hook: str
    hook_type: tuple[int, ...]
    left: dict[str, tuple[int | None, ...]]  # node -> label, in order of first mention
    left_arcs: list[tuple[str, int, str]]
    right: dict[str, tuple[int | None, ...]]
    right_arcs: list[tuple[str, int, str]]
    guard: ast.Expr | None
    assigns: list[tuple[str, str, ast.Expr]]
    places: list[tuple[str, ast.Expr]] = field(default_factory=list)
    policies: dict[str, str] = field(default_factory=dict)  # embedding -> its policy

    @property
    def new(self) -> list[str]:
        return [n for n in self.right if n not in self.left]

    @property
    def deleted(self) -> list[str]:
        return [n for n in self.left if n not in self.right]


def _graph(graph: ast.Graph, labels: dict[str, tuple[int | None, ...]],
           ) -> tuple[dict[str, tuple[int | None, ...]], list[tuple[str, int, str]]]:
    nodes: dict[str, tuple[int | None, ...]] = {}
    arcs = []
    for chain in graph.chains:
        for ref in chain.nodes:
            if ref.name not in nodes:
                nodes[ref.name] = (tuple(ref.label.alphas) if ref.label is not None
                                   else labels.get(ref.name, ()))
            elif ref.label is not None:
                nodes[ref.name] = tuple(ref.label.alphas)
        for k, arc in enumerate(chain.arcs):
            arcs.append((chain.nodes[k].name, arc.alpha, chain.nodes[k + 1].name))
    return nodes, arcs


def shape_of(rule: ast.Rule, dim: int) -> Shape:
    """The rule's hook, graphs and assignments (one hook only)."""
    if len(rule.hooks) != 1:
        raise NotImplementedError("the reference rewriter takes rules with one hook")
    hook = rule.hooks[0]
    hook_type = tuple(ast.resolve_orbit(hook.orbit, dim))
    left, left_arcs = _graph(rule.left, {hook.name: hook_type})
    left.setdefault(hook.name, hook_type)
    if left[hook.name] == ():
        left[hook.name] = hook_type
    right, right_arcs = _graph(rule.right, left)
    assigns = [(a.node, a.embedding, a.value) for a in rule.assigns]
    places = [(p.node, p.value) for p in rule.places]
    return Shape(rule.name, hook.name, hook_type, left, left_arcs, right, right_arcs,
                 rule.guard, assigns, places)


# ------------------------------------------------------------------ matching


def match_at(g: Dicts, s: Shape, d: int) -> tuple[list[int], dict[str, dict[int, int]]] | None:
    """The rows (ascending hook darts) and node -> {row: dart} of the match at the hook
    orbit of ``d``, or None when it does not match."""
    rows = orbit(g, d, s.hook_type)
    darts: dict[str, dict[int, int]] = {s.hook: {e: e for e in rows}}
    pending = list(s.left_arcs)
    while pending:  # reach every node from the hook through explicit arcs
        progress = False
        for arc in list(pending):
            x, i, y = arc
            if x in darts and y not in darts:
                darts[y] = {e: g.alpha[i][darts[x][e]] for e in rows}
            elif y in darts and x not in darts:
                darts[x] = {e: g.alpha[i][darts[y][e]] for e in rows}
            elif x not in darts:
                continue
            pending.remove(arc)
            progress = True
        if not progress:
            raise NotImplementedError(f"rule {s.name}: a left node is not reached from the hook")
    for x, i, y in s.left_arcs:
        if any(g.alpha[i][darts[x][e]] != darts[y][e] for e in rows):
            return None
    for x, label in s.left.items():
        for j, a in enumerate(label):
            if a is None:
                continue
            t = s.hook_type[j]
            if any(g.alpha[a][darts[x][e]] != darts[x][g.alpha[t][e]] for e in rows):
                return None
    used = [darts[x][e] for x in s.left for e in rows]
    if len(set(used)) != len(used) or not all(g.alive[u] for u in used):
        return None
    return rows, darts


def _taken(g: Dicts, s: Shape, params: dict[str, object]
           ) -> list[tuple[list[int], dict[str, dict[int, int]]]]:
    """The matches taken in mode "all", in application order, found on the state before."""
    cells = cell_of(g, s.hook_type)
    owned: set[int] = set()
    out = []
    for rep in sorted(set(cells.values())):
        found = match_at(g, s, rep)
        if found is None:
            continue
        rows, darts = found
        if s.guard is not None:
            row = rows[0]
            if not _truth(evaluate(s.guard, g, {x: darts[x][row] for x in darts}, params)):
                continue
        mine = {darts[x][e] for x in s.left for e in rows}
        if mine & owned:
            continue
        owned |= mine
        out.append(found)
    return out


# ------------------------------------------------------------------ rewriting


def _rewrite_one(g: Dicts, s: Shape, d: int) -> dict[str, dict[int, int]]:
    """Rewrite the match at hook dart ``d`` on the current state (one match); returns node
    -> {row: dart} after it (new nodes with their fresh darts)."""
    found = match_at(g, s, d)
    if found is None:
        raise AssertionError(f"rule {s.name}: a taken match at dart {d} no longer matches "
                             "after the matches before it were applied")
    rows, darts = found
    nbr = [{e: g.alpha[t][e] for e in rows} for t in s.hook_type]  # before this rewrite
    for x in s.new:
        darts[x] = {}
        for e in rows:
            n = len(g.alive)
            for i in range(g.dim + 1):
                g.alpha[i].append(n)
            g.alive.append(True)
            darts[x][e] = n
    for x in s.deleted:
        for e in rows:
            dd = darts[x][e]
            for i in range(g.dim + 1):
                nb = g.alpha[i][dd]
                g.alpha[i][nb] = nb
                g.alpha[i][dd] = dd
            g.alive[dd] = False
    for x, label in s.right.items():
        if x not in s.left:
            continue
        for j, a in enumerate(s.left[x]):
            if a is not None and label[j] is None:
                for e in rows:
                    g.alpha[a][darts[x][e]] = darts[x][e]
    for x, label in s.right.items():
        for j, a in enumerate(label):
            if a is not None:
                for e in rows:
                    g.alpha[a][darts[x][e]] = darts[x][nbr[j][e]]
    for x, i, y in s.right_arcs:
        for e in rows:
            g.alpha[i][darts[x][e]] = darts[y][e]
            g.alpha[i][darts[y][e]] = darts[x][e]
    return darts


def apply_reference(before: Dicts, rule: ast.Rule, params: dict[str, object] | None = None,
                    policies: dict[str, str] | None = None) -> tuple[Dicts, int]:
    """Apply ``rule`` in mode "all" to a copy of ``before``; returns (result, applied).

    ``policies``: embedding name -> ``interpolate``, ``copy`` or ``default`` (unnamed ones:
    ``default``)."""
    params = params or {}
    s = shape_of(rule, before.dim)
    s.policies = dict(policies or {})
    taken = _taken(before, s, params)
    g = Dicts(before.dim, [list(r) for r in before.alpha], list(before.alive),
              dict(before.orbits), dict(before.defaults))
    after = [_rewrite_one(g, s, rows[0]) for rows, _ in taken]
    g.values = _embeddings(before, g, s, [(rows, darts, post) for (rows, darts), post
                                          in zip(taken, after, strict=True)], params)
    return g, len(taken)


# ------------------------------------------------------------------ embeddings


Rows = dict[str, dict[int, int]]


def _embeddings(before: Dicts, after: Dicts, s: Shape,
                taken: list[tuple[list[int], Rows, Rows]],
                params: dict[str, object]) -> dict[str, dict[int, object]]:
    """Per-dart values of every embedding on ``after`` (see the module docstring).

    ``taken``: per applied match, its rows, node -> {row: dart} before the batch (for the
    expressions) and node -> {row: dart} after its rewrite (for the cells they write)."""
    old_size = len(before.alive)
    out = {}
    for name, orb in before.orbits.items():
        old_cell = cell_of(before, orb)
        new_cell = cell_of(after, orb)
        members: dict[int, list[int]] = {}
        for dart, c in new_cell.items():
            members.setdefault(c, []).append(dart)
        value: dict[int, object] = {}
        for c, darts in members.items():
            votes: dict[int, int] = {}
            for dart in darts:
                if dart < old_size and before.alive[dart]:
                    votes[old_cell[dart]] = votes.get(old_cell[dart], 0) + 1
            if votes:
                best = min(votes, key=lambda o: (-votes[o], o))
                value[c] = before.values[name][best]
            else:
                value[c] = before.defaults[name]
        _place(before, s, taken, params, name, new_cell, members, value)
        for node, target, expr in s.assigns:
            if target != name:
                continue
            done: set[int] = set()
            for rows, darts, post in taken:
                for e in rows:
                    c = new_cell[post[node][e]]
                    if c in done:
                        continue
                    done.add(c)
                    value[c] = _coerce(evaluate(expr, before, {x: darts[x][e] for x in darts},
                                                params), before.defaults[name])
        out[name] = {dart: value[c] for dart, c in new_cell.items()}
    return out


def _place(before: Dicts, s: Shape, taken: list[tuple[list[int], Rows, Rows]],
           params: dict[str, object], name: str, new_cell: dict[int, int],
           members: dict[int, list[int]], value: dict[int, object]) -> None:
    """The values placements give the all-new cells of embedding ``name``, in ``value``."""
    policy = s.policies.get(name, "default")
    if policy == "default":
        return
    old_size = len(before.alive)
    for node, placement in s.places:
        done: set[int] = set()
        for rows, darts, post in taken:
            for e in rows:
                c = new_cell[post[node][e]]
                if c in done or min(members[c]) < old_size:
                    continue
                done.add(c)
                row = {x: darts[x][e] for x in darts}
                value[c] = _coerce(_placed(placement, name, policy, before, row, params),
                                   before.defaults[name])


def _placed(p: ast.Expr, name: str, policy: str, g: Dicts, row: dict[int, int],
            params: dict[str, object]) -> object:
    """One row's value of placement ``p`` for embedding ``name``."""
    def at(node: ast.Expr) -> object:
        return _cell_value(g, name, evaluate(node, g, row, params))  # type: ignore[arg-type]
    if isinstance(p, ast.Call) and p.func == "mix":
        if policy == "copy":
            return at(p.args[0])
        t = evaluate(p.args[2], g, row, params)
        return _arith("+", _arith("*", 1.0 - t, at(p.args[0])),  # type: ignore[operator]
                      _arith("*", t, at(p.args[1])))
    if isinstance(p, ast.Call) and p.func == "mean":
        sel = p.args[0]
        if policy == "copy":
            return at(sel.base)  # type: ignore[union-attr]
        mean = ast.Call("mean", (ast.Attr(sel, name),))
        return evaluate(mean, g, row, params)
    return at(p)


def _coerce(v: object, like: object) -> object:
    """An expression's value in the embedding's type (a number written for a float)."""
    if isinstance(like, bool) or isinstance(v, bool):
        return bool(v)
    if isinstance(like, float):
        return float(v)  # type: ignore[arg-type]
    if isinstance(like, int):
        return int(v)  # type: ignore[arg-type]
    return v


# ------------------------------------------------------------------ expressions


def _truth(v: object) -> bool:
    return bool(v)


def _cell_value(g: Dicts, name: str, dart: int) -> object:
    return g.values[name][dart]


def _reduce(func: str, values: list[object]) -> object:
    if func == "count":
        return float(len(values))
    if func in ("min", "max"):
        pick = min if func == "min" else max
        if values and isinstance(values[0], tuple):
            return tuple(pick(v[k] for v in values) for k in range(len(values[0])))
        return pick(values)
    total: object = values[0]
    for v in values[1:]:
        total = _arith("+", total, v)
    return _arith("/", total, float(len(values))) if func == "mean" else total


def _arith(op: str, a: object, b: object) -> object:
    if isinstance(a, tuple) or isinstance(b, tuple):
        n = len(a) if isinstance(a, tuple) else len(b)  # type: ignore[arg-type]
        aa = a if isinstance(a, tuple) else (a,) * n
        bb = b if isinstance(b, tuple) else (b,) * n
        return tuple(_arith(op, x, y) for x, y in zip(aa, bb, strict=True))
    if op == "+":
        return a + b  # type: ignore[operator]
    if op == "-":
        return a - b  # type: ignore[operator]
    if op == "*":
        return a * b  # type: ignore[operator]
    if op == "/":
        return a / b  # type: ignore[operator]
    raise NotImplementedError(op)


def _normalize(v: object) -> object:
    n = sum(c * c for c in v) ** 0.5  # type: ignore[attr-defined]
    return tuple(c / n for c in v)  # type: ignore[attr-defined]


def _flip_quality(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> float:
    """The new triangles acd, bcd of a flipped edge ab: the smaller signed area, in the
    plane of the quadrilateral's normal, over the quadrilateral's area (−1 when flat)."""
    n = np.cross(b - a, c - a) + np.cross(d - a, b - a)
    if not n @ n > 0:
        return -1.0
    unit = n / np.linalg.norm(n)
    new_acd = -(unit @ np.cross(d - c, a - c)) / 2
    new_bcd = (unit @ np.cross(d - c, b - c)) / 2
    return float(min(new_acd, new_bcd) / (np.linalg.norm(n) / 2))


def _cross(a: tuple, b: tuple) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: tuple, b: tuple) -> float:
    return sum(x * y for x, y in zip(a, b, strict=True))


#: the built-ins node expressions and guards of the standard library call, from their
#: formulas (two-argument min/max on numbers)
_CALLS = {"norm": lambda a: math.sqrt(_dot(a, a)), "dot": _dot, "cross": _cross,
          "max": max, "min": min, "abs": abs, "normalize": _normalize,
          "clamp": lambda x, lo, hi: min(max(x, lo), hi),
          "vec3": lambda x, y, z: (float(x), float(y), float(z)),
          "flip_quality": lambda *p: _flip_quality(*(np.asarray(x, dtype=float) for x in p))}

_COMPARE = {"==": lambda a, b: a == b, "!=": lambda a, b: a != b, "<": lambda a, b: a < b,
            "<=": lambda a, b: a <= b, ">": lambda a, b: a > b, ">=": lambda a, b: a >= b}


def evaluate(expr: ast.Expr, g: Dicts, nodes: dict[str, int], params: dict[str, object]
             ) -> object:
    """The value of an expression in one row: ``nodes`` binds node names to darts."""
    if isinstance(expr, ast.Num):
        return float(expr.value)
    if isinstance(expr, ast.Bool):
        return expr.value
    if isinstance(expr, ast.Name):
        if expr.id in nodes:
            return nodes[expr.id]
        if expr.id in params:
            return params[expr.id]
        raise NotImplementedError(f"name {expr.id}")
    if isinstance(expr, ast.Attr):
        base = evaluate(expr.base, g, nodes, params)
        if expr.name[0] == "a" and expr.name[1:].isdigit():
            return g.alpha[int(expr.name[1:])][base]  # type: ignore[index]
        if expr.name in g.values:
            return _cell_value(g, expr.name, base)  # type: ignore[arg-type]
        if expr.name in ("x", "y", "z") and isinstance(base, tuple):
            return base["xyz".index(expr.name)]
        raise NotImplementedError(f".{expr.name}")
    if isinstance(expr, ast.Call) and len(expr.args) == 1 and \
            isinstance(expr.args[0], ast.Attr) and isinstance(expr.args[0].base, ast.OrbitSel):
        sel = expr.args[0].base
        name = expr.args[0].name
        start = evaluate(sel.base, g, nodes, params)
        alphas = tuple(a for a in ast.resolve_orbit(sel.orbit, g.dim) if a is not None)
        if g.orbits[name] not in g.cells:
            g.cells[g.orbits[name]] = cell_of(g, g.orbits[name])
        cells = g.cells[g.orbits[name]]
        distinct = sorted({cells[d] for d in orbit(g, start, alphas)})  # type: ignore[arg-type]
        return _reduce(expr.func, [g.values[name][c] for c in distinct])
    if isinstance(expr, ast.Call) and expr.func in _CALLS:
        return _CALLS[expr.func](*(evaluate(a, g, nodes, params) for a in expr.args))
    if isinstance(expr, ast.BinOp):
        if expr.op in ("and", "or"):
            a = _truth(evaluate(expr.left, g, nodes, params))
            if (expr.op == "and") != a:
                return a
            return _truth(evaluate(expr.right, g, nodes, params))
        a = evaluate(expr.left, g, nodes, params)
        b = evaluate(expr.right, g, nodes, params)
        if expr.op in _COMPARE:
            return _COMPARE[expr.op](a, b)
        return _arith(expr.op, a, b)
    if isinstance(expr, ast.UnaryOp):
        v = evaluate(expr.operand, g, nodes, params)
        return (not _truth(v)) if expr.op == "not" else _arith("*", v, -1.0)
    raise NotImplementedError(type(expr).__name__)
