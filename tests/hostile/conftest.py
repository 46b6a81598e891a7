"""Fixtures of the hostile-input tests: a tiny scene and the command line in-process."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from gmrules.engine.cli import main

OSC = """gmap 1
param k = 100, m = 1, l0 = 1, dt = 2e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = m

attribute spring(e: edge) {
    let d = e.a0.pos - e.pos
    let L = norm(d)
    let f = k * (L - l0) * d / L
    e.force += f
    e.a0.force -= f
}

scene osc {
    mesh polyline(1, length=1.1)
    fix v.pos.x < 0.5
    step {
        force = vec3(0, 0, 0)
        spring
        integrate symplectic_euler
    }
    run 20 steps every 5 -> "OUTPUT" write vel
}
"""


@pytest.fixture
def scene(tmp_path: Path) -> Callable[..., Path]:
    """``scene(output='out/osc.pvd')``: the path of a 2-vertex oscillator scene whose run
    writes to ``output`` (every 5 of 20 steps)."""

    def make(output: str = "out/osc.pvd", name: str = "osc.rules") -> Path:
        path = tmp_path / name
        path.write_text(OSC.replace("OUTPUT", output))
        return path

    return make


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str]) -> Callable[..., tuple[int, str, str]]:
    """``cli("run", ...)``: the exit code, stdout and stderr of ``gmrules ...`` (numpy
    back end for ``run``)."""

    def call(*argv: str) -> tuple[int, str, str]:
        args = [str(a) for a in argv]
        if args and args[0] == "run":
            args += ["--backend", "numpy"]
        code = main(args)
        out, err = capsys.readouterr()
        assert "Traceback" not in err
        return code, out, err

    return call
