"""Where an output file holds an embedding of each orbit (``run ... write NAME``).

Every embedding can be written.  An output is a mesh of points and cells (ParaView, meshio),
so each orbit type is placed on the smallest mesh entity its cells lie in:

- ``"point"``: the vertex orbit, and the orbits inside a vertex (``<a1>``, ``<a2>``,
  ``<a1,a3>``...: the corners of a vertex in each face or volume) are point data; a vertex
  holds the mean of its corners' values, weighted by darts.
- ``"cell"``: the top cell (an edge in a 1-G-map, a face in 2, a volume in 3) is cell data;
  every other orbit not inside a vertex or an edge (faces of a 3-G-map, ``<a0,a1>``,
  components...) is written as cell data too, each top cell holding the dart-weighted mean
  of the values its darts see (the value itself when the orbit holds whole top cells, like a
  component).
- ``"edge"``: the edge orbit and the orbits inside an edge (``<a0>``, the half-edges of a
  face side, ``<a0,a2>``, ``<a0,a3>``...) are cell data of an extra ``line`` block, one line
  per edge, holding the mean of the edge's values weighted by darts (an ``<a0>`` value seen
  from both faces of an interior edge is averaged over the two sides).  The other blocks hold
  NaN for edge data, and the line block holds NaN for face or volume data: in ParaView the
  lines take the colour of an edge field and the faces the NaN colour.

An edge field is a line block rather than an average over faces because a tear, a crease
or a spring lives on an edge: averaged over the faces beside it, the strain of the edge
that breaks is mixed with that of the edges that do not.
"""

from __future__ import annotations

__all__ = ["PLACES", "output_place"]

PLACES = ("point", "cell", "edge")
"""The places of :func:`output_place`."""


def _cell(i: int, dim: int) -> frozenset[int]:
    return frozenset(a for a in range(dim + 1) if a != i)


def output_place(orbit: tuple[int, ...], dim: int) -> str:
    """Where an output holds an embedding on ``orbit`` (alpha indices) in an n-G-map.

    Returns:
        ``"point"``, ``"cell"`` or ``"edge"`` (see the module docstring).
    """
    o = frozenset(orbit)
    if o == _cell(dim, dim):
        return "cell"
    if o <= _cell(0, dim):
        return "point"
    if dim >= 2 and o <= _cell(1, dim):
        return "edge"
    return "cell"
