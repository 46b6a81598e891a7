"""Property-based testing helpers for code that changes G-maps (``gmrules.testing``).

Use these in your own tests of rules, rewrites or mesh code.  :func:`gmaps` draws small valid
G-maps: polylines, grids of quads and triangles (with random diagonals), boxes of hexahedra
and tetrahedra, some with faces or volumes cut out, then shuffled by random ``unsew``/``sew``
operations.  Every G-map it draws passes ``is_valid()`` and carries a ``pos`` embedding (plus
a few random ones unless ``embeddings=False``).

A rule that must keep every G-map valid::

    from hypothesis import given
    from gmrules.testing import assert_valid, gmaps

    @given(gmaps(dim=2))
    def test_my_rule_keeps_validity(g):
        my_rule(g)
        assert_valid(g)           # InvalidGMapError names the offending darts

Drawing darts and operations that depend on the G-map, with ``st.data()``::

    from hypothesis import given, strategies as st
    from gmrules.testing import apply_ops, darts, gmaps, sew_ops

    @given(st.data())
    def test_unsew_then_sew(data):
        g = data.draw(gmaps(dim=3, max_cells=20))
        d = data.draw(darts(g, sewn=3))          # a dart that is not 3-free
        ...
        ops = data.draw(sew_ops(g, max_ops=5))   # a sequence valid on g, in order
        apply_ops(g, ops)

Comparing two G-maps, darts numbered alike or not::

    assert_gmaps_equal(g, h)                         # same darts, alphas and values
    assert_gmaps_equal(g, h, up_to_compaction=True)  # the same once dead darts are gone

Strategies keep meshes small (``max_cells`` top cells, 30 by default) so that a property
test with the default 100 examples runs in seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from gmrules.engine.gmap import GMap

# Imported here, never inside a strategy: importing meshio and numba touches the global random
# state, which hypothesis reports when it happens during a draw.
from gmrules.engine.mesh import from_cells, generators
from hypothesis import strategies as st

__all__ = [
    "SewOp",
    "apply_ops",
    "assert_gmaps_equal",
    "assert_valid",
    "darts",
    "gmaps",
    "relabel",
    "sew_ops",
]

TOP = {1: "edge", 2: "face", 3: "volume"}


# --------------------------------------------------------------------------- assertions


def assert_valid(gmap: GMap) -> None:
    """Assert that a G-map is valid and that each embedding has one value per orbit.

    Raises:
        InvalidGMapError: a G-map condition fails (naming the offending darts).
        AssertionError: an embedding's values do not match its orbits.
    """
    gmap.is_valid(raise_=True)
    for name, emb in gmap.embeddings.items():
        count = gmap.count_cells(emb.orbit)
        vals = gmap.values(name)
        assert vals.shape == (count, *emb.item_shape), (
            f"embedding {name}: values of shape {vals.shape} for {count} orbits")


def _per_dart(gmap: GMap) -> dict[str, np.ndarray]:
    return {name: gmap.dart_values(name, gmap.darts()) for name in sorted(gmap.embeddings)}


def assert_gmaps_equal(a: GMap, b: GMap, *, up_to_compaction: bool = False,
                       embeddings: bool = True) -> None:
    """Assert that two G-maps are the same: darts, alphas, and each dart's embedding values.

    Args:
        a, b: the G-maps.
        up_to_compaction: compare the alive darts in order, ignoring dead slots (what
            :meth:`GMap.compact` keeps); otherwise dart numbers must match exactly.
        embeddings: also compare the embeddings (names, types, orbits, values per dart).
    """
    assert a.dim == b.dim, f"dimensions differ: {a.dim} != {b.dim}"
    da, db = a.darts(), b.darts()
    if up_to_compaction:
        assert da.size == db.size, f"{da.size} darts != {db.size} darts"
        ra = np.full(a.size, -1, np.int64)
        ra[da] = np.arange(da.size)
        rb = np.full(b.size, -1, np.int64)
        rb[db] = np.arange(db.size)
        np.testing.assert_array_equal(ra[a.alphas[:, da]], rb[b.alphas[:, db]],
                                      err_msg="alphas differ")
    else:
        np.testing.assert_array_equal(da, db, err_msg="alive darts differ")
        np.testing.assert_array_equal(a.alphas[:, da], b.alphas[:, db], err_msg="alphas differ")
    if not embeddings:
        return
    assert sorted(a.embeddings) == sorted(b.embeddings), "embedding names differ"
    for name in a.embeddings:
        ea, eb = a.embedding(name), b.embedding(name)
        assert (ea.type, ea.orbit) == (eb.type, eb.orbit), f"embedding {name} declared apart"
    for (name, va), vb in zip(_per_dart(a).items(), _per_dart(b).values(), strict=True):
        np.testing.assert_array_equal(va, vb, err_msg=f"embedding {name} differs")


# ------------------------------------------------------------------------- operations


@dataclass(frozen=True)
class SewOp:
    """One sewing operation: ``sew(d1, d2, i)`` or ``unsew(d1, i)`` (then ``d2`` is None)."""

    kind: Literal["sew", "unsew"]
    i: int
    d1: int
    d2: int | None = None

    def apply(self, gmap: GMap) -> None:
        """Run the operation on ``gmap`` (in place)."""
        if self.kind == "sew":
            assert self.d2 is not None
            gmap.sew(self.d1, self.d2, self.i)
        else:
            gmap.unsew(self.d1, self.i)


def apply_ops(gmap: GMap, ops: Sequence[SewOp]) -> GMap:
    """Apply operations in order (in place) and return the G-map."""
    for op in ops:
        op.apply(gmap)
    return gmap


def darts(gmap: GMap, *, free: int | None = None,
          sewn: int | None = None) -> st.SearchStrategy[int]:
    """A strategy for one alive dart of ``gmap``.

    Args:
        gmap: the G-map (read when the strategy is built).
        free: only darts that are free for this alpha.
        sewn: only darts that are not free for this alpha.

    The G-map must have such a dart (the strategy cannot be empty).
    """
    ds = gmap.darts()
    if free is not None:
        ds = ds[gmap.is_free(ds, free)]
    if sewn is not None:
        ds = ds[~gmap.is_free(ds, sewn)]
    if ds.size == 0:
        raise ValueError("the G-map has no dart of the kind asked for")
    return st.sampled_from(ds.tolist())


@st.composite
def _one_op(draw: st.DrawFn, g: GMap) -> SewOp | None:
    """One operation that is possible on ``g`` now, or None when the drawn one is not."""
    i = draw(st.integers(0, g.dim))
    ds = g.darts()
    if ds.size == 0:
        return None
    free = g.is_free(ds, i)
    if draw(st.booleans()):
        candidates = ds[~free]
        if candidates.size == 0:
            return None
        return SewOp("unsew", i, draw(st.sampled_from(candidates.tolist())))
    candidates = ds[free].tolist()
    if len(candidates) < 2:
        return None
    d1 = draw(st.sampled_from(candidates))
    d2 = draw(st.sampled_from(candidates))
    return SewOp("sew", i, d1, d2) if g.is_sewable(d1, d2, i) else None


@st.composite
def sew_ops(draw: st.DrawFn, gmap: GMap, max_ops: int = 8) -> list[SewOp]:
    """A strategy for a list of ``sew``/``unsew`` operations that succeed on ``gmap`` in order.

    Only pairs that :meth:`GMap.is_sewable` accepts are sewn, so applying the list (see
    :func:`apply_ops`) keeps the G-map valid.  ``gmap`` is not changed (a copy is worked on).
    """
    work = gmap.copy()
    ops: list[SewOp] = []
    for _ in range(draw(st.integers(0, max_ops))):
        op = draw(_one_op(work))
        if op is not None:
            op.apply(work)
            ops.append(op)
    return ops


# ----------------------------------------------------------------------------- meshes


def _grid_cells(rng: np.random.Generator, w: int, h: int, mode: str) -> dict[str, np.ndarray]:
    """Quads and triangles on a (w+1) × (h+1) lattice: each cell a quad or split on a diagonal.

    ``mode`` is ``quad``, ``tri`` (random diagonals) or ``mixed``.
    """
    i, j = np.meshgrid(np.arange(w), np.arange(h), indexing="ij")
    v00 = (j * (w + 1) + i).ravel()
    v10, v01, v11 = v00 + 1, v00 + w + 1, v00 + w + 2
    kind = {"quad": np.zeros(v00.size, int), "tri": rng.integers(1, 3, v00.size),
            "mixed": rng.integers(0, 3, v00.size)}[mode]
    quads = np.stack([v00, v10, v11, v01], axis=1)[kind == 0]
    a, b = kind == 1, kind == 2  # diagonal 00-11, or 10-01
    tris = np.concatenate([
        np.stack([v00[a], v10[a], v11[a]], axis=1), np.stack([v00[a], v11[a], v01[a]], axis=1),
        np.stack([v00[b], v10[b], v01[b]], axis=1), np.stack([v10[b], v11[b], v01[b]], axis=1),
    ])
    return {k: v for k, v in (("quad", quads), ("triangle", tris)) if v.size}


def _lattice(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    """(w+1)(h+1) points with random positive spacings, row by row (x fastest)."""
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 2.0, w))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 2.0, h))])
    x, y = np.meshgrid(xs, ys)
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


@st.composite
def _mesh_1d(draw: st.DrawFn, max_cells: int) -> GMap:
    return generators.polyline(draw(st.integers(1, max(1, max_cells))))


@st.composite
def _mesh_2d(draw: st.DrawFn, max_cells: int, rng: np.random.Generator) -> GMap:
    faces_per_cell = {"quad": 1, "tri": 2, "mixed": 2, "cross": 4}  # at most
    modes = [m for m in ("quad", "tri", "mixed", *generators.TRI_KINDS)
             if faces_per_cell.get(m, 2) <= max_cells]
    mode = draw(st.sampled_from(modes))
    per_cell = faces_per_cell.get(mode, 2)
    w = draw(st.integers(1, max(1, max_cells // per_cell)))
    h = draw(st.integers(1, max(1, max_cells // (per_cell * w))))
    if mode in generators.TRI_KINDS:
        return generators.grid(w, h, size=tuple(rng.uniform(0.5, 5.0, 2)), tri=mode)
    return from_cells(_lattice(rng, w, h), _grid_cells(rng, w, h, mode))


@st.composite
def _mesh_3d(draw: st.DrawFn, max_cells: int, rng: np.random.Generator) -> GMap:
    per_hex = draw(st.sampled_from([p for p in (1, 5, 6) if p <= max_cells]))
    budget = max(1, max_cells // per_hex)
    nx = draw(st.integers(1, budget))
    ny = draw(st.integers(1, max(1, budget // nx)))
    nz = draw(st.integers(1, max(1, budget // (nx * ny))))
    size = tuple(rng.uniform(0.5, 5.0, 3))
    if per_hex == 1:
        return generators.box(nx, ny, nz, size=size)
    return generators.box(nx, ny, nz, size=size, kind="tet", tets_per_hex=per_hex)


def _remove_top_cells(g: GMap, cells: list[int]) -> None:
    """Remove whole top-dimension cells (their orbits), keeping the map valid."""
    reps = g.one_dart_per_cell(TOP[g.dim])
    if cells:
        g.remove_darts(g.darts_of_orbit(reps[cells], TOP[g.dim]))


def _add_random_embeddings(g: GMap, rng: np.random.Generator) -> None:
    """A float on the top cells, an int on ``<a1>`` (not a cell in 2D/3D), a mat3 on edges."""
    top = g.count_cells(TOP[g.dim])
    g.add_embedding("weight", "float", TOP[g.dim], values=rng.uniform(0.1, 10.0, top))
    corners = g.count_cells((1,))
    g.add_embedding("tag", "int", (1,), default=-1, values=rng.integers(0, 100, corners))
    g.add_embedding("stress", "mat3", "edge", default=np.eye(3))


def gmaps(
    dim: int | None = None,
    max_cells: int = 30,
    embeddings: bool = True,
    max_ops: int = 6,
    remove: bool = True,
) -> st.SearchStrategy[GMap]:
    """A strategy for small valid G-maps.

    Args:
        dim: 1, 2 or 3; ``None`` draws it.
        max_cells: at most this many top-dimension cells (edges, faces or volumes).
        embeddings: add random ``weight`` (float on top cells), ``tag`` (int on ``<a1>``)
            and ``stress`` (mat3 on edges) embeddings to ``pos``; ``False`` drops them all,
            ``pos`` included.
        max_ops: at most this many random ``unsew``/``sew`` operations after building.
        remove: cut out some top cells (a random fraction up to one third, never all).

    Returns:
        a strategy drawing valid G-maps: a polyline (1), a grid of quads and/or triangles
        (2) or a box of hexahedra or tetrahedra (3), possibly with holes and re-sewn.

    Raises:
        ValueError: on a dimension other than 1, 2, 3 or ``max_cells < 1``.
    """
    if dim not in (None, 1, 2, 3):
        raise ValueError(f"a G-map has dimension 1, 2 or 3, not {dim}")
    if max_cells < 1:
        raise ValueError(f"max_cells must be at least 1, not {max_cells}")
    return _gmaps(dim, max_cells, embeddings, max_ops, remove)


@st.composite
def _gmaps(draw: st.DrawFn, dim: int | None, max_cells: int, embeddings: bool, max_ops: int,
           remove: bool) -> GMap:
    if dim is None:
        dim = draw(st.sampled_from([1, 2, 3]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if dim == 1:
        g = draw(_mesh_1d(max_cells))
    elif dim == 2:
        g = draw(_mesh_2d(max_cells, rng))
    else:
        g = draw(_mesh_3d(max_cells, rng))
    n_top = g.count_cells(TOP[dim])
    if remove and n_top > 1:
        cut = draw(st.lists(st.integers(0, n_top - 1), max_size=n_top // 3, unique=True))
        _remove_top_cells(g, cut)
    if embeddings:
        _add_random_embeddings(g, rng)
    else:
        g.embeddings.clear()
    apply_ops(g, draw(sew_ops(g, max_ops=max_ops)))
    return g


# ---------------------------------------------------------------------------- relabel


def relabel(gmap: GMap, order: Sequence[int] | np.ndarray) -> GMap:
    """A copy of ``gmap`` whose alive darts are renumbered: dart ``order[k]`` becomes ``k``.

    ``order`` is a permutation of ``gmap.darts()``.  Embeddings follow the darts (cell ids
    are recomputed, since they are ordered by smallest dart).  Useful to check that a
    result does not depend on how darts are numbered.
    """
    order = np.asarray(order, dtype=np.int64)
    alive = gmap.darts()
    if not np.array_equal(np.sort(order), alive):
        raise ValueError("order must be a permutation of the alive darts")
    new = np.full(gmap.size, -1, dtype=np.int64)
    new[order] = np.arange(order.size)
    g = GMap.from_alphas(new[gmap.alphas[:, order]].astype(np.int32))
    for name in gmap.embeddings:
        emb = gmap.embedding(name)
        reps = order[g.one_dart_per_cell(emb.orbit)]
        g.add_embedding(name, emb.type, emb.orbit, default=emb.default,
                        values=gmap.dart_values(name, reps))
    return g

