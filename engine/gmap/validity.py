"""The G-map conditions (DESIGN.md §2), checked vectorised over dart arrays.

αi maps live darts to live darts, αi is an involution, and αi∘αj is an involution for
0 ≤ i < i+2 ≤ j ≤ n (α0∘α2 included).  :meth:`gmrules.engine.gmap.GMap.is_valid` and the
checkpoint loader call :func:`first_violation` on their arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["first_violation"]


def first_violation(alphas: np.ndarray, alive: np.ndarray, darts: np.ndarray
                    ) -> tuple[str, np.ndarray] | None:
    """The first condition that the live darts break, with the darts that break it.

    Args:
        alphas: int array (n+1, size), ``alphas[i, d]`` = αi(d).
        alive: bool array (size,).
        darts: the live darts to check, int array (k,).

    Returns:
        ``(what, darts)`` or None when every condition holds.
    """
    ds = np.asarray(darts).astype(np.int64)
    size = alive.shape[0]
    for i in range(alphas.shape[0]):
        img = alphas[i, ds]
        bad = (img < 0) | (img >= size)
        if bad.any():
            return f"a{i} points outside the map", ds[bad]
        bad = ~alive[img]
        if bad.any():
            return f"a{i} points to a dead dart", ds[bad]
        bad = alphas[i, img] != ds
        if bad.any():
            return f"a{i} is not an involution", ds[bad]
    dim = alphas.shape[0] - 1
    for i in range(dim + 1):
        for j in range(i + 2, dim + 1):
            c = alphas[j, alphas[i, ds]]
            bad = alphas[j, alphas[i, c]] != ds
            if bad.any():
                return f"a{i}a{j} is not an involution", ds[bad]
    return None
