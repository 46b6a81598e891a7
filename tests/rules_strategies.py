"""Hypothesis strategies for random `.rules` ASTs (every one expressible as text).

Used by the printer round-trip tests and the parser fuzz tests.
"""

from __future__ import annotations

from gmrules.rules import ast
from gmrules.rules.parser import KEYWORDS
from hypothesis import strategies as st

ASSIGN_OPS = ("=", "+=", "-=", "min=", "max=")
BINARY_OPS = ("+", "-", "*", "/", "^", "==", "!=", "<", "<=", ">", ">=", "and", "or")

identifiers = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,5}", fullmatch=True).filter(
    lambda s: s not in KEYWORDS
)
"""Valid identifiers that are not reserved words."""

number_texts = st.from_regex(
    r"([0-9]{1,4}|[0-9]{1,3}\.[0-9]{0,3}|\.[0-9]{1,3})([eE][+-]?[0-9]{1,2})?", fullmatch=True
)


def _num(text: str) -> ast.Num:
    return ast.Num(int(text) if text.isdigit() else float(text), text)


numbers = number_texts.map(_num)
strings = st.text(st.characters(exclude_characters='"\r\n'), max_size=8)
alphas = st.integers(0, 12)
orbit_lits = st.lists(st.one_of(alphas, st.none()), max_size=4).map(
    lambda xs: ast.OrbitLit(tuple(xs))
)
orbits = st.one_of(orbit_lits, st.sampled_from(ast.CELL_NAMES).map(ast.CellRef))

leaves = st.one_of(
    numbers,
    st.booleans().map(ast.Bool),
    identifiers.map(ast.Name),
    st.just(ast.Name("step")),  # the step number: a keyword, a name in expressions
    strings.map(ast.Str),
)


def _extend(children: st.SearchStrategy[ast.Expr]) -> st.SearchStrategy[ast.Expr]:
    kwargs = st.lists(st.tuples(identifiers, children), max_size=2).map(tuple)
    return st.one_of(
        st.builds(ast.BinOp, st.sampled_from(BINARY_OPS), children, children),
        st.builds(ast.UnaryOp, st.sampled_from(("-", "not")), children),
        st.builds(ast.Attr, children, identifiers),
        st.builds(ast.OrbitSel, children, orbit_lits),
        st.builds(ast.Call, identifiers, st.lists(children, max_size=3).map(tuple), kwargs),
        st.lists(children, max_size=3).map(lambda xs: ast.Tuple(tuple(xs))),
    )


expressions = st.recursive(leaves, _extend, max_leaves=12)

attr_chains = st.builds(
    lambda base, names: _chain(ast.Name(base), names),
    identifiers,
    st.lists(identifiers, min_size=1, max_size=3),
)


def _chain(base: ast.Expr, names: list[str]) -> ast.Expr:
    for n in names:
        base = ast.Attr(base, n)
    return base


statements = st.one_of(
    st.builds(ast.Let, identifiers, expressions),
    st.builds(
        ast.Assign,
        st.one_of(attr_chains, attr_chains, expressions),
        st.sampled_from(ASSIGN_OPS),
        expressions,
    ),
)

node_refs = st.builds(ast.NodeRef, identifiers, st.one_of(st.none(), orbit_lits))


@st.composite
def chains(draw: st.DrawFn) -> ast.Chain:
    nodes = draw(st.lists(node_refs, min_size=1, max_size=3))
    arcs = draw(st.lists(alphas.map(ast.Arc), min_size=len(nodes) - 1, max_size=len(nodes) - 1))
    return ast.Chain(tuple(nodes), tuple(arcs))


graphs = st.lists(chains(), max_size=3).map(lambda cs: ast.Graph(tuple(cs)))
guards = st.one_of(st.none(), expressions)

rules = st.builds(
    ast.Rule,
    identifiers,
    st.lists(st.builds(ast.Hook, identifiers, orbits), max_size=2).map(tuple),
    graphs,
    graphs,
    guards,
    st.lists(st.builds(ast.NodeAssign, identifiers, identifiers, expressions), max_size=2).map(
        tuple
    ),
    places=st.lists(st.builds(ast.NodePlace, identifiers, expressions), max_size=2).map(tuple),
)

attribute_rules = st.builds(
    ast.AttributeRule,
    identifiers,
    identifiers,
    orbits,
    st.lists(statements, max_size=4).map(tuple),
    guards,
)

calls = st.builds(
    ast.Call,
    identifiers,
    st.lists(expressions, max_size=3).map(tuple),
    st.lists(st.tuples(identifiers, expressions), max_size=2).map(tuple),
)

applies = st.one_of(
    st.builds(ast.Apply, identifiers, st.sampled_from(("all", "once"))),
    st.builds(ast.Apply, identifiers, st.sampled_from(("at", "once")), expressions),
)
step_items = st.one_of(
    st.builds(ast.CallRule, identifiers),
    st.builds(ast.WholeAssign, identifiers, st.sampled_from(ASSIGN_OPS), expressions),
    st.builds(ast.Integrate, identifiers),
    applies,
    st.builds(ast.ApplyProgram, st.lists(applies, max_size=3).map(tuple)),
)
step_blocks = st.lists(step_items, max_size=4).map(tuple)

small_ints = st.integers(0, 10**6)
scene_items = st.one_of(
    st.builds(ast.MeshFile, strings),
    st.builds(ast.MeshGen, calls),
    st.builds(ast.Init, step_blocks),
    st.builds(ast.Fix, expressions),
    st.builds(ast.Step, step_blocks),
    st.builds(
        ast.Run,
        small_ints,
        st.one_of(st.none(), small_ints),
        st.one_of(st.none(), strings),
        st.lists(identifiers, max_size=3).map(tuple),
    ),
)

declarations = st.one_of(
    st.builds(ast.GmapDecl, st.integers(0, 5)),
    st.builds(ast.Use, strings),
    st.builds(
        ast.ParamDecl,
        st.lists(st.builds(ast.Param, identifiers, expressions), min_size=1, max_size=3).map(
            tuple
        ),
    ),
    st.builds(
        ast.EmbeddingDecl,
        identifiers,
        st.sampled_from(ast.TYPES),
        orbits,
        st.one_of(st.none(), expressions),
        st.one_of(st.none(), st.sampled_from(ast.POLICIES)),
    ),
    rules,
    attribute_rules,
    st.builds(ast.Scene, identifiers, st.lists(scene_items, max_size=5).map(tuple)),
)

files = st.lists(declarations, max_size=5).map(lambda ds: ast.File(tuple(ds)))
"""Random whole files."""
