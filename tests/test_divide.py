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
from body_checks import orientation, steady_body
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
    the header (per edge of f faces and k tets, f = k + 1 on the boundary: V +1, E +1 + f,
    F +f + k, C +k), faces stay triangles, volumes tetrahedra with positive volume, and the
    volume is the box's."""
    g = generators.box(2, 1, 1, size=(0.4, 0.2, 0.3), kind="tet")
    symbols = load_rules("std/topology3d")
    for _ in range(3):
        before = g.n_cells()
        x0 = np.asarray(g.values("pos")).copy()
        taken = apply_rule(g, "split_edge_tet", symbols).taken
        assert taken.size > 0
        assert_valid(g)
        around = [g.darts_of_orbit(int(d), (2, 3)) for d in taken]  # at A, around AM
        k = sum(np.unique(g.cell_index("volume").labels[o]).size for o in around)
        f = sum(np.unique(g.cell_index("face").labels[o]).size for o in around)
        assert f - k == sum(int(np.any(g.is_free(o, 3))) for o in around)
        after = g.n_cells()
        assert after[0] - before[0] == taken.size
        assert after[1] - before[1] == taken.size + f
        assert after[2] - before[2] == f + k
        assert after[3] - before[3] == k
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
    """Random classes -1, 0, 1 (and some 2) on the vertices, distances of their sign, and
    most edges marked."""
    rng = np.random.default_rng(g.size)
    n = g.count_cells("vertex")
    cls = rng.choice([-1.0, 0.0, 1.0, 2.0], size=n, p=[0.35, 0.3, 0.3, 0.05])
    g.add_embedding("dclass", "float", "vertex", values=cls)
    g.add_embedding("dside", "float", "vertex",
                    values=np.where(np.abs(cls) == 1, cls, 0.0) * rng.uniform(0.5, 2.0, n))
    g.add_embedding("rest", "vec3", "vertex", values=np.asarray(g.values("pos")).copy())
    g.add_embedding("dcross", "float", "edge",
                    values=(rng.uniform(size=g.count_cells("edge")) < 0.7).astype(np.float64))


def _plane_cut(g: GMap, c: float) -> None:
    """The classes and marks of the cut x = c (snap 1e-9 m) on a mesh of the unit box."""
    _random_cut(g)
    x = np.asarray(g.values("pos"))[:, 0]
    g.set_values("dside", x - c)
    cls = np.where(x - c >= 1e-9, 1.0, np.where(x - c <= -1e-9, -1.0, 0.0))
    g.set_values("dclass", cls)
    e = _edges(g)
    g.set_values("dcross", (cls[e[:, 0]] * cls[e[:, 1]] == -1).astype(np.float64))


@pytest.mark.parametrize(("name", "rule", "dim"), [
    ("std/topology3d", "split_edge_tet", 3),
    ("std/divide3d", "divide_edge", 3), ("std/divide3d", "divide_unsew", 3),
    ("std/divide2d", "divide_edge", 2), ("std/divide2d", "divide_unsew", 2)])
def test_rules_on_random_gmaps(name: str, rule: str, dim: int) -> None:
    """Validity, batch = sequential and (the splits) the Euler characteristic kept, on
    random G-maps; and the random data makes the rule apply on a mesh of simplices."""
    symbols = load_rules(name)
    euler = 0 if rule != "divide_unsew" else None
    check_rule(rule, symbols, dim=dim, euler=euler, max_examples=12, max_cells=12,
               prepare=_random_cut)
    g = (generators.box(2, 2, 1, kind="tet") if dim == 3
         else generators.grid(2, 2, tri="alternate"))
    _plane_cut(g, 0.5 if rule == "divide_unsew" else 0.3)
    assert apply_rule(g, rule, symbols).applied > 0


# ----------------------------------------------------------- division on random planes

MESHES = {3: 'box(3, 3, 2, size=(0.3, 0.3, 0.2), kind="tet")',
          2: 'grid(6, 5, size=(0.6, 0.5), tri="alternate")'}
CENTRE = {3: np.array([0.15, 0.15, 0.1]), 2: np.array([0.3, 0.25, 0.0])}
H = 0.1  # the grids' spacing (m)


def _scene(tmp_path: Path, dim: int) -> SceneSetup:
    return setup(tmp_path, [f"divide{dim}d"], MESHES[dim], dim)


def _classify(s: SceneSetup, g: GMap, params: dict) -> None:
    """divide_classify and divide_mark (numpy back end)."""
    for name in ("divide_classify", "divide_mark"):
        low = bridge.lower_item(s.symbols.attributes[name], s.symbols)
        bridge.compile_item(low, "numpy").run(g, params)


def _divide(s: SceneSetup, g: GMap, params: dict, rounds: int) -> int:
    """One step's division: classify and mark, divide_edge ``rounds`` times (stopping when
    nothing matches), divide_unsew; the rounds that applied something."""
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
                    seed: int) -> tuple[int, float]:
    """Divide a fresh copy of the mesh by the plane through CENTRE + offset n with normal
    ``normal`` and snap ``snap``, in steps of ROUNDS rounds until nothing crosses; check the
    statements of the module docstring; return the rounds used in all and the smallest
    ratio of a divided element's volume to its bound (inf: none divided)."""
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
    assert np.all(orientation(g) > 0), "an inverted element"
    bary = _barycentric(rest[new].mean(axis=1), rest0, old)
    depth = bary.min(axis=2)  # > 0 inside an original element, < 0 outside
    parent = np.argmax(depth, axis=1)
    assert np.all(depth.max(axis=1) > -1e-9), "an element outside the original ones"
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
    cut = k[parent] > 0
    return used, float(np.min(np.abs(vol[cut]) / lo[cut], initial=np.inf))


PLANES = {  # the normal's x, y part non-zero (the 2D normal), the offset (m), snap / H
    "normal": st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: np.linalg.norm(v[:2]) > 0.1),
    "offset": st.floats(-0.03, 0.03), "snap": st.floats(0.002, 0.03),
    "seed": st.integers(0, 2**16)}


@pytest.mark.parametrize("dim", [2, 3])
def test_division_on_random_planes(tmp_path: Path, dim: int) -> None:
    """Random planes near the middle of box(3, 3, 2) of tets and of a 6 × 5 triangle grid,
    snaps from 0.2 to 3 mm, a random affine deformation: the statements of the module
    docstring (_check_division)."""
    s = _scene(tmp_path, dim)
    rounds: list[int] = []

    @settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(**PLANES)
    def run(normal, offset: float, snap: float, seed: int) -> None:
        nv = np.array(normal if dim == 3 else (normal[0], normal[1], 0.0))
        rounds.append(_check_division(s, dim, nv, offset, snap * H, seed)[0])

    run()
    assert max(rounds) >= 1


@pytest.mark.parametrize(("snap", "bisected"), [(1e-3, False), (1e-9, True)])
def test_snap_keeps_slivers_out(tmp_path: Path, snap: float, bisected: bool) -> None:
    """The plane x = 0.1 + 1e-6 m, beside the layer of vertices at x = 0.1 of the tet box:
    with a 1 mm snap that layer is on the cut, nothing is bisected and the box comes apart
    along its faces; with 1e-9 m the edges from the layer are cut 1e-6 m from it, into
    slivers of a 1e-5 fraction of their tetrahedra.  Two components either way."""
    s = _scene(tmp_path, 3)
    g = s.gmap.copy()
    g.set_values("rest", np.asarray(g.values("pos")).copy())
    vol0 = np.abs(_signed(np.asarray(g.values("rest")), _corners(g)))
    params = dict(s.params, divide_point=(0.1 + 1e-6, 0.0, 0.0), divide_normal=(1.0, 0, 0),
                  divide_snap=snap)
    used = _divide(s, g, params, ROUNDS[3])
    assert_valid(g)
    assert (used > 0) is bisected
    assert g.n_components() == 2
    vol = np.abs(_signed(np.asarray(g.values("rest")), _corners(g)))
    assert abs(vol.sum() - vol0.sum()) <= 1e-12 * vol0.sum()
    if bisected:
        assert vol.min() < 1e-4 * vol0.min()
    else:
        assert vol.min() == pytest.approx(vol0.min(), rel=1e-12)


# --------------------------------------------------------------------------- scenes

BAR = """gmap 3
use "std/divide3d"
use "std/fem_tet"
use "std/mass3d"
param young = 2e4, poisson = 0.3, density = 100, dt = 2e-4
param divide_point = vec3(0.43, 0.2, 0), divide_normal = vec3(1, 0, 0), divide_snap = 0.005
param divide_dir = vec3(0, -1, 0), divide_speed = 5
scene bar {
    mesh box(8, 2, 2, size=(0.8, 0.2, 0.2), kind="tet")
    init { rest_state; tet_rest; corner_mass; lump_mass }
    fix v.pos.x < 0.001 or v.pos.x > 0.799
    step {
        force = vec3(gx, gy, gz) * mass
        tet_corotational
        integrate symplectic_euler
        divide_classify
        divide_mark
        apply { divide_edge; divide_edge; divide_edge; divide_edge; divide_edge; divide_edge
                divide_unsew }
    }
    run 220 steps
}
"""

CLOTH = """gmap 2
use "std/divide2d"
use "std/fem_tri"
use "std/mass2d"
param young = 4e4, poisson = 0.3, thickness = 0.0005, density = 0.3, dt = 5e-4
param divide_point = vec3(0.47, 1, 0), divide_normal = vec3(1, 0.1, 0), divide_snap = 0.005
param divide_dir = vec3(0, -1, 0), divide_speed = 10
scene cloth {
    mesh grid(8, 8, size=(1, 1), tri="alternate")
    init { rest_state; tri_rest; corner_mass; lump_mass }
    fix v.pos.y > 0.999
    step {
        force = vec3(gx, gy, gz) * mass
        tri_corotational
        integrate symplectic_euler
        divide_classify
        divide_mark
        apply { divide_edge; divide_edge; divide_edge; divide_unsew }
    }
    run 220 steps
}
"""


CLOTH_VAN_GELDER = CLOTH.replace('use "std/fem_tri"', 'use "std/van_gelder"').replace(
    "tri_rest", "van_gelder").replace("tri_corotational", "face_spring")


def _write(tmp_path: Path, text: str, **changes: str) -> Path:
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "scene.rules"
    path.write_text(text)
    return path


@pytest.mark.parametrize(("text", "steps"), [(BAR, 220), (CLOTH, 220), (CLOTH_VAN_GELDER, 220)],
                         ids=["bar", "cloth", "cloth-van-gelder"])
def test_blade_divides_the_body_in_two(tmp_path: Path, text: str, steps: int) -> None:
    """A blade moving with t (from the top, 5 m/s through the 0.2 m bar, 10 m/s through the
    1 m cloth) divides a tet bar on two supports, and a hanging cloth (FEM membrane or van
    Gelder springs), under gravity.  After
    every step: valid and finite (the helper), total mass to 1e-12 relative, no inverted
    element; one component until the blade has gone through, two at the end."""
    state: dict = {}
    run = run_checked(_write(tmp_path, text), "divide_unsew", steady_body(state), steps=steps,
                      backend="numba")
    assert state["first"] == 1
    assert state["components"] == 2
    assert run.runner.report.rules["divide_edge"].applied > 0


SPIN = """
attribute spin(v: vertex) {
    v.vel = vec3(0.1, -0.2, 0.05) + cross(vec3(0.5, 1, -2), v.pos) + 0.3 * v.pos.x * vec3(1, 0, 0)
}
"""
FREE = {  # the changes that make the scene a free, moving body divided at once
    "bar": {"fix v.pos.x < 0.001 or v.pos.x > 0.799": "",
            "param divide_dir = vec3(0, -1, 0), divide_speed = 5": "",
            "init { rest_state; tet_rest; corner_mass; lump_mass }":
            "init { rest_state; tet_rest; corner_mass; lump_mass; spin }"},
    "cloth": {"fix v.pos.y > 0.999": "",
              "param divide_dir = vec3(0, -1, 0), divide_speed = 10": "",
              "init { rest_state; tri_rest; corner_mass; lump_mass }":
              "init { rest_state; tri_rest; corner_mass; lump_mass; spin }"}}
SPIN_2D = SPIN.replace("vec3(0.1, -0.2, 0.05)", "vec3(0.1, -0.2, 0)").replace(
    "vec3(0.5, 1, -2)", "vec3(0, 0, -2)")


@pytest.mark.parametrize(("text", "spin", "name"), [(BAR, SPIN, "bar"),
                                                    (CLOTH, SPIN_2D, "cloth")],
                         ids=["bar", "cloth"])
def test_division_conserves_momentum_and_mass(tmp_path: Path, text: str, spin: str,
                                              name: str) -> None:
    """A free body (no support, no gravity), moving, spinning and stretching by its initial
    velocity, divided at once at the first step: its momentum and mass stay the initial
    ones (the helper's 1e-12 relative), and it ends in two pieces."""
    path = _write(tmp_path, text + spin, **FREE[name],
                  **{"force = vec3(gx, gy, gz) * mass": "force = vec3(0, 0, 0)"})
    run = assert_conserves(path, "divide_unsew", "momentum", steps=10)
    assert run.runner.gmap.n_components() == 2
    assert_conserves(path, "divide_unsew", "mass", steps=10)


@pytest.mark.parametrize("text", [BAR, CLOTH, CLOTH_VAN_GELDER],
                         ids=["bar", "cloth", "cloth-van-gelder"])
def test_body_at_rest_stays_at_rest(tmp_path: Path, text: str) -> None:
    """No gravity, the body at rest: divided by the blade while it runs, it does not move
    (|vel| ≤ 1e-9 m/s): the new vertices' rest and pos agree, and the touched elements' rest
    data are rebuilt."""
    path = _write(tmp_path, text, **{"force = vec3(gx, gy, gz) * mass":
                                     "force = vec3(0, 0, 0)"})
    run = assert_rest_stays_at_rest(path, "divide_unsew", steps=220, backend="numba")
    assert run.runner.gmap.n_components() == 2
