"""What the earlier statements of a row wrote: own-cell values and reduction targets.

An attribute rule's statements run in order for each row ("centred" access, as in Liszt and
Ebb):

- a plain ``x.p.e = value`` writes a cell the row owns (the checker allows ``=`` only there);
  a later statement of the same rule that reads **that cell** reads ``value``;
- every other read sees the state before the rule, and reductions (``+= -= min= max=``) land
  after it, so results never depend on the order of the rows.

"That cell", precisely: a read ``x.q.e`` of the same embedding ``e`` whose dart path ``q``,
less its trailing alphas that lie in ``e``'s own orbit (they never leave the cell), is the
write's path ``p`` less its own such alphas.  In a rule on ``v: vertex`` of a 2-G-map,
``v.vel`` and ``v.a1.vel`` are the row's own vertex after ``v.vel = ...``; ``v.a0.vel`` is a
read through navigation and sees the state before the rule, even on rows where it happens to
land in the row's own cell.  A reduction over an orbit (``sum(v.<a1,a2>.vel)``) also sees the
state before the rule.

:class:`OwnCells` records the writes of the statements elaborated so far; the checker
(:mod:`gmrules.rules.types`) asks it at each embedding read.  A read of a written own cell
lowers to a :class:`~gmrules.rules.ir.LetRef` of the written value, so both back ends and the
fused loops compute it with the lets, in statement order, and never read the array back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gmrules.rules import ir

__all__ = ["OwnCells", "cell_path"]


def cell_path(path: ir.Path, orbit: tuple[int, ...]) -> ir.Path:
    """``path`` less its trailing alphas in ``orbit``: the same cell of that orbit type.

    >>> cell_path(ir.Path("v", (0, 1, 2)), (1, 2))
    Path(root='v', alphas=(0,))
    """
    alphas = path.alphas
    while alphas and alphas[-1] in orbit:
        alphas = alphas[:-1]
    return ir.Path(path.root, alphas)


@dataclass
class OwnCells:
    """The ``=`` writes and reduction targets of the statements elaborated so far.

    Attributes:
        values: (cell path, embedding) -> the written value, of the embedding's type.
        lets: (cell path, embedding) -> the index of the let that holds it, once read.
        reduced: embedding -> line of the first statement reducing into it.
    """

    values: dict[tuple[ir.Path, str], ir.Node] = field(default_factory=dict)
    lets: dict[tuple[ir.Path, str], int] = field(default_factory=dict)
    reduced: dict[str, int] = field(default_factory=dict)

    def assigned(self, path: ir.Path, emb: str, orbit: tuple[int, ...], type_: str,
                 value: ir.Node) -> None:
        """Record ``path.emb = value`` (``emb`` of ``type_`` on ``orbit``); an int value
        into a float embedding is promoted, as the store promotes it."""
        if value.type != type_:
            value = ir.Call(type_, "float", (value,), 0)
        self.values[(cell_path(path, orbit), emb)] = value

    def reduced_into(self, emb: str, line: int) -> None:
        """Record a reduction (``+= -= min= max=``) into ``emb`` by a statement at ``line``."""
        self.reduced.setdefault(emb, line)

    def read(self, path: ir.Path, emb: str, orbit: tuple[int, ...], type_: str,
             lets: list[ir.Node]) -> ir.LetRef | None:
        """The written value of the cell ``path.emb`` (``emb`` of ``type_`` on ``orbit``)
        as a let, added to ``lets`` on its first read; None when no earlier statement wrote
        that cell with ``=`` (the read sees the state before the rule)."""
        key = (cell_path(path, orbit), emb)
        value = self.values.get(key)
        if value is None:
            return None
        if key not in self.lets:
            lets.append(value)
            self.lets[key] = len(lets) - 1
        return ir.LetRef(type_, self.lets[key])
