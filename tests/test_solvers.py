"""The Newton solvers (static equilibrium, backward Euler) against analytic answers, and the
finite-difference Jacobian provider against analytic Jacobians."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import scipy.sparse as sp
from gmrules.engine.run.fd_jacobian import FDJacobian, color_distance2
from gmrules.engine.run.jacobian import StepJacobian
from gmrules.physics.integrators import INTEGRATORS
from gmrules.physics.solvers import SolveError, System, backward_euler, static_solve

# --------------------------------------------------------------- analytic force models

def springs(x: np.ndarray, edges: np.ndarray, k: float, l0: float, load: np.ndarray
            ) -> tuple[np.ndarray, sp.csr_matrix]:
    """Hooke springs plus a constant load: the force (N, 3) N and ∂f/∂x (3N, 3N) N/m, from
    f_i = k (L − l0) d/L, d = x_j − x_i, ∂f_i/∂x_j = k [(1 − l0/L) I + (l0/L) d̂ d̂ᵀ]."""
    n = len(x)
    i, j = edges[:, 0], edges[:, 1]
    d = x[j] - x[i]
    length = np.linalg.norm(d, axis=1)
    f = (k * (length - l0) / length)[:, None] * d
    force = load.copy()
    np.add.at(force, i, f)
    np.add.at(force, j, -f)
    u = d / length[:, None]
    blk = k * ((1 - l0 / length)[:, None, None] * np.eye(3)
               + (l0 / length)[:, None, None] * u[:, :, None] * u[:, None, :])
    rows, cols, vals = [], [], []
    for a, b, s in ((i, j, 1.0), (j, i, 1.0), (i, i, -1.0), (j, j, -1.0)):
        r = (3 * a[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
        c = (3 * b[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
        rows.append(r.ravel())
        cols.append(c.ravel())
        vals.append((s * blk).ravel())
    dfdx = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(3 * n, 3 * n))
    return force, dfdx


def spring_system(edges, k, l0, load, fixed, mass=None, c=0.0) -> System:
    """Springs, a load and a linear damping force −c v, with their exact Jacobian."""
    n = len(fixed)

    def jacobian(x, v):
        f, dfdx = springs(x, edges, k, l0, load)
        return StepJacobian(f - c * v, dfdx, -c * sp.identity(3 * n, format="csr"))

    return System(lambda x, v: jacobian(x, v).force, jacobian,
                  np.ones(n) if mass is None else mass, np.asarray(fixed))


def chain(n: int, spacing: float = 1.1):
    """n + 1 vertices on the x axis, springs (rest length 1) between neighbours, vertex 0
    fixed; stretched, so that the chain resists transverse motion (k (1 − l0/L) > 0)."""
    x = np.zeros((n + 1, 3))
    x[:, 0] = spacing * np.arange(n + 1)
    edges = np.stack([np.arange(n), np.arange(1, n + 1)], axis=1)
    fixed = np.zeros(n + 1, dtype=bool)
    fixed[0] = True
    return x, edges, fixed


# ------------------------------------------------------------------------ static solves

def test_spring_chain_under_an_end_load_has_the_exact_static_displacement():
    k, load_f, n = 50.0, 3.0, 6
    x, edges, fixed = chain(n)
    load = np.zeros_like(x)
    load[-1, 0] = load_f
    sys_ = spring_system(edges, k, 1.0, load, fixed)
    x1, v1, stats = static_solve(x, np.ones_like(x), 0.0, 1.0, sys_)
    # every spring carries the load: L = l0 + F / k, so x_i = i (1 + F / k)
    np.testing.assert_allclose(x1[:, 0], np.arange(n + 1) * (1 + load_f / k), rtol=1e-12)
    np.testing.assert_array_equal(x1[:, 1:], 0.0)
    np.testing.assert_array_equal(v1[1:], 0.0)  # velocities stay zero
    assert stats.iterations == 1 and stats.linear_solves == 1  # linear: one Newton step


def rotated_spring(load_y: float = 30.0):
    """One spring (k = 100, l0 = 1) from a fixed origin, the free end at (1.2, 0, 0) under a
    load along y: at equilibrium the spring lies along y with L = 1 + F/k (a rotation of
    90°, strongly nonlinear)."""
    x = np.array([[0.0, 0, 0], [1.2, 0, 0]])
    load = np.zeros_like(x)
    load[1, 1] = load_y
    return x, spring_system(np.array([[0, 1]]), 100.0, 1.0, load, np.array([True, False]))


def test_newton_converges_quadratically_under_a_large_rotation():
    x, sys_ = rotated_spring()
    x1, _, stats = static_solve(x, np.zeros_like(x), 0.0, 1.0, sys_, tol=1e-14, maxiter=50)
    np.testing.assert_allclose(x1[1], [0.0, 1.3, 0.0], atol=1e-12)
    r = np.array(stats.residuals) / stats.residuals[0]
    tail = [(a, b) for a, b in itertools.pairwise(r) if 1e-13 < b < 1e-1]
    assert tail, r
    a, b = tail[-1]  # the last pair above rounding: r_{k+1} ≈ C r_k²
    assert math.log(b) / math.log(a) >= 1.8, r


def test_static_failures_have_a_reason():
    x, edges, fixed = chain(3)
    load = np.zeros_like(x)
    with pytest.raises(SolveError) as exc:  # nothing fixed: translations cost nothing
        load[-1, 0] = 1.0
        static_solve(x, x * 0, 0.0, 1.0, spring_system(edges, 10.0, 1.0, load, fixed * False))
    assert exc.value.reason == "singular"
    with pytest.raises(SolveError) as exc:
        static_solve(x, x * 0, 0.0, 1.0, spring_system(edges, 10.0, 1.0, load, fixed | True))
    assert exc.value.reason == "no-free"
    # a free vertex that no spring holds: its rows of K are zero (SuperLU: exactly singular)
    lone = np.vstack([x, [[9.0, 9.0, 9.0]]])
    with pytest.raises(SolveError, match="singular") as exc:
        static_solve(lone, lone * 0, 0.0, 1.0, spring_system(
            edges, 10.0, 1.0, np.vstack([load, [[0, 0, 0]]]), np.r_[fixed, False]))
    assert exc.value.reason == "singular"
    xr, sys_ = rotated_spring()
    with pytest.raises(SolveError) as exc:
        static_solve(xr, xr * 0, 0.0, 1.0, sys_, maxiter=2)
    assert exc.value.reason == "not-converged" and exc.value.stats.iterations == 2
    bad = System(lambda x, v: x * np.nan, sys_.jacobian, sys_.mass, sys_.fixed)
    with pytest.raises(SolveError) as exc:
        static_solve(xr, xr * 0, 0.0, 1.0, bad)
    assert exc.value.reason == "nonfinite"


# --------------------------------------------------------------------- backward Euler

K_OSC, C_OSC = 4 * math.pi**2, 0.8  # N/m, N·s/m on a 1 kg mass: ω = 2π rad/s


def oscillator(c: float = 0.0) -> System:
    """x'' = −K x − c x' on one free vertex (each component alone)."""
    def jacobian(x, v):
        return StepJacobian(-K_OSC * x - c * v, -K_OSC * sp.identity(3, format="csr"),
                            -c * sp.identity(3, format="csr"))
    return System(lambda x, v: jacobian(x, v).force, jacobian, np.ones(1),
                  np.zeros(1, dtype=bool))


def test_one_step_is_the_backward_euler_solution_of_the_linear_system():
    dt = 0.05
    x, v = np.array([[1.0, 0.0, 0.0]]), np.array([[0.3, 0.0, 0.0]])
    x1, v1, stats = backward_euler(x, v, 0.0, dt, oscillator(C_OSC))
    a = np.array([[1.0, -dt], [dt * K_OSC, 1.0 + dt * C_OSC]])
    ref = np.linalg.solve(a, [1.0, 0.3])
    assert x1[0, 0] == pytest.approx(ref[0], rel=1e-12)
    assert v1[0, 0] == pytest.approx(ref[1], rel=1e-12)
    assert stats.iterations == 1


def exact_oscillator(t: float, c: float) -> tuple[float, float]:
    g = c / 2
    wd = math.sqrt(K_OSC - g * g)
    env = math.exp(-g * t)
    return (env * (math.cos(wd * t) + g / wd * math.sin(wd * t)),
            -env * K_OSC / wd * math.sin(wd * t))


@pytest.mark.parametrize("c", [0.0, C_OSC], ids=["undamped", "damped"])
def test_backward_euler_is_of_order_one(c):
    t_end, errs, dts = 0.6, [], [1 / 800, 1 / 1600, 1 / 3200]
    sys_ = oscillator(c)
    for dt in dts:
        x, v = np.array([[1.0, 0, 0]]), np.zeros((1, 3))
        for _ in range(round(t_end / dt)):
            x, v, _ = backward_euler(x, v, 0.0, dt, sys_)
        xe, ve = exact_oscillator(t_end, c)
        errs.append(math.hypot(x[0, 0] - xe, (v[0, 0] - ve) / math.sqrt(K_OSC)))
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert slope == pytest.approx(1.0, abs=0.1)


def test_backward_euler_is_stable_at_1000_times_the_explicit_limit():
    dt = 1000 * 2.0 / math.sqrt(K_OSC)
    x, v = np.array([[1.0, 0, 0]]), np.zeros((1, 3))
    energy = []
    for _ in range(20):
        x, v, _ = backward_euler(x, v, 0.0, dt, oscillator())
        energy.append(0.5 * K_OSC * x[0, 0] ** 2 + 0.5 * v[0, 0] ** 2)
    assert np.all(np.isfinite(energy)) and np.all(np.diff(energy) <= 0)
    assert INTEGRATORS["implicit_euler"].stability_factor == math.inf


def test_a_huge_step_from_rest_lands_on_the_static_solution():
    x, edges, fixed = chain(5)
    load = np.zeros_like(x)
    load[-1] = [2.0, 1.0, 0.0]  # a transverse part: the solve is nonlinear
    # damping c shifts x₁ by about c |u| / (K dt): c = 0.01 keeps that below 1e-7
    sys_ = spring_system(edges, 40.0, 1.0, load, fixed, mass=np.full(6, 0.1), c=0.01)
    xs, _, _ = static_solve(x, x * 0, 0.0, 1.0, sys_, tol=1e-12, maxiter=60)
    xb, _, _ = backward_euler(x, x * 0, 0.0, 1e6, sys_, tol=1e-12, maxiter=60)
    u_s, u_b = xs - x, xb - x
    assert np.linalg.norm(u_b - u_s) <= 1e-6 * np.linalg.norm(u_s)


def test_cg_and_the_direct_solve_agree():
    x, edges, fixed = chain(8)
    rng = np.random.default_rng(1)
    v = rng.normal(size=x.shape)
    load = rng.normal(size=x.shape)
    sys_ = spring_system(edges, 1e4, 1.0, load, fixed, c=2.0)
    _, vd, sd = backward_euler(x, v, 0.0, 0.1, sys_, tol=1e-12, direct_max=10**9)
    _, vc, sc = backward_euler(x, v, 0.0, 0.1, sys_, tol=1e-12, direct_max=0)
    assert sd.method == "direct" and sc.method == "cg"
    np.testing.assert_allclose(vc, vd, rtol=1e-7, atol=1e-9)


# ------------------------------------------------------------- finite-difference provider

def test_distance2_coloring_separates_vertices_two_apart():
    rng = np.random.default_rng(3)
    n = 300
    i, j = rng.integers(0, n, 900), rng.integers(0, n, 900)
    a = sp.csr_matrix((np.ones(2 * i.size + n), (np.r_[i, j, np.arange(n)],
                                                  np.r_[j, i, np.arange(n)])), shape=(n, n))
    colors = color_distance2(a)
    a2 = (a @ a).tocoo()
    off = a2.row != a2.col
    assert (colors >= 0).all()
    assert not np.any(colors[a2.row[off]] == colors[a2.col[off]])


def test_fd_jacobian_matches_the_analytic_spring_jacobian():
    rng = np.random.default_rng(0)
    x, edges, fixed = chain(7)
    x = x + 0.2 * rng.normal(size=x.shape)
    load = np.zeros_like(x)
    sys_ = spring_system(edges, 30.0, 1.0, load, fixed, c=0.7)
    n = len(x)
    pattern = sp.identity(n, format="csr") + sp.csr_matrix(
        (np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]],
                                   np.r_[edges[:, 1], edges[:, 0]])), shape=(n, n))
    fd = FDJacobian(sys_.force, pattern.astype(bool), reads_vel=True)
    assert 3 <= fd.n_colors <= 5  # a path: 3 at least, Δ(A²) + 1 = 5 at most
    v = rng.normal(size=x.shape)
    got, ref = fd(x, v), sys_.jacobian(x, v)
    np.testing.assert_allclose(got.force, ref.force, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(got.dfdx.toarray(), ref.dfdx.toarray(), rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(got.dfdv.toarray(), ref.dfdv.toarray(), rtol=1e-7, atol=1e-8)
    assert fd.evaluations == 2 * 2 * 3 * fd.n_colors + 1  # ± h, x and v, 3 components


PULL = """gmap 2
embedding pos : vec3 on vertex
embedding vel : vec3 on vertex = 0
embedding force : vec3 on vertex = 0
embedding mass : float on vertex = 1

# each face pulls the vertex of its row dart towards the face's centroid (a reduction)
attribute pull(f: face) {
    f.force += mean(f.<a0,a1>.pos) - f.pos
}

scene s {
    mesh grid(3, 2, size=(3, 2))
    fix v.pos.x < 0.5
    step { force = vec3(0, 0, 0); pull; integrate symplectic_euler }
    run 1 steps
}
"""


def test_the_pattern_covers_the_vertices_of_orbit_reductions(tmp_path):
    """Vertices share a row of ``pull`` exactly when they share a quad: on a unit grid,
    when their coordinates differ by at most 1 in x and in y."""
    from gmrules.engine.run import Runner, RunOptions
    from gmrules.engine.run.fd_jacobian import vertex_pattern
    from gmrules.engine.run.scene import setup_scene

    path = tmp_path / "pull.rules"
    path.write_text(PULL)
    runner = Runner(setup_scene(path), RunOptions(backend="numpy"))
    kernels = [i.kernel.impl for i in runner.plan.force_items]
    got = vertex_pattern(runner.gmap, kernels).toarray()
    p = runner.gmap.values("pos")
    near = (np.abs(p[:, None, :2] - p[None, :, :2]) <= 1 + 1e-9).all(axis=2)
    np.testing.assert_array_equal(got, near)


def test_the_pattern_of_a_tet_rule_is_the_tets_vertex_adjacency(tmp_path):
    """Against the G-map's own cells: two vertices are adjacent when darts of both lie in
    one volume."""
    import sys
    from pathlib import Path

    from gmrules.engine.run import Runner, RunOptions
    from gmrules.engine.run.fd_jacobian import vertex_pattern
    from gmrules.engine.run.scene import setup_scene

    sys.path.insert(0, str(Path(__file__).parent))
    from test_solve_scenes import scene

    runner = Runner(setup_scene(scene(tmp_path)), RunOptions(backend="numpy"))
    kernels = [i.kernel.impl for i in runner.plan.force_items]
    got = vertex_pattern(runner.gmap, kernels).toarray()
    g = runner.gmap
    vol = g.cell_index("volume").labels
    ver = g.cell_index(g.orbit_type("vertex")).labels
    alive = (vol >= 0) & (ver >= 0)
    inc = sp.csr_matrix((np.ones(int(alive.sum())), (vol[alive], ver[alive])))
    inc.data[:] = 1.0
    ref = ((inc.T @ inc).toarray() > 0) | np.eye(got.shape[0], dtype=bool)
    np.testing.assert_array_equal(got, ref)
