"""``GMap.copy(live=True)``: a copy of the live darts only, renumbered in their order.

The reference is :meth:`GMap.compact` run on a deep copy (``copy()``): the same alphas, alive
mask, values seen from each live dart, cell counts and cell indexes (computed from scratch
there, carried across in the live copy), on random G-maps of the strategies with top cells
removed (their embeddings left at the topology before the removal, so that the copy's
labels of an older topology are remapped too) and on G-maps without dead darts (where the
live copy is the darts below the high-water mark, numbered as they are).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import box, grid
from gmrules.engine.mesh.write import frame_mesh
from gmrules.testing.strategies import assert_gmaps_equal, assert_valid, gmaps
from hypothesis import given
from hypothesis import strategies as st

TOP = {1: "edge", 2: "face", 3: "volume"}


def _orbit_types(dim: int) -> list[tuple[int, ...]]:
    return [t for r in range(dim + 2) for t in itertools.combinations(range(dim + 1), r)]


def _remove_top_cells(g: GMap, cells: list[int]) -> None:
    """Remove whole top cells (keeps the G-map valid); the embeddings are not brought to
    the new topology (they are moved when next read)."""
    reps = g.one_dart_per_cell(TOP[g.dim])
    if cells:
        g.remove_darts(g.darts_of_orbit(reps[cells], TOP[g.dim]))


def _state(g: GMap) -> tuple:
    """What a copy must leave as it was: arrays, version, embeddings' labels and versions."""
    return (g.alphas.copy(), g.alive.copy(), g.size, g.capacity, g.version,
            {k: (e.values.copy(), e.labels, e.version) for k, e in g.embeddings.items()})


def _assert_same_state(before: tuple, g: GMap) -> None:
    now = _state(g)
    for a, b in zip(before[:2], now[:2], strict=True):
        np.testing.assert_array_equal(a, b)
    assert before[2:5] == now[2:5]
    assert before[5].keys() == now[5].keys()
    for k, (values, labels, version) in before[5].items():
        np.testing.assert_array_equal(values, now[5][k][0])
        assert labels is now[5][k][1] and version == now[5][k][2]


def _assert_equals_compacted(c: GMap, g: GMap) -> None:
    """``c`` is ``g`` compacted: compared with ``compact()`` of a deep copy of ``g``."""
    want = g.copy()
    want.compact()
    n = want.size
    assert c.size == c.n_darts == n and c.capacity == max(n, 1)
    np.testing.assert_array_equal(c.alphas, want.alphas)
    np.testing.assert_array_equal(c.alive, want.alive)
    assert c.version == g.version
    assert_valid(c)
    for orbit in _orbit_types(g.dim):
        mine, theirs = c.cell_index(orbit), want.cell_index(orbit)
        np.testing.assert_array_equal(mine.labels[:n], theirs.labels[:n])
        np.testing.assert_array_equal(mine.reps, theirs.reps)
        assert np.all(mine.labels[n:] == -1)
    assert c.n_cells() == want.n_cells() == g.n_cells()
    assert sorted(c.embeddings) == sorted(want.embeddings)
    for name in want.embeddings:
        np.testing.assert_array_equal(c.dart_values(name, c.darts()),
                                      want.dart_values(name, want.darts()))
        np.testing.assert_array_equal(c.values(name), g.values(name))  # cell ids unchanged


@given(st.data())
def test_a_live_copy_is_the_compacted_gmap(data: st.DataObject) -> None:
    g = data.draw(gmaps())
    top = g.count_cells(TOP[g.dim])
    _remove_top_cells(g, data.draw(st.lists(st.integers(0, top - 1), max_size=top // 3,
                                            unique=True)) if top > 1 else [])
    before = _state(g)
    c = g.copy(live=True)
    _assert_same_state(before, g)  # the original is not brought up to date by the copy
    _assert_equals_compacted(c, g)


@given(gmaps(remove=False))
def test_without_dead_darts_a_live_copy_is_the_tight_copy(g: GMap) -> None:
    """No dart removed: the live copy keeps the darts' numbers, the darts below the
    high-water mark only."""
    g.add_darts(3)  # free darts: a high-water mark past the mesh, spare capacity after it
    assert g.n_darts == g.size <= g.capacity
    c = g.copy(live=True)
    assert c.capacity == c.size == g.size
    assert_gmaps_equal(c, g)
    _assert_equals_compacted(c, g)


def _torn_grid(dead: bool) -> GMap:
    """A 4 × 3 grid of triangles with a ``vel`` embedding, an interior face removed if
    ``dead``; every embedding at the current topology."""
    g = grid(4, 3, tri="alternate")
    g.add_embedding("vel", "vec3", "vertex",
                    values=np.arange(3.0 * g.count_cells("vertex")).reshape(-1, 3))
    if dead:
        _remove_top_cells(g, [7])
    for name in g.embeddings:
        g.values(name)
    return g


def test_the_embeddings_cell_indexes_are_carried_across() -> None:
    """The live copy's vertex index is the one its embeddings' labels come from (not built
    again), and equals the index computed from scratch (checked above)."""
    g = _torn_grid(dead=True)
    c = g.copy(live=True)
    index = c.cell_index("vertex")
    assert index.labels is c.embeddings["vel"].labels is c.embeddings["pos"].labels
    assert index.version == c.version == g.version


def test_a_live_copy_and_its_original_are_independent() -> None:
    for dead in (False, True):
        g = _torn_grid(dead)
        c = g.copy(live=True)
        vel, alphas = g.values("vel").copy(), g.alphas.copy()
        c.set_values("vel", np.zeros_like(c.values("vel")))
        c.embedding("pos").values[:] = -1.0  # written in place
        c.unsew(int(np.flatnonzero(c.alphas[2] != np.arange(c.size))[0]), 2)
        c.add_darts(4)
        np.testing.assert_array_equal(g.values("vel"), vel)
        np.testing.assert_array_equal(g.alphas, alphas)
        assert not np.any(g.values("pos") == -1.0)
        kept = c.values("pos").copy()
        g.embedding("pos").values[:] = 5.0
        g.remove_darts(g.darts_of_orbit(g.one_dart_per_cell("face")[0], "face"))
        np.testing.assert_array_equal(c.values("pos"), kept)
        assert c.n_darts == c.size


def test_a_live_copy_of_a_gmap_whose_darts_are_all_dead_is_empty() -> None:
    g = _torn_grid(dead=False)
    g.remove_darts(g.darts())
    c = g.copy(live=True)
    assert c.size == c.n_darts == 0 and c.capacity == 1 and c.is_valid()
    assert c.count_cells("vertex") == 0 and c.values("vel").shape == (0, 3)
    _assert_equals_compacted(c, g)
    new = c.add_darts(2)
    c.link_alpha(new[0], new[1], 0)
    assert c.is_valid() and g.n_darts == 0


def test_a_frame_of_a_live_copy_is_the_frame_of_its_original() -> None:
    """The last good frame is written from the live copy: the same points, cells and data
    as a frame of the G-map with its dead darts (a grid of triangles and a box of tets,
    some top cells removed; the 3D frame orients its tets by the positions)."""
    for g in (_torn_grid(dead=True), box(3, 2, 2, kind="tet")):
        if g.dim == 3:
            g.add_embedding("vel", "vec3", "vertex",
                            values=np.arange(3.0 * g.count_cells("vertex")).reshape(-1, 3))
            _remove_top_cells(g, [0, 5, 17])
        assert g.n_darts < g.size
        want, got = frame_mesh(g), frame_mesh(g.copy(live=True))
        np.testing.assert_array_equal(got.points, want.points)
        assert [b.type for b in got.cells] == [b.type for b in want.cells]
        for a, b in zip(got.cells, want.cells, strict=True):
            np.testing.assert_array_equal(a.data, b.data)
        assert got.point_data.keys() == want.point_data.keys() >= {"vel"}
        for k in want.point_data:
            np.testing.assert_array_equal(got.point_data[k], want.point_data[k])
        assert got.cell_data.keys() == want.cell_data.keys()
        for k in want.cell_data:
            for a, b in zip(got.cell_data[k], want.cell_data[k], strict=True):
                np.testing.assert_array_equal(a, b)


def test_a_copy_of_some_embeddings_holds_those_only() -> None:
    g = grid(3, 2, tri="alternate")
    g.add_embedding("vel", "vec3", "vertex", values=np.arange(3.0 * 12).reshape(12, 3))
    g.remove_darts(g.darts_of_orbit(g.one_dart_per_cell("face")[2], "face"))
    for live in (False, True):
        c = g.copy(live=live, embeddings=("vel",))
        assert set(c.embeddings) == {"vel"}
        np.testing.assert_array_equal(c.dart_values("vel", c.darts()),
                                      g.dart_values("vel", g.darts()))
        assert c.is_valid() and c.count_cells("vertex") == g.count_cells("vertex")
    with pytest.raises(KeyError):
        g.copy(embeddings=("nothing",))
