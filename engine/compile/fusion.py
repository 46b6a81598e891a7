"""Loop fusion: grouping the parallel loops of consecutive kernels into as few loops as the
data dependencies allow.

Each kernel of a step is a few parallel loops (:class:`Phase`): its rows, then the gathers
of contributions into shared cells, then buffered ``=`` writes.  A step of several rules is
then many loops, each a pass over memory and a thread hand-off.  :func:`schedule` groups
them:

- a loop may move before an earlier one when the two are **independent**: no resource (an
  embedding, or a kernel's private mask and buffers) is written by one and used by the other;
- two loops over the same **domain** (the cells of one orbit type, in cell-id order) run as
  one loop, body after body for each index ``i``, when every resource one writes and the
  other uses is used by both only at index ``i`` (**local** use).  Then, for each cell, the
  bodies run in their original order, and no other index sees what they wrote.

Both preserve every dependency of the original order, and each body computes exactly what
it did, so a fused step gives bit for bit the results of the loops run one after the other.
A row reading back what it wrote earlier in its rule (``v.vel = ...`` then ``v.vel``) is no
resource access: the IR holds that value in a let of the body
(:mod:`gmrules.rules.own_cells`), so it adds no dependency.
A typical mass-spring step (``force = ...``, several spring rules summing into ``force``,
viscosity, the integrator) becomes one loop per spring rule's rows and one loop over the
vertices doing everything else, which is the shape of a hand-written two-pass kernel.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Access", "Phase", "Resource", "conflict", "fusable", "schedule", "touch"]

Resource = tuple[Any, ...]
"""What a loop reads or writes: ``("emb", name)`` for an embedding, ``("own", ...)`` for a
kernel's private array (guard mask, contribution or ``=`` buffer)."""


@dataclass(frozen=True)
class Access:
    """How a loop uses one resource: read, written, and whether every use is at the loop's
    own index ``i`` (local: the resource is indexed by the loop's domain)."""

    read: bool = False
    write: bool = False
    local: bool = True


def touch(access: dict[Resource, Access], res: Resource, read: bool = False,
          write: bool = False, local: bool = True) -> None:
    """Record one use of ``res`` in ``access`` (uses accumulate; one non-local use makes the
    resource non-local)."""
    a = access.get(res, Access())
    access[res] = Access(a.read or read, a.write or write, a.local and local)


@dataclass(frozen=True)
class Phase:
    """One parallel loop of generated code.

    Attributes:
        kind: ``rows`` (a rule's rows), ``combine`` (contributions gathered per target cell),
            ``flush`` (buffered ``=`` writes) or ``integrate``.
        domain: the orbit type whose cells the loop index ``i`` runs over (cell-id order).
        bound: the loop's trip count, an expression of the generated function's arguments.
        lines: the loop body, indented for a loop one level inside a function.
        counter: the local counting the NaN/±Inf values the body writes, or None.
        access: resource -> how the body uses it.
    """

    kind: str
    domain: tuple[int, ...]
    bound: str
    lines: tuple[str, ...]
    counter: str | None
    access: dict[Resource, Access] = field(compare=False)


def conflict(p: Phase, q: Phase) -> bool:
    """Whether ``p`` and ``q`` must keep their order: a resource one writes, the other uses."""
    return any(a.write or q.access[r].write for r, a in p.access.items() if r in q.access)


def fusable(p: Phase, q: Phase) -> bool:
    """Whether ``q`` may run in ``p``'s loop, right after ``p``'s body at each index."""
    if p.domain != q.domain:
        return False
    for r, a in p.access.items():
        b = q.access.get(r)
        if b is not None and (a.write or b.write) and not (a.local and b.local):
            return False
    return True


def schedule(phases: Sequence[Phase]) -> list[list[int]]:
    """Group phases into loops.

    Each phase, in order, joins the earliest loop it may: one it is independent of all
    loops after and fusable with every phase of; otherwise it starts a new loop placed just
    after the last loop it depends on.

    Args:
        phases: the loops in their original order.

    Returns:
        loops in execution order, each the indices of its phases in body order.
    """
    groups: list[list[int]] = []
    for qi, q in enumerate(phases):
        first = len(groups)
        while first > 0 and not any(conflict(phases[p], q) for p in groups[first - 1]):
            first -= 1
        target = None
        for k in range(max(first - 1, 0), len(groups)):
            if all(fusable(phases[p], q) for p in groups[k]):
                target = k
                break
        if target is None:
            groups.insert(first, [qi])
        else:
            groups[target].append(qi)
    return groups
