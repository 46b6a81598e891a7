"""Grouping by cell with counting sorts, O(items + cells), no comparison sort of them all.

:func:`group_by_cell`: the same offsets and slots as ``np.argsort(targets, kind="stable")``
with a ``bincount`` (the slots of one cell ascending): after a topology change every kernel
that writes with ``+=`` groups its contributions again.  :func:`distinct_cells`: the same
CSR as ``np.unique`` of (orbit, cell) pairs: the cells inside each orbit, which the
reductions of a kernel gather again after a topology change; :func:`patch_distinct` the
same CSR from the one before a rewrite, counting again only the owners it changed.
"""

from __future__ import annotations

from collections.abc import Callable

import numba as nb
import numpy as np
from gmrules.engine.gmap import numba_start

numba_start.start()  # before any numba function is loaded

__all__ = ["distinct_cells", "group_by_cell", "patch_distinct"]


@nb.njit(cache=True)
def _group(targets: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Counting sort of the slots by target, slots of a negative target left out."""
    off = np.zeros(cells + 1, dtype=np.int64)
    for t in targets:
        if t >= 0:
            off[t + 1] += 1
    for c in range(cells):
        off[c + 1] += off[c]
    fill = off[:-1].copy()
    slots = np.empty(off[cells], dtype=np.int64)
    for s in range(targets.shape[0]):
        t = targets[s]
        if t >= 0:
            slots[fill[t]] = s
            fill[t] += 1
    return off, slots


def group_by_cell(targets: np.ndarray, cells: int, checked: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Slots grouped by target cell.

    Args:
        targets: int array (slots,), each slot's cell in ``0..cells-1``.
        cells: number of cells.
        checked: check the range (an O(slots) pass); False for cell ids of the G-map.

    Returns:
        ``(offsets int64 (cells+1,), slots int64 (slots,))``: the slots of cell ``c`` are
        ``slots[offsets[c]:offsets[c+1]]``, ascending.

    Raises:
        ValueError: a target outside ``0..cells-1``.
    """
    tgt = np.ascontiguousarray(targets, dtype=np.int64).ravel()
    if checked and tgt.size and (tgt.min() < 0 or tgt.max() >= cells):
        raise ValueError(f"a target cell outside 0..{cells - 1}")
    return _group(tgt, int(cells))


@nb.njit(cache=True)
def _distinct(owner: np.ndarray, cell: np.ndarray, owners: int, cells: int
              ) -> tuple[np.ndarray, np.ndarray]:
    start, order = _group(owner, owners)
    seen = np.full(cells, -1, dtype=np.int64)
    off = np.zeros(owners + 1, dtype=np.int64)
    out = np.empty(owner.shape[0], dtype=np.int64)
    m = 0
    for o in range(owners):
        first = m
        for k in range(start[o], start[o + 1]):
            c = cell[order[k]]
            if seen[c] != o:
                seen[c] = o
                out[m] = c
                m += 1
        if m - first <= SMALL:
            _insertion_sort(out, first, m)
        else:
            out[first:m].sort()
        off[o + 1] = m
    return off, out[:m].copy()


SMALL = 32
"""Runs up to this long are sorted by insertion: numba's ``sort`` costs about ten times
numpy's and dominates on the few cells of one orbit (a tet mesh's vertex → tets CSR,
720,000 darts: 12.6 ms with ``sort`` alone, 5.2 ms with insertion)."""


@nb.njit(cache=True)
def _insertion_sort(a: np.ndarray, lo: int, hi: int) -> None:
    """Sort ``a[lo:hi]`` in place, ascending."""
    for i in range(lo + 1, hi):
        x = a[i]
        j = i
        while j > lo and a[j - 1] > x:
            a[j] = a[j - 1]
            j -= 1
        a[j] = x


def distinct_cells(owner: np.ndarray, cell: np.ndarray, owners: int, cells: int,
                   checked: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The distinct cells of each owner.

    Args:
        owner: int array (items,), each item's owner in ``0..owners-1``, or negative: the
            item is left out (a dead dart's label).
        cell: int array (items,), each item's cell in ``0..cells-1`` (where its owner is
            not negative).
        owners, cells: how many there are.
        checked: check the ranges (an O(items) pass over both arrays); False for labels
            the caller knows are in range (two cell indexes of one G-map).

    Returns:
        ``(offsets int64 (owners+1,), cells int64 (pairs,))``: the distinct cells of owner
        ``o`` are ``cells[offsets[o]:offsets[o+1]]``, ascending.

    Raises:
        ValueError: an owner or a cell out of range, or arrays of different lengths.
    """
    own = np.ascontiguousarray(owner).ravel()
    got = np.ascontiguousarray(cell).ravel()
    if own.shape != got.shape:
        raise ValueError("owner and cell arrays of different lengths")
    if checked and own.size:
        live = own >= 0
        if own.max() >= owners or (live.any() and (got[live].min() < 0
                                                   or got[live].max() >= cells)):
            raise ValueError("an index outside 0..owners-1 or 0..cells-1")
    return _distinct(own, got, int(owners), int(cells))


@nb.njit(cache=True)
def _kept_owners(off: np.ndarray, cells: np.ndarray, remap_o: np.ndarray,
                 remap_e: np.ndarray, owners: int) -> np.ndarray:
    """For each new owner, its old id when it is an old owner kept with every cell inside
    it kept, else -1 (int64 (owners,))."""
    old = np.full(owners, -1, dtype=np.int64)
    for c in range(off.shape[0] - 1):
        new = remap_o[c + 1]
        if new < 0:
            continue
        ok = True
        for k in range(off[c], off[c + 1]):
            if remap_e[cells[k] + 1] < 0:
                ok = False
                break
        if ok:
            old[new] = c
    return old


@nb.njit(cache=True)
def _assemble(old: np.ndarray, off: np.ndarray, cells: np.ndarray, remap_e: np.ndarray,
              aff_off: np.ndarray, aff_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The new CSR: a kept owner's cells renumbered (the renumbering keeps their order),
    the others' (``old`` -1, in ascending order) from ``aff_off``/``aff_cells``."""
    owners = old.shape[0]
    noff = np.zeros(owners + 1, dtype=np.int64)
    a = 0
    for o in range(owners):
        c = old[o]
        if c >= 0:
            noff[o + 1] = noff[o] + off[c + 1] - off[c]
        else:
            noff[o + 1] = noff[o] + aff_off[a + 1] - aff_off[a]
            a += 1
    out = np.empty(noff[owners], dtype=np.int64)
    a = 0
    for o in range(owners):
        c = old[o]
        m = noff[o]
        if c >= 0:
            for k in range(off[c], off[c + 1]):
                out[m] = remap_e[cells[k] + 1]
                m += 1
        else:
            for k in range(aff_off[a], aff_off[a + 1]):
                out[m] = aff_cells[k]
                m += 1
            a += 1
    return noff, out


def patch_distinct(csr: tuple[np.ndarray, np.ndarray], remap_o: np.ndarray,
                   remap_e: np.ndarray, owners: int, cells: int,
                   recount: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`distinct_cells` after a rewrite, from the CSR before it: an owner kept with
    every cell inside it kept has the same cells, renumbered; the others are counted again.

    Args:
        csr: ``(offsets, cells)`` of :func:`distinct_cells` before the rewrite.
        remap_o, remap_e: int (old count + 1,) each: ``remap[c + 1]`` the new id of old
            owner (cell) ``c``, -1 when the rewrite changed it (:class:`~gmrules.engine.gmap.
            orbits.Relabel`; ``np.arange(-1, count)`` for an index the rewrite kept).
        owners, cells: how many there are now.
        recount: the distinct cells of some owners (ascending int64 ids), as ``(offsets,
            cells)`` over those owners in order.

    Returns:
        the CSR of :func:`distinct_cells` now, at O(owners + pairs) plus the recount.
    """
    off, got = csr
    old = _kept_owners(off, got, remap_o, remap_e, int(owners))
    aff_off, aff_cells = recount(np.flatnonzero(old < 0))
    return _assemble(old, off, got, remap_e, aff_off, aff_cells)
