"""``gmrules run`` and ``gmrules explain`` through ``main(argv)``."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.cli.run import ProgressBar
from gmrules.engine.run.checkpoint import load_checkpoint

SCENE = """gmap 1
param k = 100, m = 1, l0 = 1, dt = 2e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = m
embedding junk  : float on vertex = 0

attribute spring(e: edge) {
    let d = e.a0.pos - e.pos
    let L = norm(d)
    let f = k * (L - l0) * d / L
    e.force += f
    e.a0.force -= f
}
attribute unused(v: vertex) { v.junk = norm(v.pos) }

scene osc {
    mesh polyline(1, length=1.1)
    fix v.pos.x < 0.5
    step {
        force = vec3(0, 0, 0)
        spring
        unused
        integrate symplectic_euler
    }
    run 20 steps every 5 -> "out/osc.pvd" write vel
}
"""

KEYS = {"scene", "steps", "start_step", "dt", "t", "wall_s", "compile_s", "backend", "threads",
        "step_ms", "rules", "skipped", "hoisted", "fused", "fused_ms", "fused_calls",
        "stability", "solver", "warnings", "outputs", "checkpoints", "diverged", "params"}


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    path = tmp_path / "osc.rules"
    path.write_text(SCENE)
    return path


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(["run", *argv, "--json", "--backend", "numpy"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # one object
    return json.loads(out)


def test_json_keys(scene: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = run_json(capsys, str(scene))
    assert set(data) == KEYS
    assert data["steps"] == 20 and data["dt"] == 2e-3
    assert set(data["step_ms"]) == {"median", "min", "max"}
    assert data["rules"]["spring"]["calls"] == 20
    assert set(data["rules"]["spring"]) == {"rows", "calls", "ms", "ms_measured",
                                            "ms_estimated", "applied"}
    assert "unused" in data["skipped"] and "unused" not in data["rules"]
    assert len(data["outputs"]) == 5 + 1 and all(Path(p).exists() for p in data["outputs"])
    assert all(Path(p).parent == scene.parent / "out" for p in data["outputs"])


def test_steps_out_and_params(scene: Path, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "elsewhere"
    data = run_json(capsys, str(scene), "--steps", "5", "--out", str(out), "-p", "k=50",
                    "--dt", "1e-3")
    assert data["steps"] == 5 and data["dt"] == 1e-3
    assert all(Path(p).is_relative_to(out) for p in data["outputs"])
    assert not (scene.parent / "out").exists()


def test_report_and_summary(scene: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(scene), "--steps", "3", "--backend", "numpy", "--report"]) == 0
    text = capsys.readouterr().out
    assert "spring" in text and "skipped unused" in text and "stability at step 0" in text
    assert main(["run", str(scene), "--steps", "3", "--backend", "numpy"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("scene osc: 3 steps")
    # where the output is and how to open it
    assert f"output: {scene.parent / 'out' / 'osc.pvd'}" in out and "ParaView" in out


def test_dt_warning_and_auto(scene: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(scene), "--steps", "1", "--dt", "0.5", "--backend", "numpy"]) == 0
    err = capsys.readouterr().err
    assert "gmrules: warning: dt = 0.5 s is above the stability limit" in err
    data = run_json(capsys, str(scene), "--steps", "2", "--dt", "auto")
    assert data["dt"] == pytest.approx(0.9 * 2 / 10, rel=1e-3)


def test_divergence_exits_1_without_traceback(scene: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", str(scene), "--steps", "200", "--dt", "0.05", "-p", "k=1e4",
                 "--backend", "numpy"])
    err = capsys.readouterr().err
    assert code == 1
    assert "gmrules: error: the simulation diverged at step" in err
    assert "symplectic_euler" in err and "last good state" in err
    assert "Traceback" not in err


def test_user_errors(scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(scene), "-p", "nope=1"]) == 1
    assert "unknown parameter 'nope' (parameters: k, m, l0, dt)" in capsys.readouterr().err
    empty = tmp_path / "empty.rules"
    empty.write_text("gmap 1\n")
    assert main(["run", str(empty)]) == 1
    assert "declares no scene" in capsys.readouterr().err
    assert main(["run", str(scene), "--resume", str(tmp_path / "none.npz")]) == 1
    assert "no checkpoint" in capsys.readouterr().err


def test_checkpoint_and_resume(scene: Path, tmp_path: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    ck, full = tmp_path / "c.npz", tmp_path / "full.npz"
    run_json(capsys, str(scene), "--checkpoint", str(full))
    run_json(capsys, str(scene), "--steps", "10", "--checkpoint", str(ck))
    data = run_json(capsys, str(scene), "--resume", str(ck), "--checkpoint", str(ck))
    assert data["steps"] == 20
    assert np.array_equal(load_checkpoint(ck).gmap.values("pos"),
                          load_checkpoint(full).gmap.values("pos"))


def test_explain(scene: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["explain", str(scene), "--backend", "numpy"]) == 0
    text = capsys.readouterr().out
    assert "scene osc" in text and "1-G-map" in text
    assert "unused" in text and "SKIPPED: writes junk" in text
    assert "spring" in text and "rule on edge" in text and "reads force, pos" in text
    assert "force item" in text and "kept: force is read by the integrator" in text
    assert "hoisted" in text
    assert "stability: ω_max ≈ 10 rad/s, symplectic_euler limit 0.2 s" in text
    assert "every 5 -> out/osc.pvd write vel" in text
    assert not (scene.parent / "out").exists()  # explain writes nothing


def test_scene_option_and_progress_bar(scene: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    two = tmp_path / "two.rules"
    two.write_text(SCENE + SCENE[SCENE.index("scene osc"):].replace("scene osc", "scene other"))
    assert main(["run", str(two), "--steps", "1", "--backend", "numpy"]) == 1
    assert "--scene NAME" in capsys.readouterr().err
    data = run_json(capsys, str(two), "--scene", "other", "--steps", "2")
    assert data["steps"] == 2
    stream = io.StringIO()
    bar = ProgressBar(stream, width=10)
    bar(5, 10)
    bar(10, 10)
    text = stream.getvalue()
    assert "\r[#####     ] 5/10 steps" in text and text.endswith("\n")
    assert "10/10 steps" in text
