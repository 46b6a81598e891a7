"""Incomplete Cholesky IC(0): a preconditioner for conjugate gradients on SPD matrices.

For a symmetric positive definite A (n × n, CSR), IC(0) computes a lower-triangular L with
the sparsity pattern of A's lower triangle such that L Lᵀ ≈ A (exact on that pattern: the
fill-in the full factorisation would add is dropped; Saad, *Iterative Methods for Sparse
Linear Systems*, 2003, §10.3.4, row-oriented).  For matrices that are not M-matrices (the
stiffness of elasticity) a pivot may become ≤ 0; then the factorisation is restarted on
A + α diag(A) with α = 1e-3, doubled at each failure (Manteuffel's shift, 1980), so that it
always exists.  Applying it, z = (L Lᵀ)⁻¹ r, is one forward and one backward substitution.

The loops are numba functions over rows (the factorisation is sequential by nature); no
Python loop runs per row.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

__all__ = ["IC0", "ichol0"]

ArrayF = npt.NDArray[np.float64]
ArrayI = npt.NDArray[np.int64]

MAX_SHIFTS = 30
"""Most shifted restarts before the factorisation gives up (α reaches 1e-3 · 2²⁹)."""


@numba.njit(cache=True)
def _factor(indptr: ArrayI, indices: ArrayI, data: ArrayF, diag: ArrayF, alpha: float
            ) -> tuple[ArrayF, bool]:
    """L's values on the lower pattern (indptr, indices sorted, the diagonal last in each
    row) of A + α diag(A); False when a pivot is ≤ 0."""
    n = indptr.size - 1
    val = data.copy()
    for i in range(n):
        end = indptr[i + 1] - 1  # the diagonal entry
        val[end] += alpha * diag[i]
        for p in range(indptr[i], end):
            k = indices[p]
            # val[p] = (a_ik − Σ_{j<k} l_ij l_kj) / l_kk, rows i and k merged on j < k
            s = val[p]
            q, qk = indptr[i], indptr[k]
            qe, qke = p, indptr[k + 1] - 1
            while q < qe and qk < qke:
                a, b = indices[q], indices[qk]
                if a == b:
                    s -= val[q] * val[qk]
                    q += 1
                    qk += 1
                elif a < b:
                    q += 1
                else:
                    qk += 1
            val[p] = s / val[indptr[k + 1] - 1]
        d = val[end]
        for p in range(indptr[i], end):
            d -= val[p] * val[p]
        if not d > 0.0:
            return val, False
        val[end] = np.sqrt(d)
    return val, True


@numba.njit(cache=True)
def _solve(indptr: ArrayI, indices: ArrayI, val: ArrayF, r: ArrayF) -> ArrayF:
    """(L Lᵀ)⁻¹ r: L y = r by rows, then Lᵀ z = y by columns of Lᵀ (rows of L)."""
    n = indptr.size - 1
    y = r.copy()
    for i in range(n):
        end = indptr[i + 1] - 1
        s = y[i]
        for p in range(indptr[i], end):
            s -= val[p] * y[indices[p]]
        y[i] = s / val[end]
    for i in range(n - 1, -1, -1):
        end = indptr[i + 1] - 1
        y[i] /= val[end]
        yi = y[i]
        for p in range(indptr[i], end):
            y[indices[p]] -= val[p] * yi
    return y


@dataclass(frozen=True)
class IC0:
    """An IC(0) factor: L (n × n lower triangular, CSR arrays) and the shift α it used.

    Calling it applies the preconditioner: ``ic(r)`` = (L Lᵀ)⁻¹ r, r (n,) → (n,).
    """

    indptr: ArrayI
    indices: ArrayI
    values: ArrayF
    shift: float

    def __call__(self, r: ArrayF) -> ArrayF:
        return _solve(self.indptr, self.indices, self.values,
                      np.ascontiguousarray(r, dtype=np.float64))


def ichol0(a: Any) -> IC0:
    """IC(0) of the symmetric positive definite sparse matrix ``a`` (n × n; only its lower
    triangle is read).

    Raises:
        ValueError: ``a`` is not square, has a diagonal entry ≤ 0 or missing, or no shift
            up to 1e-3 · 2^(MAX_SHIFTS − 1) gives positive pivots.
    """
    import scipy.sparse as sp  # lazily: scipy costs ~0.2 s at start-up

    if a.shape[0] != a.shape[1]:
        raise ValueError(f"IC(0) needs a square matrix, got {a.shape}")
    low = sp.tril(sp.csr_matrix(a), format="csr")
    low.sum_duplicates()
    low.sort_indices()
    diag = low.diagonal()
    indptr, indices = low.indptr.astype(np.int64), low.indices.astype(np.int64)
    last = indptr[1:] - 1
    if np.any(np.diff(indptr) == 0) or np.any(indices[last] != np.arange(a.shape[0])) \
            or np.any(diag <= 0):
        raise ValueError("IC(0) needs a positive diagonal entry in every row")
    data = low.data.astype(np.float64)
    alpha = 0.0
    for attempt in range(MAX_SHIFTS + 1):
        val, ok = _factor(indptr, indices, data, diag, alpha)
        if ok:
            return IC0(indptr, indices, val, alpha)
        alpha = 1e-3 if attempt == 0 else 2 * alpha
    raise ValueError("IC(0) found no positive pivots, even shifted")
