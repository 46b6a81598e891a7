"""Stable time step of a Runge–Kutta scheme on damped oscillations, from its stability
polynomial.

A Runge–Kutta scheme applied to u' = λu multiplies u by R(λ dt) per step, R its stability
polynomial (RK4: 1 + z + z²/2 + z³/6 + z⁴/24).  A damped mode x'' = −ω² x − c x' has
λ = (−c ± √(c² − 4ω²)) / 2, and is stable while |R(λ dt)| ≤ 1 for both.  With damping the
limit is not the undamped one scaled: on RK4, c = 0.3 ω allows ω dt ≤ 2.96 where the
undamped limit is 2√2 = 2.83 and the symplectic-Euler-shaped formula gave 2.44.

A system's ω_max and damping rate c_max come from separate estimates, so the mode they
belong to is not known.  :func:`rk_limit` is the largest dt that is stable for **every** mode
with ω ≤ ω_max and c ≤ c_max (a safe bound, exact when the top mode has both).  With
g(r) = the limit of ω dt for the mode (1, r), a mode (ω, c) has limit g(c/ω)/ω, so the bound
is the minimum over r of g(r) / min(ω_max, c_max/r), evaluated on a grid of r.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["mode_limit", "rk_limit"]

_T_POINTS = 500
"""Points of the scan of t = ω dt before the bisection of the first unstable one."""


def _growth(poly: Sequence[float], z: np.ndarray) -> np.ndarray:
    """|R(z)| (Horner), same shape as ``z``."""
    out = np.zeros_like(z)
    for coef in reversed(poly):
        out = out * z + coef
    return np.abs(out)


def mode_limit(poly: Sequence[float], ratio: np.ndarray) -> np.ndarray:
    """g(r): the largest stable ω dt of the mode ω = 1, c = r, for each r of ``ratio``
    (float array, r ≥ 0): the first t where |R(tλ)| > 1 for one of the mode's two λ,
    found by a scan on (0, 4/|λ|_min] and 40 bisections (relative accuracy about 1e-12)."""
    r = np.atleast_1d(np.asarray(ratio, dtype=np.float64))
    root = np.sqrt((r * r - 4.0).astype(np.complex128))
    lams = np.stack([(-r + root) / 2.0, (-r - root) / 2.0], axis=-1)  # (R, 2)
    t_max = 4.0 / np.min(np.abs(lams), axis=-1)  # beyond every RK region's reach
    grid = np.linspace(0.0, 1.0, _T_POINTS + 1)[1:]
    ts = t_max[:, None] * grid[None, :]  # (R, T)

    def bad(t: np.ndarray) -> np.ndarray:
        return np.any(_growth(poly, t[..., None] * lams[:, None, :]
                              if t.ndim == 2 else t[:, None] * lams) > 1.0 + 1e-12, axis=-1)

    unstable = bad(ts)
    first = np.where(unstable.any(axis=1), unstable.argmax(axis=1), _T_POINTS)
    hi = np.where(first < _T_POINTS, ts[np.arange(r.size), np.minimum(first, _T_POINTS - 1)],
                  np.inf)
    lo = np.where(first > 0, ts[np.arange(r.size), np.maximum(first - 1, 0)], 0.0)
    finite = np.isfinite(hi)
    for _ in range(40):
        mid = np.where(finite, 0.5 * (lo + hi), lo)
        out = bad(mid)
        hi = np.where(finite & out, mid, hi)
        lo = np.where(finite & ~out, mid, lo)
    return np.where(finite, lo, np.inf)


def rk_limit(poly: Sequence[float], omega_max: float, damping: float) -> float:
    """Largest dt (s) stable for every mode with ω ≤ ``omega_max`` (rad/s) and damping rate
    c ≤ ``damping`` (1/s, > 0), for the scheme of stability polynomial ``poly``
    (coefficients of R(z), constant first).  A scheme with no stable step on undamped
    oscillations (explicit Euler, RK2) gets 0.0 when ``omega_max`` > 0."""
    if omega_max == 0.0:  # pure damping: λ = −c, on the negative real axis
        return _real_axis(poly) / damping
    r0 = damping / omega_max
    # modes of frequency ω_max and damping up to c_max (r ≤ r0), then lower frequencies at
    # c_max (r > r0: ω = c_max / r), out to the pure-damping limit
    low = np.linspace(0.0, r0, 81)
    high = r0 * np.geomspace(1.0, 1e4, 80)[1:]
    g_low, g_high = mode_limit(poly, low), mode_limit(poly, high)
    return float(min(np.min(g_low) / omega_max, np.min(g_high * high) / damping,
                     _real_axis(poly) / damping))


def _real_axis(poly: Sequence[float]) -> float:
    """The largest t with |R(−s)| ≤ 1 for all s in [0, t] (explicit Euler and RK2: 2, RK4:
    2.785...)."""
    s = np.linspace(0.0, 8.0, 8001)[1:]
    bad = _growth(poly, -s.astype(np.complex128)) > 1.0 + 1e-12
    if not bad.any():
        return math.inf
    lo, hi = (s[bad.argmax() - 1] if bad.argmax() else 0.0), s[bad.argmax()]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _growth(poly, np.array([-mid + 0j]))[0] > 1.0 + 1e-12 else \
            (mid, hi)
    return float(lo)
