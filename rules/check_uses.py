"""A library of another dimension, reported once at the user's ``use``.

``use "std/topology3d"`` in a 2-G-map program makes the library's own ``gmap 3`` conflict
and every alpha ``a3`` in it an error: a dozen errors inside a file the user did not write.
They are replaced by one error at the ``use`` of the user's file that loads the library
(directly or through other libraries).

Code: ``E-use-dimension``.
"""

from __future__ import annotations

from gmrules.rules import ast
from gmrules.rules.errors import Diagnostic
from gmrules.rules.loader import Program
from gmrules.rules.symbols import diagnostic_at

__all__ = ["foreign_dimensions"]


def _use_in_main(program: Program, path: str) -> ast.Use | None:
    """The ``use`` of the main file through which ``path`` was loaded, or None."""
    seen: set[str] = set()
    while path in program.loaded_by and path not in seen:
        seen.add(path)
        use, user = program.loaded_by[path]
        if user == program.main.path:
            return use
        path = user
    return None


def foreign_dimensions(diagnostics: list[Diagnostic], program: Program, dim: int
                       ) -> list[Diagnostic]:
    """The diagnostics with those inside a used file of another dimension replaced by one
    error at the main file's ``use`` that loads it."""
    sources = {f.path: f.source for f in program.files}
    out = list(diagnostics)
    for d in diagnostics:
        if d.code != "E-dimension-conflict" or d.file == program.main.path:
            continue
        use = _use_in_main(program, d.file)
        if use is None:
            continue
        theirs = next((g.dim for f in program.files if f.path == d.file for g in f.decls
                       if isinstance(g, ast.GmapDecl)), None)
        out = [x for x in out if x.file != d.file]
        out.append(diagnostic_at(
            use.span, "E-use-dimension",
            f"'{use.path}' is written for {theirs}-G-maps and this program is a "
            f"{dim}-G-map", sources=sources,
            hint=f"use a library for {dim}-G-maps (std/topology{dim}d, std/mass{dim}d...) "
                 "or change the program's 'gmap'"))
    return out
