"""The generalized map (G-map), stored as numpy arrays.

An n-G-map (n = 1, 2, 3) is a set of darts with n+1 involutions α0..αn.  Storage:

- ``alphas``: int32 array (n+1, size), ``alphas[i, d]`` is αi(d); a free dart has αi(d) = d;
- ``alive``: bool array (size,); dead darts are kept until :meth:`GMap.compact`.

Every operation takes a single dart or an array of darts and is vectorised.  The API follows
CGAL's ``Generalized_map``: :meth:`alpha`, :meth:`is_free`, :meth:`link_alpha`,
:meth:`unlink_alpha`, :meth:`sew`, :meth:`unsew`, :meth:`is_sewable`,
:meth:`darts_of_orbit`, :meth:`one_dart_per_cell`.

Example:
    >>> from gmrules.engine.gmap import GMap
    >>> g = GMap(2)
    >>> d = g.add_darts(2)            # two free darts
    >>> g.link_alpha(d[0], d[1], 0)   # one edge-in-face
    >>> g.is_valid()
    True
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from gmrules.engine.errors import InvalidGMapError, SewError
from gmrules.engine.gmap.budget import MemoryBudget
from gmrules.engine.gmap.embedding import Embedding, coerce_default
from gmrules.engine.gmap.orbits import (
    CellIndex,
    closure,
    compute_cell_index,
    normalize_orbit,
    update_cell_index,
)
from gmrules.engine.gmap.validity import first_violation

__all__ = ["CELL_ORBITS", "GMap"]

DartLike = int | np.integer | np.ndarray | Iterable[int]

KEPT_CHANGES = 8
"""How many rewrites' changed darts a G-map keeps (an index older than that is computed
again)."""

CELL_NAMES = ("vertex", "edge", "face", "volume")


def _cell_orbit(i: int, dim: int) -> tuple[int, ...]:
    return tuple(a for a in range(dim + 1) if a != i)


CELL_ORBITS = {
    dim: {name: _cell_orbit(i, dim) for i, name in enumerate(CELL_NAMES[: dim + 1])}
    | {"component": tuple(range(dim + 1))}
    for dim in (1, 2, 3)
}


_CopiedCells = tuple[dict[int, np.ndarray], dict[tuple[int, ...], CellIndex]]
"""A copy's per-dart labels by ``id`` of the original's labels array, and its cell indexes."""


def _live_labels(labels: np.ndarray, keep: np.ndarray, capacity: int) -> np.ndarray:
    """Per-dart labels (int32 array (old capacity,)) of the darts ``keep`` (ascending int
    array (n,)), renumbered ``0..n-1``: int32 array (capacity,), ``-1`` past ``n`` and for
    the darts beyond ``labels`` (created after those labels were made)."""
    m = int(np.searchsorted(keep, labels.shape[0]))
    if m == keep.size == capacity:
        return labels.take(keep)
    out = np.full(capacity, -1, dtype=np.int32)
    out[:m] = labels.take(keep[:m])
    return out


class GMap:
    """An n-G-map with cell indexes and embeddings.

    Args:
        dim: the dimension n (1, 2 or 3).
        capacity: initial number of dart slots (grows by doubling).
    """

    def __init__(self, dim: int, capacity: int = 16) -> None:
        if dim not in (1, 2, 3):
            raise ValueError(f"a G-map has dimension 1, 2 or 3, not {dim}")
        self.dim = dim
        capacity = max(int(capacity), 1)
        self._alpha = np.tile(np.arange(capacity, dtype=np.int32), (dim + 1, 1))
        self._alive = np.zeros(capacity, dtype=bool)
        self._size = 0
        self.version = 0
        self._indexes: dict[tuple[int, ...], CellIndex] = {}
        #: version v -> the darts whose links changed from v to v + 1 and the alphas of
        #: those links (None: any), a rewrite's, the last few; cell indexes of an earlier
        #: version are updated from them
        self._changes: dict[int, tuple[np.ndarray, frozenset[int] | None]] = {}
        self.embeddings: dict[str, Embedding] = {}
        #: the memory limit of rewrites on this G-map (set by the mesh loaders from
        #: ``--max-memory``; the default is the available memory)
        self.memory_budget = MemoryBudget()

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_alphas(cls, alphas: np.ndarray, alive: np.ndarray | None = None) -> GMap:
        """A G-map over given involution arrays of shape (n+1, size) (copied)."""
        alphas = np.asarray(alphas)
        g = cls(alphas.shape[0] - 1, capacity=max(alphas.shape[1], 1))
        g._size = alphas.shape[1]
        g._alpha[:, : g._size] = alphas
        g._alive[: g._size] = True if alive is None else np.asarray(alive, dtype=bool)
        return g

    def copy(self, live: bool = False, embeddings: Iterable[str] | None = None) -> GMap:
        """A deep copy (topology, indexes and embeddings).

        Args:
            embeddings: the names of the embeddings to copy (None: every one); the others
                are left out of the copy.

        Raises:
            KeyError: a name in ``embeddings`` that is not an embedding of the G-map.
            live: copy only the live darts, renumbered ``0..n_darts-1`` in their order: the
                G-map :meth:`compact` would give, without its dead darts or spare capacity
                ever being copied (the copy grows again if darts are added to it).  Its
                version is the original's (the same topology, numbered apart).  Cell ids
                are unchanged (cells are ordered by their smallest dart, and the darts keep
                their order), so embedding values are copied as they are and only the
                per-dart labels are remapped; the cell indexes those labels come from
                are carried across (labels remapped, representatives renumbered), the
                others are built again when asked for.  Without dead darts it is the
                darts below the high-water mark :attr:`size`, numbered as they are, with
                every cell index.
        """
        g = GMap.__new__(GMap)
        g.dim, g.version, g.memory_budget = self.dim, self.version, self.memory_budget
        kept = self.embeddings if embeddings is None else {
            k: self.embeddings[k] for k in embeddings}
        if live and self.n_darts < self._size:
            labels, g._indexes = self._copy_live_darts(g, kept)
        else:  # every dart, or no dead dart: nothing renumbered
            labels, g._indexes = self._copy_darts(g, max(self._size, 1) if live
                                                  else self.capacity, kept)
        g.embeddings = {
            k: Embedding(e.name, e.type, e.orbit, e.default, e.values.copy(),
                         labels[id(e.labels)], e.version)
            for k, e in kept.items()
        }
        return g

    def _copy_darts(self, g: GMap, n: int, kept: dict[str, Embedding]) -> _CopiedCells:
        """Give ``g`` the first ``n`` dart slots, numbered as they are; returns the per-dart
        labels of the embeddings ``kept`` and of the indexes cut to ``n`` slots (by ``id``
        of the labels array) and the cell indexes."""
        g._alpha = self._alpha[:, :n].copy()
        g._alive = self._alive[:n].copy()
        g._size = self._size
        g._changes = dict(self._changes)
        arrays = [*(i.labels for i in self._indexes.values()),
                  *(e.labels for e in kept.values())]
        labels = {id(a): a if a.shape[0] <= n else a[:n] for a in arrays}
        indexes = {k: i if labels[id(i.labels)] is i.labels
                   else CellIndex(i.orbit, labels[id(i.labels)], i.reps, i.version)
                   for k, i in self._indexes.items()}
        return labels, indexes

    def _copy_live_darts(self, g: GMap, kept: dict[str, Embedding]) -> _CopiedCells:
        """Give ``g`` the live darts, renumbered ``0..n_darts-1``; returns the per-dart labels
        of the embeddings renumbered alike (by ``id`` of the labels array they replace) and
        the current cell indexes those labels come from, representatives renumbered
        (``kept``: the embeddings copied)."""
        keep = np.flatnonzero(self.alive)
        g._alpha, g._alive, remap = self._renumbered(keep)
        g._size = int(keep.size)
        g._changes = {}  # their darts are numbered apart
        arrays = {id(e.labels): e.labels for e in kept.values()}
        labels = {k: _live_labels(a, keep, g.capacity) for k, a in arrays.items()}
        indexes = {k: CellIndex(i.orbit, labels[id(i.labels)], remap.take(i.reps), i.version)
                   for k, i in self._indexes.items()
                   if i.version == self.version and id(i.labels) in labels}
        return labels, indexes

    def _renumbered(self, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The alphas and alive mask of the darts ``keep`` (ascending int array (n,))
        renumbered ``0..n-1``, arrays (n+1, max(n, 1)) and (max(n, 1),), and the old dart
        -> new dart map, int32 array (size,), ``-1`` for the darts not kept."""
        remap = np.full(self._size, -1, dtype=np.int32)
        remap[keep] = np.arange(keep.size, dtype=np.int32)
        if keep.size == 0:
            return np.zeros((self.dim + 1, 1), np.int32), np.zeros(1, bool), remap
        alpha = remap.take(self._alpha.take(keep, axis=1))  # live darts link live darts
        return alpha, np.ones(keep.size, dtype=bool), remap

    # -------------------------------------------------------------------- properties

    @property
    def capacity(self) -> int:
        return int(self._alive.shape[0])

    @property
    def nbytes(self) -> int:
        """Bytes held by the alphas, the alive mask, the cell indexes and the embeddings."""
        held = self._alpha.nbytes + self._alive.nbytes
        held += sum(i.labels.nbytes + i.reps.nbytes for i in self._indexes.values())
        return held + sum(e.values.nbytes for e in self.embeddings.values())

    @property
    def size(self) -> int:
        """High-water mark: every alive dart is ``< size``."""
        return self._size

    @property
    def alphas(self) -> np.ndarray:
        """The involutions, int32 array (n+1, size) (a view: do not write to it directly)."""
        return self._alpha[:, : self._size]

    @property
    def alive(self) -> np.ndarray:
        """Alive mask, bool array (size,) (a view)."""
        return self._alive[: self._size]

    @property
    def n_darts(self) -> int:
        """Number of alive darts."""
        return int(np.count_nonzero(self.alive))

    def darts(self) -> np.ndarray:
        """The alive darts, ascending int32 array."""
        return np.flatnonzero(self.alive).astype(np.int32)

    def _touch(self) -> None:
        self.version += 1

    def rewritten(self, changed: np.ndarray, alphas: Iterable[int] | None = None) -> None:
        """Bump the topology version after a change of the links of ``changed`` darts (int
        array: every dart whose alphas changed, created or removed), so that each cell
        index is then updated from the one before (:func:`~.orbits.update_cell_index`)
        instead of computed again.

        Args:
            changed: the darts, as above.
            alphas: the alpha indices of every link that changed; None (the default)
                when darts were created or removed, or any alpha may have changed.  The
                cell index of an orbit type without any of them is kept as it is.
        """
        self._changes[self.version] = (np.asarray(changed, dtype=np.int64).ravel(),
                                       None if alphas is None else frozenset(alphas))
        self._changes.pop(self.version - KEPT_CHANGES, None)
        self.version += 1

    # ------------------------------------------------------------------ dart storage

    def _reserve(self, n: int) -> None:
        need = self._size + n
        if need <= self.capacity:
            return
        cap = max(need, 2 * self.capacity)
        alpha = np.tile(np.arange(cap, dtype=np.int32), (self.dim + 1, 1))
        alpha[:, : self._size] = self._alpha[:, : self._size]
        alive = np.zeros(cap, dtype=bool)
        alive[: self._size] = self._alive[: self._size]
        self._alpha, self._alive = alpha, alive

    def add_darts(self, n: int) -> np.ndarray:
        """Create ``n`` free darts; returns their ids (int32 array (n,), consecutive)."""
        self._reserve(n)
        ids = np.arange(self._size, self._size + n, dtype=np.int32)
        self._alpha[:, ids] = ids
        self._alive[ids] = True
        self._size += n
        self._touch()
        return ids

    def remove_darts(self, darts: DartLike) -> None:
        """Kill darts.  Links from surviving darts into the removed set are freed."""
        ds = self._as_darts(darts)
        dead = np.zeros(self._size, dtype=bool)
        dead[ds] = True
        for i in range(self.dim + 1):
            row = self._alpha[i, : self._size]
            cut = self._alive[: self._size] & ~dead & dead[row]
            idx = np.flatnonzero(cut)
            row[idx] = idx
        self._alive[ds] = False
        self._alpha[:, ds] = ds
        self._touch()

    def compact(self) -> np.ndarray:
        """Renumber alive darts to ``0..n_darts-1``, keeping their order.

        Cell ids are unchanged (cells are ordered by smallest dart and the order of darts is
        kept), so embedding values stay valid.

        Returns:
            int32 array (old size,): old dart -> new dart, ``-1`` for dead darts.
        """
        self._sync_embeddings()
        keep = self.darts()
        self._alpha, self._alive, remap = self._renumbered(keep)
        self._size = int(keep.size)
        self._touch()
        self._indexes.clear()
        for emb in self.embeddings.values():
            index = self.cell_index(emb.orbit)
            emb.labels, emb.version = index.labels, index.version
        return remap

    def _as_darts(self, darts: DartLike) -> np.ndarray:
        ds = np.atleast_1d(np.asarray(darts, dtype=np.int64)).ravel()
        if ds.size and (ds.min() < 0 or ds.max() >= self._size or not self._alive[ds].all()):
            bad = ds[(ds < 0) | (ds >= self._size)]
            if bad.size == 0:
                bad = ds[~self._alive[ds]]
            raise IndexError(f"not alive darts: {bad[:8].tolist()}")
        return ds

    def _check_alpha(self, i: int) -> None:
        if not 0 <= i <= self.dim:
            raise ValueError(f"alpha a{i} does not exist in a {self.dim}-G-map")

    # --------------------------------------------------------------------- accessors

    def alpha(self, d: DartLike, *i: int) -> np.ndarray | int:
        """Compose alphas from a dart: ``alpha(d, 0, 1)`` is α1(α0(d)) (CGAL's order).

        ``d`` is a dart or an array of darts; the result has the same shape.
        """
        scalar = np.ndim(d) == 0
        x = np.asarray(d, dtype=np.int64)
        for a in i:
            self._check_alpha(a)
            x = self._alpha[a, x]
        return int(x) if scalar else x

    def is_free(self, d: DartLike, i: int) -> np.ndarray | bool:
        """Whether αi(d) = d, for a dart or an array of darts."""
        self._check_alpha(i)
        x = np.asarray(d, dtype=np.int64)
        out = self._alpha[i, x] == x
        return bool(out) if np.ndim(d) == 0 else out

    def free_darts(self) -> dict[int, int]:
        """Number of alive darts free for each alpha: ``{i: count}``."""
        ds = self.darts()
        return {i: int(np.count_nonzero(self._alpha[i, ds] == ds)) for i in range(self.dim + 1)}

    def link_alpha(self, d1: DartLike, d2: DartLike, i: int) -> None:
        """Low level: set αi(d1) = d2 and αi(d2) = d1 (elementwise).  No validity check."""
        self._check_alpha(i)
        a = self._as_darts(d1)
        b = self._as_darts(d2)
        if a.shape != b.shape:
            raise ValueError("link_alpha needs as many darts on both sides")
        self._alpha[i, a] = b
        self._alpha[i, b] = a
        self._touch()

    def unlink_alpha(self, d: DartLike, i: int) -> None:
        """Low level: make d and αi(d) i-free (elementwise).  No validity check."""
        self._check_alpha(i)
        a = self._as_darts(d)
        b = self._alpha[i, a].copy()
        self._alpha[i, a] = a
        self._alpha[i, b] = b
        self._touch()

    # ------------------------------------------------------------------------ orbits

    def orbit_type(self, orbit: str | Iterable[int]) -> tuple[int, ...]:
        """Normalise an orbit type: a cell name (``"vertex"``) or alpha indices."""
        if isinstance(orbit, str):
            try:
                return CELL_ORBITS[self.dim][orbit]
            except KeyError:
                raise ValueError(f"no cell {orbit!r} in a {self.dim}-G-map") from None
        return normalize_orbit(tuple(orbit), self.dim)

    def orbit_name(self, orbit: Iterable[int]) -> str:
        """The name of an orbit type: a cell name (``"vertex"``, ..., ``"component"``), else
        its alphas (``"<a0,a1>"``); the inverse of :meth:`orbit_type`."""
        orbit = tuple(orbit)
        for name, cell in CELL_ORBITS[self.dim].items():
            if cell == orbit:
                return name
        return "<" + ",".join(f"a{a}" for a in orbit) + ">"

    def _closure(self, seeds: np.ndarray, alphas: tuple[int, ...]) -> np.ndarray:
        """Every dart reachable from ``seeds`` through ``alphas`` (ascending, unique)."""
        return np.sort(closure(self._alpha, seeds, alphas, self._size)).astype(np.int32)

    def darts_of_orbit(self, d: DartLike, orbit: str | Iterable[int]) -> np.ndarray:
        """The darts of the orbit ⟨orbit⟩(d), ascending; for an array of darts, the union of
        their orbits."""
        return self._closure(self._as_darts(d), self.orbit_type(orbit))

    def cell_index(self, orbit: str | Iterable[int]) -> CellIndex:
        """The cell index of an orbit type (cached until the topology changes)."""
        idx = self._indexes.get(orbit) if isinstance(orbit, tuple) else None
        if idx is not None and idx.version == self.version:
            return idx  # a normalised orbit type, current: the hot path of kernels
        key = self.orbit_type(orbit)
        idx = self._indexes.get(key)
        if idx is None or idx.version != self.version:
            idx = self._updated(idx) if idx is not None else None
            if idx is None:
                idx = compute_cell_index(self._alpha, self._alive, self._size, key,
                                         self.version)
            self._indexes[key] = idx
        return idx

    def changes_since(self, since: int
                      ) -> tuple[tuple[np.ndarray, frozenset[int] | None], ...] | None:
        """The changes recorded by :meth:`rewritten` since topology version ``since``, in
        order: ``(darts int64, alphas or None)`` each; None when one is not recorded (a
        change made otherwise, or older than the last ``KEPT_CHANGES``)."""
        parts = [self._changes.get(v) for v in range(since, self.version)]
        return None if any(p is None for p in parts) else tuple(parts)  # type: ignore[misc]

    def links_kept(self, since: int, alphas: Iterable[int]) -> bool:
        """Whether every change since topology version ``since`` is recorded, left the links
        of ``alphas`` alone and neither created nor removed a dart (then every orbit of a
        type within ``alphas`` holds the same darts, and a path through them from a dart
        ends where it did); True when nothing changed."""
        parts = self.changes_since(since)
        alphas = frozenset(alphas)
        return parts is not None and all(a is not None and a.isdisjoint(alphas)
                                         for _, a in parts)

    def _updated(self, old: CellIndex) -> CellIndex | None:
        """``old`` updated through the changes recorded since its version, or None."""
        parts = self.changes_since(old.version)
        if not parts:
            return None
        if self.links_kept(old.version, old.orbit):
            # no link of the orbit type changed and no dart came or went: the same cells
            return CellIndex(old.orbit, old.labels, old.reps, self.version, serial=old.serial)
        darts = [d for d, a in parts if a is None or not a.isdisjoint(old.orbit)]
        changed = darts[0] if len(darts) == 1 else np.concatenate(darts)
        return update_cell_index(self._alpha, self._alive, self._size, old, changed,
                                 self.version)

    def one_dart_per_cell(self, orbit: str | Iterable[int]) -> np.ndarray:
        """The representative (smallest) dart of every cell, int32 array (cells,)."""
        return self.cell_index(orbit).reps

    def count_cells(self, orbit: str | Iterable[int]) -> int:
        """Number of orbits of a type."""
        return self.cell_index(orbit).count

    def n_cells(self) -> dict[int, int]:
        """Number of i-cells for i = 0..n: ``{i: count}``."""
        names = CELL_NAMES[: self.dim + 1]
        return {i: self.count_cells(name) for i, name in enumerate(names)}

    def n_components(self) -> int:
        return self.count_cells("component")

    def euler_characteristic(self) -> int:
        """Σ (-1)^i · #i-cells."""
        return int(sum((-1) ** i * c for i, c in self.n_cells().items()))

    # ---------------------------------------------------------------- sewing

    def _sew_pairs(self, d1: DartLike, d2: DartLike, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The dart pairs an i-sew of d1 with d2 links, or raise :class:`SewError`.

        The orbits of d1 and d2 under the alphas j with |i − j| ≥ 2 are walked in parallel;
        they must be isomorphic, i-free and disjoint pairings.
        """
        self._check_alpha(i)
        xs = self._as_darts(d1)
        ys = self._as_darts(d2)
        if xs.shape != ys.shape:
            raise SewError("sew needs as many darts on both sides")
        js = [j for j in range(self.dim + 1) if abs(i - j) >= 2]
        mate = np.full(self._size, -1, dtype=np.int64)
        fx, fy = xs, ys
        while fx.size:
            self._pair_up(mate, fx, fy)
            nx = np.concatenate([self._alpha[j, fx] for j in js]) if js else fx[:0]
            ny = np.concatenate([self._alpha[j, fy] for j in js]) if js else fy[:0]
            known = mate[nx] >= 0
            if np.any(mate[nx[known]] != ny[known]):
                raise SewError(f"a{i}-sew: the orbits are not isomorphic")
            nx, ny = nx[~known], ny[~known]
            nx, first = np.unique(nx, return_index=True)
            fx, fy = nx, ny[first]
        xs_all = np.flatnonzero(mate >= 0)
        ys_all = mate[xs_all]
        if np.any(self._alpha[i, xs_all] != xs_all):
            raise SewError(f"a{i}-sew: darts {xs_all[self._alpha[i, xs_all] != xs_all][:8]} "
                           f"are not a{i}-free")
        return xs_all, ys_all

    @staticmethod
    def _pair_up(mate: np.ndarray, fx: np.ndarray, fy: np.ndarray) -> None:
        """Record x <-> y for new pairs; raise if a dart would get two mates."""
        if np.any(fx == fy):
            raise SewError("cannot sew a dart to itself")
        both = np.concatenate([fx, fy])
        other = np.concatenate([fy, fx])
        order = np.argsort(both, kind="stable")
        b, o = both[order], other[order]
        dup = b[1:] == b[:-1]
        if np.any(dup & (o[1:] != o[:-1])) or np.any((mate[b] >= 0) & (mate[b] != o)):
            raise SewError("the sewing would give a dart two neighbours")
        mate[b] = o

    def is_sewable(self, d1: DartLike, d2: DartLike, i: int) -> bool:
        """Whether :meth:`sew` would succeed for all the given pairs together."""
        try:
            self._sew_pairs(d1, d2, i)
        except SewError:
            return False
        return True

    def sew(self, d1: DartLike, d2: DartLike, i: int) -> None:
        """i-sew the orbits of d1 and d2 (whole-orbit sewing that keeps validity).

        Raises:
            SewError: if the orbits are not i-free or not isomorphic.
        """
        xs, ys = self._sew_pairs(d1, d2, i)
        self._alpha[i, xs] = ys
        self._alpha[i, ys] = xs
        self._touch()

    def unsew(self, d: DartLike, i: int) -> None:
        """i-unsew the orbit of d under the alphas j with |i − j| ≥ 2.

        Raises:
            SewError: if a dart of that orbit is i-free.
        """
        self._check_alpha(i)
        js = tuple(j for j in range(self.dim + 1) if abs(i - j) >= 2)
        ds = self._closure(self._as_darts(d), js)
        others = self._alpha[i, ds]
        if np.any(others == ds):
            raise SewError(f"a{i}-unsew: darts {ds[others == ds][:8].tolist()} are a{i}-free")
        self._alpha[i, ds] = ds
        self._alpha[i, others] = others
        self._touch()

    # --------------------------------------------------------------------- validity

    def is_valid(self, raise_: bool = False) -> bool:
        """Check every G-map condition on alive darts, vectorised.

        αi maps alive darts to alive darts; αi is an involution; αi∘αj is an involution for
        0 ≤ i < i+2 ≤ j ≤ n.

        Raises:
            InvalidGMapError: naming the offending darts, if ``raise_`` and not valid.
        """
        problem = first_violation(self.alphas, self.alive, self.darts())
        if problem is None:
            return True
        if raise_:
            raise InvalidGMapError(*problem)
        return False

    # ------------------------------------------------------------------- embeddings

    def add_embedding(
        self,
        name: str,
        type_: str,
        orbit: str | Iterable[int],
        default: object = None,
        values: np.ndarray | None = None,
    ) -> Embedding:
        """Declare an embedding (values filled with the default unless given).

        Args:
            name: embedding name.
            type_: ``bool int float vec3 mat3``.
            orbit: a cell name or alpha indices.
            default: value for cells that get no other value.
            values: optional array (cells, *item shape) in cell-id order.
        """
        key = self.orbit_type(orbit)
        index = self.cell_index(key)
        emb = Embedding(name, type_, key, coerce_default(type_, default),
                        np.empty(0), index.labels, index.version)
        emb.values = emb.blank(index.count)
        if values is not None:
            vals = np.asarray(values)
            if vals.shape[0] != index.count:
                raise ValueError(f"embedding {name}: {vals.shape[0]} values for "
                                 f"{index.count} cells")
            emb.values[...] = vals
        self.embeddings[name] = emb
        return emb

    def embedding(self, name: str) -> Embedding:
        """An embedding, re-indexed to the current topology if needed."""
        emb = self.embeddings[name]
        if emb.version != self.version:
            emb.transfer(self.cell_index(emb.orbit))
        return emb

    def values(self, name: str) -> np.ndarray:
        """The values array of an embedding (cells, *item shape), current topology."""
        return self.embedding(name).values

    def set_values(self, name: str, values: np.ndarray) -> None:
        """Replace all values of an embedding (shape (cells, *item shape))."""
        emb = self.embedding(name)
        vals = np.asarray(values, dtype=emb.values.dtype)
        if vals.shape != emb.values.shape:
            raise ValueError(f"embedding {name}: expected shape {emb.values.shape}, "
                             f"got {vals.shape}")
        emb.values = vals.copy()

    def dart_values(self, name: str, darts: DartLike) -> np.ndarray:
        """The embedding value seen from each dart: values[labels[darts]]."""
        emb = self.embedding(name)
        return emb.values[emb.labels[np.asarray(darts, dtype=np.int64)]]

    def _sync_embeddings(self) -> None:
        """Bring every embedding to the current topology (values move through the darts
        alive before and after, so several changes may pass between two syncs)."""
        for name in self.embeddings:
            self.embedding(name)

    # -------------------------------------------------------------------------- misc

    def _repr_html_(self) -> str:
        """A notebook's view: darts, cells and embeddings, and a preview of the edges when
        matplotlib is installed (:mod:`~gmrules.engine.gmap.html`)."""
        from gmrules.engine.gmap.html import gmap_html

        return gmap_html(self)

    def __repr__(self) -> str:
        cells = ", ".join(f"#{i}-cells={c}" for i, c in self.n_cells().items())
        return f"GMap(dim={self.dim}, #Darts={self.n_darts}, {cells}, #ccs={self.n_components()})"
