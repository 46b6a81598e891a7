"""Adaptive refinement: the criteria of ``std/adapt_criteria`` (and ``std/refine3d``'s), the
refinements of ``std/refine2d`` and ``std/refine3d``, on configurations whose values are
computed here by hand, and while scenes run.

- Criteria against hand values: a uniform stretch (strain ε along x: each edge's
  |L - l0| / l0 from its direction), a strip folded by a known angle φ (the bending angle φ on
  the fold, 0 elsewhere), a strip bent on a cylinder of radius R (κ = α / (2 R sin(α/2)) on
  the edges along the axis), a uniaxial stress (λ_max = E ε), a lifted centre vertex (its
  angle defect 2π - 4θ from the apex angle θ, the corners' θ - π/2).  Tolerances: 1e-12 on
  strains and angles (a few operations on O(1) numbers), 1e-9 · E ε on stresses (as
  tests/test_fracture.py: Jacobi sweeps).
- Series stiffness: a quad strip of edge springs (k = EA / l0) stretched by ε, its strained
  edges split: every vertex's force is the one before the split (1e-9 · EA ε), the end ones
  EA ε per spring.
- Red–green: every face a triangle, the G-map valid, the number of triangles the one counted
  here on the cell list (marked triangles' edges split, one pass of Rivara's closure, a
  triangle with s split edges gives s + 1), the area conserved to 1e-12, red children a
  quarter each, a two-midpoint triangle cut by its shorter diagonal; four rounds with
  enough closure passes keep every right isosceles triangle right isosceles (1e-12).
- Cut-guided √3: only the triangles whose centroid is near the segment are split (counted
  here), the others are untouched, every face a triangle, area conserved, the flips those
  of the interior edges between two split triangles.
- Scenes (edge-spring, van Gelder and fem_tri cloths, a fem_tet box) refined while they run
  (refine_split_tri, red–green, cut-guided √3, refine_tet): after every
  step the G-map valid, no NaN, no inverted element; at rest |vel| ≤ 1e-9; mass to 1e-12;
  momentum to 1e-12 of Σ m|v| (translating and vibrating bodies).
- ``check_rule`` (validity, batch = sequential, Euler characteristic where it holds) on
  random G-maps for every new rule, with marks that make it apply; the reference rewriter
  (tests/test_reference_rewriter.py) covers them too.
"""

from __future__ import annotations

import importlib.resources
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fem_cases import run_rule, setup
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import grid, grid_cells
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.rules.check import check_files
from gmrules.rules.loader import std_folder
from gmrules.rules.symbols import Symbols
from gmrules.testing import assert_conserves, assert_rest_stays_at_rest, check_rule
from gmrules.testing.scenes import run_checked
from gmrules.testing.strategies import assert_valid

EPS = 0.02
E, NU = 2.0e5, 0.3


@pytest.mark.parametrize("name", ["adapt_criteria", "refine2d", "cut_sqrt3", "refine3d"])
def test_std_refine_files_check_clean(name: str) -> None:
    with importlib.resources.as_file(std_folder() / f"{name}.rules") as path:
        assert check_files([path]) == []


# ------------------------------------------------------------------------------ helpers


def _edges(g: GMap, name: str = "pos") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(edge ids (E,), first ends (E, 3), second ends (E, 3)) at one dart of each edge."""
    reps = g.cell_index("edge").reps
    ids = g.cell_index("edge").labels[reps]
    return ids, g.dart_values(name, reps), g.dart_values(name, g.alpha(reps, 0))


def _face_sizes(g: GMap) -> np.ndarray:
    """Darts per face (a k-gon has 2k)."""
    return np.bincount(g.cell_index("face").labels[g.darts()])


def _areas(g: GMap, name: str = "pos") -> np.ndarray:
    """Signed area (F,) of each triangle seen from +z (z = 0 meshes), from its
    representative dart, times the orientation of that dart at rest (> 0: not inverted)."""
    reps = g.cell_index("face").reps
    x = [g.dart_values(name, d) for d in (reps, g.alpha(reps, 0), g.alpha(reps, 1, 0))]
    r = [g.dart_values("rest", d) for d in (reps, g.alpha(reps, 0), g.alpha(reps, 1, 0))]
    now = np.cross(x[1] - x[0], x[2] - x[0])
    then = np.cross(r[1] - r[0], r[2] - r[0])
    return np.einsum("ij,ij->i", now, then) / (2 * np.linalg.norm(then, axis=1))


def _marks(g: GMap, name: str) -> np.ndarray:
    return np.asarray(g.values(name), dtype=bool)


# ----------------------------------------------------------------------------- criteria


def test_mark_strain_of_a_uniform_stretch(tmp_path: Path) -> None:
    """x → (1 + ε) x: an edge of rest direction (dx, dy) has strain
    √((1 + ε)² dx² + dy²) / √(dx² + dy²) - 1 (ε along x, 0 along y, in between on the
    diagonals); those above strain_max (and longer than refine_min_length) are marked."""
    s = setup(tmp_path, ["mass_spring", "adapt_criteria"],
              'grid(4, 3, size=(0.4, 0.3), tri="alternate")', 2,
              "strain_max = 0.015, refine_min_length = 0.05")
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    g.set_values("pos", np.asarray(g.values("rest")) * [1 + EPS, 1, 1])
    for rule in ("refine_clear", "mark_strain"):
        run_rule(s, rule, "numba")
    ids, a, b = _edges(g, "rest")
    d = b - a
    expected = np.sqrt(((1 + EPS) * d[:, 0]) ** 2 + d[:, 1] ** 2) / np.hypot(d[:, 0], d[:, 1]) - 1
    got = np.asarray(g.values("edge_strain"))[ids]
    assert np.max(np.abs(got - expected)) <= 1e-12
    want = (expected > 0.015) & (np.linalg.norm(d, axis=1) > 0.05)
    np.testing.assert_array_equal(_marks(g, "refine_edge")[ids], want)
    assert 0 < want.sum() < len(ids)  # horizontal edges and the diagonals marked, not all


def _folded_strip(phi: float) -> np.ndarray:
    """Rest points of grid(4, 1, size=(1, 0.25)) folded along x = 0.5 by φ: the points
    right of the fold turned about it (in the x–z plane)."""
    points, _ = grid_cells(4, 1, (1.0, 0.25), "right")
    x = points[:, 0] - 0.5
    right = x > 1e-12
    out = points.copy()
    out[right, 0] = 0.5 + x[right] * np.cos(phi)
    out[right, 2] = x[right] * np.sin(phi)
    return out


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_mark_angle_of_a_folded_strip(tmp_path: Path, backend: str) -> None:
    """The fold line x = 0.5 carries the bending angle φ = 0.6 rad; every other edge 0
    (flat neighbours, or the boundary).  angle_max 0.5 marks the fold only."""
    phi = 0.6
    s = setup(tmp_path, ["mass_spring", "adapt_criteria"],
              'grid(4, 1, size=(1, 0.25), tri="right")', 2, "angle_max = 0.5")
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    points, _ = grid_cells(4, 1, (1.0, 0.25), "right")
    key = {tuple(np.round(p, 9)): i for i, p in enumerate(points)}
    vid = g.cell_index("vertex").labels
    order = np.empty(len(points), dtype=np.int64)
    for c in range(g.count_cells("vertex")):
        dart = np.flatnonzero(vid == c)[0]
        order[c] = key[tuple(np.round(g.dart_values("rest", dart), 9))]
    g.set_values("pos", _folded_strip(phi)[order])
    for rule in ("refine_clear", "mark_angle"):
        run_rule(s, rule, backend)
    ids, a, b = _edges(g, "rest")
    on_fold = (np.abs(a[:, 0] - 0.5) < 1e-9) & (np.abs(b[:, 0] - 0.5) < 1e-9)
    angle = np.asarray(g.values("bend_angle"))[ids]
    assert on_fold.sum() == 1
    assert abs(angle[on_fold][0] - phi) <= 1e-12
    assert np.max(np.abs(angle[~on_fold])) <= 1e-12
    np.testing.assert_array_equal(_marks(g, "refine_edge")[ids], on_fold)


def test_mark_curvature_of_a_strip_bent_on_a_cylinder(tmp_path: Path) -> None:
    """Columns of grid(6, 1) placed on a cylinder of radius R (axis along y), α apart: the
    facets are chords of width w = 2 R sin(α/2) and the dihedral angle between neighbours
    is α, so κ = α |e| / (A1 + A2) = α / w on the interior edges along the axis, 0 on the
    diagonals (inside one planar cell) and on the boundary."""
    n, r, alpha = 6, 0.4, 0.2
    s = setup(tmp_path, ["mass_spring", "adapt_criteria"],
              f'grid({n}, 1, size=({n}, 0.3), tri="right")', 2,
              f"curvature_max = {0.99 * alpha / (2 * r * np.sin(alpha / 2))}")
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    rest = np.asarray(g.values("rest"))
    col = rest[:, 0]  # the column index i (size n along x: unit cells)
    pos = np.stack([r * np.sin(col * alpha), rest[:, 1], r * (1 - np.cos(col * alpha))], axis=1)
    g.set_values("pos", pos)
    for rule in ("refine_clear", "mark_curvature"):
        run_rule(s, rule, "numba")
    ids, a, b = _edges(g, "rest")
    along = (np.abs(a[:, 0] - b[:, 0]) < 1e-9) & (a[:, 0] > 0.5) & (a[:, 0] < n - 0.5)
    kappa = np.asarray(g.values("edge_curvature"))[ids]
    expected = alpha / (2 * r * np.sin(alpha / 2))
    assert along.sum() == n - 1
    assert np.max(np.abs(kappa[along] - expected)) <= 1e-12 * expected
    assert np.max(np.abs(kappa[~along])) <= 1e-12
    np.testing.assert_array_equal(_marks(g, "refine_edge")[ids], along)


@pytest.mark.parametrize("dim", [2, 3])
def test_mark_stress_of_a_uniaxial_stretch(tmp_path: Path, dim: int) -> None:
    """A stretch ε along x with the lateral contraction -ν ε carries σ = E ε e_x e_xᵀ: every
    element's largest principal stress is E ε; stress_max just below marks them all, just
    above none."""
    if dim == 2:
        uses, mesh, rest_rules = (["fracture2d", "adapt_criteria"],
                                  'grid(3, 2, size=(0.3, 0.2), tri="alternate")',
                                  ("rest_state", "tri_rest"))
        rules, value, mark, clear = ("tri_stress", "mark_stress"), "face_stress", \
            "refine_face", "refine_clear_face"
        lateral = [1 - NU * EPS, 1.0]
    else:
        uses, mesh, rest_rules = (["fracture3d", "refine3d"],
                                  'box(2, 2, 1, size=(0.2, 0.2, 0.1), kind="tet")',
                                  ("rest_state", "tet_rest"))
        rules, value, mark, clear = ("tet_stress", "mark_tet_stress"), "volume_stress", \
            "refine_volume", "refine_clear_volume"
        lateral = [1 - NU * EPS] * 2
    sig = E * EPS
    for threshold, marked in ((0.999 * sig, True), (1.001 * sig, False)):
        s = setup(tmp_path, uses, mesh, dim,
                  f"young = {E}, poisson = {NU}, stress_max = {threshold}")
        g = s.gmap
        for name in rest_rules:
            run_rule(s, name, "numpy")
        g.set_values("pos", np.asarray(g.values("rest")) * np.array([1 + EPS, *lateral]))
        for name in (clear, *rules):
            run_rule(s, name, "numba")
        assert np.max(np.abs(np.asarray(g.values(value)) - sig)) <= 1e-9 * sig
        assert np.all(_marks(g, mark) == marked)


def test_mark_tet_strain_of_a_uniform_stretch(tmp_path: Path) -> None:
    """x → (1 + ε) x: a tetrahedron's largest edge strain is that of its edge most aligned
    with x, √((1 + ε)² dx² + dy² + dz²) / |d| - 1, computed here over its six edges."""
    s = setup(tmp_path, ["mass_spring", "refine3d"],
              'box(2, 1, 1, size=(0.2, 0.1, 0.1), kind="tet")', 3, "strain_max = 0.01")
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    g.set_values("pos", np.asarray(g.values("rest")) * [1 + EPS, 1, 1])
    for rule in ("refine_clear_volume", "mark_tet_strain"):
        run_rule(s, rule, "numba")
    reps = g.cell_index("volume").reps
    corners = [g.dart_values("rest", d) for d in
               (reps, g.alpha(reps, 0), g.alpha(reps, 1, 0), g.alpha(reps, 2, 1, 0))]
    expected = np.zeros(len(reps))
    for i in range(4):
        for j in range(i + 1, 4):
            d = corners[j] - corners[i]
            st = np.linalg.norm(d * [1 + EPS, 1, 1], axis=1) / np.linalg.norm(d, axis=1) - 1
            expected = np.maximum(expected, st)
    got = np.asarray(g.values("volume_strain"))[g.cell_index("volume").labels[reps]]
    assert np.max(np.abs(got - expected)) <= 1e-12
    assert np.all(_marks(g, "refine_volume") == (np.asarray(g.values("volume_strain")) > 0.01))


# ------------------------------------------------------------------ series stiffness


def _by_rest(g: GMap, values: np.ndarray) -> dict[tuple[float, ...], np.ndarray]:
    """Vertex values keyed by rest position (rounded to 1e-9 m)."""
    rest = np.asarray(g.values("rest"))
    return {tuple(np.round(p, 9)): v for p, v in zip(rest, values, strict=True)}


def test_split_strained_springs_keep_the_force_of_a_stretched_strip(tmp_path: Path) -> None:
    """A strip of quads with edge springs k = EA / l0, stretched by ε along x: each
    horizontal spring pulls with EA ε, the vertical ones with 0.  mark_strain marks the
    horizontal edges, red_green_split bisects them, edge_springs gives each half l0 / 2 and
    2 k: every old vertex keeps its force, the midpoints get none, and an end vertex is
    pulled inwards with EA ε by its one spring (1e-9 · EA ε)."""
    ea = 50.0
    s = setup(tmp_path, ["mass_spring", "refine2d"], "grid(4, 2, size=(0.4, 0.2))", 2,
              f"ea = {ea}, strain_max = {EPS / 2}")
    g = s.gmap
    for rule in ("rest_state", "edge_springs"):
        run_rule(s, rule, "numpy")

    def forces() -> np.ndarray:
        g.set_values("pos", np.asarray(g.values("rest")) * [1 + EPS, 1, 1])
        g.set_values("force", np.zeros_like(g.values("pos")))
        run_rule(s, "spring", "numba")
        return np.array(g.values("force"))

    before = _by_rest(g, forces())
    k0 = ea / 0.1
    for rule in ("refine_clear", "mark_strain"):
        run_rule(s, rule, "numpy")
    assert int(np.asarray(g.values("refine_edge")).sum()) == 12  # 4 × 3 horizontal edges
    report = apply_rule(g, "red_green_split", s.symbols)
    assert report.applied == 12
    assert_valid(g)
    assert not np.any(g.values("refine_edge"))  # the halves are unmarked
    run_rule(s, "edge_springs", "numpy")
    ids, a, b = _edges(g, "rest")
    horizontal = np.abs(a[:, 1] - b[:, 1]) < 1e-12
    np.testing.assert_allclose(np.asarray(g.values("k"))[ids][horizontal], 2 * k0, rtol=1e-12)
    after = _by_rest(g, forces())
    scale = ea * EPS
    assert len(after) == len(before) + 12
    for p, f in after.items():
        want = before.get(p, np.zeros(3))
        assert np.max(np.abs(f - want)) <= 1e-9 * scale, p
        if p[0] in (0.0, 0.4):  # an end vertex: one horizontal spring, pulled inwards
            np.testing.assert_allclose(f, [scale if p[0] == 0 else -scale, 0, 0],
                                       rtol=0, atol=1e-9 * scale)


def test_refine_split_tri_bisects_marked_edges_into_triangles(tmp_path: Path) -> None:
    """refine_split_tri at the marked edges of a triangle grid: every face a triangle, the
    halves unmarked (applying it again splits nothing), each half l0 / 2 with 2 k."""
    s = setup(tmp_path, ["mass_spring", "refine2d"],
              'grid(3, 2, size=(0.3, 0.2), tri="alternate")', 2, "ea = 10.0")
    g = s.gmap
    for rule in ("rest_state", "edge_springs"):
        run_rule(s, rule, "numpy")
    ids, a, b = _edges(g, "rest")
    horizontal = np.zeros(g.count_cells("edge"), dtype=bool)
    horizontal[ids] = np.abs(a[:, 1] - b[:, 1]) < 1e-12
    g.set_values("refine_edge", horizontal)
    f0 = g.count_cells("face")
    done = 0
    for _ in range(4):
        done += apply_rule(g, "refine_split_tri", s.symbols).applied
        assert_valid(g)
    assert done == int(horizontal.sum()) == 9
    assert set(_face_sizes(g).tolist()) == {6}
    assert g.count_cells("face") == f0 + 6 + 2 * 3  # 6 of the 9 on the boundary, 3 inside
    run_rule(s, "edge_springs", "numpy")
    ids, a, b = _edges(g, "rest")
    halves = (np.abs(a[:, 1] - b[:, 1]) < 1e-12) & (np.linalg.norm(b - a, axis=1) < 0.06)
    assert halves.sum() == 18
    np.testing.assert_allclose(np.asarray(g.values("k"))[ids][halves], 10.0 / 0.05, rtol=1e-12)


# ----------------------------------------------------------------------- red–green


def _reference_red_green(points: np.ndarray, cells: np.ndarray, marked: np.ndarray,
                         passes: int = 1) -> tuple[int, int]:
    """(triangles, split edges) after red–green refinement with ``passes`` closure passes,
    counted on the cell list: the marked triangles' edges are split; a pass marks every
    triangle with two or more split edges, or one split edge that is not its longest (ties
    count as longest), and splits their edges; a triangle with s split edges becomes s + 1."""
    def edges(t: np.ndarray) -> list[tuple[int, int]]:
        return [tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) for i in range(3)]

    def length(e: tuple[int, int]) -> float:
        return float(np.linalg.norm(points[e[0]] - points[e[1]]))

    split = {e for t, m in zip(cells, marked, strict=True) if m for e in edges(t)}
    for _ in range(passes):
        closed = []
        for t in cells:
            cut = [e for e in edges(t) if e in split]
            top = max(length(e) for e in edges(t)) * (1 - 1e-12)
            closed.append(len(cut) >= 2 or (len(cut) == 1 and length(cut[0]) < top))
        split |= {e for t, m in zip(cells, closed, strict=True) if m for e in edges(t)}
    return sum(1 + sum(e in split for e in edges(t)) for t in cells), len(split)


def _face_centroids(g: GMap, name: str = "rest") -> np.ndarray:
    reps = g.cell_index("face").reps
    ids = g.cell_index("face").labels[reps]
    out = np.empty((len(reps), 3))
    out[ids] = sum(g.dart_values(name, d) for d in (reps, g.alpha(reps, 0),
                                                    g.alpha(reps, 1, 0))) / 3
    return out


RED_GREEN = ("red_green_mark", "red_green_close", "red_green_mark")
TRIANGULATE = ("red_green_split", "refine_red", "refine_blue", "refine_green")


@pytest.mark.parametrize(("seed", "tri"), [(1, "alternate"), (2, "right"), (3, "alternate")])
def test_red_green_refinement_is_conforming(tmp_path: Path, seed: int, tri: str) -> None:
    """Random marked triangles of a 5×4 grid: after one closure pass and the rules every face
    is a triangle, the G-map is valid, the triangles and vertices are those counted on the
    cell list, the area is conserved to 1e-12 and no triangle is inverted or flat; the marks
    and midpoint flags are cleared."""
    size = (1.0, 0.8)
    s = setup(tmp_path, ["mass_spring", "refine2d"], f'grid(5, 4, size={size}, tri="{tri}")', 2)
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    points, cells = grid_cells(5, 4, size, tri)
    tris = cells["triangle"]
    marked = np.random.default_rng(seed).random(len(tris)) < 0.2
    key = {tuple(np.round(c, 9)): i for i, c in enumerate(points[tris].mean(axis=1))}
    order = np.array([key[tuple(np.round(c, 9))] for c in _face_centroids(g)])
    g.set_values("refine_face", marked[order])
    for rule in RED_GREEN:
        run_rule(s, rule, "numba")
    want_faces, want_split = _reference_red_green(points, tris, marked)
    v0 = g.count_cells("vertex")
    for rule in TRIANGULATE:
        apply_rule(g, rule, s.symbols)
        assert_valid(g)
    run_rule(s, "red_green_done", "numpy")
    assert set(_face_sizes(g).tolist()) == {6}
    assert g.count_cells("face") == want_faces
    assert g.count_cells("vertex") == v0 + want_split
    area = _areas(g, "rest")
    assert abs(area.sum() - size[0] * size[1]) <= 1e-12
    assert area.min() >= size[0] * size[1] / len(tris) / 4 * (1 - 1e-12)  # at most 1 to 4
    assert not np.any(g.values("refine_face")) and not np.any(g.values("refine_edge"))
    assert not np.any(g.values("refine_mid"))


def _quality(g: GMap) -> np.ndarray:
    """Per triangle, twice its rest area over its longest rest edge squared (the altitude on
    the longest edge over that edge: 1/2 for a right isosceles triangle)."""
    reps = g.cell_index("face").reps
    x = [g.dart_values("rest", d) for d in (reps, g.alpha(reps, 0), g.alpha(reps, 1, 0))]
    area2 = np.linalg.norm(np.cross(x[1] - x[0], x[2] - x[0]), axis=1)
    longest = np.max([np.linalg.norm(x[i] - x[(i + 1) % 3], axis=1) for i in range(3)], axis=0)
    return area2 / longest ** 2


def test_rivara_closure_keeps_every_triangle_similar_to_the_first(tmp_path: Path) -> None:
    """Four rounds of red–green on random triangles of a grid of right isosceles triangles,
    with enough closure passes: every green bisection is from the midpoint of a hypotenuse
    and every red child similar to its parent, so every triangle stays right isosceles
    (quality 1/2 to 1e-12) however deep the refinement; nothing is cut in three."""
    s = setup(tmp_path, ["mass_spring", "refine2d"], 'grid(4, 4, tri="alternate")', 2)
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    rng = np.random.default_rng(4)
    blue = 0
    for _ in range(4):
        g.set_values("refine_face", rng.random(g.count_cells("face")) < 0.15)
        run_rule(s, "red_green_mark", "numpy")
        for _ in range(10):
            for rule in ("red_green_close", "red_green_mark"):
                run_rule(s, rule, "numpy")
        for rule in TRIANGULATE:
            report = apply_rule(g, rule, s.symbols)
            blue += report.applied if rule == "refine_blue" else 0
        run_rule(s, "red_green_done", "numpy")
        assert_valid(g)
        assert set(_face_sizes(g).tolist()) == {6}
    assert g.count_cells("face") > 4 * 32 and blue == 0
    np.testing.assert_allclose(_quality(g), 0.5, rtol=1e-12)
    assert abs(_areas(g, "rest").sum() - 1.0) <= 1e-12


def test_red_triangle_and_its_green_neighbours(tmp_path: Path) -> None:
    """One marked triangle in the middle of a grid, no closure pass (red_green_mark only):
    4 children of a quarter of its area, its three neighbours (of the same area) bisected
    into halves, 3 new vertices.  (With the closure, the two across its legs would be red:
    a leg is not their longest edge.)"""
    s = setup(tmp_path, ["mass_spring", "refine2d"], 'grid(3, 3, tri="alternate")', 2)
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    c = _face_centroids(g)
    target = int(np.argmin(np.linalg.norm(c - [0.45, 0.55, 0], axis=1)))
    a0 = _areas(g, "rest")[target]
    marks = np.zeros(g.count_cells("face"), dtype=bool)
    marks[target] = True
    g.set_values("refine_face", marks)
    run_rule(s, "red_green_mark", "numpy")
    counts = {r: apply_rule(g, r, s.symbols).applied for r in TRIANGULATE}
    assert counts == {"red_green_split": 3, "refine_red": 1, "refine_blue": 0,
                      "refine_green": 3}
    area = _areas(g, "rest")
    assert np.isclose(area, a0 / 4, rtol=1e-12).sum() == 4  # the red children
    assert np.isclose(area, a0 / 2, rtol=1e-12).sum() == 6  # the green halves
    mid = np.asarray(g.values("refine_mid"), dtype=bool)
    assert mid.sum() == 3
    assert g.count_cells("face") == 18 + 3 + 3


# ----------------------------------------------------------------------- cut-guided √3


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (N,) from points p (N, 3) to the segment a → b."""
    s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    return np.linalg.norm(p - (a + s[:, None] * (b - a)), axis=1)


def test_cut_guided_sqrt3_refines_only_near_the_cut(tmp_path: Path) -> None:
    """A 6×6 grid and a cut from (0.1, 0.45) to (0.9, 0.55) with radius 0.12: exactly the
    triangles whose centroid is within 0.12 of the segment are split 1 to 3, the flips are
    the interior edges between two of them, the far triangles are untouched, every face a
    triangle, the area conserved (1e-12), each centre at its triangle's centroid."""
    a, b, r = np.array([0.1, 0.45, 0.0]), np.array([0.9, 0.55, 0.0]), 0.12
    s = setup(tmp_path, ["cut_sqrt3", "mass_spring"], 'grid(6, 6, tri="alternate")', 2,
              f"cut_a = vec3({a[0]}, {a[1]}, 0), cut_b = vec3({b[0]}, {b[1]}, 0), "
              f"cut_radius = {r}")
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    points, cells = grid_cells(6, 6, (1.0, 1.0), "alternate")
    tris = cells["triangle"]
    cent = points[tris].mean(axis=1)
    near = _segment_distance(cent, a, b) <= r
    faces = {}
    for i, t in enumerate(tris):
        for j in range(3):
            faces.setdefault(tuple(sorted((t[j], t[(j + 1) % 3]))), []).append(i)
    flips = sum(1 for f in faces.values() if len(f) == 2 and near[f[0]] and near[f[1]])
    assert 0 < near.sum() < len(tris) // 2 and flips > 0
    run_rule(s, "sqrt3_unmark", "numpy")
    split = apply_rule(g, "cut_sqrt3_split", s.symbols)
    flipped = apply_rule(g, "cut_sqrt3_flip", s.symbols)
    assert_valid(g)
    assert split.applied == near.sum() and flipped.applied == flips
    assert set(_face_sizes(g).tolist()) == {6}
    assert g.count_cells("face") == len(tris) + 2 * near.sum()
    assert abs(_areas(g, "rest").sum() - 1.0) <= 1e-12
    reps = g.cell_index("face").reps
    after = {tuple(sorted(tuple(np.round(g.dart_values("rest", d), 9)) for d in
                          (f, g.alpha(f, 0), g.alpha(f, 1, 0)))) for f in reps}
    far = {tuple(sorted(tuple(np.round(points[v], 9)) for v in t)) for t in tris[~near]}
    assert far <= after  # the far triangles are all still there
    centres = np.asarray(g.values("rest"))[np.asarray(g.values("sqrt3_centre"), dtype=bool)]
    np.testing.assert_allclose(np.sort(centres, axis=0), np.sort(cent[near], axis=0),
                               atol=1e-15)


def test_refine_blue_cuts_a_triangle_with_two_midpoints_by_its_shorter_diagonal(
        tmp_path: Path) -> None:
    """The triangle A (0,0), B (2,0), C (2,1) with AB and BC split (no closure): the corner
    B is cut off by Mab–Mbc and the rest by Mab–C (√2), shorter than A–Mbc (√4.25); areas
    1/4, 1/4 and 1/2 of its 1 m²."""
    s = setup(tmp_path, ["mass_spring", "refine2d"], 'grid(1, 1, size=(2, 1), tri="right")', 2)
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    ids, a, b = _edges(g, "rest")
    ends = {frozenset((tuple(p), tuple(q))) for p, q in zip(a, b, strict=True)}
    assert frozenset(((0.0, 0.0, 0.0), (2.0, 1.0, 0.0))) in ends  # the diagonal A–C
    pick = [frozenset((tuple(p), tuple(q))) in (frozenset(((0.0, 0.0, 0.0), (2.0, 0.0, 0.0))),
                                               frozenset(((2.0, 0.0, 0.0), (2.0, 1.0, 0.0))))
            for p, q in zip(a, b, strict=True)]
    marks = np.zeros(g.count_cells("edge"), dtype=bool)
    marks[ids[np.array(pick)]] = True
    g.set_values("refine_edge", marks)
    counts = {r: apply_rule(g, r, s.symbols).applied for r in TRIANGULATE}
    assert counts == {"red_green_split": 2, "refine_red": 0, "refine_blue": 1,
                      "refine_green": 0}
    assert_valid(g)
    assert set(_face_sizes(g).tolist()) == {6}
    np.testing.assert_allclose(np.sort(_areas(g, "rest")), [0.25, 0.25, 0.5, 1.0], rtol=1e-12)
    _, a, b = _edges(g, "rest")
    ends = {frozenset((tuple(p), tuple(q))) for p, q in zip(a, b, strict=True)}
    assert frozenset(((1.0, 0.0, 0.0), (2.0, 1.0, 0.0))) in ends  # Mab–C
    assert frozenset(((1.0, 0.0, 0.0), (2.0, 0.5, 0.0))) in ends  # Mab–Mbc
    assert frozenset(((0.0, 0.0, 0.0), (2.0, 0.5, 0.0))) not in ends  # not A–Mbc


# ---------------------------------------------------------------- scenes that refine

# A 4×3 triangle cloth (1 m × 0.75 m), no gravity, no fixed vertex, refined red–green while
# it runs where `mark_region` says (triangles left of x = 0.35, larger than 0.005 m² at
# rest: two rounds), its edges longer than 0.2 m at rest bisected (mark_strain with
# strain_max = -1 marks them whatever their strain), or near a cut (std/cut_sqrt3, used
# first: its flip merges corners and faces).  {uses}, {init}, {force}: the stiffness
# model's file and rules.
CLOTH = """gmap 2
{first}
{uses}
use "std/mass2d"
use "std/refine2d"
param thickness = 0.0005, density = 0.3, dt = 0.0005
param gx = 0, gy = 0, gz = 0
param vx = 0.0, vy = 0.0, stretch = 1.0
param refine_min_area = 0.005, strain_max = -1.0, refine_min_length = 0.2
param cut_a = vec3(0.1, 0.4, 0), cut_b = vec3(0.9, 0.35, 0), cut_radius = 0.1
attribute kick(v: vertex) {{ v.vel = v.vel + vec3(vx, vy, 0) }}
attribute stretched(v: vertex) {{ v.pos = v.pos * stretch }}
attribute mark_region(t: face) {{
    let c = (t.rest + t.a0.rest + t.a1.a0.rest) / 3
    let area = norm(cross(t.a0.rest - t.rest, t.a1.a0.rest - t.rest)) / 2
    t.refine_face = t.refine_face or (c.x < 0.35 and area > refine_min_area)
}}
scene cloth {{
    mesh grid(4, 3, size=(1, 0.75), tri="alternate")
    init {{ rest_state; {init}; corner_mass; lump_mass; kick; stretched }}
    step {{
        force = vec3(gx, gy, gz) * mass
        {force}
        integrate symplectic_euler
        {refine}
    }}
    run 3 steps
}}
"""
MODELS = {
    "springs": ('use "std/mass_spring"\nparam ea = 20.0', "edge_springs", "spring"),
    "van_gelder": ('use "std/van_gelder"\nparam young = 4.0e4', "van_gelder", "face_spring"),
    "fem_tri": ('use "std/fem_tri"\nparam young = 4.0e4', "tri_rest", "tri_corotational"),
}
REFINE = {
    "refine_red": "refine_clear; refine_clear_face; mark_region; red_green_mark; "
                  "red_green_close; red_green_mark\n        apply { red_green_split; "
                  "refine_red; refine_blue; refine_green }\n        red_green_done",
    "refine_split_tri": "refine_clear; mark_strain\n        apply refine_split_tri",
    "cut_sqrt3_split": "sqrt3_unmark\n        apply { cut_sqrt3_split; cut_sqrt3_flip }",
}
CLOTH_MASS = 0.3 * 0.75  # density (kg/m²) × area (m²)


def _cloth(tmp_path: Path, model: str, refine: str, vel: tuple[float, float] = (0, 0),
           stretch: float = 1.0, steps: int = 3) -> Path:
    uses, init, force = MODELS[model]
    first = 'use "std/cut_sqrt3"' if refine == "cut_sqrt3_split" else ""
    text = CLOTH.format(first=first, uses=uses, init=init, force=force, refine=REFINE[refine])
    text = text.replace("param vx = 0.0, vy = 0.0, stretch = 1.0",
                        f"param vx = {vel[0]}, vy = {vel[1]}, stretch = {stretch}")
    text = text.replace("run 3 steps", f"run {steps} steps")
    path = tmp_path / f"{model}.rules"
    path.write_text(text)
    return path


def _not_inverted(g: GMap, step: int) -> None:
    """No element inverted or flat: each triangle's area (each tetrahedron's det [x1 - x0,
    x2 - x0, x3 - x0]) now, oriented as at rest, is > 0."""
    if g.dim == 2:
        worst = float(_areas(g).min())
    else:
        reps = g.cell_index("volume").reps
        dets = []
        for name in ("pos", "rest"):
            x = [g.dart_values(name, d) for d in
                 (reps, g.alpha(reps, 0), g.alpha(reps, 1, 0), g.alpha(reps, 2, 1, 0))]
            dets.append(np.einsum("ij,ij->i", np.cross(x[1] - x[0], x[2] - x[0]), x[3] - x[0]))
        worst = float((dets[0] * np.sign(dets[1])).min())
    assert worst > 0, f"after step {step}: an element is inverted or flat ({worst:.3g})"


@pytest.mark.parametrize("refine", REFINE)
@pytest.mark.parametrize("model", MODELS)
def test_a_cloth_at_rest_stays_at_rest_while_it_is_refined(tmp_path: Path, model: str,
                                                           refine: str) -> None:
    """|vel| ≤ 1e-9 m/s, no NaN, valid after every step; the rule applied; no element
    inverted; every face a triangle at the end."""
    path = _cloth(tmp_path, model, refine)
    run = assert_rest_stays_at_rest(path, refine, steps=3)
    assert run.applied >= 1
    g = run.runner.gmap
    _not_inverted(g, run.steps)
    assert set(_face_sizes(g).tolist()) == {6}
    assert g.count_cells("face") > 24


@pytest.mark.parametrize("refine", REFINE)
@pytest.mark.parametrize("model", MODELS)
def test_refining_a_vibrating_cloth_conserves_mass(tmp_path: Path, model: str,
                                                   refine: str) -> None:
    """A cloth stretched by 2 % and let go, refined while it vibrates: Σ mass = 0.225 kg to
    1e-12 relative after every step, no element inverted."""
    path = _cloth(tmp_path, model, refine, stretch=1.02)
    run = assert_conserves(path, refine, "mass", steps=3)
    assert abs(float(run.runner.gmap.values("mass").sum()) - CLOTH_MASS) <= 1e-12 * CLOTH_MASS
    run_checked(path, refine, _not_inverted, steps=3)


@pytest.mark.parametrize("refine", ["refine_red", "refine_split_tri"])
@pytest.mark.parametrize("model", MODELS)
def test_red_green_refinement_conserves_the_momentum_of_a_vibrating_cloth(
        tmp_path: Path, model: str, refine: str) -> None:
    """The vibrating cloth, its vertices at different velocities: internal forces cancel,
    and red–green places each midpoint's velocity and mass so that the momentum of each
    old triangle (lumped: a third of its mass at each corner, velocity linear over it) is
    unchanged: |Σ m v| ≤ 1e-12 Σ m|v| after every step."""
    path = _cloth(tmp_path, model, refine, stretch=1.02)
    run = assert_conserves(path, refine, "momentum", steps=3)
    vel = np.asarray(run.runner.gmap.values("vel"))
    assert np.ptp(vel, axis=0).max() > 1e-3  # the check is not idle


def test_cut_guided_sqrt3_conserves_the_momentum_of_a_translating_cloth(tmp_path: Path
                                                                        ) -> None:
    """A translating cloth (0.2, -0.1, 0) m/s: Σ m v stays M v0 to 1e-12 relative (the √3
    flips move mass between vertices: exact for a uniform velocity only)."""
    path = _cloth(tmp_path, "van_gelder", "cut_sqrt3_split", vel=(0.2, -0.1))
    run = assert_conserves(path, "cut_sqrt3_split", "momentum", steps=3)
    g = run.runner.gmap
    p = (np.asarray(g.values("mass"))[:, None] * np.asarray(g.values("vel"))).sum(axis=0)
    np.testing.assert_allclose(p, [0.2 * CLOTH_MASS, -0.1 * CLOTH_MASS, 0], rtol=0, atol=1e-14)


def test_a_refined_cloth_at_rest_on_the_numba_back_end(tmp_path: Path) -> None:
    """The compiled kernels keep the red–green refined cloth at rest (|vel| ≤ 1e-9 m/s)."""
    run = assert_rest_stays_at_rest(_cloth(tmp_path, "fem_tri", "refine_red"), "refine_red",
                                    steps=3, backend="numba")
    assert run.applied >= 1


# A tetrahedral box, no gravity, no fixed vertex: every tetrahedron larger than 1e-4 m³ at
# rest is split (mark_tet_strain with strain_max = -1 marks them all): one round.
BOX = """gmap 3
use "std/fem_tet"
use "std/mass3d"
use "std/refine3d"
param dt = 1e-5, gx = 0, gy = 0, gz = 0, stretch = {stretch}
param strain_max = -1, refine_min_volume = 1e-4
attribute stretched(v: vertex) {{ v.pos = v.pos * stretch }}
scene box {{
    mesh box(2, 1, 1, size=(0.2, 0.1, 0.1), kind="tet")
    init {{ rest_state; tet_rest; corner_mass; lump_mass; stretched }}
    step {{
        force = vec3(gx, gy, gz) * mass
        tet_corotational
        integrate symplectic_euler
        refine_clear_volume; mark_tet_strain
        apply refine_tet
    }}
    run 3 steps
}}
"""


def _box(tmp_path: Path, stretch: float = 1.0) -> Path:
    path = tmp_path / "box.rules"
    path.write_text(BOX.format(stretch=stretch))
    return path


def test_a_tet_box_at_rest_stays_at_rest_while_it_is_refined(tmp_path: Path) -> None:
    """12 tetrahedra of 1.67e-4 m³ split once into 48 (the new ones are below 1e-4 m³):
    |vel| ≤ 1e-9 m/s, no NaN, valid, not inverted; rest volumes sum to the box's."""
    run = assert_rest_stays_at_rest(_box(tmp_path), "refine_tet", steps=3)
    g = run.runner.gmap
    assert run.applied == 12 and g.count_cells("volume") == 48
    assert float(np.asarray(g.values("vol")).sum()) == pytest.approx(0.002, rel=1e-13)
    _not_inverted(g, run.steps)


def test_refining_a_vibrating_tet_box_conserves_mass_and_momentum(tmp_path: Path) -> None:
    """The box stretched by 1 % and let go, split while it vibrates: mass (2 kg) to 1e-12,
    momentum to 1e-12 Σ m|v| (each new centre gets V/4 and the mean velocity)."""
    path = _box(tmp_path, 1.01)
    run = assert_conserves(path, "refine_tet", "mass", steps=3)
    assert float(run.runner.gmap.values("mass").sum()) == pytest.approx(2.0, rel=1e-12)
    run = assert_conserves(path, "refine_tet", "momentum", steps=3)
    assert np.ptp(np.asarray(run.runner.gmap.values("vel")), axis=0).max() > 1e-4
    run_checked(path, "refine_tet", _not_inverted, steps=3)


# ------------------------------------------------- batch = sequential, validity (random)


def _random_marks(g: GMap) -> None:
    """Random edge, face and volume marks, centre flags, and rest positions near pos."""
    rng = np.random.default_rng(g.size)
    pos = np.asarray(g.values("pos"))
    g.add_embedding("rest", "vec3", "vertex", values=pos + 1e-3 * rng.normal(size=pos.shape))
    g.add_embedding("refine_edge", "bool", "edge",
                    values=rng.random(g.count_cells("edge")) < 0.5)
    g.add_embedding("sqrt3_centre", "bool", "vertex",
                    values=rng.random(g.count_cells("vertex")) < 0.5)
    top = "volume" if g.dim == 3 else "face"
    g.add_embedding(f"refine_{top}", "bool", top, values=rng.random(g.count_cells(top)) < 0.5)


def _random_midpoints(symbols: Symbols) -> Callable[[GMap], None]:
    """Random marks, then the marked edges bisected by red_green_split, so that faces with
    midpoints (and some random extra refine_mid flags) are there for the face rules."""
    def prepare(g: GMap) -> None:
        _random_marks(g)
        apply_rule(g, "red_green_split", symbols)
        rng = np.random.default_rng(g.size + 1)
        mid = np.asarray(g.values("refine_mid"), dtype=bool)
        g.set_values("refine_mid", mid | (rng.random(mid.size) < 0.05))
    return prepare


@pytest.mark.parametrize("rule", ["refine_split_tri", "red_green_split", "refine_red",
                                  "refine_blue", "refine_green"])
def test_refine2d_rules_on_random_gmaps(rule: str) -> None:
    symbols = load_rules("std/refine2d")
    prepare = _random_marks if rule in ("refine_split_tri", "red_green_split") \
        else _random_midpoints(symbols)
    check_rule(rule, symbols, dim=2, max_examples=15, max_cells=10, prepare=prepare)


def _near_the_default_cut(g: GMap) -> None:
    """Random marks, and the G-map squashed onto the default cut path (0, 0, 0) → (1, 0, 0)
    (y × 0.02), so that cut_sqrt3_split's guard holds on many faces."""
    g.set_values("pos", np.asarray(g.values("pos")) * [1, 0.02, 1])
    _random_marks(g)


def _split_near_the_default_cut(symbols: Symbols) -> Callable[[GMap], None]:
    """As _near_the_default_cut, then a split round from no centre: flips to do."""
    def prepare(g: GMap) -> None:
        _near_the_default_cut(g)
        g.set_values("sqrt3_centre", np.zeros(g.count_cells("vertex"), dtype=bool))
        apply_rule(g, "cut_sqrt3_split", symbols)
    return prepare


@pytest.mark.parametrize("rule", ["cut_sqrt3_split", "cut_sqrt3_flip"])
def test_cut_sqrt3_rules_on_random_gmaps(rule: str) -> None:
    """Validity and batch = sequential only: on randomly re-sewn G-maps both change the
    Euler characteristic where a face is sewn to itself or two faces share more than an
    edge (hypothesis found 0 → 1 for the split on a one-quad G-map of 5 edges, 2 → 0 for
    the flip on 3 faces); on meshes, counts are checked in the tests above."""
    symbols = load_rules("std/cut_sqrt3")
    prepare = _near_the_default_cut if rule == "cut_sqrt3_split" \
        else _split_near_the_default_cut(symbols)
    check_rule(rule, symbols, dim=2, max_examples=15, max_cells=10, prepare=prepare)


def test_refine_tet_on_random_gmaps() -> None:
    """No Euler check: a volume sewn to itself (random re-sewing) has a boundary that is not
    a sphere, and its barycentric split changes χ by 2 - χ(boundary)."""
    check_rule("refine_tet", load_rules("std/refine3d"), dim=3, max_examples=10,
               max_cells=6, prepare=_random_marks)


def test_the_face_rules_apply_on_random_gmaps() -> None:
    """The random marks of the property tests do reach the face rules: on a 4×4 triangle
    grid with every second edge marked, each of refine_red, refine_blue, refine_green
    applies (so the properties above are not tested on no match at all)."""
    symbols = load_rules("std/refine2d")
    applied = dict.fromkeys(TRIANGULATE, 0)
    for seed in range(4):
        g = grid(4, 4, tri="alternate")
        rng = np.random.default_rng(seed)
        g.add_embedding("rest", "vec3", "vertex", values=np.asarray(g.values("pos")))
        g.add_embedding("refine_edge", "bool", "edge",
                        values=rng.random(g.count_cells("edge")) < 0.4)
        for r in TRIANGULATE:
            applied[r] += apply_rule(g, r, symbols).applied
        assert_valid(g)
        assert set(_face_sizes(g).tolist()) == {6}
    assert min(applied.values()) > 0, applied


def test_mark_defect_of_a_lifted_centre(tmp_path: Path) -> None:
    """grid(1, 1, tri="cross"): four isosceles triangles around the centre, lifted by h.
    Each apex angle is θ = 2 atan(0.5 / √(0.25 + h²)): the centre's defect changes from 0 to
    2π - 4θ, a corner's from π - π/2 to π - (π - θ) (its two base angles (π - θ)/2), by
    θ - π/2.  defect_max between the two marks every triangle (each has the centre)."""
    h = 0.3
    s = setup(tmp_path, ["mass_spring", "adapt_criteria"], 'grid(1, 1, tri="cross")', 2,
              "defect_max = 0.3")
    g = s.gmap
    run_rule(s, "rest_state", "numpy")
    rest = np.asarray(g.values("rest"))
    centre = np.all(np.abs(rest[:, :2] - 0.5) < 1e-12, axis=1)
    g.set_values("pos", rest + np.where(centre[:, None], [0, 0, h], 0.0))
    for rule in ("refine_clear_face", "corner_angles", "vertex_defect", "mark_defect"):
        run_rule(s, rule, "numba")
    theta = 2 * np.arctan(0.5 / np.sqrt(0.25 + h * h))
    defect = np.asarray(g.values("angle_defect"))
    assert abs(defect[centre][0] - abs(2 * np.pi - 4 * theta)) <= 1e-12
    np.testing.assert_allclose(defect[~centre], abs(theta - np.pi / 2), rtol=0, atol=1e-12)
    assert abs(theta - np.pi / 2) < 0.3 < abs(2 * np.pi - 4 * theta)
    assert np.all(_marks(g, "refine_face"))
