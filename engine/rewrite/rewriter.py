"""Batch rewriting: every taken match of a rule at once, with index arithmetic.

Given the rows of the taken matches (:class:`~gmrules.engine.rewrite.matcher.Taken`), a rewrite:

1. allocates one block of fresh darts: ``K`` new nodes × ``R`` rows, ordered match-major,
   then node order of first mention on the right, then row order.  Match ``m`` with ``R_m``
   rows starting at row ``s_m`` gives new node ``k`` the darts
   ``base + K·s_m + k·R_m + (r − s_m)``: exactly what applying the matches one after the
   other would allocate, so batch and sequential application number darts alike;
2. removes the darts of deleted nodes (their neighbours outside the match become free);
3. frees the implicit links a preserved node loses (a label position that becomes ``_``);
4. writes the right labels (``alpha[lj, X] = X[row of alpha_old[tj, e]]``) and the right
   explicit arcs (loops free the alpha), skipping links that are the same on both sides;
5. bumps the G-map's topology version once, naming the darts whose links changed (the
   matched, new, removed and freed ones) and, when no dart was created or removed, the
   alphas it wrote (:meth:`GMap.rewritten`: the cell indexes of orbit types without them
   are kept).

Alphas of preserved nodes that the rule does not mention are left as they are.  All writes
go straight into ``GMap._alpha``.  Frees come before links, so a dart that loses a link to
a deleted dart and gets a new one from the rule ends with the new one, in batch as in
sequence.

Embeddings are moved onto the new topology by :mod:`~.transfer`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.rewrite.matcher import Taken
from gmrules.engine.rewrite.plan import RulePlan

__all__ = ["Rewrite", "rewrite_topology"]


@dataclass
class Rewrite:
    """What a batch rewrite did.

    Attributes:
        old_size: the dart high-water mark before the rewrite (every new dart is above it).
        base: the first new dart.
        created: number of new darts (``K × rows``).
        darts: right node -> int32 array (R,): its dart in each row after the rewrite.
        deleted: int array of removed darts.
        freed: int array of surviving darts outside the match that lost a link to a removed
            dart.
    """

    old_size: int
    base: int
    created: int
    darts: dict[str, np.ndarray]
    deleted: np.ndarray
    freed: np.ndarray

    def surviving(self) -> np.ndarray:
        """The darts of the right nodes (preserved and created) and the freed darts, int64:
        the darts whose links the rewrite may have written that are alive after it."""
        return np.concatenate([*self.darts.values(), self.freed]).astype(np.int64, copy=False)


def _new_darts(plan: RulePlan, taken: Taken, base: int) -> dict[str, np.ndarray]:
    """Darts of the new nodes: match-major, node order, row order."""
    k = len(plan.new)
    if not k:
        return {}
    rows = np.arange(taken.rows, dtype=np.int64)
    s = taken.starts[:-1][taken.match_of_row]
    z = taken.sizes()[taken.match_of_row]
    offset = base + (k - 1) * s + rows
    return {name: (offset + j * z).astype(np.int32) for j, name in enumerate(plan.new)}


def _unchanged_arcs(plan: RulePlan) -> set[tuple[str, int, str]]:
    """Right arcs between preserved nodes that the left already has (no-op writes)."""
    left = {(min(x, p), i, max(x, p)) for x, p, i in plan.tree} | set(plan.left_checks)
    kept = set(plan.kept)
    return {a for a in plan.right_arcs if a in left and a[0] in kept and a[2] in kept}


def rewrite_topology(gmap: GMap, plan: RulePlan, taken: Taken) -> Rewrite:
    """Rewrite the topology of all taken matches at once (see the module docstring)."""
    alpha = gmap._alpha
    old_size = gmap._size
    n_new = len(plan.new) * taken.rows
    gmap._reserve(n_new)
    alpha, alive = gmap._alpha, gmap._alive
    base = old_size
    block = np.arange(base, base + n_new, dtype=np.int32)
    alpha[:, base:base + n_new] = block
    alive[base:base + n_new] = True
    darts = {n: taken.darts[n] for n in plan.kept}
    darts.update(_new_darts(plan, taken, base))

    deleted = (np.concatenate([taken.darts[n] for n in plan.deleted])
               if plan.deleted else np.zeros(0, dtype=np.int32))
    written: set[int] = set()  # the alphas of the links written
    freed = np.zeros(0, dtype=np.int32)
    if deleted.size:
        hits = []
        for i in range(gmap.dim + 1):
            nb = alpha[i][deleted]
            alpha[i][nb] = nb
            hits.append(nb)
        alpha[:, deleted] = deleted
        alive[deleted] = False
        nb = np.concatenate(hits)
        freed = nb[alive[nb]]

    for node in plan.kept:
        for _, a in plan.label_frees(node):
            x = darts[node]
            alpha[a][x] = x
            written.add(a)
    for node in plan.right:
        x = darts[node]
        before = plan.left_labels.get(node)
        for j, a in enumerate(plan.right_labels[node]):
            if a is None or (before is not None and before[j] == a):
                continue
            alpha[a][x] = x[taken.nbr[j]]
            written.add(a)
    same = _unchanged_arcs(plan)
    for arc in plan.right_arcs:
        if arc in same:
            continue
        x, i, y = arc
        alpha[i][darts[x]] = darts[y]
        if x != y:
            alpha[i][darts[y]] = darts[x]
        written.add(i)
    gmap._size = old_size + n_new
    gmap.rewritten(np.concatenate([*darts.values(), deleted, freed]),
                   None if n_new or deleted.size else written)
    return Rewrite(old_size, base, n_new, darts, deleted, freed)
