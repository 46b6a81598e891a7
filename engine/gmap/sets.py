"""Sets of ids (darts, cells, rows) as ascending int arrays, by sorting.

``np.unique`` without its ``return_*`` options, and ``np.union1d`` and ``np.setdiff1d``
through it, take a hashing path in numpy 2.3 and later that costs about ten times a sort
on the few thousand ids a rewrite touches (5000 int64 ids: 410 µs against 31 µs, numpy
2.4, ``python -m timeit``); these helpers sort instead.
"""

from __future__ import annotations

import numpy as np

__all__ = ["difference", "distinct", "union"]


def distinct(ids: np.ndarray) -> np.ndarray:
    """The distinct values of ``ids`` (int array, any shape), ascending (1-D)."""
    s = np.sort(np.asarray(ids).ravel())
    if s.size < 2:
        return s
    keep = np.empty(s.size, dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]


def union(*parts: np.ndarray) -> np.ndarray:
    """The distinct values of every part (int arrays), ascending."""
    return distinct(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)


def difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The distinct values of ``a`` not in ``b`` (``b`` ascending and distinct), ascending."""
    a = distinct(a)
    if not b.size or not a.size:
        return a
    at = np.searchsorted(b, a)
    hit = b[np.minimum(at, b.size - 1)] == a
    return a[~hit]
