"""Geometric built-ins for cutting and fracture: planes, segments and triangles.

Scalar expansions for the numba back end (the numpy back end's versions are
``gmrules.engine.compile.backend_geometry``; both use these formulas).  Every argument is a
vec3 (m); every result a float.

- ``side(p, q, n)``: the signed distance (m) of point p to the plane through q with normal n,
  ``dot(p - q, n) / |n|`` (n need not be unit; positive on n's side).  A zero n gives NaN.
- ``segment_plane(a, b, q, n)``: the parameter s in [0, 1] at which the segment a → b meets
  that plane (the point a + s (b − a)), or −1 when it does not.  With da = dot(a − q, n),
  db = dot(b − q, n): s = da / (da − db).  An endpoint on the plane touches it (s = 0 at a,
  s = 1 at b); a segment parallel to the plane (da = db: in the plane, off it, of zero
  length, or a zero n) never crosses it: −1.
- ``point_triangle_distance(p, a, b, c)``: the Euclidean distance (m) from p to the closed
  triangle abc, ≥ 0; a zero-area triangle is the segment or point it reduces to.
- ``segment_triangle(a, b, p, q, r)``: the parameter s in [0, 1] at which the segment a → b
  meets the closed triangle pqr (edges and vertices included, up to rounding), or −1.  A
  segment parallel to the triangle's plane (also one lying in it) and a zero-area triangle
  never cross: −1.  An endpoint on the triangle touches it (s = 0 or 1).
- ``flip_quality(a, b, c, d)``: for two triangles abc and bad sharing the edge ab (c and d
  the opposite corners), what flipping that edge would leave: the smaller of the two new
  triangles' areas (acd, bcd, projected on the plane of the summed normal
  n = (b − a) × (c − a) + (d − a) × (b − a)) over the area of the quadrilateral, |n| / 2.
  With s_a = n · ((d − c) × (a − c)) and s_b = n · ((d − c) × (b − c)):
  min(−s_a, s_b) / |n|², at most 1/2 (a square), ≤ 0 when the quadrilateral is not strictly
  convex (the flip would fold or make a zero-area triangle), −1 for a zero n.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

__all__ = ["GEOMETRY"]

Emit = Callable[[str], str]
V = Sequence[str]


def _dot(u: V, v: V) -> str:
    return f"{u[0]} * {v[0]} + {u[1]} * {v[1]} + {u[2]} * {v[2]}"


def _sub(u: V, v: V, emit: Emit) -> list[str]:
    return [emit(f"{x} - {y}") for x, y in zip(u, v, strict=True)]


def _cross(u: V, v: V, emit: Emit) -> list[str]:
    return [emit(f"{u[1]} * {v[2]} - {u[2]} * {v[1]}"),
            emit(f"{u[2]} * {v[0]} - {u[0]} * {v[2]}"),
            emit(f"{u[0]} * {v[1]} - {u[1]} * {v[0]}")]


def _x_side(a: Sequence[V], emit: Emit) -> list[str]:
    p, q, n = a
    w = _sub(p, q, emit)
    return [emit(f"({_dot(w, n)}) / math.sqrt({_dot(n, n)})")]


def _crossing(a: V, b: V, q: V, n: V, emit: Emit) -> str:
    """s of segment a → b with the plane (q, n), or −1."""
    da = emit(_dot(_sub(a, q, emit), n))
    db = emit(_dot(_sub(b, q, emit), n))
    den = emit(f"{da} - {db}")
    s = emit(f"{da} / {den} if {den} != 0.0 else -1.0")
    return emit(f"{s} if {s} >= 0.0 and {s} <= 1.0 else -1.0")


def _x_segment_plane(a: Sequence[V], emit: Emit) -> list[str]:
    return [_crossing(a[0], a[1], a[2], a[3], emit)]


def _segment_dist2(p: V, a: V, b: V, emit: Emit) -> str:
    """Squared distance from p to the segment ab (a point when a = b)."""
    d = _sub(b, a, emit)
    w = _sub(p, a, emit)
    dd = emit(_dot(d, d))
    s = emit(f"({_dot(w, d)}) / {dd} if {dd} > 0.0 else 0.0")
    s = emit(f"0.0 if {s} < 0.0 else (1.0 if {s} > 1.0 else {s})")
    e = [emit(f"{x} - {s} * {y}") for x, y in zip(w, d, strict=True)]
    return emit(_dot(e, e))


def _inside(x: V, a: V, b: V, c: V, n: V, emit: Emit) -> str:
    """Whether x (in the plane of abc, normal n) lies in the closed triangle."""
    signs = []
    for u, v in ((a, b), (b, c), (c, a)):
        signs.append(emit(_dot(_cross(_sub(v, u, emit), _sub(x, u, emit), emit), n)))
    return " and ".join(f"{s} >= 0.0" for s in signs)


def _x_point_triangle_distance(a: Sequence[V], emit: Emit) -> list[str]:
    p, ta, tb, tc = a
    e0 = _segment_dist2(p, ta, tb, emit)
    e1 = _segment_dist2(p, tb, tc, emit)
    e2 = _segment_dist2(p, tc, ta, emit)
    m = emit(f"{e0} if {e0} <= {e1} else {e1}")
    m = emit(f"{m} if {m} <= {e2} else {e2}")
    n = _cross(_sub(tb, ta, emit), _sub(tc, ta, emit), emit)
    nn = emit(_dot(n, n))
    h = emit(_dot(_sub(p, ta, emit), n))
    inside = _inside(p, ta, tb, tc, n, emit)
    h2 = emit(f"{h} * {h} / {nn} if {nn} > 0.0 and {inside} else {m}")
    return [emit(f"math.sqrt({h2} if {h2} <= {m} else {m})")]


def _x_segment_triangle(a: Sequence[V], emit: Emit) -> list[str]:
    sa, sb, p, q, r = a
    n = _cross(_sub(q, p, emit), _sub(r, p, emit), emit)
    s = _crossing(sa, sb, p, n, emit)
    x = [emit(f"{u} + {s} * ({v} - {u})") for u, v in zip(sa, sb, strict=True)]
    inside = _inside(x, p, q, r, n, emit)
    return [emit(f"{s} if {s} >= 0.0 and {inside} else -1.0")]


def _x_flip_quality(a: Sequence[V], emit: Emit) -> list[str]:
    pa, pb, pc, pd = a
    n = [emit(f"{x} + {y}") for x, y in zip(
        _cross(_sub(pb, pa, emit), _sub(pc, pa, emit), emit),
        _cross(_sub(pd, pa, emit), _sub(pb, pa, emit), emit), strict=True)]
    dc = _sub(pd, pc, emit)
    sa = emit(_dot(n, _cross(dc, _sub(pa, pc, emit), emit)))
    sb = emit(_dot(n, _cross(dc, _sub(pb, pc, emit), emit)))
    nn = emit(_dot(n, n))
    m = emit(f"-{sa} if -{sa} <= {sb} else {sb}")
    return [emit(f"{m} / {nn} if {nn} > 0.0 else -1.0")]


_V3 = "vec3"
_F = "float"

GEOMETRY: list[tuple[str, tuple[tuple[tuple[str, ...], str], ...],
                     tuple[Callable[..., list[str]], ...], str]] = [
    ("side", (((_V3,) * 3, _F),), (_x_side,),
     "side(p, q, n): signed distance of p to the plane through q with normal n"),
    ("segment_plane", (((_V3,) * 4, _F),), (_x_segment_plane,),
     "segment_plane(a, b, q, n): s in [0, 1] where a→b meets the plane (q, n), or -1"),
    ("point_triangle_distance", (((_V3,) * 4, _F),), (_x_point_triangle_distance,),
     "point_triangle_distance(p, a, b, c): distance from p to the triangle abc"),
    ("segment_triangle", (((_V3,) * 5, _F),), (_x_segment_triangle,),
     "segment_triangle(a, b, p, q, r): s in [0, 1] where a→b meets triangle pqr, or -1"),
    ("flip_quality", (((_V3,) * 4, _F),), (_x_flip_quality,),
     "flip_quality(a, b, c, d): smaller new triangle over the quad if edge ab of abc, bad "
     "flipped; <= 0 if not convex"),
]
"""(name, signatures, expansions, doc) of each geometric built-in."""
