"""A G-map from a generator spec or a mesh file: what every command that takes a mesh calls."""

from __future__ import annotations

import os

from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.build import read_mesh
from gmrules.engine.mesh.generators import from_spec, is_spec

__all__ = ["load_mesh"]


def load_mesh(source: str | os.PathLike) -> GMap:
    """A G-map from a generator spec (``"box:10x4x4:tet"``) or a mesh file.

    Raises:
        MeshError: ``"spec"`` for a malformed spec, ``"io"`` for a missing or unreadable
            file, or the errors of :func:`build_gmap`.
    """
    text = os.fspath(source)
    if is_spec(text) and not os.path.exists(text):
        return from_spec(text)
    return read_mesh(text)
