"""Executing the IR on a G-map: gathered topology, hoisting, kernels and ``evaluate``.

A :class:`Kernel` runs one lowered attribute rule (:class:`~gmrules.rules.ir.KernelIR`) on a
:class:`~gmrules.engine.gmap.GMap`: one row per orbit of the rule's type, at its
representative dart.  What only changes with the topology is gathered once per topology
version in a :class:`Topology` and reused by every call: the darts of every path (``alphas[a,
d]`` fancy indexing), the cell of each path's dart for each orbit type read, the orbit → cell
CSRs of reductions, and the cell → contribution CSRs of ``+=``-style writes.  Invariant
subexpressions (see :func:`gmrules.rules.compile.hoist`) are computed once per topology
version, values of the invariant embeddings and parameter values (the clock, ``t`` and
``step``, is never hoisted and is left out of that key).

Two back ends execute a kernel: ``"numba"`` (the default, :mod:`.backend_numba`) and
``"numpy"`` (the reference, :mod:`.backend_numpy`).  :func:`evaluate` computes a lowered
expression (guards, node assignments, ``fix``) with numpy for given darts.

Example:
    >>> k = build_kernel(ir, "numba")                     # doctest: +SKIP
    >>> stats = k.run(gmap, {"dt": 1e-3})                 # doctest: +SKIP
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from gmrules.engine.compile import dirty as _dirty
from gmrules.engine.compile.backend_numpy import Inputs, NumpyEvaluator, run_numpy
from gmrules.engine.compile.topology import RowsTopology, Topology, shared_paths
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.embedding import TYPE_SHAPES
from gmrules.engine.gmap.sets import distinct
from gmrules.rules import ir
from gmrules.rules.compile import hoist
from gmrules.rules.errors import GmrulesError
from gmrules.rules.ir import CLOCK_PARAMS, KernelIR

__all__ = ["BACKENDS", "Kernel", "KernelError", "KernelStats", "Topology", "build_kernel",
           "evaluate"]

BACKENDS = ("numba", "numpy")

HOIST_PATCH_MIN_S = 1e-3
"""Hoisted values whose evaluation on every row took less (s) are evaluated again after a
rewrite rather than patched (:meth:`Kernel.patch_hoisted`): the patch's own cost, finding
the dirty rows and gathering them, is ~0.3 ms (the tearing cloth's ``force = ... * mass``
on 10,201 vertices evaluates in ~0.05 ms; the fracturing beam's elements' rest shapes on
30,000 tets in ~20 ms)."""


class KernelError(GmrulesError):
    """A kernel cannot run on a G-map (missing embedding, wrong type, missing parameter) or
    uses what its back end does not support.

    Attributes:
        rule: the rule's name.
        reason: a short stable code: ``"missing-embedding"``, ``"embedding-mismatch"``,
            ``"missing-param"``, ``"dimension"``, ``"unsupported"``, ``"backend"``,
            ``"rows"``.
    """

    def __init__(self, message: str, rule: str | None = None, reason: str = "") -> None:
        self.rule = rule
        self.reason = reason
        super().__init__(f"rule {rule}: {message}" if rule else message)


@dataclass(frozen=True)
class KernelStats:
    """What one run did: number of rows, wall time in milliseconds, and whether it wrote NaN
    or ±Inf float values (nonzero if so, 0 if not, None when the back end does not check:
    numpy)."""

    rows: int
    ms: float
    nonfinite: int | None = None


# ------------------------------------------------------------------- write tracking

_GENERATIONS: dict[int, tuple[weakref.ref[np.ndarray], int]] = {}


def _generation(a: np.ndarray) -> int:
    got = _GENERATIONS.get(id(a))
    return got[1] if got is not None and got[0]() is a else 0


_PRUNE_AT = [1024]


def _bump(a: np.ndarray) -> None:
    """Count a write into ``a`` (hoisted values read through it are then recomputed)."""
    _GENERATIONS[id(a)] = (weakref.ref(a), _generation(a) + 1)
    if len(_GENERATIONS) > _PRUNE_AT[0]:
        for key in [k for k, (ref, _) in _GENERATIONS.items() if ref() is None]:
            del _GENERATIONS[key]
        _PRUNE_AT[0] = max(1024, 2 * len(_GENERATIONS))


# -------------------------------------------------------------------------- helpers

def _param_value(params: Mapping[str, Any] | None, name: str) -> Any:
    """A parameter's value, or component k of a vec3 parameter for ``"name.k"``
    (:func:`gmrules.rules.ir.split_component`); None when ``params`` lacks it."""
    if params is None:
        return None
    value = params.get(name)
    part = ir.split_component(name) if value is None else None
    if part is not None:
        vector = params.get(part[0])
        if vector is not None and np.ndim(vector) == 1 and len(vector) == 3:
            value = vector[part[1]]
    return value


def _param_array(names: Sequence[str], defaults: Sequence[float | None],
                 params: Mapping[str, Any] | None, rule: str | None) -> np.ndarray:
    out = np.empty(len(names), dtype=np.float64)
    for k, (name, default) in enumerate(zip(names, defaults, strict=True)):
        value = _param_value(params, name)
        if value is None:
            value = default
        if value is None:
            raise KernelError(f"parameter '{name}' has no value", rule, "missing-param")
        out[k] = float(value)
    return out


def _embedding_values(gmap: GMap, embeddings: Sequence[tuple[str, str, tuple[int, ...]]],
                      rule: str | None) -> dict[str, np.ndarray]:
    out = {}
    for name, type_, orbit in embeddings:
        if name not in gmap.embeddings:
            raise KernelError(f"the G-map has no embedding '{name}'", rule, "missing-embedding")
        emb = gmap.embedding(name)
        if emb.type != type_ or tuple(emb.orbit) != tuple(orbit):
            raise KernelError(f"embedding '{name}' is a {emb.type} on {emb.orbit} in the G-map "
                              f"but a {type_} on {orbit} in the rules", rule,
                              "embedding-mismatch")
        if not (emb.values.flags.c_contiguous and emb.values.flags.writeable):
            emb.values = np.ascontiguousarray(emb.values).copy()
        out[name] = emb.values
    return out


def evaluate(expr: ir.ExprIR, gmap: GMap, bindings: Mapping[str, np.ndarray],
             params: Mapping[str, float] | None = None) -> np.ndarray:
    """Evaluate a lowered expression (numpy, vectorised over rows).

    Args:
        expr: from :func:`gmrules.rules.compile.lower_expression`.
        gmap: the G-map whose embeddings are read.
        bindings: each dart variable -> its darts, int arrays (rows,), all of one length.
        params: parameter values (declared constants are used for the others).

    Returns:
        array (rows, *shape) of the expression's type (bool, int64 or float64).
    """
    embs = _embedding_values(gmap, expr.embeddings, None)
    orbits = {n: o for n, _, o in expr.embeddings}
    prm = _param_array(expr.params, expr.param_defaults, params, None)
    n = None
    if bindings:
        n = int(np.asarray(next(iter(bindings.values()))).size)
    topo = Topology(gmap, expr.paths, bindings, n)
    ev = NumpyEvaluator(Inputs(topo, embs, orbits, prm), expr.lets)
    return ev.value(expr.node)


# ---------------------------------------------------------------------------- kernel

class Kernel:
    """A compiled attribute rule.

    Args:
        ir: the lowered rule.
        backend: ``"numba"`` or ``"numpy"``.
        invariant: embeddings no rule of the step writes; subexpressions reading only those
            are hoisted (computed once per topology version).

    Attributes:
        ir: the IR executed (with ``hoisted`` filled when ``invariant`` is given).
        backend: the back end's name.
        compile_s: seconds spent compiling (or loading from the disk cache) on first run.
        loaded_from_cache: True when the numba kernel came from the on-disk cache.
        hoist_evaluations: how many times the hoisted values were computed.
    """

    def __init__(self, ir: KernelIR, backend: str = "numba",
                 invariant: frozenset[str] = frozenset()) -> None:
        if backend not in BACKENDS:
            raise KernelError(f"unknown back end {backend!r}; expected one of {BACKENDS}",
                              ir.name, "backend")
        self.ir = hoist(ir, frozenset(invariant)) if invariant else ir
        self.backend = backend
        self.compile_s = 0.0
        self.loaded_from_cache = False
        self.hoist_evaluations = 0
        self._orbits = {n: o for n, _, o in self.ir.embeddings}
        self._writes = tuple(sorted(self.ir.writes))
        self._topo: Topology | None = None
        self._hoist_key: object = None
        self._hoisted: list[np.ndarray] = []
        self._hoist_s = 0.0  # how long the last evaluation on every row took
        self._program: Any = None
        self._inv_sorted = tuple(sorted(self.ir.invariant))
        # hoisted values never read the clock: its parameters stay out of their cache key
        self._static_prm = np.array([k for k, p in enumerate(self.ir.params)
                                     if p not in CLOCK_PARAMS], dtype=np.int64)
        self._emb_cache: tuple[int, int, tuple[Any, ...]] | None = None
        if backend == "numba":
            from gmrules.engine.compile.backend_numba import NumbaProgram

            self._program = NumbaProgram(self.ir)

    @property
    def hoisted(self) -> tuple[ir.Node, ...]:
        """The hoisted subexpressions (for ``gmrules explain``)."""
        return self.ir.hoisted

    @property
    def source(self) -> str | None:
        """The generated numba source (None for the numpy back end)."""
        return None if self._program is None else self._program.source

    def topology(self, gmap: GMap) -> Topology:
        """The gathered topology for this G-map's current version (cached)."""
        if self._topo is None or not self._topo.matches(gmap):
            if gmap.dim != self.ir.dim:
                raise KernelError(f"the rule is for a {self.ir.dim}-G-map, not a {gmap.dim}-G-map",
                                  self.ir.name, "dimension")
            reps = gmap.cell_index(self.ir.orbit).reps
            self._topo = Topology(gmap, self.ir.paths, {self.ir.var: reps},
                                  shared=shared_paths(gmap, self.ir.orbit))
        return self._topo

    def _values(self, gmap: GMap) -> dict[str, np.ndarray]:
        """The embedding arrays, checked once per G-map and topology version (the Embedding
        objects are then only asked for their current arrays)."""
        cache = self._emb_cache
        if cache is None or cache[0] != id(gmap) or cache[1] != gmap.version:
            values = _embedding_values(gmap, self.ir.embeddings, self.ir.name)
            self._emb_cache = (id(gmap), gmap.version,
                               tuple((n, gmap.embeddings[n]) for n in values))
            return values
        out = {}
        embeddings = gmap.embeddings
        for name, emb in cache[2]:
            a = emb.values
            if embeddings.get(name) is not emb or not (a.flags.c_contiguous
                                                       and a.flags.writeable):
                self._emb_cache = None
                return self._values(gmap)
            out[name] = a
        return out

    def _key(self, topo: Topology, values: dict[str, np.ndarray], prm: np.ndarray) -> object:
        """What the hoisted values depend on: the topology, the invariant embeddings' arrays
        and write generations, the parameters other than the clock."""
        return (id(topo), tuple((id(values[e]), _generation(values[e]))
                                for e in self._inv_sorted if e in values),
                prm[self._static_prm].tobytes())

    def hoist_token(self, gmap: GMap, params: Mapping[str, float] | None) -> Any:
        """Before a rewrite: a token for :meth:`patch_hoisted` (the row orbit's dart →
        cell labels now) when the hoisted values held are those of the G-map's state now,
        else None."""
        topo = self._topo
        if not self.ir.hoisted or topo is None or not topo.matches(gmap) \
                or self._hoist_s < HOIST_PATCH_MIN_S:
            return None
        prm = _param_array(self.ir.params, self.ir.param_defaults, params, self.ir.name)
        if self._key(topo, self._values(gmap), prm) != self._hoist_key:
            return None
        return gmap.cell_index(self.ir.orbit).labels

    def patch_hoisted(self, gmap: GMap, params: Mapping[str, float] | None,
                      dirty: np.ndarray, token: Any) -> int:
        """After a rewrite and the re-run of the init items: the hoisted values of the new
        topology, computed again on the rows that read a dirty dart (or have no row before
        the rewrite) and moved through their representative darts elsewhere, instead of
        computed again on every row.

        Args:
            dirty: every dart whose cells the rewrite touched or the re-runs wrote, int
                array (alive darts).
            token: :meth:`hoist_token` before the rewrite (None: nothing is done).

        Returns:
            the rows computed again (0 when nothing was done).
        """
        if token is None:
            return 0
        topo = self.topology(gmap)
        values = self._values(gmap)
        prm = _param_array(self.ir.params, self.ir.param_defaults, params, self.ir.name)
        redo = _dirty.dirty_rows(self.ir, gmap, dirty)
        if gmap.cell_index(self.ir.orbit).labels is token:  # the rows' cells are unchanged
            out = self._hoisted  # (an index kept through the rewrite): patched in place
        else:
            reps = topo.darts[0]
            was = np.full(topo.n, -1, dtype=np.int64)
            inside = reps < token.shape[0]
            was[inside] = token[reps[inside]]
            redo = distinct(np.concatenate([redo, np.flatnonzero(was < 0)]))
            src = np.maximum(was, 0)
            out = [np.take(h, src, axis=0) for h in self._hoisted]  # fancy index: 6x slower
        if redo.size:
            self._hoisted_at(RowsTopology(gmap, self.ir, redo), values, prm, out, redo)
        self._hoisted, self._hoist_key = out, self._key(topo, values, prm)
        self.hoist_evaluations += 1
        return int(redo.size)

    def _hoisted_values(self, topo: Topology, values: dict[str, np.ndarray],
                        prm: np.ndarray) -> list[np.ndarray]:
        if not self.ir.hoisted:
            return []
        key = self._key(topo, values, prm)
        if key != self._hoist_key:
            t0 = time.perf_counter()
            out: list[np.ndarray] = []
            ev = NumpyEvaluator(Inputs(topo, values, self._orbits, prm, out), self.ir.lets)
            for node in self.ir.hoisted:
                out.append(np.ascontiguousarray(ev.value(node)))
            self._hoisted, self._hoist_key = out, key
            self.hoist_evaluations += 1
            self._hoist_s = time.perf_counter() - t0
        return self._hoisted

    def inputs(self, gmap: GMap, params: Mapping[str, float] | None = None
               ) -> tuple[Topology, dict[str, np.ndarray], np.ndarray, list[np.ndarray]]:
        """What a run reads: the gathered topology, the embedding arrays, the parameter
        values (float64 (params,)) and the hoisted values, for the G-map's current state (a
        derivative kernel of the rule runs on the same)."""
        topo = self.topology(gmap)
        values = self._values(gmap)
        prm = _param_array(self.ir.params, self.ir.param_defaults, params, self.ir.name)
        return topo, values, prm, self._hoisted_values(topo, values, prm)

    def inputs_at(self, gmap: GMap, rows: np.ndarray, params: Mapping[str, float] | None = None,
                  topo: RowsTopology | None = None
                  ) -> tuple[RowsTopology, dict[str, np.ndarray], np.ndarray, list[np.ndarray]]:
        """:meth:`inputs` gathered at some rows only (``rows``: row ids, int array; ``topo``:
        a :class:`~.topology.RowsTopology` holding them already): the per-row arrays,
        hoisted values included, hold values at those rows only."""
        if topo is None:
            topo = RowsTopology(gmap, self.ir, rows)
        values = self._values(gmap)
        prm = _param_array(self.ir.params, self.ir.param_defaults, params, self.ir.name)
        hoisted: list[np.ndarray] = []
        if self.ir.hoisted:
            self._hoisted_at(topo, values, prm, hoisted, topo.rows)
        return topo, values, prm, hoisted

    def _hoisted_at(self, topo: Topology, values: dict[str, np.ndarray], prm: np.ndarray,
                    out: list[np.ndarray], rows: np.ndarray) -> None:
        """Evaluate the hoisted values at ``rows`` (row ids, gathered in ``topo``) into
        ``out[k][rows]``; ``out`` may be shorter than the hoisted values: the missing
        arrays are appended, of every row's length (undefined at the other rows)."""
        ev = NumpyEvaluator(Inputs(topo, values, self._orbits, prm, out, rows), self.ir.lets)
        for k, node in enumerate(self.ir.hoisted):
            at = ev.value(node)
            if k == len(out):
                out.append(np.empty((topo.n, *at.shape[1:]), dtype=at.dtype))
            out[k][rows] = at

    def run(self, gmap: GMap, params: Mapping[str, float] | None = None,
            rows: np.ndarray | None = None,
            admit: Sequence[np.ndarray | None] | None = None,
            topo: RowsTopology | None = None) -> KernelStats:
        """Run the rule once on every row (synchronously: a row's reads of its own cells
        after an ``=`` see the written value, every other read the state before the rule).

        Args:
            gmap: the G-map; its embeddings are updated in place.
            params: parameter values (declared constants are used for the others).
            rows: if given, only these cell ids of the rule's orbit run (e.g. the cells a
                rewrite touched); this path always uses the numpy back end, which agrees
                with numba to round-off.
            admit: with ``rows``, per store None or a bool array (target cells,): the
                target cells that store may write (see :mod:`.dirty`).
            topo: with ``rows``, the topology gathered at exactly those rows, if the
                caller has it (gathered here otherwise: the run costs its rows only).
        """
        t0 = time.perf_counter()
        nonfinite = None
        if rows is not None:
            sel = np.asarray(rows, dtype=np.int64).ravel()
            if sel.size > 1 and not (sel[1:] > sel[:-1]).all():  # already ascending: as is
                sel = distinct(sel)
            n = gmap.count_cells(self.ir.orbit)
            if sel.size and (sel[0] < 0 or sel[-1] >= n):
                raise KernelError(f"rows outside 0..{n - 1}", self.ir.name, "rows")
            if topo is None or not np.array_equal(topo.rows, sel):
                topo = None
            topo, values, prm, hoisted = self.inputs_at(gmap, sel, params, topo)
            count = run_numpy(self.ir, topo, values, self._orbits, prm, hoisted, sel, admit)
        else:
            whole, values, prm, hoisted = self.inputs(gmap, params)
            if self._program is None:
                count = run_numpy(self.ir, whole, values, self._orbits, prm, hoisted)
            else:
                count = self._program.run(self, whole, values, prm, hoisted)
                nonfinite = self._program.nonfinite
        for name in self._writes:
            _bump(values[name])
        return KernelStats(count, (time.perf_counter() - t0) * 1e3, nonfinite)

    def run_dirty(self, gmap: GMap, params: Mapping[str, float] | None, dirty: np.ndarray,
                  reset: Callable[[str, np.ndarray], None] | None = None,
                  change: _dirty.Change | None = None
                  ) -> tuple[KernelStats, list[tuple[str, tuple[int, ...], np.ndarray]]]:
        """Re-run the rows that read a dirty dart after a rewrite; accumulated targets
        they reach are reset to their default and rebuilt from every contributing row
        (:mod:`.dirty`).

        Args:
            dirty: the dirty darts, int array (alive darts).
            reset: called with (embedding, bool array (cells,)) after the cells to rebuild
                are set to the default (the scheduler restores an earlier item's value).
            change: what the event changed: the rows whose values it may change re-run
                instead of those reading a dirty dart (:func:`.dirty.changed_rows`).

        Returns:
            the run's stats, and (embedding, orbit type, cell ids) written by each store.
        """
        plan = _dirty.plan_rerun(self.ir, gmap, self._orbits, dirty, change)
        if plan.rows.size == 0:
            return KernelStats(0, 0.0, None), []
        for name, cells in plan.reset.items():
            emb = gmap.embedding(name)
            emb.values[cells] = emb.default
            if reset is not None:
                reset(name, cells)
        stats = self.run(gmap, params, plan.rows, plan.admit, plan.topo)
        return stats, _dirty.written_cells(self.ir, self._orbits, plan)

    def run_into(self, gmap: GMap, params: Mapping[str, float] | None, name: str,
                 cells: np.ndarray) -> KernelStats:
        """Run the rows whose writes into embedding ``name`` land in ``cells`` (bool array
        (cells,)), only those writes admitted (:func:`.dirty.plan_into`)."""
        plan = _dirty.plan_into(self.ir, gmap, self._orbits, name, cells)
        if plan.rows.size == 0:
            return KernelStats(0, 0.0, None)
        return self.run(gmap, params, plan.rows, plan.admit, plan.topo)


def build_kernel(ir: KernelIR, backend: str = "numba",
                 invariant: frozenset[str] = frozenset()) -> Kernel:
    """Compile a lowered attribute rule for a back end (see :class:`Kernel`).

    Raises:
        KernelError: if the back end is unknown or does not support a built-in the rule uses
            (``reason="unsupported"``).
    """
    return Kernel(ir, backend, invariant)


def item_shape(type_: str) -> tuple[int, ...]:
    """Item shape of a type (``()``, ``(3,)`` or ``(3, 3)``)."""
    return TYPE_SHAPES[type_][1]
