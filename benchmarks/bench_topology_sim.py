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

The **cut sweep** half (``--half cut``): ``examples/cut_plate.rules`` as shipped (2,400 tets)
or on a finer plate of the same extents (``--cut-size nx,ny,nz``; the blade is then a quarter
of an element off the middle layer, ``snap`` 0.4 of an element and dt 0.4 ms × 20 / nx).  The run is
stepped until the plate falls in two; the state S before that step is kept.  For each
repetition S is restored and the **cut step** is timed: the step whose std/cut3d program
snaps the underside's row of the middle layer onto the blade's plane and unsews the last
faces (forces, integration, ``blade_tool``, ``snap_check``, ``apply { cut_snap at …;
cut_separate at … }``, the init re-runs on the touched cells, the stable time step estimated
again), then the next step and ``--plain`` plain steps of the same scene (the blade goes on
moving; no vertex is within its reach again for dozens of steps).  Reported as the fracture
half: cut step / plain step, with the next step's excess, less the stability estimate, and
the breakdown.

Run:  python benchmarks/bench_topology_sim.py [--half fracture|cut|both] [--size 25,10,20]
      [--fraction 0.01] [--settle 20] [--cut-size 20,2,10] [--repeat 5] [--plain 5]

Not a test: pytest never collects it (it lives outside ``tests/``).

The fracture half, ``python benchmarks/bench_topology_sim.py --half fracture --repeat 3
--settle 10`` (2 threads, load average 2.2–2.8 from other jobs, 2026-12-15 16:01 and 16:04
UTC; the baseline is the same command on commit f6fb706; the plain step is 3–4 times the
20.4 ms of a quiet machine, so compare the milliseconds)::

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

After the patching of commits b2779d8..adc6ac5 (cell indexes updated after a rewrite, the
reductions' orbit → cell CSRs and the ``+=`` groupings by counting sorts, gathered paths
shared by the kernels of one orbit type, the embedding transfer shared per orbit type and
copying unmoved cells as a block), the same commands interleaved with the baseline
(commit 92cf364, from a clone), 2026-12-15 16:44 UTC, load average 1.0-1.3, two runs each
for the fracture (the median of the medians shown)::

                                  before (92cf364)      after
    fracture: plain step          21.4 ms               22.7 ms
    fracture step                 381.3 ms              192.6 ms
    the step after it             197.8 ms              109.9 ms
    fracture step / plain step    17.4×, 18.0×          8.1×, 8.5×
    whole event / plain step      25.2×, 26.3×          11.8×, 12.3×  (fails 3)
    apply                         127.5, 124.9 ms       48.7, 46.1 ms
    init re-run                   19.2, 18.5 ms         19.7, 18.6 ms
    the rest (the step's items)   222.5, 224.9 ms       118.1, 112.5 ms
    cut: plain step               1.46 ms               1.41 ms
    cut step                      19.84 ms              12.38 ms
    the step after it             3.64 ms               2.57 ms
    cut step / plain step         13.6×                 8.7×
    whole event / plain step      14.9×                 9.6×  (fails 3)
    apply                         13.12 ms              6.30 ms

"The rest" of the fracture step is not the step's items run one by one: they run fused, but
its fused function gathers its arguments again because the state was just restored into a
new G-map copy (this half times the event with no step before it; ``lead=0``).  With one
plain step first the fracture step is ~108 ms against ~234 ms (a cProfile of one event).
The step after the event still gathers the fused arguments for the new topology, ~80 ms at
2 threads: the hoisted invariants evaluated again on every row (~25 ms), the reductions'
CSRs (~40 ms, now by counting sort) and the cell ids of every path.

Since then each event is timed after one plain step from the restored state (``lead=1``,
as the tear of ``bench_rewrite_in_sim.py``), so that it no longer pays the restored copy's
regathering, and ``--threads`` sets the timed steps' thread count.  ``python
benchmarks/bench_topology_sim.py --repeat 3 --settle 10`` (2 threads) and the same with
``--threads 1``, two rounds each interleaved with the code of commit e188051 (this script
run on it), 2026-12-15 19:24-19:29 UTC, load average 0.7-1.3 (medians)::

                                  before (e188051)      now
    fracture, 2 threads
      plain step                  24.3, 22.1 ms         23.7, 21.9 ms
      fracture step               115.3, 111.8 ms       50.5, 47.4 ms
      the step after it           112.9, 106.8 ms       38.7, 37.3 ms
      whole event / plain step    8.42×, 9.17×          2.97×, 2.98×  (seven runs: 2.97-3.32)
      apply                       49.8 ms               18.8 ms
      init re-run                 18.7 ms               2.6 ms
    fracture, 1 thread
      whole event / plain step    5.24×, 5.30×          2.02×, 2.06×  (meets 3)
    cut plate, whole event / plain step
      2 threads                   8.88×, 8.88×          7.58×, 8.05×
      1 thread                    7.78×, 8.16×          6.98×, 7.23×

"Whole event" counts the event step whole, its own explicit step included; the event's own
cost, both steps' excess over a plain step, is one less (1.97× on 2 threads).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
from gmrules.engine.compile.threads import choose_threads, run_threads
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run import options as run_options
from gmrules.engine.run.scene import setup_scene

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_rewrite_in_sim import (  # noqa: E402
    Events,
    Phases,
    med,
    restore,
    snapshot,
    time_events,
)

SCENE = HERE.parent / "examples" / "fracturing_beam.rules"
PLATE = HERE.parent / "examples" / "cut_plate.rules"
PLATE_MESH = 'mesh box(20, 2, 10, size=(0.4, 0.04, 0.2), kind="tet")'
PLATE_TOOL = ("blade_point = vec3(0.205, 0.05, 0)", "param snap = 0.008", "param dt = 0.0004")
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


def toughness_for(r: Runner, s1: dict, count: int, lead: int = 1) -> float:
    """The toughness that exactly ``count`` vertices exceed in the step that follows
    ``lead`` plain steps from ``s1``."""
    restore(r, s1)
    for _ in range(lead + 1):
        r._one_step()  # the last step computes frac_stress from the state it starts at
    stress = np.sort(np.asarray(r.gmap.values("frac_stress")))[::-1]
    return float(0.5 * (stress[count - 1] + stress[count]))


def plate_file(folder: Path, size: tuple[int, int, int]) -> Path:
    """The shipped plate, or a finer one of the same extents (nx even: x = 0.2 m is a mesh
    layer); the blade a quarter element off that layer, snap 0.4 element and dt in
    proportion to the element (the stable limit is), as shipped."""
    text = PLATE.read_text()
    assert PLATE_MESH in text and all(x in text for x in PLATE_TOOL), \
        "the cut plate's mesh or blade line changed"
    nx, ny, nz = size
    if nx % 2:
        raise SystemExit("--cut-size: nx must be even (the middle layer x = 0.2 m)")
    h = 0.4 / nx
    text = (text.replace(PLATE_MESH, f'mesh box({nx}, {ny}, {nz}, size=(0.4, 0.04, 0.2), '
                                     'kind="tet")')
            .replace(PLATE_TOOL[0], f"blade_point = vec3({0.2 + h / 4:.12g}, 0.05, 0)")
            .replace(PLATE_TOOL[1], f"param snap = {0.4 * h:.12g}")
            .replace(PLATE_TOOL[2], f"param dt = {0.0004 * 20 / nx:.12g}"))
    path = folder / "cut_plate_bench.rules"
    path.write_text(text)
    return path


def report(ev: Events, what: str) -> None:
    """Print the event's ratios to the plain step and its breakdown."""
    event, after, plain, rows = ev.event, ev.after, ev.plain, ev.phases
    ratio = [a / b for a, b in zip(event, plain, strict=True)]
    whole = [(a + c - b) / b for a, b, c in zip(event, plain, after, strict=True)]
    stab = rows["stability re-estimate"]
    rest = [(a + c - b - s) / b for a, b, c, s in zip(event, plain, after, stab, strict=True)]
    print(f"   plain step {1e3 * statistics.median(plain):.2f} ms; {what} step "
          f"{1e3 * statistics.median(event):.2f} ms; the step after it "
          f"{1e3 * statistics.median(after):.2f} ms")
    ok = statistics.median(whole) <= 3
    print(f"   {what} step / plain step: {med(ratio)}")
    print(f"   whole event ({what} step + the next step's excess) / plain step: {med(whole)}"
          f"  -> {'meets' if ok else 'FAILS'} the 3-step bound")
    print(f"   the same less its stability estimate: {med(rest)}")
    tm = statistics.median(event)
    named = 0.0
    print(f"   breakdown of the {what} step (medians, ms and share):")
    for name in Phases.NAMES:
        m = statistics.median(rows[name])
        named += m
        print(f"     {name:40s} {1e3 * m:8.2f} ms  {100 * m / tm:5.1f} %")
    rest_name = "the rest (the step's own items)"
    print(f"     {rest_name:40s} {1e3 * (tm - named):8.2f} ms  "
          f"{100 * (tm - named) / tm:5.1f} %")


def fracture(args: argparse.Namespace) -> None:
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
    print(f"fracturing beam {size}: {tets} tets, {verts} vertices, {g.n_darts} darts; "
          f"{args.settle} steps of settling under its weight")
    r._one_step()
    s1 = snapshot(r)
    count = max(1, round(args.fraction * verts))
    tough = toughness_for(r, s1, count)
    print(f"a fracture event: {count} vertices ({100 * args.fraction:g} %) past toughness = "
          f"{tough:.4g} N")
    ev = time_events(r, s1, "toughness", tough, NEVER, "fracture_split", args.repeat,
                     args.plain, lead=1)
    print(f"   faces unsewn per event: {sorted(set(ev.applied))}, vertices split off: "
          f"{sorted(set(ev.split))}; {args.repeat} repetitions, each from the same state")
    report(ev, "fracture")


def cut(args: argparse.Namespace) -> None:
    size = tuple(int(x) for x in args.cut_size.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        path = plate_file(Path(tmp), size)  # type: ignore[arg-type]
        setup = setup_scene(path)
        setup.run = None
        r = Runner(setup, RunOptions(steps=1, backend="numba", fuse=True))
        r.run()
    assert r.fusion.segments is not None, "the step was not fused"
    s = snapshot(r)
    while True:  # to the step that cuts the plate in two
        before, s = s, snapshot(r)  # the states one step and just before it
        r._one_step()
        if r.gmap.n_components() > 1:
            break
        if r.step > 10_000:
            raise SystemExit("the plate was not cut in two in 10,000 steps")
    g = s["gmap"]
    snap = float(r.params["snap"])
    print(f"cut plate {size}: {g.count_cells('volume')} tets, {g.count_cells('vertex')} "
          f"vertices, {g.n_darts} darts; the cut step is step {s['step'] + 1} "
          f"(t = {s['t']:.4g} s), snap = {snap:g} m")
    snapped = r.report.rules["cut_snap"].applied
    ev = time_events(r, before, "snap", snap, snap, "cut_separate", args.repeat, args.plain,
                     lead=1)
    print(f"   faces unsewn per cut step: {sorted(set(ev.applied))}, vertices split off: "
          f"{sorted(set(ev.split))} (vertices snapped in the whole sweep: {snapped}); "
          f"{args.repeat} repetitions, each from the same state")
    report(ev, "cut")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--half", choices=("fracture", "cut", "both"), default="both")
    p.add_argument("--size", default="25,10,20", help="beam: box cells nx,ny,nz (6 tets each)")
    p.add_argument("--fraction", type=float, default=0.01, help="vertices past toughness")
    p.add_argument("--settle", type=int, default=20, help="beam: steps before the event")
    p.add_argument("--cut-size", default="20,2,10", help="plate: box cells nx,ny,nz")
    p.add_argument("--repeat", type=int, default=5, help="repetitions")
    p.add_argument("--plain", type=int, default=5, help="plain steps per repetition")
    p.add_argument("--threads", type=int, default=None,
                   help="numba threads of the timed steps (default: the runner's choice for "
                        "a large mesh, every core)")
    args = p.parse_args(argv)
    run_options.STABILITY_GAP = 0  # the event step pays its own estimate
    print(f"{os.cpu_count()} CPUs; load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with run_threads(choose_threads(1 << 30, args.threads)) as threads:
        print(f"timed with {threads} numba thread(s)")
        if args.half in ("fracture", "both"):
            fracture(args)
        if args.half in ("cut", "both"):
            cut(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
