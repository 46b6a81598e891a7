"""``std/fracture3d`` and ``std/fracture2d``: the stress criterion and the vertex split by a
plane, and the two examples that use them.

- The vertex stress against an analytic uniaxial stress state: a block stretched by ε along
  an axis with the lateral contraction -ν ε (plane stress in 2D) carries σ = E ε a aᵀ, so
  every vertex's largest eigenvalue is E ε and its eigenvector ±a.  Tolerances: 1e-9 · E ε
  on the eigenvalue and on σ_v (the arithmetic of a few dozen operations and 4 Jacobi
  sweeps: measured at 1e-15), 1e-9 on |n · a| - 1.
- The split against an independent reference written here from the method's statement on
  the generators' cell lists (no G-map navigation): the crown of each failing vertex, the
  priority rule, and the resulting number of vertices (the stars of each point cut into
  groups of cells joined through uncut faces) and of connected components (exact counts).
- Batch = sequential and validity on random G-maps (``gmrules.testing.check_rule``).
- The examples: after every step the G-map is valid, no float holds NaN/Inf (the helper
  checks), the total mass is the initial one to 1e-12 relative, no element is inverted, and
  the body ends in more connected components than it started with.
- O'Brien & Hodgins' separation tensor against an independent numpy implementation of its
  formula (1e-9 of its largest entry), and its rotation with a co-rotational body.
- Momentum: a free, stretched block (no fixed vertex, no external force) that fractures by
  either criterion keeps its momentum to the helper's 1e-12 relative (internal forces sum
  to zero, a split vertex's halves keep its velocity).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import meshio
import numpy as np
import pytest
from body_checks import orientation, steady_body
from fem_cases import BACKENDS, rotation, run_rule, setup, vertex_of_point
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import box_cells, grid_cells
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.rules.check import check_files
from gmrules.rules.loader import std_folder
from gmrules.testing import assert_conserves, check_rule
from gmrules.testing.scenes import SceneRun, run_checked
from gmrules.testing.strategies import assert_valid

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
E, NU, EPS = 2.0e5, 0.3, 1e-3
TOUGH = 1.0


@pytest.mark.parametrize("name", ["fracture2d", "fracture3d"])
def test_std_fracture_files_check_clean(name: str) -> None:
    with importlib.resources.as_file(std_folder() / f"{name}.rules") as path:
        assert check_files([path]) == []


# ----------------------------------------------------------------- the vertex stress


def _uniaxial(rest: np.ndarray, q: np.ndarray, dim: int) -> np.ndarray:
    """Positions (V, 3) of the rest points stretched by EPS along x, contracted by -ν EPS
    across (y, and z in 3D), then rotated by q (3, 3)."""
    lateral = [1 - NU * EPS] * 2 if dim == 3 else [1 - NU * EPS, 1.0]
    return (rest * np.array([1 + EPS, *lateral])) @ q.T


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("dim", "rule", "turned"), [
    (3, "tet_stress", False), (3, "tet_stress_corotational", True),
    (2, "tri_stress", False), (2, "tri_stress_corotational", True)])
def test_vertex_stress_of_a_uniaxial_stretch(tmp_path: Path, backend: str, dim: int,
                                             rule: str, turned: bool) -> None:
    """σ_v = E ε a aᵀ at every vertex, its largest eigenvalue E ε, its eigenvector ±a (a the
    stretch axis, turned by a rotation for the co-rotational rules)."""
    if dim == 3:
        s = setup(tmp_path, ["fracture3d"], 'box(3, 2, 2, size=(0.3, 0.2, 0.25), kind="tet")',
                  3, f"young = {E}, poisson = {NU}")
        rest_rules = ("rest_state", "tet_rest")
    else:
        s = setup(tmp_path, ["fracture2d"], 'grid(3, 2, size=(0.3, 0.2), tri="alternate")', 2,
                  f"young = {E}, poisson = {NU}")
        rest_rules = ("rest_state", "tri_rest")
    for name in rest_rules:
        run_rule(s, name, "numpy")
    q = rotation(np.array([1.0, 2.0, -0.5]), 0.7) if turned else np.eye(3)
    g = s.gmap
    g.set_values("pos", _uniaxial(np.asarray(g.values("rest")), q, dim))
    run_rule(s, rule, backend)
    run_rule(s, "vertex_stress", backend)
    a = q[:, 0]
    sig = E * EPS
    vs = np.asarray(g.values("vsigma"))
    assert np.max(np.abs(vs - sig * np.outer(a, a))) <= 1e-9 * sig
    assert np.max(np.abs(np.asarray(g.values("frac_stress")) - sig)) <= 1e-9 * sig
    n = np.asarray(g.values("frac_normal"))
    assert np.max(np.abs(np.abs(n @ a) - 1)) <= 1e-9


# ----------------------------------------------------- the separation tensor (O'Brien)


def _m(f: np.ndarray) -> np.ndarray:
    """m(f) = f fᵀ / |f| (0 for f = 0), for f (..., d)."""
    n = np.linalg.norm(f, axis=-1)[..., None, None]
    return np.where(n > 0, f[..., :, None] * f[..., None, :] / np.where(n > 0, n, 1), 0.0)


def _separation_reference(rest: np.ndarray, x: np.ndarray, cells: np.ndarray,
                          c: float) -> np.ndarray:
    """O'Brien & Hodgins' separation tensor (V, d, d) of linear P1 simplices (tets in 3D,
    triangles in the plane, of thickness c; c = 1 in 3D), from the formulas: σ = 2 μ ε +
    λ tr(ε) I (λ* of plane stress in 2D), σ⁺ from its positive eigenvalues, the nodal forces
    -V σ± D⁻ᵀ (corner 0: minus their sum), ς = ½ (-m(F⁺) + Σ m(f⁺) + m(F⁻) - Σ m(f⁻))."""
    d = cells.shape[1] - 1
    mu = E / (2 * (1 + NU))
    lam = E * NU / ((1 + NU) * (1 - 2 * NU))
    if d == 2:
        lam = 2 * lam * mu / (lam + 2 * mu)
        rest, x = rest[:, :2], x[:, :2]
    dm = np.stack([rest[cells[:, i]] - rest[cells[:, 0]] for i in range(1, d + 1)], axis=2)
    ds = np.stack([x[cells[:, i]] - x[cells[:, 0]] for i in range(1, d + 1)], axis=2)
    dmi = np.linalg.inv(dm)
    vol = np.abs(np.linalg.det(dm)) / (6 if d == 3 else 2) * c
    grad = ds @ dmi
    eps = (grad + np.swapaxes(grad, 1, 2)) / 2 - np.eye(d)
    sig = 2 * mu * eps + lam * np.trace(eps, axis1=1, axis2=2)[:, None, None] * np.eye(d)
    w, v = np.linalg.eigh(sig)
    plus = np.einsum("eij,ej,ekj->eik", v, np.maximum(w, 0), v)
    out = np.zeros((len(rest), d, d))
    for part, sign in ((plus, 1.0), (sig - plus, -1.0)):
        h = -vol[:, None, None] * part @ np.swapaxes(dmi, 1, 2)
        f = np.concatenate([-h.sum(axis=2)[:, None, :], np.swapaxes(h, 1, 2)], axis=1)
        total = np.zeros((len(rest), d))
        summed = np.zeros((len(rest), d, d))
        np.add.at(total, cells, f)
        np.add.at(summed, cells, _m(f))
        out += sign * (summed - _m(total)) / 2
    return out


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dim", [2, 3])
def test_separation_tensor_against_the_formula(tmp_path: Path, backend: str, dim: int
                                               ) -> None:
    """A random small displacement (tension and compression mixed): vertex_separation's ς
    is the reference's to 1e-9 of its largest entry, and frac_stress its largest eigenvalue."""
    rng = np.random.default_rng(7)
    if dim == 3:
        n, size = (3, 2, 2), (0.3, 0.2, 0.25)
        s = setup(tmp_path, ["fracture3d"], f'box(3, 2, 2, size={size}, kind="tet")', 3,
                  f"young = {E}, poisson = {NU}")
        points, cells = box_cells(*n, size, "tet")
        cells, rules, c = cells["tetra"], ("rest_state", "tet_rest", "tet_separation"), 1.0
    else:
        s = setup(tmp_path, ["fracture2d"], 'grid(3, 2, size=(0.3, 0.2), tri="alternate")', 2,
                  f"young = {E}, poisson = {NU}, thickness = 0.002")
        points, cells = grid_cells(3, 2, (0.3, 0.2), "alternate")
        cells, rules, c = cells["triangle"], ("rest_state", "tri_rest", "tri_separation"), 0.002
    vid = vertex_of_point(s.gmap, points)
    g = s.gmap
    x = points + 1e-3 * rng.normal(size=points.shape) * ([1, 1, 1] if dim == 3 else [1, 1, 0])
    for name in rules[:2]:
        run_rule(s, name, "numpy")
    pos = np.empty_like(x)
    pos[vid] = x
    g.set_values("pos", pos)
    for name in (rules[2], "corner_separation", "vertex_separation"):
        run_rule(s, name, backend)
    ref = np.zeros((len(points), 3, 3))
    ref[:, :dim, :dim] = _separation_reference(points, x, cells, c)
    got = np.asarray(g.values("vsigma"))[vid]
    scale = np.abs(ref).max()
    assert scale > 0
    assert np.max(np.abs(got - ref)) <= 1e-9 * scale
    lmax = np.linalg.eigvalsh(ref)[:, -1]
    assert np.max(np.abs(np.asarray(g.values("frac_stress"))[vid] - lmax)) <= 1e-9 * scale


@pytest.mark.parametrize("dim", [2, 3])
def test_corotational_separation_turns_with_the_body(tmp_path: Path, dim: int) -> None:
    """An affine stretch with tension along x and compression along y (F diagonal: R = I),
    then turned by Q: the co-rotational ς is Q ς_ref Qᵀ (the linear reference unturned)."""
    q = rotation(np.array([0.3, -1.0, 0.8]), 1.1)
    strain = np.array([2e-3, -3e-3, 1e-3]) if dim == 3 else np.array([2e-3, -3e-3, 0.0])
    if dim == 3:
        s = setup(tmp_path, ["fracture3d"], 'box(2, 2, 2, size=(0.2, 0.2, 0.2), kind="tet")',
                  3, f"young = {E}, poisson = {NU}")
        points, cells = box_cells(2, 2, 2, (0.2, 0.2, 0.2), "tet")
        cells, rules, c = cells["tetra"], ("rest_state", "tet_rest",
                                           "tet_separation_corotational"), 1.0
    else:
        s = setup(tmp_path, ["fracture2d"], 'grid(2, 2, size=(0.2, 0.2), tri="right")', 2,
                  f"young = {E}, poisson = {NU}, thickness = 0.002")
        points, cells = grid_cells(2, 2, (0.2, 0.2), "right")
        cells, rules, c = cells["triangle"], ("rest_state", "tri_rest",
                                              "tri_separation_corotational"), 0.002
    vid = vertex_of_point(s.gmap, points)
    g = s.gmap
    for name in rules[:2]:
        run_rule(s, name, "numpy")
    stretched = points * (1 + strain)
    pos = np.empty_like(points)
    pos[vid] = stretched @ q.T
    g.set_values("pos", pos)
    for name in (rules[2], "corner_separation", "vertex_separation"):
        run_rule(s, name, "numpy")
    ref = np.zeros((len(points), 3, 3))
    ref[:, :dim, :dim] = _separation_reference(points, stretched, cells, c)
    ref = q @ ref @ q.T
    got = np.asarray(g.values("vsigma"))[vid]
    assert np.max(np.abs(got - ref)) <= 1e-9 * np.abs(ref).max()


# ------------------------------------------------------- the split, against a reference


def _faces_of(cells: np.ndarray) -> list[tuple[tuple[int, ...], int]]:
    """(sorted facet, cell) for every facet of every cell (triangles: edges; tets: faces)."""
    k = cells.shape[1]
    return [(tuple(sorted(np.delete(c, i))), ci) for ci, c in enumerate(cells)
            for i in range(k)]


def _reference_split(points: np.ndarray, cells: np.ndarray, stress: np.ndarray,
                     normal: np.ndarray, toughness: float) -> tuple[int, int]:
    """Vertices and connected components after one batch of vertex splits (the method as
    stated in std/fracture3d's header, on a cell list).

    A facet shared by two cells is on the crown of its vertex p when p fails (stress >
    toughness) and the cells' centroids lie on opposite sides (side ≥ 0 or < 0) of the plane
    through p with p's normal; p can split if it has a crown facet; p splits if, moreover,
    its stress is the largest of the vertices that can split among those of its cells.
    Every crown facet of a splitting vertex is cut.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    centroid = points[cells].mean(axis=1)
    shared: dict[tuple[int, ...], list[int]] = {}
    for f, c in _faces_of(cells):
        shared.setdefault(f, []).append(c)
    pairs = {f: cs for f, cs in shared.items() if len(cs) == 2}

    def side(c: int, p: int) -> bool:
        return float(np.dot(centroid[c] - points[p], normal[p])) >= 0

    crown = {p: [f for f, (a, b) in pairs.items() if p in f and side(a, p) != side(b, p)]
             if stress[p] > toughness else [] for p in range(len(points))}
    can = np.array([bool(crown[p]) for p in range(len(points))])
    open_ = np.where(can, stress, 0.0)
    ring = np.zeros(len(points))
    for c in cells:
        ring[c] = np.maximum(ring[c], open_[c].max())
    cut = {f for p in range(len(points)) if can[p] and open_[p] >= ring[p] for f in crown[p]}
    kept = [cs for f, cs in pairs.items() if f not in cut]
    rows = np.array([a for a, _ in kept] + [b for _, b in kept], dtype=np.int64)
    cols = np.array([b for _, b in kept] + [a for a, _ in kept], dtype=np.int64)
    n = len(cells)
    graph = coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    components = connected_components(graph, directed=False)[0]
    vertices = 0
    for p in range(len(points)):
        star = [ci for ci, c in enumerate(cells) if p in c]
        local = {ci: i for i, ci in enumerate(star)}
        links = [(local[a], local[b]) for f, (a, b) in pairs.items()
                 if p in f and f not in cut]
        r = np.array([i for i, _ in links] + [j for _, j in links], dtype=np.int64)
        q = np.array([j for _, j in links] + [i for i, _ in links], dtype=np.int64)
        sub = coo_matrix((np.ones(r.size), (r, q)), shape=(len(star), len(star)))
        vertices += connected_components(sub, directed=False)[0]
    return vertices, components


def _split_once(s, backend: str, vid: np.ndarray, stress: np.ndarray, normal: np.ndarray
                ) -> GMap:
    """Set the vertices' fracture stress and normal (generator point order), run the crown
    and ring rules on ``backend`` and apply fracture_split once."""
    g = s.gmap
    fs = np.zeros(g.count_cells("vertex"))
    fn = np.zeros((fs.size, 3))
    fs[vid], fn[vid] = stress, normal
    g.set_values("frac_stress", fs)
    g.set_values("frac_normal", fn)
    g.set_values("frac_open", np.zeros_like(fs))
    run_rule(s, "fracture_crown", backend)
    run_rule(s, "fracture_ring", backend)
    apply_rule(g, "fracture_split", s.symbols, params=s.params)
    assert_valid(g)
    return g


CASES_3D = [(2, 1, 1), (2, 2, 1), (2, 2, 2)]
CASES_2D = [(3, 3, "alternate"), (4, 3, "right"), (3, 2, "cross")]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("n", CASES_3D)
@pytest.mark.parametrize("seed", range(3))
def test_split_of_tets_matches_the_reference(tmp_path: Path, backend: str, n, seed: int
                                             ) -> None:
    """Random fracture stresses and planes on a small box of tets (every vertex on the
    boundary in (2, 1, 1); an interior vertex in (2, 2, 2)): the vertex and component
    counts after one batch are the reference's."""
    size = (0.2 * n[0], 0.2 * n[1], 0.2 * n[2])
    spec = f'box({n[0]}, {n[1]}, {n[2]}, size=({size[0]}, {size[1]}, {size[2]}), kind="tet")'
    s = setup(tmp_path, ["fracture3d"], spec, 3, f"toughness = {TOUGH}")
    points, cells = box_cells(*n, size, "tet")
    tets = cells["tetra"]
    rng = np.random.default_rng(seed)
    stress = rng.uniform(0.0, 3.0, len(points))
    normal = rng.normal(size=(len(points), 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    g = _split_once(s, backend, vertex_of_point(s.gmap, points), stress, normal)
    expected = _reference_split(points, tets, stress, normal, TOUGH)
    assert (g.count_cells("vertex"), g.n_components()) == expected


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("n", CASES_2D)
@pytest.mark.parametrize("seed", range(3))
def test_split_of_triangles_matches_the_reference(tmp_path: Path, backend: str, n,
                                                  seed: int) -> None:
    """The same on triangle grids (vertices of valence 4, 6 and 8, interior and boundary)."""
    w, h, tri = n
    size = (0.1 * w, 0.1 * h)
    s = setup(tmp_path, ["fracture2d"], f'grid({w}, {h}, size=({size[0]}, {size[1]}), '
              f'tri="{tri}")', 2, f"toughness = {TOUGH}")
    points, cells = grid_cells(w, h, size, tri)
    rng = np.random.default_rng(seed)
    stress = rng.uniform(0.0, 3.0, len(points))
    angle = rng.uniform(0.0, 2 * np.pi, len(points))
    normal = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
    g = _split_once(s, backend, vertex_of_point(s.gmap, points), stress, normal)
    expected = _reference_split(points, cells["triangle"], stress, normal, TOUGH)
    assert (g.count_cells("vertex"), g.n_components()) == expected


def _two_triangles(tmp_path: Path) -> tuple:
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=np.float64)
    path = tmp_path / "two.vtu"
    meshio.write(path, meshio.Mesh(points, [("triangle", np.array([[0, 1, 2], [0, 2, 3]]))]))
    s = setup(tmp_path, ["fracture2d"], f'"{path}"', 2, f"toughness = {TOUGH}")
    return s, points


@pytest.mark.parametrize(("normal", "vertices", "components"), [
    ((1, -1, 0), 6, 2),     # across the shared edge AC: the two triangles come apart
    ((1, 1, 0), 4, 1),      # along it: both centroids on one side, nothing is cut
])
def test_two_triangles_split_at_a_boundary_vertex(tmp_path: Path, normal, vertices: int,
                                                  components: int) -> None:
    """Triangles ABC and ACD sharing the diagonal AC; A (a boundary vertex) fails.  Its
    plane across AC puts the centroids (2/3, 1/3) and (1/3, 2/3) on opposite sides: AC is
    unsewn, and since the cut reaches the boundary at both ends, A and C both split."""
    s, points = _two_triangles(tmp_path)
    stress = np.array([2.0, 0.0, 0.0, 0.0])
    n = np.zeros((4, 3))
    n[0] = np.asarray(normal, dtype=np.float64) / np.linalg.norm(normal)
    g = _split_once(s, "numpy", vertex_of_point(s.gmap, points), stress, n)
    assert (g.count_cells("vertex"), g.n_components()) == (vertices, components)
    assert g.count_cells("edge") == (6 if components == 2 else 5)


def test_only_the_largest_stress_of_a_ring_splits(tmp_path: Path) -> None:
    """Two failing vertices of one tetrahedron: only the more stressed one splits in the
    step (its plane x = 0.2 through the middle layer of box(2, 1, 1)), the other waits."""
    s = setup(tmp_path, ["fracture3d"], 'box(2, 1, 1, size=(0.4, 0.2, 0.2), kind="tet")', 3,
              f"toughness = {TOUGH}")
    points, cells = box_cells(2, 1, 1, (0.4, 0.2, 0.2), "tet")
    mid = np.flatnonzero(np.isclose(points[:, 0], 0.2))
    tets = cells["tetra"]
    share = [(a, b) for a in mid for b in mid
             if a < b and any(a in t and b in t for t in tets)]
    a, b = share[0]
    stress = np.zeros(len(points))
    stress[a], stress[b] = 3.0, 2.0
    normal = np.tile([1.0, 0.0, 0.0], (len(points), 1))
    g = _split_once(s, "numpy", vertex_of_point(s.gmap, points), stress, normal)
    alone = stress.copy()
    alone[b] = 0.0
    assert (g.count_cells("vertex"), g.n_components()) == _reference_split(
        points, tets, alone, normal, TOUGH)
    assert g.count_cells("vertex") > len(points)


# ---------------------------------------------------------- batch = sequential, validity


def _random_fracture_data(g: GMap) -> None:
    """Random crown flags, fracture stresses and rings, so that the guard holds somewhere."""
    rng = np.random.default_rng(g.size)
    crown = (1, 3) if g.dim == 3 else (2,)
    top = "volume" if g.dim == 3 else "face"
    g.add_embedding("crown", "float", crown,
                    values=rng.integers(0, 2, g.count_cells(crown)).astype(np.float64))
    g.add_embedding("frac_open", "float", "vertex",
                    values=rng.uniform(0, 1, g.count_cells("vertex")))
    g.add_embedding("frac_ring", "float", top, values=rng.uniform(0, 1, g.count_cells(top)))


@pytest.mark.parametrize(("name", "dim"), [("std/fracture2d", 2), ("std/fracture3d", 3)])
def test_fracture_split_on_random_gmaps(name: str, dim: int) -> None:
    check_rule("fracture_split", load_rules(name), dim=dim, max_examples=12, max_cells=10,
               prepare=_random_fracture_data)


# ------------------------------------------------------------------------- the examples


def _check_example(name: str, steps: int, **overrides: float) -> SceneRun:
    """Run the example (its own parameters but ``overrides``, ``steps`` steps) and check
    after every step: valid, finite (run_checked), mass to 1e-12, no inverted element;
    components grow."""
    state: dict = {}
    run = run_checked(EXAMPLES / f"{name}.rules", "fracture_split", steady_body(state),
                      steps=steps, backend="numba", overrides=overrides)
    assert run.steps == steps
    assert state["components"] >= 2
    return run


def test_fracturing_beam_breaks() -> None:
    """The shipped cantilever, loaded 2.5 times faster (ramp = 0.2 s), breaks at its clamp
    by step 1000 (t = 0.2 s, 1 g); after each split the init items re-ran on the cells it
    changed only (the split vertices' masses; no tet changed shape, so no rest matrix is
    computed again), and the stable time step was estimated again."""
    run = _check_example("fracturing_beam", 1000, ramp=0.2)
    report = run.runner.report
    events = len(report.stability) - 1
    assert events >= 1
    for item in ("init:tet_rest", "init:lump_mass"):
        assert report.rules[item].calls == 1 + events
    assert report.rules["init:tet_rest"].rows == 0
    assert 0 < report.rules["init:lump_mass"].rows < 99


@pytest.mark.slow
def test_fracturing_beam_breaks_by_its_defaults() -> None:
    """The shipped cantilever as it is breaks by step 1950 (t = 0.39 s, 0.78 g)."""
    _check_example("fracturing_beam", 1950)


def test_tearing_sheet_tears_in_two() -> None:
    """The shipped sheet tears across from its notch by step 380 (t = 0.076 s): two halves of
    400 triangles."""
    run = _check_example("tearing_sheet", 380)
    assert run.runner.gmap.n_components() == 2


def test_tearing_sheet_tears_by_the_averaged_stress(tmp_path: Path) -> None:
    """The same sheet with the averaged-stress criterion (vertex_stress, toughness 5e3 Pa)
    tears across too by step 420 (t = 0.084 s)."""
    text = (EXAMPLES / "tearing_sheet.rules").read_text()
    old = "        tri_separation_corotational\n        corner_separation\n" \
          "        vertex_separation\n"
    assert old in text
    path = tmp_path / "tearing_sheet.rules"
    path.write_text(text.replace(old, "        tri_stress_corotational\n        vertex_stress\n"))
    state: dict[str, int] = {}

    def check(g: GMap, step: int) -> None:
        assert np.all(orientation(g) > 0), f"an inverted element after step {step}"
        state["components"] = g.n_components()

    run_checked(path, "fracture_split", check, steps=420, backend="numba",
                overrides={"toughness": 5e3})
    assert state["components"] >= 2


FREE_BLOCK = """gmap 3
use "std/fracture3d"
use "std/mass3d"
param young = 1e5, poisson = 0.3, density = 1000, toughness = 2e3, rate = 2.0
param dt = 0.0002
attribute stretching(v: vertex) {
    v.vel = vec3(rate * (v.pos.x - 0.15), 0.1, -0.05)
}
scene free_block {
    mesh box(3, 1, 1, size=(0.3, 0.1, 0.1), kind="tet")
    init { rest_state; tet_rest; corner_mass; lump_mass; stretching }
    step {
        force = vec3(0, 0, 0)
        tet_corotational
        integrate symplectic_euler
        tet_stress_corotational
        vertex_stress
        fracture_crown
        fracture_ring
        apply fracture_split
    }
    run 150 steps
}
"""


CRITERIA = {  # the step's criterion rules, the toughness (Pa for stress, N for separation)
    "stress": ("tet_stress_corotational\n        vertex_stress", 2e3),
    "separation": ("tet_separation_corotational\n        corner_separation\n"
                   "        vertex_separation", 3.0),
}


@pytest.mark.parametrize("criterion", sorted(CRITERIA))
def test_fracture_conserves_momentum_and_mass(tmp_path: Path, criterion: str) -> None:
    """A free block stretched along x by its initial velocity (plus a drift) fractures by
    either criterion; no fixed vertex and no external force: momentum and mass stay the
    initial ones."""
    rules, toughness = CRITERIA[criterion]
    path = tmp_path / "free_block.rules"
    path.write_text(FREE_BLOCK.replace("tet_stress_corotational\n        vertex_stress", rules)
                    .replace("toughness = 2e3", f"toughness = {toughness}"))
    run = assert_conserves(path, "fracture_split", "momentum", steps=150)
    assert run.runner.gmap.n_components() > 1
    assert_conserves(path, "fracture_split", "mass", steps=150)
