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


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_patched_hoisted_values_equal_an_evaluation_on_every_row(
        tmp_path: Path, backend: str, monkeypatch: pytest.MonkeyPatch, dirty_rerun: None
) -> None:
    """The fracturing beam, fracturing at every step (its elements' rest shapes are
    hoisted): after each event every patched kernel's hoisted values are compared with
    those evaluated again on the whole new topology."""
    patched: list[tuple[int, int]] = []
    original = Kernel.patch_hoisted

    def checked(self: Kernel, gmap, params, dirty, token):  # type: ignore[no-untyped-def]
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
    monkeypatch.setattr(kernels, "HOIST_PATCH_MIN_S", 0.0)  # this small beam's are cheap
    setup = setup_scene(EXAMPLES / "fracturing_beam.rules",
                        overrides={"toughness": 1e-3, "ramp": 0.01})
    runner = Runner(setup, RunOptions(steps=30, backend=backend, out_dir=tmp_path))
    runner.run()
    assert runner.report.rules["fracture_split"].applied > 0
    assert patched, "no hoisted values were patched"
    assert all(redone < rows for redone, rows in patched)  # a part of the rows, not all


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
