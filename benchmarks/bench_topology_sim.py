"""A fracture event inside a running simulation, against one explicit step.

The scene is ``examples/fracturing_beam.rules`` on a 30,000-tet beam (``box(25, 10, 20,
kind="tet")``, 0.5 × 0.2 × 0.4 m, 6,006 vertices), clamped at x = 0, under its full weight
from the start (the bench's copy of the scene drops the ``t / ramp`` factor), with
std/fracture3d's separation tensor at every vertex each step. It is run ``--settle`` steps
with a toughness nothing reaches, and its state S0 is kept (the helpers of
``bench_rewrite_in_sim.py``). For each repetition: S0 is restored, one plain step is run (S0
→ S1), the toughness is set so that ``--fraction`` of the vertices exceed it in the next
step (the largest eigenvalue of the separation tensor the step computes, read from
``frac_stress`` after a dry step from S1), and that step is timed: the **fracture step**
(forces, integration, the separation tensors, the crown classification, ``apply
fracture_split at n0.crown > 0``, the init re-runs on the touched cells, the stable time
step estimated again — the runner's ``STABILITY_GAP`` is set to 0, so the step pays its own
estimate). The toughness is then set back and the next step and ``--plain`` plain steps are
timed. Reported: fracture step / plain step, (fracture step + the next step's excess) /
plain step (the event's whole cost; the issue's bound is 3 steps), the same less the
stability estimate, and a breakdown of the fracture step.

Run:  python benchmarks/bench_topology_sim.py [--size 25,10,20] [--fraction 0.01]
      [--settle 20] [--repeat 5] [--plain 5]

Not a test: pytest never collects it (it lives outside ``tests/``).  The cut-sweep half of the
issue's benchmark waits for the cutting rules (issue 12 §3).

``python benchmarks/bench_topology_sim.py --repeat 3 --settle 10`` (2 threads, load average
2.2–2.8 from other users' test suites, 2026-12-15 16:01 and 16:04 UTC; the baseline is the
same command on commit f6fb706; the plain step is 3–4 times the 20.4 ms of a quiet machine,
so compare the milliseconds)::

                                  before (f6fb706)      after
    plain step                    84.10 ms              67.70 ms
    fracture step                 1995.59 ms            423.46 ms
    the step after it             307.89 ms             250.19 ms
    fracture step / plain step    23.728× [20.6, 24.2]  7.078× [6.26, 8.30]
    whole event / plain step      26.389× [23.3, 26.8]  10.264× [8.95, 10.8]  (fails 3)
    stability re-estimate         1467.32 ms (Lanczos)  8.08 ms (the Gershgorin bound)
    init re-run                   103.93 ms             17.10 ms
    apply                         124.61 ms             123.94 ms
    the rest (the step's items    295.24 ms             270.35 ms
      run one by one after the
      topology changed)
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run import options as run_options
from gmrules.engine.run.scene import setup_scene

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_rewrite_in_sim import Phases, med, restore, snapshot, time_events  # noqa: E402

SCENE = HERE.parent / "examples" / "fracturing_beam.rules"
NEVER = 1e30  # a toughness no vertex reaches
MESH = 'mesh box(10, 2, 2, size=(0.5, 0.1, 0.1), kind="tet")'
LOAD = "force = vec3(gx, gy, gz) * mass * (t / ramp)"


def scene_file(folder: Path, size: tuple[int, int, int]) -> Path:
    """The shipped beam with a finer mesh, the same element proportions."""
    text = SCENE.read_text()
    assert MESH in text, "the fracturing beam's mesh line changed"
    nx, ny, nz = size
    mesh = f'mesh box({nx}, {ny}, {nz}, size=(0.5, {0.5 * ny / nx:g}, {0.5 * nz / nx:g}), ' \
           'kind="tet")'
    assert LOAD in text, "the fracturing beam's load line changed"
    path = folder / "fracturing_beam_fine.rules"
    path.write_text(text.replace(MESH, mesh).replace(LOAD, "force = vec3(gx, gy, gz) * mass"))
    return path


def toughness_for(r: Runner, s1: dict, count: int) -> float:
    """The toughness that exactly ``count`` vertices exceed in the step after ``s1``."""
    restore(r, s1)
    r._one_step()  # the step computes frac_stress from S1's state
    stress = np.sort(np.asarray(r.gmap.values("frac_stress")))[::-1]
    return float(0.5 * (stress[count - 1] + stress[count]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="25,10,20", help="box cells nx,ny,nz (6 tets each)")
    p.add_argument("--fraction", type=float, default=0.01, help="vertices past toughness")
    p.add_argument("--settle", type=int, default=20, help="steps before the event")
    p.add_argument("--repeat", type=int, default=5, help="repetitions")
    p.add_argument("--plain", type=int, default=5, help="plain steps per repetition")
    args = p.parse_args(argv)
    run_options.STABILITY_GAP = 0  # the fracture step pays its own estimate
    size = tuple(int(x) for x in args.size.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        path = scene_file(Path(tmp), size)  # type: ignore[arg-type]
        setup = setup_scene(path, overrides={"toughness": NEVER})
        setup.run = None
        r = Runner(setup, RunOptions(steps=args.settle, backend="numba", fuse=True))
        r.run()
    assert r.fusion.segments is not None, "the step was not fused"
    g = r.gmap
    tets, verts = g.count_cells("volume"), g.count_cells("vertex")
    print(f"{os.cpu_count()} CPUs; load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"fracturing beam {size}: {tets} tets, {verts} vertices, {g.n_darts} darts; "
          f"{args.settle} steps of settling under its weight")
    r._one_step()
    s1 = snapshot(r)
    count = max(1, round(args.fraction * verts))
    tough = toughness_for(r, s1, count)
    print(f"a fracture event: {count} vertices ({100 * args.fraction:g} %) past toughness = "
          f"{tough:.4g} N")
    ev = time_events(r, s1, "toughness", tough, NEVER, "fracture_split", args.repeat,
                     args.plain)
    event, after, plain, split, unsewn, rows = (ev.event, ev.after, ev.plain, ev.split,
                                                ev.applied, ev.phases)
    ratio = [a / b for a, b in zip(event, plain, strict=True)]
    whole = [(a + c - b) / b for a, b, c in zip(event, plain, after, strict=True)]
    stab = rows["stability re-estimate"]
    rest = [(a + c - b - s) / b for a, b, c, s in zip(event, plain, after, stab, strict=True)]
    print(f"   faces unsewn per event: {sorted(set(unsewn))}, vertices split off: "
          f"{sorted(set(split))}; {args.repeat} repetitions, each from the same state")
    print(f"   plain step {1e3 * statistics.median(plain):.2f} ms; fracture step "
          f"{1e3 * statistics.median(event):.2f} ms; the step after it "
          f"{1e3 * statistics.median(after):.2f} ms")
    ok = statistics.median(whole) <= 3
    print(f"   fracture step / plain step: {med(ratio)}")
    print(f"   whole event (fracture step + the next step's excess) / plain step: {med(whole)}"
          f"  -> {'meets' if ok else 'FAILS'} the 3-step bound")
    print(f"   the same less its stability estimate: {med(rest)}")
    tm = statistics.median(event)
    named = 0.0
    print("   breakdown of the fracture step (medians, ms and share):")
    for name in Phases.NAMES:
        m = statistics.median(rows[name])
        named += m
        print(f"     {name:40s} {1e3 * m:8.2f} ms  {100 * m / tm:5.1f} %")
    print(f"     {'the rest (forces, tensors, integration)':40s} {1e3 * (tm - named):8.2f} ms  "
          f"{100 * (tm - named) / tm:5.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
