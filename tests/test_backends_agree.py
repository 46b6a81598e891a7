"""The numba back end agrees with the numpy reference, deterministically, and caches."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest
from gmrules.engine.compile.backend_numba import UnsupportedError
from gmrules.engine.compile.kernels import Kernel, KernelError, build_kernel
from gmrules.rules import builtins
from gmrules.rules.compile import lower_attribute
from gmrules.rules.parser import parse
from gmrules.rules.symbols import Symbols, collect
from kernel_cases import NUMBA_RULES, kernel_ir, random_gmap, snapshot, symbols, whole_irs

CASES = [*NUMBA_RULES, "gravity", "damping"]


@pytest.fixture(scope="module")
def syms() -> Symbols:
    return symbols()


def _ir(syms: Symbols, name: str):
    if name == "gravity":
        return whole_irs(syms)[0]
    if name == "damping":
        return whole_irs(syms)[1]
    return kernel_ir(syms, name)


@pytest.fixture(scope="module")
def numba_kernels(syms: Symbols) -> dict[str, Kernel]:
    """Every case compiled once for the module (numba compiles dominate test time)."""
    return {name: build_kernel(_ir(syms, name), "numba") for name in CASES}


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize(("seed", "tri"), [(1, None), (2, "alternate")])
def test_agree(syms: Symbols, numba_kernels: dict[str, Kernel], name: str, seed: int,
               tri: str | None) -> None:
    g1 = random_gmap(syms, 5, 4, seed=seed, tri=tri)
    g2 = g1.copy()
    params = {"dt": 0.03, "stiff": 7.0}
    s1 = build_kernel(_ir(syms, name), "numpy").run(g1, params)
    s2 = numba_kernels[name].run(g2, params)
    assert s1.rows <= s2.rows
    for emb in g1.embeddings:
        a, b = g1.values(emb), g2.values(emb)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14, err_msg=f"{name}: {emb}")
        else:
            np.testing.assert_array_equal(b, a, err_msg=f"{name}: {emb}")


def test_numba_sources_fuse_and_expand(numba_kernels: dict[str, Kernel]) -> None:
    src = numba_kernels["spring"].source
    assert src is not None
    assert src.count("in prange(") == 2         # rows, then the per-cell combine
    assert "np.empty" not in src and "np.zeros" not in src  # no temporaries in the loop
    assert "for i in prange" in numba_kernels["swap"].source  # buffered '='


def test_deterministic_and_thread_independent(syms: Symbols,
                                              numba_kernels: dict[str, Kernel]) -> None:
    g = random_gmap(syms, 8, 6, seed=3)
    results = []
    threads = numba.get_num_threads()
    try:
        for t in (1, threads, 1):
            numba.set_num_threads(t)
            h = g.copy()
            for name in ("spring", "extremes", "features"):
                numba_kernels[name].run(h)
            results.append(snapshot(h))
    finally:
        numba.set_num_threads(threads)
    for r in results[1:]:
        for emb, v in r.items():
            np.testing.assert_array_equal(v, results[0][emb])


def test_hoisted_numba_agrees(syms: Symbols) -> None:
    g1 = random_gmap(syms, seed=4)
    g2 = g1.copy()
    plain = build_kernel(kernel_ir(syms, "rest_spring"), "numpy")
    hoisted = build_kernel(kernel_ir(syms, "rest_spring"), "numba",
                           invariant=frozenset({"rest", "k"}))
    for _ in range(2):
        plain.run(g1)
        hoisted.run(g2)
    np.testing.assert_allclose(g2.values("force"), g1.values("force"), rtol=1e-12)
    assert hoisted.hoist_evaluations == 1
    assert "h0[i]" in (hoisted.source or "")


def test_unsupported_is_a_clean_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """A built-in without a numba expansion (none today: one is made so) is a KernelError."""
    b = builtins.BUILTINS["eigvalsh"]
    monkeypatch.setitem(builtins.BUILTINS, "eigvalsh",
                        dataclasses.replace(b, numba=False, expand=(None,)))
    s = collect([parse("gmap 2\nembedding F : mat3 on face\nembedding w : vec3 on face\n"
                       "attribute r(f: face) { f.w = eigvalsh(f.F) }")])
    ir = lower_attribute(s.attributes["r"], s)
    with pytest.raises(UnsupportedError) as info:
        build_kernel(ir, "numba")
    assert isinstance(info.value, KernelError)
    assert info.value.reason == "unsupported" and info.value.feature == "eigvalsh"
    build_kernel(ir, "numpy")  # the reference back end runs it


def test_second_process_loads_from_cache(tmp_path: Path) -> None:
    script = textwrap.dedent("""
        import sys
        sys.path.insert(0, sys.argv[1])
        from kernel_cases import kernel_ir, random_gmap, symbols
        from gmrules.engine.compile.kernels import build_kernel
        s = symbols()
        k = build_kernel(kernel_ir(s, "spring"), "numba")
        k.run(random_gmap(s))
        print(k.loaded_from_cache, round(k.compile_s, 3))
    """)
    env = dict(os.environ, GMRULES_CACHE=str(tmp_path))
    here = str(Path(__file__).parent)
    runs = [subprocess.run([sys.executable, "-c", script, here], env=env, capture_output=True,
                           text=True, check=True, timeout=300).stdout.split()
            for _ in range(2)]
    assert runs[0][0] == "False" and runs[1][0] == "True", runs
    assert list(tmp_path.glob("gmk_*.py"))


FINITENESS = """gmap 2
param c = 1
embedding pos : vec3 on vertex
embedding s : float on vertex = 0
embedding t : float on vertex = 0
embedding lo : float on edge = 0
attribute direct(v: vertex) when v.pos.x > 0.4 { v.s = sqrt(c - v.pos.x) }
attribute buffered(v: vertex) { v.t = sqrt(c - v.a0.pos.x) + 0 * v.a0.t }
attribute summed(v: vertex) { v.a0.s += sqrt(c - v.pos.x) }
attribute lowest(v: vertex) { v.a0.lo min= sqrt(c - v.pos.y) }
"""


@pytest.mark.parametrize("rule", ["direct", "buffered", "summed", "lowest"])
def test_numba_kernels_report_the_nan_they_write(rule: str) -> None:
    """A numba kernel counts the rows whose written values are NaN/±Inf, however the write
    lands (direct, buffered '=', '+=' or 'min=' through a CSR): the runner scans only then."""
    from gmrules.engine.mesh.generators import grid

    s = collect([parse(FINITENESS)])
    kernel = build_kernel(lower_attribute(s.attributes[rule], s), "numba")
    g = grid(4, 4, size=(1, 1))
    for name, decl in s.embeddings.items():
        if name != "pos":
            g.add_embedding(name, decl.type, decl.orbit, 0.0)
    assert kernel.run(g, {"c": 2.0}).nonfinite == 0  # c - x > 0 everywhere
    bad = kernel.run(g, {"c": 0.5}).nonfinite
    assert bad is not None and bad > 0
    with np.errstate(invalid="ignore"):  # the numpy back end leaves the scan to the runner
        assert build_kernel(lower_attribute(s.attributes[rule], s), "numpy").run(
            g, {"c": 0.5}).nonfinite is None


def test_a_rule_that_writes_nothing_compiles() -> None:
    """Its row loop has no statement: the generated body is ``pass``."""
    from gmrules.engine.mesh.generators import grid

    s = collect([parse("gmap 2\nembedding pos : vec3 on vertex\n"
                       "attribute r(v: vertex) { let x = v.pos }")])
    g = grid(2, 2)
    assert build_kernel(lower_attribute(s.attributes["r"], s), "numba").run(g).rows == 9
