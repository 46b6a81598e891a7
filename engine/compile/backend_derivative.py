"""Derivative kernels: the Jacobian blocks of a rule's writes, by forward-mode differentiation
of the numba back end's scalar code.

The numba back end (:mod:`.backend_numba`) expands a rule into straight-line scalar statements
``tN = <expression>``.  A derivative kernel generates the same statements and, after each, its
tangents ``tN_d = <expression>`` (:func:`gmrules.rules.derivatives.derive`), one per input
direction the value depends on.  The directions are the M components of the input embedding
``wrt`` (``pos`` or ``vel``, a vec3 on vertices, M = 3; or a float, vec3 or mat3 value an
earlier rule computed) at each distinct cell (path, orbit) the rule reads it from: for K such
cells there are M·K directions, direction ``M k + b`` being component b at read cell k.
Every built-in whose expansion is made of differentiable elementary operations gets a
derivative this way; a conditional takes the tangent of its branch.  A built-in with a
tangent rule of its own (:func:`gmrules.rules.derivatives.call_rule`: ``polar``,
``eigvalsh``) is emitted by its expansion without tangents, then the rule's tangents from its
arguments' ones: the Jacobi sweeps of ``polar`` are not differentiated statement by
statement.

For the S stores of a row into the output embedding (``force``, or a value of T components),
the kernel writes ``jac[row, s, a, k, b]`` = ∂(component a of store s's value)/∂(component b
of ``wrt`` at read cell k), negated for ``-=``: T×M blocks (3×3 for ∂force/∂pos) per
(written cell, read cell) pair of the row.  A guarded rule's masked rows are left as the
caller filled them (zero).  Assembling the blocks into a matrix is the caller's
(:mod:`gmrules.engine.run.block_csr`, :mod:`gmrules.engine.run.derived_jacobian`).

The kernel is generated code like any other: validated by :func:`validate_source`, cached on
disk under its hash, compiled by numba.  It runs whatever back end runs the rule itself (the
numpy back end's rules get the same derivative kernels, which need only the IR).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from gmrules.engine.compile.backend_numba import (
    _Codegen,
    _suffixes,
    header,
    is_row_cell,
    load_source,
    plan_layout,
    source_path,
)
from gmrules.engine.compile.cache import compile_cached
from gmrules.engine.compile.kernels import KernelError
from gmrules.rules import ir
from gmrules.rules.builtins import BUILTINS
from gmrules.rules.derivatives import CallRule, NotDifferentiable, Tangent, call_rule, derive

if TYPE_CHECKING:
    from gmrules.engine.compile.kernels import Kernel, Topology
    from gmrules.engine.compile.topology import RowsTopology
    from gmrules.engine.gmap import GMap

__all__ = ["DERIVATIVE_ERRORS", "DerivativeProgram", "NoDerivativeError", "abs_row_sums",
           "scatter_add", "store_cells", "wrt_cells"]


@numba.njit(cache=True, nogil=True)
def scatter_add(data: np.ndarray, where: np.ndarray, values: np.ndarray) -> None:
    """``data[where[j]] += values[j]`` for every j, in order (float64 data, integer where,
    float64 values of where's size): the assembly of blocks into a matrix's data."""
    for j in range(where.size):
        data[where[j]] += values[j]


@numba.njit(cache=True, nogil=True)
def abs_row_sums(jac: np.ndarray, targets: np.ndarray, reads: np.ndarray, count: np.ndarray,
                 admit: np.ndarray, out: np.ndarray) -> None:
    """``out[targets[s, r], a] += Σ_{k, b} count[reads[k, r]] |jac[r, s, a, k, b]|`` for the
    rows r whose target ``admit`` holds: the absolute row sums of a derivative kernel's
    blocks (jac float64 (m, S, T, K, M); targets (S, m), reads (K, m) cell ids; count
    (cells,) and admit (targets,) bool; out float64 (targets, T)), serially, in row order."""
    m, ns, nt, nk, nm = jac.shape
    for r in range(m):
        for s in range(ns):
            p = targets[s, r]
            if not admit[p]:
                continue
            for a in range(nt):
                acc = 0.0
                for k in range(nk):
                    if count[reads[k, r]]:
                        for b in range(nm):
                            acc += abs(jac[r, s, a, k, b])
                out[p, a] += acc


DERIVATIVE_ERRORS: tuple[type[Exception], ...] = (KernelError, numba.core.errors.NumbaError)
"""What generating or compiling a derivative kernel may raise."""


class NoDerivativeError(KernelError):
    """A rule's writes have no derivative the compiler can derive (a built-in without a
    differentiable expansion, a reduction of the input, a ``min=``/``max=`` write).

    Attributes:
        feature: what has no derivative.
    """

    def __init__(self, rule: str, feature: str) -> None:
        self.feature = feature
        super().__init__(f"{feature} has no derivative: the rule's force Jacobian cannot be "
                         "derived", rule, "no-derivative")


def _simple(text: str) -> bool:
    """A name or a number: used as it is, with no statement of its own."""
    return text.replace("_", "").replace(".", "").lstrip("-").isalnum()


class _DerivCodegen(_Codegen):
    """The numba codegen, each emitted statement followed by its tangents."""

    def __init__(self, k: ir.KernelIR, wrt: str, cells: list[tuple[int, tuple[int, ...]]]
                 ) -> None:
        super().__init__(k, plan_layout(k))
        self.wrt = wrt
        self.wrt_cells = cells
        self.size = ir.SIZES[k.emb_type(wrt)[0]]
        self.tan: dict[str, Tangent] = {}
        self._sides: list[list[Tangent]] = []  # the tangents of the branches being joined

    def cell(self, path: int, orbit: tuple[int, ...]) -> str:
        name = super().cell(path, orbit)
        if (path, orbit) in self.wrt_cells:
            kc = self.wrt_cells.index((path, orbit))
            v = self.emb(self.wrt)
            for b, sfx in enumerate(_suffixes(self.k.emb_type(self.wrt)[0])):
                self.tan[f"{v}[{name}{sfx}]"] = {self.size * kc + b: "1.0"}
        return name

    def emit(self, expr: str) -> str:
        name = super().emit(expr)
        try:
            tangent = derive(expr, self.tan.get)
        except NotDifferentiable as exc:
            raise NoDerivativeError(self.k.name, f"the operation {exc}") from None
        self._set_tangent(name, tangent)
        return name

    def _set_tangent(self, name: str, tangent: Tangent) -> None:
        """Record ``name``'s tangent, each direction's expression by a statement of its own
        (``name_d``) unless it is a name or a number."""
        out: Tangent = {}
        for d, e in tangent.items():
            if _simple(e):
                out[d] = e
            else:
                out[d] = f"{name}_{d}"
                self.line(f"{out[d]} = {e}")
        if out:
            self.tan[name] = out

    def _node(self, node: ir.Node) -> list[str]:
        if isinstance(node, ir.Call):
            if BUILTINS[node.func].expand[node.sig] is None:
                raise NoDerivativeError(self.k.name, f"{node.func}()")
            rule = call_rule(node.func, node.sig)
            if rule is not None:
                return self._call(node, rule)
        return super()._node(node)

    def _call(self, node: ir.Call, rule: CallRule) -> list[str]:
        """A built-in with a tangent rule: its statements, not differentiated, then the
        rule's tangents; each result component gets a name of its own, so that no tangent
        is recorded on an argument's name or a literal."""
        args = [self.comps(a) for a in node.args]
        dargs = [[self.tan.get(c, {}) for c in a] for a in args]
        value, tangents = rule(args, dargs, super().emit)
        out = []
        for c, t in zip(value, tangents, strict=True):
            name = super().emit(c)
            self._set_tangent(name, t)
            out.append(name)
        return out

    def _save(self) -> tuple[Any, ...]:
        return (*super()._save(), dict(self.tan))

    def _restore(self, saved: tuple[Any, ...]) -> None:
        super()._restore(saved)
        self.tan = saved[2]

    def _join(self, out: list[str], values: list[str]) -> None:
        super()._join(out, values)
        self._sides.append([self.tan.get(v, {}) for v in values])

    def _joined(self, out: list[str], sides: list[list[str]]) -> None:
        """Each result's tangent in every direction either branch's has, 0 in the other."""
        got = self._sides[-2:]
        del self._sides[-2:]
        pad = "    " * (self.depth + 1)
        for j, o in enumerate(out):
            dirs = sorted(got[0][j].keys() | got[1][j].keys())
            for lines, tangents in zip(sides, got, strict=True):
                lines += [f"{pad}{o}_{d} = {tangents[j].get(d, '0.0')}" for d in dirs]
            if dirs:
                self.tan[o] = {d: f"{o}_{d}" for d in dirs}

    def _reduce(self, node: ir.Reduce) -> list[str]:
        if node.emb == self.wrt:
            raise NoDerivativeError(self.k.name, f"a reduction of {self.wrt} ({node.kind})")
        return super()._reduce(node)

    def body(self, stores: tuple[int, ...]) -> list[str]:
        """The row loop's body: guard, values and the blocks of ``stores``."""
        k = self.k
        self.lines, self.depth, self.memo, self.loaded = [], 2, {}, {}
        if k.guard is not None:
            g = self.comps(k.guard)[0]
            self.line(f"if {g}:")
            self.depth = 3
        kk, m = len(self.wrt_cells), self.size
        for s, si in enumerate(stores):
            w = k.stores[si]
            if w.op not in ("=", "+=", "-="):
                raise NoDerivativeError(k.name, f"'{w.op}' into {w.emb}")
            for a, x in enumerate(self.comps(w.value)):
                tangent = self.tan.get(x, {})
                for d in range(m * kk):
                    e = tangent.get(d, "0.0")
                    e = f"-({e})" if w.op == "-=" and e != "0.0" else e
                    self.line(f"jac[i, {s}, {a}, {d // m}, {d % m}] = {e}")
        if not self.lines or self.lines[-1].endswith(":"):
            self.line("pass")
        return self.lines


def wrt_cells(k: ir.KernelIR, wrt: str) -> list[tuple[int, tuple[int, ...]]]:
    """The distinct (path, orbit) cells whose ``wrt`` a rule reads, in order of appearance."""
    out: list[tuple[int, tuple[int, ...]]] = []
    orbit_of = {n: o for n, _, o in k.embeddings}
    for e in k.expressions():
        for n in ir.walk(e):
            if isinstance(n, ir.Read) and n.emb == wrt and (n.path, orbit_of[wrt]) not in out:
                out.append((n.path, orbit_of[wrt]))
    return out


class DerivativeProgram:
    """The derivative kernel of a rule's stores into ``target`` with respect to ``wrt``.

    Its loop is serial whatever numba's thread count: a parallel (``prange``) form takes
    about ten times longer to compile, which the solve never wins back.  The hexahedral
    ``hex_linear`` (8 corners, 2 × 2 × 2 Gauss points), cold, one static solve of 14,739
    dofs on ``box(16, 16, 16)``: 671 s with the parallel form on 2 threads, 62 s serial
    (load average 7–10); warm, the whole solve took 5.2–7.5 s against 6.4–7.8 s with every
    kernel on one thread.

    Args:
        k: the rule's IR (hoisted as the rule's kernel runs it: hoisted values are invariant,
            so they have no tangent).
        wrt: the input embedding (``pos``, ``vel``, or a float, vec3 or mat3 value an earlier
            rule computed from them), of M components.
        target: the output embedding (``force``, or such a value), of T components.

    Attributes:
        stores: indices of the IR's stores into ``target`` (S).
        cells: the (path, orbit) cells whose ``wrt`` is read (K); 0 when the rule does not
            read ``wrt``: no kernel, the derivative is 0.
        source: the generated source (None when K = 0).

    Raises:
        NoDerivativeError: the stores have no derivative (see the class).
    """

    def __init__(self, k: ir.KernelIR, wrt: str, target: str = "force") -> None:
        self.ir = k
        self.wrt = wrt
        self.target = target
        self.stores = tuple(i for i, w in enumerate(k.stores) if w.emb == target)
        self.cells = wrt_cells(k, wrt) if self.stores else []
        self.sizes = (ir.SIZES[k.emb_type(target)[0]], ir.SIZES[k.emb_type(wrt)[0]])
        for h in k.hoisted:
            if any(isinstance(n, ir.Read | ir.Reduce) and n.emb == wrt for n in ir.walk(h)):
                raise NoDerivativeError(k.name, f"a hoisted value of {wrt}")
        self.source: str | None = None
        self._fns: dict[bool, Any] = {}
        self._sources: dict[bool, str] = {}
        self.compile_s = 0.0
        if self.cells:
            self.source = self._generate()

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """The item shape of the blocks of one row: (S, T, K, M)."""
        return (len(self.stores), self.sizes[0], len(self.cells), self.sizes[1])

    def _generate(self, subset: bool = False) -> str:
        """The kernel's source; with ``subset``, it takes the rows to run (int64 (m,)) as
        a last argument and writes row ``rows[row]``'s blocks at ``jac[row]``."""
        got = self._sources.get(subset)
        if got is not None:
            return got
        gen = _DerivCodegen(self.ir, self.wrt, self.cells)
        body = gen.body(self.stores)
        lay = gen.layout
        names = ["n", *(f"c{j}" for j in range(len(lay.cids)))]
        for m in range(len(lay.reds)):
            names += [f"ro{m}", f"ri{m}"]
        names += ["prm", *(f"v{j}" for j in range(len(lay.embs)))]
        names += [f"h{j}" for j in range(lay.n_hoisted)]
        names.append("jac")
        loop = ["    for i in prange(n):"]
        if subset:
            names.append("rows")
            loop = ["    for row in prange(rows.shape[0]):", "        i = rows[row]"]
            body = [ln.replace("jac[i, ", "jac[row, ") for ln in body]
        src = "\n".join([*header(False), f"def kernel({', '.join(names)}):",
                         *loop, *body, "    return 0", ""])
        self.layout = lay
        self._sources[subset] = src
        return src

    def _static(self, topo: Topology) -> tuple[Any, ...]:
        key = ("derivative-static", id(self))
        got = topo.cache.get(key)
        if got is None:
            args: list[Any] = [topo.n, *(topo.cid(p, o) for p, o in self.layout.cids)]
            for o, e in self.layout.reds:
                args += list(topo.red(o, e))
            got = topo.cache[key] = tuple(args)
        return got

    def cell_ids(self, topo: Topology) -> tuple[np.ndarray, np.ndarray]:
        """The written and read cells of every row: int64 (S, n) targets, (K, n) reads
        (kept with the gathered topology: do not modify them)."""
        key = ("derivative-cells", id(self.ir), self.target, self.stores, tuple(self.cells))
        got = topo.cache.get(key)
        if got is None:
            got = topo.cache[key] = (store_cells(self.ir, self.target, topo),
                                     _ids(self.ir, self.cells, topo))
        return got

    def cell_ids_at(self, topo: Topology, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`cell_ids` at some rows only (row ids, int64 (m,), gathered in ``topo``):
        int64 (S, m) targets, (K, m) reads."""
        return (store_cells(self.ir, self.target, topo, rows),
                _ids(self.ir, self.cells, topo, rows))


    def run(self, kernel: Kernel, gmap: GMap, params: dict[str, float] | None,
            out: np.ndarray | None = None, rows: np.ndarray | None = None,
            topo: RowsTopology | None = None) -> np.ndarray:
        """The blocks of every row, float64 (n, S, T, K, M), at the G-map's current values
        (``kernel``: the rule's compiled kernel, whose gathered topology, parameters and
        hoisted values are used); with ``rows`` (int64 (m,), row ids), those rows' blocks
        only, (m, S, T, K, M) in the order of ``rows``, from the topology gathered at
        those rows alone (``topo``, a :class:`~.topology.RowsTopology` holding them, or
        gathered here)."""
        if rows is None:
            topo, values, prm, hoisted = kernel.inputs(gmap, params)
        else:
            topo, values, prm, hoisted = kernel.inputs_at(gmap, rows, params, topo)
        subset = rows is not None
        shape = (topo.n if rows is None else rows.size, *self.shape)
        if out is None or out.shape != shape:
            out = np.zeros(shape)
        elif self.ir.guard is not None:
            out.fill(0.0)
        if not self.cells or shape[0] == 0:
            return out
        args: tuple[Any, ...] = (*self._static(topo), prm,
                                 *(values[e] for e in self.layout.embs), *hoisted, out)
        if rows is not None:
            args = (*args, np.ascontiguousarray(rows, dtype=np.int64))
        fn = self._fns.get(subset)
        if fn is None:
            t0 = time.perf_counter()
            src = self._generate(subset)
            fn = load_source(src)
            compile_cached(fn, [numba.typeof(a) for a in args], source_path(src), "kernel")
            self.compile_s += time.perf_counter() - t0
            self._fns[subset] = fn
        fn(*args)
        return out


def _ids(k: ir.KernelIR, cells: list[tuple[int, tuple[int, ...]]], topo: Topology,
         rows: np.ndarray | None = None) -> np.ndarray:
    """The cell ids of (path, orbit) pairs for every row, int64 (len(cells), n); with
    ``rows`` (row ids, int64 (m,)), at those rows only, (len(cells), m)."""
    at = np.arange(topo.n, dtype=np.int64) if rows is None else rows
    out = np.empty((len(cells), at.size), dtype=np.int64)
    for j, (path, orbit) in enumerate(cells):
        if is_row_cell(k, path, orbit):
            out[j] = at
        else:
            cid = topo.cid(path, orbit)
            out[j] = cid if rows is None else cid[rows]
    return out


def store_cells(k: ir.KernelIR, target: str, topo: Topology, rows: np.ndarray | None = None
                ) -> np.ndarray:
    """The cell each row's stores into embedding ``target`` write, in store order, int64
    (S, n); with ``rows``, (S, m) at those rows only."""
    orbit = k.emb_type(target)[1]
    return _ids(k, [(w.path, orbit) for w in k.stores if w.emb == target], topo, rows)
