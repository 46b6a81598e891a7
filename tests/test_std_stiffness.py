"""The seed's stiffness formulas (std/van_gelder's ``van_gelder_nu``, std/flechon's
``flechon_seed*``, std/flechon3d) and the E_eff/ν_eff table of docs/stiffness.md.

Per-spring values are checked against the printed formulas evaluated with numpy on the
generators' cell lists; the hexahedral springs against a numpy spring sum over the hexahedra
of ``box_cells``.  The effective moduli are recomputed by ``benchmarks/stiffness_table.py``
on small patches and compared with closed forms written here, and the committed table is
parsed and compared with the same closed forms, so that neither can drift.
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from bench_modules import bench_module
from gmrules.engine.mesh.generators import box_cells, grid_cells
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup, setup_scene

ROOT = Path(__file__).resolve().parents[1]
E, NU, T = 1000.0, 0.3, 1.0e-3  # Pa, -, m (the std files' defaults are overridden below)


def _setup(tmp_path: Path, lib: str, mesh: str, dim: int = 2) -> SceneSetup:
    thickness = f"param thickness = {T}\n" if dim == 2 else ""
    path = tmp_path / "s.rules"
    path.write_text(f'gmap {dim}\nuse "std/{lib}"\nparam young = {E}\nparam poisson = {NU}\n'
                    f"{thickness}scene t {{ mesh {mesh} }}\n")
    return setup_scene(path)


def _run(setup: SceneSetup, names: list[str], backend: str) -> None:
    for name in names:
        low = bridge.lower_item(setup.symbols.attributes[name], setup.symbols)
        bridge.compile_item(low, backend).run(setup.gmap, setup.params)


def _vertex_of_point(setup: SceneSetup, points: np.ndarray) -> np.ndarray:
    pos = np.asarray(setup.gmap.values("pos"))
    key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
    return np.array([key[tuple(np.round(p, 9))] for p in points], dtype=np.int64)


def _face_edge_values(setup: SceneSetup, name: str) -> dict[tuple[int, int], list[float]]:
    """Per undirected vertex pair, the sorted values of ``name`` on its face-edges."""
    g = setup.gmap
    orbit = g.embedding(name).orbit
    reps = g.one_dart_per_cell(orbit).astype(np.int64)
    vlab, cell = g.cell_index("vertex").labels, g.cell_index(orbit).labels
    values = np.asarray(g.values(name))
    out: dict[tuple[int, int], list[float]] = defaultdict(list)
    for d in reps:
        a, b = int(vlab[d]), int(vlab[g.alpha(int(d), 0)])
        out[(min(a, b), max(a, b))].append(float(values[cell[d]]))
    return {k: sorted(v) for k, v in out.items()}


def _expected(cells: np.ndarray, k: np.ndarray) -> dict[tuple[int, int], list[float]]:
    out: dict[tuple[int, int], list[float]] = defaultdict(list)
    n = cells.shape[1]
    for f in range(cells.shape[0]):
        for c in range(n):
            a, b = int(cells[f, c]), int(cells[f, (c + 1) % n])
            out[(min(a, b), max(a, b))].append(float(k[f, c]))
    return {kk: sorted(v) for kk, v in out.items()}


def _same(got: dict, want: dict) -> None:
    assert got.keys() == want.keys()
    for key in want:
        np.testing.assert_allclose(got[key], want[key], rtol=1e-12, err_msg=str(key))


# ------------------------------------------------------------ per-spring formulas


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("tri", ["right", "alternate", "staggered"])
def test_van_gelder_nu_is_eq_2_20(tmp_path: Path, backend: str, tri: str) -> None:
    size = (0.6, 0.35)
    setup = _setup(tmp_path, "van_gelder", f'grid(3, 2, size=({size[0]}, {size[1]}), tri="{tri}")')
    _run(setup, ["rest_state", "van_gelder_nu"], backend)
    points, cells = grid_cells(3, 2, size=size, tri=tri)
    tris = cells["triangle"]
    p = points[tris]  # (T, 3 corners, 3)
    c = np.linalg.norm(np.roll(p, -1, axis=1) - p, axis=2)  # side c: corner i -> i+1
    a = np.roll(c, -1, axis=1)  # the other two sides of the triangle
    b = np.roll(c, -2, axis=1)
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)[:, None]
    k = T * (E / (1 + NU) * area / c**2 + E * NU / (1 - NU**2) * (a**2 + b**2 - c**2) / (8 * area))
    vid = _vertex_of_point(setup, points)
    _same(_face_edge_values(setup, "kf"), _expected(vid[tris], k))
    _same(_face_edge_values(setup, "lf"), _expected(vid[tris], c))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_flechon_seed_is_eq_2_21_and_2_22(tmp_path: Path, backend: str) -> None:
    """Rectangles 0.2 × 0.5 m: the edge terms of eq. 2.21 per face, and the diagonal
    springs of eq. 2.22 (forces against a numpy Hooke sum on perturbed positions)."""
    w, h, nx, ny = 0.2, 0.5, 3, 2
    setup = _setup(tmp_path, "flechon", f"grid({nx}, {ny}, size=({nx * w}, {ny * h}))")
    _run(setup, ["rest_state", "flechon_seed"], backend)
    points, cells = grid_cells(nx, ny, size=(nx * w, ny * h))
    quads = cells["quad"]
    own = np.array([w, h, w, h])  # quad sides 0-1, 1-2, 2-3, 3-0
    other = own[[1, 0, 3, 2]]
    k_face = E * T * (other**2 * (3 * NU + 2) - own**2) / (4 * other * own * (1 + NU))
    vid = _vertex_of_point(setup, points)
    _same(_face_edge_values(setup, "kf"), _expected(vid[quads], np.tile(k_face, (len(quads), 1))))
    rng = np.random.default_rng(4)
    rest = np.asarray(setup.gmap.values("rest"), dtype=np.float64)
    x = rest + 0.02 * rng.standard_normal(rest.shape)
    setup.gmap.set_values("pos", x)
    _run(setup, ["flechon_seed_shear"], backend)
    q = vid[quads]
    i, j = np.concatenate([q[:, 0], q[:, 1]]), np.concatenate([q[:, 2], q[:, 3]])
    kd = E * T * (w**2 + h**2) / (4 * w * h * (1 + NU))
    d = x[j] - x[i]
    L = np.linalg.norm(d, axis=1)
    fs = (kd * (L - np.linalg.norm(rest[j] - rest[i], axis=1)) / L)[:, None] * d
    want = np.zeros_like(x)
    np.add.at(want, i, fs)
    np.add.at(want, j, -fs)
    np.testing.assert_allclose(np.asarray(setup.gmap.values("force")), want, rtol=1e-10,
                               atol=1e-12 * np.abs(want).max())


HEX_EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
             (0, 4), (1, 5), (2, 6), (3, 7)]
HEX_INNER = [(0, 6), (1, 7), (2, 4), (3, 5)]
HEX_FACES = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]


def _hooke(x: np.ndarray, rest: np.ndarray, i: np.ndarray, j: np.ndarray, k: np.ndarray):
    d = x[j] - x[i]
    L = np.linalg.norm(d, axis=1)
    fs = (k * (L - np.linalg.norm(rest[j] - rest[i], axis=1)) / L)[:, None] * d
    f = np.zeros_like(x)
    np.add.at(f, i, fs)
    np.add.at(f, j, -fs)
    return f


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("diagonals", ["inner", "face"])
def test_flechon3d_springs(tmp_path: Path, backend: str, diagonals: str) -> None:
    """On a 2×2×2 box of 0.3 × 0.2 × 0.25 m hexahedra, perturbed: the engine's forces are
    the Hooke sum over each hexahedron's 12 edges and 4 inner diagonals (or 12 face
    diagonals) of box_cells, with the file's stiffness of each spring's own length."""
    size = (0.6, 0.4, 0.5)
    setup = _setup(tmp_path, "flechon3d", f"box(2, 2, 2, size={size})", dim=3)
    init = "flechon3d_edges" if diagonals == "inner" else "flechon3d_edges_facediag"
    _run(setup, ["rest_state", init], backend)
    points, cells = box_cells(2, 2, 2, size=size)
    hexes = _vertex_of_point(setup, points)[cells["hexahedron"]]
    rest = np.asarray(setup.gmap.values("rest"), dtype=np.float64)
    x = rest + 0.01 * np.random.default_rng(2).standard_normal(rest.shape)
    setup.gmap.set_values("pos", x)
    _run(setup, ["volume_edge_spring", f"flechon3d_{diagonals}"], backend)
    ei = np.concatenate([hexes[:, a] for a, _ in HEX_EDGES])
    ej = np.concatenate([hexes[:, b] for _, b in HEX_EDGES])
    a = np.linalg.norm(rest[ej] - rest[ei], axis=1)
    if diagonals == "inner":
        ke = a * E * (4 * NU + 1) / (8 * (1 + NU))
        pairs = HEX_INNER
        scale = 3 * E / (8 * (1 + NU)) / np.sqrt(3)  # k / |diag|
    else:
        ke = a * E * NU / (2 * (1 + NU))
        pairs = [(f[0], f[2]) for f in HEX_FACES] + [(f[1], f[3]) for f in HEX_FACES]
        scale = E / (4 * (1 + NU)) / np.sqrt(2)
    di = np.concatenate([hexes[:, p] for p, _ in pairs])
    dj = np.concatenate([hexes[:, q] for _, q in pairs])
    kdg = scale * np.linalg.norm(rest[dj] - rest[di], axis=1)
    want = _hooke(x, rest, ei, ej, ke) + _hooke(x, rest, di, dj, kdg)
    np.testing.assert_allclose(np.asarray(setup.gmap.values("force")), want, rtol=1e-10,
                               atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize(("diagonals", "floppy"), [("inner", True), ("face", False)])
def test_flechon3d_alternating_column_mode(tmp_path: Path, diagonals: str, floppy: bool) -> None:
    """u_x = δ (−1)^(j+k) on a 3×3×3 cube lattice: a zero-energy mode of the edge +
    inner-diagonal set (the force is O(δ²)), resisted by the face-diagonal set (O(δ))."""
    setup = _setup(tmp_path, "flechon3d", "box(3, 3, 3, size=(3.0, 3.0, 3.0))", dim=3)
    init = "flechon3d_edges" if diagonals == "inner" else "flechon3d_edges_facediag"
    _run(setup, ["rest_state", init], "numpy")
    rest = np.asarray(setup.gmap.values("rest"), dtype=np.float64)
    idx = np.rint(rest).astype(np.int64)
    delta = 1e-5
    x = rest.copy()
    x[:, 0] += delta * (-1.0) ** (idx[:, 1] + idx[:, 2])
    setup.gmap.set_values("pos", x)
    _run(setup, ["volume_edge_spring", f"flechon3d_{diagonals}"], "numpy")
    f = np.abs(np.asarray(setup.gmap.values("force"))).max() / (E * delta)  # per k·δ
    assert (f < 1e-3) if floppy else (f > 0.1)


# --------------------------------------------------------------- the E/ν table


def _closed_form(case: str, nu: float) -> tuple[float, float]:
    """(E_eff / E, ν_eff) of the infinite lattice (derivations in docs/stiffness.md)."""
    G = 1 / (2 * (1 + nu))
    if case == "vg-equilateral":
        return 1.0, 1 / 3
    if case == "vg-right":
        return 1.0, 0.0
    if case == "vgnu-equilateral":  # equal springs k = 2 E t (√3/(4(1+ν)) + ν/(2√3(1−ν²)))
        return 1 / (1 + nu) + 2 * nu / (3 * (1 - nu**2)), 1 / 3
    if case == "baudet":
        return 1.0, nu
    if case == "seed":  # C11 = E + νG, C12 = G
        c11 = 1 + nu * G
        return c11 - G**2 / c11, G / c11
    c11 = 1 + 2 * nu * G  # 3D: C11 = E + 2νG, C12 = C44 = G
    return c11 - 2 * G**2 / (c11 + G), G / (c11 + G)


CELLS = [  # (formula index in FORMULAS, lattice, closed form, ν)
    (0, "EQUILATERAL", "vg-equilateral", 0.3),
    (0, "RIGHT", "vg-right", 0.3),
    (1, "EQUILATERAL", "vgnu-equilateral", 0.25),
    (2, "SQUARES", "seed", 0.1),
    (3, "SQUARES", "baudet", 0.45),
    (4, "CUBES", "cube", 1 / 3),
    (5, "CUBES", "cube", 0.1),
]


@pytest.mark.parametrize(("formula", "lattice", "case", "nu"), CELLS)
def test_measured_cells_match_closed_forms(formula: int, lattice: str, case: str,
                                           nu: float) -> None:
    """The table's measurement on small patches (numpy back end) equals the closed forms:
    Bravais lattices with element-owned springs are exact at any size."""
    st = bench_module("stiffness_table")
    lat = getattr(st, lattice)
    e_eff, nu_eff = st.measure(st.FORMULAS[formula], lat, 3 if lat.dim == 3 else 6, nu,
                               backend="numpy")
    want = _closed_form(case, nu)
    assert e_eff == pytest.approx(want[0], rel=1e-7)
    assert nu_eff == pytest.approx(want[1], abs=1e-7)


def test_alternating_diagonals_and_provot_are_approximate() -> None:
    """Alternating diagonals stiffen van Gelder's lattice by ~19 % (ν_eff ≈ 0.2); Provot's
    edge-owned springs approach the infinite-lattice 1.553 ks, 0.294 from above."""
    st = bench_module("stiffness_table")
    e, v = st.measure(st.FORMULAS[0], st.ALTERNATE, 8, 0.3, backend="numpy")
    assert 1.15 < e < 1.25 and 0.15 < v < 0.25
    e, v = st.measure(st.PROVOT, st.SQUARES, 8, 0.0, backend="numpy")
    assert 1.553 < e < 1.553 + 1.5 / 8 and abs(v - 50 / 170) < 0.02


def test_docs_table_matches_closed_forms() -> None:
    """Every Bravais cell of docs/stiffness.md equals its closed form to the 4 printed
    decimals (the committed table has not drifted from the formulas)."""
    text = (ROOT / "docs" / "stiffness.md").read_text()
    header = re.search(r"^\| formula \| lattice \| (ν = .*) \| change", text, re.M)
    assert header is not None
    nus = [float(h.split("=")[1]) for h in header.group(1).split(" | ")]
    nus = [1 / 3 if abs(nu - 0.333) < 1e-9 else nu for nu in nus]
    rows = {
        ("`van_gelder`)", "equilateral"): "vg-equilateral",
        ("`van_gelder`)", "right"): "vg-right",
        ("`van_gelder_nu`)", "equilateral"): "vgnu-equilateral",
        ("`flechon_seed`", "squares"): "seed",
        ("`flechon`, `flechon_diagonals`", "squares"): "baudet",
        ("`flechon3d_inner`", "cubes"): "cube",
        ("`flechon3d_face`", "cubes"): "cube",
    }
    seen = set()
    for line in text.splitlines():
        parts = [p.strip() for p in line.strip("|").split("|")]
        for (name, lattice), case in rows.items():
            if len(parts) == len(nus) + 3 and name in parts[0] and parts[1].startswith(lattice):
                seen.add((name, lattice))
                for nu, cell in zip(nus, parts[2:-1], strict=True):
                    e, v = (float(s) for s in cell.rstrip(" †‡").split(" / "))
                    want = _closed_form(case, nu)
                    assert abs(e - want[0]) <= 6e-5 and abs(v - want[1]) <= 6e-5, (line, nu)
    assert seen == set(rows)
