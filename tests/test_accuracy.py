"""Accuracy of the engine's time stepping, through scenes written in `.rules`.

The test problem is a 1-G-map ``polyline(1)`` with its end at x = 0 fixed: one mass ``m`` on
one Hooke spring ``k`` (std/mass_spring), displaced by ``A`` along the spring and released,
so that u(t) = A cos ωt with ω = √(k/m).  Checked: the period; each integrator's observed
order of convergence; energy conservation of the symplectic schemes below the stability
limit and blow-up (a :class:`DivergenceError`) just above it; momentum conservation of the
internal forces of a free-floating cloth; and the behaviour of a dt sweep across the limit
on a hanging cloth (warning before the run, an error and exit code 1, never silent NaNs).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.errors import DivergenceError
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene

MASS = 0.5  # kg
OMEGA = 2.0 * math.pi  # rad/s: a period of 1 s
STIFFNESS = MASS * OMEGA**2  # N/m
AMPLITUDE = 0.1  # m
BACKEND = "numpy"  # per-step cost of a 2-vertex system is Python overhead either way

OSCILLATOR = """\
gmap 1
use "std/mass_spring"
param ks = {k!r}, m0 = {m!r}, amp = {a!r}, dt = 0.001

attribute displace(v: vertex) when not v.fixed {{
    v.pos = v.pos + vec3(amp, 0, 0)
}}

scene oscillator {{
    mesh polyline(1)
    init {{ rest_state; edge_springs_constant; mass = m0; displace }}
    fix  v.pos.x < 0.5
    step {{
        force = vec3(0, 0, 0)
        spring
        integrate {integrator}
    }}
    run 10 steps
}}
"""


def _oscillator(tmp_path: Path, integrator: str) -> Path:
    path = tmp_path / f"osc_{integrator}.rules"
    path.write_text(OSCILLATOR.format(k=STIFFNESS, m=MASS, a=AMPLITUDE, integrator=integrator))
    return path


def _run(path: Path, steps: int, dt: float,
         each: Callable[[Runner], None] | None = None,
         warnings: list[str] | None = None) -> Runner:
    """Run ``steps`` steps of ``dt``; ``each(runner)`` after every step."""
    holder: list[Runner] = []

    def progress(done: int, total: int) -> None:
        if each is not None:
            each(holder[0])

    opts = RunOptions(steps=steps, dt=dt, backend=BACKEND, progress=progress,
                      on_warning=None if warnings is None else warnings.append)
    runner = Runner(setup_scene(path), opts)
    holder.append(runner)
    runner.run()
    return runner


def _free_state(runner: Runner) -> tuple[float, float]:
    """(displacement from rest along x, velocity along x) of the free vertex."""
    g = runner.gmap
    free = ~np.asarray(g.values("fixed"), dtype=bool)
    x = float(np.asarray(g.values("pos"))[free][0, 0])
    v = float(np.asarray(g.values("vel"))[free][0, 0])
    return x - 1.0, v


def _energy(runner: Runner) -> float:
    u, v = _free_state(runner)
    return 0.5 * MASS * v * v + 0.5 * STIFFNESS * u * u


def test_period_matches_analytic(tmp_path: Path) -> None:
    """The observed period of the mass on a spring is 2π√(m/k) within 0.5 %."""
    path = _oscillator(tmp_path, "verlet")
    dt = 1e-3
    trace: list[float] = []
    _run(path, 3000, dt, lambda r: trace.append(_free_state(r)[0]))
    u = np.array([AMPLITUDE, *trace])
    t = dt * np.arange(u.size)
    k = np.flatnonzero(np.sign(u[:-1]) != np.sign(u[1:]))
    crossings = t[k] - u[k] * dt / (u[k + 1] - u[k])
    assert crossings.size >= 5
    period = 2.0 * float(np.mean(np.diff(crossings)))
    assert period == pytest.approx(2.0 * math.pi * math.sqrt(MASS / STIFFNESS), rel=5e-3)


ORDERS = {
    "explicit_euler": (1, [400, 800, 1600, 3200]),
    "symplectic_euler": (1, [400, 800, 1600, 3200]),
    "verlet": (2, [50, 100, 200, 400]),
    "rk2": (2, [50, 100, 200, 400]),
    "rk4": (4, [20, 40, 80, 160]),
}


@pytest.mark.parametrize("integrator", list(ORDERS))
def test_order_of_convergence(tmp_path: Path, integrator: str) -> None:
    """Error at a fixed final time (phase included) vs dt: log-log slope = the order ± 0.2."""
    order, counts = ORDERS[integrator]
    path = _oscillator(tmp_path, integrator)
    t_end = 1.3  # s, not a whole number of periods
    errors, dts = [], []
    for n in counts:
        dt = t_end / n
        runner = _run(path, n, dt)
        assert runner.t == pytest.approx(t_end, rel=1e-12)
        u, v = _free_state(runner)
        u_exact = AMPLITUDE * math.cos(OMEGA * t_end)
        v_exact = -AMPLITUDE * OMEGA * math.sin(OMEGA * t_end)
        errors.append(math.hypot(u - u_exact, (v - v_exact) / OMEGA))
        dts.append(dt)
    slope = float(np.polyfit(np.log(dts), np.log(errors), 1)[0])
    assert slope == pytest.approx(order, abs=0.2), (integrator, errors)


@pytest.mark.parametrize("integrator", ["symplectic_euler", "verlet"])
def test_symplectic_energy_below_limit(tmp_path: Path, integrator: str) -> None:
    """Undamped symplectic Euler and Verlet keep the energy within 1 % over 10,000 steps."""
    path = _oscillator(tmp_path, integrator)
    e0 = 0.5 * STIFFNESS * AMPLITUDE**2
    energies: list[float] = []
    warnings: list[str] = []
    dt = 0.01 / OMEGA  # ω dt = 0.01, far below the limit ω dt = 2
    _run(path, 10_000, dt, lambda r: energies.append(_energy(r)), warnings)
    assert not warnings
    e = np.array(energies)
    assert e.size == 10_000
    assert np.max(np.abs(e - e0)) < 0.01 * e0


@pytest.mark.parametrize("integrator", ["symplectic_euler", "verlet"])
def test_blow_up_just_above_limit(tmp_path: Path, integrator: str) -> None:
    """The runner predicts the limit 2/ω; 10 % below it the run stays bounded, 10 % above it
    blows up and is stopped by a DivergenceError naming the step, the rule and the cells;
    the warning comes before the first step."""
    path = _oscillator(tmp_path, integrator)
    limit = 2.0 / OMEGA
    probe = _run(path, 1, 1e-4)
    est = probe.report.stability[0]
    assert est.dt_limit == pytest.approx(limit, rel=0.02)

    energies: list[float] = []
    warnings: list[str] = []
    _run(path, 2000, 0.9 * limit, lambda r: energies.append(_energy(r)), warnings)
    assert not warnings
    assert np.all(np.isfinite(energies))
    assert max(energies) < 20 * 0.5 * STIFFNESS * AMPLITUDE**2

    seen: list[tuple[str, int]] = []
    steps_done: list[int] = []

    def note(message: str) -> None:
        seen.append((message, len(steps_done)))

    setup = setup_scene(path)
    runner = Runner(setup, RunOptions(steps=2000, dt=1.1 * limit, backend=BACKEND,
                                      on_warning=note, out_dir=tmp_path,
                                      progress=lambda d, t: steps_done.append(d)))
    with pytest.raises(DivergenceError) as info:
        runner.run()
    err = info.value
    assert seen and seen[0][1] == 0 and "stability limit" in seen[0][0]
    assert 0 < err.step < 200
    assert err.rule
    assert err.cells is not None and err.cells.size > 0
    assert f"step {err.step}" in str(err)


FREE_CLOTH = """\
gmap 2
use "std/provot"
use "std/mass2d"
param kd = 0.01, dt = 0.0005

scene floating {
    mesh grid(6, 5, size=(0.6, 0.5))
    init { rest_state; edge_springs_constant; corner_mass; lump_mass }
    step {
        force = vec3(0, 0, 0)
        spring
        shear
        bend
        integrate symplectic_euler
    }
    run 300 steps
}
"""


def test_momentum_of_free_cloth(tmp_path: Path) -> None:
    """No gravity, no fixed vertex, random velocities: the internal (spring, shear, bend,
    Voigt damping) forces keep the total momentum constant to 1e-10 relative."""
    path = tmp_path / "floating.rules"
    path.write_text(FREE_CLOTH)
    setup = setup_scene(path)
    rng = np.random.default_rng(42)
    n = setup.gmap.count_cells("vertex")
    setup.gmap.set_values("vel", rng.standard_normal((n, 3)))
    runner = Runner(setup, RunOptions(backend="numba"))
    m = runner.gmap
    momenta: list[np.ndarray] = []

    def momentum() -> np.ndarray:
        mass = np.asarray(m.values("mass"))
        return (mass[:, None] * np.asarray(m.values("vel"))).sum(axis=0)

    runner.opt.progress = lambda d, t: momenta.append(momentum())
    runner.run()
    mass = np.asarray(m.values("mass"))
    scale = float(np.sum(mass * np.linalg.norm(np.asarray(m.values("vel")), axis=1)))
    p = np.array(momenta)
    assert len(p) == 300
    assert np.max(np.abs(p - p[0])) < 1e-10 * scale
    pos = np.asarray(m.values("pos"))
    assert np.ptp(pos[:, 2]) > 0.01  # it did move (and deform)


HANGING = """\
gmap 2
use "std/provot"
use "std/mass2d"
param ks = 50.0, k_shear = 10.0, k_bend = 1.0, kd = 0.0, density = 0.1, dt = 0.0005

scene hanging {
    mesh grid(10, 10, size=(1, 1))
    init { rest_state; edge_springs_constant; corner_mass; lump_mass }
    fix  v.pos.y > 0.999 and (v.pos.x < 0.001 or v.pos.x > 0.999)
    step {
        force = vec3(gx, gy, gz) * mass
        spring
        shear
        bend
        integrate symplectic_euler
    }
    run 400 steps
}
"""


def test_dt_sweep_across_limit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Below the estimated limit the hanging cloth runs without warning; above it the
    runner warns before the first step and stops with a DivergenceError (the CLI exits 1
    with the message); it never ends silently with NaNs."""
    path = tmp_path / "hanging.rules"
    path.write_text(HANGING)
    limit = Runner(setup_scene(path), RunOptions(steps=1)).run().stability[0].dt_limit
    assert limit is not None and 0 < limit < 1

    for factor in (0.5, 0.9, 1.5, 3.0):
        warnings: list[str] = []
        steps: list[int] = []

        def note(message: str, steps: list[int] = steps, warnings: list[str] = warnings) -> None:
            warnings.append(f"{len(steps)}:{message}")

        runner = Runner(setup_scene(path), RunOptions(
            steps=400, dt=factor * limit, on_warning=note, out_dir=tmp_path,
            progress=lambda d, t, steps=steps: steps.append(d)))
        if factor < 1:
            runner.run()
            assert not warnings
            assert np.all(np.isfinite(np.asarray(runner.gmap.values("pos"))))
            continue
        with pytest.raises(DivergenceError) as info:
            runner.run()
        assert warnings and warnings[0].startswith("0:"), warnings
        assert "stability limit" in warnings[0]
        assert info.value.step < 400

    capsys.readouterr()
    code = main(["run", str(path), "--dt", repr(3.0 * limit), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1
    assert "warning" in err and "stability limit" in err
    assert "diverged at step" in err
    assert "Traceback" not in err
