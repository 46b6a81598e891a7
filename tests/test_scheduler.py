"""The plan: skip analysis, hoisting sets, force items, init re-run after a rewrite."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from gmrules.engine.run import Runner, RunOptions, bridge
from gmrules.engine.run.scene import setup_scene
from gmrules.engine.run.scheduler import build_plan

SCENE = """gmap 2
param dt = 1e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = 1
embedding a     : float on vertex = 0
embedding b     : float on vertex = 0
embedding c     : float on vertex = 0
embedding area  : float on face = 1
embedding nf    : float on edge = 0

attribute make_a(v: vertex) {{ v.a = norm(v.pos) }}
attribute a_to_b(v: vertex) {{ v.b = 2 * v.a }}
attribute use_c(v: vertex) {{ v.force += vec3(0, v.c, 0) }}
attribute make_c(v: vertex) {{ v.c = v.mass }}
attribute faces_of(e: edge) {{ e.nf = sum(e.<a0,a2>.area) }}

rule unsew_faces(n0: <a0>) {{
    left  {{ n0 -a2- n1:<a0> }}
    right {{ n0 -a2- n0  n1 -a2- n1 }}
}}

scene s {{
    mesh grid(2, 1)
    init {{ faces_of }}
    step {{
        force = vec3(0, -1, 0) * mass
        make_a
        a_to_b
        use_c
        make_c
        integrate symplectic_euler
        {extra}
    }}
    run 3 steps{output}
}}
"""


def scene(tmp_path: Path, output: str = "", extra: str = "") -> Path:
    path = tmp_path / "s.rules"
    path.write_text(SCENE.format(output=output, extra=extra))
    return path


def test_unused_rules_are_skipped_transitively(tmp_path: Path) -> None:
    plan = build_plan(setup_scene(scene(tmp_path)), "numpy")
    assert set(plan.skipped) == {"make_a", "a_to_b"}  # b unread, so a is only read by a skip
    assert "writes b" in plan.skipped["a_to_b"]
    kept = [i.name for i in plan.active]
    # make_c comes after use_c: it feeds the next step's use_c (a step is cyclic)
    assert kept == ["force =", "use_c", "make_c", "symplectic_euler"]
    make_c = next(i for i in plan.step if i.name == "make_c")
    assert "c is read by use_c" in make_c.why


def test_a_rule_feeding_an_output_is_kept(tmp_path: Path) -> None:
    path = scene(tmp_path, output=' every 1 -> "out/s.pvd" write b')
    plan = build_plan(setup_scene(path), "numpy")
    assert plan.skipped == {}
    a_to_b = next(i for i in plan.step if i.name == "a_to_b")
    assert "the output" in a_to_b.why


def test_hoisting_set_and_force_items(tmp_path: Path) -> None:
    plan = build_plan(setup_scene(scene(tmp_path)), "numpy")
    assert {"mass", "area", "nf", "fixed"} <= plan.invariant
    assert not {"force", "pos", "vel", "c"} & plan.invariant
    assert "a" in plan.invariant  # written only by a skipped rule
    assert [i.name for i in plan.force_items] == ["force =", "use_c", "make_c"]
    assert plan.integrator == "symplectic_euler"


def test_rerun_init_on_touched_rows(tmp_path: Path) -> None:
    setup = setup_scene(scene(tmp_path))
    plan = build_plan(setup, "numpy")
    g = setup.gmap
    plan.init[0].kernel.run(g, setup.params)  # type: ignore[union-attr]
    assert sorted(g.values("nf").tolist()) == [1.0] * 6 + [2.0]
    assert plan.rerun_init(g, setup.params, {}) == {}
    rows = plan.rerun_init(g, setup.params, {"face": np.array([0])})
    assert 4 <= rows["faces_of"] <= 7  # a subset where the back end can, all rows otherwise


def _unsew_once(calls: list[Any]) -> Any:
    def fake_apply(gmap: Any, rule: Any, symbols: Any, mode: str, at: Any, params: Any,
                   selected: Any = None) -> Any:
        calls.append(rule.name)
        alpha2 = gmap.alphas[2]
        inner = np.flatnonzero(alpha2 != np.arange(alpha2.size))
        if len(calls) > 1 or inner.size == 0:
            return SimpleNamespace(candidates=0, matches=0, applied=0, touched={}, valued={})
        d = int(inner[0])
        other = int(alpha2[d])
        gmap.unsew(d, 2)
        edges = gmap.cell_index((0, 2)).labels
        return SimpleNamespace(candidates=1, matches=1, applied=1,
                               touched={(0, 2): np.unique(edges[[d, other]])}, valued={})

    return fake_apply


def test_init_reruns_after_a_rewrite(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[Any] = []
    monkeypatch.setattr(bridge, "apply_topological", _unsew_once(calls))
    setup = setup_scene(scene(tmp_path, extra="apply unsew_faces"))
    runner = Runner(setup, RunOptions(backend="numpy"))
    report = runner.run()
    assert calls == ["unsew_faces"] * 3
    nf = runner.gmap.values("nf")
    assert runner.gmap.count_cells((0, 2)) == 8  # the shared edge is now two edges
    assert sorted(nf.tolist()) == [1.0] * 8  # faces_of re-ran: no edge has two faces now
    assert report.rules["unsew_faces"].applied == 1
    assert report.rules["init:faces_of"].calls == 2  # at the start, then after the rewrite
    assert len(report.stability) == 2  # re-estimated after the topological change


def test_init_reruns_after_a_real_rewrite(tmp_path: Path) -> None:
    setup = setup_scene(scene(tmp_path, extra="apply unsew_faces once"))
    runner = Runner(setup, RunOptions(backend="numpy"))
    report = runner.run()
    g = runner.gmap
    assert g.is_valid() and g.count_cells((0, 2)) == 8
    assert sorted(g.values("nf").tolist()) == [1.0] * 8
    assert report.rules["unsew_faces"].applied == 1  # once, then no interior edge is left
    assert report.rules["init:faces_of"].calls == 2


def test_init_items_reading_the_state_run_once(tmp_path: Path) -> None:
    text = SCENE.format(output="", extra="apply unsew_faces once")
    text = text.replace("embedding nf    : float on edge = 0",
                        "embedding nf    : float on edge = 0\nembedding rest : vec3 on vertex")
    text = text.replace("attribute make_a", "attribute remember(v: vertex) { v.rest = v.pos }\n"
                        "attribute make_a")
    text = text.replace("init { faces_of }", "init { remember; faces_of }")
    path = tmp_path / "s.rules"
    path.write_text(text)
    setup = setup_scene(path)
    start = setup.gmap.values("pos").copy()
    runner = Runner(setup, RunOptions(backend="numpy"))
    report = runner.run()
    assert report.rules["init:faces_of"].calls == 2  # derived: recomputed after the tear
    assert report.rules["init:remember"].calls == 1  # reads pos, which the step writes
    rest = runner.gmap.values("rest")
    assert rest.shape[0] > start.shape[0]  # the tear split vertices
    # every rest position is still one of the initial positions, not a moved one
    dist = np.linalg.norm(rest[:, None, :] - start[None, :, :], axis=2).min(axis=1)
    assert np.all(dist == 0.0)
    assert "not re-run after a rewrite" in explain_text(setup)


def explain_text(setup: Any) -> str:
    from gmrules.engine.run import explain

    return explain(setup, RunOptions(backend="numpy"))
