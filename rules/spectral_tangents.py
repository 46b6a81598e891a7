"""Tangent rules of whole spectral built-ins (``polar``, ``eigvalsh``), for derivative kernels.

Differentiating the unrolled Jacobi sweeps of :mod:`gmrules.rules.spectral` statement by
statement gives a tangent per sweep statement and per input direction: for ``polar`` in a
tetrahedron's force (12 directions) a derivative kernel of 5,261 lines whose first numba
compile ran over 10 minutes and 4 GB without finishing.  A rule here replaces that: it
emits the built-in's value by its usual expansion (no tangents) and then the tangent from
the closed-form derivative of the factorisation, a few dozen operations per direction.

Each rule is a :data:`CallRule`: ``rule(args, dargs, emit) -> (value, tangents)``, with
``args`` the components of each argument (generated names or literals), ``dargs`` the
tangent of each of those components (direction -> expression text, a missing direction
being 0), ``emit`` the statement emitter (``tN = <expression>``, returning ``tN``; nothing
it emits is differentiated), ``value`` the components of the result and ``tangents`` the
tangent of each.

Formulas (matrices row-major, as the numba back end's components):

- ``polar(F) = R`` with F = R S, S = Rᵀ F symmetric.  Rᵀ dF = W S + dS with W = Rᵀ dR skew
  and dS symmetric, so the skew part A = Rᵀ dF − dFᵀ R equals W S + S W; for W = [w]× that
  is [(tr(S) I − S) w]×, so w = (tr(S) I − S)⁻¹ vee(A) and dR = R [w]× (vee: the axial
  vector, A = [a]×; e.g. Higham, *Functions of Matrices*, 2008, §8.1 for the Fréchet
  derivative of the polar factor).  tr(S) I − S has the eigenvalues σi + σj (i < j) of the
  signed singular values σ of F (the smallest one negative when det F < 0, as R keeps
  det R = +1): invertible wherever the rotation is differentiable (F of rank ≥ 2 and, for
  det F < 0, σ2 ≠ |σ3|).  The 3×3 inverse is the adjugate over the determinant, once per
  row.
- ``eigvalsh(A) = λ`` (ascending, eigenvectors v_i from the same sweeps): dλ_i = v_iᵀ dA v_i
  (first-order perturbation of a simple eigenvalue), dA the symmetric matrix of the lower
  triangle's tangents, as the expansion reads only that triangle.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from gmrules.rules.spectral import _Jacobi, expand_polar

__all__ = ["CALL_RULES", "CallRule"]

Emit = Callable[[str], str]
Tangent = dict[int, str]
CallRule = Callable[[Sequence[Sequence[str]], Sequence[Sequence[Tangent]], Emit],
                    tuple[list[str], list[Tangent]]]
"""A built-in's forward value and tangent (see the module's docstring)."""


def _p(text: str) -> str:
    return text if text.replace("_", "").replace(".", "").isalnum() else f"({text})"


def _sum(terms: Sequence[tuple[float, str, str]]) -> str:
    """The text of Σ sign·x·y over the terms (sign ±1), the terms whose y is 0 left out."""
    out = ""
    for sign, x, y in terms:
        if y == "0.0":
            continue
        term = f"{_p(x)} * {_p(y)}"
        out = (f"-{term}" if sign < 0 else term) if not out else \
            f"{out} {'-' if sign < 0 else '+'} {term}"
    return out or "0.0"


def _emit_sum(terms: Sequence[tuple[float, str, str]], emit: Emit) -> str:
    """:func:`_sum` as a statement of its own, or the literal 0.0 (no statement)."""
    text = _sum(terms)
    return text if text == "0.0" else emit(text)


def _directions(tangents: Sequence[Tangent]) -> list[int]:
    return sorted(set().union(*(t.keys() for t in tangents)))


def _inverse_sym(b: Sequence[Sequence[str]], emit: Emit) -> list[list[str]]:
    """The inverse of the symmetric 3×3 matrix b (names), by adjugate over determinant."""
    c = [[emit(f"{b[(i + 1) % 3][(j + 1) % 3]} * {b[(i + 2) % 3][(j + 2) % 3]} - "
               f"{b[(i + 1) % 3][(j + 2) % 3]} * {b[(i + 2) % 3][(j + 1) % 3]}")
          if j >= i else "" for j in range(3)] for i in range(3)]
    for i in range(3):
        for j in range(i):
            c[i][j] = c[j][i]
    det = emit(f"{b[0][0]} * {c[0][0]} + {b[0][1]} * {c[0][1]} + {b[0][2]} * {c[0][2]}")
    inv = [[""] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            inv[i][j] = inv[j][i] = emit(f"{c[i][j]} / {det}")
    return inv


def polar_rule(args: Sequence[Sequence[str]], dargs: Sequence[Sequence[Tangent]],
               emit: Emit) -> tuple[list[str], list[Tangent]]:
    """``polar(F)``: R by :func:`~gmrules.rules.spectral.expand_polar`, dR = R [w]×."""
    f, df = args[0], dargs[0]
    r = expand_polar(args, emit)
    rm = [[r[3 * i + j] for j in range(3)] for i in range(3)]
    fm = [[f[3 * i + j] for j in range(3)] for i in range(3)]
    # S = sym(Rᵀ F) and B = tr(S) I − S (symmetric)
    s = [[""] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            rf = " + ".join(f"{rm[k][i]} * {fm[k][j]}" for k in range(3))
            fr = " + ".join(f"{rm[k][j]} * {fm[k][i]}" for k in range(3))
            s[i][j] = s[j][i] = emit(rf if i == j else f"0.5 * ({rf} + {fr})")
    b = [[emit(f"{s[(i + 1) % 3][(i + 1) % 3]} + {s[(i + 2) % 3][(i + 2) % 3]}") if i == j
          else f"-{s[i][j]}" for j in range(3)] for i in range(3)]
    for i in range(3):
        for j in range(i + 1, 3):
            b[i][j] = b[j][i] = emit(b[i][j])
    binv = _inverse_sym(b, emit)
    out: list[Tangent] = [{} for _ in range(9)]
    for d in _directions(df):
        dfm = [[df[3 * i + j].get(d, "0.0") for j in range(3)] for i in range(3)]
        # vee(Rᵀ dF − dFᵀ R): a_i = M_kj − M_jk for (i, j, k) cyclic, M = Rᵀ dF
        a = []
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            a.append(_emit_sum([*((1, rm[m][k], dfm[m][j]) for m in range(3)),
                                *((-1, rm[m][j], dfm[m][k]) for m in range(3))], emit))
        w = [_emit_sum([(1, binv[i][m], a[m]) for m in range(3)], emit) for i in range(3)]
        # (R [w]×)_ij = R_i,j+1 w_j+2 − R_i,j+2 w_j+1
        for i in range(3):
            for j in range(3):
                j1, j2 = (j + 1) % 3, (j + 2) % 3
                e = _emit_sum([(1, rm[i][j1], w[j2]), (-1, rm[i][j2], w[j1])], emit)
                if e != "0.0":
                    out[3 * i + j][d] = e
    return r, out


def eigvalsh_rule(args: Sequence[Sequence[str]], dargs: Sequence[Sequence[Tangent]],
                  emit: Emit) -> tuple[list[str], list[Tangent]]:
    """``eigvalsh(A)``: λ by the Jacobi sweeps (as ``expand_eigvalsh``), dλ_i = v_iᵀ dA v_i."""
    da = dargs[0]
    lam, cols = _Jacobi(args[0], emit).run()
    pairs = [(i, j) for i in range(3) for j in range(i + 1)]   # the lower triangle read
    out: list[Tangent] = []
    for v in cols:
        coef = {(i, j): emit(f"{v[i]} * {v[j]}" if i == j else f"2.0 * {v[i]} * {v[j]}")
                for i, j in pairs}
        lower = [da[3 * i + j] for i, j in pairs]
        t: Tangent = {}
        for d in _directions(lower):
            e = _emit_sum([(1, coef[(i, j)], da[3 * i + j].get(d, "0.0"))
                           for i, j in pairs], emit)
            if e != "0.0":
                t[d] = e
        out.append(t)
    return lam, out


CALL_RULES: dict[str, CallRule] = {"polar": polar_rule, "eigvalsh": eigvalsh_rule}
"""The built-ins (one signature each) whose derivative kernels use a rule of their own."""
