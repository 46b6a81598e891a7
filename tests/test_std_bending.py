"""``std/bending``: Bridson, Marino, Fedkiw (2003) dihedral bending against numpy.

The reference below is written from the paper's formulas on the generator's triangle list
(interior edges found by sorting vertex pairs), with θ from ``arctan2``; it never uses the
G-map's navigation.  Vertices are matched to G-map cells by position.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.mesh.generators import grid_cells
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup, setup_scene

BACKENDS = ("numba", "numpy")
KB, KC = 2.0e-3, 5.0e-4  # N·m, N·m·s


def _setup(tmp_path: Path, mesh: str) -> SceneSetup:
    path = tmp_path / "b.rules"
    path.write_text(f'gmap 2\nuse "std/bending"\nparam bend_stiffness = {KB}\n'
                    f"param bend_damping = {KC}\nscene t {{ mesh {mesh} }}\n")
    return setup_scene(path)


def _run(setup: SceneSetup, name: str, backend: str) -> None:
    low = bridge.lower_item(setup.symbols.attributes[name], setup.symbols)
    bridge.compile_item(low, backend).run(setup.gmap, setup.params)


def _order(setup: SceneSetup, points: np.ndarray) -> np.ndarray:
    """G-map vertex id of each generator point (matched by position)."""
    pos = np.asarray(setup.gmap.values("pos"))
    key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
    return np.array([key[tuple(np.round(p, 9))] for p in points], dtype=np.int64)


# -------------------------------------------------------------- the numpy reference


def stencils(tris: np.ndarray) -> np.ndarray:
    """(S, 4) rows (x1, x2, x3, x4) of the interior edges x3–x4 of a triangle list (T, 3)."""
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    opp = np.concatenate([tris[:, 2], tris[:, 0], tris[:, 1]])
    key = np.sort(edges, axis=1)
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, edges, opp = key[order], edges[order], opp[order]
    same = np.flatnonzero((key[1:] == key[:-1]).all(axis=1))
    return np.stack([opp[same], opp[same + 1], edges[same, 0], edges[same, 1]], axis=1)


def modes(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bridson's u1..u4 (S, 4, 3), θ (S,) and |E|²/(|N1|+|N2|) (S,) of stencils x (S, 4, 3)."""
    x1, x2, x3, x4 = (x[:, i] for i in range(4))
    E = x4 - x3
    N1, N2 = np.cross(x1 - x3, x1 - x4), np.cross(x2 - x4, x2 - x3)
    lE = np.linalg.norm(E, axis=1)[:, None]
    a = N1 / np.sum(N1 * N1, axis=1)[:, None]
    b = N2 / np.sum(N2 * N2, axis=1)[:, None]
    dot = lambda p, q: np.sum(p * q, axis=1)[:, None]  # noqa: E731
    u = np.stack([lE * a, lE * b, dot(x1 - x4, E) / lE * a + dot(x2 - x4, E) / lE * b,
                  -dot(x1 - x3, E) / lE * a - dot(x2 - x3, E) / lE * b], axis=1)
    n1 = N1 / np.linalg.norm(N1, axis=1)[:, None]
    n2 = N2 / np.linalg.norm(N2, axis=1)[:, None]
    theta = np.arctan2(np.sum(np.cross(n1, n2) * E, axis=1) / lE[:, 0], np.sum(n1 * n2, axis=1))
    coef = lE[:, 0] ** 2 / (np.linalg.norm(N1, axis=1) + np.linalg.norm(N2, axis=1))
    return u, theta, coef


def reference_forces(x: np.ndarray, v: np.ndarray, rest: np.ndarray, st: np.ndarray) -> np.ndarray:
    """Bending forces (N, 3) in N on every vertex from stencils ``st`` (S, 4)."""
    u, theta, coef = modes(x[st])
    _, theta0, _ = modes(rest[st])
    rate = np.einsum("sij,sij->s", u, v[st])
    lE = np.linalg.norm(x[st[:, 3]] - x[st[:, 2]], axis=1)
    a = KB * coef * (np.sin(theta / 2) - np.sin(theta0 / 2)) - KC * lE * rate
    f = np.zeros_like(x)
    np.add.at(f, st.ravel(), (a[:, None, None] * u).reshape(-1, 3))
    return f


# ---------------------------------------------------------------------- the tests


def test_modes_are_minus_the_angle_gradient() -> None:
    """The paper's u_i: −∂θ/∂x_i (central differences), u1 ∥ N1, u2 ∥ N2, all ⟂ E, Σ u_i = 0."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal((5, 4, 3))
    u, _, _ = modes(x)
    h = 1e-6
    for i in range(4):
        for c in range(3):
            xp, xm = x.copy(), x.copy()
            xp[:, i, c] += h
            xm[:, i, c] -= h
            grad = (modes(xp)[1] - modes(xm)[1]) / (2 * h)
            np.testing.assert_allclose(-grad, u[:, i, c], rtol=1e-6, atol=1e-6)
    E = x[:, 3] - x[:, 2]
    np.testing.assert_allclose(np.einsum("sij,sj->si", u, E), 0.0, atol=1e-12)
    np.testing.assert_allclose(u.sum(axis=1), 0.0, atol=1e-12)
    N1 = np.cross(x[:, 0] - x[:, 2], x[:, 0] - x[:, 3])
    N2 = np.cross(x[:, 1] - x[:, 3], x[:, 1] - x[:, 2])
    np.testing.assert_allclose(np.cross(u[:, 0], N1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(u[:, 1], N2), 0.0, atol=1e-12)


def _bent_state(setup: SceneSetup, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A non-flat rest state, a further bent position and random velocities (G-map order)."""
    g = setup.gmap
    rng = np.random.default_rng(seed)
    flat = np.asarray(g.values("pos"), dtype=np.float64)
    rest = flat + 0.02 * rng.standard_normal(flat.shape) * [0.2, 0.2, 1.0]
    x = rest + 0.03 * rng.standard_normal(flat.shape)
    v = rng.standard_normal(flat.shape)
    g.set_values("rest", rest)
    g.set_values("pos", x)
    g.set_values("vel", v)
    return rest, x, v


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("tri", ["alternate", "right", "staggered"])
def test_forces_match_reference(tmp_path: Path, backend: str, tri: str) -> None:
    w, h = 4, 3
    setup = _setup(tmp_path, f'grid({w}, {h}, size=(0.4, 0.3), tri="{tri}")')
    points, cells = grid_cells(w, h, size=(0.4, 0.3), tri=tri)
    vid = _order(setup, points)
    st = vid[stencils(cells["triangle"])]
    assert len(st) == 3 * w * h - w - h  # interior edges of the grid
    rest, x, v = _bent_state(setup, seed=1)
    _run(setup, "dihedral_bending", backend)
    got = np.asarray(setup.gmap.values("force"))
    want = reference_forces(x, v, rest, st)
    scale = np.abs(want).max()
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * scale)
    # no net force, no net torque (about the origin, so about any point)
    np.testing.assert_allclose(got.sum(axis=0), 0.0, atol=1e-12 * scale)
    np.testing.assert_allclose(np.cross(x, got).sum(axis=0), 0.0, atol=1e-12 * scale)


@pytest.mark.parametrize("backend", BACKENDS)
def test_zero_at_rest_angle_and_rigid_motion(tmp_path: Path, backend: str) -> None:
    """At the (non-flat) rest shape, moving rigidly, the force is zero: the elastic term by
    the rest angle, the damping term because a rigid motion leaves every θ unchanged."""
    setup = _setup(tmp_path, 'grid(3, 3, size=(0.3, 0.3), tri="alternate")')
    rest, _, _ = _bent_state(setup, seed=2)
    omega, vt = np.array([0.3, -1.0, 2.0]), np.array([1.0, 2.0, -0.5])
    R = np.linalg.qr(np.random.default_rng(0).standard_normal((3, 3)))[0]
    x = rest @ R.T + 0.1
    setup.gmap.set_values("pos", x)
    setup.gmap.set_values("vel", vt + np.cross(omega, x))
    _run(setup, "dihedral_bending", backend)
    assert np.abs(np.asarray(setup.gmap.values("force"))).max() < 1e-12


@pytest.mark.parametrize("backend", BACKENDS)
def test_elastic_force_restores_and_damping_dissipates(tmp_path: Path, backend: str) -> None:
    """A hinge of two triangles folded from flat: the force moves θ back towards 0; the
    damping force does negative work."""
    setup = _setup(tmp_path, 'grid(1, 1, tri="right")')
    g = setup.gmap
    flat = np.asarray(g.values("pos"), dtype=np.float64)
    g.set_values("rest", flat)
    x = flat.copy()
    tip = np.argmin(x[:, 0] - x[:, 1])  # the corner (0, 1) off the diagonal (0,0)–(1,1)
    x[tip, 2] = 0.2
    g.set_values("pos", x)
    g.set_values("vel", np.zeros_like(x))
    _run(setup, "dihedral_bending", backend)
    f = np.asarray(g.values("force"))
    assert f[tip, 2] < 0  # pushes the lifted corner back down
    v = np.random.default_rng(5).standard_normal(x.shape)
    g.set_values("pos", flat)
    g.set_values("vel", v)
    g.set_values("force", np.zeros_like(x))
    _run(setup, "dihedral_bending", backend)
    power = float(np.sum(np.asarray(g.values("force")) * v))
    assert power < 0


@pytest.mark.parametrize("backend", BACKENDS)
def test_boundary_and_torn_edges_do_not_bend(tmp_path: Path, backend: str) -> None:
    setup = _setup(tmp_path, 'grid(1, 1, tri="right")')
    g = setup.gmap
    x = np.asarray(g.values("pos"), dtype=np.float64)
    g.set_values("rest", x)
    x = x.copy()
    x[np.argmin(x[:, 0] - x[:, 1]), 2] = 0.2
    g.set_values("pos", x)
    _run(setup, "dihedral_bending", backend)
    assert np.abs(np.asarray(g.values("force"))).max() > 1e-6  # the hinge bends
    # tear the diagonal: the only interior edge becomes two boundary edges
    darts = g.darts()
    inner = darts[~np.asarray(g.is_free(darts, 2))]
    g.unsew(int(inner[0]), 2)
    assert g.free_darts()[2] == 12
    g.set_values("force", np.zeros((g.count_cells("vertex"), 3)))
    _run(setup, "dihedral_bending", backend)
    assert np.abs(np.asarray(g.values("force"))).max() == 0.0
