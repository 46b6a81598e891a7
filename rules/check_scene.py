"""The static checks of scenes (DESIGN.md §3.3).

Generators.  ``rules/`` does not import ``engine/`` (DESIGN.md §1), so the mesh generators a
scene may call are listed here, in :data:`GENERATORS`, with the G-map dimension each builds
and its arguments, mirroring :mod:`gmrules.engine.mesh.generators` (``grid``, ``box``,
``polyline`` and its alias ``line``).  A test of the engine's side keeps the two in step;
argument *values* the checker cannot see (parameters) are left to the generator itself.

Codes: ``E-scene-no-mesh``, ``E-scene-duplicate-item``, ``E-unknown-generator``,
``E-mesh-dimension``, ``E-generator-args``, ``E-mesh-missing``, ``E-unknown-rule``,
``E-call-topological``, ``E-apply-attribute``, ``E-unknown-integrator``,
``E-integrate-option`` (an unknown option or a bad value), ``E-type`` (``fix``,
``apply ... at``), ``E-run-steps``, ``E-run-every``, ``E-unknown-embedding`` (``write``),
``W-write-without-output``, ``E-no-derivative`` (:mod:`gmrules.rules.check_jacobian`);
whole-embedding assignments are checked by :func:`gmrules.rules.types.check_whole_assign`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from gmrules.rules import ast, types
from gmrules.rules.check_common import did_you_mean, expression_type
from gmrules.rules.check_jacobian import check_jacobian
from gmrules.rules.check_new_cells import check_new_cells
from gmrules.rules.symbols import Symbols

__all__ = ["GENERATORS", "INTEGRATORS", "Generator", "check_scene"]

INTEGRATORS = ("explicit_euler", "symplectic_euler", "verlet", "rk2", "rk4", "implicit_euler",
               "static")
"""The built-in integrators of ``integrate`` (a user attribute rule may be named too)."""

INTEGRATOR_OPTIONS: dict[str, dict[str, str]] = {
    "static": {"tol": "tol", "maxiter": "count"},
    "implicit_euler": {"tol": "tol", "maxiter": "count", "direct_max": "size"},
}
"""The keyword options of ``integrate NAME(key=value)`` and the kind of each value (``tol``:
a number in (0, 1); ``count``: an integer ≥ 1; ``size``: an integer ≥ 0); they mirror
:attr:`gmrules.physics.integrators.Integrator.options` (a test keeps the two in step)."""


@dataclass(frozen=True)
class Generator:
    """A mesh generator a scene can call.

    Attributes:
        name: its name in ``mesh name(...)``.
        dim: the dimension of the G-map it builds.
        counts: how many leading positional arguments are cell counts (positive integers).
        options: the other arguments, in positional order, name -> kind (``"number"``,
            ``"int"``, ``"tupleN"`` for N numbers, or ``"str:a|b"`` for one of the strings).
    """

    name: str
    dim: int
    counts: int
    options: tuple[tuple[str, str], ...]

    def signature(self) -> str:
        """``grid(w, h, size=(x, y), tri="right")``-like spelling for hints."""
        counts = {1: ["n"], 2: ["w", "h"], 3: ["nx", "ny", "nz"]}[self.counts]
        return f"{self.name}({', '.join(counts + [name + '=...' for name, _ in self.options])})"


GENERATORS: dict[str, Generator] = {
    "grid": Generator("grid", 2, 2, (("size", "tuple2"),
                                     ("tri", "str:right|left|alternate|cross|staggered"))),
    "box": Generator("box", 3, 3, (("size", "tuple3"), ("kind", "str:hex|tet"),
                                   ("tets_per_hex", "int"))),
    "polyline": Generator("polyline", 1, 1, (("length", "number"), ("direction", "tuple3"))),
    "line": Generator("line", 1, 1, (("length", "number"), ("direction", "tuple3"))),
}
"""The generators of :mod:`gmrules.engine.mesh.generators`, by the name a scene calls."""

_SINGLE = {ast.MeshFile: "mesh", ast.MeshGen: "mesh", ast.Fix: "fix", ast.Run: "run",
           ast.Init: "init", ast.Step: "step"}


class _SceneChecker:
    """The checks of one scene; diagnostics go to ``symbols``."""

    def __init__(self, scene: ast.Scene, symbols: Symbols) -> None:
        self.scene = scene
        self.symbols = symbols

    def error(self, span: ast.Span, code: str, message: str, hint: str | None = None) -> None:
        self.symbols.error(span, code, message, hint=hint, rule=self.scene.name)

    def warning(self, span: ast.Span, code: str, message: str, hint: str | None = None) -> None:
        self.symbols.warning(span, code, message, hint=hint, rule=self.scene.name)

    def run(self) -> None:
        self.structure()
        for item in self.scene.items:
            if isinstance(item, ast.MeshGen):
                self.generator(item)
            elif isinstance(item, ast.MeshFile):
                self.mesh_file(item)
            elif isinstance(item, (ast.Init, ast.Step)):
                for sub in item.items:
                    self.step_item(sub)
                if isinstance(item, ast.Init):
                    self.init_items(item)
                else:
                    self.integrated(item)
                    check_jacobian(item, self.symbols, self.scene.name)
            elif isinstance(item, ast.Fix):
                self.fix(item)
            elif isinstance(item, ast.Run):
                self.run_item(item)

    # -- structure

    def structure(self) -> None:
        seen: dict[str, ast.Span] = {}
        for item in self.scene.items:
            kind = _SINGLE[type(item)]
            if kind in seen:
                self.error(item.span, "E-scene-duplicate-item",
                           f"scene '{self.scene.name}' has a second '{kind}' (the first is at "
                           f"line {seen[kind].line})",
                           f"a scene has at most one '{kind}'" + (
                               "; put all its items in one block" if kind in ("init", "step")
                               else ""))
            else:
                seen[kind] = item.span
        if "mesh" not in seen:
            self.error(self.scene.span, "E-scene-no-mesh",
                       f"scene '{self.scene.name}' has no mesh",
                       'add one, e.g. mesh grid(10, 10) or mesh "part.msh"')

    # -- meshes

    def mesh_file(self, item: ast.MeshFile) -> None:
        if item.span.file.startswith("<"):  # text without a file: nothing to resolve against
            return
        where = Path(item.span.file).parent / item.path
        if not where.exists():
            self.error(item.span, "E-mesh-missing", f"cannot find the mesh file '{item.path}'",
                       f"looked for {where} (mesh paths are relative to the scene's file)")

    def generator(self, item: ast.MeshGen) -> None:
        call = item.call
        gen = GENERATORS.get(call.func)
        if gen is None:
            self.error(call.span, "E-unknown-generator", f"unknown mesh generator '{call.func}'",
                       did_you_mean(call.func, GENERATORS, what="generators"))
            return
        if gen.dim != self.symbols.dim:
            self.error(call.span, "E-mesh-dimension",
                       f"{gen.name} builds a {gen.dim}-G-map but this program is a "
                       f"{self.symbols.dim}-G-map",
                       "declare the dimension with 'gmap N' or use a generator of this "
                       "dimension: " + ", ".join(g.name for g in GENERATORS.values()
                                                 if g.dim == self.symbols.dim))
            return
        self.generator_args(gen, call)

    def generator_args(self, gen: Generator, call: ast.Call) -> None:
        names = [name for name, _ in gen.options]
        kinds = dict(gen.options)
        if len(call.args) < gen.counts or len(call.args) > gen.counts + len(names):
            self.error(call.span, "E-generator-args",
                       f"{gen.name} takes {gen.counts} cell count"
                       f"{'s' if gen.counts > 1 else ''}, then options; "
                       f"got {len(call.args)} positional argument"
                       f"{'s' if len(call.args) != 1 else ''}",
                       f"write {gen.signature()}")
            return
        for arg in call.args[:gen.counts]:
            self.argument(gen, "a cell count", "count", arg)
        given = list(zip(names, call.args[gen.counts:], strict=False))
        for key, value in call.kwargs:
            if key not in kinds:
                self.error(value.span, "E-generator-args",
                           f"{gen.name} has no argument '{key}'",
                           did_you_mean(key, names, what=f"options of {gen.name}"))
                continue
            if key in (n for n, _ in given):
                self.error(value.span, "E-generator-args", f"'{key}' is given twice")
                continue
            given.append((key, value))
        for key, value in given:
            self.argument(gen, f"'{key}'", kinds[key], value)

    def argument(self, gen: Generator, what: str, kind: str, value: ast.Expr) -> None:
        problem = _argument_problem(kind, value, self.symbols)
        if problem is not None:
            self.error(value.span, "E-generator-args", f"{what} of {gen.name} {problem}",
                       f"write {gen.signature()}")

    # -- init and step

    def step_item(self, item: ast.StepItem) -> None:
        if isinstance(item, ast.CallRule):
            self.call_rule(item)
        elif isinstance(item, ast.WholeAssign):
            types.check_whole_assign(item, self.symbols)
        elif isinstance(item, ast.Integrate):
            self.integrate(item)
        elif isinstance(item, ast.Apply):
            self.apply(item)
        elif isinstance(item, ast.ApplyProgram):
            self.program(item)

    def init_items(self, init: ast.Init) -> None:
        """``init`` runs attribute rules and assignments once on the mesh, and again on the
        cells each topological change of the run touches: it cannot apply or integrate."""
        for item in init.items:
            if isinstance(item, ast.Apply | ast.ApplyProgram) and ast.applies_of(item):
                rule = ast.applies_of(item)[0].rule
                what = f"apply {rule}" if isinstance(item, ast.Apply) else "apply { ... }"
                self.error(item.span, "E-init-item",
                           f"'{what}' cannot be in init: init holds attribute rules "
                           "and assignments, run on the mesh before the first step",
                           f"to edit the mesh once before the run, apply the rule to the mesh "
                           f"file: gmrules apply FILE.rules {rule} MESH -o cut.vtu, and "
                           f'use mesh "cut.vtu"')
            elif isinstance(item, ast.Integrate):
                self.error(item.span, "E-init-item",
                           f"'integrate {item.name}' cannot be in init: time steps are in step",
                           f"move it to the step block: step {{ ...; integrate {item.name} }}")

    def integrated(self, step: ast.Step) -> None:
        """A step that writes forces but has no ``integrate`` moves nothing."""
        if any(isinstance(i, ast.Integrate) for i in step.items):
            return
        writer = next((i for i in step.items if "force" in self.writes(i)), None)
        if writer is not None:
            self.warning(writer.span, "W-no-integrate",
                         "the step computes 'force' but has no 'integrate': nothing will move",
                         "end the step with, e.g., integrate symplectic_euler")

    def writes(self, item: ast.StepItem) -> set[str]:
        """The embeddings a step item writes (attribute rules and assignments)."""
        if isinstance(item, ast.WholeAssign):
            return {item.embedding}
        rule = self.symbols.attributes.get(item.name) \
            if isinstance(item, ast.CallRule) else None
        if rule is None:
            return set()
        return {s.target.name for s in rule.body
                if isinstance(s, ast.Assign) and isinstance(s.target, ast.Attr)}

    def call_rule(self, item: ast.CallRule) -> None:
        if item.name in self.symbols.attributes:
            return
        if item.name in self.symbols.rules:
            self.error(item.span, "E-call-topological",
                       f"'{item.name}' is a topological rule: it is applied, not called",
                       f"write: apply {item.name}")
        elif item.name in INTEGRATORS:
            self.error(item.span, "E-unknown-rule",
                       f"'{item.name}' is an integrator, not an attribute rule",
                       f"write: integrate {item.name}")
        else:
            self.error(item.span, "E-unknown-rule", f"unknown attribute rule '{item.name}'",
                       did_you_mean(item.name, self.symbols.attributes, what="attribute rules"))

    def integrate(self, item: ast.Integrate) -> None:
        if item.name in INTEGRATORS or item.name in self.symbols.attributes:
            self.integrate_options(item)
            return
        self.error(item.span, "E-unknown-integrator", f"unknown integrator '{item.name}'",
                   did_you_mean(item.name, [*INTEGRATORS, *self.symbols.attributes])
                   or "the integrators are " + ", ".join(INTEGRATORS))

    def integrate_options(self, item: ast.Integrate) -> None:
        """``integrate NAME(key=value)``: known keys, each a number or a parameter."""
        known = INTEGRATOR_OPTIONS.get(item.name, {})
        seen: set[str] = set()
        for key, value in item.options:
            span = getattr(value, "span", item.span)
            if key not in known:
                self.error(span, "E-integrate-option",
                           f"'{item.name}' has no option '{key}'",
                           "its options are " + ", ".join(known) if known else
                           f"'{item.name}' takes no options: write integrate {item.name}")
                continue
            if key in seen:
                self.error(span, "E-integrate-option", f"option '{key}' is given twice")
            seen.add(key)
            self.option_value(item.name, key, known[key], value, span)

    def option_value(self, name: str, key: str, kind: str, value: ast.Expr,
                     span: ast.Span) -> None:
        if isinstance(value, ast.Name) and value.id in self.symbols.params:
            return  # checked against its value when the run starts
        number = value.value if isinstance(value, ast.Num) else None
        ok = {"tol": lambda x: 0 < x < 1,
              "count": lambda x: float(x).is_integer() and x >= 1,
              "size": lambda x: float(x).is_integer() and x >= 0}[kind]
        if number is None or not ok(number):
            want = {"tol": "a number between 0 and 1", "count": "an integer >= 1",
                    "size": "an integer >= 0"}[kind]
            self.error(span, "E-integrate-option",
                       f"option '{key}' of '{name}' must be {want} (a number or a parameter)",
                       f"for example: integrate {name}({key}="
                       f"{ {'tol': '1e-10', 'count': '30', 'size': '1000'}[kind]})")

    def program(self, item: ast.ApplyProgram) -> None:
        """Each rule of ``apply { ... }`` is checked as a single ``apply``; an empty program
        is an error."""
        if not item.applies:
            self.error(item.span, "E-empty-program", "'apply { }' applies no rule",
                       "name the topological rules to apply in order: apply { r1; r2 }")
        for applied in item.applies:
            self.apply(applied)

    def apply(self, item: ast.Apply) -> None:
        rule = self.symbols.rules.get(item.rule)
        if rule is None:
            if item.rule in self.symbols.attributes:
                self.error(item.span, "E-apply-attribute",
                           f"'{item.rule}' is an attribute rule: it is called, not applied",
                           f"write its name alone: {item.rule}")
            else:
                self.error(item.span, "E-unknown-rule", f"unknown topological rule '{item.rule}'",
                           did_you_mean(item.rule, self.symbols.rules,
                                        what="topological rules"))
            return
        if item.at is None:
            return
        orbit = _hook_orbit(rule, self.symbols.dim)
        darts = {h.name: orbit for h in rule.hooks}
        t = expression_type(item.at, darts, self.symbols, self.scene.name)
        if t is not None and t != "bool":
            self.error(item.at.span, "E-type",
                       f"'apply {item.rule} at' takes a condition over the hook "
                       f"{', '.join(darts) or 'row'}, not a {t}",
                       f"for example: apply {item.rule} at "
                       f"{rule.hooks[0].name if rule.hooks else 'n0'}.pos.x > 0.5")

    # -- fix and run

    def fix(self, item: ast.Fix) -> None:
        vertex = ast.cell_orbit("vertex", self.symbols.dim)
        t = expression_type(item.expr, {item.var: vertex}, self.symbols, self.scene.name)
        if t is not None and t != "bool":
            self.error(item.expr.span, "E-type",
                       f"'fix' takes a condition over the vertex {item.var}, not a {t}",
                       f"for example: fix {item.var}.pos.y > 0.999")

    def run_item(self, item: ast.Run) -> None:
        if item.steps <= 0:
            self.error(item.span, "E-run-steps", "the number of steps must be positive",
                       'write, e.g.: run 100 steps every 10 -> "out/result.xdmf"')
        if item.every is not None and item.every <= 0:
            self.error(item.span, "E-run-every", "'every' must be a positive number of steps",
                       "write, e.g.: every 10")
        for name in item.write:  # every orbit can be written (rules/outputs.py)
            if name not in self.symbols.embeddings:
                self.error(item.span, "E-unknown-embedding",
                           f"'write {name}': unknown embedding '{name}'",
                           did_you_mean(name, self.symbols.embeddings, what="embeddings"))
        if item.write and item.path is None:
            self.warning(item.span, "W-write-without-output",
                         "'write' names embeddings but the run has no output file",
                         'add one: -> "out/result.xdmf"')


def _hook_orbit(rule: ast.Rule, dim: int) -> tuple[int, ...]:
    if not rule.hooks:
        return ()
    try:
        alphas = ast.resolve_orbit(rule.hooks[0].orbit, dim)
    except KeyError:
        return ()
    return tuple(sorted({a for a in alphas if a is not None}))


def _is_number(value: ast.Expr, symbols: Symbols) -> bool:
    if isinstance(value, ast.UnaryOp) and value.op == "-":
        return _is_number(value.operand, symbols)
    if isinstance(value, ast.BinOp) and value.op in ("+", "-", "*", "/", "^"):
        return _is_number(value.left, symbols) and _is_number(value.right, symbols)
    return isinstance(value, ast.Num) or (isinstance(value, ast.Name)
                                          and value.id in symbols.params)


def _argument_problem(kind: str, value: ast.Expr, symbols: Symbols) -> str | None:
    """Why an argument does not fit its kind, or None."""
    if kind == "count":
        if isinstance(value, ast.Num):
            ok = isinstance(value.value, int) and value.value > 0
            return None if ok else f"must be a positive integer, not {value.text}"
        return None if _is_number(value, symbols) else "must be a positive integer"
    if kind in ("number", "int"):
        return None if _is_number(value, symbols) else "must be a number"
    if kind.startswith("tuple"):
        n = int(kind[5:])
        if isinstance(value, ast.Tuple) and len(value.items) == n and all(
                _is_number(v, symbols) for v in value.items):
            return None
        return f"must be a tuple of {n} numbers, e.g. ({', '.join(['1'] * n)})"
    choices = kind[4:].split("|")
    if isinstance(value, ast.Str) and value.value in choices:
        return None
    return "must be one of " + ", ".join(f'"{c}"' for c in choices)


def check_scene(scene: ast.Scene, symbols: Symbols) -> None:
    """Check one scene; diagnostics are appended to ``symbols.diagnostics``."""
    _SceneChecker(scene, symbols).run()
    check_new_cells(scene, symbols)
