"""``gmrules render`` and ``gmrules run --preview``: pictures of frames without ParaView.

The last frame of every shipped example is drawn (each example run for 5 steps) and the PNG
checked for its size and for not being blank; a GIF is read back and its frames counted;
the rope (a 1D mesh) is drawn as segments.  The geometry under the picture (boundary faces
of volumes, open edges, field values) is checked against counts and values worked out by
hand.  Bad inputs give ``gmrules: error:`` lines.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.mesh.series import frames_slice, series_frames
from gmrules.engine.mesh.surface import boundary_faces, field_on, open_edges, surface_of
from gmrules.engine.study.render import auto_view

pytest.importorskip("matplotlib")
from PIL import Image  # matplotlib brings Pillow

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCENES = sorted(EXAMPLES.glob("*.rules"))

MIN_STD = 20.0
"""A drawn picture's grey levels (0-255) spread more than this; a blank one has 0."""

MIN_COLOURED = 500
"""At least this many pixels of the plot (the left 3/4 of the picture: not the colour bar)
are coloured (saturation over 0.15): the mesh; axes and text are grey."""


def _run(scene: Path, out: Path, *extra: str) -> Path:
    code = main(["run", str(scene), "--out", str(out), *extra])
    assert code == 0
    (series,) = sorted(out.rglob("*.pvd"))
    return series


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every example run for 5 steps (numpy: nothing to compile): name -> its .pvd series."""
    return {s.stem: _run(s, tmp_path_factory.mktemp(s.stem), "--steps", "5", "--backend",
                         "numpy") for s in SCENES}


@pytest.fixture(scope="module")
def rope(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The rope for 60 steps: frames at steps 0, 20, 40, 60."""
    return _run(EXAMPLES / "rope.rules", tmp_path_factory.mktemp("rope60"), "--steps", "60",
                "--backend", "numpy")


def _pixels(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.float64)


def _assert_drawn(path: Path, size: tuple[int, int]) -> None:
    rgb = _pixels(path)
    assert (rgb.shape[1], rgb.shape[0]) == size
    assert rgb.mean(axis=2).std() > MIN_STD
    plot = rgb[:, : int(0.75 * rgb.shape[1])]
    top, low = plot.max(axis=2), plot.min(axis=2)
    saturation = (top - low) / np.maximum(top, 1.0)
    assert (saturation > 0.15).sum() > MIN_COLOURED


@pytest.mark.parametrize("scene", [s.stem for s in SCENES])
def test_every_example_last_frame_is_drawn(scene: str, runs: dict[str, Path], tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / f"{scene}.png"
    assert main(["render", str(runs[scene]), "-o", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    _assert_drawn(out, (800, 600))


def test_default_output_beside_the_series_and_views(runs: dict[str, Path],
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    series = runs["hex_beam"]
    assert main(["render", str(series)]) == 0
    _assert_drawn(series.with_suffix(".png"), (800, 600))
    for view in ("iso", "x", "y", "z"):  # the same file again: gmrules wrote it
        assert main(["render", str(series), "--view", view, "--width", "300",
                     "--color", "none"]) == 0
        _assert_drawn(series.with_suffix(".png"), (300, 225))


def test_a_lone_vtu_frame_is_drawn(runs: dict[str, Path], tmp_path: Path) -> None:
    """A frame given on its own has no time: the title is its name; the default picture
    goes beside it."""
    (frame,) = sorted(runs["jelly"].parent.glob("jelly_*.vtu"))[-1:]
    assert series_frames(frame)[0].t is None
    assert main(["render", str(frame), "--view", "x"]) == 0
    _assert_drawn(frame.with_suffix(".png"), (800, 600))


def test_a_gif_holds_the_selected_frames(rope: Path, tmp_path: Path) -> None:
    out = tmp_path / "rope.gif"
    assert main(["render", str(rope), "-o", str(out)]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 4 and im.size == (480, 360)
        shots = []
        for i in range(4):
            im.seek(i)
            shots.append(np.asarray(im.convert("RGB"), dtype=np.float64))
    for a, b in itertools.pairwise(shots):  # the rope swings: each frame differs
        assert np.abs(a - b).sum(axis=2).astype(bool).mean() > 0.002
    assert main(["render", str(rope), "-o", str(out), "--frames", "::2"]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 2
        im.seek(1)
        assert np.asarray(im.convert("L")).std() > MIN_STD


def test_the_rope_is_drawn_as_segments(rope: Path, tmp_path: Path) -> None:
    frames = series_frames(rope)
    assert [f.t for f in frames] == pytest.approx([0.0, 0.01, 0.02, 0.03])
    mesh = meshio.read(frames[-1].path)
    s = surface_of(mesh)
    assert s.lines.shape == (20, 2) and len(s.faces) == 0  # polyline(20): 20 segments
    _, on_lines = field_on(mesh, s, "vel")
    speed = np.linalg.norm(mesh.point_data["vel"], axis=1)
    np.testing.assert_allclose(on_lines, 0.5 * (speed[s.lines[:, 0]] + speed[s.lines[:, 1]]),
                               rtol=1e-12)
    out = tmp_path / "rope.png"
    assert main(["render", str(rope), "-o", str(out), "--frames", "2"]) == 0
    _assert_drawn(out, (800, 600))


def test_boundary_faces_of_a_box_of_hexahedra_and_of_tetrahedra() -> None:
    """An nx × ny × nz box has 2(nx ny + ny nz + nz nx) outer squares: that many quads for
    hexahedra, twice as many triangles for tetrahedra; a closed surface has no open edge."""
    from gmrules.engine.mesh.generators import box
    from gmrules.engine.mesh.write import to_meshio

    nx, ny, nz = 3, 2, 2
    squares = 2 * (nx * ny + ny * nz + nz * nx)
    for kind, faces_per_square in (("hex", 1), ("tet", 2)):
        mesh = to_meshio(box(nx, ny, nz, size=(3, 2, 2), kind=kind))
        s = surface_of(mesh)
        assert len(s.faces) == squares * faces_per_square, kind
        assert len(s.edges) == 0
        outer = mesh.points[s.faces].reshape(-1, 3)  # every corner on the box's boundary
        on_side = np.isclose(outer, 0) | np.isclose(outer, [3, 2, 2])
        assert on_side.any(axis=1).all(), kind


def test_boundary_faces_of_two_hexahedra_sharing_a_face() -> None:
    cube = np.array([0, 1, 2, 3, 4, 5, 6, 7])
    cells = np.stack([cube, cube + 4])  # the second sits on the first's top face 4..7
    faces, owner = boundary_faces(cells, "hexahedron")
    assert len(faces) == 10  # 12 faces, the shared one twice
    assert sorted(np.bincount(owner).tolist()) == [5, 5]
    assert not any(set(f) == {4, 5, 6, 7} for f in faces.tolist())


def test_open_edges_are_the_outline_and_the_tears() -> None:
    """A W × H grid of quads has 2(W + H) outline edges; in a 2 × 1 grid, cutting the inner
    edge (quad 1 gets its own copies of the two vertices) makes all 8 edges open."""
    w, h = 3, 2
    ids = np.arange((w + 1) * (h + 1)).reshape(h + 1, w + 1)
    quads = np.stack([ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:], ids[1:, :-1]],
                     axis=-1).reshape(-1, 4)
    assert len(open_edges(quads, np.full(len(quads), 4))) == 2 * (w + h)
    two = np.array([[0, 1, 4, 3], [1, 2, 5, 4]])
    assert len(open_edges(two, np.array([4, 4]))) == 6
    cut = np.array([[0, 1, 4, 3], [6, 2, 5, 7]])
    assert len(open_edges(cut, np.array([4, 4]))) == 8
    tri_quad = np.array([[0, 1, 2, 2], [1, 3, 4, 2]])  # a padded triangle beside a quad
    assert len(open_edges(tri_quad, np.array([3, 4]))) == 5


def test_field_values_point_mean_vector_norm_and_cell_data() -> None:
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    cells = [("triangle", np.array([[0, 1, 2], [1, 3, 2]]))]
    vel = np.array([[3, 4, 0], [0, 0, 1], [0, 2, 0], [6, 8, 0]], dtype=float)  # |v| 5 1 2 10
    mesh = meshio.Mesh(points, cells, point_data={"vel": vel, "T": np.array([1., 2, 3, 4])},
                       cell_data={"strain": [np.array([0.25, 0.5])]})
    s = surface_of(mesh)
    np.testing.assert_allclose(field_on(mesh, s, "vel")[0], [8 / 3, 13 / 3])
    np.testing.assert_allclose(field_on(mesh, s, "T")[0], [2.0, 3.0])
    np.testing.assert_allclose(field_on(mesh, s, "strain")[0], [0.25, 0.5])
    assert auto_view(points) == "z" and auto_view(points[:, [2, 0, 1]]) == "x"


def test_frames_slice() -> None:
    assert frames_slice("::2") == slice(None, None, 2)
    assert frames_slice("1:5") == slice(1, 5)
    assert frames_slice("-1") == slice(-1, None)
    assert frames_slice("3") == slice(3, 4)
    for bad in ("a:b", "1:2:3:4", "::0", "", "1.5"):
        with pytest.raises(ValueError):
            frames_slice(bad)


def _error(capsys: pytest.CaptureFixture[str], argv: list[str], code: int = 1) -> str:
    assert main(argv) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def test_bad_inputs_give_clear_errors(runs: dict[str, Path], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    series = str(runs["tearing_cloth"])
    missing = str(tmp_path / "nothing.pvd")
    err = _error(capsys, ["render", missing])
    assert err.startswith("gmrules: error:") and "nothing.pvd" in err
    err = _error(capsys, ["render", series, "--color", "heat", "-o", str(tmp_path / "a.png")])
    assert "no field 'heat'" in err and "vel" in err
    err = _error(capsys, ["render", series, "--frames", "1:2:3:4"], code=2)
    assert "--frames" in err and "a:b:k" in err
    err = _error(capsys, ["render", series, "--frames", "50:", "-o", str(tmp_path / "a.png")])
    assert "selects no frame" in err
    err = _error(capsys, ["render", series, "-o", str(tmp_path / "a.jpg")])
    assert ".png or a .gif" in err
    text = tmp_path / "scene.txt"
    text.write_text("hello")
    assert "expected a .pvd series or a .vtu frame" in _error(capsys, ["render", str(text)])
    broken = tmp_path / "broken.pvd"
    broken.write_text("<VTKFile><Collection>")
    assert "not a PVD index" in _error(capsys, ["render", str(broken)])
    foreign = tmp_path / "mine.png"
    foreign.write_bytes(b"\x89PNG not drawn by gmrules")
    assert "--overwrite" in _error(capsys, ["render", series, "-o", str(foreign)])
    assert main(["render", series, "-o", str(foreign), "--overwrite"]) == 0


def test_without_matplotlib_the_error_says_how_to_install_it(
        runs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib: ImportError
    err = _error(capsys, ["render", str(runs["rope"]), "-o", str(tmp_path / "r.png")])
    assert err.startswith("gmrules: error:") and "pip install 'gmrules[plot]'" in err
    err = _error(capsys, ["run", str(EXAMPLES / "rope.rules"), "--steps", "2", "--out",
                          str(tmp_path), "--preview"])
    assert "pip install 'gmrules[plot]'" in err
    assert not list(tmp_path.rglob("*.pvd"))  # refused before the run


def test_run_preview_writes_a_gif_beside_the_series(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    series = _run(EXAMPLES / "rope.rules", tmp_path, "--steps", "60", "--preview",
                  "--backend", "numpy")
    assert "preview: " in capsys.readouterr().out
    with Image.open(series.parent / "preview.gif") as im:
        assert im.n_frames == 4 and im.size[0] == 360


def test_preview_needs_a_pvd_series(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene = tmp_path / "still.rules"
    scene.write_text((EXAMPLES / "rope.rules").read_text()
                     .replace('-> "out/rope.pvd" write pos, vel', ""))
    err = _error(capsys, ["run", str(scene), "--steps", "2", "--preview"])
    assert "--preview" in err and ".pvd" in err


def test_the_blank_check_fails_on_a_picture_without_its_mesh(
        runs: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same picture with nothing drawn on the axes (title, axes, colour bar only) does
    not pass :func:`_assert_drawn`: the check sees the mesh, not the frame around it."""
    from gmrules.engine.study import render

    monkeypatch.setattr(render, "_draw_frame", lambda *args: None)
    out = tmp_path / "empty.png"
    assert main(["render", str(runs["tearing_cloth"]), "-o", str(out)]) == 0
    with pytest.raises(AssertionError):
        _assert_drawn(out, (800, 600))


def test_polygons_of_several_sizes_are_padded_and_drawn(tmp_path: Path) -> None:
    """A hexagon and a triangle (a polygon block and a triangle block, as gmrules writes a
    face of six sides): the triangle is padded to six corners, 6 + 3 open edges."""
    ring = [[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 7)[:-1]]
    points = np.array([*ring, [1.5, 0, 0], [2.5, 0, 0], [2.5, 1, 0]])
    mesh = meshio.Mesh(points, [("polygon", np.array([[0, 1, 2, 3, 4, 5]])),
                                ("triangle", np.array([[6, 7, 8]]))],
                       point_data={"T": np.arange(9.0)})
    frame = tmp_path / "shapes.vtu"
    mesh.write(frame)
    s = surface_of(meshio.read(frame))
    assert s.faces.tolist() == [[0, 1, 2, 3, 4, 5], [6, 7, 8, 8, 8, 8]]
    assert s.sizes.tolist() == [6, 3] and len(s.edges) == 9
    np.testing.assert_allclose(field_on(mesh, s, "T")[0], [2.5, 7.0])
    assert main(["render", str(frame), "--color", "T"]) == 0
    _assert_drawn(frame.with_suffix(".png"), (800, 600))
