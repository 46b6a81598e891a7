"""Cell indexes computed by ``orbits.compute_cell_index``."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_polygons
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.orbits import CellIndex, compute_cell_index, normalize_orbit


def test_normalize_orbit_sorts_and_deduplicates():
    assert normalize_orbit((2, 0, 2), 2) == (0, 2)
    assert normalize_orbit([], 3) == ()
    with pytest.raises(ValueError, match="a3"):
        normalize_orbit((3,), 2)
    with pytest.raises(ValueError):
        normalize_orbit((-1,), 2)


def _index(g, orbit) -> CellIndex:
    return compute_cell_index(g._alpha, g._alive, g.size, orbit, g.version)


def test_face_index_of_polygons():
    g = make_polygons([3, 4])
    idx = _index(g, (0, 1))
    assert idx.count == 2
    assert idx.reps.tolist() == [0, 6]
    assert idx.labels[:14].tolist() == [0] * 6 + [1] * 8
    assert idx.sizes().tolist() == [6, 8]
    assert idx.version == g.version and idx.orbit == (0, 1)


def test_csr_groups_darts_by_cell():
    g = make_polygons([3, 4])
    offsets, darts = _index(g, (1,)).csr()
    assert offsets.tolist() == list(range(0, 15, 2))
    groups = [darts[offsets[c]: offsets[c + 1]].tolist() for c in range(7)]
    assert groups == [[0, 5], [1, 2], [3, 4], [6, 13], [7, 8], [9, 10], [11, 12]]


def test_empty_orbit_makes_one_cell_per_dart():
    g = make_polygons([3])
    idx = _index(g, ())
    assert idx.count == 6
    np.testing.assert_array_equal(idx.labels[:6], np.arange(6))


def test_dead_darts_get_minus_one_and_ids_stay_dense():
    g = make_polygons([3, 3, 3])
    g.remove_darts(np.arange(6, 12))
    idx = _index(g, (0, 1))
    assert idx.count == 2
    assert idx.reps.tolist() == [0, 12]
    assert (idx.labels[6:12] == -1).all()
    assert idx.labels[12:18].tolist() == [1] * 6


def test_labels_cover_capacity():
    g = make_polygons([3])
    g.add_darts(20)
    idx = _index(g, (0, 1))
    assert idx.labels.shape == (g.capacity,)
    assert (idx.labels[g.size:] == -1).all()


def test_union_find_takes_smallest_root_through_long_chains():
    """A long 1-G-map loop whose darts are numbered backwards: one cell, rep 0."""
    n = 2000
    loop = make_polygons([n // 2], dim=1)
    rev = np.arange(n)[::-1]                    # dart d becomes n-1-d
    g = GMap.from_alphas(rev[loop.alphas[:, rev]])
    assert g.is_valid(raise_=True)
    idx = _index(g, (0, 1))
    assert idx.count == 1 and idx.reps.tolist() == [0]
    assert (idx.labels[:n] == 0).all()
    vertices = _index(g, (1,))
    assert vertices.count == n // 2
    assert vertices.reps.tolist() == sorted(vertices.reps.tolist())
