"""The language accepts what the engine runs and names what it cannot: ``apply r once at``,
a missing ``}`` before a reserved word, keywords used as names (still their own error), long
chains of lets."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.runner import Runner, setup_scene
from gmrules.rules import ast, builtins, check_values
from gmrules.rules.check import check_files, check_text
from gmrules.rules.errors import RulesSyntaxError
from gmrules.rules.parser import parse
from gmrules.rules.printer import format_file

SCENE = """gmap 2
use "std/topology2d"
scene s {
    mesh grid(3, 3)
    step { apply split_edge once at n0.pos.x > 0.5 }
    run 3 steps
}
"""


def test_apply_once_at_parses_and_prints_back() -> None:
    f = parse(SCENE)
    step = f.decls[2].items[1]
    item = step.items[0]
    assert (item.rule, item.mode) == ("split_edge", "once")
    assert isinstance(item.at, ast.BinOp)
    assert parse(format_file(f)).decls == f.decls


def test_a_missing_brace_names_the_unclosed_one() -> None:
    text = "scene s {\n  mesh polyline(3)\n  step { spring\n  run 3 steps\n}\n"
    with pytest.raises(RulesSyntaxError) as err:
        parse(text)
    assert (err.value.line, err.value.col, err.value.code) == (4, 3, "E-missing-brace")
    assert "line 3, column 8" in (err.value.diagnostic.hint or "")


def test_a_missing_brace_before_a_declaration() -> None:
    text = "attribute a(v: vertex) {\n  v.x = 1\n\nattribute b(v: vertex) { }\n"
    with pytest.raises(RulesSyntaxError) as err:
        parse(text)
    assert (err.value.line, err.value.code) == (4, "E-missing-brace")
    assert "line 1, column 24" in (err.value.diagnostic.hint or "")


@pytest.mark.parametrize("text", [
    "attribute a(v: vertex) { let run = 1 }",
    "scene s { step { let } }",
])
def test_a_keyword_used_as_a_name_is_still_that_error(text: str) -> None:
    with pytest.raises(RulesSyntaxError) as err:
        parse(text)
    assert err.value.code == "E-keyword-name"


def _let_chain_scene(tmp_path: Path, n: int) -> Path:
    lets = "\n".join(f"    let a{i} = a{i - 1} + 1.0" for i in range(1, n))
    path = tmp_path / "chain.rules"
    path.write_text(f"""gmap 1
embedding pos : vec3 on vertex
embedding q : float on vertex = 0
attribute chain(v: vertex) {{
    let a0 = v.q
{lets}
    v.q = a{n - 1}
}}
scene s {{
    mesh polyline(3, length=1)
    step {{ chain }}
    run 2 steps -> "out/chain.pvd" write q
}}
""")
    return path


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_chain_of_250_lets_runs(tmp_path: Path, backend: str) -> None:
    """Each back end resolves the lets a value reads in order, not by recursing through
    the whole chain (which hit Python's recursion limit near 250 lets)."""
    path = _let_chain_scene(tmp_path, 250)
    assert [d for d in check_files([path]) if d.severity == "error"] == []
    setup = setup_scene(path)
    Runner(setup, RunOptions(backend=backend, out_dir=tmp_path)).run()
    assert np.array_equal(setup.gmap.values("q"), np.full(4, 2 * 249.0))


# ------------------------------------------------- check rejects what run rejects

def _codes(text: str, path: str = "<string>") -> list[tuple[int, str]]:
    return [(d.line, d.code) for d in check_text(text, path)]


CLOTH = """gmap 2
use "std/van_gelder"
use "std/mass2d"
use "std/topology2d"
param young = 4.0e4, thickness = 0.0005, density = 0.3, dt = 0.0005
embedding strain : float on <a0> = 0
scene cloth {{
    mesh grid(4, 4)
    init {{ {init} }}
    step {{ {step} }}
    run 20 steps every 5 -> "out/cloth.pvd" write {write}
}}
"""
GOOD_STEP = "force = vec3(gx, gy, gz) * mass; face_spring; integrate verlet"


def cloth(init: str = "rest_state; van_gelder; corner_mass; lump_mass",
          step: str = GOOD_STEP, write: str = "pos, vel") -> str:
    return CLOTH.format(init=init, step=step, write=write)


def test_the_cloth_scene_is_clean() -> None:
    assert _codes(cloth()) == []


@pytest.mark.parametrize("item", ["apply split_edge", "apply split_edge once",
                                  "integrate verlet"])
def test_init_cannot_apply_or_integrate(item: str) -> None:
    assert _codes(cloth(init=f"rest_state; {item}")) == [(9, "E-init-item")]


def test_write_of_an_embedding_on_any_orbit_checks() -> None:
    """``strain`` is on <a0>: written as the cell data of a line block (rules/outputs.py)."""
    assert _codes(cloth(write="pos, strain")) == []
    assert _codes(cloth(write="pos, nope"))[0][1] == "E-unknown-embedding"


def test_forces_without_integrate_warn() -> None:
    diags = check_text(cloth(step="force = vec3(gx, gy, gz) * mass; face_spring"))
    assert [(d.line, d.code, d.severity) for d in diags] == [(10, "W-no-integrate",
                                                               "warning")]


@pytest.fixture
def numba_less_eigvalsh(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """``eigvalsh`` as a built-in without a numba expansion (every built-in has one today),
    for the tests of what happens to such a built-in."""
    b = builtins.BUILTINS["eigvalsh"]
    monkeypatch.setitem(builtins.BUILTINS, "eigvalsh",
                        dataclasses.replace(b, numba=False, expand=(None,)))
    check_values._numba_less.cache_clear()
    yield
    check_values._numba_less.cache_clear()


def test_a_builtin_numba_cannot_run_warns(numba_less_eigvalsh: None) -> None:
    text = ("gmap 2\nembedding m : mat3 on face\nembedding w : vec3 on face\n"
            "attribute b(f: face) { f.w = eigvalsh(f.m) }\n")
    assert _codes(text) == [(4, "W-numba-unsupported")]


def test_every_builtin_has_a_numba_version() -> None:
    assert check_values._numba_less() == frozenset()


@pytest.mark.parametrize(("expr", "bad"), [
    ("3037000500 * 3037000500", True), ("9223372036854775807 + 1", True),
    ("-9223372036854775807 - 2", True), ("3037000499 * 3037000499", False),
    ("3037000500 * 3037000500.0", False)])
def test_integer_constants_that_wrap_are_errors(expr: str, bad: bool) -> None:
    text = f"gmap 2\nembedding k : float on vertex\nattribute a(v: vertex) {{ v.k = {expr} }}\n"
    assert _codes(text) == ([(3, "E-int-overflow")] if bad else [])


@pytest.mark.parametrize("lib", ["std/topology3d", "std/mass1d"])
def test_a_library_of_another_dimension_is_one_error_at_the_use(lib: str) -> None:
    text = f'gmap 2\nuse "std/van_gelder"\n\nuse "{lib}"\n'
    diags = check_text(text, "scene.rules")
    assert [(d.file, d.line, d.code) for d in diags] == [("scene.rules", 4, "E-use-dimension")]


def test_a_library_of_another_dimension_without_gmap_in_the_user_file() -> None:
    diags = check_text('use "std/van_gelder"\nuse "std/topology3d"\n', "scene.rules")
    assert [(d.file, d.line, d.code) for d in diags] == [("scene.rules", 2, "E-use-dimension")]


# ---------------------------------------------------------- run-time warnings

def _run(tmp_path: Path, text: str) -> list[str]:
    path = tmp_path / "scene.rules"
    path.write_text(text)
    warnings: list[str] = []
    Runner(setup_scene(path), RunOptions(backend="numpy", out_dir=tmp_path,
                                         on_warning=warnings.append)).run()
    return warnings


def test_apply_once_at_applies_one_match_where_the_condition_holds(tmp_path: Path) -> None:
    path = tmp_path / "scene.rules"
    path.write_text(SCENE)
    setup = setup_scene(path)
    edges = setup.gmap.count_cells("edge")
    Runner(setup, RunOptions(backend="numpy", out_dir=tmp_path)).run()
    assert setup.gmap.count_cells("edge") == edges + 3  # one split per step
    # every new vertex is the midpoint of an edge with an end at x > 0.5 (so x >= 0.5);
    # without the condition the first match splits an edge at x = 1/6
    x = setup.gmap.values("pos")[:, 0]
    assert x.shape[0] == 16 + 3
    assert int(np.sum(x < 0.5 - 1e-9)) == 8


def test_a_rule_whose_left_graph_never_matches_warns_once_with_the_reason(
        tmp_path: Path) -> None:
    warnings = _run(tmp_path, """gmap 2
use "std/topology2d"
scene s {
    mesh grid(3, 3)
    step { apply remove_face at n0.pos.x > 0.5 }
    run 3 steps
}
""")
    found = [w for w in warnings if "remove_face matched nothing" in w]
    assert len(found) == 1 and "a2-free" in found[0]


def test_free_vertices_without_mass_warn(tmp_path: Path) -> None:
    warnings = _run(tmp_path, """gmap 1
use "std/mass_spring"
use "std/mass1d"
param ks = 500.0, kd = 0.05, cv = 0.0001
param line_density = 0.0
param dt = 0.0005
scene rope {
    mesh polyline(4, length=1)
    init { rest_state; edge_springs_constant; segment_mass; lump_mass }
    fix v.pos.x < 0.001
    step { force = vec3(gx, gy, gz) * mass; spring; integrate symplectic_euler }
    run 2 steps
}
""")
    assert [w for w in warnings if "mass <= 0" in w and "[1, 2, 3, 4]" in w]


def test_a_number_is_spread_over_a_mat3_default() -> None:
    """The hint of a bad default says a number is spread over a vec3 or mat3: ``= 0`` on a
    mat3 is the zero matrix (it was an error), a vec3 is still no mat3."""
    text = "gmap 2\nembedding m : mat3 on face = {default}\n"
    assert _codes(text.format(default="0")) == []
    assert _codes(text.format(default="0.5")) == []
    assert _codes(text.format(default="vec3(1, 2, 3)")) == [(2, "E-type")]


def test_a_rule_numba_cannot_compile_runs_on_numpy_as_the_warning_says(
        tmp_path: Path, numba_less_eigvalsh: None) -> None:
    path = tmp_path / "eig.rules"
    path.write_text("""gmap 2
embedding pos : vec3 on vertex
embedding m : mat3 on vertex = 0
embedding w : vec3 on vertex = 0
attribute grow(v: vertex) { v.m = v.m + outer(v.pos, v.pos) + I3 }
attribute spectrum(v: vertex) { v.w = eigvalsh(v.m) }
scene s {
    mesh grid(2, 2)
    step { grow; spectrum }
    run 3 steps -> "o.pvd" write w
}
""")
    assert [c for _, c in _codes(path.read_text())] == ["W-numba-unsupported"]
    results = {}
    for backend in ("numba", "numpy"):
        setup = setup_scene(path)
        runner = Runner(setup, RunOptions(backend=backend, out_dir=tmp_path / backend))
        runner.run()
        kernels = {i.name: i.kernel.backend for i in runner.plan.step if i.kernel}
        assert kernels["spectrum"] == "numpy"  # the fallback the warning announces
        results[backend] = setup.gmap.values("w").copy()
    assert np.array_equal(results["numba"], results["numpy"])
    assert np.all(results["numpy"][:, 0] >= 3.0 - 1e-12)  # 3 (I3, three steps) + outer >= 0


@pytest.mark.parametrize(("stmt", "warns"), [
    ("v.n = v.n * 3", True), ("v.n = v.n * v.n", True), ("v.n += v.n * 2", True),
    ("v.n = (v.n + 1) * 2", True), ("v.n = 2 * sum(v.<a1,a2>.n)", True),
    ("let m = v.n\n v.n = m * 3", True),
    ("v.n = v.n + 3", False), ("v.n = 3 * 4", False), ("v.x = v.n * 3", False),
    ("v.n = v.k * 3", False)])
def test_int_products_that_grow_warn(stmt: str, warns: bool) -> None:
    """An int written back from a product of itself grows geometrically and wraps; a product
    of other values, or a sum, does not grow that way."""
    text = ("gmap 2\nembedding n : int on vertex = 1\nembedding k : int on vertex = 1\n"
            "embedding x : float on vertex = 0\n"
            f"attribute grow(v: vertex) {{\n {stmt}\n}}\n")
    codes = [c for _, c in _codes(text)]
    assert codes == (["W-int-wrap"] if warns else [])


def test_a_wrapped_int_product_is_what_the_warning_says(tmp_path: Path) -> None:
    """The run does wrap (no error): 3^40 > 2^63, so 40 steps of n = n * 3 leave the range."""
    path = tmp_path / "grow.rules"
    path.write_text("gmap 1\nembedding pos : vec3 on vertex\nembedding n : int on vertex = 1\n"
                    "attribute grow(v: vertex) { v.n = v.n * 3 }\n"
                    "scene s {\n  mesh line(1)\n  step { grow }\n"
                    "  run 40 steps -> \"o.pvd\" write n\n}\n")
    assert [c for _, c in _codes(path.read_text())] == ["W-int-wrap"]
    setup = setup_scene(path)
    Runner(setup, RunOptions(backend="numpy", out_dir=tmp_path)).run()
    assert np.all(setup.gmap.values("n") != 3**40)  # wrapped: the warning is not idle
