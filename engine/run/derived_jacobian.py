"""The step's force Jacobians, derived by the compiler from the force rules themselves.

:func:`derived_jacobian` gives a :data:`~gmrules.engine.run.jacobian.JacobianProvider` for a
run's state (a :class:`~gmrules.engine.run.items.StepItems`, or anything with ``gmap``,
``params`` and ``plan``)::

    provider = derived_jacobian(state)
    jac = provider(x, v)          # StepJacobian: force (N, 3), dfdx, dfdv CSR (3N, 3N)

A call writes ``x`` and ``v`` into ``pos`` and ``vel`` (as the integrators' ``accel`` does;
they stay there), runs the force items (the kept items before ``integrate``) for the force,
then each force item's derivative kernels (:mod:`gmrules.engine.compile.backend_derivative`:
forward-mode differentiation of its scalar code, with respect to ``pos`` and to ``vel``),
and assembles their 3×3 blocks into CSR matrices, rows and columns vertex-major (index
``3 i + a``).  A rule that does not read ``pos`` (or ``vel``) contributes no block: gravity,
``force = vec3(gx, gy, gz) * mass``, has a zero Jacobian.

The force is the sum of the items' contributions in step order, and an ``=`` store into
``force`` replaces what the earlier ones wrote into its cells: the blocks of an earlier
contribution to a cell a later ``=`` overwrites are dropped.

Sparsity.  The pattern (the distinct (written vertex, read vertex) pairs of every row) and
the map from every block entry of every row to its CSR data position are built once,
vectorised, and rebuilt only when the G-map's topology version changes (the kernels' own
gathered cell ids are rebuilt then too).  Assembly is one numba loop per derivative kernel
over that map (:func:`~gmrules.engine.compile.backend_derivative.scatter_add`): no Python
loop over rows or cells.

Back ends.  The derivative kernels are numba kernels generated from the IR whatever back
end runs the force rules: with ``--backend numpy`` the force comes from the numpy kernels
and its Jacobians from the same derivative kernels as with numba.

Not followed: an embedding that an earlier force item writes and a later one reads (a chain
through an intermediate value), and a guarded rule's ``=`` into ``force``; both are a
:class:`~gmrules.engine.errors.SceneError` when the provider is made.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from gmrules.engine.compile.backend_derivative import (
    DerivativeProgram,
    NoDerivativeError,
    scatter_add,
    store_cells,
)
from gmrules.engine.errors import SceneError
from gmrules.engine.run.jacobian import StepJacobian

if TYPE_CHECKING:
    from gmrules.engine.compile.kernels import Kernel
    from gmrules.engine.gmap import GMap
    from gmrules.engine.run.scheduler import Plan, PlanItem

__all__ = ["DerivedJacobian", "derived_jacobian"]

INPUTS = ("pos", "vel")
"""The embeddings the Jacobians are taken with respect to: dfdx, then dfdv."""


class RunState(Protocol):
    """What the provider needs of a run's state (:class:`~gmrules.engine.run.items.
    StepItems` has it)."""

    gmap: GMap
    params: dict[str, float]
    plan: Plan


@dataclass
class _Part:
    """One force item's derivative kernels and its stores into ``force``."""

    item: PlanItem
    kernel: Kernel
    programs: dict[str, DerivativeProgram]
    ops: tuple[str, ...]  # the op of each store into force, in order


@dataclass
class _Pattern:
    """The CSR pattern of one matrix and where every block entry lands in its data.

    ``where[j]`` (one int32 or int64 array per derivative kernel, in the kernel's flat block order
    (n, S, 3, K, 3)) is the data position of that entry, ``nnz`` for a dropped one.
    """

    version: tuple[int, int]  # (id of the G-map, its topology version)
    n: int
    indptr: np.ndarray
    indices: np.ndarray
    where: list[np.ndarray]

    @property
    def nnz(self) -> int:
        return int(self.indices.size)


class DerivedJacobian:
    """A :data:`~gmrules.engine.run.jacobian.JacobianProvider` from a run's force items (see
    the module's docstring).

    Args:
        state: the run's state: ``gmap``, ``params`` and ``plan`` (its ``force_items``).

    Attributes:
        builds: how many patterns were built so far (one per matrix, then one per matrix
            after each topology change).

    Raises:
        SceneError: a force item whose Jacobian cannot be derived (names the rule and why).
    """

    def __init__(self, state: RunState) -> None:
        self.state = state
        self.items = list(state.plan.force_items)
        self.parts = [self._part(i) for i in self.items if "force" in i.writes]
        self._chains()
        self._patterns: dict[str, _Pattern] = {}
        self.builds = 0  # patterns built: one per matrix, and again after a topology change
        self._blocks: dict[tuple[int, str], np.ndarray] = {}

    def _part(self, item: PlanItem) -> _Part:
        assert item.kernel is not None
        kernel = item.kernel.impl
        k = kernel.ir
        ops = tuple(w.op for w in k.stores if w.emb == "force")
        if "force" in k.reads:
            raise SceneError(f"rule {item.name} reads force, which the force items before "
                             "it write: the derived Jacobian does not follow it yet")
        if k.guard is not None and "=" in ops:
            raise SceneError(f"rule {item.name}: a guarded '=' into force has no derived "
                             "Jacobian yet; write force with += under the guard")
        try:
            programs = {wrt: DerivativeProgram(k, wrt) for wrt in INPUTS
                        if any(n == wrt for n, _, _ in k.embeddings)}
        except NoDerivativeError as err:
            raise SceneError(str(err)) from None
        return _Part(item, kernel, programs, ops)

    def _chains(self) -> None:
        """Refuse a force item that reads what an earlier one wrote, besides force."""
        written: dict[str, str] = {}
        for item in self.items:
            used = sorted((item.reads - {"force"}) & written.keys())
            if used:
                raise SceneError(f"rule {item.name} reads {used[0]}, which the force item "
                                 f"{written[used[0]]} writes: the derived Jacobian does not "
                                 "follow a value from one force item to another yet")
            for name in item.writes - {"force"}:
                written.setdefault(name, item.name)

    # -------------------------------------------------------------- pattern

    def _pattern(self, wrt: str) -> _Pattern:
        """The pattern of the Jacobian with respect to ``wrt``, rebuilt when the G-map or
        its topology changed: every (row, store, read cell) block, less those a later
        ``=`` store overwrites."""
        gmap = self.state.gmap
        got = self._patterns.get(wrt)
        if got is not None and got.version == (id(gmap), gmap.version):
            return got
        n = gmap.count_cells("vertex")
        overwrite = np.full(n, -1, dtype=np.int64)  # the last '=' store into each vertex
        seq = 0
        firsts: list[int] = []
        for part in self.parts:
            targets = store_cells(part.kernel.ir, "force", part.kernel.topology(gmap))
            firsts.append(seq)
            for s, op in enumerate(part.ops):
                if op == "=":
                    overwrite[targets[s]] = seq + s
            seq += len(part.ops)
        keys, keep = [], []
        for part, first in zip(self.parts, firsts, strict=True):
            prog = part.programs.get(wrt)
            if prog is None or not prog.cells:
                continue
            targets, reads = prog.cell_ids(part.kernel.topology(gmap))
            stores = np.arange(first, first + len(part.ops))[:, None, None]  # (S, 1, 1)
            p = np.broadcast_to(targets[:, None, :], (len(part.ops), len(prog.cells),
                                                      targets.shape[1]))
            q = np.broadcast_to(reads[None, :, :], p.shape)
            keys.append((p * n + q).transpose(2, 0, 1).ravel())  # (n, S, K)
            keep.append(np.broadcast_to(stores >= overwrite[p], p.shape)
                        .transpose(2, 0, 1).ravel())
        got = self._patterns[wrt] = self._build(wrt, n, keys, keep)
        return got

    def _build(self, wrt: str, n: int, keys: list[np.ndarray], keep: list[np.ndarray]
               ) -> _Pattern:
        """The CSR pattern of the kept (row, store, cell) blocks and their data positions."""
        self.builds += 1
        every = np.concatenate(keys) if keys else np.zeros(0, np.int64)
        kept = np.concatenate(keep) if keep else np.zeros(0, bool)
        blocks, inverse = np.unique(every[kept], return_inverse=True)
        bp, bq = blocks // max(n, 1), blocks % max(n, 1)
        per_row = np.bincount(bp, minlength=n)
        start = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(per_row, out=start[1:])
        rank = np.arange(blocks.size) - start[bp]
        indptr = np.zeros(3 * n + 1, dtype=np.int64)
        np.cumsum(np.repeat(3 * per_row, 3), out=indptr[1:])
        a = np.arange(3)
        # entry (block u, row a, column b) -> indptr[3 p_u + a] + 3 rank_u + b
        entry = (indptr[3 * bp[:, None] + a][:, :, None] + 3 * rank[:, None, None]
                 + a[None, None, :])  # (U, 3, 3)
        indices = np.empty(indptr[-1], dtype=np.int64)
        indices[entry.ravel()] = np.broadcast_to(3 * bq[:, None, None] + a[None, None, :],
                                                 entry.shape).ravel()
        nnz = int(indptr[-1])
        slot = np.full(every.size, -1, dtype=np.int64)
        slot[np.flatnonzero(kept)] = inverse.ravel()
        where, offset = [], 0
        for part in self.parts:
            prog = part.programs.get(wrt)
            if prog is None or not prog.cells:
                continue
            s, _, k, _ = prog.shape
            rows = part.kernel.topology(self.state.gmap).n
            u = slot[offset: offset + rows * s * k]  # (rows, S, K) flat
            offset += rows * s * k
            at = entry[np.maximum(u, 0)] if blocks.size else np.empty((u.size, 3, 3),
                                                                         np.int64)
            at[u < 0] = nnz
            blockpos = at.reshape(rows, s, k, 3, 3).transpose(0, 1, 3, 2, 4)
            where.append(blockpos)
        index = np.int32 if 3 * n < 2**31 and nnz < 2**31 else np.int64  # scipy's own choice
        where = [np.ascontiguousarray(w, dtype=index).ravel() for w in where]
        gmap = self.state.gmap
        return _Pattern((id(gmap), gmap.version), n, indptr.astype(index),
                        indices.astype(index), where)

    # --------------------------------------------------------------- calls

    def _matrix(self, wrt: str) -> Any:
        import scipy.sparse as sp  # here: explicit runs never import scipy

        pat = self._pattern(wrt)
        gmap, params = self.state.gmap, self.state.params
        data = np.zeros(pat.nnz + 1)
        j = 0
        for part in self.parts:
            prog = part.programs.get(wrt)
            if prog is None or not prog.cells:
                continue
            key = (id(part), wrt)
            blocks = prog.run(part.kernel, gmap, params, self._blocks.get(key))
            self._blocks[key] = blocks
            scatter_add(data, pat.where[j], blocks.reshape(-1))
            j += 1
        size = 3 * pat.n
        return sp.csr_matrix((data[:pat.nnz], pat.indices.copy(), pat.indptr.copy()),
                             shape=(size, size))

    def force(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Write x, v (N, 3) into ``pos``/``vel``, run the force items; the force (N, 3), N."""
        gmap = self.state.gmap
        gmap.set_values("pos", x)
        gmap.set_values("vel", v)
        for item in self.items:
            assert item.kernel is not None
            item.kernel.run(gmap, self.state.params)
        return np.array(gmap.values("force"), dtype=np.float64)

    def jacobians(self) -> tuple[Any, Any]:
        """(dfdx, dfdv), CSR (3N, 3N), at the G-map's current ``pos`` and ``vel``: the
        derivative kernels and the assembly, not the force."""
        return self._matrix("pos"), self._matrix("vel")

    def __call__(self, x: np.ndarray, v: np.ndarray) -> StepJacobian:
        """The force and its Jacobians at x (m), v (m/s), both (N, 3)."""
        force = self.force(x, v)
        return StepJacobian(force, *self.jacobians())


def derived_jacobian(state: RunState) -> DerivedJacobian:
    """The derived-Jacobian provider of a run's state (see the module's docstring).

    Raises:
        SceneError: a force item whose Jacobian cannot be derived.
    """
    return DerivedJacobian(state)
