"""Rows found from dirty darts (``engine/compile/reach.py``, ``dirty.dirty_rows``) and a
topology gathered at some rows (``topology.RowsTopology``), against whole-mesh scans written
here from their definitions; and the sorting set helpers (``engine/gmap/sets.py``) against
numpy's."""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pytest
from gmrules.engine.compile.backend_derivative import DerivativeProgram
from gmrules.engine.compile.dirty import dirty_rows, writers
from gmrules.engine.compile.kernels import Topology, build_kernel
from gmrules.engine.compile.reach import orbit_closure
from gmrules.engine.compile.topology import RowsTopology, reductions
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.sets import difference, distinct, union
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.testing.strategies import gmaps
from hypothesis import given, settings
from hypothesis import strategies as st
from kernel_cases import NUMBA_RULES, kernel_ir, random_gmap, symbols

SYMBOLS = symbols()


def _torn(seed: int) -> GMap:
    """A 4 × 3 triangle grid with random values, two edges torn and a face removed (dead
    darts below the high-water mark, cells of several shapes)."""
    g = random_gmap(SYMBOLS, seed=seed, tri="alternate")
    rules = load_rules("std/topology2d")
    sewn = [int(d) for d in g.darts() if g.alphas[2][d] != d]
    face = [int(d) for d in g.darts_of_orbit(0, "face") if g.alphas[2][d] != d]
    tear = [*face, *sewn[seed % 5 + 20: seed % 5 + 29: 8]]
    assert apply_rule(g, "unsew_faces", rules, "at", at=tear).applied
    assert apply_rule(g, "remove_face", rules, "at", at=[0]).applied
    assert (~g.alive[: g.size]).any()
    return g


def _walk(g: GMap, dart: int, alphas: tuple[int, ...]) -> int:
    for a in alphas:
        dart = int(g.alphas[a, dart])
    return dart


def _read_darts(g: GMap, k, rep: int) -> set[int]:  # type: ignore[no-untyped-def]
    """Every dart a row at ``rep`` reads (the definition of dirty.py's docstring): its own
    orbit, the end of each path, and the orbits it reduces over."""
    darts = {int(d) for d in g.darts_of_orbit(rep, k.orbit)}
    darts |= {_walk(g, rep, p.alphas) for p in k.paths}
    for path, orbit in reductions(k):
        darts |= {int(d) for d in g.darts_of_orbit(_walk(g, rep, k.paths[path].alphas), orbit)}
    return darts


@pytest.mark.parametrize("name", NUMBA_RULES)
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 20), share=st.floats(0.0, 0.3))
def test_the_rows_found_from_dirty_darts_are_those_that_read_one(name: str, seed: int,
                                                                  share: float) -> None:
    k = kernel_ir(SYMBOLS, name)
    g = _torn(seed)
    rng = np.random.default_rng(seed)
    live = g.darts()
    dirty = np.sort(rng.choice(live, max(1, int(share * live.size)), replace=False))
    mark = np.zeros(g.size, dtype=bool)
    mark[dirty] = True
    reps = g.cell_index(k.orbit).reps
    expect = [r for r, rep in enumerate(reps) if mark[list(_read_darts(g, k, int(rep)))].any()]
    np.testing.assert_array_equal(dirty_rows(k, g, dirty), expect)


@pytest.mark.parametrize("name", ["spring", "centred", "faces"])
@pytest.mark.parametrize("seed", [0, 3])
def test_the_writers_of_some_cells_are_the_rows_whose_store_lands_there(name: str,
                                                                          seed: int) -> None:
    k = kernel_ir(SYMBOLS, name)
    g = _torn(seed)
    whole = Topology(g, k.paths, {k.var: g.cell_index(k.orbit).reps})
    rng = np.random.default_rng(seed)
    for emb in sorted({w.emb for w in k.stores}):
        orbit = k.emb_type(emb)[1]
        stores = [w for w in k.stores if w.emb == emb]
        cells = rng.choice(g.count_cells(orbit), 3, replace=False)
        seeds = g.cell_index(orbit).reps[cells]
        expect = {r for w in stores for r in np.flatnonzero(np.isin(whole.cid(w.path, orbit),
                                                                    cells))}
        assert set(distinct(writers(k, g, stores, orbit, seeds)).tolist()) == expect


@pytest.mark.parametrize("name", NUMBA_RULES)
def test_a_topology_gathered_at_some_rows_holds_the_whole_ones_values_there(name: str
                                                                           ) -> None:
    k = kernel_ir(SYMBOLS, name)
    g = _torn(1)
    whole = Topology(g, k.paths, {k.var: g.cell_index(k.orbit).reps})
    rng = np.random.default_rng(1)
    rows = rng.choice(whole.n, max(1, whole.n // 4), replace=False)
    part = RowsTopology(g, k, rows[: rows.size // 2])
    part.fill(rows)  # gathered in two goes, the second with repeats
    np.testing.assert_array_equal(part.rows, np.sort(rows))
    at = part.rows
    for p in range(len(k.paths)):
        np.testing.assert_array_equal(part.darts[p][at], whole.darts[p][at])
    orbits = {o for _, _, o in k.embeddings} | {o for _, o in reductions(k)}
    for p in range(len(k.paths)):
        for o in orbits:
            np.testing.assert_array_equal(part.cid(p, o)[at], whole.cid(p, o)[at])
    for path, orbit in reductions(k):
        for cells_of in {o for _, _, o in k.embeddings}:
            off, cells = whole.red(orbit, cells_of)
            poff, pcells = part.red(orbit, cells_of)
            for o in part.cid(path, orbit)[at]:
                np.testing.assert_array_equal(pcells[poff[o]: poff[o + 1]],
                                              cells[off[o]: off[o + 1]])


@pytest.mark.parametrize("name", ["symplectic_euler", "features", "faces", "corner"])
def test_a_run_on_some_rows_writes_what_the_whole_run_writes_there(name: str) -> None:
    """Own-cell (``=``) stores only: the rows' cells get the whole run's values, the other
    cells keep theirs."""
    k = kernel_ir(SYMBOLS, name)
    a = random_gmap(SYMBOLS, seed=2, tri="alternate")
    b = a.copy()
    build_kernel(k, "numpy").run(a, {})
    rows = np.arange(0, a.count_cells(k.orbit), 3)
    build_kernel(k, "numpy").run(b, {}, rows=rows)
    index = a.cell_index(k.orbit)
    for w in k.stores:
        orbit = k.emb_type(w.emb)[1]
        assert orbit == k.orbit and not k.paths[w.path].alphas
        got, want, before = b.values(w.emb), a.values(w.emb), random_gmap(
            SYMBOLS, seed=2, tri="alternate").values(w.emb)
        mine = np.zeros(index.count, dtype=bool)
        mine[rows] = True
        np.testing.assert_allclose(got[mine], want[mine], rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(got[~mine], before[~mine])


def test_the_blocks_of_some_rows_are_the_whole_runs_rows() -> None:
    k = kernel_ir(SYMBOLS, "rest_spring")
    g = _torn(4)
    kernel = build_kernel(k, "numba")
    prog = DerivativeProgram(k, "pos")
    whole = prog.run(kernel, g, {})
    rows = np.arange(1, kernel.topology(g).n, 2)
    part = prog.run(kernel, g, {}, rows=rows)
    np.testing.assert_allclose(part, whole[rows], rtol=1e-13, atol=0.0)
    topo = RowsTopology(g, k, rows)
    for got, want in zip(prog.cell_ids_at(topo, rows), prog.cell_ids(kernel.topology(g)),
                         strict=True):
        np.testing.assert_array_equal(got, want[:, rows])


@settings(max_examples=40, deadline=None)
@given(g=gmaps(embeddings=False), data=st.data())
def test_an_orbit_closure_is_the_union_of_the_orbits(g: GMap, data: st.DataObject) -> None:
    live = g.darts()
    seeds = np.asarray(data.draw(st.lists(st.sampled_from(live.tolist()), max_size=6)),
                       dtype=np.int64)
    for r in range(g.dim + 2):
        for orbit in combinations(range(g.dim + 1), r):
            got = orbit_closure(g, seeds, orbit)
            assert got.size == np.unique(got).size
            want = g.darts_of_orbit(seeds, orbit) if seeds.size else np.zeros(0)
            np.testing.assert_array_equal(np.sort(got), want)


@given(a=st.lists(st.integers(-50, 50), max_size=40),
       b=st.lists(st.integers(-50, 50), max_size=40))
def test_the_sorting_set_helpers_agree_with_numpy(a: list[int], b: list[int]) -> None:
    x, y = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    np.testing.assert_array_equal(distinct(x), np.unique(x))
    np.testing.assert_array_equal(union(x, y), np.union1d(x, y))
    np.testing.assert_array_equal(difference(x, np.unique(y)), np.setdiff1d(x, y))
