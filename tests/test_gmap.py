"""Unit tests of every :class:`GMap` operation, on small G-maps built by hand.

Darts of the fixtures (see ``conftest.make_polygons``): in a polygon starting at dart ``s``,
edge ``e`` is ``s+2e, s+2e+1`` (α0) and α1 joins ``s+2e+1`` to ``s+2(e+1 mod k)``.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import make_polygons
from gmrules.engine.errors import GmrulesError, InvalidGMapError, SewError
from gmrules.engine.gmap import CELL_ORBITS, GMap


def valid(g: GMap) -> GMap:
    """Assert validity (raising with the offending darts) and pass the G-map on."""
    assert g.is_valid(raise_=True)
    return g


# ------------------------------------------------------------------------- construction


def test_new_gmap_is_empty_and_valid():
    g = valid(GMap(3))
    assert g.n_darts == 0
    assert g.n_cells() == {0: 0, 1: 0, 2: 0, 3: 0}
    assert g.n_components() == 0
    assert g.euler_characteristic() == 0


@pytest.mark.parametrize("dim", [0, 4, -1])
def test_dimension_must_be_1_2_or_3(dim):
    with pytest.raises(ValueError, match="dimension"):
        GMap(dim)


def test_from_alphas_copies_and_is_valid():
    alphas = np.array([[1, 0, 3, 2], [3, 2, 1, 0]], dtype=np.int32)  # a 1-G-map loop
    g = valid(GMap.from_alphas(alphas))
    alphas[0, 0] = 0
    assert g.alpha(0, 0) == 1
    assert g.dim == 1 and g.n_darts == 4
    assert g.n_cells() == {0: 2, 1: 2}


def test_copy_is_independent(two_quads):
    h = two_quads.copy()
    h.unsew(0, 2)
    valid(h)
    assert two_quads.alpha(0, 2) == 9 and h.alpha(0, 2) == 0
    assert two_quads.n_cells() == {0: 6, 1: 7, 2: 2}


# ------------------------------------------------------------------------------ alpha


def test_alpha_composes_left_to_right(polygons):
    g = valid(polygons([4]))
    assert g.alpha(0, 0) == 1
    assert g.alpha(0, 0, 1) == 2          # α1(α0(0))
    assert g.alpha(0, 1) == 7
    assert g.alpha(0, 1, 0) == 6          # α0(α1(0))
    assert g.alpha(0, 0, 1) == g.alpha(g.alpha(0, 0), 1)
    assert g.alpha(3) == 3                # no alpha: the dart itself
    assert g.alpha(0, 2) == 0             # free


def test_alpha_scalar_and_array_types(polygons):
    g = polygons([4])
    assert isinstance(g.alpha(0, 0), int)
    assert isinstance(g.alpha(np.int32(0), 0), int)
    out = g.alpha(np.array([0, 2]), 0, 1)
    np.testing.assert_array_equal(out, [2, 4])
    grid = g.alpha(np.array([[0, 1], [2, 3]]), 0)
    assert grid.shape == (2, 2)
    np.testing.assert_array_equal(grid, [[1, 0], [3, 2]])
    np.testing.assert_array_equal(g.alpha([0, 1], 1), [7, 2])


def test_alpha_index_checked(polygons):
    g = polygons([3])
    with pytest.raises(ValueError, match="a3"):
        g.alpha(0, 3)


# ---------------------------------------------------------------------------- is_free


def test_is_free_scalar_and_array(polygons):
    g = polygons([4])
    assert g.is_free(0, 2) is True
    assert g.is_free(0, 0) is False
    np.testing.assert_array_equal(g.is_free(np.arange(8), 2), np.ones(8, bool))
    np.testing.assert_array_equal(g.is_free([0, 1], 0), [False, False])


def test_free_darts(two_quads, polygons):
    assert polygons([4]).free_darts() == {0: 0, 1: 0, 2: 8}
    assert two_quads.free_darts() == {0: 0, 1: 0, 2: 12}
    g = GMap(1)
    g.add_darts(3)
    assert g.free_darts() == {0: 3, 1: 3}


# ----------------------------------------------------------------- link / unlink


def test_link_and_unlink_alpha():
    g = GMap(2)
    d = g.add_darts(4)
    g.link_alpha(d[:2], d[2:], 0)
    valid(g)
    assert g.alpha(0, 0) == 2 and g.alpha(2, 0) == 0
    assert g.alpha(1, 0) == 3 and g.alpha(3, 0) == 1
    g.unlink_alpha(2, 0)                  # from either side
    valid(g)
    assert g.is_free(0, 0) and g.is_free(2, 0)
    assert not g.is_free(1, 0)
    g.unlink_alpha([1], 0)
    assert valid(g).free_darts()[0] == 4


def test_link_alpha_rejects_bad_arguments():
    g = GMap(2)
    g.add_darts(3)
    with pytest.raises(ValueError, match="as many"):
        g.link_alpha([0, 1], [2], 0)
    with pytest.raises(IndexError):
        g.link_alpha(0, 5, 0)
    with pytest.raises(ValueError):
        g.link_alpha(0, 1, 3)


def test_link_alpha_can_break_validity_which_is_valid_reports(polygons):
    g = polygons([4])
    g.link_alpha(0, 2, 2)                 # low level: no check
    assert not g.is_valid()


# ---------------------------------------------------------------------------- sewing


def test_sew_links_whole_orbit(polygons):
    g = polygons([4, 4])
    assert g.is_sewable(0, 9, 2)
    g.sew(0, 9, 2)
    valid(g)
    assert g.alpha(0, 2) == 9 and g.alpha(1, 2) == 8   # <a0>-orbits walked in parallel
    assert g.n_cells() == {0: 6, 1: 7, 2: 2}
    assert g.n_components() == 1


def test_sew_vectorised_pairs(polygons):
    g = polygons([4, 4, 4])
    g.sew([0, 4], [9, 17], 2)             # two edges sewn in one call
    valid(g)
    assert g.alpha([0, 1, 4, 5], 2).tolist() == [9, 8, 17, 16]
    assert g.n_components() == 1


def test_sew_in_3d_pairs_whole_faces(polygons):
    g = polygons([4, 4], dim=3)
    g.sew(0, 8, 3)
    valid(g)
    np.testing.assert_array_equal(g.alpha(np.arange(8), 3), np.arange(8, 16))
    assert g.free_darts()[3] == 0


def test_sew_with_orientation_reversed_in_3d(polygons):
    g = polygons([3, 3], dim=3)
    g.sew(0, 7, 3)                        # dart 0 against the α0-image of dart 6
    valid(g)
    assert g.alpha(0, 3) == 7 and g.alpha(1, 3) == 6


def test_one_sew_in_2d_pairs_single_darts(polygons):
    g = polygons([4])
    g.unsew(0, 1)                         # open the corner between darts 7 and 0
    valid(g)
    assert g.is_free(0, 1) and g.is_free(7, 1)
    assert g.n_cells()[0] == 5
    g.sew(7, 0, 1)
    valid(g)
    assert g.alpha(0, 1) == 7 and g.n_cells()[0] == 4


def test_zero_sew_in_2d_follows_alpha2(two_quads):
    g = two_quads
    g.unsew(0, 0)                         # splits the shared edge: 0,9 and 1,8 lose α0
    valid(g)
    assert all(g.is_free(d, 0) for d in (0, 1, 8, 9))
    g.sew(0, 1, 0)
    valid(g)
    assert g.alpha(9, 0) == 8


def test_sew_fails_when_not_free(two_quads):
    g = two_quads
    assert not g.is_sewable(0, 10, 2)
    with pytest.raises(SewError, match="free"):
        g.sew(0, 10, 2)
    valid(g)


def test_sew_fails_when_not_isomorphic(polygons):
    g = polygons([3, 4], dim=3)           # a triangle against a quad
    assert not g.is_sewable(0, 6, 3)
    with pytest.raises(SewError):
        g.sew(0, 6, 3)
    valid(g)
    assert g.free_darts()[3] == 14


def test_sew_fails_against_a_lone_dart(polygons):
    g = polygons([4])
    (lone,) = g.add_darts(1)
    assert not g.is_sewable(0, lone, 2)
    with pytest.raises(SewError):
        g.sew(0, lone, 2)


def test_sew_a_dart_to_itself_fails(polygons):
    g = polygons([4])
    assert not g.is_sewable(0, 0, 2)
    with pytest.raises(SewError, match="itself"):
        g.sew(0, 0, 2)
    valid(g)


def test_sew_fails_when_a_dart_gets_two_mates(polygons):
    g = polygons([4, 4])
    assert not g.is_sewable([0, 0], [9, 11], 2)
    with pytest.raises(SewError):
        g.sew([0, 2], [9, 8], 2)          # 0-9 sends 1 to 8, and 2-8 sends 2 to 8 as well
    valid(g)


def test_sew_needs_as_many_darts(polygons):
    g = polygons([4, 4])
    with pytest.raises(SewError, match="as many"):
        g.sew([0, 2], [9], 2)


def test_failed_sew_changes_nothing(polygons):
    g = polygons([3, 4], dim=3)
    before = g.alphas.copy(), g.version
    with pytest.raises(SewError):
        g.sew(0, 6, 3)
    np.testing.assert_array_equal(g.alphas, before[0])
    assert g.version == before[1]


def test_unsew_frees_whole_orbit(two_quads):
    g = two_quads
    g.unsew(1, 2)                         # from any dart of the sewn edge
    valid(g)
    assert g.free_darts()[2] == 16
    assert g.n_components() == 2


def test_unsew_free_dart_fails(two_quads):
    with pytest.raises(SewError, match="free"):
        two_quads.unsew(2, 2)
    valid(two_quads)


def test_sew_errors_are_gmrules_errors():
    assert issubclass(SewError, GmrulesError)
    assert issubclass(InvalidGMapError, GmrulesError)


# ---------------------------------------------------------------------------- orbits


def test_darts_of_orbit(two_quads):
    g = two_quads
    np.testing.assert_array_equal(g.darts_of_orbit(0, "vertex"), [0, 7, 9, 10])
    np.testing.assert_array_equal(g.darts_of_orbit(0, (1, 2)), [0, 7, 9, 10])
    np.testing.assert_array_equal(g.darts_of_orbit(0, "edge"), [0, 1, 8, 9])
    np.testing.assert_array_equal(g.darts_of_orbit(3, "face"), np.arange(8))
    np.testing.assert_array_equal(g.darts_of_orbit(3, (0, 1, 2)), np.arange(16))
    np.testing.assert_array_equal(g.darts_of_orbit(5, ()), [5])
    np.testing.assert_array_equal(g.darts_of_orbit(0, (1,)), [0, 7])


def test_darts_of_orbit_of_several_darts_is_the_union(two_quads):
    out = two_quads.darts_of_orbit([2, 12], "edge")
    np.testing.assert_array_equal(out, [2, 3, 12, 13])
    assert out.dtype == np.int32


def test_darts_of_orbit_checks_arguments(two_quads):
    with pytest.raises(ValueError, match="volume"):
        two_quads.darts_of_orbit(0, "volume")
    with pytest.raises(ValueError, match="a3"):
        two_quads.darts_of_orbit(0, (0, 3))
    with pytest.raises(IndexError):
        two_quads.darts_of_orbit(16, "edge")


def test_orbit_type_names():
    for dim, names in CELL_ORBITS.items():
        g = GMap(dim)
        for name, orbit in names.items():
            assert g.orbit_type(name) == orbit
    assert GMap(3).orbit_type("edge") == (0, 2, 3)
    assert GMap(2).orbit_type([2, 0, 2]) == (0, 2)


def test_one_dart_per_cell_is_smallest_dart(two_quads):
    g = two_quads
    np.testing.assert_array_equal(g.one_dart_per_cell("face"), [0, 8])
    np.testing.assert_array_equal(g.one_dart_per_cell("edge"), [0, 2, 4, 6, 10, 12, 14])
    reps = g.one_dart_per_cell("vertex")
    assert reps.tolist() == sorted(reps.tolist())
    for r in reps:
        assert r == g.darts_of_orbit(r, "vertex").min()


# ------------------------------------------------------------------------ cell index


def test_cell_index_ids_ordered_by_smallest_dart(two_quads):
    idx = two_quads.cell_index("vertex")
    labels = idx.labels[: two_quads.size]
    np.testing.assert_array_equal(idx.labels[idx.reps], np.arange(idx.count))
    first_seen = [int(labels[d]) for d in range(16)]
    order = list(dict.fromkeys(first_seen))   # ids in order of first dart
    assert order == list(range(idx.count))
    for d in range(16):
        orbit = two_quads.darts_of_orbit(d, "vertex")
        assert set(labels[orbit]) == {labels[d]}


def test_cell_index_labels_dead_darts_minus_one(two_quads):
    two_quads.remove_darts(two_quads.darts_of_orbit(8, "face"))
    idx = two_quads.cell_index("edge")
    assert (idx.labels[8:16] == -1).all()
    assert idx.count == 4


def test_cell_index_is_cached(two_quads):
    a = two_quads.cell_index("edge")
    assert two_quads.cell_index((0, 2)) is a


@pytest.mark.parametrize(
    "change",
    [
        lambda g: g.unsew(0, 2),
        lambda g: g.sew(2, 11, 2),
        lambda g: g.link_alpha(2, 11, 2),
        lambda g: g.unlink_alpha(0, 1),
        lambda g: g.add_darts(2),
        lambda g: g.remove_darts(g.darts_of_orbit(8, "face")),
        lambda g: (g.remove_darts([2, 3]), g.compact()),
    ],
    ids=["unsew", "sew", "link", "unlink", "add", "remove", "compact"],
)
def test_cell_index_invalidated_by_topological_change(two_quads, change):
    g = two_quads
    before = g.cell_index("vertex")
    change(g)
    after = g.cell_index("vertex")
    assert after is not before
    assert after.version == g.version
    fresh = GMap.from_alphas(g.alphas, g.alive).cell_index("vertex")
    np.testing.assert_array_equal(after.labels[: g.size], fresh.labels[: g.size])


# ------------------------------------------------------------------------ dart storage


def test_add_darts_returns_consecutive_free_darts():
    g = GMap(2, capacity=2)
    a = g.add_darts(3)
    b = g.add_darts(2)
    assert a.tolist() == [0, 1, 2] and b.tolist() == [3, 4]
    assert a.dtype == np.int32
    assert g.n_darts == 5 and g.size == 5
    assert g.free_darts() == {0: 5, 1: 5, 2: 5}
    valid(g)


def test_capacity_grows_amortised():
    g = GMap(2, capacity=1)
    caps = set()
    for _ in range(1000):
        g.add_darts(1)
        caps.add(g.capacity)
    assert g.capacity >= 1000
    assert len(caps) <= 12                # doubling: log2(1000) + 1 reallocations
    assert g.n_darts == 1000


def test_growth_keeps_links(polygons):
    g = polygons([4])
    cap = g.capacity
    g.add_darts(cap * 3)
    valid(g)
    assert g.alpha(0, 0, 1) == 2 and g.is_free(8, 0)


def test_remove_darts_frees_links_into_removed_set(two_quads):
    g = two_quads
    g.remove_darts(g.darts_of_orbit(8, "face"))
    valid(g)
    assert g.n_darts == 8
    assert g.is_free(0, 2) and g.is_free(1, 2)
    assert not g.alive[8:].any()
    assert g.n_cells() == {0: 4, 1: 4, 2: 1}


def test_remove_dead_dart_fails(two_quads):
    two_quads.remove_darts([2, 3])
    with pytest.raises(IndexError, match="not alive"):
        two_quads.remove_darts([3])


def test_operations_on_dead_darts_fail(two_quads):
    g = two_quads
    g.remove_darts(g.darts_of_orbit(8, "face"))
    with pytest.raises(IndexError):
        g.sew(2, 10, 2)
    with pytest.raises(IndexError):
        g.darts_of_orbit(9, "edge")


def test_compact_renumbers_keeping_order_cells_and_values(two_quads):
    g = two_quads
    g.add_embedding("w", "float", "vertex", values=np.arange(6, dtype=float))
    g.add_embedding("c", "int", (1,), values=np.arange(8))
    g.remove_darts(g.darts_of_orbit(0, "face"))
    valid(g)
    before = {name: g.values(name).copy() for name in ("w", "c")}
    counts = g.n_cells()
    remap = g.compact()
    valid(g)
    assert remap[:8].tolist() == [-1] * 8
    assert remap[8:].tolist() == list(range(8))
    assert g.size == g.n_darts == 8
    assert g.n_cells() == counts
    assert g.cell_index("vertex").version == g.version
    for name, vals in before.items():
        np.testing.assert_array_equal(g.values(name), vals)
    # the survivors 8..15 were the second quad: it is now darts 0..7, unchanged
    np.testing.assert_array_equal(g.alphas, make_polygons([4]).alphas)


def test_compact_then_grow(two_quads):
    g = two_quads
    g.remove_darts(g.darts_of_orbit(0, "face"))
    g.compact()
    new = g.add_darts(5)
    assert new.tolist() == [8, 9, 10, 11, 12]
    valid(g)


def test_compact_everything_removed(polygons):
    g = polygons([3])
    g.remove_darts(g.darts())
    g.compact()
    assert g.n_darts == 0 and g.size == 0
    valid(g)
    assert g.add_darts(1).tolist() == [0]


# -------------------------------------------------------------------- characteristics


def test_n_cells_and_euler(two_quads, polygons):
    assert two_quads.n_cells() == {0: 6, 1: 7, 2: 2}
    assert two_quads.euler_characteristic() == 1
    g = polygons([3, 4, 5])
    assert g.n_cells() == {0: 12, 1: 12, 2: 3}
    assert g.euler_characteristic() == 3
    assert g.n_components() == 3
    assert g.count_cells((1,)) == 12            # corners of faces


def test_closed_surface_euler():
    """A sphere: two triangles sewn along all three edges (χ = 3 − 3 + 2 = 2)."""
    g = make_polygons([3, 3])
    g.sew([0, 2, 4], [7, 11, 9], 2)
    valid(g)
    assert g.free_darts()[2] == 0
    assert g.n_cells() == {0: 3, 1: 3, 2: 2}
    assert g.euler_characteristic() == 2


def test_repr_follows_cgal(two_quads):
    text = repr(two_quads)
    assert text == "GMap(dim=2, #Darts=16, #0-cells=6, #1-cells=7, #2-cells=2, #ccs=1)"
    g = GMap(3)
    assert re.fullmatch(
        r"GMap\(dim=3, #Darts=0, #0-cells=0, #1-cells=0, #2-cells=0, #3-cells=0, #ccs=0\)",
        repr(g),
    )


# -------------------------------------------------------------------------- validity


def _raises_invalid(g: GMap) -> InvalidGMapError:
    assert g.is_valid() is False
    with pytest.raises(InvalidGMapError) as info:
        g.is_valid(raise_=True)
    return info.value


def test_invalid_alpha_not_involution():
    # α0 = (0 -> 1, 1 -> 1): dart 0 goes to 1, which does not come back
    g = GMap.from_alphas(np.array([[1, 1], [0, 1]], dtype=np.int32))
    err = _raises_invalid(g)
    assert err.condition == "a0 is not an involution"
    assert err.darts.tolist() == [0]
    assert "0" in str(err)


def test_invalid_alpha0_alpha2_not_involution(polygons):
    g = polygons([4])
    g.link_alpha(0, 2, 2)                 # α2 between two darts of different edges
    err = _raises_invalid(g)
    assert err.condition == "a0a2 is not an involution"
    assert 0 in err.darts.tolist()


def test_invalid_alpha1_alpha3_not_involution(polygons):
    g = polygons([4, 4], dim=3)
    g.link_alpha(0, 8, 3)                 # only one dart of the face: α1α3 breaks too
    err = _raises_invalid(g)
    assert err.condition in {"a0a3 is not an involution", "a1a3 is not an involution"}
    assert 0 in err.darts.tolist()


def test_invalid_link_to_dead_dart():
    alphas = np.array([[1, 0], [0, 1]], dtype=np.int32)
    g = GMap.from_alphas(alphas, alive=np.array([True, False]))
    err = _raises_invalid(g)
    assert err.condition == "a0 points to a dead dart"
    assert err.darts.tolist() == [0]


def test_invalid_link_outside_the_map():
    g = GMap.from_alphas(np.array([[5, 1], [0, 1]], dtype=np.int32))
    err = _raises_invalid(g)
    assert err.condition == "a0 points outside the map"
    assert err.darts.tolist() == [0]


def test_dead_darts_are_ignored_by_validity():
    alphas = np.array([[1, 0, 0], [0, 1, 1]], dtype=np.int32)    # dart 2 is garbage
    g = GMap.from_alphas(alphas, alive=np.array([True, True, False]))
    assert g.is_valid(raise_=True)


def test_a_live_copy_has_no_spare_capacity_and_the_same_state() -> None:
    """``copy(live=True)`` (what a rewriting run keeps as its last good state) of a G-map
    without dead darts copies the darts below the high-water mark only, and is the same
    G-map: alphas, alive darts, cells, embeddings; it grows again when darts are added (with
    dead darts: ``tests/test_gmap_live_copy.py``)."""
    from gmrules.engine.mesh.generators import grid

    g = grid(3, 2, tri="alternate")
    g.add_embedding("m", "float", "vertex", values=np.arange(g.count_cells("vertex"), 0, -1.0))
    g.add_darts(5)  # a high-water mark past the mesh, and spare capacity after doubling
    assert g.capacity > g.size
    c = g.copy(live=True)
    assert c.capacity == c.size == g.size
    assert np.array_equal(c.alphas, g.alphas) and np.array_equal(c.alive, g.alive)
    assert c.n_cells() == g.n_cells()
    assert np.array_equal(c.values("m"), g.values("m"))
    new = c.add_darts(3)
    assert c.capacity >= c.size == g.size + 3 and np.all(c.alive[new])
    assert g.size == c.size - 3  # the original is untouched
