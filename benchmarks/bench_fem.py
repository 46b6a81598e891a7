"""Benchmark: std/fem_tet in gmrules against a hand-written numba kernel and scikit-fem.

Three measurements on beams ``box(nx, ny, nz, kind="tet")`` (6 tets per hex, 24 darts per
tet), clamped at x = 0, E = 1e7 Pa, ν = 0.3, ρ = 1000 kg/m³, gravity -9.81 m/s² along y:

1. **explicit co-rotational step**: std/fem_tet's ``tet_corotational`` (R = qr_rotation(F)),
   std/mass3d's lumped masses, gravity and ``integrate symplectic_euler``, through the
   runner's API (numba, no output, the step fused as in any run of 100+ steps, dt half the
   runner's stability limit), against ``hand_fem.corot_step`` (scalar-coded numba: a
   parallel loop over tets into a buffer, a parallel per-vertex gather and integration) on
   the same tets, masses and fixed vertices (read from gmrules' G-map).  First the
   positions after ``--check-steps`` steps are compared (max |Δx| against 1e-9 of the
   largest displacement), then per-step times on interleaved A/B blocks (median ratio,
   [min, max] of the pairs) and tets per second, on each ``--beams`` size;
2. **static P1 solve** (on the first beam, or ``--static-beams``): ``tet_linear`` with
   ``integrate static`` (Newton on the derived Jacobian, SuperLU), one step from rest,
   against ``hand_fem.skfem_static`` (scikit-fem: assembly, condensation, sparse direct
   solve) on the same mesh; checked first (max
   |u_gmrules − u_skfem| against 1e-8 of the largest displacement: the lumped P1 load of a
   constant body force equals the consistent one, so the two discrete problems are the
   same), then interleaved, the derivative kernels compiled and loaded before timing.
   gmrules' time is broken down into the derived Jacobian (derivative kernels and CSR
   assembly, :class:`~gmrules.engine.run.derived_jacobian.DerivedJacobian`), the linear
   solves (``physics.solvers``: factorisations, their solves, CG, IC(0)) and the rest
   (force evaluations, the line search, the runner's work), by wrapping those functions
   with timers;
3. **one implicit Euler step**: ``tet_corotational`` with ``integrate implicit_euler`` at a
   dt of ``--implicit-factor`` (1000) times the explicit limit, from rest, on the first
   beam: Newton iterations, linear solves, the linear solver and the time (median of
   ``--implicit-repeat`` steps after the run's first, each from rest), broken down as in 2;
   with ``--implicit-direct`` also with every linear solve direct (``integrate
   implicit_euler(direct_max=10000000)``; by default CG above 1000 free dofs), with
   ``--implicit-jacobi`` also with CG preconditioned by Jacobi only, alternated twice with
   the default (Jacobi, then IC(0) once Jacobi needs more than ``JACOBI_ITERS``).

The machine is shared: the load average is printed before and after.

Run:  python benchmarks/bench_fem.py [--beams 25x10x20,50x20x20] [--static-beams B,...]
      [--threads N] [--pairs 15] [--block 10] [--repeat 5] [--implicit-repeat 3]
      [--implicit-direct] [--implicit-jacobi] [--skip explicit,static,implicit]
      [--quick]   (--quick: one small beam)
      GMRULES_CACHE=/path keeps the compiled kernels between runs (the first compile of
      the derivative kernels takes 10–60 s).

Not a test: pytest never collects it (it lives outside ``tests/``).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from gmrules.engine.compile.threads import choose_threads, run_threads
from gmrules.engine.gmap import GMap
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run import derived_jacobian as dj
from gmrules.engine.run.scene import setup_scene
from gmrules.engine.run.stability import AUTO_DT_FRACTION
from gmrules.physics import solvers

HERE = Path(__file__).resolve().parent
YOUNG, POISSON, DENSITY, GRAVITY = 1.0e7, 0.3, 1000.0, np.array([0.0, -9.81, 0.0])
SPACING = 0.04  # hex edge (m)


def _load(name: str) -> object:
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


hand = _load("hand_fem")


def scene_text(dims: tuple[int, int, int], model: str, integrator: str,
               dt: float | None) -> str:
    """A clamped beam of ``dims`` hexes (6 tets each), one force rule, one integrator."""
    size = ", ".join(f"{SPACING * n:g}" for n in dims)
    dt_line = f"param dt = {dt!r}\n" if dt is not None else ""
    return f"""gmap 3
use "std/fem_tet"
use "std/mass3d"
param young = {YOUNG!r}, poisson = {POISSON!r}, density = {DENSITY!r}
{dt_line}scene beam {{
    mesh box({dims[0]}, {dims[1]}, {dims[2]}, size=({size}), kind="tet")
    init {{ rest_state; tet_rest; corner_mass; lump_mass }}
    fix v.pos.x < {0.25 * SPACING!r}
    step {{
        force = vec3(gx, gy, gz) * mass
        {model}
        integrate {integrator}
    }}
    run 1 steps
}}
"""


def make_runner(folder: Path, dims: tuple[int, int, int], model: str, integrator: str,
                dt: float | str | None, steps: int, threads: int | None,
                fuse: bool | None = None) -> Runner:
    tag = f"{model}_{integrator}_{'x'.join(map(str, dims))}"
    path = folder / f"{tag}.rules"
    path.write_text(scene_text(dims, model, integrator, None))
    return Runner(setup_scene(path), RunOptions(steps=steps, backend="numba", dt=dt,
                                                fuse=fuse, threads=threads))


def tets_of(g: GMap) -> np.ndarray:
    """The vertex ids (T, 4) of each volume, corners t, t.a0, t.a1.a0, t.a2.a1.a0 of its
    smallest dart (the order std/fem_tet's rules read them)."""
    t = g.one_dart_per_cell("volume").astype(np.int64)
    labels = g.cell_index("vertex").labels
    corners = [t, g.alpha(t, 0), g.alpha(t, 1, 0), g.alpha(t, 2, 1, 0)]
    return np.stack([labels[np.asarray(c)] for c in corners], axis=1).astype(np.int64)


def _vals(g: GMap, name: str, dtype: type = np.float64) -> np.ndarray:
    return np.array(g.values(name), dtype=dtype)


class Hand:
    """The hand-written step on gmrules' mesh: tets, rest data, masses, fixed mask."""

    def __init__(self, g: GMap, dt: float) -> None:
        self.rest = _vals(g, "rest")
        self.pos, self.vel = _vals(g, "pos"), _vals(g, "vel")
        self.mass, self.fixed = _vals(g, "mass"), _vals(g, "fixed", bool)
        self.tets = tets_of(g)
        self.dminv, self.vol = hand.rest_data(self.rest, self.tets)
        self.csr = hand.corner_csr(self.tets, self.pos.shape[0])
        self.buf = np.empty((self.tets.shape[0], 4, 3))
        self.mu = YOUNG / (2 * (1 + POISSON))
        self.lam = YOUNG * POISSON / ((1 + POISSON) * (1 - 2 * POISSON))
        self.dt = dt

    def step(self) -> None:
        hand.corot_step(self.pos, self.vel, self.mass, self.fixed, self.tets, self.dminv,
                        self.vol, self.csr, self.mu, self.lam, GRAVITY, self.dt, self.buf)


def interleaved(step_a: Callable[[], object], step_b: Callable[[], object], pairs: int,
                block: int) -> tuple[float, ...]:
    """A B A B ... blocks of ``block`` calls: (median ratio A/B, min, max, median s per call
    of A, of B, fastest block's s per call of A, of B)."""
    ratios, ta, tb = [], [], []
    for _ in range(pairs):
        t0 = time.perf_counter()
        for _ in range(block):
            step_a()
        t1 = time.perf_counter()
        for _ in range(block):
            step_b()
        t2 = time.perf_counter()
        ratios.append((t1 - t0) / (t2 - t1))
        ta.append((t1 - t0) / block)
        tb.append((t2 - t1) / block)
    return (statistics.median(ratios), min(ratios), max(ratios), statistics.median(ta),
            statistics.median(tb), min(ta), min(tb))


def explicit_limit(folder: Path, dims: tuple[int, int, int], threads: int | None) -> float:
    """The runner's stability limit of symplectic Euler on the co-rotational beam (s)."""
    r = make_runner(folder, dims, "tet_corotational", "symplectic_euler", "auto", 0, threads)
    r.run()
    return r.dt / AUTO_DT_FRACTION


def explicit(folder: Path, dims: tuple[int, int, int], args: argparse.Namespace,
             threads: int | None) -> dict[str, float]:
    """Agreement and interleaved timing of the explicit step on one beam."""
    limit = explicit_limit(folder, dims, threads)
    dt = 0.5 * limit
    start = make_runner(folder, dims, "tet_corotational", "symplectic_euler", dt, 0, threads)
    start.run()
    ref = Hand(start.gmap, dt)
    x0 = ref.pos.copy()
    runner = make_runner(folder, dims, "tet_corotational", "symplectic_euler", dt,
                         args.check_steps, threads, fuse=True)
    runner.run()
    for _ in range(args.check_steps):
        ref.step()
    x = _vals(runner.gmap, "pos")
    disp = float(np.abs(x - x0).max())
    diff = float(np.abs(x - ref.pos).max())
    ok = diff <= 1e-9 * disp
    n = choose_threads(runner.gmap.n_darts, threads)
    with run_threads(n):  # the run's count, for both (serial below PARALLEL_MIN_DARTS)
        ratio, lo, hi, tg, th, tg_min, th_min = interleaved(runner._one_step, ref.step, args.pairs,
                                            args.block)
    tets = ref.tets.shape[0]
    return {"tets": tets, "threads": n, "darts": runner.gmap.n_darts, "limit": limit,
            "dt": dt, "disp": disp, "diff": diff, "ok": ok, "ratio": ratio, "lo": lo,
            "hi": hi, "gmrules": tg, "hand": th, "gmrules_min": tg_min, "hand_min": th_min}


class Breakdown:
    """Wall time spent in the derived Jacobian and in the linear solves (s), by timers
    wrapped around :meth:`DerivedJacobian.__call__` and, in ``physics.solvers``, the
    factorisation ``_factor`` and every solve with it, ``_cg`` and ``ichol0``, while the
    context is open."""

    def __init__(self) -> None:
        self.jacobian = self.solve = 0.0
        self.calls = 0

    def _timed(self, fn: Callable, what: str) -> Callable:
        def wrapper(*a: object, **k: object) -> object:
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                setattr(self, what, getattr(self, what) + time.perf_counter() - t0)
                if what == "jacobian":
                    self.calls += 1
        return wrapper

    def _factor(self, fn: Callable) -> Callable:
        """A timed factorisation whose solves are timed too."""
        timed = self._timed(fn, "solve")
        return lambda *a, **k: self._timed(timed(*a, **k), "solve")

    @contextmanager
    def active(self) -> Iterator[Breakdown]:
        saved = dj.DerivedJacobian.__call__, solvers._factor, solvers._cg, solvers.ichol0
        dj.DerivedJacobian.__call__ = self._timed(saved[0], "jacobian")  # type: ignore[method-assign]
        solvers._factor = self._factor(saved[1])  # type: ignore[assignment]
        solvers._cg = self._timed(saved[2], "solve")  # type: ignore[assignment]
        solvers.ichol0 = self._timed(saved[3], "solve")  # type: ignore[assignment]
        try:
            yield self
        finally:
            (dj.DerivedJacobian.__call__, solvers._factor, solvers._cg,  # type: ignore[method-assign]
             solvers.ichol0) = saved


def from_rest(runner: Runner) -> Callable[[], dict[str, float]]:
    """One step of ``runner`` from rest (pos = rest, vel = 0): its time and breakdown."""
    g = runner.gmap
    rest = _vals(g, "rest")

    def step() -> dict[str, float]:
        g.set_values("pos", rest)
        g.set_values("vel", np.zeros_like(rest))
        b = Breakdown()
        with b.active():
            t0 = time.perf_counter()
            runner._one_step()
            total = time.perf_counter() - t0
        return {"total": total, "jacobian": b.jacobian, "solve": b.solve,
                "rest": total - b.jacobian - b.solve, "jac_calls": b.calls}
    return step


def solver_stats(runner: Runner) -> dict[str, object]:
    return dict(runner._solver())


def static(folder: Path, dims: tuple[int, int, int], args: argparse.Namespace,
           threads: int | None) -> dict[str, object]:
    """Agreement with scikit-fem, then interleaved timing of one static step."""
    runner = make_runner(folder, dims, "tet_linear", "static", None, 1, threads)
    runner.run()  # compiles (or loads) the kernels and derivative kernels; one solve
    g = runner.gmap
    stats = solver_stats(runner)
    rest, fixed = _vals(g, "rest"), _vals(g, "fixed", bool)
    tets = tets_of(g)
    u = _vals(g, "pos") - rest

    def skfem() -> np.ndarray:
        return hand.skfem_static(rest, tets, YOUNG, POISSON, DENSITY * GRAVITY, fixed)

    ref = skfem()
    disp = float(np.abs(ref).max())
    diff = float(np.abs(u - ref).max())
    step = from_rest(runner)
    with run_threads(choose_threads(g.n_darts, threads)):
        return _static_timing(step, skfem, args, {
            "tets": tets.shape[0], "dofs": 3 * int((~fixed).sum()), "disp": disp,
            "diff": diff, "ok": diff <= 1e-8 * disp, "stats": stats})


def _static_timing(step: Callable[[], dict[str, float]], skfem: Callable[[], object],
                   args: argparse.Namespace, out: dict[str, object]) -> dict[str, object]:
    step()  # the first step from rest loads what the run's single step did not
    parts: list[dict[str, float]] = []
    ratios, tg, ts = [], [], []
    for _ in range(args.repeat):
        parts.append(step())
        t0 = time.perf_counter()
        skfem()
        ts.append(time.perf_counter() - t0)
        tg.append(parts[-1]["total"])
        ratios.append(tg[-1] / ts[-1])
    return {**out, "ratio": statistics.median(ratios), "lo": min(ratios), "hi": max(ratios),
            "gmrules": statistics.median(tg), "skfem": statistics.median(ts),
            **{k: statistics.median(p[k] for p in parts)
               for k in ("jacobian", "solve", "rest", "jac_calls")}}


def implicit(folder: Path, dims: tuple[int, int, int], limit: float,
             args: argparse.Namespace, threads: int | None,
             integrator: str = "implicit_euler") -> dict[str, object]:
    """One implicit Euler step from rest at ``--implicit-factor`` × the explicit limit
    (``integrator``: the integrate line, options included)."""
    dt = args.implicit_factor * limit
    path = folder / "implicit.rules"
    path.write_text(scene_text(dims, "tet_corotational", integrator, dt))
    runner = Runner(setup_scene(path), RunOptions(steps=1, backend="numba", dt=dt,
                                                  threads=threads))
    runner.run()  # compiles (or loads) the derivative kernels
    first = solver_stats(runner)
    step = from_rest(runner)
    with run_threads(choose_threads(runner.gmap.n_darts, threads)):
        parts = [step() for _ in range(args.implicit_repeat)]
    x = _vals(runner.gmap, "pos") - _vals(runner.gmap, "rest")
    return {"dt": dt, "first": first, "disp": float(np.abs(x).max()),
            **{k: statistics.median(p[k] for p in parts)
               for k in ("total", "jacobian", "solve", "rest", "jac_calls")},
            "min": min(p["total"] for p in parts)}


def _load_avg() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def _report_explicit(dims: tuple[int, int, int], r: dict[str, float]) -> None:
    name = "x".join(map(str, dims))
    print(f"  box({name}): {r['tets']} tets ({int(r['darts'])} darts, {r['threads']} "
          f"thread(s)), dt = {r['dt']:.3g} s "
          f"(limit {r['limit']:.3g} s); after the check steps max |Δx| = {r['diff']:.2e} m "
          f"of a {r['disp']:.2e} m displacement ({'ok' if r['ok'] else 'FAILS'} 1e-9)")
    print(f"    gmrules {1e3 * r['gmrules']:.3f} ms/step ({r['tets'] / r['gmrules'] / 1e6:.1f} "
          f"M tets/s), hand {1e3 * r['hand']:.3f} ms/step ({r['tets'] / r['hand'] / 1e6:.1f} "
          f"M tets/s); gmrules / hand {r['ratio']:.2f}× [{r['lo']:.2f}, {r['hi']:.2f}] "
          f"(target ≤ 1.4×, ≥ 20 M tets/s)")
    print(f"    fastest blocks: gmrules {1e3 * r['gmrules_min']:.3f} ms/step "
          f"({r['tets'] / r['gmrules_min'] / 1e6:.1f} M tets/s), hand "
          f"{1e3 * r['hand_min']:.3f} ms/step ({r['tets'] / r['hand_min'] / 1e6:.1f} M tets/s)"
          f", ratio {r['gmrules_min'] / r['hand_min']:.2f}×")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--beams", default="25x10x20,50x20x20",
                   help="hexes per side of each beam (6 tets per hex), comma-separated")
    p.add_argument("--static-beams", default="",
                   help="beams of the static comparison (default: the first of --beams)")
    p.add_argument("--pairs", type=int, default=15, help="interleaved block pairs")
    p.add_argument("--block", type=int, default=10, help="steps per block")
    p.add_argument("--repeat", type=int, default=5, help="static and implicit steps timed")
    p.add_argument("--implicit-repeat", type=int, default=3, help="implicit steps timed")
    p.add_argument("--implicit-direct", action="store_true",
                   help="also the implicit step with every solve direct (direct_max=1e7)")
    p.add_argument("--implicit-jacobi", action="store_true",
                   help="also the implicit step with CG preconditioned by Jacobi only, "
                        "alternated twice with the default (Jacobi, then IC(0))")
    p.add_argument("--check-steps", type=int, default=100)
    p.add_argument("--implicit-factor", type=float, default=1000.0)
    p.add_argument("--threads", type=int, default=0,
                   help="numba threads for gmrules and the reference (0: the runner's choice)")
    p.add_argument("--quick", action="store_true", help="one 10x4x4 beam, few repeats")
    p.add_argument("--skip", default="", help="parts to skip: explicit,static,implicit")
    args = p.parse_args(argv)
    threads = args.threads or None
    if threads:
        import numba

        numba.set_num_threads(threads)
    if args.quick:
        args.beams, args.pairs, args.block, args.repeat = "10x4x4", 5, 5, 2
        args.implicit_repeat = 2
        args.check_steps = 20
    beams = [tuple(int(n) for n in b.split("x")) for b in args.beams.split(",")]
    static_beams = [tuple(int(n) for n in b.split("x"))
                    for b in args.static_beams.split(",")] if args.static_beams else beams[:1]
    skip = set(args.skip.split(","))
    print(f"load average before: {_load_avg()}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        limit = None
        if "explicit" not in skip:
            print("\n1. explicit co-rotational step (tet_corotational, symplectic_euler), "
                  f"gmrules fused vs hand_fem.corot_step, {args.pairs} pairs of "
                  f"{args.block} steps:")
            for dims in beams:
                r = explicit(folder, dims, args, threads)  # type: ignore[arg-type]
                limit = limit or r["limit"]
                _report_explicit(dims, r)  # type: ignore[arg-type]
        if "static" not in skip:
            print(f"\n2. static P1 solve (tet_linear, integrate static), one step from rest, "
                  f"vs scikit-fem, {args.repeat} interleaved pairs:")
            for dims in static_beams:
                s = static(folder, dims, args, threads)  # type: ignore[arg-type]
                name = "x".join(map(str, dims))
                print(f"  box({name}): {s['tets']} tets, {s['dofs']} free dofs; max "
                      f"|u_gmrules - u_skfem| = {s['diff']:.2e} m of {s['disp']:.2e} m "
                      f"({'ok' if s['ok'] else 'FAILS'} 1e-8); solver {s['stats']}")
                print(f"    gmrules {s['gmrules']:.3f} s (derived Jacobian {s['jacobian']:.3f} "
                      f"s in {int(s['jac_calls'])} calls, linear solve {s['solve']:.3f} s, "
                      f"rest {s['rest']:.3f} s), scikit-fem {s['skfem']:.3f} s; gmrules / "
                      f"scikit-fem {s['ratio']:.2f}× [{s['lo']:.2f}, {s['hi']:.2f}] "
                      "(target ≤ 2×)")
        if "implicit" not in skip:
            dims = beams[0]
            if limit is None:
                limit = explicit_limit(folder, dims, threads)  # type: ignore[arg-type]
            print(f"\n3. one implicit Euler step (tet_corotational) from rest on "
                  f"box({'x'.join(map(str, dims))}), dt = {args.implicit_factor * limit:.3g} s"
                  f" ({args.implicit_factor:g}× the explicit limit {limit:.3g} s):")
            variants = [("implicit_euler", False)]
            if args.implicit_jacobi:
                variants = [("implicit_euler", False), ("implicit_euler", True)] * 2
            if args.implicit_direct:
                variants.append(("implicit_euler(direct_max=10000000)", False))
            for integ, jacobi in variants:
                saved = solvers.JACOBI_ITERS
                solvers.JACOBI_ITERS = solvers.CG_MAXITER if jacobi else saved
                try:
                    m = implicit(folder, dims, limit, args, threads,  # type: ignore[arg-type]
                                 integ)
                finally:
                    solvers.JACOBI_ITERS = saved
                label = f"{integ}, Jacobi only" if jacobi else integ
                print(f"  integrate {label}: solver (first step) {m['first']}; max "
                      f"displacement {m['disp']:.3e} m")
                print(f"    median of {args.implicit_repeat}: {m['total']:.3f} s (min "
                      f"{m['min']:.3f}; derived Jacobian {m['jacobian']:.3f} s in "
                      f"{int(m['jac_calls'])} calls, linear solves {m['solve']:.3f} s, rest "
                      f"{m['rest']:.3f} s)")
    print(f"\nload average after: {_load_avg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
