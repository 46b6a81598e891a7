"""Kernels over one orbit type share their gathered dart paths and cell ids at a topology
version (``kernels.shared_paths``): the same values as a topology gathered alone (checked
against paths walked dart by dart here), the same arrays for a second kernel, and only
those a topology change kept carried over it (``test_patched_topology.py``)."""

from __future__ import annotations

import numpy as np
from gmrules.engine.compile.kernels import Topology, shared_paths
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.rules.ir import Path

PATHS = (Path("f", ()), Path("f", (0,)), Path("f", (0, 1)), Path("f", (1, 0)),
         Path("f", (0, 1, 2)))
FACE, VERTEX = (0, 1), (1, 2)


def _walked(g, reps: np.ndarray, alphas: tuple[int, ...]) -> list[int]:
    out = []
    for d in reps.tolist():
        for a in alphas:
            d = int(g.alphas[a, d])
        out.append(d)
    return out


def test_shared_paths_equal_paths_walked_dart_by_dart_and_are_reused() -> None:
    g = grid(3, 2, tri="alternate")
    reps = g.cell_index(FACE).reps
    first = Topology(g, PATHS, {"f": reps}, shared=shared_paths(g, FACE))
    alone = Topology(g, PATHS, {"f": reps})
    second = Topology(g, PATHS[::-1], {"f": reps}, shared=shared_paths(g, FACE))
    labels = g.cell_index(VERTEX).labels
    for k, p in enumerate(PATHS):
        walked = _walked(g, reps, p.alphas)
        assert first.darts[k].tolist() == walked == alone.darts[k].tolist()
        assert first.darts[k].dtype == alone.darts[k].dtype == np.int64
        assert first.cid(k, VERTEX).tolist() == [int(labels[d]) for d in walked]
        assert np.array_equal(first.cid(k, VERTEX), alone.cid(k, VERTEX))
        j = len(PATHS) - 1 - k
        if p.alphas:
            assert second.darts[j] is first.darts[k]
        assert second.cid(j, VERTEX) is first.cid(k, VERTEX)


def test_a_topology_change_starts_new_shared_paths() -> None:
    g = grid(3, 2, tri="alternate")
    before = shared_paths(g, FACE)
    Topology(g, PATHS, {"f": g.cell_index(FACE).reps}, shared=before)
    assert before and shared_paths(g, FACE) is before
    assert shared_paths(g, VERTEX) is not before
    assert apply_rule(g, "unsew_faces", load_rules("std/topology2d")).applied > 0
    after = shared_paths(g, FACE)
    assert after is not before and (0, 1, 2) not in after  # it crosses a2
    copy = g.copy()
    assert shared_paths(copy, FACE) is not shared_paths(g, FACE)


def test_a_reduction_between_two_indexes_a_rewrite_kept_is_not_gathered_again() -> None:
    """An unsew writes α2 only: the face and <a0> indexes are kept, so a new topology finds
    their face → <a0> CSR again (the same arrays), equal to one gathered from scratch; the
    vertex → face CSR (vertices split) is gathered again."""
    from gmrules.engine.compile.grouping import distinct_cells

    g = grid(4, 3, tri="alternate")
    before = Topology(g, [], {"n0": g.darts()})
    kept = before.red((0, 1), (0,))
    split = before.red((1, 2), (0, 1))
    sewn = [int(d) for d in g.darts() if g.alphas[2][d] != d][:6]
    assert apply_rule(g, "unsew_faces", load_rules("std/topology2d"), "at", at=sewn).applied
    after = Topology(g, [], {"n0": g.darts()})
    again = after.red((0, 1), (0,))
    assert again[0] is kept[0] and again[1] is kept[1]
    fresh = distinct_cells(g.cell_index((0, 1)).labels[: g.size],
                           g.cell_index((0,)).labels[: g.size],
                           g.count_cells((0, 1)), g.count_cells((0,)))
    for a, b in zip(again, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    assert after.red((1, 2), (0, 1))[0] is not split[0]
