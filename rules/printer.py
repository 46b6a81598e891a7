"""Print an AST back as `.rules` text, with minimal but correct parentheses.

``parse(format_file(f)) == f`` for every AST that :func:`gmrules.rules.parser.parse` can
produce (spans aside, which do not take part in equality).  The statements of an attribute
rule are printed in their order, which is part of their meaning: a later statement reads
what an earlier ``=`` wrote into the row's own cell (:mod:`gmrules.rules.own_cells`).

>>> from gmrules.rules.parser import parse
>>> format_expr(parse("param a = (1 + 2) * -(x ^ 2)").decls[0].params[0].value)
'(1 + 2) * -x^2'
"""

from __future__ import annotations

from collections.abc import Iterable

from gmrules.rules import ast

__all__ = ["format_decl", "format_expr", "format_file", "format_orbit", "format_stmt"]

_INDENT = "    "

# Binding strength, loosest first; an operand printed where a tighter level is required
# gets parentheses.
_OR, _AND, _NOT, _CMP, _SUM, _PRODUCT, _UNARY, _POWER, _POSTFIX = range(1, 10)

_BINARY = {
    "or": (_OR, _OR, _AND),
    "and": (_AND, _AND, _NOT),
    "+": (_SUM, _SUM, _PRODUCT),
    "-": (_SUM, _SUM, _PRODUCT),
    "*": (_PRODUCT, _PRODUCT, _UNARY),
    "/": (_PRODUCT, _PRODUCT, _UNARY),
    "^": (_POWER, _POSTFIX, _UNARY),
}
"""op -> (level of the result, level its left operand needs, level its right operand needs)."""
for _op in ("==", "!=", "<", "<=", ">", ">="):
    _BINARY[_op] = (_CMP, _SUM, _SUM)


def _level(e: ast.Expr) -> int:
    if isinstance(e, ast.BinOp):
        return _BINARY[e.op][0]
    if isinstance(e, ast.UnaryOp):
        return _NOT if e.op == "not" else _UNARY
    return _POSTFIX


def _string(value: str) -> str:
    if '"' in value or "\n" in value:
        raise ValueError(f"a .rules string cannot contain a quote or a newline: {value!r}")
    return f'"{value}"'


def format_orbit(orbit: ast.OrbitRef) -> str:
    """``<a0,_,a2>`` or a cell name."""
    if isinstance(orbit, ast.CellRef):
        return orbit.name
    return "<" + ",".join("_" if a is None else f"a{a}" for a in orbit.alphas) + ">"


def _operand(e: ast.Expr, level: int) -> str:
    text = format_expr(e)
    return f"({text})" if _level(e) < level else text


def _postfix_base(e: ast.Expr) -> str:
    # `1.x` would lex as the number `1.` followed by `x`.
    if isinstance(e, ast.Num):
        return f"({e.text})"
    return _operand(e, _POSTFIX)


def _call(e: ast.Call) -> str:
    args = [format_expr(a) for a in e.args]
    args += [f"{k}={format_expr(v)}" for k, v in e.kwargs]
    return f"{e.func}({', '.join(args)})"


def format_expr(e: ast.Expr) -> str:
    """An expression with the fewest parentheses that keep its tree."""
    if isinstance(e, ast.Num):
        return e.text
    if isinstance(e, ast.Bool):
        return "true" if e.value else "false"
    if isinstance(e, ast.Str):
        return _string(e.value)
    if isinstance(e, ast.Name):
        return e.id
    if isinstance(e, ast.Attr):
        return f"{_postfix_base(e.base)}.{e.name}"
    if isinstance(e, ast.OrbitSel):
        return f"{_postfix_base(e.base)}.{format_orbit(e.orbit)}"
    if isinstance(e, ast.Call):
        return _call(e)
    if isinstance(e, ast.Tuple):
        if len(e.items) == 1:
            return f"({format_expr(e.items[0])},)"
        return "(" + ", ".join(format_expr(x) for x in e.items) + ")"
    if isinstance(e, ast.UnaryOp):
        if e.op == "not":
            return "not " + _operand(e.operand, _NOT)
        inner = _operand(e.operand, _UNARY)
        return "-" + (" " + inner if inner.startswith("-") else inner)
    if isinstance(e, ast.BinOp):
        _, left, right = _BINARY[e.op]
        sep = "" if e.op == "^" else " "
        return f"{_operand(e.left, left)}{sep}{e.op}{sep}{_operand(e.right, right)}"
    raise TypeError(f"not an expression: {e!r}")


def format_stmt(s: ast.Stmt) -> str:
    """A ``let`` or an assignment of an attribute rule."""
    if isinstance(s, ast.Let):
        return f"let {s.name} = {format_expr(s.value)}"
    target = _operand(s.target, _POSTFIX)
    # A statement may not start with `(`: it would continue the previous expression as a
    # call.  A leading `;` ends that expression.
    lead = "; " if target.startswith("(") else ""
    return f"{lead}{target} {s.op} {format_expr(s.value)}"


def _guard(guard: ast.Expr | None) -> str:
    return "" if guard is None else f" when {format_expr(guard)}"


def _node(n: ast.NodeRef) -> str:
    return n.name if n.label is None else f"{n.name}:{format_orbit(n.label)}"


def _chain(c: ast.Chain) -> str:
    parts = [_node(c.nodes[0])]
    for arc, node in zip(c.arcs, c.nodes[1:], strict=True):
        parts += [f"-a{arc.alpha}-", _node(node)]
    return " ".join(parts)


def _graph(g: ast.Graph) -> str:
    if not g.chains:
        return "{ }"
    return "{ " + "  ".join(_chain(c) for c in g.chains) + " }"


def _block(header: str, lines: Iterable[str], depth: int = 0) -> str:
    pad = _INDENT * depth
    body = [f"{pad}{_INDENT}{line}" for line in lines]
    if not body:
        return f"{pad}{header} {{ }}"
    return "\n".join([f"{pad}{header} {{", *body, f"{pad}}}"])


def _rule(r: ast.Rule) -> str:
    hooks = ", ".join(f"{h.name}: {format_orbit(h.orbit)}" for h in r.hooks)
    lines = [f"left  {_graph(r.left)}", f"right {_graph(r.right)}"]
    lines += [f"{p.node} = {format_expr(p.value)}" for p in r.places]
    lines += [f"{a.node}.{a.embedding} = {format_expr(a.value)}" for a in r.assigns]
    return _block(f"rule {r.name}({hooks}){_guard(r.guard)}", lines)


def _attribute(r: ast.AttributeRule) -> str:
    header = f"attribute {r.name}({r.var}: {format_orbit(r.orbit)}){_guard(r.guard)}"
    return _block(header, [format_stmt(s) for s in r.body])


def _applied(item: ast.Apply) -> str:
    """``r``, ``r once``, ``r at <expr>`` or ``r once at <expr>``."""
    if item.mode == "once":
        at = "" if item.at is None else f" at {format_expr(item.at)}"
        return f"{item.rule} once{at}"
    if item.mode == "at":
        if item.at is None:
            raise ValueError(f"apply {item.rule} at: no expression")
        return f"{item.rule} at {format_expr(item.at)}"
    return item.rule


def _step_item(item: ast.StepItem) -> str:
    if isinstance(item, ast.CallRule):
        return item.name
    if isinstance(item, ast.WholeAssign):
        return f"{item.embedding} {item.op} {format_expr(item.value)}"
    if isinstance(item, ast.Integrate):
        if not item.options:
            return f"integrate {item.name}"
        opts = ", ".join(f"{k}={format_expr(v)}" for k, v in item.options)
        return f"integrate {item.name}({opts})"
    if isinstance(item, ast.Apply):
        return f"apply {_applied(item)}"
    if isinstance(item, ast.ApplyProgram):
        if not item.applies:
            return "apply { }"
        return "apply { " + "; ".join(_applied(a) for a in item.applies) + " }"
    raise TypeError(f"not a step item: {item!r}")


def _run(r: ast.Run) -> str:
    text = f"run {r.steps} steps"
    if r.every is not None:
        text += f" every {r.every}"
    if r.path is not None:
        text += f" -> {_string(r.path)}"
    if r.write:
        text += " write " + ", ".join(r.write)
    return text


def _scene_item(item: ast.SceneItem) -> str:
    if isinstance(item, ast.MeshFile):
        return f"mesh {_string(item.path)}"
    if isinstance(item, ast.MeshGen):
        return f"mesh {_call(item.call)}"
    if isinstance(item, ast.Fix):
        return f"fix {format_expr(item.expr)}"
    if isinstance(item, ast.Run):
        return _run(item)
    if isinstance(item, (ast.Init, ast.Step)):
        word = "init" if isinstance(item, ast.Init) else "step"
        return _block(word, [_step_item(i) for i in item.items], depth=1).lstrip()
    raise TypeError(f"not a scene item: {item!r}")


def format_decl(d: ast.Decl) -> str:
    """One top-level declaration, possibly over several lines."""
    if isinstance(d, ast.GmapDecl):
        return f"gmap {d.dim}"
    if isinstance(d, ast.Use):
        return f"use {_string(d.path)}"
    if isinstance(d, ast.ParamDecl):
        return "param " + ", ".join(f"{p.name} = {format_expr(p.value)}" for p in d.params)
    if isinstance(d, ast.EmbeddingDecl):
        text = f"embedding {d.name} : {d.type} on {format_orbit(d.orbit)}"
        text = text if d.default is None else f"{text} = {format_expr(d.default)}"
        return text if d.policy is None else f"{text} new {d.policy}"
    if isinstance(d, ast.Rule):
        return _rule(d)
    if isinstance(d, ast.AttributeRule):
        return _attribute(d)
    if isinstance(d, ast.Scene):
        return _block(f"scene {d.name}", [_scene_item(i) for i in d.items])
    raise TypeError(f"not a declaration: {d!r}")


def format_file(f: ast.File) -> str:
    """The whole file; blocks are separated by a blank line.

    Raises:
        ValueError: for an AST no text can express (a string holding a quote or a newline).
    """
    out: list[str] = []
    for d in f.decls:
        text = format_decl(d)
        if out and ("\n" in text or "\n" in out[-1]):
            out.append("")
        out.append(text)
    return "\n".join(out) + "\n" if out else ""
