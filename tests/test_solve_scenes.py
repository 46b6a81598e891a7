"""``integrate static`` and ``integrate implicit_euler`` in scenes: tet bars against elasticity,
Newton's convergence on a St Venant–Kirchhoff beam, the large-dt limit, the report, and every
failure as a ``gmrules: error:`` with exit status 1."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.cli.main import main
from gmrules.engine.errors import SolverError
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene
from gmrules.physics.integrators import INTEGRATORS
from gmrules.rules.check_scene import INTEGRATOR_OPTIONS
from gmrules.rules.check_scene import INTEGRATORS as CHECKED

RULES = """gmap 3
use "std/mass_spring"
param young = 1e5, poisson = 0.3, sigma = 100, load = 2000, g = 0, dt = 1e-4
embedding dminv : mat3 on volume new default
embedding vol : float on volume new default

attribute tet_rest(t: volume) {
    let x0 = t.rest
    let dm = transpose(mat3(t.a0.rest - x0, t.a1.a0.rest - x0, t.a2.a1.a0.rest - x0))
    t.dminv = inv(dm)
    t.vol = abs(det(dm)) / 6
}

# linear elasticity: eps = (F + F^T)/2 - I, P = 2 mu eps + lam tr(eps) I
attribute tet_linear(t: volume) {
    let x0 = t.pos
    let ds = transpose(mat3(t.a0.pos - x0, t.a1.a0.pos - x0, t.a2.a1.a0.pos - x0))
    let F = mul(ds, t.dminv)
    let eps = (F + transpose(F)) / 2 - I3
    let mu = young / (2 * (1 + poisson))
    let lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    let H = -t.vol * mul(2 * mu * eps + lam * trace(eps) * I3, transpose(t.dminv))
    let h0 = mul(H, vec3(1, 0, 0))
    let h1 = mul(H, vec3(0, 1, 0))
    let h2 = mul(H, vec3(0, 0, 1))
    t.a0.force += h0
    t.a1.a0.force += h1
    t.a2.a1.a0.force += h2
    t.force -= h0 + h1 + h2
}

# St Venant-Kirchhoff: E = (F^T F - I)/2, P = F (2 mu E + lam tr(E) I)
attribute tet_svk(t: volume) {
    let x0 = t.pos
    let ds = transpose(mat3(t.a0.pos - x0, t.a1.a0.pos - x0, t.a2.a1.a0.pos - x0))
    let F = mul(ds, t.dminv)
    let E = (mul(transpose(F), F) - I3) / 2
    let mu = young / (2 * (1 + poisson))
    let lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    let H = -t.vol * mul(mul(F, 2 * mu * E + lam * trace(E) * I3), transpose(t.dminv))
    let h0 = mul(H, vec3(1, 0, 0))
    let h1 = mul(H, vec3(0, 1, 0))
    let h2 = mul(H, vec3(0, 0, 1))
    t.a0.force += h0
    t.a1.a0.force += h1
    t.a2.a1.a0.force += h2
    t.force -= h0 + h1 + h2
}

# a uniform traction sigma (Pa) along x on the end face x = 0.8: a third of each triangle's
# area to each of its corners (consistent loads of linear triangles)
attribute end_traction(f: face) when f.rest.x > 0.799 and f.a0.rest.x > 0.799
                                     and f.a1.a0.rest.x > 0.799 {
    let area = norm(cross(f.a0.rest - f.rest, f.a1.a0.rest - f.rest)) / 2
    let share = vec3(sigma * area / 3, 0, 0)
    f.force += share
    f.a0.force += share
    f.a1.a0.force += share
}

# the clamped end x = 0 held where the uniaxial solution has it: u = -nu eps (0, y - c, z - c)
attribute clamp(v: vertex) when v.rest.x < 0.001 {
    let e = -poisson * sigma / young
    v.pos = v.rest + vec3(0, e * (v.rest.y - 0.1), e * (v.rest.z - 0.1))
}

attribute tip(v: vertex) when v.rest.x > 0.799 {
    v.force += vec3(0, -load, 0) * 0.01
}

"""

SCENE = """scene bar {{
    mesh box({n}, 2, 2, size=(0.8, 0.2, 0.2), kind="tet")
    init {{ rest_state; tet_rest; clamp }}
    fix {fix}
    step {{
        force = vec3(0, -g, 0) * mass
        {forces}
        integrate {integrator}
    }}
    run {steps} steps
}}
"""


def scene(tmp_path: Path, integrator: str = "static", forces: str = "tet_linear",
          fix: str = "v.pos.x < 0.001", n: int = 4, steps: int = 1,
          name: str = "bar") -> Path:
    path = tmp_path / f"{name}.rules"
    path.write_text(RULES + SCENE.format(integrator=integrator, forces=forces, fix=fix, n=n,
                                         steps=steps))
    return path


def run(path: Path, **params: float) -> Runner:
    runner = Runner(setup_scene(path, overrides=params), RunOptions())
    runner.run()
    return runner


def test_the_registries_agree():
    """The checker's integrators and options mirror the physics registry."""
    assert set(CHECKED) == set(INTEGRATORS)
    for name, integ in INTEGRATORS.items():
        assert set(INTEGRATOR_OPTIONS.get(name, {})) == set(integ.options)


def test_a_linear_tet_bar_under_end_traction_has_the_uniaxial_solution(tmp_path: Path):
    """Constant-strain tets hold the uniform state exactly: u = ε (x, −ν (y − c), −ν (z − c))
    with ε = σ/E; the clamped end sits on that state, so the static solve must land on it,
    and the reactions there balance the traction, σ A."""
    young, nu, sigma = 1e5, 0.3, 100.0
    runner = run(scene(tmp_path, forces="tet_linear\n        end_traction"))
    rest, pos = runner.gmap.values("rest"), runner.gmap.values("pos")
    eps = sigma / young
    exact = rest + eps * np.stack([rest[:, 0], -nu * (rest[:, 1] - 0.1),
                                   -nu * (rest[:, 2] - 0.1)], axis=1)
    np.testing.assert_allclose(pos, exact, rtol=0, atol=1e-9 * eps * 0.8)
    fixed = runner.gmap.values("fixed").astype(bool)
    reaction = runner.gmap.values("force")[fixed].sum(axis=0)
    np.testing.assert_allclose(reaction, [sigma * 0.2 * 0.2, 0, 0], atol=1e-6 * sigma * 0.04)
    assert runner.report.solver["iterations"] == 1  # linear: one Newton step


def test_newton_converges_quadratically_on_a_st_venant_kirchhoff_beam(tmp_path: Path):
    """A tip load bending the beam by a quarter of its length (a large rotation).  The rate is
    read above 1e-10 of the first residual: below, the finite-difference Jacobian's own
    error (about 1e-9 relative) sets the rate."""
    path = scene(tmp_path, forces="tet_svk\n        tip",
                 integrator="static(tol=1e-13, maxiter=60)", n=4)
    runner = run(path, load=500)
    tip = runner.gmap.values("pos")[:, 1] - runner.gmap.values("rest")[:, 1]
    assert tip.min() < -0.15
    r = np.array(runner.jacobian_step.totals.last_residuals)
    r = r / r[0]
    pairs = [(a, b) for a, b in itertools.pairwise(r) if 1e-10 < b < 1e-2]
    assert len(pairs) >= 2, r
    assert all(math.log(b) / math.log(a) >= 1.8 for a, b in pairs[-2:]), r


def test_a_huge_implicit_step_from_rest_is_the_static_solution(tmp_path: Path):
    static = run(scene(tmp_path, integrator="static(tol=1e-12)"), g=9.81)
    big = run(scene(tmp_path, integrator="implicit_euler(tol=1e-12)", name="big"), g=9.81,
              dt=1e6)
    rest = static.gmap.values("rest")
    u_s, u_b = static.gmap.values("pos") - rest, big.gmap.values("pos") - rest
    assert np.linalg.norm(u_b - u_s) <= 1e-6 * np.linalg.norm(u_s)


def test_implicit_euler_at_1000_times_the_explicit_limit(tmp_path: Path):
    """The tet beam under gravity: symplectic Euler's limit is about 0.0068 s; 1000 times
    that is stable, converges each step, and settles towards the static sag."""
    path = scene(tmp_path, integrator="implicit_euler", steps=5)
    limit = 2.0 / 293.3  # s, 2 / ω_max (gmrules explain of the symplectic scene)
    runner = run(path, g=9.81, dt=1000 * limit)
    rep = runner.report
    assert not rep.warnings and rep.stability[0].dt_limit is None
    static = run(scene(tmp_path, name="st"), g=9.81)
    rest = static.gmap.values("rest")
    u_s, u_i = static.gmap.values("pos") - rest, runner.gmap.values("pos") - rest
    assert np.linalg.norm(u_i - u_s) <= 1e-3 * np.linalg.norm(u_s)
    assert rep.solver["max_iterations_per_step"] <= 3 and rep.solver["linear_solves"] >= 5


def test_json_and_report_carry_the_solver_statistics(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]):
    path = scene(tmp_path, integrator="implicit_euler", steps=2)
    assert main(["run", str(path), "--json", "--dt", "1"]) == 0
    solver = json.loads(capsys.readouterr().out)["solver"]
    assert solver["integrator"] == "implicit_euler"
    assert solver["iterations"] >= 2 and solver["linear_solves"] >= 2
    assert 0 <= solver["residual"] < 1e-3 and solver["linear_solver"] == "direct"
    assert main(["run", str(path), "--report", "--dt", "1"]) == 0
    out = capsys.readouterr().out
    assert "iterations" in out and "linear_solves" in out and "residual" in out


def test_static_needs_no_time_step_and_is_not_fused(tmp_path: Path):
    path = scene(tmp_path, steps=2)
    text = path.read_text().replace(", dt = 1e-4", "")
    path.write_text(text)
    runner = Runner(setup_scene(path), RunOptions(fuse=True))
    rep = runner.run()
    assert rep.dt == 1.0 and rep.t == 2.0 and not rep.fused and not rep.warnings
    assert "no time step" in rep.stability[0].note


FAILURES = {
    "singular": ({"fix": "v.pos.x < -1"}, {}, "nothing is fixed, so rigid motions are free"),
    "no-free": ({"fix": "v.pos.x < 10"}, {}, "every vertex is fixed"),
    "not-converged": ({"forces": "tet_svk\n        tip", "integrator": "static(maxiter=2)"},
                      {}, "did not converge in 2 iterations"),
    "nonfinite": ({"forces": "tet_linear\n        force += vec3(sqrt(0.0001 - "
                   "norm(pos - rest)), 0, 0)"}, {"g": 9.81}, "NaN"),
}


@pytest.mark.parametrize("case", sorted(FAILURES))
def test_solver_failures_are_user_errors(case: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]):
    kwargs, params, words = FAILURES[case]
    path = scene(tmp_path, **kwargs)
    argv = ["run", str(path)] + [a for k, v in params.items() for a in ("-p", f"{k}={v}")]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "gmrules: error:" in err and words in err and "Traceback" not in err
    assert "last good state (step 0" in err
    assert (tmp_path / "bar_last_good.vtu").is_file()


def test_a_solver_error_names_its_reason(tmp_path: Path):
    with pytest.raises(SolverError) as exc:
        run(scene(tmp_path, fix="v.pos.x < -1"))
    assert exc.value.reason == "singular" and exc.value.step == 0


@pytest.mark.parametrize("dt, method", [(1e-3, "cg"), (1.0, "cg-ic0")])
def test_cg_above_direct_max_gives_the_direct_answer(tmp_path: Path, dt: float, method: str):
    """``direct_max=0`` sends every Newton system to CG: Jacobi-preconditioned near the
    explicit limit (about 0.0068 s here), IC(0)-preconditioned at 150 times it, where
    Jacobi needs more than JACOBI_ITERS iterations."""
    cg = run(scene(tmp_path, integrator="implicit_euler(direct_max=0, tol=1e-12)", steps=2,
                   name="cg"), g=9.81, dt=dt)
    direct = run(scene(tmp_path, integrator="implicit_euler(tol=1e-12)", steps=2), g=9.81,
                 dt=dt)
    assert cg.report.solver["linear_solver"] == method
    assert direct.report.solver["linear_solver"] == "direct"
    u_c = cg.gmap.values("pos") - cg.gmap.values("rest")
    u_d = direct.gmap.values("pos") - direct.gmap.values("rest")
    assert np.linalg.norm(u_c - u_d) <= 1e-8 * np.linalg.norm(u_d)


def test_explain_and_dt_auto(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    path = scene(tmp_path, integrator="implicit_euler")
    assert main(["explain", str(path)]) == 0
    out = capsys.readouterr().out
    assert "Newton on the Jacobian" in out and "fused step: off (implicit_euler" in out
    assert "options: tol = 1e-08, maxiter = 30, direct_max = 1000" in out
    assert main(["run", str(path), "--dt", "auto"]) == 1
    assert "implicit_euler is stable at any time step" in capsys.readouterr().err
    assert main(["run", str(scene(tmp_path, name="st")), "--dt", "auto"]) == 0


SOFT = """gmap 1
param k = 100, load = 80
embedding pos : vec3 on vertex
embedding vel : vec3 on vertex = 0
embedding force : vec3 on vertex = 0
embedding mass : float on vertex = 1

# a spring that softens: its tension k s / (1 + s^2) peaks at k / 2 (s = 1)
attribute soft(e: edge) {
    let d = e.a0.pos - e.pos
    let s = norm(d) - 1
    let f = k * s / (1 + s * s) * d / norm(d)
    e.force += f
    e.a0.force -= f
}

scene pull {
    mesh polyline(1, length=1.1)
    fix v.pos.x < 0.5
    step {
        force = vec3(load, 0, 0)
        soft
        integrate static
    }
    run 1 steps
}
"""


def test_a_load_beyond_the_peak_has_no_equilibrium(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]):
    """Below the peak k/2 the spring settles where k s / (1 + s²) = F (s = 0.5 for F = 40);
    above it, Newton's line search finds no decrease: a user error, last state written."""
    path = tmp_path / "soft.rules"
    path.write_text(SOFT)
    runner = run(path, load=40.0)
    assert runner.gmap.values("pos")[1, 0] == pytest.approx(1.5, rel=1e-9)
    assert main(["run", str(path)]) == 1
    err = capsys.readouterr().err
    assert "gmrules: error: integrate static failed at step 0" in err
    assert "line search found no decrease" in err and "no equilibrium" in err
    assert "Traceback" not in err and (tmp_path / "pull_last_good.vtu").is_file()


def test_an_option_from_a_parameter_is_checked_when_the_run_starts(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    path = scene(tmp_path, integrator="static(maxiter=young)")
    assert main(["run", str(path), "-p", "young=2.5"]) == 1
    err = capsys.readouterr().err
    assert "gmrules: error: integrate static: option maxiter = 2.5 is out of range" in err
    assert "Traceback" not in err


def test_static_needs_no_velocities_implicit_euler_does(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]):
    path = tmp_path / "novel.rules"
    path.write_text(SOFT.replace("embedding vel : vec3 on vertex = 0\n", ""))
    runner = run(path, load=40.0)
    assert runner.gmap.values("pos")[1, 0] == pytest.approx(1.5, rel=1e-9)
    path.write_text(path.read_text().replace("integrate static", "integrate implicit_euler"))
    assert main(["run", str(path), "-p", "dt=0.01"]) == 1
    err = capsys.readouterr().err
    assert "gmrules: error: integrate implicit_euler needs velocities" in err
    assert "Traceback" not in err


def test_a_resumed_implicit_run_is_bit_for_bit(tmp_path: Path):
    from gmrules.engine.run import run_scene
    from gmrules.engine.run.checkpoint import load_checkpoint

    path = scene(tmp_path, integrator="implicit_euler", steps=4)
    params = {"g": 9.81, "dt": 1.0}
    run_scene(path, overrides=params, options=RunOptions(checkpoint=tmp_path / "a.npz"))
    run_scene(path, overrides=params, options=RunOptions(steps=2,
                                                         checkpoint=tmp_path / "b.npz"))
    run_scene(path, overrides=params, options=RunOptions(resume=tmp_path / "b.npz",
                                                         checkpoint=tmp_path / "b.npz"))
    a, b = load_checkpoint(tmp_path / "a.npz"), load_checkpoint(tmp_path / "b.npz")
    assert a.step == b.step == 4
    for name in ("pos", "vel", "force"):
        assert np.array_equal(a.gmap.values(name), b.gmap.values(name)), name


COROTATIONAL = """gmap 3
use "std/fem_tet"
use "std/mass3d"
param young = 1e6, poisson = 0.3, density = 1000, ramp = 1
scene cantilever {{
    mesh box({n}, {m}, {m}, size=(0.8, 0.2, 0.2), kind="tet")
    init {{ rest_state; tet_rest; corner_mass; lump_mass }}
    fix v.pos.x < 0.001
    step {{
        force = vec3(0, -9.81, 0) * mass * min(1, (step + 1) / ramp)
        tet_corotational
        integrate static(tol=1e-12, maxiter=40)
    }}
    run {steps} steps
}}
"""


@pytest.mark.parametrize("n, m", [(8, 2), (16, 4)])
def test_a_corotational_cantilever_under_its_full_load_from_rest(tmp_path: Path, n: int,
                                                                 m: int):
    """Gravity bends the co-rotational beam by a fifth of its length.  In one load step from
    rest, the residual's line search alone stalled (0.42 of the first residual after 30
    iterations on box(16, 4, 4)); the natural monotonicity test takes Newton there in a few
    iterations, ending quadratically, to the equilibrium that ten load steps reach."""
    one = tmp_path / "one.rules"
    one.write_text(COROTATIONAL.format(n=n, m=m, steps=1))
    runner = run(one)
    assert runner.report.solver["iterations"] <= 12
    r = np.array(runner.jacobian_step.totals.last_residuals)
    r = r / r[0]
    assert r[-1] <= 1e-11, r
    pairs = [(a, b) for a, b in itertools.pairwise(r) if 1e-10 < b < 1e-2]
    assert len(pairs) >= 2 and all(math.log(b) / math.log(a) >= 1.8 for a, b in pairs), r
    ten = tmp_path / "ten.rules"
    ten.write_text(COROTATIONAL.format(n=n, m=m, steps=10))
    stepped = run(ten, ramp=10)
    rest = runner.gmap.values("rest")
    u1, u10 = runner.gmap.values("pos") - rest, stepped.gmap.values("pos") - rest
    assert u1[:, 1].min() < -0.1 * 0.8 / 2  # a large deflection
    assert np.linalg.norm(u1 - u10) <= 1e-8 * np.linalg.norm(u10)
