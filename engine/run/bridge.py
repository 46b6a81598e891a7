"""The scene runner's access to the checker, the compiler, the kernels and the rewriter.

The scheduler and the runner only see :class:`Lowered` (read/write sets known before
compiling, so hoisting can be decided), :class:`ItemKernel` (a compiled step item, with
rows, times and the back end actually used) and :func:`apply_topological`, the rewriter.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gmrules.engine.compile.kernels import KernelError, build_kernel, evaluate
from gmrules.engine.errors import SceneError
from gmrules.engine.gmap import GMap
from gmrules.engine.rewrite.apply import apply_rule, left_matches
from gmrules.rules import ast
from gmrules.rules.check import load_checked
from gmrules.rules.compile import lower_attribute, lower_expression, lower_whole_assign
from gmrules.rules.symbols import Symbols

__all__ = ["ItemKernel", "Lowered", "apply_topological", "compile_item",
           "evaluate_rows", "load_program", "lower_item"]


# ---------------------------------------------------------------------------- loading


def load_program(path: str | Path) -> tuple[list[ast.File], Symbols]:
    """Load and check a `.rules` file and the files it uses.

    Raises:
        RulesSyntaxError, LoadError, CheckError: on a bad program.
    """
    checked = load_checked(path)
    return list(checked.files), checked.symbols


# ---------------------------------------------------------------------------- kernels


@dataclass
class ItemKernel:
    """A compiled step item (attribute rule or whole assignment), whatever the back end.

    Attributes:
        name: the item's name in reports (rule name, or ``force =`` for an assignment).
        orbit: the orbit type of its rows.
        reads: embeddings read (targets of ``+=``/``-=``/``min=``/``max=`` included).
        writes: embeddings written.
        hoisted: number of invariant subexpressions computed once.
        backend: ``numba`` or ``numpy`` (the one actually used).
        nonfinite: nonzero when its last run wrote NaN/±Inf float values, 0 when not (None:
            the back end does not check, so the runner scans the written embeddings).
    """

    name: str
    orbit: tuple[int, ...]
    reads: frozenset[str]
    writes: frozenset[str]
    impl: Any = field(repr=False)
    hoisted: int = 0
    backend: str = "numpy"
    nonfinite: int | None = field(default=None, repr=False)

    @property
    def compile_s(self) -> float:
        """Seconds spent compiling (or loading from the disk cache); numba compiles on the
        first run, so this is 0 until then."""
        return float(self.impl.compile_s)

    def rows(self, gmap: GMap) -> int:
        """Number of rows (orbits of :attr:`orbit`) on the current G-map."""
        return gmap.count_cells(self.orbit)

    def run(self, gmap: GMap, params: dict[str, float], rows: np.ndarray | None = None
            ) -> int:
        """Run on every row, or on some cell ids of :attr:`orbit`; returns rows run.  Sets
        :attr:`nonfinite` (nonzero: NaN/±Inf written; None: not checked)."""
        stats = self.impl.run(gmap, params, rows=rows)
        self.nonfinite = stats.nonfinite
        return int(stats.rows)

    def run_dirty(self, gmap: GMap, params: dict[str, float], dirty: np.ndarray,
                  reset: Callable[[str, np.ndarray], None] | None = None,
                  change: Any = None
                  ) -> tuple[int, list[tuple[str, tuple[int, ...], np.ndarray]]]:
        """Re-run after a rewrite on the rows that read a dirty dart (int array of darts),
        or whose values ``change`` may change, rebuilding accumulated sums whole; returns
        rows run and the cells each store wrote
        (:meth:`gmrules.engine.compile.kernels.Kernel.run_dirty`)."""
        stats, written = self.impl.run_dirty(gmap, params, dirty, reset, change)
        self.nonfinite = stats.nonfinite
        return int(stats.rows), written

    def run_into(self, gmap: GMap, params: dict[str, float], name: str, cells: np.ndarray
                 ) -> int:
        """Run the rows that write embedding ``name`` into ``cells`` (bool (cells,)), only
        those writes admitted; returns rows run."""
        return int(self.impl.run_into(gmap, params, name, cells).rows)


def _orbit_of(item: ast.AttributeRule | ast.WholeAssign, symbols: Symbols) -> tuple[int, ...]:
    if isinstance(item, ast.AttributeRule):
        return tuple(sorted(a for a in ast.resolve_orbit(item.orbit, symbols.dim)
                            if a is not None))
    if item.embedding not in symbols.embeddings:
        raise SceneError(f"'{item.embedding} {item.op} ...' assigns an undeclared embedding")
    return symbols.embeddings[item.embedding].orbit


@dataclass
class Lowered:
    """A step item's read and write sets, known before compiling it.

    Attributes:
        name: its name in reports.
        orbit: the orbit type of its rows.
        reads: embeddings read (targets of ``+=``/``-=``/``min=``/``max=`` included).
        writes: embeddings written.
        item: the declaration or assignment.
        ir: the compiler's IR.
    """

    name: str
    orbit: tuple[int, ...]
    reads: frozenset[str]
    writes: frozenset[str]
    item: ast.AttributeRule | ast.WholeAssign = field(repr=False)
    ir: Any = field(repr=False)


def lower_item(item: ast.AttributeRule | ast.WholeAssign, symbols: Symbols) -> Lowered:
    """Lower an attribute rule or a whole-embedding assignment (no compiling yet).

    Raises:
        CheckError: if it does not type-check.
    """
    orbit = _orbit_of(item, symbols)
    if isinstance(item, ast.AttributeRule):
        ir = lower_attribute(item, symbols)
    else:
        ir = lower_whole_assign(item, symbols)
    reads = set(ir.reads) | {w.emb for w in ir.stores if w.op != "="}
    return Lowered(ir.name, tuple(ir.orbit) or orbit, frozenset(reads), frozenset(ir.writes),
                   item, ir)


def compile_item(lowered: Lowered, backend: str = "numba",
                 invariant: frozenset[str] = frozenset()) -> ItemKernel:
    """Compile a lowered item.

    Args:
        lowered: from :func:`lower_item`.
        backend: ``numba`` or ``numpy``.  A rule that uses a built-in the numba back end
            does not support (``eigh``, ``eigvalsh``, ``polar``) runs on the numpy back end;
            :attr:`ItemKernel.backend` says which one runs, and ``explain`` shows it.
        invariant: embeddings no step item writes, for hoisting.
    """
    if backend not in ("numba", "numpy"):
        raise SceneError(f"unknown back end {backend!r}: use numba or numpy")
    low = lowered
    try:
        kernel = build_kernel(low.ir, backend=backend, invariant=invariant)
    except KernelError as err:
        if backend != "numba" or err.reason != "unsupported":
            raise
        backend = "numpy"
        kernel = build_kernel(low.ir, backend=backend, invariant=invariant)
    return ItemKernel(low.name, low.orbit, low.reads, low.writes, kernel,
                      len(kernel.hoisted), backend)


def evaluate_rows(expr: ast.Expr, gmap: GMap, symbols: Symbols, params: dict[str, float],
                  var: str | None = None, orbit: tuple[int, ...] | None = None,
                  rows: int | None = None) -> np.ndarray:
    """Evaluate an expression once per orbit of ``orbit`` (``var`` bound to its dart), or
    ``rows`` times with no variable (a constant expression, which may use overridden
    parameters).

    Returns:
        array (rows,), (rows, 3) or (rows, 3, 3).
    """
    if var is not None and orbit is not None:
        reps = gmap.one_dart_per_cell(orbit).astype(np.int64)
        ir = lower_expression(expr, {var: tuple(orbit)}, symbols)
        return np.asarray(evaluate(ir, gmap, {var: reps}, params))
    ir = lower_expression(expr, {}, symbols)
    value = np.asarray(evaluate(ir, gmap, {}, params))
    n = 1 if rows is None else rows
    return np.broadcast_to(value[:1], (n, *value.shape[1:])).copy()


# ----------------------------------------------------------------------- topology


def apply_topological(gmap: GMap, rule: ast.Rule, symbols: Symbols, mode: str,
                      at: ast.Expr | None, params: dict[str, float],
                      selected: np.ndarray | None = None) -> Any:
    """Apply a topological rule; returns the rewriter's ``ApplyReport``.  ``selected``:
    where ``at`` holds, computed by the step (see :func:`apply_rule`)."""
    return apply_rule(gmap, rule, symbols, mode, at, params, selected=selected)


def left_graph_matches(gmap: GMap, rule: ast.Rule) -> int:
    """Orbits of the G-map where a one-hook topological rule's left graph matches."""
    return left_matches(gmap, rule)
