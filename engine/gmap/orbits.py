"""Cell indexes: dart -> orbit id, computed for all darts at once.

An orbit type is a tuple of alpha indices, e.g. ``(0, 2)`` for an edge of a 2-G-map.  The
cell index of a type labels every alive dart with the id of its orbit.  Ids are dense
(``0..count-1``) and ordered by the smallest dart of each orbit, which is also the orbit's
representative dart.  Dead darts get ``-1``.

The labelling is a union-find over the alpha links of the type, compiled with numba
(cached on disk), so it costs O(darts × |type|) with no Python loop.  After a rewrite that
names the darts whose links changed, :func:`update_cell_index` gives the same index from the
one before: only the cells that hold a changed dart are labelled again, the others keep
their darts and representative and are only renumbered (one pass over the darts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from gmrules.engine.gmap import numba_start

numba_start.start()  # before any numba function is loaded

__all__ = ["CellIndex", "compute_cell_index", "normalize_orbit", "update_cell_index"]


def normalize_orbit(orbit: tuple[int, ...] | list[int], dim: int) -> tuple[int, ...]:
    """Sorted, duplicate-free orbit type, checked against the dimension.

    Raises:
        ValueError: if an alpha index is outside ``0..dim``.
    """
    out = tuple(sorted({int(a) for a in orbit}))
    for a in out:
        if not 0 <= a <= dim:
            raise ValueError(f"alpha a{a} does not exist in a {dim}-G-map (a0..a{dim})")
    return out


@dataclass(frozen=True)
class CellIndex:
    """The cells of one orbit type at one topology version.

    Attributes:
        orbit: the orbit type (sorted alpha indices).
        labels: int32 array (capacity,), dart -> cell id, ``-1`` for dead darts.
        reps: int32 array (count,), the smallest dart of each cell (its representative).
        version: the G-map topology version this index was computed at.
    """

    orbit: tuple[int, ...]
    labels: np.ndarray
    reps: np.ndarray
    version: int

    @property
    def count(self) -> int:
        """Number of cells."""
        return int(self.reps.shape[0])

    def sizes(self) -> np.ndarray:
        """Darts per cell, int64 array (count,)."""
        alive = self.labels >= 0
        return np.bincount(self.labels[alive], minlength=self.count)

    def csr(self) -> tuple[np.ndarray, np.ndarray]:
        """Darts grouped by cell: ``(offsets (count+1,), darts (n_alive,))``.

        The darts of cell ``c`` are ``darts[offsets[c]:offsets[c+1]]``, ascending.
        """
        alive = np.flatnonzero(self.labels >= 0)
        order = np.argsort(self.labels[alive], kind="stable")
        darts = alive[order].astype(np.int32)
        offsets = np.zeros(self.count + 1, dtype=np.int64)
        np.cumsum(self.sizes(), out=offsets[1:])
        return offsets, darts


@nb.njit(cache=True)
def _find(parent: np.ndarray, x: int) -> int:
    root = x
    while parent[root] != root:
        root = parent[root]
    while parent[x] != root:  # path compression
        nxt = parent[x]
        parent[x] = root
        x = nxt
    return root


@nb.njit(cache=True)
def _union(parent: np.ndarray, d: int, e: int) -> None:
    """Join the sets of darts d and e; the root is always the smallest dart of its set."""
    rd = _find(parent, d)
    re = _find(parent, e)
    if rd < re:
        parent[re] = rd
    elif re < rd:
        parent[rd] = re


@nb.njit(cache=True)
def _label_orbits(alpha: np.ndarray, alive: np.ndarray, orbit: np.ndarray, size: int):
    parent = np.arange(size, dtype=np.int32)
    for d in range(size):
        if not alive[d]:
            continue
        for k in range(orbit.shape[0]):
            e = alpha[orbit[k], d]
            if e == d:
                continue
            _union(parent, d, e)
    labels = np.full(alpha.shape[1], -1, dtype=np.int32)
    count = 0
    for d in range(size):
        if alive[d] and parent[d] == d:
            labels[d] = count
            count += 1
    reps = np.empty(count, dtype=np.int32)
    for d in range(size):
        if alive[d]:
            r = _find(parent, d)
            labels[d] = labels[r]
            if r == d:
                reps[labels[d]] = d
    return labels, reps


def compute_cell_index(
    alpha: np.ndarray, alive: np.ndarray, size: int, orbit: tuple[int, ...], version: int
) -> CellIndex:
    """Label the orbits of type ``orbit``.

    Args:
        alpha: int32 (n+1, capacity) involutions.
        alive: bool (capacity,) alive mask.
        size: high-water mark: darts ``>= size`` are never alive.
        orbit: sorted alpha indices.
        version: topology version stored in the result.
    """
    orb = np.asarray(orbit, dtype=np.int64)
    labels, reps = _label_orbits(alpha, alive, orb, size)
    return CellIndex(orbit=orbit, labels=labels, reps=reps, version=version)


@nb.njit(cache=True)
def _relabel_changed(alpha: np.ndarray, alive: np.ndarray, orbit: np.ndarray, size: int,
                     old_labels: np.ndarray, old_reps: np.ndarray, changed: np.ndarray):
    """:func:`_label_orbits` from the labels before a change: the cells holding a dart of
    ``changed`` (and new darts) are labelled again, the others keep their darts and only
    get their new ids.  Returns ``ok = False`` when a link leaves the re-labelled darts or
    a removed dart's cell is kept (``changed`` misses a dart)."""
    n_old = old_labels.shape[0]
    n_cells = old_reps.shape[0]
    labels = np.full(alpha.shape[1], -1, dtype=np.int32)
    hit = np.zeros(n_cells + 1, dtype=np.bool_)  # the last slot: darts without a cell
    hit[n_cells] = True
    for x in changed:
        if x < n_old and old_labels[x] >= 0:
            hit[old_labels[x]] = True
    redo = np.zeros(size, dtype=np.bool_)
    todo = np.empty(size, dtype=np.int32)
    m = 0
    for d in range(size):
        lab = old_labels[d] if d < n_old else -1
        if alive[d]:
            if hit[lab]:
                redo[d] = True
                todo[m] = d
                m += 1
        elif lab >= 0 and not hit[lab]:
            return labels, old_reps, False
    parent = np.empty(size, dtype=np.int32)
    for k in range(m):
        parent[todo[k]] = todo[k]
    for k in range(m):
        d = todo[k]
        for j in range(orbit.shape[0]):
            e = alpha[orbit[j], d]
            if e == d:
                continue
            if not redo[e]:
                return labels, old_reps, False
            _union(parent, d, e)
    # ids in the order of representatives: kept cells' and new roots', merged
    remap = np.full(n_cells + 1, -1, dtype=np.int32)
    reps = np.empty(n_cells + m, dtype=np.int32)
    count = 0
    c = 0
    for k in range(m + 1):
        root = todo[k] if k < m else size
        if k < m and parent[root] != root:
            continue
        while c < n_cells and old_reps[c] < root:
            if not hit[c]:
                remap[c] = count
                reps[count] = old_reps[c]
                count += 1
            c += 1
        if k < m:
            labels[root] = count
            reps[count] = root
            count += 1
    for k in range(m):
        d = todo[k]
        labels[d] = labels[_find(parent, d)]
    for d in range(min(size, n_old)):
        if alive[d] and not redo[d]:
            labels[d] = remap[old_labels[d]]
    return labels, reps[:count].copy(), True


def update_cell_index(alpha: np.ndarray, alive: np.ndarray, size: int, old: CellIndex,
                      changed: np.ndarray, version: int) -> CellIndex | None:
    """The cell index after a change of the links of ``changed`` darts, from ``old``: equal
    to :func:`compute_cell_index` (ids, labels and representatives), cost one pass over the
    darts plus the union-find of the cells that hold a changed dart.

    Args:
        alpha, alive, size: as in :func:`compute_cell_index`, after the change.
        old: the index before it (of the same orbit type).
        changed: int array of every dart whose links changed, created or removed.
        version: topology version stored in the result.

    Returns:
        the index, or None when a link leaves the re-labelled cells (``changed`` was not
        complete: the caller computes the index from scratch).
    """
    orb = np.asarray(old.orbit, dtype=np.int64)
    labels, reps, ok = _relabel_changed(alpha, alive, orb, size, old.labels, old.reps,
                                        np.asarray(changed, dtype=np.int64).ravel())
    if not ok:
        return None
    return CellIndex(orbit=old.orbit, labels=labels, reps=reps, version=version)
