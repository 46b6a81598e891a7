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

Everything is vectorised over darts, rows and cells (boolean masks and fancy indexing).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.rules import ir

if TYPE_CHECKING:
    from gmrules.engine.compile.kernels import Topology

__all__ = ["ACCUMULATE", "Rerun", "cell_mask", "dirty_rows", "plan_into", "plan_rerun",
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
    """

    rows: np.ndarray
    admit: list[np.ndarray | None]
    reset: dict[str, np.ndarray]


def cell_mask(gmap: GMap, orbit: tuple[int, ...], dirty: np.ndarray) -> np.ndarray:
    """Cells of type ``orbit`` that hold a dirty dart: bool array (cells,).

    Args:
        dirty: bool array (gmap.size,) over darts.
    """
    index = gmap.cell_index(orbit)
    labels = index.labels[: dirty.size][dirty]
    mark = np.zeros(index.count, dtype=bool)
    mark[labels[labels >= 0]] = True
    return mark


def _reductions(kernel: ir.KernelIR) -> set[tuple[int, tuple[int, ...]]]:
    """(path, orbit) of every reduction the kernel evaluates."""
    roots = [*kernel.lets, *(w.value for w in kernel.stores), *kernel.hoisted]
    if kernel.guard is not None:
        roots.append(kernel.guard)
    return {(n.path, n.orbit) for r in roots for n in ir.walk(r) if isinstance(n, ir.Reduce)}


def dirty_rows(kernel: ir.KernelIR, topo: Topology, gmap: GMap, dirty: np.ndarray
               ) -> np.ndarray:
    """Bool array (rows,): the rows that read a dirty dart (see the module docstring)."""
    rows = cell_mask(gmap, kernel.orbit, dirty)
    for darts in topo.darts:
        rows |= dirty[darts]
    for path, orbit in sorted(_reductions(kernel)):
        rows |= cell_mask(gmap, orbit, dirty)[topo.cid(path, orbit)]
    return rows


def plan_rerun(kernel: ir.KernelIR, topo: Topology, gmap: GMap,
               orbits: dict[str, tuple[int, ...]], dirty: np.ndarray) -> Rerun:
    """The rows to run, the admitted targets and the cells to reset (module docstring).

    Args:
        kernel: the kernel's IR.
        topo: its gathered :class:`~gmrules.engine.compile.kernels.Topology`.
        orbits: embedding name -> orbit type.
        dirty: bool array (gmap.size,) over darts.
    """
    run = dirty_rows(kernel, topo, gmap, dirty)
    acc = [w for w in kernel.stores if w.op in ACCUMULATE]
    rebuilt: dict[str, np.ndarray] = {}
    for w in acc:
        target = topo.cid(w.path, orbits[w.emb])
        mark = rebuilt.setdefault(w.emb, np.zeros(gmap.cell_index(orbits[w.emb]).count, bool))
        mark[target[run]] = True
    for w in acc:
        run |= rebuilt[w.emb][topo.cid(w.path, orbits[w.emb])]
    admit = [rebuilt[w.emb] if w.op in ACCUMULATE else None for w in kernel.stores]
    return Rerun(np.flatnonzero(run), admit, rebuilt)


def plan_into(kernel: ir.KernelIR, topo: Topology, orbits: dict[str, tuple[int, ...]],
              name: str, cells: np.ndarray) -> Rerun:
    """The rows whose writes into embedding ``name`` land in ``cells``, with only those
    writes admitted (every other store is blocked: its values are already current).

    Args:
        cells: bool array (cells of ``name``'s orbit,): the cells to rewrite.
    """
    run = np.zeros(topo.n, dtype=bool)
    admit: list[np.ndarray | None] = []
    for w in kernel.stores:
        if w.emb == name:
            run |= cells[topo.cid(w.path, orbits[name])]
            admit.append(cells)
        else:
            admit.append(np.zeros(topo.gmap.cell_index(orbits[w.emb]).count, dtype=bool))
    return Rerun(np.flatnonzero(run), admit, {})


def written_cells(kernel: ir.KernelIR, topo: Topology, orbits: dict[str, tuple[int, ...]],
                  plan: Rerun) -> list[tuple[str, tuple[int, ...], np.ndarray]]:
    """(embedding, orbit type, cell ids, repeats allowed) each store of a re-run wrote
    (the items that read the embedding next re-run there)."""
    out = []
    for w, admit in zip(kernel.stores, plan.admit, strict=True):
        cells = topo.cid(w.path, orbits[w.emb])[plan.rows]
        if admit is not None:
            cells = cells[admit[cells]]
        out.append((w.emb, orbits[w.emb], cells))
    return out
