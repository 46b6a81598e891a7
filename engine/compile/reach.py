"""Which rows of a kernel reach given darts, found from the darts (cost: the darts, not the
mesh).

After a rewrite only a few darts are dirty; the rows that read them are found by walking
back from those darts instead of testing every row:

- a row's **own orbit** holds the dart: the row is the dart's cell of the kernel's orbit
  type;
- a row's **path** ends at the dart: the alphas of a path are involutions, so walking them
  backwards from the dart gives the dart the path starts from, which is the row's dart
  when it is the representative of its cell (rows start at their cell's representative,
  :class:`~gmrules.engine.compile.kernels.Topology`);
- a row **reduces** over an orbit at a path (``sum(c.<a0,a1>.x)``) whose cell holds the
  dart: the darts of those cells (:func:`orbit_closure`) are walked back as above.

Every function here is vectorised or numba; none scans the whole G-map.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.orbits import closure

__all__ = ["cell_darts", "orbit_closure", "rows_ending_at", "rows_holding"]


def orbit_closure(gmap: GMap, darts: np.ndarray, orbit: Iterable[int]) -> np.ndarray:
    """Every dart of the orbits of type ``orbit`` through ``darts`` (alive darts, int
    array), int64, each once, in no particular order."""
    return closure(gmap.alphas, np.asarray(darts, dtype=np.int64), tuple(orbit), gmap.size)


def cell_darts(gmap: GMap, orbit: Iterable[int] | str, cells: np.ndarray) -> np.ndarray:
    """Every dart of the cells ``cells`` (ids, int array, repeats allowed) of orbit type
    ``orbit`` (alpha indices or a cell name), int64, each once, in no particular order."""
    key = gmap.orbit_type(orbit)
    return orbit_closure(gmap, gmap.cell_index(key).reps[cells], key)


def rows_holding(gmap: GMap, orbit: tuple[int, ...], darts: np.ndarray) -> np.ndarray:
    """The cells of type ``orbit`` (the rows of a kernel over it) holding one of ``darts``
    (alive darts, int array): int64 cell ids, with repeats."""
    return gmap.cell_index(orbit).labels[darts].astype(np.int64)


def rows_ending_at(gmap: GMap, orbit: tuple[int, ...], alphas: tuple[int, ...],
                   darts: np.ndarray) -> np.ndarray:
    """The rows over ``orbit`` whose path ``alphas`` (from the row's representative dart)
    ends at one of ``darts`` (alive darts, int array): int64 cell ids, with repeats."""
    start = np.asarray(darts, dtype=np.int64)
    alpha = gmap.alphas
    for a in reversed(alphas):
        start = alpha[a, start]
    index = gmap.cell_index(orbit)
    rows = index.labels[start].astype(np.int64)
    return rows[index.reps[rows] == start]
