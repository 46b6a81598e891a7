"""G-maps back to meshio meshes, single files and time series, vectorised.

:func:`to_meshio` turns vertex cells into points (from ``pos``) and the top cells into cell
blocks: edges → ``line``; faces → ``triangle`` / ``quad`` / ``polygon`` (their vertex cycles
walked with α1∘α0 from each face's smallest dart, all faces at once, one step per vertex);
volumes → ``tetra`` / ``pyramid`` / ``wedge`` / ``hexahedron`` recognised from their faces,
with meshio's vertex order read off the G-map (a base face walked with α1∘α0, the opposite
vertices reached by α0∘α1∘α2) and the sign of the orientation fixed from the geometry.

Every file is written atomically: to a hidden temporary file in the same folder, then
``os.replace``.  A crash never leaves a truncated file, and a time series keeps its earlier
frames.

Time series (:class:`TimeSeriesWriter`):

- ``.pvd``: one ``name_000012.vtu`` per frame and a PVD index rewritten after each frame.
  Each frame costs O(frame).  This is the format to use for long runs.
- ``.xdmf`` / ``.xmf``: one XDMF file holding a temporal collection of complete grids, one
  per frame, with inline XML data (no HDF5).  Every frame carries its own topology and
  geometry, so meshes that change between frames (tearing, fracture, refinement) are
  written as they are.  The XML of each grid is made by meshio's own XDMF writer
  (``meshio.xdmf.TimeSeriesWriter`` with ``data_format="XML"``); the file is rewritten
  (copied and extended, then replaced) after each frame, which costs O(file) per frame.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

import numpy as np
from gmrules.engine.errors import MeshError, OutputError
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.build import signed_volume
from gmrules.engine.mesh.fields import CELL_ID, POINT_ID, TOP_CELL, id_order, placed, settle_ids
from gmrules.engine.mesh.files import MARK, atomic_write, describe_os_error
from gmrules.engine.mesh.jba import is_jba, write_jba
from gmrules.engine.mesh.vtu import write_vtu

if TYPE_CHECKING:
    import meshio

__all__ = ["Block", "Frame", "TimeSeriesWriter", "frame_mesh", "link_or_copy", "to_meshio",
           "write_mesh"]

#: volume type by (darts in triangles, darts in quads), and the face size its walk starts on
_VOLUME_TYPES = {(24, 0): ("tetra", 3), (24, 8): ("pyramid", 4), (12, 24): ("wedge", 3),
                 (0, 48): ("hexahedron", 4)}
#: column order that flips a volume's orientation and keeps its vertex roles
_FLIP = {"tetra": [0, 2, 1, 3], "pyramid": [0, 3, 2, 1, 4], "wedge": [0, 2, 1, 3, 5, 4],
         "hexahedron": [0, 3, 2, 1, 4, 7, 6, 5]}


def _closed(g: GMap, alphas: Sequence[int], what: str) -> None:
    ds = g.darts()
    for i in alphas:
        free = ds[g.alphas[i, ds] == ds]
        if free.size:
            raise MeshError(f"cannot write {what}: darts {free[:8].tolist()} are a{i}-free "
                            "(open cells)", reason="unsupported")


def _line_cells(g: GMap, vlab: np.ndarray) -> tuple[list[tuple[str, np.ndarray]], np.ndarray]:
    _closed(g, [0], "edges")
    reps = g.cell_index("edge").reps.astype(np.int64)
    return [("line", np.stack([vlab[reps], vlab[g.alphas[0, reps]]], axis=1))], \
        np.arange(reps.size)


def _face_cells(g: GMap, vlab: np.ndarray) -> tuple[list[tuple[str, np.ndarray]], np.ndarray]:
    """Faces as vertex cycles, grouped by size; also the face id of each output cell."""
    _closed(g, [0, 1], "faces")
    index = g.cell_index("face")
    k = index.sizes() // 2
    a0, a1 = g.alphas[0], g.alphas[1]
    verts = np.full((index.count, int(k.max(initial=0))), -1, dtype=np.int64)
    d = index.reps.astype(np.int64)
    for j in range(verts.shape[1]):  # one step per vertex, for all faces at once
        active = j < k
        verts[active, j] = vlab[d[active]]
        d = a1[a0[d]]
    blocks, order = [], []
    for size in np.unique(k):
        ids = np.flatnonzero(k == size)
        name = {3: "triangle", 4: "quad"}.get(int(size), "polygon")
        blocks.append((name, verts[ids, :size]))
        order.append(ids)
    return blocks, np.concatenate(order) if order else np.zeros(0, np.int64)


def _volume_cells(g: GMap, vlab: np.ndarray, pos: np.ndarray
                  ) -> tuple[list[tuple[str, np.ndarray]], np.ndarray]:
    """Volumes in meshio vertex order, grouped by type; also the volume id of each cell."""
    _closed(g, [0, 1, 2], "volumes")
    vol = g.cell_index("volume")
    fiv = g.cell_index((0, 1))
    ds = g.darts().astype(np.int64)
    fsize = (fiv.sizes() // 2)[fiv.labels[ds]]
    vl = vol.labels[ds]
    n3 = np.bincount(vl, weights=fsize == 3, minlength=vol.count).astype(np.int64)
    n4 = np.bincount(vl, weights=fsize == 4, minlength=vol.count).astype(np.int64)
    total = vol.sizes()
    a0, a1, a2 = (g.alphas[i].astype(np.int64) for i in range(3))
    blocks, order = [], []
    known = np.zeros(vol.count, dtype=bool)
    for (t3, t4), (name, start_face) in _VOLUME_TYPES.items():
        ids = np.flatnonzero((n3 == t3) & (n4 == t4) & (total == t3 + t4))
        known[ids] = True
        if not ids.size:
            continue
        is_type = np.zeros(vol.count, dtype=bool)
        is_type[ids] = True
        cand = ds[is_type[vl] & (fsize == start_face)]  # ascending: first = smallest
        _, first = np.unique(vol.labels[cand], return_index=True)
        cells = _walk_volume(name, cand[first], a0, a1, a2, vlab)
        flip = signed_volume(pos, cells, name) < 0
        cells[flip] = cells[flip][:, _FLIP[name]]
        blocks.append((name, cells))
        order.append(ids)
    if not known.all():
        bad = np.flatnonzero(~known)
        raise MeshError(f"volumes {bad[:8].tolist()} are not tetrahedra, pyramids, wedges or "
                        "hexahedra", reason="unsupported", cells=bad)
    return blocks, np.concatenate(order) if order else np.zeros(0, np.int64)


def _walk_volume(name: str, d: np.ndarray, a0: np.ndarray, a1: np.ndarray, a2: np.ndarray,
                 vlab: np.ndarray) -> np.ndarray:
    """Vertex lists (C, k) read from a start dart on each volume's base face."""
    base = {"tetra": 3, "pyramid": 4, "wedge": 3, "hexahedron": 4}[name]
    ring = [d]
    for _ in range(base - 1):
        ring.append(a1[a0[ring[-1]]])
    cols = [vlab[r] for r in ring]
    def up(x: np.ndarray) -> np.ndarray:
        return a0[a1[a2[x]]]  # across the side face, to the vertex off the base
    if name in ("tetra", "pyramid"):
        cols.append(vlab[up(d)])
    else:
        cols.extend(vlab[up(r)] for r in ring)
    return np.stack(cols, axis=1)


def _as_data(values: np.ndarray, type_: str) -> np.ndarray:
    if type_ == "mat3":
        return values.reshape(values.shape[0], 9)
    if values.dtype == np.bool_:
        return values.astype(np.uint8)
    return values


def _select(g: GMap, names: Sequence[str] | None, orbit: str, kind: str) -> list[str]:
    key = g.orbit_type(orbit)
    if names is None:
        return [n for n, e in g.embeddings.items() if e.orbit == key and n != "pos"]
    for n in names:
        if n not in g.embeddings:
            raise MeshError(f"no embedding {n!r} to write as {kind} (embeddings: "
                            f"{sorted(g.embeddings)})", reason="spec")
        if g.embeddings[n].orbit != key:
            raise MeshError(f"embedding {n!r} is on orbit {g.embeddings[n].orbit}, but {kind} "
                            f"must be on the {orbit} orbit {key}", reason="unsupported")
    return list(names)


@dataclass
class Block:
    """A block of cells of one type (what :class:`meshio.CellBlock` holds)."""

    type: str
    data: np.ndarray


@dataclass
class Frame:
    """A mesh as :func:`to_meshio` makes it, without meshio (which costs 50 ms to import):
    ``points`` (N, 3), ``cells`` (blocks), ``point_data`` and ``cell_data`` (name -> one
    array per block), what :func:`~gmrules.engine.mesh.vtu.write_vtu` writes."""

    points: np.ndarray
    cells: list[Block]
    point_data: dict[str, np.ndarray]
    cell_data: dict[str, list[np.ndarray]]


def to_meshio(gmap: GMap, point_data: Sequence[str] | None = None,
              cell_data: Sequence[str] | None = None,
              data: Sequence[str] = ()) -> meshio.Mesh:
    """A meshio mesh of a G-map: :func:`frame_mesh` as a :class:`meshio.Mesh`."""
    import meshio

    f = frame_mesh(gmap, point_data, cell_data, data)
    return meshio.Mesh(f.points, [(b.type, b.data) for b in f.cells],
                       point_data=f.point_data, cell_data=f.cell_data)


def frame_mesh(gmap: GMap, point_data: Sequence[str] | None = None,
          cell_data: Sequence[str] | None = None, data: Sequence[str] = ()) -> Frame:
    """The mesh of a G-map, as written to a file.

    Args:
        gmap: a G-map with ``pos : vec3 on vertex`` and closed top cells (supported volumes:
            tetrahedra, pyramids, wedges, hexahedra).
        point_data: vertex embeddings to write (default: all but ``pos``).
        cell_data: embeddings on the top cell (edge / face / volume) to write (default: all).
        data: embeddings of any orbit, each where :func:`~gmrules.rules.outputs.output_place`
            puts it (:mod:`~gmrules.engine.mesh.fields`): point data, cell data, or the cell
            data of an extra ``line`` block of the edges (NaN on the other blocks, and face
            or volume data NaN on it; their ints and bools become float64 then).

    Returns:
        the mesh; points in ``point_id`` order and cells in ``cell_id`` order inside each
        block of one type (:func:`~gmrules.engine.mesh.fields.settle_ids` first gives new
        cells their ids), each array written as ``point_id`` / ``cell_id`` (int32 below
        2**31; -1 on a line block of edges); without these embeddings, in cell-id order.
        ``mat3`` values are written as 9 components, ``bool`` as 0/1.

    Raises:
        MeshError: ``"unsupported"`` (no ``pos``, open cells, other polyhedra, an embedding
            of ``point_data`` / ``cell_data`` on another orbit), ``"spec"`` (unknown
            embedding name).
    """
    g = gmap
    if "pos" not in g.embeddings or g.embeddings["pos"].orbit != g.orbit_type("vertex"):
        raise MeshError("cannot write a G-map without a 'pos' embedding on vertices",
                        reason="unsupported")
    settle_ids(g)
    porder, vlab, blocks, order = _cells(g)
    pos = g.values("pos")[porder]
    pd = {n: _as_data(g.values(n), g.embeddings[n].type)[porder]
          for n in _select(g, point_data, "vertex", "point data")}
    cd = {n: _as_data(g.values(n), g.embeddings[n].type)[order]
          for n in _select(g, cell_data, TOP_CELL[g.dim], "cell data")}
    edges: dict[str, np.ndarray] = {}
    for n in [POINT_ID, *data] if POINT_ID in g.embeddings else data:
        place, values = placed(g, n)
        values = _as_data(values, g.embeddings[n].type)
        if place == "point":
            pd[n] = values[porder]
        elif place == "cell":
            cd[n] = values[order]
        else:
            edges[n] = values
    if CELL_ID in g.embeddings:
        cd[CELL_ID] = g.values(CELL_ID)[order]
    _ids_as_int32(pd, POINT_ID)
    _ids_as_int32(cd, CELL_ID)
    sizes = [len(c) for _, c in blocks]
    lines = _edge_lines(g, vlab) if edges else np.zeros((0, 2), np.int64)
    blocks = [(t, c.copy()) for t, c in blocks]  # the cached arrays stay as they are
    if edges:
        blocks.append(("line", lines))
    return Frame(pos, [Block(t, c) for t, c in blocks], pd,
                 _per_block(cd, edges, sizes, len(lines)))


_CELLS: weakref.WeakKeyDictionary[GMap, tuple[Any, tuple[Any, ...]]] = \
    weakref.WeakKeyDictionary()


def _cells(g: GMap) -> tuple[np.ndarray, np.ndarray, list[tuple[str, np.ndarray]],
                             np.ndarray]:
    """(point order (vertices,), output point of each dart (capacity,), the cell blocks in
    ``cell_id`` order, the top cell of each output cell): what :func:`to_meshio` needs of
    the topology.  For curves and surfaces it is kept per G-map until the topology or the
    ids change, so the frames between two rewrites compute it once; volumes are oriented by
    the positions, so computed every time."""
    ids = tuple(g.values(n).tobytes() for n in (POINT_ID, CELL_ID) if n in g.embeddings)
    key = (g.version, g.dim, ids)
    hit = _CELLS.get(g) if g.dim < 3 else None
    if hit is not None and hit[0] == key:
        return hit[1]
    porder, vlab = _point_order(g)
    if g.dim == 1:
        blocks, order = _line_cells(g, vlab)
    elif g.dim == 2:
        blocks, order = _face_cells(g, vlab)
    else:
        blocks, order = _volume_cells(g, vlab, g.values("pos")[porder])
    blocks, order = _in_id_order(g, blocks, order)
    out = (porder, vlab, blocks, order)
    if g.dim < 3:
        _CELLS[g] = (key, out)
    return out


def _point_order(g: GMap) -> tuple[np.ndarray, np.ndarray]:
    """The vertices in output order (by ``point_id``, else by cell id) and the output point
    of each dart (int64 arrays (vertices,) and (capacity,))."""
    porder = id_order(g, POINT_ID)
    if porder is None:
        porder = np.arange(g.count_cells("vertex"))
    rank = np.empty_like(porder)
    rank[porder] = np.arange(porder.size)
    labels = g.embedding("pos").labels.astype(np.int64)
    return porder, np.where(labels >= 0, rank[labels], -1)  # dead darts stay -1


def _ids_as_int32(arrays: dict[str, np.ndarray], key: str) -> None:
    """The ids ``arrays[key]`` as int32 when they fit: half the bytes to compress."""
    ids = arrays.get(key)
    if ids is not None and ids.dtype == np.int64 and ids.size \
            and int(np.abs(ids).max()) < 2 ** 31:
        arrays[key] = ids.astype(np.int32)


def _in_id_order(g: GMap, blocks: list[tuple[str, np.ndarray]], order: np.ndarray
                 ) -> tuple[list[tuple[str, np.ndarray]], np.ndarray]:
    """Each block's cells sorted by ``cell_id`` (unchanged without it); ``order`` with them."""
    if CELL_ID not in g.embeddings:
        return blocks, order
    ids = g.values(CELL_ID)
    out, orders, start = [], [], 0
    for name, cells in blocks:
        mine = order[start:start + len(cells)]
        sort = np.argsort(ids[mine], kind="stable")
        out.append((name, cells[sort]))
        orders.append(mine[sort])
        start += len(cells)
    return out, np.concatenate(orders) if orders else order


def _edge_lines(g: GMap, vlab: np.ndarray) -> np.ndarray:
    """The edges as lines (E, 2) of output points, in edge cell-id order."""
    reps = g.cell_index("edge").reps.astype(np.int64)
    return np.stack([vlab[reps], vlab[g.alphas[0, reps]]], axis=1)


def _per_block(cd: dict[str, np.ndarray], edges: dict[str, np.ndarray], sizes: list[int],
               n_edges: int) -> dict[str, list[np.ndarray]]:
    """meshio's cell data (one array per block) of the top blocks of ``sizes`` and, when
    ``edges`` holds data, of a last line block of ``n_edges`` lines; each array is filled
    where it does not live with NaN (-1 for ``cell_id``)."""
    splits = np.cumsum(sizes)[:-1]
    out = {}
    for n, vals in cd.items():
        parts = np.split(vals, splits) if sizes else []
        if edges:
            parts.append(_blank(vals, n_edges, n == CELL_ID))
            if n != CELL_ID:
                parts = [p.astype(np.float64) for p in parts]
        out[n] = parts
    for n, vals in edges.items():
        vals = vals.astype(np.float64)
        out[n] = [_blank(vals, k, False) for k in sizes] + [vals]
    return out


def _blank(like: np.ndarray, n: int, is_id: bool) -> np.ndarray:
    """``n`` rows of ``like``'s item shape: -1 (an id), else NaN."""
    if is_id:
        return np.full((n, *like.shape[1:]), -1, dtype=like.dtype)
    return np.full((n, *like.shape[1:]), np.nan)


# ------------------------------------------------------------------------ files


def _is_xdmf(path: str) -> bool:
    return path.lower().endswith((".xdmf", ".xmf"))


def write_mesh(gmap: GMap, path: str | os.PathLike, point_data: Sequence[str] | None = None,
               cell_data: Sequence[str] | None = None, overwrite: bool = False,
               data: Sequence[str] = ()) -> str:
    """Write a G-map to one mesh file (format from the extension), atomically: a ``.jba``
    file is Jerboa's G-map (:func:`~gmrules.engine.mesh.jba.write_jba`, every embedding),
    any other suffix a meshio format (:func:`to_meshio`).

    XDMF files are written with inline XML data, but meshio's single-file XDMF writer imports
    h5py all the same, so a single ``.xdmf`` file needs the ``xdmf`` extra
    (``pip install 'gmrules[xdmf]'``); :class:`TimeSeriesWriter` does not.

    An existing file at ``path`` is replaced only if gmrules wrote it, or with
    ``overwrite`` (:func:`~gmrules.engine.mesh.files.check_target`).  ``point_data``,
    ``cell_data`` and ``data`` are those of :func:`to_meshio`.

    Returns:
        the path written.

    Raises:
        OutputError: a folder, a device or a foreign file at ``path``.
        MeshError: ``"io"`` if the file cannot be written, ``"unsupported"`` for a single
            ``.xdmf`` file without h5py; see :func:`to_meshio`.
    """
    path = os.fspath(path)
    if is_jba(path):
        return write_jba(gmap, path, overwrite)
    if _is_xdmf(path) and importlib.util.find_spec("h5py") is None:
        raise MeshError(f"cannot write {path!r}: a single XDMF file needs h5py "
                        "(pip install 'gmrules[xdmf]'); write .vtu, or a .pvd/.xdmf time "
                        "series, without it", reason="unsupported")
    mesh = frame_mesh(gmap, point_data, cell_data, data)
    if _is_xdmf(path) and len(mesh.cells) > 1 and any(b.type == "line" for b in mesh.cells):
        raise MeshError(f"cannot write {path!r}: meshio's single-file XDMF writer fails on "
                        "the line block of edge data; write .vtu, or a .pvd/.xdmf time series "
                        "(gmrules run), or leave the edge embeddings out", reason="unsupported")
    kwargs = {"data_format": "XML"} if _is_xdmf(path) else {}

    def write(tmp: str) -> None:
        if path.lower().endswith(".vtu"):
            write_vtu(tmp, mesh)  # the frames' format: meshio's file, three times faster
            return
        import meshio

        file_format = "xdmf" if _is_xdmf(path) else None
        meshio.write(tmp, meshio.Mesh(mesh.points, [(b.type, b.data) for b in mesh.cells],
                                      point_data=mesh.point_data, cell_data=mesh.cell_data),
                     file_format=file_format, **kwargs)

    _guarded(path, write, overwrite)
    return path


def _guarded(path: str, write: Callable[[str], None], overwrite: bool) -> None:
    try:
        atomic_write(path, write, "output", overwrite)
    except OSError as e:
        if e.filename is None:
            e.filename = path
        raise MeshError(f"cannot write {describe_os_error(e, 'check that folder')}",
                        reason="io") from e
    except Exception as e:
        if type(e).__name__ != "WriteError" or type(e).__module__.split(".")[0] != "meshio":
            raise
        raise MeshError(f"cannot write {path!r}: {e}", reason="unsupported") from e


_XDMF_HEAD = (f'<?xml version="1.0"?>\n<!-- {MARK} -->\n<Xdmf Version="3.0" '
              'xmlns:xi="http://www.w3.org/2001/XInclude">\n<Domain>\n'
              '<Grid Name="TimeSeries" GridType="Collection" CollectionType="Temporal">\n')
_XDMF_TAIL = "</Grid>\n</Domain>\n</Xdmf>\n"


class TimeSeriesWriter:
    """Frames of a simulation, as files ParaView opens (``.pvd`` or ``.xdmf``).

    Each frame is written atomically; the mesh may change between frames.  See the module
    docstring for the layout of each format.

    Example:
        >>> with TimeSeriesWriter(folder / "run.pvd") as w:   # doctest: +SKIP
        ...     w.write(0.0, g, point_data=["vel"])

    Attributes:
        path: the index file (``.pvd``) or the XDMF file.
        paths: every file written so far (frames, then the index), without duplicates.
    """

    def __init__(self, path: str | os.PathLike, overwrite: bool = False) -> None:
        self.path = os.fspath(path)
        self.overwrite = overwrite
        lower = self.path.lower()
        if not lower.endswith((".pvd", ".xdmf", ".xmf")):
            raise MeshError(f"time series {self.path!r}: use a .pvd or .xdmf file",
                            reason="unsupported")
        self.format = "pvd" if lower.endswith(".pvd") else "xdmf"
        self.paths: list[str] = []
        self.times: list[float] = []
        self._frames: list[str] = []
        self._body_end = len(_XDMF_HEAD.encode())
        self.closed = False

    def __enter__(self) -> TimeSeriesWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _note(self, path: str) -> None:
        if path not in self.paths:
            self.paths.append(path)

    def write(self, t: float, gmap: GMap, point_data: Sequence[str] | None = None,
              cell_data: Sequence[str] | None = None, data: Sequence[str] = ()) -> str:
        """Write one frame at time ``t``; returns the file it went to (the data are those
        of :func:`to_meshio`).

        Raises:
            MeshError: ``"io"`` if writing fails (earlier frames stay intact).
        """
        if self.closed:
            raise MeshError(f"time series {self.path!r} is closed", reason="io")
        if self.format == "pvd":
            out = self._write_vtu_frame(t, gmap, point_data, cell_data, data)
        else:
            out = self._write_xdmf_frame(t, to_meshio(gmap, point_data, cell_data, data))
        self.times.append(float(t))
        return out

    # -------------------------------------------------------------------- PVD

    def _write_vtu_frame(self, t: float, g: GMap, pd: Sequence[str] | None,
                         cd: Sequence[str] | None, data: Sequence[str]) -> str:
        stem = os.path.splitext(self.path)[0]
        frame = f"{stem}_{len(self._frames):06d}.vtu"
        write_mesh(g, frame, pd, cd, self.overwrite, data)
        self._note(frame)
        entries = [*self._frames, _pvd_entry(t, os.path.basename(frame))]
        self._write_index(entries)
        self._frames = entries
        self._note(self.path)
        return frame

    def _write_index(self, entries: Sequence[str]) -> None:
        text = (f'<?xml version="1.0"?>\n<!-- {MARK} -->\n<VTKFile type="Collection" '
                'version="0.1" byte_order="LittleEndian">\n<Collection>\n' + "".join(entries)
                + "</Collection>\n</VTKFile>\n")

        def write(tmp: str) -> None:
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(text)

        _guarded(self.path, write, self.overwrite)

    # ------------------------------------------------------------------- XDMF

    def _write_xdmf_frame(self, t: float, mesh: meshio.Mesh) -> str:
        import meshio.xdmf

        helper = meshio.xdmf.TimeSeriesWriter(self.path, data_format="XML")
        grid = ET.Element("Grid", Name=f"frame_{len(self.times):06d}", GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(float(t)))
        helper.points(grid, mesh.points)
        _xdmf_cells(helper, mesh.cells, grid)
        if mesh.point_data:
            helper.point_data(mesh.point_data, grid)
        if mesh.cell_data:
            helper.cell_data(mesh.cell_data, grid)
        body = ET.tostring(grid, encoding="unicode").encode() + b"\n"
        keep = self._body_end if self.times else 0

        def write(tmp: str) -> None:
            with open(tmp, "wb") as out:
                if keep:
                    with open(self.path, "rb") as old:
                        _copy_prefix(old, out, keep)
                else:
                    out.write(_XDMF_HEAD.encode())
                out.write(body)
                out.write(_XDMF_TAIL.encode())

        _guarded(self.path, write, self.overwrite)
        self._body_end = (keep or len(_XDMF_HEAD.encode())) + len(body)
        self._note(self.path)
        return self.path

    def close(self) -> None:
        """Finish the series (every frame is already complete on disk)."""
        self.closed = True

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps to extend this series later (plain JSON types)."""
        return {"entries": list(self._frames), "times": list(self.times),
                "paths": list(self.paths), "body_end": self._body_end}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue a series from :meth:`state` (the files on disk must be those frames)."""
        self._frames = list(state["entries"])
        self.times = [float(t) for t in state["times"]]
        self.paths = list(state["paths"])
        if state.get("body_end") is not None:
            self._body_end = int(state["body_end"])


    def adopt(self, earlier: str) -> list[str]:
        """Bring the frames of :meth:`restore`'s state from the series ``earlier`` (another
        folder) into this one, so that this series is complete: a ``.pvd``'s frame files
        are hard-linked (copied where links fail), an ``.xdmf`` file's frames copied; the
        index is written at once.  Returns the files it wrote.

        Raises:
            OutputError: an earlier frame is missing.
            MeshError: ``"io"`` if a file cannot be written.
        """
        src_dir, dst_dir = os.path.dirname(earlier), os.path.dirname(self.path)
        if self.format == "xdmf":
            _need(earlier)

            def write(tmp: str) -> None:
                with open(earlier, "rb") as old, open(tmp, "wb") as out:
                    _copy_prefix(old, out, self._body_end)
                    out.write(_XDMF_TAIL.encode())

            _guarded(self.path, write, self.overwrite)
            self.paths = [self.path]
            return [self.path]
        files = [os.path.join(dst_dir, _pvd_file(e)) for e in self._frames]
        for dst in files:
            link_or_copy(os.path.join(src_dir, os.path.basename(dst)), dst, self.overwrite)
        self._write_index(self._frames)
        self.paths = list(dict.fromkeys([*files, self.path]))
        return self.paths


def _xdmf_cells(helper: Any, blocks: Sequence[meshio.CellBlock], grid: ET.Element) -> None:
    """The ``Topology`` of ``blocks`` in ``grid``: meshio's, except for a mixed topology with
    lines, which meshio 5 fails to write (it widens the line block in place); written here
    as meshio's reader reads it: each cell its XDMF type, a line its node count 2, then its
    nodes."""
    if len(blocks) < 2 or all(b.type != "line" for b in blocks):
        helper.cells(blocks, grid)
        return
    from meshio.xdmf.common import meshio_type_to_xdmf_index, numpy_to_xdmf_dtype

    parts = []
    for b in blocks:
        d = np.asarray(b.data, dtype=np.int64)
        if b.type == "line":
            d = np.insert(d, 0, 2, axis=1)
        parts.append(np.insert(d, 0, meshio_type_to_xdmf_index[b.type], axis=1).ravel())
    flat = np.concatenate(parts)
    topo = ET.SubElement(grid, "Topology", TopologyType="Mixed",
                         NumberOfElements=str(sum(len(b.data) for b in blocks)))
    dt, prec = numpy_to_xdmf_dtype[flat.dtype.name]
    item = ET.SubElement(topo, "DataItem", DataType=dt, Dimensions=str(flat.size),
                         Format="XML", Precision=prec)
    item.text = helper.numpy_to_xml_string(flat)


def _need(path: str) -> None:
    if not os.path.isfile(path):
        raise OutputError(f"the earlier frames of this resumed series are missing: {path}; "
                          "resume into the folder that holds them, or restore them", path)


def link_or_copy(src: str, dst: str, overwrite: bool = False) -> None:
    """Hard-link ``src`` to ``dst`` (atomically), or copy it where links fail.

    Raises:
        OutputError: ``src`` is missing, or ``dst`` may not be replaced.
        MeshError: ``"io"`` if ``dst`` cannot be written.
    """
    _need(src)
    if os.path.abspath(src) == os.path.abspath(dst):
        return

    def write(tmp: str) -> None:
        try:
            os.unlink(tmp)
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)

    _guarded(dst, write, overwrite)


def _pvd_file(entry: str) -> str:
    """The ``file`` attribute of one ``<DataSet .../>`` entry of a PVD index."""
    return ET.fromstring(entry).get("file", "")


def _pvd_entry(t: float, file: str) -> str:
    return f'<DataSet timestep="{float(t)!r}" group="" part="0" file={quoteattr(file)}/>\n'


def _copy_prefix(src, dst, n: int, chunk: int = 1 << 20) -> None:
    while n > 0:
        buf = src.read(min(chunk, n))
        if not buf:
            raise OSError("the XDMF file was truncated by someone else")
        dst.write(buf)
        n -= len(buf)
