"""Memory budgets: how many bytes a mesh or a rewrite round needs, checked before allocating.

A G-map's memory is proportional to its darts.  The estimates below are bytes per dart,
made of the arrays the engine really allocates, with constants measured with
``tracemalloc`` on grids, boxes and polylines (``tests/hostile/test_hostile_sizes.py``
checks that a small grid's estimate stays within :data:`ESTIMATE_FACTOR` of its measured
footprint):

- **storage**: the alphas, int32 (n+1) per dart, and the alive mask, 1 byte:
  ``4 (n + 1) + 1``;
- **cell indexes**: 4 bytes (int32 label) per dart per orbit type in use; the mesh commands
  use every cell type and the components (n + 2 types), and the union-find scratch of one
  more;
- **embeddings**: ``pos`` (24 bytes per vertex) and the mesh's point data, which the
  builder's constant includes;
- **builder temporaries** (:data:`BUILD_TEMPORARIES`): the generator's points and cells,
  each dart's point (int64), the facet instances (sorted vertices, darts and slot keys,
  int64), the lexsort of the facet keys and the mate table; freed before the cell indexes
  are built.  Measured (numpy's peak under ``tracemalloc``, plus the cell indexes, which
  numba allocates out of its sight), building and indexing every cell:
  144 B/dart (1D, ``line:20000``), 155-157 (2D, 100×100 quads and triangles), 99 (3D,
  ``box:8x8x8:tet``);
- **a rewrite round** (:data:`ROUND_TEMPORARIES`): matching, the new dart block, moving
  every embedding and rebuilding the cell indexes of the G-map after the round.  Measured
  peaks over the std rules (split_edge, triangle_1to3, sierpinski, tet_1to4): 53-90 bytes
  per dart of the G-map after the round.

The limit is the available memory (``MemAvailable`` of ``/proc/meminfo``, the cgroup's
``memory.max`` less ``memory.current`` when that is lower; else the free physical pages), or
the ``--max-memory`` size when one is given, which replaces it.  Whatever the memory, a
G-map holds at most 2**31 - 1 darts (int32 alphas).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from gmrules.engine.errors import MemoryBudgetError

__all__ = [
    "BUILD_TEMPORARIES",
    "ESTIMATE_FACTOR",
    "MAX_DARTS",
    "ROUND_TEMPORARIES",
    "MemoryBudget",
    "available_memory",
    "format_bytes",
    "mesh_bytes_per_dart",
    "parse_size",
    "round_bytes",
]

#: the most darts a G-map can hold: alphas are int32
MAX_DARTS = 2**31 - 1
#: builder temporaries per dart by dimension (bytes), the measured peaks rounded up
BUILD_TEMPORARIES = {1: 144, 2: 152, 3: 92}
#: a rewrite round's temporaries per dart of the G-map after the round (bytes)
ROUND_TEMPORARIES = 96
#: the estimates are at least the measured footprint and at most this factor above it
ESTIMATE_FACTOR = 1.5
#: below this many bytes a rewrite round is not checked against the available memory
#: (reading /proc/meminfo every step would cost more than the round); a --max-memory
#: size is always checked
SMALL_ROUND = 16 << 20

_UNITS = {"": 1, "B": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


def storage_bytes_per_dart(dim: int) -> int:
    """Bytes per dart of the alphas (int32, n + 1 of them) and the alive mask."""
    return 4 * (dim + 1) + 1


def index_bytes_per_dart(orbit_types: int) -> int:
    """Bytes per dart of ``orbit_types`` cell indexes (int32 labels) and one union-find."""
    return 4 * (orbit_types + 1)


def mesh_bytes_per_dart(dim: int) -> int:
    """Peak bytes per dart of building an n-G-map from a mesh and indexing all its cells.

    The builder's temporaries are freed before the cell indexes are built, so the peak is
    the storage plus the larger of the two.
    """
    return storage_bytes_per_dart(dim) + max(BUILD_TEMPORARIES[dim],
                                             index_bytes_per_dart(dim + 2))


def round_bytes(darts_after: int, orbit_types: int) -> int:
    """Peak bytes a rewrite round allocates, for a G-map of ``darts_after`` darts after it
    with ``orbit_types`` cell indexes to rebuild."""
    return darts_after * (ROUND_TEMPORARIES + index_bytes_per_dart(orbit_types))


def parse_size(text: str) -> int:
    """Bytes of a size such as ``2G``, ``512M``, ``1.5GB``, ``100000`` (powers of 1024).

    Raises:
        ValueError: not a positive size.
    """
    m = re.fullmatch(r"\s*(\d+(?:\.\d*)?)\s*([KMGT]?)(?:i?B)?\s*", text, re.IGNORECASE)
    if m is None or float(m[1]) <= 0:
        raise ValueError(f"expected a size such as 2G, 512M or 100000 (bytes), got {text!r}")
    return int(float(m[1]) * _UNITS[m[2].upper()])


def format_bytes(n: float) -> str:
    """``1.5 GiB``-style text for a byte count."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def _meminfo(path: Path = Path("/proc/meminfo")) -> int | None:
    try:
        text = path.read_text()
    except OSError:
        return None
    m = re.search(r"^MemAvailable:\s+(\d+)\s+kB", text, re.MULTILINE)
    return int(m[1]) * 1024 if m else None


def _cgroup(root: Path = Path("/sys/fs/cgroup")) -> int | None:
    try:
        limit = (root / "memory.max").read_text().strip()
        used = int((root / "memory.current").read_text())
    except (OSError, ValueError):
        return None
    return None if limit == "max" or not limit.isdigit() else max(int(limit) - used, 0)


def available_memory() -> tuple[int | None, str]:
    """(bytes available, where that number comes from), or (None, ...) when unknown."""
    found = [(v, src) for v, src in ((_meminfo(), "MemAvailable"), (_cgroup(), "cgroup"))
             if v is not None]
    if found:
        return min(found)
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "free pages"
    except (ValueError, OSError, AttributeError):
        return None, "unknown"


@dataclass(frozen=True)
class MemoryBudget:
    """How much memory meshes and rewrites may take.

    Attributes:
        max_bytes: the ``--max-memory`` size, replacing the available memory as the limit;
            ``None``: the available memory when the check runs.
    """

    max_bytes: int | None = None

    def limit(self) -> tuple[int | None, str]:
        """(bytes allowed, a description of them)."""
        if self.max_bytes is not None:
            return self.max_bytes, "--max-memory"
        got, source = available_memory()
        return got, f"available memory ({source})"

    def check(self, what: str, darts: int, needed: int, held: int = 0) -> None:
        """Refuse ``what`` if it needs more darts than int32 allows or more bytes than the
        limit.

        Args:
            what: what would be built, for the message.
            darts: the darts it would have.
            needed: the bytes it would allocate.
            held: the bytes already held (counted against ``max_bytes`` only; the
                available memory already excludes them).

        Raises:
            MemoryBudgetError: with the estimate in the message.
        """
        if darts > MAX_DARTS:
            raise MemoryBudgetError(
                f"{what} would need {darts:,} darts (about {format_bytes(needed)}), more than "
                f"a G-map holds ({MAX_DARTS:,}, int32 alphas); use fewer cells or rounds",
                what, darts, needed, 0)
        if self.max_bytes is None and needed < SMALL_ROUND:
            return
        limit, source = self.limit()
        if limit is None:
            return
        total = needed + (held if self.max_bytes is not None else 0)
        if total > limit:
            way = ("raise --max-memory" if self.max_bytes is not None else
                   "give --max-memory SIZE (e.g. --max-memory 8G) if the estimate is too "
                   "cautious")
            raise MemoryBudgetError(
                f"{what} would need {darts:,} darts, about {format_bytes(total)}, more than "
                f"the {format_bytes(limit)} of {source}; use fewer cells or rounds, or {way}",
                what, darts, total, limit)
