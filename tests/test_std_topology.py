"""The standard topological rules (std/topology2d, std/topology3d, std/sqrt3): validity,
cell counts, embedding values, Euler characteristic, and a clean ``gmrules check``."""

from __future__ import annotations

import importlib.resources

import numpy as np
import pytest
from gmrules.engine.mesh import from_cells
from gmrules.engine.mesh.generators import from_spec, grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.rules.check import check_files
from gmrules.rules.loader import std_folder
from gmrules.testing.rules import assert_preserves_euler
from gmrules.testing.strategies import assert_valid


@pytest.fixture(scope="module")
def std2():
    return load_rules("std/topology2d", "std/flip2d")


@pytest.fixture(scope="module")
def std3():
    return load_rules("std/topology3d")


@pytest.fixture(scope="module")
def sqrt3():
    return load_rules("std/sqrt3")


def triangle():
    return from_cells(np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.8, 0]]), {"triangle": [[0, 1, 2]]})


def tetrahedron():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    return from_cells(pts, {"tetra": [[0, 1, 2, 3]]})


def counts(g):
    return tuple(g.n_cells().values())


@pytest.mark.parametrize("name", ["base", "topology2d", "flip2d", "topology3d", "sqrt3"])
def test_std_files_check_clean(name):
    with importlib.resources.as_file(std_folder() / f"{name}.rules") as path:
        assert check_files([path]) == []


def test_combining_std_topology_with_a_physics_file(tmp_path):
    user = tmp_path / "cloth.rules"
    user.write_text('gmap 2\nuse "std/base"\nuse "std/topology2d"\n'
                    "embedding vel : vec3 on vertex = 0\n")
    assert [d for d in check_files([user]) if d.severity == "error"] == []
    assert set(load_rules(user).embeddings) == {"pos", "vel"}


# ------------------------------------------------------------------------------- 2D


def test_split_edge_2d(std2):
    g = grid(3, 2, tri="right")
    v, e, f = counts(g)
    before = g.copy()
    report = apply_rule(g, "split_edge", std2)
    assert report.applied == e
    assert_valid(g)
    assert counts(g) == (v + e, 2 * e, f)
    new = np.arange(before.size, g.size)
    mid = g.dart_values("pos", new)
    ends = g.dart_values("pos", g.alpha(new, 0)) + g.dart_values("pos", g.alpha(new, 1, 0))
    np.testing.assert_allclose(mid, ends / 2)
    assert_preserves_euler("split_edge", before, std2)


def _face_sizes(g) -> np.ndarray:
    """Darts per face (a k-gon has 2k)."""
    return np.bincount(g.cell_index("face").labels[g.darts()])


@pytest.mark.parametrize("tri", ["right", "alternate"])
def test_split_edge_tri_keeps_every_face_a_triangle(std2, tri):
    g = grid(3, 2, tri=tri)
    v, e, f = counts(g)
    before = g.copy()
    report = apply_rule(g, "split_edge_tri", std2)
    assert_valid(g)
    assert set(_face_sizes(g).tolist()) == {6}
    new_faces = counts(g)[2] - f  # one per triangle beside a split edge
    assert counts(g) == (v + report.applied, e + report.applied + new_faces, f + new_faces)
    assert report.applied > 0 and new_faces > report.applied  # interior edges were split
    mid = g.values("pos")[v:]  # new vertices come last
    assert np.all(np.isfinite(mid))
    assert_preserves_euler("split_edge_tri", before, std2)
    for _ in range(3):  # again and again: still triangles, still valid
        apply_rule(g, "split_edge_tri", std2)
    assert_valid(g)
    assert set(_face_sizes(g).tolist()) == {6}


def test_split_edge_tri_puts_the_vertex_at_the_midpoint(std2):
    g = triangle()
    report = apply_rule(g, "split_edge_tri", std2)
    assert report.applied == 1
    assert counts(g) == (4, 5, 2) and set(_face_sizes(g).tolist()) == {6}
    pos = g.values("pos")
    assert pos[3].tolist() in [((pos[a] + pos[b]) / 2).tolist()
                               for a, b in ((0, 1), (1, 2), (0, 2))]


def test_split_edge_leaves_quadrilaterals_on_triangles(std2):
    g = grid(3, 2, tri="right")
    apply_rule(g, "split_edge", std2, "once")
    assert 8 in set(_face_sizes(g).tolist())


def test_unsew_faces_tears_every_interior_edge(std2):
    g = grid(3, 2)
    report = apply_rule(g, "unsew_faces", std2)
    assert report.applied == 7  # interior edges of a 3x2 grid
    assert_valid(g)
    assert counts(g) == (24, 24, 6) and g.n_components() == 6
    assert g.is_free(g.darts(), 2).all()


def test_remove_face_after_tearing_it_free(std2):
    g = grid(3, 3)
    centre = int(g.cell_index("face").reps[4])
    face = g.darts_of_orbit(centre, "face")
    assert apply_rule(g, "remove_face", std2, "at", at=face).applied == 0  # still sewn
    assert apply_rule(g, "unsew_faces", std2, "at", at=face).applied == 4
    report = apply_rule(g, "remove_face", std2, "at", at=[centre], anchor="hook")
    assert report.applied == 1 and report.removed == 8
    assert_valid(g)
    assert counts(g) == (16, 24, 8)  # 16 vertices, 24 edges, a hole in the middle


def test_triangle_1to3(std2):
    g = grid(2, 2, tri="alternate")
    v, e, f = counts(g)
    before = g.copy()
    apply_rule(g, "triangle_1to3", std2)
    assert_valid(g)
    assert counts(g) == (v + f, e + 3 * f, 3 * f)
    centres = g.values("pos")[v:]  # new vertices come last (their darts are the largest)
    bary = np.array([before.values("pos")[np.unique(before.cell_index("vertex").labels[
        before.darts_of_orbit(r, "face")])].mean(axis=0)
        for r in before.cell_index("face").reps])
    np.testing.assert_allclose(np.sort(centres, axis=0), np.sort(bary, axis=0))
    assert_preserves_euler("triangle_1to3", before, std2)


def test_edge_flip_joins_the_opposite_vertices(std2):
    g = grid(1, 1, tri="right")  # the square (0,0)-(1,1) cut by one diagonal
    before = g.copy()
    diagonal = {tuple(before.dart_values("pos", d)) for d in before.darts()
                if not before.is_free(d, 2)}
    report = apply_rule(g, "edge_flip", std2)
    assert report.applied == 1
    assert_valid(g)
    assert counts(g) == counts(before)
    flipped = {tuple(g.dart_values("pos", d)) for d in g.darts() if not g.is_free(d, 2)}
    corners = {(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (1.0, 1.0, 0.0)}
    assert len(diagonal) == 2 and len(flipped) == 2
    assert diagonal | flipped == corners and not diagonal & flipped
    np.testing.assert_array_equal(g.values("pos"), before.values("pos"))
    assert_preserves_euler("edge_flip", before, std2)


def test_edge_flip_needs_two_triangles(std2):
    assert apply_rule(grid(2, 2), "edge_flip", std2).matches == 0


def _sewn_edges_between(g, points: np.ndarray) -> int:
    """Interior edges whose two ends are at given positions (e.g. the original points)."""
    ds = g.darts()
    sewn = ds[~g.is_free(ds, 2)]
    known = {tuple(p) for p in points}
    ends = [np.array([tuple(p) in known for p in g.dart_values("pos", d)])
            for d in (sewn, g.alpha(sewn, 0))]
    return int(np.count_nonzero(ends[0] & ends[1])) // 4  # 4 sewn darts per edge


def test_sqrt3_round(sqrt3):
    g = grid(3, 3, tri="alternate")
    v, e, f = counts(g)
    points = g.values("pos").copy()
    interior = _sewn_edges_between(g, points)
    apply_rule(g, "sqrt3_split", sqrt3)
    assert counts(g) == (v + f, e + 3 * f, 3 * f)
    assert int(g.values("sqrt3_centre").sum()) == f
    report = apply_rule(g, "sqrt3_flip", sqrt3)
    # every interior old edge is flipped once (its two sides are two candidates)
    assert report.applied == interior and report.matches == 2 * interior
    assert_valid(g)
    assert counts(g) == (v + f, e + 3 * f, 3 * f)
    assert _sewn_edges_between(g, points) == 0  # no interior edge joins two old vertices
    assert int(g.values("sqrt3_centre").sum()) == f


def test_sierpinski_levels(std2):
    g = triangle()
    area0 = 0.4
    for k in range(1, 6):
        report = apply_rule(g, "sierpinski", std2)
        assert report.applied == 3 ** (k - 1)
        assert g.count_cells("face") == 3 ** k and g.n_darts == 6 * 3 ** k
        assert_valid(g)
    pos = g.values("pos")
    v = g.cell_index("vertex").labels
    reps = g.cell_index("face").reps
    a = pos[v[reps]]
    b = pos[v[g.alpha(reps, 0)]]
    c = pos[v[g.alpha(reps, 1, 0)]]
    areas = np.linalg.norm(np.cross(b - a, c - a), axis=1) / 2
    np.testing.assert_allclose(areas, area0 / 4 ** 5)
    assert_preserves_euler("sierpinski", g, std2, change=2 * 3 ** 5)


# ------------------------------------------------------------------------------- 3D


def test_unsew_volumes(std3):
    g = from_spec("box:1x1x1:tet")
    n = g.count_cells("volume")
    report = apply_rule(g, "unsew_volumes", std3)
    assert report.applied > 0
    assert_valid(g)
    assert g.n_components() == n and g.is_free(g.darts(), 3).all()


def test_remove_volume_after_tearing_it_free(std3):
    g = from_spec("box:2x1x1:hex")
    first = int(g.cell_index("volume").reps[0])
    vol = g.darts_of_orbit(first, "volume")
    assert apply_rule(g, "remove_volume", std3, "at", at=vol).applied == 0
    assert apply_rule(g, "unsew_volumes", std3, "at", at=vol).applied == 1
    report = apply_rule(g, "remove_volume", std3, "at", at=[first], anchor="hook")
    assert report.removed == 48
    assert_valid(g)
    assert g.count_cells("volume") == 1 and counts(g) == (8, 12, 6, 1)


def test_split_edge_3d(std3):
    g = from_spec("box:1x1x1:tet")
    v, e, f, c = counts(g)
    before = g.copy()
    report = apply_rule(g, "split_edge", std3)
    assert report.applied == e
    assert_valid(g)
    assert counts(g) == (v + e, 2 * e, f, c)
    new = np.arange(before.size, g.size)
    mid = g.dart_values("pos", new)
    ends = g.dart_values("pos", g.alpha(new, 0)) + g.dart_values("pos", g.alpha(new, 1, 0))
    np.testing.assert_allclose(mid, ends / 2)
    assert_preserves_euler("split_edge", before, std3)


def test_tet_1to4(std3):
    g = tetrahedron()
    apply_rule(g, "tet_1to4", std3)
    assert_valid(g)
    assert counts(g) == (5, 10, 10, 4) and g.n_darts == 96
    np.testing.assert_allclose(g.values("pos")[4], [0.25, 0.25, 0.25])


def test_tet_1to4_on_a_box(std3):
    g = from_spec("box:2x1x1:tet")
    v, e, f, c = counts(g)
    before = g.copy()
    apply_rule(g, "tet_1to4", std3)
    assert_valid(g)
    assert counts(g) == (v + c, e + 4 * c, f + 6 * c, 4 * c)
    assert_preserves_euler("tet_1to4", before, std3)
