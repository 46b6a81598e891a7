"""Cell indexes updated after a rewrite (``orbits.update_cell_index``, ``GMap.rewritten``)
equal the indexes computed from scratch: the same ids, labels and representatives, bit for
bit, for every orbit type, after rules that create, remove, sew and unsew darts on random
G-maps, and in running scenes; a run that updates them ends in the state of one that
computes them again after each rewrite."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap import gmap as gmap_module
from gmrules.engine.gmap.orbits import CellIndex, compute_cell_index, update_cell_index
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.runner import Runner
from gmrules.engine.run.scene import setup_scene
from gmrules.rules import ast
from gmrules.testing.rules import check_rule
from test_cut import _random_cut_data
from test_fracture import _random_fracture_data

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _fresh(g: GMap, orbit: tuple[int, ...]) -> CellIndex:
    return compute_cell_index(g._alpha, g._alive, g.size, orbit, g.version)


def _same(a: CellIndex, b: CellIndex) -> bool:
    return (a.orbit == b.orbit and a.version == b.version and a.labels.dtype == b.labels.dtype
            and np.array_equal(a.labels, b.labels) and np.array_equal(a.reps, b.reps))


@pytest.fixture
def updates(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[int, ...]]]:
    """Every update made while the test runs is compared with the index computed from
    scratch; yields the orbit types updated, each followed by the number of rewrites the
    update spans (one entry per update)."""
    made: list[tuple[int, ...]] = []
    plain = GMap._updated

    def checked(self: GMap, old: CellIndex) -> CellIndex | None:
        got = plain(self, old)
        if got is not None:
            assert _same(got, _fresh(self, old.orbit)), old.orbit
            made.append((*old.orbit, self.version - old.version))
        return got

    monkeypatch.setattr(GMap, "_updated", checked)
    yield made


def _orbits(dim: int) -> list[tuple[int, ...]]:
    alphas = range(dim + 1)
    return [o for k in range(dim + 2) for o in itertools.combinations(alphas, k)]


def test_unsewn_faces_of_a_grid_update_every_orbit_type(updates: list[tuple[int, ...]]) -> None:
    g = grid(4, 3, tri="alternate")
    for orbit in _orbits(2):
        g.cell_index(orbit)
    rep = apply_rule(g, "unsew_faces", load_rules("std/topology2d"))
    assert rep.applied > 0
    for orbit in _orbits(2):
        assert _same(g.cell_index(orbit), _fresh(g, orbit))
    assert sorted(updates) == sorted((*o, 1) for o in _orbits(2))


def test_an_index_several_rewrites_old_is_updated_through_all_of_them(
        updates: list[tuple[int, ...]]) -> None:
    g = grid(3, 3, tri="alternate")
    symbols = load_rules("std/topology2d")
    g.cell_index((2,))
    for name in ("split_edge", "triangle_1to3", "unsew_faces"):
        assert apply_rule(g, name, symbols).applied > 0
    assert _same(g.cell_index((2,)), _fresh(g, (2,)))
    assert (2, 3) in updates  # once, through the three rewrites


def test_an_index_older_than_the_kept_changes_is_computed_again(
        updates: list[tuple[int, ...]]) -> None:
    g = grid(2, 2, tri="alternate")
    symbols = load_rules("std/topology2d")
    g.cell_index((1,))
    for _ in range(gmap_module.KEPT_CHANGES + 1):
        g.rewritten(np.zeros(0, np.int64))  # no link changed
    assert apply_rule(g, "unsew_faces", symbols).applied > 0
    assert _same(g.cell_index((1,)), _fresh(g, (1,)))
    assert not any(u[:-1] == (1,) for u in updates)


def test_a_change_by_sewing_is_computed_again(updates: list[tuple[int, ...]]) -> None:
    g = grid(2, 1)
    g.cell_index((0, 1))
    free = np.flatnonzero(g.alphas[2] == np.arange(g.size))
    g.unlink_alpha(int(free[0]), 0)  # a plain G-map change: no record, no update
    assert _same(g.cell_index((0, 1)), _fresh(g, (0, 1)))
    assert not updates


def test_a_rewrite_that_writes_only_a2_keeps_the_indexes_without_it(
        updates: list[tuple[int, ...]]) -> None:
    """An unsew writes α2 alone and creates no dart: the indexes of the orbit types without
    α2 are kept (the same arrays, the new version), and so are the values of embeddings on
    them; the others are updated."""
    g = grid(4, 3, tri="alternate")
    g.add_embedding("w", "float", (0,), values=np.arange(g.count_cells((0,)), dtype=float))
    w, pos = g.values("w"), g.values("pos")
    before = {o: g.cell_index(o) for o in _orbits(2)}
    assert apply_rule(g, "unsew_faces", load_rules("std/topology2d")).applied > 0
    for orbit, old in before.items():
        got = g.cell_index(orbit)
        assert got.version == g.version and _same(got, _fresh(g, orbit))
        kept = 2 not in orbit
        assert (got.labels is old.labels and got.reps is old.reps) == kept, orbit
    assert g.values("w") is w
    assert g.values("pos").shape[0] > pos.shape[0]  # moved onto the split vertices


def test_a_rewrite_that_creates_darts_keeps_no_index() -> None:
    g = grid(2, 2, tri="alternate")
    before = {o: g.cell_index(o) for o in _orbits(2)}
    assert apply_rule(g, "split_edge", load_rules("std/topology2d")).applied > 0
    for orbit, old in before.items():
        got = g.cell_index(orbit)
        assert got.labels is not old.labels and _same(got, _fresh(g, orbit)), orbit


def test_an_index_is_kept_only_through_changes_that_all_miss_its_alphas() -> None:
    """Two recorded changes (α2, then α0): an index of <a1> is kept through both, one of
    <a0, a1> is updated (the α0 change), and an embedding on <a1> keeps its values."""
    g = grid(2, 2, tri="alternate")
    a1, a01 = g.cell_index((1,)), g.cell_index((0, 1))
    g.add_embedding("c", "int", (1,), values=np.arange(a1.count))
    c = g.values("c")
    free = np.flatnonzero(g.alphas[2] != np.arange(g.size))[:1]
    other = g.alphas[2][free]
    g._alpha[2, free], g._alpha[2, other] = free, other
    g.rewritten(np.concatenate([free, other]), alphas=[2])
    g.rewritten(np.zeros(0, np.int64), alphas=[0])  # names α0, changes no link
    assert g.cell_index((1,)).labels is a1.labels
    assert g.values("c") is c and g.embedding("c").version == g.version
    got = g.cell_index((0, 1))
    assert got.labels is not a01.labels and _same(got, _fresh(g, (0, 1)))


def test_incomplete_changes_are_refused() -> None:
    """A new link whose other end is not among the changed darts leaves the re-labelled
    cells: no index, the caller computes it from scratch."""
    g = grid(2, 1)
    old = g.cell_index((1, 2))
    a, b = (int(d) for d in np.flatnonzero(g.alphas[2] == np.arange(g.size))[:2])
    g._alpha[2, a], g._alpha[2, b] = b, a
    assert update_cell_index(g._alpha, g._alive, g.size, old, np.array([a]), 1) is None
    got = update_cell_index(g._alpha, g._alive, g.size, old, np.array([a, b]), g.version)
    assert got is not None and _same(got, _fresh(g, (1, 2)))


def test_a_cell_split_with_one_end_named_is_never_labelled_wrong() -> None:
    """An α1 link cut with only one of its darts named: the vertex splits, and the part
    without a named dart is not walked; the update is refused (or right), never a stale
    label on that part."""
    g = grid(2, 1)
    old = g.cell_index((1, 2))
    a = int(np.flatnonzero(g.alphas[1] != np.arange(g.size))[0])
    b = int(g.alphas[1][a])
    g._alpha[1, a], g._alpha[1, b] = a, b
    fresh = compute_cell_index(g._alpha, g._alive, g.size, (1, 2), 1)
    assert fresh.count == old.count + 1
    got = update_cell_index(g._alpha, g._alive, g.size, old, np.array([a]), 1)
    assert got is None or _same(got, fresh)
    both = update_cell_index(g._alpha, g._alive, g.size, old, np.array([a, b]), 1)
    assert both is not None and _same(both, fresh)


def test_a_removed_representative_not_named_is_refused() -> None:
    g = grid(2, 1)
    old = g.cell_index((0, 1))
    g._alive[0] = False
    assert update_cell_index(g._alpha, g._alive, g.size, old, np.zeros(0, np.int64),
                             1) is None


RULES = [("std/topology2d", 2, None), ("std/topology3d", 3, None),
         ("std/flip2d", 2, None), ("std/sqrt3", 2, None),
         ("std/fracture2d", 2, _random_fracture_data),
         ("std/fracture3d", 3, _random_fracture_data)]
CASES = [(p, n, d, f) for p, d, f in RULES for n in load_rules(p).rules
         if p.startswith("std/topology") or n in ("edge_flip", "sqrt3_flip",
                                                   "fracture_split")]


@pytest.mark.parametrize(("path", "name", "dim", "prepare"), CASES,
                         ids=[f"{p[4:]}:{n}" for p, n, _, _ in CASES])
def test_updated_indexes_equal_fresh_ones_on_random_gmaps(
        updates: list[tuple[int, ...]], path: str, name: str, dim: int, prepare: object) -> None:
    kwargs = {"prepare": prepare} if prepare is not None else {}
    check_rule(name, _any_flip(load_rules(path)), dim=dim, max_examples=8, max_cells=8,
               **kwargs)
    assert updates  # the embeddings' indexes were updated after each rewrite


def _any_flip(symbols):
    """The program with ``flip_min`` (the flips' quality guard, when it declares it) below
    any flip_quality, so that the flips of random G-maps, whose positions are random, are
    made: what is tested here is the indexes after a rewrite, not the guard."""
    if "flip_min" not in symbols.params:
        return symbols
    low = ast.Param("flip_min", ast.Num(-1e300, "-1e300"))
    return dataclasses.replace(symbols, params={**symbols.params, "flip_min": low})


@pytest.mark.parametrize(("name", "dim"), [("std/cut2d", 2), ("std/cut3d", 3)])
def test_updated_indexes_equal_fresh_ones_after_cuts(
        updates: list[tuple[int, ...]], tmp_path: Path, name: str, dim: int) -> None:
    path = tmp_path / "cut.rules"
    path.write_text(f'gmap {dim}\nuse "{name}"\nparam snap = 0.015\n')
    symbols = load_rules(path)
    for rule in ("cut_free", "cut_remove", "cut_snap", "cut_separate"):
        check_rule(rule, symbols, dim=dim, max_examples=6, max_cells=8,
                   prepare=_random_cut_data)
    assert updates


SCENES = {  # a few steps of each, with events in them
    "tearing_cloth": ({"n": 6.0, "tear_strain": 0.05, "dt": 0.005}, 30, "unsew_faces"),
    "fracturing_beam": ({"toughness": 1e-3, "ramp": 0.01}, 30, "fracture_split"),
    "cut_plate": ({}, 130, "cut_separate"),
    "adaptive_cloth": ({"n": 8.0}, 250, "refine_edge_tri"),
}


def _final(tmp_path: Path, scene: str, backend: str, fresh: bool,
           monkeypatch: pytest.MonkeyPatch) -> Runner:
    over, steps, _ = SCENES[scene]
    with monkeypatch.context() as m:
        if fresh:
            m.setattr(GMap, "_updated", lambda self, old: None)
        runner = Runner(setup_scene(EXAMPLES / f"{scene}.rules", overrides=over),
                        RunOptions(steps=steps, backend=backend,
                                   out_dir=tmp_path / f"{backend}{fresh}"))
        runner.run()
    return runner


# the cut plate on numba is the slowest pair of runs (about 40 s cold on 2 busy cores): its
# numpy twin stays in the default run
RUNS = [pytest.param(scene, backend, marks=pytest.mark.slow)
        if (scene, backend) == ("cut_plate", "numba") else (scene, backend)
        for scene in sorted(SCENES) for backend in ("numba", "numpy")]


@pytest.mark.parametrize(("scene", "backend"), RUNS)
def test_a_run_that_updates_equals_one_that_recomputes(
        updates: list[tuple[int, ...]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        scene: str, backend: str) -> None:
    """Tears, fractures, cuts and splits: the same G-map, embeddings and cell indexes, bit
    for bit, whether the indexes were updated after each rewrite or computed again."""
    updated = _final(tmp_path, scene, backend, False, monkeypatch)
    assert updates  # each compared with the index from scratch by the fixture
    fresh = _final(tmp_path, scene, backend, True, monkeypatch)
    assert updated.report.rules[SCENES[scene][2]].applied > 0
    a, b = updated.gmap, fresh.gmap
    assert np.array_equal(a.alphas, b.alphas) and np.array_equal(a.alive, b.alive)
    assert a.embeddings.keys() == b.embeddings.keys()
    for name, emb in a.embeddings.items():
        assert np.array_equal(emb.values, b.embedding(name).values), name
    for orbit in _orbits(a.dim):
        assert _same(a.cell_index(orbit), b.cell_index(orbit))
