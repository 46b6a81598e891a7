"""The words of the `.rules` language, as highlighters group them.

Derived when this module is imported from the language itself, so that they cannot drift:
the reserved words from ``rules/grammar.lark`` (every word the grammar spells in quotes), the
types and cell names from :mod:`gmrules.rules.ast`, the built-in functions, reductions and
named constants from :mod:`gmrules.rules.builtins`, the placements' ``mix`` from
:mod:`gmrules.rules.placement`.  The Pygments lexer is built from these lists; the tests
compare the TextMate grammar's lists against them.

Importing this module reads the grammar file and imports the AST, built-ins and placement
modules (no lark, no numpy).
"""

from __future__ import annotations

import re
from importlib import resources

from gmrules.rules import ast
from gmrules.rules import builtins as _builtins
from gmrules.rules.placement import PLACEMENT_CALLS

__all__ = ["BUILTINS", "CELLS", "CONSTANTS", "DECLARATIONS", "GRAMMAR_WORDS", "KEYWORDS",
           "LITERALS", "POLICY", "POLICY_WORDS", "TYPES", "WORD_OPERATORS", "grammar_words"]

_WORD = re.compile(r'"([A-Za-z][A-Za-z0-9_]*)"')
_COMMENT = re.compile(r"//[^\n]*")
_REGEX = re.compile(r"/(?:[^/\\\n]|\\.)+/[imslux]*")


def grammar_words(text: str) -> frozenset[str]:
    """Every word the lark grammar ``text`` spells as a quoted literal (``"scene"``), outside
    its comments and regular expressions: the reserved words and the policy words."""
    for pattern in (_COMMENT, _REGEX):
        text = pattern.sub(" ", text)
    return frozenset(_WORD.findall(text))


def _read_grammar() -> str:
    return (resources.files("gmrules.rules") / "grammar.lark").read_text(encoding="utf-8")


GRAMMAR_WORDS = grammar_words(_read_grammar())
"""Every word of ``grammar.lark``: the parser's reserved words, ``new`` and the policies."""


def _present(words: tuple[str, ...]) -> tuple[str, ...]:
    """The words the grammar still spells (a word dropped from the language drops out)."""
    return tuple(w for w in words if w in GRAMMAR_WORDS)


DECLARATIONS = _present(("gmap", "use", "param", "embedding", "rule", "attribute", "scene"))
"""The words that start a declaration."""

WORD_OPERATORS = _present(("and", "or", "not"))
"""The logical operators."""

LITERALS = _present(("true", "false"))
"""The boolean literals."""

POLICY = _present(("new",))
"""``new``, which starts an embedding's policy (a keyword only there)."""

POLICY_WORDS = _present(ast.POLICIES)
"""What follows ``new``: ``interpolate``, ``copy``, ``default`` (keywords only there)."""

KEYWORDS = tuple(sorted(GRAMMAR_WORDS.difference(DECLARATIONS, WORD_OPERATORS, LITERALS,
                                                 POLICY, POLICY_WORDS)))
"""The other reserved words: ``on``, ``when``, ``left``, ``let``, ``step``, ``apply``..."""

TYPES = tuple(ast.TYPES)
"""The value types (``vec3`` and ``mat3`` are also the constructors' names)."""

BUILTINS = tuple(sorted({*_builtins.BUILTINS, *_builtins.REDUCTIONS, *PLACEMENT_CALLS,
                         "if"}.difference(TYPES)))
"""The built-in functions, the reductions and the placements' ``mix``, and ``if`` (the
typer's conditional), less the type names."""

CONSTANTS = tuple(sorted(_builtins.CONSTANTS))
"""The named constants (``I3``, ``pi``)."""

CELLS = tuple(ast.CELL_NAMES)
"""The cell names used as orbits (``vertex`` ... ``component``)."""
