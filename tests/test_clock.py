"""The clock: ``t`` (s) and ``step`` in every expression (DESIGN.md §3.3).

A force ``vec3(sin(t), 0, 0)`` on a free unit mass has the exact solution v = 1 − cos t,
x = x0 + t − sin t; explicit Runge–Kutta methods reach their order only when each stage reads
its own stage time, so the error measures that the stage time reaches the kernels.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene
from gmrules.rules.check import check_text

FORCED = """gmap 1
param dt = 0.05
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = 1
embedding seen  : float on vertex = -1
embedding count : int on vertex = -1

scene forced {{
    mesh polyline(1, length=1)
    init {{ seen = t; count = step }}
    step {{
        force = vec3(sin(t), 0, 0) * mass
        integrate {integrator}
        seen = t
        count = step
    }}
    run {steps} steps every 1000 -> "out/forced.pvd" write pos, seen, count
}}
"""


def _run(tmp_path: Path, integrator: str, steps: int, backend: str = "numba",
         fuse: bool | None = False, dt: float = 0.05) -> Runner:
    path = tmp_path / f"forced_{integrator}.rules"
    path.write_text(FORCED.format(integrator=integrator, steps=steps))
    runner = Runner(setup_scene(path, overrides={"dt": dt}),
                    RunOptions(steps=steps, backend=backend, fuse=fuse))
    runner.run()
    return runner


def _error(runner: Runner) -> float:
    """The largest error of x − x0 and v against the exact solution at the run's end."""
    t = runner.t
    dx = runner.gmap.values("pos")[:, 0] - np.array([0.0, 1.0])
    v = runner.gmap.values("vel")[:, 0]
    return float(max(abs(dx - (t - math.sin(t))).max(), abs(v - (1.0 - math.cos(t))).max()))


@pytest.mark.parametrize(("integrator", "order"), [("rk4", 4), ("rk2", 2), ("verlet", 2)])
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_stage_times_give_the_methods_order(tmp_path: Path, integrator: str, order: int,
                                            backend: str) -> None:
    """At T = 2 s the error shrinks as dt^order when dt is halved (0.1 → 0.05 s); with the
    step's start time at every stage it would shrink as dt (a ratio near 2)."""
    coarse = _run(tmp_path, integrator, 20, backend, dt=0.1)
    fine = _run(tmp_path, integrator, 40, backend, dt=0.05)
    assert fine.t == pytest.approx(2.0, abs=1e-12)
    ratio = _error(coarse) / _error(fine)
    # 2^order within 25 %: the asymptotic range is reached at these steps
    assert 0.75 * 2 ** order < ratio < 1.25 * 2 ** order, (ratio, _error(fine))


def test_items_after_the_integrator_and_init_read_the_step_time(tmp_path: Path) -> None:
    runner = _run(tmp_path, "symplectic_euler", 7)
    # the last step is number 6 (six done before it), starting at t = 6 dt
    assert np.allclose(runner.gmap.values("seen"), 6 * 0.05)
    assert (runner.gmap.values("count") == 6).all()


def test_init_sees_t_zero_and_step_zero(tmp_path: Path) -> None:
    path = tmp_path / "init.rules"
    text = FORCED.format(integrator="symplectic_euler", steps=3)
    text = text.replace("init {{ seen = t; count = step }}".replace("{{", "{").replace("}}", "}"),
                        "init { seen = t + 1; count = step + 5 }")
    text = text.replace("        seen = t\n        count = step\n", "")
    path.write_text(text)
    runner = Runner(setup_scene(path), RunOptions(steps=3))
    runner.run()
    assert runner.t > 0
    assert (runner.gmap.values("seen") == 1).all()
    assert (runner.gmap.values("count") == 5).all()


def test_fused_step_sees_the_time_of_every_step(tmp_path: Path) -> None:
    """Fused and unfused runs of a step whose force reads t agree bit for bit."""
    a = _run(tmp_path, "symplectic_euler", 30, fuse=True)
    b = _run(tmp_path, "symplectic_euler", 30, fuse=False)
    assert a.report.fused, a.report.fused
    assert np.array_equal(a.gmap.values("pos"), b.gmap.values("pos"))
    assert np.array_equal(a.gmap.values("vel"), b.gmap.values("vel"))


def _diagnostics(src: str) -> list[tuple[str, str]]:
    head = "gmap 2\nembedding pos : vec3 on vertex\n"
    return [(d.severity, d.code) for d in check_text(head + src, "x.rules")]


def test_a_param_named_t_hides_the_clock_with_a_warning() -> None:
    assert _diagnostics("param t = 3\n") == [("warning", "W-hides-clock")]


def test_a_let_named_t_hides_the_clock_with_a_warning() -> None:
    got = _diagnostics("attribute a(v: vertex) { let t = 2; v.pos = vec3(t, 0, 0) }\n")
    assert got == [("warning", "W-hides-clock")]


def test_a_rule_variable_named_t_is_a_dart_not_the_time() -> None:
    got = check_text("gmap 2\nembedding pos : vec3 on vertex\n"
                     "attribute a(t: vertex) { t.pos = vec3(t, 0, 0) }\n", "x.rules")
    assert [d.code for d in got] == ["E-dart-as-value"]
    assert "hides the simulated time" in (got[0].hint or "")


def test_step_is_an_int_and_t_a_float() -> None:
    ok = _diagnostics("embedding n : int on vertex = 0\n"
                      "attribute a(v: vertex) { v.n = step * 2; v.pos = vec3(t, 0, 0) }\n")
    assert ok == []
    bad = _diagnostics("embedding n : int on vertex = 0\n"
                       "attribute a(v: vertex) { v.n = t }\n")
    assert bad and bad[0][0] == "error"


def test_hoisting_leaves_what_reads_t_in_the_loop() -> None:
    from gmrules.rules.compile import hoist, lower_attribute
    from gmrules.rules.ir import ParamRef, walk
    from gmrules.rules.parser import parse
    from gmrules.rules.symbols import collect

    f = parse("gmap 1\nembedding pos : vec3 on vertex\nembedding x0 : vec3 on vertex\n"
              "attribute a(v: vertex) { v.pos = v.x0 * sin(t) + v.x0 * norm(v.x0) }")
    s = collect([f])
    k = hoist(lower_attribute(s.attributes["a"], s), frozenset({"x0"}))
    assert len(k.hoisted) == 1  # v.x0 * norm(v.x0), not v.x0 * sin(t)
    clock_reads = [n for h in k.hoisted for n in walk(h)
                   if isinstance(n, ParamRef) and k.params[n.index] == "@t"]
    assert clock_reads == []
    assert any(isinstance(n, ParamRef) for w in k.stores for n in walk(w.value))


def test_explain_says_which_items_read_the_clock(tmp_path: Path) -> None:
    from gmrules.engine.run import explain

    path = tmp_path / "forced.rules"
    path.write_text(FORCED.format(integrator="rk4", steps=3))
    text = explain(setup_scene(path), RunOptions(backend="numpy"))
    assert text.count("reads the clock (t)") == 3  # the force, and `seen = t` in init and step
    assert "reads the clock (step)" in text


@pytest.mark.parametrize("integrator", ["rk4", "symplectic_euler"])
def test_a_resumed_run_goes_on_from_the_checkpoint_time(tmp_path: Path, integrator: str
                                                        ) -> None:
    """Resumed = uninterrupted, bit for bit, with a force that reads t."""
    from gmrules.engine.run import run_scene

    path = tmp_path / "forced.rules"
    path.write_text(FORCED.format(integrator=integrator, steps=12))
    whole = Runner(setup_scene(path), RunOptions(backend="numpy", out_dir=tmp_path / "a"))
    whole.run()
    run_scene(path, options=RunOptions(steps=5, backend="numpy", out_dir=tmp_path / "b",
                                       checkpoint=tmp_path / "b.npz"))
    resumed = Runner(setup_scene(path), RunOptions(backend="numpy", out_dir=tmp_path / "b",
                                                   resume=tmp_path / "b.npz"))
    resumed.run()
    assert resumed.t == whole.t
    for name in ("pos", "vel", "seen", "count"):
        assert np.array_equal(resumed.gmap.values(name), whole.gmap.values(name)), name


GUARDED = """gmap 2
use "std/topology2d"
param dt = 1e-3
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = 1
embedding born  : float on vertex = -1

rule split_later(n0: <a0,a1>) when t > 0.0015 {
    left  { n0 }
    right { n0:<a0,_> -a1- m0:<_,a2> -a0- m1:<a1,a2> }
    m1 = mean(n0.<a0,a1>)
    m1.born = t + 100 * step
}

scene s {
    mesh grid(1, 1)
    fix v.pos.x < 0.5 + t
    step {
        force = vec3(0, 0, 0)
        integrate symplectic_euler
        apply split_later once
    }
    run 3 steps every 1000 -> "out/s.pvd" write pos, born
}
"""


def test_guards_and_node_expressions_read_the_clock(tmp_path: Path) -> None:
    path = tmp_path / "g.rules"
    path.write_text(GUARDED)
    runner = Runner(setup_scene(path), RunOptions(backend="numpy"))
    assert int(runner.gmap.values("fixed").sum()) == 2  # fix sees t = 0
    runner.run()
    # steps at t = 0, 1, 2 ms: only the third passes the guard
    assert runner.report.rules["split_later"].applied == 1
    born = runner.gmap.values("born")
    assert sorted(born.tolist()) == pytest.approx([-1, -1, -1, -1, 0.002 + 200])


def test_a_parameter_or_default_cannot_read_the_clock() -> None:
    got = check_text("gmap 2\nparam a = t * 2\nembedding m : float on vertex = step\n", "x.rules")
    assert [(d.code, d.message) for d in got] == [
        ("E-not-constant", "the value of parameter 'a' must be a constant, and 't' changes "
                           "during the run"),
        ("E-not-constant", "the default of embedding 'm' must be a constant, and 'step' "
                           "changes during the run")]


def test_an_embedding_named_t_hides_the_clock_only_where_read_bare() -> None:
    head = "gmap 2\nembedding pos : vec3 on vertex\nembedding t : float on vertex = 0\n"
    quiet = check_text(head + "attribute a(v: vertex) { v.t = t }\n", "x.rules")
    assert quiet == []  # v.t is the embedding, t the time
    loud = check_text(head + "scene s { mesh grid(1, 1); step { t = t + 1 } }\n", "x.rules")
    assert [(d.severity, d.code) for d in loud] == [("warning", "W-hides-clock")]


TWO_FORCES = FORCED.replace(
    "        force = vec3(sin(t), 0, 0) * mass\n",
    "        force = vec3(sin(t), 0, 0) * mass\n        force += vec3(0, cos(3 * t), 0) * mass\n")


@pytest.mark.parametrize("integrator", ["rk4", "verlet"])
def test_fused_force_runs_see_the_stage_times(tmp_path: Path, integrator: str) -> None:
    """A multi-stage integrator's fused force run reads each stage's time, as unfused."""
    path = tmp_path / "two.rules"
    path.write_text(TWO_FORCES.format(integrator=integrator, steps=30))
    runs = []
    for fuse in (True, False):
        runner = Runner(setup_scene(path), RunOptions(fuse=fuse))
        runner.run()
        runs.append(runner)
    a, b = runs
    assert a.fusion.force_run is not None and a.fusion.force_run.program.calls > 0
    assert np.array_equal(a.gmap.values("pos"), b.gmap.values("pos"))
    assert np.array_equal(a.gmap.values("vel"), b.gmap.values("vel"))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_a_new_time_does_not_recompute_the_hoisted_values(backend: str) -> None:
    from gmrules.engine.compile.kernels import build_kernel
    from gmrules.engine.mesh.generators import polyline
    from gmrules.rules.compile import lower_attribute
    from gmrules.rules.parser import parse
    from gmrules.rules.symbols import collect

    f = parse("gmap 1\nembedding pos : vec3 on vertex\nembedding x0 : vec3 on vertex\n"
              "attribute a(v: vertex) { v.pos = v.x0 * sin(t) + v.x0 * norm(v.x0) }")
    s = collect([f])
    kernel = build_kernel(lower_attribute(s.attributes["a"], s), backend, frozenset({"x0"}))
    g = polyline(1)
    x0 = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    g.add_embedding("x0", "vec3", "vertex", values=x0)
    for t in (0.0, 0.5, 1.0):
        kernel.run(g, {"@t": t})
        want = x0 * math.sin(t) + x0 * np.linalg.norm(x0, axis=1, keepdims=True)
        np.testing.assert_allclose(g.values("pos"), want, rtol=1e-15)
    assert kernel.hoist_evaluations == 1


@pytest.mark.parametrize("text", ["param step = 1\n", "embedding step : int on vertex\n",
                                  "attribute a(step: vertex) { step.pos = vec3(0, 0, 0) }\n",
                                  "attribute a(v: vertex) { let step = 1; v.pos = v.pos }\n"])
def test_step_is_a_keyword_no_declaration_takes(text: str) -> None:
    got = check_text("gmap 2\nembedding pos : vec3 on vertex\n" + text, "x.rules")
    assert [d.code for d in got] == ["E-keyword-name"], got
