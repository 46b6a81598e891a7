"""Warnings about what building a G-map changed in a mesh: split vertices, dropped cells.

Both go through :mod:`warnings` as :class:`~gmrules.engine.errors.MeshWarning` (the CLI
prints them as ``gmrules: warning: ...``; library callers filter or record them).

- A **non-manifold vertex** (a bowtie: cells that meet only at a point, or in 3D only at an
  edge or a point) cannot be one vertex cell of a G-map: the G-map has one vertex per fan of
  cells around the point.  The mesh is accepted and the points are named.
- **Lower-dimensional cells** (the boundary lines or triangles that gmsh writes beside the
  tets, vertex cells) are not part of the G-map, whose dimension is that of the highest
  cells.  They are dropped, and the warning lists them by type with their cell indices.
"""

from __future__ import annotations

import warnings

import numpy as np
from gmrules.engine.errors import MeshWarning

__all__ = ["warn_dropped", "warn_split_vertices"]

_SHOW = 8  # items named in a message


def _ids(ids: np.ndarray) -> str:
    head = ", ".join(str(int(x)) for x in ids[:_SHOW])
    return head + (f", ... ({ids.size} in all)" if ids.size > _SHOW else "")


def warn_split_vertices(vertex_point: np.ndarray, n_points: int, dim: int) -> None:
    """Warn when a mesh point became several vertex cells.

    Args:
        vertex_point: int64 (V,), the mesh point of each vertex cell of the G-map.
        n_points: number of mesh points (N).
        dim: the G-map's dimension.
    """
    fans = np.bincount(vertex_point, minlength=n_points)
    points = np.flatnonzero(fans > 1)
    if not points.size:
        return
    cells = "faces" if dim == 2 else "volumes"
    warnings.warn(MeshWarning(
        f"non-manifold vertex: mesh point(s) {_ids(points)} join {cells} that meet only "
        f"there (a bowtie); each such point is split into one G-map vertex per fan of "
        f"{cells} ({int(fans[points].sum())} vertices for {points.size} point(s)); merge or "
        f"separate the {cells} in the mesh if that is not what you want",
        reason="non-manifold-vertex", items=points), stacklevel=4)


def warn_dropped(dropped: list[tuple[str, np.ndarray]], dim: int) -> None:
    """Warn about the cell blocks below the mesh's dimension that were ignored.

    Args:
        dropped: (cell type, global cell indices int64 (C,)) per ignored block.
        dim: the dimension kept.
    """
    if not dropped:
        return
    by_type: dict[str, list[np.ndarray]] = {}
    for cell_type, ids in dropped:
        by_type.setdefault(cell_type, []).append(ids)
    parts = []
    for cell_type, chunks in by_type.items():
        ids = np.concatenate(chunks)
        parts.append(f"{ids.size} {cell_type} (cells {_ids(ids)})")
    items = np.concatenate([ids for _, ids in dropped])
    warnings.warn(MeshWarning(
        f"the mesh mixes dimensions: its {dim}D cells make the {dim}-G-map and its "
        f"lower-dimensional cells are dropped: {'; '.join(parts)}",
        reason="dropped", items=items), stacklevel=4)
