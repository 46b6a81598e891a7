"""std/mass_tensor's step against a per-tetrahedron linear FEM rule giving the same forces.

A ``box(n, n, n, kind="tet")`` (20³ × 6 = 48 000 tetrahedra by default) at a random small
displacement.  Timed interleaved, one call each:

- **tensors**: ``tensor_vertex_force`` + ``tensor_edge_force`` (Cotin's masses/tensors: one
  3×3 product per vertex and per half-edge, tensors built once in init);
- **per tetrahedron**: a linear FEM rule on the volumes (``D_m⁻¹`` and the volume stored by
  an init rule, ε = sym(F) − I, four force contributions per tetrahedron), the user's rule of
  the project's first tetrahedron scene.

Both give the same forces (asserted, 1e-12 relative).  Reported: the medians and minima and
their ratios (on a machine shared with other jobs the minimum is the uncontended cost).

Run:  python benchmarks/bench_mass_tensor.py [--n 20] [--repeat 31] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from gmrules.engine.compile.threads import choose_threads, run_threads
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup, setup_scene

INVARIANT = frozenset({"rest", "tensor_ii", "tensor_ij", "dminv", "vol"})


def build(n: int, folder: Path) -> SceneSetup:
    path = folder / "tets.rules"
    path.write_text('gmap 3\nuse "std/mass_tensor"\nuse "std/fem_tet"\n'  # its tet_linear
                    f'scene s {{ mesh box({n}, {n}, {n}, kind="tet") }}\n')
    s = setup_scene(path)
    g = s.gmap
    rest = np.asarray(g.values("pos")).copy()
    g.set_values("rest", rest)
    g.set_values("pos", rest + 0.01 / n * np.random.default_rng(0).standard_normal(rest.shape))
    return s


def kernel(s: SceneSetup, name: str, invariant: frozenset[str]) -> bridge.ItemKernel:
    low = bridge.lower_item(s.symbols.attributes[name], s.symbols)
    return bridge.compile_item(low, "numba", invariant)


def measure(s: SceneSetup, repeat: int, threads: int) -> None:
    g = s.gmap
    for name in ("mass_tensor", "tet_rest"):
        kernel(s, name, frozenset()).run(g, s.params)
    ways = {"tensors": [kernel(s, "tensor_vertex_force", INVARIANT),
                        kernel(s, "tensor_edge_force", INVARIANT)],
            "per tetrahedron": [kernel(s, "tet_linear", INVARIANT)]}
    zero = np.zeros_like(np.asarray(g.values("force")))

    def call(ks: list[bridge.ItemKernel]) -> float:
        g.set_values("force", zero)
        t = time.perf_counter()
        for k in ks:
            k.run(g, s.params)
        return time.perf_counter() - t

    got = {}
    for name, ks in ways.items():
        call(ks)
        got[name] = np.asarray(g.values("force")).copy()
    want = got["per tetrahedron"]
    assert np.abs(got["tensors"] - want).max() <= 1e-12 * np.abs(want).max()
    times: dict[str, list[float]] = {name: [] for name in ways}
    for _ in range(repeat):
        for name, ks in ways.items():
            times[name].append(call(ks))
    med = {name: statistics.median(v) for name, v in times.items()}
    print(f"std/mass_tensor, {g.count_cells('volume')} tetrahedra, "
          f"{g.count_cells('vertex')} vertices, {g.count_cells((2, 3))} half-edges; "
          f"{os.cpu_count()} CPUs, {threads} thread(s), numba; medians of {repeat} "
          "interleaved calls")
    low = {name: min(v) for name, v in times.items()}
    for name, v in med.items():
        print(f"{name:16s}: median {1e3 * v:8.2f} ms, min {1e3 * low[name]:8.2f} ms")
    print(f"per tetrahedron / tensors: median {med['per tetrahedron'] / med['tensors']:.2f}, "
          f"min {low['per tetrahedron'] / low['tensors']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="box cells per side (6 tets each)")
    ap.add_argument("--repeat", type=int, default=31)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        s = build(args.n, Path(tmp))
    with run_threads(choose_threads(s.gmap.n_darts, args.threads)) as used:
        measure(s, args.repeat, used)


if __name__ == "__main__":
    main()
