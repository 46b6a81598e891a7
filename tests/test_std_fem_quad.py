"""std/fem_quad (bilinear plane-stress membranes in 3D, 2×2 Gauss points) against an
independent numpy implementation (tests/fem_cases.py): the textbook 2D plane-stress
Ke = Σ_g Bᵀ D B t |det J| in the plane of the rest grid, which is tilted in space, with the
displacement taken in that plane (a membrane has no out-of-plane stiffness); the
co-rotational force −R Ke (Rᵀ x − X); the StVK membrane P = F S at each Gauss point."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fem_cases import (
    BACKENDS,
    QUAD_GAUSS,
    assemble_forces,
    forces,
    qr_q,
    quad_ref_grads,
    quad_stiffness,
    rotation,
    run_rule_on,
    setup,
    shuffled,
    vertex_of_point,
)
from gmrules.engine.cli.main import main
from gmrules.engine.mesh.generators import grid_cells

E, NU, T = 5.0e3, 0.3, 2e-3
W, H, SIZE = 3, 2, (0.3, 0.2)
RTOL = 1e-12
TILT = rotation([1.0, -0.5, 0.2], 0.8)  # the rest plane: z = 0 rotated by TILT
SHIFT = np.array([0.1, 0.2, -0.3])


def _case(tmp_path: Path, jitter: float = 0.01, seed: int = 0):
    """(setup, rest (P, 3) in the tilted plane, in-plane rest (P, 2), cells (Q, 4), vertex
    id of each point (P,))."""
    s = setup(tmp_path, ["fem_quad"], f"grid({W}, {H}, size={SIZE})", 2,
              f"young = {E}, poisson = {NU}, thickness = {T}")
    points, cells = grid_cells(W, H, size=SIZE)
    vid = vertex_of_point(s.gmap, points)
    plane = points[:, :2] + jitter * np.random.default_rng(seed).uniform(-1, 1, (len(points), 2))
    rest = np.column_stack([plane, np.zeros(len(points))]) @ TILT.T + SHIFT
    return s, rest, plane, cells["quad"], vid


def _gmrules(s, rule: str, backend: str, vid, rest, pos) -> np.ndarray:
    def on_v(a):
        out = np.zeros_like(a)
        out[vid] = a
        return out
    return forces(s, rule, backend, on_v(rest), on_v(pos))[vid]


def _membrane(plane: np.ndarray, cells: np.ndarray, u: np.ndarray) -> np.ndarray:
    """−K u for 3D displacements u (P, 3) of the tilted grid: forces (P, 3)."""
    u_loc = u @ TILT  # components in the plane's frame (x, y in plane, z normal)

    def element(c):
        f2 = -(quad_stiffness(plane[c], E, NU, T) @ u_loc[c, :2].ravel()).reshape(4, 2)
        return np.column_stack([f2, np.zeros(4)])
    return assemble_forces(np.column_stack([plane, np.zeros(len(plane))]), cells,
                           element) @ TILT.T


def _ref_linear(rest, plane, cells, pos):
    return _membrane(plane, cells, pos - rest)


def _ref_corotational(rest, plane, cells, pos):
    def element(c):
        x0, x = rest[c], pos[c]
        t1 = x0[1] - x0[0] + x0[2] - x0[3]  # meshio order: 0 (−,−), 1 (+,−), 2 (+,+), 3 (−,+)
        t2 = x0[3] - x0[0] + x0[2] - x0[1]
        s1 = x[1] - x[0] + x[2] - x[3]
        s2 = x[3] - x[0] + x[2] - x[1]
        unit = lambda v: v / np.linalg.norm(v)  # noqa: E731
        f0 = np.column_stack([s1, s2, unit(np.cross(s1, s2))]) @ np.linalg.inv(
            np.column_stack([t1, t2, unit(np.cross(t1, t2))]))
        r = qr_q(f0)
        u_loc = (x @ r - x0) @ TILT  # Rᵀ x_b − X_b in the plane's frame
        f2 = -(quad_stiffness(plane[c], E, NU, T) @ u_loc[:, :2].ravel()).reshape(4, 2)
        return np.column_stack([f2, np.zeros(4)]) @ TILT.T @ r.T
    return assemble_forces(rest, cells, element)


def _ref_stvk(rest, plane, cells, pos):
    """Per Gauss point in the plane's 2D coordinates: F (3, 2) = Σ x_b ⊗ ∇N_b,
    E = (FᵀF − I)/2, plane-stress S, f_b = −t |det J| F S ∇N_b."""
    k = E / (1 - NU**2)

    def element(c):
        f = np.zeros((4, 3))
        for xi in QUAD_GAUSS:
            gr = quad_ref_grads(xi)
            jac = plane[c].T @ gr
            grad = gr @ np.linalg.inv(jac)  # (4, 2)
            fg = pos[c].T @ grad  # (3, 2)
            green = (fg.T @ fg - np.eye(2)) / 2
            stress = k * ((1 - NU) * green + NU * np.trace(green) * np.eye(2))
            f -= T * abs(np.linalg.det(jac)) * grad @ (fg @ stress).T
        return f
    return assemble_forces(rest, cells, element)


REFERENCES = {"quad_linear": _ref_linear, "quad_corotational": _ref_corotational,
              "quad_stvk": _ref_stvk}
RULES = tuple(REFERENCES)


def _assert_close(got, want, rtol=RTOL):
    scale = np.abs(want).max()
    assert scale > 0
    assert np.abs(got - want).max() <= rtol * scale, np.abs(got - want).max() / scale


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("rule", RULES)
def test_forces_equal_the_textbook_implementation(tmp_path, rule, backend):
    s, rest, plane, cells, vid = _case(tmp_path)
    rng = np.random.default_rng(1)
    rot = rotation([0.2, 1, -0.4], 0.6)
    pos = (rest - SHIFT) @ rot.T + 0.002 * rng.standard_normal(rest.shape)
    got = _gmrules(s, rule, backend, vid, rest, pos)
    _assert_close(got, REFERENCES[rule](rest, plane, cells, pos))


def test_a_planar_grid_is_2d_plane_stress(tmp_path):
    """On the untilted grid (z = 0) the forces are the 2D ones, with no z component, and an
    out-of-plane displacement gives no linear force."""
    s = setup(tmp_path, ["fem_quad"], f"grid({W}, {H}, size={SIZE})", 2,
              f"young = {E}, poisson = {NU}, thickness = {T}")
    points, cells = grid_cells(W, H, size=SIZE)
    vid = vertex_of_point(s.gmap, points)
    u = 0.003 * np.random.default_rng(2).standard_normal(points.shape)
    got = _gmrules(s, "quad_linear", "numba", vid, points, points + u)
    want = assemble_forces(points[:, :2], cells["quad"], lambda c: -(
        quad_stiffness(points[c, :2], E, NU, T) @ u[c, :2].ravel()).reshape(4, 2))
    _assert_close(got[:, :2], want)
    assert np.abs(got[:, 2]).max() <= RTOL * np.abs(want).max()


@pytest.mark.parametrize("rule", RULES)
def test_both_back_ends_agree(tmp_path, rule):
    s, rest, _, _, vid = _case(tmp_path)
    pos = rest + 0.005 * np.random.default_rng(3).standard_normal(rest.shape)
    _assert_close(_gmrules(s, rule, "numba", vid, rest, pos),
                  _gmrules(s, rule, "numpy", vid, rest, pos), 1e-13)


@pytest.mark.parametrize("rule", RULES)
def test_patch_test_affine_displacement(tmp_path, rule):
    """An affine in-plane displacement of a distorted grid: constant strain, no force on
    the interior vertices (relative to the boundary forces, 1e-12)."""
    s, rest, _, _, vid = _case(tmp_path, jitter=0.03)
    points, _ = grid_cells(W, H, size=SIZE)
    inner = np.flatnonzero((points[:, 0] > 1e-9) & (points[:, 0] < SIZE[0] - 1e-9)
                           & (points[:, 1] > 1e-9) & (points[:, 1] < SIZE[1] - 1e-9))
    assert inner.size == (W - 1) * (H - 1)
    a2 = np.array([[2e-3, -1e-3, 0], [1.5e-3, 3e-3, 0], [0, 0, 0]])
    a = TILT @ a2 @ TILT.T  # the in-plane map, in space
    pos = rest + (rest - SHIFT) @ a.T + np.array([0.5, -0.1, 0.2])
    f = _gmrules(s, rule, "numba", vid, rest, pos)
    assert np.abs(f).max() > 1e-3
    assert np.abs(f[inner]).max() <= 1e-12 * np.abs(f).max()


def test_rigid_rotation(tmp_path):
    """A rigid 3D rotation: no co-rotational or StVK force; a spurious linear one."""
    s, rest, plane, cells, vid = _case(tmp_path)
    rot = rotation([0.3, -1, 0.5], 1.1)
    pos = rest @ rot.T + np.array([1.0, -2.0, 0.5])
    lin = _gmrules(s, "quad_linear", "numba", vid, rest, pos)
    _assert_close(lin, _ref_linear(rest, plane, cells, pos))
    scale = np.abs(lin).max()
    assert scale > 0.05 * E * T * 0.1  # E t h × O(rotation) (N)
    for rule in ("quad_corotational", "quad_stvk"):
        f = _gmrules(s, rule, "numba", vid, rest, pos)
        assert np.abs(f).max() <= RTOL * scale, rule


SCENE = """gmap 2
use "std/fem_quad"
param young = 1e4, poisson = 0.3, thickness = 1e-3, dt = 2e-4
scene sheet {{
    mesh grid(6, 3, size=(0.6, 0.3))
    init {{ rest_state }}
    fix v.pos.x < 0.001
    step {{
        force = vec3(gx, gy, gz) * mass
        {rule}
        integrate symplectic_euler
    }}
    run 20 steps every 10 -> "out/sheet.pvd" write pos
}}
"""


@pytest.mark.parametrize("rule", RULES)
def test_a_scene_runs_with_numba(tmp_path, rule, monkeypatch):
    path = tmp_path / "sheet.rules"
    path.write_text(SCENE.format(rule=rule))
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(path), "--backend", "numba"]) == 0
    assert (tmp_path / "out" / "sheet.pvd").is_file()


@pytest.mark.parametrize("rule", RULES)
def test_either_dart_of_a_corner_gives_the_same_forces(tmp_path, rule):
    """Renumbering the darts at random moves most rows to the other dart of their corner
    (ξ and η swapped): the forces do not change."""
    s, rest, _, _, vid = _case(tmp_path)
    pos = rest + 0.005 * np.random.default_rng(7).standard_normal(rest.shape)
    want = _gmrules(s, rule, "numpy", vid, rest, pos)  # per point; the G-map keeps them
    g2, old, old_dart = shuffled(s.gmap, ("pos", "rest", "force"), seed=8)
    g2.set_values("force", np.zeros_like(rest))
    moved = ~np.isin(old_dart[g2.cell_index((1,)).reps], s.gmap.cell_index((1,)).reps)
    assert moved.mean() > 0.3
    run_rule_on(s, rule, "numpy", g2)
    point_of_vertex = np.empty(vid.size, dtype=np.int64)
    point_of_vertex[vid] = np.arange(vid.size)
    got = np.zeros_like(rest)
    got[point_of_vertex[old]] = np.asarray(g2.values("force"))
    _assert_close(got, want)
