"""Anchored matching of topological rules, vectorised over every row of every candidate.

Row semantics (DESIGN.md §3.1).  The hook's orbit ⟨T⟩(d), T = (t1..tk), is matched dart by
dart; each dart is a **row**.  A left node ``x`` reached from the hook by the spanning tree of
the left graph (:mod:`gmrules.engine.rewrite.plan`) has, in row ``e``, the dart ``X[e]`` = the
alphas of its tree path applied to ``e``.  A candidate matches iff, in all of its rows:

- implicit arcs: for a label ``(l1..lk)`` of ``x``, ``alpha[lj, X[e]] == X[row of alpha[tj, e]]``
  (``_`` checks nothing);
- explicit left arcs not in the tree: ``alpha[i, X] == Y``, loops ``alpha[i, X] == X``;
- injectivity: no dart appears twice among the darts of all nodes in all rows.

With one hook, the candidates are all the orbits of type sorted(T) at once and rows are
indexed by dart: row ``e`` *is* dart ``e``, the row of ``alpha[tj, e]`` is ``alpha[tj, e]``, and
each node's darts are one fancy-indexing per tree arc over the whole dart range.  With several
hooks (``sew_edges(n0: <a0>, n1: <a0>)``) the candidates are given tuples of darts, one per
hook; the orbit of the first hook is walked breadth-first from its dart (alphas in label
order, vectorised per level over all tuples) and the other hooks replay the same walk: the
k-th dart of one walk is row k of every hook, and a tuple fails if the walks differ in shape.

Selection (:func:`greedy`): the matches that pass (and whose guard holds) are taken in
ascending order of their smallest hook dart, skipping any whose darts overlap an already
taken match.  That is the lexicographically first maximal independent set of the overlap
graph, a sequential problem in general (P-complete); it is resolved by vectorised rounds over
sorted dart ownership, which settle the usual cases (no overlap, or pairs of candidates that
cover the same darts) in one or two rounds, and a compiled loop over the few matches still
undecided after :data:`MAX_ROUNDS` rounds (long chains of overlapping matches).

Cost: O(rows × rule size) numpy work per batch, plus a sort for overlapping matches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from gmrules.engine.compile.reach import cell_darts
from gmrules.engine.gmap import GMap
from gmrules.engine.rewrite.plan import RulePlan

__all__ = ["MAX_ROUNDS", "Matching", "Taken", "greedy", "match_all", "match_candidates",
           "match_tuples", "taken_rows"]

MAX_ROUNDS = 6
"""Vectorised selection rounds before the compiled loop takes over."""


@dataclass
class Matching:
    """The rows of a set of candidates and which of them match.

    Attributes:
        plan: the rule.
        count: number of candidates C.
        cand: int array (R,), the candidate of each row; ``-1`` for no candidate (a dead
            dart when rows are darts).
        first: int64 array (C,), the row of each candidate's representative (its smallest
            hook dart with one hook, the start of the walk with several).
        nbr: per label position j, int array (R,): the row of ``alpha[tj]`` of each row.
        darts: left node -> int32 array (R,): its dart in each row.
        matched: bool array (C,): the candidate passed every check.
        by_dart: rows are darts (one hook, every dart a row).
        order_key: int64 array (C,): the smallest hook dart of each candidate (selection
            order).
    """

    plan: RulePlan
    count: int
    cand: np.ndarray
    first: np.ndarray
    nbr: tuple[np.ndarray, ...]
    darts: dict[str, np.ndarray]
    matched: np.ndarray
    by_dart: bool
    order_key: np.ndarray

    @property
    def rows(self) -> int:
        return int(self.cand.shape[0])

    def row_mask(self, candidates: np.ndarray) -> np.ndarray:
        """bool array (R,): rows of the given candidates (a bool mask over candidates)."""
        valid = self.cand >= 0
        out = np.zeros(self.rows, dtype=bool)
        out[valid] = candidates[self.cand[valid]]
        return out


def _node_darts(gmap: GMap, plan: RulePlan, hooks: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Every left node's darts, one fancy-indexing per tree arc."""
    alpha = gmap._alpha
    darts = {h: hooks[p] for p, h in enumerate(plan.hooks)}
    for node, parent, i in plan.tree:
        darts[node] = alpha[i][darts[parent]]
    return darts


def _row_failures(gmap: GMap, plan: RulePlan, darts: dict[str, np.ndarray],
                  nbr: tuple[np.ndarray, ...], skip_hook0: bool) -> np.ndarray | None:
    """bool array (R,): rows failing a label or explicit-arc check (None: all pass)."""
    alpha = gmap._alpha
    bad: np.ndarray | None = None

    def fold(fail: np.ndarray) -> None:
        nonlocal bad
        bad = fail if bad is None else bad | fail

    for node in plan.left:
        if skip_hook0 and node == plan.hooks[0]:
            continue
        x = darts[node]
        for j, a in enumerate(plan.left_labels[node]):
            if a is not None:
                fold(alpha[a][x] != x[nbr[j]])
    for x, i, y in plan.left_checks:
        fold(alpha[i][darts[x]] != darts[y])
    return bad


def _fail_candidates(matched: np.ndarray, cand: np.ndarray, bad_rows: np.ndarray) -> None:
    c = cand[bad_rows]
    matched[c[c >= 0]] = False


def _injective_sorted(darts: dict[str, np.ndarray], names: tuple[str, ...], cand: np.ndarray,
                      size: int) -> np.ndarray:
    """Candidates (ids) in which one dart occurs twice, by sorting (candidate, dart) keys."""
    valid = np.flatnonzero(cand >= 0)
    c = cand[valid].astype(np.int64)
    keys = np.concatenate([c * size + darts[n][valid] for n in names])
    keys.sort()
    dup = keys[1:][keys[1:] == keys[:-1]]
    return np.unique(dup // size)


SPARSE_SURVIVORS = 8
"""Once fewer than 1/SPARSE_SURVIVORS of the rows belong to candidates still matched,
injectivity is decided by sorting those rows only (:func:`_injective_by_dart`)."""


def _alive_rows(m: Matching) -> np.ndarray:
    """bool array (R,): rows of candidates still matched."""
    alive = m.cand >= 0
    alive[alive] = m.matched[m.cand[alive]]
    return alive


def _injective_by_dart(m: Matching, names: tuple[str, ...], size: int) -> None:
    """Unmatch the candidates in which two nodes share a dart, when rows are all darts.

    Each node's darts are then a permutation of the dart range (a composition of
    involutions), so ``X[e] == Y[e']`` has one solution ``e' = Y^-1[X[e]]``: pairs of nodes
    are compared there, the hook's pairs first, on the rows of candidates still matched.  As
    soon as those rows are few, the rest is decided by sorting them: a long walk (a 12-dart
    face walk, which goes twice round a triangle) fails at one of its first pairs, and the
    other pairs are not compared on every dart.
    """
    n = m.cand.shape[0]
    rows = np.arange(n, dtype=np.int32)
    inverse: dict[str, np.ndarray] = {}
    alive = _alive_rows(m)
    for a, x in enumerate(names):
        for y in names[a + 1:]:
            if np.count_nonzero(alive) * SPARSE_SURVIVORS < n:
                survivors = np.where(alive, m.cand, -1)
                m.matched[_injective_sorted(m.darts, names, survivors, size)] = False
                return
            if y not in inverse:
                inverse[y] = np.empty(n, dtype=np.int32)
                inverse[y][m.darts[y]] = rows
            fail = alive & (m.cand[inverse[y][m.darts[x]]] == m.cand)
            if fail.any():
                _fail_candidates(m.matched, m.cand, np.flatnonzero(fail))
                alive = _alive_rows(m)


def _evaluate_checks(gmap: GMap, plan: RulePlan, m: Matching, skip_hook0: bool) -> None:
    bad = _row_failures(gmap, plan, m.darts, m.nbr, skip_hook0)
    if bad is not None:
        _fail_candidates(m.matched, m.cand, np.flatnonzero(bad))
    if m.by_dart:
        _injective_by_dart(m, plan.left, gmap.size)
    else:
        m.matched[_injective_sorted(m.darts, plan.left, m.cand, gmap.size)] = False


def match_all(gmap: GMap, plan: RulePlan) -> Matching:
    """Match a one-hook rule at every orbit of its hook type.

    Returns:
        the :class:`Matching` with rows indexed by dart (``R = gmap.size``).
    """
    if plan.multi_hook:
        raise ValueError("match_all takes a rule with one hook")
    index = gmap.cell_index(tuple(sorted(plan.hook_types[0])))
    size = gmap.size
    cand = index.labels[:size]
    hook = np.arange(size, dtype=np.int32)
    nbr = tuple(gmap._alpha[t, :size] for t in plan.hook_types[0])
    darts = _node_darts(gmap, plan, [hook])
    reps = index.reps.astype(np.int64)
    m = Matching(plan, index.count, cand, reps, nbr, darts, np.ones(index.count, dtype=bool),
                 True, reps)
    _evaluate_checks(gmap, plan, m, skip_hook0=True)
    return m


def match_candidates(gmap: GMap, plan: RulePlan, chosen: np.ndarray) -> Matching:
    """Match a one-hook rule at some orbits of its hook type only.

    Args:
        chosen: bool array (C,) over the candidates of :func:`match_all` (the orbits of the
            hook type, by cell id).

    Returns:
        the :class:`Matching` whose rows are the darts of the chosen candidates in ascending
        order; candidate ids, ``first`` rows' darts and ``order_key`` are those of
        :func:`match_all`, and ``matched[c]`` is its value for a chosen ``c``, False for the
        others.
    """
    if plan.multi_hook:
        raise ValueError("match_candidates takes a rule with one hook")
    orbit = tuple(sorted(plan.hook_types[0]))
    index = gmap.cell_index(orbit)
    size = gmap.size
    labels = index.labels[:size]
    hook = np.sort(cell_darts(gmap, orbit, np.flatnonzero(chosen))).astype(np.int32)
    pos = np.full(size, -1, dtype=np.int64)
    pos[hook] = np.arange(hook.size)
    nbr = tuple(pos[gmap._alpha[t][hook]] for t in plan.hook_types[0])
    darts = _node_darts(gmap, plan, [hook])
    reps = index.reps.astype(np.int64)
    m = Matching(plan, index.count, labels[hook].astype(np.int64), pos[reps], nbr, darts,
                 np.asarray(chosen, dtype=bool).copy(), False, reps)
    _evaluate_checks(gmap, plan, m, skip_hook0=True)
    return m


# ------------------------------------------------------------------------- multi-hook


def _walk(gmap: GMap, starts: np.ndarray, types: tuple[int, ...]
          ) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """Breadth-first walks of ⟨types⟩ from each start dart, vectorised per level.

    From each dart of a level, in order, the alphas are tried in label order; a dart not
    yet seen in its walk becomes a row of the next level.

    Returns:
        (walk id per row, dart per row, levels): rows in level order; each level after the
        first is ``(rows, parent rows, position)`` so that other hooks can replay the walk.
    """
    alpha = gmap._alpha
    size = np.int64(gmap.size)
    n = starts.shape[0]
    f_t = np.arange(n, dtype=np.int64)
    f_d = starts.astype(np.int64)
    frontier = np.arange(n, dtype=np.int64)
    seen = np.sort(f_t * size + f_d)
    tups, darts = [f_t], [f_d]
    levels: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    total, k = n, len(types)
    while frontier.size and k:
        nxt = np.stack([alpha[t][f_d] for t in types], axis=1).astype(np.int64)  # (F, k)
        parent = np.repeat(frontier, k)
        pos = np.tile(np.arange(k, dtype=np.int64), frontier.size)
        ntup = np.repeat(f_t, k)
        keys = ntup * size + nxt.ravel()
        fresh = np.flatnonzero(~_contains(seen, keys))
        _, first = np.unique(keys[fresh], return_index=True)
        pick = fresh[np.sort(first)]
        if not pick.size:
            break
        keys, parent, pos, f_t = keys[pick], parent[pick], pos[pick], ntup[pick]
        f_d = keys % size
        frontier = np.arange(total, total + pick.size, dtype=np.int64)
        total += pick.size
        seen = np.union1d(seen, keys)
        tups.append(f_t)
        darts.append(f_d)
        levels.append((frontier, parent, pos))
    return np.concatenate(tups), np.concatenate(darts), levels


def _contains(sorted_keys: np.ndarray, keys: np.ndarray) -> np.ndarray:
    if not sorted_keys.size:
        return np.zeros(keys.shape, dtype=bool)
    pos = np.searchsorted(sorted_keys, keys)
    pos[pos >= sorted_keys.size] = sorted_keys.size - 1
    return sorted_keys[pos] == keys


def match_tuples(gmap: GMap, plan: RulePlan, tuples: np.ndarray) -> Matching:
    """Match a rule at given tuples of hook darts (one dart per hook per candidate).

    Args:
        tuples: int array (M, hooks); a one-hook rule also accepts (M,).

    Returns:
        the :class:`Matching`, candidate ``m`` being tuple ``m``, rows grouped by tuple in
        walk order.
    """
    tuples = np.asarray(tuples, dtype=np.int64).reshape(-1, len(plan.hooks))
    size = gmap.size
    types = plan.hook_types
    tup, h0, levels = _walk(gmap, tuples[:, 0], types[0])
    hooks = [h0]
    for p in range(1, len(plan.hooks)):
        hp = np.empty_like(h0)
        hp[: tuples.shape[0]] = tuples[:, p]
        tt = np.asarray(types[p])
        for rows, parent, pos in levels:
            hp[rows] = gmap._alpha[tt[pos], hp[parent]]
        hooks.append(hp)
    order = np.argsort(tup, kind="stable")  # group rows by tuple, walk order within
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    tup = tup[order]
    hooks = [h[order].astype(np.int32) for h in hooks]
    keys = tup * np.int64(size) + hooks[0]
    sorter = np.argsort(keys)
    nbr = []
    for t in types[0]:
        q = tup * np.int64(size) + gmap._alpha[t][hooks[0]]
        nbr.append(sorter[np.searchsorted(keys, q, sorter=sorter)])
    count = tuples.shape[0]
    starts = np.searchsorted(tup, np.arange(count))
    order_key = np.minimum.reduceat(np.minimum.reduce([h.astype(np.int64) for h in hooks]),
                                    starts) if count else np.zeros(0, np.int64)
    darts = _node_darts(gmap, plan, hooks)
    cand = tup.astype(np.int64)
    m = Matching(plan, count, cand, starts.astype(np.int64), tuple(nbr), darts,
                 np.ones(count, dtype=bool), False, order_key.astype(np.int64))
    alive = gmap._alive
    for h in hooks:
        _fail_candidates(m.matched, cand, np.flatnonzero(~alive[h]))
    _evaluate_checks(gmap, plan, m, skip_hook0=True)
    return m


# -------------------------------------------------------------------------- selection


@nb.njit(cache=True)
def _greedy_loop(order: np.ndarray, offsets: np.ndarray, darts: np.ndarray,
                 owned: np.ndarray, taken: np.ndarray) -> None:  # pragma: no cover - numba
    for m in order:
        ok = True
        for p in range(offsets[m], offsets[m + 1]):
            if owned[darts[p]]:
                ok = False
                break
        if ok:
            taken[m] = True
            for p in range(offsets[m], offsets[m + 1]):
                owned[darts[p]] = True


def _entries(m: Matching, chosen: np.ndarray, rank: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """(dart, selection rank) of every node dart of every row of the chosen candidates."""
    rows = np.flatnonzero(m.row_mask(rank >= 0))
    r = rank[m.cand[rows]]
    ds = [m.darts[n][rows] for n in m.plan.left]
    return np.concatenate(ds).astype(np.int64), np.tile(r, len(ds))


def greedy(m: Matching, chosen: np.ndarray, size: int) -> np.ndarray:
    """Take chosen candidates in order, skipping those overlapping an already taken one.

    Args:
        m: the matching.
        chosen: candidate ids in selection order (ascending smallest dart).
        size: the dart range.

    Returns:
        the taken candidate ids, in selection order.
    """
    n = chosen.shape[0]
    if n <= 1:
        return chosen
    if m.by_dart and len(m.plan.left) == 1:
        return chosen  # the hook orbits of distinct candidates are disjoint
    rank = np.full(m.count, -1, dtype=np.int64)
    rank[chosen] = np.arange(n)
    d, r = _entries(m, chosen, rank)
    order = np.lexsort((r, d))
    d, r = d[order], r[order]
    same = d[1:] == d[:-1]  # darts held by two entries (sorted by dart: neighbours)
    shared = np.zeros(d.size, dtype=bool)
    shared[1:] = same
    shared[:-1] |= same
    if not shared.any():
        return chosen
    d, r = d[shared], r[shared]
    starts = np.flatnonzero(np.r_[True, d[1:] != d[:-1]])
    group = np.cumsum(np.r_[False, d[1:] != d[:-1]])
    state = np.zeros(n, dtype=np.int8)  # 0 undecided, 1 taken, 2 rejected
    involved = np.zeros(n, dtype=bool)
    involved[r] = True
    state[~involved] = 1
    big = np.int64(n)
    for _ in range(MAX_ROUNDS):
        live = np.where(state[r] != 2, r, big)
        low = np.minimum.reduceat(live, starts)[group]
        blocked = np.zeros(n, dtype=bool)
        blocked[r[low != r]] = True
        state[(state == 0) & ~blocked] = 1
        owner = np.maximum.reduceat(np.where(state[r] == 1, r, -1), starts)[group]
        lose = r[(owner >= 0) & (owner != r)]
        lose = lose[state[lose] == 0]
        state[lose] = 2
        if not (state == 0).any():
            break
    if (state == 0).any():
        _finish_sequentially(state, d, r, size)
    return chosen[state == 1]


def _finish_sequentially(state: np.ndarray, d: np.ndarray, r: np.ndarray, size: int) -> None:
    """Settle the undecided matches in order with the compiled loop."""
    owned = np.zeros(size, dtype=bool)
    owned[d[state[r] == 1]] = True
    keep = state[r] == 0
    dd, rr = d[keep], r[keep]
    order = np.argsort(rr, kind="stable")
    dd, rr = dd[order], rr[order]
    undecided = np.flatnonzero(state == 0)
    local = np.searchsorted(undecided, rr)
    offsets = np.zeros(undecided.size + 1, dtype=np.int64)
    np.cumsum(np.bincount(local, minlength=undecided.size), out=offsets[1:])
    taken = np.zeros(undecided.size, dtype=bool)
    _greedy_loop(np.arange(undecided.size), offsets, dd, owned, taken)
    state[undecided] = np.where(taken, 1, 2)


# ----------------------------------------------------------------------- taken rows


@dataclass
class Taken:
    """The rows of the taken matches, grouped by match (in selection order), row order
    within a match (ascending hook dart with one hook, walk order with several).

    Attributes:
        matches: number of taken matches M.
        candidates: int64 array (M,): their candidate ids.
        starts: int64 array (M + 1,): the rows of match m are ``starts[m]:starts[m+1]``.
        match_of_row: int64 array (R,).
        darts: left node -> int32 array (R,).
        nbr: per label position, int64 array (R,) of row indices (within this set).
        first: int64 array (M,): the representative row of each match.
    """

    matches: int
    candidates: np.ndarray
    starts: np.ndarray
    match_of_row: np.ndarray
    darts: dict[str, np.ndarray]
    nbr: tuple[np.ndarray, ...]
    first: np.ndarray

    @property
    def rows(self) -> int:
        return int(self.match_of_row.shape[0])

    def sizes(self) -> np.ndarray:
        return np.diff(self.starts)


def taken_rows(m: Matching, taken: np.ndarray) -> Taken:
    """Gather the rows of the taken candidates (see :class:`Taken`)."""
    n = taken.shape[0]
    rank = np.full(m.count, -1, dtype=np.int64)
    rank[taken] = np.arange(n)
    rows = np.flatnonzero(m.row_mask(rank >= 0))
    key = rank[m.cand[rows]]
    if n > 1 and np.any(key[1:] < key[:-1]):
        order = np.argsort(key, kind="stable")
        rows, key = rows[order], key[order]
    pos = np.full(m.rows, -1, dtype=np.int64)
    pos[rows] = np.arange(rows.size)
    nbr = tuple(pos[b[rows]] for b in m.nbr)
    starts = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(key, minlength=n), out=starts[1:])
    darts = {name: x[rows] for name, x in m.darts.items()}
    first = pos[m.first[taken]]
    return Taken(n, taken, starts, key, darts, nbr, first)
