"""``compile.grouping.group_by_cell``: the counting sort equals the stable comparison sort
(``np.argsort(kind="stable")`` with ``np.bincount`` offsets), bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.compile.grouping import group_by_cell


@pytest.mark.parametrize(("slots", "cells", "seed"), [(0, 0, 0), (0, 5, 1), (1, 1, 2),
                                                      (50, 7, 3), (10_000, 2_000, 4),
                                                      (300, 1_000, 5)])
def test_group_by_cell_equals_the_stable_sort(slots: int, cells: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    targets = rng.integers(0, max(cells, 1), slots).astype(np.int32)
    off, got = group_by_cell(targets, cells)
    want = np.argsort(targets, kind="stable")
    counts = np.bincount(targets, minlength=cells)
    assert off.dtype == got.dtype == np.int64
    assert np.array_equal(off, np.r_[0, np.cumsum(counts)])
    assert np.array_equal(got, want)


def test_a_target_outside_the_cells_is_refused() -> None:
    with pytest.raises(ValueError, match="outside"):
        group_by_cell(np.array([0, 3]), 3)
    with pytest.raises(ValueError, match="outside"):
        group_by_cell(np.array([-1]), 3)
