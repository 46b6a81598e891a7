"""``std/mass3d``: lumped tetrahedron masses against a numpy lumping of the generator's
cells, the exact total, and the total after ``tet_1to4`` splits every volume.

Tolerances: 1e-12 relative per vertex (the same sums in another order), totals 1e-13.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.mesh.generators import box_cells
from gmrules.engine.rewrite.apply import apply_rule
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup, setup_scene
from gmrules.rules.check import check_files
from gmrules.rules.loader import std_folder
from gmrules.testing.strategies import assert_valid

RHO = 780.0
N, SIZE = (3, 2, 2), (0.6, 0.3, 0.25)


def _setup(tmp_path: Path) -> SceneSetup:
    path = tmp_path / "m.rules"
    path.write_text(f'gmap 3\nuse "std/mass_spring"\nuse "std/mass3d"\nuse "std/topology3d"\n'
                    f"param density = {RHO}\n"
                    f'scene t {{ mesh box({N[0]}, {N[1]}, {N[2]}, size=({SIZE[0]}, {SIZE[1]}, '
                    f'{SIZE[2]}), kind="tet") }}\n')
    return setup_scene(path)


def _run(setup: SceneSetup, names: list[str], backend: str) -> None:
    for name in names:
        low = bridge.lower_item(setup.symbols.attributes[name], setup.symbols)
        kernel = bridge.compile_item(low, backend)
        assert kernel.backend == backend
        kernel.run(setup.gmap, setup.params)


def _reference(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Each tet gives ρ V / 4 to each of its four vertices."""
    d = points[tets[:, 1:]] - points[tets[:, :1]]
    vol = np.abs(np.linalg.det(d)) / 6
    out = np.zeros(len(points))
    for c in range(4):
        np.add.at(out, tets[:, c], RHO * vol / 4)
    return out


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_masses_equal_the_lumping(tmp_path: Path, backend: str) -> None:
    setup = _setup(tmp_path)
    _run(setup, ["rest_state", "corner_mass", "lump_mass"], backend)
    points, cells = box_cells(*N, SIZE, "tet")
    pos = np.asarray(setup.gmap.values("pos"))
    key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
    vid = np.array([key[tuple(np.round(p, 9))] for p in points])
    mass = np.asarray(setup.gmap.values("mass"))
    np.testing.assert_allclose(mass[vid], _reference(points, cells["tetra"]), rtol=1e-12)
    assert mass.sum() == pytest.approx(RHO * np.prod(SIZE), rel=1e-13)
    cmass = np.asarray(setup.gmap.values("cmass"))
    assert cmass.shape[0] == 4 * len(cells["tetra"])   # one corner per (tet, vertex)
    assert cmass.sum() == pytest.approx(RHO * np.prod(SIZE), rel=1e-13)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_split_keeps_the_total(tmp_path: Path, backend: str) -> None:
    """tet_1to4 on every volume: the four pyramids of a tet have V/4 each, so an old vertex
    keeps 3/4 of its mass and the new centre of a tet gets ρ V / 4; the total is exact."""
    setup = _setup(tmp_path)
    _run(setup, ["rest_state", "corner_mass", "lump_mass"], backend)
    g = setup.gmap
    nv, before = g.count_cells("vertex"), np.asarray(g.values("mass")).copy()
    apply_rule(g, "tet_1to4", setup.symbols)
    assert_valid(g)
    ntet = 6 * np.prod(N)
    assert g.count_cells("volume") == 4 * ntet and g.count_cells("vertex") == nv + ntet
    _run(setup, ["corner_mass", "lump_mass"], backend)
    mass = np.asarray(g.values("mass"))
    assert mass.sum() == pytest.approx(RHO * np.prod(SIZE), rel=1e-13)
    np.testing.assert_allclose(mass[:nv], 0.75 * before, rtol=1e-12)
    np.testing.assert_allclose(mass[nv:], RHO * np.prod(SIZE) / ntet / 4, rtol=1e-12)


@pytest.mark.parametrize("name", ["mass3d", "fem_tet", "fem_tri"])
def test_std_files_check_clean(name: str) -> None:
    with importlib.resources.as_file(std_folder() / f"{name}.rules") as path:
        assert check_files([path]) == []
