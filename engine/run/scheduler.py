"""The plan of a scene: its compiled items, what is skipped and what is hoisted (DESIGN.md §4.3).

:func:`build_plan` turns a :class:`~gmrules.engine.run.scene.SceneSetup` into a :class:`Plan`:

- each ``init`` and ``step`` item is classified (``rule``, ``assign``, ``integrate``,
  ``integrate-rule``, ``apply``) and its read and write sets of embeddings are computed;
- **skip analysis**: a step item (attribute rule or whole assignment) whose writes nobody
  reads is skipped.  The readers are the other kept step items (a step is cyclic: an item
  before the writer reads the value at the next step), the guards, ``at`` expressions and
  node expressions of applied topological rules, the ``init`` items when the step rewrites
  the topology (they re-run on touched cells), the built-in integrator (it reads ``pos vel
  force mass fixed``) and the output (``pos`` and the embeddings it writes).  This is a
  fixpoint: a rule read only by skipped rules is skipped too.  ``integrate`` and ``apply``
  items are never skipped;
- **hoisting**: the embeddings no kept step item writes (nor the integrator, nor a rewrite's
  node expressions) are passed as ``invariant`` to the kernel builder;
- the **force items** are the kept rule and assignment items before a built-in
  ``integrate``: the integrator re-runs them at each of its stages.

Init items run on every row at the start, then on the rows a rewrite touched
(:meth:`Plan.rerun_init`) — but only the *derived* ones: an init item that reads an
embedding the time step writes (a kept rule or assignment, or the integrator: ``rest_state``
reads ``pos``) sets an initial condition, and re-running it after a tear would overwrite the
state; an item that reads only rest geometry, parameters and other derived values (masses,
stiffness) is recomputed from the new topology.  An embedding that only a rewrite's node
expressions write (``m0.rest = ...``) is not state: the rewrite sets it on new cells, and
the items that read it are re-run there.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from gmrules.engine.compile.dirty import ACCUMULATE, Change
from gmrules.engine.compile.reach import cell_darts
from gmrules.engine.errors import SceneError
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.sets import union
from gmrules.engine.run import bridge
from gmrules.engine.run.at_test import at_test
from gmrules.engine.run.scene import FIXED, SceneSetup
from gmrules.physics.integrators import INTEGRATORS
from gmrules.rules import ast
from gmrules.rules.reads import expr_reads
from gmrules.rules.symbols import Symbols

__all__ = ["INTEGRATOR_READS", "INTEGRATOR_WRITES", "Plan", "PlanItem", "build_plan",
           "skip_analysis", "touched_darts"]

INTEGRATOR_READS = frozenset({"pos", "vel", "force", "mass", FIXED})
"""Embeddings a built-in integrator reads."""

INTEGRATOR_WRITES = frozenset({"pos", "vel"})
"""Embeddings a built-in integrator writes."""

WHOLE_RERUN = 0.1
"""Above this share of the live darts in the touched cells, a rewrite re-runs the derived
init items on every row (numba) instead of the dirty rows (numpy).  On the tearing cloth at
``-p n=100`` (one thread) a tear of 1 % of its edges touches 3.2 % of its darts; the re-run
costs 3.2 ms on the dirty rows against 7.6 ms on every row (most of it gathering the init
kernels' topology again for the new mesh); tearing 3 % of the edges, 5.8 against 7.5 ms;
6 %, 10.0 against 8.3 ms: they cross near 4.5 % of the edges, ~14 % of the darts."""


@dataclass
class PlanItem:
    """One ``init`` or ``step`` item of the plan.

    Attributes:
        phase: ``init`` or ``step``.
        index: position in its block.
        kind: ``rule`` (attribute rule), ``assign`` (whole assignment), ``integrate``
            (built-in integrator), ``integrate-rule`` (integrate names an attribute rule) or
            ``apply`` (topological rule).
        name: the name shown in reports (rule name, ``force =``, integrator name).
        node: the AST item.
        reads: embeddings read.
        writes: embeddings written.
        kernel: the compiled kernel (rule, assign, integrate-rule kept items).
        rule: the topological rule (apply).
        skipped: why the item is skipped, or None.
        why: why it is kept (which reader needs what), for ``explain``.
        force: True for the force items the integrator re-runs at its stages.
        parts: for ``apply { r1; r2 }`` (a program), one ``apply`` item per rule, in order;
            empty for a single ``apply``, which is its own one part (:attr:`applies`).
        selected_by: for an ``apply`` (or a program's part) whose ``at`` a kernel of
            the step tests (:mod:`gmrules.engine.run.at_test`), the hidden ``bool``
            embedding holding the result; None otherwise.
        at_test: this item is such a test (it runs just before its ``apply``, and is never
            a force item).
    """

    phase: str
    index: int
    kind: str
    name: str
    node: ast.StepItem
    reads: frozenset[str] = frozenset()
    writes: frozenset[str] = frozenset()
    kernel: bridge.ItemKernel | None = None
    rule: ast.Rule | None = None
    lowered: bridge.Lowered | None = field(default=None, repr=False)
    skipped: str | None = None
    why: str = ""
    force: bool = False
    parts: tuple[PlanItem, ...] = ()
    selected_by: str | None = None
    at_test: bool = False

    @property
    def active(self) -> bool:
        """Whether the item runs."""
        return self.skipped is None

    @property
    def applies(self) -> tuple[PlanItem, ...]:
        """The ``apply`` items run, in order, as one topological event: the program's parts,
        or the item itself for a single ``apply``."""
        return self.parts or ((self,) if self.kind == "apply" else ())


@dataclass
class Plan:
    """The compiled scene.

    Attributes:
        init: the init items.
        step: the step items (skipped ones included, marked).
        integrator: the built-in integrator's name, or None.
        invariant: embeddings no step item writes (hoisting).
        outputs: embeddings the run output writes.
        backend: ``numba`` or ``numpy``.
        rerun_darts: the dirty darts of the last :meth:`rerun_init`, ascending int64, or
            None when it ran every row.
        rerun_change: the change given to the last :meth:`rerun_init` with the cells its
            re-runs wrote added to its values, or None (none given, or every row ran).
    """

    init: list[PlanItem]
    step: list[PlanItem]
    integrator: str | None
    invariant: frozenset[str]
    outputs: tuple[str, ...]
    backend: str
    rerun_darts: np.ndarray | None = field(default_factory=lambda: np.zeros(0, np.int64),
                                           repr=False)
    rerun_change: Change | None = field(default=None, repr=False)

    @property
    def active(self) -> list[PlanItem]:
        """The step items that run, in order."""
        return [i for i in self.step if i.active]

    @property
    def force_items(self) -> list[PlanItem]:
        """The kept step items before the built-in ``integrate`` (re-run at its stages)."""
        return [i for i in self.step if i.force]

    @property
    def skipped(self) -> dict[str, str]:
        """Skipped item name -> reason."""
        return {i.name: i.skipped for i in self.step if i.skipped is not None}

    @property
    def hoisted(self) -> list[str]:
        """Invariant embeddings that kept step items read (computed once per topology)."""
        kernels = [i for i in self.active if i.kernel is not None]
        read = set().union(*(i.reads for i in kernels)) if kernels else set()
        return sorted(read & self.invariant)

    @property
    def compile_s(self) -> float:
        """Total compile time of every kernel, s."""
        return sum(i.kernel.compile_s for i in self.init + self.step if i.kernel is not None)

    @property
    def has_apply(self) -> bool:
        return any(i.kind == "apply" for i in self.step)

    @property
    def state(self) -> frozenset[str]:
        """Embeddings the time step writes (the evolving state, as opposed to derived
        values): the integrator's and the kept rule and assignment items' writes.  What a
        rewrite's node expressions write (``m0.rest = ...``) is not state: it sets values
        on new cells only (:meth:`rewrite_set`)."""
        return frozenset(self.step_writers())

    def step_writers(self) -> dict[str, str]:
        """Embedding -> the first step item that writes it in the time step."""
        out: dict[str, str] = {}
        for item in self.active:
            if item.kind != "apply":
                who = f"integrate {item.name}" if item.kind == "integrate" else item.name
                for name in sorted(item.writes):
                    out.setdefault(name, who)
        if self.integrator:
            for name in sorted(INTEGRATOR_WRITES):
                out.setdefault(name, f"integrate {self.integrator}")
        return out

    def rewrite_set(self) -> dict[str, str]:
        """Embedding -> the applied topological rules whose node expressions set it on new
        cells (comma-separated)."""
        out: dict[str, list[str]] = {}
        for part in (p for item in self.step for p in item.applies):
            for name in sorted(part.writes):
                if part.name not in out.setdefault(name, []):
                    out[name].append(part.name)
        return {name: ", ".join(rules) for name, rules in out.items()}

    def rerun_reason(self, item: PlanItem) -> str | None:
        """Why an init item is *not* re-run after a rewrite, or None if it is."""
        writers = self.step_writers()
        state = sorted(item.reads & writers.keys())
        if state:
            which = "; ".join(f"{n}, written by the time step ({writers[n]})" for n in state)
            return f"reads {which}: it sets an initial condition and runs once"
        return None

    def rerun_inputs(self, item: PlanItem) -> str | None:
        """For a re-run init item, the embeddings it reads that rewrites set on new cells
        (shown by ``explain``), or None."""
        set_by = self.rewrite_set()
        names = sorted(item.reads & set_by.keys())
        if not names or self.rerun_reason(item) is not None:
            return None
        return "reads " + "; ".join(f"{n}, set on new cells by a rewrite ({set_by[n]})"
                                    for n in names)

    def rerun_init(self, gmap: GMap, params: dict[str, float],
                   touched: Mapping[Any, Iterable[int]] | np.ndarray,
                   change: Change | None = None) -> dict[str, int]:
        """Re-run the derived init items, in order, on the rows that read a touched cell.

        Every dart of a touched cell is dirty for every item; every dart of a cell that an
        earlier re-run item wrote into embedding E is dirty for the items that read E.  An
        item re-runs the rows that read a dirty dart; a value it accumulates (``+=``,
        ``-=``, ``min=``, ``max=``) is reset on the targets those rows reach and rebuilt
        from every row contributing to them, untouched rows included
        (:mod:`gmrules.engine.compile.dirty`); the reset cells start from the default, then
        from what earlier re-run items write into them (``v.mass = 0`` before ``+=``).

        Args:
            gmap: the G-map after the rewrite.
            params: parameter values.
            touched: orbit type (alpha tuple or cell name) -> touched cell ids, or the
                touched darts (bool (n,), see :func:`touched_darts`; a program's rewrites
                give the union of theirs).
            change: what the event changed (:class:`~gmrules.engine.compile.dirty.Change`):
                when given, an item re-runs only the rows whose values it may change
                (:func:`~gmrules.engine.compile.dirty.changed_rows`; the cells earlier
                re-run items wrote count as changed values), instead of every row reading
                a dart of a touched cell.

        When the touched cells hold more than :data:`WHOLE_RERUN` of the darts, the
        derived items run on every row instead (the same values: their other rows read
        what they read before), each accumulated embedding reset to its default first:
        numba on every row costs less than numpy on a few percent of them.

        Returns:
            init item name -> rows run; :attr:`rerun_darts` is then every dirty dart
            (those of the touched cells and of the cells the re-runs wrote, ascending), or
            None after a run on every row.
        """
        base = np.flatnonzero(touched_darts(gmap, touched))
        out: dict[str, int] = {}
        self.rerun_darts, self.rerun_change = base, change
        if not base.size:
            return out
        derived = [i for i in self.init if i.kernel is not None and self.rerun_reason(i) is None]
        if base.size > WHOLE_RERUN * gmap.n_darts:
            self.rerun_darts = self.rerun_change = None
            return _rerun_whole(derived, gmap, params)
        wrote = _Written(gmap)
        for k, item in enumerate(derived):
            assert item.kernel is not None
            restart = partial(_restart, derived[:k], gmap, params)
            out[item.name], written = item.kernel.run_dirty(
                gmap, params, wrote.dirty(base, item.reads), restart,
                None if change is None else change.with_values(wrote.written(item.reads)))
            for name, orbit, cells in written:
                wrote.add(name, orbit, cells)
        self.rerun_darts = wrote.dirty(base, wrote.darts)
        if change is not None:
            self.rerun_change = change.with_values(wrote.darts)
        return out


def _rerun_whole(derived: list[PlanItem], gmap: GMap, params: dict[str, float]
                 ) -> dict[str, int]:
    """Run the derived init items on every row, in order, every embedding they accumulate
    into reset to its default first; returns item name -> rows run."""
    for item in derived:
        assert item.kernel is not None
        for w in item.kernel.impl.ir.stores:
            if w.op in ACCUMULATE:
                emb = gmap.embedding(w.emb)
                emb.values[...] = emb.default
    return {item.name: item.kernel.run(gmap, params)  # type: ignore[union-attr]
            for item in derived}


def _restart(before: list[PlanItem], gmap: GMap, params: dict[str, float], name: str,
             cells: np.ndarray) -> None:
    """Give reset cells (bool (cells,) of embedding ``name``) the value the earlier init
    items ``before`` write into them, in order."""
    for item in before:
        if name in item.writes and item.kernel is not None:
            item.kernel.run_into(gmap, params, name, cells)


class _Written:
    """The darts of the cells that re-run items wrote, per embedding."""

    def __init__(self, gmap: GMap) -> None:
        self.gmap = gmap
        self.darts: dict[str, list[np.ndarray]] = {}  # name -> darts of its written cells

    def add(self, name: str, orbit: Any, cells: np.ndarray) -> None:
        cells = np.asarray(cells, dtype=np.int64)
        self.darts.setdefault(name, []).append(cell_darts(self.gmap, orbit, cells[cells >= 0]))

    def written(self, reads: Iterable[str]) -> dict[str, list[np.ndarray]]:
        """Embedding -> the darts of its written cells, for the embeddings ``reads``."""
        return {name: self.darts[name] for name in sorted(set(reads) & self.darts.keys())}

    def dirty(self, base: np.ndarray, reads: Iterable[str]) -> np.ndarray:
        """Ascending int64 darts: ``base`` (ascending) and the darts of the cells written
        into the embeddings ``reads``."""
        extra = [d for name in sorted(set(reads) & self.darts.keys()) for d in self.darts[name]]
        return union(base, *extra) if extra else base


def event_change(gmap: GMap, version: int, valued: Mapping[str, np.ndarray]
                 ) -> Change | None:
    """What an event of rewrites since topology ``version`` changed (the re-runs'
    :class:`~gmrules.engine.compile.dirty.Change`), or None when a change is not recorded.

    Args:
        valued: embedding -> bool (darts,) of the darts whose value the rewrites set
            (:func:`valued_darts` of each rewrite's ``ApplyReport.valued``, or'ed; of the
            size the G-map had then).
    """
    links = gmap.changes_since(version)
    if links is None:
        return None
    alive = gmap.alive
    values = {n: np.flatnonzero(m & alive[: m.size]).astype(np.int64)
              for n, m in valued.items() if m.any()}
    return Change(links, values)


def valued_darts(gmap: GMap, name: str, cells: np.ndarray) -> np.ndarray:
    """Bool array (gmap.size,): the darts of the cells ``cells`` (int ids, repeats
    allowed) of embedding ``name``'s orbit type."""
    out = np.zeros(gmap.size, dtype=bool)
    out[cell_darts(gmap, gmap.embeddings[name].orbit, cells)] = True
    return out


def touched_darts(gmap: GMap, touched: Mapping[Any, Iterable[int]] | np.ndarray
                  ) -> np.ndarray:
    """Bool array (gmap.size,): the darts of every touched cell (of the G-map as it is now).

    ``touched`` is orbit type -> touched cell ids, or already darts: a bool array of an
    earlier size of the G-map (darts a later rewrite added are not touched by it, and darts
    it removed are dropped here)."""
    if isinstance(touched, np.ndarray):
        dirty = np.zeros(gmap.size, dtype=bool)
        n = min(gmap.size, touched.size)
        dirty[:n] = touched[:n]
        return dirty & gmap.alive[: gmap.size].astype(bool)
    dirty = np.zeros(gmap.size, dtype=bool)
    for orbit, cells in touched.items():
        ids = np.asarray(list(cells) if not isinstance(cells, np.ndarray) else cells,
                         dtype=np.int64)
        dirty[cell_darts(gmap, orbit, ids)] = True
    return dirty


# ------------------------------------------------------------------------ classification


def _classify(node: ast.StepItem, phase: str, index: int, symbols: Symbols) -> PlanItem:
    if isinstance(node, ast.WholeAssign):
        low = bridge.lower_item(node, symbols)
        return PlanItem(phase, index, "assign", low.name, node, low.reads, low.writes,
                        lowered=low)
    if isinstance(node, ast.CallRule):
        if node.name in symbols.attributes:
            low = bridge.lower_item(symbols.attributes[node.name], symbols)
            return PlanItem(phase, index, "rule", node.name, node, low.reads, low.writes,
                            lowered=low)
        if node.name in symbols.rules:
            raise SceneError(f"'{node.name}' is a topological rule: write 'apply {node.name}'")
        raise SceneError(f"unknown rule '{node.name}' in {phase}")
    if isinstance(node, ast.Integrate):
        if node.name in symbols.attributes:
            low = bridge.lower_item(symbols.attributes[node.name], symbols)
            return PlanItem(phase, index, "integrate-rule", node.name, node, low.reads,
                            low.writes, lowered=low)
        if node.name in INTEGRATORS:
            return PlanItem(phase, index, "integrate", node.name, node, INTEGRATOR_READS,
                            INTEGRATOR_WRITES)
        known = ", ".join(sorted(INTEGRATORS))
        raise SceneError(f"unknown integrator '{node.name}' (built-in: {known}; or name an "
                         "attribute rule)")
    if isinstance(node, ast.ApplyProgram):
        parts = tuple(_classify(a, phase, index, symbols) for a in node.applies)
        if not parts:
            raise SceneError("'apply { }' applies no rule")
        reads = frozenset().union(*(p.reads for p in parts))
        writes = frozenset().union(*(p.writes for p in parts))
        name = "{" + "; ".join(p.name for p in parts) + "}"
        return PlanItem(phase, index, "apply", name, node, reads, writes, parts=parts)
    assert isinstance(node, ast.Apply)
    if node.rule not in symbols.rules:
        raise SceneError(f"'apply {node.rule}': no topological rule of that name")
    rule = symbols.rules[node.rule]
    names = symbols.embeddings.keys() | {FIXED}
    reads = expr_reads(rule.guard, names) | expr_reads(node.at, names)
    for a in rule.assigns:
        reads |= expr_reads(a.value, names)
    writes = frozenset(a.embedding for a in rule.assigns)
    return PlanItem(phase, index, "apply", node.rule, node, frozenset(reads), writes,
                    rule=rule)


# ------------------------------------------------------------------------- skip analysis


def _roots(step: list[PlanItem], init: list[PlanItem], outputs: Iterable[str]
           ) -> dict[str, str]:
    """Embedding -> who reads it, for the readers that are always there."""
    roots: dict[str, str] = {"pos": "the output (geometry)"}
    for name in outputs:
        roots[name] = "the output"
    for item in step:
        if item.kind == "integrate":
            for name in item.reads:
                roots.setdefault(name, f"the integrator {item.name}")
        elif item.kind in ("apply", "integrate-rule"):
            for name in item.reads:
                roots.setdefault(name, f"{item.kind} {item.name}")
    if any(i.kind == "apply" for i in step):
        for item in init:
            for name in item.reads:
                roots.setdefault(name, f"init {item.name} (re-run after rewrites)")
    return roots


def skip_analysis(step: list[PlanItem], init: list[PlanItem], outputs: Iterable[str]) -> None:
    """Mark the step items whose writes nobody reads (sets ``skipped`` and ``why``)."""
    live = _roots(step, init, outputs)
    kept = {i.index for i in step if i.kind in ("integrate", "integrate-rule", "apply")
            or not i.writes}
    for i in step:
        if i.index in kept:
            i.why = "always runs" if i.writes or i.kind != "rule" else "writes nothing"
    changed = True
    while changed:
        changed = False
        for item in step:
            if item.index in kept:
                continue
            needed = sorted(item.writes & live.keys())
            if needed:
                kept.add(item.index)
                item.why = "; ".join(f"{n} is read by {live[n]}" for n in needed)
                for name in item.reads:
                    live.setdefault(name, item.name)
                changed = True
    for item in step:
        if item.index not in kept:
            writes = ", ".join(sorted(item.writes))
            item.skipped = (f"writes {writes}, which no kept rule, guard, integrator or output "
                            "reads")


def _mark_force_items(step: list[PlanItem]) -> str | None:
    builtin = [i for i in step if i.kind == "integrate"]
    if len([i for i in step if i.kind in ("integrate", "integrate-rule")]) > 1:
        raise SceneError("a step may hold one 'integrate' item")
    if not builtin:
        return None
    where = builtin[0].index
    for item in step:
        if item.index < where and item.active and item.kind in ("rule", "assign") \
                and not item.at_test:
            item.force = True
    return builtin[0].name


def _with_at_tests(step: list[PlanItem], symbols: Symbols, gmap: GMap) -> list[PlanItem]:
    """``step`` with the ``at`` test of each ``apply`` that has one (see
    :mod:`gmrules.engine.run.at_test`) just before it; items renumbered in order."""
    out: list[PlanItem] = []
    for item in step:
        for k, part in enumerate(item.applies):
            test = at_test(part.node, part.rule, symbols, k) \
                if isinstance(part.node, ast.Apply) and part.rule else None
            if test is None:
                continue
            test.add_to(gmap)
            low = bridge.lower_item(test.rule, test.symbols)
            out.append(PlanItem("step", 0, "rule", low.name, item.node, low.reads, low.writes,
                                lowered=low, at_test=True))
            part.selected_by = test.embedding
            part.reads = part.reads | {test.embedding}
            if part is not item:
                item.reads = item.reads | {test.embedding}
        out.append(item)
    for k, item in enumerate(out):
        item.index = k
    return out


# ------------------------------------------------------------------------------- plan


def build_plan(setup: SceneSetup, backend: str = "numba",
               outputs: Iterable[str] | None = None) -> Plan:
    """Classify, analyse and compile a scene's items.

    Args:
        setup: the scene.
        backend: ``numba`` or ``numpy``.
        outputs: embeddings the output writes (default: the ``run`` item's list).

    Raises:
        SceneError: unknown rules or integrators, several ``integrate`` items.
    """
    symbols = setup.symbols
    if outputs is None:
        outputs = setup.run.write if setup.run is not None else ()
    outputs = tuple(outputs)
    init = [_classify(n, "init", k, symbols) for k, n in enumerate(setup.init)]
    for item in init:
        if item.kind not in ("rule", "assign"):
            raise SceneError(f"init may hold rules and assignments, not '{item.kind}' "
                             f"({item.name})")
    step = _with_at_tests([_classify(n, "step", k, symbols) for k, n in enumerate(setup.step)],
                          symbols, setup.gmap)
    skip_analysis(step, init, outputs)
    integrator = _mark_force_items(step)
    written = set().union(*(i.writes for i in step if i.active)) if step else set()
    everything = set(setup.gmap.embeddings) | set(symbols.embeddings)
    invariant = frozenset(everything - written)
    for item in init:
        assert item.lowered is not None
        item.kernel = bridge.compile_item(item.lowered, backend)
    for item in step:
        if item.active and item.lowered is not None:
            item.kernel = bridge.compile_item(item.lowered, backend, invariant)
    return Plan(init, step, integrator, invariant, outputs, backend)
