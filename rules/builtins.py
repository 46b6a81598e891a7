"""The built-in functions of the `.rules` language.

Each entry gives the name, the signatures (argument types → result type), whether the numba
back end supports it, and its scalar expansion for numba: a function from the arguments'
scalar components (generated local names, row-major for mat3) to the result's components.
The numpy back end implements every built-in (``gmrules.engine.compile.backend_numpy.FUNCTIONS``).

Typing decisions (see also :mod:`gmrules.rules.types`):

- ``*`` and ``/`` are elementwise between equal types, or broadcast a scalar over a vec3 or
  mat3 (numpy semantics).  ``mat3 * vec3`` is an error: the matrix product is ``mul(a, b)``
  (alias ``matmul``), defined for mat3·vec3, mat3·mat3 and vec3·mat3; ``dot`` is the vec3
  inner product (and, like numpy's ``dot``, also the matrix product on matrices).
- ``eigvalsh(m)`` gives the eigenvalues of a symmetric matrix, ascending, as a vec3;
  ``eigh(m)`` the matching unit eigenvectors as the columns of a mat3, each with its component
  of largest magnitude positive (both read the lower triangle of m); ``polar(m)`` the rotation
  R of the polar decomposition m = R S (det R = +1: for det m < 0, R = U diag(1, 1, -1) Vᵀ);
  their numba expansions are in :mod:`gmrules.rules.spectral`; ``qr_rotation(m)`` the Q of
  m = Q R with a positive diagonal of R (Gram–Schmidt on the columns).
- ``mat3(r0, r1, r2)`` builds a matrix from three row vectors, ``mat3(9 scalars)`` from its
  entries row by row; ``diag(v)`` a diagonal matrix; ``I3`` is the identity.
- An int is accepted where a float is expected.
- The geometric built-ins ``side``, ``segment_plane``, ``point_triangle_distance`` and
  ``segment_triangle`` (planes, segments, triangles) are in
  :mod:`gmrules.rules.builtins_geometry`, with their touching and degenerate cases.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from gmrules.rules.builtins_geometry import GEOMETRY
from gmrules.rules.spectral import expand_eigh, expand_eigvalsh, expand_polar

__all__ = [
    "BUILTINS",
    "CONSTANTS",
    "REDUCTIONS",
    "Builtin",
    "Emit",
    "match_signature",
]

Emit = Callable[[str], str]
"""Emits ``tN = <expression>`` in the generated loop body and returns ``tN``."""

Expansion = Callable[[Sequence[Sequence[str]], Emit], list[str]]

Sig = tuple[tuple[str, ...], str]


@dataclass(frozen=True)
class Builtin:
    """A built-in function.

    Attributes:
        name: the name used in `.rules` files.
        sigs: the signatures, tried in order: (argument types, result type).
        numba: whether the numba back end supports it.
        expand: per signature index, the scalar expansion for numba (None if unsupported).
        doc: one line for error hints and documentation.
    """

    name: str
    sigs: tuple[Sig, ...]
    numba: bool
    expand: tuple[Expansion | None, ...]
    doc: str = ""

    @property
    def arities(self) -> tuple[int, ...]:
        return tuple(sorted({len(a) for a, _ in self.sigs}))


def _accepts(want: str, got: str) -> bool:
    return want == got or (want == "float" and got == "int")


def match_signature(b: Builtin, types: Sequence[str]) -> tuple[int, str] | None:
    """The first signature of ``b`` accepting ``types`` (exact match first, then with
    int → float promotion): (signature index, result type), or None."""
    for exact in (True, False):
        for i, (args, result) in enumerate(b.sigs):
            if len(args) != len(types):
                continue
            if exact and tuple(args) == tuple(types):
                return i, result
            if not exact and all(_accepts(w, g) for w, g in zip(args, types, strict=True)):
                return i, result
    return None


# ------------------------------------------------------------------ scalar expansions

def _dot3(a: Sequence[str], b: Sequence[str]) -> str:
    return f"{a[0]} * {b[0]} + {a[1]} * {b[1]} + {a[2]} * {b[2]}"


def _row(m: Sequence[str], i: int) -> list[str]:
    return [m[3 * i], m[3 * i + 1], m[3 * i + 2]]


def _col(m: Sequence[str], j: int) -> list[str]:
    return [m[j], m[3 + j], m[6 + j]]


def _x_dot(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(_dot3(a[0], a[1]))]


def _x_matvec(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(_dot3(_row(a[0], i), a[1])) for i in range(3)]


def _x_vecmat(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(_dot3(a[0], _col(a[1], j))) for j in range(3)]


def _x_matmat(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(_dot3(_row(a[0], i), _col(a[1], j))) for i in range(3) for j in range(3)]


def _x_cross(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    u, v = a
    return [emit(f"{u[1]} * {v[2]} - {u[2]} * {v[1]}"),
            emit(f"{u[2]} * {v[0]} - {u[0]} * {v[2]}"),
            emit(f"{u[0]} * {v[1]} - {u[1]} * {v[0]}")]


def _x_norm(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(f"math.sqrt({_dot3(a[0], a[0])})")]


def _x_norm_m(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    m = a[0]
    s = " + ".join(f"{c} * {c}" for c in m)
    return [emit(f"math.sqrt({s})")]


def _x_normalize(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    n = emit(f"math.sqrt({_dot3(a[0], a[0])})")
    return [emit(f"{c} / {n}") for c in a[0]]


def _x_outer(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(f"{u} * {v}") for u in a[0] for v in a[1]]


def _x_trace(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    m = a[0]
    return [emit(f"{m[0]} + {m[4]} + {m[8]}")]


def _det_expr(m: Sequence[str]) -> str:
    return (f"{m[0]} * ({m[4]} * {m[8]} - {m[5]} * {m[7]}) "
            f"- {m[1]} * ({m[3]} * {m[8]} - {m[5]} * {m[6]}) "
            f"+ {m[2]} * ({m[3]} * {m[7]} - {m[4]} * {m[6]})")


def _x_det(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(_det_expr(a[0]))]


# adjugate: inv[i][j] = cofactor[j][i] / det, written out for row-major m0..m8
_ADJ = ((4, 8, 5, 7), (2, 7, 1, 8), (1, 5, 2, 4),
        (5, 6, 3, 8), (0, 8, 2, 6), (2, 3, 0, 5),
        (3, 7, 4, 6), (1, 6, 0, 7), (0, 4, 1, 3))


def _x_inv(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    m = a[0]
    d = emit(_det_expr(m))
    return [emit(f"({m[p]} * {m[q]} - {m[r]} * {m[s]}) / {d}") for p, q, r, s in _ADJ]


def _x_transpose(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    m = a[0]
    return [m[3 * j + i] for i in range(3) for j in range(3)]


def _x_map(fn: str) -> Expansion:
    def expand(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
        return [emit(f"{fn}({c})") for c in a[0]]
    return expand


def _x_map2(fn: str) -> Expansion:
    def expand(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
        return [emit(f"{fn}({x}, {y})") for x, y in zip(a[0], a[1], strict=True)]
    return expand


def _x_min(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(f"{x} if {x} <= {y} else {y}") for x, y in zip(a[0], a[1], strict=True)]


def _x_max(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(f"{x} if {x} >= {y} else {y}") for x, y in zip(a[0], a[1], strict=True)]


def _x_clamp(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    lo, hi = a[1][0], a[2][0]
    out = []
    for x in a[0]:
        t = emit(f"{x} if {x} >= {lo} else {lo}")
        out.append(emit(f"{t} if {t} <= {hi} else {hi}"))
    return out


def _x_float(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(f"float({c})") for c in a[0]]


def _x_concat(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    return [emit(f"float({c})") for arg in a for c in arg]


def _x_diag(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    v = a[0]
    z = "0.0"
    return [emit(f"float({v[0]})"), z, z, z, emit(f"float({v[1]})"), z, z, z,
            emit(f"float({v[2]})")]


def _x_qr_rotation(a: Sequence[Sequence[str]], emit: Emit) -> list[str]:
    """Classical Gram–Schmidt on the columns (same formulas as the numpy back end)."""
    m = a[0]
    c0, c1 = _col(m, 0), _col(m, 1)
    n0 = emit(f"math.sqrt({_dot3(c0, c0)})")
    q0 = [emit(f"{c} / {n0}") for c in c0]
    p = emit(_dot3(q0, c1))
    u1 = [emit(f"{c} - {p} * {q}") for c, q in zip(c1, q0, strict=True)]
    n1 = emit(f"math.sqrt({_dot3(u1, u1)})")
    q1 = [emit(f"{c} / {n1}") for c in u1]
    q2 = _x_cross([q0, q1], emit)
    return [q0[0], q1[0], q2[0], q0[1], q1[1], q2[1], q0[2], q1[2], q2[2]]


_F, _V, _M, _I, _B = "float", "vec3", "mat3", "int", "bool"


def _b(name: str, sigs: Sequence[tuple[Sig, Expansion | None]], doc: str) -> Builtin:
    return Builtin(name, tuple(s for s, _ in sigs), all(e is not None for _, e in sigs),
                   tuple(e for _, e in sigs), doc)


def _elementwise(name: str, fn: str, doc: str) -> Builtin:
    return _b(name, [(((_F,), _F), _x_map(fn)), (((_V,), _V), _x_map(fn))], doc)


_TABLE: list[Builtin] = [
    _b("dot", [(((_V, _V), _F), _x_dot), (((_M, _V), _V), _x_matvec),
               (((_V, _M), _V), _x_vecmat), (((_M, _M), _M), _x_matmat)],
       "dot(u, v): inner product of vec3s (matrix product for mat3)"),
    _b("mul", [(((_M, _V), _V), _x_matvec), (((_M, _M), _M), _x_matmat),
               (((_V, _M), _V), _x_vecmat)], "mul(m, v): matrix product"),
    _b("matmul", [(((_M, _V), _V), _x_matvec), (((_M, _M), _M), _x_matmat),
                  (((_V, _M), _V), _x_vecmat)], "matmul(a, b): matrix product"),
    _b("cross", [(((_V, _V), _V), _x_cross)], "cross(u, v): vector product"),
    _b("norm", [(((_V,), _F), _x_norm), (((_M,), _F), _x_norm_m)],
       "norm(v): Euclidean (Frobenius for mat3) norm"),
    _b("normalize", [(((_V,), _V), _x_normalize)], "normalize(v): v / norm(v)"),
    _b("outer", [(((_V, _V), _M), _x_outer)], "outer(u, v): the matrix u v^T"),
    _b("trace", [(((_M,), _F), _x_trace)], "trace(m)"),
    _b("det", [(((_M,), _F), _x_det)], "det(m)"),
    _b("inv", [(((_M,), _M), _x_inv)], "inv(m): inverse (adjugate over determinant)"),
    _b("transpose", [(((_M,), _M), _x_transpose)], "transpose(m)"),
    _b("eigvalsh", [(((_M,), _V), expand_eigvalsh)],
       "eigvalsh(m): eigenvalues of symmetric m, ascending"),
    _b("eigh", [(((_M,), _M), expand_eigh)], "eigh(m): eigenvectors of symmetric m as columns"),
    _b("polar", [(((_M,), _M), expand_polar)], "polar(m): rotation R of m = R S"),
    _b("qr_rotation", [(((_M,), _M), _x_qr_rotation)], "qr_rotation(m): Q of m = Q R"),
    _elementwise("sqrt", "math.sqrt", "sqrt(x)"),
    _elementwise("exp", "math.exp", "exp(x)"),
    _elementwise("log", "math.log", "log(x): natural logarithm"),
    _elementwise("sin", "math.sin", "sin(x)"),
    _elementwise("cos", "math.cos", "cos(x)"),
    _elementwise("tan", "math.tan", "tan(x)"),
    _elementwise("floor", "math.floor", "floor(x)"),
    _b("abs", [(((_I,), _I), _x_map("abs")), (((_F,), _F), _x_map("abs")),
               (((_V,), _V), _x_map("abs")), (((_M,), _M), _x_map("abs"))], "abs(x)"),
    _b("acos", [(((_F,), _F), _x_map("math.acos"))], "acos(x)"),
    _b("asin", [(((_F,), _F), _x_map("math.asin"))], "asin(x)"),
    _b("atan", [(((_F,), _F), _x_map("math.atan"))], "atan(x)"),
    _b("atan2", [(((_F, _F), _F), _x_map2("math.atan2"))], "atan2(y, x)"),
    _b("min", [(((_I, _I), _I), _x_min), (((_F, _F), _F), _x_min), (((_V, _V), _V), _x_min)],
       "min(a, b) (elementwise), or min(x.<orbit>.emb), a reduction"),
    _b("max", [(((_I, _I), _I), _x_max), (((_F, _F), _F), _x_max), (((_V, _V), _V), _x_max)],
       "max(a, b) (elementwise), or max(x.<orbit>.emb), a reduction"),
    _b("clamp", [(((_I, _I, _I), _I), _x_clamp), (((_F, _F, _F), _F), _x_clamp),
                 (((_V, _F, _F), _V), _x_clamp)], "clamp(x, lo, hi)"),
    _b("float", [(((_I,), _F), _x_float), (((_F,), _F), _x_float)], "float(i)"),
    _b("vec3", [(((_F, _F, _F), _V), _x_concat)], "vec3(x, y, z)"),
    _b("mat3", [(((_V, _V, _V), _M), _x_concat), (((_F,) * 9, _M), _x_concat)],
       "mat3(row0, row1, row2) or mat3(9 entries, row by row)"),
    _b("diag", [(((_V,), _M), _x_diag)], "diag(v): the diagonal matrix of v"),
]

_TABLE += [Builtin(name, sigs, True, expand, doc) for name, sigs, expand, doc in GEOMETRY]

BUILTINS: dict[str, Builtin] = {b.name: b for b in _TABLE}
"""Every built-in function by name (``if`` and the reductions are handled by the typer)."""

REDUCTIONS = ("sum", "mean", "min", "max", "count")
"""Reductions over an orbit: ``sum(x.<a0,a1>.pos)``."""

CONSTANTS: dict[str, tuple[str, tuple[float, ...]]] = {
    "I3": ("mat3", (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)),
    "pi": ("float", (3.141592653589793,)),
}
"""Named constants: type and flat value.  A parameter or let of the same name hides them."""
