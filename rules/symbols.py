"""The symbol table of a program: every declaration of a file and the files it uses.

:func:`collect` walks the parsed files in dependency order (used files first) and gathers
the dimension, parameters, embeddings, topological rules, attribute rules and scenes, with a
diagnostic for each duplicate or missing declaration.  The checker, the compiler, the
rewriter and the scheduler all read declarations from a :class:`Symbols`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from gmrules.rules import ast
from gmrules.rules.errors import Diagnostic
from gmrules.rules.ir import CLOCK

__all__ = ["EmbeddingInfo", "Symbols", "collect", "diagnostic_at"]


def diagnostic_at(
    span: ast.Span,
    code: str,
    message: str,
    *,
    severity: str = "error",
    hint: str | None = None,
    rule: str | None = None,
    sources: dict[str, str] | None = None,
) -> Diagnostic:
    """A :class:`Diagnostic` at a span, with the source line when the text is known."""
    line_text = None
    if sources is not None and span.file in sources:
        lines = sources[span.file].splitlines()
        if 1 <= span.line <= len(lines):
            line_text = lines[span.line - 1]
    end_col = span.end_col if span.end_line == span.line else None
    return Diagnostic(span.file, span.line, span.col, severity, code, message, hint,
                      line_text, rule, end_col)


@dataclass(frozen=True)
class EmbeddingInfo:
    """A declared embedding, its orbit resolved for the program's dimension.

    Attributes:
        name: embedding name.
        type: ``bool int float vec3 mat3``.
        orbit: sorted alpha indices.
        default: the default expression, or None (zero).
        decl: the declaration (for spans).
    """

    name: str
    type: str
    orbit: tuple[int, ...]
    default: ast.Expr | None
    decl: ast.EmbeddingDecl

    @property
    def policy(self) -> str:
        """What a cell created by a rewrite gets (``new ...``; ``default`` when unsaid)."""
        return self.decl.policy or "default"


@dataclass
class Symbols:
    """Every declaration visible in a program.

    Attributes:
        dim: the G-map dimension (``gmap N``; 2 when no file says it).
        params: name -> declaration, in declaration order.
        embeddings: name -> resolved embedding.
        rules: topological rules by name.
        attributes: attribute rules by name.
        scenes: scenes by name, in declaration order.
        sources: file path -> text, for diagnostics.
        diagnostics: problems found while collecting (duplicates, bad dimension...).
        param_types: the type of each parameter typed so far (``float`` or ``vec3``; see
            :func:`gmrules.rules.types.param_type`).
    """

    dim: int = 2
    params: dict[str, ast.Param] = field(default_factory=dict)
    embeddings: dict[str, EmbeddingInfo] = field(default_factory=dict)
    rules: dict[str, ast.Rule] = field(default_factory=dict)
    attributes: dict[str, ast.AttributeRule] = field(default_factory=dict)
    scenes: dict[str, ast.Scene] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    diagnostics: list[Diagnostic] = field(default_factory=list)
    param_types: dict[str, str] = field(default_factory=dict, compare=False, repr=False)
    _by_orbit: tuple[int, dict[tuple[int, ...], list[str]]] | None = field(
        default=None, init=False, repr=False, compare=False)

    def embeddings_by_orbit(self) -> dict[tuple[int, ...], list[str]]:
        """Embedding names by orbit type: each group in declaration order, the groups in
        order of first declaration.  Computed once (again only if embeddings are added), so
        that a check per rule costs the orbits, not the embeddings."""
        if self._by_orbit is None or self._by_orbit[0] != len(self.embeddings):
            groups: dict[tuple[int, ...], list[str]] = {}
            for name, emb in self.embeddings.items():
                groups.setdefault(tuple(emb.orbit), []).append(name)
            self._by_orbit = (len(self.embeddings), groups)
        return self._by_orbit[1]

    def error(self, span: ast.Span, code: str, message: str, **kw: object) -> None:
        """Record an error at a span."""
        self.diagnostics.append(
            diagnostic_at(span, code, message, sources=self.sources, **kw)  # type: ignore[arg-type]
        )

    def warning(self, span: ast.Span, code: str, message: str, **kw: object) -> None:
        """Record a warning at a span."""
        self.diagnostics.append(
            diagnostic_at(span, code, message, severity="warning", sources=self.sources,
                          **kw)  # type: ignore[arg-type]
        )

    def kind_of(self, name: str) -> str | None:
        """What a global name is: ``param``, ``embedding``, ``rule``, ``attribute``,
        ``scene`` or None."""
        for kind, table in (("param", self.params), ("embedding", self.embeddings),
                            ("rule", self.rules), ("attribute", self.attributes),
                            ("scene", self.scenes)):
            if name in table:
                return kind
        return None


def _dimension(files: list[ast.File], symbols: Symbols) -> None:
    """The program's dimension: the main file's ``gmap`` (the last file), else the first one
    found; every other ``gmap`` that differs is an E-dimension-conflict where it is."""
    decl: ast.GmapDecl | None = None
    for f in files[-1:] + files[:-1]:
        for d in f.decls:
            if not isinstance(d, ast.GmapDecl):
                continue
            if d.dim not in (1, 2, 3):
                symbols.error(d.span, "E-dimension",
                              f"a G-map has dimension 1, 2 or 3, not {d.dim}")
            elif decl is not None and decl.dim != d.dim:
                symbols.error(d.span, "E-dimension-conflict",
                              f"gmap {d.dim} conflicts with gmap {decl.dim} declared at "
                              f"{decl.span.file}:{decl.span.line}")
            else:
                decl = d
    if decl is not None and decl.dim in (1, 2, 3):
        symbols.dim = decl.dim


def _embedding(d: ast.EmbeddingDecl, symbols: Symbols) -> EmbeddingInfo | None:
    if d.type not in ast.TYPES:
        symbols.error(d.span, "E-unknown-type", f"unknown type '{d.type}'",
                      hint="types are " + ", ".join(ast.TYPES))
        return None
    try:
        alphas = ast.resolve_orbit(d.orbit, symbols.dim)
    except KeyError:
        symbols.error(d.orbit.span, "E-unknown-cell",
                      f"there is no {getattr(d.orbit, 'name', '?')} in a {symbols.dim}-G-map")
        return None
    if any(a is None for a in alphas):
        symbols.error(d.orbit.span, "E-underscore-orbit", "an embedding's orbit cannot contain '_'")
        return None
    bad = [a for a in alphas if a is not None and not 0 <= a <= symbols.dim]
    if bad:
        symbols.error(d.orbit.span, "E-alpha-range",
                      f"a{bad[0]} does not exist in a {symbols.dim}-G-map",
                      hint=f"alphas are a0..a{symbols.dim}")
        return None
    orbit = tuple(sorted({a for a in alphas if a is not None}))
    if d.policy == "interpolate" and d.type not in ast.INTERPOLATED_TYPES:
        symbols.error(d.span, "E-policy-type",
                      f"embedding '{d.name}' is a {d.type}: it cannot interpolate",
                      hint="only float, vec3 and mat3 values mix; write 'new copy' or "
                           "'new default'")
    return EmbeddingInfo(d.name, d.type, orbit, d.default, d)


def _declare(table: dict, name: str, decl: object, span: ast.Span, symbols: Symbols) -> None:
    kind = symbols.kind_of(name)
    if kind is not None:
        first = table.get(name) if name in table else None
        where = ""
        first_span = getattr(first, "span", None) or getattr(getattr(first, "decl", None),
                                                              "span", None)
        if first_span is not None:
            where = f" (first declared at {first_span.file}:{first_span.line})"
        article = "an" if kind[0] in "aeiou" else "a"
        symbols.error(span, "E-duplicate",
                      f"'{name}' is already declared as {article} {kind}{where}")
        return
    table[name] = decl


def _param(p: ast.Param, symbols: Symbols) -> None:
    """A parameter declared again in a later file overrides the earlier value (a library
    gives defaults, the user's file sets them); twice in one file is an error."""
    if p.name in CLOCK:
        symbols.warning(p.span, "W-hides-clock", f"parameter '{p.name}' hides the simulated "
                        f"time '{p.name}' in every expression", hint="choose another name "
                        "(expressions read the current time as t)")
    first = symbols.params.get(p.name)
    if first is not None and first.span.file != p.span.file:
        symbols.params[p.name] = p
        return
    _declare(symbols.params, p.name, p, p.span, symbols)


def _same_embedding(a: EmbeddingInfo, b: EmbeddingInfo) -> bool:
    """Same type, orbit and default, and no two different policies (an unsaid one agrees)."""
    policies = {p for p in (a.decl.policy, b.decl.policy) if p is not None}
    return (a.type == b.type and a.orbit == b.orbit and a.default == b.default
            and len(policies) <= 1)


def _embedding_decl(d: ast.EmbeddingDecl, symbols: Symbols) -> None:
    """Declaring an embedding again with the same type, orbit and default is allowed (two
    library files may both need ``pos``); a different declaration is an error."""
    info = _embedding(d, symbols)
    if info is None:
        return
    first = symbols.embeddings.get(d.name)
    if first is not None and _same_embedding(first, info):
        if first.decl.policy is None and d.policy is not None:
            symbols.embeddings[d.name] = info  # the declaration that says the policy
        return
    if first is not None:
        symbols.error(d.span, "E-embedding-conflict",
                      f"embedding '{d.name}' is already declared as {first.type} on "
                      f"<{','.join(f'a{a}' for a in first.orbit)}> at "
                      f"{first.decl.span.file}:{first.decl.span.line}",
                      hint="an embedding may be declared again only with the same type, "
                           "orbit, default and policy")
        return
    _declare(symbols.embeddings, d.name, info, d.span, symbols)


def collect(files: Iterable[ast.File]) -> Symbols:
    """Gather the declarations of parsed files (used files first, the main file last)."""
    files = list(files)
    symbols = Symbols(sources={f.path: f.source for f in files})
    _dimension(files, symbols)
    for f in files:
        for d in f.decls:
            if isinstance(d, ast.ParamDecl):
                for p in d.params:
                    _param(p, symbols)
            elif isinstance(d, ast.EmbeddingDecl):
                _embedding_decl(d, symbols)
            elif isinstance(d, ast.Rule):
                _declare(symbols.rules, d.name, d, d.span, symbols)
            elif isinstance(d, ast.AttributeRule):
                _declare(symbols.attributes, d.name, d, d.span, symbols)
            elif isinstance(d, ast.Scene):
                _declare(symbols.scenes, d.name, d, d.span, symbols)
    return symbols
