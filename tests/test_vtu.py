"""The VTU writer of frames (engine/mesh/vtu.py): meshio reads back what it writes, equal to
what meshio's own writer gives, for every cell type and data type gmrules writes."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import pytest
from gmrules.engine.mesh.build import from_cells
from gmrules.engine.mesh.files import MARK, written_by_gmrules
from gmrules.engine.mesh.generators import box_cells, grid_cells
from gmrules.engine.mesh.vtu import write_vtu
from gmrules.engine.mesh.write import to_meshio


def _same(a: meshio.Mesh, b: meshio.Mesh) -> None:
    np.testing.assert_array_equal(a.points, b.points)
    assert [c.type for c in a.cells] == [c.type for c in b.cells]
    for x, y in zip(a.cells, b.cells, strict=True):
        np.testing.assert_array_equal(x.data, y.data)
    assert sorted(a.point_data) == sorted(b.point_data)
    for k in a.point_data:
        np.testing.assert_array_equal(a.point_data[k], b.point_data[k])
    assert sorted(a.cell_data) == sorted(b.cell_data)
    for k in a.cell_data:
        for x, y in zip(a.cell_data[k], b.cell_data[k], strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("cells", [
    grid_cells(3, 2, tri="alternate"), grid_cells(4, 3), box_cells(2, 2, 1, kind="tet"),
    box_cells(2, 1, 2), box_cells(1, 1, 1, kind="tet", tets_per_hex=5)])
def test_meshio_reads_what_meshio_writes(cells, tmp_path: Path) -> None:
    g = from_cells(*cells)
    rng = np.random.default_rng(0)
    n = g.cell_index(g.orbit_type("vertex")).count
    top = g.orbit_type({2: "face", 3: "volume"}[g.dim])
    m = g.cell_index(top).count
    g.add_embedding("vel", "vec3", g.orbit_type("vertex"))
    g.set_values("vel", rng.normal(size=(n, 3)))
    g.add_embedding("mass", "float", g.orbit_type("vertex"))
    g.set_values("mass", rng.uniform(size=n))
    g.add_embedding("fixed", "bool", g.orbit_type("vertex"))
    g.set_values("fixed", rng.uniform(size=n) > 0.5)
    g.add_embedding("stress", "mat3", top)
    g.set_values("stress", rng.normal(size=(m, 3, 3)))
    g.add_embedding("id", "int", top)
    g.set_values("id", np.arange(m) * 7 - 3)
    mesh = to_meshio(g)
    write_vtu(str(tmp_path / "ours.vtu"), mesh)
    meshio.vtu.write(str(tmp_path / "theirs.vtu"), to_meshio(g))
    ours, theirs = meshio.read(tmp_path / "ours.vtu"), meshio.read(tmp_path / "theirs.vtu")
    _same(ours, theirs)
    in_order = np.argsort(g.values("point_id"))  # points are written in id order
    np.testing.assert_array_equal(ours.point_data["vel"], g.values("vel")[in_order])


def test_arrays_over_one_block_and_the_mark(tmp_path: Path) -> None:
    """Arrays longer than a compressed block (32 KiB) are split as VTK expects; the file says
    gmrules wrote it, so a later run may replace it."""
    points, cells = grid_cells(60, 60, tri="alternate")  # 3721 points: 89 KiB of floats
    mesh = meshio.Mesh(points, list(cells.items()),
                       point_data={"x": np.random.default_rng(1).normal(size=len(points))})
    path = tmp_path / "big.vtu"
    write_vtu(str(path), mesh)
    back = meshio.read(path)
    np.testing.assert_array_equal(back.points, points)
    np.testing.assert_array_equal(back.point_data["x"], mesh.point_data["x"])
    assert MARK in path.read_text()[:200] and written_by_gmrules(str(path))


def test_a_cell_type_it_does_not_write_is_an_error(tmp_path: Path) -> None:
    mesh = meshio.Mesh(np.zeros((3, 3)), [("vertex", np.array([[0], [1], [2]]))])
    with pytest.raises(ValueError, match="cell type 'vertex'"):
        write_vtu(str(tmp_path / "v.vtu"), mesh)
    mesh = meshio.Mesh(np.zeros((3, 3)), [("triangle", np.array([[0, 1, 2]]))],
                       point_data={"c": np.zeros(3, dtype=np.complex128)})
    with pytest.raises(ValueError, match="'c' of type complex128"):
        write_vtu(str(tmp_path / "c.vtu"), mesh)


def test_frames_between_rewrites_reuse_the_topology_and_stay_exact(tmp_path: Path) -> None:
    """The cells of a surface and the encoded topology arrays are kept from one frame to the
    next while the topology and the ids stay the same: frames with moved points, then after
    an unsew, read back exactly as meshio reads what it writes itself."""
    from gmrules.engine.mesh import vtu
    from gmrules.engine.mesh import write as write_mod

    g = from_cells(*grid_cells(3, 2, tri="alternate"))
    vertex = g.orbit_type("vertex")
    g.add_embedding("vel", "vec3", vertex)
    frames = []
    for k in range(3):
        if k == 2:  # a rewrite between two frames: unsew one inner edge
            inner = np.flatnonzero(g.alphas[2] != np.arange(g.alphas.shape[1]))[0]
            g.unsew(int(inner), 2)
        pos = g.values("pos").copy()
        pos[:, 2] = 0.1 * k
        g.set_values("pos", pos)
        g.set_values("vel", np.full((g.count_cells("vertex"), 3), float(k)))
        mine = tmp_path / f"mine{k}.vtu"
        write_vtu(str(mine), to_meshio(g))
        frames.append((mine, tmp_path / f"ref{k}.vtu"))
        write_mod._CELLS.clear()
        vtu._KEPT.clear()
        meshio.write(frames[-1][1], to_meshio(g), binary=True)
    assert len(meshio.read(frames[2][0]).points) > len(meshio.read(frames[1][0]).points)
    for mine, ref in frames:
        _same(meshio.read(mine), meshio.read(ref))
