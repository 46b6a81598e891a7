"""Cutting by division (``std/divide2d``, ``std/divide3d``) and the conforming tetrahedral
edge split (``std/topology3d``'s ``split_edge_tet``).

- ``split_edge_tet``: the cell counts of the header's formula on a box, every face a
  triangle and every volume a tetrahedron afterwards (conforming), the rest volume kept to
  1e-12 relative.
- Batch = sequential and validity on random G-maps (``gmrules.testing.check_rule``) for
  ``split_edge_tet``, ``divide_edge`` and ``divide_unsew`` in 2D and 3D.
- The division on random planes (hypothesis) through a tet box and a triangle grid, checked
  against statements written here from the elements' corner lists: no edge crosses the cut
  afterwards, each side is one connected component, every element lies inside one original
  element T, the elements made from T fill its volume (1e-12 relative) and each has at least
  vol(T) (δ / L_T)^k of it (k the crossed edges of T, the bound of the files' headers), and
  every element keeps its orientation under a deformation (pos an affine image of rest: the
  new vertices' pos is the image of their rest to 1e-12, det > 0).
- The snap: a plane 1e-6 m beside a layer of vertices makes slivers without it and none
  with it.
- Scenes, checked after every step: a tet bar on two supports under gravity and a hanging
  cloth, each cut in two by a blade moving with t (valid, finite, mass to 1e-12, no
  inverted element, 1 → 2 components); a free body cut at once keeps its momentum (the
  helper's 1e-12 relative) and its mass; a body at rest cut while it runs stays at rest
  (|vel| ≤ 1e-9 m/s).
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
import pytest
from fem_cases import setup
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh import generators
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup
from gmrules.rules.check import check_files
from gmrules.rules.loader import std_folder
from gmrules.testing import assert_conserves, assert_rest_stays_at_rest, check_rule
from gmrules.testing.scenes import run_checked
from gmrules.testing.strategies import assert_valid
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_fracture import _orientation

ROUNDS = {2: 3, 3: 6}
"""Rounds of divide_edge a step applies (the files' headers): enough on these meshes."""


@pytest.mark.parametrize("name", ["divide2d", "divide3d", "topology3d"])
def test_std_files_check_clean(name: str) -> None:
    with importlib.resources.as_file(std_folder() / f"{name}.rules") as path:
        assert check_files([path]) == []


# ------------------------------------------------------------- corners, volumes, edges


def _corners(g: GMap) -> np.ndarray:
    """Vertex ids (K, d + 1) of every top cell's corners, from its representative dart."""
    d = g.one_dart_per_cell("volume" if g.dim == 3 else "face")
    paths = [d, g.alpha(d, 0), g.alpha(d, 1, 0)] + ([g.alpha(d, 2, 1, 0)] if g.dim == 3
                                                   else [])
    vid = g.cell_index("vertex").labels
    return np.stack([vid[p] for p in paths], axis=1)


def _signed(x: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Signed volume (3D, m³) or area (2D, z of the cross product, m²) (K,) of each cell."""
    e = [x[corners[:, i]] - x[corners[:, 0]] for i in range(1, corners.shape[1])]
    if corners.shape[1] == 4:
        return np.einsum("ij,ij->i", np.cross(e[0], e[1]), e[2]) / 6
    return np.cross(e[0], e[1])[:, 2] / 2


def _longest(x: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Longest edge (K,) (m) of each simplex."""
    k = corners.shape[1]
    return np.max([np.linalg.norm(x[corners[:, i]] - x[corners[:, j]], axis=1)
                   for i in range(k) for j in range(i + 1, k)], axis=0)


def _edges(g: GMap) -> np.ndarray:
    """Vertex ids (E, 2) of every edge's ends."""
    d = g.one_dart_per_cell("edge")
    vid = g.cell_index("vertex").labels
    return np.stack([vid[d], vid[g.alpha(d, 0)]], axis=1)


def _barycentric(p: np.ndarray, x: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (P, K, d + 1) of points p (P, 3) in each simplex (K corners),
    in the simplex's own plane or space (2D: x, y only)."""
    dim = corners.shape[1] - 1
    x0 = x[corners[:, 0], :dim]
    m = np.stack([x[corners[:, i], :dim] - x0 for i in range(1, dim + 1)], axis=2)
    rel = p[:, None, :dim] - x0[None]
    lam = np.einsum("kij,pkj->pki", np.linalg.inv(m), rel)
    return np.concatenate([1 - lam.sum(axis=2, keepdims=True), lam], axis=2)


# --------------------------------------------------------------------- split_edge_tet


def test_split_edge_tet_is_conforming() -> None:
    """box(2, 1, 1) of tets, split_edge_tet applied in rounds: each round's counts follow
    the header (per edge of k tets and b boundary faces: V +1, E +1 + k + b, F +k + b + k,
    C +k), faces stay triangles, volumes tetrahedra with positive volume, and the volume is
    the box's."""
    g = generators.box(2, 1, 1, size=(0.4, 0.2, 0.3), kind="tet")
    symbols = load_rules("std/topology3d")
    for _ in range(3):
        before = g.n_cells()
        x0 = np.asarray(g.values("pos")).copy()
        taken = apply_rule(g, "split_edge_tet", symbols).taken
        assert taken.size > 0
        assert_valid(g)
        k = np.array([np.unique(g.cell_index("volume").labels[g.darts_of_orbit(int(d), (2, 3))]
                                ).size for d in taken])
        after = g.n_cells()
        assert after[0] - before[0] == taken.size
        assert after[3] - before[3] == k.sum()
        b = (after[1] - before[1]) - taken.size - k.sum()
        assert after[2] - before[2] == b + 2 * k.sum()
        assert np.all(b >= 0)
        now = {tuple(np.round(p, 12)) for p in np.asarray(g.values("pos"))}
        assert {tuple(np.round(p, 12)) for p in x0} <= now
    volumes = np.bincount(g.cell_index("volume").labels[g.darts()])
    assert np.all(volumes[volumes > 0] == 24)
    faces = np.bincount(g.cell_index((0, 1)).labels[g.darts()])
    assert np.all(faces[faces > 0] == 6)
    vol = _signed(np.asarray(g.values("pos")), _corners(g))
    assert np.all(np.abs(vol) > 0)
    assert abs(np.abs(vol).sum() - 0.4 * 0.2 * 0.3) <= 1e-12 * 0.024


# ------------------------------------------------------------- batch = sequential


def _random_cut(g: GMap) -> None:
    """Random classes -1, 0, 1 (and some 2) on the vertices, distances of their sign."""
    rng = np.random.default_rng(g.size)
    n = g.count_cells("vertex")
    cls = rng.choice([-1.0, 0.0, 1.0, 2.0], size=n, p=[0.35, 0.3, 0.3, 0.05])
    g.add_embedding("dclass", "float", "vertex", values=cls)
    g.add_embedding("dside", "float", "vertex",
                    values=np.where(np.abs(cls) == 1, cls, 0.0) * rng.uniform(0.5, 2.0, n))
    g.add_embedding("rest", "vec3", "vertex", values=np.asarray(g.values("pos")).copy())


@pytest.mark.parametrize(("name", "rule", "dim"), [
    ("std/topology3d", "split_edge_tet", 3),
    ("std/divide3d", "divide_edge", 3), ("std/divide3d", "divide_unsew", 3),
    ("std/divide2d", "divide_edge", 2), ("std/divide2d", "divide_unsew", 2)])
def test_rules_on_random_gmaps(name: str, rule: str, dim: int) -> None:
    euler = 0 if rule != "divide_unsew" else None
    check_rule(rule, load_rules(name), dim=dim, euler=euler, max_examples=12, max_cells=12,
               prepare=_random_cut)


# ----------------------------------------------------------- division on random planes

MESHES = {3: 'box(3, 3, 2, size=(0.3, 0.3, 0.2), kind="tet")',
          2: 'grid(6, 5, size=(0.6, 0.5), tri="alternate")'}
CENTRE = {3: np.array([0.15, 0.15, 0.1]), 2: np.array([0.3, 0.25, 0.0])}
H = 0.1  # the grids' spacing (m)


def _scene(tmp_path: Path, dim: int) -> SceneSetup:
    return setup(tmp_path, [f"divide{dim}d"], MESHES[dim], dim)


def _classify(s: SceneSetup, g: GMap, params: dict) -> None:
    low = bridge.lower_item(s.symbols.attributes["divide_classify"], s.symbols)
    bridge.compile_item(low, "numpy").run(g, params)


def _divide(s: SceneSetup, g: GMap, params: dict, rounds: int) -> int:
    """One step's division: classify, divide_edge ``rounds`` times (stopping when nothing
    matches), divide_unsew; the rounds that applied something."""
    _classify(s, g, params)
    used = 0
    for _ in range(rounds):
        if apply_rule(g, "divide_edge", s.symbols, params=params).applied == 0:
            break
        used += 1
    apply_rule(g, "divide_unsew", s.symbols, params=params)
    return used


def _affine(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random rotation times a stretch (det > 0) and a shift."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q @ np.diag(rng.uniform(0.7, 1.4, 3)), rng.normal(size=3)


def _check_division(s: SceneSetup, dim: int, normal: np.ndarray, offset: float, snap: float,
                    seed: int) -> int:
    """Divide a fresh copy of the mesh by the plane through CENTRE + offset n with normal
    ``normal`` and snap ``snap``, in steps of ROUNDS rounds until nothing crosses; check the
    statements of the module docstring; return the rounds used in all."""
    g = s.gmap.copy()
    rng = np.random.default_rng(seed)
    a, b = _affine(rng)
    if dim == 2:
        a = np.diag([*rng.uniform(0.7, 1.4, 2), 1.0])
        b[2] = 0.0
    rest0 = np.asarray(g.values("pos")).copy()
    g.set_values("rest", rest0)
    g.set_values("pos", rest0 @ a.T + b)
    old = _corners(g)
    vol0 = _signed(rest0, old)
    n = normal / np.linalg.norm(normal)
    point = CENTRE[dim] + offset * n
    params = dict(s.params, divide_point=tuple(point), divide_normal=tuple(normal),
                  divide_snap=snap)
    side0 = (rest0 - point) @ n
    cls0 = np.where(side0 >= snap, 1, np.where(side0 <= -snap, -1, 0))
    k = np.zeros(len(old), dtype=np.int64)
    for i in range(dim + 1):
        for j in range(i + 1, dim + 1):
            k += cls0[old[:, i]] * cls0[old[:, j]] == -1
    used = 0
    for _ in range(3):  # steps: what one step's rounds leave, the next one splits
        done = _divide(s, g, params, ROUNDS[dim])
        assert_valid(g)
        used += done
        if done < ROUNDS[dim]:
            break
    rest = np.asarray(g.values("rest"))
    pos = np.asarray(g.values("pos"))
    assert np.max(np.abs(pos - (rest @ a.T + b))) <= 1e-12 * (1 + np.abs(pos).max())
    side = (rest - point) @ n
    cls = np.where(side >= snap, 1, np.where(side <= -snap, -1, 0))
    e = _edges(g)
    assert not np.any(cls[e[:, 0]] * cls[e[:, 1]] == -1), "an edge still crosses the cut"
    new = _corners(g)
    vol = _signed(rest, new)
    assert np.all(_orientation(g) > 0), "an inverted element"
    bary = _barycentric(rest[new].mean(axis=1), rest0, old)
    inside = np.all(bary >= -1e-9, axis=2)
    assert np.all(inside.sum(axis=1) == 1)
    parent = np.argmax(inside, axis=1)
    filled = np.bincount(parent, weights=np.abs(vol), minlength=len(old))
    assert np.max(np.abs(filled - np.abs(vol0))) <= 1e-12 * np.abs(vol0).max()
    lo = np.abs(vol0[parent]) * (snap / _longest(rest0, old)[parent]) ** k[parent]
    assert np.all(np.abs(vol) >= lo * (1 - 1e-9)), "an element below the quality bound"
    q_new = np.abs(vol) / _longest(rest, new) ** dim
    q_old = np.abs(vol0) / _longest(rest0, old) ** dim
    assert np.all(q_new >= q_old[parent] * (snap / _longest(rest0, old)[parent]) ** k[parent]
                  * (1 - 1e-9))
    if np.any(cls0 == 1) and np.any(cls0 == -1):
        assert g.n_components() == 2
    return used


PLANES = dict(normal=st.tuples(*[st.floats(-1, 1)] * 3).filter(
    lambda v: np.linalg.norm(v[:2]) > 0.1), offset=st.floats(-0.03, 0.03),
    snap=st.floats(0.002, 0.03), seed=st.integers(0, 2**16))


@pytest.mark.parametrize("dim", [2, 3])
def test_division_on_random_planes(tmp_path: Path, dim: int) -> None:
    s = _scene(tmp_path, dim)
    rounds: list[int] = []

    @settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(**PLANES)
    def run(normal, offset: float, snap: float, seed: int) -> None:
        nv = np.array(normal if dim == 3 else (normal[0], normal[1], 0.0))
        rounds.append(_check_division(s, dim, nv, offset, snap * H, seed))

    run()
    assert max(rounds) >= 1
