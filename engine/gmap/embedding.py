"""Embeddings: typed values attached to the orbits of one type.

The values of an embedding live in one numpy array indexed by cell id of its orbit type:
shape ``(cells,)`` for ``bool``/``int``/``float``, ``(cells, 3)`` for ``vec3`` and
``(cells, 3, 3)`` for ``mat3``.  All darts of an orbit share one value by construction.

After the topology changes, :meth:`Embedding.transfer` re-indexes the values: each new cell
takes the value of the old cell of its smallest dart that existed before; cells made only of
new darts take the default.  The G-map calls it lazily the first time an embedding is read
after a change, so ``sew``/``unsew`` and the rewriter keep embeddings consistent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gmrules.engine.gmap.orbits import CellIndex

__all__ = ["TYPE_SHAPES", "Embedding", "coerce_default"]

TYPE_SHAPES: dict[str, tuple[np.dtype, tuple[int, ...]]] = {
    "bool": (np.dtype(np.bool_), ()),
    "int": (np.dtype(np.int64), ()),
    "float": (np.dtype(np.float64), ()),
    "vec3": (np.dtype(np.float64), (3,)),
    "mat3": (np.dtype(np.float64), (3, 3)),
}


def coerce_default(type_: str, default: object) -> np.ndarray:
    """The default value of a type as an array of the type's item shape.

    ``None`` means zero (``False`` for bool).  A scalar default of a ``vec3`` or ``mat3``
    is broadcast (``0`` is the zero vector); ``I3``-like arrays are taken as they are.

    Raises:
        ValueError: on an unknown type or a default of the wrong shape.
    """
    if type_ not in TYPE_SHAPES:
        raise ValueError(f"unknown embedding type {type_!r}; expected one of {list(TYPE_SHAPES)}")
    dtype, shape = TYPE_SHAPES[type_]
    value = np.zeros(shape, dtype=dtype) if default is None else np.asarray(default, dtype=dtype)
    try:
        return np.broadcast_to(value, shape).copy()
    except ValueError:
        raise ValueError(
            f"default of shape {value.shape} does not fit type {type_} {shape}"
        ) from None


@dataclass
class Embedding:
    """One embedding: its declaration and its values.

    Attributes:
        name: the embedding's name (``pos``).
        type: one of ``bool int float vec3 mat3``.
        orbit: the orbit type (sorted alpha indices).
        default: array of the item shape.
        values: array (cells, *item shape) aligned with ``labels``.
        labels: the dart -> cell labels the values are aligned with.
        version: topology version of ``labels``.
    """

    name: str
    type: str
    orbit: tuple[int, ...]
    default: np.ndarray
    values: np.ndarray
    labels: np.ndarray
    version: int

    @property
    def item_shape(self) -> tuple[int, ...]:
        return TYPE_SHAPES[self.type][1]

    def blank(self, count: int) -> np.ndarray:
        """A values array of ``count`` cells filled with the default."""
        dtype = TYPE_SHAPES[self.type][0]
        out = np.empty((count, *self.item_shape), dtype=dtype)
        out[...] = self.default
        return out

    def transfer(self, index: CellIndex) -> np.ndarray:
        """Move the values onto a new cell index of the same orbit type.

        Each new cell takes the value of the old cell of its smallest surviving dart (a dart
        alive in both indexes); a split thus copies the value, a merge keeps the value of
        the old cell with the smallest dart.  Cells with no surviving dart get the default.

        Returns:
            bool array (new count,): True for cells that got the default (no old dart).
        """
        old, new = self.labels, index.labels
        if new is old:  # an index kept through the change: the same cells
            self.version = index.version
            return np.zeros(index.count, dtype=bool)
        n = min(old.shape[0], new.shape[0])
        both = np.flatnonzero((old[:n] >= 0) & (new[:n] >= 0))
        cells, first = np.unique(new[both], return_index=True)
        values = self.blank(index.count)
        values[cells] = self.values[old[both[first]]]
        fresh = np.ones(index.count, dtype=bool)
        fresh[cells] = False
        self.values, self.labels, self.version = values, index.labels, index.version
        return fresh
