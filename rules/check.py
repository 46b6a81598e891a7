"""Every static check of a `.rules` program, run by ``gmrules check`` and before every run.

>>> diags = check_text("gmap 3\\nrule r(n0: <a4>) { left { n0 } right { n0 } }")
>>> [(d.line, d.col, d.code) for d in diags]
[(2, 12, 'E-alpha-range')]

The checks, each reported at the file, line and column of what is wrong, with a stable code
and a hint where one is known:

- syntax and ``use`` (:mod:`gmrules.rules.parser`, :mod:`gmrules.rules.loader`);
- declarations (:mod:`gmrules.rules.symbols`: duplicates, dimension, embedding orbits);
- parameters: constant expressions of numbers and parameters (``E-not-constant``,
  ``E-param-cycle``, ``E-param-type``);
- embedding defaults: constants of the declared type (``E-not-constant``, ``E-type``);
- topological rules: the Jerboa conditions (:mod:`gmrules.rules.check_topology`);
- attribute rules: names and types (:func:`gmrules.rules.types.check_attribute`);
- scenes (:mod:`gmrules.rules.check_scene`).

The common semantic mistakes and the code each one gets are the table
:data:`gmrules.rules.semantic_mistakes.SEMANTIC_MISTAKES`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from gmrules.rules import ast, types
from gmrules.rules.check_common import expression_type, names_in, type_accepts
from gmrules.rules.check_lets import check_let_depth
from gmrules.rules.check_scene import check_scene
from gmrules.rules.check_topology import check_rule
from gmrules.rules.check_uses import foreign_dimensions
from gmrules.rules.check_values import check_values
from gmrules.rules.errors import CheckError, Diagnostic, SourceError
from gmrules.rules.ir import CLOCK
from gmrules.rules.loader import Program, load, load_text, std_folder
from gmrules.rules.symbols import Symbols, collect

__all__ = [
    "CheckedProgram",
    "check_files",
    "check_program",
    "check_symbols",
    "check_text",
    "errors_of",
    "load_checked",
]


@dataclass
class CheckedProgram:
    """A program that passed every check.

    Attributes:
        symbols: its declarations (``symbols.diagnostics`` holds the warnings).
        files: every file, used files first, the main file last.
        main: the file that was loaded.
        warnings: the warnings of the checks.
    """

    symbols: Symbols
    files: list[ast.File]
    main: ast.File
    warnings: list[Diagnostic] = field(default_factory=list)

    @property
    def program(self) -> Program:
        """The loaded files as a :class:`~gmrules.rules.loader.Program`."""
        return Program(files=self.files, main=self.main)


def errors_of(diagnostics: Iterable[Diagnostic]) -> list[Diagnostic]:
    """The diagnostics that are errors."""
    return [d for d in diagnostics if d.severity == "error"]


# ------------------------------------------------------------------------- declarations


_CONSTANT_NODES = (ast.Num, ast.Bool, ast.Name, ast.BinOp, ast.UnaryOp, ast.Call)


def _not_constant(expr: ast.Expr) -> ast.Expr | None:
    """The first part of an expression that is not a constant (an embedding read, a
    string...), or None."""
    stack: list[ast.Expr] = [expr]
    while stack:
        e = stack.pop()
        if not isinstance(e, _CONSTANT_NODES):
            return e
        if isinstance(e, ast.BinOp):
            stack.extend((e.right, e.left))
        elif isinstance(e, ast.UnaryOp):
            stack.append(e.operand)
        elif isinstance(e, ast.Call):
            stack.extend(reversed([*e.args, *(v for _, v in e.kwargs)]))
    return None


def _constant(expr: ast.Expr, what: str, symbols: Symbols) -> str | None:
    """Check that an expression is a constant; its type, or None after an error."""
    bad = _not_constant(expr)
    if bad is not None:
        symbols.error(bad.span, "E-not-constant", f"{what} must be a constant",
                      hint="use numbers, parameters and built-in functions only")
        return None
    clock = next((n for n in names_in(expr) if n.id in CLOCK and n.id not in symbols.params),
                 None)
    if clock is not None:
        symbols.error(clock.span, "E-not-constant",
                      f"{what} must be a constant, and '{clock.id}' changes during the run",
                      hint=f"read {clock.id} in the rules and assignments that use it")
        return None
    return expression_type(expr, {}, symbols)


def _param_cycles(symbols: Symbols) -> set[str]:
    """Check that no parameter depends on itself; the names of those that do.

    Linear in the number of parameters and references: the strongly connected components
    of the dependency graph (Tarjan's algorithm, iteratively); a parameter depends on itself
    when its component has several members or it names itself."""
    deps = {name: [n.id for n in names_in(p.value) if n.id in symbols.params]
            for name, p in symbols.params.items()}
    bad: set[str] = set()
    for component in _components(deps):
        if len(component) > 1 or component[0] in deps[component[0]]:
            bad.update(component)
    for name, p in symbols.params.items():
        if name in bad:
            symbols.error(p.span, "E-param-cycle", f"parameter '{name}' depends on itself",
                          hint="give one of the parameters of the cycle a number")
    return bad


def _components(graph: dict[str, list[str]]) -> list[list[str]]:
    """The strongly connected components of a graph (node -> successors), without
    recursion."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work: list[tuple[str, int]] = [(root, 0)]
        while work:
            node, i = work.pop()
            if i == 0:
                index[node] = low[node] = len(index)
                stack.append(node)
                on_stack.add(node)
            succ = graph[node]
            if i < len(succ):
                work.append((node, i + 1))
                nxt = succ[i]
                if nxt not in index:
                    work.append((nxt, 0))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            if work:  # back in the caller: pass the low link up
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                out.append(component)
    return out


def _check_params(files: Sequence[ast.File], symbols: Symbols) -> None:
    cyclic = _param_cycles(symbols)
    for f in files:
        for d in f.decls:
            if not isinstance(d, ast.ParamDecl):
                continue
            for p in d.params:
                if p.name in cyclic:
                    continue
                t = _constant(p.value, f"the value of parameter '{p.name}'", symbols)
                if t is not None and t not in ("int", "float", "vec3"):
                    symbols.error(p.value.span, "E-param-type",
                                  f"parameter '{p.name}' is a {t}; parameters are numbers "
                                  "or vec3s",
                                  hint="write matrices and conditions in the rules that use "
                                       "them, e.g. diag(vec3(k, k, k))")


def _check_defaults(symbols: Symbols) -> None:
    for name, emb in symbols.embeddings.items():
        if emb.default is None:
            continue
        t = _constant(emb.default, f"the default of embedding '{name}'", symbols)
        # a number is spread over every component of a default (mat3 = 0: the zero matrix)
        spread = emb.type == "mat3" and t in ("int", "float")
        if t is not None and not spread and not type_accepts(emb.type, t):
            symbols.error(emb.default.span, "E-type",
                          f"the default of '{name}' is a {t} but '{name}' is a {emb.type}",
                          hint=f"give a {emb.type} (a number is spread over a vec3 or mat3)")


# ------------------------------------------------------------------------------- driver


def check_symbols(files: Sequence[ast.File], symbols: Symbols) -> None:
    """Run every check on collected files; diagnostics go to ``symbols.diagnostics``."""
    _check_params(files, symbols)
    _check_defaults(symbols)
    for f in files:
        for d in f.decls:
            if not isinstance(d, ast.ParamDecl):  # parameters are computed in float
                check_values(d, symbols)
            if isinstance(d, ast.Rule):
                check_rule(d, symbols)
            elif isinstance(d, ast.AttributeRule):
                types.check_attribute(d, symbols)
                check_let_depth(d, symbols)
            elif isinstance(d, ast.Scene):
                check_scene(d, symbols)


def _ordered(diagnostics: Iterable[Diagnostic], files: Sequence[str]) -> list[Diagnostic]:
    """Diagnostics without repeats, by file (in the order given), line and column."""
    rank = {path: i for i, path in enumerate(files)}
    unique: dict[tuple[object, ...], Diagnostic] = {}
    for d in diagnostics:
        unique.setdefault((d.file, d.line, d.col, d.severity, d.code, d.message), d)
    return sorted(unique.values(), key=lambda d: (rank.get(d.file, len(rank)), d.line, d.col))


def _analyse(program: Program) -> tuple[Symbols, list[Diagnostic]]:
    symbols = collect(program.files)
    check_symbols(program.files, symbols)
    diagnostics = [d for d in symbols.diagnostics if not _library_warning(d, program)]
    diagnostics = foreign_dimensions(diagnostics, program, symbols.dim)
    return symbols, _ordered(diagnostics, [f.path for f in program.files])


def _library_warning(d: Diagnostic, program: Program) -> bool:
    """A warning located in the shipped standard library, while checking a user's file.

    The library is checked on its own (``gmrules check rules/std/*.rules`` is clean); in a
    user's program its warnings are about the user's embeddings that a library rule leaves at
    their default (e.g. ``vel`` of a vertex ``split_edge`` creates), which the user cannot
    change in the library, so they are not shown.  Errors always are.
    """
    if d.severity != "warning":
        return False
    std = os.path.realpath(str(std_folder()))
    inside = os.path.realpath(d.file).startswith(std + os.sep)
    return inside and not os.path.realpath(program.main.path).startswith(std + os.sep)


def check_program(program: Program) -> list[Diagnostic]:
    """Every error and warning of a loaded program, in file order."""
    return _analyse(program)[1]


def _load_or_diagnose(loader: object) -> Program | Diagnostic:
    try:
        return loader()  # type: ignore[operator, no-any-return]
    except SourceError as exc:  # a syntax error, a missing or cyclic use
        return exc.diagnostic


def check_text(text: str, path: str = "<string>") -> list[Diagnostic]:
    """Every error and warning of a program given as text (its uses are loaded from disk)."""
    loaded = _load_or_diagnose(lambda: load_text(text, path))
    return [loaded] if isinstance(loaded, Diagnostic) else check_program(loaded)


def check_files(paths: Iterable[str | Path]) -> list[Diagnostic]:
    """Every error and warning of several files, each checked as the main file of a program.

    A file that does not parse (or load) gets its one diagnostic and the others are still
    checked.  A diagnostic of a file that several programs use is reported once.
    """
    out: list[Diagnostic] = []
    order: list[str] = []
    for path in paths:
        loaded = _load_or_diagnose(lambda p=path: load(p))  # type: ignore[misc]
        if isinstance(loaded, Diagnostic):
            out.append(loaded)
            order.append(loaded.file)
            continue
        out.extend(check_program(loaded))
        order.extend(f.path for f in loaded.files)
    return _ordered(out, list(dict.fromkeys(order)))


def load_checked(path: str | Path) -> CheckedProgram:
    """Load a `.rules` file with its uses and run every check.

    Raises:
        RulesSyntaxError: if a file does not parse.
        LoadError: for a missing file or a cycle of uses.
        CheckError: with every diagnostic (warnings included) if any is an error.
    """
    program = load(path)
    symbols, diagnostics = _analyse(program)
    if errors_of(diagnostics):
        raise CheckError(diagnostics)
    return CheckedProgram(symbols, list(program.files), program.main, diagnostics)
