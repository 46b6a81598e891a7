"""The standard physics library (``rules/std/*.rules``) against independent computations.

Every rule runs through the compiler (``lower_item`` → ``compile_item``) on both back ends,
on small generated meshes, and is compared with :mod:`gmrules.physics` or with the hand-written
Provot reference of ``benchmarks/cloth_reference.py``.  The references never use the G-map's
navigation: triangles, quads, segments and Provot springs come from the generators' cell lists
or from grid coordinates, and are matched to G-map vertices by position.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from bench_modules import bench_module
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import grid_cells
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup, setup_scene
from gmrules.physics.mass import (
    lump_to_vertices,
    quad_corner_masses,
    segment_end_masses,
    triangle_corner_masses,
)
from gmrules.physics.materials import flechon_quad, van_gelder_triangle
from gmrules.physics.springs import eval_springs

BACKENDS = ("numba", "numpy")
RTOL = 1e-12


# ---------------------------------------------------------------------------- helpers


def _setup(tmp_path: Path, uses: list[str], mesh: str, params: str = "",
           dim: int = 2) -> SceneSetup:
    """A scene file with ``uses``, one mesh and no steps, set up (embeddings created)."""
    lines = [f"gmap {dim}", *(f'use "std/{u}"' for u in uses)]
    if params:
        lines.append(f"param {params}")
    lines.append(f"scene t {{ mesh {mesh} }}")
    path = tmp_path / "t.rules"
    path.write_text("\n".join(lines) + "\n")
    return setup_scene(path)


def _kernel(setup: SceneSetup, name: str, backend: str) -> bridge.ItemKernel:
    """The compiled kernel of attribute rule ``name`` on ``backend`` (the compiler's)."""
    low = bridge.lower_item(setup.symbols.attributes[name], setup.symbols)
    kernel = bridge.compile_item(low, backend)
    assert kernel.backend == backend
    return kernel


def _run(setup: SceneSetup, names: list[str], backend: str) -> None:
    for name in names:
        _kernel(setup, name, backend).run(setup.gmap, setup.params)


def _vertex_of_point(gmap: GMap, points: np.ndarray) -> np.ndarray:
    """Vertex cell id of each generator point, matched by position."""
    pos = np.asarray(gmap.values("pos"))
    key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
    return np.array([key[tuple(np.round(p, 9))] for p in points], dtype=np.int64)


def _perturb(setup: SceneSetup, scale: float, seed: int = 0) -> np.ndarray:
    """Move every vertex randomly (out of plane too); returns the new positions."""
    rng = np.random.default_rng(seed)
    pos = np.asarray(setup.gmap.values("pos"), dtype=np.float64)
    new = pos + scale * rng.standard_normal(pos.shape)
    setup.gmap.set_values("pos", new)
    return new


def _face_edge_values(gmap: GMap, name: str) -> dict[tuple[int, int], list[float]]:
    """Per undirected vertex pair, the sorted values of ``name`` (on ``<a0>``) of its faces."""
    orbit = gmap.embedding(name).orbit
    reps = gmap.one_dart_per_cell(orbit).astype(np.int64)
    vlab = gmap.cell_index("vertex").labels
    cell = gmap.cell_index(orbit).labels
    values = np.asarray(gmap.values(name))
    out: dict[tuple[int, int], list[float]] = defaultdict(list)
    for d in reps:
        a, b = int(vlab[d]), int(vlab[gmap.alpha(int(d), 0)])
        out[(min(a, b), max(a, b))].append(float(values[cell[d]]))
    return {k: sorted(v) for k, v in out.items()}


def _expected_face_edge(cells: np.ndarray, k: np.ndarray) -> dict[tuple[int, int], list[float]]:
    out: dict[tuple[int, int], list[float]] = defaultdict(list)
    n = cells.shape[1]
    for f in range(cells.shape[0]):
        for c in range(n):
            a, b = int(cells[f, c]), int(cells[f, (c + 1) % n])
            out[(min(a, b), max(a, b))].append(float(k[f, c]))
    return {kk: sorted(v) for kk, v in out.items()}


def _assert_same_map(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key in want:
        np.testing.assert_allclose(got[key], want[key], rtol=RTOL, err_msg=str(key))


def _tri_springs(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = cells.shape[1]
    i = np.concatenate([cells[:, c] for c in range(n)])
    j = np.concatenate([cells[:, (c + 1) % n] for c in range(n)])
    return i, j


# ------------------------------------------------------------------------------ masses


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("tri", [None, "alternate", "cross"])
def test_corner_and_lump_mass(tmp_path: Path, backend: str, tri: str | None) -> None:
    """``corner_mass`` + ``lump_mass`` equal physics.mass lumping; total = density × area."""
    w, h, size, rho = 4, 3, (0.8, 0.45), 0.37
    mesh = f"grid({w}, {h}, size=({size[0]}, {size[1]})" + (f', tri="{tri}")' if tri else ")")
    setup = _setup(tmp_path, ["mass_spring", "mass2d"], mesh, f"density = {rho}")
    _run(setup, ["rest_state", "corner_mass", "lump_mass"], backend)
    points, cells = grid_cells(w, h, size, tri)
    vid = _vertex_of_point(setup.gmap, points)
    if tri is None:
        quads = vid[cells["quad"]]
        contrib = quad_corner_masses(points[cells["quad"]].reshape(-1, 3),
                                     np.arange(quads.size).reshape(-1, 4), rho)
        want = lump_to_vertices(contrib, quads, len(points))
    else:
        tris = vid[cells["triangle"]]
        contrib = triangle_corner_masses(points[cells["triangle"]].reshape(-1, 3),
                                         np.arange(tris.size).reshape(-1, 3), rho)
        want = lump_to_vertices(contrib, tris, len(points))
    mass = np.asarray(setup.gmap.values("mass"))
    np.testing.assert_allclose(mass, want, rtol=RTOL)
    assert mass.sum() == pytest.approx(rho * size[0] * size[1], rel=1e-13)
    cmass = np.asarray(setup.gmap.values("cmass"))
    assert cmass.shape[0] == setup.gmap.count_cells((1,))
    assert cmass.sum() == pytest.approx(rho * size[0] * size[1], rel=1e-13)


@pytest.mark.parametrize("backend", BACKENDS)
def test_segment_mass(tmp_path: Path, backend: str) -> None:
    """``segment_mass`` + ``lump_mass`` on a rope equal physics.mass; total = λ × length."""
    lam, n, length = 0.23, 7, 1.4
    setup = _setup(tmp_path, ["mass_spring", "mass1d"], f"polyline({n}, length={length})",
                   f"line_density = {lam}", dim=1)
    _run(setup, ["rest_state", "segment_mass", "lump_mass"], backend)
    points = np.linspace(0.0, length, n + 1)[:, None] * np.array([[1.0, 0.0, 0.0]])
    seg = np.stack([np.arange(n), np.arange(n) + 1], axis=1)
    vid = _vertex_of_point(setup.gmap, points)
    want = lump_to_vertices(segment_end_masses(points, seg, lam), vid[seg], n + 1)
    mass = np.asarray(setup.gmap.values("mass"))
    np.testing.assert_allclose(mass, want, rtol=RTOL)
    assert mass.sum() == pytest.approx(lam * length, rel=1e-13)


# --------------------------------------------------------------------------- stiffness


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("tri", ["alternate", "right", "cross"])
def test_van_gelder_and_face_spring(tmp_path: Path, backend: str, tri: str) -> None:
    """``van_gelder`` equals physics.van_gelder_triangle per face-edge, and ``face_spring``
    forces on a perturbed mesh equal ``eval_springs`` over every (face, edge) spring."""
    E, nu, t, kd = 2.5e4, 0.3, 2e-3, 0.07
    w, h, size = 4, 3, (0.4, 0.36)
    setup = _setup(tmp_path, ["van_gelder"], f'grid({w}, {h}, size=({size[0]}, {size[1]}), '
                   f'tri="{tri}")', f"young = {E}, poisson = {nu}, thickness = {t}, kd = {kd}")
    _run(setup, ["rest_state", "van_gelder"], backend)
    points, cells = grid_cells(w, h, size, tri)
    vid = _vertex_of_point(setup.gmap, points)
    tris = vid[cells["triangle"]]
    rest = np.asarray(setup.gmap.values("rest"), dtype=np.float64).copy()
    k = van_gelder_triangle(rest, tris, E, nu, t)
    _assert_same_map(_face_edge_values(setup.gmap, "kf"), _expected_face_edge(tris, k))
    lengths = np.linalg.norm(np.roll(rest[tris], -1, axis=1) - rest[tris], axis=2)
    _assert_same_map(_face_edge_values(setup.gmap, "lf"), _expected_face_edge(tris, lengths))

    x = _perturb(setup, 0.01)
    rng = np.random.default_rng(1)
    v = rng.standard_normal(x.shape) * 0.1
    setup.gmap.set_values("vel", v)
    setup.gmap.set_values("force", np.zeros_like(x))
    _run(setup, ["face_spring"], backend)
    i, j = _tri_springs(tris)
    l0 = np.linalg.norm(rest[j] - rest[i], axis=1)
    want = eval_springs(x, v, i, j, k.T.ravel(), l0, kd)
    got = np.asarray(setup.gmap.values("force"))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(got.sum(axis=0), 0.0, atol=1e-12 * np.abs(got).max())


@pytest.mark.parametrize("backend", BACKENDS)
def test_flechon(tmp_path: Path, backend: str) -> None:
    """``flechon`` and ``flechon_diagonals`` equal physics.flechon_quad on rectangles."""
    E, nu, t = 3.0e4, 0.3, 1e-3
    w, h, size = 4, 3, (0.4, 0.24)  # 0.1 × 0.08 cells: ν < 0.64 needed
    setup = _setup(tmp_path, ["flechon"], f"grid({w}, {h}, size=({size[0]}, {size[1]}))",
                   f"young = {E}, poisson = {nu}, thickness = {t}")
    _run(setup, ["rest_state", "flechon"], backend)
    points, cells = grid_cells(w, h, size)
    vid = _vertex_of_point(setup.gmap, points)
    quads = vid[cells["quad"]]
    rest = np.asarray(setup.gmap.values("rest"), dtype=np.float64).copy()
    k_edge, k_diag = flechon_quad(rest, quads, E, nu, t)
    _assert_same_map(_face_edge_values(setup.gmap, "kf"), _expected_face_edge(quads, k_edge))

    x = _perturb(setup, 0.01, seed=3)
    setup.gmap.set_values("force", np.zeros_like(x))
    _run(setup, ["face_spring", "flechon_diagonals"], backend)
    ei, ej = _tri_springs(quads)
    di = np.concatenate([quads[:, 0], quads[:, 1]])
    dj = np.concatenate([quads[:, 2], quads[:, 3]])
    i, j = np.concatenate([ei, di]), np.concatenate([ej, dj])
    k = np.concatenate([k_edge.T.ravel(), k_diag.T.ravel()])
    l0 = np.linalg.norm(rest[j] - rest[i], axis=1)
    want = eval_springs(x, np.zeros_like(x), i, j, k, l0, 0.0)
    got = np.asarray(setup.gmap.values("force"))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    np.testing.assert_allclose(got.sum(axis=0), 0.0, atol=1e-12 * np.abs(got).max())


# ------------------------------------------------------------------------------ Provot


def _provot_setup(tmp_path: Path, w: int, h: int, hsp: float, kd: float) -> SceneSetup:
    params = f"ks = 120.0, k_shear = 45.0, k_bend = 7.0, kd = {kd}, cv = 0.0"
    return _setup(tmp_path, ["provot", "mass2d"], f"grid({w}, {h}, size=({w * hsp}, {h * hsp}))",
                  params)


@pytest.mark.parametrize("backend", BACKENDS)
def test_edge_spring_vs_eval_springs(tmp_path: Path, backend: str) -> None:
    """``edge_springs_constant`` + ``spring`` (with Voigt damping) equal ``eval_springs``."""
    setup = _provot_setup(tmp_path, 3, 4, 0.1, kd=0.3)
    _run(setup, ["rest_state", "edge_springs_constant"], backend)
    rest = np.asarray(setup.gmap.values("rest"), dtype=np.float64).copy()
    x = _perturb(setup, 0.02)
    v = np.random.default_rng(5).standard_normal(x.shape)
    setup.gmap.set_values("vel", v)
    setup.gmap.set_values("force", np.zeros_like(x))
    _run(setup, ["spring"], backend)
    i, j = bench_module("cloth_reference").provot_springs(rest, 0.1)["stretch"]
    want = eval_springs(x, v, i, j, 120.0, np.linalg.norm(rest[j] - rest[i], axis=1), 0.3)
    got = np.asarray(setup.gmap.values("force"))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("backend", BACKENDS)
def test_provot_forces_vs_reference(tmp_path: Path, backend: str) -> None:
    """``spring + shear + bend`` on a perturbed grid equal the numpy Provot reference (springs
    found from grid coordinates): every stretch, shear and bend spring is there exactly once.
    Internal forces sum to zero."""
    ref = bench_module("cloth_reference")
    hsp, kd = 0.1, 0.2
    setup = _provot_setup(tmp_path, 6, 5, hsp, kd)
    _run(setup, ["rest_state", "edge_springs_constant", "corner_mass", "lump_mass"], backend)
    rest = np.asarray(setup.gmap.values("rest"), dtype=np.float64).copy()
    mass = np.asarray(setup.gmap.values("mass"), dtype=np.float64).copy()
    params = dict(setup.params, gx=0.0, gy=0.0, gz=0.0)
    model = ref.build_model(rest, mass, np.zeros(len(rest), bool), hsp, params)
    assert model.i.size == 2 * 6 * 5 + 6 + 5 + 2 * 6 * 5 + (5 * 6 + 4 * 7)

    x = _perturb(setup, 0.015, seed=7)
    v = np.random.default_rng(8).standard_normal(x.shape) * 0.5
    setup.gmap.set_values("vel", v)
    setup.gmap.set_values("force", np.zeros_like(x))
    _run(setup, ["spring", "shear", "bend"], backend)
    got = np.asarray(setup.gmap.values("force"))

    model.x[:] = x
    model.v[:] = v
    ref.NumpyCloth(model).step(1.0)  # dt = 1: v' − v = F / m
    want = (model.v - v) * mass[:, None]
    scale = np.abs(want).max()
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_allclose(got.sum(axis=0), 0.0, atol=1e-12 * scale)


@pytest.mark.parametrize("backend", BACKENDS)
def test_strain_limit_reduces_overstretch(tmp_path: Path, backend: str) -> None:
    """``strain_limit`` shortens edges stretched beyond (1 + max_strain) l0, never moves
    fixed vertices, and leaves unstretched edges alone."""
    setup = _setup(tmp_path, ["provot"], "grid(4, 4, size=(0.4, 0.4))", "max_strain = 0.1")
    _run(setup, ["rest_state", "edge_springs_constant"], backend)
    g = setup.gmap
    rest = np.asarray(g.values("rest"), dtype=np.float64).copy()
    fixed = rest[:, 1] > 0.399
    g.set_values("fixed", fixed)
    x = rest.copy()
    x[:, 1] = 0.4 - 1.4 * (0.4 - rest[:, 1])  # 40 % stretch along y, top row fixed
    g.set_values("pos", x)
    i, j = bench_module("cloth_reference").provot_springs(rest, 0.1)["stretch"]
    l0 = np.linalg.norm(rest[j] - rest[i], axis=1)

    def strain(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p[j] - p[i], axis=1) / l0 - 1.0

    def excess(p: np.ndarray) -> float:
        return float(np.maximum(strain(p) - 0.1, 0.0).sum())

    # One Jacobi pass: the total over-stretch drops (the chain's worst spring may not: the
    # vertex next to a fixed one takes its spring's whole excess).
    _run(setup, ["strain_limit"], backend)
    one = np.asarray(g.values("pos"), dtype=np.float64).copy()
    assert excess(one) < 0.9 * excess(x)
    np.testing.assert_array_equal(one[fixed], x[fixed])
    for _ in range(39):
        _run(setup, ["strain_limit"], backend)
    final = np.asarray(g.values("pos"), dtype=np.float64)
    assert strain(final).max() < 0.125
    assert excess(final) < 0.05 * excess(x)
    np.testing.assert_array_equal(final[fixed], x[fixed])
    np.testing.assert_allclose(final[:, 0], x[:, 0], atol=1e-15)  # x-edges were not stretched
    # a relaxed grid is left exactly as it is
    g.set_values("pos", rest)
    _run(setup, ["strain_limit"], backend)
    np.testing.assert_array_equal(np.asarray(g.values("pos")), rest)


def test_backends_agree(tmp_path: Path) -> None:
    """Both back ends give the same Provot forces and masses to round-off."""
    out = {}
    for backend in BACKENDS:
        setup = _provot_setup(tmp_path, 5, 4, 0.1, kd=0.1)
        _run(setup, ["rest_state", "edge_springs_constant", "corner_mass", "lump_mass"], backend)
        _perturb(setup, 0.02, seed=11)
        setup.gmap.set_values("vel", np.random.default_rng(12).standard_normal((30, 3)))
        _run(setup, ["spring", "shear", "bend"], backend)
        out[backend] = (np.asarray(setup.gmap.values("force")).copy(),
                        np.asarray(setup.gmap.values("mass")).copy())
    for a, b in zip(out["numba"], out["numpy"], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14 * np.abs(b).max())


def _edge_values(gmap: GMap, name: str) -> dict[tuple[int, int], float]:
    """Per undirected vertex pair (by rounded positions), the value of ``name`` on the edge."""
    reps = gmap.one_dart_per_cell(gmap.embedding(name).orbit).astype(np.int64)
    pos = np.round(np.asarray(gmap.values("pos")), 9)
    vlab = gmap.cell_index("vertex").labels
    cell = gmap.cell_index(gmap.embedding(name).orbit).labels
    values = np.asarray(gmap.values(name))
    out = {}
    for d in reps:
        a, b = (tuple(pos[vlab[x]]) for x in (int(d), gmap.alpha(int(d), 0)))
        out[tuple(sorted((a, b)))] = float(values[cell[d]])
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_axial_edge_springs_double_in_each_half_of_a_split(tmp_path: Path,
                                                           backend: str) -> None:
    """``edge_springs``: k = EA / l0; after ``split_edge`` (the new vertex's rest
    interpolated, no rest_state), each half of a spring has twice its stiffness, and the
    two halves in series the stiffness of the whole (1/k1 + 1/k2 = 1/k)."""
    from gmrules.engine.rewrite.apply import apply_rule

    setup = _setup(tmp_path, ["mass_spring", "topology2d"], "grid(2, 1, size=(2, 0.5))",
                   "ea = 12.5")
    _run(setup, ["rest_state", "edge_springs"], backend)
    k = _edge_values(setup.gmap, "k")
    l0 = _edge_values(setup.gmap, "l0")
    assert len(k) == 7
    for key, value in k.items():
        assert value == 12.5 / l0[key]
    apply_rule(setup.gmap, "split_edge", setup.symbols)
    assert np.array_equal(setup.gmap.values("rest"), setup.gmap.values("pos"))
    _run(setup, ["edge_springs"], backend)
    halves = _edge_values(setup.gmap, "k")
    assert len(halves) == 14
    for (a, b), value in k.items():
        mid = tuple(np.round((np.array(a) + np.array(b)) / 2, 9))
        k1, k2 = halves[tuple(sorted((a, mid)))], halves[tuple(sorted((mid, b)))]
        assert k1 == pytest.approx(2 * value, rel=RTOL)
        assert k2 == pytest.approx(2 * value, rel=RTOL)
        assert 1 / (1 / k1 + 1 / k2) == pytest.approx(value, rel=RTOL)


@pytest.mark.parametrize("backend", BACKENDS)
def test_constant_edge_springs_keep_ks_whatever_the_length(tmp_path: Path,
                                                           backend: str) -> None:
    setup = _setup(tmp_path, ["mass_spring"], "grid(2, 1, size=(2, 0.5))", "ks = 40")
    _run(setup, ["rest_state", "edge_springs_constant"], backend)
    assert set(_edge_values(setup.gmap, "k").values()) == {40.0}


def _strain_limit_reference(x: np.ndarray, v: np.ndarray, m: np.ndarray, fixed: np.ndarray,
                            i: np.ndarray, j: np.ndarray, l0: np.ndarray, tau: float
                            ) -> tuple[np.ndarray, np.ndarray]:
    """One Jacobi pass of std/provot's strain limit, from its comment: positions (N, 3) m and
    velocities (N, 3) m/s after the pass; shares ∝ inverse mass, none for a fixed end."""
    d = x[j] - x[i]
    L = np.linalg.norm(d, axis=1)
    u = d / L[:, None]
    excess = np.maximum(L - (1 + tau) * l0, 0.0)
    inv = np.where(fixed, 0.0, 1.0 / m)
    tot = inv[i] + inv[j]
    wi = np.divide(inv[i], tot, out=np.zeros_like(tot), where=tot > 0)
    wj = np.divide(inv[j], tot, out=np.zeros_like(tot), where=tot > 0)
    rate = np.where(excess > 0, np.maximum(np.sum((v[j] - v[i]) * u, axis=1), 0.0), 0.0)
    x2, v2 = x.copy(), v.copy()
    for arr, amount in ((x2, excess), (v2, rate)):
        np.add.at(arr, i, (wi * amount)[:, None] * u)
        np.add.at(arr, j, -(wj * amount)[:, None] * u)
    return x2, v2


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("with_fixed", [False, True])
def test_strain_limit_corrects_velocities(tmp_path: Path, backend: str,
                                          with_fixed: bool) -> None:
    """One pass of ``strain_limit`` moves positions and velocities as the numpy reference;
    with no fixed vertex the total momentum Σ m v and centre of mass Σ m x are unchanged;
    afterwards no over-stretched edge is still separating when it was alone."""
    setup = _setup(tmp_path, ["provot"], "grid(4, 4, size=(0.4, 0.4))", "max_strain = 0.1")
    _run(setup, ["rest_state", "edge_springs_constant"], backend)
    g = setup.gmap
    rng = np.random.default_rng(7)
    rest = np.asarray(g.values("rest"), dtype=np.float64).copy()
    fixed = (rest[:, 1] > 0.399) if with_fixed else np.zeros(len(rest), bool)
    m = rng.uniform(0.5, 2.0, len(rest))
    x = rest * [1.0, 1.25, 1.0] + 0.01 * rng.standard_normal(rest.shape)
    v = rng.standard_normal(rest.shape)
    for name, val in (("fixed", fixed), ("mass", m), ("pos", x), ("vel", v)):
        g.set_values(name, val)
    i, j = bench_module("cloth_reference").provot_springs(rest, 0.1)["stretch"]
    l0 = np.linalg.norm(rest[j] - rest[i], axis=1)
    over = np.linalg.norm(x[j] - x[i], axis=1) > 1.1 * l0
    assert over.sum() > 10 and (~over).sum() > 10  # both kinds of edges are exercised
    _run(setup, ["strain_limit"], backend)
    got_x, got_v = np.asarray(g.values("pos")), np.asarray(g.values("vel"))
    want_x, want_v = _strain_limit_reference(x, v, m, fixed, i, j, l0, 0.1)
    np.testing.assert_allclose(got_x, want_x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got_v, want_v, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(got_v[fixed], v[fixed])
    if not with_fixed:
        np.testing.assert_allclose((m[:, None] * got_v).sum(0), (m[:, None] * v).sum(0),
                                   atol=1e-12)
        np.testing.assert_allclose((m[:, None] * got_x).sum(0), (m[:, None] * x).sum(0),
                                   atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_strain_limit_on_one_edge(tmp_path: Path, backend: str) -> None:
    """A single over-stretched free edge (masses 1 and 3): its separating rate becomes 0,
    its tangential relative velocity and its momentum stay; an approaching pair keeps its
    velocities."""
    setup = _setup(tmp_path, ["provot"], "grid(1, 1)", "max_strain = 0.1")
    _run(setup, ["rest_state", "edge_springs_constant"], backend)
    g = setup.gmap
    rest = np.asarray(g.values("rest"), dtype=np.float64).copy()
    a, b = np.argmin(rest[:, 0] + rest[:, 1]), np.argmin(rest[:, 1] - rest[:, 0])  # (0,0), (1,0)
    x = rest.copy()
    x[:, 0] = np.where(rest[:, 0] > 0.5, 1.05, 0.0)  # both x-edges at 5 % ...
    x[b, 0] = 1.5  # ... then a–b at 50 %, the only edge beyond 10 % (b–(1,1) is at 9.7 %)
    m = np.array([1.0, 1.0, 1.0, 1.0])
    m[b] = 3.0
    for sign in (1.0, -1.0):
        v = np.zeros_like(x)
        v[a] = [0.0, 0.2, 0.0]
        v[b] = [sign * 0.4, -0.1, 0.3]
        for name, val in (("mass", m), ("pos", x), ("vel", v)):
            g.set_values(name, val)
        _run(setup, ["strain_limit"], backend)
        got = np.asarray(g.values("vel"))
        if sign > 0:
            assert got[b, 0] - got[a, 0] == pytest.approx(0.0, abs=1e-15)
            np.testing.assert_allclose(got[b, 1:] - got[a, 1:], v[b, 1:] - v[a, 1:])
            np.testing.assert_allclose(m[a] * got[a] + m[b] * got[b], m[a] * v[a] + m[b] * v[b])
            np.testing.assert_allclose(got[b, 0], 0.4 - 0.4 / 4)  # the heavy end takes ¼
        else:
            np.testing.assert_array_equal(got, v)
        pos = np.asarray(g.values("pos"))
        assert pos[b, 0] - pos[a, 0] == pytest.approx(1.1, rel=1e-12)
