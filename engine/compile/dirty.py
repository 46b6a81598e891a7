"""Which rows of a kernel re-run after a rewrite, and where their writes may land.

After a topological rewrite, the scheduler marks *dirty darts* (every dart of a cell the
rewrite touched, and of every cell an earlier re-run item wrote into an embedding the kernel
reads).  For one kernel:

- a row is **dirty** when it reads a dirty dart: a dart of its own orbit, the dart of one of
  its paths, or a dart of an orbit it reduces over (``sum(c.<a0,a1>.x)`` reads the whole
  face);
- an accumulating store (``+= -= min= max=``) cannot simply run again on dirty rows (it would
  add a second contribution).  Its **rebuilt targets** are the target cells of the dirty
  rows; they are reset to the embedding's default (the value the first run started from) and
  every row that contributes to one of them runs, dirty or not, with its accumulating writes
  admitted only into rebuilt targets (the other targets already hold their whole sum).
  When an earlier init item also writes that embedding (``v.mass = 0``, then ``+=``), the
  scheduler gives the reset cells that item's value first, re-running its rows that write
  them with only those writes admitted (:func:`plan_into`).

Given what the event changed (a :class:`Change`: the links its rewrites wrote, by alpha,
and the cells whose values they set), a run re-runs fewer rows (:func:`changed_rows`): a
row whose reads the change may alter — its own cell or a path crossing a relinked link of
the alphas it walks, a plain read of a changed value, a reduction over an orbit that
changed, a write into a cell whose darts were relinked.  A cell split off an old one holds
the old cell's value: a row reading it through links the event left alone computes what it
computed before.  The cells whose writers may have changed (:func:`stale_targets`) are
reset and rebuilt from their writers, for ``=`` stores too, so that a cell no row writes any
more holds what a run on every row leaves there.

The rows are found from the darts (:mod:`.reach`) and gathered alone
(:class:`~.topology.RowsTopology`): a re-run costs the rows it runs, not the mesh.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
from gmrules.engine.compile.reach import orbit_closure, rows_ending_at, rows_holding
from gmrules.engine.compile.topology import RowsTopology, kernel_reads, reductions
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.sets import union
from gmrules.rules import ir

__all__ = ["ACCUMULATE", "Change", "Rerun", "changed_rows", "dirty_rows", "plan_into",
           "plan_rerun", "stale_targets", "writers", "written_cells"]

ACCUMULATE = frozenset({"+=", "-=", "min=", "max="})
"""Store operators that combine several rows' contributions into one cell."""


@dataclass
class Rerun:
    """What a kernel runs after a rewrite.

    Attributes:
        rows: ascending row ids (cell ids of the kernel's orbit), int64 (k,).
        admit: per store, None (the store lands for every row run) or a bool array
            (target cells,): the target cells an accumulating store may write.
        reset: embedding name -> bool array (cells,): the cells to reset to the default
            before running.
        topo: the kernel's topology gathered at ``rows``.
    """

    rows: np.ndarray
    admit: list[np.ndarray | None]
    reset: dict[str, np.ndarray]
    topo: RowsTopology


@dataclass(frozen=True)
class Change:
    """What a topological event changed, in the terms a kernel's rows read it.

    Attributes:
        links: per rewrite of the event, ``(darts, alphas)``: the darts whose links of
            ``alphas`` changed, int64; ``alphas`` None when darts were created or removed
            (every link of those darts counts as changed) (:meth:`GMap.changes_since`).
        values: embedding name -> the darts (ascending int64, alive) of its cells whose
            value changed for a dart there: a cell the rule wrote, a new cell of new
            darts, one whose darts came from several old cells, or one an earlier re-run
            wrote.  A cell split off an old one holds that cell's value: not changed.
    """

    links: tuple[tuple[np.ndarray, frozenset[int] | None], ...]
    values: Mapping[str, np.ndarray] = field(default_factory=dict)
    _cache: dict[tuple[int, tuple[int, ...]], np.ndarray] = field(
        default_factory=dict, compare=False, repr=False)

    def relinked(self, gmap: GMap, alphas: Iterable[int]) -> np.ndarray:
        """The alive darts with a changed link among ``alphas``, ascending int64 (read
        only: kept for the next ask of the same rewrites at this topology)."""
        want = frozenset(alphas)
        picked = tuple(k for k, (_, a) in enumerate(self.links)
                       if a is None or not a.isdisjoint(want))
        key = (gmap.version, picked)
        got = self._cache.get(key)
        if got is None:
            if not picked:
                got = np.zeros(0, dtype=np.int64)
            else:
                got = union(*(self.links[k][0] for k in picked))
                got = got[gmap.alive[got]]
            self._cache[key] = got
        return got

    def with_values(self, extra: Mapping[str, list[np.ndarray]]) -> Change:
        """The same change, the darts ``extra`` (name -> int arrays) added to ``values``."""
        if not extra:
            return self
        values = dict(self.values)
        for name, parts in extra.items():
            values[name] = union(*([values[name]] if name in values else []), *parts)
        return Change(self.links, values, self._cache)


def changed_rows(kernel: ir.KernelIR, gmap: GMap, orbits: Mapping[str, tuple[int, ...]],
                 change: Change) -> np.ndarray:
    """The rows whose values may differ after ``change`` (ascending int64 row ids): a row
    whose own cell holds a relinked dart (of the row orbit's alphas), a path that crosses
    a relinked link, a path ending in a cell whose value changed, a reduction over an orbit
    holding a relinked dart (of its orbit or of the reduced embedding's) or a changed value,
    a write into another cell whose darts were relinked (of that cell's orbit type).  A row
    that reads a split cell's copied value, through links the event left alone, computes
    what it computed before, and does not re-run."""
    orbit = kernel.orbit
    parts = [rows_holding(gmap, orbit, change.relinked(gmap, orbit))]
    for p in kernel.paths:
        for k, a in enumerate(p.alphas):  # a link of step k changed: the dart after it did
            parts.append(rows_ending_at(gmap, orbit, p.alphas[:k + 1],
                                        change.relinked(gmap, (a,))))
    for path, emb, over in kernel_reads(kernel):
        alphas = kernel.paths[path].alphas
        if over is None:
            if emb in change.values:
                parts.append(rows_ending_at(gmap, orbit, alphas, change.values[emb]))
        else:
            moved = change.relinked(gmap, (*over, *orbits[emb]))
            seeds = union(moved, change.values.get(emb, moved[:0]))
            parts.append(rows_ending_at(gmap, orbit, alphas,
                                        orbit_closure(gmap, seeds, over)))
    for w in kernel.stores:
        if not w.owned:
            target = orbits[w.emb]
            held = orbit_closure(gmap, change.relinked(gmap, target), target)
            parts.append(rows_ending_at(gmap, orbit, kernel.paths[w.path].alphas, held))
    return union(*parts)


def dirty_rows(kernel: ir.KernelIR, gmap: GMap, darts: np.ndarray) -> np.ndarray:
    """The rows that read one of the dirty ``darts`` (alive darts, int array; see the module
    docstring), found from the darts (:mod:`.reach`): ascending int64 row ids."""
    orbit = kernel.orbit
    parts = [rows_holding(gmap, orbit, darts)]
    parts += [rows_ending_at(gmap, orbit, p.alphas, darts) for p in kernel.paths if p.alphas]
    for path, red in reductions(kernel):
        held = orbit_closure(gmap, darts, red)
        parts.append(rows_ending_at(gmap, orbit, kernel.paths[path].alphas, held))
    return union(*parts)


def writers(kernel: ir.KernelIR, gmap: GMap, stores: list[ir.Write], orbit: tuple[int, ...],
             darts: np.ndarray) -> np.ndarray:
    """The rows whose ``stores`` (into one embedding of type ``orbit``) land in the cells
    holding ``darts`` (int array): int64 row ids, with repeats."""
    held = orbit_closure(gmap, darts, orbit)
    parts = [rows_ending_at(gmap, kernel.orbit, kernel.paths[w.path].alphas, held)
             for w in stores]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def plan_rerun(kernel: ir.KernelIR, gmap: GMap, orbits: dict[str, tuple[int, ...]],
               darts: np.ndarray, change: Change | None = None) -> Rerun:
    """The rows to run, the admitted targets and the cells to reset (module docstring).

    Args:
        kernel: the kernel's IR.
        orbits: embedding name -> orbit type.
        darts: the dirty darts, int array (alive darts).
        change: what the event changed: the rows run are then :func:`changed_rows`
            (``darts`` is not read), else :func:`dirty_rows` of ``darts``.
    """
    rows = (changed_rows(kernel, gmap, orbits, change) if change is not None
            else dirty_rows(kernel, gmap, darts))
    topo = RowsTopology(gmap, kernel, rows)
    rebuilt: dict[str, np.ndarray] = {}
    for name in dict.fromkeys(w.emb for w in kernel.stores):
        orbit = orbits[name]
        into = [w for w in kernel.stores if w.emb == name]
        stale = (union(*(stale_targets(kernel, gmap, change, w, orbit) for w in into))
                 if change is not None else np.zeros(0, dtype=np.int64))
        if into[0].op not in ACCUMULATE and not stale.size:
            continue  # `=` into the row's own cell: the rows run write it again
        mark = rebuilt[name] = np.zeros(gmap.cell_index(orbit).count, dtype=bool)
        mark[gmap.cell_index(orbit).labels[stale]] = True
        seeds = [stale]
        if into[0].op in ACCUMULATE:
            for w in into:
                mark[topo.cid(w.path, orbit)[rows]] = True
            seeds += [topo.darts[w.path][rows] for w in into]
        topo.fill(writers(kernel, gmap, into, orbit, np.concatenate(seeds)))
    admit = [rebuilt[w.emb] if w.op in ACCUMULATE else None for w in kernel.stores]
    return Rerun(topo.rows, admit, rebuilt, topo)


def stale_targets(kernel: ir.KernelIR, gmap: GMap, change: Change, store: ir.Write,
                  orbit: tuple[int, ...]) -> np.ndarray:
    """Darts of the cells (of ``store``'s orbit type ``orbit``) whose writers through
    ``store`` may have changed, ascending int64: cells holding a dart relinked in the
    cell's, the row orbit's or the path's alphas, and the cells where a row's path ended
    before a link along it changed (the darts after that link, walked along the rest of
    the path).  Reset to the default and rebuilt from their writers now, a cell no row
    writes any more holds what a run on every row leaves there (the darts of a row cell
    that changed are walked along the whole path: its old representative is one of
    them)."""
    alphas = kernel.paths[store.path].alphas
    seeds = [change.relinked(gmap, (*orbit, *kernel.orbit, *alphas))]
    # a row cell that changed: its old representative is one of its darts now
    starts = [(0, orbit_closure(gmap, change.relinked(gmap, kernel.orbit), kernel.orbit))]
    starts += [(k + 1, change.relinked(gmap, (a,))) for k, a in enumerate(alphas)]
    for k, d in starts:
        for b in alphas[k:]:
            d = gmap.alphas[b, d]
        seeds.append(np.asarray(d, dtype=np.int64))
    return orbit_closure(gmap, union(*seeds), orbit)


def plan_into(kernel: ir.KernelIR, gmap: GMap, orbits: dict[str, tuple[int, ...]],
              name: str, cells: np.ndarray) -> Rerun:
    """The rows whose writes into embedding ``name`` land in ``cells``, with only those
    writes admitted (every other store is blocked: its values are already current).

    Args:
        cells: bool array (cells of ``name``'s orbit,): the cells to rewrite.
    """
    orbit = orbits[name]
    reps = gmap.cell_index(orbit).reps[np.flatnonzero(cells)]
    into = [w for w in kernel.stores if w.emb == name]
    topo = RowsTopology(gmap, kernel, writers(kernel, gmap, into, orbit, reps))
    admit: list[np.ndarray | None] = [
        cells if w.emb == name
        else np.zeros(gmap.cell_index(orbits[w.emb]).count, dtype=bool)
        for w in kernel.stores]
    return Rerun(topo.rows, admit, {}, topo)


def written_cells(kernel: ir.KernelIR, orbits: dict[str, tuple[int, ...]], plan: Rerun
                  ) -> list[tuple[str, tuple[int, ...], np.ndarray]]:
    """(embedding, orbit type, cell ids) each store of a re-run wrote (the items that read
    the embedding next re-run there)."""
    out = []
    for w, admit in zip(kernel.stores, plan.admit, strict=True):
        cells = plan.topo.cid(w.path, orbits[w.emb])[plan.rows]
        if admit is not None:
            cells = cells[admit[cells]]
        out.append((w.emb, orbits[w.emb], cells))
    return out
