"""Fixtures of the hostile-input tests: a tiny scene and the command line in-process."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from gmrules.engine.cli import main
from scene_cases import oscillator


@pytest.fixture
def scene(tmp_path: Path) -> Callable[..., Path]:
    """``scene(output='out/osc.pvd')``: the path of a 2-vertex oscillator scene whose run
    writes to ``output`` (every 5 of 20 steps)."""

    def make(output: str = "out/osc.pvd", name: str = "osc.rules") -> Path:
        path = tmp_path / name
        path.write_text(oscillator(1, f'run 20 steps every 5 -> "{output}" write vel'))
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
