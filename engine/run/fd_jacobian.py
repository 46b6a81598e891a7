"""A finite-difference :data:`~gmrules.engine.run.jacobian.JacobianProvider`: colored central
differences of the step's force items.

The pattern comes from the mesh: two vertices interact when some row of some force item
reaches both (the vertices of the darts of every path of the rule, and of the cells inside
its orbit reductions), so ∂f_i/∂x_j can be nonzero only where the row-sharing adjacency A
has an entry.  Columns j, j' can be perturbed together when no vertex i interacts with both:
a coloring of A² (a distance-2 coloring of A, Jones–Plassmann with random priorities and the
smallest free color, vectorised by rounds).  Each color c and component a then costs two
force evaluations, f(x ± h e_{c,a}), and (f⁺ − f⁻)/(2h) at vertex i is ∂f_i/∂x_{j,a} for the
one j of color c next to i (Curtis, Powell & Reid 1974; Coleman & Moré 1983).  The step is
h = ε^(1/3) (1 + max |x|) (rounding ε/h and truncation h² balance).  Derivatives with
respect to ``vel`` are taken only when a force item reads ``vel`` (else ∂f/∂v = 0).

This is the reference implementation; the compiler-derived provider (forward-mode
differentiation of the rules) replaces it in :func:`gmrules.engine.run.solve.provider_for`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from gmrules.engine.compile.kernels import Kernel
from gmrules.engine.gmap import GMap
from gmrules.engine.run.jacobian import StepJacobian
from gmrules.rules import ir

if TYPE_CHECKING:  # scipy costs ~0.2 s at start-up
    import scipy.sparse as sp

__all__ = ["FDJacobian", "color_distance2", "vertex_pattern"]

Force = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _reductions(node: Any) -> Iterator[ir.Reduce]:
    """Every :class:`~gmrules.rules.ir.Reduce` inside an IR node (a walk of its fields)."""
    if isinstance(node, ir.Reduce):
        yield node
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        for f in dataclasses.fields(node):
            yield from _reductions(getattr(node, f.name))
    elif isinstance(node, tuple | list):
        for item in node:
            yield from _reductions(item)


def _row_vertices(gmap: GMap, kernel: Kernel) -> tuple[np.ndarray, np.ndarray]:
    """(row, vertex) pairs of one kernel, int64: the vertices each row reaches."""
    topo = kernel.topology(gmap)
    labels = gmap.cell_index(gmap.orbit_type("vertex")).labels
    rows = np.arange(topo.n, dtype=np.int64)
    pairs_r = [rows for _ in topo.darts]
    pairs_v = [labels[d].astype(np.int64) for d in topo.darts]
    vertex = tuple(gmap.orbit_type("vertex"))
    for red in {(r.path, r.orbit) for r in _reductions(kernel.ir)}:
        off, cells = topo.red(red[1], vertex)
        owner = topo.cid(red[0], red[1])
        counts = off[owner + 1] - off[owner]
        starts = np.repeat(off[owner], counts)
        within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        pairs_r.append(np.repeat(rows, counts))
        pairs_v.append(cells[starts + within])
    return np.concatenate(pairs_r), np.concatenate(pairs_v)


def vertex_pattern(gmap: GMap, kernels: Sequence[Kernel]) -> sp.csr_matrix:
    """The row-sharing adjacency A (N, N) of the vertices (bool CSR, diagonal included):
    A_ij when a row of some kernel reaches vertices i and j."""
    import scipy.sparse as sp

    n = gmap.count_cells("vertex")
    blocks = []
    for kernel in kernels:
        r, v = _row_vertices(gmap, kernel)
        ok = v >= 0
        blocks.append(sp.csr_matrix((np.ones(int(ok.sum())), (r[ok], v[ok])),
                                    shape=(int(r.max(initial=-1)) + 1, n)))
    a = sp.identity(n, format="csr")
    for b in blocks:
        b.data[:] = 1.0
        a = a + (b.T @ b)
    a = a.tocsr()
    a.data[:] = 1.0
    return a.astype(bool)


def _mex(owner: np.ndarray, used: np.ndarray, n: int) -> np.ndarray:
    """For each of ``n`` owners, the smallest color ≥ 0 not in its ``used`` (pairs)."""
    out = np.zeros(n, dtype=np.int64)
    if owner.size == 0:
        return out
    key = np.unique(owner * (used.max() + 2) + used)
    o, c = key // (used.max() + 2), key % (used.max() + 2)
    first = np.flatnonzero(np.r_[True, o[1:] != o[:-1]])
    size = np.diff(np.r_[first, o.size])
    rank = np.arange(o.size) - np.repeat(first, size)
    gap = np.where(c != rank, rank, np.repeat(size, size))
    out[o[first]] = np.minimum.reduceat(gap, first)
    return out


def color_distance2(adjacency: sp.csr_matrix, seed: int = 0) -> np.ndarray:
    """Colors (N,) int64 such that two vertices within distance 2 of each other in
    ``adjacency`` differ (a proper coloring of A²), by Jones–Plassmann rounds."""
    a2 = (adjacency.astype(np.float64) @ adjacency.astype(np.float64)).tocoo()
    n = adjacency.shape[0]
    keep = a2.row != a2.col
    i, j = a2.row[keep].astype(np.int64), a2.col[keep].astype(np.int64)
    prio = np.random.default_rng(seed).permutation(n)
    color = np.full(n, -1, dtype=np.int64)
    while i.size or (color < 0).any():
        unc = color < 0
        beaten = unc[j] & (prio[j] > prio[i])  # every i here is uncolored
        pick = unc.copy()
        pick[i[beaten]] = False
        e = pick[i] & ~unc[j]
        mex = _mex(i[e], color[j[e]], n)
        color[pick] = mex[pick]
        keep = ~pick[i]  # edges of the vertices still to color
        i, j = i[keep], j[keep]
    return color


class FDJacobian:
    """``provider(x, v) -> StepJacobian`` by colored central differences of ``force``.

    Args:
        force: ``force(x, v)`` -> (N, 3) N: runs the step's force items at that state.
        pattern: the row-sharing adjacency (:func:`vertex_pattern`), (N, N).
        reads_vel: whether the forces depend on ``vel`` (else ∂f/∂v is 0).

    Attributes:
        colors: (N,) the color of each vertex; :attr:`n_colors` of them.
        evaluations: force evaluations so far.
    """

    def __init__(self, force: Force, pattern: sp.csr_matrix, reads_vel: bool = True) -> None:
        self.force = force
        self.reads_vel = reads_vel
        self.colors = color_distance2(pattern)
        self.n_colors = int(self.colors.max(initial=-1)) + 1
        self.pattern = pattern.tocsr()
        self.pattern.sort_indices()
        rows = np.repeat(np.arange(pattern.shape[0]), np.diff(self.pattern.indptr))
        self._i, self._j = rows, self.pattern.indices.astype(np.int64)
        self._by_color = [np.flatnonzero(self.colors[self._j] == c)
                          for c in range(self.n_colors)]
        self._members = [np.flatnonzero(self.colors == c) for c in range(self.n_colors)]
        self.evaluations = 0

    def _eval(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        self.evaluations += 1
        return np.array(self.force(x, v), dtype=np.float64)

    def _derivative(self, x: np.ndarray, v: np.ndarray, wrt_vel: bool) -> sp.csr_matrix:
        import scipy.sparse as sp

        base = v if wrt_vel else x
        h = np.finfo(np.float64).eps ** (1 / 3) * (1.0 + float(np.max(np.abs(base),
                                                                       initial=0.0)))
        blocks = np.zeros((self._j.size, 3, 3))  # [entry, b (force), a (perturbed)]
        for c in range(self.n_colors):
            members, entries = self._members[c], self._by_color[c]
            for a in range(3):
                up, down = base.copy(), base.copy()
                up[members, a] += h
                down[members, a] -= h
                f_up = self._eval(x, up) if wrt_vel else self._eval(up, v)
                f_down = self._eval(x, down) if wrt_vel else self._eval(down, v)
                blocks[entries, :, a] = (f_up - f_down)[self._i[entries]] / (2.0 * h)
        n = self.pattern.shape[0]
        return sp.bsr_matrix((blocks, self._j, self.pattern.indptr),
                             shape=(3 * n, 3 * n)).tocsr()

    def __call__(self, x: np.ndarray, v: np.ndarray) -> StepJacobian:
        import scipy.sparse as sp

        x = np.asarray(x, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        dfdx = self._derivative(x, v, wrt_vel=False)
        dfdv = self._derivative(x, v, wrt_vel=True) if self.reads_vel else \
            sp.csr_matrix((x.size, x.size))
        force = self._eval(x, v)
        return StepJacobian(force, dfdx, dfdv)
