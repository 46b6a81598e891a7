"""Hoisted values after a rewrite (``Kernel.patch_hoisted``): computed again on the rows that
read a dirty dart only, moved through their representative darts elsewhere; they equal an
evaluation on every row of the new topology."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.compile import kernels
from gmrules.engine.compile.kernels import Kernel, _param_array
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


SPLIT = """gmap 3
use "std/fem_tet"
use "std/mass3d"
use "std/topology3d"
param young = 1e5, poisson = 0.3, density = 1000, dt = 1e-4
scene s {
    mesh box(4, 2, 2, size=(0.4, 0.2, 0.2), kind="tet")
    init { rest_state; tet_rest; corner_mass; lump_mass }
    step {
        force = vec3(0, -9.81, 0) * mass
        tet_corotational
        integrate symplectic_euler
        apply tet_1to4 once
    }
    run 3 steps
}
"""
"""Tetrahedra split 1 → 4 while the co-rotational elements run: new darts, so the volume
index is updated (rows move), not kept as through the beam's fracture."""


ACROSS = """gmap 2
use "std/base"
use "std/topology2d"
param dt = 1e-3
embedding rest : vec3 on vertex
embedding gap : float on <a0> = 0
attribute rest_state(v: vertex) { v.rest = v.pos }
attribute across(e: <a0>) { e.gap = norm(e.a2.a1.a0.rest - e.rest) * (1 + t) }
scene s {
    mesh grid(4, 3, tri="alternate")
    init { rest_state }
    step {
        across
        apply unsew_faces at n0.gap > 0 and n0.rest.x < 0.2 and n0.rest.y < 0.3
    }
    run 2 steps
}
"""
"""Faces torn apart (α2 only: the face-edge index is kept, its rows keep their cells) under
a rule whose hoisted value reads the far corner of the face across the edge: it changes on
the torn rows, which keep their cells."""


def _scene(tmp_path: Path, name: str) -> tuple:  # type: ignore[type-arg]
    if name == "across":
        path = tmp_path / "across.rules"
        path.write_text(ACROSS)
        return setup_scene(path), 2, "unsew_faces"
    if name == "fracturing_beam":
        return (setup_scene(EXAMPLES / "fracturing_beam.rules",
                            overrides={"toughness": 1e-3, "ramp": 0.01}), 30, "fracture_split")
    path = tmp_path / "split.rules"
    path.write_text(SPLIT)
    return setup_scene(path), 3, "tet_1to4"


@pytest.mark.parametrize("scene", ["fracturing_beam", "tet_split", "across"])
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_patched_hoisted_values_equal_an_evaluation_on_every_row(
        tmp_path: Path, backend: str, scene: str, monkeypatch: pytest.MonkeyPatch,
        dirty_rerun: None) -> None:
    """The fracturing beam, fracturing at every step (its elements' rest shapes are
    hoisted; a fracture writes α3 only, so the rows keep their cells and are patched in
    place), and tetrahedra split 1 → 4 (new rows: the hoisted values move through the
    representative darts): after each event every patched kernel's hoisted values are
    compared with those evaluated again on the whole new topology."""
    patched: list[tuple[int, int]] = []
    kept: list[bool] = []
    original = Kernel.patch_hoisted

    def checked(self: Kernel, gmap, params, dirty, token):  # type: ignore[no-untyped-def]
        if token is not None:
            kept.append(gmap.cell_index(self.ir.orbit).labels is token)
        redone = original(self, gmap, params, dirty, token)
        if token is None:
            return redone
        got = [h.copy() for h in self._hoisted]
        topo = self.topology(gmap)
        prm = _param_array(self.ir.params, self.ir.param_defaults, params, self.ir.name)
        self._hoist_key = None
        want = self._hoisted_values(topo, self._values(gmap), prm)
        assert len(got) == len(want)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
        patched.append((redone, topo.n))
        return redone

    monkeypatch.setattr(Kernel, "patch_hoisted", checked)
    monkeypatch.setattr(kernels, "HOIST_PATCH_MIN_S", 0.0)  # these small meshes' are cheap
    setup, steps, rule = _scene(tmp_path, scene)
    runner = Runner(setup, RunOptions(steps=steps, backend=backend, out_dir=tmp_path))
    runner.run()
    assert runner.report.rules[rule].applied > 0
    assert patched, "no hoisted values were patched"
    assert all(redone < rows for redone, rows in patched)  # a part of the rows, not all
    # the beam's tets keep their cells (patched in place), its vertices split (moved); a
    # split creates darts, so nothing is kept; the torn face-edges keep theirs
    assert (True in kept) == (scene != "tet_split")
    assert (False in kept) == (scene != "across")


def test_hoisted_values_cheaper_than_a_patch_are_evaluated_again(tmp_path: Path) -> None:
    """The small beam's hoisted values take well under HOIST_PATCH_MIN_S on every row: no
    token is taken, and after each event they are evaluated again on the new topology."""
    setup = setup_scene(EXAMPLES / "fracturing_beam.rules",
                        overrides={"toughness": 1e-3, "ramp": 0.01})
    runner = Runner(setup, RunOptions(steps=30, out_dir=tmp_path))
    runner.run()
    assert runner.report.rules["fracture_split"].applied > 0
    hoisting = [i.kernel.impl for i in runner.plan.active
                if i.kernel is not None and i.kernel.hoisted]
    assert hoisting
    for k in hoisting:
        assert k._hoist_s < kernels.HOIST_PATCH_MIN_S
        assert k.hoist_token(runner.gmap, runner.kernel_params()) is None
