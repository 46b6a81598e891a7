"""``compile.grouping.group_by_cell``: the counting sort equals the stable comparison sort
(``np.argsort(kind="stable")`` with ``np.bincount`` offsets), bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.compile.grouping import distinct_cells, group_by_cell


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


@pytest.mark.parametrize(("items", "owners", "cells", "seed"),
                         [(0, 0, 0, 0), (0, 3, 4, 1), (1, 1, 1, 2), (200, 10, 30, 3),
                          (20_000, 500, 3_000, 4), (50, 100, 2, 5)])
@pytest.mark.parametrize("labels", [False, True])
def test_distinct_cells_equal_the_unique_pairs(items: int, owners: int, cells: int,
                                               seed: int, labels: bool) -> None:
    """Random pairs; with ``labels``, int32 arrays whose negative owners (dead darts) are
    left out, unchecked, as a topology passes two cell indexes' labels."""
    rng = np.random.default_rng(seed)
    owner = rng.integers(0, max(owners, 1), items)
    cell = rng.integers(0, max(cells, 1), items).astype(np.int32)
    if labels:
        owner = np.where(rng.random(items) < 0.2, -1, owner).astype(np.int32)
        cell = np.where(owner < 0, -1, cell).astype(np.int32)
    off, got = distinct_cells(owner, cell, owners, cells, checked=not labels)
    pairs = sorted({(int(o), int(c)) for o, c in zip(owner, cell, strict=True) if o >= 0})
    want_off = np.zeros(owners + 1, dtype=np.int64)
    for o, _ in pairs:
        want_off[o + 1:] += 1
    assert off.dtype == got.dtype == np.int64
    assert np.array_equal(off, want_off)
    assert got.tolist() == [c for _, c in pairs]


def test_distinct_cells_refuse_bad_input() -> None:
    with pytest.raises(ValueError, match="outside"):
        distinct_cells(np.array([0, 2]), np.array([0, 0]), 2, 1)
    with pytest.raises(ValueError, match="outside"):
        distinct_cells(np.array([0]), np.array([1]), 1, 1)
    with pytest.raises(ValueError, match="lengths"):
        distinct_cells(np.array([0]), np.array([0, 0]), 1, 1)
