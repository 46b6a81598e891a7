"""What output files hold: every orbit written (rules/outputs.py, engine/mesh/fields.py),
stable point and cell ids, ``--format``, ``gmrules.run_scene`` and the notebook views."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gmrules
import meshio
import numpy as np
import pytest
from gmrules.engine import grid
from gmrules.engine.errors import OutputError
from gmrules.engine.mesh import build_gmap
from gmrules.engine.mesh.fields import placed, settle_ids
from gmrules.engine.mesh.generators import grid_cells
from gmrules.engine.mesh.write import TimeSeriesWriter, to_meshio, write_mesh
from gmrules.engine.run import RunOptions
from gmrules.rules.outputs import output_place

#: edge lengths, each half-edge's end x sum, each corner's x, a face tag: each value is a
#: function of the geometry, so that a file is checked against its own points
FIELDS = """gmap 2
embedding pos : vec3 on vertex
embedding len : float on edge = 0
embedding side : float on <a0> = 0
embedding corner : float on <a1> = 0
embedding tag : int on face = 0

attribute edge_len(e: edge) { e.len = norm(e.a0.pos - e.pos) }
attribute side_x(h: <a0>) { h.side = h.pos.x + h.a0.pos.x }
attribute corner_x(c: <a1>) { c.corner = c.pos.x }
attribute face_tag(f: face) { f.tag = 7 }

scene fields {
    mesh grid(3, 2, tri="alternate")
    init { edge_len; side_x; corner_x; face_tag }
    run 1 steps every 1 -> "out/fields.pvd" write pos, len, side, corner, tag
}
"""


@pytest.fixture
def fields_scene(tmp_path: Path) -> Path:
    path = tmp_path / "fields.rules"
    path.write_text(FIELDS)
    return path


# ----------------------------------------------------------------------------- places


@pytest.mark.parametrize(("dim", "orbit", "place"), [
    (2, (1, 2), "point"), (2, (1,), "point"), (2, (2,), "point"), (2, (0, 1), "cell"),
    (2, (0, 2), "edge"), (2, (0,), "edge"), (2, (0, 1, 2), "cell"),
    (3, (1, 2, 3), "point"), (3, (1, 2), "point"), (3, (0, 2, 3), "edge"), (3, (0,), "edge"),
    (3, (0, 3), "edge"), (3, (0, 1, 2), "cell"), (3, (0, 1, 3), "cell"), (3, (0, 1), "cell"),
    (1, (1,), "point"), (1, (0,), "cell"), (1, (0, 1), "cell")])
def test_every_orbit_has_a_place(dim: int, orbit: tuple[int, ...], place: str) -> None:
    assert output_place(orbit, dim) == place


def test_an_a0_field_on_edges_is_the_dart_weighted_mean_of_its_sides() -> None:
    g = grid(3, 2)
    rng = np.random.default_rng(1)
    n = g.count_cells((0,))
    g.add_embedding("h", "float", (0,), values=rng.standard_normal(n))
    place, got = placed(g, "h")
    assert place == "edge"
    want = []
    for rep in g.one_dart_per_cell("edge"):  # the reference: every dart of the edge
        ds = g.darts_of_orbit(int(rep), "edge")
        want.append(np.mean([g.dart_values("h", int(d)) for d in ds]))
    np.testing.assert_allclose(got, want, rtol=1e-14)


# --------------------------------------------------------------------------- frames


def _run_fields(path: Path, **kw: object) -> Path:
    res = gmrules.run_scene(path, options=RunOptions(backend="numpy", **kw))
    return Path(res.report.outputs[0])


def test_edge_corner_and_face_fields_read_back_with_meshio(fields_scene: Path) -> None:
    _run_fields(fields_scene)
    m = meshio.read(fields_scene.parent / "out" / "fields_000001.vtu")
    assert [c.type for c in m.cells] == ["triangle", "line"]
    p = m.points
    lines = m.cells[1].data
    assert len(lines) == grid(3, 2, tri="alternate").count_cells("edge") == 23
    tri_len, line_len = m.cell_data["len"]
    np.testing.assert_allclose(line_len, np.linalg.norm(p[lines[:, 0]] - p[lines[:, 1]],
                                                        axis=1), rtol=1e-14)
    np.testing.assert_allclose(m.cell_data["side"][1], p[lines, 0].sum(axis=1), rtol=1e-14)
    assert np.isnan(tri_len).all() and np.isnan(m.cell_data["side"][0]).all()
    np.testing.assert_allclose(m.point_data["corner"], p[:, 0], rtol=1e-14)
    tags = m.cell_data["tag"]
    assert (tags[0] == 7).all() and np.isnan(tags[1]).all()
    np.testing.assert_array_equal(m.cell_data["cell_id"][0], np.arange(12))
    assert (m.cell_data["cell_id"][1] == -1).all()
    points, cells = grid_cells(3, 2, tri="alternate")  # the scene's mesh, in its order
    np.testing.assert_array_equal(p[:, :2], np.asarray(points)[:, :2])
    np.testing.assert_array_equal(m.cells[0].data, cells["triangle"])


def test_the_xdmf_series_holds_the_line_block(fields_scene: Path) -> None:
    out = _run_fields(fields_scene, format="xdmf")
    assert out.suffix == ".xdmf"
    with meshio.xdmf.TimeSeriesReader(str(out)) as r:
        points, cells = r.read_points_cells()
        _, pd, cd = r.read_data(r.num_steps - 1)
    assert [(c.type, len(c.data)) for c in cells] == [("triangle", 12), ("line", 23)]
    lines = cells[1].data
    np.testing.assert_allclose(cd["len"][1], np.linalg.norm(
        points[lines[:, 0]] - points[lines[:, 1]], axis=1), rtol=1e-12)
    np.testing.assert_array_equal(pd["point_id"], np.arange(12))


def test_a_format_other_than_xdmf_or_pvd_is_refused(fields_scene: Path) -> None:
    with pytest.raises(OutputError, match="xdmf and pvd"):
        _run_fields(fields_scene, format="vtk")
    out = subprocess.run([sys.executable, "-m", "gmrules.engine", "run", str(fields_scene),
                          "--format", "vtk"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "invalid choice: 'vtk'" in out.stderr


def test_a_single_xdmf_file_with_edge_data_is_a_clear_error(tmp_path: Path) -> None:
    pytest.importorskip("h5py")
    g = grid(2, 2)
    g.add_embedding("h", "float", (0,))
    from gmrules.engine.errors import MeshError
    with pytest.raises(MeshError, match="single-file XDMF"):
        write_mesh(g, tmp_path / "one.xdmf", data=["h"])
    write_mesh(g, tmp_path / "one.xdmf")  # without edge data it is written


def _cell_values(g, orbit: str, fn) -> np.ndarray:
    """``fn(points (k, 3))`` of each cell of ``orbit``, from the positions of its darts."""
    out = []
    for rep in g.one_dart_per_cell(orbit):
        ds = g.darts_of_orbit(int(rep), orbit)
        out.append(fn(np.unique(g.dart_values("pos", ds), axis=0)))
    return np.array(out)


def _area(p: np.ndarray) -> float:
    return 0.5 * float(np.linalg.norm(np.cross(p[1] - p[0], p[2] - p[0])))


def test_tetrahedra_edges_and_faces_read_back(tmp_path: Path) -> None:
    """3D: an edge field on lines, a face field as the mean of each tetrahedron's faces."""
    from gmrules.engine import box

    g = box(2, 1, 1, kind="tet")
    g.add_embedding("len", "float", "edge",
                    values=_cell_values(g, "edge", lambda p: np.linalg.norm(p[1] - p[0])))
    g.add_embedding("area", "float", "face", values=_cell_values(g, "face", _area))
    write_mesh(g, tmp_path / "t.vtu", point_data=[], cell_data=[], data=["len", "area"])
    m = meshio.read(tmp_path / "t.vtu")
    p = m.points
    tets, lines = m.cells_dict["tetra"], m.cells_dict["line"]
    assert len(lines) == g.count_cells("edge")
    np.testing.assert_allclose(m.cell_data_dict["len"]["line"],
                               np.linalg.norm(p[lines[:, 0]] - p[lines[:, 1]], axis=1),
                               rtol=1e-13)
    want = [np.mean([_area(p[t[list(f)]]) for f in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3))])
            for t in tets]
    np.testing.assert_allclose(m.cell_data_dict["area"]["tetra"], want, rtol=1e-13)
    assert np.isnan(m.cell_data_dict["area"]["line"]).all()


# ------------------------------------------------------------------------ stable ids


def test_a_mesh_is_written_in_the_input_order() -> None:
    points, cells = grid_cells(4, 3, tri="alternate")
    m = to_meshio(build_gmap(points, cells).gmap)
    np.testing.assert_array_equal(m.points[:, :2], np.asarray(points)[:, :2])
    np.testing.assert_array_equal(m.point_data["point_id"], np.arange(len(points)))
    np.testing.assert_array_equal(m.cells[0].data, cells["triangle"])


def test_a_file_mesh_with_shuffled_points_comes_back_in_its_own_order(tmp_path: Path) -> None:
    points, cells = grid_cells(5, 4)
    perm = np.random.default_rng(3).permutation(len(points))
    inv = np.argsort(perm)
    mine = meshio.Mesh(np.asarray(points)[perm], [("quad", inv[cells["quad"]])])
    meshio.write(tmp_path / "in.vtu", mine)
    from gmrules.engine.mesh import read_mesh

    g = read_mesh(tmp_path / "in.vtu")
    assert not np.array_equal(g.values("pos"), mine.points)  # the G-map's own order differs
    write_mesh(g, tmp_path / "out.vtu")
    back = meshio.read(tmp_path / "out.vtu")
    np.testing.assert_array_equal(back.points, mine.points)
    np.testing.assert_array_equal(back.cells_dict["quad"], mine.cells_dict["quad"])


def test_a_cut_keeps_old_ids_and_numbers_new_points_after_them() -> None:
    points, cells = grid_cells(4, 2)
    points = np.asarray(points)
    g = build_gmap(points, cells).gmap
    n = len(points)
    # unsew the faces along x = 0.5: the three points on the cut split in two
    pos = g.values("pos")
    for rep in g.one_dart_per_cell("edge"):
        a, b = g.dart_values("pos", int(rep)), g.dart_values("pos", g.alpha(int(rep), 0))
        if abs(a[0] - 0.5) < 1e-12 and abs(b[0] - 0.5) < 1e-12 and not g.is_free(int(rep), 2):
            g.unsew(int(rep), 2)
    assert g.count_cells("vertex") == n + 3 and pos.shape[0] == n
    m = to_meshio(g)
    ids = m.point_data["point_id"]
    np.testing.assert_array_equal(ids, np.arange(n + 3))  # written in id order
    np.testing.assert_array_equal(m.points[:n], np.c_[points[:, :2], np.zeros(n)])
    on_cut = np.flatnonzero(np.abs(points[:, 0] - 0.5) < 1e-12)
    np.testing.assert_array_equal(np.sort(m.points[n:, 1]), np.sort(points[on_cut, 1]))
    assert (m.points[n:, 0] == 0.5).all()
    again = to_meshio(g)  # settled ids stay
    np.testing.assert_array_equal(again.point_data["point_id"], ids)
    np.testing.assert_array_equal(again.points, m.points)


def test_a_torn_cloth_keeps_the_ids_of_its_points() -> None:
    """Tears by the batch rewriter (std/topology2d's unsew_faces): the point of id i < N is
    the input point i (its rest position, which a split copies, is that point's), and the
    points a split made are numbered from N, each at the rest position of an input point."""
    example = Path(__file__).resolve().parents[1] / "examples" / "tearing_cloth.rules"
    res = gmrules.run_scene(example, steps=200, write=False,
                            params={"n": 6, "tear_strain": 0.01},
                            options=RunOptions(backend="numpy"))
    assert res.report.rules["unsew_faces"].applied > 0
    x0, st = res.initial["points"], res.state
    n = len(x0)
    assert len(st["points"]) > n
    np.testing.assert_array_equal(st["point_id"], np.arange(len(st["points"])))
    np.testing.assert_array_equal(st["rest"][:n], x0)
    dist = np.linalg.norm(st["rest"][n:, None, :] - x0[None, :, :], axis=2)
    assert (dist.min(axis=1) == 0).all()
    np.testing.assert_array_equal(st["cell_id"], np.arange(len(st["cell_id"])))


def test_a_created_vertex_and_a_split_face_get_ids_after_the_input() -> None:
    """std/topology2d's split_edge_tri on one edge: its midpoint is a new point (id N),
    the triangle split in two keeps its id on one part and the other part is numbered N_f."""
    from gmrules.engine import apply_named

    points, cells = grid_cells(3, 2, tri="alternate")
    points = np.asarray(points)
    g = build_gmap(points, cells).gmap
    assert apply_named(g, "std/topology2d", "split_edge_tri", mode="once").applied == 1
    m = to_meshio(g)
    n, nf = len(points), len(cells["triangle"])
    np.testing.assert_array_equal(m.points[:n, :2], points[:, :2])
    np.testing.assert_array_equal(m.point_data["point_id"], np.arange(n + 1))
    ends = [set(t) - {n} for t in m.cells[0].data if n in t]  # triangles at the new point
    assert len(ends) == 2
    a, b = (ends[0] | ends[1]) - (ends[0] & ends[1])  # the split edge's ends (not the far one)
    np.testing.assert_allclose(m.points[n], (m.points[a] + m.points[b]) / 2, rtol=1e-15)
    np.testing.assert_array_equal(m.cell_data["cell_id"][0], np.arange(nf + 1))


def test_settle_ids_numbers_fresh_and_shared_ids_after_the_largest() -> None:
    g = grid(2, 1)
    g.set_values("point_id", np.array([0, 5, 5, -1, 2, 3]))
    settle_ids(g)
    np.testing.assert_array_equal(g.values("point_id"), [0, 5, 6, 7, 2, 3])


# ------------------------------------------------------------------------- the API


def test_run_scene_state_is_the_last_frame(fields_scene: Path) -> None:
    res = gmrules.run_scene(fields_scene, options=RunOptions(backend="numpy"))
    assert isinstance(res, gmrules.RunResult) and res.report.steps == 1
    m = meshio.read(fields_scene.parent / "out" / "fields_000001.vtu")
    st = res.state
    np.testing.assert_array_equal(st["points"], m.points)
    np.testing.assert_array_equal(st["cells"]["triangle"], m.cells_dict["triangle"])
    np.testing.assert_array_equal(st["edges"], m.cells_dict["line"])
    np.testing.assert_array_equal(st["len"], m.cell_data["len"][1])
    np.testing.assert_array_equal(st["tag"], m.cell_data["tag"][0])
    np.testing.assert_array_equal(st["corner"], m.point_data["corner"])
    np.testing.assert_array_equal(res.initial["points"], m.points)  # nothing moves


def test_run_scene_without_writing(fields_scene: Path) -> None:
    res = gmrules.run_scene(fields_scene, steps=2, write=False,
                            options=RunOptions(backend="numpy"))
    assert res.report.outputs == [] and not (fields_scene.parent / "out").exists()
    assert res.report.steps == 2 and res.state["points"].shape == (12, 3)


def test_notebook_views_hold_the_numbers(fields_scene: Path) -> None:
    g = grid(3, 2)
    text = g._repr_html_()
    for label, value in (("darts", 48), ("vertices", 12), ("edges", 17), ("faces", 6)):
        assert f"<td>{label}</td><td>{value}</td>" in text
    assert "<td>point_id</td><td>int</td><td>vertex</td><td>12</td>" in text
    res = gmrules.run_scene(fields_scene, write=False, options=RunOptions(backend="numpy"))
    html = res._repr_html_()
    assert "<td>init:edge_len</td><td>23</td><td>1</td>" in html
    assert "scene fields: 1 steps" in html


def test_a_small_gmap_shows_a_preview_with_matplotlib(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("matplotlib")
    import base64
    import re

    from gmrules.engine.gmap import html

    text = grid(3, 2)._repr_html_()
    png = base64.b64decode(re.search(r'base64,([^"]+)"', text).group(1))
    assert png.startswith(b"\x89PNG")
    monkeypatch.setattr(html, "PREVIEW_MAX_DARTS", 10)
    assert "<img" not in grid(3, 2)._repr_html_()


def test_the_run_path_imports_no_matplotlib_or_scipy() -> None:
    """``import gmrules`` imports neither; the modules added here import nothing of them
    beyond what the runner already does."""
    code = ("import sys, gmrules; bare = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('matplotlib', 'scipy')); import gmrules.engine.run.runner; "
            "before = set(sys.modules); gmrules.run_scene; import gmrules.engine.gmap.html; "
            "import gmrules.engine.mesh.fields; "
            "new = sorted(m for m in set(sys.modules) - before if m.split('.')[0] in "
            "('matplotlib', 'scipy')); print(bare, new)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.stdout.strip() == "[] []", out.stderr


def test_time_series_writer_takes_any_orbit(tmp_path: Path) -> None:
    g = grid(2, 2)
    g.add_embedding("c", "float", (1,), values=np.arange(g.count_cells((1,)), dtype=float))
    with TimeSeriesWriter(tmp_path / "s.pvd") as w:
        frame = w.write(0.0, g, point_data=[], cell_data=[], data=["c"])
    m = meshio.read(frame)
    assert m.point_data["c"].shape == (9,) and [c.type for c in m.cells] == ["quad"]
