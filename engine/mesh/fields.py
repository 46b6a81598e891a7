"""What an output holds of a G-map: each embedding's values on points, cells or edges, and
the stable ids of points and cells.

**Places.** :func:`gmrules.rules.outputs.output_place` says where an embedding of each orbit
goes (points, top cells, or the cells of an extra ``line`` block of edges); :func:`placed`
gives its values there: the values themselves when the orbit is the place's cell, else the
dart-weighted mean over each place cell of the values its darts see.

**Stable ids.** The mesh builder gives every vertex ``point_id`` (the input point it is)
and every top cell ``cell_id`` (the input cell it is), int embeddings with default -1.  A
rewrite carries them like any embedding: a split copies the id to both parts, a cell made of
new darts gets -1.  :func:`settle_ids` then keeps the id on the part with the smallest dart
and numbers the others after the largest id, and writes them back, so that a point keeps
its id in every later frame.  Outputs are written in id order: while the topology has not
changed, points and cells are in the input mesh's order.
"""

from __future__ import annotations

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.rules.outputs import output_place

__all__ = ["CELL_ID", "POINT_ID", "TOP_CELL", "id_order", "place_orbit", "placed", "settle_ids"]

POINT_ID = "point_id"
"""The int vertex embedding of the input point of each vertex (:func:`settle_ids`)."""
CELL_ID = "cell_id"
"""The int top-cell embedding of the input cell of each top cell."""
TOP_CELL = {1: "edge", 2: "face", 3: "volume"}
"""The top cell of an n-G-map."""

_TARGET = {"point": "vertex", "edge": "edge"}


def place_orbit(g: GMap, place: str) -> tuple[int, ...]:
    """The orbit type of a place's cells (``"point"``: vertex, ``"cell"``: the top cell)."""
    return g.orbit_type(_TARGET.get(place, TOP_CELL[g.dim]))


def placed(g: GMap, name: str) -> tuple[str, np.ndarray]:
    """An embedding's place and its values there.

    Returns:
        (place, values): ``values`` is (cells of the place, *item shape) in the place's cell
        id order; the embedding's own dtype when its orbit is the place's cell, else float64
        means weighted by darts (a bool gives the fraction of darts that see True).
    """
    emb = g.embedding(name)
    place = output_place(emb.orbit, g.dim)
    target = place_orbit(g, place)
    if emb.orbit == target:
        return place, emb.values
    index = g.cell_index(target)
    ds = g.darts().astype(np.int64)
    cell = index.labels[ds].astype(np.int64)
    vals = np.asarray(emb.values[emb.labels[ds]], dtype=np.float64).reshape(ds.size, -1)
    sums = np.zeros((index.count, vals.shape[1]))
    for c in range(vals.shape[1]):  # components (1, 3 or 9), each summed at once
        sums[:, c] = np.bincount(cell, weights=vals[:, c], minlength=index.count)
    mean = sums / np.maximum(index.sizes(), 1)[:, None]
    return place, mean.reshape(index.count, *emb.item_shape)


def settle_ids(g: GMap) -> None:
    """Give a fresh id to every vertex (top cell) whose ``point_id`` (``cell_id``) is -1 or
    shared with a cell of a smaller dart, numbered from the largest id + 1, in cell order.

    A G-map without these embeddings is left as it is.
    """
    for name in (POINT_ID, CELL_ID):
        if name not in g.embeddings:
            continue
        ids = g.values(name)
        if _distinct(ids):
            continue
        fresh = ids < 0
        _, first = np.unique(ids, return_index=True)
        shared = np.ones(ids.size, dtype=bool)
        shared[first] = False
        bad = fresh | shared
        ids = ids.copy()
        start = int(ids.max(initial=-1)) + 1
        ids[bad] = start + np.arange(int(bad.sum()), dtype=ids.dtype)
        g.set_values(name, ids)


def _distinct(ids: np.ndarray) -> bool:
    """Whether the ids are >= 0 and distinct: O(cells) by counting while they are dense
    (every frame but those after a rewrite), else by sorting."""
    if ids.size == 0:
        return True
    if ids.min() < 0:
        return False
    if ids.max() < 4 * ids.size:
        return int(np.bincount(ids).max()) == 1
    return np.unique(ids).size == ids.size


def id_order(g: GMap, name: str) -> np.ndarray | None:
    """The cells of ``name``'s orbit in id order (int64 (cells,)), None without ids."""
    if name not in g.embeddings:
        return None
    return np.argsort(g.values(name), kind="stable")
