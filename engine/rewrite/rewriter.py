"""Batch rewriting: every taken match of a rule at once, with index arithmetic.

Given the rows of the taken matches (:class:`~gmrules.engine.rewrite.matcher.Taken`), a rewrite:

1. allocates one block of fresh darts: ``K`` new nodes × ``R`` rows, ordered match-major,
   then node order of first mention on the right, then row order.  Match ``m`` with ``R_m``
   rows starting at row ``s_m`` gives new node ``k`` the darts
   ``base + K·s_m + k·R_m + (r − s_m)``: exactly what applying the matches one after the
   other would allocate, so batch and sequential application number darts alike;
2. removes the darts of deleted nodes (their neighbours outside the match become free);
3. frees the implicit links a preserved node loses (a label position that becomes ``_``);
4. writes the right labels (``alpha[lj, X] = X[row of alpha_old[tj, e]]``) and the right
   explicit arcs (loops free the alpha), skipping links that are the same on both sides;
5. bumps the G-map's topology version once, naming the darts whose links changed (the
   matched, new, removed and freed ones: :meth:`GMap.rewritten`).

Alphas of preserved nodes that the rule does not mention are left as they are.  All writes
go straight into ``GMap._alpha``.  Frees come before links, so a dart that loses a link to
a deleted dart and gets a new one from the rule ends with the new one, in batch as in
sequence.

Embeddings (:func:`update_embeddings`, DESIGN.md §3.1 and §4.2): values move old cell → new
cell through the darts that survive.  A new cell takes

- the rule's expression, when the rule assigns the embedding on a node with darts in the cell
  (the value of the first such row; expressions were evaluated before the rewrite);
- else, when the cell has only new darts and the rule places one of its nodes, the value
  the placement gives under the embedding's policy (``interpolate``, ``copy``);
- else, when it has old darts, the value of their old cell — a split copies it; when its old
  darts come from several old cells (a preserved orbit that merged, or part of one that
  moved, as in an edge flip) the old cell contributing most of its darts wins, ties going to
  the old cell with the smallest dart;
- else (only new darts) the embedding's default.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.embedding import Embedding
from gmrules.engine.gmap.orbits import CellIndex
from gmrules.engine.rewrite.matcher import Taken
from gmrules.engine.rewrite.plan import RulePlan

__all__ = ["Rewrite", "rewrite_topology", "touched_cells", "update_embeddings"]


@dataclass
class Rewrite:
    """What a batch rewrite did.

    Attributes:
        old_size: the dart high-water mark before the rewrite (every new dart is above it).
        base: the first new dart.
        created: number of new darts (``K × rows``).
        darts: right node -> int32 array (R,): its dart in each row after the rewrite.
        deleted: int array of removed darts.
        freed: int array of surviving darts outside the match that lost a link to a removed
            dart.
    """

    old_size: int
    base: int
    created: int
    darts: dict[str, np.ndarray]
    deleted: np.ndarray
    freed: np.ndarray


def _new_darts(plan: RulePlan, taken: Taken, base: int) -> dict[str, np.ndarray]:
    """Darts of the new nodes: match-major, node order, row order."""
    k = len(plan.new)
    if not k:
        return {}
    rows = np.arange(taken.rows, dtype=np.int64)
    s = taken.starts[:-1][taken.match_of_row]
    z = taken.sizes()[taken.match_of_row]
    offset = base + (k - 1) * s + rows
    return {name: (offset + j * z).astype(np.int32) for j, name in enumerate(plan.new)}


def _unchanged_arcs(plan: RulePlan) -> set[tuple[str, int, str]]:
    """Right arcs between preserved nodes that the left already has (no-op writes)."""
    left = {(min(x, p), i, max(x, p)) for x, p, i in plan.tree} | set(plan.left_checks)
    kept = set(plan.kept)
    return {a for a in plan.right_arcs if a in left and a[0] in kept and a[2] in kept}


def rewrite_topology(gmap: GMap, plan: RulePlan, taken: Taken) -> Rewrite:
    """Rewrite the topology of all taken matches at once (see the module docstring)."""
    alpha = gmap._alpha
    old_size = gmap._size
    n_new = len(plan.new) * taken.rows
    gmap._reserve(n_new)
    alpha, alive = gmap._alpha, gmap._alive
    base = old_size
    block = np.arange(base, base + n_new, dtype=np.int32)
    alpha[:, base:base + n_new] = block
    alive[base:base + n_new] = True
    darts = {n: taken.darts[n] for n in plan.kept}
    darts.update(_new_darts(plan, taken, base))

    deleted = (np.concatenate([taken.darts[n] for n in plan.deleted])
               if plan.deleted else np.zeros(0, dtype=np.int32))
    freed = np.zeros(0, dtype=np.int32)
    if deleted.size:
        hits = []
        for i in range(gmap.dim + 1):
            nb = alpha[i][deleted]
            alpha[i][nb] = nb
            hits.append(nb)
        alpha[:, deleted] = deleted
        alive[deleted] = False
        nb = np.concatenate(hits)
        freed = nb[alive[nb]]

    for node in plan.kept:
        for _, a in plan.label_frees(node):
            x = darts[node]
            alpha[a][x] = x
    for node in plan.right:
        x = darts[node]
        before = plan.left_labels.get(node)
        for j, a in enumerate(plan.right_labels[node]):
            if a is None or (before is not None and before[j] == a):
                continue
            alpha[a][x] = x[taken.nbr[j]]
    same = _unchanged_arcs(plan)
    for arc in plan.right_arcs:
        if arc in same:
            continue
        x, i, y = arc
        alpha[i][darts[x]] = darts[y]
        if x != y:
            alpha[i][darts[y]] = darts[x]
    gmap._size = old_size + n_new
    gmap.rewritten(np.concatenate([*darts.values(), deleted, freed]))
    return Rewrite(old_size, base, n_new, darts, deleted, freed)


# ------------------------------------------------------------------------ embeddings


def _majority(old: np.ndarray, new: np.ndarray, cells: np.ndarray, old_size: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """For each of ``cells`` (new ids), the old cell contributing most surviving darts.

    Returns:
        (new cell ids, old cell ids), one pair per cell.
    """
    pick = np.zeros(int(new.max(initial=-1)) + 2, dtype=bool)
    pick[cells] = True
    d = np.flatnonzero(old[:old_size] >= 0)
    d = d[new[d] >= 0]
    d = d[pick[new[d]]]
    pairs, counts = np.unique(np.stack([new[d], old[d]], axis=1), axis=0, return_counts=True)
    order = np.lexsort((pairs[:, 1], -counts, pairs[:, 0]))
    pairs = pairs[order]
    first = np.r_[True, pairs[1:, 0] != pairs[:-1, 0]]
    return pairs[first, 0], pairs[first, 1]


@dataclass(frozen=True)
class _Sources:
    """Where the values of one orbit type's new cells come from (shared by every embedding
    on that orbit type with the same labels before the rewrite).

    Attributes:
        take: int64 (cells,): the old cell whose value each new cell copies (0 if none).
        fresh: bool (cells,): new cells without an old dart (they get the default).
        cells: int64 (k,): new cells whose old darts come from several old cells.
        olds: int64 (k,): the old cell each of them copies (the majority's).
        same: the cells ``0..same-1`` copy the old cells of the same ids (a block copy).
    """

    take: np.ndarray
    fresh: np.ndarray
    cells: np.ndarray
    olds: np.ndarray
    same: int


def _sources(old: np.ndarray, index: CellIndex, rw: Rewrite, probe: np.ndarray) -> _Sources:
    """The :class:`_Sources` of ``index``'s cells from the labels ``old`` of before
    (``probe``: the darts the rewrite matched, created or freed, int64)."""
    new = index.labels
    reps = index.reps.astype(np.int64)
    src = np.full(reps.shape[0], -1, dtype=np.int64)
    inside = reps < old.shape[0]
    src[inside] = old[reps[inside]]  # the smallest dart of a cell is old if it has old darts
    has = src >= 0
    probe = probe[(probe < rw.old_size)]
    probe = probe[(old[probe] >= 0) & (new[probe] >= 0)]
    mixed = probe[old[probe] != src[new[probe]]]
    cells = olds = np.zeros(0, dtype=np.int64)
    if mixed.size:
        cells, olds = _majority(old, new, np.unique(new[mixed]), rw.old_size)
    take = np.where(has, src, 0)
    moved = np.flatnonzero((take != np.arange(take.shape[0])) | ~has)
    return _Sources(take, ~has, cells, olds, int(moved[0]) if moved.size else take.shape[0])


def _transfer(emb: Embedding, index: CellIndex, sources: _Sources) -> np.ndarray:
    """The values of ``emb`` on ``index`` (see the module docstring), no expressions yet."""
    if not emb.values.shape[0]:
        values = emb.blank(index.count)
    else:
        same = sources.same
        values = np.empty((index.count, *emb.values.shape[1:]), dtype=emb.values.dtype)
        values[:same] = emb.values[:same]
        values[same:] = emb.values[sources.take[same:]]
    values[sources.fresh] = emb.default
    if sources.cells.size:
        values[sources.cells] = emb.values[sources.olds]
    return values


def _first_rows(cells: np.ndarray, count: int) -> np.ndarray:
    """Row index of the first row of each distinct cell (rows in order)."""
    if np.bincount(cells, minlength=count).max(initial=0) <= 1:
        return np.arange(cells.shape[0])
    _, first = np.unique(cells, return_index=True)
    return first


def _write(values: np.ndarray, index: CellIndex, darts: np.ndarray, vals: np.ndarray,
           new_only: int | None = None) -> None:
    """Write ``vals`` (R, *item shape) on the cells of ``darts`` (R,), the first row of each
    cell winning; with ``new_only``, only on cells whose darts are all ``>= new_only``."""
    cells = index.labels[darts]
    first = _first_rows(cells, index.count)
    cells, vals = cells[first], np.asarray(vals)[first]
    if new_only is not None:
        fresh = index.reps[cells] >= new_only  # a cell's smallest dart is old if any is
        cells, vals = cells[fresh], vals[fresh]
    values[cells] = vals


def update_embeddings(gmap: GMap, rw: Rewrite,
                      assigned: list[tuple[str, str, np.ndarray]],
                      placed: Sequence[tuple[str, str, np.ndarray]] = ()) -> None:
    """Move every embedding of ``gmap`` onto the rewritten topology and write the rule's
    expression values.

    Args:
        gmap: the rewritten G-map; its embeddings still hold the labels of before.
        rw: the rewrite.
        assigned: ``(node, embedding, values (R, *item shape))`` evaluated before the
            rewrite.
        placed: the same, for the values the rule's placements give (written on cells of
            new darts only, before ``assigned``, so that an explicit expression wins).
    """
    probe = np.concatenate([*(rw.darts[n] for n in rw.darts), rw.freed]).astype(np.int64)
    shared: dict[tuple[int, int], tuple[np.ndarray, _Sources]] = {}
    for name, emb in gmap.embeddings.items():
        index = gmap.cell_index(emb.orbit)
        key = (id(emb.labels), id(index))
        got = shared.get(key)
        if got is None or got[0] is not emb.labels:
            got = shared[key] = (emb.labels, _sources(emb.labels, index, rw, probe))
        values = _transfer(emb, index, got[1])
        for node, target, vals in placed:
            if target == name:
                _write(values, index, rw.darts[node], vals, rw.old_size)
        for node, target, vals in assigned:
            if target == name:
                _write(values, index, rw.darts[node], vals)
        emb.values, emb.labels, emb.version = values, index.labels, index.version


def touched_cells(gmap: GMap, rw: Rewrite, orbits: list[tuple[int, ...]],
                  old_labels: dict[tuple[int, ...], np.ndarray]) -> dict[tuple[int, ...],
                                                                       np.ndarray]:
    """Cells touched by a rewrite, per orbit type.

    A cell is touched when it contains a matched (preserved), created or re-linked dart, or
    when it lost darts (it contains a dart whose old cell had a removed dart).

    Args:
        gmap: the rewritten G-map.
        rw: the rewrite.
        orbits: orbit types (sorted alpha tuples).
        old_labels: per orbit type, the cell labels before the rewrite (needed only when
            darts were removed).

    Returns:
        orbit type -> ascending int64 array of new cell ids.
    """
    parts = [*(rw.darts[n] for n in rw.darts), rw.freed]
    darts = np.concatenate(parts) if parts else np.zeros(0, np.int32)
    out = {}
    for orbit in orbits:
        index = gmap.cell_index(orbit)
        mark = np.zeros(index.count, dtype=bool)
        mark[index.labels[darts]] = True
        old = old_labels.get(orbit)
        if rw.deleted.size and old is not None:
            lost = np.zeros(int(old.max(initial=-1)) + 1, dtype=bool)
            lost[old[rw.deleted]] = True
            n = min(rw.old_size, old.shape[0])
            labels = index.labels[:n]
            keep = (old[:n] >= 0) & (labels >= 0)
            sel = np.flatnonzero(keep)
            mark[labels[sel[lost[old[sel]]]]] = True
        out[orbit] = np.flatnonzero(mark)
    return out
