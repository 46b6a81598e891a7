"""Scalar expansions of the spectral built-ins (``eigvalsh``, ``eigh``, ``polar``) for numba.

Each expansion is straight-line code: a fixed number of emitted ``tN = <expression>`` lines
with no loop and no conditional expression, so that the scalar-coded form can be
differentiated line by line (a comparison only ever appears as a 0/1 factor).

Eigenvalues and eigenvectors of a symmetric 3×3 matrix come from :data:`SWEEPS` unrolled
cyclic Jacobi sweeps (Golub & Van Loan, *Matrix Computations*, 4th ed., Alg. 8.5.2 and the
symmetric 2×2 Schur decomposition of Alg. 8.5.1), each sweep rotating the pairs (0, 1),
(0, 2), (1, 2).  Cyclic Jacobi converges quadratically, repeated eigenvalues included.
Measured on 600,000 matrices (random, graded over 16 decades, clustered within 1e-12 to
1e-2): after three sweeps the eigenvalues are within 1e-9 |m|max of LAPACK's, after four
within 3.0e-15 |m|max, and a fifth sweep changes nothing; so four sweeps (``tests/
test_numba_eigen.py`` states the tolerances).  The code has no branch: selections are
products with 0/1 floats (``1.0 * (a > b)``), which numba compiles several times faster than
conditional expressions, and guarded divisions add 1 to a denominator that is 0.

Conventions, shared with the numpy back end (``gmrules.engine.compile.backend_numpy``):

- only the lower triangle of ``m`` is read (numpy's ``eigh``/``eigvalsh`` default
  ``UPLO="L"``);
- eigenvalues ascending; eigenvector ``k`` is column ``k``;
- each eigenvector's component of largest magnitude is positive (the first such component
  on a tie).  Eigenvectors of a repeated eigenvalue are any orthonormal basis of its
  eigenspace: there the back ends agree on ``V diag(w) Vᵀ``, not on ``V``.

``polar(m)`` is the rotation R of m = R S: with the eigenvectors v1, v2 of mᵀm of its two
largest eigenvalues, u1 and u2 the Gram–Schmidt orthonormalisation of m v1, m v2, and
R = [u1, u2, u1 × u2] [v1, v2, v1 × v2]ᵀ.  This is U diag(1, 1, ±1) Vᵀ of the SVD with the
sign that makes det R = +1, the numpy back end's convention (the singular direction of the
smallest singular value is flipped when det m < 0).  Measured against the SVD: 1.0e-13 on
100,000 random m, 1.1e-14 whatever σ3 (1e-2 to 1e-8 of σ1: u3 = u1 × u2 never divides by
σ3), but 8e-9 for σ2 = 1e-4 σ1 and 8e-5 for σ2 = 1e-6 σ1 (σ3 = σ2 / 2): going through
mᵀm squares the conditioning σ1 / (σ2 - σ3) of v2, where the factor itself is known to
about ε σ1 / (σ2 + σ3).  Rank-deficient m: a zero image m v1 falls back on v1 (m = 0
gives I) and a zero second one on a unit vector orthogonal to u1.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

__all__ = ["SWEEPS", "expand_eigh", "expand_eigvalsh", "expand_polar"]

Emit = Callable[[str], str]

SWEEPS = 4
"""Unrolled cyclic Jacobi sweeps (3 rotations each)."""

_PAIRS = ((0, 1), (0, 2), (1, 2))


def _lin(a: str, x: str, b: str, y: str) -> str:
    """The text of a·x + b·y, without the terms whose factor is the literal 0.0."""
    terms = [f"{p} * {q}" for p, q in ((a, x), (b, y)) if "0.0" not in (p, q)]
    return " + ".join(terms) if terms else "0.0"


class _Jacobi:
    """The state of the unrolled sweeps: the symmetric matrix ``a[i][j]`` (i ≤ j read) and
    the accumulated rotation ``v`` (row-major names), both as generated names."""

    def __init__(self, lower: Sequence[str], emit: Emit) -> None:
        self.emit = emit
        self.a = [["0.0"] * 3 for _ in range(3)]
        for i in range(3):
            for j in range(i + 1):
                self.a[i][j] = self.a[j][i] = lower[3 * i + j]
        self.v = [["1.0" if i == j else "0.0" for j in range(3)] for i in range(3)]

    def rotate(self, p: int, q: int) -> None:
        """Zero a[p][q] by the rotation J of the symmetric Schur decomposition: a ← Jᵀ a J,
        v ← v J, J = [[c, s], [-s, c]] in the (p, q) plane (GvL Alg. 8.5.1)."""
        e, a = self.emit, self.a
        apq, app, aqq = a[p][q], a[p][p], a[q][q]
        r = 3 - p - q
        # t = tan θ = sgn(τ) / (|τ| + √(1 + τ²)), τ = d / (2 a_pq), d = a_qq − a_pp, written
        # as 2 b sgn(d) / (|δ| + √(δ² + 4 b²)) with δ = d / k, b = a_pq / k, k = |d| + 2|a_pq|:
        # no division by a small a_pq, and no square that underflows or overflows
        d = e(f"{aqq} - {app}")
        # (k = 0: δ = b = t = 0 through the denominators k + 1 and 0 + 1)
        k = e(f"abs({d}) + 2.0 * abs({apq})")
        z = e(f"1.0 * ({k} == 0.0)")
        dd = e(f"{d} / ({k} + {z})")
        b = e(f"{apq} / ({k} + {z})")
        t = e(f"2.0 * {b} * (1.0 - 2.0 * ({dd} < 0.0)) / (abs({dd}) + math.sqrt({dd} * {dd}"
              f" + 4.0 * {b} * {b}) + {z})")
        c = e(f"1.0 / math.sqrt(1.0 + {t} * {t})")
        s = e(f"{t} * {c}")
        ms = e(f"-{s}")
        a[p][p] = e(f"{app} - {t} * {apq}")
        a[q][q] = e(f"{aqq} + {t} * {apq}")
        a[p][q] = a[q][p] = "0.0"
        arp, arq = a[r][p], a[r][q]
        a[r][p] = a[p][r] = e(_lin(c, arp, ms, arq))
        a[r][q] = a[q][r] = e(_lin(s, arp, c, arq))
        for k in range(3):
            vkp, vkq = self.v[k][p], self.v[k][q]
            self.v[k][p] = e(_lin(c, vkp, ms, vkq))
            self.v[k][q] = e(_lin(s, vkp, c, vkq))

    def run(self, sweeps: int | None = None) -> tuple[list[str], list[list[str]]]:
        """Eigenvalues ascending and the matching eigenvectors as columns (v[row][col]),
        after ``sweeps`` sweeps (default :data:`SWEEPS`)."""
        for _ in range(SWEEPS if sweeps is None else sweeps):
            for p, q in _PAIRS:
                self.rotate(p, q)
        w = [self.a[i][i] for i in range(3)]
        cols = [[self.v[k][j] for k in range(3)] for j in range(3)]
        for i, j in ((0, 1), (1, 2), (0, 1)):     # a sorting network of three
            sw = self.emit(f"1.0 * ({w[i]} > {w[j]})")
            w[i], w[j] = _select(sw, w[j], w[i], self.emit), _select(sw, w[i], w[j], self.emit)
            ci, cj = cols[i], cols[j]
            cols[i] = [_select(sw, y, x, self.emit) for x, y in zip(ci, cj, strict=True)]
            cols[j] = [_select(sw, x, y, self.emit) for x, y in zip(ci, cj, strict=True)]
        return w, cols


def _select(f: str, a: str, b: str, emit: Emit) -> str:
    """a where the 0/1 float ``f`` is 1, else b (both finite): branch-free."""
    return emit(f"{a} * {f} + {b} * (1.0 - {f})")


def _positive_largest(col: Sequence[str], emit: Emit) -> list[str]:
    """The column times the sign of its component of largest magnitude (first on a tie)."""
    x, y, z = col
    fx = emit(f"1.0 * (abs({x}) >= abs({y})) * (abs({x}) >= abs({z}))")
    fy = emit(f"1.0 * (abs({y}) >= abs({z}))")
    big = _select(fx, x, _select(fy, y, z, emit), emit)
    sg = emit(f"1.0 - 2.0 * ({big} < 0.0)")
    return [emit(f"{sg} * {c}") for c in col]


def expand_eigvalsh(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    """Eigenvalues of the symmetric matrix a[0] (lower triangle read), ascending."""
    w, _ = _Jacobi(a[0], emit).run()
    return w


def expand_eigh(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    """Unit eigenvectors of a[0] (lower triangle read) as the columns of a row-major mat3."""
    _, cols = _Jacobi(a[0], emit).run()
    cols = [_positive_largest(c, emit) for c in cols]
    return [cols[j][i] for i in range(3) for j in range(3)]


def _cross(u: Sequence[str], v: Sequence[str], emit: Emit) -> list[str]:
    return [emit(f"{u[1]} * {v[2]} - {u[2]} * {v[1]}"),
            emit(f"{u[2]} * {v[0]} - {u[0]} * {v[2]}"),
            emit(f"{u[0]} * {v[1]} - {u[1]} * {v[0]}")]


def _dot(u: Sequence[str], v: Sequence[str]) -> str:
    return f"{u[0]} * {v[0]} + {u[1]} * {v[1]} + {u[2]} * {v[2]}"


def _orthogonal(u: Sequence[str], emit: Emit) -> list[str]:
    """A unit vector orthogonal to the unit vector u (Hughes & Möller 1999)."""
    x, y, z = u
    big = emit(f"1.0 * (abs({x}) > abs({z}))")
    p = [emit(f"-{y} * {big}"), _select(big, x, emit(f"-{z}"), emit),
         emit(f"{y} * (1.0 - {big})")]
    n = emit(f"math.sqrt({_dot(p, p)})")
    return [emit(f"{c} / {n}") for c in p]


def _unit_or(w: Sequence[str], ok: str, other: Sequence[str], emit: Emit) -> list[str]:
    """w / |w| where the condition ``ok`` (on ``n``, |w|) holds, else ``other`` (finite)."""
    n = emit(f"math.sqrt({_dot(w, w)})")
    f = emit(f"1.0 * ({ok.format(n=n)})")
    return [emit(f"{c} / ({n} + (1.0 - {f})) * {f} + {o} * (1.0 - {f})")
            for c, o in zip(w, other, strict=True)]


def _minus_proj(w: Sequence[str], u: Sequence[str], emit: Emit) -> list[str]:
    """w − (u·w) u (u a unit vector)."""
    p = emit(_dot(u, w))
    return [emit(f"{c} - {p} * {d}") for c, d in zip(w, u, strict=True)]


def expand_polar(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    """The rotation R of a[0] = R S (row-major), det R = +1."""
    m = a[0]
    col = [[m[j], m[3 + j], m[6 + j]] for j in range(3)]
    lower = ["0.0"] * 9
    for i in range(3):
        for j in range(i + 1):
            lower[3 * i + j] = emit(_dot(col[i], col[j]))
    _, vs = _Jacobi(lower, emit).run()
    v1, v2 = vs[2], vs[1]                       # the two largest eigenvalues of mᵀm
    w1 = [emit(_dot([m[3 * i], m[3 * i + 1], m[3 * i + 2]], v1)) for i in range(3)]
    w2 = [emit(_dot([m[3 * i], m[3 * i + 1], m[3 * i + 2]], v2)) for i in range(3)]
    n1 = emit(f"math.sqrt({_dot(w1, w1)})")
    u1 = _unit_or(w1, "{n} > 0.0", v1, emit)
    g = _minus_proj(_minus_proj(w2, u1, emit), u1, emit)   # Gram–Schmidt, twice
    h = _minus_proj(v2, u1, emit)                           # rank ≤ 1: v2 ⊥ u1, if it can be
    alt = _unit_or(h, "{n} > 0.5", _orthogonal(u1, emit), emit)
    u2 = _unit_or(g, f"{{n}} > 1e-200 * {n1}", alt, emit)
    u3 = _cross(u1, u2, emit)
    v3 = _cross(v1, v2, emit)
    us, vv = (u1, u2, u3), (v1, v2, v3)
    return [emit(" + ".join(f"{us[k][i]} * {vv[k][j]}" for k in range(3)))
            for i in range(3) for j in range(3)]
