"""Init items after a rewrite: re-run on the dirty cells only vs a full recompute.

A triangle cloth (``grid:WxH`` cut into alternating triangles; 100 × 100 squares = 20 000
triangles, 10 201 vertices by default) with the derived init items of std/mass_spring and
std/mass2d (``edge_springs``, ``corner_mass``, ``lump_mass``) and one ``+=``-built value
(``corner_lump``: each corner's mass added into its vertex).  One batch of std
``triangle_1to3`` splits ``--fraction`` of the faces (1 % by default, spread over the
cloth).  Then, interleaved, ``--repeat`` times each:

- **touched cells**: :meth:`Plan.rerun_init` on the batch's touched cells (the rows that
  read a dart of a touched cell, accumulated targets reset and rebuilt from every
  contributing row; numpy back end on the selected rows);
- **changed reads**: the same with the event's :class:`~gmrules.engine.compile.dirty.Change`
  (what a run does: only the rows whose reads the batch's links and values may change,
  ``dirty.changed_rows``);
- **full**: every derived init item on every row (the accumulated target reset to its
  default first), with the plan's back end (numba by default).

All three leave the same values (asserted: exactly for the ``=`` items, to 1e-15 relative
for the sums, whose numba loop order may differ).  Reported: the medians and their ratios.

Run:  python benchmarks/bench_rerun.py [--size 100] [--fraction 0.01] [--repeat 15]
      [--backend numba|numpy] [--threads N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from gmrules.engine.compile.dirty import Change
from gmrules.engine.compile.threads import choose_threads, run_threads
from gmrules.engine.rewrite.apply import apply_rule
from gmrules.engine.run import RunOptions
from gmrules.engine.run.items import StepItems
from gmrules.engine.run.scene import setup_scene
from gmrules.engine.run.scheduler import event_change, valued_darts

SCENE = """gmap 2
use "std/mass_spring"
use "std/mass2d"
use "std/topology2d"
param density = 0.3
param dt = 1e-4
embedding amass : float on vertex = 0

attribute corner_lump(c: <a1>) {{ c.amass += c.cmass }}

scene cloth {{
    mesh grid({n}, {n}, size=(1, 1), tri="alternate")
    init {{ rest_state; edge_springs; corner_mass; lump_mass; corner_lump }}
    step {{
        force = vec3(gx, gy, gz) * mass
        spring
        integrate symplectic_euler
        apply triangle_1to3 once
    }}
    run 1 steps
}}
"""

CHECKED = ("k", "l0", "cmass", "mass", "amass")


def build(n: int, backend: str, folder: Path, threads: int | None) -> StepItems:
    """The cloth with its init items run once (numba kernels compiled for the run's
    thread count, as the runner does)."""
    path = folder / "cloth.rules"
    path.write_text(SCENE.format(n=n))
    items = StepItems(setup_scene(path), RunOptions(backend=backend))
    with run_threads(choose_threads(items.gmap.n_darts, threads)):
        for item in items.plan.init:
            assert item.kernel is not None
            item.kernel.run(items.gmap, items.params)
    return items


def split_faces(items: StepItems, fraction: float) -> tuple[dict, Change]:
    """Apply ``triangle_1to3`` at one dart of every 1/fraction-th face; returns the
    touched cells and the event's change (its links, the cells whose values it set)."""
    g = items.gmap
    faces = g.cell_index("face").reps
    at = faces[:: max(1, round(1 / fraction))].astype(np.int64)
    rule = items.setup.symbols.rules["triangle_1to3"]
    version = g.version
    rep = apply_rule(g, rule, items.setup.symbols, mode="at", at=at)
    assert rep.applied == at.size, (rep.applied, at.size)
    change = event_change(g, version, {n: valued_darts(g, n, c) for n, c in rep.valued.items()})
    assert change is not None
    return rep.touched, change


def full(items: StepItems) -> None:
    """Every derived init item on every row, accumulated targets from their default."""
    g, plan = items.gmap, items.plan
    emb = g.embedding("amass")
    emb.values[...] = emb.default
    for item in plan.init:
        if item.kernel is not None and plan.rerun_reason(item) is None:
            item.kernel.run(g, items.params)


def timed(fn) -> float:  # type: ignore[no-untyped-def]
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def run(n: int, fraction: float, repeat: int, backend: str, threads: int | None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        items = build(n, backend, Path(tmp), threads)
    with run_threads(choose_threads(items.gmap.n_darts, threads)) as used:
        measure(items, fraction, repeat, backend, used)


def measure(items: StepItems, fraction: float, repeat: int, backend: str, threads: int
            ) -> None:
    """Split the faces, check both ways agree, and print the interleaved medians."""
    g = items.gmap
    faces0 = g.count_cells("face")
    touched, change = split_faces(items, fraction)
    dirty = lambda: items.plan.rerun_init(g, items.params, touched)  # noqa: E731
    changed = lambda: items.plan.rerun_init(g, items.params, touched, change)  # noqa: E731
    rows = dirty()
    after = {k: g.values(k).copy() for k in CHECKED}
    rows_changed = changed()
    for k in CHECKED:
        np.testing.assert_allclose(g.values(k), after[k], rtol=1e-15, atol=0.0, err_msg=k)
    full(items)
    for k in CHECKED:
        np.testing.assert_allclose(g.values(k), after[k], rtol=1e-15, atol=0.0, err_msg=k)
    a: list[float] = []
    b: list[float] = []
    c: list[float] = []
    for _ in range(repeat):
        a.append(timed(dirty))
        c.append(timed(changed))
        b.append(timed(lambda: full(items)))
    ma, mb, mc = statistics.median(a), statistics.median(b), statistics.median(c)
    print(f"re-run after a rewrite, {os.cpu_count()} CPUs, {threads} thread(s), {backend} "
          f"back end for the full recompute; medians of {repeat} interleaved runs")
    print(f"cloth: {faces0} triangles -> {g.count_cells('face')}, "
          f"{g.count_cells('vertex')} vertices; touched: "
          + ", ".join(f"{len(v)} of {g.count_cells(o)} {o}" for o, v in touched.items()))
    print("rows re-run (touched cells): " + ", ".join(f"{k} {v}" for k, v in rows.items()))
    print("rows re-run (changed reads): "
          + ", ".join(f"{k} {v}" for k, v in rows_changed.items()))
    print(f"touched cells    : {1e3 * ma:8.2f} ms")
    print(f"changed reads    : {1e3 * mc:8.2f} ms")
    print(f"full recompute   : {1e3 * mb:8.2f} ms")
    print(f"full / touched   : {mb / ma:8.2f}")
    print(f"full / changed   : {mb / mc:8.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=100, help="squares per side")
    ap.add_argument("--fraction", type=float, default=0.01, help="faces split by the batch")
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--backend", default="numba", choices=("numba", "numpy"))
    ap.add_argument("--threads", type=int, default=None,
                    help="numba threads (default: the runner's choice for the mesh)")
    args = ap.parse_args()
    run(args.size, args.fraction, args.repeat, args.backend, args.threads)


if __name__ == "__main__":
    main()
