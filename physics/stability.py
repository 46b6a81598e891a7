"""Critical time step of explicit schemes: ω_max estimates and bounds (DESIGN.md §4.4).

For M ẍ = f(x), linearised about x: M ü = −K u with K = −∂f/∂x (N/m), M = diag(m) (kg).  The
highest angular frequency is ω_max = sqrt(λ_max(M⁻¹K)) (rad/s), and an explicit scheme is
stable for dt ≤ stability_factor / ω_max (see :mod:`gmrules.physics.integrators`).
Fixed vertices are handled by giving them ``inv_mass = 0``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .integrators import INTEGRATORS
from .rk_limit import rk_limit

__all__ = [
    "PowerResult",
    "critical_dt",
    "fd_matvec",
    "lanczos",
    "omega_max_power_iteration",
    "power_iteration",
    "spring_omega_bound",
]

ArrayF = npt.NDArray[np.float64]
MatVec = Callable[[ArrayF], ArrayF]


def _inv_mass(inv_mass: npt.ArrayLike, n: int) -> ArrayF:
    w = np.asarray(inv_mass, dtype=np.float64)
    if w.shape != (n,):
        raise ValueError(f"inv_mass must have shape ({n},), got {w.shape}")
    if np.any(~np.isfinite(w)) or np.any(w < 0.0):
        raise ValueError("inv_mass must be finite and >= 0 (0 for fixed vertices), 1/kg")
    return w


def omega_max_power_iteration(
    matvec: MatVec,
    inv_mass: npt.ArrayLike,
    n: int,
    iters: int = 50,
    tol: float = 1e-6,
    rng: np.random.Generator | int | None = None,
) -> float:
    """Largest angular frequency ω_max = sqrt(λ_max(M⁻¹K)) by power iteration.

    M⁻¹K is similar to the symmetric B = M^{-1/2} K M^{-1/2}; the iteration runs on B, and the
    estimate is its Rayleigh quotient wᵀBw / wᵀw, which approaches λ_max from below (so the
    estimate is a lower bound; apply a safety factor, or use :func:`spring_omega_bound`).
    It stops when the relative change of the estimate is below ``tol``.

    Args:
        matvec: u ↦ K u for u of shape (N, 3), K symmetric positive semi-definite (N/m).
        inv_mass: 1/m per vertex, shape (N,), 1/kg; 0 for fixed vertices.
        n: Number of vertices N.
        iters: Maximum number of iterations.
        tol: Relative tolerance on λ.
        rng: Generator or seed for the start vector (default: seed 0, deterministic).

    Returns:
        ω_max in rad/s (0.0 when K vanishes on the free vertices).
    """
    return power_iteration(matvec, inv_mass, n, iters, tol, rng).omega


@dataclass(frozen=True)
class PowerResult:
    """The outcome of :func:`power_iteration`.

    Attributes:
        omega: ω_max = sqrt(λ), rad/s.
        vector: the last iterate w of B = M^{-1/2} K M^{-1/2}, unit norm, shape (N, 3)
            (zero rows at fixed vertices); a start for a later estimate.
        iterations: matrix-vector products used.
        converged: whether the relative change of λ fell below ``tol``.
    """

    omega: float
    vector: ArrayF
    iterations: int
    converged: bool


def _start_vector(n: int, s: ArrayF, rng: np.random.Generator | int | None,
                  start: ArrayF | None, mix: float) -> ArrayF:
    """The unit start vector: seeded noise, or ``start`` plus ``mix`` of it (rows of fixed
    vertices zeroed).  The noise keeps a component along every eigenvector, so that a
    start that lost the top one (a stiffer spot elsewhere) still finds it."""
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(
        0 if rng is None else rng)
    w = gen.standard_normal((n, 3)) * (s > 0)
    if start is not None:
        guess = np.asarray(start, dtype=np.float64).reshape(n, 3) * (s > 0)
        gn, wn = np.linalg.norm(guess), np.linalg.norm(w)
        if gn > 0.0 and wn > 0.0:
            w = guess / gn + mix * w / wn
    norm = np.linalg.norm(w)
    return w / norm if norm > 0.0 else w


def power_iteration(
    matvec: MatVec,
    inv_mass: npt.ArrayLike,
    n: int,
    iters: int = 50,
    tol: float = 1e-6,
    rng: np.random.Generator | int | None = None,
) -> PowerResult:
    """:func:`omega_max_power_iteration`, with its last iterate (a start for :func:`lanczos`).

    Returns:
        the :class:`PowerResult`.
    """
    if iters < 1:
        raise ValueError(f"iters must be >= 1, got {iters!r}")
    s = np.sqrt(_inv_mass(inv_mass, n))[:, None]
    w = _start_vector(n, s, rng, None, 0.0)
    if not np.any(w):
        return PowerResult(0.0, w, 0, True)
    lam, done, k = 0.0, False, 0
    for k in range(1, iters + 1):
        bw = s * np.asarray(matvec(s * w), dtype=np.float64)  # B w
        lam_new = float(np.sum(w * bw))  # Rayleigh quotient, |w| = 1
        nb = np.linalg.norm(bw)
        if nb == 0.0:
            return PowerResult(0.0, w, k, True)
        w = bw / nb
        done = abs(lam_new - lam) <= tol * abs(lam_new)
        lam = lam_new
        if done:
            break
    return PowerResult(math.sqrt(max(lam, 0.0)), w, k, done)


def lanczos(
    matvec: MatVec,
    inv_mass: npt.ArrayLike,
    n: int,
    iters: int = 20,
    tol: float = 1e-6,
    rng: np.random.Generator | int | None = None,
    start: ArrayF | None = None,
    mix: float = 0.1,
) -> PowerResult:
    """ω_max by Lanczos iteration on B = M^{-1/2} K M^{-1/2}, warm-started.

    After k products the estimate is the largest Ritz value of B on the Krylov space
    span(w, Bw, …, B^{k-1}w), i.e. the largest Rayleigh quotient there: that space holds
    every power iterate from the same start, so the estimate is never below what k steps of
    :func:`power_iteration` from ``w`` give, and it is still a lower bound on λ_max
    (Golub & Van Loan, *Matrix Computations*, 4th ed., §10.1).  The basis is fully
    re-orthogonalised (k is small).  It stops when the relative change of the Ritz value is
    below ``tol``, or when the Krylov space is invariant.

    Args:
        matvec, inv_mass, n, tol, rng: as for :func:`omega_max_power_iteration`.
        iters: Maximum number of products.
        start: the start, shape (N, 3), e.g. the ``vector`` of an estimate of a nearby
            system (before a rewrite); None: seeded noise only.
        mix: weight of the unit seeded noise added to the unit ``start``, so that a top
            eigenvector the start lacks (a new stiff spot elsewhere) is still found.

    Returns:
        the :class:`PowerResult`; ``vector`` is the top Ritz vector.  Its ``omega`` is NaN
        when a product is not finite (NaN/Inf forces).
    """
    if iters < 1:
        raise ValueError(f"iters must be >= 1, got {iters!r}")
    s = np.sqrt(_inv_mass(inv_mass, n))[:, None]
    basis = [_start_vector(n, s, rng, start, mix)]
    if not np.any(basis[0]):
        return PowerResult(0.0, basis[0], 0, True)
    diag: list[float] = []
    off: list[float] = []
    theta, done, k = 0.0, False, 0
    for k in range(1, iters + 1):
        r = s * np.asarray(matvec(s * basis[-1]), dtype=np.float64)  # B q_k
        diag.append(float(np.sum(basis[-1] * r)))
        if not np.all(np.isfinite(r)):  # NaN/Inf forces: no estimate (as the power iteration)
            return PowerResult(math.nan, basis[-1], k, False)
        for _ in range(2):  # twice is enough (Giraud et al., 2005)
            for q in basis:
                r -= np.sum(q * r) * q
        vals, vecs = np.linalg.eigh(np.diag(diag) + np.diag(off, 1) + np.diag(off, -1))
        done = abs(vals[-1] - theta) <= tol * abs(vals[-1])
        theta, beta = float(vals[-1]), float(np.linalg.norm(r))
        if beta <= 1e-12 * max(abs(theta), np.finfo(float).tiny):
            done = True  # invariant subspace: the Ritz values are eigenvalues
        if done or k == iters:
            break
        off.append(beta)
        basis.append(r / beta)
    vec = np.tensordot(vecs[:, -1], np.asarray(basis), axes=1)
    return PowerResult(math.sqrt(max(theta, 0.0)), vec / np.linalg.norm(vec), k, done)


def fd_matvec(force_fn: Callable[[ArrayF], ArrayF], x: ArrayF, eps: float = 1e-6) -> MatVec:
    """Matrix-free stiffness from any force function by central differences.

    K u ≈ −(f(x + h u) − f(x − h u)) / (2h), with h = eps · max(1, max|x|) / max|u| so the
    probe is a relative perturbation of size ``eps`` whatever the scale of u.  Costs two force
    evaluations per product; the error is O(h²) for smooth forces.

    Args:
        force_fn: x ↦ f(x), shapes (N, 3) → (N, 3), N (wrap velocity-dependent forces).
        x: Linearisation point, shape (N, 3), m.
        eps: Relative step.

    Returns:
        u ↦ K u for u of shape (N, 3), N.
    """
    x = np.asarray(x, dtype=np.float64)
    if not (eps > 0.0):
        raise ValueError(f"eps must be > 0, got {eps!r}")
    scale = eps * max(1.0, float(np.max(np.abs(x))) if x.size else 1.0)

    def matvec(u: ArrayF) -> ArrayF:
        um = float(np.max(np.abs(u)))
        if um == 0.0:
            return np.zeros_like(x)
        h = scale / um
        fp = np.asarray(force_fn(x + h * u), dtype=np.float64)
        fm = np.asarray(force_fn(x - h * u), dtype=np.float64)
        return -(fp - fm) / (2.0 * h)

    return matvec


def spring_omega_bound(
    i: npt.ArrayLike,
    j: npt.ArrayLike,
    k: npt.ArrayLike,
    inv_mass: npt.ArrayLike,
    x: ArrayF | None = None,
    l0: npt.ArrayLike | None = None,
) -> float:
    """Cheap upper bound on ω_max of a spring network.

    Derivation: K = Σ_s (spring s's blocks), so uᵀKu = Σ_s (u_i − u_j)ᵀ K_s (u_i − u_j) ≤
    Σ_s ‖K_s‖ |u_i − u_j|² ≤ Σ_s 2‖K_s‖ (|u_i|² + |u_j|²) = Σ_i c_i |u_i|² with
    c_i = 2 Σ_{s∋i} ‖K_s‖.  Since uᵀMu = Σ_i m_i |u_i|², the Rayleigh quotient gives

        ω_max² = max_u uᵀKu / uᵀMu ≤ max_i c_i / m_i = max_i (2/m_i) Σ_{s∋i} ‖K_s‖,

    valid for unequal masses (fixed vertices, inv_mass = 0, have u_i = 0 and drop out).
    ‖K_s‖ = k_s max(1, |1 − l0_s/L_s|) for the blocks of
    :func:`gmrules.physics.springs.spring_jacobian_blocks`, or k_s when ``x``/``l0`` are not
    given (springs at rest).  It is tight (equality) for a long uniform chain, where
    ω_max² → 4k/m.

    Args:
        i, j: Spring endpoints, shape (S,).
        k: Stiffness, (S,) or scalar, N/m.
        inv_mass: 1/m per vertex, shape (N,), 1/kg.
        x: Optional current positions, shape (N, 3), m (with ``l0``).
        l0: Optional rest lengths, (S,) or scalar, m.

    Returns:
        Upper bound on ω_max, rad/s.
    """
    i = np.asarray(i)
    j = np.asarray(j)
    w = np.asarray(inv_mass, dtype=np.float64)
    w = _inv_mass(w, w.shape[0] if w.ndim == 1 else -1)
    ks = np.broadcast_to(np.abs(np.asarray(k, dtype=np.float64)), i.shape)
    if (x is None) != (l0 is None):
        raise ValueError("give both x and l0, or neither")
    if x is not None:
        L = np.linalg.norm(np.asarray(x)[j] - np.asarray(x)[i], axis=1)
        ks = ks * np.maximum(1.0, np.abs(1.0 - np.asarray(l0) / L))
    n = len(w)
    c = 2.0 * (np.bincount(i, weights=ks, minlength=n) + np.bincount(j, weights=ks, minlength=n))
    return math.sqrt(float(np.max(c * w))) if n else 0.0


def critical_dt(omega_max: float, integrator_name: str, damping: float = 0.0) -> float:
    """Largest stable time step, s: stability_factor / ω_max without damping.

    With damping (x'' = −ω² x − c x'), symplectic Euler's step matrix has trace
    2 − ω²dt² − c dt and determinant 1 − c dt, and Jury's conditions give
    ω² dt² + 2 c dt ≤ 4, i.e. dt ≤ (√(c² + 4ω²) − c) / ω² (→ 2/ω for c = 0, → 2/c for ω = 0);
    Verlet uses the same form.  Runge–Kutta schemes (explicit Euler, RK2, RK4) use their
    stability polynomial (:func:`gmrules.physics.rk_limit.rk_limit`).  Damping and stiffness
    maxima of a system are taken from separate estimates, so the limit is one that every mode
    with ω ≤ ω_max and c ≤ c_max satisfies (for symplectic Euler, the mode with both).

    Args:
        omega_max: Highest angular frequency, rad/s (≥ 0).
        integrator_name: A key of :data:`gmrules.physics.integrators.INTEGRATORS`.
        damping: Largest damping rate c = λ_max(M⁻¹ C), 1/s (≥ 0), C = −∂f/∂v.

    Returns:
        dt_crit in s: ``inf`` when ω_max = c = 0, and 0.0 for schemes with no stable step on
        undamped oscillations (explicit Euler, RK2).
    """
    if integrator_name not in INTEGRATORS:
        raise ValueError(
            f"unknown integrator {integrator_name!r}; known: {', '.join(sorted(INTEGRATORS))}"
        )
    if not (math.isfinite(omega_max) and omega_max >= 0.0):
        raise ValueError(f"omega_max must be finite and >= 0 rad/s, got {omega_max!r}")
    if not (math.isfinite(damping) and damping >= 0.0):
        raise ValueError(f"damping must be finite and >= 0 1/s, got {damping!r}")
    integ = INTEGRATORS[integrator_name]
    factor = integ.stability_factor
    if integ.polynomial and damping > 0.0 and (factor > 0.0 or omega_max == 0.0):
        return rk_limit(integ.polynomial, omega_max, damping)
    if factor <= 0.0:
        return 0.0
    if damping == 0.0:
        return math.inf if omega_max == 0.0 else factor / omega_max
    if omega_max == 0.0:
        return factor / damping
    c, w2 = damping, omega_max * omega_max
    # (√(c² + 4ω²) − c)/ω², written as 4/(√(c² + 4ω²) + c) to avoid cancellation
    return 0.5 * factor * 4.0 / (math.sqrt(c * c + 4.0 * w2) + c)
