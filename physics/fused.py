"""In-place, fused (numba, parallel) updates of the single-stage integrators.

A single-stage scheme needs the force at the start of the step only, which the scene has just
computed, so the whole update is one pass over the vertices with no temporary arrays.  Each
function gives bit for bit the result of its array version in :mod:`gmrules.physics.integrators`
with ``a = f / m`` (0 where m ≤ 0) and fixed vertices left as they are.

The update of one vertex is a function of its own (``*_row``), so that generated code can
run it inside a loop that also does other per-vertex work (see
:mod:`gmrules.engine.compile.fusion`).

Arguments, for N vertices: ``x`` positions (N, 3) m and ``v`` velocities (N, 3) m/s, updated in
place; ``f`` forces (N, 3) N; ``m`` masses (N,) kg; ``fixed`` bool (N,); ``dt`` s.  The whole-
array functions return the kinetic energy ½ Σ m |v|² of the free vertices after the update, in
J, and the row functions a vertex's share of it.  Either is NaN or ±Inf when a position or
velocity written is (the share adds ``0 · (x₀ + x₁ + x₂)``, which is exactly 0 for finite
positions), so one number also checks the update for divergence.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["ROWS", "explicit_euler_inplace", "explicit_euler_row", "kinetic_energy",
           "symplectic_euler_inplace", "symplectic_euler_row"]


@nb.njit(cache=True, nogil=True)
def symplectic_euler_row(x: np.ndarray, v: np.ndarray, f: np.ndarray, m: np.ndarray,
                         fixed: np.ndarray, dt: float, p: int) -> float:  # pragma: no cover
    """Vertex ``p``: v ← v + dt f/m, then x ← x + dt v; returns its kinetic energy, J."""
    if fixed[p]:
        return 0.0
    inv = 1.0 / m[p] if m[p] > 0.0 else 0.0
    s = 0.0
    xs = 0.0
    for c in range(3):
        vc = v[p, c] + dt * (f[p, c] * inv)
        v[p, c] = vc
        xc = x[p, c] + dt * vc
        x[p, c] = xc
        s += vc * vc
        xs += xc
    return 0.5 * m[p] * s + 0.0 * xs


@nb.njit(cache=True, nogil=True)
def explicit_euler_row(x: np.ndarray, v: np.ndarray, f: np.ndarray, m: np.ndarray,
                       fixed: np.ndarray, dt: float, p: int) -> float:  # pragma: no cover
    """Vertex ``p``: x ← x + dt v and v ← v + dt f/m, both from the old state; returns its
    kinetic energy, J."""
    if fixed[p]:
        return 0.0
    inv = 1.0 / m[p] if m[p] > 0.0 else 0.0
    s = 0.0
    xs = 0.0
    for c in range(3):
        vo = v[p, c]
        vc = vo + dt * (f[p, c] * inv)
        xc = x[p, c] + dt * vo
        x[p, c] = xc
        v[p, c] = vc
        s += vc * vc
        xs += xc
    return 0.5 * m[p] * s + 0.0 * xs


@nb.njit(parallel=True, cache=True, nogil=True)
def symplectic_euler_inplace(x: np.ndarray, v: np.ndarray, f: np.ndarray, m: np.ndarray,
                             fixed: np.ndarray, dt: float) -> float:  # pragma: no cover
    """v ← v + dt f/m, then x ← x + dt v, for every vertex."""
    ke = 0.0
    for p in nb.prange(x.shape[0]):
        ke += symplectic_euler_row(x, v, f, m, fixed, dt, p)
    return ke


@nb.njit(parallel=True, cache=True, nogil=True)
def explicit_euler_inplace(x: np.ndarray, v: np.ndarray, f: np.ndarray, m: np.ndarray,
                           fixed: np.ndarray, dt: float) -> float:  # pragma: no cover
    """x ← x + dt v and v ← v + dt f/m, both from the old state, for every vertex."""
    ke = 0.0
    for p in nb.prange(x.shape[0]):
        ke += explicit_euler_row(x, v, f, m, fixed, dt, p)
    return ke


@nb.njit(parallel=True, cache=True, nogil=True)
def kinetic_energy(v: np.ndarray, m: np.ndarray, fixed: np.ndarray) -> float:  # pragma: no cover
    """½ Σ m |v|² over the free vertices, J (one pass, no temporaries)."""
    ke = 0.0
    for p in nb.prange(v.shape[0]):
        if not fixed[p]:
            ke += 0.5 * m[p] * (v[p, 0] * v[p, 0] + v[p, 1] * v[p, 1] + v[p, 2] * v[p, 2])
    return ke


ROWS = {"symplectic_euler": "symplectic_euler_row", "explicit_euler": "explicit_euler_row"}
"""Integrator name -> the name of its row function in this module (for generated code)."""
