"""Mass-spring force kernels on flat arrays (structure of arrays, in the style of warp.sim).

Conventions: ``x``, ``v`` have shape (N, 3) (positions in m, velocities in m/s).  A spring
``s`` joins vertices ``i[s]`` and ``j[s]`` (integer arrays of shape (S,)), with stiffness
``k[s]`` (N/m), rest length ``l0[s]`` (m) and damping ``kd[s]`` (N·s/m); scalars broadcast.
``d = x[j] − x[i]``, ``L = |d|``, ``d̂ = d / L``.  Per-spring forces are the force **on i**; the
force on j is its opposite, so every kernel conserves linear momentum.  Forces in N, energy in J.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    import scipy.sparse as sp

__all__ = [
    "damping_forces",
    "eval_springs",
    "gravity_forces",
    "hooke_forces",
    "provot_strain_limit",
    "scatter_spring_forces",
    "spring_energy",
    "spring_jacobian_blocks",
    "spring_stiffness_matrix",
    "spring_stiffness_matvec",
    "viscosity_forces",
]

ArrayF = npt.NDArray[np.float64]
ArrayI = npt.NDArray[np.integer]

_TINY = 1e-300


def _directions(x: ArrayF, i: ArrayI, j: ArrayI) -> tuple[ArrayF, ArrayF]:
    """Return (d, L): d = x[j] − x[i] of shape (S, 3), L = |d| of shape (S,)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"positions must have shape (N, dim), got {x.shape}")
    i = np.asarray(i)
    j = np.asarray(j)
    if i.shape != j.shape or i.ndim != 1:
        raise ValueError(
            f"spring indices i, j must be 1-D of equal shape, got {i.shape}, {j.shape}"
        )
    d = x[j] - x[i]
    return d, np.linalg.norm(d, axis=1)


def _unit(d: ArrayF, L: ArrayF) -> ArrayF:
    if np.any(L <= 0.0):
        bad = np.flatnonzero(L <= 0.0)[:10]
        raise ValueError(f"springs of zero length have no direction: {bad.tolist()}")
    return d / L[:, None]


def hooke_forces(x: ArrayF, i: ArrayI, j: ArrayI, k: ArrayF | float, l0: ArrayF | float) -> ArrayF:
    """Hooke spring forces on the first endpoint: f_i = k (L − l0) d̂ (f_j = −f_i).

    Args:
        x: Positions, shape (N, 3), m.
        i, j: Endpoints, shape (S,).
        k: Stiffness, shape (S,) or scalar, N/m.
        l0: Rest length, shape (S,) or scalar, m.

    Returns:
        Force on ``i[s]``, shape (S, 3), N.
    """
    d, L = _directions(x, i, j)
    # Hooke's law; attractive when stretched (L > l0)
    return (np.asarray(k) * (L - np.asarray(l0)))[:, None] * _unit(d, L)


def damping_forces(x: ArrayF, v: ArrayF, i: ArrayI, j: ArrayI, kd: ArrayF | float) -> ArrayF:
    """Spring (Voigt) damping on the first endpoint: f_i = kd ((v_j − v_i)·d̂) d̂.

    It opposes the rate of elongation only, so it never damps rigid motions.

    Args:
        x: Positions, shape (N, 3), m.
        v: Velocities, shape (N, 3), m/s.
        i, j: Endpoints, shape (S,).
        kd: Damping coefficient, shape (S,) or scalar, N·s/m.

    Returns:
        Force on ``i[s]``, shape (S, 3), N.
    """
    d, L = _directions(x, i, j)
    u = _unit(d, L)
    v = np.asarray(v, dtype=np.float64)
    rate = np.einsum("sk,sk->s", v[j] - v[i], u)
    return (np.asarray(kd) * rate)[:, None] * u


def scatter_spring_forces(
    fs: ArrayF, i: ArrayI, j: ArrayI, n: int, out: ArrayF | None = None
) -> ArrayF:
    """Accumulate per-spring forces into vertices: out[i] += fs, out[j] −= fs.

    Args:
        fs: Force on ``i[s]``, shape (S, dim).
        i, j: Endpoints, shape (S,).
        n: Number of vertices N.
        out: Optional array of shape (N, dim) accumulated in place.

    Returns:
        ``out`` (or a new array), shape (N, dim), N.
    """
    dim = fs.shape[1]
    if out is None:
        out = np.zeros((n, dim))
    for c in range(dim):  # loop over the 3 components, not over springs
        out[:, c] += np.bincount(i, weights=fs[:, c], minlength=n)
        out[:, c] -= np.bincount(j, weights=fs[:, c], minlength=n)
    return out


def eval_springs(
    x: ArrayF,
    v: ArrayF,
    i: ArrayI,
    j: ArrayI,
    k: ArrayF | float,
    l0: ArrayF | float,
    kd: ArrayF | float,
    f: ArrayF | None = None,
) -> ArrayF:
    """Hooke plus damping forces of all springs, summed per vertex (warp.sim ``eval_springs``).

    Args:
        x: Positions, shape (N, 3), m.
        v: Velocities, shape (N, 3), m/s.
        i, j: Endpoints, shape (S,).
        k: Stiffness, (S,) or scalar, N/m.
        l0: Rest length, (S,) or scalar, m.
        kd: Damping, (S,) or scalar, N·s/m (0 for none).
        f: Optional force array of shape (N, 3) accumulated in place.

    Returns:
        Per-vertex force, shape (N, 3), N (``f`` itself when given).
    """
    d, L = _directions(x, i, j)
    u = _unit(d, L)
    v = np.asarray(v, dtype=np.float64)
    rate = np.einsum("sk,sk->s", v[j] - v[i], u)
    mag = np.asarray(k) * (L - np.asarray(l0)) + np.asarray(kd) * rate
    return scatter_spring_forces(mag[:, None] * u, np.asarray(i), np.asarray(j), len(x), f)


def gravity_forces(m: ArrayF, g: ArrayF | tuple[float, float, float] = (0.0, -9.81, 0.0)) -> ArrayF:
    """Weight m g.

    Args:
        m: Vertex masses, shape (N,), kg.
        g: Gravitational acceleration, shape (3,), m/s².

    Returns:
        Shape (N, 3), N.
    """
    return np.asarray(m, dtype=np.float64)[:, None] * np.asarray(g, dtype=np.float64)[None, :]


def viscosity_forces(v: ArrayF, c: ArrayF | float) -> ArrayF:
    """Ambient (air) viscosity −c v.

    Args:
        v: Velocities, shape (N, 3), m/s.
        c: Coefficient, scalar or shape (N,), N·s/m; must be ≥ 0.

    Returns:
        Shape (N, 3), N.
    """
    c = np.asarray(c, dtype=np.float64)
    if np.any(c < 0.0):
        raise ValueError("viscosity coefficient c must be >= 0 N·s/m")
    v = np.asarray(v, dtype=np.float64)
    return -(c[:, None] if c.ndim == 1 else c) * v


def spring_energy(x: ArrayF, i: ArrayI, j: ArrayI, k: ArrayF | float, l0: ArrayF | float) -> float:
    """Total potential energy ½ Σ k (L − l0)², J (its gradient is −f of :func:`hooke_forces`)."""
    _, L = _directions(x, i, j)
    return float(0.5 * np.sum(np.asarray(k) * (L - np.asarray(l0)) ** 2))


def spring_jacobian_blocks(
    x: ArrayF, i: ArrayI, j: ArrayI, k: ArrayF | float, l0: ArrayF | float
) -> ArrayF:
    """Stiffness blocks of Hooke springs, K = k [(1 − l0/L)(I − d̂d̂ᵀ) + d̂d̂ᵀ].

    With f_i = k (L − l0) d̂:  ∂f_i/∂x_j = ∂f_j/∂x_i = K and ∂f_i/∂x_i = ∂f_j/∂x_j = −K (e.g.
    Baraff & Witkin 1998, §5; Choi & Ko 2002).  So K is the spring's block of the stiffness
    matrix −∂f/∂x; it is positive semi-definite when L ≥ l0 (stretched springs) and has a
    negative transverse part when compressed.

    Args:
        x: Positions, shape (N, 3), m.
        i, j: Endpoints, shape (S,).
        k: Stiffness, (S,) or scalar, N/m.
        l0: Rest length, (S,) or scalar, m.

    Returns:
        Shape (S, 3, 3), N/m.
    """
    d, L = _directions(x, i, j)
    u = _unit(d, L)
    dim = u.shape[1]
    S = np.broadcast_to(np.asarray(k, dtype=np.float64), L.shape)
    uu = u[:, :, None] * u[:, None, :]
    a = 1.0 - np.asarray(l0) / L
    eye = np.eye(dim)[None]
    return S[:, None, None] * (a[:, None, None] * (eye - uu) + uu)


def spring_stiffness_matrix(blocks: ArrayF, i: ArrayI, j: ArrayI, n: int) -> sp.csr_matrix:
    """Assemble the global stiffness K = −∂f/∂x, sparse of shape (dim·N, dim·N), N/m.

    Block (i, i) and (j, j) get +K_s, blocks (i, j) and (j, i) get −K_s; DOF order is
    vertex-major (x0, y0, z0, x1, ...), matching ``u.reshape(-1)`` for u of shape (N, dim).
    """
    import scipy.sparse as sp  # here: importing scipy costs ~0.1 s at start-up

    dim = blocks.shape[1]
    i = np.asarray(i)
    j = np.asarray(j)
    a = np.arange(dim)
    rows_i = (i[:, None, None] * dim + a[None, :, None]) * np.ones((1, 1, dim), dtype=int)
    cols_i = (i[:, None, None] * dim + a[None, None, :]) * np.ones((1, dim, 1), dtype=int)
    rows_j = rows_i + (j - i)[:, None, None] * dim
    cols_j = cols_i + (j - i)[:, None, None] * dim
    rows = np.concatenate([rows_i, rows_j, rows_i, rows_j]).ravel()
    cols = np.concatenate([cols_i, cols_j, cols_j, cols_i]).ravel()
    vals = np.concatenate([blocks, blocks, -blocks, -blocks]).ravel()
    return sp.csr_matrix((vals, (rows, cols)), shape=(dim * n, dim * n))


def spring_stiffness_matvec(
    x: ArrayF, i: ArrayI, j: ArrayI, k: ArrayF | float, l0: ArrayF | float
) -> Callable[[ArrayF], ArrayF]:
    """Matrix-free K u for springs (K = −∂f/∂x), for :mod:`gmrules.physics.stability`.

    Returns:
        A function u ↦ K u for u of shape (N, 3), returning shape (N, 3), N.
    """
    K = spring_jacobian_blocks(x, i, j, k, l0)
    i = np.asarray(i)
    j = np.asarray(j)
    n = len(x)

    def matvec(u: ArrayF) -> ArrayF:
        # force on i from relative displacement: K (u_i − u_j) into i, opposite into j
        fs = np.einsum("sab,sb->sa", K, u[i] - u[j])
        return scatter_spring_forces(fs, i, j, n)

    return matvec


def provot_strain_limit(
    x: ArrayF,
    i: ArrayI,
    j: ArrayI,
    l0: ArrayF | float,
    tau_c: float = 0.1,
    fixed: npt.NDArray[np.bool_] | None = None,
    iterations: int = 10,
) -> ArrayF:
    """Provot's deformation constraint: shorten springs whose elongation exceeds τc.

    Provot 1995 ("Deformation constraints in a mass-spring model to describe rigid cloth
    behavior", Graphics Interface, §4): a spring with (L − l0)/l0 > τc has its endpoints moved
    towards each other along d̂ until L = (1 + τc) l0 — each by half the excess, or the free one
    by the full excess when the other is fixed; springs with both ends fixed are left alone.
    Here the corrections are applied Jacobi-style: in each iteration all over-stretched springs
    are corrected at once from the same positions, and a vertex moves by the mean of the
    corrections it receives (so that shared vertices do not overshoot).  One iteration makes
    an isolated spring exact; a few sweeps fix the mild, local over-stretch of a time step,
    but the averaging makes corrections spread diffusively, so a long chain that is
    over-stretched everywhere needs O(n²) sweeps (a 5-spring chain at 100 % strain: ~400 for
    1e-5 m).  Velocities are the caller's business
    (Provot updates them from the corrected positions).

    Args:
        x: Positions, shape (N, 3), m (not modified).
        i, j: Endpoints, shape (S,).
        l0: Rest length, (S,) or scalar, m.
        tau_c: Largest allowed elongation (L − l0)/l0, e.g. 0.1 for 10 %.
        fixed: Optional boolean mask of shape (N,); fixed vertices never move.
        iterations: Number of Jacobi sweeps (stops early when nothing is over-stretched).

    Returns:
        Corrected positions, shape (N, 3), m.
    """
    if not (np.isfinite(tau_c) and tau_c >= 0.0):
        raise ValueError(f"tau_c must be finite and >= 0, got {tau_c!r}")
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations!r}")
    x = np.array(x, dtype=np.float64)
    i = np.asarray(i)
    j = np.asarray(j)
    n = len(x)
    free = np.ones(n, bool) if fixed is None else ~np.asarray(fixed, dtype=bool)
    if free.shape != (n,):
        raise ValueError(f"fixed must have shape ({n},), got {free.shape}")
    l0 = np.broadcast_to(np.asarray(l0, dtype=np.float64), i.shape)
    fi = free[i].astype(np.float64)
    fj = free[j].astype(np.float64)
    both = fi + fj
    # share of the excess taken by each endpoint: ½/½, or 1/0 when one end is fixed
    wi = np.divide(fi, both, out=np.zeros_like(fi), where=both > 0)
    wj = np.divide(fj, both, out=np.zeros_like(fj), where=both > 0)
    lmax = (1.0 + tau_c) * l0
    for _ in range(iterations):
        d, L = _directions(x, i, j)
        over = (lmax < L) & (both > 0)
        if not np.any(over):
            break
        s = np.flatnonzero(over)
        excess = ((L[s] - lmax[s]) / L[s])[:, None] * d[s]  # shortening vector along d
        corr = np.zeros_like(x)
        for c in range(x.shape[1]):  # i moves towards j by its share, j towards i
            corr[:, c] = np.bincount(i[s], weights=wi[s] * excess[:, c], minlength=n)
            corr[:, c] -= np.bincount(j[s], weights=wj[s] * excess[:, c], minlength=n)
        count = np.bincount(i[s], weights=(wi[s] > 0).astype(float), minlength=n)
        count += np.bincount(j[s], weights=(wj[s] > 0).astype(float), minlength=n)
        move = count > 0
        x[move] += corr[move] / count[move, None]
    return x
