"""The geometric built-ins (``side``, ``segment_plane``, ``point_triangle_distance``,
``segment_triangle``, ``flip_quality``) on both back ends, against references written here
from other formulas (Ericson's closest point on a triangle by Voronoi regions,
Möller–Trumbore's ray–triangle test, 2D areas for the flip), with hypothesis, and their
touching and degenerate cases by hand."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from gmrules.engine.compile.kernels import Kernel, build_kernel
from gmrules.engine.mesh.generators import polyline
from gmrules.rules.compile import lower_attribute
from gmrules.rules.parser import parse
from gmrules.rules.symbols import collect
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

ARGS = "pabcqr"
CALLS = {
    "side": "side(v.p, v.a, v.b)",
    "segment_plane": "segment_plane(v.p, v.a, v.b, v.c)",
    "point_triangle_distance": "point_triangle_distance(v.p, v.a, v.b, v.c)",
    "segment_triangle": "segment_triangle(v.p, v.a, v.b, v.c, v.q)",
    "flip_quality": "flip_quality(v.p, v.a, v.b, v.c)",
}


@functools.cache
def _kernel(name: str, backend: str) -> Kernel:
    text = "gmap 1\nembedding pos : vec3 on vertex\nembedding out : float on vertex = 0\n"
    text += "".join(f"embedding {x} : vec3 on vertex = 0\n" for x in ARGS)
    text += f"attribute f(v: vertex) {{ v.out = {CALLS[name]} }}\n"
    s = collect([parse(text)])
    return build_kernel(lower_attribute(s.attributes["f"], s), backend)


def run(name: str, backend: str, *points: np.ndarray) -> np.ndarray:
    """The built-in on rows of points: each argument (rows, 3); returns (rows,)."""
    rows = points[0].shape[0]
    g = polyline(rows - 1) if rows > 1 else polyline(1)
    n = g.count_cells("vertex")
    for x, value in zip(ARGS, points, strict=False):
        vals = np.zeros((n, 3))
        vals[:rows] = value
        g.add_embedding(x, "vec3", "vertex", values=vals)
    g.add_embedding("out", "float", "vertex", values=np.zeros(n))
    _kernel(name, backend).run(g)
    return g.values("out")[:rows].copy()


BACKENDS = ["numba", "numpy"]


def _rows(*points: tuple[float, float, float]) -> np.ndarray:
    return np.array([points], dtype=np.float64)


# ------------------------------------------------------------------------ references

def ref_side(p: np.ndarray, q: np.ndarray, n: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):  # rows with a zero normal are left out by the caller
        unit = n / np.linalg.norm(n, axis=1, keepdims=True)
    return np.einsum("ij,ij->i", p - q, unit)


def ref_closest_on_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
                            ) -> np.ndarray:
    """Ericson, Real-Time Collision Detection §5.1.5 (a non-degenerate triangle)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = ab @ ap, ac @ ap
    if d1 <= 0 and d2 <= 0:
        return a
    bp = p - b
    d3, d4 = ab @ bp, ac @ bp
    if d3 >= 0 and d4 <= d3:
        return b
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        return a + d1 / (d1 - d3) * ab
    cp = p - c
    d5, d6 = ab @ cp, ac @ cp
    if d6 >= 0 and d5 <= d6:
        return c
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        return a + d2 / (d2 - d6) * ac
    va = d3 * d6 - d5 * d4
    if va <= 0 and (d4 - d3) >= 0 and (d5 - d6) >= 0:
        return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
    denom = 1.0 / (va + vb + vc)
    return a + ab * (vb * denom) + ac * (vc * denom)


def ref_moller_trumbore(a: np.ndarray, b: np.ndarray, p: np.ndarray, q: np.ndarray,
                        r: np.ndarray) -> tuple[float, float]:
    """(s, margin): Möller–Trumbore's t along a → b, or −1, and how far the hit is from
    every boundary of the test (in barycentric and segment parameter units)."""
    d, e1, e2 = b - a, q - p, r - p
    h = np.cross(d, e2)
    det = e1 @ h
    if abs(det) < 1e-12:
        return -1.0, 0.0
    f = 1.0 / det
    w = a - p
    u = f * (w @ h)
    k = np.cross(w, e1)
    v = f * (d @ k)
    t = f * (e2 @ k)
    margin = min(abs(u), abs(v), abs(1 - u - v), abs(t), abs(1 - t))
    hit = u >= 0 and v >= 0 and u + v <= 1 and 0 <= t <= 1
    return (t if hit else -1.0), margin


coords = arrays(np.float64, (12, 5, 3), elements=st.floats(-2, 2, allow_nan=False,
                                                           allow_subnormal=False))


# ------------------------------------------------------------------------ properties

@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=40, deadline=None)
@given(pts=coords)
def test_side_is_the_signed_plane_distance(backend: str, pts: np.ndarray) -> None:
    p, q, n = pts[:, 0], pts[:, 1], pts[:, 2]
    keep = np.linalg.norm(n, axis=1) > 1e-3
    got = run("side", backend, p, q, n)
    np.testing.assert_allclose(got[keep], ref_side(p, q, n)[keep], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=40, deadline=None)
@given(pts=coords)
def test_segment_plane_is_where_the_segment_crosses(backend: str, pts: np.ndarray) -> None:
    a, b, q, n = pts[:, 0], pts[:, 1], pts[:, 2], pts[:, 3]
    got = run("segment_plane", backend, a, b, q, n)
    num = np.einsum("ij,ij->i", q - a, n)
    den = np.einsum("ij,ij->i", b - a, n)
    for i in range(len(a)):
        if abs(den[i]) < 1e-6:
            continue  # nearly parallel: the crossing parameter is ill-conditioned
        s = num[i] / den[i]
        if min(abs(s), abs(1 - s)) < 1e-9:
            continue  # at an end, within rounding
        if 0 <= s <= 1:
            assert got[i] == pytest.approx(s, rel=1e-9, abs=1e-9)
            x = a[i] + got[i] * (b[i] - a[i])
            assert abs((x - q[i]) @ n[i]) <= 1e-8 * (1 + np.linalg.norm(n[i]))
        else:
            assert got[i] == -1.0


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=40, deadline=None)
@given(pts=coords)
def test_point_triangle_distance_is_ericsons(backend: str, pts: np.ndarray) -> None:
    p, a, b, c = pts[:, 0], pts[:, 1], pts[:, 2], pts[:, 3]
    got = run("point_triangle_distance", backend, p, a, b, c)
    for i in range(len(p)):
        if np.linalg.norm(np.cross(b[i] - a[i], c[i] - a[i])) < 1e-6:
            continue  # Ericson's formula needs an area; degenerate cases are below
        want = np.linalg.norm(p[i] - ref_closest_on_triangle(p[i], a[i], b[i], c[i]))
        assert got[i] == pytest.approx(want, rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=60, deadline=None)
@given(pts=coords)
def test_segment_triangle_is_moller_trumbore(backend: str, pts: np.ndarray) -> None:
    a, b, p, q, r = (pts[:, k] for k in range(5))
    got = run("segment_triangle", backend, a, b, p, q, r)
    for i in range(len(a)):
        if np.linalg.norm(np.cross(q[i] - p[i], r[i] - p[i])) < 1e-6:
            continue
        want, margin = ref_moller_trumbore(a[i], b[i], p[i], q[i], r[i])
        if margin < 1e-7:
            continue  # on a boundary of the test, within rounding: the cases below
        assert got[i] == pytest.approx(want, rel=1e-8, abs=1e-10)


# --------------------------------------------------------------- degenerate cases

Z = (0.0, 0.0, 0.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_side_normalises_the_normal_and_is_zero_on_the_plane(backend: str) -> None:
    got = run("side", backend, *(np.array(x, dtype=float) for x in (
        [(0, 0, 3), (5, -2, 0), (0, 0, -1)], [Z, Z, Z], [(0, 0, 2), (0, 0, 7), (0, 0, 0.5)])))
    assert got.tolist() == [3.0, 0.0, -1.0]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("a", "b", "want"), [
    ((0, 0, -1), (0, 0, 1), 0.5),      # crosses in the middle
    ((0, 0, 0), (0, 0, 1), 0.0),       # touches at a
    ((0, 0, -3), (0, 0, 0), 1.0),      # touches at b
    ((0, 0, 1), (0, 0, 2), -1.0),      # both on one side
    ((0, 0, 1), (4, 0, 1), -1.0),      # parallel, off the plane
    ((0, 0, 0), (4, 1, 0), -1.0),      # parallel, in the plane
    ((1, 1, 1), (1, 1, 1), -1.0),      # zero length
])
def test_segment_plane_cases(backend: str, a: tuple, b: tuple, want: float) -> None:
    got = run("segment_plane", backend, _rows(a), _rows(b), _rows(Z), _rows((0, 0, 5)))
    assert got[0] == want


@pytest.mark.parametrize("backend", BACKENDS)
def test_segment_plane_with_a_zero_normal_never_crosses(backend: str) -> None:
    got = run("segment_plane", backend, _rows((0, 0, -1)), _rows((0, 0, 1)), _rows(Z),
              _rows(Z))
    assert got[0] == -1.0


TRI = ((0, 0, 0), (1, 0, 0), (0, 1, 0))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("p", "tri", "want"), [
    ((0, 0, 0), TRI, 0.0),                          # at a vertex
    ((0.5, 0, 0), TRI, 0.0),                        # on an edge
    ((0.25, 0.25, 2), TRI, 2.0),                    # above the inside
    ((-3, -4, 0), TRI, 5.0),                        # in a vertex region
    ((0.5, -2, 0), TRI, 2.0),                       # in an edge region
    ((1, 1, 0), TRI, np.sqrt(0.5)),                 # beyond the long edge
    ((1, 2, 0), ((0, 0, 0), (1, 0, 0), (3, 0, 0)), 2.0),  # collinear: the segment [0, 3]
    ((5, 4, 0), ((0, 0, 0), (1, 0, 0), (2, 0, 0)), 5.0),  # collinear: from its end (2, 0, 0)
    ((3, 4, 0), (Z, Z, Z), 5.0),                    # a point
])
def test_point_triangle_distance_cases(backend: str, p: tuple, tri: tuple, want: float
                                       ) -> None:
    got = run("point_triangle_distance", backend, _rows(p), *(_rows(x) for x in tri))
    assert got[0] == pytest.approx(want, abs=1e-15)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("a", "b", "tri", "want"), [
    ((0.25, 0.25, -1), (0.25, 0.25, 1), TRI, 0.5),   # through the inside
    ((0, 0, -1), (0, 0, 3), TRI, 0.25),              # through a vertex
    ((0.5, 0, -1), (0.5, 0, 1), TRI, 0.5),           # through an edge
    ((0.5, 0.5, -1), (0.5, 0.5, 1), TRI, 0.5),       # through the long edge's middle
    ((1, 1, -1), (1, 1, 1), TRI, -1.0),              # beside it
    ((0.25, 0.25, 0), (0.25, 0.25, 1), TRI, 0.0),    # touches at a
    ((0.25, 0.25, 1), (0.25, 0.25, 2), TRI, -1.0),   # stops short
    ((-1, 0.25, 0), (2, 0.25, 0), TRI, -1.0),        # in the triangle's plane
    ((0, 0, -1), (0, 0, 1), ((0, 0, 0), (1, 0, 0), (2, 0, 0)), -1.0),  # zero area
])
def test_segment_triangle_cases(backend: str, a: tuple, b: tuple, tri: tuple, want: float
                                ) -> None:
    got = run("segment_triangle", backend, _rows(a), _rows(b), *(_rows(x) for x in tri))
    assert got[0] == want


# ------------------------------------------------------------------------ flip_quality

def _cross2(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def ref_flip_quality(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
                     ) -> float | None:
    """In the plane (2D points): the smaller new triangle's area over the quadrilateral's
    when the segments ab and cd cross properly (a convex quadrilateral acbd), else None."""
    o = [np.sign(_cross2(q - p, r - p)) for p, q, r in ((c, d, a), (c, d, b), (a, b, c),
                                                         (a, b, d))]
    if not (o[0] * o[1] < 0 and o[2] * o[3] < 0):
        return None
    quad = abs(_cross2(b - a, c - a)) / 2 + abs(_cross2(b - a, d - a)) / 2
    return min(abs(_cross2(c - a, d - a)), abs(_cross2(c - b, d - b))) / 2 / quad


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=60, deadline=None)
@given(pts=arrays(np.float64, (4, 2), elements=st.floats(-1, 1)),
       angles=arrays(np.float64, 3, elements=st.floats(0, 6.3)),
       shift=arrays(np.float64, 3, elements=st.floats(-5, 5)))
def test_flip_quality_is_the_smaller_new_triangle_in_the_plane(backend: str, pts: np.ndarray,
                                                               angles: np.ndarray,
                                                               shift: np.ndarray) -> None:
    """Quadrilaterals drawn in a plane, then turned and moved in space: the built-in equals
    the 2D reference when the quadrilateral is convex (and abc, abd are proper triangles on
    both sides of ab), and is ≤ 0 when it is not."""
    a, b, c, d = pts
    if min(abs(_cross2(b - a, c - a)), abs(_cross2(b - a, d - a))) < 1e-3 \
            or np.sign(_cross2(b - a, c - a)) == np.sign(_cross2(b - a, d - a)):
        return  # not two triangles on both sides of their shared edge
    x, y, z = angles
    rx = np.array([[1, 0, 0], [0, np.cos(x), -np.sin(x)], [0, np.sin(x), np.cos(x)]])
    rz = np.array([[np.cos(z), -np.sin(z), 0], [np.sin(z), np.cos(z), 0], [0, 0, 1]])
    ry = np.array([[np.cos(y), 0, np.sin(y)], [0, 1, 0], [-np.sin(y), 0, np.cos(y)]])
    rot = rz @ ry @ rx
    space = [_rows(*[tuple(rot @ np.array([*q, 0.0]) + shift)]) for q in (a, b, c, d)]
    got = float(run("flip_quality", backend, *space)[0])
    want = ref_flip_quality(a, b, c, d)
    if want is None:
        assert got <= 1e-12
    else:
        assert got == pytest.approx(want, abs=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_flip_quality_cases(backend: str) -> None:
    """A square's diagonal: 1/2; a kite whose flip would fold: < 0; an old vertex on the new
    diagonal (the √3 degeneracy): 0; all four points on a line (zero normal): −1."""
    def q(*four: tuple[float, float, float]) -> float:
        return float(run("flip_quality", backend, *[_rows(p) for p in four])[0])

    assert q((0, 0, 0), (1, 1, 0), (1, 0, 0), (0, 1, 0)) == pytest.approx(0.5)
    assert q((0, 0, 0), (1, 0, 0), (0.5, 1, 0), (0.5, -1, 0)) == pytest.approx(0.5)
    assert q((0, 0, 0), (1, 0, 0), (2, 1, 0), (2, -1, 0)) < 0
    assert q((0, 0, 0), (2, 0, 0), (1, 1, 0), (-1, -1, 0)) == pytest.approx(0.0, abs=1e-15)
    assert q((0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)) == -1.0
