"""Property tests of the G-map on random small meshes (strategies from ``testing/strategies.py``).

The cell counts are checked against a slow reference: a breadth-first search per orbit in
pure Python over lists, which shares no code with the numba union-find.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from gmrules.engine.errors import SewError
from gmrules.engine.gmap import GMap
from gmrules.testing.strategies import (
    SewOp,
    apply_ops,
    assert_gmaps_equal,
    assert_valid,
    darts,
    gmaps,
    relabel,
    sew_ops,
)
from hypothesis import given, note
from hypothesis import strategies as st

# ------------------------------------------------------------------------ the reference


def reference_orbits(g: GMap, orbit: tuple[int, ...]) -> list[list[int]]:
    """The orbits of a type by BFS, each a sorted list, listed by smallest dart."""
    alphas = g.alphas.tolist()
    alive = g.alive.tolist()
    seen = [False] * g.size
    orbits = []
    for start in range(g.size):
        if not alive[start] or seen[start]:
            continue
        seen[start] = True
        todo, cell = [start], [start]
        while todo:
            d = todo.pop()
            for a in orbit:
                e = alphas[a][d]
                if not seen[e]:
                    seen[e] = True
                    todo.append(e)
                    cell.append(e)
        orbits.append(sorted(cell))
    return orbits


def all_orbit_types(dim: int) -> list[tuple[int, ...]]:
    return [t for r in range(dim + 2) for t in itertools.combinations(range(dim + 1), r)]


def reference_euler(g: GMap) -> int:
    cells = [len(reference_orbits(g, tuple(a for a in range(g.dim + 1) if a != i)))
             for i in range(g.dim + 1)]
    return sum((-1) ** i * c for i, c in enumerate(cells))


# ------------------------------------------------------------------------- properties


@given(st.data())
def test_stays_valid_under_random_sew_unsew(data):
    g = data.draw(gmaps())
    assert_valid(g)
    for op in data.draw(sew_ops(g, max_ops=10)):
        note(repr(op))
        op.apply(g)
        assert_valid(g)


@given(st.data())
def test_unsew_then_sew_restores_alphas_and_values(data):
    g = data.draw(gmaps(max_ops=3))
    i = data.draw(st.integers(0, g.dim))
    sewn = g.darts()[~g.is_free(g.darts(), i)]
    if sewn.size == 0:
        return
    d = data.draw(st.sampled_from(sewn.tolist()))
    e = g.alpha(d, i)
    before = g.copy()
    g.unsew(d, i)
    assert_valid(g)
    if data.draw(st.booleans(), label="read embeddings in between"):
        for name in g.embeddings:
            g.values(name)
    assert g.is_sewable(d, e, i)
    g.sew(d, e, i)
    assert_valid(g)
    assert_gmaps_equal(before, g)


@given(st.data())
def test_is_sewable_agrees_with_sew(data):
    g = data.draw(gmaps(max_ops=2, embeddings=False))
    i = data.draw(st.integers(0, g.dim))
    d1, d2 = data.draw(darts(g)), data.draw(darts(g))
    before = g.alphas.copy()
    if g.is_sewable(d1, d2, i):
        g.sew(d1, d2, i)
        assert_valid(g)
        assert g.alpha(d1, i) == d2
    else:
        with pytest.raises(SewError):
            g.sew(d1, d2, i)
        np.testing.assert_array_equal(g.alphas, before)


@given(gmaps(max_cells=12, embeddings=False))
def test_cell_index_agrees_with_reference(g):
    for orbit in all_orbit_types(g.dim):
        ref = reference_orbits(g, orbit)
        idx = g.cell_index(orbit)
        assert idx.count == len(ref), orbit
        assert idx.reps.tolist() == [cell[0] for cell in ref], orbit
        for cid, cell in enumerate(ref):
            assert (idx.labels[cell] == cid).all(), (orbit, cid)
    assert g.euler_characteristic() == reference_euler(g)
    assert g.n_components() == len(reference_orbits(g, tuple(range(g.dim + 1))))


@given(st.data())
def test_darts_of_orbit_is_the_cell(data):
    g = data.draw(gmaps(embeddings=False))
    d = data.draw(darts(g))
    orbit = data.draw(st.sampled_from(all_orbit_types(g.dim)))
    labels = g.cell_index(orbit).labels[: g.size]
    expected = np.flatnonzero(labels == labels[d])
    np.testing.assert_array_equal(g.darts_of_orbit(d, orbit), expected)


@given(gmaps())
def test_embedding_values_follow_their_orbits(g):
    for name, emb in g.embeddings.items():
        labels = g.cell_index(emb.orbit).labels
        per_dart = g.dart_values(name, g.darts())
        np.testing.assert_array_equal(per_dart, g.values(name)[labels[g.darts()]])


@given(st.data())
def test_compact_preserves_everything_observable(data):
    g = data.draw(gmaps())
    seeds = data.draw(st.lists(darts(g), max_size=3), label="top cells to remove")
    if seeds:
        dead = g.darts_of_orbit(seeds, tuple(range(g.dim)))     # whole top cells
        if dead.size < g.n_darts:
            g.remove_darts(dead)
            assert_valid(g)
    before = g.copy()
    old = g.darts()
    remap = g.compact()
    assert_valid(g)
    np.testing.assert_array_equal(remap[old], np.arange(old.size))
    assert_gmaps_equal(before, g, up_to_compaction=True)
    assert g.n_cells() == before.n_cells()
    assert g.free_darts() == before.free_darts()
    assert g.euler_characteristic() == before.euler_characteristic()
    assert repr(g) == repr(before)
    for orbit in all_orbit_types(g.dim):
        a, b = before.cell_index(orbit), g.cell_index(orbit)
        np.testing.assert_array_equal(b.labels[remap[old]], a.labels[old])   # same cell ids
        np.testing.assert_array_equal(b.reps, remap[a.reps])
    for name in g.embeddings:
        np.testing.assert_array_equal(g.values(name), before.values(name))


@given(st.data())
def test_counts_do_not_depend_on_dart_numbering(data):
    g = data.draw(gmaps(max_cells=15))
    order = data.draw(st.permutations(g.darts().tolist()))
    h = relabel(g, order)
    assert_valid(h)
    assert h.n_cells() == g.n_cells()
    assert h.free_darts() == g.free_darts()
    assert h.n_components() == g.n_components()
    for name in g.embeddings:
        np.testing.assert_array_equal(h.dart_values(name, np.arange(len(order))),
                                      g.dart_values(name, order))


@given(st.data())
def test_recorded_ops_replay_on_a_copy(data):
    g = data.draw(gmaps(max_ops=0))
    ops = data.draw(sew_ops(g))
    assert all(isinstance(op, SewOp) for op in ops)
    a, b = apply_ops(g.copy(), ops), apply_ops(g.copy(), ops)
    assert_gmaps_equal(a, b)


@pytest.mark.parametrize("dim", [1, 2, 3])
@given(data=st.data())
def test_gmaps_strategy_honours_its_arguments(dim, data):
    max_cells = data.draw(st.integers(1, 8), label="max_cells")
    g = data.draw(gmaps(dim=dim, max_cells=max_cells, embeddings=False, max_ops=0,
                        remove=False))
    assert g.dim == dim
    assert not g.embeddings
    top = ("edge", "face", "volume")[dim - 1]
    assert 1 <= g.count_cells(top) <= max_cells
    assert g.n_components() == 1


# ---------------------------------------------------------- the helpers catch failures


def test_helpers_report_what_is_wrong():
    from conftest import make_polygons
    from gmrules.engine.errors import InvalidGMapError

    g = make_polygons([4, 4])
    h = g.copy()
    h.sew(0, 9, 2)
    with pytest.raises(AssertionError, match="alphas differ"):
        assert_gmaps_equal(g, h)
    h = g.copy()
    h.add_embedding("w", "float", "face")
    with pytest.raises(AssertionError, match="embedding names"):
        assert_gmaps_equal(g, h)
    h.link_alpha(0, 2, 2)
    with pytest.raises(InvalidGMapError):
        assert_valid(h)
    with pytest.raises(ValueError, match="no dart"):
        darts(g, sewn=2)
    with pytest.raises(ValueError, match="permutation"):
        relabel(g, [0, 1])
    with pytest.raises(ValueError, match="dimension"):
        gmaps(dim=4)
