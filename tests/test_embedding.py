"""Embeddings: types, shapes, defaults, and values carried across topological changes."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import make_polygons
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.embedding import TYPE_SHAPES, coerce_default


def valid(g: GMap) -> GMap:
    assert g.is_valid(raise_=True)
    return g


@pytest.mark.parametrize(
    ("type_", "dtype", "shape"),
    [
        ("bool", np.bool_, ()),
        ("int", np.int64, ()),
        ("float", np.float64, ()),
        ("vec3", np.float64, (3,)),
        ("mat3", np.float64, (3, 3)),
    ],
)
def test_each_type_has_its_shape_and_zero_default(two_quads, type_, dtype, shape):
    emb = two_quads.add_embedding("x", type_, "vertex")
    vals = two_quads.values("x")
    assert vals.shape == (6, *shape)
    assert vals.dtype == dtype
    assert emb.item_shape == shape
    assert not vals.any()
    assert TYPE_SHAPES[type_] == (np.dtype(dtype), shape)


def test_defaults_are_broadcast_or_taken_as_given():
    np.testing.assert_array_equal(coerce_default("vec3", 1.5), [1.5, 1.5, 1.5])
    np.testing.assert_array_equal(coerce_default("mat3", np.eye(3)), np.eye(3))
    assert coerce_default("bool", None).item() is False
    assert coerce_default("int", 7).item() == 7
    with pytest.raises(ValueError, match="does not fit"):
        coerce_default("vec3", [1.0, 2.0])
    with pytest.raises(ValueError, match="unknown embedding type"):
        coerce_default("vec4", None)


def test_default_fills_every_cell(two_quads):
    two_quads.add_embedding("F", "mat3", "face", default=np.eye(3))
    vals = two_quads.values("F")
    assert vals.shape == (2, 3, 3)
    np.testing.assert_array_equal(vals[1], np.eye(3))


def test_values_given_in_cell_order(two_quads):
    pos = np.arange(18, dtype=float).reshape(6, 3)
    two_quads.add_embedding("pos", "vec3", "vertex", values=pos)
    np.testing.assert_array_equal(two_quads.values("pos"), pos)
    with pytest.raises(ValueError, match="values for"):
        two_quads.add_embedding("bad", "float", "vertex", values=np.zeros(5))


def test_set_values_checks_shape(two_quads):
    two_quads.add_embedding("m", "float", "face")
    two_quads.set_values("m", [1.0, 2.0])
    np.testing.assert_array_equal(two_quads.values("m"), [1.0, 2.0])
    with pytest.raises(ValueError, match="expected shape"):
        two_quads.set_values("m", [1.0, 2.0, 3.0])


def test_set_values_copies(two_quads):
    two_quads.add_embedding("m", "float", "face")
    src = np.array([1.0, 2.0])
    two_quads.set_values("m", src)
    src[0] = 9.0
    assert two_quads.values("m")[0] == 1.0


def test_all_darts_of_an_orbit_share_one_value(two_quads):
    g = two_quads
    g.add_embedding("w", "float", "vertex", values=np.arange(6, dtype=float) * 10)
    for d in g.darts():
        orbit = g.darts_of_orbit(d, "vertex")
        seen = g.dart_values("w", orbit)
        assert (seen == seen[0]).all()
    assert g.dart_values("w", [0]).tolist() == [0.0]


def test_split_copies_the_value(two_quads):
    g = two_quads
    g.add_embedding("w", "float", "vertex", values=np.arange(6, dtype=float) + 1)
    shared = g.dart_values("w", [0, 1])     # the two vertices of the sewn edge
    g.unsew(0, 2)
    valid(g)
    assert g.values("w").shape == (8,)
    np.testing.assert_array_equal(g.dart_values("w", [0, 9]), [shared[0], shared[0]])
    np.testing.assert_array_equal(g.dart_values("w", [1, 8]), [shared[1], shared[1]])


def test_merge_keeps_the_value_of_the_cell_with_the_smallest_dart():
    g = make_polygons([4, 4])
    g.add_embedding("w", "float", "vertex", values=np.arange(8, dtype=float))
    before = {d: g.dart_values("w", [d])[0] for d in (0, 1, 8, 9)}
    g.sew(0, 9, 2)
    valid(g)
    assert g.values("w").shape == (6,)
    assert g.dart_values("w", [9])[0] == before[0]    # dart 0 < 9
    assert g.dart_values("w", [8])[0] == before[1]    # dart 1 < 8


def test_several_changes_between_reads():
    g = make_polygons([4, 4])
    g.add_embedding("w", "float", "vertex", values=np.arange(8, dtype=float))
    g.sew(0, 9, 2)
    g.unsew(0, 2)
    g.sew(2, 15, 2)
    valid(g)
    # vertices 1-2 and 15-8 merged (value of dart 1), 3-4 and 13-14 too (value of dart 3)
    np.testing.assert_array_equal(g.dart_values("w", [0, 9, 15, 8, 14, 13]),
                                  [0.0, 5.0, 1.0, 1.0, 2.0, 2.0])


def test_new_darts_get_the_default(two_quads):
    g = two_quads
    g.add_embedding("w", "float", "vertex", default=-1.0, values=np.arange(6, dtype=float))
    g.add_darts(2)
    vals = g.values("w")
    assert vals.shape == (8,)
    np.testing.assert_array_equal(vals[:6], np.arange(6))
    np.testing.assert_array_equal(g.dart_values("w", [16, 17]), [-1.0, -1.0])


def test_removed_cells_drop_their_values(two_quads):
    g = two_quads
    g.add_embedding("f", "float", "face", values=[10.0, 20.0])
    g.remove_darts(g.darts_of_orbit(0, "face"))
    valid(g)
    np.testing.assert_array_equal(g.values("f"), [20.0])


def test_corner_orbit_behaves_like_a_cell(polygons):
    """``(1,)``, a corner of a face, is not a cell; its embedding works the same way."""
    g = polygons([4])
    g.add_embedding("angle", "float", (1,), values=[1.0, 2.0, 3.0, 4.0])
    assert g.embedding("angle").orbit == (1,)
    np.testing.assert_array_equal(g.dart_values("angle", [0, 7]), [1.0, 1.0])   # corner 7-0
    np.testing.assert_array_equal(g.dart_values("angle", [1, 2]), [2.0, 2.0])   # corner 1-2
    g.unsew(0, 1)                           # split the corner 7-0
    valid(g)
    assert g.values("angle").shape == (5,)
    np.testing.assert_array_equal(g.dart_values("angle", [0, 7]), [1.0, 1.0])
    g.sew(0, 7, 1)                          # merge it back
    valid(g)
    np.testing.assert_array_equal(g.values("angle"), [1.0, 2.0, 3.0, 4.0])


def test_corner_orbit_unaffected_by_other_alphas():
    g = make_polygons([4, 4])
    g.add_embedding("c", "int", (1,), values=np.arange(8))
    g.sew(0, 9, 2)                          # α2 is not in <a1>: corners unchanged
    np.testing.assert_array_equal(g.values("c"), np.arange(8))


def test_edge_in_face_orbit_in_3d(polygons):
    g = polygons([4, 4], dim=3)
    g.add_embedding("e", "vec3", (0,), default=1.0)
    assert g.values("e").shape == (8, 3)
    g.sew(0, 8, 3)
    assert g.values("e").shape == (8, 3)    # α3 is not in <a0>


def test_copy_has_independent_values(two_quads):
    two_quads.add_embedding("m", "float", "face")
    h = two_quads.copy()
    h.set_values("m", [5.0, 6.0])
    np.testing.assert_array_equal(two_quads.values("m"), [0.0, 0.0])


def test_embedding_survives_compact_of_a_changed_map(two_quads):
    g = two_quads
    g.add_embedding("w", "float", "vertex", values=np.arange(6, dtype=float))
    by_dart = {d: g.dart_values("w", [d])[0] for d in range(8, 16)}
    g.remove_darts(np.arange(8))            # no read in between: compact syncs first
    remap = g.compact()
    valid(g)
    for old, val in by_dart.items():
        assert g.dart_values("w", [remap[old]])[0] == val
