"""The printer: ``parse(format_file(f)) == f``, with the fewest parentheses."""

from __future__ import annotations

import pytest
from gmrules.rules import ast
from gmrules.rules.parser import parse
from gmrules.rules.printer import format_expr, format_file
from hypothesis import given
from rules_strategies import expressions, files
from test_parser import DESIGN_EXAMPLES, DESIGN_GUARD


def expr(text: str) -> ast.Expr:
    decl = parse(f"param x = {text}").decls[0]
    assert isinstance(decl, ast.ParamDecl)
    return decl.params[0].value


@pytest.mark.parametrize("text", [*DESIGN_EXAMPLES, DESIGN_GUARD, "\n".join(DESIGN_EXAMPLES)])
def test_design_examples_round_trip(text: str) -> None:
    f = parse(text)
    printed = format_file(f)
    assert parse(printed) == f
    assert format_file(parse(printed)) == printed  # printing is a fixed point


@pytest.mark.parametrize(
    ("text", "printed"),
    [
        ("((a + b)) * c", "(a + b) * c"),
        ("a + (b * c)", "a + b * c"),
        ("(a - b) - c", "a - b - c"),
        ("a - (b - c)", "a - (b - c)"),
        ("a / (b * c)", "a / (b * c)"),
        ("(a ^ b) ^ c", "(a^b)^c"),
        ("a ^ (b ^ c)", "a^b^c"),
        ("(-a) ^ 2", "(-a)^2"),
        ("-(a ^ 2)", "-a^2"),
        ("2 ^ (-a)", "2^-a"),
        ("-(-a)", "- -a"),
        ("-(a * b)", "-(a * b)"),
        ("(-a) * b", "-a * b"),
        ("not (a and b)", "not (a and b)"),
        ("(not a) and b", "not a and b"),
        ("(a or b) and c", "(a or b) and c"),
        ("a or (b and c)", "a or b and c"),
        ("(a < b) == c", "(a < b) == c"),
        ("a < (not b)", "a < (not b)"),
        ("(a + b).x", "(a + b).x"),
        ("(1).x", "(1).x"),
        ("f(a, (b, c), k = (1,))", "f(a, (b, c), k=(1,))"),
        ("x.<a0, _>.pos", "x.<a0,_>.pos"),
    ],
)
def test_minimal_parentheses(text: str, printed: str) -> None:
    assert format_expr(expr(text)) == printed
    assert expr(printed) == expr(text)


def test_statement_target_in_parentheses() -> None:
    f = ast.File(
        (
            ast.AttributeRule(
                "a",
                "v",
                ast.CellRef("vertex"),
                (
                    ast.Let("x", ast.Name("y")),
                    ast.Assign(ast.Attr(ast.BinOp("+", ast.Name("p"), ast.Name("q")), "z"), "=",
                               ast.Num(1, "1")),
                ),
            ),
        )
    )
    assert parse(format_file(f)) == f


def test_strings_that_text_cannot_hold() -> None:
    with pytest.raises(ValueError):
        format_file(ast.File((ast.Use('a"b'),)))


@given(expressions)
def test_expression_round_trip(e: ast.Expr) -> None:
    assert expr(format_expr(e)) == e


@given(files)
def test_file_round_trip(f: ast.File) -> None:
    assert parse(format_file(f)) == f


def test_integrate_options_round_trip() -> None:
    text = ("gmap 1\nparam k = 3\nscene s {\n    mesh polyline(2)\n    step {\n"
            "        integrate static(tol=1e-10, maxiter=k)\n    }\n}\n")
    f = parse(text)
    printed = format_file(f)
    assert "integrate static(tol=1e-10, maxiter=k)" in printed
    assert parse(printed) == f
    step = f.decls[-1].items[1]
    assert [k for k, _ in step.items[0].options] == ["tol", "maxiter"]
