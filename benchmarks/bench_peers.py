"""Benchmark: gmrules side by side with its peers on two models, same mesh, model and dt.

The models:

- **cloth**: the Provot cloth of ``bench_cloth.py`` (``--size`` × ``--size`` vertices, 1 m
  × 1 m, pinned at its two top corners; std/provot's stretch, shear and bend springs,
  std/mass2d masses, gravity, air viscosity, symplectic Euler);
- **beam**: the explicit co-rotational tet beam of ``bench_fem.py`` (``box(25, 10, 20,
  kind="tet")``: 30 000 tets, clamped at x = 0; std/fem_tet's ``tet_corotational``,
  std/mass3d, gravity, symplectic Euler at half the runner's stability limit).

The implementations of each:

- **gmrules**: the scene through :class:`~gmrules.engine.run.Runner` (numba back end, the
  step fused, compiled before timing; ``Runner._one_step``, the runner's checks included);
- **numba**: the hand-written scalar-coded numba reference (``cloth_reference.NumbaCloth``,
  ``hand_fem.corot_step``);
- **numpy**: whole-array numpy (``cloth_reference.NumpyCloth``,
  ``hand_fem.corot_step_numpy``: ``np.bincount`` scatter, no Python loop over elements);
- **warp**, **taichi** (optional: ``pip install warp-lang taichi``; "skipped: not
  installed" otherwise): the same model on the CPU in float64 (``peers_warp.py``,
  ``peers_taichi.py``).  Warp's CPU launches are serial; Taichi runs on ``--threads``
  threads (every available core by default: it is started once per process).

Every implementation starts from gmrules' initial state (positions, masses, fixed vertices
and, for the beam, the rest data read from the G-map).  First the agreement: after
``--check-steps`` steps, max |x − x_gmrules| must be at most 1e-9 of the largest
displacement (the measured figures are printed, also relative to the body's size); an
implementation that disagrees is not timed.  Then ``--repeat`` rounds, each running a block
of ``--steps`` steps of every implementation in turn (the order rotates from round to
round): per-step times as median [min, max] over the rounds, and the ratio to gmrules' block
of the same round, median [min, max].  A Markdown table follows with the core count, numba's
thread count, the load average before and after, and the command.

Run:  python benchmarks/bench_peers.py [--only cloth|beam] [--steps 20] [--repeat 15]
      [--size 100] [--beam 25x10x20] [--threads N] [--check-steps 100]
      [--quick]   (a 30² cloth and a 10x4x4 beam, few rounds: a smoke run)
      GMRULES_CACHE=/path keeps the compiled kernels (Warp's and Taichi's too) between runs.

Not a test: pytest never collects it (it lives outside ``tests/``).
"""

from __future__ import annotations

import argparse
import copy
import datetime
import importlib.util
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np
from gmrules.engine.compile.threads import available_cores, choose_threads, run_threads
from gmrules.engine.run import Runner, RunOptions

HERE = Path(__file__).resolve().parent
PEERS = {"warp": ("warp", "peers_warp", "warp-lang"),
         "taichi": ("taichi", "peers_taichi", "taichi")}
"""Optional peer: (the package find_spec looks for, this folder's module that uses it, the
name pip installs it by)."""
AGREE = 1e-9
"""Bound of max |x − x_gmrules| after the check steps, relative to the largest displacement."""


def _load(name: str) -> ModuleType:
    """A module of this folder (benchmarks is not a package)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


bench_cloth = _load("bench_cloth")
bench_fem = _load("bench_fem")
cloth_ref = _load("cloth_reference")
hand = _load("hand_fem")


@dataclass
class Impl:
    """One implementation of a model: ``step()`` advances it by one step, ``positions()``
    returns (N, 3) m; ``threads`` is what its loops run on."""

    name: str
    step: Callable[[], object]
    positions: Callable[[], np.ndarray]
    threads: int | str
    times: list[float] = field(default_factory=list)
    ratios: list[float] = field(default_factory=list)


@dataclass
class Model:
    """A model's implementations and what the report says about it."""

    title: str
    units: int
    unit_name: str
    size: float
    x0: np.ndarray
    dt: float
    impls: list[Impl]
    disagree: list[str] = field(default_factory=list)


def peers(threads: int) -> tuple[dict[str, ModuleType], list[str]]:
    """The optional peers that are installed (their modules loaded; Taichi started with
    ``threads`` threads) and a line for each skipped one."""
    found, lines = {}, []
    for name, (package, module, pip_name) in PEERS.items():
        if importlib.util.find_spec(package) is None:
            lines.append(f"{name}: skipped: not installed (pip install {pip_name})")
            continue
        mod = _load(module)
        if name == "taichi":
            mod.init(threads)
        found[name] = mod
        loaded = f", kernels loaded in {mod.load():.1f} s" if hasattr(mod, "load") else ""
        lines.append(f"{name}: {mod.version()}{loaded}")
    return found, lines


def _gmrules_impl(runner: Runner, threads: int) -> Impl:
    fusion = runner.fusion
    if fusion.segments is None or fusion.pending:
        raise SystemExit("bench_peers: the gmrules step is not fused and compiled")
    return Impl("gmrules", runner._one_step,
                lambda: np.asarray(runner.gmap.values("pos"), dtype=np.float64), threads)


def cloth(folder: Path, n: int, check: int, threads: int | None,
          found: dict[str, ModuleType]) -> Model:
    """The Provot cloth of ``n`` × ``n`` vertices in every implementation, each advanced by
    ``check`` steps from gmrules' initial state."""
    dt = bench_cloth.dt_for(n)
    model0 = bench_cloth.reference_model(folder, n)
    runner = Runner(bench_cloth._setup(folder, n),
                    RunOptions(steps=check, backend="numba", fuse=True, threads=threads))
    runner.run()
    assert runner.dt == dt
    nt = choose_threads(runner.gmap.n_darts, threads)
    impls = [_gmrules_impl(runner, nt)]
    for name, cls in (("numba", cloth_ref.NumbaCloth), ("numpy", cloth_ref.NumpyCloth)):
        model = copy.deepcopy(model0)
        ref = cls(model)
        impls.append(Impl(name, lambda ref=ref: ref.step(dt), lambda model=model: model.x,
                          nt if name == "numba" else 1))
    for name, mod in found.items():
        sim = mod.Cloth(copy.deepcopy(model0))
        impls.append(Impl(name, lambda sim=sim: sim.step(dt), sim.positions,
                          1 if name == "warp" else mod.threads()))
    with run_threads(nt):
        for impl in impls[1:]:
            for _ in range(check):
                impl.step()
    return Model(f"Provot cloth, {n}×{n} vertices ({runner.gmap.n_darts} darts), dt = "
                 f"{dt:.3g} s", int(model0.i.size), "springs", 1.0, model0.x.copy(), dt,
                 impls)


def beam(folder: Path, dims: tuple[int, int, int], check: int, threads: int | None,
         found: dict[str, ModuleType]) -> Model:
    """The co-rotational tet beam of ``dims`` hexes in every implementation, each advanced
    by ``check`` steps from gmrules' initial state."""
    limit = bench_fem.explicit_limit(folder, dims, threads)
    dt = 0.5 * limit
    start = bench_fem.make_runner(folder, dims, "tet_corotational", "symplectic_euler", dt, 0,
                                  threads)
    start.run()
    numba_ref = bench_fem.Hand(start.gmap, dt)
    x0 = numba_ref.pos.copy()
    runner = bench_fem.make_runner(folder, dims, "tet_corotational", "symplectic_euler", dt,
                                   check, threads, fuse=True)
    runner.run()
    nt = choose_threads(runner.gmap.n_darts, threads)
    r = numba_ref
    arrays = (r.pos, r.vel, r.mass, r.fixed, r.tets, r.dminv, r.vol, r.mu, r.lam,
              bench_fem.GRAVITY, dt)
    np_state = [r.pos.copy(), r.vel.copy()]
    index = hand.scatter_index(r.tets)

    def numpy_step() -> None:
        hand.corot_step_numpy(np_state[0], np_state[1], r.mass, r.fixed, r.tets, r.dminv,
                              r.vol, r.mu, r.lam, bench_fem.GRAVITY, dt, index)

    impls = [_gmrules_impl(runner, nt),
             Impl("numba", r.step, lambda: r.pos, nt),
             Impl("numpy", numpy_step, lambda: np_state[0], 1)]
    for name, mod in found.items():
        sim = mod.Beam(*(a.copy() if isinstance(a, np.ndarray) else a for a in arrays))
        impls.append(Impl(name, sim.step, sim.positions,
                          1 if name == "warp" else mod.threads()))
    with run_threads(nt):
        for impl in impls[1:]:
            for _ in range(check):
                impl.step()
    size = bench_fem.SPACING * max(dims)
    name = "x".join(map(str, dims))
    return Model(f"co-rotational tet beam box({name}), {r.tets.shape[0]} tets "
                 f"({runner.gmap.n_darts} darts), dt = {dt:.3g} s (half the limit "
                 f"{limit:.3g} s)", int(r.tets.shape[0]), "tets", size, x0, dt, impls)


def check_agreement(m: Model, check: int) -> list[str]:
    """Compare every implementation's positions with gmrules' (records the disagreeing
    ones in ``m.disagree``); returns the report's lines."""
    x = m.impls[0].positions()
    disp = float(np.abs(x - m.x0).max())
    lines = [f"agreement after {check} steps (max displacement {disp:.3e} m, body size "
             f"{m.size:g} m; bound {AGREE:g} of the displacement):"]
    for impl in m.impls[1:]:
        diff = float(np.abs(impl.positions() - x).max())
        ok = diff <= AGREE * disp
        if not ok:
            m.disagree.append(impl.name)
        lines.append(f"  {impl.name}: max |x - x_gmrules| = {diff:.2e} m = {diff / disp:.1e} "
                     f"of the displacement, {diff / m.size:.1e} of the size "
                     f"({'ok' if ok else 'DISAGREES: not timed'})")
    return lines


def time_rounds(m: Model, steps: int, repeat: int, threads: int) -> None:
    """``repeat`` rounds of one ``steps``-step block per implementation (order rotating);
    fills each implementation's per-step times and ratios to gmrules' block of the round."""
    impls = [i for i in m.impls if i.name not in m.disagree]
    with run_threads(threads):
        for impl in impls:  # warm-up block, untimed
            for _ in range(steps):
                impl.step()
        for r in range(repeat):
            k = r % len(impls)
            per_step: dict[str, float] = {}
            for impl in impls[k:] + impls[:k]:
                t0 = time.perf_counter()
                for _ in range(steps):
                    impl.step()
                per_step[impl.name] = (time.perf_counter() - t0) / steps
            for impl in impls:
                impl.times.append(per_step[impl.name])
                impl.ratios.append(per_step[impl.name] / per_step["gmrules"])


def _mmm(values: list[float], scale: float = 1.0, fmt: str = ".3g") -> str:
    return (f"{scale * statistics.median(values):{fmt}} [{scale * min(values):{fmt}}, "
            f"{scale * max(values):{fmt}}]")


def table(m: Model) -> list[str]:
    """The model's Markdown table (its title above it)."""
    out = [f"{m.title}:", "", f"| implementation | threads | ms/step, median [min, max] | "
           f"/ gmrules, median [min, max] | M {m.unit_name}/s |", "|---|---|---|---|---|"]
    for impl in m.impls:
        if impl.name in m.disagree:
            out.append(f"| {impl.name} | {impl.threads} | disagrees: not timed | | |")
            continue
        rate = m.units / statistics.median(impl.times) / 1e6
        med, lo, hi = (f(impl.ratios) for f in (statistics.median, min, max))
        out.append(f"| {impl.name} | {impl.threads} | {_mmm(impl.times, 1e3)} | "
                   f"{med:.2f}× [{lo:.2f}, {hi:.2f}] | {rate:.3g} |")
    return out


def _load_avg() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", choices=("cloth", "beam"), help="one model only")
    p.add_argument("--steps", type=int, default=20, help="steps per timed block")
    p.add_argument("--repeat", type=int, default=15, help="timed rounds")
    p.add_argument("--size", type=int, default=100, help="cloth vertices per side")
    p.add_argument("--beam", default="25x10x20", help="beam hexes per side (6 tets per hex)")
    p.add_argument("--check-steps", type=int, default=100, help="steps before the comparison")
    p.add_argument("--threads", type=int, default=0,
                   help="threads for gmrules, numba and Taichi (0: the runner's choice)")
    p.add_argument("--quick", action="store_true", help="a 30² cloth, a 10x4x4 beam, 5 rounds")
    args = p.parse_args(argv)
    if args.quick:
        args.size, args.beam, args.repeat, args.steps, args.check_steps = 30, "10x4x4", 5, 10, 20
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    command = " ".join(["python benchmarks/bench_peers.py",
                        *(sys.argv[1:] if argv is None else argv)])
    threads = args.threads or None
    found, peer_lines = peers(args.threads or available_cores())
    before = _load_avg()
    print(f"load average before: {before}")
    for line in peer_lines:
        print(line)
    models: list[Model] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if args.only in (None, "cloth"):
            models.append(cloth(folder, args.size, args.check_steps, threads, found))
        if args.only in (None, "beam"):
            dims = tuple(int(s) for s in args.beam.split("x"))
            models.append(beam(folder, dims, args.check_steps, threads,  # type: ignore[arg-type]
                               found))
    for m in models:
        print(f"\n{m.title}")
        for line in check_agreement(m, args.check_steps):
            print(line, flush=True)
        time_rounds(m, args.steps, args.repeat, int(m.impls[0].threads))
    after = _load_avg()
    import numba

    print(f"\n{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC, {platform.machine()}, "
          f"os.cpu_count() = {os.cpu_count()}, numba {numba.__version__} "
          f"(NUMBA_NUM_THREADS = {numba.config.NUMBA_NUM_THREADS}), numpy {np.__version__}; "
          f"load average (1, 5, 15 min) before {before}, after {after}")
    print(f"command: {command}")
    print(f"{args.repeat} rounds of {args.steps} steps per implementation, interleaved; "
          + "; ".join(peer_lines))
    for m in models:
        print()
        for line in table(m):
            print(line)
    return 1 if any(m.disagree for m in models) else 0


if __name__ == "__main__":
    raise SystemExit(main())
