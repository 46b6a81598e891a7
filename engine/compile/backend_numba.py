"""The numba back end: a few parallel loops per rule, generated from the IR.

The generated function has a row loop and then one loop per write that needs it (each a
:class:`~gmrules.engine.compile.fusion.Phase`, so that a step can fuse them across rules, see
:mod:`gmrules.engine.compile.fused_step`):

1. over rows: the guard, the lets and the stored values, with vec3/mat3 arithmetic expanded
   into scalar locals (no small arrays inside the loop).  A write whose target cell the row
   owns, into an embedding the rule only reads inside the row's own orbit, lands directly;
   other ``=`` writes go to a per-row buffer, and ``+= -= min= max=`` into shared cells go to
   a per-row contribution buffer (slot ``k * n + row`` for the rule's k-th store into it);
2. over target cells: each cell combines its old value with its own contributions, in slot
   order, through a CSR (cell → slots) rebuilt only after a topological change;
3. over rows: the buffered ``=`` writes.

Every embedding read of the IR sees the state before the rule: the row loop computes all
stored values before its first direct write, and only the row itself reads a cell it writes
directly.  A read of the row's own cell after an ``=`` of the same rule is no embedding read
in the IR but a let holding the written value (:mod:`gmrules.rules.own_cells`), computed in
the row loop like any let.  So results are deterministic and independent of the row order
and the thread count.  Every float value written into an embedding is also counted when it is
NaN or ±Inf; the function returns that count, so the runner scans for the cells only when it
is not 0.

Safety: the source is built only from integers, floats and fixed templates.  User names never
appear in it (embeddings are ``v0, v1...``, paths' cells ``c0...``, parameters ``prm[k]``), and
:func:`validate_source` checks every identifier against a whitelist before anything is
imported.

The source is written to ``$GMRULES_CACHE`` (default ``~/.cache/gmrules/kernels``) under
its SHA-256 and executed from the validated text (never re-read from the file, see
:func:`load_source`), with numba's ``cache=True``: a second run, even in a new process,
loads the machine code instead of compiling.  What may be loaded from that folder is in
:mod:`gmrules.engine.compile.cache`.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from gmrules.engine.compile.cache import cache_folder, compile_cached, ensure_folder
from gmrules.engine.compile.fusion import Access, Phase, Resource, touch
from gmrules.engine.compile.generated import execute, validate_source
from gmrules.engine.compile.kernels import KernelError
from gmrules.engine.compile.threads import parallel_loops
from gmrules.engine.compile.trust import file_problem
from gmrules.rules import ir
from gmrules.rules.builtins import BUILTINS

if TYPE_CHECKING:
    from gmrules.engine.compile.kernels import Kernel, Topology

__all__ = ["HEADER", "Layout", "NumbaProgram", "UnsupportedError", "WritePlan", "arg_names",
           "cache_folder", "generate", "header", "kernel_phases", "load_source", "loop_lines",
           "plan_layout", "source_digest", "source_path", "validate_source"]

_SHAPES = {"bool": (), "int": (), "float": (), "vec3": (3,), "mat3": (3, 3)}
_DTYPES = {"bool": np.bool_, "int": np.int64, "float": np.float64, "vec3": np.float64,
           "mat3": np.float64}


class UnsupportedError(KernelError):
    """The numba back end does not support something the rule uses (use the numpy one).

    Attributes:
        rule: the rule's name.
        feature: what is unsupported (a built-in's name).
        reason: ``"unsupported"``.
    """

    def __init__(self, rule: str, feature: str) -> None:
        self.feature = feature
        super().__init__(f"{feature}() is not supported by the numba back end yet; run this "
                         "rule with the numpy back end", rule, "unsupported")


# ------------------------------------------------------------------------- layout

@dataclass(frozen=True)
class WritePlan:
    """How the writes into one embedding land.

    Attributes:
        emb: the embedding.
        type: its type.
        orbit: its orbit type.
        mode: ``direct`` (in the row loop), ``buffer`` (``=`` after the row loop) or ``csr``
            (contributions combined per cell).
        stores: indices of the kernel's stores into it, in statement order.
    """

    emb: str
    type: str
    orbit: tuple[int, ...]
    mode: str
    stores: tuple[int, ...]


@dataclass(frozen=True)
class Layout:
    """The arguments of a generated kernel, in order.

    ``(n, mask, c0.., ro0, ri0.., [o_w | k_w, kf_w, ks_w].., prm, v0.., h0..)``: cell ids of
    each (path, orbit) used, reduction CSRs of each (orbit, cells) pair, write buffers, the
    parameters, embedding values and hoisted values.
    """

    cids: tuple[tuple[int, tuple[int, ...]], ...]
    reds: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...]
    embs: tuple[str, ...]
    writes: tuple[WritePlan, ...]
    n_hoisted: int


def _inside(alphas: tuple[int, ...], orbit: tuple[int, ...]) -> bool:
    return set(alphas) <= set(orbit)


def is_row_cell(k: ir.KernelIR, path: int, orbit: tuple[int, ...]) -> bool:
    """Whether the cell of ``path`` in ``orbit`` is the row's own cell: rows are the cells of
    the rule's orbit in id order, so that cell id is the row index itself."""
    return not k.paths[path].alphas and tuple(orbit) == tuple(k.orbit)


def _lets_read(node: ir.Node) -> set[int]:
    """The lets an expression reads directly."""
    return {n.index for n in ir.walk(node) if isinstance(n, ir.LetRef)}


def uniform(node: ir.Node, lets: Sequence[ir.Node]) -> bool:
    """Whether an expression has the same value in every row: made of constants and
    parameters (the clock included), through lets of such values, never an embedding or a
    hoisted value."""
    todo, seen = [node], set()
    while todo:
        for n in ir.walk(todo.pop()):
            if isinstance(n, ir.Read | ir.Reduce | ir.HoistRef):
                return False
            if isinstance(n, ir.LetRef) and n.index not in seen:
                seen.add(n.index)
                todo.append(lets[n.index])
    return True


def plan_layout(k: ir.KernelIR) -> Layout:
    """The argument layout and write plans of a kernel."""
    orbit_of = {n: o for n, _, o in k.embeddings}
    type_of = {n: t for n, t, _ in k.embeddings}
    cids: list[tuple[int, tuple[int, ...]]] = []
    reds: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
    local_reads: dict[str, bool] = {}

    def add(lst: list, item: object) -> None:
        if lst is cids and is_row_cell(k, *item):  # type: ignore[misc]
            return
        if item not in lst:
            lst.append(item)

    for e in k.expressions():
        for n in ir.walk(e):
            if isinstance(n, ir.Read):
                add(cids, (n.path, orbit_of[n.emb]))
                ok = _inside(k.paths[n.path].alphas, k.orbit)
                local_reads[n.emb] = local_reads.get(n.emb, True) and ok
            elif isinstance(n, ir.Reduce):
                add(cids, (n.path, n.orbit))
                add(reds, (n.orbit, orbit_of[n.emb]))
                ok = _inside(k.paths[n.path].alphas, k.orbit) and _inside(n.orbit, k.orbit)
                local_reads[n.emb] = local_reads.get(n.emb, True) and ok
    writes: list[WritePlan] = []
    for name in dict.fromkeys(w.emb for w in k.stores):
        idx = tuple(i for i, w in enumerate(k.stores) if w.emb == name)
        for i in idx:
            add(cids, (k.stores[i].path, orbit_of[name]))
        owned = all(k.stores[i].owned for i in idx)
        if owned and local_reads.get(name, True):
            mode = "direct"
        elif k.stores[idx[0]].op == "=":
            mode = "buffer"
        else:
            mode = "csr"
        writes.append(WritePlan(name, type_of[name], orbit_of[name], mode, idx))
    embs = tuple(sorted(orbit_of))
    return Layout(tuple(cids), tuple(reds), embs, tuple(writes), len(k.hoisted))


# ------------------------------------------------------------------------ codegen

def _lit(v: float | int | bool) -> str:
    if isinstance(v, bool | np.bool_):
        return "True" if v else "False"
    if isinstance(v, int | np.integer):
        return f"({int(v)})"
    f = float(v)
    if math.isnan(f):
        return "math.nan"
    if math.isinf(f):
        return "math.inf" if f > 0 else "(-math.inf)"
    return f"({f!r})"


def _suffixes(type_: str) -> list[str]:
    if type_ == "vec3":
        return [", 0", ", 1", ", 2"]
    if type_ == "mat3":
        return [f", {i}, {j}" for i in range(3) for j in range(3)]
    return [""]


_COMBINE = {"=": "{x}", "+=": "{t} + {x}", "-=": "{t} + (-{x})",
            "min=": "{t} if {t} <= {x} else {x}", "max=": "{t} if {t} >= {x} else {x}"}


class _Codegen:
    """Generates the source of one kernel."""

    def __init__(self, k: ir.KernelIR, layout: Layout) -> None:
        self.k = k
        self.layout = layout
        self.lines: list[str] = []
        self.depth = 2
        self.memo: dict[ir.Node, list[str]] = {}
        self.loaded: dict[int, str] = {}
        self.count = 0
        self.count_phases = 0
        self.counter = "b0"
        self.checks: list[str] = []
        self.orbit_of = {n: o for n, _, o in k.embeddings}

    def line(self, s: str) -> None:
        self.lines.append("    " * self.depth + s)

    def fresh(self, prefix: str = "t") -> str:
        self.count += 1
        return f"{prefix}{self.count}"

    def emit(self, expr: str) -> str:
        name = self.fresh()
        self.line(f"{name} = {expr}")
        return name

    def cell(self, path: int, orbit: tuple[int, ...]) -> str:
        if is_row_cell(self.k, path, orbit):
            return "i"
        j = self.layout.cids.index((path, orbit))
        if j not in self.loaded:
            self.loaded[j] = self.emit(f"c{j}[i]")
        return self.loaded[j]

    def emb(self, name: str) -> str:
        return f"v{self.layout.embs.index(name)}"

    # ---------------------------------------------------------------- expressions

    def comps(self, node: ir.Node) -> list[str]:
        got = self.memo.get(node)
        if got is None:
            got = self._node(node)
            self.memo[node] = got
        return got

    def _node(self, node: ir.Node) -> list[str]:
        if isinstance(node, ir.Const):
            return [_lit(v) for v in node.value]
        if isinstance(node, ir.ParamRef):
            if node.type == "int":  # the clock's step, passed as an exact float
                return [self.emit(f"int(prm[{int(node.index)}])")]
            return [f"prm[{int(node.index)}]"]
        if isinstance(node, ir.Read):
            q = self.cell(node.path, self.orbit_of[node.emb])
            v = self.emb(node.emb)
            return [self.emit(f"{v}[{q}{s}]") for s in _suffixes(node.type)]
        if isinstance(node, ir.HoistRef):
            h = f"h{int(node.index)}"
            return [self.emit(f"{h}[i{s}]") for s in _suffixes(node.type)]
        if isinstance(node, ir.LetRef):  # the lets it needs first, in order: no deep recursion
            for j in ir.lets_needed(self.k.lets, node.index, lambda j: self.k.lets[j] in self.memo):
                self.comps(self.k.lets[j])
            return self.comps(self.k.lets[node.index])
        if isinstance(node, ir.Reduce):
            return self._reduce(node)
        if isinstance(node, ir.Component):
            return [self.comps(node.arg)[node.index]]
        if isinstance(node, ir.Unary):
            a = self.comps(node.arg)
            op = "not " if node.op == "not" else "-"
            return [self.emit(f"{op}{c}") for c in a]
        if isinstance(node, ir.Binary):
            return self._binary(node)
        if isinstance(node, ir.Cond):
            if uniform(node.cond, self.k.lets):
                return self._branch(node)
            c = self.comps(node.cond)[0]
            a, b = self.comps(node.a), self.comps(node.b)
            return [self.emit(f"{x} if {c} else {y}") for x, y in zip(a, b, strict=True)]
        assert isinstance(node, ir.Call)
        expand = BUILTINS[node.func].expand[node.sig]
        if expand is None:
            raise UnsupportedError(self.k.name, node.func)
        return list(expand([self.comps(a) for a in node.args], self.emit))

    def _branch(self, node: ir.Cond) -> list[str]:
        """``if(c, a, b)`` with a condition the same in every row (:func:`uniform`): an
        ``if``/``else`` statement that computes only the branch taken, each branch's values
        copied into names of the result.  What a branch computed is forgotten after it (its
        names are not defined on the other path); the lets both branches read are computed
        before the statement."""
        c = self.comps(node.cond)[0]
        a_lets, b_lets = _lets_read(node.a), _lets_read(node.b)
        for j in sorted(a_lets & b_lets):
            self.comps(ir.LetRef(self.k.lets[j].type, j))
        out = [self.fresh() for _ in range(ir.SIZES[node.type])]
        outer, sides = self.lines, []
        for side in (node.a, node.b):
            saved = self._save()
            self.lines = []
            self.depth += 1
            values = self.comps(side)
            self._join(out, values)
            sides.append(self.lines)
            self.depth -= 1
            self._restore(saved)
        self.lines = outer
        self._joined(out, sides)
        self.line(f"if {c}:")
        self.lines += sides[0] or ["    " * (self.depth + 1) + "pass"]
        self.line("else:")
        self.lines += sides[1] or ["    " * (self.depth + 1) + "pass"]
        return out

    def _save(self) -> tuple[Any, ...]:
        """What a branch of :meth:`_branch` may add and must forget."""
        return dict(self.memo), dict(self.loaded)

    def _restore(self, saved: tuple[Any, ...]) -> None:
        self.memo, self.loaded = saved[0], saved[1]

    def _join(self, out: list[str], values: list[str]) -> None:
        """The end of a branch of :meth:`_branch`: its values into the result's names."""
        for o, v in zip(out, values, strict=True):
            self.line(f"{o} = {v}")

    def _joined(self, out: list[str], sides: list[list[str]]) -> None:
        """After both branches of :meth:`_branch` are generated (a hook for subclasses)."""

    def _binary(self, node: ir.Binary) -> list[str]:
        a, b = self.comps(node.left), self.comps(node.right)
        if len(a) == 1 and len(b) > 1:
            a = a * len(b)
        elif len(b) == 1 and len(a) > 1:
            b = b * len(a)
        op = node.op
        if op == "^":
            return [self.emit(f"float({x}) ** float({y})") for x, y in zip(a, b, strict=True)]
        if op not in ("+", "-", "*", "/", "==", "!=", "<", "<=", ">", ">=", "and", "or"):
            raise AssertionError(op)
        return [self.emit(f"{x} {op} {y}") for x, y in zip(a, b, strict=True)]

    def _reduce(self, node: ir.Reduce) -> list[str]:
        q = self.cell(node.path, node.orbit)
        m = self.layout.reds.index((node.orbit, self.orbit_of[node.emb]))
        s0 = self.emit(f"ro{m}[{q}]")
        s1 = self.emit(f"ro{m}[{q} + 1]")
        if node.kind == "count":
            return [self.emit(f"{s1} - {s0}")]
        v = self.emb(node.emb)
        emb_type = next(t for n, t, _ in self.k.embeddings if n == node.emb)
        first = self.emit(f"ri{m}[{s0}]")
        acc = [self.emit(f"{v}[{first}{s}]") for s in _suffixes(emb_type)]
        u, w = self.fresh("u"), self.fresh("w")
        self.line(f"for {u} in range({s0} + 1, {s1}):")
        self.depth += 1
        self.line(f"{w} = ri{m}[{u}]")
        for a, s in zip(acc, _suffixes(emb_type), strict=True):
            x = f"{v}[{w}{s}]"
            if node.kind in ("sum", "mean"):
                self.line(f"{a} = {a} + {x}")
            elif node.kind == "min":
                self.line(f"{a} = {a} if {a} <= {x} else {x}")
            else:
                self.line(f"{a} = {a} if {a} >= {x} else {x}")
        self.depth -= 1
        if node.kind == "mean":
            return [self.emit(f"{a} / ({s1} - {s0})") for a in acc]
        return acc

    # ----------------------------------------------------------------- statements

    def _check(self, comps: list[str], type_: str) -> None:
        """Add a written value to the row's finiteness check: ``x - x`` is exactly 0 for a
        finite x and NaN otherwise, so the sum of these is 0 unless a NaN or ±Inf was
        written; bool and int values are not checked.  The check is one statement at the
        end of the body (:meth:`_phase`) that counts the failing rows in an int
        (a float reduction costs numba seconds of compile time)."""
        if type_ not in ("bool", "int"):
            self.checks += [f"({x} - {x})" for x in comps]

    def _begin(self) -> None:
        self.lines = []
        self.checks = []
        self.depth = 2
        self.count_phases += 1
        self.counter = f"b{self.count_phases - 1}"

    def _phase(self, kind: str, domain: tuple[int, ...], bound: str,
               access: dict[Resource, Access]) -> Phase:
        """Close the body: the finiteness check at the depth of the last stores."""
        if self.checks:
            self.line(f"{self.counter} += 0 if {' + '.join(self.checks)} == 0.0 else 1")
        if not self.lines or self.lines[-1].endswith(":"):
            self.line("pass")
        return Phase(kind, tuple(domain), bound, tuple(self.lines),
                     self.counter if self.checks else None, dict(access))

    def row_phase(self) -> Phase:
        """The loop over rows: guard, lets, values, direct and buffered writes."""
        k = self.k
        self._begin()
        self.memo, self.loaded = {}, {}
        access: dict[Resource, Access] = {}
        if k.guard is not None:
            g = self.comps(k.guard)[0]
            self.line(f"mask[i] = {g}")
            self.line(f"if {g}:")
            self.depth = 3
            touch(access, ("own", "mask"), write=True, local=True)
        values = [self.comps(w.value) for w in k.stores]
        for wi, plan in enumerate(self.layout.writes):
            for slot, si in enumerate(plan.stores):
                self._store(wi, plan, slot, k.stores[si], values[si], access)
        for e in k.expressions():
            for node in ir.walk(e):
                if isinstance(node, ir.Read):
                    touch(access, ("emb", node.emb), read=True,
                           local=is_row_cell(k, node.path, self.orbit_of[node.emb]))
                elif isinstance(node, ir.Reduce):
                    touch(access, ("emb", node.emb), read=True, local=False)
        return self._phase("rows", k.orbit, "n", access)

    def _store(self, wi: int, plan: WritePlan, slot: int, w: ir.Write, val: list[str],
               access: dict[Resource, Access]) -> None:
        sfx = _suffixes(plan.type)
        if plan.mode == "direct":
            q = self.cell(w.path, plan.orbit)
            v = self.emb(plan.emb)
            new = []
            for x, s in zip(val, sfx, strict=True):
                t = f"{v}[{q}{s}]"
                new.append(self.emit(_COMBINE[w.op].format(t=t, x=x)) if w.op != "=" else x)
                self.line(f"{t} = {new[-1]}")
            self._check(new, plan.type)
            touch(access, ("emb", plan.emb), read=w.op != "=", write=True,
                   local=is_row_cell(self.k, w.path, plan.orbit))
        elif plan.mode == "buffer":
            for x, s in zip(val, sfx, strict=True):
                self.line(f"o{wi}[i{s}] = {x}")
            touch(access, ("own", "o", wi), write=True, local=True)
        else:
            neg = "-" if w.op == "-=" else ""
            for x, s in zip(val, sfx, strict=True):
                self.line(f"k{wi}[{slot} * n + i{s}] = {neg}{x}")
            touch(access, ("own", "k", wi), write=True, local=False)

    def combine_phases(self) -> list[Phase]:
        """The loops after the row loop: one per write into shared cells (``csr``, over the
        target cells) and one per buffered ``=`` write (over rows)."""
        out = []
        for wi, plan in enumerate(self.layout.writes):
            if plan.mode == "csr":
                out.append(self._combine_phase(wi, plan))
            elif plan.mode == "buffer":
                out.append(self._flush_phase(wi, plan))
        return out

    def _combine_phase(self, wi: int, plan: WritePlan) -> Phase:
        v = self.emb(plan.emb)
        sfx = _suffixes(plan.type)
        guarded = self.k.guard is not None
        op = self.k.stores[plan.stores[0]].op
        self._begin()
        self.line(f"s0 = kf{wi}[i]")
        self.line(f"s1 = kf{wi}[i + 1]")
        self.line("if s1 > s0:")
        self.depth = 3
        accs = [f"a{j}" for j in range(len(sfx))]
        for a, s in zip(accs, sfx, strict=True):
            self.line(f"{a} = {v}[i{s}]")
        self.line("for s in range(s0, s1):")
        self.depth = 4
        self.line(f"j = ks{wi}[s]")
        access: dict[Resource, Access] = {}
        if guarded:
            self.line("if mask[j % n]:")
            self.depth = 5
            touch(access, ("own", "mask"), read=True, local=False)
        comb = "+=" if op in ("+=", "-=") else op
        for a, s in zip(accs, sfx, strict=True):
            self.line(f"{a} = " + _COMBINE[comb].format(t=a, x=f"k{wi}[j{s}]"))
        self.depth = 3
        for a, s in zip(accs, sfx, strict=True):
            self.line(f"{v}[i{s}] = {a}")
        self._check(accs, plan.type)
        touch(access, ("emb", plan.emb), read=True, write=True, local=True)
        touch(access, ("own", "k", wi), read=True, local=False)
        return self._phase("combine", plan.orbit, f"kf{wi}.shape[0] - 1", access)

    def _flush_phase(self, wi: int, plan: WritePlan) -> Phase:
        v = self.emb(plan.emb)
        sfx = _suffixes(plan.type)
        path = self.k.stores[plan.stores[0]].path
        self._begin()
        access: dict[Resource, Access] = {}
        if self.k.guard is not None:
            self.line("if mask[i]:")
            self.depth = 3
            touch(access, ("own", "mask"), read=True, local=True)
        if is_row_cell(self.k, path, plan.orbit):
            self.line("q = i")
        else:
            self.line(f"q = c{self.layout.cids.index((path, plan.orbit))}[i]")
        for s in sfx:
            self.line(f"{v}[q{s}] = o{wi}[i{s}]")
        self._check([f"o{wi}[i{s}]" for s in sfx], plan.type)
        touch(access, ("own", "o", wi), read=True, local=True)
        touch(access, ("emb", plan.emb), write=True,
               local=is_row_cell(self.k, path, plan.orbit))
        return self._phase("flush", self.k.orbit, "n", access)

    def phases(self) -> list[Phase]:
        """Every loop of the kernel, in execution order."""
        return [self.row_phase(), *self.combine_phases()]


def arg_names(layout: Layout) -> list[str]:
    """The generated kernel's argument names, in order (see :class:`Layout`)."""
    names = ["n", "mask"]
    names += [f"c{j}" for j in range(len(layout.cids))]
    for m in range(len(layout.reds)):
        names += [f"ro{m}", f"ri{m}"]
    for wi, plan in enumerate(layout.writes):
        if plan.mode == "buffer":
            names.append(f"o{wi}")
        elif plan.mode == "csr":
            names += [f"k{wi}", f"kf{wi}", f"ks{wi}"]
    names.append("prm")
    names += [f"v{j}" for j in range(len(layout.embs))]
    names += [f"h{j}" for j in range(layout.n_hoisted)]
    return names


def kernel_phases(k: ir.KernelIR, layout: Layout) -> list[Phase]:
    """The loops of a kernel as :class:`Phase` objects, in execution order (names local to
    the kernel: ``n``, ``mask``, ``prm``, ``c0``, ``v0``... as in :func:`_arg_names`).

    Raises:
        UnsupportedError: if the rule uses a built-in numba does not support yet.
    """
    return _Codegen(k, layout).phases()


def loop_lines(phases: Sequence[Phase], bound: str) -> list[str]:
    """One ``prange`` loop running the bodies of ``phases`` one after the other for each
    index ``i`` (all phases share the domain), with their counts of rows that wrote a NaN
    or ±Inf zeroed before it."""
    out = [f"    {p.counter} = 0" for p in phases if p.counter]
    out.append(f"    for i in prange({bound}):")
    for p in phases:
        out.extend(p.lines)
    return out


HEADER = [
    "# Generated by gmrules from an attribute rule's IR.  Do not edit.",
    "import math",
    "",
    "import numpy as np",
    "from numba import njit, prange",
    "",
    "",
    '@njit(parallel=True, fastmath=False, cache=True, error_model="numpy", nogil=True)',
]


def header(parallel: bool = True) -> list[str]:
    """:data:`HEADER`, with ``parallel=False`` for serial loops (``prange`` is then
    ``range``; see :mod:`gmrules.engine.compile.threads`)."""
    if parallel:
        return list(HEADER)
    return [*HEADER[:-1], HEADER[-1].replace("parallel=True", "parallel=False")]


def generate(k: ir.KernelIR, layout: Layout, phases: Sequence[Phase] | None = None,
             parallel: bool = True) -> str:
    """The Python source of a kernel (validated by :func:`validate_source`): one loop per
    phase (``phases``: from :func:`kernel_phases` when not given), parallel or serial; it
    returns how many rows wrote a NaN or ±Inf value (0: every value written is finite).

    Raises:
        UnsupportedError: if the rule uses a built-in numba does not support yet.
    """
    if phases is None:
        phases = kernel_phases(k, layout)
    body: list[str] = []
    for p in phases:
        body += loop_lines([p], p.bound)
    failed = " + ".join(p.counter for p in phases if p.counter)
    src = "\n".join([*header(parallel), f"def kernel({', '.join(arg_names(layout))}):", *body,
                     f"    return {failed or '0'}", ""])
    validate_source(src)
    return src


# ------------------------------------------------------------------------- program

def source_digest(src: str) -> str:
    """The hash a generated source is cached under (the ``gmk_<digest>.py`` of its file)."""
    return hashlib.sha256(src.encode()).hexdigest()[:32]


def _written(path: Path, src: str) -> bool:
    """Whether ``path`` is a file of the user's own, writable by nobody else, holding
    ``src`` (a link, a FIFO or another user's file is never read)."""
    try:
        if hasattr(os, "getuid") and file_problem(path, os.getuid()) is not None:
            return False
        return path.read_text() == src
    except (OSError, UnicodeDecodeError):
        return False


def source_path(src: str) -> Path:
    """Write ``src`` to the cache folder under its hash (once, mode 0600); returns the
    file."""
    digest = source_digest(src)
    folder = ensure_folder()
    path = folder / f"gmk_{digest}.py"
    if not _written(path, src):
        tmp = folder / f".gmk_{digest}.{os.getpid()}.tmp"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(src)
        os.replace(tmp, path)
    return path


def load_source(src: str, func: str = "kernel") -> Any:
    """Validate ``src`` (:func:`validate_source`), write it to the cache folder under its
    hash (once) and return its function ``func``.

    The module is executed from the code compiled from ``src`` itself, never re-read from
    the file: a file swapped in after the check cannot run.  The code's file name is the
    cached file, which numba's ``cache=True`` keys its machine code on (path and
    modification time), so a later run still loads it from the disk cache.

    Raises:
        AssertionError: ``src`` is not generated code.
    """
    path = source_path(src)
    name = f"gmrules_kernel_{path.stem[4:]}"
    mod = sys.modules.get(name)
    if mod is None or getattr(mod, "__file__", None) != str(path):
        mod = execute(src, path, name)
    return getattr(mod, func)


class NumbaProgram:
    """The generated kernel of one IR, compiled on first run: with parallel loops when
    numba runs several threads, serial ones otherwise (see
    :mod:`gmrules.engine.compile.threads`); each variant is compiled when first needed.

    Attributes:
        source: the source with parallel loops (:meth:`source_for` gives either).

    Raises:
        UnsupportedError: at construction, if the rule uses what numba cannot run yet.
    """

    def __init__(self, k: ir.KernelIR) -> None:
        self.ir = k
        self.layout = plan_layout(k)
        self.phases = kernel_phases(k, self.layout)
        self.source = generate(k, self.layout, self.phases)
        self._fns: dict[bool, Any] = {}
        self._static_key: object = None
        self._static: tuple[Any, ...] = ()
        self.nonfinite = 0

    def source_for(self, parallel: bool) -> str:
        """The generated source with parallel or serial loops."""
        return self.source if parallel else generate(self.ir, self.layout, self.phases, False)

    def _static_args(self, topo: Topology) -> tuple[Any, ...]:
        """The arguments that only change with the topology (cached on it)."""
        key = ("numba-static", id(self))
        got = topo.cache.get(key)
        if got is not None:
            return got
        lay, n = self.layout, topo.n
        args: list[Any] = [n, topo.scratch(("mask", id(self)), (n,), np.bool_)]
        args += [topo.cid(p, o) for p, o in lay.cids]
        for o, e in lay.reds:
            args += list(topo.red(o, e))
        for plan in lay.writes:
            shape, dtype = _SHAPES[plan.type], _DTYPES[plan.type]
            if plan.mode == "buffer":
                args.append(topo.scratch(("o", id(self), plan.emb), (n, *shape), dtype))
            elif plan.mode == "csr":
                kk = len(plan.stores)
                args.append(topo.scratch(("k", id(self), plan.emb), (kk * n, *shape), dtype))
                targets = [topo.cid(self.ir.stores[i].path, plan.orbit) for i in plan.stores]
                cells = topo.gmap.cell_index(plan.orbit).count
                args += list(topo.write_csr((id(self), plan.emb), targets, cells))
        got = tuple(args)
        topo.cache[key] = got
        return got

    def run(self, kernel: Kernel, topo: Topology, values: dict[str, np.ndarray],
            prm: np.ndarray, hoisted: list[np.ndarray]) -> int:
        """Run on the gathered topology; updates ``values`` in place; returns the rows."""
        args = (*self._static_args(topo), prm, *(values[e] for e in self.layout.embs),
                *hoisted)
        parallel = parallel_loops()
        fn = self._fns.get(parallel)
        if fn is None:
            t0 = time.perf_counter()
            src = self.source_for(parallel)
            fn = load_source(src)
            compile_cached(fn, [numba.typeof(a) for a in args], source_path(src), "kernel")
            kernel.compile_s += time.perf_counter() - t0
            kernel.loaded_from_cache = sum(fn.stats.cache_hits.values()) > 0
            self._fns[parallel] = fn
        self.nonfinite = int(fn(*args))
        return topo.n
