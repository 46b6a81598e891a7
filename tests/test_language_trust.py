"""The language accepts what the engine runs and names what it cannot: ``apply r once at``,
a missing ``}`` before a reserved word, keywords used as names (still their own error), long
chains of lets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.runner import Runner, setup_scene
from gmrules.rules import ast
from gmrules.rules.check import check_files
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
