"""Mesh generators: grids, boxes and polylines built straight into G-maps.

Counts are in cells.  Every generator returns a G-map with ``pos : vec3 on vertex``, built
by :func:`gmrules.engine.mesh.build.from_cells` from vectorised connectivity.

Specs (``from_spec``, used by scenes and ``load_mesh``):

- ``grid:WxH`` (quads), ``grid:WxH:tri`` (= ``alternate``), ``grid:WxH:quad|right|left|
  alternate|cross|staggered``;
- ``box:NXxNYxNZ`` (hexahedra), ``box:NXxNYxNZ:tet`` (= ``tet6``), ``:hex``, ``:tet5``,
  ``:tet6``;
- ``line:N``.

Example:
    >>> g = from_spec("box:2x2x2:tet5")
    >>> g.count_cells("volume")
    40
"""

from __future__ import annotations

import itertools
import re

import numpy as np
from gmrules.engine.errors import MeshError
from gmrules.engine.gmap import GMap, MemoryBudget
from gmrules.engine.mesh.build import check_mesh_size, from_cells

__all__ = ["SPEC_FORMS", "box", "box_cells", "from_spec", "grid", "grid_cells", "is_spec",
           "polyline"]

TRI_KINDS = ("right", "left", "alternate", "cross", "staggered")

SPEC_FORMS = (
    "grid:WxH[:quad|tri|right|left|alternate|cross|staggered]  (tri = alternate)",
    "box:NXxNYxNZ[:hex|tet|tet5|tet6]  (tet = tet6)",
    "line:N",
)


def _positive(name: str, *counts: int) -> None:
    for c in counts:
        if int(c) != c or c < 1:
            raise ValueError(f"{name}: cell counts must be positive integers, got {counts}")


def grid_cells(w: int, h: int, size: tuple[float, float] = (1.0, 1.0),
               tri: str | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Points and cells of a w×h grid in the z = 0 plane, from (0, 0) to ``size``.

    Args:
        w, h: cells along x and y.
        size: the grid's extent (x, y).
        tri: ``None`` for quads; ``"right"`` (diagonal (i, j)–(i+1, j+1)), ``"left"``
            (the other diagonal), ``"alternate"`` (right where i + j is even, else left) or
            ``"cross"`` (4 triangles around a centre vertex per quad) or ``"staggered"``
            (every odd row of points shifted by half a cell along +x, two triangles per cell:
            a lattice of isosceles triangles of base a = size[0]/w and height b = size[1]/h,
            equilateral when b = a·√3/2, e.g. ``size=(w, h·√3/2)`` for unit sides).

    Returns:
        points float (P, 3) with P = (w+1)(h+1) (+ w·h centres for ``cross``), and cells
        ``{"quad": (w·h, 4)}`` or ``{"triangle": (T, 3)}``, counter-clockwise seen from +z.
    """
    _positive("grid", w, h)
    if tri is not None and tri not in TRI_KINDS:
        raise ValueError(f"grid: tri must be one of {TRI_KINDS} or None, got {tri!r}")
    xs, ys = np.linspace(0.0, size[0], w + 1), np.linspace(0.0, size[1], h + 1)
    px, py = np.meshgrid(xs, ys, indexing="xy")  # point (i, j) at index i + j (w+1)
    points = np.stack([px.ravel(), py.ravel(), np.zeros(px.size)], axis=1)
    j, i = np.divmod(np.arange(w * h, dtype=np.int64), w)
    p00 = i + j * (w + 1)
    p10, p01, p11 = p00 + 1, p00 + w + 1, p00 + w + 2
    if tri is None:
        return points, {"quad": np.stack([p00, p10, p11, p01], axis=1)}
    if tri == "cross":
        centre = (w + 1) * (h + 1) + np.arange(w * h, dtype=np.int64)
        cpts = (points[p00] + points[p11]) / 2
        tris = np.stack([np.stack([a, b, centre], axis=1)
                         for a, b in ((p00, p10), (p10, p11), (p11, p01), (p01, p00))], axis=1)
        return np.concatenate([points, cpts]), {"triangle": tris.reshape(-1, 3)}
    right = np.stack([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)], axis=1)
    left = np.stack([np.stack([p00, p10, p01], 1), np.stack([p10, p11, p01], 1)], axis=1)
    if tri == "staggered":
        # shifting odd rows by a/2 makes "left" cells of even rows and "right" cells of odd
        # rows two triangles of base a and apex over the base's middle
        points[:, 0] += 0.5 * (size[0] / w) * (np.arange(points.shape[0]) // (w + 1) % 2)
        use_right = j % 2 == 1
    elif tri == "alternate":
        use_right = (i + j) % 2 == 0
    else:
        use_right = np.full(w * h, tri == "right")
    tris = np.where(use_right[:, None, None], right, left)
    return points, {"triangle": tris.reshape(-1, 3)}


#: darts per grid square: 4 quad edges × 2; 2 triangles × 6; 4 triangles × 6 (cross)
GRID_DARTS = {None: 8, "right": 12, "left": 12, "alternate": 12, "cross": 24, "staggered": 12}
#: darts per box hexahedron: 6 faces × 8; 6 or 5 tets × 24
BOX_DARTS = {("hex", 6): 48, ("hex", 5): 48, ("tet", 6): 144, ("tet", 5): 120}


def grid(w: int, h: int, size: tuple[float, float] = (1.0, 1.0), tri: str | None = None,
         budget: MemoryBudget | None = None) -> GMap:
    """2-G-map of a w×h grid of quads (or triangles, see :func:`grid_cells`).

    Raises:
        MemoryBudgetError: before allocating, when it would not fit ``budget`` (default:
            the available memory).
    """
    _positive("grid", w, h)
    what = f"grid({w}, {h}" + (f", tri={tri!r})" if tri else ")")
    check_mesh_size(2, GRID_DARTS.get(tri, 8) * w * h, what, budget)
    return from_cells(*grid_cells(w, h, size, tri), budget, what)


def _bits_to_hex() -> list[int]:
    """meshio hexahedron corner order as bit corners (bit0 = x, bit1 = y, bit2 = z)."""
    return [0, 1, 3, 2, 4, 5, 7, 6]


def _corner_vec(c: int) -> np.ndarray:
    return np.array([c & 1, (c >> 1) & 1, (c >> 2) & 1], dtype=np.float64)


def _oriented(tets: list[tuple[int, ...]]) -> np.ndarray:
    """Bit-corner tets reordered to a positive volume (int64 (T, 4))."""
    out = []
    for t in tets:
        a, b, c, d = (_corner_vec(x) for x in t)
        vol = np.dot(b - a, np.cross(c - a, d - a))
        out.append(t if vol > 0 else (t[0], t[2], t[1], t[3]))
    return np.array(out, dtype=np.int64)


def _kuhn6() -> np.ndarray:
    """6 tets around the diagonal 0–7, one per order of the axes (Freudenthal/Kuhn)."""
    tets = []
    for perm in itertools.permutations((1, 2, 4)):
        tets.append((0, perm[0], perm[0] + perm[1], 7))
    return _oriented(tets)


def _split5(parity: int) -> np.ndarray:
    """5 tets: a central tet on the corners of one parity and 4 corner tets."""
    centre = [c for c in range(8) if bin(c).count("1") % 2 == 1 - parity]
    corners = [c for c in range(8) if c not in centre]
    tets = [tuple(centre)] + [(c, *(c ^ b for b in (1, 2, 4))) for c in corners]
    return _oriented(tets)


def box_cells(nx: int, ny: int, nz: int, size: tuple[float, float, float] = (1.0, 1.0, 1.0),
              kind: str = "hex", tets_per_hex: int = 6
              ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Points and cells of an nx×ny×nz box from the origin to ``size``.

    Args:
        nx, ny, nz: hexahedra along each axis.
        size: the box's extent.
        kind: ``"hex"`` or ``"tet"``.
        tets_per_hex: 6 (Kuhn/Freudenthal split around each hex's (0,0,0)–(1,1,1)
            diagonal, the same in every hex) or 5 (a central tet and 4 corner tets, mirrored
            between neighbouring hexes so that the face diagonals match).

    Returns:
        points float ((nx+1)(ny+1)(nz+1), 3), point (i, j, k) at i + (nx+1)(j + (ny+1)k);
        cells ``{"hexahedron": (nx·ny·nz, 8)}`` or ``{"tetra": (5|6 · nx·ny·nz, 4)}``, every
        cell positively oriented.
    """
    _positive("box", nx, ny, nz)
    if kind not in ("hex", "tet") or tets_per_hex not in (5, 6):
        raise ValueError(f"box: kind must be 'hex' or 'tet' and tets_per_hex 5 or 6, "
                         f"got {kind!r}, {tets_per_hex}")
    axes = [np.linspace(0.0, s, n + 1) for s, n in zip(size, (nx, ny, nz), strict=True)]
    pz, py, px = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    points = np.stack([px.ravel(), py.ravel(), pz.ravel()], axis=1)
    cell = np.arange(nx * ny * nz, dtype=np.int64)
    i, rest = cell % nx, cell // nx
    j, k = rest % ny, rest // ny
    bits = np.arange(8)
    corners = ((i[:, None] + (bits & 1)) + (nx + 1) * ((j[:, None] + ((bits >> 1) & 1))
               + (ny + 1) * (k[:, None] + ((bits >> 2) & 1))))  # (H, 8) by bit corner
    if kind == "hex":
        return points, {"hexahedron": corners[:, _bits_to_hex()]}
    if tets_per_hex == 6:
        tets = corners[:, _kuhn6()]  # (H, 6, 4)
    else:
        even = ((i + j + k) % 2 == 0)[:, None, None]
        tets = np.where(even, corners[:, _split5(0)], corners[:, _split5(1)])
    return points, {"tetra": tets.reshape(-1, 4)}


def box(nx: int, ny: int, nz: int, size: tuple[float, float, float] = (1.0, 1.0, 1.0),
        kind: str = "hex", tets_per_hex: int = 6, budget: MemoryBudget | None = None) -> GMap:
    """3-G-map of an nx×ny×nz box of hexahedra or tetrahedra (see :func:`box_cells`).

    Raises:
        MemoryBudgetError: before allocating, when it would not fit ``budget``.
    """
    _positive("box", nx, ny, nz)
    what = f"box({nx}, {ny}, {nz}" + (f", kind={kind!r})" if kind != "hex" else ")")
    check_mesh_size(3, BOX_DARTS.get((kind, tets_per_hex), 144) * nx * ny * nz, what, budget)
    return from_cells(*box_cells(nx, ny, nz, size, kind, tets_per_hex), budget, what)


def polyline(n: int, length: float = 1.0,
             direction: tuple[float, float, float] = (1.0, 0.0, 0.0),
             budget: MemoryBudget | None = None) -> GMap:
    """1-G-map of n segments from the origin, ``length`` long along ``direction``.

    Raises:
        MemoryBudgetError: before allocating, when it would not fit ``budget``.
    """
    _positive("polyline", n)
    check_mesh_size(1, 2 * n, f"polyline({n})", budget)
    u = np.asarray(direction, dtype=np.float64)
    norm = np.linalg.norm(u)
    if not norm > 0:
        raise ValueError("polyline: direction must be a non-zero vector")
    points = np.linspace(0.0, length, n + 1)[:, None] * (u / norm)[None, :]
    seg = np.arange(n, dtype=np.int64)
    return from_cells(points, {"line": np.stack([seg, seg + 1], axis=1)}, budget,
                      f"polyline({n})")


_SPEC = re.compile(
    r"^(?:(?P<grid>grid):(?P<w>\d+)x(?P<h>\d+)(?::(?P<gk>quad|tri|right|left|alternate|cross|staggered))?"
    r"|(?P<box>box):(?P<nx>\d+)x(?P<ny>\d+)x(?P<nz>\d+)(?::(?P<bk>hex|tet|tet5|tet6))?"
    r"|(?P<line>line):(?P<n>\d+))$")


def is_spec(source: str) -> bool:
    """Whether a mesh source names a generator (``grid:``, ``box:``, ``line:``)."""
    return bool(re.match(r"^(grid|box|line):", source.strip()))


def from_spec(spec: str, budget: MemoryBudget | None = None) -> GMap:
    """Build the G-map a generator spec names (forms in :data:`SPEC_FORMS`).

    Raises:
        MeshError: ``reason="spec"`` for a malformed spec or zero counts, with the valid
            forms as a hint.
        MemoryBudgetError: the G-map would not fit ``budget`` (checked before allocating).
    """
    m = _SPEC.match(spec.strip())
    counts = [int(v) for k, v in (m.groupdict().items() if m else ())
              if v is not None and k in ("w", "h", "nx", "ny", "nz", "n")]
    if m is None or min(counts) < 1:
        raise MeshError(f"bad mesh spec {spec!r}: expected one of " + "; ".join(SPEC_FORMS)
                        + " with positive counts, e.g. 'grid:30x30:tri' or 'box:10x4x4:tet'",
                        reason="spec")
    if m["grid"]:
        kind = m["gk"] or "quad"
        tri = None if kind == "quad" else ("alternate" if kind == "tri" else kind)
        return grid(int(m["w"]), int(m["h"]), tri=tri, budget=budget)
    if m["box"]:
        kind = m["bk"] or "hex"
        dims = int(m["nx"]), int(m["ny"]), int(m["nz"])
        if kind == "hex":
            return box(*dims, budget=budget)
        return box(*dims, kind="tet", tets_per_hex=5 if kind == "tet5" else 6, budget=budget)
    return polyline(int(m["n"]), budget=budget)
