"""Property tests: every standard rule keeps random G-maps valid, and applying it in one
batch equals applying its taken matches one after the other (same darts, alphas, alive mask
and embedding values)."""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.testing.rules import (
    assert_batch_equals_sequential,
    assert_keeps_valid,
    check_rule,
)
from gmrules.testing.strategies import relabel
from hypothesis import assume, given, settings
from hypothesis import strategies as st

FILES = {"std/topology2d": 2, "std/flip2d": 2, "std/topology3d": 3, "std/sqrt3": 2}
# Euler changes that hold on any G-map (a barycentric split only preserves it on closed
# cells, which random G-maps with unsewn faces need not have: see test_std_topology; nor
# does split_edge_tet, whose new faces and volumes need not be distinct cells where a
# random G-map sews a volume to itself: hypothesis found χ going from −1 to 0; its counts
# per split edge hold on tet meshes, where test_divide checks them).
EULER = {"split_edge": 0, "edge_flip": 0, "sqrt3_flip": 0}


@pytest.fixture(scope="module")
def programs():
    return {path: load_rules(path) for path in FILES}


CASES = [(path, name) for path in FILES for name in load_rules(path).rules]


@pytest.mark.parametrize(("path", "name"), CASES, ids=[f"{p[4:]}:{n}" for p, n in CASES])
def test_std_rule_on_random_gmaps(programs, path, name):
    check_rule(name, programs[path], dim=FILES[path], euler=EULER.get(name),
               max_examples=12, max_cells=10)


@settings(max_examples=20, deadline=None)
@given(st.integers(1, 4), st.integers(1, 3), st.sampled_from(["right", "alternate", "cross"]),
       st.integers(0, 2**32 - 1),
       st.sampled_from(["edge_flip", "split_edge", "unsew_faces", "triangle_1to3"]))
def test_overlapping_matches_on_shuffled_grids(w, h, kind, seed, name):
    """Triangle grids with shuffled dart numbers: many overlapping candidates, in every
    order, exercise the greedy selection."""
    assume(not (name == "edge_flip" and kind == "cross" and w == h == 1))  # next test
    symbols = load_rules("std/topology2d", "std/flip2d")
    g = grid(w, h, tri=kind)
    g = relabel(g, np.random.default_rng(seed).permutation(g.darts()))
    report = assert_batch_equals_sequential(name, g, symbols)
    assert report.applied > 0
    assert_keeps_valid(name, g, symbols)


def test_no_flip_makes_a_zero_area_triangle():
    """One square cut by both diagonals: its interior edges join the centre to a corner, and
    the centre lies on the other diagonal of every two triangles beside such an edge, so a
    flip would make a triangle of zero area: flip_quality refuses them all.  Two squares
    side by side have one edge between them whose quadrilateral (a rhombus) flips."""
    symbols = load_rules("std/flip2d")
    assert apply_rule(grid(1, 1, tri="cross"), "edge_flip", symbols).applied == 0
    assert apply_rule(grid(2, 1, tri="cross"), "edge_flip", symbols).applied == 1


@settings(max_examples=10, deadline=None)
@given(st.integers(1, 3), st.integers(1, 3), st.integers(0, 2**32 - 1))
def test_sqrt3_rounds_batch_equals_sequential(w, h, seed):
    symbols = load_rules("std/sqrt3")
    g = grid(w, h, tri="alternate")
    g = relabel(g, np.random.default_rng(seed).permutation(g.darts()))
    for _ in range(2):
        assert_batch_equals_sequential("sqrt3_split", g, symbols)
        apply_rule(g, "sqrt3_split", symbols)
        assert_batch_equals_sequential("sqrt3_flip", g, symbols)
        apply_rule(g, "sqrt3_flip", symbols)
        g.is_valid(raise_=True)
