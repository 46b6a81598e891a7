"""Running kernels (engine/compile/kernels.py) with the numpy back end: semantics, caching."""

from __future__ import annotations

import numpy as np
import pytest
from gmrules.engine.compile.kernels import KernelError, build_kernel
from gmrules.rules.compile import lower_attribute
from gmrules.rules.parser import parse
from gmrules.rules.symbols import Symbols, collect
from kernel_cases import kernel_ir, random_gmap, snapshot, symbols, whole_irs


def unsew_one(g) -> None:
    """Tear the mesh along its first inner edge."""
    d = int(np.flatnonzero(g.alphas[2] != np.arange(g.size))[0])
    g.unsew(d, 2)


@pytest.fixture(scope="module")
def syms() -> Symbols:
    return symbols()


def spring_reference(g, k_name: str = "k", l0_name: str = "l0") -> np.ndarray:
    """Forces of every face's spring on its edges, straight from the dart arrays."""
    reps = g.cell_index((0,)).reps
    other = g.alphas[0, reps]
    d = g.dart_values("pos", other) - g.dart_values("pos", reps)
    L = np.linalg.norm(d, axis=1)
    f = (g.dart_values(k_name, reps) * (L - g.dart_values(l0_name, reps)) / L)[:, None] * d
    out = g.values("force").copy()
    vi = g.cell_index((1, 2)).labels
    np.add.at(out, vi[reps], f)
    np.add.at(out, vi[other], -f)
    return out


def test_spring_forces(syms: Symbols) -> None:
    g = random_gmap(syms)
    want = spring_reference(g)
    before = g.values("force").sum(axis=0)
    stats = build_kernel(kernel_ir(syms, "spring"), "numpy").run(g)
    assert stats.rows == g.count_cells((0,))
    np.testing.assert_allclose(g.values("force"), want, rtol=1e-12, atol=1e-12)
    # springs conserve momentum: the total force is unchanged
    np.testing.assert_allclose(g.values("force").sum(axis=0), before, atol=1e-12)


def test_symplectic_euler(syms: Symbols) -> None:
    g = random_gmap(syms)
    old = snapshot(g)
    build_kernel(kernel_ir(syms, "symplectic_euler"), "numpy").run(g, {"dt": 0.02})
    free = ~old["fixed"]
    vn = old["vel"] + 0.02 * old["force"] / old["mass"][:, None]
    np.testing.assert_allclose(g.values("vel")[free], vn[free], rtol=1e-14)
    np.testing.assert_allclose(g.values("pos")[free], old["pos"][free] + 0.02 * vn[free],
                               rtol=1e-14)
    np.testing.assert_array_equal(g.values("pos")[~free], old["pos"][~free])


def test_synchronous_swap(syms: Symbols) -> None:
    g = random_gmap(syms)
    old = g.values("pos").copy()
    build_kernel(kernel_ir(syms, "swap"), "numpy").run(g)
    reps = g.cell_index((1, 2)).reps
    want = old[g.cell_index((1, 2)).labels[g.alphas[0, reps]]]
    np.testing.assert_array_equal(g.values("pos"), want)


def test_guarded_min_max(syms: Symbols) -> None:
    g = random_gmap(syms)
    old = snapshot(g)
    build_kernel(kernel_ir(syms, "extremes"), "numpy").run(g)
    reps = g.cell_index((0,)).reps
    vi = g.cell_index((1, 2)).labels
    sel = old["l0"] < 0.9
    lo, hi = old["lo"].copy(), old["hi"].copy()
    np.minimum.at(lo, vi[reps][sel], old["k"][sel])
    np.maximum.at(hi, vi[g.alphas[0, reps]][sel], 2 * old["l0"][sel])
    np.testing.assert_array_equal(g.values("lo"), lo)
    np.testing.assert_array_equal(g.values("hi"), hi)


def test_corner_count(syms: Symbols) -> None:
    g = random_gmap(syms)
    mass = g.values("mass").copy()
    build_kernel(kernel_ir(syms, "corner"), "numpy").run(g)
    # each vertex's corners share its mass: the corner values sum back to the mass
    corners = g.cell_index((1,))
    vertex_of_corner = g.cell_index((1, 2)).labels[corners.reps]
    total = np.bincount(vertex_of_corner, weights=g.values("cm"))
    np.testing.assert_allclose(total, mass, rtol=1e-14)


def test_whole_assign(syms: Symbols) -> None:
    g = random_gmap(syms)
    old = snapshot(g)
    gravity, damping = whole_irs(syms)
    build_kernel(gravity, "numpy").run(g)
    build_kernel(damping, "numpy").run(g, {"damp": 0.25})
    want = np.zeros_like(old["force"])
    want[:, 1] = -9.81 * old["mass"]
    np.testing.assert_array_equal(g.values("force"), want)
    np.testing.assert_array_equal(g.values("vel"), old["vel"] + (-(old["vel"] * 0.25)))


def test_hoisting_once_per_topology(syms: Symbols) -> None:
    g = random_gmap(syms)
    g2 = g.copy()
    plain = build_kernel(kernel_ir(syms, "rest_spring"), "numpy")
    hoisted = build_kernel(kernel_ir(syms, "rest_spring"), "numpy",
                           invariant=frozenset({"rest", "k"}))
    assert len(hoisted.hoisted) == 2          # the rest length and the guard
    for _ in range(3):
        plain.run(g)
        hoisted.run(g2)
    np.testing.assert_array_equal(g.values("force"), g2.values("force"))
    assert hoisted.hoist_evaluations == 1
    hoisted.run(g2, {"stiff": 10.0})       # parameters do not change the rest length...
    g2.set_values("rest", g2.values("rest") * 2)  # ...but new rest values do
    hoisted.run(g2)
    assert hoisted.hoist_evaluations == 3
    unsew_one(g2)                          # a topological change recomputes
    hoisted.run(g2)
    assert hoisted.hoist_evaluations == 4


def test_topology_cached_and_rebuilt(syms: Symbols) -> None:
    g = random_gmap(syms)
    k = build_kernel(kernel_ir(syms, "spring"), "numpy")
    k.run(g)
    topo = k.topology(g)
    k.run(g)
    assert k.topology(g) is topo
    unsew_one(g)
    k.run(g)
    assert k.topology(g) is not topo


def test_errors(syms: Symbols) -> None:
    g = random_gmap(syms)
    del g.embeddings["k"]
    with pytest.raises(KernelError) as info:
        build_kernel(kernel_ir(syms, "spring"), "numpy").run(g)
    assert info.value.reason == "missing-embedding"
    s = collect([parse("gmap 2\nparam q\nembedding m : float on vertex\n"
                       "attribute r(v: vertex) { v.m = q }".replace("param q\n", ""))])
    assert s.diagnostics == []
    with pytest.raises(KernelError):
        build_kernel(kernel_ir(syms, "spring"), "bogus")


def test_missing_param() -> None:
    s = collect([parse("gmap 2\nparam q = 1, r = q * x\nembedding m : float on vertex\n"
                       "attribute a(v: vertex) { v.m = r }")])
    k = build_kernel(lower_attribute(s.attributes["a"], s), "numpy")
    g = random_gmap(symbols())
    g.add_embedding("m", "float", "vertex")
    with pytest.raises(KernelError) as info:
        k.run(g)
    assert info.value.reason == "missing-param"
    k.run(g, {"r": 2.5})
    np.testing.assert_array_equal(g.values("m"), 2.5)


def test_run_on_some_rows(syms: Symbols) -> None:
    g = random_gmap(syms)
    full = g.copy()
    k = build_kernel(kernel_ir(syms, "symplectic_euler"), "numpy")
    k.run(full)
    rows = np.array([5, 1, 3, 3])
    stats = k.run(g, rows=rows)
    assert stats.rows <= 3
    touched = np.zeros(g.count_cells((1, 2)), bool)
    touched[[1, 3, 5]] = True
    old = random_gmap(syms).values("pos")
    np.testing.assert_array_equal(g.values("pos")[touched], full.values("pos")[touched])
    np.testing.assert_array_equal(g.values("pos")[~touched], old[~touched])
    with pytest.raises(KernelError):
        k.run(g, rows=np.array([10_000]))


def test_write_generations_of_freed_arrays_are_pruned() -> None:
    from gmrules.engine.compile import kernels

    kept = np.zeros(3)
    kernels._bump(kept)
    for _ in range(5000):
        kernels._bump(np.zeros(3))  # each array is freed right after
    assert len(kernels._GENERATIONS) < 1100
    assert kernels._generation(kept) == 1
