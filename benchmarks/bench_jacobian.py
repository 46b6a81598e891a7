"""The derived force Jacobians: ms per Jacobian against ms per force evaluation.

Two scenes, each with its provider (:func:`gmrules.engine.run.derived_jacobian.
derived_jacobian`) at a perturbed state:

- **cloth**: a ``--size`` × ``--size`` quad grid (100 × 100 by default: 10 201 vertices,
  40 000 face-edges) with std/face_springs' ``face_spring`` (Voigt damping kd ≠ 0, so both
  ∂f/∂x and ∂f/∂v have blocks) after gravity;
- **beam**: ``box(25, 10, 20, kind="tet")`` (30 000 tets, 5 796 vertices by default) with
  the linear tet of a user (the rule of ``tests/test_jacobian.py``) after gravity.

Interleaved, ``--repeat`` times each: one force evaluation (write pos and vel, run the force
items: the cost of one ``accel``) and one provider call (the same, each item after its
derivative kernels, then the CSR assembly of both matrices, the pattern already built).
Reported: the medians, the Jacobians' share (the call less the force evaluation: derivative
kernels and assembly) and its ratio to the force evaluation, the
pattern's first build and the derivative kernels' compile time (from the disk cache on a
second run).  Threads as a run chooses them (``--threads`` to force a count).

Run:  python benchmarks/bench_jacobian.py [--size 100] [--beam 25x10x20] [--repeat 15]
      [--backend numba|numpy] [--threads N]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from gmrules.engine.compile.threads import choose_threads, run_threads
from gmrules.engine.run import RunOptions
from gmrules.engine.run.derived_jacobian import derived_jacobian
from gmrules.engine.run.items import StepItems
from gmrules.engine.run.scene import setup_scene

CLOTH = """gmap 2
use "std/face_springs"
param kd = 0.5
attribute face_rest(e: <a0>) {{
    e.lf = norm(e.a0.rest - e.rest)
    e.kf = 50
}}
scene cloth {{
    mesh grid({n}, {n}, size=(1, 1))
    init {{ rest_state; face_rest }}
    step {{ force = vec3(gx, gy, gz) * mass; face_spring; integrate implicit_euler }}
}}
"""

BEAM = """gmap 3
use "std/mass_spring"
param young = 1e5, poisson = 0.3
embedding dminv : mat3 on volume new default
embedding vol : float on volume new default
attribute tet_rest(t: volume) {{
    let x0 = t.rest
    let dm = transpose(mat3(t.a0.rest - x0, t.a1.a0.rest - x0, t.a2.a1.a0.rest - x0))
    t.dminv = inv(dm)
    t.vol = abs(det(dm)) / 6
}}
attribute tet(t: volume) {{
    let x0 = t.pos
    let ds = transpose(mat3(t.a0.pos - x0, t.a1.a0.pos - x0, t.a2.a1.a0.pos - x0))
    let F = mul(ds, t.dminv)
    let eps = (F + transpose(F)) / 2 - I3
    let mu = young / (2 * (1 + poisson))
    let lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    let P = 2 * mu * eps + lam * trace(eps) * I3
    let H = -t.vol * mul(P, transpose(t.dminv))
    let h0 = mul(H, vec3(1, 0, 0))
    let h1 = mul(H, vec3(0, 1, 0))
    let h2 = mul(H, vec3(0, 0, 1))
    t.a0.force += h0
    t.a1.a0.force += h1
    t.a2.a1.a0.force += h2
    t.force -= h0 + h1 + h2
}}
scene beam {{
    mesh box({nx}, {ny}, {nz}, size=(2.5, 1, 2), kind="tet")
    init {{ rest_state; tet_rest }}
    step {{ force = vec3(gx, gy, gz) * mass; tet; integrate implicit_euler }}
}}
"""


def bench(name: str, text: str, folder: Path, backend: str, repeat: int,
          threads: int | None) -> None:
    path = folder / f"{name}.rules"
    path.write_text(text)
    items = StepItems(setup_scene(path), RunOptions(backend=backend))
    with run_threads(choose_threads(items.gmap.n_darts, threads)) as used:
        for item in items.plan.init:
            assert item.kernel is not None
            item.kernel.run(items.gmap, items.params)
        rng = np.random.default_rng(0)
        x = np.array(items.gmap.values("pos"))
        x += 1e-3 * rng.standard_normal(x.shape)
        v = 0.1 * rng.standard_normal(x.shape)
        prov = derived_jacobian(items)
        t0 = time.perf_counter()
        prov(x, v)  # compiles (or loads) the derivative kernels, builds the patterns
        first = time.perf_counter() - t0
        compile_s = sum(p.compile_s for part in prov.parts for p in part.programs.values())
        force_ms, call_ms = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            prov.force(x, v)
            force_ms.append(1e3 * (time.perf_counter() - t0))
            t0 = time.perf_counter()
            jac = prov(x, v)
            call_ms.append(1e3 * (time.perf_counter() - t0))
        dfdx, dfdv = jac.dfdx, jac.dfdv
    f, c = statistics.median(force_ms), statistics.median(call_ms)
    j = c - f
    print(f"{name}: {x.shape[0]} vertices, {used} thread(s), nnz dfdx {dfdx.nnz}, "
          f"dfdv {dfdv.nnz}")
    print(f"  force evaluation {f:8.2f} ms   provider call {c:8.2f} ms   Jacobians (the "
          f"difference: derivative kernels + assembly) {j:8.2f} ms   ratio {j / f:5.1f}")
    print(f"  first call {first:.2f} s (kernel compile or cache load {compile_s:.2f} s, "
          "pattern build)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=100)
    ap.add_argument("--beam", default="25x10x20")
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--backend", default="numba", choices=("numba", "numpy"))
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    nx, ny, nz = (int(c) for c in args.beam.split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        bench("cloth", CLOTH.format(n=args.size), folder, args.backend, args.repeat,
              args.threads)
        bench("beam", BEAM.format(nx=nx, ny=ny, nz=nz), folder, args.backend, args.repeat,
              args.threads)


if __name__ == "__main__":
    main()
