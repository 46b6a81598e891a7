"""The G-map room: darts and involutions, orbits and cell indexes, embeddings, validity.

Nothing here knows meshes, rules or time steps; every other room builds on it.

Example:
    >>> from gmrules.engine.gmap import GMap
    >>> g = GMap(2)
    >>> g.link_alpha(*g.add_darts(2), 0)
    >>> g.is_valid()
    True
"""

from gmrules.engine.gmap.budget import MemoryBudget
from gmrules.engine.gmap.embedding import TYPE_SHAPES, Embedding, coerce_default
from gmrules.engine.gmap.gmap import CELL_ORBITS, GMap
from gmrules.engine.gmap.orbits import CellIndex, compute_cell_index, normalize_orbit
from gmrules.engine.gmap.validity import first_violation

__all__ = ["CELL_ORBITS", "TYPE_SHAPES", "CellIndex", "Embedding", "GMap", "MemoryBudget",
           "coerce_default",
           "compute_cell_index", "first_violation", "normalize_orbit"]
