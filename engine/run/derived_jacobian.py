"""The step's force Jacobians, derived by the compiler from the force rules themselves.

:func:`derived_jacobian` gives a :data:`~gmrules.engine.run.jacobian.JacobianProvider` for a
run's state (a :class:`~gmrules.engine.run.items.StepItems`, or anything with ``gmap``,
``params`` and ``plan``)::

    provider = derived_jacobian(state)
    jac = provider(x, v)          # StepJacobian: force (N, 3), dfdx, dfdv CSR (3N, 3N)

A call writes ``x`` and ``v`` into ``pos`` and ``vel`` (as the integrators' ``accel`` does;
they stay there) and runs the force items (the kept items before ``integrate``) for the
force, each after its derivative kernels, which so see the state the item sees
(:mod:`gmrules.engine.compile.backend_derivative`: forward-mode differentiation of its
scalar code, with respect to ``pos``, ``vel`` and the values earlier items computed), then
assembles their 3×3 blocks into CSR matrices, rows and columns vertex-major (index
``3 i + a``).  A rule that does not read ``pos`` (or ``vel``) contributes no block: gravity,
``force = vec3(gx, gy, gz) * mass``, has a zero Jacobian.

The force is the sum of the items' contributions in step order, and an ``=`` store into
``force`` replaces what the earlier ones wrote into its cells: the blocks of an earlier
contribution to a cell a later ``=`` overwrites are dropped.

Chains.  A force item may read a value an earlier one wrote (a deformation gradient stored
per tet, ``force`` itself): then each written float, vec3 or mat3 value V gets its own
Jacobian, item by item, J_V = Σ_W (∂V/∂W) J_W over the values W its rule reads (``pos``:
the identity for dfdx), plus the Jacobian V had before the item on the cells no ``=``
overwrites; the derivative kernels give each ∂V/∂W, with W of 1, 3 or 9 components.  This
path multiplies sparse matrices on each call; a step without chains (the usual one)
assembles every block straight into one matrix.

Sparsity.  The pattern (the distinct (written vertex, read vertex) pairs of every row) and
the map from every block entry of every row to its CSR data position are built once,
vectorised, and rebuilt only when the G-map's topology version changes (the kernels' own
gathered cell ids are rebuilt then too).  Assembly is one numba loop per derivative kernel
over that map (:func:`~gmrules.engine.compile.backend_derivative.scatter_add`): no Python
loop over rows or cells.

Back ends.  The derivative kernels are numba kernels generated from the IR whatever back
end runs the force rules: with ``--backend numpy`` the force comes from the numpy kernels
and its Jacobians from the same derivative kernels as with numba.

Not followed: a guarded rule's ``=`` (a :class:`~gmrules.engine.errors.SceneError` when the
provider is made); reductions of ``pos``/``vel`` and built-ins without a derivative are
check-time errors (:mod:`gmrules.rules.check_jacobian`).
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from gmrules.engine.compile.backend_derivative import (
    DerivativeProgram,
    NoDerivativeError,
    store_cells,
)
from gmrules.engine.errors import SceneError
from gmrules.engine.run.block_csr import BlockPattern, Blocks, assemble, block_pattern
from gmrules.engine.run.jacobian import StepJacobian
from gmrules.rules.ir import SIZES

if TYPE_CHECKING:
    from gmrules.engine.compile.kernels import Kernel
    from gmrules.engine.gmap import GMap
    from gmrules.engine.run.scheduler import Plan, PlanItem

__all__ = ["DerivedJacobian", "derived_jacobian"]

INPUTS = ("pos", "vel")
"""The embeddings the Jacobians are taken with respect to: dfdx, then dfdv."""

_FLOAT = ("float", "vec3", "mat3")


class RunState(Protocol):
    """What the provider needs of a run's state (:class:`~gmrules.engine.run.items.
    StepItems` has it)."""

    gmap: GMap
    params: dict[str, float]
    plan: Plan


@dataclass
class _Part:
    """One force item: its derivative kernels by (target, input), and the ops of its stores
    into each target, in order."""

    item: PlanItem
    kernel: Kernel
    programs: dict[tuple[str, str], DerivativeProgram]
    ops: dict[str, tuple[str, ...]]


class DerivedJacobian:
    """A :data:`~gmrules.engine.run.jacobian.JacobianProvider` from a run's force items (see
    the module's docstring).

    Args:
        state: the run's state: ``gmap``, ``params`` and ``plan`` (its ``force_items``).
        items: the force items, when they are not ``state.plan.force_items`` (``state``
            then needs no ``plan``).

    Attributes:
        chained: whether a force item reads a value an earlier one computed (the Jacobians
            then go through that value's own).
        builds: how many patterns were built so far (one per matrix, then again after each
            topology change).

    Raises:
        SceneError: a force item whose Jacobian cannot be derived (names the rule and why).
    """

    def __init__(self, state: RunState, items: Sequence[PlanItem] | None = None) -> None:
        self.state = state
        self.items = list(state.plan.force_items if items is None else items)
        self.chained = False
        reads = [_ir(i).reads for i in self.items]
        written: set[str] = set()
        self.parts = []
        for j, item in enumerate(self.items):
            needed = {"force"}.union(*reads[j + 1:])  # what the Jacobian of force goes through
            self.parts.append(self._part(item, written, needed))
            written |= set(self.parts[-1].ops)
        self.builds = 0
        self._patterns: dict[object, BlockPattern] = {}
        self._version: tuple[int, int] | None = None
        self._blocks: dict[tuple[int, str, str], np.ndarray] = {}

    def _part(self, item: PlanItem, written: set[str], needed: set[str]) -> _Part:
        """The derivative kernels of an item, given what the earlier items wrote and what
        the force or the later items read."""
        assert item.kernel is not None
        kernel = item.kernel.impl
        k = kernel.ir
        targets = [n for n, t, _ in k.embeddings
                   if t in _FLOAT and n in k.writes and n in needed and n not in INPUTS]
        ops = {n: tuple(w.op for w in k.stores if w.emb == n) for n in targets}
        if k.guard is not None and any("=" in o for o in ops.values()):
            raise SceneError(f"rule {item.name}: a guarded '=' has no derived Jacobian yet; "
                             "write with += under the guard")
        inputs = [n for n in (*INPUTS, *sorted(written)) if n in k.reads]
        self.chained = self.chained or any(n not in INPUTS for n in inputs)
        try:
            programs = {(t, w): DerivativeProgram(k, w, t) for t in targets for w in inputs}
        except NoDerivativeError as err:
            raise SceneError(str(err)) from None
        return _Part(item, kernel, programs, ops)

    # -------------------------------------------------------------- patterns

    def _count(self, name: str) -> int:
        return self.state.gmap.count_cells(self.state.gmap.embedding(name).orbit)

    def _pattern(self, key: object, make: Callable[[], BlockPattern]) -> BlockPattern:
        """A pattern, kept until the G-map or its topology changes."""
        gmap = self.state.gmap
        if self._version != (id(gmap), gmap.version):
            self._patterns.clear()
            self._version = (id(gmap), gmap.version)
        got = self._patterns.get(key)
        if got is None:
            got = self._patterns[key] = make()
            self.builds += 1
        return got

    def _direct(self, wrt: str) -> BlockPattern:
        """The pattern of d force/d ``wrt`` without chains: every (row, store, read cell)
        block of every item, less those a later ``=`` store overwrites."""
        gmap = self.state.gmap
        n = gmap.count_cells("vertex")
        overwrite = np.full(n, -1, dtype=np.int64)  # the last '=' store into each vertex
        firsts, seq = [], 0
        for part in self.parts:
            ops = part.ops.get("force", ())
            targets = store_cells(part.kernel.ir, "force", part.kernel.topology(gmap))
            firsts.append(seq)
            for s, op in enumerate(ops):
                if op == "=":
                    overwrite[targets[s]] = seq + s
            seq += len(ops)
        kernels = []
        for part, first in zip(self.parts, firsts, strict=True):
            prog = part.programs.get(("force", wrt))
            if prog is not None and prog.cells:
                kernels.append(_blocks(gmap, part, prog, overwrite, first))
        return block_pattern(n, n, 3, 3, kernels)

    def _local(self, part: _Part, prog: DerivativeProgram) -> BlockPattern:
        """The pattern of one item's d target/d input, less the blocks a later ``=`` store of
        the same item overwrites."""
        rows = self._count(prog.target)
        overwrite = self._overwritten(part, prog.target, rows)
        return block_pattern(rows, self._count(prog.wrt), *prog.sizes,
                             [_blocks(self.state.gmap, part, prog, overwrite, 0)])

    def _overwritten(self, part: _Part, target: str, rows: int) -> np.ndarray:
        """The last ``=`` store of the item into each cell of ``target`` (-1: none)."""
        out = np.full(rows, -1, dtype=np.int64)
        cells = store_cells(part.kernel.ir, target, part.kernel.topology(self.state.gmap))
        for s, op in enumerate(part.ops[target]):
            if op == "=":
                out[cells[s]] = s
        return out

    # --------------------------------------------------------------- calls

    def _evaluate(self, x: np.ndarray, v: np.ndarray, derive: bool) -> np.ndarray:
        """Write x, v (N, 3) into ``pos``/``vel`` and run the force items; with ``derive``,
        each item's derivative kernels first, on the state that item sees.  Returns the
        force (N, 3), N."""
        gmap, params = self.state.gmap, self.state.params
        gmap.set_values("pos", x)
        if "vel" in gmap.embeddings:  # a static scene may have none
            gmap.set_values("vel", v)
        for item, part in zip(self.items, self.parts, strict=True):
            if derive:
                for prog in part.programs.values():
                    if prog.cells:
                        key = (id(part), prog.target, prog.wrt)
                        self._blocks[key] = prog.run(part.kernel, gmap, params,
                                                     self._blocks.get(key))
            assert item.kernel is not None
            item.kernel.run(gmap, params)
        return np.array(gmap.values("force"), dtype=np.float64)

    def _got(self, part: _Part, prog: DerivativeProgram) -> np.ndarray:
        """The blocks the last :meth:`_evaluate` with ``derive`` computed."""
        return self._blocks[(id(part), prog.target, prog.wrt)]

    def _matrix(self, wrt: str) -> Any:
        if self.chained:
            return self._through_chains(wrt)
        pattern = self._pattern(("direct", wrt), lambda: self._direct(wrt))
        progs = [(p, p.programs[("force", wrt)]) for p in self.parts
                 if ("force", wrt) in p.programs and p.programs[("force", wrt)].cells]
        return assemble(pattern, [self._got(p, prog) for p, prog in progs])

    def _through_chains(self, wrt: str) -> Any:
        """d force/d ``wrt`` item by item: each written value's Jacobian is what its stores
        add (the local blocks times the Jacobians of the values they read) plus, on the
        cells no ``=`` store of the item overwrites, its Jacobian before the item."""
        import scipy.sparse as sp  # here: explicit runs never import scipy

        jac: dict[str, Any] = {}
        for part in self.parts:
            new = {}
            for target, ops in part.ops.items():
                terms = []
                for (t, w), prog in part.programs.items():
                    if t != target or not prog.cells or (w != wrt and w not in jac):
                        continue
                    pattern = self._pattern((id(part), t, w), lambda p=part, g=prog:
                                            self._local(p, g))
                    local = assemble(pattern, [self._got(part, prog)])
                    terms.append(local if w == wrt else local @ jac[w])
                old = jac.get(target)
                if old is not None and "=" in ops:
                    rows = self._count(target)
                    keep = np.repeat(self._overwritten(part, target, rows) < 0,
                                     _size(part, target)).astype(np.float64)
                    old = sp.diags(keep) @ old
                if old is not None:
                    terms.append(old)
                if terms:
                    new[target] = functools.reduce(operator.add, terms).tocsr()
            jac.update(new)
        size = 3 * self.state.gmap.count_cells("vertex")
        return jac.get("force", sp.csr_matrix((size, size)))

    def force(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Write x, v (N, 3) into ``pos``/``vel``, run the force items; the force (N, 3), N
        (what the integrators' ``accel`` computes, before dividing by the masses)."""
        return self._evaluate(x, v, False)

    def __call__(self, x: np.ndarray, v: np.ndarray) -> StepJacobian:
        """The force and its Jacobians at x (m), v (m/s), both (N, 3)."""
        force = self._evaluate(x, v, True)
        return StepJacobian(force, self._matrix("pos"), self._matrix("vel"))


def _ir(item: PlanItem) -> Any:
    """The IR an item's kernel runs."""
    assert item.kernel is not None
    return item.kernel.impl.ir


def _size(part: _Part, name: str) -> int:
    """Components of embedding ``name`` as the item's IR types it."""
    return SIZES[part.kernel.ir.emb_type(name)[0]]


def _blocks(gmap: GMap, part: _Part, prog: DerivativeProgram, overwrite: np.ndarray,
            first: int) -> Blocks:
    """Where a kernel's blocks go; a store (numbered from ``first``) is kept unless a later
    ``=`` store (``overwrite``, per target cell) writes the same cell."""
    targets, reads = prog.cell_ids(part.kernel.topology(gmap))
    s, kk = len(prog.stores), len(prog.cells)
    p = np.broadcast_to(targets.T[:, :, None], (targets.shape[1], s, kk))  # (n, S, K)
    q = np.broadcast_to(reads.T[:, None, :], p.shape)
    stores = np.arange(first, first + s)[None, :, None]
    return Blocks(p, q, stores >= overwrite[p])


def derived_jacobian(state: RunState) -> DerivedJacobian:
    """The derived-Jacobian provider of a run's state (see the module's docstring).

    Raises:
        SceneError: a force item whose Jacobian cannot be derived.
    """
    return DerivedJacobian(state)
