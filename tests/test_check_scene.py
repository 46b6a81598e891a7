"""Static checks of scenes (DESIGN.md §3.3): names, generators, fix, run."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest
from gmrules.engine.mesh import generators
from gmrules.rules.check import check_text, errors_of
from gmrules.rules.check_scene import GENERATORS

DECLS = """gmap 2
param dt = 1e-3
embedding pos   : vec3  on vertex
embedding vel   : vec3  on vertex = 0
embedding force : vec3  on vertex = 0
embedding mass  : float on vertex = 1
embedding fixed : bool  on vertex = false
attribute gravity(v: vertex) { v.force += vec3(0, -9.81, 0) * v.mass }
attribute my_euler(v: vertex) { v.pos = v.pos + dt * v.vel }
rule unsew_faces(n0: <a0>) {
    left  { n0 -a2- n1:<a0> }
    right { n0 -a2- n0  n1 -a2- n1 }
}
"""

GOOD_SCENE = """scene cloth {
    mesh   grid(30, 30, size=(1, 1), tri="alternate")
    init   { gravity }
    fix    v.pos.y > 0.999
    step   {
        force = vec3(0, -9.81, 0) * mass
        gravity
        integrate symplectic_euler
        apply unsew_faces
        apply unsew_faces once
        apply unsew_faces at n0.pos.x > 0.5
    }
    run    20 steps every 5 -> "out/cloth.xdmf" write pos, vel
}
scene other { mesh "mesh.msh"; step { integrate my_euler } run 1 steps }
"""


def codes(text: str, path: str = "s.rules") -> list[tuple[str, int]]:
    first = DECLS.count("\n")
    return [(d.code, d.line - first) for d in errors_of(check_text(DECLS + text, path))]


def test_a_good_scene_passes(tmp_path: Path) -> None:
    (tmp_path / "mesh.msh").write_text("", encoding="utf-8")
    path = str(tmp_path / "s.rules")
    assert errors_of(check_text(DECLS + GOOD_SCENE, path)) == []


@pytest.mark.parametrize(("scene", "expected"), [
    ("scene s { step { gravity } }", [("E-scene-no-mesh", 1)]),
    ("scene s { mesh grid(2, 2)\n mesh grid(3, 3) }", [("E-scene-duplicate-item", 2)]),
    ("scene s { mesh grid(2) }", [("E-generator-args", 1)]),
    ("scene s { mesh grid(2, 2.5) }", [("E-generator-args", 1)]),
    ("scene s { mesh grid(2, 2, sise=(1, 1)) }", [("E-generator-args", 1)]),
    ("scene s { mesh grid(2, 2, size=(1, 1, 1)) }", [("E-generator-args", 1)]),
    ("scene s { mesh polyline(3) }", [("E-mesh-dimension", 1)]),
    ("scene s { mesh spiral(3) }", [("E-unknown-generator", 1)]),
    ("scene s { mesh grid(2, 2)\n init { gravity; unsew_faces } }", [("E-call-topological", 2)]),
    ("scene s { mesh grid(2, 2)\n step { verlet } }", [("E-unknown-rule", 2)]),
    ("scene s { mesh grid(2, 2)\n step { apply gravity } }", [("E-apply-attribute", 2)]),
    ("scene s { mesh grid(2, 2)\n step { integrate leapfrog } }", [("E-unknown-integrator", 2)]),
    ("scene s { mesh grid(2, 2)\n step { apply unsew_faces at n0.pos } }", [("E-type", 2)]),
    ("scene s { mesh grid(2, 2)\n fix v.mass }", [("E-type", 2)]),
    ("scene s { mesh grid(2, 2)\n fix w.fixed }", [("E-unknown-name", 2)]),
    ("scene s { mesh grid(2, 2)\n step { force = vec3(0, 0, 0) * mas } }",
     [("E-unknown-name", 2)]),
    ("scene s { mesh grid(2, 2)\n run 0 steps every 0 }", [("E-run-steps", 2), ("E-run-every", 2)]),
    ('scene s { mesh grid(2, 2)\n run 5 steps -> "o.vtu" write pos, speed }',
     [("E-unknown-embedding", 2)]),
])
def test_scene_mistakes(scene: str, expected: list[tuple[str, int]]) -> None:
    assert codes(scene + "\n") == expected


def test_a_missing_mesh_file_is_an_error(tmp_path: Path) -> None:
    path = str(tmp_path / "s.rules")
    found = errors_of(check_text(DECLS + 'scene s { mesh "nowhere.msh" }\n', path))
    assert [d.code for d in found] == ["E-mesh-missing"]


def test_write_without_output_is_a_warning() -> None:
    diags = check_text(DECLS + "scene s { mesh grid(2, 2); run 5 steps write pos }\n")
    assert [(d.severity, d.code) for d in diags] == [("warning", "W-write-without-output")]


def test_any_number_of_scenes() -> None:
    two = "scene a { mesh grid(2, 2) }\nscene b { mesh grid(3, 3) }\n"
    assert codes(two) == []
    assert codes("") == []


def test_unknown_names_get_suggestions() -> None:
    (d,) = errors_of(check_text(DECLS + "scene s { mesh grid(2, 2); step { gravty } }\n"))
    assert d.hint == "did you mean 'gravity'?"


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_generator_table_matches_the_engine(name: str) -> None:
    gen = GENERATORS[name]
    func = getattr(generators, "polyline" if name == "line" else name)
    params = list(inspect.signature(func).parameters)
    options = [o for o, _ in gen.options]
    assert params[gen.counts:gen.counts + len(options)] == options
    dims = {"grid": 2, "box": 3, "polyline": 1}
    assert gen.dim == dims[func.__name__]


def test_library_warnings_about_user_embeddings_are_not_shown(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from gmrules.rules.check import check_files

    path = tmp_path / "mine.rules"
    path.write_text('gmap 2\nuse "std/topology2d"\nembedding vel : vec3 on vertex = 0\n'
                    "rule grow(n0: <a0,a1>) {\n    left { n0 }\n"
                    "    right { n0:<a0,_> -a1- m0:<_,a2> -a0- m1:<a1,a2> }\n}\n")
    found = check_files([path])
    assert found, "the user's own rule leaves vel (and pos) at their default: a warning"
    assert all(d.file == str(path) for d in found)
    assert {d.severity for d in found} == {"warning"}
