"""Setting a scene up: its mesh, parameters, embeddings and fixed vertices (DESIGN.md §3.3).

:func:`setup_scene` loads a `.rules` file, picks its scene and returns a :class:`SceneSetup`
holding a G-map ready for the ``init`` items.

Conventions:

- ``mesh "part.msh"`` is a file relative to the scene file (or a spec such as
  ``"grid:4x4"``); ``mesh grid(w, h, size=(1, 1), tri=None)``, ``box(nx, ny, nz, size=...,
  kind="hex"|"tet")``, ``polyline(n, length=1)`` and its alias ``line(n, length=1)`` call the
  generators of :mod:`gmrules.engine.mesh.generators`.  **Counts are cells**: ``grid(w, h)`` has
  w·h faces and (w+1)(h+1) vertices, ``polyline(n)`` n edges and n+1 vertices.  Generator
  arguments may name parameters (``grid(n, n)``).
- ``param`` values are constant expressions (they may use earlier parameters);
  ``-p name=value`` replaces one, ``--dt`` replaces ``dt``.  An unknown name is an error that
  lists the parameters.
- Every declared embedding is created on the G-map with its default (a constant expression,
  zero when absent); ``pos`` comes from the mesh.  The runner's integrators use ``pos`` and
  ``vel`` (vec3), ``force`` (vec3) and ``mass`` (float), all on vertices.
- ``fix EXPR`` (over the vertex variable ``v``) sets ``fixed : bool on vertex``, declared
  implicitly when the program does not declare it; several ``fix`` items are or-ed.
  Integrators neither move nor accelerate fixed vertices.  A ``fix`` that reads an
  embedding the ``init`` items write and the mesh gives no values (``v.rest``) is evaluated
  after them (:func:`init_then_fix`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gmrules.engine.compile.cache import check_numba_cache_dir
from gmrules.engine.errors import MeshError, SceneError
from gmrules.engine.gmap import GMap, MemoryBudget
from gmrules.engine.run import bridge
from gmrules.rules import ast
from gmrules.rules.reads import expr_reads
from gmrules.rules.symbols import Symbols
from gmrules.rules.types import param_type

__all__ = ["FIXED", "GENERATORS", "ParamValue", "SceneSetup", "build_mesh", "create_embeddings",
           "format_param", "init_then_fix", "mark_fixed", "parse_overrides", "resolve_params",
           "select_scene", "setup_scene"]

FIXED = "fixed"
"""Name of the bool vertex embedding ``fix`` sets."""

GENERATORS = ("grid", "box", "polyline", "line")
"""Generator names a ``mesh`` item may call (``line`` is ``polyline``)."""


ParamValue = float | tuple[float, float, float]
"""A parameter's value: a number, or the three components of a vec3 parameter."""


@dataclass
class SceneSetup:
    """A scene ready to run.

    Attributes:
        path: the scene file.
        name: the scene's name.
        scene: its declaration.
        files: the parsed program (used files first).
        symbols: its declarations.
        gmap: the G-map, with every embedding created and ``fixed`` set.
        params: parameter name -> value, overrides applied.
        mesh: a description of the mesh source (``grid(30, 30)`` or a path).
        init: the ``init`` items, in order.
        step: the ``step`` items, in order.
        run: the ``run`` item, or None.
        fix: the ``fix`` items.
        fixed_base: bool (vertices,), the mesh's own ``fixed`` values (all False when the
            mesh has none), which the ``fix`` items add to.
        from_mesh: the embeddings the mesh gave values to (``pos``, and a file's fields).
        source_hash: sha256 of the program's sources (checkpoints compare it).
    """

    path: Path
    name: str
    scene: ast.Scene
    files: list[ast.File]
    symbols: Symbols
    gmap: GMap
    params: dict[str, ParamValue]
    mesh: str
    init: tuple[ast.StepItem, ...] = ()
    step: tuple[ast.StepItem, ...] = ()
    run: ast.Run | None = None
    fix: tuple[ast.Fix, ...] = field(default_factory=tuple)
    fixed_base: np.ndarray | None = None
    from_mesh: frozenset[str] = frozenset()
    source_hash: str = ""

    @property
    def folder(self) -> Path:
        """The folder of the scene file (relative paths start there)."""
        return self.path.parent


# ------------------------------------------------------------------------- scene choice


def select_scene(symbols: Symbols, name: str | None = None) -> ast.Scene:
    """The scene to run: the only one, or the one named.

    Raises:
        SceneError: no scene, several scenes and no name, or an unknown name.
    """
    scenes = symbols.scenes
    if name is not None:
        if name not in scenes:
            known = ", ".join(scenes) or "none"
            raise SceneError(f"no scene named '{name}' (scenes: {known})")
        return scenes[name]
    if not scenes:
        raise SceneError("the file declares no scene (add 'scene NAME { mesh ...; step { ... } }')")
    if len(scenes) > 1:
        raise SceneError(f"the file declares {len(scenes)} scenes ({', '.join(scenes)}): "
                         "choose one with --scene NAME")
    return next(iter(scenes.values()))


# --------------------------------------------------------------------------- parameters


def parse_overrides(items: Sequence[str]) -> dict[str, ParamValue]:
    """``["k=1e3", "dir=0,0,1"]`` -> ``{"k": 1000.0, "dir": (0.0, 0.0, 1.0)}``.

    Raises:
        SceneError: for an item without ``=``, a value that is not a number, or a vector
            that has not three numbers.
    """
    out: dict[str, ParamValue] = {}
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise SceneError(f"-p expects name=value, got '{item}'")
        parts = text.split(",")
        if len(parts) not in (1, 3):
            raise SceneError(f"-p {name}: '{text}' has {len(parts)} components; a vector "
                             f"parameter has 3 (hint: -p {name}=x,y,z, e.g. {name}=0,0,1)")
        try:
            values = tuple(float(p) for p in parts)
        except ValueError:
            if len(parts) == 1:
                raise SceneError(f"-p {name}: '{text}' is not a number") from None
            raise SceneError(f"-p {name}: '{text}' is not three numbers x,y,z (hint: write "
                             f"them without spaces, e.g. -p {name}=0,0,1)") from None
        out[name] = values[0] if len(values) == 1 else values  # type: ignore[assignment]
    return out


def _constant(expr: ast.Expr, params: Mapping[str, float], symbols: Symbols) -> Any:
    """Value of a constant expression (numbers, parameters, built-ins, tuples, strings)."""
    if isinstance(expr, ast.Num | ast.Bool | ast.Str):
        return expr.value
    if isinstance(expr, ast.Tuple):
        return tuple(_constant(e, params, symbols) for e in expr.items)
    if isinstance(expr, ast.Name) and expr.id in params:
        return params[expr.id]
    if isinstance(expr, ast.UnaryOp) and expr.op == "-" and isinstance(expr.operand, ast.Num):
        return -expr.operand.value
    gmap = GMap(symbols.dim)
    value = bridge.evaluate_rows(expr, gmap, symbols, dict(params), rows=1)
    return value[0]


def format_param(value: ParamValue) -> str:
    """``0.5`` or ``(0, 0, 1)``: a parameter's value as ``explain`` and messages show it."""
    if isinstance(value, tuple):
        return "(" + ", ".join(f"{c:.6g}" for c in value) + ")"
    return f"{value:.6g}"


def _override(name: str, value: ParamValue, symbols: Symbols) -> ParamValue:
    """An override, checked against the parameter's type."""
    want = "float" if name == "dt" else param_type(symbols, name)
    if want == "vec3" and not isinstance(value, tuple):
        raise SceneError(f"-p {name}: parameter '{name}' is a vec3, not a number (hint: give "
                         f"its three components, -p {name}=x,y,z)")
    if want != "vec3" and isinstance(value, tuple):
        raise SceneError(f"-p {name}: parameter '{name}' is a number, not a vector (hint: "
                         f"-p {name}=VALUE)")
    return value


def _param_value(value: Any) -> ParamValue:
    """A parameter's evaluated value as a float or a tuple of three floats."""
    if np.ndim(value) == 1 and len(value) == 3:
        return tuple(float(c) for c in value)  # type: ignore[return-value]
    return float(value)


def resolve_params(symbols: Symbols, overrides: Mapping[str, ParamValue] | None = None
                   ) -> dict[str, ParamValue]:
    """Evaluate every ``param`` in declaration order, then apply ``overrides``.

    ``dt`` may be overridden even when undeclared (``--dt``).

    Raises:
        SceneError: an unknown override name (the message lists the parameters) or a
            parameter that is not a constant number.
    """
    overrides = dict(overrides or {})
    unknown = [k for k in overrides if k not in symbols.params and k != "dt"]
    if unknown:
        known = ", ".join(symbols.params) or "none"
        raise SceneError(f"unknown parameter '{unknown[0]}' (parameters: {known})")
    params: dict[str, ParamValue] = {}
    for name, p in symbols.params.items():
        if name in overrides:
            params[name] = _override(name, overrides[name], symbols)
            continue
        try:
            value = _constant(p.value, params, symbols)
            params[name] = _param_value(value)
        except (SceneError, TypeError, ValueError) as exc:
            raise SceneError(f"{p.span.file}:{p.span.line}: param {name} is not a constant "
                             f"number or vec3 ({exc})") from None
    if "dt" in overrides:
        params["dt"] = _override("dt", overrides["dt"], symbols)
    return params


# -------------------------------------------------------------------------------- mesh


def _generator(name: str) -> Any:
    from gmrules.engine.mesh import generators

    return {"grid": generators.grid, "box": generators.box, "polyline": generators.polyline,
            "line": generators.polyline}[name]


def _describe_call(call: ast.Call, args: list[Any], kwargs: dict[str, Any]) -> str:
    parts = [repr(a) for a in args] + [f"{k}={v!r}" for k, v in kwargs.items()]
    return f"{call.func}({', '.join(parts)})"


def build_mesh(item: ast.MeshFile | ast.MeshGen, folder: Path, params: Mapping[str, float],
               symbols: Symbols, budget: MemoryBudget | None = None) -> tuple[GMap, str]:
    """The G-map of a ``mesh`` item and a description of its source.

    ``budget`` limits the mesh and the run's rewrites on it (``None``: the available
    memory); a mesh that would not fit raises ``MemoryBudgetError`` before it is built.

    Raises:
        SceneError: unknown generator, bad arguments; MeshError from the mesh reader.
    """
    from gmrules.engine.mesh import load_mesh
    from gmrules.engine.mesh.generators import is_spec

    if isinstance(item, ast.MeshFile):
        source = item.path if is_spec(item.path) else str(folder / item.path)
        return load_mesh(source, budget), item.path
    call = item.call
    if call.func not in GENERATORS:
        raise SceneError(f"unknown mesh generator '{call.func}' (generators: "
                         f"{', '.join(GENERATORS)})")
    args = [_constant(a, params, symbols) for a in call.args]
    kwargs = {k: _constant(v, params, symbols) for k, v in call.kwargs}
    args = [int(a) if isinstance(a, float) and a.is_integer() and i < 3 else a
            for i, a in enumerate(args)]
    desc = _describe_call(call, args, kwargs)
    try:
        return _generator(call.func)(*args, **kwargs, budget=budget), desc
    except (TypeError, ValueError) as exc:
        raise SceneError(f"mesh {desc}: {exc}") from None


# -------------------------------------------------------------------------- embeddings


def create_embeddings(gmap: GMap, symbols: Symbols, params: Mapping[str, float]) -> None:
    """Create every declared embedding with its default; keep what the mesh brought.

    Raises:
        SceneError: a mesh embedding whose type or orbit contradicts its declaration, or a
            default that is not constant.
    """
    for name, info in symbols.embeddings.items():
        if name in gmap.embeddings:
            have = gmap.embeddings[name]
            if have.type != info.type or have.orbit != info.orbit:
                raise SceneError(f"the mesh's '{name}' is {have.type} on {have.orbit}, but the "
                                 f"program declares {info.type} on {info.orbit}")
            continue
        default = None
        if info.default is not None:
            try:
                default = bridge.evaluate_rows(info.default, gmap, symbols, dict(params),
                                               rows=1)[0]
            except SceneError as exc:
                span = info.decl.span
                raise SceneError(f"{span.file}:{span.line}: the default of '{name}' is not "
                                 f"constant ({exc})") from None
        gmap.add_embedding(name, info.type, info.orbit, default)


def mark_fixed(gmap: GMap, fixes: Sequence[ast.Fix], symbols: Symbols,
               params: Mapping[str, float], base: np.ndarray | None = None) -> np.ndarray:
    """Set the ``fixed`` vertex embedding from the ``fix`` items (or-ed).

    Args:
        base: bool (vertices,), the vertices fixed whatever the items say (the mesh's own
            ``fixed`` values); None: the embedding's current values.

    Returns:
        bool array (vertices,): the fixed mask.
    """
    vertex = gmap.orbit_type("vertex")
    if FIXED not in gmap.embeddings:
        gmap.add_embedding(FIXED, "bool", vertex, False)
    mask = np.asarray(gmap.values(FIXED) if base is None else base, dtype=bool).copy()
    for fix in fixes:
        value = bridge.evaluate_rows(fix.expr, gmap, symbols, dict(params), var=fix.var,
                                     orbit=vertex)
        mask |= np.broadcast_to(np.asarray(value, dtype=bool), mask.shape)
    gmap.set_values(FIXED, mask)
    return mask


def init_then_fix(setup: SceneSetup, params: Mapping[str, ParamValue],
                  init_writes: Iterable[str], init_readers: Sequence[str],
                  run_init: Callable[[], None]) -> str | None:
    """Run the ``init`` items, marking the fixed vertices of a ``fix`` item that reads an
    embedding they write and the mesh gave no values (``fix v.rest.x < 0.001`` after
    ``rest_state``) after them: before init such a condition would see the declared
    default.  A ``fix`` on what the mesh gives (``v.pos``) is marked before init, so that
    init items can read ``fixed`` (``displace when not v.fixed``).  During init, ``fixed``
    holds the mesh's own values (:attr:`SceneSetup.fixed_base`) and the ``fix`` items
    marked before.

    Args:
        setup: the scene (its G-map as :func:`setup_scene` left it).
        params: the run's parameter values.
        init_writes: embeddings the init items write.
        init_readers: names of the init items that read ``fixed``.
        run_init: runs the init items.

    Returns:
        a warning when init items read ``fixed`` and a ``fix`` item waits for init, else
        None.
    """
    writes = set(init_writes) - setup.from_mesh
    late = [f for f in setup.fix if expr_reads(f.expr, writes)]
    if not late:
        run_init()
        return None
    early = [f for f in setup.fix if f not in late]
    mark_fixed(setup.gmap, early, setup.symbols, params, base=setup.fixed_base)
    run_init()
    mark_fixed(setup.gmap, setup.fix, setup.symbols, params, base=setup.fixed_base)
    if not init_readers:
        return None
    names = ", ".join(sorted(set().union(*(expr_reads(f.expr, writes) for f in late))))
    return (f"init items {', '.join(init_readers)} read 'fixed', but a fix item reads "
            f"{names}, which init writes (the mesh gives no values), so it applies after "
            "init: during init, 'fixed' holds only the mesh's values and the other fix "
            "items")


# ---------------------------------------------------------------------------- assembly


def _parts(scene: ast.Scene) -> dict[str, list[Any]]:
    parts: dict[str, list[Any]] = {"mesh": [], "init": [], "fix": [], "step": [], "run": []}
    for item in scene.items:
        key = {ast.MeshFile: "mesh", ast.MeshGen: "mesh", ast.Init: "init", ast.Fix: "fix",
               ast.Step: "step", ast.Run: "run"}[type(item)]
        parts[key].append(item)
    if len(parts["mesh"]) != 1:
        raise SceneError(f"scene {scene.name} needs exactly one 'mesh' item, "
                         f"found {len(parts['mesh'])}")
    for key in ("step", "run"):
        if len(parts[key]) > 1:
            raise SceneError(f"scene {scene.name} has {len(parts[key])} '{key}' items; "
                             "write one")
    return parts


def _hash(files: Sequence[ast.File]) -> str:
    h = hashlib.sha256()
    for f in files:
        h.update(f.source.encode())
    return h.hexdigest()


def setup_scene(path: str | Path, scene: str | None = None,
                overrides: Mapping[str, float] | None = None,
                budget: MemoryBudget | None = None) -> SceneSetup:
    """Load ``path``, pick the scene, build the mesh, create embeddings, mark fixed vertices.

    Args:
        path: the `.rules` file.
        scene: the scene's name (needed when the file has several).
        overrides: parameter values replacing the declared ones (``-p``, ``--dt``).
        budget: the memory limit of the mesh and of the run's rewrites (``--max-memory``;
            ``None``: the available memory).

    Raises:
        GmrulesError: any problem of the program, the mesh or the parameters.
        CacheError: ``NUMBA_CACHE_DIR`` is a folder others can write.
    """
    path = Path(path)
    check_numba_cache_dir()  # before the mesh: the G-map's own numba functions use it
    files, symbols = bridge.load_program(path)
    chosen = select_scene(symbols, scene)
    parts = _parts(chosen)
    params = resolve_params(symbols, overrides)
    gmap, desc = build_mesh(parts["mesh"][0], path.parent, params, symbols, budget)
    from_mesh = frozenset(gmap.embeddings)
    if gmap.dim != symbols.dim:
        raise SceneError(f"the mesh {desc} is a {gmap.dim}-G-map, but the program is "
                         f"'gmap {symbols.dim}'")
    create_embeddings(gmap, symbols, params)
    base = (np.asarray(gmap.values(FIXED), dtype=bool).copy() if FIXED in gmap.embeddings
            else None)
    mask = mark_fixed(gmap, parts["fix"], symbols, params)
    base = np.zeros_like(mask) if base is None else base
    if "pos" not in gmap.embeddings:
        raise MeshError(f"the mesh {desc} has no 'pos' embedding", reason="unsupported")
    init = tuple(i for block in parts["init"] for i in block.items)
    step = parts["step"][0].items if parts["step"] else ()
    run = parts["run"][0] if parts["run"] else None
    for name, value in params.items():
        if not all(math.isfinite(c) for c in np.ravel(value)):
            raise SceneError(f"param {name} = {format_param(value)} is not finite")
    return SceneSetup(path, chosen.name, chosen, files, symbols, gmap, params, desc, init,
                      step, run, tuple(parts["fix"]), base, from_mesh, _hash(files))
