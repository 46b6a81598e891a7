"""The gathered topology of a kernel: what only changes with the G-map's topology.

A :class:`Topology` holds, for every row of a kernel (one per cell of its orbit type, at
the cell's representative dart), the darts of its paths, the cell ids of those darts for
each orbit type read, the orbit -> cell CSRs of reductions and the cell -> contribution
CSRs of ``+=``-style writes, gathered lazily once per topology version
(:class:`~gmrules.engine.compile.kernels.Kernel` keeps one).  A :class:`RowsTopology` holds
the same arrays gathered at some rows only: the re-run of a few rows after a rewrite
(:mod:`.dirty`) costs those rows, not the mesh.
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gmrules.engine.compile.grouping import distinct_cells, group_by_cell, patch_distinct
from gmrules.engine.compile.reach import cell_darts
from gmrules.engine.gmap import CellIndex, GMap
from gmrules.engine.gmap.gather import gather64, relabeled
from gmrules.engine.gmap.sets import difference, distinct, union
from gmrules.rules import ir

__all__ = ["RowsTopology", "Topology", "kernel_reads", "reductions", "shared_paths"]

_SHARED: weakref.WeakKeyDictionary[GMap, tuple[int, dict[object, Any]]] = \
    weakref.WeakKeyDictionary()


def shared_paths(gmap: GMap, orbit: Sequence[int]) -> dict[object, np.ndarray]:
    """The dart paths and cell ids gathered from the representatives of ``orbit``'s cells
    at the G-map's current topology version, shared by every kernel over that orbit type
    (each gathers them once per version otherwise): path alphas -> darts int64 (rows,),
    ``("cid", path alphas, orbit type)`` -> cell ids int64 (rows,), ``("from", path alphas,
    orbit type)`` -> the :attr:`~gmrules.engine.gmap.CellIndex.serial` of the index they were
    read from, and ``("stale", path alphas, orbit type)`` -> (cell ids, serial) of the
    version before, for a path the rewrite kept into cells it changed (patched by :meth:`Topology.
    cid`).  Read only."""
    got = _SHARED.get(gmap)
    if got is None or got[0] != gmap.version:
        kept = {} if got is None else _carried(gmap, got[0], got[1])
        got = _SHARED[gmap] = (gmap.version, kept)
    return got[1].setdefault(tuple(orbit), {})


def _carried(gmap: GMap, version: int, old: dict[tuple[int, ...], dict[object, np.ndarray]]
             ) -> dict[tuple[int, ...], dict[object, np.ndarray]]:
    """The entries of :func:`shared_paths` gathered at topology ``version`` that still
    hold: every change since left the links of the row orbit, of the path and (for cell
    ids) of the cell's orbit type alone, so the rows, the darts their paths reach and the
    labels read there are the same (a rewrite that unsews a3 keeps what kernels over
    volumes gather through a0..a2)."""
    out: dict[tuple[int, ...], dict[object, np.ndarray]] = {}
    for orbit, entries in old.items():
        if not gmap.links_kept(version, orbit):
            continue
        kept = out[orbit] = {}
        for key, arr in entries.items():
            if not key or not isinstance(key[0], str):
                if gmap.links_kept(version, key):
                    kept[key] = arr  # a path's darts
            elif key[0] == "cid" and gmap.links_kept(version, key[1]):
                if gmap.links_kept(version, key[2]):
                    kept[key] = arr
                    kept[("from", *key[1:])] = entries[("from", *key[1:])]
                else:
                    kept[("stale", *key[1:])] = (arr, entries[("from", *key[1:])])
    return out


_KEPT_RED: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
"""Reduction CSRs by the serials of the two cell indexes they were computed from: an index
kept through a rewrite that wrote none of its alphas keeps its serial (``GMap._updated``),
so a CSR between two kept indexes is found again at the next topology version, and one
between indexes updated from those is patched from it (read only)."""


def _patched_red(gmap: GMap, io: CellIndex, ie: CellIndex
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """:meth:`Topology.red` of ``(io, ie)`` patched from the CSR of the indexes they were
    updated from (:func:`~.grouping.patch_distinct`), or None when it is not kept."""
    if io.since is None and ie.since is None:
        return None
    old_o = io.since.source if io.since is not None else io.serial
    old_e = ie.since.source if ie.since is not None else ie.serial
    kept = _KEPT_RED.get((old_o, old_e))
    if kept is None:
        return None
    remap_o = (io.since.remap if io.since is not None
               else np.arange(-1, io.count, dtype=np.int32))
    remap_e = (ie.since.remap if ie.since is not None
               else np.arange(-1, ie.count, dtype=np.int32))
    return patch_distinct(kept, remap_o, remap_e, io.count, ie.count,
                          lambda wanted: orbit_cells(gmap, io.orbit, ie.orbit, wanted))


class Topology:
    """Everything a kernel needs that only changes with the topology, gathered lazily.

    Args:
        gmap: the G-map (held while this object lives).
        paths: the kernel's dart paths.
        roots: darts of each root variable, int arrays (rows,).
        n: number of rows (default: the roots' length).
        shared: the paths and cell ids of every kernel over the same cells at this version
            (:func:`shared_paths`): taken from there, and added to it; None: this object's
            own.

    Attributes:
        n: number of rows.
        version: the G-map topology version gathered at.
        darts: int64 array (rows,) per path.
    """

    def __init__(self, gmap: GMap, paths: Sequence[ir.Path], roots: Mapping[str, np.ndarray],
                 n: int | None = None, shared: dict[object, np.ndarray] | None = None) -> None:
        self.gmap = gmap
        self.version = gmap.version
        arrays = {k: np.asarray(v, dtype=np.int64).ravel() for k, v in roots.items()}
        self.n = n if n is not None else (next(iter(arrays.values())).size if arrays else 1)
        alpha = gmap.alphas
        self.darts: list[np.ndarray] = []
        self._shared = shared
        self._keys = [tuple(p.alphas) for p in paths]
        for p in paths:
            d = arrays[p.root]
            for k, a in enumerate(p.alphas):
                got = shared.get(p.alphas[:k + 1]) if shared is not None else None
                if got is None:
                    got = gather64(alpha[a], d)
                    if shared is not None:
                        shared[p.alphas[:k + 1]] = got
                d = got
            self.darts.append(d)
        self._cid: dict[tuple[int, tuple[int, ...]], np.ndarray] = {}
        self._red: dict[tuple[tuple[int, ...], tuple[int, ...]], tuple[np.ndarray, np.ndarray]] = {}
        self._wcsr: dict[object, tuple[np.ndarray, np.ndarray]] = {}
        self._scratch: dict[object, np.ndarray] = {}
        self.cache: dict[object, Any] = {}

    def cid(self, path: int, orbit: tuple[int, ...]) -> np.ndarray:
        """Cell id (of orbit type ``orbit``) of each row's dart of ``path``, int64 (rows,)."""
        key = (path, orbit)
        got = self._cid.get(key)
        if got is None:
            shared = self._shared
            common = ("cid", self._keys[path], orbit)
            got = shared.get(common) if shared is not None else None
            if got is None:
                index = self.gmap.cell_index(orbit)
                stale = shared.get(("stale", *common[1:])) if shared is not None else None
                if (stale is not None and index.since is not None
                        and stale[1] == index.since.source):
                    # the same darts, their cells renumbered: through the old → new ids
                    got = relabeled(stale[0], index.since.remap, index.labels,
                                    self.darts[path])
                else:
                    got = gather64(index.labels, self.darts[path])
                if shared is not None:
                    shared[common] = got
                    shared[("from", *common[1:])] = index.serial
            self._cid[key] = got
        return got

    def red(self, orbit: tuple[int, ...], cells_of: tuple[int, ...]) -> tuple[np.ndarray,
                                                                               np.ndarray]:
        """The distinct cells of type ``cells_of`` inside each orbit of type ``orbit``.

        Returns:
            ``(offsets int64 (orbits+1,), cells int64 (pairs,))``: the cells inside orbit
            ``o`` are ``cells[offsets[o]:offsets[o+1]]``, ascending.
        """
        key = (orbit, cells_of)
        got = self._red.get(key)
        if got is None:
            io = self.gmap.cell_index(orbit)
            ie = self.gmap.cell_index(cells_of)
            kept = _KEPT_RED.get((io.serial, ie.serial))
            if kept is not None:
                got = kept  # both indexes kept through a rewrite: the same CSR
            else:
                got = _patched_red(self.gmap, io, ie)
                if got is None:
                    n = min(io.labels.shape[0], ie.labels.shape[0], self.gmap.size)
                    got = distinct_cells(io.labels[:n], ie.labels[:n], io.count, ie.count,
                                         checked=False)  # dead darts: -1 in both, left out
                while len(_KEPT_RED) >= 8:
                    del _KEPT_RED[next(iter(_KEPT_RED))]  # the oldest
                _KEPT_RED[(io.serial, ie.serial)] = got
            self._red[key] = got
        return got

    def red_of(self, orbit: tuple[int, ...], cells_of: tuple[int, ...], orbits: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`red` for some orbits only (a re-run of a few rows after a rewrite), from
        the darts of those orbits alone; the whole CSR when it is gathered already.

        Args:
            orbits: orbit ids (of type ``orbit``), int64 (m,), any order, repeats allowed.

        Returns:
            ``(offsets int64 (k+1,), cells int64 (pairs,), where int64 (m,))``: the k
            distinct orbits in ascending order, the cells inside each (ascending, as in
            :meth:`red`), and the position of each of ``orbits`` among the k.
        """
        got = self._red.get((orbit, cells_of))
        if got is not None:
            return got[0], got[1], orbits
        wanted, where = np.unique(orbits, return_inverse=True)
        off, cells = orbit_cells(self.gmap, orbit, cells_of, wanted)
        return off, cells, where.astype(np.int64).ravel()

    def write_csr(self, key: object, targets: Sequence[np.ndarray], cells: int
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Contributions grouped by target cell.

        Slot ``k * rows + r`` is row r's contribution from store k; ``targets[k]`` gives the
        target cell of each row for store k.

        Returns:
            ``(offsets int64 (cells+1,), slots int64 (k*rows,))``: the slots of cell ``c``
            are ``slots[offsets[c]:offsets[c+1]]``, ascending (the deterministic order).
        """
        got = self._wcsr.get(key)
        if got is None:
            tgt = np.concatenate(list(targets)) if targets else np.zeros(0, np.int64)
            got = group_by_cell(tgt, cells, checked=False)  # cell ids of the G-map
            self._wcsr[key] = got
        return got

    def scratch(self, key: object, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        """A buffer reused across calls at this topology version."""
        got = self._scratch.get(key)
        if got is None or got.shape != shape or got.dtype != dtype:
            got = np.empty(shape, dtype=dtype)
            self._scratch[key] = got
        return got

    def matches(self, gmap: GMap) -> bool:
        return gmap is self.gmap and gmap.version == self.version




def orbit_cells(gmap: GMap, orbit: tuple[int, ...], cells_of: tuple[int, ...],
                wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct cells of type ``cells_of`` inside some orbits of type ``orbit`` (ids
    ``wanted``, ascending, distinct), from the darts of those orbits alone.

    Returns:
        ``(offsets int64 (k+1,), cells int64 (pairs,))``: the cells inside ``wanted[i]``
        are ``cells[offsets[i]:offsets[i+1]]``, ascending (as :meth:`Topology.red`).
    """
    io = gmap.cell_index(orbit)
    ie = gmap.cell_index(cells_of)
    darts = cell_darts(gmap, orbit, wanted)
    width = max(ie.count, 1)
    pairs = distinct(io.labels[darts].astype(np.int64) * width
                     + ie.labels[darts].astype(np.int64))
    owner = np.searchsorted(wanted, pairs // width)
    off = np.zeros(wanted.size + 1, dtype=np.int64)
    np.cumsum(np.bincount(owner, minlength=wanted.size), out=off[1:])
    return off, pairs % width


_READS: dict[int, tuple[ir.KernelIR, list[tuple[int, str, tuple[int, ...] | None]]]] = {}


def kernel_reads(kernel: ir.KernelIR) -> list[tuple[int, str, tuple[int, ...] | None]]:
    """(path, embedding, reduced orbit or None for a plain read) of every read of the
    kernel's expressions, distinct and sorted (kept per kernel: a re-run asks for them
    several times, and walking the IR costs more than the rows)."""
    got = _READS.get(id(kernel))
    if got is not None and got[0] is kernel:
        return got[1]
    found = {(n.path, n.emb, n.orbit if isinstance(n, ir.Reduce) else None)
             for e in kernel.expressions() for n in ir.walk(e)
             if isinstance(n, ir.Read | ir.Reduce)}
    out = sorted(found, key=lambda r: (r[0], r[1], r[2] is not None, r[2] or ()))
    if len(_READS) > 4096:
        _READS.clear()
    _READS[id(kernel)] = (kernel, out)
    return out


def reductions(kernel: ir.KernelIR) -> list[tuple[int, tuple[int, ...]]]:
    """(path, orbit) of every reduction the kernel evaluates, sorted."""
    return sorted({(path, over) for path, _, over in kernel_reads(kernel) if over is not None})


class RowsTopology(Topology):
    """A kernel's :class:`Topology` gathered at some rows only (a re-run of a few rows
    after a rewrite).

    Its arrays have every row's length (row ids are cell ids of the kernel's orbit, as in
    a whole topology, so that a kernel run on a subset of rows reads them unchanged) but
    hold values only at :attr:`rows`; elsewhere they are undefined.  The reduction CSRs
    (:meth:`red`) hold the orbits those rows reduce over only, at their ids, their other
    offsets undefined.  :meth:`fill` gathers more rows.

    Args:
        gmap: the G-map.
        kernel: the kernel's IR (its paths and reductions).
        rows: row ids, int array (any order, repeats allowed).

    Attributes:
        rows: the gathered row ids, ascending int64.
    """

    def __init__(self, gmap: GMap, kernel: ir.KernelIR, rows: np.ndarray) -> None:
        self._reps = gmap.cell_index(kernel.orbit).reps
        super().__init__(gmap, kernel.paths, {kernel.var: self._reps[:0]},
                         n=int(self._reps.shape[0]))
        self._alphas = [tuple(p.alphas) for p in kernel.paths]
        self._reductions = reductions(kernel)
        self.darts = [np.empty(self.n, dtype=np.int64) for _ in kernel.paths]
        self.rows = np.zeros(0, dtype=np.int64)
        self._sparse: dict[tuple[tuple[int, ...], tuple[int, ...]],
                           tuple[np.ndarray, np.ndarray]] = {}
        self.fill(rows)

    def fill(self, rows: np.ndarray) -> None:
        """Gather the rows ``rows`` (int array) too."""
        new = difference(np.asarray(rows, dtype=np.int64), self.rows)
        if new.size == 0:
            return
        alpha = self.gmap.alphas
        for darts, alphas in zip(self.darts, self._alphas, strict=True):
            d = self._reps[new].astype(np.int64)
            for a in alphas:
                d = alpha[a, d]
            darts[new] = d
        for (path, orbit), cid in self._cid.items():
            cid[new] = self.gmap.cell_index(orbit).labels[self.darts[path][new]]
        self.rows = union(self.rows, new)
        self._sparse.clear()
        self._wcsr.clear()
        self.cache.clear()

    def cid(self, path: int, orbit: tuple[int, ...]) -> np.ndarray:
        key = (path, orbit)
        got = self._cid.get(key)
        if got is None:
            got = self._cid[key] = np.empty(self.n, dtype=np.int64)
            got[self.rows] = self.gmap.cell_index(orbit).labels[self.darts[path][self.rows]]
        return got

    def red(self, orbit: tuple[int, ...], cells_of: tuple[int, ...]) -> tuple[np.ndarray,
                                                                               np.ndarray]:
        """The CSR of :meth:`Topology.red` holding the orbits the gathered rows reduce
        over only: offsets int64 (orbits+1,) defined at those orbits' ids and the next
        (the orbits, ascending, laid out in order), cells int64."""
        key = (orbit, cells_of)
        got = self._sparse.get(key)
        if got is None:
            at = [self.cid(p, o)[self.rows] for p, o in self._reductions if o == orbit]
            wanted = union(*at)
            off, cells = orbit_cells(self.gmap, orbit, cells_of, wanted)
            full = np.empty(self.gmap.cell_index(orbit).count + 1, dtype=np.int64)
            full[wanted] = off[:-1]
            full[wanted + 1] = off[1:]
            got = self._sparse[key] = (full, cells)
        return got
