"""Embeddings moved onto a rewritten topology, and the cells a rewrite touched.

Values move old cell → new cell through the darts that survive (DESIGN.md §3.1 and §4.2).
A new cell takes

- the rule's expression, when the rule assigns the embedding on a node with darts in the cell
  (the value of the first such row; expressions were evaluated before the rewrite);
- else, when the cell has only new darts and the rule places one of its nodes, the value
  the placement gives under the embedding's policy (``interpolate``, ``copy``);
- else, when it has old darts, the value of their old cell — a split copies it; when its old
  darts come from several old cells (a preserved orbit that merged, or part of one that
  moved, as in an edge flip) the old cell contributing most of its darts wins, ties going to
  the old cell with the smallest dart;
- else (only new darts) the embedding's default.

An orbit type whose cell index the rewrite kept (no link of its alphas changed, no dart came
or went: :meth:`GMap.rewritten`) keeps its values array; the others copy their unmoved
prefix of cells as a block and gather the rest.  Where the values come from is found once
per orbit type, by one numba pass over the cells after the first one whose id moved (cell
ids follow the smallest dart, so every cell before it keeps its id and value).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np
from gmrules.engine.gmap import GMap, numba_start
from gmrules.engine.gmap.embedding import Embedding
from gmrules.engine.gmap.orbits import CellIndex, grow
from gmrules.engine.gmap.sets import distinct
from gmrules.engine.rewrite.rewriter import Rewrite

numba_start.start()  # before any numba function is loaded

__all__ = ["touched_cells", "update_embeddings"]


@dataclass(frozen=True)
class _Sources:
    """Where the values of one orbit type's new cells come from (shared by every embedding
    on that orbit type with the same labels before the rewrite).

    Attributes:
        same: the cells ``0..same-1`` copy the old cells of the same ids (a block copy).
        take: int64 (count - same,): the old cell each cell ``same..`` copies, -1 if none.
        fresh: int64 (f,): new cells without an old dart (they get the default).
        cells: int64 (k,): new cells whose old darts come from several old cells.
        olds: int64 (k,): the old cell each of them copies (the majority's).
    """

    same: int
    take: np.ndarray
    fresh: np.ndarray
    cells: np.ndarray
    olds: np.ndarray


@nb.njit(cache=True)
def _cell_sources(old: np.ndarray, reps: np.ndarray, new: np.ndarray, probe: np.ndarray,
                  old_size: int):
    """The old cell of each new cell's smallest dart, from the first cell whose id moved,
    and the new cells whose surviving darts come from several old cells.

    Args:
        old: int32 (capacity before,): dart -> old cell, -1 for darts not alive before.
        reps: int32 (count,): the smallest dart of each new cell (old if any dart is).
        new: int32 (capacity,): dart -> new cell.
        probe: int64 (p,): the darts the rewrite matched, created or freed.
        old_size: the high-water mark before the rewrite.

    Returns:
        ``(same, take, mixed)``: cells ``< same`` copy the old cell of their own id;
        ``take[c - same]`` the old cell of cell ``c``'s smallest dart (-1: a new cell);
        ``mixed``, ascending new cells holding a probed dart of another old cell.
    """
    n_old = old.shape[0]
    count = reps.shape[0]
    same = 0
    while same < count and reps[same] < n_old and old[reps[same]] == same:
        same += 1
    take = np.empty(count - same, dtype=np.int64)
    for c in range(same, count):
        r = reps[c]
        take[c - same] = old[r] if r < n_old else -1
    mixed = np.empty(probe.shape[0], dtype=np.int64)
    k = 0
    for p in probe:
        if p >= old_size or p >= n_old or old[p] < 0 or new[p] < 0:
            continue
        r = reps[new[p]]
        if old[p] != (old[r] if r < n_old else -1):
            mixed[k] = new[p]
            k += 1
    return same, take, np.unique(mixed[:k])


@nb.njit(cache=True)
def _majority(alpha: np.ndarray, orbit: np.ndarray, old: np.ndarray, reps: np.ndarray,
              cells: np.ndarray, old_size: int) -> np.ndarray:
    """For each of ``cells`` (new ids), the old cell contributing most of its surviving
    darts (ties: the smallest old id, i.e. the old cell with the smallest dart); each cell's
    darts are walked from its representative through the links of ``orbit``.

    Returns:
        int64 (len(cells),) old cell ids.
    """
    seen = np.zeros(alpha.shape[1], dtype=np.bool_)
    stack = np.empty(alpha.shape[1], dtype=np.int64)
    out = np.empty(cells.shape[0], dtype=np.int64)
    for q in range(cells.shape[0]):
        start = reps[cells[q]]
        seen[start] = True
        stack[0] = start
        m = grow(alpha, orbit, stack, seen, 1)
        ids = np.empty(m, dtype=np.int64)
        n = 0
        for i in range(m):
            d = stack[i]
            seen[d] = False
            if d < old_size and d < old.shape[0] and old[d] >= 0:
                ids[n] = old[d]
                n += 1
        ids = np.sort(ids[:n])
        best, best_n, i = -1, 0, 0
        while i < n:
            k = i
            while k < n and ids[k] == ids[i]:
                k += 1
            if k - i > best_n:
                best, best_n = ids[i], k - i
            i = k
        out[q] = best
    return out


def _sources(gmap: GMap, old: np.ndarray, index: CellIndex, rw: Rewrite,
             probe: np.ndarray) -> _Sources:
    """The :class:`_Sources` of ``index``'s cells from the labels ``old`` of before
    (``probe``: the darts the rewrite matched, created or freed, int64)."""
    same, take, cells = _cell_sources(old, index.reps, index.labels, probe, rw.old_size)
    olds = cells
    if cells.size:
        olds = _majority(gmap._alpha, np.asarray(index.orbit, dtype=np.int64), old,
                         index.reps, cells, rw.old_size)
    fresh = same + np.flatnonzero(take < 0)
    return _Sources(int(same), take, fresh, cells, olds)


def _transfer(emb: Embedding, index: CellIndex, sources: _Sources) -> np.ndarray:
    """The values of ``emb`` on ``index`` (see the module docstring), no expressions yet."""
    if not emb.values.shape[0]:
        return emb.blank(index.count)
    same = sources.same
    values = np.empty((index.count, *emb.values.shape[1:]), dtype=emb.values.dtype)
    values[:same] = emb.values[:same]
    values[same:] = emb.values[sources.take]  # -1 (a new cell) is overwritten below
    values[sources.fresh] = emb.default
    if sources.cells.size:
        values[sources.cells] = emb.values[sources.olds]
    return values


def _write(values: np.ndarray, index: CellIndex, darts: np.ndarray, vals: np.ndarray,
           new_only: int | None = None) -> np.ndarray:
    """Write ``vals`` (R, *item shape) on the cells of ``darts`` (R,), the first row of each
    cell winning; with ``new_only``, only on cells whose darts are all ``>= new_only``.
    Returns the cells written (ascending ids)."""
    cells, first = np.unique(index.labels[darts], return_index=True)
    vals = np.asarray(vals)[first]
    if new_only is not None:
        fresh = index.reps[cells] >= new_only  # a cell's smallest dart is old if any is
        cells, vals = cells[fresh], vals[fresh]
    values[cells] = vals
    return cells


def update_embeddings(gmap: GMap, rw: Rewrite,
                      assigned: list[tuple[str, str, np.ndarray]],
                      placed: Sequence[tuple[str, str, np.ndarray]] = ()
                      ) -> dict[str, np.ndarray]:
    """Move every embedding of ``gmap`` onto the rewritten topology and write the rule's
    expression values.

    Args:
        gmap: the rewritten G-map; its embeddings still hold the labels of before.
        rw: the rewrite.
        assigned: ``(node, embedding, values (R, *item shape))`` evaluated before the
            rewrite.
        placed: the same, for the values the rule's placements give (written on cells of
            new darts only, before ``assigned``, so that an explicit expression wins).

    Returns:
        embedding name -> the cells (new ids, int64, repeats allowed) whose value is not
        the one their old darts saw: written by the rule, of new darts only (the default
        or a placement) or of darts from several old cells.  Every other cell holds the
        value of the old cell its darts come from.
    """
    probe = rw.surviving()
    shared: dict[tuple[int, int], tuple[np.ndarray, _Sources]] = {}
    valued: dict[str, np.ndarray] = {}
    for name, emb in gmap.embeddings.items():
        index = gmap.cell_index(emb.orbit)
        writes = [(node, vals, rw.old_size) for node, target, vals in placed if target == name]
        writes += [(node, vals, None) for node, target, vals in assigned if target == name]
        parts = []
        if index.labels is emb.labels:  # a kept index: the same cells
            values = emb.values.copy() if writes else emb.values
        else:
            key = (id(emb.labels), id(index))
            got = shared.get(key)
            if got is None or got[0] is not emb.labels:
                got = shared[key] = (emb.labels, _sources(gmap, emb.labels, index, rw, probe))
            values = _transfer(emb, index, got[1])
            parts += [got[1].fresh, got[1].cells]
        for node, vals, new_only in writes:
            parts.append(_write(values, index, rw.darts[node], vals, new_only))
        emb.values, emb.labels, emb.version = values, index.labels, index.version
        valued[name] = (np.concatenate(parts).astype(np.int64, copy=False) if parts
                        else np.zeros(0, dtype=np.int64))
    return valued


def touched_cells(gmap: GMap, rw: Rewrite, orbits: list[tuple[int, ...]]
                  ) -> dict[tuple[int, ...], np.ndarray]:
    """Cells touched by a rewrite, per orbit type.

    A cell is touched when it contains a matched (preserved), created or re-linked dart, or
    when it lost darts (it contains a dart whose old cell had a removed dart).  The second
    kind is in the first: a new cell without a matched, created or re-linked dart has the
    links it had, so it is an old cell, and all its darts survive.

    Args:
        gmap: the rewritten G-map.
        rw: the rewrite.
        orbits: orbit types (sorted alpha tuples).

    Returns:
        orbit type -> ascending int64 array of new cell ids.
    """
    darts = rw.surviving()
    return {orbit: distinct(gmap.cell_index(orbit).labels[darts]).astype(np.int64, copy=False)
            for orbit in orbits}
