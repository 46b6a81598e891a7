"""Init items after a rewrite: which re-run (a rewrite's node expressions are not state), and
accumulated values (``+=``, ``sum``) rebuilt whole on the touched cells."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.run import Runner, RunOptions, explain
from gmrules.engine.run.scene import setup_scene

# A triangle cloth at rest: std/mass2d's corner masses, lumped three ways (std's `sum`,
# corners `+=` into their vertex, faces `+=` into their three corners' vertices).  The
# local rules set `rest` on the vertices they create, as a user's own rule does.
SCENE = """gmap 2
use "std/mass2d"
param density = 0.3
param dt = 1e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding amass : float on vertex = 0
embedding fmass : float on vertex = 0
embedding zmass : float on vertex = 1

attribute zero_z(v: vertex) {{ v.zmass = 0 }}
attribute corner_zlump(c: <a1>) {{ c.zmass += c.cmass }}

attribute rest_state(v: vertex) {{ v.rest = v.pos }}
attribute corner_lump(c: <a1>) {{ c.amass += c.cmass }}
attribute face_lump(f: face) {{
    let m = density * norm(cross(f.a0.rest - f.rest, f.a1.a0.rest - f.rest)) / 6
    f.fmass += m
    f.a0.fmass += m
    f.a1.a0.fmass += m
}}

rule split_mid(n0: <a2>) {{
    left  {{ n0 -a0- n1:<a2> }}
    right {{ n0:<a2> -a0- m0:<a2> -a1- m1:<a2> -a0- n1:<a2> }}
    m0.pos = (n0.pos + n1.pos) / 2
    m0.rest = (n0.rest + n1.rest) / 2
}}

rule split_face(n0: <a0,a1>) {{
    left  {{ n0 }}
    right {{ n0:<a0,_> -a1- m0:<_,a2> -a0- m1:<a1,a2> }}
    m1.pos = mean(n0.<a0,a1>.pos)
    m1.rest = mean(n0.<a0,a1>.rest)
}}

rule unsew(n0: <a0>) {{
    left  {{ n0 -a2- n1:<a0> }}
    right {{ n0 -a2- n0  n1 -a2- n1 }}
}}

scene s {{
    mesh grid(4, 3, size=(1, 0.75), tri="alternate")
    init {{ rest_state; corner_mass; lump_mass; corner_lump; zero_z; corner_zlump; {face} }}
    step {{
        force = vec3(0, 0, 0) * mass
        integrate symplectic_euler
        apply {rule} {mode}
    }}
    run {steps} steps
}}
"""

TOTAL = 0.3 * 0.75  # density × area (kg)


def _scene(tmp_path: Path, rule: str, mode: str = "once", steps: int = 2,
           face: bool = True) -> Path:
    path = tmp_path / "s.rules"
    path.write_text(SCENE.format(rule=rule, mode=mode, steps=steps,
                                 face="face_lump" if face else ""))
    return path


def _run(path: Path, backend: str) -> Runner:
    runner = Runner(setup_scene(path), RunOptions(backend=backend))
    runner.run()
    return runner


def _from_scratch(runner: Runner) -> dict[str, np.ndarray]:
    """Every init item re-run on every row of the rewritten mesh, from the defaults."""
    g = runner.gmap.copy()
    for name in ("mass", "cmass", "amass", "fmass", "zmass"):
        if name in g.embeddings:
            emb = g.embedding(name)
            emb.values[...] = emb.default
    for item in runner.plan.init:
        assert item.kernel is not None
        item.kernel.run(g, runner.params)
    return {n: g.values(n) for n in ("mass", "amass", "fmass", "zmass")}


# split_mid runs once: a second split of the same face would make a pentagon, whose area
# std/mass2d's corner formula does not give (it is exact for triangles and convex quads)
@pytest.mark.parametrize("rule,face,steps", [("split_mid", False, 1), ("split_face", True, 2),
                                             ("unsew", True, 2)])
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_accumulated_mass_is_conserved_and_equals_a_full_recompute(tmp_path, rerun_path, rule,
                                                                  face, steps, backend):
    runner = _run(_scene(tmp_path, rule, steps=steps, face=face), backend)
    g = runner.gmap
    assert runner.report.rules[rule].applied == steps
    # zmass is set to 0 by an earlier init item, then accumulated: it restarts from 0, not
    # from its declared default 1
    names = ("mass", "amass", "zmass") + (("fmass",) if face else ())
    for name in names:
        total = float(g.values(name).sum())
        assert abs(total - TOTAL) <= 1e-12 * TOTAL, (name, total)
    scratch = _from_scratch(runner)
    for name in names:
        # numpy: the re-run is the full run on fewer rows, in the same order: bit for bit;
        # numba sums in its own loop order, so round-off (1e-15 relative) may differ
        tol = 0.0 if backend == "numpy" else 1e-15
        np.testing.assert_allclose(g.values(name), scratch[name], rtol=tol, atol=0.0)


def test_untouched_rows_contribute_to_touched_targets(tmp_path, dirty_rerun):
    """A vertex at the end of a split edge has corners the rewrite did not touch: they are
    added into its rebuilt `+=` sum, and vertices only partly reached are not added to
    twice (the face rows of a touched face also write into untouched vertices)."""
    runner = _run(_scene(tmp_path, "split_face", steps=1), "numpy")
    g = runner.gmap
    scratch = _from_scratch(runner)
    assert np.array_equal(g.values("amass"), scratch["amass"])
    assert np.array_equal(g.values("fmass"), scratch["fmass"])
    rows = runner.report.rules["init:face_lump"].rows
    assert 3 < rows < g.count_cells((0, 1))  # neighbours ran too, not every face


def test_a_rewrite_set_embedding_is_not_step_state(tmp_path, rerun_path):
    setup = setup_scene(_scene(tmp_path, "split_mid"))
    runner = Runner(setup, RunOptions(backend="numpy"))
    plan = runner.plan
    assert "rest" not in plan.state and "pos" in plan.state
    assert plan.rewrite_set() == {"pos": "split_mid", "rest": "split_mid"}
    by_name = {i.name: i for i in plan.init}
    assert plan.rerun_reason(by_name["corner_mass"]) is None
    reason = plan.rerun_reason(by_name["rest_state"])
    assert reason is not None and "written by the time step (integrate symplectic_euler)" \
        in reason
    assert plan.rerun_inputs(by_name["corner_mass"]) == \
        "reads rest, set on new cells by a rewrite (split_mid)"
    text = explain(setup_scene(_scene(tmp_path, "split_mid")), RunOptions(backend="numpy"))
    assert "re-run after a rewrite: reads rest, set on new cells by a rewrite (split_mid)" \
        in text
    assert "not re-run after a rewrite: reads pos, written by the time step (integrate " \
        "symplectic_euler)" in text


REST = """gmap 2
use "std/mass_spring"
use "std/mass2d"
param density = 0.3
param dt = 1e-3

rule split_face(n0: <a0,a1>) {
    left  { n0 }
    right { n0:<a0,_> -a1- m0:<_,a2> -a0- m1:<a1,a2> }
    m1.pos = mean(n0.<a0,a1>.pos)
    m1.rest = mean(n0.<a0,a1>.rest)
}

scene at_rest {
    mesh grid(4, 3, size=(1, 0.75), tri="alternate")
    init { rest_state; edge_springs_constant; corner_mass; lump_mass }
    step {
        force = vec3(0, 0, 0) * mass
        spring
        integrate symplectic_euler
        apply split_face once
    }
    run 5 steps
}
"""


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_body_at_rest_refined_while_it_runs_stays_at_rest(tmp_path, rerun_path, backend):
    path = tmp_path / "rest.rules"
    path.write_text(REST)
    runner = _run(path, backend)
    g = runner.gmap
    assert runner.report.rules["split_face"].applied == 5
    vel = g.values("vel")
    assert np.isfinite(vel).all() and np.abs(vel).max() <= 1e-9
    # the new springs exist, at the rest length of the new edges (the rule set `rest`)
    reps = g.cell_index("edge").reps
    length = np.linalg.norm(g.dart_values("rest", g.alphas[0, reps])
                            - g.dart_values("rest", reps), axis=1)
    assert np.all(g.values("k") == 100.0)
    np.testing.assert_allclose(g.values("l0"), length, rtol=1e-12, atol=0.0)
    assert abs(float(g.values("mass").sum()) - TOTAL) <= 1e-12 * TOTAL


def test_the_reduction_cells_of_a_few_orbits_are_those_of_the_whole_csr() -> None:
    """``Topology.red_of`` (a re-run's rows only) against ``Topology.red`` (every orbit), on
    a torn triangle mesh with removed darts: the same cells, in the same order, for random
    sets of orbits with repeats."""
    from gmrules.engine.compile.kernels import Topology
    from gmrules.engine.mesh.generators import grid
    from gmrules.engine.rewrite.apply import apply_rule, load_rules

    g = grid(4, 3, tri="alternate")
    rules = load_rules("std/topology2d")
    face = g.darts_of_orbit(0, "face")
    sewn = [int(d) for d in face if g.alphas[2][d] != d]
    assert apply_rule(g, "unsew_faces", rules, "at", at=sewn).applied
    assert apply_rule(g, "remove_face", rules, "at", at=[0]).applied
    assert (~g.alive[: g.size]).any()  # dead darts below the high-water mark
    rng = np.random.default_rng(0)
    for orbit, cells_of in [((1, 2), (1,)), ((0, 1), (1, 2)), ((1, 2), (0,))]:
        whole = Topology(g, [], {"n0": g.darts()})
        off, cells = whole.red(orbit, cells_of)
        for _ in range(5):
            at = rng.integers(0, g.count_cells(orbit), size=7)
            loff, lcells, where = Topology(g, [], {"n0": g.darts()}).red_of(orbit, cells_of, at)
            for o, w in zip(at, where, strict=True):
                np.testing.assert_array_equal(lcells[loff[w]: loff[w + 1]],
                                              cells[off[o]: off[o + 1]])


@pytest.mark.parametrize("target", ["pos", "rest"])
def test_a_rewrite_that_writes_nan_stops_the_run_naming_the_new_cell(
        tmp_path: Path, rerun_path: str, target: str) -> None:
    """After a rewrite only the cells holding a dirty dart are checked for NaN/Inf (every
    other value was checked when it was written): a new vertex placed at NaN (``pos``), or
    given a NaN rest position that the re-run init items carry into its masses
    (``rest``), stops the run at that step, naming the new vertex."""
    from gmrules.engine.errors import DivergenceError

    text = SCENE.format(rule="split_mid", mode="once", steps=3, face="")
    line = f"    m0.{target} = (n0.{target} + n1.{target}) / 2\n"
    assert line in text
    text = text.replace(line, f"    m0.{target} = (n0.{target} - n1.{target}) * 0 / 0\n")
    path = tmp_path / "nan.rules"
    path.write_text(text)
    runner = Runner(setup_scene(path), RunOptions())
    with pytest.raises(DivergenceError) as info:
        runner.run()
    err = info.value
    assert err.step == 0 and "NaN/Inf after split_mid" in str(err)
    g = runner.gmap
    new = g.cell_index("vertex").labels[g.size - 1]  # the vertex of the newest dart
    vertex_embedding = g.embeddings[err.embedding].orbit == g.orbit_type("vertex")
    assert not vertex_embedding or new in err.cells
    assert np.isnan(g.values(target)[new]).any()
