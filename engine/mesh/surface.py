"""What a picture of a mesh shows: its faces (the boundary faces of volumes), its lines, and
the value of a field on each of them.

:func:`surface_of` turns a meshio mesh (a frame read back) into a :class:`Surface`: the
polygons of a 2D mesh, the faces of a 3D mesh that belong to one volume only, the segments
of a 1D mesh, and the surface's open edges (edges of one face only: the outline of a cloth
and its tears).  :func:`field_on` gives one value per polygon and per segment: the mean of a
point field over the corners (the norm of a vector field), or the value of a cell field on
the cell the polygon comes from.  Everything is vectorised (no loop over cells).
"""

from __future__ import annotations

from dataclasses import dataclass

import meshio
import numpy as np
from gmrules.engine.errors import MeshError

__all__ = ["Surface", "boundary_faces", "field_names", "field_on", "open_edges", "surface_of"]

_CELL_FACES: dict[str, tuple[tuple[int, ...], ...]] = {
    # VTK vertex order; each face outward for a positively oriented cell (VTK's tables)
    "tetra": ((0, 2, 1), (0, 1, 3), (1, 2, 3), (2, 0, 3)),
    "pyramid": ((0, 3, 2, 1), (0, 1, 4), (1, 2, 4), (2, 3, 4), (3, 0, 4)),
    "wedge": ((0, 1, 2), (3, 5, 4), (0, 3, 4, 1), (1, 4, 5, 2), (2, 5, 3, 0)),
    "hexahedron": ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6),
                   (3, 0, 4, 7)),
}
_FACE_TYPES = ("triangle", "quad", "polygon")


@dataclass
class Surface:
    """The drawable part of a mesh.

    Attributes:
        points: vertex positions (P, 3), m.
        faces: polygons (F, K) of vertex ids, padded to the largest K by repeating each
            polygon's last vertex.
        sizes: number of corners of each polygon (F,).
        face_cells: the cell each polygon comes from (F,), numbered across the mesh's cell
            blocks in order (the index of cell data concatenated over the blocks).
        lines: segments (L, 2) of vertex ids (a 1D mesh).
        line_cells: the cell of each segment (L,).
        edges: open edges (E, 2) of the polygons: edges of one polygon only.
    """

    points: np.ndarray
    faces: np.ndarray
    sizes: np.ndarray
    face_cells: np.ndarray
    lines: np.ndarray
    line_cells: np.ndarray
    edges: np.ndarray

    @property
    def empty(self) -> bool:
        """Whether there is nothing to draw."""
        return not (len(self.faces) or len(self.lines))


def boundary_faces(cells: np.ndarray, cell_type: str) -> tuple[np.ndarray, np.ndarray]:
    """The faces of volumes that belong to one volume only.

    Args:
        cells: vertex ids (C, k) of volumes of ``cell_type`` (VTK vertex order).
        cell_type: ``tetra``, ``pyramid``, ``wedge`` or ``hexahedron``.

    Returns:
        ``(faces, owner)``: the boundary faces, (F, 4), triangles padded by repeating their
        last vertex, and the row of ``cells`` each comes from (F,).
    """
    faces, owner = _all_faces(cells, cell_type)
    keep = _unique_once(_sorted_real(faces, _face_sizes(faces)))
    return faces[keep], owner[keep]


def _all_faces(cells: np.ndarray, cell_type: str) -> tuple[np.ndarray, np.ndarray]:
    cells = np.asarray(cells, dtype=np.int64)
    table = _CELL_FACES[cell_type]
    padded = [f + (f[-1],) * (4 - len(f)) for f in table]  # (n_faces, 4)
    faces = cells[:, np.array(padded)].reshape(-1, 4)  # (C * n_faces, 4)
    owner = np.repeat(np.arange(len(cells)), len(table))
    return faces, owner


def _unique_once(rows: np.ndarray) -> np.ndarray:
    """Mask of the rows whose sorted vertex set appears once among ``rows`` (R, k)."""
    if not len(rows):
        return np.zeros(0, dtype=bool)
    key = np.sort(rows, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return counts[inverse.ravel()] == 1


def open_edges(faces: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """The edges (E, 2) that belong to one polygon only of ``faces`` (F, K), padded
    polygons of ``sizes`` (F,) corners."""
    if not len(faces):
        return np.zeros((0, 2), dtype=np.int64)
    k = faces.shape[1]
    nxt = (np.arange(k)[None, :] + 1) % sizes[:, None]  # (F, K): each corner's successor
    real = np.arange(k)[None, :] < sizes[:, None]
    a = faces[real]
    b = np.take_along_axis(faces, nxt, axis=1)[real]
    edges = np.stack([a, b], axis=1)
    return edges[_unique_once(edges)]


def surface_of(mesh: meshio.Mesh) -> Surface:
    """The :class:`Surface` of a mesh of lines, polygons or volumes.

    Raises:
        MeshError: ``"unsupported"`` for a cell type other than line, triangle, quad,
            polygon, tetra, pyramid, wedge, hexahedron (vertex cells are skipped).
    """
    faces, sizes, fcells, lines, lcells = [], [], [], [], []
    start = 0
    for block in mesh.cells:
        data = np.asarray(block.data, dtype=np.int64)
        ids = start + np.arange(len(data))
        start += len(data)
        if block.type == "line":
            lines.append(data[:, :2])
            lcells.append(ids)
        elif block.type in _FACE_TYPES:
            faces.append(data)
            sizes.append(np.full(len(data), data.shape[1]))
            fcells.append(ids)
        elif block.type in _CELL_FACES:
            f, owner = _all_faces(data, block.type)
            faces.append(f)
            sizes.append(_face_sizes(f))
            fcells.append(ids[owner])
        elif block.type != "vertex":
            raise MeshError(f"cannot draw cells of type {block.type!r} (lines, triangles, "
                            "quads, polygons, tetrahedra, pyramids, wedges and hexahedra "
                            "can be drawn)", reason="unsupported")
    points = np.asarray(mesh.points, dtype=np.float64)
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    f, s, c = _pad(faces), _cat(sizes), _cat(fcells)
    if any(b.type in _CELL_FACES for b in mesh.cells):  # volumes: keep the outer faces
        keep = _unique_once(_sorted_real(f, s))
        f, s, c = f[keep], s[keep], c[keep]
    lines_arr = np.concatenate(lines) if lines else np.zeros((0, 2), dtype=np.int64)
    return Surface(points, f, s, c, lines_arr, _cat(lcells), open_edges(f, s))


def _face_sizes(faces: np.ndarray) -> np.ndarray:
    """Corners (F,) of the faces (F, 4) of volumes: a triangle repeats its last vertex."""
    return np.where(faces[:, 2] == faces[:, 3], 3, 4)


def _sorted_real(faces: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Rows that compare equal exactly when two padded polygons have the same corners."""
    key = faces.copy()
    key[np.arange(faces.shape[1])[None, :] >= sizes[:, None]] = -1
    return np.sort(key, axis=1)


def _pad(blocks: list[np.ndarray]) -> np.ndarray:
    if not blocks:
        return np.zeros((0, 3), dtype=np.int64)
    k = max(b.shape[1] for b in blocks)
    return np.concatenate([np.concatenate([b, np.repeat(b[:, -1:], k - b.shape[1], axis=1)],
                                          axis=1) for b in blocks])


def _cat(blocks: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(blocks) if blocks else np.zeros(0, dtype=np.int64)


def field_names(mesh: meshio.Mesh) -> list[str]:
    """The fields a picture can be coloured by: point data, then cell data."""
    return [*mesh.point_data, *(n for n in mesh.cell_data if n not in mesh.point_data)]


def field_on(mesh: meshio.Mesh, surface: Surface, name: str) -> tuple[np.ndarray, np.ndarray]:
    """One value of field ``name`` per polygon (F,) and per segment (L,).

    A vector (or matrix) field gives its Euclidean norm; a point field the mean over the
    corners, a cell field the value of the polygon's (segment's) cell.

    Raises:
        MeshError: ``"spec"`` when the mesh has no such field.
    """
    if name in mesh.point_data:
        v = _scalar(mesh.point_data[name])
        return _corner_mean(v, surface.faces, surface.sizes), v[surface.lines].mean(axis=1) \
            if len(surface.lines) else np.zeros(0)
    if name in mesh.cell_data:
        v = _scalar(np.concatenate([np.asarray(b).reshape(len(b), -1)
                                    for b in mesh.cell_data[name]]))
        return v[surface.face_cells], v[surface.line_cells]
    raise MeshError(f"no field {name!r} to colour by (fields: "
                    f"{', '.join(field_names(mesh)) or 'none'})", reason="spec")


def _scalar(values: np.ndarray) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    return np.linalg.norm(v.reshape(len(v), -1), axis=1) if v.ndim > 1 and v.shape[1] > 1 \
        else v.reshape(len(v))


def _corner_mean(v: np.ndarray, faces: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    if not len(faces):
        return np.zeros(0)
    real = np.arange(faces.shape[1])[None, :] < sizes[:, None]
    return (v[faces] * real).sum(axis=1) / sizes
