"""Name resolution and typing of expressions and attribute rules.

The :class:`Elaborator` walks an expression once: it resolves every name (dart variables,
``let`` locals, parameters, embeddings, built-ins, constants), computes every type and
builds the typed IR (:mod:`gmrules.rules.ir`) at the same time.  Each problem is recorded
as a :class:`~gmrules.rules.errors.Diagnostic` with a stable code, the span of the offending
node and a hint where one is known; the check functions of this module only keep the
diagnostics, :mod:`gmrules.rules.compile` keeps the IR.

Diagnostic codes:

=========================  =================================================================
``E-unknown-name``         a bare name that is no variable, let, parameter or constant
``E-unknown-embedding``    ``x.name`` where ``name`` is neither an alpha nor an embedding
``E-unknown-function``     a call of something that is not a built-in
``E-unknown-cell``         ``volume`` in a 2-G-map
``E-underscore-orbit``     ``_`` in a rule's or a reduction's orbit
``E-alpha-range``          ``a4`` in a 3-G-map
``E-arity``                wrong number of arguments (or keyword arguments)
``E-type``                 operand or argument types that do not fit
``E-not-a-dart``           ``.name`` or ``.<orbit>`` applied to a value, not a dart
``E-dart-as-value``        a dart used where a value is expected (``e.a0 + 1``)
``E-orbit-outside-reduction``  ``x.<a0,a1>.pos`` outside ``sum``/``mean``/``min``/...
``E-bad-target``           an assignment target that is not ``dart.embedding``
``E-needs-reduction``      ``=`` into a cell that several rows share
``E-mixed-writes``         one embedding written by ``=`` twice, or with different kinds
``E-duplicate-let``        a let that reuses a variable's or an earlier let's name
``E-ambiguous-read``       a bare embedding in a whole assignment whose cell is not unique
``W-read-after-reduction`` a read of an embedding an earlier statement reduces into (``+=``):
                           reductions land after the rule, so it reads the value before it
``W-int-wrap``             an int embedding written from a product of ints that reads it: it
                           grows geometrically, and 64-bit integers wrap around silently
=========================  =================================================================

Statements run in order for each row: a read of a cell that an earlier ``=`` of the rule
wrote (the row's own cell) reads the new value; every other read sees the state before the
rule (see :mod:`gmrules.rules.own_cells` for what counts as the same cell).

Typing: see :mod:`gmrules.rules.builtins` for the operators and the matrix product.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from gmrules.rules import ast, ir
from gmrules.rules.builtins import BUILTINS, CONSTANTS, REDUCTIONS, match_signature
from gmrules.rules.own_cells import OwnCells
from gmrules.rules.symbols import Symbols

__all__ = [
    "ROW",
    "Elaborator",
    "VarInfo",
    "check_attribute",
    "check_expression",
    "check_whole_assign",
    "format_orbit",
]

ROW = "@row"
"""The row variable of a whole-embedding assignment (no user name can clash with it)."""

_ALPHA = re.compile(r"a([0-9]+)")
_COMPONENTS = {"x": 0, "y": 1, "z": 2}
_ARITH = ("+", "-", "*", "/", "^")
_COMPARE = ("==", "!=", "<", "<=", ">", ">=")
_NUMERIC = ("int", "float")


def format_orbit(orbit: Iterable[int | None]) -> str:
    """``<a0,a2>`` spelling of an orbit type."""
    return "<" + ",".join("_" if a is None else f"a{a}" for a in orbit) + ">"


@dataclass(frozen=True)
class VarInfo:
    """What a name in scope stands for.

    Attributes:
        kind: ``"dart"`` (a rule variable or hook) or ``"let"``.
        type: the value type of a let.
        orbit: the orbit type a dart variable stands for (may be empty).
        index: the let's index in the kernel.
    """

    kind: str
    type: str | None = None
    orbit: tuple[int, ...] = ()
    index: int = -1


@dataclass(frozen=True)
class _Dart:
    path: ir.Path


@dataclass(frozen=True)
class _Orbit:
    path: ir.Path
    orbit: tuple[int, ...]


@dataclass(frozen=True)
class _OrbitRead:
    path: ir.Path
    orbit: tuple[int, ...]
    emb: str


_Classified = _Dart | _Orbit | _OrbitRead | ir.Node


def _suggest(name: str, candidates: Iterable[str]) -> str | None:
    close = difflib.get_close_matches(name, sorted(set(candidates)), n=1)
    return f"did you mean '{close[0]}'?" if close else None


def _unify(a: str, b: str) -> str | None:
    """The common type of two operands (int promotes to float), or None."""
    if a == b:
        return a
    if {a, b} == {"int", "float"}:
        return "float"
    return None


def _is_scalar(t: str) -> bool:
    return t in _NUMERIC


def resolve_orbit(orbit: ast.OrbitRef, symbols: Symbols, report: _Reporter) -> \
        tuple[int, ...] | None:
    """Sorted alphas of an orbit reference, or None (with a diagnostic)."""
    try:
        alphas = ast.resolve_orbit(orbit, symbols.dim)
    except KeyError:
        report(orbit.span, "E-unknown-cell",
               f"there is no {getattr(orbit, 'name', '?')} in a {symbols.dim}-G-map",
               hint="cells are " + ", ".join(n for n in ast.CELL_NAMES
                                             if _has_cell(n, symbols.dim)))
        return None
    if any(a is None for a in alphas):
        report(orbit.span, "E-underscore-orbit", "this orbit cannot contain '_'")
        return None
    bad = [a for a in alphas if a is not None and not 0 <= a <= symbols.dim]
    if bad:
        report(orbit.span, "E-alpha-range", f"a{bad[0]} does not exist in a {symbols.dim}-G-map",
               hint=f"alphas are a0..a{symbols.dim}")
        return None
    return tuple(sorted({a for a in alphas if a is not None}))


def _has_cell(name: str, dim: int) -> bool:
    try:
        ast.cell_orbit(name, dim)
    except KeyError:
        return False
    return True


class _Reporter:
    """Records diagnostics on the symbol table, tagged with the rule's name."""

    def __init__(self, symbols: Symbols, rule: str | None) -> None:
        self.symbols = symbols
        self.rule = rule
        self.count = 0

    def __call__(self, span: ast.Span, code: str, message: str, hint: str | None = None) -> None:
        self.count += 1
        self.symbols.error(span, code, message, hint=hint, rule=self.rule)

    def warning(self, span: ast.Span, code: str, message: str, hint: str | None = None) -> None:
        self.symbols.warning(span, code, message, hint=hint, rule=self.rule)


class Elaborator:
    """Resolves, types and lowers the expressions of one rule (or one expression).

    Args:
        symbols: the program's declarations; diagnostics are appended to it.
        scope: names in scope (dart variables; lets are added by :meth:`add_let`).
        rule: the rule's name, for diagnostics.
        bare_root: in a whole-embedding assignment, the row variable that bare embedding
            names are read at; ``bare_orbit`` is its orbit.

    Attributes:
        paths: dart paths in first-use order.
        params: parameter names in first-use order.
        embeddings: name -> (type, orbit) of the embeddings used.
        lets: the let values so far.
        own: the own-cell writes and reduction targets of the statements so far.
    """

    def __init__(self, symbols: Symbols, scope: dict[str, VarInfo], rule: str | None = None,
                 bare_root: str | None = None, bare_orbit: tuple[int, ...] = ()) -> None:
        self.symbols = symbols
        self.scope = dict(scope)
        self.report = _Reporter(symbols, rule)
        self.bare_root = bare_root
        self.bare_orbit = bare_orbit
        self.paths: list[ir.Path] = []
        self.params: list[str] = []
        self.embeddings: dict[str, tuple[str, tuple[int, ...]]] = {}
        self.lets: list[ir.Node] = []
        self.own = OwnCells()

    # ------------------------------------------------------------------ bookkeeping

    @property
    def errors(self) -> int:
        return self.report.count

    def path_index(self, path: ir.Path) -> int:
        if path not in self.paths:
            self.paths.append(path)
        return self.paths.index(path)

    def _param(self, name: str, type_: str = "float") -> ir.ParamRef:
        if name not in self.params:
            self.params.append(name)
        return ir.ParamRef(type_, self.params.index(name))

    def _use_emb(self, name: str) -> tuple[str, tuple[int, ...]]:
        info = self.symbols.embeddings[name]
        self.embeddings[name] = (info.type, info.orbit)
        return info.type, info.orbit

    def add_let(self, let: ast.Let) -> None:
        """Type a ``let`` and bring its name into scope."""
        old = self.scope.get(let.name)
        if old is not None:
            what = "a rule variable" if old.kind == "dart" else "an earlier let"
            self.report(let.span, "E-duplicate-let", f"'{let.name}' is already {what}",
                        hint="choose another name")
        elif let.name in ir.CLOCK:
            self.report.warning(let.span, "W-hides-clock",
                                f"this let '{let.name}' hides the simulated time "
                                f"'{let.name}' in the rest of the rule",
                                hint="choose another name to read the time")
        node = self.value(let.value)
        if node is None:
            return
        self.lets.append(node)
        self.scope[let.name] = VarInfo("let", node.type, index=len(self.lets) - 1)

    # ------------------------------------------------------------------- expressions

    def value(self, e: ast.Expr) -> ir.Node | None:
        """The typed IR of a value expression, or None after reporting a diagnostic."""
        c = self._classify(e)
        if c is None:
            return None
        if isinstance(c, _Dart):
            hint = "read an embedding of its cell, e.g. '.pos'"
            if isinstance(e, ast.Name) and e.id in ir.CLOCK:
                hint = (f"the rule variable '{e.id}' hides the simulated time here: rename "
                        "the variable to read the time")
            self.report(e.span, "E-dart-as-value", "this is a dart, not a value", hint=hint)
            return None
        if isinstance(c, _Orbit | _OrbitRead):
            self.report(e.span, "E-orbit-outside-reduction",
                        "an orbit is only read inside a reduction",
                        hint="write sum(x.<a0,a1>.pos), mean(...), min(...), max(...) or "
                             "count(...)")
            return None
        return c

    def dart(self, e: ast.Expr) -> ir.Path | None:
        """The dart path of an expression that must be a dart, or None (reported)."""
        c = self._classify(e)
        if c is None:
            return None
        if not isinstance(c, _Dart):
            self.report(e.span, "E-not-a-dart", "a dart is expected here",
                        hint="start from a rule variable, e.g. 'e.a0'")
            return None
        return c.path

    def _classify(self, e: ast.Expr) -> _Classified | None:
        if isinstance(e, ast.Num):
            if isinstance(e.value, bool):
                return ir.Const("bool", (e.value,))
            t = "int" if isinstance(e.value, int) else "float"
            return ir.Const(t, (e.value,))
        if isinstance(e, ast.Bool):
            return ir.Const("bool", (bool(e.value),))
        if isinstance(e, ast.Name):
            return self._name(e)
        if isinstance(e, ast.Attr):
            return self._attr(e)
        if isinstance(e, ast.OrbitSel):
            return self._orbit_sel(e)
        if isinstance(e, ast.Call):
            return self._call(e)
        if isinstance(e, ast.BinOp):
            return self._binop(e)
        if isinstance(e, ast.UnaryOp):
            return self._unary(e)
        if isinstance(e, ast.Str):
            self.report(e.span, "E-type", "a string is not a value",
                        hint="strings are only paths in use, mesh and run")
            return None
        self.report(e.span, "E-type", "a tuple is not a value",
                    hint="tuples are only mesh generator arguments; use vec3(x, y, z)")
        return None

    def _name(self, e: ast.Name) -> _Classified | None:
        info = self.scope.get(e.id)
        if info is not None:
            if info.kind == "dart":
                return _Dart(ir.Path(e.id, ()))
            assert info.type is not None
            return ir.LetRef(info.type, info.index)
        if e.id in self.symbols.params:
            if param_type(self.symbols, e.id) == "vec3":
                comps = tuple(self._param(ir.param_component(e.id, k)) for k in range(3))
                return ir.Call("vec3", "vec3", comps)
            return self._param(e.id)
        if self.bare_root is not None and e.id in self.symbols.embeddings:
            if e.id in ir.CLOCK:
                self.report.warning(e.span, "W-hides-clock",
                                    f"'{e.id}' is the embedding '{e.id}' here, not the "
                                    "simulated time: whole assignments read embeddings bare",
                                    hint="rename the embedding to read the time here")
            return self._bare_read(e)
        if e.id in ir.CLOCK:
            return self._param(ir.CLOCK[e.id][1], ir.CLOCK[e.id][0])
        if e.id in CONSTANTS:
            t, v = CONSTANTS[e.id]
            return ir.Const(t, v)
        self._unknown_name(e)
        return None

    def _bare_read(self, e: ast.Name) -> ir.Node | None:
        t, orbit = self._use_emb(e.id)
        if not set(self.bare_orbit) <= set(orbit):
            self.report(e.span, "E-ambiguous-read",
                        f"'{e.id}' is on {format_orbit(orbit)}: one "
                        f"{format_orbit(self.bare_orbit)} cell holds several of its cells",
                        hint="read it in an attribute rule, e.g. with a reduction "
                             f"sum(v.{format_orbit(self.bare_orbit)}.{e.id})")
            return None
        assert self.bare_root is not None
        return ir.Read(t, self.path_index(ir.Path(self.bare_root, ())), e.id)

    def _unknown_name(self, e: ast.Name) -> None:
        darts = [n for n, v in self.scope.items() if v.kind == "dart"]
        hint: str | None
        if e.id in self.symbols.embeddings and darts:
            hint = f"embeddings are read from a dart: {darts[0]}.{e.id}"
        elif e.id in BUILTINS or e.id in REDUCTIONS:
            hint = f"'{e.id}' is a function: call it as {e.id}(...)"
        else:
            names = [*self.scope, *self.symbols.params, *CONSTANTS]
            if self.bare_root is not None:
                names += list(self.symbols.embeddings)
            hint = _suggest(e.id, names)
        self.report(e.span, "E-unknown-name", f"unknown name '{e.id}'", hint=hint)

    def _alpha(self, name: str) -> int | None:
        m = _ALPHA.fullmatch(name)
        return int(m.group(1)) if m else None

    def _attr(self, e: ast.Attr) -> _Classified | None:
        base = self._classify(e.base)
        if base is None:
            return None
        if isinstance(base, _Dart):
            a = self._alpha(e.name)
            if a is not None:
                if a > self.symbols.dim:
                    self.report(e.span, "E-alpha-range",
                                f"a{a} does not exist in a {self.symbols.dim}-G-map",
                                hint=f"alphas are a0..a{self.symbols.dim}")
                    return None
                return _Dart(ir.Path(base.path.root, (*base.path.alphas, a)))
            if e.name in self.symbols.embeddings:
                t, orbit = self._use_emb(e.name)
                self._read_after_reduction(e)
                own = self.own.read(base.path, e.name, orbit, t, self.lets)
                if own is not None:  # the row's own cell, written earlier in the rule
                    return own
                return ir.Read(t, self.path_index(base.path), e.name)
            self._unknown_embedding(e)
            return None
        if isinstance(base, _Orbit):
            if e.name in self.symbols.embeddings:
                self._use_emb(e.name)
                self._read_after_reduction(e)
                return _OrbitRead(base.path, base.orbit, e.name)
            if self._alpha(e.name) is not None:
                self.report(e.span, "E-type", "an orbit is not a dart: it has no alphas",
                            hint="write the alphas before the orbit: x.a0.<a1,a2>.pos")
                return None
            self._unknown_embedding(e)
            return None
        if isinstance(base, _OrbitRead):
            self.report(e.span, "E-type", "select components after the reduction",
                        hint=f"write sum(...).{e.name}")
            return None
        return self._component(e, base)

    def _read_after_reduction(self, e: ast.Attr) -> None:
        line = self.own.reduced.get(e.name)
        if line is not None:
            self.report.warning(
                e.span, "W-read-after-reduction",
                f"'{e.name}' is reduced into at line {line}: reductions land after the rule, "
                "so this reads its value from before the rule",
                hint="keep the contribution in a let and read that, or read "
                     f"'{e.name}' in a later rule")

    def _unknown_embedding(self, e: ast.Attr) -> None:
        hint = _suggest(e.name, self.symbols.embeddings)
        if hint is None:
            hint = f"after a dart come alphas a0..a{self.symbols.dim} or an embedding"
        self.report(e.span, "E-unknown-embedding", f"unknown embedding '{e.name}'", hint=hint)

    def _component(self, e: ast.Attr, base: ir.Node) -> ir.Node | None:
        if e.name in _COMPONENTS:
            if base.type != "vec3":
                self.report(e.span, "E-type", f"'.{e.name}' selects a vec3 component, but this "
                            f"is a {base.type}")
                return None
            return ir.Component("float", base, _COMPONENTS[e.name])
        self.report(e.span, "E-not-a-dart",
                    f"'.{e.name}' needs a dart, but this is a {base.type} value",
                    hint="embeddings and alphas are read from a dart, e.g. v.a0.pos; "
                         "components are .x .y .z")
        return None

    def _orbit_sel(self, e: ast.OrbitSel) -> _Classified | None:
        base = self._classify(e.base)
        if base is None:
            return None
        if not isinstance(base, _Dart):
            self.report(e.span, "E-not-a-dart", "an orbit is taken around a dart",
                        hint="write x.<a0,a1>.pos with x a rule variable")
            return None
        orbit = resolve_orbit(e.orbit, self.symbols, self.report)
        if orbit is None:
            return None
        return _Orbit(base.path, orbit)

    # ------------------------------------------------------------------------ calls

    def _call(self, e: ast.Call) -> ir.Node | None:
        if e.kwargs:
            self.report(e.span, "E-arity", f"{e.func}() takes no keyword arguments")
            return None
        if e.func == "if":
            return self._if(e)
        if e.func in REDUCTIONS and len(e.args) == 1:
            return self._reduce(e)
        b = BUILTINS.get(e.func)
        if b is None:
            self.report(e.span, "E-unknown-function", f"unknown function '{e.func}'",
                        hint=_suggest(e.func, [*BUILTINS, *REDUCTIONS, "if"]))
            return None
        args = [self.value(a) for a in e.args]
        if len(e.args) not in b.arities:
            self.report(e.span, "E-arity", f"{e.func}() takes {_ways(b.arities)} argument(s), "
                        f"not {len(e.args)}", hint=b.doc)
            return None
        if any(a is None for a in args):
            return None
        nodes = [a for a in args if a is not None]
        m = match_signature(b, [a.type for a in nodes])
        if m is None:
            got = ", ".join(a.type for a in nodes)
            sigs = "; ".join(f"{e.func}({', '.join(s)}) -> {r}" for s, r in b.sigs)
            self.report(e.span, "E-type", f"{e.func}() does not take ({got})", hint=sigs)
            return None
        return ir.Call(m[1], e.func, tuple(nodes), m[0])

    def _if(self, e: ast.Call) -> ir.Node | None:
        if len(e.args) != 3:
            self.report(e.span, "E-arity", f"if() takes 3 arguments, not {len(e.args)}",
                        hint="if(condition, value_if_true, value_if_false)")
            return None
        c, a, b = (self.value(x) for x in e.args)
        if c is None or a is None or b is None:
            return None
        if c.type != "bool":
            self.report(e.args[0].span, "E-type", f"the condition of if() is a {c.type}, "
                        "not a bool")
            return None
        t = _unify(a.type, b.type)
        if t is None:
            self.report(e.span, "E-type", f"the branches of if() are {a.type} and {b.type}",
                        hint="both branches need the same type")
            return None
        return ir.Cond(t, c, a, b)

    def _reduce(self, e: ast.Call) -> ir.Node | None:
        arg = self._classify(e.args[0])
        if arg is None:
            return None
        if not isinstance(arg, _OrbitRead):
            if e.func in ("min", "max"):
                self.report(e.span, "E-arity", f"{e.func}() takes 2 values, or one orbit read "
                            f"such as {e.func}(x.<a0,a1>.pos)")
            else:
                self.report(e.span, "E-type", f"{e.func}() reduces over an orbit",
                            hint=f"write {e.func}(x.<a0,a1>.pos)")
            return None
        t, _ = self.embeddings[arg.emb]
        allowed = {"sum": ("int", "float", "vec3", "mat3"), "mean": ("int", "float", "vec3",
                   "mat3"), "min": ("int", "float", "vec3"), "max": ("int", "float", "vec3"),
                   "count": ("bool", "int", "float", "vec3", "mat3")}[e.func]
        if t not in allowed:
            self.report(e.span, "E-type", f"{e.func}() does not reduce a {t}")
            return None
        rt = {"count": "int", "mean": "float" if t == "int" else t}.get(e.func, t)
        return ir.Reduce(rt, e.func, self.path_index(arg.path), arg.orbit, arg.emb)

    # -------------------------------------------------------------------- operators

    def _unary(self, e: ast.UnaryOp) -> ir.Node | None:
        a = self.value(e.operand)
        if a is None:
            return None
        if e.op == "not":
            if a.type != "bool":
                self.report(e.span, "E-type", f"'not' needs a bool, not a {a.type}")
                return None
            return ir.Unary("bool", "not", a)
        if a.type == "bool":
            self.report(e.span, "E-type", "'-' needs a number, vec3 or mat3, not a bool")
            return None
        return ir.Unary(a.type, "neg", a)

    def _binop(self, e: ast.BinOp) -> ir.Node | None:
        a, b = self.value(e.left), self.value(e.right)
        if a is None or b is None:
            return None
        t = self._binop_type(e.op, a.type, b.type)
        if isinstance(t, tuple):
            self.report(e.span, "E-type", t[0], hint=t[1])
            return None
        return ir.Binary(t, e.op, a, b)

    @staticmethod
    def _binop_type(op: str, a: str, b: str) -> str | tuple[str, str | None]:
        """The result type, or (message, hint) when the operands do not fit."""
        bad = (f"'{op}' does not take {a} and {b}", None)
        if op in ("and", "or"):
            return "bool" if a == b == "bool" else (f"'{op}' needs bools, not {a} and {b}", None)
        if "bool" in (a, b):
            if op in ("==", "!=") and a == b:
                return "bool"
            return bad
        if op in _COMPARE:
            if _is_scalar(a) and _is_scalar(b):
                return "bool"
            return (f"'{op}' compares numbers, not {a} and {b}",
                    "compare components (v.x) or norms (norm(v))")
        if op == "^":
            if _is_scalar(b) and (a in ("int", "float", "vec3")):
                return "vec3" if a == "vec3" else "float"
            return bad
        if {a, b} == {"mat3", "vec3"}:
            return (f"'{op}' does not take {a} and {b}",
                    "use mul(m, v) for the matrix-vector product" if op in ("*", "/") else None)
        if op in ("+", "-"):
            u = _unify(a, b)
            return u if u is not None else (bad[0], "add values of the same type")
        # * and /: equal types elementwise, or a scalar broadcast
        if _is_scalar(a) and _is_scalar(b):
            return "int" if (op == "*" and a == b == "int") else "float"
        if _is_scalar(a):
            return b
        if _is_scalar(b) or a == b:
            return a
        return bad


def _ways(arities: Sequence[int]) -> str:
    return " or ".join(str(n) for n in arities)


# ------------------------------------------------------------------------- statements

def _write_kind(op: str) -> str:
    return {"=": "=", "+=": "sum", "-=": "sum", "min=": "min", "max=": "max"}[op]


def elaborate_store(el: Elaborator, stmt: ast.Assign, row_orbit: tuple[int, ...],
                    kinds: dict[str, str]) -> ir.Write | None:
    """Type one assignment of an attribute rule; ``kinds`` tracks the write kind per
    embedding (for ``E-mixed-writes``)."""
    target = stmt.target
    if not isinstance(target, ast.Attr):
        el.report(target.span, "E-bad-target", "an assignment writes an embedding of a dart",
                  hint="write e.g. v.pos = ... or e.a0.force += ...")
        el.value(stmt.value)
        return None
    if target.name in _COMPONENTS and target.name not in el.symbols.embeddings:
        el.report(target.span, "E-bad-target", "an assignment writes a whole embedding",
                  hint="write v.pos = vec3(...)")
        el.value(stmt.value)
        return None
    path = el.dart(target.base)
    value = el.value(stmt.value)
    if path is None:
        return None
    if target.name not in el.symbols.embeddings:
        el._unknown_embedding(target)
        return None
    t, orbit = el._use_emb(target.name)
    kind = _write_kind(stmt.op)
    old = kinds.get(target.name)
    if old is not None and (old != kind or kind == "="):
        el.report(stmt.span, "E-mixed-writes",
                  f"'{target.name}' is already written with {_show_kind(old)} in this rule",
                  hint="compute the value with lets and write it once")
        return None
    kinds[target.name] = kind
    owned = set(orbit) <= set(row_orbit) and set(path.alphas) <= set(row_orbit)
    if stmt.op == "=" and not owned:
        _needs_reduction(el, stmt, target.name, orbit, path, row_orbit)
        return None
    if value is None or not _store_type_ok(el, stmt, t, value):
        return None
    if t == "int" and _int_growth(el, value, target.name):
        el.report.warning(
            stmt.span, "W-int-wrap",
            f"'{target.name}' grows by a product of ints of itself: 64-bit integers wrap "
            "around silently beyond 2^63 - 1 (about 9.2e18), in both back ends",
            hint=f"declare '{target.name}' a float if it can grow that large")
    if stmt.op == "=":
        el.own.assigned(path, target.name, orbit, t, value)
    else:
        el.own.reduced_into(target.name, stmt.span.line)
    return ir.Write(el.path_index(path), target.name, stmt.op, value, owned)


def _int_growth(el: Elaborator, value: ir.Node, name: str) -> bool:
    """Whether ``value`` holds an int product (``*``) that reads embedding ``name``
    (directly or through lets): written back into ``name`` each time the rule runs, the
    value grows geometrically, and 64-bit integers wrap around without an error."""
    stack: list[tuple[object, bool]] = [(value, False)]
    seen: set[tuple[int, bool]] = set()
    while stack:
        node, product = stack.pop()
        if isinstance(node, ir.LetRef):
            if (node.index, product) not in seen:
                seen.add((node.index, product))
                stack.append((el.lets[node.index], product))
        elif isinstance(node, ir.Read | ir.Reduce):
            if product and node.emb == name:
                return True
        elif isinstance(node, ir.Binary):
            inner = product or (node.op == "*" and node.type == "int")
            stack += [(node.left, inner), (node.right, inner)]
        elif isinstance(node, ir.Call):
            stack += [(a, product) for a in node.args]
        elif isinstance(node, ir.Unary | ir.Component):
            stack.append((node.arg, product))
        elif isinstance(node, ir.Cond):
            stack += [(getattr(node, f), product) for f in node.__dataclass_fields__
                      if f != "type"]
    return False


def _show_kind(kind: str) -> str:
    return {"=": "'='", "sum": "'+=' or '-='", "min": "'min='", "max": "'max='"}[kind]


def _needs_reduction(el: Elaborator, stmt: ast.Assign, name: str, orbit: tuple[int, ...],
                     path: ir.Path, row_orbit: tuple[int, ...]) -> None:
    if not set(orbit) <= set(row_orbit):
        why = (f"'{name}' is on {format_orbit(orbit)}, which is not inside the rule's orbit "
               f"{format_orbit(row_orbit)}: several rows share one of its cells")
    else:
        outside = [a for a in path.alphas if a not in row_orbit]
        why = (f"the path leaves the rule's orbit {format_orbit(row_orbit)} through "
               f"a{outside[0]}: another row owns that cell")
    el.report(stmt.span, "E-needs-reduction", why,
              hint="use += to accumulate into a cell several rows share (or -=, min=, max=)")


def _store_type_ok(el: Elaborator, stmt: ast.Assign, t: str, value: ir.Node) -> bool:
    if not (value.type == t or (t == "float" and value.type == "int")):
        el.report(stmt.value.span, "E-type", f"'{_name_of(stmt.target)}' is a {t}, the value a "
                  f"{value.type}")
        return False
    allowed = {"=": ("bool", "int", "float", "vec3", "mat3"),
               "+=": ("int", "float", "vec3", "mat3"), "-=": ("int", "float", "vec3", "mat3"),
               "min=": ("int", "float", "vec3"), "max=": ("int", "float", "vec3")}[stmt.op]
    if t not in allowed:
        el.report(stmt.span, "E-type", f"'{stmt.op}' does not apply to a {t}")
        return False
    return True


def _name_of(target: ast.Expr) -> str:
    return target.name if isinstance(target, ast.Attr) else "target"


def rule_orbit(rule: ast.AttributeRule, symbols: Symbols, el: Elaborator) -> tuple[int, ...] | None:
    """The resolved row orbit of an attribute rule, or None (reported)."""
    return resolve_orbit(rule.orbit, symbols, el.report)


def elaborate_attribute(rule: ast.AttributeRule, symbols: Symbols) -> \
        tuple[Elaborator, tuple[int, ...] | None, ir.Node | None, list[ir.Write]]:
    """Resolve and type a whole attribute rule (diagnostics go to ``symbols``)."""
    el = Elaborator(symbols, {}, rule=rule.name)
    orbit = rule_orbit(rule, symbols, el)
    el.scope[rule.var] = VarInfo("dart", orbit=orbit or ())
    el.path_index(ir.Path(rule.var, ()))
    guard = None
    if rule.guard is not None:
        guard = el.value(rule.guard)
        if guard is not None and guard.type != "bool":
            el.report(rule.guard.span, "E-type", f"a guard is a bool, not a {guard.type}")
            guard = None
    stores: list[ir.Write] = []
    kinds: dict[str, str] = {}
    for stmt in rule.body:
        if isinstance(stmt, ast.Let):
            el.add_let(stmt)
        elif orbit is not None:
            w = elaborate_store(el, stmt, orbit, kinds)
            if w is not None:
                stores.append(w)
        else:
            el.value(stmt.value)
    return el, orbit, guard, stores


def elaborate_whole_assign(item: ast.WholeAssign, symbols: Symbols) -> \
        tuple[Elaborator, tuple[int, ...] | None, ir.Write | None]:
    """Resolve and type ``emb op expr`` over ``emb``'s own orbit."""
    info = symbols.embeddings.get(item.embedding)
    if info is None:
        el = Elaborator(symbols, {}, rule=f"{item.embedding} {item.op}")
        el.report(item.span, "E-unknown-embedding", f"unknown embedding '{item.embedding}'",
                  hint=_suggest(item.embedding, symbols.embeddings))
        el.value(item.value)
        return el, None, None
    el = Elaborator(symbols, {}, rule=f"{item.embedding} {item.op}", bare_root=ROW,
                    bare_orbit=info.orbit)
    el.path_index(ir.Path(ROW, ()))
    value = el.value(item.value)
    el._use_emb(item.embedding)
    stmt = ast.Assign(ast.Name(item.embedding, span=item.span), item.op, item.value,
                      span=item.span)
    if value is None or not _store_type_ok(el, stmt, info.type, value):
        return el, info.orbit, None
    return el, info.orbit, ir.Write(0, item.embedding, item.op, value, True)


# ------------------------------------------------------------------- public checks

def param_type(symbols: Symbols, name: str) -> str:
    """The type of parameter ``name``: ``vec3`` when its value is one, else ``float`` (an
    int parameter is a float; a parameter of another type is reported by the checker and
    typed ``float`` here).  Memoised in ``symbols.param_types``; a parameter met again while
    it is being typed (a cycle, reported elsewhere) is a ``float``."""
    got = symbols.param_types.get(name)
    if got is not None:
        return got
    symbols.param_types[name] = "float"  # while typing it: a cycle ends here
    before = len(symbols.diagnostics)
    node = Elaborator(symbols, {}).value(symbols.params[name].value)
    del symbols.diagnostics[before:]  # the checker reports the value's own errors
    got = "vec3" if node is not None and node.type == "vec3" else "float"
    symbols.param_types[name] = got
    return got


def check_attribute(rule: ast.AttributeRule, symbols: Symbols) -> None:
    """Check an attribute rule; diagnostics are appended to ``symbols.diagnostics``."""
    elaborate_attribute(rule, symbols)


def check_whole_assign(item: ast.WholeAssign, symbols: Symbols) -> None:
    """Check a scene's whole-embedding assignment (``force = vec3(0,-9.81,0) * mass``)."""
    elaborate_whole_assign(item, symbols)


def check_expression(expr: ast.Expr, scope: dict[str, VarInfo], symbols: Symbols,
                     rule: str | None = None) -> str | None:
    """Check an expression over dart variables; returns its type, or None on error
    (diagnostics are appended to ``symbols.diagnostics``)."""
    el = Elaborator(symbols, scope, rule=rule)
    node = el.value(expr)
    return None if node is None else node.type
