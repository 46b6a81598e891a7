"""A G-map from a generator spec or a mesh file: what every command that takes a mesh calls."""

from __future__ import annotations

import os

from gmrules.engine.gmap import GMap, MemoryBudget
from gmrules.engine.mesh.build import read_mesh
from gmrules.engine.mesh.generators import from_spec, is_spec
from gmrules.engine.mesh.jba import is_jba, read_jba

__all__ = ["load_mesh"]


def load_mesh(source: str | os.PathLike, budget: MemoryBudget | None = None) -> GMap:
    """A G-map from a generator spec (``"box:10x4x4:tet"``) or a mesh file: a Jerboa
    ``.jba`` G-map (:func:`~gmrules.engine.mesh.jba.read_jba`) or any file meshio reads.

    Args:
        source: the spec or the path.
        budget: the memory limit of the mesh and of later rewrites on it (``None``: the
            available memory; see :mod:`gmrules.engine.gmap.budget`).

    Raises:
        MeshError: ``"spec"`` for a malformed spec, ``"io"`` for a missing or unreadable
            file, ``"format"`` for a corrupt JBA file, or the errors of :func:`build_gmap`.
        MemoryBudgetError: the G-map would not fit (checked before allocating it).
    """
    text = os.fspath(source)
    if is_spec(text) and not os.path.exists(text):
        return from_spec(text, budget)
    if is_jba(text):
        return read_jba(text, budget)
    return read_mesh(text, budget)
