"""The shipped parse tables (rules/grammar_tables.py) are those of grammar.lark, and parse
exactly as a parser built from the grammar does."""

from __future__ import annotations

from pathlib import Path

import lark
import pytest
from gmrules.rules import grammar_tables, parser, tables
from gmrules.rules.errors import RulesSyntaxError

ROOT = Path(__file__).resolve().parents[1]
FILES = sorted([*ROOT.glob("rules/std/*.rules"), *ROOT.glob("examples/*.rules")])
BAD = [
    "scene s { step { run } }",
    "rule r(n0: <a0>) { left { n0 -a2- } right { } }",
    "param x = ",
    "attribute a(v: vertex) { v.pos = v.pos + }",
    "scene s { init { a; b }",
    "gmap 2\nparam 3 = 4",
]


def test_tables_are_of_this_grammar() -> None:
    """Fails after an edit of grammar.lark until the tables are written again
    (``PYTHONHASHSEED=0 python -m gmrules.rules.tables``)."""
    assert tables.grammar_digest() == grammar_tables.GRAMMAR_SHA256


def test_the_parser_uses_the_tables_with_this_lark(monkeypatch: pytest.MonkeyPatch) -> None:
    if lark.__version__ != grammar_tables.LARK_VERSION:
        pytest.skip(f"tables written by lark {grammar_tables.LARK_VERSION}, lark "
                    f"{lark.__version__} installed: the parser builds its own")

    def no_build() -> lark.Lark:
        raise AssertionError("the parser was built from the grammar")

    monkeypatch.setattr(parser, "build_lark", no_build)
    parser._lark.cache_clear()
    try:
        assert parser.parse("gmap 3\nparam dt = 1e-3").decls[0].dim == 3
    finally:
        parser._lark.cache_clear()


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_same_trees_as_a_parser_built_from_the_grammar(path: Path) -> None:
    text = path.read_text()
    assert parser._lark().parse(text) == _built().parse(text)


@pytest.mark.parametrize("text", BAD)
def test_same_errors_as_a_parser_built_from_the_grammar(text: str,
                                                        monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    with pytest.raises(RulesSyntaxError) as shipped:
        parser.parse(text)
    parser._lark.cache_clear()
    monkeypatch.setattr(grammar_tables, "GRAMMAR_SHA256", "stale")
    try:
        with pytest.raises(RulesSyntaxError) as built:
            parser.parse(text)
    finally:
        parser._lark.cache_clear()
    assert str(shipped.value) == str(built.value)


def test_stale_tables_are_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tables of another grammar (or lark) are ignored: the parser is built from the
    grammar and still parses."""
    calls = []
    real = parser.build_lark

    def spy() -> lark.Lark:
        calls.append(1)
        return real()

    monkeypatch.setattr(parser, "build_lark", spy)
    monkeypatch.setattr(grammar_tables, "LARK_VERSION", "0.0.0")
    parser._lark.cache_clear()
    try:
        assert parser.parse("gmap 2\nparam dt = 1e-3").decls[0].dim == 2
    finally:
        parser._lark.cache_clear()
    assert calls == [1]


_BUILT: list[lark.Lark] = []


def _built() -> lark.Lark:
    if not _BUILT:
        _BUILT.append(parser.build_lark())
    return _BUILT[0]
