"""Newton solvers on assembled Jacobians: the static equilibrium and backward Euler.

Both work on a :class:`System`: the forces ``force(x, v)`` (N, 3) N of a state, their
linearisation ``jacobian(x, v)`` (an object with ``force`` (N, 3) N, ``dfdx`` CSR (3N, 3N)
N/m and ``dfdv`` CSR (3N, 3N) N·s/m, vertex-major: index 3 i + a), the vertex masses (N,) kg
and the fixed mask (N,).  Only the free degrees of freedom are solved for; fixed vertices
keep their position and velocity.

- :func:`static_solve`: Newton's method on f(x) = 0 over the free dofs: K Δx = f with
  K = −∂f/∂x, a sparse direct solve (SuperLU), a backtracking line search that takes a
  damped step when ‖f‖₂ decreases or, failing that, when Deuflhard's natural monotonicity
  test holds (:func:`_accepts`; both integrators).
- :func:`backward_euler`: M (v₁ − v₀) / dt = f(x₀ + dt v₁, v₁), solved for v₁ by Newton's
  method on g(v) = M (v − v₀) − dt f(x₀ + dt v, v), whose matrix is
  G = M − dt ∂f/∂v − dt² ∂f/∂x (Baraff & Witkin 1998, eq. 15, iterated to convergence);
  x₁ = x₀ + dt v₁.  G is solved directly up to ``direct_max`` free dofs, by conjugate
  gradients with an incomplete Cholesky IC(0) preconditioner above (Jacobi where IC(0)
  does not exist; falling back to the direct solve if CG does not converge).

Convergence (both): ‖r_k‖₂ ≤ tol ‖r₀‖₂ (r the residual on the free dofs), or the update
moves no vertex by more than tol · L (L the diagonal of the bounding box of the positions,
m).  A failure raises :class:`SolveError` with a ``reason``.

scipy is imported inside the functions (it costs ~0.2 s at start-up).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
from gmrules.physics.ichol import ichol0

__all__ = ["DIRECT_MAX", "MAXITER", "TOL", "Linearisation", "SolveError", "SolveStats",
           "Solver", "System", "backward_euler", "free_dofs", "linear_solver",
           "static_solve"]

ArrayF = npt.NDArray[np.float64]

TOL = 1e-8
"""Default Newton tolerance (relative residual decrease, or update over the body's size)."""

MAXITER = 30
"""Default most Newton iterations per step."""

DIRECT_MAX = 1000
"""Default most free dofs solved directly by :func:`backward_euler` (CG above); measured
by ``benchmarks/bench_linear_solve.py`` (README, "Static and implicit solves")."""

LINE_SEARCH_HALVINGS = 12
"""A Newton step is halved at most this many times before the search gives up."""

CG_MAXITER = 5000
"""Most conjugate-gradient iterations of one linear solve."""

JACOBI_ITERS = 60
"""CG iterations with the Jacobi preconditioner before IC(0) takes over: near the explicit
limit Jacobi ends in about 20 and building IC(0) would cost more than it saves; at 1000
times the limit it needs 250–640, and IC(0) 3.3 times fewer (``benchmarks/
bench_linear_solve.py``)."""


class Linearisation(Protocol):
    """What ``System.jacobian`` returns (the engine's ``StepJacobian``)."""

    force: ArrayF
    dfdx: Any
    dfdv: Any


@dataclass(frozen=True)
class System:
    """The forces a Jacobian-based scheme solves with.

    Attributes:
        force: ``force(x, v)`` -> (N, 3) N, for x (N, 3) m, v (N, 3) m/s.
        jacobian: ``jacobian(x, v)`` -> a :class:`Linearisation` at that state.
        mass: (N,) kg.
        fixed: bool (N,): vertices that do not move.
    """

    force: Callable[[ArrayF, ArrayF], ArrayF]
    jacobian: Callable[[ArrayF, ArrayF], Linearisation]
    mass: ArrayF
    fixed: npt.NDArray[np.bool_]


@dataclass
class SolveStats:
    """What one solve did.

    Attributes:
        iterations: Newton iterations (Jacobian evaluations).
        linear_solves: linear systems solved (a CG solve that fell back to a direct one
            counts twice).
        residuals: ‖r_k‖₂ of each iterate, the start first (N for static, N·s for implicit).
        method: the linear solver(s) used: ``direct``, ``cg``, ``cg+direct``.
    """

    iterations: int = 0
    linear_solves: int = 0
    residuals: list[float] = field(default_factory=list)
    method: str = ""

    @property
    def residual(self) -> float:
        """The last residual norm (0 before any)."""
        return self.residuals[-1] if self.residuals else 0.0


class SolveError(ArithmeticError):
    """A Newton solve failed.

    Attributes:
        reason: ``"no-free"`` (every vertex is fixed), ``"singular"`` (the matrix cannot be
            factorised, or a rigid motion is free), ``"not-converged"`` (maxiter reached),
            ``"diverged"`` (the line search found no decrease), ``"nonfinite"`` (NaN/Inf in
            the forces or the Jacobian).
        stats: the solve's statistics up to the failure.
    """

    def __init__(self, message: str, reason: str, stats: SolveStats) -> None:
        self.reason = reason
        self.stats = stats
        super().__init__(message)


def free_dofs(fixed: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    """The indices 3 i + a of the free vertices' components, ascending, int64."""
    free = np.flatnonzero(~np.asarray(fixed, dtype=bool))
    return (3 * free[:, None] + np.arange(3)).ravel().astype(np.int64)


def _restrict(matrix: Any, dofs: npt.NDArray[np.int64]) -> Any:
    """The (dofs × dofs) block of a sparse matrix, CSR."""
    return matrix.tocsr()[dofs][:, dofs].tocsr()


def _factor(a: Any, stats: SolveStats) -> Callable[[ArrayF], ArrayF]:
    """SuperLU's factorisation of ``a`` (n × n sparse), as a solver ``b (n,) -> x (n,)``
    that checks each solution; every call counts as a linear solve."""
    import scipy.sparse.linalg as spla  # lazily: scipy costs ~0.2 s at start-up

    try:
        lu = spla.splu(a.tocsc())
    except RuntimeError as exc:  # SuperLU: "Factor is exactly singular"
        raise SolveError(f"the matrix is singular ({exc})", "singular", stats) from None
    # the backward error of a solve (Higham 2002, eq. 7.23, in ∞-norms) is large only when
    # the factorisation broke down, however ill-conditioned the matrix
    norm_a = float(abs(a).sum(axis=1).max()) if a.nnz else 0.0

    def solve(b: ArrayF) -> ArrayF:
        stats.linear_solves += 1
        x = lu.solve(b)
        if not np.all(np.isfinite(x)):
            raise SolveError("the matrix is singular (its solution is not finite)",
                             "singular", stats)
        scale = norm_a * float(np.max(np.abs(x))) + float(np.max(np.abs(b)))
        if float(np.max(np.abs(a @ x - b))) > 1e-8 * scale:
            raise SolveError("the matrix is singular (the direct solve does not satisfy "
                             "the system)", "singular", stats)
        return x

    return solve


def _jacobi(a: Any) -> Callable[[ArrayF], ArrayF]:
    d = a.diagonal()
    d = np.where(np.abs(d) > 0, np.abs(d), 1.0)
    return lambda r: r / d


def _cg(a: Any, b: ArrayF, atol: float, pre: Callable[[ArrayF], ArrayF], maxiter: int,
        x0: ArrayF | None = None) -> tuple[ArrayF, bool]:
    """Preconditioned CG from ``x0``: (x, converged)."""
    import scipy.sparse.linalg as spla

    op = spla.LinearOperator(a.shape, matvec=pre, dtype=np.float64)
    x, info = spla.cg(a, b, x0=x0, rtol=1e-12, atol=atol, maxiter=maxiter, M=op)
    finite = bool(np.all(np.isfinite(x)))
    return (x if finite else np.zeros_like(b)), info == 0 and finite


Solver = Callable[[ArrayF, float], ArrayF]
"""``(b (n,), atol) -> x (n,)``: solves one matrix's system for any right-hand side."""


@dataclass
class _Iterative:
    """CG on one matrix: Jacobi first; IC(0) from the first solve that Jacobi does not end
    in :data:`JACOBI_ITERS` iterations (it goes on from Jacobi's iterate); the direct solve
    if CG does not converge."""

    a: Any
    stats: SolveStats
    jacobi: Callable[[ArrayF], ArrayF]
    ic: Callable[[ArrayF], ArrayF] | None = None
    direct: Callable[[ArrayF], ArrayF] | None = None

    def __call__(self, b: ArrayF, atol: float) -> ArrayF:
        if self.direct is not None:
            return self.direct(b)
        self.stats.linear_solves += 1
        x0 = None
        if self.ic is None:
            x0, ok = _cg(self.a, b, atol, self.jacobi, JACOBI_ITERS)
            if ok:
                return self._done(x0, "cg")
            try:
                self.ic = ichol0(self.a)
            except ValueError:  # a diagonal entry ≤ 0: no IC(0); Jacobi goes on
                self.ic = self.jacobi
        x, ok = _cg(self.a, b, atol, self.ic, CG_MAXITER, x0)
        if ok:
            return self._done(x, "cg" if self.ic is self.jacobi else "cg-ic0")
        self.stats.method = "cg+direct"
        self.direct = _factor(self.a, self.stats)
        return self.direct(b)

    def _done(self, x: ArrayF, method: str) -> ArrayF:
        rank = ("", "direct", "cg", "cg-ic0", "cg+direct")
        if rank.index(method) > rank.index(self.stats.method or ""):
            self.stats.method = method
        return x


def linear_solver(a: Any, stats: SolveStats, direct_max: int = DIRECT_MAX) -> Solver:
    """A solver for ``a x = b`` (``a`` sparse, n × n): SuperLU's factorisation, made once,
    when n ≤ ``direct_max``; else conjugate gradients to ‖a x − b‖ ≤ max(atol, 1e-12 ‖b‖),
    Jacobi-preconditioned, then IC(0)-preconditioned (:mod:`gmrules.physics.ichol`) when
    Jacobi needs more than :data:`JACOBI_ITERS` iterations, falling back to the (then
    made) factorisation.  Records the solves and the method (``direct``, ``cg``,
    ``cg-ic0``, ``cg+direct``) in ``stats``.

    Raises (when called):
        SolveError: ``"singular"`` when the direct solve fails.
    """
    if a.shape[0] <= direct_max:
        stats.method = stats.method or "direct"
        factor = _factor(a, stats)
        return lambda b, atol: factor(b)
    return _Iterative(a, stats, _jacobi(a))


def _size(x: ArrayF) -> float:
    """The diagonal of the bounding box of ``x`` (m; 1 for a single point)."""
    if x.size == 0:
        return 1.0
    length = float(np.linalg.norm(x.max(axis=0) - x.min(axis=0)))
    return length if length > 0 else 1.0


def _finite(stats: SolveStats, *arrays: Any) -> None:
    for a in arrays:
        data = a.data if hasattr(a, "tocsr") else a
        if not np.all(np.isfinite(data)):
            raise SolveError("the forces or their Jacobian hold NaN/Inf", "nonfinite", stats)


@dataclass
class _Problem:
    """A residual r(u) on the free dofs, its matrix, and how to solve with it."""

    residual: Callable[[ArrayF], ArrayF]            # u (n,) -> r (n,)
    matrix: Callable[[ArrayF], tuple[ArrayF, Any]]  # u -> (r, A) with A du = -r
    solver: Callable[[Any], Solver]                 # A -> its solver
    scale: float                                    # |du|∞ ≤ tol·scale: converged


def _accepts(p: _Problem, solve: Solver, trial: ArrayF, alpha: float, norm: float,
             du_norm: float, atol: float) -> tuple[bool, ArrayF, float]:
    """Whether the damped step to ``trial`` is taken: the residual decreases (Armijo on
    ‖r‖₂), or, failing that, Deuflhard's natural monotonicity test holds: the simplified
    Newton correction d̄ = −A⁻¹ r(trial), with the step's own matrix, is shorter than
    (1 − α/4) ‖Δu‖₂ (Deuflhard, *Newton Methods for Nonlinear Problems*, 2004, §3.3.3,
    the restricted test of NLEQ-ERR).  The second test is affine invariant: it does not
    stall where ‖r‖ is dominated by stiff modes that a large rotation excites on the way
    (a co-rotational beam under its full load from rest).  Returns (taken, r(trial),
    ‖r(trial)‖₂)."""
    r_new = p.residual(trial)
    n_new = float(np.linalg.norm(r_new))
    if not math.isfinite(n_new):
        return False, r_new, n_new
    if n_new <= (1.0 - 1e-4 * alpha) * norm:
        return True, r_new, n_new
    d_bar = solve(-r_new, atol)
    return float(np.linalg.norm(d_bar)) <= (1.0 - alpha / 4.0) * du_norm, r_new, n_new


def _newton(p: _Problem, u: ArrayF, tol: float, maxiter: int, stats: SolveStats
            ) -> ArrayF:
    """Newton's method with a backtracking line search (:func:`_accepts`)."""
    r = p.residual(u)
    _finite(stats, r)
    norm = r0 = float(np.linalg.norm(r))
    stats.residuals.append(norm)
    if norm == 0.0:
        return u
    while stats.iterations < maxiter:
        stats.iterations += 1
        r, a = p.matrix(u)
        _finite(stats, r, a)
        solve = p.solver(a)
        atol = 0.1 * tol * r0
        du = solve(-r, atol)
        if float(np.max(np.abs(du))) <= tol * p.scale:  # a negligible update: done
            u = u + du
            stats.residuals.append(float(np.linalg.norm(p.residual(u))))
            return u
        alpha, du_norm = 1.0, float(np.linalg.norm(du))
        for _ in range(LINE_SEARCH_HALVINGS + 1):
            trial = u + alpha * du
            taken, _, n_new = _accepts(p, solve, trial, alpha, norm, du_norm, atol)
            if taken:
                break
            alpha *= 0.5
        else:
            raise SolveError(f"Newton's line search found no decrease of the residual "
                             f"{norm:.4g} after {stats.iterations} iterations", "diverged",
                             stats)
        u, norm = trial, n_new
        stats.residuals.append(norm)
        if norm <= tol * r0 or alpha * float(np.max(np.abs(du))) <= tol * p.scale:
            return u
    raise SolveError(f"Newton's method did not converge in {maxiter} iterations (residual "
                     f"{norm:.4g}, {norm / r0:.3g} of the first; tol {tol:g})",
                     "not-converged", stats)


def _free_or_fail(fixed: npt.NDArray[np.bool_], stats: SolveStats) -> npt.NDArray[np.int64]:
    dofs = free_dofs(fixed)
    if dofs.size == 0:
        raise SolveError("every vertex is fixed: there is nothing to solve for", "no-free",
                         stats)
    return dofs


def _check_translations(k: Any, dofs: npt.NDArray[np.int64], stats: SolveStats) -> None:
    """A stiffness that does not resist a rigid translation of the free vertices is
    singular (nothing fixed, or a free part held by nothing)."""
    n = dofs.size // 3
    scale = float(np.max(np.abs(k.data))) if k.nnz else 0.0
    for axis in range(3):
        t = np.zeros(3 * n)
        t[axis::3] = 1.0
        if scale == 0.0 or np.linalg.norm(k @ t) <= 1e-7 * scale * math.sqrt(n):
            raise SolveError(f"the stiffness matrix is singular: a rigid translation along "
                             f"{'xyz'[axis]} costs no force", "singular", stats)


def static_solve(x: ArrayF, v: ArrayF, t: float, dt: float, system: System,
                 tol: float = TOL, maxiter: int = MAXITER) -> tuple[ArrayF, ArrayF, SolveStats]:
    """The equilibrium f(x) = 0 of the free vertices, by Newton's method from ``x``.

    Args:
        x: positions (N, 3), m (the start).
        v: velocities (N, 3), m/s (free vertices end at 0; the forces see v = 0 there).
        t, dt: time and time step, s (unused: a static step has no time).
        system: the forces and their Jacobian.
        tol: see the module docstring.
        maxiter: most Newton iterations.

    Returns:
        (x (N, 3) m, v (N, 3) m/s, statistics).

    Raises:
        SolveError: see its ``reason``.
    """
    stats = SolveStats(method="direct")
    dofs = _free_or_fail(system.fixed, stats)
    x, v = np.array(x, dtype=np.float64), np.array(v, dtype=np.float64)
    v[~system.fixed] = 0.0
    flat = x.reshape(-1)

    def at(u: ArrayF) -> ArrayF:
        y = flat.copy()
        y[dofs] = u
        return y.reshape(x.shape)

    def residual(u: ArrayF) -> ArrayF:  # −f: Newton solves (−∂f/∂x) du = f
        return -np.asarray(system.force(at(u), v), dtype=np.float64).reshape(-1)[dofs]

    def matrix(u: ArrayF) -> tuple[ArrayF, Any]:
        jac = system.jacobian(at(u), v)
        k = -_restrict(jac.dfdx, dofs)
        if stats.iterations == 1:
            _check_translations(k, dofs, stats)
        return -np.asarray(jac.force, dtype=np.float64).reshape(-1)[dofs], k

    problem = _Problem(residual, matrix, lambda a: linear_solver(a, stats, a.shape[0]),
                       _size(x))
    u = _newton(problem, flat[dofs].copy(), tol, maxiter, stats)
    return at(u), v, stats


def backward_euler(x: ArrayF, v: ArrayF, t: float, dt: float, system: System,
                   tol: float = TOL, maxiter: int = MAXITER, direct_max: int = DIRECT_MAX
                   ) -> tuple[ArrayF, ArrayF, SolveStats]:
    """One backward Euler step: M (v₁ − v₀)/dt = f(x₀ + dt v₁, v₁), x₁ = x₀ + dt v₁.
    Order 1, unconditionally stable (L-stable).

    Args:
        x, v: the state (N, 3), m and m/s.
        t, dt: time and step, s.
        system: the forces and their Jacobian.
        tol, maxiter: Newton's tolerance (module docstring) and most iterations.
        direct_max: most free dofs for the direct solve (CG above).

    Returns:
        (x₁ (N, 3) m, v₁ (N, 3) m/s, statistics).

    Raises:
        SolveError: see its ``reason``.
    """
    import scipy.sparse as sp

    stats = SolveStats()
    dofs = _free_or_fail(system.fixed, stats)
    x, v = np.asarray(x, dtype=np.float64), np.asarray(v, dtype=np.float64)
    m = np.repeat(np.asarray(system.mass, dtype=np.float64), 3)[dofs]
    m_mat = sp.diags(m, format="csr")
    x0, v0 = x.reshape(-1), v.reshape(-1)
    w0 = v0[dofs]

    def at(w: ArrayF) -> tuple[ArrayF, ArrayF]:
        vv, xx = v0.copy(), x0.copy()
        vv[dofs] = w
        xx[dofs] = x0[dofs] + dt * w
        return xx.reshape(x.shape), vv.reshape(v.shape)

    def g(w: ArrayF, f: ArrayF) -> ArrayF:  # N·s
        return m * (w - w0) - dt * np.asarray(f, dtype=np.float64).reshape(-1)[dofs]

    def residual(w: ArrayF) -> ArrayF:
        return g(w, system.force(*at(w)))

    def matrix(w: ArrayF) -> tuple[ArrayF, Any]:
        jac = system.jacobian(*at(w))
        a = m_mat - dt * _restrict(jac.dfdv, dofs) - dt * dt * _restrict(jac.dfdx, dofs)
        return g(w, jac.force), a.tocsr()

    problem = _Problem(residual, matrix, lambda a: linear_solver(a, stats, direct_max),
                       _size(x) / dt)
    w = _newton(problem, w0.copy(), tol, maxiter, stats)
    x1, v1 = at(w)
    return x1, v1, stats
