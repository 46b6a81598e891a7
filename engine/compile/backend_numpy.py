"""The numpy back end: IR expressions as whole-array operations over all rows.

Values are held as lists of scalar components (1 for bool/int/float, 3 for vec3, 9 for mat3
row-major), each a numpy array of shape (rows,) or a plain number for constants and
parameters.  Every operation works per component with the very formulas the numba back end
expands to, so the two back ends agree to the last bit wherever the underlying math functions
do.  Embedding reads gather by fancy indexing (``values[cell_of_row]``), reductions over an
orbit use sorted segments (``np.add.reduceat``), and reductions into shared cells use
``np.add.at`` / ``np.minimum.at`` in slot order, which is the order the numba back end's CSR
pass sums in.  Spectral built-ins (``eigvalsh``, ``eigh``, ``polar``) stack the components into
(rows, 3, 3) arrays for ``np.linalg`` (LAPACK); the numba back end expands them into unrolled
Jacobi sweeps (``gmrules.rules.spectral``), so these two agree to rounding (a few ulps of the
matrix), not to the bit, and ``eigh``'s columns are signed alike in both (largest component
positive).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from gmrules.engine.compile.backend_geometry import GEOMETRY_FUNCTIONS
from gmrules.rules import ir

if TYPE_CHECKING:
    from gmrules.engine.compile.kernels import Topology

__all__ = ["FUNCTIONS", "Inputs", "NumpyEvaluator", "run_numpy", "split", "stack"]

Comps = list[Any]
"""Scalar components of one value: arrays (rows,) or numbers."""

_SHAPES = {"bool": (), "int": (), "float": (), "vec3": (3,), "mat3": (3, 3)}
_DTYPES = {"bool": np.bool_, "int": np.int64, "float": np.float64, "vec3": np.float64,
           "mat3": np.float64}


def split(arr: np.ndarray, type_: str) -> Comps:
    """Components of an array (m, *shape) of a type: views (m,)."""
    if type_ == "vec3":
        return [arr[:, i] for i in range(3)]
    if type_ == "mat3":
        return [arr[:, i, j] for i in range(3) for j in range(3)]
    return [arr]


def stack(comps: Comps, type_: str, n: int) -> np.ndarray:
    """The array (n, *shape) of a value given by its components."""
    out = np.empty((n, *_SHAPES[type_]), dtype=_DTYPES[type_])
    flat = out.reshape(n, ir.SIZES[type_])
    for k, c in enumerate(comps):
        flat[:, k] = c
    return out


class Inputs:
    """What an evaluation reads: the rows' cells, embedding values, parameters, hoisted
    values, optionally restricted to selected rows.

    Args:
        topo: the gathered topology (dart paths, cell ids, reduction CSRs).
        values: embedding name -> values array (cells, *shape).
        orbits: embedding name -> orbit type.
        params: float64 array of the IR's parameters.
        hoisted: hoisted values (rows, *shape), or None.
        sel: indices of the selected rows, or None for all rows.
    """

    def __init__(self, topo: Topology, values: dict[str, np.ndarray],
                 orbits: dict[str, tuple[int, ...]], params: np.ndarray,
                 hoisted: Sequence[np.ndarray] | None = None, sel: np.ndarray | None = None
                 ) -> None:
        self.topo = topo
        self.values = values
        self.orbits = orbits
        self.params = params
        self.hoisted = hoisted
        self.sel = sel
        self.n = topo.n if sel is None else int(sel.size)

    def rows(self, a: np.ndarray) -> np.ndarray:
        """A per-row array restricted to the selected rows."""
        return a if self.sel is None else a[self.sel]

    def read(self, path: int, emb: str, type_: str) -> Comps:
        cells = self.rows(self.topo.cid(path, self.orbits[emb]))
        return split(np.take(self.values[emb], cells, axis=0), type_)  # rows: 6x a fancy index

    def reduce(self, node: ir.Reduce) -> Comps:
        at = self.rows(self.topo.cid(node.path, node.orbit))
        if self.sel is None and 4 * at.size >= self.topo.gmap.cell_index(node.orbit).count:
            off, cells = self.topo.red(node.orbit, self.orbits[node.emb])
        else:  # a few rows (a re-run, a guard on some candidates): their orbits only
            off, cells, at = self.topo.red_of(node.orbit, self.orbits[node.emb], at)
        if node.kind == "count":
            return [np.diff(off)[at]]
        vals = np.take(self.values[node.emb], cells, axis=0)
        starts = off[:-1]
        if node.kind in ("sum", "mean"):
            seg = np.add.reduceat(vals, starts, axis=0)
        elif node.kind == "min":
            seg = np.minimum.reduceat(vals, starts, axis=0)
        else:
            seg = np.maximum.reduceat(vals, starts, axis=0)
        emb_type = "float" if vals.ndim == 1 else ("vec3" if vals.ndim == 2 else "mat3")
        comps = split(seg[at], emb_type)
        if node.kind == "mean":
            count = np.diff(off)[at]
            comps = [c / count for c in comps]
        return comps

    def hoist(self, index: int, type_: str) -> Comps:
        assert self.hoisted is not None
        return split(self.rows(self.hoisted[index]), type_)


# --------------------------------------------------------------------- built-ins

def _dot3(a: Comps, b: Comps) -> Any:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _row(m: Comps, i: int) -> Comps:
    return m[3 * i: 3 * i + 3]


def _col(m: Comps, j: int) -> Comps:
    return [m[j], m[3 + j], m[6 + j]]


def _det(m: Comps) -> Any:
    return (m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
            + m[2] * (m[3] * m[7] - m[4] * m[6]))


_ADJ = ((4, 8, 5, 7), (2, 7, 1, 8), (1, 5, 2, 4),
        (5, 6, 3, 8), (0, 8, 2, 6), (2, 3, 0, 5),
        (3, 7, 4, 6), (1, 6, 0, 7), (0, 4, 1, 3))


def _inv(m: Comps) -> Comps:
    d = _det(m)
    return [(m[p] * m[q] - m[r] * m[s]) / d for p, q, r, s in _ADJ]


def _cross(u: Comps, v: Comps) -> Comps:
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _matvec(m: Comps, v: Comps) -> Comps:
    return [_dot3(_row(m, i), v) for i in range(3)]


def _vecmat(v: Comps, m: Comps) -> Comps:
    return [_dot3(v, _col(m, j)) for j in range(3)]


def _matmat(a: Comps, b: Comps) -> Comps:
    return [_dot3(_row(a, i), _col(b, j)) for i in range(3) for j in range(3)]


def _product(sig: int, a: Sequence[Comps]) -> Comps:
    """dot / mul / matmul by signature (see rules.builtins)."""
    x, y = a
    kinds = (len(x), len(y))
    if kinds == (3, 3):
        return [_dot3(x, y)]
    if kinds == (9, 3):
        return _matvec(x, y)
    if kinds == (3, 9):
        return _vecmat(x, y)
    return _matmat(x, y)


def _mat_stack(m: Comps) -> np.ndarray:
    n = max((np.size(c) for c in m), default=1)
    out = np.empty((n, 3, 3))
    flat = out.reshape(n, 9)
    for k, c in enumerate(m):
        flat[:, k] = c
    return out


def _mat_split(a: np.ndarray) -> Comps:
    return [a[:, i, j] for i in range(3) for j in range(3)]


def _eigvalsh(m: Comps) -> Comps:
    w = np.linalg.eigvalsh(_mat_stack(m))
    return [w[:, i] for i in range(3)]


def _eigh(m: Comps) -> Comps:
    """Eigenvectors as columns, each with its component of largest magnitude positive (the
    first one on a tie), the convention of the numba expansion (gmrules.rules.spectral)."""
    _, v = np.linalg.eigh(_mat_stack(m))
    big = np.take_along_axis(v, np.argmax(np.abs(v), axis=1)[:, None, :], axis=1)
    v *= np.where(big < 0.0, -1.0, 1.0)
    return _mat_split(v)


def _polar(m: Comps) -> Comps:
    """Rotation R of m = R S (SVD; reflections turned into rotations)."""
    a = _mat_stack(m)
    u, _, vt = np.linalg.svd(a)
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, 2] *= -1.0
    return _mat_split(u @ vt)


def _qr_rotation(m: Comps) -> Comps:
    c0, c1 = _col(m, 0), _col(m, 1)
    n0 = np.sqrt(_dot3(c0, c0))
    q0 = [c / n0 for c in c0]
    p = _dot3(q0, c1)
    u1 = [c - p * q for c, q in zip(c1, q0, strict=True)]
    n1 = np.sqrt(_dot3(u1, u1))
    q1 = [c / n1 for c in u1]
    q2 = _cross(q0, q1)
    return [q0[0], q1[0], q2[0], q0[1], q1[1], q2[1], q0[2], q1[2], q2[2]]


def _elementwise(fn: Callable[[Any], Any]) -> Callable[[int, Sequence[Comps]], Comps]:
    return lambda sig, a: [fn(c) for c in a[0]]


def _pick_min(x: Any, y: Any) -> Any:
    return np.where(x <= y, x, y)


def _pick_max(x: Any, y: Any) -> Any:
    return np.where(x >= y, x, y)


def _clamp(sig: int, a: Sequence[Comps]) -> Comps:
    lo, hi = a[1][0], a[2][0]
    return [_pick_min(_pick_max(x, lo), hi) for x in a[0]]


def _as_float(x: Any) -> Any:
    return np.asarray(x, dtype=np.float64) if isinstance(x, np.ndarray) else float(x)


def _diag(sig: int, a: Sequence[Comps]) -> Comps:
    v = [_as_float(c) for c in a[0]]
    return [v[0], 0.0, 0.0, 0.0, v[1], 0.0, 0.0, 0.0, v[2]]


FUNCTIONS: dict[str, Callable[[int, Sequence[Comps]], Comps]] = {
    "dot": _product, "mul": _product, "matmul": _product,
    "cross": lambda sig, a: _cross(a[0], a[1]),
    "norm": lambda sig, a: [np.sqrt(sum((c * c for c in a[0][1:]), a[0][0] * a[0][0]))],
    "normalize": lambda sig, a: (lambda n: [c / n for c in a[0]])(np.sqrt(_dot3(a[0], a[0]))),
    "outer": lambda sig, a: [u * v for u in a[0] for v in a[1]],
    "trace": lambda sig, a: [a[0][0] + a[0][4] + a[0][8]],
    "det": lambda sig, a: [_det(a[0])],
    "inv": lambda sig, a: _inv(a[0]),
    "transpose": lambda sig, a: [a[0][3 * j + i] for i in range(3) for j in range(3)],
    "eigvalsh": lambda sig, a: _eigvalsh(a[0]),
    "eigh": lambda sig, a: _eigh(a[0]),
    "polar": lambda sig, a: _polar(a[0]),
    "qr_rotation": lambda sig, a: _qr_rotation(a[0]),
    "sqrt": _elementwise(np.sqrt), "exp": _elementwise(np.exp), "log": _elementwise(np.log),
    "sin": _elementwise(np.sin), "cos": _elementwise(np.cos), "tan": _elementwise(np.tan),
    "floor": _elementwise(np.floor), "abs": _elementwise(np.abs),
    "acos": _elementwise(np.arccos), "asin": _elementwise(np.arcsin),
    "atan": _elementwise(np.arctan),
    "atan2": lambda sig, a: [np.arctan2(a[0][0], a[1][0])],
    "min": lambda sig, a: [_pick_min(x, y) for x, y in zip(a[0], a[1], strict=True)],
    "max": lambda sig, a: [_pick_max(x, y) for x, y in zip(a[0], a[1], strict=True)],
    "clamp": _clamp,
    "float": lambda sig, a: [_as_float(a[0][0])],
    "vec3": lambda sig, a: [_as_float(c[0]) for c in a],
    "mat3": lambda sig, a: [_as_float(c) for arg in a for c in arg],
    "diag": _diag,
    **GEOMETRY_FUNCTIONS,
}
"""Numpy implementation of every built-in: (signature index, argument components) → result
components."""


# --------------------------------------------------------------------- evaluation

def _broadcast(a: Comps, b: Comps) -> tuple[Comps, Comps]:
    if len(a) == 1 and len(b) > 1:
        a = a * len(b)
    elif len(b) == 1 and len(a) > 1:
        b = b * len(a)
    return a, b


_BINARY: dict[str, Callable[[Any, Any], Any]] = {
    "+": np.add, "-": np.subtract, "*": np.multiply, "/": np.true_divide,
    "^": lambda x, y: np.power(_as_float(x), _as_float(y)),
    "==": np.equal, "!=": np.not_equal, "<": np.less, "<=": np.less_equal,
    ">": np.greater, ">=": np.greater_equal, "and": np.logical_and, "or": np.logical_or,
}


class NumpyEvaluator:
    """Evaluates IR nodes on the rows of an :class:`Inputs` (lets computed on demand)."""

    def __init__(self, inputs: Inputs, lets: Sequence[ir.Node] = ()) -> None:
        self.inputs = inputs
        self.lets = lets
        # by node identity: the IR's nodes live as long as this evaluator, and hashing a
        # frozen node walks its whole subtree on every lookup
        self.memo: dict[int, Comps] = {}

    def value(self, node: ir.Node) -> np.ndarray:
        """The node's value as an array (rows, *shape) (NaN/Inf as IEEE gives them, without
        warnings: entering ``np.errstate`` once here, not per node, which costs ~10 µs)."""
        with np.errstate(all="ignore"):
            return stack(self.comps(node), node.type, self.inputs.n)

    def comps(self, node: ir.Node) -> Comps:
        got = self.memo.get(id(node))
        if got is None:
            got = self.memo[id(node)] = self._eval(node)
        return got

    def _eval(self, node: ir.Node) -> Comps:
        inp = self.inputs
        if isinstance(node, ir.Const):
            return list(node.value)
        if isinstance(node, ir.ParamRef):
            value = inp.params[node.index]
            return [int(value) if node.type == "int" else float(value)]
        if isinstance(node, ir.Read):
            return inp.read(node.path, node.emb, node.type)
        if isinstance(node, ir.Reduce):
            return inp.reduce(node)
        if isinstance(node, ir.LetRef):  # the lets it needs first, in order: no deep recursion
            for j in ir.lets_needed(self.lets, node.index, lambda j: id(self.lets[j]) in self.memo):
                self.comps(self.lets[j])
            return self.comps(self.lets[node.index])
        if isinstance(node, ir.HoistRef):
            return inp.hoist(node.index, node.type)
        if isinstance(node, ir.Component):
            return [self.comps(node.arg)[node.index]]
        if isinstance(node, ir.Unary):
            a = self.comps(node.arg)
            return [np.logical_not(c) for c in a] if node.op == "not" else [-c for c in a]
        if isinstance(node, ir.Binary):
            a, b = _broadcast(self.comps(node.left), self.comps(node.right))
            fn = _BINARY[node.op]
            return [fn(x, y) for x, y in zip(a, b, strict=True)]
        if isinstance(node, ir.Cond):
            c = self.comps(node.cond)[0]
            a, b = self.comps(node.a), self.comps(node.b)
            return [np.where(c, x, y) for x, y in zip(a, b, strict=True)]
        assert isinstance(node, ir.Call)
        return FUNCTIONS[node.func](node.sig, [self.comps(a) for a in node.args])


# --------------------------------------------------------------------- kernels

def run_numpy(kernel: ir.KernelIR, topo: Topology, values: dict[str, np.ndarray],
              orbits: dict[str, tuple[int, ...]], params: np.ndarray,
              hoisted: Sequence[np.ndarray] | None, rows: np.ndarray | None = None,
              admit: Sequence[np.ndarray | None] | None = None) -> int:
    """Run a kernel with whole-array operations; returns the number of rows that wrote.

    All values are computed from the state before the rule (a later statement's read of
    the row's own new value is a let of the IR, see :mod:`gmrules.rules.own_cells`), then
    the writes land in statement order: ``=`` by fancy assignment (each row owns its
    target), ``+= -=`` by ``np.add.at``, ``min= max=`` by ``np.minimum.at`` /
    ``np.maximum.at``.

    Args:
        rows: if given, only these rows (ascending row indices) run.
        admit: if given, per store None or a bool array (target cells,): that store lands
            only in the target cells marked True (a re-run that rebuilds some sums).
    """
    inputs = Inputs(topo, values, orbits, params, hoisted, rows)
    if kernel.guard is not None:
        g = NumpyEvaluator(inputs).value(kernel.guard).astype(bool)
        if not g.all():
            sel = np.flatnonzero(g) if rows is None else rows[g]
            inputs = Inputs(topo, values, orbits, params, hoisted, sel)
    ev = NumpyEvaluator(inputs, kernel.lets)
    results = [ev.value(w.value) for w in kernel.stores]
    for k, (w, val) in enumerate(zip(kernel.stores, results, strict=True)):
        target = values[w.emb]
        cells = inputs.rows(topo.cid(w.path, orbits[w.emb]))
        if admit is not None and admit[k] is not None:
            keep = admit[k][cells]
            cells, val = cells[keep], val[keep]
        if w.op == "=":
            target[cells] = val
        elif w.op == "+=":
            np.add.at(target, cells, val)
        elif w.op == "-=":
            np.add.at(target, cells, -val)
        elif w.op == "min=":
            np.minimum.at(target, cells, val)
        else:
            np.maximum.at(target, cells, val)
    return inputs.n
