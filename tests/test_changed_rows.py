"""The rows a rewrite may change (``dirty.changed_rows``, ``dirty.stale_targets``,
``dirty.Change``): re-running only them after an event gives what a run on every row gives.

Each kernel (those of ``kernel_cases`` that do not read what they write, and kernels here
that read through every kind of link and reduction, in 2D and 3D) is run on every row of
a random triangle grid or tet box; an event of one or two rewrites at random darts follows
(tears, removals, splits that create vertices and set their values, flips that relink a0
and a1, a tear that sets values on the cells it keeps), and the kernel is re-run through
``Kernel.run_dirty`` with the event's :class:`Change` (the rewrites' recorded links, the
cells whose values they set).  Every embedding the kernel writes must equal (numpy back
end) a run on every row of a copy of the rewritten G-map from the embeddings' defaults, to
round-off (a reduction over a few rows may sum in another order).  Leaving out any of
``changed_rows``' cases (paths crossing a relinked link, reads of a changed value,
reductions, writes into relinked cells) or ``stale_targets``' row cells fails it.  A
second test shows what the change leaves out: after a tear (α2 only, values copied), a
kernel that reads through a0 and a1 only re-runs nothing, and one that reduces over the
vertices' a2 links re-runs the corners of the split vertices.
"""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.compile.dirty import changed_rows
from gmrules.engine.compile.kernels import build_kernel
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import box
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.engine.run.scheduler import event_change, valued_darts
from gmrules.rules.parser import parse
from gmrules.rules.symbols import Symbols, collect
from hypothesis import given, settings
from hypothesis import strategies as st
from kernel_cases import NUMBA_RULES, kernel_ir, random_gmap, symbols
from test_cell_index_update import _any_flip

# Kernels that read through every kind of link and reduction, written into outputs they
# do not read: a2 paths, reductions over vertices, faces and edges, `count`, a guard, `=`
# into the row's cell and `+=` / `max=` into other rows' cells.
SRC = """gmap 2
embedding pos : vec3 on vertex
embedding rest : vec3 on vertex
embedding mass : float on vertex
embedding k : float on <a0>
embedding l0 : float on <a0>
embedding cm : float on <a1>
embedding o_v : float on vertex
embedding o_e : float on <a0>
embedding o_f : float on face
embedding o_c : float on <a1>
embedding o_edge : float on edge
attribute vsum(v: vertex) {
    v.o_v = sum(v.<a1,a2>.cm) + count(v.<a1,a2>.k) * 0.1 + mean(v.<a0,a1>.mass)
        + v.a2.rest.x
}
attribute across(e: <a0>) when e.k > 0.3 {
    e.o_e = norm(e.a2.a0.pos - e.a1.a0.pos) + e.a2.l0
}
attribute facepush(f: face) {
    let a = norm(cross(f.a0.rest - f.rest, f.a1.a0.rest - f.rest))
    f.o_f = a + max(f.<a0,a1>.mass)
    f.a2.o_c += a
    f.a0.a2.o_v max= a
}
attribute edges(e: edge) {
    e.o_edge = e.a0.pos.x - e.pos.x + sum(e.<a1,a2>.cm) + min(e.<a0,a2>.k)
}
rule tear_and_set(n0: <a0>) {
    left  { n0 -a2- n1:<a0> }
    right { n0 -a2- n0  n1 -a2- n1 }
    n0.rest = n0.rest + vec3(0.1, 0, 0)
    n1.mass = 2 * n1.mass
    n0.cm = 0.5
}
"""
SOLID_SRC = """gmap 3
embedding pos : vec3 on vertex
embedding rest : vec3 on vertex
embedding mass : float on vertex
embedding vol : float on volume
embedding cm : float on <a1,a2>
embedding o_v : float on vertex
embedding o_t : float on volume
embedding o_c : float on <a1,a2>
embedding o_f : float on <a0,a1>
attribute tets(t: volume) {
    let e = norm(t.a0.rest - t.rest) + norm(t.a2.a1.a0.pos - t.pos)
    t.o_t = e * t.vol + sum(t.<a0,a1,a2>.mass) + count(t.<a0,a1,a2>.cm) * 0.01
    t.a0.o_v += e
    t.a3.o_c max= t.vol
}
attribute verts(v: vertex) {
    v.o_v = sum(v.<a1,a2,a3>.vol) + mean(v.<a1,a2,a3>.cm) + v.a3.a2.rest.y
}
attribute faces(f: <a0,a1>) {
    f.o_f = norm(f.a3.a0.pos - f.pos) + min(f.<a0,a1>.mass) + f.a3.vol
}
"""
SYMBOLS = symbols()
OWN = collect([parse(SRC)])
SOLID = collect([parse(SOLID_SRC)])
REWRITES_3D = [("std/topology3d", r) for r in ("unsew_volumes", "remove_volume", "tet_1to4",
                                               "split_edge_tet", "split_edge")]
CASES = [(SYMBOLS, n) for n in NUMBA_RULES
         if not kernel_ir(SYMBOLS, n).reads & {w.emb for w in kernel_ir(SYMBOLS, n).stores}]
CASES += [(OWN, n) for n in OWN.attributes]
REWRITES = [("", "tear_and_set"), ("std/topology2d", "unsew_faces"),
            ("std/topology2d", "remove_face"),
            ("std/topology2d", "split_edge_tri"), ("std/topology2d", "triangle_1to3"),
            ("std/topology2d", "split_edge"), ("std/topology2d", "sierpinski"),
            ("std/flip2d", "edge_flip"), ("std/sqrt3", "sqrt3_split"), ("std/sqrt3", "sqrt3_flip")]


def _whole(g: GMap, kernel) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    h = g.copy()
    for w in kernel.ir.stores:
        emb = h.embedding(w.emb)
        emb.values[...] = emb.default
    kernel.run(h, {})
    return {w.emb: h.values(w.emb) for w in kernel.ir.stores}


def _random_solid(symbols: Symbols, seed: int) -> GMap:
    """A 2 × 2 × 1 box of tets with random values on every declared embedding."""
    rng = np.random.default_rng(seed)
    g = box(2, 2, 1, kind="tet")
    g.values("pos")[:] += rng.uniform(-0.05, 0.05, g.values("pos").shape)
    for name, info in symbols.embeddings.items():
        if name != "pos":
            shape = (g.count_cells(info.orbit), *{"vec3": (3,)}.get(info.type, ()))
            g.add_embedding(name, info.type, info.orbit, values=rng.uniform(0.1, 1.0, shape))
    return g


def _rerun_equals_whole(g: GMap, kernel, rewrites, data: st.DataObject) -> None:  # type: ignore[no-untyped-def]
    """Run ``kernel`` on every row, make an event of the drawn rewrites (each at a few
    random darts), re-run the changed rows and compare with a run on every row."""
    for w in kernel.ir.stores:  # the state a run leaves: its outputs from the defaults
        g.embedding(w.emb).values[...] = g.embedding(w.emb).default
    kernel.run(g, {})
    version = g.version
    valued: dict[str, np.ndarray] = {}
    for path, rule in data.draw(st.lists(st.sampled_from(rewrites), min_size=1, max_size=2)):
        at = data.draw(st.lists(st.sampled_from(g.darts().tolist()), min_size=1, max_size=5))
        rep = apply_rule(g, rule, _any_flip(load_rules(path)) if path else OWN, "at", at=at)
        for name, cells in rep.valued.items():
            mask = valued_darts(g, name, cells)
            old = valued.get(name)
            if old is not None:
                mask[: old.size] |= old
            valued[name] = mask
    if g.version == version:
        return
    kernel.run_dirty(g, {}, np.zeros(0, np.int64), None, event_change(g, version, valued))
    for emb, want in _whole(g, kernel).items():
        # a row left out would be off by O(1); a reduction over a few rows may sum in
        # another order than over every row (1 ulp)
        np.testing.assert_allclose(g.values(emb), want, rtol=1e-13, atol=1e-13,
                                   err_msg=emb)


@pytest.mark.parametrize(("symbols", "name"), CASES, ids=[n for _, n in CASES])
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 50), data=st.data())
def test_rerunning_the_changed_rows_gives_the_whole_run(symbols: Symbols, name: str,
                                                        seed: int, data: st.DataObject
                                                        ) -> None:
    g = random_gmap(symbols, seed=seed, tri="alternate")
    kernel = build_kernel(kernel_ir(symbols, name), backend="numpy")
    _rerun_equals_whole(g, kernel, REWRITES, data)


@pytest.mark.parametrize("name", list(SOLID.attributes))
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 50), data=st.data())
def test_rerunning_the_changed_rows_of_a_solid_gives_the_whole_run(
        name: str, seed: int, data: st.DataObject) -> None:
    g = _random_solid(SOLID, seed)
    kernel = build_kernel(kernel_ir(SOLID, name), backend="numpy")
    _rerun_equals_whole(g, kernel, REWRITES_3D, data)


def test_a_tear_reruns_only_the_rows_that_read_through_what_it_changed() -> None:
    g = random_gmap(SYMBOLS, w=6, h=5, seed=1, tri="alternate")
    sewn = [int(d) for d in g.darts() if g.alphas[2][d] != d]
    version = g.version
    rep = apply_rule(g, "unsew_faces", load_rules("std/topology2d"), "at", at=sewn[::29])
    assert rep.applied and not any(c.size for c in rep.valued.values())  # values copied
    change = event_change(g, version, {n: valued_darts(g, n, c) for n, c in rep.valued.items()})
    assert change is not None
    orbits = {n: o for n, _, o in kernel_ir(SYMBOLS, "spring").embeddings}
    # spring (<a0> rows, a path through a0, writes into its vertices): the vertices it
    # writes into split, so the rows writing them run again; faces (a0, a1 only) do not
    faces = kernel_ir(SYMBOLS, "faces")
    assert changed_rows(faces, g, {n: o for n, _, o in faces.embeddings}, change).size == 0
    spring = changed_rows(kernel_ir(SYMBOLS, "spring"), g, orbits, change)
    assert 0 < spring.size < g.count_cells((0,))
    corner = kernel_ir(SYMBOLS, "corner")  # count(c.<a1,a2>.cm): the vertex's a2 links
    rows = changed_rows(corner, g, {n: o for n, _, o in corner.embeddings}, change)
    split = np.unique(g.cell_index((1, 2)).labels[change.relinked(g, (1, 2))])
    corners = np.unique(g.cell_index((1,)).labels[
        np.flatnonzero(np.isin(g.cell_index((1, 2)).labels, split))])
    np.testing.assert_array_equal(rows, corners)


def test_an_event_older_than_the_kept_changes_has_no_change(monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    """When the G-map no longer holds every change of an event (more rewrites than it
    keeps), ``event_change`` gives None and the re-runs fall back to the touched cells."""
    from gmrules.engine.gmap import gmap as gmap_module

    monkeypatch.setattr(gmap_module, "KEPT_CHANGES", 1)
    g = random_gmap(SYMBOLS, w=6, h=5, seed=3, tri="alternate")
    version = g.version
    rules = load_rules("std/topology2d")
    for _ in range(2):
        sewn = [int(d) for d in g.darts() if g.alphas[2][d] != d]
        assert apply_rule(g, "unsew_faces", rules, "at", at=sewn[:1]).applied
    assert g.changes_since(version) is None
    assert event_change(g, version, {}) is None
    assert event_change(g, g.version - 1, {}) is not None  # the last one is kept


@pytest.mark.parametrize("kept", [1, 8])
def test_a_program_reruns_what_a_recompute_gives_with_or_without_its_change(
        tmp_path, monkeypatch: pytest.MonkeyPatch, kept: int) -> None:  # type: ignore[no-untyped-def]
    """``apply { split_face; unsew }`` in a running scene: with every change kept the
    re-runs use the event's change, with one kept (the program made two) they fall back to
    the touched cells; both conserve the mass and equal a recompute from scratch."""
    from gmrules.engine.gmap import gmap as gmap_module
    from gmrules.engine.run import scheduler
    from test_rerun import TOTAL, _from_scratch, _run, _scene

    monkeypatch.setattr(gmap_module, "KEPT_CHANGES", kept)
    monkeypatch.setattr(scheduler, "WHOLE_RERUN", 1.0)  # the rows' path, whatever the size
    runner = _run(_scene(tmp_path, "{ split_face; unsew }", mode="", steps=2), "numpy")
    assert runner.report.rules["split_face"].applied >= 1
    assert (runner.plan.rerun_change is None) == (kept == 1)
    g = runner.gmap
    scratch = _from_scratch(runner)
    for name in ("mass", "amass", "fmass", "zmass"):
        assert abs(float(g.values(name).sum()) - TOTAL) <= 1e-12 * TOTAL, name
        np.testing.assert_allclose(g.values(name), scratch[name], rtol=1e-15, atol=0.0)
