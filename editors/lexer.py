"""A Pygments lexer for `.rules` files, registered as ``rules`` (and ``gmrules``).

Pygments finds it through the ``pygments.lexers`` entry point of gmrules' ``pyproject.toml``,
so that ```` ```rules ```` blocks are highlighted by mkdocs (``pymdownx.highlight``), Sphinx
and ``pygmentize -l rules scene.rules``.  Its word lists come from
:mod:`gmrules.editors.words`, which derives them from the grammar and the built-ins table.

The tokens: comments ``Comment.Single``; strings ``String.Double``; numbers
``Number.Integer`` / ``Number.Float``; declaration words ``Keyword.Declaration`` (and the
name after ``rule``, ``attribute``, ``scene`` ``Name.Function``); other reserved words
``Keyword``; ``and or not`` ``Operator.Word``; ``true false`` ``Keyword.Constant``; ``new
interpolate`` ``Keyword`` + ``Keyword.Pseudo``; types ``Keyword.Type``; built-in calls
``Name.Builtin``; ``I3 pi`` ``Name.Constant``; cell names ``Name.Builtin.Pseudo``; orbit
literals ``<a0,a1>`` and alpha links ``.a0`` ``Name.Tag``; arcs ``-a0-`` ``Operator``;
embeddings read through ``.name`` ``Name.Attribute``.  A character the language does not
use is an ``Error`` token.
"""

from __future__ import annotations

from typing import ClassVar

from gmrules.editors import words as w
from pygments.lexer import RegexLexer, bygroups, words
from pygments.token import (
    Comment,
    Keyword,
    Name,
    Number,
    Operator,
    Punctuation,
    String,
    Whitespace,
)

__all__ = ["RulesLexer"]

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_ORBIT = r"<\s*(?:(?:a[0-9]+|_)\s*(?:,\s*(?:a[0-9]+|_)\s*)*)?>"
_EXP = r"(?:[eE][+-]?[0-9]+)"
_NOT_AFTER_NAME = r"(?<![A-Za-z0-9_])"


class RulesLexer(RegexLexer):
    """Lexer for the `.rules` language of gmrules (topological and attribute rules on
    generalized maps, and the scenes that run them)."""

    name = "gmrules rules"
    aliases: ClassVar[list[str]] = ["rules", "gmrules"]
    filenames: ClassVar[list[str]] = ["*.rules"]
    mimetypes: ClassVar[list[str]] = ["text/x-gmrules"]

    tokens: ClassVar[dict] = {
        "root": [
            (r"[ \t\f\r\n]+", Whitespace),
            (r"#[^\r\n]*", Comment.Single),
            (r'"[^"\r\n]*"', String.Double),
            (rf"\b({'|'.join(w.POLICY)})(\s+)({'|'.join(w.POLICY_WORDS)})\b",
             bygroups(Keyword, Whitespace, Keyword.Pseudo)),
            (rf"\b(rule|attribute|scene)(\s+)({_NAME})",
             bygroups(Keyword.Declaration, Whitespace, Name.Function)),
            (words(w.DECLARATIONS, prefix=r"\b", suffix=r"\b"), Keyword.Declaration),
            (words(w.WORD_OPERATORS, prefix=r"\b", suffix=r"\b"), Operator.Word),
            (words(w.LITERALS, prefix=r"\b", suffix=r"\b"), Keyword.Constant),
            (words(w.KEYWORDS, prefix=r"\b", suffix=r"\b"), Keyword),
            (words(w.TYPES, prefix=r"\b", suffix=r"\b"), Keyword.Type),
            (r"\b(min|max)=", Operator),  # the reductions into a cell: v.m min= x
            (words(w.BUILTINS, prefix=r"\b", suffix=r"\b(?=\s*\()"), Name.Builtin),
            (words(w.CONSTANTS, prefix=r"\b", suffix=r"\b"), Name.Constant),
            (words(w.CELLS, prefix=r"\b", suffix=r"\b"), Name.Builtin.Pseudo),
            (_ORBIT, Name.Tag),
            (r"-a[0-9]+-", Operator),  # an arc of a rule's graph: n0 -a0- n1
            (r"(\.)(a[0-9]+)\b", bygroups(Punctuation, Name.Tag)),
            (rf"(\.)({_NAME})", bygroups(Punctuation, Name.Attribute)),
            (rf"{_NOT_AFTER_NAME}(?:[0-9]+\.[0-9]*|\.[0-9]+){_EXP}?", Number.Float),
            (rf"{_NOT_AFTER_NAME}[0-9]+{_EXP}", Number.Float),
            (rf"{_NOT_AFTER_NAME}[0-9]+", Number.Integer),
            (_NAME, Name),
            (r"\+=|-=|==|!=|<=|>=|->|[-+*/^=<>]", Operator),
            (r"[{}(),;:.]", Punctuation),
        ],
    }
