"""Random sequences of rewrites on random G-maps: after each rewrite, every cell index read
(updated from the one before, through one or several rewrites, or kept when the rewrite
wrote none of its alphas) equals the index computed from scratch, the embedding values per
dart equal those of the plain-Python reference rewriter (tests/reference_rewriter.py,
which moves values from scratch and shares no code with the engine), and the touched cells
hold every changed, created or re-linked dart and every survivor of a cell that lost one."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from contextlib import contextmanager
from functools import cache

import numpy as np
import pytest
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.orbits import CellIndex, compute_cell_index
from gmrules.engine.rewrite.apply import apply_rule, load_rules, prepare_embeddings
from gmrules.engine.rewrite.rule_eval import param_values
from gmrules.testing import gmaps
from hypothesis import HealthCheck, event, given, note, settings
from hypothesis import strategies as st

from tests.reference_rewriter import apply_reference, dicts_of
from tests.test_reference_rewriter import _assert_same, _policies, _randomize

#: rules that only re-link (unsew: the indexes without a2 / a3 are kept), create, remove,
#: and mix old cells (the flip's vertices and edges take the majority's value)
PROGRAMS = {
    2: (("std/topology2d", "std/flip2d"),
        ("unsew_faces", "split_edge", "split_edge_tri", "remove_face", "triangle_1to3",
         "edge_flip")),
    3: (("std/topology3d",),
        ("unsew_volumes", "split_edge", "remove_volume", "tet_1to4")),
}


@cache
def _symbols(dim: int):
    return load_rules(*PROGRAMS[dim][0])


def _orbits(dim: int) -> list[tuple[int, ...]]:
    return [o for k in range(dim + 2) for o in itertools.combinations(range(dim + 1), k)]


def _fresh(g: GMap, orbit: tuple[int, ...]) -> CellIndex:
    return compute_cell_index(g._alpha, g._alive, g.size, orbit, g.version)


@contextmanager
def _counting_updates() -> Iterator[list[int]]:
    """Counts the cell indexes made from the one before (``GMap._updated`` not None)."""
    made: list[int] = []
    plain = GMap._updated

    def counted(self: GMap, old: CellIndex) -> CellIndex | None:
        got = plain(self, old)
        made.extend([1] if got is not None else [])
        return got

    GMap._updated = counted  # type: ignore[method-assign]
    try:
        yield made
    finally:
        GMap._updated = plain  # type: ignore[method-assign]


def _check_touched(before: GMap, g: GMap, touched: dict[tuple[int, ...], np.ndarray]) -> None:
    """The touched cells hold every dart created or re-linked, and every survivor of a cell
    that lost a dart (from the indexes of before and after, computed from scratch)."""
    n = before.size
    alive0 = before.alive
    alive1 = g.alive[:n]
    relinked = alive0 & alive1 & np.any(g.alphas[:, :n] != before.alphas, axis=0)
    darts = np.concatenate([np.flatnonzero(relinked), n + np.flatnonzero(g.alive[n:])])
    removed = np.flatnonzero(alive0 & ~alive1)
    for orbit, cells in touched.items():
        new = _fresh(g, orbit).labels
        old = _fresh(before, orbit).labels
        lost = np.isin(old[:n], old[removed]) & alive1 & (old[:n] >= 0)
        want = np.union1d(new[darts], new[:n][lost])
        missing = np.setdiff1d(want, cells)
        assert not missing.size, f"{orbit}: cells {missing[:8]} not touched"
        assert np.array_equal(cells, np.unique(cells)), orbit


@pytest.mark.parametrize("dim", [2, 3])
@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_each_rewrite_of_a_sequence_gives_fresh_indexes_and_the_reference_values(
        dim: int, data: st.DataObject) -> None:
    symbols = _symbols(dim)
    names = PROGRAMS[dim][1]
    g = data.draw(gmaps(dim=dim, max_cells=6, max_ops=3), label="gmap")
    sequence = data.draw(st.lists(st.sampled_from(names), min_size=1, max_size=4),
                         label="rules")
    for name in names:
        prepare_embeddings(g, name, symbols)
    _randomize(g, np.random.default_rng(data.draw(st.integers(0, 2**32 - 1), label="seed")))
    params = param_values(symbols, {"flip_min": -1e300} if dim == 2 else None)
    orbits = _orbits(dim)
    applied_any = False
    with _counting_updates() as made:
        for name in sequence:
            for orbit in data.draw(st.sets(st.sampled_from(orbits)), label="read"):
                got = g.cell_index(orbit)  # updated through every rewrite since its read
                want = _fresh(g, orbit)
                assert np.array_equal(got.labels, want.labels), orbit
                assert np.array_equal(got.reps, want.reps), orbit
            before = g.copy()
            want_values, applied = apply_reference(dicts_of(g), symbols.rules[name],
                                                   dict(params), policies=_policies(symbols))
            report = apply_rule(g, name, symbols, params=params)
            note(f"{name}: {report.applied} applied, +{report.created} -{report.removed}")
            event(f"{name} applied" if report.applied else f"{name} not applied")
            assert report.applied == applied
            applied_any |= applied > 0
            _assert_same(dicts_of(g), want_values)
            _check_touched(before, g, report.touched)
        for orbit in orbits:
            got, want = g.cell_index(orbit), _fresh(g, orbit)
            assert np.array_equal(got.labels, want.labels) and np.array_equal(
                got.reps, want.reps), orbit
    assert made or not applied_any  # the embeddings' indexes, at least, were updated
