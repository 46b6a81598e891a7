"""Meshes (meshio or plain arrays) into G-maps, vectorised.

Every cell of a mesh becomes a block of consecutive darts laid out by a **template** of its
type: a face with k vertices gets 2k darts, dart ``2j`` at corner ``v_j`` on edge
``(v_j, v_j+1)`` and dart ``2j+1`` at ``v_j+1`` on the same edge; a volume is the list of its
faces (meshio / VTK vertex orders, faces listed with outward normals) and gets the darts of
every face, one after the other.  The alphas inside a cell (α0, α1, and α2 in a volume) are
the same for every cell of a type, so they are written by index arithmetic from the template.

Cells are glued along their **facets** (the edges of a face in 2D, the faces of a volume in
3D) by the last alpha: facets are matched on their sorted vertex tuples (one ``lexsort`` over
packed int64 keys), and inside a matched pair each dart finds its mate by the rank of its
vertex and of the other vertex of its edge in the sorted tuple (a 16-slot table per facet,
no sort over darts).  A facet in one cell stays free (boundary); a facet in more than two
cells is rejected as non-manifold.

The only Python loops run over cell types and over the darts or facets of one template.

Orientation: a G-map has none, so cells with a negative volume (inverted tetrahedra, or a
hexahedron listed upside down) are accepted as they are; their indices are listed in
:attr:`MeshBuild.inverted`, and :func:`gmrules.engine.mesh.write.to_meshio` writes every
volume with a positive orientation.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np
from gmrules.engine.errors import MeshError
from gmrules.engine.gmap import GMap, MemoryBudget
from gmrules.engine.gmap.budget import mesh_bytes_per_dart
from gmrules.engine.mesh.fields import CELL_ID, POINT_ID, TOP_CELL
from gmrules.engine.mesh.notices import warn_dropped, warn_split_vertices

if TYPE_CHECKING:
    import meshio

__all__ = [
    "FACE_TEMPLATES",
    "MeshBuild",
    "Template",
    "build_gmap",
    "check_mesh_size",
    "from_cells",
    "from_meshio",
    "read_mesh",
    "template",
]

#: The faces of each volume type in meshio's vertex order, each with an outward normal
#: (right-hand rule) for a volume of positive orientation.  meshio follows VTK except for
#: the wedge, whose (0, 1, 2) triangle has its normal towards (3, 4, 5), as in gmsh.
FACE_TEMPLATES: dict[str, tuple[tuple[int, ...], ...]] = {
    "tetra": ((0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2)),
    "pyramid": ((0, 3, 2, 1), (0, 1, 4), (1, 2, 4), (2, 3, 4), (3, 0, 4)),
    "wedge": ((0, 2, 1), (3, 4, 5), (0, 1, 4, 3), (1, 2, 5, 4), (2, 0, 3, 5)),
    "hexahedron": ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6),
                   (3, 0, 4, 7)),
}
VERTS_PER_CELL = {"line": 2, "triangle": 3, "quad": 4, "tetra": 4, "pyramid": 5, "wedge": 6,
                  "hexahedron": 8}
CELL_DIM = {"line": 1, "triangle": 2, "quad": 2, "polygon": 2, "tetra": 3, "pyramid": 3,
            "wedge": 3, "hexahedron": 3}
#: relative tolerance under which a cell's length, area or volume counts as zero
_ZERO_TOL = 1e-10

CellsLike = Mapping[str, np.ndarray] | Iterable[tuple[str, np.ndarray]] | Iterable[Any]
"""Cells: ``{type: array}``, ``(type, array)`` pairs, or blocks with ``.type`` and ``.data``
(meshio's ``CellBlock``, :class:`gmrules.engine.mesh.write.Block`)."""


@dataclass(frozen=True)
class Template:
    """The darts of one cell type, laid out face after face.

    Attributes:
        n_darts: darts per cell (D).
        vertex: int64 (D,), local vertex (column of the cell array) of each dart.
        other: int64 (D,), local vertex at the other end of the dart's edge.
        alphas: int64 (dim, D), α0..α(dim-1) inside the cell, as local dart numbers.
        facets: local vertices of each facet (edges in 2D, faces in 3D).
        facet_darts: int64 (F, w), the local darts of each facet, padded with -1.
        facet_vpos: int64 (F, w), position in the facet of each of those darts' vertex.
        facet_opos: int64 (F, w), position in the facet of their edge's other vertex.
    """

    n_darts: int
    vertex: np.ndarray
    other: np.ndarray
    alphas: np.ndarray
    facets: tuple[tuple[int, ...], ...]
    facet_darts: np.ndarray
    facet_vpos: np.ndarray
    facet_opos: np.ndarray


def _face_darts(faces: tuple[tuple[int, ...], ...]):
    """Vertex, other vertex, α0 and α1 of the darts of a list of faces (template loop)."""
    n = 2 * sum(len(f) for f in faces)
    vertex, other = np.zeros(n, np.int64), np.zeros(n, np.int64)
    a0, a1 = np.arange(n), np.arange(n)
    starts, off = [], 0
    for f in faces:
        k = len(f)
        starts.append(off)
        for j in range(k):
            d0, d1, nxt = off + 2 * j, off + 2 * j + 1, off + 2 * ((j + 1) % k)
            vertex[d0], other[d0] = f[j], f[(j + 1) % k]
            vertex[d1], other[d1] = f[(j + 1) % k], f[j]
            a0[d0], a0[d1] = d1, d0
            a1[d1], a1[nxt] = nxt, d1
        off += 2 * k
    return vertex, other, a0, a1, starts


def _pad(rows: list[list[int]], width: int) -> np.ndarray:
    out = np.full((len(rows), width), -1, dtype=np.int64)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


@cache
def template(cell_type: str, k: int = 0) -> Template:
    """The dart template of a cell type (``k`` = vertex count, for ``"polygon"``)."""
    if cell_type in FACE_TEMPLATES:
        faces = FACE_TEMPLATES[cell_type]
    elif cell_type == "line":
        faces = ()
    else:
        k = k or VERTS_PER_CELL[cell_type]
        faces = (tuple(range(k)),)
    if cell_type == "line":
        return Template(2, np.array([0, 1]), np.array([1, 0]), np.array([[1, 0]]), ((0, 1),),
                        np.array([[0, 1]]), np.array([[0, 1]]), np.array([[1, 0]]))
    vertex, other, a0, a1, starts = _face_darts(faces)
    n = vertex.size
    if cell_type in FACE_TEMPLATES:  # α2 inside the volume: same edge, same vertex
        a2 = np.arange(n)
        for d in range(n):
            mate = np.flatnonzero((vertex == vertex[d]) & (other == other[d]))
            a2[d] = mate[mate != d][0]
        alphas = np.stack([a0, a1, a2])
        facet_darts = [list(range(s, s + 2 * len(f))) for s, f in zip(starts, faces,
                                                                        strict=True)]
        facets = faces
    else:  # a face: its facets are its edges
        alphas = np.stack([a0, a1])
        facet_darts = [[2 * j, 2 * j + 1] for j in range(k)]
        facets = tuple((j, (j + 1) % k) for j in range(k))
    width = max(len(r) for r in facet_darts)
    fd = _pad(facet_darts, width)
    vpos = [[facets[f].index(int(vertex[d])) for d in row] for f, row in enumerate(facet_darts)]
    opos = [[facets[f].index(int(other[d])) for d in row] for f, row in enumerate(facet_darts)]
    return Template(n, vertex, other, alphas, facets, fd, _pad(vpos, width), _pad(opos, width))


@dataclass
class MeshBuild:
    """A G-map built from a mesh, with the maps back to the mesh.

    Attributes:
        gmap: the G-map, with ``pos : vec3 on vertex``.
        dart_point: int64 (darts,), the mesh point each dart sits at.
        vertex_point: int64 (vertices,), the mesh point of each vertex cell (points no cell
            uses are dropped, so this maps G-map vertices back to mesh points).
        cell_dart: int64 (cells,), the first dart of each top-dimension cell, in the order of
            the cell blocks.
        cell_ids: int64 (cells,), the index of each of those cells in the mesh's global
            numbering (all blocks, ignored ones included, one after the other).
        inverted: global indices of the volumes with a negative orientation (3D only).
    """

    gmap: GMap
    dart_point: np.ndarray
    vertex_point: np.ndarray
    cell_dart: np.ndarray
    cell_ids: np.ndarray
    inverted: np.ndarray


@dataclass
class _Block:
    type: str
    cells: np.ndarray  # (C, k) int64
    offset: int  # global index of the first cell
    tpl: Template | None = None
    base: int = 0  # first dart


# ------------------------------------------------------------------------ input checks


def _normalize_blocks(cells: CellsLike) -> list[tuple[str, np.ndarray]]:
    if isinstance(cells, Mapping):
        items = list(cells.items())
    else:
        items = [(c.type, c.data) if hasattr(c, "type") and hasattr(c, "data") else tuple(c)
                 for c in cells]
    return [(str(t), np.asarray(d)) for t, d in items]


def _select_blocks(items: list[tuple[str, np.ndarray]]
                   ) -> tuple[int, list[_Block], list[tuple[str, np.ndarray]]]:
    """The blocks of the highest dimension, checked; returns (dim, blocks, dropped), dropped
    being (type, global cell indices) of each lower-dimensional block."""
    dims = []
    offset = 0
    annotated = []
    for t, data in items:
        n = data.shape[0] if data.ndim else 0
        dim = CELL_DIM[t] if t in CELL_DIM else _meshio_dim(t)
        if n and dim < 0:
            raise MeshError(f"unknown cell type {t!r}", reason="unsupported",
                            cells=np.arange(offset, offset + n))
        if n:
            dims.append(dim)
            annotated.append((t, data, offset, dim))
        offset += n
    top = max(dims, default=0)
    if top <= 0:
        found = sorted({t for t, d in items if d.size})
        raise MeshError(f"the mesh has no lines, faces or volumes (cell types: {found or 'none'})",
                        reason="empty")
    blocks, dropped = [], []
    for t, data, off, dim in annotated:
        if dim != top:
            dropped.append((t, np.arange(off, off + data.shape[0], dtype=np.int64)))
            continue
        if t not in CELL_DIM:
            raise MeshError(f"cell type {t!r} is not supported: the {top}D cells must be one of "
                            f"{sorted(k for k, v in CELL_DIM.items() if v == top)}",
                            reason="unsupported", cells=np.arange(off, off + data.shape[0]))
        cells = np.asarray(data, dtype=np.int64)
        if cells.ndim != 2 or (t in VERTS_PER_CELL and cells.shape[1] != VERTS_PER_CELL[t]) \
                or (t == "polygon" and cells.shape[1] < 3):
            raise MeshError(f"{t} cells have {cells.shape[1:]} vertices each", reason="unsupported",
                            cells=np.arange(off, off + data.shape[0]))
        blocks.append(_Block(t, cells, off))
    return top, blocks, dropped


def _check_points(points: np.ndarray, blocks: list[_Block]) -> np.ndarray:
    """3D float points, checked for range and NaN on the points cells use."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (1, 2, 3):
        raise MeshError(f"points must have shape (N, 2) or (N, 3), not {pts.shape}",
                        reason="unsupported")
    pts = np.pad(pts, ((0, 0), (0, 3 - pts.shape[1])))
    used = np.zeros(pts.shape[0], dtype=bool)
    for b in blocks:
        bad = (b.cells < 0) | (b.cells >= pts.shape[0])
        if bad.any():
            rows = np.flatnonzero(bad.any(axis=1))
            raise MeshError(f"{b.type} cells name points outside 0..{pts.shape[0] - 1}",
                            reason="degenerate", cells=b.offset + rows)
        used[b.cells.ravel()] = True
    bad = np.flatnonzero(used & ~np.isfinite(pts).all(axis=1))
    if bad.size:
        raise MeshError(f"points {bad[:8].tolist()} have NaN or infinite coordinates",
                        reason="nan", cells=bad)
    return pts


def _check_cells(pts: np.ndarray, b: _Block) -> np.ndarray:
    """Reject repeated vertices and zero measure; return the local rows of inverted cells."""
    s = np.sort(b.cells, axis=1)
    rows = np.flatnonzero((s[:, 1:] == s[:, :-1]).any(axis=1))
    if rows.size:
        raise MeshError(f"{rows.size} {b.type} cell(s) repeat a vertex, e.g. cell "
                        f"{b.offset + rows[0]}: {b.cells[rows[0]].tolist()}",
                        reason="degenerate", cells=b.offset + rows)
    p = pts[b.cells]  # (C, k, 3)
    dim = CELL_DIM[b.type]
    what = {1: "length", 2: "area", 3: "volume"}[dim]
    with np.errstate(over="ignore", invalid="ignore"):
        scale = np.ptp(p, axis=1).max(axis=1)  # (C,) largest extent
        unit = _measure(_unit_cells(p, scale), b.type, dim)  # (C,) measure at extent 1
        measure = unit * scale**dim
    rows = np.flatnonzero(~np.isfinite(measure) | ~np.isfinite(scale))
    if rows.size:
        big = float(np.abs(p[rows[0]]).max())
        raise MeshError(f"{rows.size} {b.type} cell(s) have a {what} that overflows float64 "
                        f"(coordinates up to {big:.3g}), e.g. cell {b.offset + rows[0]}: "
                        f"{b.cells[rows[0]].tolist()}; rescale the mesh (e.g. to metres)",
                        reason="overflow", cells=b.offset + rows)
    rows = np.flatnonzero(np.abs(unit) <= _ZERO_TOL)
    if rows.size:
        raise MeshError(f"{rows.size} {b.type} cell(s) have zero {what}, e.g. cell "
                        f"{b.offset + rows[0]}: {b.cells[rows[0]].tolist()}",
                        reason="degenerate", cells=b.offset + rows)
    return np.flatnonzero(measure < 0) if dim == 3 else np.zeros(0, np.int64)


def _unit_cells(p: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Cell corners (C, k, 3) moved to their first corner and scaled to a largest extent of
    1, so that measures neither overflow (coordinates of 1e308) nor underflow (1e-150)."""
    return (p - p[:, :1]) / np.where(scale > 0, scale, 1.0)[:, None, None]


def _measure(p: np.ndarray, cell_type: str, dim: int) -> np.ndarray:
    """Length, area or signed volume (C,) of cells given by their corners (C, k, 3)."""
    if dim == 1:
        return np.linalg.norm(p[:, 1] - p[:, 0], axis=1)
    if dim == 2:
        return 0.5 * np.linalg.norm(np.cross(p, np.roll(p, -1, axis=1)).sum(axis=1), axis=1)
    c, k = p.shape[:2]
    return signed_volume(p.reshape(c * k, 3), np.arange(c * k).reshape(c, k), cell_type)


def signed_volume(points: np.ndarray, cells: np.ndarray, cell_type: str) -> np.ndarray:
    """Signed volume of each volume cell (positive for meshio's orientation).

    Args:
        points: float (N, 3).
        cells: int (C, k) vertex lists of one volume type.
        cell_type: ``tetra``, ``pyramid``, ``wedge`` or ``hexahedron``.

    Returns:
        float64 (C,): the volume enclosed by the template faces, each face fanned into
        triangles from its first vertex and coned to the cell's first vertex.
    """
    p = points[cells]
    apex = p[:, 0]
    vol = np.zeros(cells.shape[0])
    for face in FACE_TEMPLATES[cell_type]:
        a = p[:, face[0]] - apex
        for i in range(1, len(face) - 1):
            b, c = p[:, face[i]] - apex, p[:, face[i + 1]] - apex
            vol += np.einsum("ij,ij->i", a, np.cross(b, c))
    return vol / 6.0


# ------------------------------------------------------------------------ dart layout


def _template_of(b: _Block) -> Template:
    return template(b.type, b.cells.shape[1] if b.type == "polygon" else 0)


def _local_alphas(blocks: list[_Block], dim: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Alphas inside every cell, and the point of every dart: ((dim+1, n) int32, (n,))."""
    alpha = np.empty((dim + 1, n), dtype=np.int32)
    alpha[dim] = np.arange(n, dtype=np.int32)
    dart_point = np.empty(n, dtype=np.int64)
    for b in blocks:
        tpl = b.tpl
        assert tpl is not None
        c, d = b.cells.shape[0], tpl.n_darts
        sl = slice(b.base, b.base + c * d)
        starts = (b.base + np.arange(c, dtype=np.int64) * d)[:, None]
        for i in range(dim):
            alpha[i, sl] = (starts + tpl.alphas[i][None, :]).ravel()
        dart_point[sl] = b.cells[:, tpl.vertex].ravel()
    return alpha, dart_point


def _facet_instances(blocks: list[_Block], n_points: int):
    """Every facet of every cell: sorted vertices (m, 4), darts (m, w), slot keys (m, w),
    owner cell (global index) (m,)."""
    width = max(b.tpl.facet_darts.shape[1] for b in blocks if b.tpl is not None)
    verts, darts, keys, owner = [], [], [], []
    for b in blocks:
        tpl = b.tpl
        assert tpl is not None
        c = b.cells.shape[0]
        starts = (b.base + np.arange(c, dtype=np.int64) * tpl.n_darts)[:, None]
        for f, fv in enumerate(tpl.facets):
            v = b.cells[:, list(fv)]  # (C, k)
            rank = (v[:, :, None] > v[:, None, :]).sum(axis=2)  # (C, k) rank of each position
            fd, vp, op = tpl.facet_darts[f], tpl.facet_vpos[f], tpl.facet_opos[f]
            ok = fd >= 0
            dd = np.full((c, width), -1, dtype=np.int64)
            kk = np.zeros((c, width), dtype=np.int64)
            dd[:, : ok.sum()] = starts + fd[ok][None, :]
            kk[:, : ok.sum()] = rank[:, vp[ok]] * 4 + rank[:, op[ok]]
            sv = np.full((c, 4), n_points, dtype=np.int64)
            sv[:, : v.shape[1]] = np.sort(v, axis=1)
            verts.append(sv)
            darts.append(dd)
            keys.append(kk)
            owner.append(b.offset + np.arange(c, dtype=np.int64))
    return (np.concatenate(verts), np.concatenate(darts), np.concatenate(keys),
            np.concatenate(owner))


def _glue_facets(alpha: np.ndarray, blocks: list[_Block], dim: int, n_points: int) -> None:
    """Sew by α_dim the cells that share a facet (in place)."""
    verts, darts, keys, owner = _facet_instances(blocks, n_points)
    big = np.int64(n_points + 1)
    k1 = verts[:, 0] * big + verts[:, 1]
    k2 = verts[:, 2] * big + verts[:, 3]
    order = np.lexsort((k2, k1))
    s1, s2 = k1[order], k2[order]
    new = np.ones(order.size, dtype=bool)
    new[1:] = (s1[1:] != s1[:-1]) | (s2[1:] != s2[:-1])
    starts = np.flatnonzero(new)
    sizes = np.diff(np.append(starts, order.size))
    if (sizes > 2).any():
        _raise_non_manifold(order, starts, sizes, verts, owner, dim, n_points)
    pair = starts[sizes == 2]
    a, b = order[pair], order[pair + 1]
    # b's darts by slot key; padding (dart -1, key 0) lands in slot 0, which no real dart
    # uses (its vertex and other vertex differ)
    table = np.full((b.size, 16), -1, dtype=np.int64)
    table[np.arange(b.size)[:, None], keys[b]] = darts[b]
    for t in range(darts.shape[1]):  # loop over the slots of one facet
        da = darts[a, t]
        has = da >= 0
        db = table[np.flatnonzero(has), keys[a[has], t]]
        if (db < 0).any():
            bad = np.flatnonzero(has)[db < 0]
            raise MeshError(f"cells {owner[a[bad[0]]]} and {owner[b[bad[0]]]} share the vertices "
                            f"{_vtuple(verts[a[bad[0]]], n_points)} but not their edges",
                            reason="non-manifold", cells=[owner[a[bad[0]]], owner[b[bad[0]]]])
        alpha[dim, da[has]] = db
        alpha[dim, db] = da[has]


def _vtuple(v: np.ndarray, n_points: int) -> tuple[int, ...]:
    return tuple(int(x) for x in v if x != n_points)


def _raise_non_manifold(order, starts, sizes, verts, owner, dim, n_points) -> None:
    g = int(np.flatnonzero(sizes > 2)[0])
    members = order[starts[g]: starts[g] + sizes[g]]
    what = "edge" if dim == 2 else "face"
    cell = "faces" if dim == 2 else "volumes"
    bad_groups = int((sizes > 2).sum())
    cells = owner[members]
    raise MeshError(
        f"non-manifold {what} {_vtuple(verts[members[0]], n_points)} is shared by "
        f"{members.size} {cell} (cells {cells.tolist()}); a {dim}-G-map allows at most 2"
        + (f" ({bad_groups} such {what}s in all)" if bad_groups > 1 else ""),
        reason="non-manifold", cells=cells)


def _glue_lines(alpha: np.ndarray, dart_point: np.ndarray, block_offsets: np.ndarray) -> None:
    """α1 between the two dart ends of segments meeting at a point (1-G-maps)."""
    order = np.argsort(dart_point, kind="stable")
    sp = dart_point[order]
    new = np.ones(order.size, dtype=bool)
    new[1:] = sp[1:] != sp[:-1]
    starts = np.flatnonzero(new)
    sizes = np.diff(np.append(starts, order.size))
    if (sizes > 2).any():
        g = int(np.flatnonzero(sizes > 2)[0])
        members = order[starts[g]: starts[g] + sizes[g]]
        cells = block_offsets[members // 2]
        raise MeshError(f"non-manifold vertex {int(sp[starts[g]])} is shared by {members.size} "
                        f"segments (cells {cells.tolist()}); a 1-G-map allows at most 2",
                        reason="non-manifold", cells=cells)
    pair = starts[sizes == 2]
    a, b = order[pair], order[pair + 1]
    alpha[1, a] = b
    alpha[1, b] = a


# ------------------------------------------------------------------------ entry points


def check_mesh_size(dim: int, darts: int, what: str, budget: MemoryBudget | None) -> None:
    """Refuse, before allocating, a mesh whose G-map would not fit (see
    :mod:`gmrules.engine.gmap.budget`).

    Args:
        dim: the G-map's dimension.
        darts: its darts.
        what: the mesh, for the message (a spec, a path, "the mesh").
        budget: the limit (``None``: the available memory).

    Raises:
        MemoryBudgetError: with the estimate.
    """
    (budget or MemoryBudget()).check(what, darts, darts * mesh_bytes_per_dart(dim))


def build_gmap(points: np.ndarray, cells: CellsLike, budget: MemoryBudget | None = None,
               what: str = "the mesh") -> MeshBuild:
    """Build the G-map of a mesh given as points and cell blocks.

    The dimension is the highest dimension of the cells present; lower-dimensional cells
    (boundary lines or triangles, vertices) are dropped with a :class:`MeshWarning` that
    lists them, and points no cell uses are ignored.  A non-manifold vertex (a bowtie) is
    split into one vertex per fan of cells, with a :class:`MeshWarning` naming the point.

    Args:
        points: float (N, 2) or (N, 3); 2D points get z = 0.
        cells: ``{type: int array (C, k)}``, a list of ``(type, array)`` pairs or meshio
            cell blocks.  Types: ``line``; ``triangle``, ``quad``, ``polygon``; ``tetra``,
            ``hexahedron``, ``wedge``, ``pyramid``.
        budget: the memory limit (``None``: the available memory), checked on the dart
            count before the G-map is allocated, and kept as the G-map's
            ``memory_budget`` for later rewrites.
        what: the mesh's name in a refusal.

    Returns:
        the G-map (with ``pos : vec3 on vertex``, ``point_id : int on vertex`` and
        ``cell_id : int`` on the top cell: the input point of each vertex and the input
        cell of each top cell) and the maps back to the mesh.

    Raises:
        MeshError: ``"empty"`` (no line, face or volume), ``"unsupported"`` (e.g.
            ``triangle6``), ``"nan"`` (non-finite coordinates, naming the points),
            ``"degenerate"`` (a repeated vertex, zero length/area/volume), ``"overflow"``
            (a length/area/volume too large for float64), ``"non-manifold"``
            (an edge in 3+ faces, a face in 3+ volumes, a point in 3+ segments).
        MemoryBudgetError: the G-map would not fit (nothing was allocated).
    """
    dim, blocks, dropped = _select_blocks(_normalize_blocks(cells))
    n = 0
    for b in blocks:
        b.tpl, b.base = _template_of(b), n
        n += b.cells.shape[0] * b.tpl.n_darts
    check_mesh_size(dim, n, what, budget)
    warn_dropped(dropped, dim)
    pts = _check_points(points, blocks)
    inverted = [b.offset + _check_cells(pts, b) for b in blocks]
    alpha, dart_point = _local_alphas(blocks, dim, n)
    if dim == 1:
        offsets = np.concatenate([b.offset + np.arange(b.cells.shape[0]) for b in blocks])
        _glue_lines(alpha, dart_point, offsets)
    else:
        _glue_facets(alpha, blocks, dim, pts.shape[0])
    g = _gmap_from_alphas(alpha)
    if budget is not None:
        g.memory_budget = budget
    reps = g.cell_index("vertex").reps
    vertex_point = dart_point[reps]
    warn_split_vertices(vertex_point, pts.shape[0], dim)
    g.add_embedding("pos", "vec3", "vertex", values=pts[vertex_point])
    cell_dart = np.concatenate([b.base + np.arange(b.cells.shape[0], dtype=np.int64)
                                * b.tpl.n_darts for b in blocks if b.tpl is not None])
    cell_ids = np.concatenate([b.offset + np.arange(b.cells.shape[0], dtype=np.int64)
                               for b in blocks])
    _add_ids(g, vertex_point, cell_dart, cell_ids)
    return MeshBuild(g, dart_point, vertex_point, cell_dart, cell_ids, np.concatenate(inverted))


def _add_ids(g: GMap, vertex_point: np.ndarray, cell_dart: np.ndarray,
             cell_ids: np.ndarray) -> None:
    """The ``point_id`` and ``cell_id`` embeddings: each vertex's input point and each top
    cell's input cell (int, default -1; see :mod:`~gmrules.engine.mesh.fields`)."""
    g.add_embedding(POINT_ID, "int", "vertex", -1, values=vertex_point)
    top = TOP_CELL[g.dim]
    ids = np.full(g.count_cells(top), -1, dtype=np.int64)
    ids[g.cell_index(top).labels[cell_dart]] = cell_ids
    g.add_embedding(CELL_ID, "int", top, -1, values=ids)


def _gmap_from_alphas(alpha: np.ndarray) -> GMap:
    """Wrap complete involution arrays (int32 (n+1, size)) in a G-map without copying."""
    g = GMap(alpha.shape[0] - 1, capacity=1)
    n = alpha.shape[1]
    g._alpha = alpha if n else np.zeros((alpha.shape[0], 1), dtype=np.int32)
    g._alive = np.ones(max(n, 1), dtype=bool)
    g._alive[n:] = False
    g._size = n
    g.version += 1
    return g


def from_cells(points: np.ndarray, cells: CellsLike, budget: MemoryBudget | None = None,
               what: str = "the mesh") -> GMap:
    """The G-map of a mesh given as arrays (see :func:`build_gmap`).

    Example:
        >>> import numpy as np
        >>> g = from_cells(np.array([[0, 0], [1, 0], [0, 1]]), {"triangle": [[0, 1, 2]]})
        >>> g.n_cells()
        {0: 3, 1: 3, 2: 1}
    """
    return build_gmap(points, cells, budget, what).gmap


def _real_data(arr: np.ndarray, n: int) -> tuple[str, np.ndarray] | None:
    """(type, float values) for float/vec3 data of ``n`` items, else None."""
    a = np.asarray(arr)
    if a.dtype.kind not in "biuf" or a.shape[:1] != (n,):
        return None
    if a.ndim == 1:
        return "float", a.astype(np.float64)
    if a.ndim == 2 and a.shape[1] == 3:
        return "vec3", a.astype(np.float64)
    return None


def from_meshio(mesh: meshio.Mesh, budget: MemoryBudget | None = None,
                what: str = "the mesh") -> GMap:
    """The G-map of a meshio mesh, with its point and cell data as embeddings.

    Point data of shape (N,) or (N, 3) become ``float`` / ``vec3`` vertex embeddings; cell
    data of the top-dimension cells become embeddings on the top cell (edge, face or volume);
    other data (integer tags of other shapes, names clashing with ``pos``) are skipped.
    """
    build = build_gmap(mesh.points, mesh.cells, budget, what)
    g = build.gmap
    for name, arr in mesh.point_data.items():
        got = _real_data(arr, mesh.points.shape[0])
        if got is not None and name not in g.embeddings:
            g.add_embedding(name, got[0], "vertex", values=got[1][build.vertex_point])
    if mesh.cell_data:
        _add_cell_data(g, mesh, build)
    return g


def _add_cell_data(g: GMap, mesh: meshio.Mesh, build: MeshBuild) -> None:
    top = ("edge", "face", "volume")[g.dim - 1]
    labels = g.cell_index(top).labels[build.cell_dart]
    for name, per_block in mesh.cell_data.items():
        if name in g.embeddings or len(per_block) != len(mesh.cells):
            continue
        flat = np.concatenate([np.asarray(a).reshape(len(a), -1) for a in per_block]) \
            if all(np.asarray(a).ndim >= 1 for a in per_block) else None
        if flat is None or flat.shape[0] < int(build.cell_ids.max()) + 1:
            continue
        got = _real_data(flat[build.cell_ids].squeeze(axis=1) if flat.shape[1] == 1
                         else flat[build.cell_ids], build.cell_ids.size)
        if got is not None:
            values = np.empty_like(got[1])
            values[labels] = got[1]
            g.add_embedding(name, got[0], top, values=values)


def read_mesh(path: str | os.PathLike, budget: MemoryBudget | None = None) -> GMap:
    """Read a mesh file with meshio and build its G-map (see :func:`from_meshio`).

    Raises:
        MeshError: ``"io"`` if the file is missing or meshio cannot read it; the errors of
            :func:`build_gmap` otherwise.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise MeshError(f"mesh file {path!r} is a directory: give a mesh file in it "
                        "(e.g. a .vtu or .msh)", reason="io")
    if not os.path.isfile(path):
        raise MeshError(f"mesh file {path!r} does not exist", reason="io")
    return from_meshio(_meshio_read(path), budget, f"mesh file {path!r}")


def _meshio_dim(cell_type: str) -> int:
    """meshio's topological dimension of a cell type gmrules does not build (-1: unknown)."""
    from meshio._mesh import topological_dimension

    return int(topological_dimension.get(cell_type, -1))


def _meshio_read(path: str) -> meshio.Mesh:
    """``meshio.read`` without its print and ``sys.exit`` on a file it cannot parse: each
    reader the extension allows is tried in turn (meshio 5's reader registry)."""
    import meshio
    from meshio._helpers import _filetypes_from_path, reader_map

    try:
        formats = _filetypes_from_path(pathlib.Path(path))
    except meshio.ReadError as e:
        raise MeshError(f"cannot read mesh file {path!r}: {e}", reason="io") from e
    errors = []
    for fmt in formats:
        try:
            return reader_map[fmt](path)
        except Exception as e:  # meshio readers raise ReadError, ValueError, KeyError...
            errors.append(f"as {fmt}: {_reason(e)}")
    raise MeshError(f"cannot read mesh file {path!r} ({'; '.join(errors)})", reason="io")


def _reason(exc: BaseException) -> str:
    """What a meshio reader's exception says, or that the file is truncated or malformed when
    it says nothing (meshio's XML readers raise a bare ``ReadError()``)."""
    text = str(exc).strip()
    if text:
        return f"{type(exc).__name__}: {text}"
    return "the file is truncated or malformed (the reader stopped without a reason)"
