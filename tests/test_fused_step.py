"""Fused steps (engine/compile/fused_step.py): the same results as running the items one by one, bit
for bit, on every example (tearing included); the same divergence reports; counts in the
report; resume; safety of the generated source."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from gmrules.engine.compile.backend_numba import validate_source
from gmrules.engine.compile.fused_step import FusedRun
from gmrules.engine.errors import DivergenceError
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.fusing import _keeper
from gmrules.engine.run.options import TIMED_EVERY
from gmrules.engine.run.scene import setup_scene

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

CASES = {
    "provot": (EXAMPLES / "hanging_cloth_provot.rules", {}),
    "van_gelder": (EXAMPLES / "hanging_cloth_van_gelder.rules", {}),
    "rope": (EXAMPLES / "rope.rules", {}),
    # a small cloth with a low threshold: it tears during the run
    "tearing": (EXAMPLES / "tearing_cloth.rules", {"n": 8, "tear_strain": 0.002}),
}

STEPS = 120  # steps 1..99 and 101..119 run fused (step 0 and 100 are timed one by one)


def _run(path: Path, overrides: dict[str, float], fuse: bool, steps: int = STEPS,
         **options: object) -> Runner:
    setup = setup_scene(path, overrides=overrides)
    setup.run = None  # no frames on disk (and no output path of the example's to check)
    runner = Runner(setup, RunOptions(steps=steps, fuse=fuse, **options))  # type: ignore[arg-type]
    runner.run()
    return runner


def _fused_calls(runner: Runner) -> int:
    return sum(s.program.calls for s in runner.fusion.segments or () if isinstance(s, FusedRun))


def _assert_same_state(a: Runner, b: Runner) -> None:
    ga, gb = a.gmap, b.gmap
    assert ga.n_darts == gb.n_darts
    assert np.array_equal(ga.alphas[:, ga.alive], gb.alphas[:, gb.alive])
    assert set(ga.embeddings) == set(gb.embeddings)
    for name in ga.embeddings:
        assert np.array_equal(ga.values(name), gb.values(name)), name


@pytest.mark.parametrize("case", sorted(CASES))
def test_fused_run_equals_unfused_bit_for_bit(case: str) -> None:
    path, overrides = CASES[case]
    fused = _run(path, overrides, True)
    plain = _run(path, overrides, False)
    assert _fused_calls(fused) >= STEPS - 2 and _fused_calls(plain) == 0
    _assert_same_state(fused, plain)
    assert {k: v.calls for k, v in fused.report.rules.items()} == \
        {k: v.calls for k, v in plain.report.rules.items()}
    timed = [v for k, v in fused.report.rules.items() if not k.startswith("init:")]
    assert all(v.ms > 0 for v in timed)


def test_tearing_changes_the_topology_between_fused_steps() -> None:
    path, overrides = CASES["tearing"]
    runner = _run(path, overrides, True)
    assert runner.report.rules["unsew_faces"].applied > 0
    assert len(runner.report.stability) > 1  # re-estimated after the tears


SPRING = """gmap 1
param k = 100, m = 1, l0 = 1, dt = 2e-3, c = 5
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = m
embedding count : float on vertex = 0
embedding tmp   : float on vertex = 0

attribute spring(e: edge) {
    let d = e.a0.pos - e.pos
    let L = norm(d)
    let f = k * (L - l0) * d / L
    e.force += f
    e.a0.force -= f
}
attribute tick(v: vertex) { v.count = v.count + 1 }
attribute poison(v: vertex) { v.force += vec3(sqrt(c - v.count), 0, 0) }
attribute poison_tmp(v: vertex) { v.tmp = sqrt(c - v.count) }
attribute clear_tmp(v: vertex) { v.tmp = min(v.tmp, 0) }
embedding fixed : bool on vertex = false
attribute my_euler(v: vertex) when not v.fixed {
    let v1 = v.vel + dt * v.force / v.mass
    v.vel = v1
    v.pos = v.pos + dt * v1
}

scene osc {
    mesh polyline(1, length=1.1)
    fix v.pos.x < 0.5
    step {
        force = vec3(0, 0, 0)
        tick
        spring
        STEP
        integrate INTEGRATOR
    }
    run 200 steps -> "out/osc.pvd" write pos, vel, tmp
}
"""


def _spring(tmp_path: Path, step: str, integrator: str = "symplectic_euler") -> Path:
    path = tmp_path / "osc.rules"
    path.write_text(SPRING.replace("STEP", step).replace("INTEGRATOR", integrator))
    return path


@pytest.mark.parametrize("integrator", ["explicit_euler", "symplectic_euler", "verlet",
                                        "rk4"])
def test_spring_integrators_fused_equal_unfused(tmp_path: Path, integrator: str) -> None:
    path = _spring(tmp_path, "", integrator)
    fused, plain = _run(path, {}, True), _run(path, {}, False)
    _assert_same_state(fused, plain)
    assert _fused_calls(fused) > 0
    stages = {"explicit_euler": 1, "symplectic_euler": 1, "verlet": 2, "rk4": 4}[integrator]
    assert fused.report.rules["spring"].calls == stages * STEPS
    if stages > 1:  # the force items run fused at every stage of the fused steps
        assert fused.fusion.force_run is not None
        assert fused.fusion.force_run.program.calls == stages * (STEPS - 2)


def _divergence(path: Path, fuse: bool, tmp_path: Path) -> DivergenceError:
    runner = Runner(setup_scene(path), RunOptions(steps=50, fuse=fuse,
                                                  out_dir=tmp_path / f"out_{fuse}"))
    with pytest.raises(DivergenceError) as info:
        runner.run()
    return info.value


def test_nan_inside_a_fused_step_names_the_rule_as_unfused(tmp_path: Path) -> None:
    """count reaches 6 > c at step 5, a fused step: sqrt(-1) is NaN in force."""
    path = _spring(tmp_path, "poison")
    fused, plain = _divergence(path, True, tmp_path), _divergence(path, False, tmp_path)
    assert (fused.step, fused.rule, fused.embedding) == (5, "poison", "force")
    assert (plain.step, plain.rule, plain.embedding) == (5, "poison", "force")
    assert fused.cells is not None and plain.cells is not None
    assert fused.cells.tolist() == plain.cells.tolist() == [0, 1]
    assert "NaN/Inf after poison" in str(fused)
    assert fused.last_good is not None and Path(fused.last_good).exists()


def test_nan_overwritten_later_in_a_fused_step_is_still_reported(tmp_path: Path) -> None:
    """poison_tmp writes NaN into tmp, clear_tmp then replaces it (min(NaN, 0) is 0)."""
    path = _spring(tmp_path, "poison_tmp\n        clear_tmp")
    fused, plain = _divergence(path, True, tmp_path), _divergence(path, False, tmp_path)
    assert (plain.step, plain.rule, plain.embedding) == (5, "poison_tmp", "tmp")
    assert (fused.step, fused.rule, fused.embedding) == (5, "poison_tmp", "tmp")
    assert "overwritten later in the step" in str(fused)


def test_timed_steps_are_one_in_timed_every() -> None:
    path, overrides = CASES["rope"]
    runner = _run(path, overrides, True, steps=2 * TIMED_EVERY + 1)
    assert _fused_calls(runner) == 2 * TIMED_EVERY + 1 - 3
    assert runner.report.rules["spring"].calls == 2 * TIMED_EVERY + 1


def test_short_runs_do_not_fuse_by_default() -> None:
    path, overrides = CASES["rope"]
    setup = setup_scene(path, overrides=overrides)
    setup.run = None
    runner = Runner(setup, RunOptions(steps=20))
    runner.run()
    assert runner.fusion.segments is None


def test_resume_of_a_fused_run_is_bit_for_bit(tmp_path: Path) -> None:
    path, overrides = CASES["provot"]
    ck = tmp_path / "ck.npz"
    whole = _run(path, overrides, True, steps=2 * STEPS)
    _run(path, overrides, True, steps=STEPS, checkpoint=ck)
    resumed = _run(path, overrides, True, steps=2 * STEPS, resume=ck)
    _assert_same_state(whole, resumed)


def test_fused_source_is_checked_and_holds_no_user_names() -> None:
    path, overrides = CASES["tearing"]
    runner = _run(path, overrides, True, steps=STEPS)
    sources = [s.program.source for s in runner.fusion.segments or () if isinstance(s, FusedRun)]
    assert sources
    for src in sources:
        validate_source(src)
        for name in ("strain", "force", "pos", "tear_strain", "spring_strain", "young"):
            assert name not in src


def test_explain_and_report_show_the_fused_loops(capsys: pytest.CaptureFixture[str],
                                                 tmp_path: Path) -> None:
    from gmrules.engine.cli import main

    path = EXAMPLES / "hanging_cloth_provot.rules"
    assert main(["explain", str(path)]) == 0
    out = capsys.readouterr().out
    assert "fused step (auto: on for 4000 steps" in out
    assert "over vertex: force = (rows), spring (combine)" in out
    assert "symplectic_euler (integrate)" in out
    assert main(["explain", str(path), "--fuse", "off"]) == 0
    assert "fused step: off (--fuse off)" in capsys.readouterr().out
    assert main(["run", str(path), "--steps", "3", "--fuse", "on", "--report", "--out",
                 str(tmp_path)]) == 0
    assert "fused loop 1 over" in capsys.readouterr().out


@pytest.mark.parametrize("integrator", ["symplectic_euler", "my_euler"])
def test_a_fused_step_keeps_the_last_good_state_itself(tmp_path: Path, integrator: str) -> None:
    """Output pos, vel only: the fused loop that first writes them keeps the step's start
    state (built-in integrator or a rule); the last good frame of a blow-up (ω dt = 2.1)
    equals a run stopped at that step."""
    import meshio

    text = SPRING.replace("STEP", "").replace("INTEGRATOR", integrator)
    text = text.replace("write pos, vel, tmp", "write pos, vel")
    path = tmp_path / "blow.rules"
    path.write_text(text)
    setup = setup_scene(path, overrides={"dt": 0.21})
    runner = Runner(setup, RunOptions(steps=200, fuse=True, out_dir=tmp_path / "a"))
    with pytest.raises(DivergenceError) as info:
        runner.run()
    assert runner.fusion.keeping is not None  # the fused run kept the state
    err = info.value
    assert 1 < err.step < 100 and err.last_good is not None  # a fused step
    last = meshio.read(err.last_good)
    again = Runner(setup_scene(path, overrides={"dt": 0.21}),
                   RunOptions(steps=err.step, fuse=False, out_dir=tmp_path / "b"))
    again.run()
    assert np.array_equal(last.points, again.gmap.values("pos"))
    assert np.array_equal(last.point_data["vel"], again.gmap.values("vel"))


def test_a_step_that_rewrites_keeps_its_values_in_the_fused_run() -> None:
    """With an apply in the step, the fused run keeps the kept values too; the G-map is
    copied at the first step after a topology change (``tests/test_last_good.py``)."""
    path, overrides = CASES["tearing"]
    assert _run(path, overrides, True, steps=5).fusion.keeping is not None


def test_items_after_the_integrator_run_in_the_fused_run(tmp_path: Path) -> None:
    """``floor`` after the integrator (it writes ``pos``) is fused after the update, and the
    run still keeps the state from before the step (only the integrator and ``floor``
    write it, both at each vertex's own index)."""
    text = SPRING.replace("STEP", "").replace("INTEGRATOR", "symplectic_euler\n        floor")
    text = text.replace("write pos, vel, tmp", "write pos, vel")
    text += "attribute floor(v: vertex) { v.pos = vec3(v.pos.x, max(v.pos.y, -1), v.pos.z) }\n"
    path = tmp_path / "floor.rules"
    path.write_text(text)
    fused, plain = _run(path, {}, True), _run(path, {}, False)
    (run,) = fused.fusion.runs
    assert [i.name for i in run.after] == ["floor"] and run.integrate is not None
    assert [i.name for i in run.all_items][-2:] == ["symplectic_euler", "floor"]
    assert fused.fusion.keeping is run
    _assert_same_state(fused, plain)
    # an item outside the run that writes the state: the run cannot keep it
    keep = fused._last_good.names
    assert _keeper([run], keep, SimpleNamespace(active=run.all_items)) is run
    outside = SimpleNamespace(writes=frozenset({"pos"}))
    assert _keeper([run], keep, SimpleNamespace(active=[*run.all_items, outside])) is None


def test_auto_fusion_compiles_in_the_background(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """A fused function never compiled before is compiled by a worker process while the
    run goes on item by item; once loaded, the run is fused, with the same results; the
    next run loads it at once."""
    monkeypatch.setenv("GMRULES_CACHE", str(tmp_path / "cache"))
    path, overrides = CASES["rope"]

    def runner_waiting_for_the_worker() -> Runner:
        setup = setup_scene(path, overrides=overrides)
        setup.run = None
        runner = Runner(setup, RunOptions(steps=STEPS))

        def wait(done: int, total: int) -> None:
            for seg in runner.fusion.segments or ():
                if done == 5 and isinstance(seg, FusedRun) and seg.program.job is not None:
                    assert seg.program.job.wait(), seg.program.job.error()
        runner.opt.progress = wait
        runner.run()
        return runner

    first = runner_waiting_for_the_worker()
    # steps 0-4 ran item by item while the worker compiled (and step 100, timed)
    assert _fused_calls(first) == STEPS - 5 - 1
    assert any("compiled in the background" in line and "fused from step 5" in line
               for line in first.report.fused)
    assert list((tmp_path / "cache").glob("*.step.compiled.json"))
    _assert_same_state(first, _run(path, overrides, False))
    second = runner_waiting_for_the_worker()
    assert all(s.program.job is None for s in second.fusion.segments or ()
               if isinstance(s, FusedRun))
    assert _fused_calls(second) == STEPS - 2


def test_a_failed_background_compile_is_a_warning(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setenv("GMRULES_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(sys, "executable", "false")  # the worker exits with status 1
    path, overrides = CASES["rope"]
    setup = setup_scene(path, overrides=overrides)
    setup.run = None
    runner = Runner(setup, RunOptions(steps=STEPS))

    def wait(done: int, total: int) -> None:
        for seg in runner.fusion.segments or ():
            if isinstance(seg, FusedRun) and seg.program.job is not None:
                seg.program.job.wait()
    runner.opt.progress = wait
    runner.run()
    assert runner.fusion.segments is None
    assert any("the fused step could not be compiled" in w for w in runner.report.warnings)
    monkeypatch.undo()
    _assert_same_state(runner, _run(path, overrides, False))


def test_no_worker_process_is_a_warning(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setenv("GMRULES_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(sys, "executable", str(tmp_path / "no-such-python"))
    path, overrides = CASES["rope"]
    setup = setup_scene(path, overrides=overrides)
    setup.run = None
    runner = Runner(setup, RunOptions(steps=STEPS))
    runner.run()
    assert runner.fusion.segments is None
    assert any("no worker process" in w for w in runner.report.warnings)
