"""Jerboa's JBA G-maps: reading the hand-written files of tests/data/jerboa, writing them,
``gmrules convert`` both ways, and JBA meshes in the commands that take a mesh."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import meshio
import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.errors import MeshError, MeshWarning
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh import load_mesh, read_jba, write_jba
from gmrules.engine.mesh.build import signed_volume
from gmrules.engine.mesh.jba import jba_text, parse_jba

DATA = Path(__file__).parent / "data" / "jerboa"


def _vertex_set(g) -> set[tuple[float, ...]]:
    return {tuple(p) for p in g.values("pos").tolist()}


def test_triangle_ids_are_mapped_in_file_order_and_unknown_types_are_skipped() -> None:
    with pytest.warns(MeshWarning, match=r"skipped: shade \(java\.awt\.Color\)"):
        g = read_jba(DATA / "triangle.jba")
    assert g.dim == 2 and g.n_darts == 6 and g.is_valid()
    assert g.n_cells() == {0: 3, 1: 3, 2: 1}
    # the file's dart 100 is dart 0, 101 is 1...: 100 -a0- 101, 100 -a1- 105
    assert g.alphas[:, 0].tolist() == [1, 5, 0]
    assert g.dart_values("pos", [0, 1, 3]).tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    assert set(g.embeddings) == {"pos", "face"}
    assert g.embeddings["face"].type == "int" and g.embeddings["face"].orbit == (0, 1)
    assert g.values("face").tolist() == [7]


def test_square_of_two_triangles_has_its_values_on_vertices() -> None:
    g = read_jba(DATA / "square.jba")
    assert g.n_cells() == {0: 4, 1: 5, 2: 2}
    assert g.free_darts() == {0: 0, 1: 0, 2: 8}  # 4 boundary edges, 2 darts each
    assert g.euler_characteristic() == 1
    # <a1,a2> is the vertex of a 2-G-map: mass is a vertex embedding
    assert g.embeddings["mass"].orbit == g.orbit_type("vertex")
    assert g.dart_values("mass", [0, 1, 3, 9]).tolist() == [0.25, 0.5, 0.75, 1.0]
    assert g.dart_values("pos", [6, 7]).tolist() == [[0, 0, 0], [1, 1, 0]]


def test_tetrahedron_point_embedding_becomes_pos() -> None:
    g = load_mesh(DATA / "tetrahedron.jba")
    assert g.dim == 3 and g.n_cells() == {0: 4, 1: 6, 2: 4, 3: 1}
    assert set(g.embeddings) == {"pos"}
    assert _vertex_set(g) == {(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)}
    from gmrules.engine.mesh.write import to_meshio

    mesh = to_meshio(g)
    (block,) = mesh.cells
    assert block.type == "tetra"
    # volume 1/6, positively oriented as the meshio writer orients tetrahedra
    assert signed_volume(mesh.points, block.data, "tetra") == pytest.approx([1 / 6])


def test_a_per_dart_boolean_and_a_face_vector_are_kept() -> None:
    text = (DATA / "triangle.jba").read_text()
    text = text.replace("nbebd 3", "nbebd 5").replace(
        "ebdid 2 shade", "ebdid 3 orient <> java.lang.Boolean\n"
        "ebdid 4 normal <a0, a1> tests.Normal3\nebdid 2 shade")
    text += "orient 6\n" + "".join(f"{d} \n{'true' if d % 2 else 'FALSE'}\n"
                                    for d in range(100, 106))
    text += "normal 1\n100 101 102 103 104 105 \n0.0 0.0 1.0\n"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        g = parse_jba(text, "t.jba")
    assert g.embeddings["orient"].orbit == () and g.embeddings["orient"].type == "bool"
    assert g.dart_values("orient", np.arange(6)).tolist() == [False, True] * 3
    assert g.embeddings["normal"].orbit == g.orbit_type("face")
    assert g.values("normal").tolist() == [[0, 0, 1]]


def test_an_open_map_converts_to_jba_but_not_to_cells(tmp_path: Path, capsys) -> None:
    src = tmp_path / "open.jba"
    src.write_text("Jerboa JBA Generic Format\nversion 1\nname x\ndimension 2\nnbebd 1\n"
                   "ebdid 0 pos <a1, a2> Vec3\n2 0\n0 1 0 0\n1 0 1 1\n"
                   "pos 2\n0 \n0 0 0\n1 \n1 0 0\n")
    code, out, _ = _cli(capsys, "info", src)
    assert code == 0 and "free darts: a0=0, a1=2, a2=2" in out
    code, _, err = _cli(capsys, "convert", src, tmp_path / "open.vtu")
    assert code == 1 and err.startswith("gmrules: error: ")
    assert not (tmp_path / "open.vtu").exists()


def test_pos_on_a1_a2_of_a_3_map_with_free_a3_is_the_vertex() -> None:
    text = (DATA / "tetrahedron.jba").read_text().replace("<a1, a2, a3>", "<a1, a2>")
    g = parse_jba(text, "t.jba")
    assert g.embeddings["pos"].orbit == (1, 2, 3)
    assert g.count_cells("vertex") == 4


def _pos_on_a1_a2(g: GMap, shift: float = 0.0) -> str:
    """The JBA text of a 3-G-map whose positions are written on <a1,a2> (one value per
    vertex-in-volume), the first such orbit moved by ``shift`` in x."""
    h = g.copy()
    per_dart = g.dart_values("pos", np.arange(g.size))
    sub = h.cell_index((1, 2))
    values = per_dart[sub.reps].copy()
    values[0, 0] += shift
    del h.embeddings["pos"]
    h.add_embedding("pos", "vec3", (1, 2), values=values)
    return jba_text(h)


def test_pos_on_a1_a2_of_sewn_volumes_is_kept_on_vertices_when_it_agrees() -> None:
    g = load_mesh("box:2x1x1:tet")
    assert g.count_cells((1, 2)) > g.count_cells("vertex")  # the volumes are sewn
    h = parse_jba(_pos_on_a1_a2(g))
    assert h.embeddings["pos"].orbit == (1, 2, 3)
    np.testing.assert_array_equal(h.dart_values("pos", h.darts()),
                                  g.dart_values("pos", g.darts()))
    with pytest.raises(MeshError, match=r"differs between the darts of one vertex"):
        parse_jba(_pos_on_a1_a2(g, shift=0.5), "moved.jba")


def test_written_text_reads_back_to_the_same_map() -> None:
    g = load_mesh("grid:3x2:tri")
    g.add_embedding("flag", "bool", "face", values=np.arange(12) % 2 == 0)
    g.add_embedding("k", "float", "edge", values=np.linspace(0.1, 2.9, g.count_cells("edge")))
    g.add_embedding("m", "mat3", "face", default=np.eye(3))
    h = parse_jba(jba_text(g))
    np.testing.assert_array_equal(h.alphas, g.alphas)
    for name in ("pos", "flag", "k", "m"):
        assert h.embeddings[name].orbit == g.embeddings[name].orbit
        np.testing.assert_array_equal(h.dart_values(name, h.darts()),
                                      g.dart_values(name, g.darts()))


def test_dead_darts_are_left_out_and_the_rest_renumbered() -> None:
    from gmrules.engine.mesh import from_cells
    from gmrules.engine.rewrite.apply import apply_named

    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 0, 0], [6, 0, 0], [5, 1, 0]], float)
    g = from_cells(points, {"triangle": [[0, 1, 2], [3, 4, 5]]})

    apply_named(g, "std/topology2d", "remove_face", mode="once")  # a free face: no a2 at all
    assert g.n_darts < g.size
    h = parse_jba(jba_text(g))
    assert h.n_darts == g.n_darts and h.size == g.n_darts and h.is_valid()
    assert h.n_cells() == g.n_cells() == {0: 3, 1: 3, 2: 1}
    assert _vertex_set(h) == _vertex_set(g)
    empty = GMap(2)
    empty.add_embedding("pos", "vec3", "vertex")
    assert parse_jba(jba_text(empty)).n_darts == 0  # an empty map too


def _cli(capsys, *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_convert_meshio_to_jba_and_back(tmp_path: Path, capsys) -> None:
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    src = tmp_path / "quad.vtu"
    meshio.write(src, meshio.Mesh(points, [("quad", [[0, 1, 2, 3]])],
                                  point_data={"T": np.array([1.0, 2.0, 3.0, 4.0])}))
    code, out, err = _cli(capsys, "convert", src, tmp_path / "quad.jba")
    assert code == 0, err
    assert "quad.jba: 2-G-map, #Darts=8, #0-cells=4, #1-cells=4, #2-cells=1" in out
    g = read_jba(tmp_path / "quad.jba")
    assert g.embeddings["T"].orbit == g.orbit_type("vertex")
    by_point = {tuple(p): t for p, t in zip(g.values("pos").tolist(), g.values("T"), strict=True)}
    assert by_point == {(0, 0, 0): 1.0, (1, 0, 0): 2.0, (1, 1, 0): 3.0, (0, 1, 0): 4.0}
    code, _, err = _cli(capsys, "convert", tmp_path / "quad.jba", tmp_path / "back.vtu")
    assert code == 0, err
    back = meshio.read(tmp_path / "back.vtu")
    (block,) = back.cells
    assert block.type == "quad"
    order = [tuple(p) for p in back.points[block.data[0]].tolist()]
    start = order.index((0.0, 0.0, 0.0))  # the same cycle, possibly turned the other way
    cycle = order[start:] + order[:start]
    assert cycle in ([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)],
                     [(0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)])
    got = {tuple(p): t for p, t in zip(back.points.tolist(), back.point_data["T"], strict=True)}
    assert got == by_point


def test_convert_jba_to_meshio_and_back_keeps_the_map(tmp_path: Path, capsys) -> None:
    code, _, err = _cli(capsys, "convert", DATA / "square.jba", tmp_path / "sq.vtu")
    assert code == 0, err
    mesh = meshio.read(tmp_path / "sq.vtu")
    assert [(b.type, len(b.data)) for b in mesh.cells] == [("triangle", 2)]
    assert sorted(mesh.point_data["mass"].tolist()) == [0.25, 0.5, 0.75, 1.0]
    code, _, err = _cli(capsys, "convert", tmp_path / "sq.vtu", tmp_path / "sq.jba")
    assert code == 0, err
    a, b = read_jba(DATA / "square.jba"), read_jba(tmp_path / "sq.jba")
    assert a.n_cells() == b.n_cells() and a.free_darts() == b.free_darts()
    assert _vertex_set(a) == _vertex_set(b)


def test_convert_warns_about_embeddings_meshio_cannot_hold(tmp_path: Path, capsys) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MeshWarning)
        code, _, err = _cli(capsys, "convert", DATA / "triangle.jba", tmp_path / "t.vtu")
    assert code == 0
    assert "gmrules: warning:" in err and "skipped: shade" in err
    assert "not written: face" not in err  # face is the top cell of a 2-G-map: cell data
    mesh = meshio.read(tmp_path / "t.vtu")
    assert mesh.cell_data["face"][0].tolist() == [7]


def test_info_and_apply_take_a_jba_mesh(tmp_path: Path, capsys) -> None:
    code, out, _ = _cli(capsys, "info", "--json", DATA / "square.jba")
    assert code == 0
    assert json.loads(out)["cells"] == {"0": 4, "1": 5, "2": 2}
    out_file = tmp_path / "split.jba"
    code, _, err = _cli(capsys, "apply", "std/topology2d", "split_edge", DATA / "square.jba",
                        "-o", out_file)
    assert code == 0, err
    g = read_jba(out_file)
    assert g.n_cells() == {0: 9, 1: 10, 2: 2}  # every edge split once
    code, _, err = _cli(capsys, "apply", "std/topology2d", "split_edge", DATA / "square.jba",
                        "-o", out_file)
    assert code == 0, err  # a JBA file gmrules wrote may be replaced


def test_a_scene_reads_a_jba_mesh(tmp_path: Path) -> None:
    from gmrules.engine.run.scene import setup_scene

    (tmp_path / "sq.jba").write_text((DATA / "square.jba").read_text())
    (tmp_path / "s.rules").write_text('gmap 2\nuse "std/base"\n'
                                      'scene s {\n    mesh "sq.jba"\n    run 1 steps\n}\n')
    setup = setup_scene(tmp_path / "s.rules")
    assert setup.gmap.n_cells() == {0: 4, 1: 5, 2: 2}


def test_write_jba_refuses_a_foreign_file(tmp_path: Path) -> None:
    from gmrules.engine.errors import OutputError

    target = tmp_path / "mine.jba"
    target.write_text("not written by this program\n")
    with pytest.raises(OutputError, match="not a file gmrules wrote"):
        write_jba(load_mesh("grid:1x1"), target)
