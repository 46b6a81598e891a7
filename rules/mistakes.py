"""The table of common mistakes in `.rules` files and the message each one gets.

Each :class:`Mistake` carries the bad snippets it is about; ``tests/test_syntax_errors.py``
walks the whole table and checks that every snippet gets its entry's code.  Entries are matched
on the structured facts of the parse error (:class:`ErrorInfo`: the token, what the parser
state accepts, the text that follows) and never on the text of an exception message.

An entry without ``when`` matches an error raised in the same parser state as one of its
examples (and, unless ``any_token``, at a token of the same type), as lark's
``match_examples`` does.  Entries whose ``when`` is :func:`raised_by_parser` are not matched
here: the parser raises them itself (unknown type, keyword used as a name...), and keeps its
message and hint in this one table.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["MISTAKES", "ErrorInfo", "Mistake", "by_code", "find", "raised_by_parser",
           "unclosed_before"]


@dataclass(frozen=True)
class ErrorInfo:
    """What is known about one syntax error.

    Attributes:
        kind: ``"token"`` (a token the grammar does not allow there), ``"chars"`` (text that
            starts no token at all) or ``"eof"`` (the file ends too early).
        state: the LALR parser state, or None.
        token_type: the grammar terminal of the offending token (``"$END"`` at end of file).
        token_value: the offending text as written (one character for ``"chars"``).
        expected: what the parser accepted there, each as written for string terminals
            (``"}"``, ``"steps"``) or by terminal name for the others (``"NAME"``, ``"ARC"``).
        rest: the source text from the error position on.
        line: 1-based line of the error.
        col: 1-based column of the error.
    """

    kind: str
    state: int | None
    token_type: str
    token_value: str
    expected: frozenset[str]
    rest: str
    line: int
    col: int


Predicate = Callable[[ErrorInfo], bool]
Details = Callable[[ErrorInfo, str], dict[str, str]]


def raised_by_parser(info: ErrorInfo) -> bool:
    """Marks an entry that the parser raises itself: never matched on a lark error."""
    return False


def _no_details(info: ErrorInfo, text: str) -> dict[str, str]:
    return {}


@dataclass(frozen=True)
class Mistake:
    """One common mistake.

    Attributes:
        code: the stable diagnostic code.
        message: the message, a format string over ``{token}`` (the offending text),
            ``{expected}`` and the fields ``details`` adds.
        hint: the hint line (same format fields), or None.
        examples: bad snippets that must get this entry.
        when: a predicate on the error; None matches by parser state like the examples'.
        any_token: with ``when=None``, match on the parser state alone.
        details: extra format fields computed from the error and the whole text.
    """

    code: str
    message: str
    hint: str | None
    examples: tuple[str, ...]
    when: Predicate | None = None
    any_token: bool = False
    details: Details = field(default=_no_details)

    def extra(self, info: ErrorInfo, text: str) -> dict[str, str]:
        """The extra format fields of this entry's message for one error."""
        return self.details(info, text)


# --------------------------------------------------------------------------- predicates


def _eof_expecting(spelling: str) -> Predicate:
    return lambda info: info.kind == "eof" and spelling in info.expected


def _token_is(value: str, rest: str | None = None, expecting: str | None = None) -> Predicate:
    def pred(info: ErrorInfo) -> bool:
        return (
            info.kind == "token"
            and info.token_value == value
            and (rest is None or re.match(rest, info.rest) is not None)
            and (expecting is None or expecting in info.expected)
        )

    return pred


def _bad_arc(info: ErrorInfo) -> bool:
    return info.kind == "token" and "ARC" in info.expected and info.token_value in {"-", "->"}


def _arc_without_a(info: ErrorInfo) -> bool:
    return _bad_arc(info) and re.match(r"-\s*[0-9]+\s*-", info.rest) is not None


def _number_in_orbit(info: ErrorInfo) -> bool:
    return info.kind == "token" and "ALPHA" in info.expected and info.token_value.isdigit()


def _expects_only(spelling: str) -> Predicate:
    return lambda info: info.expected == frozenset({spelling})


def _chars(pattern: str) -> Predicate:
    return lambda info: info.kind == "chars" and re.match(pattern, info.rest) is not None


# ------------------------------------------------------------------------------ details


def unclosed_before(text: str, opening: str = "{", closing: str = "}") -> tuple[int, int] | None:
    """(line, column) of the innermost ``opening`` bracket of ``text`` that is never closed,
    or None (brackets in comments and strings do not count)."""
    stack: list[tuple[int, int]] = []
    line, col = 1, 0
    in_comment = in_string = False
    for ch in text:
        col += 1
        if ch == "\n":
            line, col = line + 1, 0
            in_comment = in_string = False
        elif in_comment:
            continue
        elif in_string:
            in_string = ch != '"'
        elif ch == "#":
            in_comment = True
        elif ch == '"':
            in_string = True
        elif ch == opening:
            stack.append((line, col))
        elif ch == closing and stack:
            stack.pop()
    return stack[-1] if stack else None


def _unclosed(opening: str, closing: str) -> Details:
    """Details naming the innermost bracket that is never closed."""

    def details(info: ErrorInfo, text: str) -> dict[str, str]:
        found = unclosed_before(text, opening, closing)
        where = f"line {found[0]}, column {found[1]}" if found else "an earlier line"
        return {"open": where}

    return details


def _arc_alpha(info: ErrorInfo, text: str) -> dict[str, str]:
    found = re.match(r"-\s*([0-9]+)", info.rest)
    return {"alpha": found.group(1) if found else "0"}


def _first_char(info: ErrorInfo, text: str) -> dict[str, str]:
    ch = info.token_value
    shown = f"'{ch}'" if ch.isprintable() and not ch.isspace() else f"U+{ord(ch):04X}"
    return {"char": shown}


def _operator(info: ErrorInfo, text: str) -> dict[str, str]:
    op = info.rest[:2] if info.rest[:2] in ("&&", "||") else info.rest[:1]
    word = {"&&": "and", "||": "or", "&": "and", "|": "or", "!": "not"}[op]
    return {"op": op, "word": word}


_RULE_SHAPE = "rule r(n0: <a0>) {{ left {{ n0 -a2- n1:<a0> }} right {{ n0 -a2- n0  n1 -a2- n1 }} }}"

MISTAKES: tuple[Mistake, ...] = (
    Mistake(
        "E-unterminated-string",
        "unterminated string",
        'close the string with " on the same line',
        ('use "std/mass_spring', 'scene s {\n  mesh "a.msh\n}\n'),
        when=_chars(r'"[^"\n]*(\n|$)'),
    ),
    Mistake(
        "E-c-operator",
        "'{op}' is not an operator of the rules language",
        "write '{word}'",
        (
            "rule r(n0: <a0>) when n0.x > 1 && n0.y > 1 { left { n0 } right { n0 } }",
            "attribute a(v: vertex) { let b = v.f || v.g }",
            "attribute a(v: vertex) when !v.fixed { }",
        ),
        when=_chars(r"(&|\||!(?!=))"),
        details=_operator,
    ),
    Mistake(
        "E-unknown-char",
        "unexpected character {char}",
        "this character has no meaning in a .rules file",
        ("gmap 2 @", "param a = 1 $ 2", "param a = 'x'", "param b = 1 ° 2"),
        when=lambda info: info.kind == "chars",
        details=_first_char,
    ),
    Mistake(
        "E-keyword-name",
        "'{token}' is a reserved word and cannot be used as a name",
        "rename it, for example '{token}_'",
        ("embedding step : float on vertex", "attribute a(at: vertex) { }", "param left = 1"),
        when=raised_by_parser,
    ),
    Mistake(
        "E-walrus",
        "':=' is not an assignment",
        "write '=', as in: param dt = 1e-3",
        (
            "param dt := 1e-3",
            "attribute a(v: vertex) { let x := 1 }",
            "attribute a(v: vertex) { v.x := 1 }",
        ),
        when=_token_is(":", rest=r":="),
    ),
    Mistake(
        "E-arc-alpha",
        "an alpha is written with its 'a': -a{alpha}-",
        "write the arc as n0 -a{alpha}- n1",
        (
            "rule r(n0: <a0>) { left { n0 -0- n1 } right { n0 } }",
            "rule r(n0: <a0>) { left { n0:<a1> -2- n1 } right { n0 } }",
        ),
        when=_arc_without_a,
        details=_arc_alpha,
    ),
    Mistake(
        "E-bad-arc",
        "'{token}' is not an arc",
        "an arc is a dash, the alpha and a dash, with no spaces: n0 -a0- n1",
        (
            "rule r(n0: <a0>) { left { n0 -> n1 } right { n0 } }",
            "rule r(n0: <a0>) { left { n0 -- n1 } right { n0 } }",
            "rule r(n0: <a0>) { left { n0 - a0 - n1 } right { n0 } }",
            "rule r(n0: <a0>) { left { n0 -a0- n1 -> n2 } right { n0 } }",
        ),
        when=_bad_arc,
    ),
    Mistake(
        "E-orbit-alpha",
        "an alpha in an orbit is written a{token}, not {token}",
        "write the orbit as <a0,a2>",
        ("embedding k : float on <0>", "rule r(n0: <a0, 2>) { left { n0 } right { n0 } }"),
        when=_number_in_orbit,
    ),
    Mistake(
        "E-embedding-colon",
        "missing ':' between the embedding's name and its type",
        "write: embedding pos : vec3 on vertex",
        (
            "embedding pos vec3 on vertex",
            "embedding mass float on vertex = 1",
            "embedding pos on vertex",
        ),
        any_token=True,
    ),
    Mistake(
        "E-unknown-type",
        "unknown type '{token}'",
        "the types are bool, int, float, vec3 and mat3",
        ("embedding p : vector on vertex", "embedding m : double on vertex = 0"),
        when=raised_by_parser,
    ),
    Mistake(
        "E-unknown-orbit",
        "unknown orbit '{token}'",
        "write a cell name (vertex, edge, face, volume, component) or an orbit such as <a0,a2>",
        ("embedding p : vec3 on vertx", "attribute a(e: edges) { }"),
        when=raised_by_parser,
    ),
    Mistake(
        "E-missing-steps",
        "missing 'steps' after the number of steps",
        'write: run 100 steps every 10 -> "out/result.xdmf"',
        ("scene s { run 100 every 10 }", 'scene s { run 100 -> "out.xdmf" }', "scene s { run 5"),
        when=lambda info: "steps" in info.expected,
    ),
    Mistake(
        "E-assign-in-condition",
        "'=' assigns; a comparison is written '=='",
        "write the condition with '==', as in: when n0.x == 1",
        (
            "rule r(n0: <a0>) when n0.x = 1 { left { n0 } right { n0 } }",
            "attribute a(v: vertex) when v.fixed = true { }",
            "scene s { fix v.pos.y = 0 }",
        ),
        when=_token_is("=", expecting="=="),
    ),
    Mistake(
        "E-rule-left",
        "a rule's body starts with its left graph",
        "write: " + _RULE_SHAPE,
        ("rule r(n0: <a0>) { right { n0 } }", "rule r(n0: <a0>) { n0 -a0- n1 }"),
        when=_expects_only("left"),
    ),
    Mistake(
        "E-rule-right",
        "the left graph must be followed by the right graph",
        "write: " + _RULE_SHAPE,
        ("rule r(n0: <a0>) { left { n0 } }", "rule r(n0: <a0>) { left { n0 } n0.pos = 1 }"),
        when=_expects_only("right"),
    ),
    Mistake(
        "E-unclosed-paren",
        "unexpected end of file: missing ')'",
        "the '(' at {open} is never closed",
        ("param a = (1 + 2", "attribute a(v: vertex) { let x = f(1, (2 + 3)"),
        when=lambda info: info.kind == "eof" and ")" in info.expected and "}" not in info.expected,
        details=_unclosed("(", ")"),
    ),
    Mistake(
        "E-unclosed-brace",
        "unexpected end of file: missing '}}'",
        "the '{{' at {open} is never closed",
        (
            "attribute a(v: vertex) {\n    v.x = 1\n",
            "scene s {\n  step { spring }\n",
            "rule r(n0: <a0>) { left { n0 } right { n0 }",
        ),
        when=_eof_expecting("}"),
        details=_unclosed("{", "}"),
    ),
    Mistake(
        "E-positional-after-keyword",
        "a positional argument follows a keyword argument",
        "put positional arguments first, as in: grid(30, 30, size=(1, 1))",
        ("scene s { mesh grid(size=(1, 1), 30) }",),
        when=raised_by_parser,
    ),
    Mistake(
        "E-too-deep",
        "expression nested too deeply (more than {limit} levels)",
        "split it into smaller parts with 'let'",
        ("param a = " + "-" * 300 + "1", "param a = " + "(-" * 300 + "1" + ")" * 300),
        when=raised_by_parser,
    ),
    Mistake(
        "E-bad-number",
        "the number '{token}...' has too many digits",
        None,
        ("gmap " + "9" * 5000,),
        when=raised_by_parser,
    ),
    Mistake(
        "E-number-range",
        "the number '{token}' is too large",
        "integers go up to 9223372036854775807 (2^63 - 1) and floats to about 1.8e308",
        ("param a = 9223372036854775808", "param a = 1e400",
         "attribute a(v: vertex) { v.k = 99999999999999999999 }"),
        when=raised_by_parser,
    ),
    Mistake(
        "E-missing-brace",
        "'{token}' cannot appear here: a '}}' is missing before it",
        "the '{{' at {open} is never closed",
        (
            "scene s {\n  mesh polyline(3)\n  step { spring\n  run 3 steps\n}\n",
            "attribute a(v: vertex) {\n  v.x = 1\nattribute b(v: vertex) { }\n",
        ),
        when=raised_by_parser,
    ),
    Mistake(
        "E-encoding",
        "the file is not valid UTF-8 (byte {token})",
        "save the file as UTF-8",
        (),
        when=raised_by_parser,
    ),
)
"""Every known mistake, most specific first: the first entry that matches wins."""

_BY_CODE = {m.code: m for m in MISTAKES}
_signature_cache: dict[str, frozenset[tuple[int | None, str | None]]] = {}


def by_code(code: str) -> Mistake:
    """The table entry with this code."""
    return _BY_CODE[code]


def _signatures(
    entry: Mistake, signature_of: Callable[[str], ErrorInfo | None]
) -> frozenset[tuple[int | None, str | None]]:
    if entry.code not in _signature_cache:
        sigs = set()
        for example in entry.examples:
            info = signature_of(example)
            if info is not None:
                sigs.add((info.state, None if entry.any_token else info.token_type))
        _signature_cache[entry.code] = frozenset(sigs)
    return _signature_cache[entry.code]


def find(
    info: ErrorInfo, signature_of: Callable[[str], ErrorInfo | None], text: str
) -> Mistake | None:
    """The first entry of the table that matches an error, or None.

    Args:
        info: the error.
        signature_of: parses an example and returns its error info (for state matching).
        text: the whole source (unused by matching; kept for symmetry with ``details``).
    """
    for entry in MISTAKES:
        if entry.when is not None:
            if entry.when(info):
                return entry
            continue
        key = (info.state, None if entry.any_token else info.token_type)
        if info.state is not None and key in _signatures(entry, signature_of):
            return entry
    return None
