"""The time loop: integrator plumbing, stability estimate, divergence, back ends."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.errors import DivergenceError
from gmrules.engine.run import Runner, RunOptions, run_scene
from gmrules.engine.run.scene import setup_scene
from gmrules.engine.run.stability import AUTO_DT_FRACTION

SPRING = """gmap 1
param k = 100, m = 1, l0 = 1, dt = 2e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = m

attribute spring(e: edge) {{
    let d = e.a0.pos - e.pos
    let L = norm(d)
    let f = k * (L - l0) * d / L
    e.force += f
    e.a0.force -= f
}}

scene osc {{
    mesh polyline(1, length=1.1)
    fix v.pos.x < 0.5
    step {{
        force = vec3(0, 0, 0)
        spring
        integrate {integrator}
    }}
    run {steps} steps{output}
}}
"""


def spring_file(folder: Path, integrator: str = "symplectic_euler", steps: int = 10,
                output: str = "") -> Path:
    path = folder / f"osc_{integrator}.rules"
    path.write_text(SPRING.format(integrator=integrator, steps=steps, output=output))
    return path


def trajectory(path: Path, steps: int, backend: str = "numpy", **params: float
               ) -> tuple[np.ndarray, Runner]:
    """x(t) of the free end, one sample per step (t = dt, 2 dt, ...)."""
    runner = Runner(setup_scene(path, overrides=params), RunOptions(steps=steps,
                                                                    backend=backend))
    xs: list[float] = []
    runner.opt.progress = lambda done, total: xs.append(float(runner.gmap.values("pos")[1, 0]))
    runner.run()
    return np.array(xs), runner


def period(x: np.ndarray, dt: float, centre: float) -> float:
    """Mean time between upward crossings of ``centre`` (linear interpolation)."""
    y = x - centre
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    t = (i + y[i] / (y[i] - y[i + 1])) * dt
    return float(np.mean(np.diff(t)))


@pytest.mark.parametrize("integrator", ["symplectic_euler", "verlet", "rk4"])
def test_mass_on_a_spring_period(tmp_path: Path, integrator: str) -> None:
    dt = 2e-3
    expected = 2 * math.pi * math.sqrt(1 / 100)
    x, runner = trajectory(spring_file(tmp_path, integrator), int(2.3 * expected / dt))
    assert period(x, dt, 1.0) == pytest.approx(expected, rel=0.01)
    assert runner.gmap.values("pos")[0].tolist() == [0, 0, 0]  # the fixed end never moves
    assert np.all(runner.gmap.values("vel")[0] == 0)
    assert np.max(x) == pytest.approx(1.1, abs=2e-3)  # amplitude kept (stable, small dt)
    stages = {"symplectic_euler": 1, "verlet": 2, "rk4": 4}[integrator]
    calls = runner.report.rules["spring"].calls
    assert calls == stages * runner.report.steps  # force items re-run at every stage


def test_stability_estimate_matches_omega(tmp_path: Path) -> None:
    _, runner = trajectory(spring_file(tmp_path), 1)
    est = runner.report.stability[0]
    assert est.omega_max == pytest.approx(10.0, rel=1e-3)  # sqrt(k/m), the other end fixed
    assert est.dt_limit == pytest.approx(2.0 / 10.0, rel=1e-3)
    assert est.ok and not runner.report.warnings


def test_dt_above_limit_warns_and_auto_picks_a_safe_dt(tmp_path: Path) -> None:
    path = spring_file(tmp_path)
    seen: list[str] = []
    report = Runner(setup_scene(path, overrides={"dt": 0.5}),
                    RunOptions(steps=1, on_warning=seen.append, backend="numpy")).run()
    assert not report.stability[0].ok
    assert seen == report.warnings and "above the stability limit" in seen[0]
    auto = Runner(setup_scene(path), RunOptions(steps=5, dt="auto", backend="numpy")).run()
    assert auto.dt == pytest.approx(AUTO_DT_FRACTION * 0.2, rel=1e-3)
    assert not auto.warnings


def test_divergence_names_step_rule_cells_and_writes_last_good(tmp_path: Path) -> None:
    path = spring_file(tmp_path, steps=200, output=' every 1 -> "out/osc.pvd" write vel')
    with pytest.raises(DivergenceError) as info:
        run_scene(path, overrides={"dt": 0.05, "k": 1e4}, options=RunOptions(backend="numpy"))
    err = info.value
    assert 0 < err.step < 20
    assert err.rule == "symplectic_euler"
    assert err.embedding == "vel" and err.cells is not None and 1 in err.cells.tolist()
    assert f"step {err.step}" in str(err) and "symplectic_euler" in str(err)
    assert err.last_good is not None and Path(err.last_good).exists()
    index = (tmp_path / "out" / "osc.pvd").read_text()
    assert Path(err.last_good).name in index
    frames = sorted((tmp_path / "out").glob("osc_*.vtu"))
    assert len(frames) == err.step + 1  # t = 0, steps 1 .. step-1, and the last good state
    import meshio

    last = meshio.read(err.last_good)
    assert np.all(np.isfinite(last.points)) and np.all(np.isfinite(last.point_data["vel"]))
    # it is the state at the start of the failing step: a run stopped there agrees exactly
    setup = setup_scene(path, overrides={"dt": 0.05, "k": 1e4})
    runner = Runner(setup, RunOptions(steps=err.step, backend="numpy", out_dir=tmp_path / "b"))
    runner.run()
    assert np.array_equal(last.points, runner.gmap.values("pos"))
    assert np.array_equal(last.point_data["vel"], runner.gmap.values("vel"))


def test_nan_is_caught_after_the_rule_that_made_it(tmp_path: Path) -> None:
    text = SPRING.format(integrator="symplectic_euler", steps=10, output="")
    text = text.replace("        spring\n", "        spring\n        poison\n")
    text += "param c = 1\nattribute poison(v: vertex) { v.force += vec3(sqrt(c), 0, 0) }\n"
    path = tmp_path / "poison.rules"
    path.write_text(text)
    run_scene(path, options=RunOptions(backend="numpy"))  # sqrt(1): fine
    with pytest.raises(DivergenceError) as info:
        run_scene(path, overrides={"c": -1.0}, options=RunOptions(backend="numpy"))
    err = info.value
    assert (err.step, err.rule, err.embedding) == (0, "poison", "force")
    assert err.cells is not None and err.cells.tolist() == [0, 1]
    assert "NaN/Inf after poison" in str(err)


def test_back_ends_agree(tmp_path: Path) -> None:
    path = spring_file(tmp_path)
    a, _ = trajectory(path, 40, backend="numpy")
    b, _ = trajectory(path, 40, backend="numba")
    assert np.allclose(a, b, rtol=1e-12, atol=1e-14)


def test_integrate_names_a_user_rule(tmp_path: Path) -> None:
    text = SPRING.format(integrator="my_euler", steps=5, output="")
    text += """attribute my_euler(v: vertex) when not v.fixed {
    v.vel = v.vel + dt * v.force / v.mass
    v.pos = v.pos + dt * v.vel
}
embedding fixed : bool on vertex = false
"""
    path = tmp_path / "user.rules"
    path.write_text(text)
    runner = Runner(setup_scene(path), RunOptions(backend="numpy"))
    report = runner.run()
    assert report.rules["my_euler"].calls == 5
    assert report.stability[0].omega_max is None  # no built-in integrator: no estimate
    x = runner.gmap.values("pos")
    assert x[0].tolist() == [0, 0, 0] and x[1, 0] < 1.1  # the spring pulls the free end back


def test_damping_limits_the_time_step(tmp_path: Path) -> None:
    """Voigt damping c = kd/m: the limit is (√(c² + 4ω²) − c)/ω², below 2/ω; a run above it
    diverges and one just below does not."""
    text = SPRING.format(integrator="symplectic_euler", steps=2000, output="")
    text = text.replace("    let f = k * (L - l0) * d / L\n",
                        "    let u = d / L\n"
                        "    let f = (k * (L - l0) + kd * dot(e.a0.vel - e.vel, u)) * u\n")
    text = text.replace("param k = 100,", "param kd = 10, k = 100,")
    path = tmp_path / "damped.rules"
    path.write_text(text)
    runner = Runner(setup_scene(path), RunOptions(steps=0, backend="numpy"))
    runner.run()
    est = runner.report.stability[0]
    omega, c = 10.0, 10.0
    limit = (math.sqrt(c * c + 4 * omega * omega) - c) / omega**2
    assert est.damping == pytest.approx(c, rel=1e-3)
    assert est.dt_limit == pytest.approx(limit, rel=1e-3) and est.dt_limit < 2 / omega
    # the stiffness-only limit 2/ω = 0.2 s would accept this dt (0.147 s): it diverges
    seen: list[str] = []
    with pytest.raises(DivergenceError):
        Runner(setup_scene(path, overrides={"dt": 1.2 * limit}),
               RunOptions(backend="numpy", on_warning=seen.append)).run()
    assert seen and "above the stability limit" in seen[0]
    ok = Runner(setup_scene(path, overrides={"dt": 0.95 * limit}),
                RunOptions(backend="numpy")).run()
    assert ok.steps == 2000 and not ok.warnings


def test_implicit_euler_runs_far_above_the_explicit_limit(tmp_path: Path) -> None:
    path = spring_file(tmp_path, integrator="implicit_euler", steps=50)
    runner = Runner(setup_scene(path, overrides={"dt": 1.0}),  # 5× symplectic Euler's limit
                    RunOptions(backend="numpy"))
    report = runner.run()
    assert report.steps == 50 and not report.warnings
    assert report.stability[0].dt_limit is None  # no limit to estimate, nor to warn about
    assert "stable at any time step" in report.stability[0].note
    assert report.solver["iterations"] >= 50 and report.solver["linear_solves"] >= 50
    x = runner.gmap.values("pos")[1, 0]
    assert math.isfinite(x) and abs(x - 1.0) < 0.1 * 0.1  # decays towards the rest length
