"""Hostile meshes: bowties, mixed dimensions, overflowing coordinates, truncated files and
directories.  Each is either accepted with a warning that says what changed, or refused with
a MeshError naming the path or the cells (and, through the CLI, no traceback)."""

from __future__ import annotations

import warnings
from pathlib import Path

import meshio
import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.errors import MeshError, MeshWarning
from gmrules.engine.mesh import build_gmap, load_mesh
from gmrules.engine.mesh.generators import box_cells

#: two triangles that share only point 0 (a bowtie), and a third one far away
BOWTIE_POINTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
BOWTIE = {"triangle": np.array([[0, 1, 2], [0, 3, 4]])}


def _write(path: Path, points: np.ndarray, cells: list[tuple[str, np.ndarray]]) -> Path:
    meshio.write(path, meshio.Mesh(points, cells))
    return path


# ------------------------------------------------------------------ non-manifold vertex


def test_bowtie_is_accepted_with_a_warning_naming_the_point() -> None:
    with pytest.warns(MeshWarning, match=r"non-manifold vertex: mesh point\(s\) 0 ") as got:
        build = build_gmap(BOWTIE_POINTS, BOWTIE)
    assert [w.message.reason for w in got] == ["non-manifold-vertex"]
    assert got[0].message.items.tolist() == [0]
    assert build.gmap.count_cells("vertex") == 6  # point 0 split in two
    assert sorted(build.vertex_point.tolist()) == [0, 0, 1, 2, 3, 4]


def test_3d_bowtie_names_every_point_of_the_shared_edge() -> None:
    """Two tets sharing only the edge (0, 1): both of its points are split."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1]], float)
    tets = np.array([[0, 1, 2, 3], [0, 1, 5, 4]])
    with pytest.warns(MeshWarning, match=r"mesh point\(s\) 0, 1 join volumes") as got:
        build_gmap(pts, {"tetra": tets})
    assert got[0].message.items.tolist() == [0, 1]


def test_a_manifold_mesh_gives_no_warning() -> None:
    points, cells = box_cells(2, 2, 2, kind="tet")
    with warnings.catch_warnings():
        warnings.simplefilter("error", MeshWarning)
        build_gmap(points, cells)


def test_cli_prints_the_bowtie_warning(tmp_path: Path, capsys) -> None:
    path = _write(tmp_path / "bowtie.vtu", BOWTIE_POINTS, list(BOWTIE.items()))
    assert main(["info", str(path)]) == 0
    err = capsys.readouterr().err
    assert "gmrules: warning: non-manifold vertex: mesh point(s) 0 " in err
    assert "Traceback" not in err and "MeshWarning" not in err


# ------------------------------------------------------------------ mixed dimensions


def test_mixed_dimensions_warn_listing_what_was_dropped() -> None:
    points, cells = box_cells(1, 1, 1, kind="tet")
    blocks = [("line", np.array([[0, 1], [1, 3]])), ("tetra", cells["tetra"]),
              ("triangle", np.array([[0, 1, 2]])), ("line", np.array([[2, 3]]))]
    with pytest.warns(MeshWarning, match="lower-dimensional cells are dropped") as got:
        g = build_gmap(points, blocks).gmap
    text = str(got[0].message)
    assert "3 line (cells 0, 1, 9)" in text and "1 triangle (cells 8)" in text
    assert got[0].message.items.tolist() == [0, 1, 8, 9]
    assert g.dim == 3 and g.count_cells("volume") == 6


# ------------------------------------------------------------------ overflow


@pytest.mark.parametrize("corner", [0.0, -1e308], ids=["area-overflows", "extent-overflows"])
def test_coordinates_of_1e308_are_an_overflow_not_a_zero_area(corner: float) -> None:
    pts = np.array([[corner, 0, 0], [1e308, 0, 0], [0, 1e308, 0]])
    with pytest.raises(MeshError, match="area that overflows float64") as info:
        build_gmap(pts, {"triangle": np.array([[0, 1, 2]])})
    assert info.value.reason == "overflow" and info.value.cells.tolist() == [0]
    assert "zero" not in str(info.value) and "rescale" in str(info.value)


def test_a_tiny_but_sound_triangle_is_still_accepted() -> None:
    pts = np.array([[0, 0, 0], [1e-150, 0, 0], [0, 1e-150, 0]])
    assert build_gmap(pts, {"triangle": np.array([[0, 1, 2]])}).gmap.count_cells("face") == 1


# ------------------------------------------------------------------ files


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
@pytest.mark.parametrize("keep", [0.5, 0.98])
def test_truncated_vtu_says_truncated_with_the_path(tmp_path: Path, binary: bool,
                                                    keep: float) -> None:
    whole = tmp_path / "whole.vtu"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # meshio's "ASCII files are only meant for debugging"
        meshio.write(whole, meshio.Mesh(BOWTIE_POINTS, list(BOWTIE.items())), binary=binary)
    data = whole.read_bytes()
    cut = tmp_path / "cut.vtu"
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(MeshError, match="truncated or malformed") as info:
        load_mesh(cut)
    assert info.value.reason == "io" and str(cut) in str(info.value)
    assert "ReadError: )" not in str(info.value)


def test_cli_truncated_vtu_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    cut = tmp_path / "cut.vtu"
    cut.write_bytes(b'<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid"')
    assert main(["info", str(cut)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("gmrules: error: ") and "truncated or malformed" in err
    assert str(cut) in err
    assert "Traceback" not in err


@pytest.mark.parametrize("name", ["plain", "looks_like.vtu"])
def test_a_directory_is_reported_as_a_directory(tmp_path: Path, capsys, name: str) -> None:
    folder = tmp_path / name
    folder.mkdir()
    with pytest.raises(MeshError, match="is a directory") as info:
        load_mesh(folder)
    assert info.value.reason == "io" and str(folder) in str(info.value)
    assert main(["info", str(folder)]) == 1
    err = capsys.readouterr().err
    assert "is a directory" in err and "does not exist" not in err
