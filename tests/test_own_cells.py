"""Own-cell writes are visible to the later statements of a row; every other read sees the
state before the rule, and reductions land after it (DESIGN.md §3.2, rules/own_cells.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.compile.fused_step import FusedRun
from gmrules.engine.compile.kernels import build_kernel
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import polyline
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene
from gmrules.rules import ir
from gmrules.rules.check import check_text
from gmrules.rules.compile import lower_attribute
from gmrules.rules.parser import parse
from gmrules.rules.symbols import Symbols, collect
from gmrules.testing import relabel
from hypothesis import given, settings
from kernel_cases import random_gmap
from row_oracle import EMBEDDINGS, PRELUDE, reference, row_rules

SE_RULE = """attribute my_symplectic_euler(v: vertex) when not v.fixed {
    v.vel = v.vel + dt * v.force / v.mass
    v.pos = v.pos + dt * v.vel
}
"""
"""The symplectic Euler rule of DESIGN.md §3.2, verbatim."""


def _symbols(text: str) -> Symbols:
    s = collect([parse(text)])
    assert not s.diagnostics, s.diagnostics
    return s


def _lower(text: str, name: str) -> ir.KernelIR:
    s = _symbols(text)
    return lower_attribute(s.attributes[name], s)


def _reads(node: ir.Node) -> list[tuple[str, int]]:
    return [(n.emb, n.path) for n in ir.walk(node) if isinstance(n, ir.Read)]


def _line(text: str) -> GMap:
    """A 2-segment polyline (3 vertices) with every embedding of ``text`` at zero."""
    g = polyline(2)
    for name, info in _symbols(text).embeddings.items():
        if name != "pos":
            g.add_embedding(name, info.type, info.orbit)
    return g


# ----------------------------------------------------------------------- lowering

VERTEX_2D = """gmap 2
param dt = 0.1
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex
embedding force : vec3  on vertex
embedding mass  : float on vertex
embedding fixed : bool  on vertex = false
embedding x : float on vertex
embedding y : float on vertex
embedding s : float on vertex
embedding t : float on vertex
embedding n : int   on vertex
"""
VERTEX_1D = VERTEX_2D.replace("gmap 2", "gmap 1")


def test_the_design_rule_reads_the_new_velocity() -> None:
    k = _lower(VERTEX_2D + SE_RULE, "my_symplectic_euler")
    vel, pos = k.stores
    assert ("vel", 0) in _reads(vel.value)             # v.vel + ...: before the rule
    assert ("vel", 0) not in _reads(pos.value)         # v.pos + dt * v.vel: the new one
    refs = [n for n in ir.walk(pos.value) if isinstance(n, ir.LetRef)]
    assert [k.lets[r.index] for r in refs] == [vel.value]
    assert k.reads == {"vel", "force", "mass", "pos", "fixed"}


def test_only_the_rows_own_cell_reads_the_new_value() -> None:
    """``v.a1.x`` and ``v.a2.a1.x`` stay inside the vertex: the row's own cell.  ``v.a0.x``,
    ``v.a1.a0.x`` and a reduction over the vertex's own orbit read the state before."""
    k = _lower(VERTEX_2D + """attribute r(v: vertex) {
    v.x = v.x + 1
    v.y = v.a1.x + v.a2.a1.x + v.a0.x + v.a1.a0.x + sum(v.<a1,a2>.x)
}""", "r")
    value = k.stores[1].value
    own = [n for n in ir.walk(value) if isinstance(n, ir.LetRef)]
    assert len(own) == 2 and {k.lets[n.index] for n in own} == {k.stores[0].value}
    navigation = [k.paths[p].alphas for e, p in _reads(value) if e == "x"]
    assert sorted(navigation) == [(0,), (1, 0)]
    assert [n.emb for n in ir.walk(value) if isinstance(n, ir.Reduce)] == ["x"]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_let_after_the_write_reads_the_new_value_and_one_before_the_old(backend: str
                                                                          ) -> None:
    text = VERTEX_1D + """attribute r(v: vertex) {
    let before = v.x
    v.x = 2 * v.x + 1
    let after = v.x
    v.y = 10 * before + after
}"""
    g = _line(text)
    g.values("x")[:] = [1.0, 2.0, 3.0]
    build_kernel(_lower(text, "r"), backend).run(g)
    assert g.values("x").tolist() == [3.0, 5.0, 7.0]
    assert g.values("y").tolist() == [13.0, 25.0, 37.0]


def test_an_int_written_into_a_float_reads_back_as_a_float() -> None:
    """``v.s = 2^62`` stores 4.6e18 as a float: ``v.s * 4`` is 1.8e19, not an int64 that
    wraps around to 0."""
    text = VERTEX_1D + "attribute r(v: vertex) { v.s = 4611686018427387904  v.t = v.s * 4 }"
    g = _line(text)
    build_kernel(_lower(text, "r"), "numpy").run(g)
    assert g.values("t").tolist() == [2.0 ** 64] * 3


# ------------------------------------------------------------------------ checker

REDUCTION_READS = """gmap 2
embedding pos   : vec3 on vertex
embedding force : vec3 on vertex
embedding probe : vec3 on <a0>
attribute r(e: <a0>) {
    let early = e.force
    e.force += e.a0.pos - e.pos + e.force
    e.a0.force -= e.a0.pos - e.pos
    e.probe = e.force + sum(e.<a1,a2>.force) + early
}
"""


def test_reading_a_reduction_target_later_is_a_warning() -> None:
    """Reads before the first reduction, and in the reducing statement itself, are quiet;
    each later read, plain or through an orbit reduction, is a warning."""
    diags = check_text(REDUCTION_READS, "r.rules")
    assert [(d.severity, d.code, d.line, d.col) for d in diags] == [
        ("warning", "W-read-after-reduction", 9, 15),
        ("warning", "W-read-after-reduction", 9, 29)]
    assert diags[0].message == ("'force' is reduced into at line 7: reductions land after the "
                                "rule, so this reads its value from before the rule")
    assert diags[0].hint is not None and "let" in diags[0].hint


# --------------------------------------------------------------- row order (1D chain)

CHAIN = """gmap 1
embedding pos : vec3  on vertex
embedding x   : float on vertex
embedding y   : float on vertex
attribute r(v: vertex) {
    v.x = 2 * v.x + 1
    v.y = v.a0.x + v.a1.a0.x + v.x
}
"""


def _chain(order: str) -> tuple[object, np.ndarray]:
    """The 8-vertex chain with x = 10 + i at vertex i, its darts in ``order``; returns the
    G-map and each cell's vertex number i (from its position)."""
    g = polyline(7, length=7.0)
    g.add_embedding("x", "float", (1,), values=10.0 + g.values("pos")[:, 0])
    g.add_embedding("y", "float", (1,), 0.0)
    darts = g.darts()
    if order == "reversed":
        g = relabel(g, darts[::-1])
    elif order == "shuffled":
        g = relabel(g, np.random.default_rng(7).permutation(darts))
    return g, np.rint(g.values("pos")[:, 0]).astype(int)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("order", ["ids", "reversed", "shuffled"])
def test_navigation_reads_the_old_neighbours_whatever_the_row_order(backend: str,
                                                                    order: str) -> None:
    """Each vertex adds its two neighbours' x (an end vertex: its one neighbour twice, α1 is
    free there) to its own new x.  A neighbour that an earlier row already updated must
    still be read as it was before the rule."""
    s = _symbols(CHAIN)
    g, i = _chain(order)
    build_kernel(lower_attribute(s.attributes["r"], s), backend).run(g)
    old = 10.0 + np.arange(8)
    left = np.where(i > 0, i - 1, 1)
    right = np.where(i < 7, i + 1, 6)
    np.testing.assert_array_equal(g.values("x"), 2 * old[i] + 1)
    np.testing.assert_array_equal(g.values("y"), old[left] + old[right] + 2 * old[i] + 1)


# ---------------------------------------------------- random rules against the definition

def _run_random(rule: str, backend: str, seed: int) -> tuple[dict[str, np.ndarray], object]:
    s = _symbols(PRELUDE + rule)
    g = random_gmap(s, 3, 2, seed=seed, tri="alternate")
    before = g.copy()
    build_kernel(lower_attribute(s.attributes["r"], s), backend).run(g)
    return {n: g.values(n) for n in EMBEDDINGS}, before


@given(row_rules())
def test_random_rules_follow_the_row_by_row_definition(case) -> None:
    rule, stmts, guard = case
    got, before = _run_random(rule, "numpy", 5)
    want = reference(before, stmts, guard)
    for name in EMBEDDINGS:
        np.testing.assert_allclose(got[name], want[name], rtol=1e-12, atol=1e-12,
                                   err_msg=f"{name}\n{rule}")


@settings(max_examples=8)
@given(row_rules())
def test_random_rules_numba_equals_numpy(case) -> None:
    rule, stmts, guard = case
    fast, _ = _run_random(rule, "numba", 6)
    ref, before = _run_random(rule, "numpy", 6)
    want = reference(before, stmts, guard)
    for name in EMBEDDINGS:
        np.testing.assert_allclose(fast[name], ref[name], rtol=1e-12, atol=1e-14,
                                   err_msg=f"{name}\n{rule}")
        np.testing.assert_allclose(fast[name], want[name], rtol=1e-12, atol=1e-12,
                                   err_msg=f"{name}\n{rule}")


# ------------------------------------------------------ the §3.2 rule as an integrator

ROPE = """gmap 1
param k = 100, m = 0.3, l0 = 0.25, g = 9.81, dt = 2e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = m
embedding fixed : bool  on vertex = false

attribute spring(e: edge) {
    let d = e.a0.pos - e.pos
    let L = norm(d)
    let f = k * (L - l0) * d / L
    e.force += f
    e.a0.force -= f
}
""" + SE_RULE + """
scene rope {
    mesh polyline(4, length=1.1)
    fix v.pos.x < 0.01
    step {
        force = vec3(0, -g, 0) * mass
        spring
        integrate INTEGRATOR
    }
    run 300 steps
}
"""


def _trajectory(tmp_path: Path, integrator: str, backend: str, fuse: bool,
                text: str = ROPE, steps: int = 300) -> tuple[np.ndarray, Runner]:
    """(pos, vel) after every step: array (steps, 2, vertices, 3)."""
    path = tmp_path / f"{integrator}.rules"
    path.write_text(text.replace("INTEGRATOR", integrator))
    runner = Runner(setup_scene(path), RunOptions(steps=steps, backend=backend, fuse=fuse))
    states: list[np.ndarray] = []
    runner.opt.progress = lambda done, total: states.append(
        np.stack([runner.gmap.values("pos"), runner.gmap.values("vel")]))
    runner.run()
    return np.array(states), runner


@pytest.mark.parametrize(("backend", "fuse"), [("numpy", False), ("numba", False),
                                               ("numba", True)])
def test_the_design_rule_is_the_builtin_symplectic_euler(tmp_path: Path, backend: str,
                                                         fuse: bool) -> None:
    rule, runner = _trajectory(tmp_path, "my_symplectic_euler", backend, fuse)
    builtin, _ = _trajectory(tmp_path, "symplectic_euler", backend, fuse)
    assert runner.report.rules["my_symplectic_euler"].calls == 300
    if fuse:
        assert sum(s.program.calls for s in runner.fusion.segments or ()
                   if isinstance(s, FusedRun)) > 0
    assert np.abs(builtin[-1, 0, :, 1]).max() > 0.1  # it swung down
    np.testing.assert_allclose(rule, builtin, rtol=0, atol=1e-12 * np.abs(builtin).max())


def test_the_design_rule_fused_equals_unfused_bit_for_bit(tmp_path: Path) -> None:
    fused, runner = _trajectory(tmp_path, "my_symplectic_euler", "numba", True)
    plain, _ = _trajectory(tmp_path, "my_symplectic_euler", "numba", False)
    assert runner.fusion.segments and any(isinstance(s, FusedRun)
                                          for s in runner.fusion.segments)
    np.testing.assert_array_equal(fused, plain)


OSCILLATOR = """gmap 1
param k = 100, m = 1, l0 = 1, dt = 0.01
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = m
embedding fixed : bool  on vertex = false
attribute spring(e: edge) {
    let d = e.a0.pos - e.pos
    let f = k * (norm(d) - l0) * normalize(d)
    e.force += f
    e.a0.force -= f
}
""" + SE_RULE + """
scene osc {
    mesh polyline(1, length=1.1)
    fix v.pos.x < 0.5
    step { force = vec3(0, 0, 0)  spring  integrate INTEGRATOR }
    run 2000 steps
}
"""


def test_the_design_rule_keeps_an_undamped_oscillators_energy_bounded(tmp_path: Path) -> None:
    """ω dt = 0.1 over 2000 steps (32 periods): explicit Euler would multiply the energy
    by (1 + (ω dt)²) each step, e^20 in all; symplectic Euler keeps it within O(ω dt)."""
    states, _ = _trajectory(tmp_path, "my_symplectic_euler", "numpy", False, OSCILLATOR, 2000)
    x, v = states[:, 0, 1, 0], states[:, 1, 1, 0]
    energy = 0.5 * v ** 2 + 0.5 * 100 * (x - 1.0) ** 2
    e0 = 0.5 * 100 * 0.1 ** 2
    assert np.all(np.abs(energy / e0 - 1) < 0.1)
    assert x.min() < 1.0 - 0.09 and x.max() > 1.0 + 0.09  # it kept oscillating
