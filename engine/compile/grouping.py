"""Rows grouped by the cell they reach: a counting sort, O(rows + cells).

The same offsets and slots as ``np.argsort(targets, kind="stable")`` with a ``bincount``
(the slots of one cell ascending), without the comparison sort: after a topology change
every kernel that writes with ``+=`` groups its contributions again.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from gmrules.engine.gmap import numba_start

numba_start.start()  # before any numba function is loaded

__all__ = ["group_by_cell"]


@nb.njit(cache=True)
def _group(targets: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    off = np.zeros(cells + 1, dtype=np.int64)
    for t in targets:
        off[t + 1] += 1
    for c in range(cells):
        off[c + 1] += off[c]
    fill = off[:-1].copy()
    slots = np.empty(targets.shape[0], dtype=np.int64)
    for s in range(targets.shape[0]):
        t = targets[s]
        slots[fill[t]] = s
        fill[t] += 1
    return off, slots


def group_by_cell(targets: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Slots grouped by target cell.

    Args:
        targets: int array (slots,), each slot's cell in ``0..cells-1``.
        cells: number of cells.

    Returns:
        ``(offsets int64 (cells+1,), slots int64 (slots,))``: the slots of cell ``c`` are
        ``slots[offsets[c]:offsets[c+1]]``, ascending.

    Raises:
        ValueError: a target outside ``0..cells-1``.
    """
    tgt = np.ascontiguousarray(targets, dtype=np.int64).ravel()
    if tgt.size and (tgt.min() < 0 or tgt.max() >= cells):
        raise ValueError(f"a target cell outside 0..{cells - 1}")
    return _group(tgt, int(cells))
