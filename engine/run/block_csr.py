"""Sparse matrices from the blocks that derivative kernels write per row.

A derivative kernel (:class:`~gmrules.engine.compile.backend_derivative.DerivativeProgram`)
writes, for every row, store s and read cell k, a T×M block: ``blocks[row, s, :, k, :]``.
Each block belongs at (written cell p, read cell q) of a matrix of ``rows · T`` by
``cols · M`` entries, cell-major (entry ``T p + a``, ``M q + b``).  :func:`block_pattern`
builds, once per topology, the CSR pattern of the kept blocks (the distinct (p, q) pairs)
and, for each kernel, the data position of every entry it writes, in the kernel's own flat
order (``nnz`` for an entry that is dropped); :func:`assemble` sums the entries into place
with one numba loop per kernel (:func:`~gmrules.engine.compile.backend_derivative.
scatter_add`).  Everything is vectorised: no Python loop over rows or cells.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gmrules.engine.compile.backend_derivative import scatter_add

__all__ = ["BlockPattern", "Blocks", "assemble", "block_pattern"]


@dataclass(frozen=True)
class Blocks:
    """Where one kernel's blocks go.

    Attributes:
        targets: the written cell of every (row, store, read cell), int64 (n, S, K).
        reads: the read cell of every (row, store, read cell), int64 (n, S, K).
        keep: False for the blocks to drop (overwritten later), bool (n, S, K).
    """

    targets: np.ndarray
    reads: np.ndarray
    keep: np.ndarray


@dataclass(frozen=True)
class BlockPattern:
    """A CSR pattern and where each kernel's entries land in its data.

    Attributes:
        shape: (rows · T, cols · M).
        indptr, indices: the CSR structure (int32 where it fits, as scipy would choose).
        where: per kernel, the data position of each entry, flat in the kernel's order
            (n, S, T, K, M); ``nnz`` for a dropped entry.
    """

    shape: tuple[int, int]
    indptr: np.ndarray
    indices: np.ndarray
    where: tuple[np.ndarray, ...]

    @property
    def nnz(self) -> int:
        return int(self.indices.size)


def block_pattern(rows: int, cols: int, t: int, m: int, kernels: list[Blocks]
                  ) -> BlockPattern:
    """The pattern of the kept blocks of ``kernels`` in a (rows·t, cols·m) matrix."""
    every = np.concatenate([b.targets.ravel() * cols + b.reads.ravel() for b in kernels]) \
        if kernels else np.zeros(0, np.int64)
    kept = np.concatenate([b.keep.ravel() for b in kernels]) if kernels \
        else np.zeros(0, bool)
    blocks, inverse = np.unique(every[kept], return_inverse=True)
    bp, bq = blocks // max(cols, 1), blocks % max(cols, 1)
    per_row = np.bincount(bp, minlength=rows)
    start = np.zeros(rows + 1, dtype=np.int64)
    np.cumsum(per_row, out=start[1:])
    rank = np.arange(blocks.size) - start[bp]
    indptr = np.zeros(rows * t + 1, dtype=np.int64)
    np.cumsum(np.repeat(m * per_row, t), out=indptr[1:])
    a, b = np.arange(t), np.arange(m)
    # entry (block u, row a, column b) -> indptr[t p_u + a] + m rank_u + b
    entry = (indptr[t * bp[:, None] + a][:, :, None] + m * rank[:, None, None]
             + b[None, None, :])  # (U, t, m)
    nnz = int(indptr[-1])
    indices = np.empty(nnz, dtype=np.int64)
    indices[entry.ravel()] = np.broadcast_to(m * bq[:, None, None] + b[None, None, :],
                                             entry.shape).ravel()
    slot = np.full(every.size, -1, dtype=np.int64)
    slot[np.flatnonzero(kept)] = inverse.ravel()
    index = np.int32 if max(rows * t, cols * m, nnz) < 2**31 else np.int64
    where, offset = [], 0
    for k in kernels:
        n, s, kk = k.targets.shape
        u = slot[offset: offset + n * s * kk]
        offset += n * s * kk
        at = entry[np.maximum(u, 0)] if blocks.size else np.empty((u.size, t, m), np.int64)
        at[u < 0] = nnz
        at = at.reshape(n, s, kk, t, m).transpose(0, 1, 3, 2, 4)  # the kernel's order
        where.append(np.ascontiguousarray(at, dtype=index).ravel())
    return BlockPattern((rows * t, cols * m), indptr.astype(index), indices.astype(index),
                        tuple(where))


def assemble(pattern: BlockPattern, blocks: list[np.ndarray]) -> Any:
    """The CSR matrix of the kernels' ``blocks`` (in the order of ``pattern.where``)."""
    import scipy.sparse as sp  # here: explicit runs never import scipy

    data = np.zeros(pattern.nnz + 1)
    for where, values in zip(pattern.where, blocks, strict=True):
        scatter_add(data, where, values.reshape(-1))
    return sp.csr_matrix((data[:pattern.nnz], pattern.indices.copy(), pattern.indptr.copy()),
                         shape=pattern.shape)
