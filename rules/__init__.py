"""The `.rules` language: grammar, parser, AST, checker and expression lowering.

Example:
    >>> from gmrules.rules import parse, format_file
    >>> f = parse("gmap 2\\nembedding pos : vec3 on vertex\\n")
    >>> f.decls[0].dim
    2
    >>> parse(format_file(f)) == f
    True
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from gmrules.rules.lazy import lazy_exports

if TYPE_CHECKING:
    from gmrules.rules.compile import lower_attribute, lower_expression, lower_whole_assign
    from gmrules.rules.errors import CheckError, Diagnostic, GmrulesError, RulesSyntaxError
    from gmrules.rules.loader import LoadError, Program, load, load_text
    from gmrules.rules.parser import parse, parse_file
    from gmrules.rules.printer import format_expr, format_file

#: public name -> the module that defines it (imported on first use, PEP 562, so that
#: ``gmrules.rules.errors`` can be imported without the parser, the checker and lark)
_HOMES = {
    **dict.fromkeys(("lower_attribute", "lower_expression", "lower_whole_assign"),
                    "gmrules.rules.compile"),
    **dict.fromkeys(("CheckError", "Diagnostic", "GmrulesError", "RulesSyntaxError"),
                    "gmrules.rules.errors"),
    **dict.fromkeys(("LoadError", "Program", "load", "load_text"), "gmrules.rules.loader"),
    **dict.fromkeys(("parse", "parse_file"), "gmrules.rules.parser"),
    **dict.fromkeys(("format_expr", "format_file"), "gmrules.rules.printer"),
}

__all__ = [
    "CheckError",
    "Diagnostic",
    "GmrulesError",
    "LoadError",
    "Program",
    "RulesSyntaxError",
    "format_expr",
    "format_file",
    "load",
    "load_text",
    "lower_attribute",
    "lower_expression",
    "lower_whole_assign",
    "parse",
    "parse_file",
]


__getattr__, __dir__ = lazy_exports(__name__, _HOMES, __all__)
