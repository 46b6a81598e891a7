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

The rows are found from the dirty darts (:mod:`.reach`) and gathered alone
(:class:`~.topology.RowsTopology`): a re-run costs the rows it runs, not the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gmrules.engine.compile.reach import orbit_closure, rows_ending_at, rows_holding
from gmrules.engine.compile.topology import RowsTopology, reductions
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.sets import union
from gmrules.rules import ir

__all__ = ["ACCUMULATE", "Rerun", "dirty_rows", "plan_into", "plan_rerun", "writers",
           "written_cells"]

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
               darts: np.ndarray) -> Rerun:
    """The rows to run, the admitted targets and the cells to reset (module docstring).

    Args:
        kernel: the kernel's IR.
        orbits: embedding name -> orbit type.
        darts: the dirty darts, int array (alive darts).
    """
    rows = dirty_rows(kernel, gmap, darts)
    topo = RowsTopology(gmap, kernel, rows)
    acc = [w for w in kernel.stores if w.op in ACCUMULATE]
    rebuilt: dict[str, np.ndarray] = {}
    for name in dict.fromkeys(w.emb for w in acc):
        orbit = orbits[name]
        into = [w for w in acc if w.emb == name]
        mark = rebuilt[name] = np.zeros(gmap.cell_index(orbit).count, dtype=bool)
        for w in into:
            mark[topo.cid(w.path, orbit)[rows]] = True
        seeds = np.concatenate([topo.darts[w.path][rows] for w in into])
        topo.fill(writers(kernel, gmap, into, orbit, seeds))
    admit = [rebuilt[w.emb] if w.op in ACCUMULATE else None for w in kernel.stores]
    return Rerun(topo.rows, admit, rebuilt, topo)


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
