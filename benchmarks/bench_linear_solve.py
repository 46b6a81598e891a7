"""Benchmark: the linear solve of implicit Euler's Newton step, direct against CG, by size.

A linear tet beam (``box(4k, k, k)``, 0.8 × 0.2 × 0.2 m, E = 1e5 Pa, ν = 0.3, the std
lumped masses, clamped at x = 0, under gravity) is assembled once per size with the run's
Jacobian provider; the Newton matrix G = M − dt ∂f/∂v − dt² ∂f/∂x of its free dofs at
dt = ``--factor`` times symplectic Euler's limit 2/ω_max (ω_max from
``gmrules.engine.run.stability``) is then solved for the first Newton step's right-hand side
dt f by SuperLU (``splu``, what ``direct_max`` selects), by Jacobi-preconditioned CG and by
IC(0)-preconditioned CG (:mod:`gmrules.physics.ichol`, its factorisation timed with the
solve) to the tolerance a Newton step asks for (1e-9 of ‖b‖), interleaved, best of
``--repeats``.  It prints the time of each, the CG iterations, and the size from which
Jacobi's CG wins over the direct solve: what :data:`gmrules.physics.solvers.DIRECT_MAX` is
chosen from (and the two preconditioners' columns what
:data:`gmrules.physics.solvers.JACOBI_ITERS` is).

Run:  python benchmarks/bench_linear_solve.py [--sizes 2,4,6,8,10] [--factor 1000]
      [--repeats 3]

Not a test: pytest never collects it (it lives outside ``tests/``).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene
from gmrules.engine.run.solve import JacobianStep
from gmrules.engine.run.stability import vertex_arrays
from gmrules.physics.ichol import ichol0
from gmrules.physics.integrators import INTEGRATORS
from gmrules.physics.solvers import free_dofs

SCENE = (Path(__file__).resolve().parents[1] / "tests" / "test_solve_scenes.py")


def beam(folder: Path, k: int) -> Path:
    """The tests' tet beam scene at ``box(4k, k, k)``."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("scenes", SCENE)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    path = folder / f"beam{k}.rules"
    path.write_text(mod.RULES + mod.SCENE.format(
        integrator="symplectic_euler", forces="tet_linear", fix="v.pos.x < 0.001", n=4 * k,
        steps=1).replace(f"box({4 * k}, 2, 2", f"box({4 * k}, {k}, {k}"))
    return path


def newton_matrix(path: Path, factor: float) -> tuple[sp.csr_matrix, np.ndarray, float]:
    """(G, b, seconds to assemble) at dt = factor × the explicit limit."""
    runner = Runner(setup_scene(path, overrides={"g": 9.81}), RunOptions(dt="auto", steps=0))
    runner.run()
    dt = factor * runner.report.stability[0].dt_limit
    step = JacobianStep(INTEGRATORS["implicit_euler"], runner.plan.active[-1],
                        runner.plan.force_items, runner.run_kernel)
    x, v = runner.gmap.values("pos").copy(), np.zeros_like(runner.gmap.values("pos"))
    t0 = time.perf_counter()
    jac = step.provider(runner.gmap, runner.params)(x, v)
    seconds = time.perf_counter() - t0
    mass, fixed = vertex_arrays(runner.gmap)
    dofs = free_dofs(fixed)
    g = (sp.diags(np.repeat(mass, 3)[dofs]) - dt * jac.dfdv[dofs][:, dofs]
         - dt * dt * jac.dfdx[dofs][:, dofs]).tocsr()
    return g, dt * jac.force.reshape(-1)[dofs], seconds


def time_direct(g: sp.csr_matrix, b: np.ndarray) -> float:
    t0 = time.perf_counter()
    spla.splu(g.tocsc()).solve(b)
    return time.perf_counter() - t0


def time_cg(g: sp.csr_matrix, b: np.ndarray, precond: str = "jacobi") -> tuple[float, int]:
    """Seconds (the preconditioner's set-up included) and iterations of CG to 1e-9 ‖b‖."""
    count = [0]

    def callback(_: np.ndarray) -> None:
        count[0] += 1

    t0 = time.perf_counter()
    if precond == "ic0":
        ic = ichol0(g)
        pre = spla.LinearOperator(g.shape, matvec=ic, dtype=np.float64)
    else:
        d = np.abs(g.diagonal())
        pre = spla.LinearOperator(g.shape, matvec=lambda r: r / d, dtype=np.float64)
    spla.cg(g, b, rtol=1e-9, maxiter=20000, M=pre, callback=callback)
    return time.perf_counter() - t0, count[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="2,4,6,8,10")
    parser.add_argument("--factor", type=float, default=1000.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    crossover = None
    print(f"{'box':>12} {'dofs':>8} {'assemble s':>11} {'direct s':>9} {'cg s':>9} "
          f"{'cg iters':>9} {'ic0-cg s':>9} {'ic0 iters':>9}")
    with tempfile.TemporaryDirectory() as folder:
        for k in (int(s) for s in args.sizes.split(",")):
            g, b, assemble = newton_matrix(beam(Path(folder), k), args.factor)
            direct, cg, ic, iters, ic_iters = [], [], [], 0, 0
            ichol0(g)  # compile (or load) the numba loops outside the timing
            for _ in range(args.repeats):
                direct.append(time_direct(g, b))
                seconds, iters = time_cg(g, b)
                cg.append(seconds)
                seconds, ic_iters = time_cg(g, b, "ic0")
                ic.append(seconds)
            print(f"{f'{4 * k}x{k}x{k}':>12} {b.size:>8} {assemble:>11.3f} "
                  f"{min(direct):>9.4f} {min(cg):>9.4f} {iters:>9} {min(ic):>9.4f} "
                  f"{ic_iters:>9}")
            if crossover is None and min(cg) < min(direct):
                crossover = b.size
    print(f"CG wins from {crossover} free dofs" if crossover else
          "the direct solve wins at every size measured")


if __name__ == "__main__":
    main()
