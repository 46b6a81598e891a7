"""std/mass_tensor (Cotin's masses/tensors on linear tetrahedra) against an independent
numpy assembly of the linear tetrahedron's stiffness (tests/fem_cases.py: Ke = V Bᵀ D B):
the vertex tensors are the diagonal blocks of the global K, the half-edge tensors its
off-diagonal blocks, the forces −K u; and after a 1-to-4 split of one tetrahedron the
rebuilt tensors equal a rebuild from scratch on the new mesh."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fem_cases import BACKENDS, forces, run_rule, setup, tet_stiffness, vertex_of_point
from gmrules.engine.cli.main import main
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.generators import box_cells
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene

E, NU = 3.0e4, 0.35
N = (2, 2, 1)
SIZE = (0.2, 0.2, 0.1)
RTOL = 1e-12


def _case(tmp_path: Path):
    """(setup, jittered rest points (P, 3), tets (T, 4), vertex id of each point (P,))."""
    s = setup(tmp_path, ["mass_tensor"], f'box({N[0]}, {N[1]}, {N[2]}, size={SIZE}, kind="tet")',
              3, f"young = {E}, poisson = {NU}")
    points, cells = box_cells(*N, size=SIZE, kind="tet")
    vid = vertex_of_point(s.gmap, points)
    rest = points + 0.01 * np.random.default_rng(0).uniform(-1, 1, points.shape)
    return s, rest, cells["tetra"], vid


def _global_k(rest: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """The assembled stiffness (3P, 3P) of the tetrahedra (N/m)."""
    n = rest.shape[0]
    k = np.zeros((3 * n, 3 * n))
    for t in tets:
        dofs = (3 * t[:, None] + np.arange(3)[None, :]).ravel()
        k[np.ix_(dofs, dofs)] += tet_stiffness(rest[t], E, NU)
    return k


def _on_vertices(vid: np.ndarray, per_point: np.ndarray) -> np.ndarray:
    out = np.zeros_like(per_point)
    out[vid] = per_point
    return out


def _init(s, rest: np.ndarray, vid: np.ndarray, backend: str) -> None:
    s.gmap.set_values("rest", _on_vertices(vid, rest))
    run_rule(s, "mass_tensor", backend)


def _tensor_forces(s, backend: str, vid: np.ndarray, rest: np.ndarray, pos: np.ndarray
                   ) -> np.ndarray:
    """force after tensor_vertex_force and tensor_edge_force, per point (P, 3)."""
    f = forces(s, "tensor_vertex_force", backend, _on_vertices(vid, rest),
               _on_vertices(vid, pos))
    s.gmap.set_values("force", f)
    run_rule(s, "tensor_edge_force", backend)
    return np.array(s.gmap.values("force"))[vid]


def _half_edges(g: GMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertex i, vertex j, <a2,a3> cell id) of every half-edge."""
    reps = g.one_dart_per_cell((2, 3)).astype(np.int64)
    vlab = g.cell_index("vertex").labels
    return (vlab[reps].astype(np.int64), vlab[g.alphas[0, reps]].astype(np.int64),
            g.cell_index((2, 3)).labels[reps].astype(np.int64))


@pytest.mark.parametrize("backend", BACKENDS)
def test_tensors_are_the_blocks_of_the_assembled_stiffness(tmp_path, backend):
    s, rest, tets, vid = _case(tmp_path)
    _init(s, rest, vid, backend)
    k = _global_k(rest, tets)
    point = np.empty(vid.size, dtype=np.int64)
    point[vid] = np.arange(vid.size)  # vertex id -> point
    scale = np.abs(k).max()
    kii = np.asarray(s.gmap.values("tensor_ii"))
    for v in range(vid.size):
        p = point[v]
        blk = k[3 * p:3 * p + 3, 3 * p:3 * p + 3]
        assert np.abs(kii[v] - blk).max() <= RTOL * scale
    kij = np.asarray(s.gmap.values("tensor_ij"))
    vi, vj, cell = _half_edges(s.gmap)
    assert vi.size == 2 * s.gmap.count_cells("edge")
    by_pair = {}
    for a, b, c in zip(vi, vj, cell, strict=True):
        pa, pb = point[a], point[b]
        blk = k[3 * pa:3 * pa + 3, 3 * pb:3 * pb + 3]
        assert np.abs(kij[c] - blk).max() <= RTOL * scale
        by_pair[(int(a), int(b))] = kij[c]
    for (a, b), m in by_pair.items():  # K_ji = K_ijᵀ (to round-off: sums in another order)
        assert np.abs(by_pair[(b, a)] - m.T).max() <= RTOL * scale


@pytest.mark.parametrize("backend", BACKENDS)
def test_forces_equal_linear_fem(tmp_path, backend):
    s, rest, tets, vid = _case(tmp_path)
    _init(s, rest, vid, backend)
    pos = rest + 0.003 * np.random.default_rng(1).standard_normal(rest.shape)
    got = _tensor_forces(s, backend, vid, rest, pos)
    want = -(_global_k(rest, tets) @ (pos - rest).ravel()).reshape(-1, 3)
    assert np.abs(got - want).max() <= RTOL * np.abs(want).max()


def test_both_back_ends_agree(tmp_path):
    s, rest, _, vid = _case(tmp_path)
    pos = rest + 0.003 * np.random.default_rng(2).standard_normal(rest.shape)
    out = []
    for backend in BACKENDS:
        s.gmap.set_values("tensor_ii", np.zeros_like(s.gmap.values("tensor_ii")))
        s.gmap.set_values("tensor_ij", np.zeros_like(s.gmap.values("tensor_ij")))
        _init(s, rest, vid, backend)
        out.append(_tensor_forces(s, backend, vid, rest, pos))
    assert np.abs(out[0] - out[1]).max() <= 1e-13 * np.abs(out[1]).max()


def test_patch_test_affine_displacement(tmp_path):
    """Constant strain: the interior vertex of a jittered box(2, 2, 2) feels no force."""
    s = setup(tmp_path, ["mass_tensor"], 'box(2, 2, 2, kind="tet")', 3)
    points, _ = box_cells(2, 2, 2, kind="tet")
    vid = vertex_of_point(s.gmap, points)
    rest = points + 0.1 * np.random.default_rng(3).uniform(-1, 1, points.shape)
    _init(s, rest, vid, "numba")
    a = np.array([[2e-3, 1e-3, 0.0], [-1e-3, 3e-3, 2e-3], [1e-3, 0.0, -2e-3]])
    f = _tensor_forces(s, "numba", vid, rest, rest + rest @ a.T + 0.5)
    inner = np.flatnonzero(np.all(np.isclose(points, 0.5), axis=1))
    assert inner.size == 1
    assert np.abs(f[inner]).max() <= 1e-12 * np.abs(f).max()


SPLIT = """gmap 3
use "std/mass_tensor"
use "std/topology3d"
param young = {E}, poisson = {NU}, dt = 1e-4
scene s {{
    mesh box(6, 2, 1, size=(0.6, 0.2, 0.1), kind="tet")
    init {{ rest_state; mass_tensor }}
    step {{
        force = vec3(0, 0, 0) * mass
        tensor_vertex_force
        tensor_edge_force
        integrate symplectic_euler
        apply tet_1to4 once
    }}
    run 1 steps
}}
"""


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_split_rebuilds_only_the_touched_tensors_as_from_scratch(tmp_path, backend,
                                                                   dirty_rerun):
    path = tmp_path / "split.rules"
    path.write_text(SPLIT.format(E=E, NU=NU))
    runner = Runner(setup_scene(path), RunOptions(backend=backend))
    volumes_before = runner.gmap.count_cells("volume")
    runner.run()
    g = runner.gmap
    assert runner.report.rules["tet_1to4"].applied == 1
    assert g.count_cells("volume") == volumes_before + 3
    # the init rule re-ran on the 4 tetrahedra of the split and on those around the cells
    # whose sums K_ii, K_ij are rebuilt whole, not on all
    rows = runner.report.rules["init:mass_tensor"].rows
    assert 4 < rows < (volumes_before + 3) * 2 // 3
    scratch = g.copy()
    for name in ("tensor_ii", "tensor_ij"):
        scratch.set_values(name, np.zeros_like(scratch.values(name)))
    item = next(i for i in runner.plan.init if i.name == "mass_tensor")
    assert item.kernel is not None
    item.kernel.run(scratch, runner.params)
    for name in ("tensor_ii", "tensor_ij"):
        want = np.asarray(scratch.values(name))
        got = np.asarray(g.values(name))
        assert np.abs(got - want).max() <= RTOL * np.abs(want).max(), name
    # and the scratch tensors are the new mesh's linear FEM: the 4 tetrahedra of the split
    # are in the sums (a check that the comparison is not between two empty arrays)
    assert np.abs(np.asarray(g.values("tensor_ii"))[-1]).max() > 0


SCENE = """gmap 3
use "std/mass_tensor"
param young = 5e4, poisson = 0.3, dt = 2e-4
scene beam {
    mesh box(4, 1, 1, size=(0.4, 0.1, 0.1), kind="tet")
    init { rest_state; mass_tensor }
    fix v.pos.x < 0.001
    step {
        force = vec3(gx, gy, gz) * mass
        tensor_vertex_force
        tensor_edge_force
        integrate symplectic_euler
    }
    run 20 steps every 10 -> "out/beam.pvd" write pos
}
"""


def test_a_scene_runs_with_numba(tmp_path, monkeypatch):
    path = tmp_path / "beam.rules"
    path.write_text(SCENE)
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(path), "--backend", "numba"]) == 0
    assert (tmp_path / "out" / "beam.pvd").is_file()
