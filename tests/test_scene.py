"""Scene setup: mesh sources, parameters and overrides, embedding defaults, fix."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import pytest
from gmrules.engine.errors import SceneError
from gmrules.engine.run.scene import parse_overrides, setup_scene
from gmrules.rules.errors import GmrulesError

HEADER = """gmap 2
param n = 3, k = 2 * n, dt = 1e-3
embedding pos : vec3 on vertex
embedding vel : vec3 on vertex = 0
embedding mass : float on vertex = k
embedding frame : mat3 on face = I3
"""


def write(tmp_path: Path, body: str, header: str = HEADER, name: str = "s.rules") -> Path:
    path = tmp_path / name
    path.write_text(header + body)
    return path


def test_grid_generator_counts_cells_and_defaults(tmp_path: Path) -> None:
    path = write(tmp_path, "scene s { mesh grid(n, 2, size=(3, 1)) }\n")
    s = setup_scene(path)
    assert s.gmap.count_cells("vertex") == (3 + 1) * (2 + 1)
    assert s.gmap.count_cells("face") == 6
    assert s.params == {"n": 3.0, "k": 6.0, "dt": 1e-3}
    assert np.all(s.gmap.values("vel") == 0)
    assert np.all(s.gmap.values("mass") == 6.0)
    assert np.array_equal(s.gmap.values("frame"), np.broadcast_to(np.eye(3), (6, 3, 3)))
    assert np.allclose(s.gmap.values("pos").max(axis=0), [3, 1, 0])
    assert s.mesh == "grid(3, 2, size=(3, 1))"


def test_polyline_and_line_alias(tmp_path: Path) -> None:
    header = "gmap 1\nembedding pos : vec3 on vertex\n"
    for gen in ("polyline(4, length=2)", "line(4, length=2)"):
        s = setup_scene(write(tmp_path, f"scene s {{ mesh {gen} }}\n", header))
        assert s.gmap.count_cells("vertex") == 5
        assert np.isclose(s.gmap.values("pos")[:, 0].max(), 2.0)


def test_mesh_file_relative_to_scene(tmp_path: Path) -> None:
    sub = tmp_path / "scenes"
    sub.mkdir()
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=float)
    meshio.write(sub / "two.vtu", meshio.Mesh(points, [("triangle", [[0, 1, 2], [1, 3, 2]])]))
    s = setup_scene(write(sub, 'scene s { mesh "two.vtu" }\n'))
    assert s.gmap.count_cells("face") == 2
    assert s.gmap.count_cells("vertex") == 4


def test_overrides_and_unknown_param(tmp_path: Path) -> None:
    path = write(tmp_path, "scene s { mesh grid(n, 1) }\n")
    s = setup_scene(path, overrides={"n": 5, "dt": 0.5})
    assert s.gmap.count_cells("face") == 5
    assert s.params["k"] == 10.0  # later params see the override
    assert s.params["dt"] == 0.5
    with pytest.raises(SceneError, match=r"unknown parameter 'nope' \(parameters: n, k, dt\)"):
        setup_scene(path, overrides={"nope": 1})
    assert parse_overrides(["a=1e3", " b = 2"]) == {"a": 1000.0, "b": 2.0}
    for bad in ("a", "=1", "a=x"):
        with pytest.raises(SceneError):
            parse_overrides([bad])


def test_fix_declares_fixed_implicitly(tmp_path: Path) -> None:
    body = "scene s { mesh grid(2, 2)\n fix v.pos.y > 0.999 or v.pos.x < 0.001 }\n"
    s = setup_scene(write(tmp_path, body))
    fixed = s.gmap.values("fixed")
    pos = s.gmap.values("pos")
    assert fixed.dtype == bool
    assert np.array_equal(fixed, (pos[:, 1] > 0.999) | (pos[:, 0] < 0.001))
    assert fixed.sum() == 5


def test_scene_choice(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="no scene"):
        setup_scene(write(tmp_path, ""))
    two = write(tmp_path, "scene a { mesh grid(1, 1) }\nscene b { mesh grid(2, 1) }\n")
    with pytest.raises(SceneError, match="--scene"):
        setup_scene(two)
    assert setup_scene(two, scene="b").gmap.count_cells("face") == 2
    with pytest.raises(SceneError, match=r"scenes: a, b"):
        setup_scene(two, scene="c")


def test_mesh_dimension_must_match(tmp_path: Path) -> None:
    with pytest.raises(GmrulesError, match=r"1-G-map|dimension"):
        setup_scene(write(tmp_path, "scene s { mesh polyline(2) }\n"))


def test_rewrites_and_scenes_resolve_derived_params_alike() -> None:
    """A parameter defined from another sees the other's override, whether the values come
    from the scene (``-p``) or from ``apply_rule(params=...)``."""
    from gmrules.engine.rewrite.rule_eval import param_values
    from gmrules.engine.run.scene import resolve_params
    from gmrules.rules.parser import parse
    from gmrules.rules.symbols import collect

    symbols = collect([parse("gmap 2\nparam a = 2, b = 3 * a, c = b + 1\n")])
    assert param_values(symbols) == resolve_params(symbols) == {"a": 2, "b": 6, "c": 7}
    for overrides in ({"a": 10.0}, {"b": 1.0}, {"a": 10.0, "c": 0.0}):
        assert param_values(symbols, overrides) == resolve_params(symbols, overrides)
    assert param_values(symbols, {"a": 10.0}) == {"a": 10, "b": 30, "c": 31}


FIX_ON_REST = """gmap 2
use "std/mass_spring"
use "std/mass2d"
param density = 0.1, dt = 1e-4
embedding seen : int on vertex = 0 new default
attribute count_fixed(v: vertex) { v.seen = if(v.fixed, 1, 0) }
scene s {
    mesh grid(4, 2, size=(1, 1), tri="alternate")
    init { rest_state; corner_mass; lump_mass; count_fixed }
    fix v.rest.x < 0.001 or v.pos.y > 0.999
    step { integrate symplectic_euler }
    run 1 steps
}
"""


def test_a_fix_on_what_init_writes_is_evaluated_after_init(tmp_path: Path) -> None:
    """``fix v.rest.x < 0.001 …`` before ``rest_state`` saw rest = 0 and fixed every vertex;
    it now applies after init.  An init item that reads ``fixed`` sees only the mesh's own
    fixed vertices (none here), and the run says so."""
    from gmrules.engine.run import Runner, RunOptions

    path = tmp_path / "fix.rules"
    path.write_text(FIX_ON_REST)
    runner = Runner(setup_scene(path), RunOptions())
    runner.run()
    pos = runner.gmap.values("rest")
    fixed = runner.gmap.values("fixed")
    assert np.array_equal(fixed, (pos[:, 0] < 0.001) | (pos[:, 1] > 0.999))
    assert fixed.sum() == 3 + 5 - 1
    seen = runner.gmap.values("seen").astype(bool)
    assert not seen.any()
    text = " ".join(runner.report.warnings)
    assert "count_fixed read 'fixed'" in text and "reads rest" in text


def test_a_fix_on_what_the_mesh_gives_is_seen_by_init(tmp_path: Path) -> None:
    """``fix v.pos.y > 0.999``: pos comes from the mesh, so the fix is marked before init
    and init items that read ``fixed`` see it, even when an init item writes pos."""
    from gmrules.engine.run import Runner, RunOptions

    text = FIX_ON_REST.replace("fix v.rest.x < 0.001 or v.pos.y > 0.999", "fix v.pos.y > 0.999")
    text = text.replace("init { rest_state;", "init { rest_state; shift;")
    shift = "attribute shift(v: vertex) { v.pos = v.pos * 1.0 }\n"
    text = text.replace("scene s {", shift + "scene s {")
    path = tmp_path / "fix.rules"
    path.write_text(text)
    runner = Runner(setup_scene(path), RunOptions())
    runner.run()
    pos = runner.gmap.values("rest")
    seen = runner.gmap.values("seen").astype(bool)
    assert np.array_equal(seen, pos[:, 1] > 0.999) and seen.sum() == 5
    assert not any("read 'fixed'" in w for w in runner.report.warnings)
