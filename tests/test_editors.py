"""Editor support: the Pygments lexer and the VS Code extension's TextMate grammar.

The lexer tokenises every std file and every example without an error token; its word
lists, and the TextMate grammar's, are the language's (grammar.lark, the built-ins table).
The TextMate grammar is run by a small tokenizer below on two regex engines: Oniguruma (VS
Code's, through ``onigurumacffi``) and Python's ``re``; its regexes are written to mean the
same in both, and the tests check that they do on every shipped file.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterator
from importlib import metadata
from pathlib import Path

import pytest
from gmrules.editors import words as w
from gmrules.editors.lexer import RulesLexer
from gmrules.rules import ast, parser
from gmrules.rules.placement import placement_problem
from pygments.lexers import get_lexer_by_name, get_lexer_for_filename
from pygments.token import Error, Keyword, Name, Number, Operator, String, Token, Whitespace

ROOT = Path(__file__).resolve().parents[1]
VSCODE = ROOT / "editors" / "vscode"
GRAMMAR = VSCODE / "syntaxes" / "rules.tmLanguage.json"
FILES = sorted([*(ROOT / "rules" / "std").glob("*.rules"), *(ROOT / "examples").glob("*.rules")])

SAMPLE = """\
gmap 2  # a comment
use "std/base"
param k = 1e-3, n = 12, h = .5
embedding rest : vec3 on vertex new interpolate
attribute spring(e: edge) when not fixed and true {
    let d = e.a0.pos - e.pos
    e.force += k * normalize(d) * I3
    e.m min= sum(e.<a0,a1>.m)
}
rule split(n0: <a2>) { left { n0 -a0- n1:<_> } right { n0 -a0- n1 } m0 = mix(n0, n1, 0.5) }
scene s { step { apply split once at step > 10 } run 10 steps -> "out/s.pvd" }
"""

#: (text, TextMate scope) pairs the sample must contain
SAMPLE_SCOPES = [
    ("# a comment", "comment.line.number-sign.rules"),
    ('"std/base"', "string.quoted.double.rules"),
    ("1e-3", "constant.numeric.float.rules"),
    (".5", "constant.numeric.float.rules"),
    ("12", "constant.numeric.integer.rules"),
    ("gmap", "keyword.declaration.rules"),
    ("embedding", "keyword.declaration.rules"),
    ("spring", "entity.name.function.rules"),
    ("when", "keyword.control.rules"),
    ("let", "keyword.control.rules"),
    ("step", "keyword.control.rules"),
    ("not", "keyword.operator.logical.rules"),
    ("true", "constant.language.boolean.rules"),
    ("new", "storage.modifier.policy.rules"),
    ("interpolate", "constant.language.policy.rules"),
    ("vec3", "storage.type.rules"),
    ("normalize", "support.function.builtin.rules"),
    ("sum", "support.function.builtin.rules"),
    ("mix", "support.function.builtin.rules"),
    ("I3", "support.constant.rules"),
    ("vertex", "support.constant.cell.rules"),
    ("<a0,a1>", "constant.other.orbit.rules"),
    ("<_>", "constant.other.orbit.rules"),
    ("a0", "variable.language.alpha.rules"),
    ("pos", "variable.other.member.rules"),
    ("-a0-", "keyword.operator.arc.rules"),
    ("+=", "keyword.operator.assignment.compound.rules"),
    ("min=", "keyword.operator.assignment.compound.rules"),
    ("->", "keyword.operator.rules"),
    (">", "keyword.operator.rules"),
]

#: the TextMate repository entries that hold a word list, and the list each must hold
WORD_RULES = {
    "declarations": w.DECLARATIONS,
    "word-operators": w.WORD_OPERATORS,
    "booleans": w.LITERALS,
    "keywords": w.KEYWORDS,
    "types": w.TYPES,
    "builtins": w.BUILTINS,
    "constants": w.CONSTANTS,
    "cells": w.CELLS,
}


# --------------------------------------------------------------------- the word lists


def test_the_words_are_the_parsers_reserved_words_and_the_policies() -> None:
    reserved = {*w.DECLARATIONS, *w.WORD_OPERATORS, *w.LITERALS, *w.KEYWORDS}
    assert reserved == parser.KEYWORDS
    policy = {*w.POLICY, *w.POLICY_WORDS}
    assert policy == {"new", *ast.POLICIES}
    grammar = w.GRAMMAR_WORDS
    assert grammar == reserved | policy


def test_grammar_words_skip_comments_and_regular_expressions() -> None:
    text = '// "hidden" in a comment\nx: "shown" NAME\nSTRING: /"[^"]*"/\nMINEQ: "min="\n'
    assert w.grammar_words(text) == {"shown"}


def test_the_builtins_are_the_tables() -> None:
    from gmrules.rules.builtins import BUILTINS, CONSTANTS, REDUCTIONS

    assert set(w.BUILTINS) == ({*BUILTINS, *REDUCTIONS, "mix", "if"} - set(ast.TYPES))
    assert set(w.CONSTANTS) == set(CONSTANTS)
    assert w.CELLS == ast.CELL_NAMES and w.TYPES == ast.TYPES


def test_every_placement_call_is_a_placement() -> None:
    """``mix`` is highlighted as a built-in because placements call it (placement.py)."""
    mix = parser.parse("rule r(n0: <a0>) { left { n0 } right { n0 } m = mix(n0, n0.a0, 0.5) }")
    mean = parser.parse("rule r(n0: <a0>) { left { n0 } right { n0 } m = mean(n0.<a0>) }")
    for f in (mix, mean):
        assert placement_problem(f.decls[0].places[0].value) is None
    other = parser.parse("rule r(n0: <a0>) { left { n0 } right { n0 } m = norm(n0) }")
    assert placement_problem(other.decls[0].places[0].value) is not None


# ------------------------------------------------------------------------------ Pygments


def _tokens(text: str) -> list[tuple[object, str]]:
    return [(t, v) for t, v in RulesLexer().get_tokens(text) if t is not Whitespace]


@pytest.mark.parametrize("path", FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_pygments_tokenises_every_shipped_file_without_errors(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    tokens = list(RulesLexer(stripnl=False).get_tokens(text))
    errors = [v for t, v in tokens if t in Error]
    assert errors == [], errors[:10]
    assert "".join(v for _, v in tokens) == text  # every character in a token


def test_pygments_token_types_on_a_sample() -> None:
    tokens = _tokens(SAMPLE)
    expected = [
        (Token.Comment.Single, "# a comment"), (String.Double, '"std/base"'),
        (Number.Float, "1e-3"), (Number.Float, ".5"), (Number.Integer, "12"),
        (Keyword.Declaration, "gmap"), (Keyword.Declaration, "attribute"),
        (Name.Function, "spring"), (Keyword, "when"), (Keyword, "let"), (Keyword, "step"),
        (Operator.Word, "not"), (Keyword.Constant, "true"), (Keyword, "new"),
        (Keyword.Pseudo, "interpolate"), (Keyword.Type, "vec3"),
        (Name.Builtin, "normalize"), (Name.Builtin, "sum"), (Name.Builtin, "mix"),
        (Name.Constant, "I3"), (Name.Builtin.Pseudo, "vertex"), (Name.Tag, "<a0,a1>"),
        (Name.Tag, "<_>"), (Name.Tag, "a0"), (Name.Attribute, "pos"), (Operator, "-a0-"),
        (Operator, "+="), (Operator, "min="), (Operator, "->"),
    ]
    missing = [pair for pair in expected if pair not in tokens]
    assert missing == []
    assert (Name, "k") in tokens and (Name, "e") in tokens  # names stay names
    assert (Name.Builtin, "min") not in tokens  # `min=` is an operator, not a call


def test_a_builtin_name_not_called_is_a_name() -> None:
    """A parameter may be named like a built-in: only a call is highlighted as one."""
    assert (Name, "det") in _tokens("param det = 2")
    assert (Name.Builtin, "det") in _tokens("let x = det (m)")


def test_a_character_outside_the_language_is_an_error_token() -> None:
    assert (Error, "$") in _tokens("let x = $")


def test_the_lexer_is_registered_with_pygments() -> None:
    points = {e.name: e.value for e in metadata.entry_points(group="pygments.lexers")}
    assert points.get("rules") == "gmrules.editors.lexer:RulesLexer"
    for alias in ("rules", "gmrules"):
        assert isinstance(get_lexer_by_name(alias), RulesLexer)
    assert isinstance(get_lexer_for_filename("scene.rules"), RulesLexer)


# ----------------------------------------------------------- the VS Code extension's files


def _json(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def test_package_json_names_the_grammar_and_configuration_that_exist() -> None:
    package = _json(VSCODE / "package.json")
    (language,) = package["contributes"]["languages"]
    (grammar,) = package["contributes"]["grammars"]
    assert language["id"] == grammar["language"] == "rules"
    assert language["extensions"] == [".rules"]
    assert (VSCODE / language["configuration"]).is_file()
    assert (VSCODE / grammar["path"]).resolve() == GRAMMAR
    assert _json(GRAMMAR)["scopeName"] == grammar["scopeName"] == "source.rules"
    for name in package["files"]:
        assert (VSCODE / name).is_file(), name


def test_the_language_configuration() -> None:
    config = _json(VSCODE / "language-configuration.json")
    assert config["comments"] == {"lineComment": "#"}
    assert config["brackets"] == [["{", "}"], ["(", ")"]]
    assert {p["open"] + p["close"] for p in config["autoClosingPairs"]} == {"{}", "()", '""'}
    re.compile(config["wordPattern"])
    for pattern in config["indentationRules"].values():
        re.compile(pattern)


def _match_rules(grammar: dict) -> list[dict]:
    """The grammar's rules in the order VS Code tries them, its includes resolved.

    Only ``match`` rules: the grammar has no ``begin``/``end`` rule (nothing in the language
    spans lines), which keeps the tokenizer below exact."""
    out: list[dict] = []

    def walk(patterns: list[dict]) -> None:
        for p in patterns:
            if "include" in p:
                walk([grammar["repository"][p["include"].removeprefix("#")]])
            else:
                assert set(p) <= {"match", "name", "captures", "comment"}, p
                out.append(p)

    walk(grammar["patterns"])
    return out


def test_the_textmate_grammar_is_valid() -> None:
    grammar = _json(GRAMMAR)
    rules = _match_rules(grammar)
    assert len(rules) == len(grammar["repository"])  # every entry is used, once
    for rule in rules:
        re.compile(rule["match"])
        for group in rule.get("captures", {}).values():
            assert set(group) == {"name"}


@pytest.mark.parametrize("entry", sorted(WORD_RULES))
def test_the_textmate_word_lists_are_the_languages(entry: str) -> None:
    match = _json(GRAMMAR)["repository"][entry]["match"]
    (alternation,) = re.findall(r"\(\?:([A-Za-z0-9_|]+)\)", match)
    listed = alternation.split("|")
    expected = WORD_RULES[entry]
    assert sorted(listed) == sorted(expected), (
        f"{entry}: add {sorted(set(expected) - set(listed))}, "
        f"remove {sorted(set(listed) - set(expected))} in {GRAMMAR.relative_to(ROOT)}")


def test_the_textmate_declared_names_follow_declarations() -> None:
    match = _json(GRAMMAR)["repository"]["named-declarations"]["match"]
    (alternation,) = re.findall(r"\\b\(([a-z|]+)\)", match)
    assert set(alternation.split("|")) <= set(w.DECLARATIONS)


# ------------------------------------------------------------------- a TextMate tokenizer

Scanner = Callable[[str, int], "tuple[int, object] | None"]


def _re_scanner(patterns: list[str]) -> Scanner:
    """Python's re: the leftmost match of all patterns, the first pattern on a tie."""
    compiled = [re.compile(p) for p in patterns]

    def scan(line: str, pos: int) -> tuple[int, object] | None:
        found = [(m.start(), i, m) for i, c in enumerate(compiled) if (m := c.search(line, pos))]
        return min(found, key=lambda f: f[:2])[1:] if found else None

    return scan


def _onig_scanner(patterns: list[str]) -> Scanner:
    """Oniguruma's regex set, as VS Code's scanner searches it (leftmost, then first)."""
    onig = pytest.importorskip("onigurumacffi")
    regset = onig.compile_regset(*patterns)

    def scan(line: str, pos: int) -> tuple[int, object] | None:
        index, m = regset.search(line, pos)
        return None if m is None else (index, m)

    return scan


ENGINES = {"oniguruma": _onig_scanner, "re": _re_scanner}


def _tokenize(text: str, engine: str) -> Iterator[tuple[str, str | None]]:
    """(text, scope) of every match of the grammar in ``text``, line by line, and of each of
    its captured groups; what no rule matches comes as (text, None)."""
    rules = _match_rules(_json(GRAMMAR))
    scan = ENGINES[engine]([r["match"] for r in rules])
    for line in text.splitlines():
        pos = 0
        while pos < len(line):
            found = scan(line, pos)
            if found is None:
                yield line[pos:], None
                break
            index, m = found
            start, end = m.span()
            assert end > start, (rules[index], line)
            if start > pos:
                yield line[pos:start], None
            rule = rules[index]
            if "name" in rule:
                yield m.group(), rule["name"]
            for group, capture in rule.get("captures", {}).items():
                if m.group(int(group)):
                    yield m.group(int(group)), capture["name"]
            pos = end


@pytest.mark.parametrize("engine", sorted(ENGINES))
def test_the_textmate_scopes_on_a_sample(engine: str) -> None:
    tokens = list(_tokenize(SAMPLE, engine))
    missing = [pair for pair in SAMPLE_SCOPES if pair not in tokens]
    assert missing == []
    assert ("k", "variable.other.rules") in tokens
    assert ("min", "support.function.builtin.rules") not in tokens


@pytest.mark.parametrize("path", FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_the_textmate_grammar_covers_every_shipped_file_alike_on_both_engines(
        path: Path) -> None:
    """Every character but blanks is in a scope, and Oniguruma and re agree token by
    token (so the grammar's regexes are re-compatible, as its comment says)."""
    text = path.read_text(encoding="utf-8")
    on_re = list(_tokenize(text, "re"))
    gaps = [t for t, scope in on_re if scope is None and t.strip()]
    assert gaps == []
    pytest.importorskip("onigurumacffi")
    assert list(_tokenize(text, "oniguruma")) == on_re
