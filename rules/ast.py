"""The abstract syntax tree of the `.rules` language.

Every node is a frozen dataclass carrying its source :class:`Span`.  Spans do not take part
in equality (``compare=False``), so that ``parse(print(ast)) == ast`` holds for the
pretty-printer.

The tree is the *parsed* form: names are not resolved yet.  ``x.a0.pos.y`` is a chain of
:class:`Attr` nodes; the checker decides which step is an alpha, an embedding or a vector
component.  Cell names (``vertex``, ``edge``...) are kept as :class:`CellRef` and resolved to
alpha tuples for the file's dimension by :func:`resolve_orbit`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = [
    "CELL_NAMES",
    "INTERPOLATED_TYPES",
    "POLICIES",
    "TYPES",
    "Apply",
    "ApplyProgram",
    "Arc",
    "Assign",
    "Attr",
    "AttributeRule",
    "BinOp",
    "Bool",
    "Call",
    "CallRule",
    "CellRef",
    "Chain",
    "Decl",
    "EmbeddingDecl",
    "Expr",
    "File",
    "Fix",
    "GmapDecl",
    "Graph",
    "Hook",
    "Init",
    "Integrate",
    "Let",
    "MeshFile",
    "MeshGen",
    "Name",
    "NodeAssign",
    "NodePlace",
    "NodeRef",
    "Num",
    "OrbitLit",
    "OrbitRef",
    "OrbitSel",
    "Param",
    "ParamDecl",
    "Rule",
    "Run",
    "Scene",
    "SceneItem",
    "Span",
    "Step",
    "StepItem",
    "Stmt",
    "Str",
    "Tuple",
    "UnaryOp",
    "Use",
    "WholeAssign",
    "applies_of",
    "cell_orbit",
    "resolve_orbit",
]

TYPES = ("bool", "int", "float", "vec3", "mat3")

POLICIES = ("interpolate", "copy", "default")
"""What a cell created by a rewrite gets for an embedding (``new ...`` of a declaration)."""

INTERPOLATED_TYPES = ("float", "vec3", "mat3")
"""The types a weighted combination is defined for (``new interpolate``)."""


@dataclass(frozen=True)
class Span:
    """A region of a source file.  Lines and columns are 1-based; ``end_col`` is exclusive."""

    file: str = "<string>"
    line: int = 1
    col: int = 1
    end_line: int = 1
    end_col: int = 1


NOSPAN = Span()


# --------------------------------------------------------------------------- orbits


@dataclass(frozen=True)
class OrbitLit:
    """An orbit literal ``<a0,_,a2>``.  ``None`` stands for ``_`` (only legal in labels)."""

    alphas: tuple[int | None, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class CellRef:
    """A cell name used as an orbit: ``vertex``, ``edge``, ``face``, ``volume``,
    ``component``."""

    name: str
    span: Span = field(default=NOSPAN, compare=False, repr=False)


OrbitRef = OrbitLit | CellRef

CELL_NAMES = ("vertex", "edge", "face", "volume", "component")


def cell_orbit(name: str, dim: int) -> tuple[int, ...]:
    """The orbit type of a named cell in an n-G-map.

    The i-cell is the orbit of every alpha but ``a_i``; ``component`` is all alphas.

    Raises:
        KeyError: if the cell does not exist in that dimension (``volume`` in 2D).
    """
    index = {"vertex": 0, "edge": 1, "face": 2, "volume": 3}
    if name == "component":
        return tuple(range(dim + 1))
    i = index[name]
    if i > dim:
        raise KeyError(name)
    return tuple(a for a in range(dim + 1) if a != i)


def resolve_orbit(orbit: OrbitRef, dim: int) -> tuple[int | None, ...]:
    """Alpha indices of an orbit reference in dimension ``dim`` (``None`` for ``_``)."""
    if isinstance(orbit, CellRef):
        return cell_orbit(orbit.name, dim)
    return orbit.alphas


# ----------------------------------------------------------------------- expressions


@dataclass(frozen=True)
class Num:
    """A numeric literal; ``text`` is the spelling (``1e-3``) for printing."""

    value: float | int
    text: str
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Bool:
    value: bool
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Str:
    """A string literal (only in ``use``, ``mesh`` and ``run`` paths and generator args)."""

    value: str
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Name:
    """A bare identifier: a parameter, a ``let`` variable, a rule variable, ``I3``..."""

    id: str
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Attr:
    """``base.name``: an alpha step (``a0``), an embedding (``pos``) or a component (``y``)."""

    base: Expr
    name: str
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class OrbitSel:
    """``base.<a0,a1>``: the orbit of a dart, only as the base of an embedding read inside a
    reduction such as ``sum(x.<a0,a1>.pos)``."""

    base: Expr
    orbit: OrbitRef
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Call:
    """A call of a built-in (``norm(d)``, ``vec3(x,y,z)``, ``if(c,a,b)``, ``sum(...)``).

    ``kwargs`` only occurs in mesh generator calls."""

    func: str
    args: tuple[Expr, ...]
    kwargs: tuple[tuple[str, Expr], ...] = ()
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class BinOp:
    """A binary operation.  ``op`` is one of ``+ - * / ^ == != < <= > >= and or``."""

    op: str
    left: Expr
    right: Expr
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class UnaryOp:
    """``-e`` or ``not e``."""

    op: str
    operand: Expr
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Tuple:
    """``(a, b)``: only as a mesh generator argument."""

    items: tuple[Expr, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)


Expr = Num | Bool | Str | Name | Attr | OrbitSel | Call | BinOp | UnaryOp | Tuple


# ------------------------------------------------------------------------ statements


@dataclass(frozen=True)
class Let:
    name: str
    value: Expr
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Assign:
    """``target op value`` with ``op`` in ``= += -= min= max=``; ``target`` is an
    :class:`Attr` chain ending in an embedding (``e.a0.force``)."""

    target: Expr
    op: str
    value: Expr
    span: Span = field(default=NOSPAN, compare=False, repr=False)


Stmt = Let | Assign


# --------------------------------------------------------------------- declarations


@dataclass(frozen=True)
class GmapDecl:
    dim: int
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Use:
    path: str
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Param:
    name: str
    value: Expr
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class ParamDecl:
    """``param a = 1, b = 2``."""

    params: tuple[Param, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class EmbeddingDecl:
    """``embedding name : type on orbit [= default] [new interpolate|copy|default]``.

    ``policy`` is what a cell created by a rewrite gets when the rule sets no expression for
    it (DESIGN.md §3.1): ``interpolate`` the weights of the rule's placement of a node of
    the cell, ``copy`` the value of the placement's first node, ``default`` the declared
    default; None when the declaration names none (it behaves as ``default``).
    """

    name: str
    type: str
    orbit: OrbitRef
    default: Expr | None = None
    policy: str | None = None
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Hook:
    """A rule parameter ``n0: <a0,a2>``."""

    name: str
    orbit: OrbitRef
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class NodeRef:
    """A node mention in a graph, with its label if written there (``n1:<a2>``)."""

    name: str
    label: OrbitLit | None = None
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Arc:
    """An explicit arc ``-aI-`` between the neighbouring nodes of a chain."""

    alpha: int
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Chain:
    """``n0 -a0- n1 -a1- n2``: ``len(arcs) == len(nodes) - 1``."""

    nodes: tuple[NodeRef, ...]
    arcs: tuple[Arc, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Graph:
    """The ``left { ... }`` or ``right { ... }`` block: chains separated by space or ``;``."""

    chains: tuple[Chain, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class NodeAssign:
    """``m0.pos = expr`` in a topological rule: the embedding of a right-hand node's orbit."""

    node: str
    embedding: str
    value: Expr
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class NodePlace:
    """``m0 = mix(n0, n1, 0.5)`` or ``m1 = mean(n0.<a0,a1>)`` in a topological rule: a new
    node placed as a weighted combination of matched nodes; the new cells of its orbits take
    that combination for every ``interpolate`` embedding (DESIGN.md §3.1)."""

    node: str
    value: Expr
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Rule:
    """A topological rule."""

    name: str
    hooks: tuple[Hook, ...]
    left: Graph
    right: Graph
    guard: Expr | None = None
    assigns: tuple[NodeAssign, ...] = ()
    span: Span = field(default=NOSPAN, compare=False, repr=False)
    places: tuple[NodePlace, ...] = ()


@dataclass(frozen=True)
class AttributeRule:
    """``attribute name(var: orbit) [when guard] { stmts }``."""

    name: str
    var: str
    orbit: OrbitRef
    body: tuple[Stmt, ...]
    guard: Expr | None = None
    span: Span = field(default=NOSPAN, compare=False, repr=False)


# -------------------------------------------------------------------------- scenes


@dataclass(frozen=True)
class MeshFile:
    """``mesh "part.msh"``: a file, relative to the scene file."""

    path: str
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class MeshGen:
    """``mesh grid(30, 30, size=(1, 1))``: a generator call."""

    call: Call
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class CallRule:
    """A bare rule name in ``init`` or ``step``: run that attribute rule."""

    name: str
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class WholeAssign:
    """``force = vec3(0,-9.81,0) * mass``: an assignment over an embedding's own orbit."""

    embedding: str
    op: str
    value: Expr
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Integrate:
    """``integrate symplectic_euler``, or ``integrate static(tol=1e-10, maxiter=30)``:
    ``options`` are the solver's keyword options (name, value expression), in order."""

    name: str
    options: tuple[tuple[str, Expr], ...] = ()
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Apply:
    """``apply r``, ``apply r once``, ``apply r at <expr>`` or ``apply r once at <expr>``.
    ``mode`` is ``"all"``, ``"once"`` or ``"at"``; ``at`` is the condition (``"at"``, and
    ``"once"`` when it has one: the first match where it holds)."""

    rule: str
    mode: str = "all"
    at: Expr | None = None
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class ApplyProgram:
    """``apply { r1; r2 at <expr>; r3 once }``: topological rules applied in order as one
    topological event (DESIGN.md §3.3): each sees the G-map the previous one left, the
    ``init`` items re-run once at the end on every cell any of them touched, and the
    stable time step is estimated again once.  Each entry is an :class:`Apply`."""

    applies: tuple[Apply, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)

    @property
    def rules(self) -> tuple[str, ...]:
        """The rules' names, in order."""
        return tuple(a.rule for a in self.applies)


StepItem = CallRule | WholeAssign | Integrate | Apply | ApplyProgram


def applies_of(item: object) -> tuple[Apply, ...]:
    """The rules a step item applies: itself for an :class:`Apply`, its entries for an
    :class:`ApplyProgram`, none for another item."""
    if isinstance(item, Apply):
        return (item,)
    if isinstance(item, ApplyProgram):
        return item.applies
    return ()


@dataclass(frozen=True)
class Init:
    items: tuple[StepItem, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Step:
    items: tuple[StepItem, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Fix:
    """``fix <expr over v>``: the vertices where the expression holds do not move."""

    expr: Expr
    var: str = "v"
    span: Span = field(default=NOSPAN, compare=False, repr=False)


@dataclass(frozen=True)
class Run:
    """``run N steps [every K -> "path" write a, b]``."""

    steps: int
    every: int | None = None
    path: str | None = None
    write: tuple[str, ...] = ()
    span: Span = field(default=NOSPAN, compare=False, repr=False)


SceneItem = MeshFile | MeshGen | Init | Fix | Step | Run


@dataclass(frozen=True)
class Scene:
    name: str
    items: tuple[SceneItem, ...]
    span: Span = field(default=NOSPAN, compare=False, repr=False)


Decl = GmapDecl | Use | ParamDecl | EmbeddingDecl | Rule | AttributeRule | Scene


@dataclass(frozen=True)
class File:
    """A parsed `.rules` file."""

    decls: tuple[Decl, ...]
    path: str = field(default="<string>", compare=False)
    source: str = field(default="", compare=False, repr=False)
