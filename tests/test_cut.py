"""``std/cut3d`` and ``std/cut2d``: cutting with a moving blade, by removal (Cotin 2000) and
by separation with snapping (Nienhuys 2001), and ``examples/cut_plate.rules``.

- Batch = sequential and validity of every new topological rule on random G-maps
  (``gmrules.testing.check_rule``).
- ``snap_check`` against a brute force written here: the smallest volume (area) ratio over
  all 2^k subsets of a cell's snapping vertices, from the moved positions' determinants
  (tolerance 1e-12: a few dozen operations on O(1) ratios).
- Snapping and separation against the method's statement on the generators' cell lists: the
  vertices within ``snap`` move onto the plane (exactly: |x - x_plane| ≤ 1e-15 m), the others
  stay; rest volumes and lumped masses are the ones computed here from the new rest positions
  (1e-12 relative); the body ends in two components.
- Removal against the cell list: the tets (triangles) the blade touched are the ones the
  statement selects, the mass drops by exactly their mass (1e-12 relative) and the
  remaining cells keep their rest volume and their vertices' masses are the remaining
  cells' quarters (thirds).
- A small version of the example (and the example as shipped, slow), step by step: valid
  G-map, no NaN (the helper), mass to 1e-12 relative, no inverted element, one component
  until the blade's edge has passed the underside, two from that step on; its removal
  variant; without snapping it stays whole.  The same for std/cut2d on a hanging cloth; a
  fixed vertex is not snapped.  Momentum across the cut: a free block pulled apart (no
  fixed vertex, no external force) keeps its momentum to 1e-12 (the helper's bound).
"""

from __future__ import annotations

import importlib.resources
import itertools
from pathlib import Path

import numpy as np
import pytest
from body_checks import orientation, steady_body
from fem_cases import BACKENDS, run_rule, setup
from gmrules.engine.gmap import GMap
from gmrules.engine.rewrite.apply import load_rules
from gmrules.rules.check import check_files
from gmrules.rules.loader import std_folder
from gmrules.testing import assert_conserves, check_rule
from gmrules.testing.scenes import SceneRun, run_checked

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PLATE = EXAMPLES / "cut_plate.rules"
PLATE_MESH = 'mesh box(20, 2, 10, size=(0.4, 0.04, 0.2), kind="tet")'
DENSITY = 1000.0


@pytest.mark.parametrize("name", ["cut2d", "cut3d"])
def test_std_cut_files_check_clean(name: str) -> None:
    with importlib.resources.as_file(std_folder() / f"{name}.rules") as path:
        assert check_files([path]) == []


# ---------------------------------------------------------- batch = sequential, validity


def _random_cut_data(g: GMap) -> None:
    """Random tool values: most vertices on the plane and swept, random hits and
    snap ratios, so that every guard holds somewhere and fails somewhere."""
    rng = np.random.default_rng(g.size)
    top = "volume" if g.dim == 3 else "face"
    nv, nt = g.count_cells("vertex"), g.count_cells(top)
    on = rng.uniform(size=nv) < 0.7
    g.add_embedding("rest", "vec3", "vertex", values=np.asarray(g.values("pos")).copy())
    g.add_embedding("cut_d", "float", "vertex",
                    values=np.where(on, 0.0, rng.uniform(-0.02, 0.02, nv)))
    g.add_embedding("cut_in", "float", "vertex", values=rng.uniform(-0.2, 1.0, nv))
    g.add_embedding("cut_hit", "float", top,
                    values=rng.integers(0, 2, nt).astype(np.float64))
    g.add_embedding("snap_worst", "float", top, values=rng.uniform(0, 1, nt))


@pytest.mark.parametrize("rule", ["cut_free", "cut_remove", "cut_snap", "cut_separate"])
@pytest.mark.parametrize(("name", "dim"), [("std/cut2d", 2), ("std/cut3d", 3)])
def test_cut_rules_on_random_gmaps(tmp_path: Path, rule: str, name: str, dim: int) -> None:
    path = tmp_path / "cut.rules"  # the std default snap = 0 snaps nothing
    path.write_text(f'gmap {dim}\nuse "{name}"\nparam snap = 0.015\n')
    symbols = load_rules(path)
    check_rule(rule, symbols, dim=dim, max_examples=10, max_cells=10,
               prepare=_random_cut_data)


# ------------------------------------------------------------ snap_check, by brute force


def _corners(g: GMap) -> np.ndarray:
    """Vertex ids (C, k) of each top cell's corners (k = 4 tets, 3 triangles), in the order
    the std files read them: d, d.a0, d.a1.a0 (, d.a2.a1.a0)."""
    top = "volume" if g.dim == 3 else "face"
    d = g.one_dart_per_cell(top)
    darts = [d, g.alpha(d, 0), g.alpha(d, 1, 0)] + ([g.alpha(d, 2, 1, 0)] if g.dim == 3
                                                   else [])
    vid = g.cell_index("vertex").labels
    return np.stack([vid[x] for x in darts], axis=1)


def _measure(x: np.ndarray) -> np.ndarray:
    """6 × the signed volume (C,) of tets x (C, 4, 3), or the area vector e1 × e2 (C, 3)
    (twice the area, m²) of triangles x (C, 3, 3)."""
    if x.shape[1] == 4:
        e = x[:, 1:] - x[:, :1]
        return np.einsum("ij,ij->i", np.cross(e[:, 0], e[:, 1]), e[:, 2])
    return np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])


def _worst_ratio(x: np.ndarray, shift: np.ndarray, n: np.ndarray) -> np.ndarray:
    """min over every subset of corners moved by shift (C, k) along n of the measure's
    ratio to the unmoved one (tets: volume; triangles: the moved area vector on the
    unmoved one, over the unmoved one's squared norm)."""
    k = x.shape[1]
    base = _measure(x)
    out = np.full(x.shape[0], np.inf)
    for subset in itertools.product([0, 1], repeat=k):
        moved = x + (np.array(subset)[None, :, None] * shift[:, :, None]) * n
        m = _measure(moved)
        ratio = (m / base if k == 4 else np.einsum("ij,ij->i", m, base)
                 / np.einsum("ij,ij->i", base, base))
        out = np.minimum(out, ratio)
    return out


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dim", [2, 3])
def test_snap_check_is_the_worst_subset(tmp_path: Path, dim: int, backend: str) -> None:
    """Random positions near a box (grid), random distances and sweep: snap_worst is the
    smallest ratio over all subsets of the snapping corners, at rest and at pos."""
    rng = np.random.default_rng(3 + dim)
    snap, tol = 0.08, 1e-9
    params = f"snap = {snap}, blade_n = vec3(1, 0.3, -0.2)"
    if dim == 3:
        s = setup(tmp_path, ["cut3d"], 'box(3, 2, 2, size=(0.3, 0.2, 0.2), kind="tet")', 3,
                  params)
    else:
        s = setup(tmp_path, ["cut2d"], 'grid(3, 3, size=(0.3, 0.3), tri="alternate")', 2,
                  params)
    g = s.gmap
    nv = g.count_cells("vertex")
    pos = np.asarray(g.values("pos"))
    scale = np.array([1.0, 1.0, 1.0 if dim == 3 else 0.0])
    g.set_values("rest", pos + 0.01 * rng.normal(size=pos.shape) * scale)
    g.set_values("pos", pos + 0.01 * rng.normal(size=pos.shape) * scale)
    d = rng.uniform(-0.1, 0.1, nv)
    c = rng.uniform(-0.5, 1.0, nv)
    g.set_values("cut_d", d)
    g.set_values("cut_in", c)
    run_rule(s, "snap_check", backend)
    n = np.array([1.0, 0.3, -0.2]) / np.linalg.norm([1.0, 0.3, -0.2])
    corners = _corners(g)
    snaps = (c >= 0) & (np.abs(d) < snap) & (np.abs(d) > tol)
    shift = np.where(snaps, -d, 0.0)[corners]
    want = np.minimum(_worst_ratio(np.asarray(g.values("rest"))[corners], shift, n),
                      _worst_ratio(np.asarray(g.values("pos"))[corners], shift, n))
    got = np.asarray(g.values("snap_worst"))
    assert np.any(want < 0.9) and np.any(want < 0)  # snaps that shrink and ones that invert
    assert np.max(np.abs(got - want)) <= 1e-12


# ------------------------------------------------------------- scenes: the plate, blocks


def _plate(tmp_path: Path, mesh: str, *, step_lines: str | None = None) -> Path:
    """examples/cut_plate.rules with another mesh line (and other cutting step lines)."""
    text = PLATE.read_text()
    assert PLATE_MESH in text, "the plate's mesh line changed"
    text = text.replace(PLATE_MESH, f"mesh {mesh}")
    if step_lines is not None:
        start = text.index("        snap_check\n")
        end = text.index("}", text.index("apply {", start)) + 2
        text = text[:start] + step_lines + text[end:]
    path = tmp_path / "plate.rules"
    path.write_text(text)
    return path


SMALL = 'box(8, 2, 2, size=(0.4, 0.04, 0.1), kind="tet")'


def test_small_plate_falls_apart_in_two(tmp_path: Path) -> None:
    """The example on 192 tets, 0.06 s: valid, finite, mass to 1e-12, no inverted element
    after every step; one component until the blade's edge (at 0.0501 m - 1 m/s · t) has
    passed the underside's vertices at the step that starts at t ≥ 0.0501 s (the 126th,
    0-based: t = 0.0504 s), two from then on."""
    path = _plate(tmp_path, SMALL)
    state: dict = {}
    run = run_checked(path, "cut_separate", steady_body(state), steps=150, backend="numba",
                      overrides={"blade_point": (0.205, 0.0501, 0.0)})
    comps = np.array(state["history"])  # after init (0) and after every step
    assert abs(state["mass"] - DENSITY * 0.4 * 0.04 * 0.1) <= 1e-12 * DENSITY * 0.0016
    assert np.all(comps[:127] == 1) and np.all(comps[127:] == 2)
    report = run.runner.report
    assert report.rules["cut_snap"].applied == 3 * 3  # the x = 0.2 layer: 3 × 3 vertices
    assert report.rules["cut_separate"].applied == 2 * 2 * 2  # 2 × 2 squares, 2 triangles
    g = run.runner.gmap
    rest = np.asarray(g.values("rest"))
    assert np.sum(np.abs(rest[:, 0] - 0.205) <= 1e-15) == 2 * 9  # both halves' copies
    assert not np.any(np.isclose(rest[:, 0], 0.2, atol=1e-12))


@pytest.mark.slow
def test_shipped_plate_falls_apart_in_two() -> None:
    """examples/cut_plate.rules as shipped, to just after its cut (130 steps): the same
    checks after every step; 33 vertices snapped, 40 faces unsewn, two components from the
    127th step on (the edge passes the underside at t = 0.05 s)."""
    state: dict = {}
    run = run_checked(PLATE, "cut_separate", steady_body(state), steps=130, backend="numba")
    assert abs(state["mass"] - 3.2) <= 1e-12 * 3.2
    assert (run.runner.report.rules["cut_snap"].applied,
            run.runner.report.rules["cut_separate"].applied) == (33, 40)
    c = np.array(state["history"])
    assert np.all(c[:127] == 1) and np.all(c[127:] == 2)


def test_plate_without_snapping_stays_whole(tmp_path: Path) -> None:
    """snap = 0: no vertex lies in the blade's plane x = 0.205, no face is cut."""
    path = _plate(tmp_path, SMALL)
    state: dict[str, int] = {}

    def check(g: GMap, step: int) -> None:
        state["components"] = g.n_components()

    with pytest.raises(AssertionError, match="never applied"):
        run_checked(path, "cut_separate", check, steps=150, backend="numba",
                    overrides={"snap": 0.0})
    assert state["components"] == 1


def test_small_plate_by_removal(tmp_path: Path) -> None:
    """The example's removal variant (its header's lines, with std/cut3d's `at` filters) on
    the small plate: the layer 0.2 < x < 0.25 that the plane x = 0.205 crosses (2 × 2 hexes,
    24 tets) is removed by the time the edge has passed the underside; the mass drops by
    exactly theirs (1e-12 relative) and the plate is in two; no inverted element."""
    path = _plate(tmp_path, SMALL, step_lines="        cut_touch\n        apply { cut_free at "
                  "n0.cut_hit > 0; cut_remove at n0.cut_hit > 0 }\n")
    state: dict[str, float] = {}

    def check(g: GMap, step: int) -> None:
        state.setdefault("mass", float(np.asarray(g.values("mass")).sum()))
        state["last"] = float(np.asarray(g.values("mass")).sum())
        assert np.all(orientation(g) > 0), f"an inverted element after step {step}"

    run = run_checked(path, "cut_remove", check, steps=150, backend="numba")
    g = run.runner.gmap
    assert run.runner.report.rules["cut_remove"].applied == 24
    assert g.count_cells("volume") == 192 - 24 and g.n_components() == 2
    layer = DENSITY * 0.05 * 0.04 * 0.1
    assert abs(state["mass"] - state["last"] - layer) <= 1e-12 * state["mass"]


def _tet_volumes(x: np.ndarray, cells: np.ndarray) -> np.ndarray:
    return np.abs(_measure(x[cells])) / 6


def _lumped(x: np.ndarray, cells: np.ndarray, density: float) -> np.ndarray:
    """Vertex masses (V,) ρ V_e / 4 per corner (3D) or ρ A_e / 3 (2D), from points x."""
    k = cells.shape[1]
    size = (_tet_volumes(x, cells) if k == 4
            else np.linalg.norm(_measure(x[cells]), axis=1) / 2)
    out = np.zeros(len(x))
    np.add.at(out, cells, np.repeat((density * size / k)[:, None], k, axis=1))
    return out


def _by_point(g: GMap, name: str) -> dict[tuple[float, ...], float]:
    """Sum of a vertex float embedding over the G-map's vertices at each rest point."""
    out: dict[tuple[float, ...], float] = {}
    for p, v in zip(np.asarray(g.values("rest")), np.asarray(g.values(name)), strict=True):
        key = tuple(np.round(p, 9))
        out[key] = out.get(key, 0.0) + float(v)
    return out


BLOCK = """gmap {dim}
use "std/{fem}"
use "std/{mass}"
use "std/{cutfile}"
param young = 1e5, poisson = 0.3, density = 1000, thickness = 0.01, rate = 0.0, drift = 1.0
param dt = {dt}
param blade_point = vec3({x}, 0.25, 0), blade_n = vec3(1, 0, 0)
param blade_dir = vec3(0, -1, 0), blade_speed = {speed}, snap = {snap}
attribute moving(v: vertex) {{
    v.vel = vec3(rate * (v.pos.x - 0.2), 0.1 * drift, -0.05 * drift * {zdir})
}}
scene block {{
    mesh {mesh}
    init {{ rest_state; {rest}; corner_mass; lump_mass; moving }}
    step {{
        force = vec3(0, 0, 0)
        {force}
        integrate symplectic_euler
        blade_tool
        {cut}
    }}
    run {steps} steps
}}
"""
SEPARATE = "snap_check\n        apply { cut_snap; cut_separate }"
REMOVE = "cut_touch\n        apply { cut_free; cut_remove }"
DIMS = {  # the block: 0.4 × 0.2 (× 0.2) m, 0.1 m cells; density 1000 kg/m³ (kg/m² in 2D)
    3: {"fem": "fem_tet", "mass": "mass3d", "cutfile": "cut3d", "rest": "tet_rest",
        "force": "tet_corotational", "zdir": 1,
        "mesh": 'box(4, 2, 2, size=(0.4, 0.2, 0.2), kind="tet")'},
    2: {"fem": "fem_tri", "mass": "mass2d", "cutfile": "cut2d", "rest": "tri_rest",
        "force": "tri_corotational", "zdir": 0,
        "mesh": 'grid(4, 2, size=(0.4, 0.2), tri="alternate")'},
}


def _cells(dim: int) -> tuple[np.ndarray, np.ndarray]:
    from gmrules.engine.mesh.generators import box_cells, grid_cells
    if dim == 3:
        points, cells = box_cells(4, 2, 2, (0.4, 0.2, 0.2), "tet")
        return points, cells["tetra"]
    points, cells = grid_cells(4, 2, (0.4, 0.2), "alternate")
    return points, cells["triangle"]


def _block(tmp_path: Path, dim: int, cut: str, *, x: float, snap: float = 0.0,
           speed: float = 1000.0, dt: float = 0.001, steps: int = 3) -> Path:
    """A free 0.4 m block (no fixed vertex, no external force) of DIMS[dim], its blade the
    plane through x (normal +x) whose edge comes down from y = 0.25 m at ``speed``, cut by
    ``cut`` (SEPARATE or REMOVE) after each step's integration."""
    path = tmp_path / f"block{dim}.rules"
    path.write_text(BLOCK.format(dim=dim, cut=cut, x=x, snap=snap, speed=speed, dt=dt,
                                 steps=steps, **DIMS[dim]))
    return path


def _run(path: Path, rule: str, steps: int, **overrides: float) -> SceneRun:
    """run_checked with mass (1e-12 relative) and orientation checks after every step."""
    return run_checked(path, rule, steady_body({}), steps=steps, backend="numba",
                       overrides=overrides)


@pytest.mark.parametrize("dim", [2, 3])
def test_snapped_rest_data_is_recomputed(tmp_path: Path, dim: int) -> None:
    """A block at rest, a blade at x = 0.21 swept through it in one step, snap = 0.03: the
    points of the layer x = 0.2 move onto x = 0.21 (rest and pos, to 1e-15 m), the others
    stay; the rest volumes (areas) and the masses are the ones computed here from the moved
    points (1e-12 relative); the block is in two."""
    path = _block(tmp_path, dim, SEPARATE, x=0.21, snap=0.03)
    run = _run(path, "cut_separate", 3, rate=0.0, drift=0.0)
    g = run.runner.gmap
    points, cells = _cells(dim)
    moved = points.copy()
    near = np.abs(points[:, 0] - 0.21) < 0.03
    assert near.sum() == (9 if dim == 3 else 3)
    moved[near, 0] = 0.21
    rest = np.asarray(g.values("rest"))
    on = np.abs(rest[:, 0] - 0.21) <= 1e-15
    assert on.sum() == 2 * near.sum()  # both halves' copies
    assert not np.any(np.abs(rest[:, 0] - 0.2) < 1e-9)
    corners = _corners(g)
    size = (_tet_volumes(rest, corners) if dim == 3
            else np.linalg.norm(_measure(rest[corners]), axis=1) / 2)
    emb = np.asarray(g.values("vol" if dim == 3 else "area"))
    assert np.max(np.abs(emb - size)) <= 1e-12 * size.max()
    want = _lumped(moved, cells, DENSITY)
    got = _by_point(g, "mass")
    for p, m in zip(moved, want, strict=True):
        assert abs(got[tuple(np.round(p, 9))] - m) <= 1e-12 * want.max()
    assert g.n_components() == 2


def _touched(points: np.ndarray, cells: np.ndarray, x: float, edge_y: float) -> np.ndarray:
    """bool (C,): the cells the blade x = const has touched once its edge is at height
    edge_y (the statement of cut_touch: the plane crosses the cell's interior and the
    highest point of the crossing polygon is at or above the edge)."""
    d = points[cells, 0] - x
    y = points[cells, 1]
    top = np.full(len(cells), -np.inf)
    for i, j in itertools.combinations(range(cells.shape[1]), 2):
        cross = (d[:, i] * d[:, j] <= 0) & (d[:, i] != d[:, j])
        w = np.divide(d[:, i], d[:, i] - d[:, j], out=np.zeros(len(cells)), where=cross)
        top = np.where(cross, np.maximum(top, y[:, i] + w * (y[:, j] - y[:, i])), top)
    return (d.min(axis=1) < 0) & (d.max(axis=1) > 0) & (top >= edge_y)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dim", [2, 3])
def test_removal_takes_away_the_touched_cells(tmp_path: Path, dim: int, backend: str
                                              ) -> None:
    """A block at rest, the blade x = 0.25 (inside the layer 0.2 < x < 0.3) coming down at
    10 m/s for 15 steps of 1 ms: its edge is at 0.25 - 10 · 0.014 = 0.11 m in the last
    step.  The cells removed are those the statement selects (some of the layer, not all);
    the mass drops by exactly theirs (1e-12 relative); every remaining cell keeps its rest
    volume (area), and the masses at each point are the remaining cells' shares."""
    path = _block(tmp_path, dim, REMOVE, x=0.25, speed=10.0, steps=15)
    state: dict[str, float] = {}

    def check(g: GMap, step: int) -> None:
        state.setdefault("mass", float(np.asarray(g.values("mass")).sum()))
        assert np.all(orientation(g) > 0)

    run = run_checked(path, "cut_remove", check, steps=15, backend=backend,
                      overrides={"drift": 0.0})
    g = run.runner.gmap
    points, cells = _cells(dim)
    gone = _touched(points, cells, 0.25, 0.11)
    layer = (points[cells, 0].min(axis=1) >= 0.2 - 1e-9) & \
        (points[cells, 0].max(axis=1) <= 0.3 + 1e-9)
    assert 0 < gone.sum() < layer.sum()
    top = "volume" if dim == 3 else "face"
    assert g.count_cells(top) == len(cells) - gone.sum()
    kept = cells[~gone]
    size = (_tet_volumes(points, cells) if dim == 3
            else np.linalg.norm(_measure(points[cells]), axis=1) / 2)
    total = float(np.asarray(g.values("mass")).sum())
    assert abs(state["mass"] - DENSITY * size.sum()) <= 1e-12 * state["mass"]
    assert abs(total - DENSITY * size[~gone].sum()) <= 1e-12 * state["mass"]
    emb = np.sort(np.asarray(g.values("vol" if dim == 3 else "area")))
    assert np.max(np.abs(emb - np.sort(size[~gone]))) <= 1e-15
    want = _lumped(points, kept, DENSITY)
    got = _by_point(g, "mass")
    used = np.unique(kept)
    assert len(got) == len(used)
    for p in used:
        assert abs(got[tuple(np.round(points[p], 9))] - want[p]) <= 1e-12 * want.max()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize(("x", "snap", "rate"), [(0.2, 0.0, 2.0), (0.21, 0.03, 0.0)])
def test_cut_conserves_momentum(tmp_path: Path, dim: int, x: float, snap: float,
                                rate: float) -> None:
    """A free block (no fixed vertex, no external force) cut in two as it moves: pulled
    apart along x (rate 2 1/s) and drifting, cut on its mesh plane x = 0.2 (no snapping);
    or drifting uniformly and cut at x = 0.21 with snapping (re-lumped masses keep Σ m v
    only under a uniform velocity: std/cut3d).  Momentum and mass keep their initial values
    (1e-12), and the block ends in two."""
    path = _block(tmp_path, dim, SEPARATE, x=x, snap=snap, speed=5.0, steps=80)
    path.write_text(path.read_text().replace("rate = 0.0", f"rate = {rate}"))
    run = assert_conserves(path, "cut_separate", "momentum", steps=80)
    assert run.runner.gmap.n_components() == 2
    assert_conserves(path, "cut_separate", "mass", steps=80)


CLOTH = """gmap 2
use "std/fem_tri"
use "std/mass2d"
use "std/cut2d"
param young = 4e4, poisson = 0.3, thickness = 0.0005, density = 0.3, cv = 0.0002
param blade_point = vec3(0.51, 1.051, 0), blade_n = vec3(1, 0, 0)
param blade_dir = vec3(0, -1, 0), blade_speed = 4.0, snap = 0.04
param dt = 0.0005
scene cloth {
    mesh grid(8, 8, size=(1, 1), tri="alternate")
    init { rest_state; tri_rest; corner_mass; lump_mass }
    fix v.pos.y > 0.999 and (v.pos.x < 0.001 or v.pos.x > 0.999)
    step {
        force = vec3(gx, gy, gz) * mass
        tri_corotational
        viscosity
        integrate symplectic_euler
        blade_tool
        snap_check
        apply { cut_snap; cut_separate }
    }
    run 300 steps
}
"""


def test_hanging_cloth_is_cut_in_two(tmp_path: Path) -> None:
    """A 1 m cloth of 128 triangles (std/fem_tri) hung by its two top corners, cut from the
    top by the blade x = 0.51 at 4 m/s: the column x = 0.5 snaps onto it (0.01 m < snap);
    valid, finite, mass to 1e-12, no inverted triangle after every step; one component until
    the edge has passed the bottom row (t ≥ 1.051 / 4 = 0.26275 s: the step that starts at
    t = 0.263 s, 0-based 526), two from then on."""
    path = tmp_path / "cloth.rules"
    path.write_text(CLOTH)
    state: dict = {}
    run = run_checked(path, "cut_separate", steady_body(state), steps=560, backend="numba")
    assert abs(state["mass"] - 0.3) <= 1e-12 * 0.3
    c = np.array(state["history"])
    assert np.all(c[:527] == 1) and np.all(c[527:] == 2)
    assert run.runner.report.rules["cut_snap"].applied == 9
    assert run.runner.report.rules["cut_separate"].applied == 8


def test_a_fixed_vertex_is_not_snapped(tmp_path: Path) -> None:
    """The same cloth pinned along its whole top row: the pinned vertex (0.5, 1) stays where
    it is held (rest and pos), the 8 below it snap, and the halves stay joined around it."""
    path = tmp_path / "cloth.rules"
    path.write_text(CLOTH.replace("fix v.pos.y > 0.999 and (v.pos.x < 0.001 or v.pos.x > 0.999)",
                                  "fix v.pos.y > 0.999"))
    run = run_checked(path, "cut_separate", lambda g, step: None, steps=560, backend="numba")
    g = run.runner.gmap
    assert run.runner.report.rules["cut_snap"].applied == 8
    assert g.n_components() == 1
    for name in ("rest", "pos"):
        x = np.asarray(g.values(name))
        assert np.sum(np.all(np.abs(x[:, :2] - [0.5, 1.0]) <= 1e-15, axis=1)) == 1, name
