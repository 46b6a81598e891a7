"""Accuracy of the continuum elements through static solves, against independent references.

- A tet cantilever under gravity (``std/fem_tet`` ``tet_linear``, ``std/mass3d`` masses,
  ``integrate static``) against scikit-fem's P1 elasticity on the same mesh: the same
  discrete problem, so the displacements agree to the solvers' round-off.
- A bar in uniaxial tension recovers E and ν for the four tet models (small-strain limit;
  the nonlinear models slow: their Jacobian kernels take long to compile the first time).
- Under refinement, the linear tet cantilever's tip sag converges to Timoshenko's (slow).
- Trilinear hexes and bilinear plane-stress quads converge at O(h²) on a manufactured
  solution (slow: first compiles).
- A clamped hex beam's first bending frequency, explicit dynamics, against Euler–Bernoulli
  (slow).

Units: SI (m, Pa, N, kg/m³).  Meshes ``box(…, kind="tet")``; the generator's
``box_cells`` gives the same points and tets to the reference, matched by position.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.compile.threads import run_threads
from gmrules.engine.mesh.generators import box_cells
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene

skfem = pytest.importorskip("skfem")

G = 9.81  # m/s², the runner's gravity magnitude (along -y)
CANTILEVER = """gmap 3
use "std/fem_tet"
use "std/mass3d"
param young = {young!r}, poisson = {nu!r}, density = {rho!r}

scene cantilever {{
    mesh box({nx}, {ny}, {nz}, size=({lx!r}, {ly!r}, {lz!r}), kind="tet")
    init {{ rest_state; tet_rest; corner_mass; lump_mass }}
    fix v.pos.x < {clamp!r}
    step {{
        force = vec3(gx, gy, gz) * mass
        tet_linear
        integrate static(tol=1e-12)
    }}
    run 1 steps
}}
"""


@pytest.fixture(scope="module", autouse=True)
def serial() -> Iterator[None]:
    """Serial loops (small meshes compile and run faster so)."""
    with run_threads(1):
        yield


def _vertex_order(runner: Runner, points: np.ndarray) -> np.ndarray:
    """Index (P,) of each generator point among the runner's vertex values."""
    rest = np.asarray(runner.gmap.values("rest"))
    key = {tuple(np.round(p, 9)): c for c, p in enumerate(rest)}
    return np.array([key[tuple(np.round(p, 9))] for p in points])


def _run(path: Path) -> Runner:
    runner = Runner(setup_scene(path), RunOptions())
    runner.run()
    return runner


def gmrules_cantilever(tmp_path: Path, n: tuple[int, int, int],
                       size: tuple[float, float, float], young: float, nu: float,
                       rho: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static displacement (P, 3) m at the points (P, 3) of ``box_cells``, and its tets."""
    h = size[0] / n[0]
    path = tmp_path / f"cantilever_{n[0]}_{n[1]}_{n[2]}.rules"
    path.write_text(CANTILEVER.format(young=young, nu=nu, rho=rho, nx=n[0], ny=n[1], nz=n[2],
                                      lx=size[0], ly=size[1], lz=size[2], clamp=h / 100))
    runner = _run(path)
    points, cells = box_cells(*n, size, "tet")
    order = _vertex_order(runner, points)
    u = np.asarray(runner.gmap.values("pos")) - np.asarray(runner.gmap.values("rest"))
    return u[order], points, cells["tetra"]


def skfem_static(points: np.ndarray, tets: np.ndarray, young: float, nu: float,
                 body: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """scikit-fem's P1 displacement (P, 3) m under the body force density ``body`` (3,)
    N/m³ with the vertices ``fixed`` (P,) bool clamped: the consistent load ∫ N_a b."""
    from skfem import Basis, ElementTetP1, ElementVector, LinearForm, MeshTet, asm, condense
    from skfem import solve as fem_solve
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    mesh = MeshTet(np.ascontiguousarray(points.T), np.ascontiguousarray(tets.T))
    basis = Basis(mesh, ElementVector(ElementTetP1()))
    lam, mu = lame_parameters(young, nu)
    stiffness = asm(linear_elasticity(lam, mu), basis)

    @LinearForm
    def load(v, _):
        return body[0] * v[0] + body[1] * v[1] + body[2] * v[2]

    dofs = basis.nodal_dofs[:, fixed].ravel()
    u = fem_solve(*condense(stiffness, asm(load, basis), D=dofs))
    return u[basis.nodal_dofs].T.copy()


def test_static_cantilever_equals_scikit_fem(tmp_path: Path) -> None:
    """box(8, 2, 2) of 0.8 × 0.2 × 0.2 m, E = 1 MPa, ν = 0.3, ρ = 1000 kg/m³, clamped at
    x = 0.  The lumped ρV/4 per corner is the consistent P1 load of a constant body force,
    so both solve K u = f with the same K and f: the tolerance 1e-6 (max over vertices of
    |Δu| / max |u|; measured 1.2e-13) covers the static solve's residual tolerance (1e-12
    relative) times the stiffness matrix's condition number, with a wide margin: a wrong
    load, modulus or element would differ by far more than 1e-6."""
    young, nu, rho = 1e6, 0.3, 1000.0
    u, points, tets = gmrules_cantilever(tmp_path, (8, 2, 2), (0.8, 0.2, 0.2), young, nu, rho)
    ref = skfem_static(points, tets, young, nu, np.array([0.0, -rho * G, 0.0]),
                       points[:, 0] < 1e-9)
    scale = np.abs(ref).max()
    assert scale > 0.05  # a real sag (m), not a vacuous comparison
    assert np.abs(u - ref).max() <= 1e-6 * scale


STRETCH = """gmap 3
use "std/fem_tet"
param young = {young!r}, poisson = {nu!r}, sigma = {sigma!r}, kr = {kr!r}

# rollers on the planes y = 0 and z = 0: a penalty on the normal component only, zero on
# the uniaxial state u = ε (x, -ν y, -ν z) (no reaction there: the lateral contraction is
# free); they hold the rotations, the fixed corner vertex the translation along x
attribute roller_y(v: vertex) when v.rest.y < 1e-6 {{
    v.force += vec3(0, -kr * (v.pos.y - v.rest.y), 0)
}}
attribute roller_z(v: vertex) when v.rest.z < 1e-6 {{
    v.force += vec3(0, 0, -kr * (v.pos.z - v.rest.z))
}}

# a uniform traction sigma (Pa) along ±x on the end faces x = L and x = 0 (balanced: the
# fixed corner carries no load): a third of each triangle's area to each corner (the
# consistent load of linear triangles)
attribute end_traction(f: face) when f.rest.x > {xl!r} and f.a0.rest.x > {xl!r}
                                     and f.a1.a0.rest.x > {xl!r} {{
    let area = norm(cross(f.a0.rest - f.rest, f.a1.a0.rest - f.rest)) / 2
    let share = vec3(sigma * area / 3, 0, 0)
    f.force += share
    f.a0.force += share
    f.a1.a0.force += share
}}
attribute start_traction(f: face) when f.rest.x < 1e-6 and f.a0.rest.x < 1e-6
                                       and f.a1.a0.rest.x < 1e-6 {{
    let area = norm(cross(f.a0.rest - f.rest, f.a1.a0.rest - f.rest)) / 2
    let share = vec3(-sigma * area / 3, 0, 0)
    f.force += share
    f.a0.force += share
    f.a1.a0.force += share
}}

scene bar {{
    mesh box(4, 2, 2, size=({lx!r}, {ly!r}, {lz!r}), kind="tet")
    init {{ rest_state; tet_rest }}
    fix v.pos.x < 1e-6 and v.pos.y < 1e-6 and v.pos.z < 1e-6
    step {{
        force = vec3(0, 0, 0)
        {model}
        roller_y
        roller_z
        end_traction
        start_traction
        integrate static(tol=1e-12, maxiter=20)
    }}
    run 1 steps
}}
"""

STRETCH_MODELS = [
    "tet_linear",
    pytest.param("tet_corotational", marks=pytest.mark.slow),
    pytest.param("tet_stvk", marks=pytest.mark.slow),
    pytest.param("tet_neohookean", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("model", STRETCH_MODELS)
def test_bar_stretch_recovers_young_and_poisson(tmp_path: Path, model: str) -> None:
    """A 0.8 × 0.2 × 0.3 m bar (E = 2e5 Pa, ν = 0.3) pulled by σ = E · 1e-6 on both end
    faces, on rollers at y = 0 and z = 0, its corner vertex (0, 0, 0) held (as SOFA's
    LinearElasticity_test, with the lateral contraction free): the measured ε_x = u_x / L
    and ε_y = u_y / H on the far faces give E = σ / ε_x within 1e-4 and ν = -ε_y / ε_x
    within 2e-4 (the nonlinear models' extra terms are O(ε) = 1e-6 relative; the penalty
    and the fixed vertex carry no load on the exact state, so they cost the linear model
    nothing but round-off)."""
    young, nu = 2e5, 0.3
    lx, ly, lz = 0.8, 0.2, 0.3
    sigma = young * 1e-6
    path = tmp_path / f"{model}.rules"
    path.write_text(STRETCH.format(young=young, nu=nu, sigma=sigma, kr=young * 0.1,
                                   xl=lx - 1e-6, lx=lx, ly=ly, lz=lz, model=model))
    runner = _run(path)
    rest = np.asarray(runner.gmap.values("rest"))
    u = np.asarray(runner.gmap.values("pos")) - rest
    far_x, far_y = rest[:, 0] > lx - 1e-6, rest[:, 1] > ly - 1e-6
    eps_x = float(np.mean(u[far_x, 0])) / lx
    eps_y = float(np.mean(u[far_y, 1])) / ly
    assert young * 1e-6 / eps_x == pytest.approx(young, rel=1e-4)
    assert -eps_y / eps_x == pytest.approx(nu, rel=2e-4)
    # the state is uniform: every vertex on u = ε (x, -ν y, -ν z)
    exact = rest * np.array([1.0, -nu, -nu]) * sigma / young
    assert np.abs(u - exact).max() <= 2e-4 * sigma / young * lx


def timoshenko_tip(length: float, height: float, young: float, nu: float,
                   rho: float) -> float:
    """Tip deflection (m) of a square-section cantilever under its own weight: Euler–Bernoulli
    q L⁴ / (8 E I) plus Timoshenko's shear term q L² / (2 κ G A), κ = 5/6, q = ρ g A."""
    area, inertia = height**2, height**4 / 12
    q = rho * G * area
    shear = young / (2 * (1 + nu))
    return q * length**4 / (8 * young * inertia) + q * length**2 / (2 * 5 / 6 * shear * area)


@pytest.mark.slow
def test_tet_cantilever_converges_to_timoshenko(tmp_path: Path) -> None:
    """box(10n, n, n) of 1 × 0.1 × 0.1 m, ν = 0 (no anticlastic effect), E = 1 MPa: the
    relative error of the mean tip sag (the vertices at x = L) falls at every refinement,
    at a rate of at least 1.5 on the last pair.  Measured: errors 0.755, 0.450, 0.175, 0.051
    for n = 1, 2, 4, 8 (as scikit-fem on the same meshes), rates 0.75, 1.36, 1.77:
    constant-strain tets lock in bending, so the error is large on coarse meshes and
    approaches O(h²) on fine ones.  About 11 s (50 s with the first compile)."""
    length, height, young, nu, rho = 1.0, 0.1, 1e6, 0.0, 1000.0
    exact = timoshenko_tip(length, height, young, nu, rho)
    errors = []
    for n in (1, 2, 4, 8):
        u, points, _ = gmrules_cantilever(tmp_path, (10 * n, n, n), (length, height, height),
                                          young, nu, rho)
        tip = -float(np.mean(u[points[:, 0] > length - 1e-9, 1]))
        errors.append(abs(tip - exact) / exact)
    assert all(b < a for a, b in itertools.pairwise(errors)), errors
    rate = math.log2(errors[-2] / errors[-1])
    assert rate >= 1.5, (errors, rate)


MANUFACTURED = """gmap 3
use "std/fem_hex"
param young = {young!r}, poisson = {nu!r}, amp = {amp!r}, h = {h!r}

# the body force b = -div σ(u*) of u* = amp φ c, φ = sin πx sin πy sin πz, c = (1, 2, 3),
# on the unit cube: div σ = μ Δu + (λ + μ) ∇ div u, Δφ = -3π² φ, ∇ div u = amp Hess(φ) c;
# lumped onto the vertices as b(X) h³ (the cell volume of an interior vertex)
attribute manufactured_load(v: vertex) {{
    let X = v.rest
    let mu = young / (2 * (1 + poisson))
    let lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    let sx = sin(pi * X.x)
    let sy = sin(pi * X.y)
    let sz = sin(pi * X.z)
    let cx = cos(pi * X.x)
    let cy = cos(pi * X.y)
    let cz = cos(pi * X.z)
    let phi = sx * sy * sz
    let hess = pi * pi * mat3(vec3(-phi, cx * cy * sz, cx * sy * cz),
                              vec3(cx * cy * sz, -phi, sx * cy * cz),
                              vec3(cx * sy * cz, sx * cy * cz, -phi))
    let c = amp * vec3(1, 2, 3)
    let b = 3 * pi * pi * mu * phi * c - (lam + mu) * mul(hess, c)
    v.force += b * h * h * h
}}

scene manufactured {{
    mesh box({n}, {n}, {n})
    init {{ rest_state }}
    fix v.pos.x < 1e-9 or v.pos.x > 1 - 1e-9 or v.pos.y < 1e-9 or v.pos.y > 1 - 1e-9
        or v.pos.z < 1e-9 or v.pos.z > 1 - 1e-9
    step {{
        force = vec3(0, 0, 0)
        hex_linear
        manufactured_load
        integrate static(tol=1e-12)
    }}
    run 1 steps
}}
"""


def _u_star(rest: np.ndarray, amp: float) -> np.ndarray:
    """u* (P, 3) m at the rest points (P, 3): amp sin πx sin πy sin πz (1, 2, 3)."""
    phi = np.prod(np.sin(np.pi * rest), axis=1)
    return amp * phi[:, None] * np.array([1.0, 2.0, 3.0])


@pytest.mark.slow
def test_hex_linear_converges_at_second_order(tmp_path: Path) -> None:
    """A manufactured solution on the unit cube, box(n, n, n) of trilinear hexes
    (``hex_linear``, E = 1e5 Pa, ν = 0.3), u* = 1e-3 sin πx sin πy sin πz (1, 2, 3) m, zero
    on the boundary (held there), the body force b = -div σ(u*) lumped as b(X_a) h³ on
    each interior vertex.  Lumping keeps second order on this uniform grid: it differs
    from the consistent load ∫ N_a b by h⁵ Δb / 12 + O(h⁷) per vertex, an O(h²) relative
    perturbation of the load, hence of the nodal solution.  The max nodal error over
    max |u*| falls at a rate ≥ 1.8 at each refinement.  Measured: errors 1.78, 0.286,
    0.0647 for n = 2, 4, 8 (0.0158 for n = 16, too slow to keep: 4 minutes), rates 2.63,
    2.15 (2.04)."""
    young, nu, amp = 1e5, 0.3, 1e-3
    errors = []
    for n in (2, 4, 8):
        path = tmp_path / f"manufactured_{n}.rules"
        path.write_text(MANUFACTURED.format(young=young, nu=nu, amp=amp, h=1 / n, n=n))
        runner = _run(path)
        rest = np.asarray(runner.gmap.values("rest"))
        u = np.asarray(runner.gmap.values("pos")) - rest
        exact = _u_star(rest, amp)
        errors.append(float(np.abs(u - exact).max() / np.abs(exact).max()))
    rates = [math.log2(a / b) for a, b in itertools.pairwise(errors)]
    assert min(rates) >= 1.8, (errors, rates)


HEX_BEAM = """gmap 3
use "std/fem_hex"
param young = {young!r}, poisson = 0.0, density = {rho!r}

# each Gauss point's mass density × |det J| to the vertex of its corner (as
# examples/hex_beam.rules): the 2×2×2 rule integrates det J exactly
attribute gauss_mass(c: <a1,a2>) {{
    let p = 1 / 6 + sqrt(3) / 12
    let q = 1 / 6 - sqrt(3) / 12
    let r = 1 / 12
    let J = outer(c.rest, vec3(-p, -p, -p)) + outer(c.a0.rest, vec3(p, -r, -r))
        + outer(c.a1.a0.rest, vec3(-r, p, -r)) + outer(c.a2.a1.a0.rest, vec3(-r, -r, p))
        + outer(c.a0.a1.a0.rest, vec3(r, r, -q)) + outer(c.a2.a0.a1.a0.rest, vec3(r, -q, r))
        + outer(c.a1.a0.a2.a1.a0.rest, vec3(-q, r, r))
        + outer(c.a0.a1.a0.a2.a1.a0.rest, vec3(q, q, q))
    c.mass += density * abs(det(J))
}}

scene beam {{
    mesh box({nx}, {ny}, {ny}, size=({length!r}, {height!r}, {height!r}))
    init {{ rest_state; mass = 0; gauss_mass }}
    fix v.pos.x < 1e-6
    step {{
        force = vec3(gx, gy, gz) * mass
        hex_linear
        integrate symplectic_euler
    }}
    run 1 steps
}}
"""


def _first_bending_omega(tmp_path: Path, nx: int, ny: int, duration: float) -> float:
    """ω (rad/s) of the tip's free oscillation about its sag: a 1 × 0.1 × 0.1 m hex beam
    (E = 1 MPa, ν = 0, 1000 kg/m³) released at rest under gravity, symplectic Euler at
    ``--dt auto`` (0.9 of the limit) for ``duration`` s, the period from the mean interval
    between zero crossings (linearly interpolated) of the tip's mean y about its midrange."""
    path = tmp_path / f"beam_{nx}.rules"
    path.write_text(HEX_BEAM.format(young=1e6, rho=1000.0, nx=nx, ny=ny, length=1.0,
                                    height=0.1))
    probe = Runner(setup_scene(path), RunOptions(steps=1, dt="auto"))
    probe.run()
    dt = probe.dt
    runner = Runner(setup_scene(path), RunOptions(steps=int(duration / dt), dt="auto"))
    ys: list[float] = []

    def record(done: int, total: int) -> None:
        g = runner.gmap
        ys.append(float(g.values("pos")[g.values("rest")[:, 0] > 1 - 1e-6, 1].mean()))

    runner.opt.progress = record
    runner.run()
    y = np.array(ys)
    y = y - (y.max() + y.min()) / 2
    t = dt * np.arange(1, y.size + 1)
    k = np.flatnonzero(np.sign(y[:-1]) != np.sign(y[1:]))
    crossings = t[k] - y[k] * dt / (y[k + 1] - y[k])
    assert crossings.size >= 4
    return math.pi / float(np.mean(np.diff(crossings)))


@pytest.mark.slow
def test_hex_beam_first_bending_frequency(tmp_path: Path) -> None:
    """The first bending frequency of a clamped hex_linear beam (L/H = 10) against
    Euler–Bernoulli's ω1 = 1.8751² √(E I / (ρ A L⁴)) = 3.210 rad/s: within 3 % on
    box(40, 4, 4), and closer than on box(20, 2, 2).  Measured: +5.2 % (20×2×2) and
    +1.5 % (40×4×4): fully integrated trilinear hexes are too stiff in bending (shear
    locking), which shear deformation (Timoshenko, −0.5 % here) does not offset."""
    young, rho, height, length = 1e6, 1000.0, 0.1, 1.0
    eb = 1.8751**2 * math.sqrt(young * height**4 / 12 / (rho * height**2 * length**4))
    coarse = _first_bending_omega(tmp_path, 20, 2, 4.2) / eb - 1
    fine = _first_bending_omega(tmp_path, 40, 4, 4.2) / eb - 1
    assert abs(fine) <= 0.03, (coarse, fine)
    assert abs(fine) < abs(coarse), (coarse, fine)


MANUFACTURED_2D = """gmap 2
use "std/fem_quad"
param young = {young!r}, poisson = {nu!r}, thickness = {th!r}, amp = {amp!r}, h = {h!r}

# b = -div σ(u*), plane stress, u* = amp φ (1, 2, 0), φ = sin πx sin πy on the unit square:
# div σ = μ Δu + (λ* + μ) ∇ div u, λ* = E ν / (1 - ν²), Δφ = -2π² φ; lumped as b(X) t h²
attribute manufactured_load(v: vertex) {{
    let X = v.rest
    let mu = young / (2 * (1 + poisson))
    let lam = young * poisson / (1 - poisson * poisson)
    let phi = sin(pi * X.x) * sin(pi * X.y)
    let cc = cos(pi * X.x) * cos(pi * X.y)
    let hess = pi * pi * mat3(vec3(-phi, cc, 0), vec3(cc, -phi, 0), vec3(0, 0, 0))
    let c = amp * vec3(1, 2, 0)
    let b = 2 * pi * pi * mu * phi * c - (lam + mu) * mul(hess, c)
    v.force += b * thickness * h * h
}}

# the linear membrane has no stiffness out of its plane: a spring holds z at 0 (the exact
# state's, so it adds no force there)
attribute hold_plane(v: vertex) {{
    v.force += vec3(0, 0, -young * thickness * v.pos.z)
}}

scene manufactured {{
    mesh grid({n}, {n})
    init {{ rest_state }}
    fix v.pos.x < 1e-9 or v.pos.x > 1 - 1e-9 or v.pos.y < 1e-9 or v.pos.y > 1 - 1e-9
    step {{
        force = vec3(0, 0, 0)
        quad_linear
        hold_plane
        manufactured_load
        integrate static(tol=1e-12)
    }}
    run 1 steps
}}
"""


@pytest.mark.slow
def test_quad_linear_converges_at_second_order(tmp_path: Path) -> None:
    """The plane-stress analogue on grid(n, n) of bilinear quads (``quad_linear``, E = 1e5
    Pa, ν = 0.3, t = 1 mm): u* = 1e-3 sin πx sin πy (1, 2, 0) m, b = -div σ(u*) lumped as
    b(X_a) t h² (O(h²) relative, as for the hexes); the max nodal error over max |u*|
    falls at a rate ≥ 1.8 at each refinement n = 4, 8, 16.  Measured: errors 0.164,
    0.0385, 0.00949, rates 2.09, 2.02."""
    young, nu, amp = 1e5, 0.3, 1e-3
    errors = []
    for n in (4, 8, 16):
        path = tmp_path / f"manufactured2d_{n}.rules"
        path.write_text(MANUFACTURED_2D.format(young=young, nu=nu, th=1e-3, amp=amp,
                                               h=1 / n, n=n))
        runner = _run(path)
        rest = np.asarray(runner.gmap.values("rest"))
        u = np.asarray(runner.gmap.values("pos")) - rest
        phi = np.sin(np.pi * rest[:, 0]) * np.sin(np.pi * rest[:, 1])
        exact = amp * phi[:, None] * np.array([1.0, 2.0, 0.0])
        errors.append(float(np.abs(u - exact).max() / np.abs(exact).max()))
    rates = [math.log2(a / b) for a, b in itertools.pairwise(errors)]
    assert min(rates) >= 1.8, (errors, rates)
