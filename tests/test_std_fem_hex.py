"""std/fem_hex (trilinear hexahedra, 2×2×2 Gauss points) against an independent numpy
implementation of the textbook formulas (tests/fem_cases.py): Ke = Σ_g Bᵀ D B |det J|,
f = −Ke u; the co-rotational force −R Ke (Rᵀ x − X) with R the QR rotation of the centre's
deformation gradient; St Venant–Kirchhoff P = F S at each Gauss point.  Meshes are boxes
with their rest positions jittered, so the hexahedra are not parallelepipeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fem_cases import (
    BACKENDS,
    HEX_XI,
    assemble_forces,
    forces,
    hex_gauss_data,
    hex_ref_grads,
    hex_stiffness,
    lame,
    qr_q,
    rotation,
    run_rule_on,
    setup,
    shuffled,
    vertex_of_point,
)
from gmrules.engine.cli.main import main
from gmrules.engine.mesh.generators import box_cells

E, NU = 2.0e5, 0.3
N = (3, 2, 2)
SIZE = (0.3, 0.2, 0.2)
RTOL = 1e-12
RULES = ("hex_linear", "hex_corotational", "hex_stvk")


def _case(tmp_path: Path, jitter: float = 0.15, seed: int = 0):
    """(setup, points (P, 3) rest, hex cells (H, 8), vertex id of each point (P,))."""
    s = setup(tmp_path, ["fem_hex"], f"box({N[0]}, {N[1]}, {N[2]}, size={SIZE})", 3,
              f"young = {E}, poisson = {NU}")
    points, cells = box_cells(*N, size=SIZE)
    vid = vertex_of_point(s.gmap, points)
    rng = np.random.default_rng(seed)
    rest = points + jitter * 0.1 * rng.uniform(-1, 1, points.shape)
    return s, rest, cells["hexahedron"], vid


def _on_vertices(vid: np.ndarray, per_point: np.ndarray) -> np.ndarray:
    out = np.zeros_like(per_point)
    out[vid] = per_point
    return out


def _gmrules(s, rule: str, backend: str, vid: np.ndarray, rest: np.ndarray,
             pos: np.ndarray) -> np.ndarray:
    """gmrules' forces per mesh point (P, 3)."""
    f = forces(s, rule, backend, _on_vertices(vid, rest), _on_vertices(vid, pos))
    return f[vid]


def _ref_linear(rest: np.ndarray, cells: np.ndarray, pos: np.ndarray) -> np.ndarray:
    u = pos - rest
    return assemble_forces(rest, cells, lambda c: -(hex_stiffness(rest[c], E, NU)
                                                    @ u[c].ravel()).reshape(8, 3))


def _ref_corotational(rest: np.ndarray, cells: np.ndarray, pos: np.ndarray) -> np.ndarray:
    def element(c: np.ndarray) -> np.ndarray:
        x0, x = rest[c], pos[c]
        g0 = hex_ref_grads(np.zeros(3))
        grad0 = g0 @ np.linalg.inv(x0.T @ g0)
        r = qr_q(x.T @ grad0)  # F0 = Σ_a x_a ⊗ ∇N_a(centre)
        u = (x @ r) - x0  # rows: Rᵀ x_a − X_a
        return -(hex_stiffness(x0, E, NU) @ u.ravel()).reshape(8, 3) @ r.T
    return assemble_forces(rest, cells, element)


def _ref_stvk(rest: np.ndarray, cells: np.ndarray, pos: np.ndarray) -> np.ndarray:
    lam, mu = lame(E, NU)

    def element(c: np.ndarray) -> np.ndarray:
        f = np.zeros((8, 3))
        for grad, dv in hex_gauss_data(rest[c]):
            fg = pos[c].T @ grad
            green = (fg.T @ fg - np.eye(3)) / 2
            p = fg @ (2 * mu * green + lam * np.trace(green) * np.eye(3))
            f -= dv * grad @ p.T  # f_a = −dv P ∇N_a
        return f
    return assemble_forces(rest, cells, element)


REFERENCES = {"hex_linear": _ref_linear, "hex_corotational": _ref_corotational,
              "hex_stvk": _ref_stvk}


def _assert_close(got: np.ndarray, want: np.ndarray, rtol: float = RTOL) -> None:
    """Relative to the largest force: |got − want| ≤ rtol · max |want|."""
    scale = np.abs(want).max()
    assert scale > 0
    err = np.abs(got - want).max() / scale
    assert err <= rtol, err


def test_reference_shape_gradients_sum_to_zero_and_give_the_identity():
    """Sanity of the reference itself: Σ_a ∇N_a = 0 and Σ_a X_a ⊗ ∇_X N_a = I."""
    for xi in np.random.default_rng(1).uniform(-1, 1, (5, 3)):
        g = hex_ref_grads(xi)
        np.testing.assert_allclose(g.sum(axis=0), 0, atol=1e-15)
        np.testing.assert_allclose(HEX_XI.T @ g, np.eye(3), atol=1e-15)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("rule", RULES)
def test_forces_equal_the_textbook_implementation(tmp_path, rule, backend):
    s, rest, cells, vid = _case(tmp_path)
    rng = np.random.default_rng(2)
    # a large rotation plus a moderate random deformation
    rot = rotation([1, 2, 3], 0.7)
    pos = rest @ rot.T + 0.004 * rng.standard_normal(rest.shape)
    got = _gmrules(s, rule, backend, vid, rest, pos)
    _assert_close(got, REFERENCES[rule](rest, cells, pos))


@pytest.mark.parametrize("rule", RULES)
def test_both_back_ends_agree(tmp_path, rule):
    s, rest, _, vid = _case(tmp_path)
    pos = rest + 0.01 * np.random.default_rng(3).standard_normal(rest.shape)
    a = _gmrules(s, rule, "numba", vid, rest, pos)
    b = _gmrules(s, rule, "numpy", vid, rest, pos)
    _assert_close(a, b, 1e-13)


def _interior(points: np.ndarray) -> np.ndarray:
    lo, hi = points.min(axis=0), points.max(axis=0)
    return np.flatnonzero(((points > lo + 1e-9) & (points < hi - 1e-9)).all(axis=1))


@pytest.mark.parametrize("rule", RULES)
def test_patch_test_affine_displacement(tmp_path, rule):
    """An affine displacement of a distorted mesh gives a constant strain: the interior
    vertices feel no force (relative to the boundary forces, 1e-12)."""
    s, rest, _, vid = _case(tmp_path, jitter=0.3)
    points, _ = box_cells(*N, size=SIZE)
    inner = _interior(points)
    assert inner.size == 2  # (3-1)(2-1)(2-1) interior vertices
    a = np.array([[1e-3, 2e-3, -1e-3], [0.5e-3, -2e-3, 1e-3], [3e-3, 1e-3, 1.5e-3]])
    pos = rest + rest @ a.T + np.array([0.1, -0.2, 0.3])
    f = _gmrules(s, rule, "numba", vid, rest, pos)
    scale = np.abs(f).max()
    assert scale > 1.0  # the boundary is loaded
    assert np.abs(f[inner]).max() <= 1e-12 * scale


def test_rigid_rotation(tmp_path):
    """A rigid rotation: co-rotational and StVK give no force; linear gives a spurious
    one, of the size of the linear stiffness times the rotation's displacement."""
    s, rest, cells, vid = _case(tmp_path)
    rot = rotation([0.3, -1, 0.5], 0.9)
    pos = rest @ rot.T + np.array([1.0, 2.0, -0.5])
    lin = _gmrules(s, "hex_linear", "numba", vid, rest, pos)
    np.testing.assert_allclose(lin, _ref_linear(rest, cells, pos), rtol=0,
                               atol=RTOL * np.abs(lin).max())
    scale = np.abs(lin).max()
    assert scale > 0.1 * E * 0.1 ** 2  # spurious: E h² × O(rotation) (N)
    for rule in ("hex_corotational", "hex_stvk"):
        f = _gmrules(s, rule, "numba", vid, rest, pos)
        assert np.abs(f).max() <= RTOL * scale, rule


def test_linear_is_the_corotational_force_at_small_strain_without_rotation(tmp_path):
    """Without rotation both laws agree to first order: the co-rotational force of a
    displacement of size δ differs from the linear one by O(δ²)."""
    s, rest, _, vid = _case(tmp_path)
    du = np.random.default_rng(4).standard_normal(rest.shape)
    gaps = []
    for delta in (1e-4, 1e-5):
        pos = rest + delta * du
        lin = _gmrules(s, "hex_linear", "numpy", vid, rest, pos)
        cor = _gmrules(s, "hex_corotational", "numpy", vid, rest, pos)
        gaps.append(np.abs(cor - lin).max() / np.abs(lin).max())
    assert gaps[1] < gaps[0] / 5  # relative gap ∝ δ


SCENE = """gmap 3
use "std/fem_hex"
param young = 5e4, poisson = 0.3, dt = 2e-4
scene beam {{
    mesh box(4, 1, 1, size=(0.4, 0.1, 0.1))
    init {{ rest_state }}
    fix v.pos.x < 0.001
    step {{
        force = vec3(gx, gy, gz) * mass
        {rule}
        integrate symplectic_euler
    }}
    run 20 steps every 10 -> "out/beam.pvd" write pos
}}
"""


@pytest.mark.parametrize("rule", RULES)
def test_a_scene_runs_with_numba(tmp_path, rule, monkeypatch):
    path = tmp_path / "beam.rules"
    path.write_text(SCENE.format(rule=rule))
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(path), "--backend", "numba"]) == 0
    assert (tmp_path / "out" / "beam.pvd").is_file()


@pytest.mark.parametrize("rule", RULES)
def test_any_dart_of_a_corner_gives_the_same_forces(tmp_path, rule):
    """Rows run at the smallest dart of each corner; renumbering the darts at random moves
    them to other darts (other axis orders and cube frames): the forces do not change."""
    s, rest, _, vid = _case(tmp_path)
    pos = rest @ rotation([1, 1, 0], 0.4).T + 0.005 * np.random.default_rng(5).standard_normal(
        rest.shape)
    want = forces(s, rule, "numpy", _on_vertices(vid, rest), _on_vertices(vid, pos))
    g2, old, old_dart = shuffled(s.gmap, ("pos", "rest", "force"), seed=6)
    g2.set_values("force", np.zeros_like(want))
    moved = ~np.isin(old_dart[g2.cell_index((1, 2)).reps], s.gmap.cell_index((1, 2)).reps)
    assert moved.mean() > 0.7  # most corners run at another of their 6 darts
    run_rule_on(s, rule, "numpy", g2)
    _assert_close(np.asarray(g2.values("force")), want[old])
