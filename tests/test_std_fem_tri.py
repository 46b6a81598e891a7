"""``std/fem_tri``: plane-stress membrane triangles in 3D, four models, on both back ends.

The rules' padded 3×3 formulation is compared with the textbook 3×2 formulation written
independently in ``fem_reference.membrane_forces`` (rest triangles in a tilted plane, current
positions moved out of it).  Tolerances as in test_std_fem_tet: 1e-12 relative to the
largest force; patch test and rigid motions 1e-12; uniaxial stretch at ε = 1e-6: E within
1e-4, ν within 2e-4.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import meshio
import numpy as np
import pytest
from fem_reference import membrane_forces
from gmrules.engine.cli import main
from gmrules.engine.compile.threads import run_threads
from gmrules.engine.mesh.generators import grid_cells
from gmrules.engine.run import bridge
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.runner import Runner
from gmrules.engine.run.scene import SceneSetup, setup_scene

E, NU, T = 3.0e4, 0.3, 2e-3
W, H, SIZE = 4, 3, (0.8, 0.45)
MODELS = {  # rule, corot_polar, reference model
    "linear": ("tri_linear", 0, "linear"),
    "corot_qr": ("tri_corotational", 0, "corot_qr"),
    "corot_polar": ("tri_corotational_polar", 1, "corot_polar"),
    "stvk": ("tri_stvk", 0, "stvk"),
    "snh": ("tri_neohookean", 0, "snh"),
}
INVARIANT = ["corot_qr", "corot_polar", "stvk", "snh"]


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


TILT = _rotation(10)  # the rest plane: the grid rotated out of z = 0


def _kernel(setup: SceneSetup, name: str, backend: str) -> bridge.ItemKernel:
    low = bridge.lower_item(setup.symbols.attributes[name], setup.symbols)
    kernel = bridge.compile_item(low, backend)
    assert kernel.backend == backend
    return kernel


class Sheet:
    """A tilted grid of triangles with its rest data; forces at any positions."""

    def __init__(self, tmp_path: Path, polar: int) -> None:
        path = tmp_path / f"tri{polar}.rules"
        path.write_text(f'gmap 2\nuse "std/fem_tri"\nparam young = {E}, poisson = {NU}, '
                        f"thickness = {T}\n"
                        f'scene t {{ mesh grid({W}, {H}, size=({SIZE[0]}, {SIZE[1]}), '
                        f'tri="alternate") }}\n')
        self.setup = setup_scene(path)
        self.flat, cells = grid_cells(W, H, SIZE, "alternate")
        self.tris = cells["triangle"]
        pos = np.asarray(self.setup.gmap.values("pos"))
        key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
        self.vid = np.array([key[tuple(np.round(p, 9))] for p in self.flat])
        self.rest = self.flat @ TILT.T
        self._set("pos", self.rest)
        for rule in ("rest_state", "tri_rest"):
            _kernel(self.setup, rule, "numpy").run(self.setup.gmap, self.setup.params)

    def _set(self, name: str, x: np.ndarray) -> None:
        out = np.empty_like(x)
        out[self.vid] = x
        self.setup.gmap.set_values(name, out)

    def forces(self, rule: str, x: np.ndarray, backend: str) -> np.ndarray:
        self._set("pos", x)
        self._set("force", np.zeros_like(x))
        _kernel(self.setup, rule, backend).run(self.setup.gmap, self.setup.params)
        return np.asarray(self.setup.gmap.values("force"))[self.vid]


@pytest.fixture(scope="module", autouse=True)
def serial() -> Iterator[None]:
    with run_threads(1):
        yield


@pytest.fixture(scope="module")
def sheets(tmp_path_factory: pytest.TempPathFactory, serial: None) -> dict[int, Sheet]:
    tmp = tmp_path_factory.mktemp("fem_tri")
    return {p: Sheet(tmp, p) for p in (0, 1)}


def _sheet(sheets: dict[int, Sheet], model: str) -> tuple[Sheet, str, str]:
    rule, polar, ref = MODELS[model]
    return sheets[polar], rule, ref


def test_rest_data(sheets: dict[int, Sheet]) -> None:
    s = sheets[0]
    area = np.asarray(s.setup.gmap.values("area"))
    assert area.sum() == pytest.approx(SIZE[0] * SIZE[1], rel=1e-13)
    frame = np.asarray(s.setup.gmap.values("frame"))
    np.testing.assert_allclose(frame @ frame.transpose(0, 2, 1),
                               np.broadcast_to(np.eye(3), frame.shape), atol=1e-14)
    np.testing.assert_allclose(np.abs(frame[:, 2] @ TILT[:, 2]), 1.0, rtol=1e-14)
    assert np.all(np.linalg.det(np.asarray(s.setup.gmap.values("dminv"))) > 0)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("model", list(MODELS))
def test_forces_equal_the_3x2_formulation(sheets, model: str, backend: str) -> None:
    s, rule, ref = _sheet(sheets, model)
    rng = np.random.default_rng(1)
    x = s.rest @ (np.eye(3) + 0.1 * rng.standard_normal((3, 3))).T
    x += 0.02 * rng.standard_normal(x.shape)
    got = s.forces(rule, x, backend)
    want = membrane_forces(ref, s.rest, x, s.tris, E, NU, T, frame_axis=ref == "corot_qr")
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize("model", list(MODELS))
def test_back_ends_agree(sheets, model: str) -> None:
    s, rule, _ = _sheet(sheets, model)
    x = s.rest + 0.03 * np.random.default_rng(2).standard_normal(s.rest.shape)
    f1, f2 = s.forces(rule, x, "numba"), s.forces(rule, x, "numpy")
    np.testing.assert_allclose(f1, f2, rtol=0, atol=1e-12 * np.abs(f2).max())


@pytest.mark.parametrize("model", list(MODELS))
def test_patch(sheets, model: str) -> None:
    """x = A X + b (a constant in-plane F): every interior vertex is in equilibrium."""
    s, rule, _ = _sheet(sheets, model)
    rng = np.random.default_rng(3)
    a = np.eye(3) + 0.2 * rng.standard_normal((3, 3))
    f = s.forces(rule, s.rest @ a.T + rng.standard_normal(3), "numba")
    eps = 1e-9
    inner = np.all((s.flat[:, :2] > eps) & (s.flat[:, :2] < np.array(SIZE) - eps), axis=1)
    assert inner.sum() == (W - 1) * (H - 1)
    scale = np.abs(f[~inner]).max()
    assert scale > 1e-2
    assert np.abs(f[inner]).max() <= 1e-12 * scale


@pytest.mark.parametrize("model", INVARIANT)
def test_rigid_rotation_gives_no_force(sheets, model: str) -> None:
    s, rule, _ = _sheet(sheets, model)
    f = s.forces(rule, s.rest @ _rotation(4).T + np.array([0.3, -1.0, 2.0]), "numba")
    assert np.abs(f).max() <= 1e-12 * E * T * 0.2


def test_linear_model_is_not_rotation_invariant(sheets) -> None:
    f = sheets[0].forces("tri_linear", sheets[0].rest @ _rotation(4).T, "numba")
    assert np.abs(f).max() > 1e-2 * E * T * 0.2


@pytest.mark.parametrize("model", list(MODELS))
def test_uniaxial_stretch_recovers_young_and_poisson(sheets, model: str) -> None:
    """In-plane stretch ε along the sheet's x with lateral contraction -ν ε (plane stress):
    the x = L edge carries -E ε t H; ν is the root of the lateral traction (see
    test_std_fem_tet)."""
    s, rule, _ = _sheet(sheets, model)
    eps = 1e-6

    def edge_sum(stretch: np.ndarray, axis: int) -> float:
        f = s.forces(rule, (s.flat * stretch) @ TILT.T, "numba") @ TILT  # sheet axes
        on = np.abs(s.flat[:, axis] - SIZE[axis]) < 1e-9
        return float(f[on, axis].sum())

    a = np.array([1 + eps, 1 - NU * eps, 1.0])
    b = np.array([1 + eps, 1.0, 1.0])
    young = -edge_sum(a, 0) / (T * SIZE[1] * eps)
    pa, pb = -edge_sum(a, 1) / (T * SIZE[0]), -edge_sum(b, 1) / (T * SIZE[0])
    assert young == pytest.approx(E, rel=1e-4)
    assert pb * NU / (pb - pa) == pytest.approx(NU, abs=2e-4)


def test_a_scene_runs_on_numba(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`gmrules run` of a hanging sheet with every membrane model: every kernel numba."""
    scene = tmp_path / "sheet.rules"
    scene.write_text("""gmap 2
use "std/fem_tri"
use "std/mass2d"
param dt = 1e-4
scene sheet {
    mesh grid(4, 3, size=(0.4, 0.3), tri="alternate")
    init { rest_state; tri_rest; corner_mass; lump_mass }
    fix v.pos.y > 0.299
    step {
        force = vec3(gx, gy, gz) * mass
        tri_linear; tri_corotational; tri_corotational_polar; tri_stvk; tri_neohookean
        integrate symplectic_euler
    }
    run 5 steps
}
""")
    assert main(["run", str(scene), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["steps"] == 5 and report["backend"] == "numba"
    runner = Runner(setup_scene(scene), RunOptions(backend="numba", out_dir=tmp_path / "o"))
    runner.run()
    backends = {i.name: i.kernel.backend for i in (*runner.plan.init, *runner.plan.step)
                if i.kernel}
    assert {"tri_corotational", "tri_neohookean", "tri_rest"} <= set(backends)
    assert set(backends.values()) == {"numba"}


def test_any_corner_order(tmp_path: Path) -> None:
    """Triangles listed in random corner orders (both orientations) give the same forces."""
    flat, cells = grid_cells(3, 2, (0.6, 0.3), "right")
    rng = np.random.default_rng(6)
    tris = np.array([t[rng.permutation(3)] for t in cells["triangle"]])
    rest = flat @ TILT.T
    meshio.write(tmp_path / "perm.vtu", meshio.Mesh(rest, {"triangle": tris}))
    path = tmp_path / "perm.rules"
    path.write_text(f'gmap 2\nuse "std/fem_tri"\nparam young = {E}, poisson = {NU}, '
                    f'thickness = {T}\nscene t {{ mesh "perm.vtu" }}\n')
    setup = setup_scene(path)
    for rule in ("rest_state", "tri_rest"):
        _kernel(setup, rule, "numpy").run(setup.gmap, setup.params)
    pos = np.asarray(setup.gmap.values("pos")).copy()
    normals = np.asarray(setup.gmap.values("frame"))[:, 2] @ TILT[:, 2]
    assert np.any(normals > 0) and np.any(normals < 0)
    key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
    vid = np.array([key[tuple(np.round(p, 9))] for p in rest])
    x = pos + 0.02 * rng.standard_normal(pos.shape)
    setup.gmap.set_values("pos", x)
    for model in ("corot_qr", "snh"):
        setup.gmap.set_values("force", np.zeros_like(x))
        _kernel(setup, MODELS[model][0], "numba").run(setup.gmap, setup.params)
        got = np.asarray(setup.gmap.values("force"))[vid]
        want = membrane_forces(model, rest, x[vid], cells["triangle"], E, NU, T,
                               frame_axis=True)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
