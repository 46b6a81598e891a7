"""Rewrites inside a running simulation: the idle ``apply`` and a batch that tears 1 % of edges.

The scene is ``examples/tearing_cloth.rules`` at ``-p n=100`` (100 × 100 squares cut into
alternating triangles: 20 000 triangles, 10 201 vertices, 30 200 edges, 120 000 darts),
set up with :func:`setup_scene` and stepped through :class:`Runner` (numba back end, no
output, fused steps compiled before timing).  Two figures:

1. **Idle apply** (target ≤ 1.15×).  Runner A is the scene as shipped with
   ``tear_strain = 1e9`` (nothing tears: ``apply unsew_faces at n0.strain > tear_strain``
   evaluates its ``at`` and matches nothing); runner B is the same scene text with the
   ``apply`` line removed (its ``spring_strain`` then has no reader and the scheduler skips
   it, as it would in the scene without the apply).  Both are warmed up by a fused run,
   then stepped with ``Runner._one_step`` in interleaved A/B blocks; the ratio A / B is the
   median [min, max] over the block pairs.
2. **A batch that tears 1 % of the edges** (target ≤ 3 explicit steps).  A shipped runner
   (nothing tearing) is run ``--settle`` steps so that the cloth sags and its springs
   stretch (most near the pins).  Its state S0 is kept (a :meth:`GMap.copy` and the
   runner's time, stability warm start, energy guard and last-good copy).  For each
   repetition: the state S0 is restored into the runner, one plain step is run (S0 → S1:
   it re-gathers the kernels' topology for the restored G-map, and its strains after the
   step are those the next step would see were S1 an S0 — so the threshold is chosen once,
   from the first repetition), ``tear_strain`` is set to the value that exactly
   ``--fraction`` of all edges exceed (the largest strain of the edge's two face-springs,
   interior edges only, at the strain the tear step's ``spring_strain`` computes), and one
   step is timed: the **tear step** (forces, integration, strains, the ``at`` evaluation,
   matching, the batch rewrite, embedding transfer, the init re-runs on the touched cells,
   the NaN check, the stability re-estimate; the last-good refresh at its start).  Then
   ``tear_strain`` is set back to 1e9 and the **next step** is timed (it pays the whole
   last-good copy of the new topology and the kernels' re-gathering), then ``--plain``
   plain steps of the same scene (the median is the plain step of that repetition).
   Reported: tear step / plain step, (tear step + next step − plain) / plain — the tear's
   whole cost —, median [min, max] over the repetitions, and a breakdown of the tear step
   (wrappers around the runner's phases, medians) and one cProfile of it.

Run:  python benchmarks/bench_rewrite_in_sim.py [--n 100] [--fraction 0.01] [--pairs 21]
      [--block 20] [--repeat 15] [--settle 400] [--threads N] [--quick]

Not a test: pytest never collects it (it lives outside ``tests/``).

Output (lines wrapped, fused-loop lists and the cProfile cut; 2-core machine shared with
other users' test suites, load average 4.0-4.5: the medians and per-repetition ratios count,
not the extremes).

``python benchmarks/bench_rewrite_in_sim.py --pairs 15 --repeat 5 --settle 200 --threads 1``,
2026-12-15 15:59 UTC (the baseline, the same command on commit f6fb706 just before: idle
apply 1.154× [0.864, 2.357]; plain step 1.08 ms, tear step 631.77 ms, 512.9×, stability
re-estimate 509.11 ms, init re-run 82.59 ms, apply 31.97 ms, the step after it 10.68 ms)::

    1. idle apply: 1.033× [0.759, 1.839]  -> meets the 1.15× bound
       (step without apply: 0.93 ms)
       alone: apply unsew_faces (0 matches) 0.003 ms; spring_strain 0.194 ms; last-good
       refresh 0.032 ms (no longer made by a fused step: the fused run keeps pos, vel)
    2. 302 edges torn, 332 vertices split off; 5 repetitions
       plain step 0.88 ms [0.88, 0.94]; tear step 26.36 ms [25.99, 26.72];
       the step after it 5.14 ms
       tear step / plain step: 29.543× [28.320, 30.105]
       whole tear / plain step: 34.153× [33.447, 35.292]  -> FAILS the 3-step bound
       tear step less its stability re-estimate / plain step: 23.480× [22.861, 24.369]
       breakdown: last-good take 0.00 ms; apply (at, match, rewrite, transfer) 10.74 ms
       (40.8 %); init re-run 7.47 ms (28.3 %); NaN check 0.33 ms; stability re-estimate
       5.15 ms (19.5 %: the Gershgorin bound patched on the touched rows, which proves
       dt = 0.5 ms stable, so no Lanczos run); energy check 0.01 ms; the rest 2.65 ms

The same without ``--threads 1`` (2 numba threads), same time: idle apply 0.988× [0.573,
2.932] (baseline 1.010× [0.401, 7.831]); tear step 54.35 ms (baseline 4060 ms, of which 3988
ms Lanczos); the plain step read 24 ms in that run, so its ratios (2.26×, "meets") are the
load's, not the code's: two spinning numba threads on two busy cores.

After the patching of commit b2779d8..adc6ac5 (cell indexes updated from the one before
on the cells that hold a changed dart, embeddings on one orbit type sharing their transfer
sources and copying unmoved cells as a block, ``+=`` contributions and reduction CSRs
grouped by counting sorts, gathered paths shared by the kernels of one orbit type), the
same command, interleaved with the baseline (commit 92cf364, from a clone) on the same
machine, 2026-12-15 16:43 UTC, load average 0.7-0.9 (a second pair ran while the load
rose, its plain step 1.38 ms; its ratios are the load's)::

                                  before (92cf364)      after
    plain step                    0.89 ms               0.88 ms
    tear step                     24.73 ms              21.54 ms
    the step after it             4.98 ms               3.48 ms
    tear step / plain step        28.3× [27.1, 28.9]    24.3× [23.4, 27.9]
    whole tear / plain step       33.1× [31.5, 34.8]    27.3× [26.2, 30.9]  (fails 3)
    apply (at, match, rewrite,    10.32 ms              7.07 ms
      transfer)
    init re-run                   7.16 ms               7.84 ms
    stability re-estimate         4.16 ms               3.69 ms
    idle apply                    1.045×                1.037×

Left in the tear step (cProfile, ms of a ~21 ms step): the cell indexes updated, 0.4 ms per
orbit type (two passes over the 120 000 darts: every cell id after the first changed cell
moves, since ids follow the smallest dart); the transfer sources and values, ~2 ms; the
init re-run, ~7.5 ms (numpy back end on the touched rows: per-operation overhead, and the
kernels' topology, cell ids and reduction CSRs gathered for the new topology, O(rows) each);
the bound, ~3.7 ms (the derivative kernels' cell ids and rows touching the dirty darts);
the touched darts, ~1.4 ms (one gather over the darts per orbit type).  In the next step:
the fused step's arguments gathered again (~1.3 ms) and the last good state's whole copy
(~0.8 ms).  Each is one or a few O(darts) passes; reaching 3 plain steps needs cell ids that
stay stable through a rewrite (new ids appended), so that gathered rows are patched instead
of gathered again.

What the tear costs now: the apply (the rewrite's embedding transfer and the G-map's cell
indexes recomputed for the new topology, ~4 ms each in the profile), the init re-run (numpy
back end on the touched rows; its reductions now gather the cells of the touched orbits
only, ``Topology.red_of``), the bound (~5 ms: the force kernels' topology and the derivative
kernels' cell ids gathered again for the new topology, and scans of their rows; still ~6
plain steps, not the 1 the issue asks), and in the next step the whole G-map copy of the
last good state and the fused step's arguments gathered again.

After commits 7aa00af..41ca5ae (a cell index updated by walking the cells of the changed
darts, copying the labels below the first cell whose id moves, and kept as it is through a
rewrite that writes none of its alphas; the embedding transfer in ``rewrite/transfer.py``,
its sources found by one numba pass over the cells after the first moved one), the same
command, interleaved with the baseline (commit e188051, from a clone), 5 pairs, 2026-12-15
18:52 UTC, load average 2.2-2.9 (medians, ratio after / before with [min, max])::

                                  before (e188051)      after
    plain step                    0.89 ms               0.91 ms
    tear step                     21.68 ms              16.19 ms     0.78× [0.74, 0.89]
    apply (at, match, rewrite,    7.21 ms               2.71 ms      0.40× [0.38, 0.48]
      transfer)
    whole tear / plain step       26.0×                 20.0×        (fails 3)

The tear's rewrite replayed alone (the captured G-map, plan and rows; 40 repetitions):
cell indexes 1.85 → 0.31 ms (vertex and edge updated, <a0>, <a1> and face kept: an unsew
writes α2 only), values moved 1.73 → 0.36 ms (mostly the block copies of the moved orbit
types' arrays), touched cells 0.12 → 0.10 ms.

With the re-runs and the bound found from the dirty darts and gathered at their rows only
(``compile/reach.py``, ``topology.RowsTopology``), sorted sets of ids instead of numpy's
hashing ``np.unique``, ``np.take`` for rows of vec3 values, ``np.errstate`` once per value,
the NaN check on the dirty cells and the last good copy of the frame's embeddings only, the
same command, two rounds interleaved with the code of commit e188051 (this script run on
it), 2026-12-15 19:22 UTC, load average 0.5-1.2 (medians)::

                                  before (e188051)      now
    idle apply                    1.060×, 1.060×        1.060×, 1.070×  (meets 1.15×)
    plain step                    0.90, 0.93 ms         0.86, 1.04 ms
    tear step                     22.26, 22.87 ms       8.20, 9.57 ms
    the step after it             3.33, 3.36 ms         2.28, 2.98 ms
    whole tear / plain step       26.7×, 26.8×          11.3×, 11.5×   (fails 3)
    apply                         7.25 ms               2.15 ms
    init re-run                   7.65 ms               2.67 ms
    stability re-estimate         3.86 ms               1.81 ms        (2.1 steps: fails 1)
    the rest                      3.15 ms               1.39 ms

On 2 threads (no ``--threads``): tear step 22.81 → 9.05 ms, whole tear 46.8× → 18.4× (the
plain step 0.54 → 0.58 ms); idle apply 1.055× → 1.094×.
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import io
import os
import pstats
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np
from gmrules.engine.compile.threads import choose_threads, run_threads
from gmrules.engine.run import Runner, RunOptions, bridge
from gmrules.engine.run import options as run_options
from gmrules.engine.run.last_good import LastGood
from gmrules.engine.run.scene import setup_scene

HERE = Path(__file__).resolve().parent
SCENE = HERE.parent / "examples" / "tearing_cloth.rules"
APPLY_LINE = "apply unsew_faces at n0.strain > tear_strain"
NEVER = 1e9  # a tear threshold no spring reaches


def scene_files(folder: Path) -> tuple[Path, Path]:
    """The shipped scene and a copy with the ``apply`` line removed."""
    text = SCENE.read_text()
    step_lines = [ln for ln in text.splitlines() if ln.strip() == APPLY_LINE]
    assert len(step_lines) == 1, "the tearing scene's apply line changed"
    shipped = folder / "tearing_cloth.rules"
    shipped.write_text(text)
    bare = folder / "tearing_cloth_no_apply.rules"
    bare.write_text("\n".join(ln for ln in text.splitlines() if ln.strip() != APPLY_LINE) + "\n")
    return shipped, bare


def make_runner(path: Path, n: int, warm_steps: int) -> Runner:
    """A runner on ``path`` at ``n``, nothing tearing, warmed by a fused run of
    ``warm_steps`` steps (kernels and the fused step compiled, caches filled)."""
    setup = setup_scene(path, overrides={"n": float(n), "tear_strain": NEVER})
    runner = Runner(setup, RunOptions(steps=warm_steps, backend="numba", fuse=True))
    runner.run()
    assert runner.fusion.segments is not None, "the step was not fused"
    return runner


def interleaved(a: Callable[[], object], b: Callable[[], object], pairs: int, block: int
                ) -> list[float]:
    """Ratios (time of ``block`` calls of a) / (time of ``block`` calls of b), A B A B ..."""
    out = []
    for _ in range(pairs):
        t0 = time.perf_counter()
        for _ in range(block):
            a()
        t1 = time.perf_counter()
        for _ in range(block):
            b()
        t2 = time.perf_counter()
        out.append((t1 - t0) / (t2 - t1))
    return out


def med(xs: list[float]) -> str:
    return f"{statistics.median(xs):.3f}× [{min(xs):.3f}, {max(xs):.3f}]"


# ----------------------------------------------------------------- state of a runner

def snapshot(r: Runner) -> dict:
    lg = r._last_good
    return {"gmap": r.gmap.copy(), "step": r.step, "t": r.t, "dt": r.dt,
            "warm": copy.deepcopy(r._warm), "guard": copy.deepcopy(r.guard.state),
            "bound": copy.deepcopy(r._bound.rows) if r._bound is not None else None,
            "lg_copy": lg.copy.copy() if lg.copy is not None else None}


def restore(r: Runner, s: dict) -> None:
    r.gmap = r.setup.gmap = s["gmap"].copy()
    r.step, r.t, r.dt = s["step"], s["t"], s["dt"]
    r._warm = copy.deepcopy(s["warm"])
    if r._bound is not None and s["bound"] is not None:
        r._bound.rows = copy.deepcopy(s["bound"])
    r.guard.state = copy.deepcopy(s["guard"])
    lg = LastGood(r._last_good.names, r._last_good.whole)
    lg.copy = s["lg_copy"].copy() if s["lg_copy"] is not None else None
    r._last_good = lg
    r._ke = None
    r._force_fresh = False


def edge_strains(g) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Per interior edge, the largest strain of its face-springs (the ``at`` candidates)."""
    darts = g.darts()
    a2 = g.alphas[2][darts]
    sewn = darts[a2 != darts]
    edge = g.cell_index("edge").labels[sewn]
    strain = np.asarray(g.values("strain"))[g.cell_index((0,)).labels[sewn]]
    out = np.full(g.count_cells("edge"), -np.inf)
    np.maximum.at(out, edge, strain)
    return out[np.isfinite(out)]


def threshold(r: Runner, s: dict, count: int) -> float:
    """The tear threshold that exactly ``count`` edges exceed in the step after S1."""
    restore(r, s)
    r._one_step()  # S0 -> S1
    r._one_step()  # S1 -> S2: the strains the tear step computes from S1
    e = np.sort(edge_strains(r.gmap))[::-1]
    return float(0.5 * (e[count - 1] + e[count]))


# --------------------------------------------------------------------- breakdown

class Phases:
    """Wall time of the tear step's phases, by wrapping the runner's calls."""

    NAMES = ("last-good take", "apply (at, match, rewrite, transfer)", "init re-run",
             "NaN check after apply", "stability re-estimate", "energy check")

    def __init__(self, r: Runner) -> None:
        self.r = r
        self.t = dict.fromkeys(self.NAMES, 0.0)
        self._orig_apply = bridge.apply_topological

    def _wrap(self, name: str, fn: Callable) -> Callable:
        def timed(*a, **k):  # type: ignore[no-untyped-def]
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.t[name] += time.perf_counter() - t0
        return timed

    def install(self) -> None:
        r = self.r
        self.t = dict.fromkeys(self.NAMES, 0.0)
        r._last_good.take = self._wrap("last-good take", r._last_good.take)  # type: ignore[method-assign]
        bridge.apply_topological = self._wrap("apply (at, match, rewrite, transfer)",
                                              self._orig_apply)
        plan = r.plan
        object.__setattr__(plan, "rerun_init", self._wrap("init re-run",
                                                          type(plan).rerun_init.__get__(plan)))
        r._check_finite = self._wrap("NaN check after apply", r._check_finite)  # type: ignore[method-assign]
        r._stability_after_rewrite = self._wrap("stability re-estimate",  # type: ignore[method-assign]
                                                r._stability_after_rewrite)
        r._check_energy = self._wrap("energy check", r._check_energy)  # type: ignore[method-assign]

    def remove(self) -> None:
        r = self.r
        bridge.apply_topological = self._orig_apply
        for name in ("_check_finite", "_stability_after_rewrite", "_check_energy"):
            r.__dict__.pop(name, None)
        r.plan.__dict__.pop("rerun_init", None)
        r._last_good.__dict__.pop("take", None)


@dataclass
class Events:
    """What :func:`time_events` measured, one entry per repetition: the event step, the
    step after it and the median plain step (s), the matches its rule applied, the vertices
    it split off, and the event step's phases (s, by :data:`Phases.NAMES`)."""

    event: list[float] = field(default_factory=list)
    after: list[float] = field(default_factory=list)
    plain: list[float] = field(default_factory=list)
    applied: list[int] = field(default_factory=list)
    split: list[int] = field(default_factory=list)
    phases: dict[str, list[float]] = field(
        default_factory=lambda: {k: [] for k in Phases.NAMES})


def time_events(r: Runner, s: dict, param: str, on: float, off: float, rule: str,
                repeat: int, plain: int, lead: int = 0) -> Events:
    """Time a topological event ``repeat`` times, each from the state ``s``: ``lead`` plain
    steps, then the step with ``param = on`` (the event, its phases timed), then with
    ``param = off`` the step after it and ``plain`` plain steps.  A first repetition, not
    counted, fills the caches of the new topology."""
    phases = Phases(r)
    out = Events()
    for k in range(repeat + 1):
        restore(r, s)
        for _ in range(lead):
            r._one_step()  # kernels re-gathered on the restored copy
        applied0 = r.report.rules[rule].applied
        v0 = r.gmap.count_cells("vertex")
        r.params[param] = on
        phases.install()
        t0 = time.perf_counter()
        r._one_step()
        t1 = time.perf_counter()
        phases.remove()
        r.params[param] = off
        t2 = time.perf_counter()
        r._one_step()
        t3 = time.perf_counter()
        steps = []
        for _ in range(plain):
            q = time.perf_counter()
            r._one_step()
            steps.append(time.perf_counter() - q)
        if k == 0:
            continue
        out.event.append(t1 - t0)
        out.after.append(t3 - t2)
        out.plain.append(statistics.median(steps))
        out.applied.append(r.report.rules[rule].applied - applied0)
        out.split.append(r.gmap.count_cells("vertex") - v0)
        for name, v in phases.t.items():
            out.phases[name].append(v)
    return out


# --------------------------------------------------------------------------- main

def idle(shipped: Path, bare: Path, n: int, warm: int, pairs: int, block: int) -> None:
    a = make_runner(shipped, n, warm)
    b = make_runner(bare, n, warm)
    g = a.gmap
    print(f"tearing cloth at n={n}: {g.count_cells('face')} triangles, "
          f"{g.count_cells('vertex')} vertices, {g.count_cells('edge')} edges, "
          f"{g.n_darts} darts; timed with {numba.get_num_threads()} numba thread(s)")
    print(f"  with apply   : fused {a.report.fused}; skipped {sorted(a.plan.skipped)}")
    print(f"  without apply: fused {b.report.fused}; skipped {sorted(b.plan.skipped)}")
    interleaved(a._one_step, b._one_step, 2, block)  # settle
    ratios = interleaved(a._one_step, b._one_step, pairs, block)
    ok = statistics.median(ratios) <= 1.15
    print(f"\n1. idle apply: step with / without `apply unsew_faces at ...` (tear_strain="
          f"{NEVER:g}, nothing tears), {pairs} interleaved pairs of {block}-step blocks:\n"
          f"   {med(ratios)}  -> {'meets' if ok else 'FAILS'} the 1.15× bound")
    t_b = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(block):
            b._one_step()
        t_b.append((time.perf_counter() - t0) / block)
    print(f"   (step without apply: {1e3 * statistics.median(t_b):.2f} ms)")
    # where the idle apply's extra time goes: the apply item alone, timed
    item = next(i for i in a.plan.active if i.kind == "apply")
    ts = []
    for _ in range(pairs * 2):
        t0 = time.perf_counter()
        a.run_item(item)
        ts.append(time.perf_counter() - t0)
    lg = []
    for _ in range(pairs * 2):
        t0 = time.perf_counter()
        a._last_good.take(a.gmap)
        lg.append(time.perf_counter() - t0)
    strain = next(i for i in a.plan.active if i.name == "spring_strain")
    ss = []
    for _ in range(pairs * 2):
        t0 = time.perf_counter()
        a.run_item(strain)
        ss.append(time.perf_counter() - t0)
    print(f"   the extra items, alone (medians): apply unsew_faces, its `at` evaluated on "
          f"every dart and nothing matched ({a.report.rules[item.name].rows} matches): "
          f"{1e3 * statistics.median(ts):.3f} ms; spring_strain (unfused, kept for the "
          f"apply): {1e3 * statistics.median(ss):.3f} ms; the last-good refresh of the "
          f"whole G-map copy (pos, vel): {1e3 * statistics.median(lg):.3f} ms")


def tear(shipped: Path, n: int, fraction: float, settle: int, repeat: int, plain: int) -> None:
    r = make_runner(shipped, n, settle)
    s0 = snapshot(r)
    edges = r.gmap.count_cells("edge")
    count = round(fraction * edges)
    thr = threshold(r, s0, count)
    print(f"\n2. a batch that tears {100 * fraction:g} % of the edges ({count} of {edges}) "
          f"after {settle} steps ({s0['t']:.3f} s of sagging): tear_strain = {thr:.5f}")
    ev = time_events(r, s0, "tear_strain", thr, NEVER, "unsew_faces", repeat, plain,
                     lead=1)
    tear_s, next_s, plain_s, torn, split, rows = (ev.event, ev.after, ev.plain, ev.applied,
                                                  ev.split, ev.phases)
    ratio = [a / b for a, b in zip(tear_s, plain_s, strict=True)]
    whole = [(a + c - b) / b for a, b, c in zip(tear_s, plain_s, next_s, strict=True)]
    print(f"   edges torn per batch: {sorted(set(torn))}, vertices split off: "
          f"{sorted(set(split))}; {repeat} repetitions, each from the same state")
    print(f"   plain step {1e3 * statistics.median(plain_s):.2f} ms "
          f"[{1e3 * min(plain_s):.2f}, {1e3 * max(plain_s):.2f}]; tear step "
          f"{1e3 * statistics.median(tear_s):.2f} ms [{1e3 * min(tear_s):.2f}, "
          f"{1e3 * max(tear_s):.2f}]; the step after it {1e3 * statistics.median(next_s):.2f} ms")
    ok = statistics.median(whole) <= 3
    print(f"   tear step / plain step: {med(ratio)}")
    print(f"   whole tear (tear step + the next step's excess) / plain step: {med(whole)}  "
          f"-> {'meets' if ok else 'FAILS'} the 3-step bound")
    stab = rows["stability re-estimate"]
    rest = [(a - b) / c for a, b, c in zip(tear_s, stab, plain_s, strict=True)]
    print(f"   tear step less its stability re-estimate / plain step: {med(rest)}")
    tm = statistics.median(tear_s)
    print("   breakdown of the tear step (medians, ms and share of the tear step):")
    named = 0.0
    for name in Phases.NAMES:
        m = statistics.median(rows[name])
        named += m
        print(f"     {name:40s} {1e3 * m:8.2f} ms  {100 * m / tm:5.1f} %")
    print(f"     {'the rest (forces, integration, strains)':40s} {1e3 * (tm - named):8.2f} ms  "
          f"{100 * (tm - named) / tm:5.1f} %")
    # one cProfile of the tear step
    restore(r, s0)
    r._one_step()
    r.params["tear_strain"] = thr
    prof = cProfile.Profile()
    prof.enable()
    r._one_step()
    prof.disable()
    out = io.StringIO()
    st = pstats.Stats(prof, stream=out).sort_stats("cumulative")
    st.print_stats(24)
    print("   cProfile of one tear step (cumulative, first 24 functions):")
    body = out.getvalue().splitlines()
    start = next(i for i, ln in enumerate(body) if ln.lstrip().startswith("ncalls"))
    for ln in body[start:]:
        if ln.strip():
            print("     " + ln.replace(str(HERE.parent) + "/", ""))


def main(argv: list[str] | None = None) -> int:
    # every tear step pays its own stability estimate: the runner's STABILITY_GAP (estimates
    # after rewrites at most every 100 steps) would move it out of the timed step
    run_options.STABILITY_GAP = 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=100, help="squares per side (-p n=...)")
    p.add_argument("--fraction", type=float, default=0.01, help="edges torn by the batch")
    p.add_argument("--pairs", type=int, default=21, help="idle: interleaved block pairs")
    p.add_argument("--block", type=int, default=20, help="idle: steps per block")
    p.add_argument("--repeat", type=int, default=15, help="tear: repetitions")
    p.add_argument("--plain", type=int, default=7, help="tear: plain steps per repetition")
    p.add_argument("--settle", type=int, default=400, help="tear: steps of sagging first")
    p.add_argument("--threads", type=int, default=None,
                   help="numba threads (default: the runner's choice for the mesh)")
    p.add_argument("--quick", action="store_true", help="fewer pairs and repetitions")
    args = p.parse_args(argv)
    if args.quick:
        args.pairs, args.block, args.repeat, args.settle = 7, 10, 3, 200
    print(f"{os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f}, "
          f"{os.getloadavg()[1]:.2f}, {os.getloadavg()[2]:.2f}")
    # the runner's thread count for this mesh (12 n² darts), as inside Runner.run
    with tempfile.TemporaryDirectory() as tmp, \
            run_threads(choose_threads(12 * args.n * args.n, args.threads)):
        shipped, bare = scene_files(Path(tmp))
        idle(shipped, bare, args.n, 150, args.pairs, args.block)
        tear(shipped, args.n, args.fraction, args.settle, args.repeat, args.plain)
    la = os.getloadavg()
    print(f"\nload average at the end {la[0]:.2f}, {la[1]:.2f}, {la[2]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
