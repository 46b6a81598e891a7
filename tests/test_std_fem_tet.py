"""``std/fem_tet``: P1 tetrahedra, four models, on both back ends.

Forces are compared with the independent numpy implementation of ``fem_reference`` (from
the formulas, on the generator's cell lists, corners in the cells' own positive order).
Tolerances: 1e-12 relative to the largest force (the same arithmetic in another order);
patch test and rigid motions: 1e-12 relative to the boundary forces or to E h²; uniaxial
stretch at ε = 1e-6: E within 1e-4, ν within 2e-4 (the small-strain limit, nonlinear terms
are O(ε)).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import meshio
import numpy as np
import pytest
from fem_reference import tet_forces
from gmrules.engine.cli import main
from gmrules.engine.compile.threads import run_threads
from gmrules.engine.mesh.generators import box_cells
from gmrules.engine.run import bridge
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.runner import Runner
from gmrules.engine.run.scene import SceneSetup, setup_scene

E, NU = 2.0e5, 0.3
N, SIZE = (3, 3, 3), (0.6, 0.45, 0.3)
MODELS = {  # rule, corot_polar, reference model
    "linear": ("tet_linear", 0, "linear"),
    "corot_qr": ("tet_corotational", 0, "corot_qr"),
    "corot_polar": ("tet_corotational_polar", 1, "corot_polar"),
    "stvk": ("tet_stvk", 0, "stvk"),
    "snh": ("tet_neohookean", 0, "snh"),
}
INVARIANT = ["corot_qr", "corot_polar", "stvk", "snh"]


def _setup(tmp_path: Path, mesh: str, polar: int) -> SceneSetup:
    path = tmp_path / f"tet{polar}.rules"
    path.write_text(f'gmap 3\nuse "std/fem_tet"\nparam young = {E}, poisson = {NU}'
                    f"\nscene t {{ mesh {mesh} }}\n")
    return setup_scene(path)


def _kernel(setup: SceneSetup, name: str, backend: str) -> bridge.ItemKernel:
    low = bridge.lower_item(setup.symbols.attributes[name], setup.symbols)
    kernel = bridge.compile_item(low, backend)
    assert kernel.backend == backend
    return kernel


class Box:
    """A box of tets set up with its rest data; forces of any model at any positions."""

    def __init__(self, tmp_path: Path, polar: int, n=N, size=SIZE) -> None:
        mesh = f'box({n[0]}, {n[1]}, {n[2]}, size=({size[0]}, {size[1]}, {size[2]}), kind="tet")'
        self.setup = _setup(tmp_path, mesh, polar)
        self.points, cells = box_cells(*n, size, "tet")
        self.tets = cells["tetra"]
        pos = np.asarray(self.setup.gmap.values("pos"))
        key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
        self.vid = np.array([key[tuple(np.round(p, 9))] for p in self.points])
        for rule in ("rest_state", "tet_rest"):
            _kernel(self.setup, rule, "numpy").run(self.setup.gmap, self.setup.params)

    def forces(self, rule: str, x: np.ndarray, backend: str) -> np.ndarray:
        """Forces (N) at the generator's points when they are at ``x`` (points order)."""
        g = self.setup.gmap
        pos = np.empty_like(x)
        pos[self.vid] = x
        g.set_values("pos", pos)
        g.set_values("force", np.zeros_like(pos))
        _kernel(self.setup, rule, backend).run(g, self.setup.params)
        return np.asarray(g.values("force"))[self.vid]


@pytest.fixture(scope="module", autouse=True)
def serial() -> Iterator[None]:
    """Serial loops, as a run on a small mesh compiles them (several times faster)."""
    with run_threads(1):
        yield


@pytest.fixture(scope="module")
def boxes(tmp_path_factory: pytest.TempPathFactory, serial: None) -> dict[int, Box]:
    tmp = tmp_path_factory.mktemp("fem_tet")
    return {p: Box(tmp, p) for p in (0, 1)}


def _box(boxes: dict[int, Box], model: str) -> tuple[Box, str, str]:
    rule, polar, ref = MODELS[model]
    return boxes[polar], rule, ref


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_rest_data_orientation(boxes: dict[int, Box]) -> None:
    """The representative dart's corner order is negatively oriented on box(…, "tet"), and
    the stored volume is the cell's positive volume."""
    b = boxes[0]
    dminv = np.asarray(b.setup.gmap.values("dminv"))
    assert np.all(np.linalg.det(dminv) < 0)
    vol = np.asarray(b.setup.gmap.values("vol"))
    assert vol.sum() == pytest.approx(np.prod(SIZE), rel=1e-13)
    assert np.all(vol > 0)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("model", list(MODELS))
def test_forces_equal_the_reference(boxes, model: str, backend: str) -> None:
    b, rule, ref = _box(boxes, model)
    rng = np.random.default_rng(1)
    x = b.points @ (np.eye(3) + 0.1 * rng.standard_normal((3, 3))).T
    x += 0.02 * rng.standard_normal(x.shape)
    got = b.forces(rule, x, backend)
    want = tet_forces(ref, b.points, x, b.tets, E, NU)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("model", list(MODELS))
def test_back_ends_agree(boxes, model: str) -> None:
    b, rule, _ = _box(boxes, model)
    rng = np.random.default_rng(2)
    x = b.points + 0.03 * rng.standard_normal(b.points.shape)
    f1, f2 = b.forces(rule, x, "numba"), b.forces(rule, x, "numpy")
    np.testing.assert_allclose(f1, f2, rtol=0, atol=1e-12 * np.abs(f2).max())


def _interior(points: np.ndarray) -> np.ndarray:
    eps = 1e-9
    return np.all((points > eps) & (points < np.array(SIZE) - eps), axis=1)


@pytest.mark.parametrize("model", list(MODELS))
def test_patch(boxes, model: str) -> None:
    """An affine deformation x = A X + b (constant F) leaves every interior vertex in
    equilibrium."""
    b, rule, _ = _box(boxes, model)
    rng = np.random.default_rng(3)
    a = np.eye(3) + 0.2 * rng.standard_normal((3, 3))
    assert np.linalg.det(a) > 0
    x = b.points @ a.T + rng.standard_normal(3)
    f = b.forces(rule, x, "numba")
    inner = _interior(b.points)
    assert inner.sum() == 8
    scale = np.abs(f[~inner]).max()
    assert scale > 1.0
    assert np.abs(f[inner]).max() <= 1e-12 * scale


@pytest.mark.parametrize("model", INVARIANT)
def test_rigid_rotation_gives_no_force(boxes, model: str) -> None:
    b, rule, _ = _box(boxes, model)
    x = b.points @ _rotation(4).T + np.array([0.3, -1.0, 2.0])
    f = b.forces(rule, x, "numba")
    assert np.abs(f).max() <= 1e-12 * E * 0.2 ** 2


def test_linear_model_is_not_rotation_invariant(boxes) -> None:
    """The Cauchy strain of a rotation is R_sym - I ≠ 0: spurious forces of order E h² θ²."""
    b = boxes[0]
    x = b.points @ _rotation(4).T
    f = b.forces("tet_linear", x, "numba")
    assert np.abs(f).max() > 1e-2 * E * 0.2 ** 2


def _face_sum(b: Box, f: np.ndarray, axis: int) -> float:
    on = np.abs(b.points[:, axis] - SIZE[axis]) < 1e-9
    return float(f[on, axis].sum())


@pytest.mark.parametrize("model", list(MODELS))
def test_uniaxial_stretch_recovers_young_and_poisson(boxes, model: str) -> None:
    """Stretch ε along x with the lateral contraction -ν ε: the x = L face carries
    -E ε A_x, and the lateral traction vanishes; ν is recovered as the root of the lateral
    traction between no contraction and the contraction ν ε (it is linear in between)."""
    b, rule, _ = _box(boxes, model)
    eps = 1e-6
    area_x, area_y = SIZE[1] * SIZE[2], SIZE[0] * SIZE[2]
    fa = b.forces(rule, b.points * np.array([1 + eps, 1 - NU * eps, 1 - NU * eps]), "numba")
    fb = b.forces(rule, b.points * np.array([1 + eps, 1.0, 1.0]), "numba")
    young = -_face_sum(b, fa, 0) / (area_x * eps)
    pa, pb = -_face_sum(b, fa, 1) / area_y, -_face_sum(b, fb, 1) / area_y
    poisson = pb * NU / (pb - pa)
    assert young == pytest.approx(E, rel=1e-4)
    assert poisson == pytest.approx(NU, abs=2e-4)


def test_any_corner_order(tmp_path: Path) -> None:
    """Cells listed in random corner orders (even and odd permutations, so that the
    representative darts see both orientations) give the same forces."""
    points, cells = box_cells(2, 1, 1, (0.4, 0.2, 0.2), "tet")
    rng = np.random.default_rng(5)
    tets = np.array([t[rng.permutation(4)] for t in cells["tetra"]])
    meshio.write(tmp_path / "perm.vtu", meshio.Mesh(points, {"tetra": tets}))
    setup = _setup(tmp_path, '"perm.vtu"', 0)
    for rule in ("rest_state", "tet_rest"):
        _kernel(setup, rule, "numpy").run(setup.gmap, setup.params)
    det = np.linalg.det(np.asarray(setup.gmap.values("dminv")))
    assert np.any(det > 0) and np.any(det < 0)
    pos = np.asarray(setup.gmap.values("pos")).copy()
    x = pos + 0.02 * rng.standard_normal(pos.shape)
    setup.gmap.set_values("pos", x)
    key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
    vid = np.array([key[tuple(np.round(p, 9))] for p in points])
    for model in ("stvk", "snh"):
        rule = MODELS[model][0]
        setup.gmap.set_values("force", np.zeros_like(x))
        _kernel(setup, rule, "numba").run(setup.gmap, setup.params)
        got = np.asarray(setup.gmap.values("force"))[vid]
        want = tet_forces(model, points, x[vid], cells["tetra"], E, NU)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


SCENE = """gmap 3
use "std/fem_tet"
use "std/mass3d"
param dt = 1e-4
scene beam {
    mesh box(4, 1, 1, size=(0.4, 0.1, 0.1), kind="tet")
    init { rest_state; tet_rest; corner_mass; lump_mass }
    fix v.pos.x < 0.001
    step {
        force = vec3(gx, gy, gz) * mass
        tet_linear; tet_corotational; tet_corotational_polar; tet_stvk; tet_neohookean
        integrate symplectic_euler
    }
    run 5 steps
}
"""


def test_a_scene_runs_on_numba(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`gmrules run` of a scene with every model (polar included): every kernel numba."""
    scene = tmp_path / "beam.rules"
    scene.write_text(SCENE)
    assert main(["run", str(scene), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["steps"] == 5 and report["backend"] == "numba"
    runner = Runner(setup_scene(scene), RunOptions(backend="numba", out_dir=tmp_path / "o"))
    runner.run()
    backends = {i.name: i.kernel.backend for i in (*runner.plan.init, *runner.plan.step)
                if i.kernel}
    assert {"tet_corotational", "tet_neohookean", "tet_rest", "corner_mass"} <= set(backends)
    assert set(backends.values()) == {"numba"}


def test_a_split_in_a_run_gets_rest_data_and_mass(tmp_path: Path) -> None:
    """`apply tet_1to4 once` in the step: init reruns on the touched cells, so the new
    tets have their rest volumes (summing to the box's) and masses (ρ V exactly), and the
    body at rest stays at rest (forces at the rounding level)."""
    scene = tmp_path / "split.rules"
    scene.write_text("""gmap 3
use "std/fem_tet"
use "std/mass3d"
use "std/topology3d"
param dt = 1e-5, gy = 0
scene s {
    mesh box(2, 1, 1, size=(0.2, 0.1, 0.1), kind="tet")
    init { rest_state; tet_rest; corner_mass; lump_mass }
    step {
        apply tet_1to4 once
        force = vec3(gx, gy, gz) * mass
        tet_neohookean
        integrate symplectic_euler
    }
    run 3 steps
}
""")
    setup = setup_scene(scene)
    Runner(setup, RunOptions(backend="numba", out_dir=tmp_path / "o")).run()
    g = setup.gmap
    assert g.count_cells("volume") == 12 + 3 * 3
    assert np.asarray(g.values("vol")).sum() == pytest.approx(0.002, rel=1e-13)
    assert np.asarray(g.values("mass")).sum() == pytest.approx(1000.0 * 0.002, rel=1e-13)
    assert np.abs(g.values("force")).max() <= 1e-12 * E * 0.05 ** 2
