"""The numpy versions of the geometric built-ins (:mod:`gmrules.rules.builtins_geometry`
holds their definitions, touching and degenerate cases, and the numba expansions).

Each function takes the arguments' scalar components (arrays (rows,) or numbers, three per
vec3) and returns the result's one component.  Divisions by zero are masked by ``np.where``
(the caller evaluates under ``np.errstate(all="ignore")``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["GEOMETRY_FUNCTIONS"]

Comps = list[Any]


def _dot(u: Comps, v: Comps) -> Any:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _sub(u: Comps, v: Comps) -> Comps:
    return [x - y for x, y in zip(u, v, strict=True)]


def _cross(u: Comps, v: Comps) -> Comps:
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _side(sig: int, a: Sequence[Comps]) -> Comps:
    p, q, n = a
    return [_dot(_sub(p, q), n) / np.sqrt(_dot(n, n))]


def _crossing(a: Comps, b: Comps, q: Comps, n: Comps) -> Any:
    da, db = _dot(_sub(a, q), n), _dot(_sub(b, q), n)
    den = da - db
    s = np.where(den != 0.0, da / np.where(den != 0.0, den, 1.0), -1.0)
    return np.where((s >= 0.0) & (s <= 1.0), s, -1.0)


def _segment_plane(sig: int, a: Sequence[Comps]) -> Comps:
    return [_crossing(*a)]


def _segment_dist2(p: Comps, a: Comps, b: Comps) -> Any:
    d, w = _sub(b, a), _sub(p, a)
    dd = _dot(d, d)
    s = np.clip(np.where(dd > 0.0, _dot(w, d) / np.where(dd > 0.0, dd, 1.0), 0.0), 0.0, 1.0)
    e = [x - s * y for x, y in zip(w, d, strict=True)]
    return _dot(e, e)


def _inside(x: Comps, a: Comps, b: Comps, c: Comps, n: Comps) -> Any:
    out: Any = True
    for u, v in ((a, b), (b, c), (c, a)):
        out = out & (_dot(_cross(_sub(v, u), _sub(x, u)), n) >= 0.0)
    return out


def _point_triangle_distance(sig: int, a: Sequence[Comps]) -> Comps:
    p, ta, tb, tc = a
    m = np.minimum(np.minimum(_segment_dist2(p, ta, tb), _segment_dist2(p, tb, tc)),
                   _segment_dist2(p, tc, ta))
    n = _cross(_sub(tb, ta), _sub(tc, ta))
    nn = _dot(n, n)
    h = _dot(_sub(p, ta), n)
    inside = (nn > 0.0) & _inside(p, ta, tb, tc, n)
    h2 = np.where(inside, h * h / np.where(nn > 0.0, nn, 1.0), m)
    return [np.sqrt(np.minimum(h2, m))]


def _segment_triangle(sig: int, a: Sequence[Comps]) -> Comps:
    sa, sb, p, q, r = a
    n = _cross(_sub(q, p), _sub(r, p))
    s = _crossing(sa, sb, p, n)
    x = [u + s * (v - u) for u, v in zip(sa, sb, strict=True)]
    return [np.where((s >= 0.0) & _inside(x, p, q, r, n), s, -1.0)]


def _flip_quality(sig: int, a: Sequence[Comps]) -> Comps:
    pa, pb, pc, pd = a
    n = [x + y for x, y in zip(_cross(_sub(pb, pa), _sub(pc, pa)),
                               _cross(_sub(pd, pa), _sub(pb, pa)), strict=True)]
    dc = _sub(pd, pc)
    sa, sb = _dot(n, _cross(dc, _sub(pa, pc))), _dot(n, _cross(dc, _sub(pb, pc)))
    nn = _dot(n, n)
    return [np.where(nn > 0.0, np.minimum(-sa, sb) / np.where(nn > 0.0, nn, 1.0), -1.0)]


GEOMETRY_FUNCTIONS: dict[str, Callable[[int, Sequence[Comps]], Comps]] = {
    "side": _side,
    "segment_plane": _segment_plane,
    "point_triangle_distance": _point_triangle_distance,
    "segment_triangle": _segment_triangle,
    "flip_quality": _flip_quality,
}
"""The numpy implementation of each geometric built-in, by name."""
