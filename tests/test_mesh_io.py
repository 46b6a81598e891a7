"""Mesh I/O: meshio connectivity ↔ G-map, files, time series and every MeshError case."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import meshio
import numpy as np
import pytest
from gmrules.engine.errors import MeshError, MeshWarning
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh import load_mesh
from gmrules.engine.mesh import write as mesh_write
from gmrules.engine.mesh.build import (
    build_gmap,
    from_cells,
    from_meshio,
    read_mesh,
    signed_volume,
    template,
)
from gmrules.engine.mesh.generators import box_cells, grid_cells
from gmrules.engine.mesh.write import TimeSeriesWriter, to_meshio, write_mesh
from hypothesis import given, settings
from hypothesis import strategies as st

# Faces of each volume as vertex sets, typed from the VTK/meshio pictures (independent of
# the engine's templates, which also carry orientation).
VOLUME_FACES = {
    "tetra": [(0, 1, 2), (0, 1, 3), (1, 2, 3), (0, 2, 3)],
    "pyramid": [(0, 1, 2, 3), (0, 1, 4), (1, 2, 4), (2, 3, 4), (0, 3, 4)],
    "wedge": [(0, 1, 2), (3, 4, 5), (0, 1, 3, 4), (1, 2, 4, 5), (0, 2, 3, 5)],
    "hexahedron": [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 4, 5), (1, 2, 5, 6), (2, 3, 6, 7),
                   (0, 3, 4, 7)],
}
VOLUME_EDGES = {
    "tetra": [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)],
    "pyramid": [(0, 1), (1, 2), (2, 3), (0, 3), (0, 4), (1, 4), (2, 4), (3, 4)],
    "wedge": [(0, 1), (1, 2), (0, 2), (3, 4), (4, 5), (3, 5), (0, 3), (1, 4), (2, 5)],
    "hexahedron": [(0, 1), (1, 2), (2, 3), (0, 3), (4, 5), (5, 6), (6, 7), (4, 7), (0, 4),
                   (1, 5), (2, 6), (3, 7)],
}


def reference_counts(cells: list[tuple[str, np.ndarray]]) -> dict[str, int]:
    """Vertices, edges, faces, volumes and boundary darts from the connectivity alone."""
    used, edges, faces, n_top, dim = set(), [], [], 0, 2
    for t, c in cells:
        c = np.asarray(c)
        used.update(c.ravel().tolist())
        n_top += len(c)
        if t in VOLUME_FACES:
            dim = 3
            edges += [tuple(sorted(row[list(e)])) for row in c for e in VOLUME_EDGES[t]]
            faces += [tuple(sorted(row[list(f)])) for row in c for f in VOLUME_FACES[t]]
        else:
            k = c.shape[1]
            edges += [tuple(sorted((row[j], row[(j + 1) % k]))) for row in c for j in range(k)]
    uniq_e = set(edges)
    if dim == 2:
        once = [e for e in uniq_e if edges.count(e) == 1]
        return {"dim": 2, "V": len(used), "E": len(uniq_e), "F": n_top, "free": 2 * len(once)}
    uniq_f = set(faces)
    once = [f for f in uniq_f if faces.count(f) == 1]
    return {"dim": 3, "V": len(used), "E": len(uniq_e), "F": len(uniq_f), "C": n_top,
            "free": sum(2 * len(f) for f in once)}


def check_against_reference(points: np.ndarray, cells: list[tuple[str, np.ndarray]]) -> GMap:
    g = from_cells(points, cells)
    g.is_valid(raise_=True)
    ref = reference_counts(cells)
    n = g.n_cells()
    assert g.dim == ref["dim"]
    assert (n[0], n[1], n[2]) == (ref["V"], ref["E"], ref["F"])
    chi = ref["V"] - ref["E"] + ref["F"]
    if g.dim == 3:
        assert n[3] == ref["C"]
        chi -= ref["C"]
    assert g.euler_characteristic() == chi
    assert g.free_darts()[g.dim] == ref["free"]
    return g


def mixed_tri_quad() -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    points, cells = grid_cells(3, 3)
    q = cells["quad"]
    split = np.arange(len(q)) % 2 == 0
    tris = np.concatenate([q[split][:, [0, 1, 2]], q[split][:, [0, 2, 3]]])
    return points, [("triangle", tris), ("quad", q[~split])]


def hex_wedge() -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    points, cells = box_cells(2, 1, 1)
    h = cells["hexahedron"]
    c = h[1]
    wedges = np.array([c[[0, 1, 2, 4, 5, 6]], c[[0, 2, 3, 4, 6, 7]]])
    return points, [("hexahedron", h[:1]), ("wedge", wedges)]


def hex_pyramid_tet() -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    """Cube 0 a hexahedron; cube 1 coned to its centre: a pyramid on the shared face and
    two tetrahedra on each of its 5 other faces."""
    points, cells = box_cells(2, 1, 1)
    h = cells["hexahedron"]
    c = h[1]
    centre = len(points)
    points = np.vstack([points, points[c].mean(axis=0)])
    faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    pyr, tets = [], []
    for f in faces:
        q = c[list(f)]
        if set(q) == set(h[0][[1, 2, 5, 6]]):
            pyr.append([*q, centre])
        else:
            tets += [[q[0], q[1], q[2], centre], [q[0], q[2], q[3], centre]]
    return points, [("hexahedron", h[:1]), ("pyramid", np.array(pyr)), ("tetra", np.array(tets))]


def meshes() -> dict[str, tuple[np.ndarray, list[tuple[str, np.ndarray]]]]:
    out = {}
    for name, (p, c) in {"tri": grid_cells(3, 2, tri="alternate"), "quad": grid_cells(3, 2),
                         "cross": grid_cells(2, 2, tri="cross"),
                         "tet": box_cells(2, 2, 1, kind="tet"),
                         "tet5": box_cells(2, 1, 2, kind="tet", tets_per_hex=5),
                         "hex": box_cells(2, 2, 1)}.items():
        out[name] = (p, list(c.items()))
    out["tri+quad"] = mixed_tri_quad()
    out["hex+wedge"] = hex_wedge()
    out["hex+pyramid+tet"] = hex_pyramid_tet()
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [2, 0], [2.5, 0.5], [2, 1], [2.5, -1],
                    [3.5, -1], [4, 0], [3.5, 0.5]])
    out["quad+polygons"] = (pts, [("quad", np.array([[0, 1, 2, 3]])),
                                  ("polygon", np.array([[1, 4, 5, 6, 2]])),
                                  ("polygon", np.array([[5, 4, 7, 8, 9, 10]]))])
    return out


MESHES = meshes()


def test_templates_pair_every_edge() -> None:
    for t in ("tetra", "pyramid", "wedge", "hexahedron"):
        tpl = template(t)
        a2 = tpl.alphas[2]
        assert (a2 != np.arange(tpl.n_darts)).all() and (a2[a2] == np.arange(tpl.n_darts)).all()
        assert (tpl.vertex[a2] == tpl.vertex).all() and (tpl.other[a2] == tpl.other).all()


@pytest.mark.parametrize("name", list(MESHES))
def test_counts_match_connectivity(name: str) -> None:
    check_against_reference(*MESHES[name])


@settings(max_examples=15, deadline=None)
@given(st.integers(1, 5), st.integers(1, 5), st.data())
def test_random_diagonals(w: int, h: int, data: st.DataObject) -> None:
    points, cells = grid_cells(w, h)
    q = cells["quad"]
    right = np.array(data.draw(st.lists(st.booleans(), min_size=w * h, max_size=w * h)))
    tris = np.where(right[:, None, None],
                    np.stack([q[:, [0, 1, 2]], q[:, [0, 2, 3]]], axis=1),
                    np.stack([q[:, [0, 1, 3]], q[:, [1, 2, 3]]], axis=1)).reshape(-1, 3)
    g = check_against_reference(points, [("triangle", tris)])
    assert g.euler_characteristic() == 1
    assert_round_trip(points, [("triangle", tris)], to_meshio(g))


def _vertex_sets(points: np.ndarray, blocks, ref_points: np.ndarray) -> dict[str, list]:
    """Cells per type as sorted tuples of reference point indices (matched by position)."""
    lookup = {tuple(np.round(p, 9)): i for i, p in enumerate(ref_points)}
    back = np.array([lookup[tuple(np.round(p, 9))] for p in points], dtype=np.int64)
    out: dict[str, list] = {}
    for t, c in blocks:
        t = "polygon" if t.startswith("polygon") else t
        out.setdefault(t, []).extend(tuple(sorted(r)) for r in back[np.asarray(c)].tolist())
    return {t: sorted(v) for t, v in out.items()}


def assert_round_trip(points, cells, mesh: meshio.Mesh) -> None:
    ref = np.pad(np.asarray(points, float), ((0, 0), (0, 3 - np.shape(points)[1])))
    used = np.unique(np.concatenate([np.asarray(c).ravel() for _, c in cells]))
    assert len(mesh.points) == used.size
    got = _vertex_sets(mesh.points, [(c.type, c.data) for c in mesh.cells], ref)
    assert got == _vertex_sets(ref, cells, ref)
    for c in mesh.cells:  # volumes come back positively oriented
        if c.type in VOLUME_FACES:
            assert (signed_volume(mesh.points, c.data, c.type) > 0).all()


@pytest.mark.parametrize("name", list(MESHES))
def test_round_trip(name: str, tmp_path) -> None:
    points, cells = MESHES[name]
    g = from_cells(points, cells)
    assert_round_trip(points, cells, to_meshio(g))
    path = write_mesh(g, tmp_path / f"{name}.vtu")
    assert_round_trip(points, cells, meshio.read(path))
    g2 = read_mesh(path)
    g2.is_valid(raise_=True)
    assert g2.n_cells() == g.n_cells() and g2.free_darts() == g.free_darts()
    assert os.listdir(tmp_path) == [f"{name}.vtu"]  # no temporary file left


def test_round_trip_lines() -> None:
    points = np.array([[0, 0, 0], [1, 0, 0], [2, 1, 0], [5, 5, 5], [6, 5, 5]], float)
    cells = [("line", np.array([[0, 1], [2, 1], [3, 4]]))]
    g = from_cells(points, cells)
    g.is_valid(raise_=True)
    assert g.n_cells() == {0: 5, 1: 3} and g.n_components() == 2 and g.free_darts()[1] == 4
    m = to_meshio(g)
    got = _vertex_sets(m.points, [(c.type, c.data) for c in m.cells], points)
    assert got == {"line": [(0, 1), (1, 2), (3, 4)]}


def test_inverted_tets_are_accepted_and_written_positive() -> None:
    points, cells = box_cells(1, 1, 1, kind="tet")
    tets = cells["tetra"].copy()
    tets[::2] = tets[::2][:, [0, 2, 1, 3]]
    build = build_gmap(points, {"tetra": tets})
    assert build.inverted.tolist() == [0, 2, 4]
    assert_round_trip(points, [("tetra", tets)], to_meshio(build.gmap))


def test_data_round_trip(tmp_path) -> None:
    g = from_cells(*box_cells(2, 1, 1, kind="tet", tets_per_hex=5))
    pos = g.values("pos")
    g.add_embedding("temp", "float", "vertex", values=pos[:, 0] * 2)
    g.add_embedding("vel", "vec3", "vertex", values=pos[:, ::-1])
    g.add_embedding("k", "float", "volume", values=np.arange(g.count_cells("volume")) * 1.5)
    g.add_embedding("stress", "mat3", "volume", default=np.eye(3))
    path = write_mesh(g, tmp_path / "d.vtu", cell_data=["k"])
    m = meshio.read(path)
    assert set(m.point_data) == {"temp", "vel", "point_id"}  # the ids are always written
    assert set(m.cell_data) == {"k", "cell_id"}
    g2 = from_meshio(m)
    pos2 = g2.values("pos")
    order = np.lexsort(pos.T[::-1])
    order2 = np.lexsort(pos2.T[::-1])
    assert np.allclose(g2.values("temp")[order2], g.values("temp")[order])
    assert np.allclose(g2.values("vel")[order2], g.values("vel")[order])
    assert sorted(g2.values("k")) == sorted(g.values("k"))
    m = to_meshio(g)
    assert m.cell_data["stress"][0].shape == (g.count_cells("volume"), 9)
    with pytest.raises(MeshError) as info:
        to_meshio(g, point_data=["k"])
    assert info.value.reason == "unsupported"
    with pytest.raises(MeshError) as info:
        to_meshio(g, point_data=["nope"])
    assert info.value.reason == "spec"


def test_lower_dimension_cells_and_unused_points_are_dropped() -> None:
    points, cells = box_cells(1, 1, 1, kind="tet")
    points = np.vstack([points, [[9.0, 9.0, 9.0], [np.nan, 0, 0]]])  # unused, even NaN
    mesh = meshio.Mesh(points, [("vertex", np.array([[0]])), ("triangle", np.array([[0, 1, 2]])),
                                ("tetra", cells["tetra"]), ("line", np.array([[0, 8]]))],
                       point_data={"gmsh:dim_tags": np.zeros((10, 2), int),
                                   "t": np.arange(10.0)})
    with pytest.warns(MeshWarning, match="lower-dimensional cells are dropped"):
        build = build_gmap(mesh.points, mesh.cells)
    assert build.gmap.dim == 3 and build.gmap.count_cells("vertex") == 8
    assert sorted(build.vertex_point.tolist()) == list(range(8))
    assert build.cell_ids.tolist() == list(range(2, 8))
    with pytest.warns(MeshWarning, match="lower-dimensional cells are dropped"):
        g = from_meshio(mesh)
    assert set(g.embeddings) == {"pos", "point_id", "cell_id", "t"}
    assert np.allclose(g.values("t"), build.vertex_point)


def test_load_mesh(tmp_path) -> None:
    assert load_mesh("box:2x1x1:tet").count_cells("volume") == 12
    path = write_mesh(load_mesh("grid:2x2:tri"), tmp_path / "g.vtk")
    assert load_mesh(path).count_cells("face") == 8
    with pytest.raises(MeshError) as info:
        load_mesh("box:2x1:tet")
    assert info.value.reason == "spec"


# ------------------------------------------------------------------------- time series


def test_pvd_series_with_changing_topology(tmp_path) -> None:
    g1 = from_cells(*grid_cells(2, 2))
    g2 = from_cells(*grid_cells(3, 2, tri="right"))
    g1.add_embedding("u", "float", "vertex", default=1.0)
    with TimeSeriesWriter(tmp_path / "run.pvd") as w:
        for t, g in [(0.0, g1), (0.5, g2), (1.0, g1)]:
            w.write(t, g)
    frames = [str(tmp_path / f"run_{i:06d}.vtu") for i in range(3)]
    assert set(w.paths) == {*frames, str(tmp_path / "run.pvd")}
    sets = ET.parse(tmp_path / "run.pvd").getroot().findall("./Collection/DataSet")
    assert [float(s.get("timestep")) for s in sets] == [0.0, 0.5, 1.0]
    assert [s.get("file") for s in sets] == [os.path.basename(f) for f in frames]
    counts = [len(meshio.read(f).cells[0].data) for f in frames]
    assert counts == [4, 12, 4]
    assert "u" in meshio.read(frames[0]).point_data


def test_xdmf_series_with_changing_topology(tmp_path) -> None:
    meshes_ = [from_cells(*grid_cells(2, 2)), from_cells(*box_cells(1, 1, 2, kind="tet"))]
    w = TimeSeriesWriter(tmp_path / "run.xdmf")
    w.write(0.0, meshes_[0])
    w.write(0.25, meshes_[1])
    w.close()
    assert w.paths == [str(tmp_path / "run.xdmf")]
    grids = ET.parse(tmp_path / "run.xdmf").getroot().findall("./Domain/Grid/Grid")
    assert [float(g.find("Time").get("Value")) for g in grids] == [0.0, 0.25]
    for i, (grid, g) in enumerate(zip(grids, meshes_, strict=True)):  # each frame readable
        one = tmp_path / f"one{i}.xdmf"
        grid.remove(grid.find("Time"))
        one.write_text('<Xdmf Version="3.0"><Domain>' + ET.tostring(grid, encoding="unicode")
                       + "</Domain></Xdmf>")
        m = meshio.read(one)
        assert len(m.points) == g.count_cells("vertex")
        assert sum(len(c.data) for c in m.cells) == g.count_cells(("face", "volume")[g.dim - 2])


def _failing_write(filename, *args, **kwargs) -> None:
    with open(filename, "w") as f:
        f.write("<VTKFile trunc")
    raise OSError("disk full")


def test_pvd_frames_are_atomic(tmp_path, monkeypatch) -> None:
    g = from_cells(*grid_cells(2, 1))
    w = TimeSeriesWriter(tmp_path / "run.pvd")
    w.write(0.0, g)
    w.write(0.1, g)
    before = {p: Path(p).read_bytes() for p in w.paths}
    monkeypatch.setattr(mesh_write, "write_vtu", _failing_write)  # what writes .vtu frames
    with pytest.raises(MeshError) as info:
        w.write(0.2, g)
    assert info.value.reason == "io"
    monkeypatch.undo()
    assert sorted(os.listdir(tmp_path)) == ["run.pvd", "run_000000.vtu", "run_000001.vtu"]
    assert {p: Path(p).read_bytes() for p in before} == before
    w.write(0.2, g)  # the series goes on after the failure
    assert len(ET.parse(tmp_path / "run.pvd").getroot().findall("./Collection/DataSet")) == 3


def test_xdmf_frames_are_atomic(tmp_path, monkeypatch) -> None:
    g = from_cells(*grid_cells(2, 1))
    w = TimeSeriesWriter(tmp_path / "run.xdmf")
    w.write(0.0, g)
    before = (tmp_path / "run.xdmf").read_bytes()

    def no_replace(src, dst) -> None:
        raise OSError("crash before the rename")

    monkeypatch.setattr(mesh_write.os, "replace", no_replace)
    with pytest.raises(MeshError):
        w.write(0.1, g)
    monkeypatch.undo()
    assert os.listdir(tmp_path) == ["run.xdmf"]
    assert (tmp_path / "run.xdmf").read_bytes() == before
    w.write(0.1, g)
    assert len(ET.parse(tmp_path / "run.xdmf").getroot().findall("./Domain/Grid/Grid")) == 2


def test_single_file_xdmf_and_bad_series_path(tmp_path) -> None:
    path = write_mesh(from_cells(*box_cells(1, 1, 1)), tmp_path / "b.xdmf")
    assert len(meshio.read(path).cells[0].data) == 1
    with pytest.raises(MeshError) as info:
        TimeSeriesWriter(tmp_path / "run.vtu")
    assert info.value.reason == "unsupported"


# ---------------------------------------------------------------------------- errors


def _error(points, cells) -> MeshError:
    with pytest.raises(MeshError) as info:
        from_cells(np.asarray(points, dtype=float), cells)
    return info.value


TRI_PTS = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]
TET_PTS = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [0.2, 0.2, 2]]


def test_non_manifold_edge() -> None:
    e = _error(TRI_PTS, {"triangle": [[0, 1, 2], [1, 0, 3], [0, 1, 4]]})
    assert e.reason == "non-manifold" and sorted(e.cells) == [0, 1, 2]
    assert "(0, 1)" in str(e)


def test_non_manifold_face() -> None:
    e = _error(TET_PTS, {"tetra": [[0, 1, 2, 3], [0, 2, 1, 4], [0, 1, 2, 5]]})
    assert e.reason == "non-manifold" and sorted(e.cells) == [0, 1, 2]
    assert "(0, 1, 2)" in str(e)


def test_non_manifold_line_vertex() -> None:
    e = _error(TRI_PTS, {"line": [[0, 1], [0, 2], [0, 3]]})
    assert e.reason == "non-manifold" and sorted(e.cells) == [0, 1, 2]


@pytest.mark.parametrize(("points", "cells", "bad"), [
    (TRI_PTS, {"triangle": [[0, 1, 2], [0, 1, 1]]}, [1]),
    (TRI_PTS, {"quad": [[0, 1, 2, 0]]}, [0]),
    ([[0, 0], [1, 0], [2, 0], [0, 1]], {"triangle": [[0, 3, 1], [0, 1, 2]]}, [1]),
    (TET_PTS, {"tetra": [[0, 1, 2, 3], [0, 1, 2, 2]]}, [1]),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], {"tetra": [[0, 1, 2, 3]]}, [0]),
    ([[0, 0, 0], [0, 0, 0]], {"line": [[0, 1]]}, [0]),
    (TRI_PTS, {"triangle": [[0, 1, 7]]}, [0]),
])
def test_degenerate(points, cells, bad) -> None:
    e = _error(points, cells)
    assert e.reason == "degenerate" and e.cells.tolist() == bad


def test_nan_names_the_points() -> None:
    e = _error([[0, 0, 0], [1, np.nan, 0], [0, 1, np.inf]], {"triangle": [[0, 1, 2]]})
    assert e.reason == "nan" and e.cells.tolist() == [1, 2]


@pytest.mark.parametrize(("cells", "reason"), [
    ({"triangle6": [[0, 1, 2, 3, 4, 0]]}, "unsupported"),
    ({"polyhedron": [[0, 1, 2, 3]]}, "unsupported"),
    ({"vertex": [[0], [1]]}, "empty"),
    ({}, "empty"),
    ({"triangle": np.zeros((0, 3), int)}, "empty"),
])
def test_unsupported_and_empty(cells, reason) -> None:
    assert _error(TRI_PTS, cells).reason == reason


def test_unreadable_files(tmp_path) -> None:
    with pytest.raises(MeshError) as info:
        read_mesh(tmp_path / "missing.vtu")
    assert info.value.reason == "io"
    junk = tmp_path / "junk.vtu"
    junk.write_text("this is not a mesh")
    with pytest.raises(MeshError) as info:
        load_mesh(str(junk))
    assert info.value.reason == "io"


def test_single_file_xdmf_without_h5py_is_a_clear_error(tmp_path, monkeypatch) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "h5py" else real(name, *a))
    with pytest.raises(MeshError) as info:
        write_mesh(from_cells(*box_cells(1, 1, 1)), tmp_path / "b.xdmf")
    assert info.value.reason == "unsupported"
    assert "gmrules[xdmf]" in str(info.value)
    assert not (tmp_path / "b.xdmf").exists()
