"""Cell indexes: dart -> orbit id, computed for all darts at once.

An orbit type is a tuple of alpha indices, e.g. ``(0, 2)`` for an edge of a 2-G-map.  The
cell index of a type labels every alive dart with the id of its orbit.  Ids are dense
(``0..count-1``) and ordered by the smallest dart of each orbit, which is also the orbit's
representative dart.  Dead darts get ``-1``.

The labelling is a union-find over the alpha links of the type, compiled with numba
(cached on disk), so it costs O(darts × |type|) with no Python loop.  After a rewrite that
names the darts whose links changed, :func:`update_cell_index` gives the same index from the
one before: only the cells that hold a changed dart are labelled again (walked from the
changed darts), the others keep their darts and representative and are only renumbered: the
labels below the smallest dart of the first cell whose id moves are copied, those above it
mapped through the old cell → new id table, and one more pass checks them against the alive
darts.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numba as nb
import numpy as np
from gmrules.engine.gmap import numba_start

numba_start.start()  # before any numba function is loaded

__all__ = [
    "CellIndex",
    "Relabel",
    "closure",
    "compute_cell_index",
    "grow",
    "normalize_orbit",
    "update_cell_index",
]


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


_SERIALS = itertools.count()


@dataclass(frozen=True)
class Relabel:
    """How an index was updated from the one before a rewrite (:func:`update_cell_index`):
    what lets arrays over the old cells be patched instead of gathered again.

    Attributes:
        source: the old index's :attr:`CellIndex.serial`.
        remap: int32 (old cells + 1,): ``remap[c + 1]`` the new id of old cell ``c``, -1
            when the rewrite changed it (its darts are in walked cells now).
        walked: int32 (k,): the new ids of the cells labelled again (every new id that is
            no old cell's).
    """

    source: int
    remap: np.ndarray
    walked: np.ndarray


@dataclass(frozen=True)
class CellIndex:
    """The cells of one orbit type at one topology version.

    Attributes:
        orbit: the orbit type (sorted alpha indices).
        labels: int32 array (capacity,), dart -> cell id, ``-1`` for dead darts.
        reps: int32 array (count,), the smallest dart of each cell (its representative).
        version: the G-map topology version this index was computed at.
        since: how it was updated from an older index, or None (computed from scratch, or
            the same cells as an older index: the same labels array).
        serial: names its labels array, unique in the process (an index kept through a
            rewrite keeps it): what arrays gathered from the labels are kept by.
    """

    orbit: tuple[int, ...]
    labels: np.ndarray
    reps: np.ndarray
    version: int
    since: Relabel | None = field(default=None, compare=False, repr=False)
    serial: int = field(default_factory=lambda: next(_SERIALS), compare=False, repr=False)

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


@nb.njit(cache=True, nogil=True)
def grow(alpha: np.ndarray, orbit: np.ndarray, queue: np.ndarray, seen: np.ndarray,
         n: int) -> int:
    """Breadth-first closure in place: ``queue[:n]`` holds darts marked in ``seen``; every
    dart reachable from them through ``orbit``'s alphas and not marked yet is marked and
    appended, in the order reached.  Returns the new length of the queue."""
    k = 0
    while k < n:
        d = queue[k]
        k += 1
        for j in range(orbit.shape[0]):
            e = alpha[orbit[j], d]
            if not seen[e]:
                seen[e] = True
                queue[n] = e
                n += 1
    return n


@nb.njit(cache=True, nogil=True)
def _closure_walk(alpha: np.ndarray, seeds: np.ndarray, orbit: np.ndarray, size: int
             ) -> np.ndarray:
    """Breadth-first closure of ``seeds`` under ``orbit``'s alphas (each dart once, in
    the order reached; numba's sort costs ten times numpy's, so none here)."""
    seen = np.zeros(size, dtype=np.bool_)
    queue = np.empty(size, dtype=np.int64)
    n = 0
    for s in seeds:
        if not seen[s]:
            seen[s] = True
            queue[n] = s
            n += 1
    return queue[:grow(alpha, orbit, queue, seen, n)].copy()


def closure(alpha: np.ndarray, seeds: np.ndarray, orbit: tuple[int, ...], size: int
            ) -> np.ndarray:
    """Every dart reachable from ``seeds`` (alive darts, int array) through the alphas
    ``orbit`` of ``alpha`` (int (n+1, capacity); darts ``< size``): int64, each once, in
    the order reached (a compiled walk: its cost is the darts reached, plus zeroing a mask
    of ``size`` bytes)."""
    flat = np.asarray(seeds, dtype=np.int64).ravel()
    if flat.size == 0:
        return flat
    return _closure_walk(alpha, flat, np.asarray(orbit, dtype=np.int64), size)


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
def _reach(alpha: np.ndarray, alive: np.ndarray, orbit: np.ndarray, size: int,
           changed: np.ndarray, seen: np.ndarray):
    """The new cells that hold an alive dart of ``changed``, walked through the links of
    ``orbit`` (``seen``: bool (capacity,), False for the darts not walked yet; set for the
    walked ones).  Returns ``(darts, m, starts, mins, k)``: ``darts[starts[i]:starts[i +
    1]]`` the darts of walked cell ``i < k`` (``m`` in all), ``mins[i]`` its smallest dart;
    ``m = -1`` when a link leads to a dead dart."""
    darts = np.empty(size, dtype=np.int32)
    mins = np.empty(changed.shape[0], dtype=np.int32)
    starts = np.empty(changed.shape[0] + 1, dtype=np.int64)
    m = 0
    k = 0
    for x in changed:
        if x < 0 or x >= size or not alive[x] or seen[x]:
            continue
        seen[x] = True
        starts[k] = m
        darts[m] = x
        j = m
        m += 1
        low = x
        while j < m:
            d = darts[j]
            j += 1
            low = min(low, d)
            for t in range(orbit.shape[0]):
                e = alpha[orbit[t], d]
                if not seen[e]:
                    if not alive[e]:
                        return darts, -1, starts, mins, k
                    seen[e] = True
                    darts[m] = e
                    m += 1
        mins[k] = low
        k += 1
    starts[k] = m
    return darts, m, starts, mins, k


@nb.njit(cache=True)
def _new_ids(old_reps: np.ndarray, hit: np.ndarray, first: int, mins: np.ndarray):
    """Cell ids in the order of representatives: the kept old cells (``hit`` False) keep
    theirs, the walked cells have the smallest darts ``mins``; merged.  Cells before
    ``first`` (no hit cell, no walked one's smallest dart below its representative) keep
    their ids.  Returns ``(remap, walked, reps)``: ``remap[c + 1]`` the new id of old cell
    ``c`` (-1 if hit; ``remap[0]`` = -1 for darts without a cell), ``walked[k]`` that of
    walked cell ``k``."""
    n_cells = old_reps.shape[0]
    order = np.argsort(mins)
    remap = np.empty(n_cells + 1, dtype=np.int32)
    remap[0] = -1
    walked = np.empty(mins.shape[0], dtype=np.int32)
    reps = np.empty(n_cells + mins.shape[0], dtype=np.int32)
    for c in range(first):
        remap[c + 1] = c
        reps[c] = old_reps[c]
    count = first
    c = first
    for q in range(mins.shape[0] + 1):
        root = mins[order[q]] if q < mins.shape[0] else np.iinfo(np.int32).max
        while c < n_cells and old_reps[c] < root:
            if hit[c]:
                remap[c + 1] = -1
            else:
                remap[c + 1] = count
                reps[count] = old_reps[c]
                count += 1
            c += 1
        if q < mins.shape[0]:
            walked[order[q]] = count
            reps[count] = root
            count += 1
    return remap, walked, reps[:count].copy()


@nb.njit(cache=True)
def _hit_cells(old_labels: np.ndarray, n_cells: int, changed: np.ndarray, darts: np.ndarray,
               m: int):
    """The old cells of ``changed`` darts (bool (n_cells,)) and the first of them
    (``n_cells`` if none); ``ok`` False when a walked dart (``darts[:m]``) had another old
    cell (the walk left the cells of the changed darts)."""
    n_old = old_labels.shape[0]
    hit = np.zeros(n_cells, dtype=np.bool_)
    first = n_cells
    for x in changed:
        if 0 <= x < n_old and old_labels[x] >= 0:
            hit[old_labels[x]] = True
            first = min(first, old_labels[x])
    for j in range(m):
        d = darts[j]
        if d < n_old and old_labels[d] >= 0 and not hit[old_labels[d]]:
            return hit, first, False
    return hit, first, True


@nb.njit(cache=True)
def _relabel_changed(alpha: np.ndarray, alive: np.ndarray, orbit: np.ndarray, size: int,
                     old_labels: np.ndarray, old_reps: np.ndarray, changed: np.ndarray,
                     seen: np.ndarray):
    """:func:`_label_orbits` from the labels before a change: the cells holding an alive
    dart of ``changed`` are walked, the others keep their darts and only get their new
    ids.  Returns ``(labels, reps, remap, walked, ok)`` (``remap`` and ``walked`` as in
    :class:`Relabel`), ``ok = False`` when ``changed`` misses a dart: a walk that enters an old
    cell without a changed dart, an alive dart without a label (an old cell partly walked,
    a new dart not reached) or a dead one with a label (a removed dart's cell kept).
    ``seen``: bool (capacity,) all False, the walk's marks (numpy's zeros cost no pass)."""
    n_old = old_labels.shape[0]
    n_cells = old_reps.shape[0]
    labels = np.empty(alpha.shape[1], dtype=np.int32)
    labels[size:] = -1
    none = np.zeros(0, dtype=np.int32)
    darts, m, starts, mins, k = _reach(alpha, alive, orbit, size, changed, seen)
    if m < 0:
        return labels, old_reps, none, none, False
    hit, first, ok = _hit_cells(old_labels, n_cells, changed, darts, m)
    if not ok:
        return labels, old_reps, none, none, False
    mins = mins[:k]
    if k:  # the cells whose representative is above a walked cell's smallest dart move
        first = min(first, np.searchsorted(old_reps, mins.min()))
    remap, walked, reps = _new_ids(old_reps, hit, first, mins)
    n = min(size, n_old)
    # a dart below the first moved cell's representative is in a cell before it
    low = min(n, old_reps[first]) if first < n_cells else n
    if k:
        low = min(low, mins.min())
    for d in range(low):
        labels[d] = old_labels[d]
    for d in range(low, n):
        labels[d] = remap[old_labels[d] + 1]
    for d in range(n, size):
        labels[d] = -1
    cell = 0
    for j in range(m):
        while j >= starts[cell + 1]:
            cell += 1
        labels[darts[j]] = walked[cell]
    # alive darts without a cell and dead ones with one: a pass of its own (inside the
    # copy or the renumbering it would keep them from vectorising)
    bad = 0
    for d in range(size):
        bad += np.int32(alive[d]) ^ np.int32(labels[d] >= 0)
    return labels, reps, remap, walked, bad == 0


def update_cell_index(alpha: np.ndarray, alive: np.ndarray, size: int, old: CellIndex,
                      changed: np.ndarray, version: int) -> CellIndex | None:
    """The cell index after a change of the links of ``changed`` darts, from ``old``: equal
    to :func:`compute_cell_index` (ids, labels and representatives), cost a copy and a
    check of the labels, their renumbering above the first cell whose id moves, and a walk
    of the cells that hold a changed dart.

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
    labels, reps, remap, walked, ok = _relabel_changed(
        alpha, alive, orb, size, old.labels, old.reps,
        np.asarray(changed, dtype=np.int64).ravel(), np.zeros(alpha.shape[1], dtype=bool))
    if not ok:
        return None
    return CellIndex(orbit=old.orbit, labels=labels, reps=reps, version=version,
                     since=Relabel(old.serial, remap, walked))
