"""Adaptive refinement: the criteria of ``std/adapt_criteria`` (and ``std/refine3d``'s), the
refinements of ``std/refine2d`` and ``std/refine3d``, on configurations whose values are
computed here by hand, and while scenes run.

- Criteria against hand values: a uniform stretch (strain ε along x: each edge's
  |L - l0| / l0 from its direction), a strip folded by a known angle φ (the bending angle φ on
  the fold, 0 elsewhere), a strip bent on a cylinder of radius R (κ = α / (2 R sin(α/2)) on
  the edges along the axis), a uniaxial stress (λ_max = E ε).  Tolerances: 1e-12 on
  strains and angles (a few operations on O(1) numbers), 1e-9 · E ε on stresses (as
  tests/test_fracture.py: Jacobi sweeps).
- Series stiffness: a quad strip of edge springs (k = EA / l0) stretched by ε, its strained
  edges split: every vertex's force is the one before the split (1e-9 · EA ε), the end ones
  EA ε per spring.
- Red–green: every face a triangle, the G-map valid, the number of triangles the one counted
  here on the cell list (marked triangles' edges split, one closure pass, a triangle with s
  split edges gives s + 1), the area conserved to 1e-12, red children a quarter each.
- Cut-guided √3: only the triangles whose centroid is near the segment are split (counted
  here), the others are untouched, every face a triangle, area conserved, the flips those
  of the interior edges between two split triangles.
- Scenes (van Gelder and fem_tri cloths, a fem_tet box) refined while they run: after every
  step the G-map valid, no NaN, no inverted element; at rest |vel| ≤ 1e-9; mass to 1e-12;
  momentum to 1e-12 of Σ m|v| (translating and vibrating bodies).
- ``check_rule`` (validity, batch = sequential) on random G-maps for every new rule.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
import pytest
from fem_cases import run_rule, setup
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import grid_cells
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.rules.check import check_files
from gmrules.rules.loader import std_folder
from gmrules.testing import assert_conserves, assert_rest_stays_at_rest, check_rule
from gmrules.testing.scenes import run_checked
from gmrules.testing.strategies import assert_valid

EPS = 0.02
E, NU = 2.0e5, 0.3


@pytest.mark.parametrize("name", ["adapt_criteria", "refine2d", "refine3d"])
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
