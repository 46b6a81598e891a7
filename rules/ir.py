"""The intermediate representation (IR) of attribute rules and expressions.

The IR is what :mod:`gmrules.rules.compile` produces from a checked AST and what the engine's
back ends execute.  It is plain, frozen, hashable data: no G-map arrays and no user text that
could reach generated code.  User names (embeddings, parameters, variables) only appear as
dictionary keys the engine looks up; generated code refers to paths, embeddings, parameters,
lets and hoisted values by their integer index.

Every expression node carries its ``type``: ``bool int float vec3 mat3``.  Values of a node
are per row: a scalar, a vec3 (3 components) or a mat3 (9 components, row-major).

Example (the IR of ``e.k * (norm(e.a0.pos - e.pos) - e.l0)`` in a rule over ``<a0>``)::

    Binary('float', '*', Read('float', 0, 'k'),
           Binary('float', '-', Call('float', 'norm', (Binary('vec3', '-', Read('vec3', 1,
           'pos'), Read('vec3', 0, 'pos')),)), Read('float', 0, 'l0')))

with paths ``(Path('e', ()), Path('e', (0,)))``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

__all__ = [
    "CLOCK",
    "CLOCK_PARAMS",
    "SCALAR_TYPES",
    "SIZES",
    "Binary",
    "Call",
    "Component",
    "Cond",
    "Const",
    "ExprIR",
    "HoistRef",
    "KernelIR",
    "LetRef",
    "Node",
    "ParamRef",
    "Path",
    "Read",
    "Reduce",
    "Unary",
    "Write",
    "children",
    "lets_needed",
    "param_component",
    "split_component",
    "walk",
]

SIZES = {"bool": 1, "int": 1, "float": 1, "vec3": 3, "mat3": 9}
"""Number of scalar components of each type."""

SCALAR_TYPES = ("bool", "int", "float")

CLOCK: dict[str, tuple[str, str]] = {"t": ("float", "@t"), "step": ("int", "@step")}
"""The run's clock, readable in every expression: name -> (type, the parameter name its value
is passed under).  ``t`` is the simulated time (s), ``step`` the number of steps done before
the current one; both are 0 in ``init`` and outside a run.  The parameter names start with
``@``, which no identifier does, so that a user's ``param t`` stays a different value."""

def param_component(name: str, k: int) -> str:
    """The parameter name component ``k`` (0, 1, 2) of the vec3 parameter ``name`` is passed
    under (a vec3 parameter is three float :class:`ParamRef`)."""
    return f"{name}.{k}"


def split_component(key: str) -> tuple[str, int] | None:
    """``("blade_dir", 2)`` for ``"blade_dir.2"``; None for a plain parameter name."""
    name, dot, k = key.rpartition(".")
    return (name, int(k)) if dot and k in ("0", "1", "2") else None


CLOCK_PARAMS = frozenset(key for _, key in CLOCK.values())
"""The parameter names of the clock (:class:`ParamRef` to them change every step: never
hoisted)."""


@dataclass(frozen=True)
class Path:
    """A dart path: the dart reached from variable ``root`` through ``alphas`` in order.

    ``Path('e', (0, 1))`` is α1(α0(e)).
    """

    root: str
    alphas: tuple[int, ...]


@dataclass(frozen=True)
class Const:
    """A constant; ``value`` holds the flat components (1, 3 or 9 numbers)."""

    type: str
    value: tuple[float | int | bool, ...]


@dataclass(frozen=True)
class ParamRef:
    """A parameter (``float``; ``int`` for the clock's ``step``), by its index in the IR's
    ``params``."""

    type: str
    index: int


@dataclass(frozen=True)
class Read:
    """The embedding ``emb`` of the cell that contains the dart of path ``path`` (an index
    into the IR's ``paths``), as it was before the rule.  A read of a cell the row wrote
    with ``=`` in an earlier statement is instead a :class:`LetRef` to the written value
    (see :mod:`gmrules.rules.own_cells`)."""

    type: str
    path: int
    emb: str


@dataclass(frozen=True)
class Reduce:
    """``kind(x.<orbit>.emb)``: ``kind`` over the distinct cells of ``emb``'s orbit type
    inside ``orbit`` of the path's dart.  ``kind`` is ``sum mean min max count``."""

    type: str
    kind: str
    path: int
    orbit: tuple[int, ...]
    emb: str


@dataclass(frozen=True)
class LetRef:
    """The value of ``let`` number ``index`` of the kernel (a user's ``let``, or the value
    an earlier ``=`` wrote into the row's own cell)."""

    type: str
    index: int


@dataclass(frozen=True)
class HoistRef:
    """An invariant subexpression, number ``index`` of ``KernelIR.hoisted``, computed once
    per topology version."""

    type: str
    index: int


@dataclass(frozen=True)
class Component:
    """Component ``index`` (0, 1, 2 for x, y, z) of a vec3."""

    type: str
    arg: Node
    index: int


@dataclass(frozen=True)
class Unary:
    """``-a`` (``op='neg'``) or ``not a`` (``op='not'``)."""

    type: str
    op: str
    arg: Node


@dataclass(frozen=True)
class Binary:
    """``a op b``; ``op`` in ``+ - * / ^ == != < <= > >= and or``.  Scalar operands of a
    vec3/mat3 operation broadcast."""

    type: str
    op: str
    left: Node
    right: Node


@dataclass(frozen=True)
class Call:
    """A built-in function (see :mod:`gmrules.rules.builtins`); ``sig`` is the index of the
    matched signature."""

    type: str
    func: str
    args: tuple[Node, ...]
    sig: int = 0


@dataclass(frozen=True)
class Cond:
    """``if(cond, a, b)``: both branches are computed, the row picks one (the numba back end
    computes only the branch taken when ``cond`` is the same in every row: constants and
    parameters)."""

    type: str
    cond: Node
    a: Node
    b: Node


Node = Const | ParamRef | Read | Reduce | LetRef | HoistRef | Component | Unary | Binary | Call \
    | Cond


def children(node: Node) -> tuple[Node, ...]:
    """The direct sub-expressions of a node."""
    if isinstance(node, Component | Unary):
        return (node.arg,)
    if isinstance(node, Binary):
        return (node.left, node.right)
    if isinstance(node, Call):
        return node.args
    if isinstance(node, Cond):
        return (node.cond, node.a, node.b)
    return ()


def walk(node: Node) -> Iterator[Node]:
    """Every node of an expression, parents before children."""
    stack = [node]
    while stack:
        n = stack.pop()
        yield n
        stack.extend(reversed(children(n)))


def lets_needed(lets: Sequence[Node], index: int, done: Callable[[int], bool]) -> list[int]:
    """The lets that let ``index`` reads, directly or through other lets, and that are not
    ``done``, with ``index`` itself: ascending, so that evaluating them in this order never
    meets an unevaluated let (a let only reads earlier ones).  Without recursion, so that a
    chain of thousands of lets costs no stack."""
    seen = {index}
    todo = [index]
    while todo:
        for n in walk(lets[todo.pop()]):
            if isinstance(n, LetRef) and n.index not in seen and not done(n.index):
                seen.add(n.index)
                todo.append(n.index)
    return sorted(seen)


@dataclass(frozen=True)
class Write:
    """``path.emb op value``.

    Attributes:
        path: index into the kernel's ``paths``.
        emb: the embedding written.
        op: ``= += -= min= max=``.
        value: the value (of the embedding's type, after int → float promotion).
        owned: True when the target cell belongs to the row's orbit (no other row writes it).
    """

    path: int
    emb: str
    op: str
    value: Node
    owned: bool


@dataclass(frozen=True)
class ExprIR:
    """A lowered expression over dart variables (guards, node assignments, ``fix``).

    Attributes:
        node: the expression.
        type: its type.
        paths: the dart paths it reads, indexed by :class:`Read` and :class:`Reduce`.
        params: parameter names, indexed by :class:`ParamRef`.
        param_defaults: declared values of the parameters (None where not a constant).
        embeddings: name -> (type, orbit) of every embedding it reads.
        lets: let values, indexed by :class:`LetRef` (empty for a plain expression).
    """

    node: Node
    type: str
    paths: tuple[Path, ...]
    params: tuple[str, ...] = ()
    param_defaults: tuple[float | None, ...] = ()
    embeddings: tuple[tuple[str, str, tuple[int, ...]], ...] = ()
    lets: tuple[Node, ...] = ()

    @property
    def reads(self) -> frozenset[str]:
        """Names of the embeddings read."""
        return frozenset(e[0] for e in self.embeddings)


@dataclass(frozen=True)
class KernelIR:
    """One attribute rule (or whole-embedding assignment), lowered.

    One row per orbit of type ``orbit``, at its representative dart, bound to ``var``.

    Attributes:
        name: the rule's name (``force=`` style for a whole assignment).
        var: the row variable (the root of every path).
        orbit: the row orbit type (sorted alphas).
        dim: the G-map dimension.
        paths: dart paths from the row dart; ``paths[0]`` is the row dart itself.
        lets: let values, in order (a let may use earlier lets); they include the values
            of ``=`` writes that later statements read back from the row's own cell.
        guard: a bool expression selecting rows, or None.
        stores: the writes, in statement order.
        params: parameter names (``ParamRef.index`` indexes this).
        param_defaults: the declared constant value of each parameter, or None.
        embeddings: (name, type, orbit) of every embedding read or written.
        hoisted: invariant subexpressions (see :func:`gmrules.rules.compile.hoist`).
        invariant: the embeddings the hoisting assumed unwritten during a step.
    """

    name: str
    var: str
    orbit: tuple[int, ...]
    dim: int
    paths: tuple[Path, ...]
    lets: tuple[Node, ...]
    guard: Node | None
    stores: tuple[Write, ...]
    params: tuple[str, ...]
    param_defaults: tuple[float | None, ...]
    embeddings: tuple[tuple[str, str, tuple[int, ...]], ...]
    hoisted: tuple[Node, ...] = ()
    invariant: frozenset[str] = field(default=frozenset())

    def expressions(self) -> Iterator[Node]:
        """Every top-level expression: lets, guard, store values, hoisted values."""
        yield from self.lets
        if self.guard is not None:
            yield self.guard
        for w in self.stores:
            yield w.value
        yield from self.hoisted

    @property
    def reads(self) -> frozenset[str]:
        """Names of the embeddings the rule reads (targets of ``+=`` etc. excluded)."""
        out: set[str] = set()
        for e in self.expressions():
            out.update(n.emb for n in walk(e) if isinstance(n, Read | Reduce))
        return frozenset(out)

    @property
    def writes(self) -> frozenset[str]:
        """Names of the embeddings the rule writes."""
        return frozenset(w.emb for w in self.stores)

    def emb_type(self, name: str) -> tuple[str, tuple[int, ...]]:
        """(type, orbit) of an embedding the rule uses."""
        for n, t, o in self.embeddings:
            if n == name:
                return t, o
        raise KeyError(name)
