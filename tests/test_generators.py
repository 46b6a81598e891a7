"""Generators: cell counts, Euler characteristic, boundaries, positions, specs."""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.errors import MeshError
from gmrules.engine.mesh.build import signed_volume
from gmrules.engine.mesh.generators import box, box_cells, from_spec, grid, grid_cells, polyline
from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=15, deadline=None)
@given(w=st.integers(1, 6), h=st.integers(1, 6),
       tri=st.sampled_from([None, "right", "left", "alternate", "cross"]))
def test_grid_counts(w: int, h: int, tri: str | None) -> None:
    g = grid(w, h, size=(2.0, 3.0), tri=tri)
    g.is_valid(raise_=True)
    per_quad = {None: 1, "cross": 4}.get(tri, 2)
    n_v = (w + 1) * (h + 1) + (w * h if tri == "cross" else 0)
    n_f = per_quad * w * h
    n_e = n_v + n_f - 1  # a disc: χ = 1
    assert g.n_cells() == {0: n_v, 1: n_e, 2: n_f}
    assert g.free_darts()[2] == 2 * 2 * (w + h)  # two darts per boundary edge
    pos = g.values("pos")
    assert np.allclose(pos.min(axis=0), [0, 0, 0]) and np.allclose(pos.max(axis=0), [2, 3, 0])


@pytest.mark.parametrize(("kind", "tph", "per_hex"), [("hex", 6, 1), ("tet", 5, 5), ("tet", 6, 6)])
def test_box_counts(kind: str, tph: int, per_hex: int) -> None:
    nx, ny, nz = 3, 2, 2
    g = box(nx, ny, nz, size=(3.0, 1.0, 2.0), kind=kind, tets_per_hex=tph)
    g.is_valid(raise_=True)
    n = g.n_cells()
    assert n[0] == (nx + 1) * (ny + 1) * (nz + 1)
    assert n[3] == per_hex * nx * ny * nz
    assert g.euler_characteristic() == 1 and g.n_components() == 1
    quads = 2 * (nx * ny + ny * nz + nx * nz)
    assert g.free_darts()[3] == (8 * quads if kind == "hex" else 12 * quads)


@pytest.mark.parametrize("tph", [5, 6])
def test_box_tets_positive_and_fill_the_box(tph: int) -> None:
    points, cells = box_cells(2, 3, 2, size=(2.0, 3.0, 1.0), kind="tet", tets_per_hex=tph)
    vol = signed_volume(points, cells["tetra"], "tetra")
    assert (vol > 0).all()
    assert vol.sum() == pytest.approx(6.0)


def test_grid_cells_orientation() -> None:
    points, cells = grid_cells(3, 2, tri="alternate")
    p = points[cells["triangle"]]
    z = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2]
    assert (z > 0).all() and z.sum() / 2 == pytest.approx(1.0)


@pytest.mark.parametrize(("w", "h"), [(1, 1), (4, 3), (5, 6)])
def test_staggered_grid_is_equilateral(w: int, h: int) -> None:
    """``tri="staggered"`` with rows √3/2 apart: every triangle equilateral of side 1,
    counter-clockwise, odd rows shifted by ½, a valid disc of 2·w·h faces."""
    b = np.sqrt(3.0) / 2
    points, cells = grid_cells(w, h, size=(float(w), h * b), tri="staggered")
    p = points[cells["triangle"]]
    sides = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2)
    np.testing.assert_allclose(sides, 1.0, rtol=1e-12)
    z = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2]
    np.testing.assert_allclose(z / 2, b / 2, rtol=1e-12)  # area √3/4, all positive
    row = np.round(points[:, 1] / b).astype(int)
    np.testing.assert_allclose(points[:, 0] - np.tile(np.arange(w + 1.0), h + 1), 0.5 * (row % 2))
    g = grid(w, h, size=(float(w), h * b), tri="staggered")
    g.is_valid(raise_=True)
    n_v = (w + 1) * (h + 1)
    assert g.n_cells() == {0: n_v, 1: n_v + 2 * w * h - 1, 2: 2 * w * h}
    assert from_spec(f"grid:{w}x{h}:staggered").n_cells() == g.n_cells()


def test_polyline() -> None:
    g = polyline(5, length=2.0, direction=(0, 3, 4))
    g.is_valid(raise_=True)
    assert g.n_cells() == {0: 6, 1: 5} and g.free_darts()[1] == 2
    assert np.allclose(np.linalg.norm(g.values("pos"), axis=1).max(), 2.0)


@pytest.mark.parametrize(("spec", "cells"), [
    ("grid:3x2", {0: 12, 1: 17, 2: 6}),
    ("grid:3x2:tri", {0: 12, 1: 23, 2: 12}),
    ("grid:2x2:cross", {0: 13, 1: 28, 2: 16}),
    ("box:2x1x1", {0: 12, 1: 20, 2: 11, 3: 2}),
    ("box:2x1x1:tet", {0: 12, 1: 33, 2: 34, 3: 12}),
    ("box:2x1x1:tet5", {0: 12, 1: 31, 2: 30, 3: 10}),
    ("line:10", {0: 11, 1: 10}),
])
def test_from_spec(spec: str, cells: dict[int, int]) -> None:
    g = from_spec(spec)
    g.is_valid(raise_=True)
    assert g.n_cells() == cells


@pytest.mark.parametrize("spec", ["grid:3", "grid:0x3", "box:1x2", "box:1x1x1:tet7", "line:",
                                  "sphere:3", "grid:3x3:hex"])
def test_bad_spec(spec: str) -> None:
    with pytest.raises(MeshError) as info:
        from_spec(spec)
    assert info.value.reason == "spec"
    assert "grid:WxH" in str(info.value) and "box:NXxNYxNZ" in str(info.value)
