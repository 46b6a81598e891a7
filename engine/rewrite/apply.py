"""Apply a topological rule to a G-map: the Python API of matching and rewriting.

>>> from gmrules.engine.mesh.generators import grid
>>> from gmrules.engine.rewrite.apply import apply_named
>>> g = grid(2, 1, tri="right")
>>> report = apply_named(g, "std/topology2d", "split_edge")
>>> report.applied, g.n_cells(), g.is_valid()
(9, {0: 15, 1: 18, 2: 4}, True)

Modes (DESIGN.md §3.1 "Application"):

- ``"all"``: every match whose guard holds, in one batch.  Candidates whose match succeeds
  and whose guard holds are taken in ascending order of their smallest hook dart, skipping
  any whose darts overlap an already taken match; the result equals applying the taken
  matches one after the other in that order, dart ids included.
- ``"once"``: the first such match only.
- ``"at"``: only the matches that contain given darts.  ``at`` is an int array of darts
  (``anchor="match"``: matches with one of the darts in any node; ``anchor="hook"``: matches
  whose hook orbit holds one of the darts), or an expression over the rule's left node
  variables (the scene form ``apply r at <expr>``: evaluated per row, it selects the
  candidates with a true row).  A rule with several hooks is only applied ``at`` tuples of
  darts, an int array (M, hooks) with one dart per hook per match (rows pair up by
  traversal, see :mod:`gmrules.engine.rewrite.matcher`).

With ``strict=True``, ``at`` darts that lie in no applicable match (none matches there, or
its guard is false) raise :class:`~gmrules.engine.errors.MatchError` (its ``darts`` attribute
lists them); by default they are ignored, as ``apply r at`` in a scene ignores them.

Expressions (the guard and ``m0.pos = ...``) are evaluated on the state before the rewrite;
embedding values then move to the new cells (:mod:`gmrules.engine.rewrite.rewriter`).  The report
lists the cells the rewrite touched for each orbit type in use, for the scheduler's ``init``
re-run.
"""

from __future__ import annotations

import importlib.resources
import time
import weakref
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from gmrules.engine.errors import MatchError
from gmrules.engine.gmap import GMap, MemoryBudget
from gmrules.engine.gmap.budget import round_bytes
from gmrules.engine.rewrite import rule_eval
from gmrules.engine.rewrite.matcher import (
    Matching,
    greedy,
    match_all,
    match_candidates,
    match_tuples,
    taken_rows,
)
from gmrules.engine.rewrite.plan import RulePlan, cached_plan
from gmrules.engine.rewrite.rewriter import rewrite_topology
from gmrules.engine.rewrite.transfer import touched_cells, update_embeddings
from gmrules.rules import ast
from gmrules.rules.reads import expr_reads, reads_only_own
from gmrules.rules.symbols import Symbols

__all__ = ["ApplyReport", "apply_named", "apply_rule", "left_matches", "load_rules",
           "prepare_embeddings", "selection_may_match"]

MODES = ("all", "once", "at")

PREFILTER = True
"""Evaluate an ``at`` expression or a guard that reads only the hook's own embeddings
(:func:`gmrules.rules.reads.reads_only_own`) before matching, and match only the candidates
where it holds (none: no matching at all); of a guard ``c1 and c2 and ...`` whose terms do
not all read only those, the terms that do are evaluated before matching, and the whole
guard on the candidates that matched.  False: match every candidate first, then evaluate;
both give the same matches, taken in the same order, with the same dart ids."""


@dataclass
class ApplyReport:
    """The outcome of one application of a rule.

    Attributes:
        candidates: number of candidates (orbits of the hook type, or ``at`` tuples).
        matches: candidates that ``at`` selected (all of them without ``at``), that matched
            and whose guard held: the matches eligible to be taken.
        applied: matches taken and rewritten (at most ``matches``).
        tried: candidates whose left graph was matched: all of them, or only those where
            an ``at`` expression or guard reading the hook's own embeddings held (see
            :data:`PREFILTER`).
        left_matched: candidates among those tried whose left graph matched (whatever
            the guard and ``at``).
        match_ms: time to match, evaluate the guard and select (ms).
        apply_ms: time to rewrite the topology and the embeddings (ms).
        touched: orbit type -> ascending cell ids (after the rewrite) of the cells that
            contain a matched, created or re-linked dart, or lost darts; one entry per
            embedding orbit type of the G-map plus any asked for.
        valued: embedding name -> the cells (ids after the rewrite, int64, repeats
            allowed) whose value the rewrite set: written by the rule, of new darts only,
            or of darts from several old cells (:func:`~.transfer.update_embeddings`);
            every other cell holds the value its darts saw before.
        created: darts created.
        removed: darts removed.
        taken: the representative hook dart of each applied match, in application order:
            int64 array (applied,), or (applied, hooks) for a rule with several hooks.
        rule: the rule's name.
    """

    candidates: int
    matches: int
    applied: int
    match_ms: float
    apply_ms: float
    touched: dict[tuple[int, ...], np.ndarray] = field(default_factory=dict)
    valued: dict[str, np.ndarray] = field(default_factory=dict)
    created: int = 0
    removed: int = 0
    taken: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    rule: str = ""
    tried: int = 0
    left_matched: int = 0

    def summary(self) -> str:
        """One line: ``split_edge: 12 applied (12 matches of 24 candidates), ...``."""
        return (f"{self.rule}: {self.applied} applied ({self.matches} matches of "
                f"{self.candidates} candidates), +{self.created} -{self.removed} darts, "
                f"match {self.match_ms:.2f} ms, apply {self.apply_ms:.2f} ms")


def _resolve(rule: ast.Rule | str, symbols: Symbols | None, dim: int) -> tuple[ast.Rule,
                                                                              Symbols]:
    if symbols is None:
        symbols = Symbols(dim=dim)
    if isinstance(rule, str):
        if rule not in symbols.rules:
            known = ", ".join(sorted(symbols.rules)) or "none"
            raise MatchError(f"no topological rule named '{rule}' (rules: {known})")
        rule = symbols.rules[rule]
    return rule, symbols


def _orbit(plan: RulePlan) -> tuple[int, ...]:
    return tuple(sorted(plan.hook_types[0]))


def _guard(plan: RulePlan, m: Matching, ids: np.ndarray, gmap: GMap, symbols: Symbols,
           params: dict[str, float]) -> np.ndarray:
    """bool array (len(ids),): the guard at each candidate's representative row."""
    if plan.guard is None or not ids.size:
        return np.ones(ids.size, dtype=bool)
    rows = m.first[ids]
    bindings = {n: m.darts[n][rows] for n in plan.left}
    out = rule_eval.evaluate(plan.guard, gmap, symbols, params, bindings, ids.size,
                             _orbit(plan))
    return np.asarray(out, dtype=bool).reshape(ids.size)


_PREFILTERS: dict[tuple[int, int, int, frozenset[str]],
                  tuple[RulePlan, object, Symbols, tuple[ast.Expr | None, bool, bool]]] = {}


def _terms(expr: ast.Expr) -> list[ast.Expr]:
    """The terms of ``c1 and c2 and ...`` (``[expr]`` for any other expression)."""
    if isinstance(expr, ast.BinOp) and expr.op == "and":
        return [*_terms(expr.left), *_terms(expr.right)]
    return [expr]


def _prefilters(plan: RulePlan, at: object, symbols: Symbols, gmap: GMap
                ) -> tuple[ast.Expr | None, bool, bool]:
    """What can be evaluated before matching (see :data:`PREFILTER`), of a one-hook rule:
    (the guard's terms that read only the hook's own embeddings, joined by ``and``, or None;
    whether they are the whole guard; whether ``at`` reads only those), memoised per rule,
    ``at``, declarations and embedding names."""
    if not PREFILTER or plan.multi_hook:
        return None, False, False
    key = (id(plan), id(at), id(symbols), frozenset(gmap.embeddings))
    hit = _PREFILTERS.get(key)
    if hit is not None and hit[0] is plan and hit[1] is at and hit[2] is symbols:
        return hit[3]
    hook, names = plan.hooks[0], (*plan.left, *plan.new)
    embs = {*symbols.embeddings, *gmap.embeddings}
    terms = [] if plan.guard is None else _terms(plan.guard)
    own = [e for e in terms if reads_only_own(e, hook, names, embs)]
    whole = bool(terms) and len(own) == len(terms)
    pre = plan.guard if whole else None
    for e in [] if whole else own:
        pre = e if pre is None else ast.BinOp("and", pre, e)
    out = pre, whole, isinstance(at, ast.Expr) and reads_only_own(at, hook, names, embs)
    if len(_PREFILTERS) > 512:
        _PREFILTERS.clear()
    _PREFILTERS[key] = (plan, at, symbols, out)
    return out


def _preselect(plan: RulePlan, gmap: GMap, symbols: Symbols, params: dict[str, float],
               guard: ast.Expr | None, at: ast.Expr | None, selected: np.ndarray | None = None
               ) -> np.ndarray:
    """bool array (C,) over the hook's orbits: those where ``at`` holds on one of its darts
    (as :func:`_select_at` on a row; ``selected`` when given, else evaluated on every live
    dart at once) and, with ``guard`` (the guard or its own terms), it holds at its smallest
    dart (as :func:`_guard`)."""
    orbit = _orbit(plan)
    index = gmap.cell_index(orbit)
    hook = plan.hooks[0]
    sel = np.ones(index.count, dtype=bool)
    if selected is not None:
        sel[:] = selected
    elif at is not None:
        labels = index.labels[:gmap.size]
        live = np.flatnonzero(labels >= 0)
        hit = np.asarray(rule_eval.evaluate(at, gmap, symbols, params, {hook: live}, live.size,
                                            orbit), dtype=bool).reshape(live.size)
        sel[:] = False
        sel[labels[live[hit]]] = True
    ids = np.flatnonzero(sel)
    if guard is not None and ids.size:
        reps = index.reps[ids]
        held = np.asarray(rule_eval.evaluate(guard, gmap, symbols, params, {hook: reps},
                                             ids.size, orbit), dtype=bool).reshape(ids.size)
        sel[ids[~held]] = False
    return sel


def _checked_selection(gmap: GMap, plan: RulePlan, at: object, selected: np.ndarray
                       ) -> np.ndarray:
    """``selected`` as a bool array (C,), after checking that it can stand for ``at``.

    Raises:
        ValueError: several hooks, ``at`` not an expression, or not one value per orbit of
            the hook's type.
    """
    if plan.multi_hook or not isinstance(at, ast.Expr):
        raise ValueError(f"rule {plan.name}: 'selected' stands for an 'at' expression of a "
                         "one-hook rule")
    sel = np.asarray(selected, dtype=bool)
    count = gmap.cell_index(_orbit(plan)).count
    if sel.shape != (count,):
        raise ValueError(f"rule {plan.name}: 'selected' has shape {sel.shape}, not "
                         f"({count},): one value per orbit of the hook's type")
    return sel


_UNMATCHED: weakref.WeakKeyDictionary[GMap, dict[int, tuple[RulePlan, int, np.ndarray]]] = \
    weakref.WeakKeyDictionary()


def _not_known_unmatched(gmap: GMap, plan: RulePlan, chosen: np.ndarray) -> np.ndarray:
    """``chosen`` (bool (C,)) less the candidates whose left graph was already found not to
    match at this topology version: matching reads the alphas only (guards and ``at`` are
    evaluated apart), so a candidate that failed stays failed until the topology changes.
    A pre-filtered rule whose selected candidates cannot match (a stretched edge that is
    already unsewn) is then not matched again every step."""
    hit = _UNMATCHED.get(gmap, {}).get(id(plan))
    if hit is None or hit[0] is not plan or hit[1] != gmap.version or \
            hit[2].shape != chosen.shape:
        return chosen
    return chosen & ~hit[2]


def selection_may_match(gmap: GMap, rule: ast.Rule, selected: np.ndarray) -> bool:
    """Whether :func:`apply_rule` with this ``selected`` (bool (C,), see there) could
    match anything: some selected candidate is not known to fail at this topology version.
    False means the call would return at once with nothing applied."""
    plan = cached_plan(rule, gmap.dim)
    return bool(_not_known_unmatched(gmap, plan, np.asarray(selected, dtype=bool)).any())


def _remember_unmatched(gmap: GMap, plan: RulePlan, failed: np.ndarray) -> None:
    """Add ``failed`` (bool (C,)) to the candidates known not to match at this version."""
    memo = _UNMATCHED.setdefault(gmap, {})
    hit = memo.get(id(plan))
    if hit is not None and hit[0] is plan and hit[1] == gmap.version and \
            hit[2].shape == failed.shape:
        failed = failed | hit[2]
    memo[id(plan)] = (plan, gmap.version, failed)


def _as_darts(gmap: GMap, at: object) -> np.ndarray:
    ds = np.atleast_1d(np.asarray(at, dtype=np.int64))
    bad = ds[(ds < 0) | (ds >= gmap.size)]
    if bad.size == 0:
        bad = ds[~gmap._alive[ds]]
    if bad.size:
        raise MatchError(f"at: not alive darts {bad[:8].tolist()}")
    return ds


def _select_at(plan: RulePlan, m: Matching, ok: np.ndarray, at: object, anchor: str,
               gmap: GMap, symbols: Symbols, params: dict[str, float]
               ) -> tuple[np.ndarray, np.ndarray | None]:
    """Candidates selected by ``at`` (bool mask (C,)) and the darts asked for (or None)."""
    rows = np.flatnonzero(m.row_mask(ok))
    if isinstance(at, ast.Expr):
        bindings = {n: m.darts[n][rows] for n in plan.left}
        hit = np.asarray(rule_eval.evaluate(at, gmap, symbols, params, bindings, rows.size,
                                            _orbit(plan)), dtype=bool).reshape(rows.size)
        sel = np.zeros(m.count, dtype=bool)
        sel[m.cand[rows[hit]]] = True
        return sel & ok, None
    ds = _as_darts(gmap, at)
    if anchor == "hook":
        sel = np.zeros(m.count, dtype=bool)
        sel[gmap.cell_index(_orbit(plan)).labels[ds]] = True
        return sel & ok, ds
    if anchor != "match":
        raise ValueError(f"anchor is 'match' or 'hook', not {anchor!r}")
    mark = np.zeros(gmap.size, dtype=bool)
    mark[ds] = True
    hit = np.zeros(rows.size, dtype=bool)
    for n in plan.left:
        hit |= mark[m.darts[n][rows]]
    sel = np.zeros(m.count, dtype=bool)
    sel[m.cand[rows[hit]]] = True
    return sel, ds


def _strict_check(m: Matching, taken: np.ndarray, ds: np.ndarray, gmap: GMap,
                  plan: RulePlan) -> None:
    """Raise MatchError for asked darts that lie in no applied match."""
    mark = np.zeros(gmap.size, dtype=bool)
    rows = np.flatnonzero(m.row_mask(np.isin(np.arange(m.count), taken)))
    for n in plan.left:
        mark[m.darts[n][rows]] = True
    missing = ds[~mark[ds]]
    if missing.size:
        err = MatchError(f"rule {plan.name} matches nowhere at darts "
                         f"{missing[:8].tolist()}" + (" ..." if missing.size > 8 else ""))
        err.darts = missing  # type: ignore[attr-defined]
        raise err


_USED: dict[tuple[int, int, int], tuple[RulePlan, object, Symbols, tuple[str, ...]]] = {}


def _used_embeddings(plan: RulePlan, symbols: Symbols, at: object) -> tuple[str, ...]:
    """The embeddings the rule writes, then those its guard, ``at`` and node expressions
    read (memoised per rule, ``at`` and declarations)."""
    key = (id(plan), id(at), id(symbols))
    hit = _USED.get(key)
    if hit is not None and hit[0] is plan and hit[1] is at and hit[2] is symbols:
        return hit[3]
    names = [name for _, name, _ in plan.assigns]
    exprs = [plan.guard, at if isinstance(at, ast.Expr) else None,
             *(expr for _, _, expr in plan.assigns)]
    for expr in exprs:
        names.extend(sorted(expr_reads(expr, symbols.embeddings)))
    out = tuple(dict.fromkeys(names))
    if len(_USED) > 512:
        _USED.clear()
    _USED[key] = (plan, at, symbols, out)
    return out


def _ensure_embeddings(gmap: GMap, plan: RulePlan, symbols: Symbols, at: object,
                       params: dict[str, float]) -> None:
    """Declare on ``gmap`` the embeddings the rule reads or writes but the G-map lacks, from
    their declarations (values: the declared default, or zero)."""
    for name in _used_embeddings(plan, symbols, at):
        if name in gmap.embeddings:
            continue
        info = symbols.embeddings.get(name)
        if info is None:
            raise MatchError(f"rule {plan.name} uses embedding '{name}', which is neither "
                             "on the G-map nor declared")
        default = None
        if info.default is not None:
            default = rule_eval.evaluate(info.default, gmap, symbols, params, {}, 1)[0]
        gmap.add_embedding(name, info.type, info.orbit, default=default)


def prepare_embeddings(gmap: GMap, rule: ast.Rule | str, symbols: Symbols | None = None,
                       at: object = None, params: dict[str, float] | None = None) -> None:
    """Declare on ``gmap`` every embedding the rule reads or writes that it lacks (what
    :func:`apply_rule` does first)."""
    rule, symbols = _resolve(rule, symbols, gmap.dim)
    plan = cached_plan(rule, gmap.dim)
    values = rule_eval.param_values(symbols, params) if (symbols.params or params) else {}
    _ensure_embeddings(gmap, plan, symbols, at, values)


def _tuples(plan: RulePlan, at: object) -> np.ndarray:
    if at is None or isinstance(at, ast.Expr):
        raise MatchError(f"rule {plan.name} has {len(plan.hooks)} hooks: apply it at tuples "
                         "of darts, one per hook")
    tuples = np.asarray(at, dtype=np.int64)
    if tuples.ndim == 1:
        tuples = tuples.reshape(1, -1)
    if tuples.ndim != 2 or tuples.shape[1] != len(plan.hooks):
        raise MatchError(f"rule {plan.name}: at takes an array (matches, {len(plan.hooks)})")
    return tuples


def apply_rule(
    gmap: GMap,
    rule: ast.Rule | str,
    symbols: Symbols | None = None,
    mode: str = "all",
    at: object = None,
    params: dict[str, float] | None = None,
    *,
    strict: bool = False,
    anchor: str = "match",
    orbits: Iterable[Iterable[int]] = (),
    budget: MemoryBudget | None = None,
    selected: np.ndarray | None = None,
) -> ApplyReport:
    """Apply a topological rule in batch (see the module docstring).

    Args:
        gmap: the G-map, modified in place.
        rule: the rule, or its name in ``symbols.rules``.
        symbols: the program's declarations (parameters, embedding declarations); ``None``
            for a rule without parameters that writes only embeddings the G-map has.
        mode: ``"all"``, ``"once"`` or ``"at"`` (``at`` given with ``"all"`` means ``"at"``).
        at: int array of darts, an expression, or (several hooks) an int array (M, hooks).
        params: parameter values overriding the declared ones.
        strict: raise :class:`MatchError` for ``at`` darts in no applied match.
        anchor: ``"match"`` or ``"hook"``: how ``at`` darts select matches (one hook).
        orbits: more orbit types to report touched cells for.
        budget: the memory limit of the rewrite (default: ``gmap.memory_budget``).
        selected: bool array (C,) over the hook's orbits (cell ids of its orbit type): where
            the ``at`` expression holds, computed beforehand (by the step's kernel that tests
            it, :mod:`gmrules.engine.run.at_test`); it replaces evaluating ``at``, which must
            then be an expression that reads only the hook's own embeddings.  None: ``at``
            is evaluated here.

    Returns:
        the :class:`ApplyReport`.

    Raises:
        MatchError: an unknown rule name, dead ``at`` darts, a strict miss, or a rule with
            several hooks applied without tuples.
        CheckError: a rule shape the engine cannot execute.
        MemoryBudgetError: the rewrite would not fit in memory; raised before the G-map is
            changed (embeddings the rule declares may have been added).
    """
    if mode not in MODES:
        raise ValueError(f"mode is one of {MODES}, not {mode!r}")
    t0 = time.perf_counter()
    rule, symbols = _resolve(rule, symbols, gmap.dim)
    plan = cached_plan(rule, gmap.dim)
    if selected is not None:
        selected = _checked_selection(gmap, plan, at, selected)
        if not _not_known_unmatched(gmap, plan, selected).any():
            return _nothing(gmap, plan, selected.size, orbits, t0)
    values = rule_eval.param_values(symbols, params) if (symbols.params or params) else {}
    _ensure_embeddings(gmap, plan, symbols, at, values)
    pre_guard, whole_guard, pre_at = _prefilters(plan, at, symbols, gmap)
    pre_at = pre_at or selected is not None
    tried = None
    if plan.multi_hook:
        tuples = _tuples(plan, at)
        _as_darts(gmap, tuples.ravel())
        m = match_tuples(gmap, plan, tuples)
        at = None
    elif pre_guard is not None or pre_at:
        pre = _preselect(plan, gmap, symbols, values, pre_guard, at if pre_at else None,
                         selected)
        tried = int(pre.sum())
        fresh = _not_known_unmatched(gmap, plan, pre)
        if not fresh.any():
            return _nothing(gmap, plan, pre.size, orbits, t0)
        m = match_candidates(gmap, plan, fresh)
        _remember_unmatched(gmap, plan, fresh & ~m.matched)
    else:
        m = match_all(gmap, plan)
    ids = np.flatnonzero(m.matched)
    ok = m.matched.copy()
    if not whole_guard:
        ok[ids[~_guard(plan, m, ids, gmap, symbols, values)]] = False
    asked = None
    sel = ok
    if at is not None and not pre_at:
        sel, asked = _select_at(plan, m, ok, at, anchor, gmap, symbols, values)
    chosen = np.flatnonzero(sel)
    if plan.multi_hook:
        chosen = chosen[np.argsort(m.order_key[chosen], kind="stable")]
    if mode == "once":
        chosen = chosen[:1]
    taken = greedy(m, chosen, gmap.size)
    if strict and asked is not None:
        _strict_check(m, taken, asked, gmap, plan)
    t1 = time.perf_counter()
    report = ApplyReport(m.count, int(sel.sum()), int(taken.size), (t1 - t0) * 1e3, 0.0,
                         rule=plan.name, tried=m.count if tried is None else tried,
                         left_matched=int(ids.size))
    orbit_list = _orbit_list(gmap, orbits)
    if not taken.size:
        report.touched = {o: np.zeros(0, dtype=np.int64) for o in orbit_list}
        return report
    rows = taken_rows(m, taken)
    _check_round(gmap, plan, taken.size, len(plan.new) * rows.rows, budget)
    bindings = {n: rows.darts[n] for n in plan.left}
    assigned = [(node, name, rule_eval.evaluate(expr, gmap, symbols, values, bindings,
                                                rows.rows, _orbit(plan)))
                for node, name, expr in plan.assigns]
    placed = [(node, name, rule_eval.evaluate(expr, gmap, symbols, values, bindings, rows.rows,
                                              _orbit(plan)))
              for node, name, expr in rule_eval.policy_assigns(plan.places, gmap.embeddings,
                                                               symbols)]
    for name in gmap.embeddings:
        gmap.embedding(name)  # bring every embedding to the topology before the rewrite
    rw = rewrite_topology(gmap, plan, rows)
    report.valued = update_embeddings(gmap, rw, assigned, placed)
    report.touched = touched_cells(gmap, rw, orbit_list)
    report.created, report.removed = rw.created, int(rw.deleted.size)
    first = rows.first
    report.taken = (np.stack([rows.darts[h][first] for h in plan.hooks], axis=1).astype(np.int64)
                    if plan.multi_hook else rows.darts[plan.hooks[0]][first].astype(np.int64))
    report.apply_ms = (time.perf_counter() - t1) * 1e3
    return report


def _orbit_list(gmap: GMap, orbits: Iterable[Iterable[int]]) -> list[tuple[int, ...]]:
    """The orbit types a report lists touched cells for."""
    return sorted({e.orbit for e in gmap.embeddings.values()}
                  | {gmap.orbit_type(o) for o in orbits})


def _nothing(gmap: GMap, plan: RulePlan, candidates: int, orbits: Iterable[Iterable[int]],
             t0: float) -> ApplyReport:
    """The report of an application whose pre-filter selected no candidate."""
    report = ApplyReport(candidates, 0, 0, (time.perf_counter() - t0) * 1e3, 0.0,
                         rule=plan.name)
    report.touched = {o: np.zeros(0, dtype=np.int64) for o in _orbit_list(gmap, orbits)}
    return report


def left_matches(gmap: GMap, rule: ast.Rule) -> int:
    """Number of orbits of a one-hook rule's hook type where its left graph matches (guard
    and ``at`` aside): the whole G-map, whatever :data:`PREFILTER` says."""
    return int(match_all(gmap, cached_plan(rule, gmap.dim)).matched.sum())


def _check_round(gmap: GMap, plan: RulePlan, matches: int, created: int,
                 budget: MemoryBudget | None) -> None:
    """Refuse a rewrite whose new darts would not fit (see :mod:`gmrules.engine.gmap.budget`)."""
    if not created:
        return
    after = gmap.size + created
    (budget or gmap.memory_budget).check(
        f"applying {plan.name} ({matches:,} matches, +{created:,} darts)", after,
        round_bytes(after, len(gmap._indexes)), held=gmap.nbytes)


# ------------------------------------------------------------------- rules from files


def load_rules(*paths: str | Path) -> Symbols:
    """Load and check `.rules` files and the files they use, as one program.

    ``"std/topology2d"`` names a file of the shipped standard library.  Several paths are
    loaded as if one file had a ``use`` of each of them, in turn.

    Raises:
        RulesSyntaxError, LoadError, CheckError: on a bad program.
    """
    from gmrules.rules.check import check_symbols, load_checked
    from gmrules.rules.errors import CheckError
    from gmrules.rules.loader import STD_PREFIX, load_text, std_folder
    from gmrules.rules.symbols import collect

    if not paths:
        raise ValueError("load_rules needs at least one path")
    if len(paths) > 1:
        uses = [str(p) if str(p).startswith(STD_PREFIX) and not Path(p).exists()
                else str(Path(p).resolve()) for p in paths]
        program = load_text("\n".join(f'use "{u}"' for u in uses), "<rules>")
        symbols = collect(program.files)
        check_symbols(program.files, symbols)
        errors = [d for d in symbols.diagnostics if d.severity == "error"]
        if errors:
            raise CheckError(tuple(errors))
        return symbols
    text = str(paths[0])
    if text.startswith(STD_PREFIX) and not Path(text).exists():
        name = text[len(STD_PREFIX):]
        target = std_folder() / (name if name.endswith(".rules") else name + ".rules")
        with importlib.resources.as_file(target) as real:
            return load_checked(real).symbols
    return load_checked(paths[0]).symbols


def apply_named(gmap: GMap, path: str | Path, rule: str, mode: str = "all", at: object = None,
                params: dict[str, float] | None = None, **kw: object) -> ApplyReport:
    """Load rules from a file and apply one by name (see :func:`apply_rule`)."""
    return apply_rule(gmap, rule, load_rules(path), mode, at, params, **kw)  # type: ignore[arg-type]
