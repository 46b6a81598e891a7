"""What a kernel's topology carries through a rewrite instead of gathering it again.

- The reduction CSRs (``Topology.red``: the distinct cells of one type inside each orbit of
  another) are patched from the CSR before the rewrite (``grouping.patch_distinct``)
  through the updated cell indexes' :class:`Relabel`: checked bit for bit against
  ``distinct_cells`` from scratch after every std rule that changes topology, on random
  G-maps, for every pair of cell types.
- The shared dart paths and cell ids (``shared_paths``) of a row orbit that a rewrite left
  alone are carried to the new topology version when the rewrite wrote none of their
  alphas, and dropped otherwise; cell ids into cells it changed are renumbered through
  the index's :class:`Relabel` (``gather.relabeled``).  Checked against a topology
  gathered alone after random rewrites.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from gmrules.engine.compile import topology
from gmrules.engine.compile.grouping import distinct_cells
from gmrules.engine.compile.topology import Topology, shared_paths
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.rules.ir import Path
from gmrules.testing.strategies import gmaps
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st


def _fresh(g: GMap, orbit: tuple[int, ...], cells_of: tuple[int, ...]
           ) -> tuple[np.ndarray, np.ndarray]:
    io, ie = g.cell_index(orbit), g.cell_index(cells_of)
    n = g.size
    return distinct_cells(io.labels[:n], ie.labels[:n], io.count, ie.count)


def _pairs(dim: int) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    cells = [tuple(a for a in range(dim + 1) if a != i) for i in range(dim + 1)]
    cells += [(1, dim) if dim > 1 else (0,)]  # a corner-like type
    return [(o, e) for o, e in itertools.product(cells, cells) if o != e]


RULES = {2: ("std/topology2d", ["unsew_faces", "remove_face", "split_edge_tri",
                                "triangle_1to3"]),
         3: ("std/topology3d", ["unsew_volumes", "remove_volume", "tet_1to4"])}


@pytest.fixture
def patched(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the CSRs patched while the test runs."""
    made: list[int] = []
    plain = topology._patched_red

    def counted(*args: object) -> object:
        got = plain(*args)  # type: ignore[arg-type]
        if got is not None:
            made.append(1)
        return got

    monkeypatch.setattr(topology, "_patched_red", counted)
    return made


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_patched_reductions_equal_fresh_ones_after_every_std_rewrite(
        patched: list[int], data: st.DataObject) -> None:
    dim = data.draw(st.sampled_from([2, 3]))
    g = data.draw(gmaps(dim=dim, max_cells=12, max_ops=0))
    path, names = RULES[dim]
    symbols = load_rules(path)
    pairs = _pairs(dim)
    topology._KEPT_RED.clear()
    for _ in range(3):
        for o, e in pairs:  # the CSRs of this version, kept for the next
            got = Topology(g, [], {"n0": g.darts()}).red(o, e)
            for a, b in zip(got, _fresh(g, o, e), strict=True):
                np.testing.assert_array_equal(a, b)
        _same_paths_and_ids(g, dim)
        rule = data.draw(st.sampled_from(names))
        darts = g.darts()
        at = data.draw(st.lists(st.sampled_from(darts.tolist()), min_size=1, max_size=4))
        apply_rule(g, rule, symbols, "at", at=at)
    for o, e in pairs:
        got = Topology(g, [], {"n0": g.darts()}).red(o, e)
        for a, b in zip(got, _fresh(g, o, e), strict=True):
            np.testing.assert_array_equal(a, b)
    _same_paths_and_ids(g, dim)


def _same_paths_and_ids(g: GMap, dim: int) -> None:
    """The shared paths and cell ids (carried, patched or gathered) equal ones gathered
    alone, for every cell type's rows and ids."""
    cells = [tuple(a for a in range(dim + 1) if a != i) for i in range(dim + 1)]
    paths = [Path("r", al) for al in [(0,), (0, 1), (1, 0), (0, 1, 2), (2, 1, 0), (dim,)]]
    for rows in cells:
        reps = g.cell_index(rows).reps
        shared = Topology(g, paths, {"r": reps}, shared=shared_paths(g, rows))
        alone = Topology(g, paths, {"r": reps})
        for k in range(len(paths)):
            np.testing.assert_array_equal(shared.darts[k], alone.darts[k])
            for o in cells:
                np.testing.assert_array_equal(shared.cid(k, o), alone.cid(k, o))


def test_a_split_vertex_patches_its_csrs_and_keeps_the_others() -> None:
    """Unsewing faces of a grid (α2 only) splits vertices: the vertex → face and face →
    vertex CSRs are patched (not gathered from the darts again), equal to fresh ones."""
    g = grid(6, 5, tri="alternate")
    topology._KEPT_RED.clear()
    vf = Topology(g, [], {"n0": g.darts()}).red((1, 2), (0, 1))
    Topology(g, [], {"n0": g.darts()}).red((0, 1), (1, 2))
    sewn = [int(d) for d in g.darts() if g.alphas[2][d] != d]
    assert apply_rule(g, "unsew_faces", load_rules("std/topology2d"), "at",
                      at=sewn[::7]).applied
    assert g.cell_index((1, 2)).since is not None  # the vertices were updated, not redone
    calls: list[int] = []
    plain = topology.distinct_cells
    topology.distinct_cells = lambda *a, **k: calls.append(1) or plain(*a, **k)
    try:
        after = Topology(g, [], {"n0": g.darts()})
        got_vf = after.red((1, 2), (0, 1))
        got_fv = after.red((0, 1), (1, 2))
    finally:
        topology.distinct_cells = plain
    assert not calls
    assert got_vf[0].shape[0] > vf[0].shape[0]  # more vertices now
    for got, o, e in ((got_vf, (1, 2), (0, 1)), (got_fv, (0, 1), (1, 2))):
        for a, b in zip(got, _fresh(g, o, e), strict=True):
            np.testing.assert_array_equal(a, b)


PATHS = (Path("f", (0,)), Path("f", (0, 1)), Path("f", (0, 1, 2)))
FACE, VERTEX, EDGE = (0, 1), (1, 2), (0, 2)


def test_shared_paths_a_rewrite_kept_are_carried_and_the_others_dropped() -> None:
    g = grid(4, 3, tri="alternate")
    reps = g.cell_index(FACE).reps
    before = Topology(g, PATHS, {"f": reps}, shared=shared_paths(g, FACE))
    cids = {(k, o): before.cid(k, o) for k in range(3) for o in (FACE, VERTEX)}
    Topology(g, PATHS[:1], {"f": g.cell_index(EDGE).reps}, shared=shared_paths(g, EDGE))
    old = shared_paths(g, FACE)
    sewn = [int(d) for d in g.darts() if g.alphas[2][d] != d]
    assert apply_rule(g, "unsew_faces", load_rules("std/topology2d"), "at",
                      at=sewn[::5]).applied
    new = shared_paths(g, FACE)
    assert new is not old
    # paths through a0, a1 from the faces' darts, and the face ids there: the same arrays
    assert new[(0,)] is old[(0,)] and new[(0, 1)] is old[(0, 1)]
    assert (0, 1, 2) not in new  # it crosses a2, which the unsew wrote
    assert new[("cid", (0, 1), FACE)] is cids[(1, FACE)]
    assert ("cid", (0, 1), VERTEX) not in new  # a vertex orbit holds a2 links:
    assert ("stale", (0, 1), VERTEX) in new  # the old ids, renumbered when asked for
    used: list[int] = []
    plain = topology.relabeled
    topology.relabeled = lambda *a: used.append(1) or plain(*a)
    try:
        Topology(g, PATHS, {"f": g.cell_index(FACE).reps}, shared=new).cid(1, VERTEX)
    finally:
        topology.relabeled = plain
    assert used
    assert not shared_paths(g, EDGE)  # the edges hold a2 links: nothing carried
    after = Topology(g, PATHS, {"f": g.cell_index(FACE).reps}, shared=new)
    alone = Topology(g, PATHS, {"f": g.cell_index(FACE).reps})
    for k in range(3):
        np.testing.assert_array_equal(after.darts[k], alone.darts[k])
        for o in (FACE, VERTEX):
            np.testing.assert_array_equal(after.cid(k, o), alone.cid(k, o))


def test_shared_paths_are_not_carried_through_created_darts() -> None:
    g = grid(3, 2, tri="alternate")
    Topology(g, PATHS[:2], {"f": g.cell_index(FACE).reps}, shared=shared_paths(g, FACE))
    assert shared_paths(g, FACE)
    assert apply_rule(g, "triangle_1to3", load_rules("std/topology2d"), "at",
                      at=[0]).applied
    assert not shared_paths(g, FACE)
