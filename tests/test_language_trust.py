"""The language accepts what the engine runs and names what it cannot: ``apply r once at``,
a missing ``}`` before a reserved word, and keywords used as names (still their own error)."""

from __future__ import annotations

import pytest
from gmrules.rules import ast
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
