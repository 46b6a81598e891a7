"""Vector parameters: ``param dir = vec3(0, 0, 1)``, parameters computed from them, ``-p
dir=0,0,1``, their mistakes, ``explain``, ``--json`` and checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.cli import main
from gmrules.engine.errors import SceneError
from gmrules.engine.run import Runner, RunOptions, run_scene
from gmrules.engine.run.checkpoint import load_checkpoint
from gmrules.engine.run.scene import parse_overrides, setup_scene
from gmrules.rules.check import check_text

SCENE = """gmap 1
param blade_dir = vec3(0, 0, 2), d = normalize(blade_dir), s = 3, dt = 0.01
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = 2
scene push {
    mesh polyline(1, length=1)
    fix v.pos.x > 0.5 and dot(blade_dir, vec3(0, 0, 1)) > 100
    step {
        force = (d * s + blade_dir) * mass
        integrate symplectic_euler
    }
    run 10 steps
}
"""


@pytest.fixture
def scene(tmp_path: Path) -> Path:
    path = tmp_path / "push.rules"
    path.write_text(SCENE)
    return path


def _accel(blade_dir: tuple[float, float, float], s: float = 3.0) -> np.ndarray:
    b = np.asarray(blade_dir, dtype=float)
    return b / np.linalg.norm(b) * s + b


def test_a_vec3_parameter_and_one_computed_from_it_reach_the_kernels(scene: Path) -> None:
    runner = Runner(setup_scene(scene), RunOptions())
    runner.run()
    # a constant acceleration a for 10 steps of 0.01 s from rest: v = 0.1 a
    want = 0.1 * _accel((0, 0, 2))
    np.testing.assert_allclose(runner.gmap.values("vel"), [want, want], rtol=1e-12)
    assert runner.params["blade_dir"] == (0.0, 0.0, 2.0)
    assert runner.params["d"] == (0.0, 0.0, 1.0)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_an_override_replaces_the_vector_and_what_is_computed_from_it(
        scene: Path, backend: str) -> None:
    setup = setup_scene(scene, overrides=parse_overrides(["blade_dir=3,0,4"]))
    assert setup.params["d"] == pytest.approx((0.6, 0.0, 0.8))
    runner = Runner(setup, RunOptions(backend=backend))
    runner.run()
    want = 0.1 * _accel((3, 0, 4))
    np.testing.assert_allclose(runner.gmap.values("vel")[0], want, rtol=1e-12)


def test_the_cli_takes_a_vector_and_explain_prints_it(scene: Path, capsys) -> None:
    assert main(["explain", str(scene), "-p", "blade_dir=0,1,0"]) == 0
    out = capsys.readouterr().out
    assert "blade_dir = (0, 1, 0), d = (0, 1, 0), s = 3" in out


def test_run_json_prints_the_parameters(scene: Path, capsys) -> None:
    assert main(["run", str(scene), "--json", "-p", "blade_dir=0,1,0"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["params"]["blade_dir"] == [0.0, 1.0, 0.0]
    assert report["params"]["s"] == 3.0


@pytest.mark.parametrize(("item", "message"), [
    ("blade_dir=1,2", "-p blade_dir: '1,2' has 2 components; a vector parameter has 3"),
    ("blade_dir=a,b,c", "-p blade_dir: 'a,b,c' is not three numbers x,y,z"),
    ("blade_dir=1", "-p blade_dir: parameter 'blade_dir' is a vec3, not a number"),
    ("s=1,2,3", "-p s: parameter 's' is a number, not a vector"),
    ("blade_dir=1,2,3,4", "-p blade_dir: '1,2,3,4' has 4 components"),
])
def test_bad_vectors_on_the_command_line_are_clear_errors(scene: Path, capsys, item: str,
                                                          message: str) -> None:
    assert main(["run", str(scene), "-p", item]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"gmrules: error: {message}"), err
    assert "Traceback" not in err
    assert "(hint: " in err


def test_a_checkpoint_keeps_a_vector_parameter(scene: Path, tmp_path: Path) -> None:
    ckpt = tmp_path / "c.npz"
    run_scene(scene, overrides={"blade_dir": (0.0, 3.0, 0.0)},
              options=RunOptions(steps=4, checkpoint=ckpt))
    assert load_checkpoint(ckpt).params["blade_dir"] == (0.0, 3.0, 0.0)
    resumed = run_scene(scene, options=RunOptions(steps=10, resume=ckpt))
    assert resumed.steps == 10
    with pytest.raises(SceneError, match=r"holds blade_dir = \(0, 3, 0\)"):
        run_scene(scene, overrides={"blade_dir": (1.0, 0.0, 0.0)},
                  options=RunOptions(steps=10, resume=ckpt))


def _codes(src: str) -> list[tuple[str, str]]:
    head = "gmap 2\nembedding pos : vec3 on vertex\n"
    return [(d.code, d.message) for d in check_text(head + src, "x.rules")]


def test_the_checker_types_vector_parameters() -> None:
    assert _codes("param u = vec3(1, 0, 0), w = cross(u, vec3(0, 1, 0)) * 2\n"
                  "attribute a(v: vertex) { v.pos = v.pos + w * dot(u, u) }\n") == []
    component = _codes("param u = vec3(1, 0, 0)\n"
                       "attribute a(v: vertex) { v.pos = v.pos * (norm(u) + u.x) + u }\n")
    assert component == []  # .x of a vec3 parameter is a float
    wrong = _codes("param u = vec3(1, 0, 0)\nembedding k : float on vertex = 0\n"
                   "attribute a(v: vertex) { v.k = u }\n")
    assert [c for c, _ in wrong] == ["E-type"]
    assert _codes("param m = I3\n")[0] == (
        "E-param-type", "parameter 'm' is a mat3; parameters are numbers or vec3s")


def test_a_rule_run_outside_a_scene_uses_the_declared_vector() -> None:
    from gmrules.engine.compile.kernels import build_kernel
    from gmrules.engine.mesh.generators import polyline
    from gmrules.rules.compile import lower_attribute
    from gmrules.rules.parser import parse
    from gmrules.rules.symbols import collect

    s = collect([parse("gmap 1\nparam u = vec3(1, -2, 3)\nembedding pos : vec3 on vertex\n"
                       "attribute a(v: vertex) { v.pos = u * 2 }")])
    g = polyline(1)
    build_kernel(lower_attribute(s.attributes["a"], s), "numba").run(g)
    assert g.values("pos").tolist() == [[2.0, -4.0, 6.0]] * 2


def test_apply_outside_a_scene_computes_vector_parameters() -> None:
    """``gmrules apply`` and ``apply_rule`` evaluate a vec3 parameter computed from another
    (no scene resolves them there), overrides included."""
    from gmrules.engine.rewrite.rule_eval import param_values
    from gmrules.rules.parser import parse
    from gmrules.rules.symbols import collect

    s = collect([parse("gmap 2\nparam a = vec3(0, 3, 4), b = normalize(a), k = 2\n")])
    got = param_values(s, {})
    assert got["a"] == (0.0, 3.0, 4.0) and got["k"] == 2.0
    assert got["b"] == pytest.approx((0.0, 0.6, 0.8), abs=1e-15)
    assert param_values(s, {"a": (5.0, 0.0, 0.0)})["b"] == pytest.approx((1.0, 0.0, 0.0))


def test_gmrules_apply_reads_vector_parameters(tmp_path: Path, capsys) -> None:
    rules = Path(__file__).resolve().parents[1] / "examples" / "blade_cut.rules"
    assert main(["apply", str(rules), "blade", "grid:4x4", "-o", str(tmp_path / "x.vtu")]) == 0
