"""Parse `.rules` text into the AST of :mod:`gmrules.rules.ast`.

>>> f = parse("gmap 2\\nparam dt = 1e-3")
>>> f.decls[1].params[0].value.text
'1e-3'

Any text either parses or raises :class:`RulesSyntaxError` with a positioned
:class:`Diagnostic` (the first error of the file); no other exception escapes.
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from gmrules.rules import ast
from gmrules.rules import mistakes as _mistakes
from gmrules.rules.errors import Diagnostic, RulesSyntaxError
from lark import Lark, Token, Tree
from lark import __version__ as lark_version
from lark.exceptions import (
    UnexpectedCharacters,
    UnexpectedEOF,
    UnexpectedInput,
    UnexpectedToken,
    VisitError,
)
from lark.lexer import PatternStr
from lark.visitors import Transformer_NonRecursive, v_args

__all__ = ["GRAMMAR_PATH", "INT_MAX", "KEYWORDS", "MAX_DEPTH", "parse", "parse_file"]

GRAMMAR_PATH = Path(__file__).with_name("grammar.lark")
"""The grammar file (package data)."""

KEYWORDS = frozenset(
    {
        "gmap", "use", "param", "embedding", "on", "rule", "when", "left", "right",
        "attribute", "let", "scene", "mesh", "init", "fix", "step", "integrate", "apply",
        "once", "at", "run", "steps", "every", "write", "true", "false", "and", "or", "not",
    }
)
"""Reserved words: never accepted as identifiers."""

MAX_DEPTH = 200
"""Deepest expression nesting accepted, so that recursive passes over the AST stay safe."""

INT_MAX = 2**63 - 1
"""The largest integer literal: ints are 64-bit in both back ends."""

# Readable spellings of the named terminals of grammar.lark (string terminals spell
# themselves).
_TERMINAL_SPELLING = {
    "NAME": "an identifier",
    "NUMBER": "a number",
    "INT": "an integer",
    "STRING": 'a string "..."',
    "ARC": "an arc like -a0-",
    "ALPHA": "an alpha like a0",
    "$END": "end of file",
}
_DECLARATION_START = frozenset(
    {"gmap", "use", "param", "embedding", "rule", "attribute", "scene"}
)
_EXPRESSION_START = frozenset({"NAME", "NUMBER", "STRING", "(", "-", "not", "true", "false",
                               "step"})


# ------------------------------------------------------------------------- the lark parser


def _check_keyword(tok: Token) -> Token:
    """Lexer callback: reject a reserved word where an identifier is expected."""
    if tok.value in KEYWORDS:
        raise _KeywordAsName(tok)
    return tok


class _KeywordAsName(Exception):  # noqa: N818 - internal signal, never escapes parse()
    """Raised by the lexer callback; turned into a RulesSyntaxError by :func:`parse`."""

    def __init__(self, token: Token) -> None:
        super().__init__(token.value)
        self.token = token


_OPTIONS: dict[str, Any] = {
    "parser": "lalr",
    "lexer": "contextual",
    "propagate_positions": True,
    "maybe_placeholders": True,
}


def build_lark() -> Lark:
    """The LALR parser for grammar.lark, its tables built from the grammar (0.1–0.3 s).

    Never from a disk cache: lark's ``cache=True`` unpickles a file from the shared temporary
    folder, which any local user can plant.
    """
    return Lark.open("grammar.lark", rel_to=__file__, lexer_callbacks={"NAME": _check_keyword},
                     **_OPTIONS)


@functools.cache
def _lark() -> Lark:
    """The LALR parser for grammar.lark, built once per process: from the tables shipped in
    :mod:`gmrules.rules.grammar_tables` when they are those of this grammar and this lark
    (about 10 ms, see :mod:`gmrules.rules.tables`), else by :func:`build_lark`."""
    from gmrules.rules import grammar_tables as shipped
    from gmrules.rules.tables import grammar_digest

    if lark_version == shipped.LARK_VERSION and grammar_digest() == shipped.GRAMMAR_SHA256:
        return Lark._load_from_dict(shipped.DATA, shipped.MEMO,
                                    lexer_callbacks={"NAME": _check_keyword})
    return build_lark()


def _raw_parse(text: str) -> Tree:
    """Parse with lark only (no AST); raises lark's exceptions.  Used for the mistake table."""
    return _lark().parse(text)


@functools.cache
def _literal(name: str) -> str:
    """A terminal as the mistake table sees it: its text for string terminals (``"}"``),
    else its name (``"NAME"``)."""
    try:
        term = _lark().get_terminal(name)
    except KeyError:
        return name
    if isinstance(term.pattern, PatternStr):
        return str(term.pattern.value)
    return name


def _literals(names: Any) -> frozenset[str]:
    return frozenset(_literal(n) for n in names or ())


def _show_literal(literal: str) -> str:
    """How an expected terminal is shown to users: ``'}'``, ``an identifier``..."""
    if literal in _TERMINAL_SPELLING:
        return _TERMINAL_SPELLING[literal]
    if re.fullmatch(r"[A-Z_]+", literal) and literal not in ("_",):
        return literal.lower()
    return f"'{literal}'"


# ------------------------------------------------------------------------------ transform


def _is(kind: type, items: list[Any]) -> list[Any]:
    return [x for x in items if isinstance(x, kind)]


@v_args(meta=True)
class _ToAst(Transformer_NonRecursive):
    """Turn lark's parse tree into AST nodes, bottom-up and without recursion."""

    def __init__(self, path: str, text: str) -> None:
        super().__init__()
        self.path = path
        self.text = text

    # -- helpers

    def _span(self, meta: Any) -> ast.Span:
        if getattr(meta, "empty", True):
            return ast.Span(self.path)
        return ast.Span(self.path, meta.line, meta.column, meta.end_line, meta.end_column)

    def _tspan(self, tok: Token) -> ast.Span:
        return ast.Span(
            self.path, tok.line or 1, tok.column or 1, tok.end_line or 1, tok.end_column or 1
        )

    def _error(self, tok: Token, code: str, **fmt: str) -> RulesSyntaxError:
        return _error_from_table(self.text, self.path, tok.line or 1, tok.column or 1,
                                 len(tok.value), code, **fmt)

    def _int(self, tok: Token) -> int:
        try:
            return int(tok.value)
        except ValueError:  # more digits than Python converts
            raise self._error(tok, "E-bad-number", token=str(tok.value)[:20]) from None

    # -- declarations

    def start(self, meta: Any, items: list[Any]) -> tuple[Any, ...]:
        return tuple(items)

    def gmap(self, meta: Any, items: list[Any]) -> ast.GmapDecl:
        return ast.GmapDecl(self._int(items[0]), span=self._span(meta))

    def use(self, meta: Any, items: list[Any]) -> ast.Use:
        return ast.Use(items[0].value[1:-1], span=self._span(meta))

    def param_decl(self, meta: Any, items: list[Any]) -> ast.ParamDecl:
        return ast.ParamDecl(tuple(items), span=self._span(meta))

    def param(self, meta: Any, items: list[Any]) -> ast.Param:
        return ast.Param(str(items[0]), items[1], span=self._span(meta))

    def embedding(self, meta: Any, items: list[Any]) -> ast.EmbeddingDecl:
        name, typ, orbit, default, policy = items
        if typ.value not in ast.TYPES:
            raise self._error(typ, "E-unknown-type", token=typ.value)
        return ast.EmbeddingDecl(str(name), str(typ), orbit, default, policy,
                                 span=self._span(meta))

    def policy(self, meta: Any, items: list[Any]) -> str:
        return str(items[1])

    # -- orbits

    def cell_ref(self, meta: Any, items: list[Any]) -> ast.CellRef:
        tok = items[0]
        if tok.value not in ast.CELL_NAMES:
            raise self._error(tok, "E-unknown-orbit", token=tok.value)
        return ast.CellRef(str(tok), span=self._span(meta))

    def orbit_lit(self, meta: Any, items: list[Any]) -> ast.OrbitLit:
        alphas = tuple(None if x is _UNDERSCORE else x for x in items if x is not None)
        return ast.OrbitLit(alphas, span=self._span(meta))

    def orbit_item(self, meta: Any, items: list[Any]) -> int | object:
        tok = items[0]
        if tok.type == "UNDERSCORE":
            return _UNDERSCORE
        return self._int(Token("INT", tok.value[1:], tok.start_pos, tok.line, tok.column))

    # -- topological rules

    def rule(self, meta: Any, items: list[Any]) -> ast.Rule:
        hooks = tuple(_is(ast.Hook, items))
        graphs = [x for x in items if isinstance(x, _Side)]
        guards = [x for x in items if isinstance(x, _Guard)]
        guard = guards[0].expr if guards else None
        return ast.Rule(
            str(items[0]),
            hooks,
            graphs[0].graph,
            graphs[1].graph,
            guard,
            tuple(_is(ast.NodeAssign, items)),
            span=self._span(meta),
            places=tuple(_is(ast.NodePlace, items)),
        )

    def hook(self, meta: Any, items: list[Any]) -> ast.Hook:
        return ast.Hook(str(items[0]), items[1], span=self._span(meta))

    def guard(self, meta: Any, items: list[Any]) -> _Guard:
        return _Guard(items[0])

    def left(self, meta: Any, items: list[Any]) -> _Side:
        return _Side(items[0])

    def right(self, meta: Any, items: list[Any]) -> _Side:
        return _Side(items[0])

    def graph(self, meta: Any, items: list[Any]) -> ast.Graph:
        return ast.Graph(tuple(items), span=self._span(meta))

    def chain(self, meta: Any, items: list[Any]) -> ast.Chain:
        nodes = tuple(_is(ast.NodeRef, items))
        arcs = tuple(
            ast.Arc(self._int(Token("INT", t.value[2:-1], t.start_pos, t.line, t.column)),
                    span=self._tspan(t))
            for t in items
            if isinstance(t, Token)
        )
        return ast.Chain(nodes, arcs, span=self._span(meta))

    def node(self, meta: Any, items: list[Any]) -> ast.NodeRef:
        return ast.NodeRef(str(items[0]), items[1], span=self._span(meta))

    def node_assign(self, meta: Any, items: list[Any]) -> ast.NodeAssign:
        return ast.NodeAssign(str(items[0]), str(items[1]), items[2], span=self._span(meta))

    def node_place(self, meta: Any, items: list[Any]) -> ast.NodePlace:
        return ast.NodePlace(str(items[0]), items[1], span=self._span(meta))

    # -- attribute rules

    def attribute(self, meta: Any, items: list[Any]) -> ast.AttributeRule:
        guards = [x for x in items if isinstance(x, _Guard)]
        body = tuple(x for x in items[3:] if isinstance(x, (ast.Let, ast.Assign)))
        return ast.AttributeRule(
            str(items[0]),
            str(items[1]),
            items[2],
            body,
            guards[0].expr if guards else None,
            span=self._span(meta),
        )

    def let(self, meta: Any, items: list[Any]) -> ast.Let:
        return ast.Let(str(items[0]), items[1], span=self._span(meta))

    def assign(self, meta: Any, items: list[Any]) -> ast.Assign:
        return ast.Assign(items[0], items[1], items[2], span=self._span(meta))

    def assign_op(self, meta: Any, items: list[Any]) -> str:
        return str(items[0])

    # -- scenes

    def scene(self, meta: Any, items: list[Any]) -> ast.Scene:
        return ast.Scene(str(items[0]), tuple(items[1:]), span=self._span(meta))

    def mesh_file(self, meta: Any, items: list[Any]) -> ast.MeshFile:
        return ast.MeshFile(items[0].value[1:-1], span=self._span(meta))

    def mesh_gen(self, meta: Any, items: list[Any]) -> ast.MeshGen:
        return ast.MeshGen(items[0], span=self._span(meta))

    def init(self, meta: Any, items: list[Any]) -> ast.Init:
        return ast.Init(items[0], span=self._span(meta))

    def step(self, meta: Any, items: list[Any]) -> ast.Step:
        return ast.Step(items[0], span=self._span(meta))

    def step_block(self, meta: Any, items: list[Any]) -> tuple[Any, ...]:
        return tuple(items)

    def fix(self, meta: Any, items: list[Any]) -> ast.Fix:
        return ast.Fix(items[0], span=self._span(meta))

    def run(self, meta: Any, items: list[Any]) -> ast.Run:
        steps, every, output, write = items
        return ast.Run(
            self._int(steps),
            every,
            output,
            write if write is not None else (),
            span=self._span(meta),
        )

    def every(self, meta: Any, items: list[Any]) -> int:
        return self._int(items[0])

    def output(self, meta: Any, items: list[Any]) -> str:
        return str(items[0].value[1:-1])

    def write(self, meta: Any, items: list[Any]) -> tuple[str, ...]:
        return tuple(str(x) for x in items)

    def call_rule(self, meta: Any, items: list[Any]) -> ast.CallRule:
        return ast.CallRule(str(items[0]), span=self._span(meta))

    def whole_assign(self, meta: Any, items: list[Any]) -> ast.WholeAssign:
        return ast.WholeAssign(str(items[0]), items[1], items[2], span=self._span(meta))

    def integrate(self, meta: Any, items: list[Any]) -> ast.Integrate:
        options = tuple((k.name, k.value) for k in items[1:] if isinstance(k, _Kwarg))
        return ast.Integrate(str(items[0]), options, span=self._span(meta))

    def apply_all(self, meta: Any, items: list[Any]) -> ast.Apply:
        return ast.Apply(str(items[0]), "all", span=self._span(meta))

    def apply_once(self, meta: Any, items: list[Any]) -> ast.Apply:
        return ast.Apply(str(items[0]), "once", span=self._span(meta))

    def apply_once_at(self, meta: Any, items: list[Any]) -> ast.Apply:
        return ast.Apply(str(items[0]), "once", items[1], span=self._span(meta))

    def apply_at(self, meta: Any, items: list[Any]) -> ast.Apply:
        return ast.Apply(str(items[0]), "at", items[1], span=self._span(meta))

    def apply_program(self, meta: Any, items: list[Any]) -> ast.ApplyProgram:
        return ast.ApplyProgram(tuple(items), span=self._span(meta))

    def program_all(self, meta: Any, items: list[Any]) -> ast.Apply:
        return self.apply_all(meta, items)

    def program_once(self, meta: Any, items: list[Any]) -> ast.Apply:
        return self.apply_once(meta, items)

    def program_once_at(self, meta: Any, items: list[Any]) -> ast.Apply:
        return self.apply_once_at(meta, items)

    def program_at(self, meta: Any, items: list[Any]) -> ast.Apply:
        return self.apply_at(meta, items)

    # -- expressions

    def _bin(self, op: str, meta: Any, items: list[Any]) -> ast.BinOp:
        return ast.BinOp(op, items[0], items[-1], span=self._span(meta))

    def or_op(self, meta: Any, items: list[Any]) -> ast.BinOp:
        return self._bin("or", meta, items)

    def and_op(self, meta: Any, items: list[Any]) -> ast.BinOp:
        return self._bin("and", meta, items)

    def compare(self, meta: Any, items: list[Any]) -> ast.BinOp:
        return self._bin(items[1], meta, items)

    def cmp_op(self, meta: Any, items: list[Any]) -> str:
        return str(items[0])

    def add(self, meta: Any, items: list[Any]) -> ast.BinOp:
        return self._bin("+", meta, items)

    def sub(self, meta: Any, items: list[Any]) -> ast.BinOp:
        return self._bin("-", meta, items)

    def mul(self, meta: Any, items: list[Any]) -> ast.BinOp:
        return self._bin("*", meta, items)

    def div(self, meta: Any, items: list[Any]) -> ast.BinOp:
        return self._bin("/", meta, items)

    def pow(self, meta: Any, items: list[Any]) -> ast.BinOp:
        return self._bin("^", meta, items)

    def not_op(self, meta: Any, items: list[Any]) -> ast.UnaryOp:
        return ast.UnaryOp("not", items[0], span=self._span(meta))

    def neg(self, meta: Any, items: list[Any]) -> ast.UnaryOp:
        return ast.UnaryOp("-", items[0], span=self._span(meta))

    def attr(self, meta: Any, items: list[Any]) -> ast.Attr:
        return ast.Attr(items[0], str(items[1]), span=self._span(meta))

    def orbit_sel(self, meta: Any, items: list[Any]) -> ast.OrbitSel:
        return ast.OrbitSel(items[0], items[1], span=self._span(meta))

    def number(self, meta: Any, items: list[Any]) -> ast.Num:
        tok = items[0]
        text = str(tok.value)
        value: int | float = self._int(tok) if text.isdigit() else float(text)
        if (value > INT_MAX) if isinstance(value, int) else math.isinf(value):
            raise self._error(tok, "E-number-range", token=text[:24])
        return ast.Num(value, text, span=self._span(meta))

    def string(self, meta: Any, items: list[Any]) -> ast.Str:
        return ast.Str(items[0].value[1:-1], span=self._span(meta))

    def true(self, meta: Any, items: list[Any]) -> ast.Bool:
        return ast.Bool(True, span=self._span(meta))

    def false(self, meta: Any, items: list[Any]) -> ast.Bool:
        return ast.Bool(False, span=self._span(meta))

    def name(self, meta: Any, items: list[Any]) -> ast.Name:
        return ast.Name(str(items[0]), span=self._span(meta))

    def step_number(self, meta: Any, items: list[Any]) -> ast.Name:
        """``step`` in an expression: the step number, a name the checker resolves."""
        return ast.Name("step", span=self._span(meta))

    def call(self, meta: Any, items: list[Any]) -> ast.Call:
        args: list[Any] = []
        kwargs: list[tuple[str, Any]] = []
        for item in items[1:]:
            if item is None:
                continue
            if isinstance(item, _Kwarg):
                kwargs.append((item.name, item.value))
            elif kwargs:
                sp = item.span
                raise _error_from_table(self.text, self.path, sp.line, sp.col, 1,
                                        "E-positional-after-keyword")
            else:
                args.append(item)
        return ast.Call(str(items[0]), tuple(args), tuple(kwargs), span=self._span(meta))

    def kwarg(self, meta: Any, items: list[Any]) -> _Kwarg:
        return _Kwarg(str(items[0]), items[1])

    def tuple(self, meta: Any, items: list[Any]) -> ast.Tuple:
        return ast.Tuple(tuple(x for x in items if x is not None), span=self._span(meta))


_UNDERSCORE = object()
"""An ``_`` orbit position, until its orbit literal is built (None is lark's placeholder)."""


class _Side:
    """A parsed ``left``/``right`` graph, until its rule is built."""

    def __init__(self, graph: ast.Graph) -> None:
        self.graph = graph


class _Guard:
    """A parsed ``when`` clause, until its rule is built."""

    def __init__(self, expr: ast.Expr) -> None:
        self.expr = expr


class _Kwarg:
    """A parsed ``name=value`` call argument, until its call is built."""

    def __init__(self, name: str, value: ast.Expr) -> None:
        self.name = name
        self.value = value


# ------------------------------------------------------------------------------ errors


def _source_line(text: str, line: int) -> str | None:
    lines = text.split("\n")
    if 1 <= line <= len(lines):
        return lines[line - 1].rstrip("\r")
    return None


def _error_from_table(
    text: str, path: str, line: int, col: int, width: int, code: str, **fmt: str
) -> RulesSyntaxError:
    """A RulesSyntaxError with the message and hint of a mistake-table entry."""
    entry = _mistakes.by_code(code)
    return _syntax_error(
        text, path, line, col, width, code, entry.message.format(**fmt),
        entry.hint.format(**fmt) if entry.hint else None,
    )


def _syntax_error(
    text: str,
    path: str,
    line: int,
    col: int,
    width: int,
    code: str,
    message: str,
    hint: str | None,
) -> RulesSyntaxError:
    diag = Diagnostic(
        file=path,
        line=line,
        col=col,
        severity="error",
        code=code,
        message=message,
        hint=hint,
        source_line=_source_line(text, line),
        end_col=col + max(1, width),
    )
    return RulesSyntaxError(diag)


def _end_position(text: str) -> tuple[int, int]:
    """Where an unexpected end of file is shown: just after the last non-blank line."""
    lines = text.split("\n")
    for i in range(len(lines) - 1, -1, -1):
        stripped = lines[i].rstrip()
        if stripped:
            return i + 1, len(stripped) + 1
    return 1, 1


def _show_char(ch: str) -> str:
    if ch.isprintable() and not ch.isspace():
        return f"'{ch}'"
    return f"character U+{ord(ch):04X}"


def describe_expected(expected: set[str] | frozenset[str]) -> str:
    """``'}', an identifier or end of file``: a readable list of expected terminals, given as
    :attr:`ErrorInfo.expected` gives them."""
    names = set(expected)
    parts: list[str] = []
    if {"NAME", "NUMBER", "("} <= names:
        names -= _EXPRESSION_START
        parts.append("an expression")
    if names >= _DECLARATION_START:
        names -= _DECLARATION_START | {";"}
        parts.append("a declaration (" + ", ".join(sorted(_DECLARATION_START)) + ")")
    parts += sorted({_show_literal(n) for n in names})
    if not parts:
        return "nothing more"
    if len(parts) == 1:
        return parts[0]
    return ", ".join(parts[:-1]) + " or " + parts[-1]


def _state_id(exc: UnexpectedInput) -> int | None:
    """The LALR state number of an error (lark gives a number or a parser-state object)."""
    state = getattr(exc, "state", None)
    if state is None or isinstance(state, int):
        return state
    position = getattr(state, "position", None)
    return position if isinstance(position, int) else None


def _info(exc: UnexpectedInput, text: str) -> _mistakes.ErrorInfo:
    """The facts about a lark error that the mistake table matches on."""
    if isinstance(exc, UnexpectedToken) and exc.token.type != "$END":
        tok = exc.token
        return _mistakes.ErrorInfo(
            kind="token",
            state=_state_id(exc),
            token_type=tok.type,
            token_value=str(tok.value),
            expected=_literals(exc.accepts or exc.expected),
            rest=text[tok.start_pos:] if tok.start_pos is not None else "",
            line=tok.line or 1,
            col=tok.column or 1,
        )
    if isinstance(exc, UnexpectedCharacters):
        return _mistakes.ErrorInfo(
            kind="chars",
            state=_state_id(exc),
            token_type="",
            token_value=text[exc.pos_in_stream : exc.pos_in_stream + 1],
            expected=_literals(exc.allowed),
            rest=text[exc.pos_in_stream :],
            line=exc.line,
            col=exc.column,
        )
    expected = exc.expected if isinstance(exc, (UnexpectedToken, UnexpectedEOF)) else ()
    if isinstance(exc, UnexpectedToken):
        expected = exc.accepts or exc.expected
    line, col = _end_position(text)
    return _mistakes.ErrorInfo(
        kind="eof",
        state=_state_id(exc),
        token_type="$END",
        token_value="",
        expected=_literals(expected),
        rest="",
        line=line,
        col=col,
    )


def _signature(example: str) -> _mistakes.ErrorInfo | None:
    """The error info of a mistake-table example (None if it parses with lark)."""
    try:
        _raw_parse(example)
    except UnexpectedInput as exc:
        return _info(exc, example)
    except _KeywordAsName:
        return None
    return None


def _from_lark(exc: UnexpectedInput, text: str, path: str) -> RulesSyntaxError:
    """Turn a lark error into a RulesSyntaxError, using the mistake table where it matches."""
    info = _info(exc, text)
    if isinstance(exc, UnexpectedToken) and exc.token.value in KEYWORDS \
            and "}" in info.expected:
        missing = _missing_brace(text, path, exc.token)
        if missing is not None:
            return missing
    width = max(1, len(info.token_value))
    entry = _mistakes.find(info, _signature, text)
    if entry is not None:
        fmt = {"token": info.token_value, "expected": describe_expected(info.expected)}
        fmt.update(entry.extra(info, text))
        return _syntax_error(
            text, path, info.line, info.col, width, entry.code,
            entry.message.format(**fmt), entry.hint.format(**fmt) if entry.hint else None,
        )
    expected = describe_expected(info.expected)
    if info.kind == "eof":
        message = f"unexpected end of file; expected {expected}"
    elif info.kind == "chars":
        message = f"unexpected {_show_char(info.token_value)}; expected {expected}"
    else:
        message = f"unexpected '{info.token_value}'; expected {expected}"
    return _syntax_error(text, path, info.line, info.col, width, "E-syntax", message, None)


# ------------------------------------------------------------------------------- depth


def _children(node: Any) -> Iterator[Any]:
    if isinstance(node, tuple):
        yield from node
    elif hasattr(node, "__dataclass_fields__"):
        for name in node.__dataclass_fields__:
            if name != "span":
                yield getattr(node, name)


def _check_depth(decls: tuple[Any, ...], text: str, path: str) -> None:
    """Reject expressions nested deeper than MAX_DEPTH (iteratively: no recursion).

    The error is shown at the innermost node with a span on the way down (argument tuples
    and names have none of their own)."""
    stack: list[tuple[Any, int, ast.Span]] = [(d, 0, d.span) for d in decls]
    while stack:
        node, depth, where = stack.pop()
        where = getattr(node, "span", where)
        if depth > MAX_DEPTH:
            raise _error_from_table(text, path, where.line, where.col, 1, "E-too-deep",
                                    limit=str(MAX_DEPTH))
        step = 1 if isinstance(node, (ast.BinOp, ast.UnaryOp, ast.Call, ast.Attr,
                                      ast.OrbitSel, ast.Tuple)) else 0
        stack.extend((child, depth + step, where) for child in _children(node))


# --------------------------------------------------------------------------------- API


def parse(text: str | bytes, path: str = "<string>") -> ast.File:
    """Parse the text of a `.rules` file.

    Args:
        text: the source (bytes are decoded as UTF-8).
        path: the file name shown in messages and stored in spans.

    Returns:
        The file's AST.

    Raises:
        RulesSyntaxError: at the first syntax error.
    """
    if isinstance(text, bytes):
        text = _decode(text, path)
    text = normalise_newlines(text)
    try:
        tree = _lark().parse(text)
        decls = _ToAst(path, text).transform(tree)
    except UnexpectedInput as exc:
        raise _from_lark(exc, text, path) from None
    except _KeywordAsName as exc:
        raise _keyword_error(exc.token, text, path) from None
    except VisitError as exc:
        if isinstance(exc.orig_exc, RulesSyntaxError):
            raise exc.orig_exc from None
        raise
    except RecursionError:
        line, col = _end_position(text)
        raise _error_from_table(text, path, line, col, 1, "E-too-deep",
                                limit=str(MAX_DEPTH)) from None
    _check_depth(decls, text, path)
    return ast.File(decls, path=path, source=text)


def normalise_newlines(text: str) -> str:
    """The text with every line end (``\\r\\n``, or ``\\r`` alone as old Mac editors
    write) as ``\\n``: lines, comments and positions are then the same for all three."""
    if "\r" not in text:
        return text
    return text.replace("\r\n", "\n").replace("\r", "\n")


def _keyword_error(tok: Token, text: str, path: str) -> RulesSyntaxError:
    """A reserved word where a name is expected: a missing ``}`` when closing the innermost
    open brace just before it lets the parse go past it, else a keyword used as a name."""
    line, col, width = tok.line or 1, tok.column or 1, len(tok.value)
    missing = _missing_brace(text, path, tok)
    if missing is not None:
        return missing
    return _error_from_table(text, path, line, col, width, "E-keyword-name",
                             token=str(tok.value))


def _missing_brace(text: str, path: str, tok: Token) -> RulesSyntaxError | None:
    """E-missing-brace at a reserved word, naming the innermost unclosed ``{`` before it, if
    closing that brace just before the word lets the parse go past it; else None."""
    pos = tok.start_pos or 0
    brace = _mistakes.unclosed_before(text[:pos])
    if brace is None or not _parses_past(text[:pos] + "}" + text[pos:], pos + 1):
        return None
    return _error_from_table(text, path, tok.line or 1, tok.column or 1, len(tok.value),
                             "E-missing-brace", token=str(tok.value),
                             open=f"line {brace[0]}, column {brace[1]}")


def _parses_past(text: str, pos: int) -> bool:
    """Whether lark parses ``text`` without an error at or before offset ``pos``."""
    try:
        _raw_parse(text)
    except _KeywordAsName as exc:
        return (exc.token.start_pos or 0) > pos
    except UnexpectedEOF:
        return True
    except UnexpectedInput as exc:
        return exc.pos_in_stream is not None and exc.pos_in_stream > pos
    return True


def _decode(data: bytes, path: str) -> str:
    """UTF-8 text of a file, or a RulesSyntaxError at the first undecodable byte."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        good = normalise_newlines(data[: exc.start].decode("utf-8"))
        line = good.count("\n") + 1
        col = len(good) - (good.rfind("\n") + 1) + 1
        text = good + data[exc.start :].decode("utf-8", errors="replace")
        raise _error_from_table(text, path, line, col, 1, "E-encoding",
                                token=f"0x{data[exc.start]:02x}") from None


def parse_file(path: str | Path) -> ast.File:
    """Read and parse a `.rules` file; its path is used as given in messages."""
    return parse(Path(path).read_bytes(), str(path))

