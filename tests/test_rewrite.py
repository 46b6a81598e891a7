"""Batch rewriting: dart numbering, deletions, link writes, embeddings across a rewrite and
the touched cells."""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.mesh import from_cells
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.rules.parser import parse
from gmrules.rules.symbols import collect
from gmrules.testing.strategies import relabel

from tests.conftest import make_polygons


def rule_of(text: str, dim: int = 2, decls: str = "embedding pos : vec3 on vertex"):
    symbols = collect([parse(f"gmap {dim}\n{decls}\n{text}")])
    return next(iter(symbols.rules.values())), symbols


@pytest.fixture(scope="module")
def std2():
    return load_rules("std/topology2d")


def two_free_triangles():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [3, 0, 0], [4, 0, 0], [3, 1, 0]], float)
    return from_cells(pts, {"triangle": [[0, 1, 2], [3, 4, 5]]})


def test_new_darts_are_match_major_then_node_then_row(std2):
    g = two_free_triangles()
    base = g.size
    report = apply_rule(g, "sierpinski", std2)
    assert report.applied == 2 and report.created == 24
    faces = two_free_triangles().cell_index("face")
    for m in range(2):
        rows = np.flatnonzero(faces.labels[:base] == m)  # ascending hook darts
        start = base + 12 * m                             # K=2 nodes x 6 rows per match
        m0 = start + np.arange(6)
        m1 = start + 6 + np.arange(6)
        np.testing.assert_array_equal(g.alphas[0, rows], m0)    # n0 -a0- m0
        np.testing.assert_array_equal(g.alphas[1, m0], m1)      # m0 -a1- m1
    assert g.is_valid()


def test_one_version_bump_per_batch(std2):
    g = grid(3, 3, tri="right")
    v = g.version
    apply_rule(g, "triangle_1to3", std2)
    assert g.version == v + 1


def test_deleting_frees_the_neighbours_outside_the_match():
    # Not a checked rule (the deleted node does not carry a2): the engine still frees the
    # links that pointed into the removed darts.
    rule, symbols = rule_of("rule cut(n0: <a0,a1>) { left { n0 } right { } }")
    g = grid(3, 1)
    middle = int(g.cell_index("face").reps[1])
    report = apply_rule(g, rule, symbols, "at", at=[middle], anchor="hook")
    assert report.removed == 8 and g.n_darts == 16
    g.is_valid(raise_=True)
    assert g.count_cells("face") == 2 and g.n_components() == 2
    # the corner vertices of the removed face lost darts: all four are touched
    assert report.touched[(1, 2)].size == 4


def test_split_copies_values_and_new_cells_take_expression_or_default(std2):
    g = grid(2, 1)
    g.add_embedding("tag", "int", (1,), default=7)          # corners of faces
    g.set_values("tag", np.arange(g.count_cells((1,))) + 100)
    g.add_embedding("w", "float", "face", values=[1.5, 2.5])
    before = g.copy()
    apply_rule(g, "split_edge", std2)
    # faces keep their value (a face with old and new darts keeps its old value)
    np.testing.assert_array_equal(g.dart_values("w", before.darts()),
                                  before.dart_values("w", before.darts()))
    # old corners keep their tag, the corners at new vertices (only new darts) get 7
    old = before.darts()
    np.testing.assert_array_equal(g.dart_values("tag", old), before.dart_values("tag", old))
    new = np.arange(before.size, g.size)
    assert np.all(g.dart_values("tag", new) == 7)
    # new vertices at the midpoints
    pos = g.dart_values("pos", new)
    ends = (g.dart_values("pos", g.alpha(new, 0)) + g.dart_values("pos", g.alpha(new, 1, 0)))
    np.testing.assert_allclose(pos, ends / 2)


def test_unsew_copies_the_value_of_a_split_vertex(std2):
    g = grid(1, 2)  # two quads, one interior edge with both ends on the boundary
    g.add_embedding("vel", "vec3", "vertex", values=np.arange(18.0).reshape(6, 3))
    before = g.copy()
    apply_rule(g, "unsew_faces", std2)
    assert g.count_cells("vertex") == 8
    ds = before.darts()
    np.testing.assert_array_equal(g.dart_values("vel", ds), before.dart_values("vel", ds))


MOVING_FLIP = """
rule flip_moving(n0: <a0>) {
    left  { n0 -a2- n3:<a0>  n0 -a1- n1:<_> -a0- n2:<a1>  n3 -a1- n4:<_> -a0- n5:<a1> }
    right { n0:<a2> -a0- n3:<a2>  n2:<_> -a1- n0  n5:<_> -a1- n3
            n1 -a1- n4  n1 -a0- n2  n4 -a0- n5 }
}
"""


def test_a_cell_mixing_old_cells_takes_the_majority():
    # The diagonal's darts move from vertices A, B to C, D: C's new vertex holds two of its
    # own old darts and one of A and of B, so C's values win (not the smallest dart's).
    rule, symbols = rule_of(MOVING_FLIP)
    g = grid(1, 1, tri="right")
    ds = g.darts()
    sewn = ~g.is_free(ds, 2)
    g = relabel(g, np.r_[ds[sewn], ds[~sewn]])  # the diagonal's darts first: the smallest
    before = g.copy()
    report = apply_rule(g, rule, symbols)
    assert report.applied == 1
    g.is_valid(raise_=True)
    n2 = before.alpha(before.alpha(report.taken[0], 1), 0)  # C, in the old state
    np.testing.assert_array_equal(g.dart_values("pos", [report.taken[0]]),
                                  before.dart_values("pos", [n2]))
    assert sorted(map(tuple, g.values("pos"))) == sorted(map(tuple, before.values("pos")))


def test_merged_orbits_take_the_expression():
    rule, symbols = rule_of(MOVING_FLIP.replace("n4 -a0- n5 }", "n4 -a0- n5 }\n"
                                                "n0.pos = vec3(9, 9, 9)"))
    g = grid(1, 1, tri="right")
    report = apply_rule(g, rule, symbols)
    assert np.all(g.dart_values("pos", [report.taken[0]]) == 9)


def test_expression_reads_the_state_before_the_rewrite(std2):
    g = two_free_triangles()
    apply_rule(g, "sierpinski", std2)
    pts = {tuple(p) for p in g.values("pos")}
    assert (0.5, 0.0, 0.0) in pts and (0.5, 0.5, 0.0) in pts and (3.5, 0.5, 0.0) in pts


def test_touched_cells_of_one_edge_split(std2):
    g = grid(2, 1)
    g.add_embedding("w", "float", "face")
    index = g.cell_index((2,))
    d = int(index.reps[0])
    report = apply_rule(g, "split_edge", std2, "at", at=[d], anchor="hook")
    vertex = g.cell_index("vertex")
    assert report.touched[(1, 2)].size == 3  # both ends and the new vertex
    assert vertex.labels[g.size - 1] in report.touched[(1, 2)]
    assert report.touched[(0, 1)].size == 1  # the one face around a boundary edge


def test_rules_create_embeddings_they_write():
    rule, symbols = rule_of("""
        rule mark(n0: <a0,a1>) { left { n0 -a2- n0 } right { n0 -a2- n0 }
                                n0.hot = true }""",
                            decls="embedding pos : vec3 on vertex\n"
                                  "embedding hot : bool on face = false")
    g = make_polygons([3, 4])
    g.add_embedding("pos", "vec3", "vertex")
    apply_rule(g, rule, symbols, "once")
    assert g.values("hot").tolist() == [True, False]
