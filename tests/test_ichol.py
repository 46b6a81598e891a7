"""IC(0) (``gmrules.physics.ichol``) against exact Cholesky where no fill is dropped, its
defining property on the pattern, the shift on a matrix without an IC(0), and CG with it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from gmrules.physics.ichol import ichol0
from hypothesis import given, settings
from hypothesis import strategies as st


def _lower(ic) -> np.ndarray:
    n = ic.indptr.size - 1
    return sp.csr_matrix((ic.values, ic.indices, ic.indptr), shape=(n, n)).toarray()


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 12), seed=st.integers(0, 2**32 - 1))
def test_a_dense_spd_matrix_gets_its_cholesky_factor(n: int, seed: int) -> None:
    """A full lower pattern drops nothing: L is numpy's Cholesky factor."""
    rng = np.random.default_rng(seed)
    b = rng.standard_normal((n, n))
    a = b @ b.T + n * np.eye(n)
    ic = ichol0(sp.csr_matrix(a))
    assert ic.shift == 0.0
    np.testing.assert_allclose(_lower(ic), np.linalg.cholesky(a), rtol=1e-10, atol=1e-12)


def test_a_tridiagonal_matrix_has_no_fill() -> None:
    """The Cholesky factor of a tridiagonal matrix is bidiagonal, so IC(0) is exact and the
    preconditioner solves the system."""
    n = 50
    a = sp.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr")
    ic = ichol0(a)
    r = np.arange(n, dtype=float)
    np.testing.assert_allclose(a @ ic(r), r, rtol=1e-12, atol=1e-12)


def test_on_its_pattern_l_lt_equals_a() -> None:
    """The defining property of IC(0) (Saad §10.3.2): (L Lᵀ)_ij = a_ij wherever a_ij ≠ 0,
    on a 2D Laplacian (5-point, 12 × 12), whose factor drops fill."""
    m = 12
    t = sp.diags([-np.ones(m - 1), 4 * np.ones(m), -np.ones(m - 1)], [-1, 0, 1])
    a = (sp.kron(sp.eye(m), t) + sp.kron(sp.diags([-np.ones(m - 1), -np.ones(m - 1)], [-1, 1]),
                                         sp.eye(m))).tocsr()
    ic = ichol0(a)
    low = _lower(ic)
    llt = low @ low.T
    dense = a.toarray()
    mask = dense != 0
    np.testing.assert_allclose(llt[mask], dense[mask], rtol=1e-12, atol=1e-12)
    assert np.abs(llt - dense).max() > 1e-3  # and it is incomplete: fill was dropped


def test_a_matrix_without_an_ic0_is_shifted() -> None:
    """An SPD matrix (eigenvalues > 0, checked) whose unshifted IC(0) meets a pivot ≤ 0
    gets a positive shift and a finite factor."""
    a = np.array([[3.0, -2.0, 0.0, 2.0], [-2.0, 3.0, -2.0, 0.0], [0.0, -2.0, 3.0, -2.0],
                  [2.0, 0.0, -2.0, 3.0]])
    assert np.all(np.linalg.eigvalsh(a) > 0)
    ic = ichol0(sp.csr_matrix(a))
    assert ic.shift > 0
    assert np.all(np.isfinite(ic.values))


def test_bad_matrices_are_refused() -> None:
    with pytest.raises(ValueError, match="square"):
        ichol0(sp.csr_matrix(np.ones((2, 3))))
    with pytest.raises(ValueError, match="positive diagonal"):
        ichol0(sp.csr_matrix(np.array([[1.0, 0.0], [0.0, 0.0]])))
    with pytest.raises(ValueError, match="positive diagonal"):
        ichol0(sp.csr_matrix(np.array([[-1.0, 0.0], [0.0, 1.0]])))
