"""``apply { r1; r2 at EXPR; r3 }``: several topological rules as one topological event —
each sees the G-map the one before left, init re-runs once on the union of the touched
cells, the stable time step is estimated once; each rule is counted in the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.run import Runner, RunOptions, explain
from gmrules.engine.run import options as run_options
from gmrules.engine.run.items import StepItems
from gmrules.engine.run.scene import setup_scene
from gmrules.rules.check import check_text
from gmrules.rules.parser import parse
from gmrules.rules.printer import format_file

SCENE = """gmap 2
use "std/topology2d"
use "std/mass2d"
param density = 0.3, dt = 1e-3
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0

attribute rest_state(v: vertex) {{ v.rest = v.pos }}

scene s {{
    mesh grid(4, 3, size=(1, 0.75), tri="alternate")
    init {{ rest_state; corner_mass; lump_mass }}
    step {{
        force = vec3(0, 0, 0) * mass
        integrate symplectic_euler
        {apply}
    }}
    run {steps} steps
}}
"""

TOTAL = 0.3 * 0.75  # density × area (kg)


def _run(tmp_path: Path, apply: str, steps: int = 3) -> Runner:
    path = tmp_path / "s.rules"
    path.write_text(SCENE.format(apply=apply, steps=steps))
    runner = Runner(setup_scene(path), RunOptions(backend="numpy"))
    runner.run()
    return runner


def _from_scratch(runner: Runner) -> np.ndarray:
    """The init items re-run on every row of the final mesh, from the defaults."""
    g = runner.gmap.copy()
    for name in ("mass", "cmass"):
        g.embedding(name).values[...] = g.embedding(name).default
    for item in runner.plan.init[1:]:  # rest is the state: not recomputed
        assert item.kernel is not None
        item.kernel.run(g, runner.params)
    return g.values("mass")


PROGRAM = "apply { unsew_faces once; triangle_1to3 once }"


def test_mass_is_conserved_and_the_union_of_touched_cells_re_runs(tmp_path: Path) -> None:
    runner = _run(tmp_path, PROGRAM)
    assert runner.report.rules["unsew_faces"].applied == 3
    assert runner.report.rules["triangle_1to3"].applied == 3
    mass = runner.gmap.values("mass")
    # every triangle split 1 to 3 keeps its area; a tear splits a vertex and its corners
    assert mass.sum() == pytest.approx(TOTAL, rel=1e-12)
    # the vertices the tear split were re-run too, not only the split face's cells
    np.testing.assert_allclose(mass, _from_scratch(runner), rtol=1e-12, atol=0)


def test_init_re_runs_and_dt_is_checked_once_per_program(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    monkeypatch.setattr(run_options, "STABILITY_GAP", 1)  # an estimate after every event
    one = _run(tmp_path, PROGRAM)
    # once at the start, then once per step's event (two rules each)
    assert one.report.rules["init:lump_mass"].calls == 1 + 3
    assert len(one.report.stability) == 1 + 3
    two = _run(tmp_path, "apply unsew_faces once\n        apply triangle_1to3 once")
    assert two.report.rules["init:lump_mass"].calls == 1 + 2 * 3
    # two events in one step share one estimate even with a gap of one step
    assert len(two.report.stability) == 1 + 3
    # the same rewrites, so the same mesh and masses
    np.testing.assert_array_equal(one.gmap.values("mass"), two.gmap.values("mass"))


def test_a_first_rule_that_matches_nothing_does_not_stop_the_others(tmp_path: Path) -> None:
    warnings: list[str] = []
    path = tmp_path / "s.rules"
    path.write_text(SCENE.format(apply="apply { remove_face; triangle_1to3 once }", steps=2))
    runner = Runner(setup_scene(path), RunOptions(backend="numpy",
                                                  on_warning=warnings.append))
    faces = runner.gmap.count_cells("face")
    runner.run()
    assert runner.report.rules["remove_face"].applied == 0
    assert runner.report.rules["remove_face"].calls == 2
    assert runner.report.rules["triangle_1to3"].applied == 2
    assert runner.gmap.count_cells("face") == faces + 2 * 2
    assert any("apply remove_face matched nothing" in w for w in warnings)


def test_a_program_rule_at_reads_the_clock(tmp_path: Path) -> None:
    runner = _run(tmp_path, "apply { unsew_faces once at t > 0.0015; "
                            "triangle_1to3 once at step == 0 }", steps=4)
    # t = 0, 1, 2, 3 ms at the four steps: the tear from the third on
    assert runner.report.rules["unsew_faces"].applied == 2
    assert runner.report.rules["triangle_1to3"].applied == 1


def test_explain_shows_the_program(tmp_path: Path) -> None:
    path = tmp_path / "s.rules"
    path.write_text(SCENE.format(apply=PROGRAM, steps=1))
    text = explain(setup_scene(path), RunOptions(backend="numpy"))
    assert "apply program (2 rules, one event)" in text
    assert "1) unsew_faces" in text and "2) triangle_1to3" in text
    assert "init re-runs once on every touched cell" in text


def test_print_then_parse_is_the_identity() -> None:
    f = parse("scene s { step { apply { a; b at n0.pos.x > t; c once; d once at step > 2 } "
              "apply { } } }")
    text = format_file(f)
    assert "apply { a; b at n0.pos.x > t; c once; d once at step > 2 }" in text
    assert parse(text) == f


HEAD = """gmap 2
use "std/topology2d"
embedding k : float on vertex = 0
attribute tally(v: vertex) { v.k = 1 }
"""


@pytest.mark.parametrize(("scene", "code"), [
    ("step { apply { unsew_faces; unsew_face } }", "E-unknown-rule"),
    ("step { apply { unsew_faces; tally } }", "E-apply-attribute"),
    ("step { apply { } }", "E-empty-program"),
    ("init { apply { unsew_faces } }", "E-init-item"),
    ("step { apply { unsew_faces at n0.pos } }", "E-type"),
])
def test_each_rule_is_checked_as_a_single_apply(scene: str, code: str) -> None:
    diags = check_text(HEAD + f"scene s {{ mesh grid(2, 2)\n {scene} }}\n", "x.rules")
    assert [d.code for d in diags if d.severity == "error"] == [code]


def test_estimates_after_rewrites_are_at_least_the_gap_apart(tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    """Rewrites at steps 0, 1, 2 with no Gershgorin bound: the estimate of step 0 comes
    right after the initial one, so it is owed, shared by the three events and made at the
    end of the run (step 3); with a gap of 2, the events of steps 0 and 2 owe theirs to
    step 2, then the end.  With the bound, which proves dt stable here, every event is
    bounded at once and no estimate is owed."""
    bounded = _run(tmp_path, PROGRAM)
    assert [(s.step, s.bound) for s in bounded.report.stability] == [
        (0, False), (0, True), (1, True), (2, True)]
    monkeypatch.setattr(StepItems, "stiffness_bound", lambda self: None)
    default = _run(tmp_path, PROGRAM)
    assert [s.step for s in default.report.stability] == [0, 3]
    monkeypatch.setattr(run_options, "STABILITY_GAP", 2)
    two = _run(tmp_path, PROGRAM)
    assert [s.step for s in two.report.stability] == [0, 2, 3]
    np.testing.assert_array_equal(default.gmap.values("pos"), two.gmap.values("pos"))
