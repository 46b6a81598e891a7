"""A VTU (VTK XML unstructured grid) writer for the meshes :func:`~gmrules.engine.mesh.write.
to_meshio` makes, tuned for frames written every few steps.

The file is the one meshio writes (binary, zlib-compressed, base64 inline, ``UInt64``
headers), read by ParaView and by ``meshio.read``; it differs in two ways that make a frame
about three times cheaper (``python benchmarks/bench_frames.py``):

- zlib level 1 instead of 6: on simulation frames the file is a few percent larger and the
  compression, which dominates the write, about three times faster;
- the XML is written as text around the encoded arrays, without an element tree.

Only what :func:`to_meshio` produces is supported: points (N, 3), blocks of ``line``,
``triangle``, ``quad``, ``polygon``, ``tetra``, ``pyramid``, ``wedge``, ``hexahedron``, and
numeric point and cell data.
"""

from __future__ import annotations

import base64
import sys
import zlib
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import quoteattr

import numpy as np
from gmrules.engine.mesh.files import MARK

if TYPE_CHECKING:
    import meshio

__all__ = ["VTK_TYPES", "write_vtu"]

VTK_TYPES = {"line": 3, "triangle": 5, "polygon": 7, "quad": 9, "tetra": 10,
             "hexahedron": 12, "wedge": 13, "pyramid": 14}
"""VTK cell type of each meshio cell type written here."""

_VTK_ORDER = {"wedge": [0, 2, 1, 3, 5, 4]}
"""VTK's vertex order where it differs from meshio's (the wedge's first triangle faces out
in VTK, in in meshio, as in gmsh)."""

_VTU_TYPES = {np.dtype(np.float64): "Float64", np.dtype(np.float32): "Float32",
              np.dtype(np.int64): "Int64", np.dtype(np.int32): "Int32",
              np.dtype(np.uint8): "UInt8", np.dtype(np.int8): "Int8",
              np.dtype(np.uint32): "UInt32", np.dtype(np.uint64): "UInt64"}
_BLOCK = 32768  # bytes per compressed block, as meshio and VTK


def _encode(data: np.ndarray, level: int) -> str:
    """The base64 text of ``data`` compressed in blocks: a UInt64 header (blocks, block
    size, last block size, compressed sizes) then the compressed blocks."""
    raw = np.ascontiguousarray(data).tobytes()
    blocks = [zlib.compress(raw[i:i + _BLOCK], level) for i in range(0, len(raw), _BLOCK)]
    last = len(raw) - (len(blocks) - 1) * _BLOCK if blocks else 0
    header = np.array([len(blocks), _BLOCK, last, *map(len, blocks)], dtype=np.uint64)
    return base64.b64encode(header.tobytes()).decode() + \
        base64.b64encode(b"".join(blocks)).decode()


_TOPOLOGY = frozenset({"connectivity", "offsets", "types", "point_id", "cell_id"})
"""Arrays that change only with the topology: their encoding is kept for the next frame."""

_KEPT: dict[tuple[str, str, int, tuple[int, ...]], tuple[bytes, str]] = {}
_KEPT_MAX = 1 << 26  # bytes of raw data kept at most (64 MiB)


def _encoded(name: str, data: np.ndarray, level: int) -> str:
    """:func:`_encode` of ``data``; for :data:`_TOPOLOGY` arrays, the last frame's text when
    the bytes are the same (a frame between two rewrites compresses only what moved)."""
    if name not in _TOPOLOGY or data.nbytes > _KEPT_MAX // 8:
        return _encode(data, level)
    key = (name, data.dtype.str, level, data.shape)
    raw = np.ascontiguousarray(data).tobytes()
    hit = _KEPT.get(key)
    if hit is not None and hit[0] == raw:
        return hit[1]
    text = _encode(data, level)
    if sum(len(v[0]) for v in _KEPT.values()) + len(raw) > _KEPT_MAX:
        _KEPT.clear()
    _KEPT[key] = (raw, text)
    return text


def _array(name: str, data: np.ndarray, level: int) -> str:
    data = np.asarray(data)
    if data.dtype == np.bool_:
        data = data.astype(np.uint8)
    data = data.astype(data.dtype.newbyteorder("="), copy=False)
    kind = _VTU_TYPES.get(data.dtype)
    if kind is None:
        raise ValueError(f"VTU: data {name!r} of type {data.dtype} is not supported")
    comps = "" if data.ndim == 1 else \
        f' NumberOfComponents="{int(np.prod(data.shape[1:]))}"'
    flat = data.reshape(data.shape[0], -1) if data.ndim > 2 else data
    return (f'<DataArray type="{kind}" Name={quoteattr(name)}{comps} format="binary">'
            f"{_encoded(name, flat, level)}</DataArray>\n")


def _data(tag: str, arrays: Iterable[tuple[str, np.ndarray]], level: int) -> str:
    body = "".join(_array(n, a, level) for n, a in arrays)
    return f"<{tag}>\n{body}</{tag}>\n" if body else ""


def write_vtu(path: str, mesh: meshio.Mesh | Any, level: int = 1) -> None:
    """Write ``mesh`` to ``path`` as a compressed binary VTU file (zlib ``level``).

    Raises:
        ValueError: a cell type or data type this writer does not support.
        OSError: the file cannot be written.
    """
    for block in mesh.cells:
        if block.type not in VTK_TYPES:
            raise ValueError(f"VTU: cell type {block.type!r} is not supported")
    sizes = [np.asarray(b.data).shape for b in mesh.cells]
    conn = np.concatenate([np.asarray(b.data, dtype=np.int64)[:, _VTK_ORDER.get(b.type,
                                                                             slice(None))]
                           .ravel() for b in mesh.cells]) if mesh.cells else np.zeros(0, np.int64)
    per = np.concatenate([np.full(s[0], s[1], dtype=np.int64) for s in sizes]) \
        if sizes else np.zeros(0, np.int64)
    types = np.concatenate([np.full(s[0], VTK_TYPES[b.type], dtype=np.uint8)
                            for b, s in zip(mesh.cells, sizes, strict=True)]) \
        if sizes else np.zeros(0, np.uint8)
    points = np.asarray(mesh.points, dtype=np.float64)
    cell_data = [(n, np.concatenate([np.asarray(v) for v in vals]))
                 for n, vals in mesh.cell_data.items()]
    order = "LittleEndian" if sys.byteorder == "little" else "BigEndian"
    text = (
        f'<?xml version="1.0"?>\n<!-- {MARK} -->\n'
        f'<VTKFile type="UnstructuredGrid" version="0.1" byte_order="{order}" '
        'header_type="UInt64" compressor="vtkZLibDataCompressor">\n<UnstructuredGrid>\n'
        f'<Piece NumberOfPoints="{points.shape[0]}" NumberOfCells="{types.shape[0]}">\n'
        + _data("Points", [("Points", points)], level)
        + _data("Cells", [("connectivity", conn), ("offsets", np.cumsum(per)),
                          ("types", types)], level)
        + _data("PointData", mesh.point_data.items(), level)
        + _data("CellData", cell_data, level)
        + "</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")
    with open(path, "w", encoding="ascii") as f:
        f.write(text)
