"""Benchmark: the Provot cloth in gmrules against hand-written numba and numpy references.

The scene is a square cloth of ``n × n`` vertices (``grid(n-1, n-1)``, 1 m × 1 m), pinned
at its two top corners, with std/provot's stretch (``spring``), shear and bend springs,
gravity, air viscosity and symplectic Euler.  In one process this script:

1. checks that :class:`NumbaCloth` and :class:`NumpyCloth` (``cloth_reference.py``, springs
   found from grid coordinates, masses and fixed mask taken from gmrules' initial state)
   compute the same positions as gmrules after a number of steps (max abs difference and a
   relative tolerance of 1e-9);
2. times the per-step cost (median over blocks of steps after warm-up, several blocks) of
   the gmrules scene through the runner's API (numba back end, no output, the step fused as
   in any run of 100+ steps; also with ``fuse=False`` and with the integrator written as a
   rule), of the numba reference and of the numpy reference, and reports ratios and springs
   per second; the main ratio comes from interleaved A/B blocks of gmrules and numba steps;
3. repeats gmrules and the numba reference at larger sizes (default 316² and 1000²
   vertices) to show linear growth (per-step time / springs);
4. the skip check: the same scene with unused rules declared and listed in the step (their
   writes read by nobody) must run within 5 % of the scene without them;
5. prints the fused step's loops and the share of the step spent in the fused function
   alone (the rest is the runner's own work).

Run:  python benchmarks/bench_cloth.py [--sizes 100,316,1000] [--steps 200] [--repeats 3]
      [--quick]   (100² only, fewer steps: a smoke run)

Not a test: pytest never collects it (it lives outside ``tests/``).
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from gmrules.engine.compile.fused_step import FusedRun
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.options import TIMED_EVERY
from gmrules.engine.run.scene import SceneSetup, setup_scene

HERE = Path(__file__).resolve().parent

PARAMS = {"ks": 50.0, "k_shear": 10.0, "k_bend": 1.0, "kd": 0.002, "cv": 1e-4,
          "density": 0.1, "gx": 0.0, "gy": -9.81, "gz": 0.0}

UNUSED = """
embedding junk_a : vec3  on vertex = 0
embedding junk_b : float on edge = 0
embedding junk_c : float on face = 0
embedding junk_d : vec3  on vertex = 0

# Unused rules: their writes are read by nobody, so the scheduler skips them.
attribute unused_a(v: vertex) { v.junk_a = v.vel * 2 + v.force / v.mass }
attribute unused_b(e: edge) { e.junk_b = norm(e.a0.pos - e.pos) / e.l0 - 1 }
attribute unused_c(f: face) { f.junk_c = norm(cross(f.a0.pos - f.pos, f.a1.a0.pos - f.pos)) }
attribute unused_d(v: vertex) { v.junk_d = v.junk_a + vec3(1, 2, 3) }
"""


def _reference() -> object:
    spec = importlib.util.spec_from_file_location("cloth_reference",
                                                  HERE / "cloth_reference.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["cloth_reference"] = module
    spec.loader.exec_module(module)
    return module


ref = _reference()


RULE_INTEGRATOR = """
# Symplectic Euler as a compiled attribute rule, as DESIGN.md 3.2 writes it: the position
# update reads the velocity the rule has just written (the row's own cell).
attribute se_rule(v: vertex) when not v.fixed {
    v.vel = v.vel + dt * v.force / v.mass
    v.pos = v.pos + dt * v.vel
}
"""


def params_for(n: int) -> dict[str, float]:
    """PARAMS with the Voigt damping scaled with the vertex mass (∝ h²).

    A fixed per-spring kd would make damping, not stiffness, bound the explicit time step on
    fine grids (its rate kd/m grows like 1/h², ω_max like 1/h), and the runner's stability
    estimate only accounts for stiffness.
    """
    return dict(PARAMS, kd=PARAMS["kd"] * (30.0 / (n - 1)) ** 2)


def scene_text(n: int, dt: float, unused: bool = False, rule_integrator: bool = False) -> str:
    """The benchmark scene for ``n × n`` vertices (``unused``: with skipped rules;
    ``rule_integrator``: integrate with a compiled attribute rule, not the built-in)."""
    params = ", ".join(f"{k} = {v!r}" for k, v in params_for(n).items())
    extra = "\n        unused_a\n        unused_b\n        unused_c\n        unused_d" \
        if unused else ""
    return f"""gmap 2
use "std/provot"
use "std/mass2d"
param {params}
param dt = {dt!r}
{UNUSED if unused else ""}{RULE_INTEGRATOR if rule_integrator else ""}
scene bench {{
    mesh grid({n - 1}, {n - 1}, size=(1, 1))
    init {{ rest_state; edge_springs_constant; corner_mass; lump_mass }}
    fix  v.pos.y > 0.9999 and (v.pos.x < 0.0001 or v.pos.x > 0.9999)
    step {{
        force = vec3(gx, gy, gz) * mass
        spring
        shear
        bend
        viscosity{extra}
        integrate {"se_rule" if rule_integrator else "symplectic_euler"}
    }}
    run 1 steps
}}
"""


def dt_for(n: int) -> float:
    """A stable dt (ω_max ∝ n for fixed ks and areal density): 0.5 of the limit estimate."""
    return 0.5 * 2.0 / (1942.0 * (n - 1) / 30.0)


def _setup(folder: Path, n: int, unused: bool = False, rule_integrator: bool = False
           ) -> SceneSetup:
    tag = ("_unused" if unused else "") + ("_rule" if rule_integrator else "")
    path = folder / f"bench_{n}{tag}.rules"
    path.write_text(scene_text(n, dt_for(n), unused, rule_integrator))
    return setup_scene(path)


def initial_state(folder: Path, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """gmrules' initial (pos, mass, fixed), vertex order of the G-map."""
    runner = Runner(_setup(folder, n), RunOptions(steps=0))
    runner.run()
    g = runner.gmap
    return (np.asarray(g.values("pos"), dtype=np.float64).copy(),
            np.asarray(g.values("mass"), dtype=np.float64).copy(),
            np.asarray(g.values("fixed"), dtype=bool).copy())


def reference_model(folder: Path, n: int) -> object:
    pos, mass, fixed = initial_state(folder, n)
    return ref.build_model(pos, mass, fixed, 1.0 / (n - 1), params_for(n))


def gmrules_run(folder: Path, n: int, steps: int, unused: bool = False,
                rule_integrator: bool = False, fuse: bool = True) -> tuple[Runner, list[float]]:
    """Run ``steps`` steps through the runner (numba, no output, fused unless ``fuse`` is
    False); per-step times in s."""
    runner = Runner(_setup(folder, n, unused, rule_integrator),
                    RunOptions(steps=steps, backend="numba", fuse=fuse))
    report = runner.run()
    return runner, [ms / 1e3 for ms in report.step_ms]


def time_steps(step: Callable[[], None], steps: int) -> list[float]:
    out = []
    for _ in range(steps):
        t0 = time.perf_counter()
        step()
        out.append(time.perf_counter() - t0)
    return out


def block_medians(times: list[float], warmup: int, block: int) -> list[float]:
    body = times[warmup:]
    return [statistics.median(body[k:k + block]) for k in range(0, len(body) - block + 1, block)]


def check_agreement(folder: Path, n: int, steps: int) -> dict[str, float]:
    """Max |x_ref − x_gmrules| after ``steps`` steps, for both references (m)."""
    runner, _ = gmrules_run(folder, n, steps)
    x = np.asarray(runner.gmap.values("pos"), dtype=np.float64)
    dt = runner.dt
    out = {"disp": float(np.abs(x - initial_state(folder, n)[0]).max())}
    rule_runner, _ = gmrules_run(folder, n, steps, rule_integrator=True)
    xr = np.asarray(rule_runner.gmap.values("pos"), dtype=np.float64)
    out["rule"] = float(np.abs(xr - x).max())
    np.testing.assert_allclose(xr, x, rtol=1e-9, atol=1e-9 * out["disp"])
    for name, cls in (("numba", ref.NumbaCloth), ("numpy", ref.NumpyCloth)):
        model = reference_model(folder, n)
        sim = cls(model)
        for _ in range(steps):
            sim.step(dt)
        diff = float(np.abs(model.x - x).max())
        out[name] = diff
        np.testing.assert_allclose(model.x, x, rtol=1e-9, atol=1e-9 * out["disp"],
                                   err_msg=f"{name} reference vs gmrules")
    return out


def _median_s(fn: Callable[[], object], reps: int = 40, blocks: int = 5) -> float:
    """The smallest of ``blocks`` medians of ``reps`` calls (robust on a shared machine)."""
    return min(statistics.median(time_steps(fn, reps)) for _ in range(blocks))  # type: ignore[arg-type]


def breakdown(runner: Runner, sim: object, pairs: int = 21) -> dict[str, float]:
    """Where one (fused) gmrules step goes: the fused functions alone, as a fraction of the
    whole step and against the numba reference ``sim`` (interleaved blocks), and how the
    last good state is kept."""
    g, params = runner.gmap, runner.params
    programs = [s.program for s in runner.fusion.segments or () if isinstance(s, FusedRun)]

    def fused_only() -> None:
        for p in programs:
            p.run(g, params)

    ratio, lo, hi = interleaved(fused_only, runner._one_step, pairs)
    vs_ref = interleaved(fused_only, lambda: sim.step(runner.dt), pairs)  # type: ignore[attr-defined]
    kept = "by the fused loop" if runner.fusion.keeping is not None else "by a copy"
    return {"fused functions / whole step": ratio, "min": lo, "max": hi,
            "fused functions / numba": vs_ref[0], "numba min": vs_ref[1],
            "numba max": vs_ref[2], f"last good state kept {kept}": 0.0}


def interleaved(step_a: Callable[[], object], step_b: Callable[[], object], pairs: int = 21,
                block: int = 20) -> tuple[float, float, float]:
    """Time of ``step_a`` over ``step_b``, measured as A B A B ... blocks of ``block`` calls
    so that machine drift hits both alike: (median ratio, min, max) over the pairs."""
    ratios = []
    for _ in range(pairs):
        t0 = time.perf_counter()
        for _ in range(block):
            step_a()
        t1 = time.perf_counter()
        for _ in range(block):
            step_b()
        t2 = time.perf_counter()
        ratios.append((t1 - t0) / (t2 - t1))
    return statistics.median(ratios), min(ratios), max(ratios)


def interleaved_ratio(runner: Runner, sim: object, pairs: int = 21, block: int = 20
                      ) -> tuple[float, float, float]:
    """gmrules / numba step time on interleaved blocks (see :func:`interleaved`)."""
    dt = runner.dt
    return interleaved(runner._one_step, lambda: sim.step(dt),  # type: ignore[attr-defined]
                       pairs, block)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="100,316,1000", help="vertices per side, comma-separated")
    p.add_argument("--steps", type=int, default=200, help="steps per timed block")
    p.add_argument("--repeats", type=int, default=3, help="timed blocks")
    p.add_argument("--warmup", type=int, default=20)
    p.add_argument("--check-steps", type=int, default=100)
    p.add_argument("--quick", action="store_true", help="100² only, 50-step blocks")
    p.add_argument("--threads", type=int, default=0,
                   help="numba threads for gmrules and the reference (0: numba's default)")
    args = p.parse_args(argv)
    if args.threads:
        import numba

        numba.set_num_threads(args.threads)
    sizes = [100] if args.quick else [int(s) for s in args.sizes.split(",")]
    block = 50 if args.quick else args.steps
    rows: list[tuple[str, ...]] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        n0 = sizes[0]
        agree = check_agreement(folder, n0, args.check_steps)
        print(f"agreement after {args.check_steps} steps on {n0}² vertices (max displacement "
              f"{agree['disp']:.3e} m): max |x_numba - x_gmrules| = {agree['numba']:.3e} m, "
              f"max |x_numpy - x_gmrules| = {agree['numpy']:.3e} m; integrator as a compiled "
              f"rule vs built-in: {agree['rule']:.3e} m (rtol 1e-9: ok)")
        results: dict[int, dict[str, float]] = {}
        for n in sizes:
            big = n >= 1000
            reps = 1 if big else args.repeats
            nblock = 20 if big else block
            total = args.warmup + reps * nblock
            runner, times = gmrules_run(folder, n, total)
            g_med = block_medians(times, args.warmup, nblock)
            model = reference_model(folder, n)
            springs = int(model.i.size)
            numba = ref.NumbaCloth(model)
            n_med = block_medians(time_steps(lambda sim=numba, dt=runner.dt: sim.step(dt), total),
                                  args.warmup, nblock)
            res = {"springs": springs, "gmrules": min(g_med), "numba": min(n_med)}
            res["pairs"] = interleaved_ratio(runner, numba, pairs=5 if big else 21,
                                             block=5 if big else 20)  # type: ignore[assignment]
            if n == n0:
                numpy_sim = ref.NumpyCloth(reference_model(folder, n))
                np_med = block_medians(time_steps(
                    lambda sim=numpy_sim, dt=runner.dt: sim.step(dt), total),
                                       args.warmup, nblock)
                res["numpy"] = min(np_med)
                res["spread"] = (max(g_med) - min(g_med)) / min(g_med)
                res["breakdown"] = breakdown(runner, numba)  # type: ignore[assignment]
                res["loops"] = runner.report.fused  # type: ignore[assignment]
                _, t_rule = gmrules_run(folder, n, total, rule_integrator=True)
                res["rule"] = min(block_medians(t_rule, args.warmup, nblock))
                _, t_off = gmrules_run(folder, n, total, fuse=False)
                res["unfused"] = min(block_medians(t_off, args.warmup, nblock))
            results[n] = res
            print(f"  {n}²: {springs} springs, gmrules {1e3 * res['gmrules']:.3f} ms/step, "
                  f"numba {1e3 * res['numba']:.3f} ms/step", flush=True)

        # skip check at the first size: both scenes stepped in interleaved blocks
        r_plain, _ = gmrules_run(folder, n0, args.warmup)
        r_unused, _ = gmrules_run(folder, n0, args.warmup, unused=True)
        skip_ratio = interleaved(r_unused._one_step, r_plain._one_step, pairs=41)
        skipped = sorted(r_unused.plan.skipped)

    print()
    header = ("vertices", "springs", "impl", "ms/step", "ns/spring", "Mspring/s", "vs numba")
    for n, res in results.items():
        for impl in ("gmrules", "unfused", "rule", "numba", "numpy"):
            if impl not in res:
                continue
            t = res[impl]
            label = {"unfused": "gmrules --fuse off", "rule": "gmrules, se_rule"}.get(
                impl, impl)
            rows.append((f"{n}²", str(int(res["springs"])), label, f"{1e3 * t:.3f}",
                         f"{1e9 * t / res['springs']:.2f}", f"{res['springs'] / t / 1e6:.1f}",
                         f"{t / res['numba']:.2f}×"))
    widths = [max(len(h), *(len(r[k]) for r in rows)) for k, h in enumerate(header)]
    print("  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True)))
    for r in rows:
        print("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)))
    print("\ngmrules / numba per step, interleaved A/B blocks (median [min, max] of the pairs):")
    for n, res in results.items():
        med, lo, hi = res["pairs"]  # type: ignore[misc]
        print(f"  {n}²: {med:.2f}× [{lo:.2f}, {hi:.2f}]")
    first = results[n0]
    print(f"\ngmrules / numba at {n0}²: {first['gmrules'] / first['numba']:.2f}× (target ≤ 1.3×);"
          f" unfused {first['unfused'] / first['numba']:.2f}×;"
          f" gmrules / numpy: {first['gmrules'] / first['numpy']:.2f}×; spread of gmrules "
          f"block medians {100 * first['spread']:.1f} %")
    print(f"\nthe fused step at {n0}²:")
    for line in first["loops"]:  # type: ignore[union-attr]
        print(f"  {line}")
    bd: dict[str, float] = first["breakdown"]  # type: ignore[assignment]
    what = next(k for k in bd if k.startswith("last good"))
    share = 100 * bd["fused functions / whole step"]
    print(f"\nat {n0}², the fused function alone takes {share:.0f} % "
          f"[{100 * bd['min']:.0f}, {100 * bd['max']:.0f}] of the whole step (interleaved "
          f"blocks; the rest is the runner's checks, the energy check and one step in "
          f"{TIMED_EVERY} run item by item for the report); the {what}; the fused function "
          f"alone / numba: {bd['fused functions / numba']:.2f}× [{bd['numba min']:.2f}, "
          f"{bd['numba max']:.2f}]")
    ratio, lo, hi = skip_ratio
    verdict = "ok" if ratio <= 1.05 else "FAILS the 5 % bound"
    print(f"\nskip check at {n0}²: {len(skipped)} skipped rules ({', '.join(skipped)}); "
          f"with / without them, median of 41 interleaved block pairs: {ratio:.3f}× "
          f"[{lo:.3f}, {hi:.3f}] ({verdict})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
