"""Cell indexes: dart -> orbit id, computed for all darts at once.

An orbit type is a tuple of alpha indices, e.g. ``(0, 2)`` for an edge of a 2-G-map.  The
cell index of a type labels every alive dart with the id of its orbit.  Ids are dense
(``0..count-1``) and ordered by the smallest dart of each orbit, which is also the orbit's
representative dart.  Dead darts get ``-1``.

The labelling is a union-find over the alpha links of the type, compiled with numba
(cached on disk), so it costs O(darts × |type|) with no Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from gmrules.engine.gmap import numba_start

numba_start.start()  # before any numba function is loaded

__all__ = ["CellIndex", "compute_cell_index", "normalize_orbit"]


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
def _label_orbits(alpha: np.ndarray, alive: np.ndarray, orbit: np.ndarray, size: int):
    parent = np.arange(size, dtype=np.int32)
    for d in range(size):
        if not alive[d]:
            continue
        for k in range(orbit.shape[0]):
            e = alpha[orbit[k], d]
            if e == d:
                continue
            rd = _find(parent, d)
            re = _find(parent, e)
            if rd < re:  # the root is always the smallest dart of its set
                parent[re] = rd
            elif re < rd:
                parent[rd] = re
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
