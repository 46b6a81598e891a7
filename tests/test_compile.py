"""Lowering to the IR (rules/compile.py) and numpy evaluation of expressions."""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.compile.kernels import build_kernel, evaluate
from gmrules.engine.mesh.generators import grid
from gmrules.rules import ir
from gmrules.rules.compile import hoist, lower_attribute, lower_expression, lower_whole_assign
from gmrules.rules.errors import CheckError
from gmrules.rules.parser import parse
from gmrules.rules.symbols import Symbols, collect

SRC = """gmap 2
param dt = 1e-3, g = -9.81, half = dt / 2
embedding pos : vec3 on vertex
embedding rest : vec3 on vertex
embedding force : vec3 on vertex = 0
embedding mass : float on vertex = 1
embedding k : float on <a0>
attribute spring(e: <a0>) {
    let d = e.a0.pos - e.pos
    let L0 = norm(e.a0.rest - e.rest)
    let L = norm(d)
    e.force += e.k * (L - L0) * d / L
    e.a0.force -= e.k * (L - L0) * d / L
}
scene sc {
    fix v.pos.y > 0.4
    step { force = vec3(0, g, 0) * mass }
}
"""


@pytest.fixture(scope="module")
def symbols() -> Symbols:
    s = collect([parse(SRC)])
    assert not s.diagnostics
    return s


def fix_expr(symbols: Symbols, text: str) -> object:
    s = collect([parse(SRC.replace("fix v.pos.y > 0.4", f"fix {text}"))])
    return s.scenes["sc"].items[0].expr, s


def test_lower_expression_and_evaluate(symbols: Symbols) -> None:
    expr = symbols.scenes["sc"].items[0].expr
    e = lower_expression(expr, {"v": (1, 2)}, symbols)
    assert e.type == "bool"
    assert e.reads == frozenset({"pos"})
    assert e.paths == (ir.Path("v", ()),)
    g = grid(3, 3)
    darts = g.darts()
    got = evaluate(e, g, {"v": darts})
    assert got.dtype == bool and got.shape == darts.shape
    np.testing.assert_array_equal(got, g.dart_values("pos", darts)[:, 1] > 0.4)


def test_evaluate_node_assignment_two_variables() -> None:
    s = collect([parse("gmap 2\nembedding pos : vec3 on vertex\n"
                       "scene sc { fix (n0.pos + n1.pos) / 2 }")])
    e = lower_expression(s.scenes["sc"].items[0].expr, {"n0": (2,), "n1": (2,)}, s)
    g = grid(2, 2)
    n0 = g.darts()
    n1 = g.alphas[0, n0]
    got = evaluate(e, g, {"n0": n0, "n1": n1})
    want = (g.dart_values("pos", n0) + g.dart_values("pos", n1)) / 2
    assert got.shape == (n0.size, 3)
    np.testing.assert_array_equal(got, want)


def test_evaluate_reduction_and_params() -> None:
    s = collect([parse("gmap 2\nparam w = 2\nembedding pos : vec3 on vertex\n"
                       "scene sc { fix w * mean(f.<a0,a1>.pos) }")])
    e = lower_expression(s.scenes["sc"].items[0].expr, {"f": (0, 1)}, s)
    assert e.params == ("w",) and e.param_defaults == (2.0,)
    g = grid(2, 1)
    faces = g.cell_index((0, 1)).reps
    got = evaluate(e, g, {"f": faces})
    np.testing.assert_allclose(got, 2 * np.array([[0.25, 0.5, 0], [0.75, 0.5, 0]]))
    got3 = evaluate(e, g, {"f": faces}, {"w": 3.0})
    np.testing.assert_allclose(got3, 1.5 * got)


def test_lower_expression_raises_check_error(symbols: Symbols) -> None:
    expr, s = fix_expr(symbols, "v.poss.y > 0")
    with pytest.raises(CheckError) as info:
        lower_expression(expr, {"v": (1, 2)}, s)
    assert [d.code for d in info.value.errors] == ["E-unknown-embedding"]


def test_lower_attribute(symbols: Symbols) -> None:
    k = lower_attribute(symbols.attributes["spring"], symbols)
    assert k.orbit == (0,) and k.var == "e"
    assert k.reads == frozenset({"pos", "rest", "k"})
    assert k.writes == frozenset({"force"})
    assert k.paths[0] == ir.Path("e", ())
    assert [w.op for w in k.stores] == ["+=", "-="]
    assert [w.owned for w in k.stores] == [False, False]
    assert len(k.lets) == 3


def test_param_defaults_fold() -> None:
    s = collect([parse("gmap 2\nparam dt = 1e-3, half = dt / 2\nembedding m : float on vertex\n"
                       "attribute r(v: vertex) { v.m = v.m * half }")])
    k = lower_attribute(s.attributes["r"], s)
    assert k.params == ("half",) and k.param_defaults == (5e-4,)


def test_lower_whole_assign(symbols: Symbols) -> None:
    item = symbols.scenes["sc"].items[1].items[0]
    k = lower_whole_assign(item, symbols)
    assert k.orbit == (1, 2)
    assert k.writes == frozenset({"force"}) and k.reads == frozenset({"mass"})
    assert k.params == ("g",)
    assert k.stores[0].owned


def test_hoist_marks_rest_geometry(symbols: Symbols) -> None:
    k = lower_attribute(symbols.attributes["spring"], symbols)
    h = hoist(k, frozenset({"rest", "k"}))
    assert len(h.hoisted) == 1
    assert isinstance(h.hoisted[0], ir.Call) and h.hoisted[0].func == "norm"
    assert isinstance(h.lets[1], ir.HoistRef)
    assert h.reads == k.reads
    # written embeddings are never invariant; bare reads are not hoisted
    assert hoist(k, frozenset({"force", "k"})).hoisted == ()


def test_hoist_follows_invariant_lets() -> None:
    """A computation on invariant lets is hoisted even where it reads no embedding itself
    (``inv(J)`` of a ``J`` built from rest); one on constant lets only is not."""
    s = collect([parse(
        "gmap 2\nembedding rest : vec3 on vertex\nembedding pos : vec3 on vertex\n"
        "embedding f : vec3 on vertex\n"
        "attribute r(v: vertex) {\n"
        "  let g = vec3(1, 2, 3)\n"
        "  let J = outer(v.a0.rest - v.rest, g) + I3\n"
        "  let Ji = inv(J)\n"
        "  let n = mul(Ji, g)\n"
        "  let c = mul(I3, g) * 2\n"
        "  v.f = dot(n, v.pos) * n + c\n"
        "}")])
    k = lower_attribute(s.attributes["r"], s)
    h = hoist(k, frozenset({"rest"}))
    assert [type(x).__name__ for x in h.lets] == ["Call", "HoistRef", "HoistRef", "HoistRef",
                                                  "Binary"]
    funcs = [x.func for x in h.hoisted if isinstance(x, ir.Call)]
    assert funcs == ["inv", "mul"]  # J is a sum (Binary), then inv(J), then mul(Ji, g)
    g = grid(2, 1)
    rng = np.random.default_rng(0)
    n = g.count_cells("vertex")
    g.add_embedding("rest", "vec3", "vertex", values=rng.standard_normal((n, 3)))
    g.set_values("pos", rng.standard_normal((n, 3)))
    g.add_embedding("f", "vec3", "vertex", values=np.zeros((n, 3)))
    out = []
    for backend in ("numpy", "numba"):
        for inv in (frozenset(), frozenset({"rest"})):
            build_kernel(k, backend, invariant=inv).run(g)
            out.append(g.values("f").copy())
    for got in out[1:]:
        np.testing.assert_allclose(got, out[0], rtol=1e-13, atol=0)
