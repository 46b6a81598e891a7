"""The Sierpinski triangle of the AGTIVE 2007 tool contest, with the std ``sierpinski`` rule.

One triangle (a 2-G-map of 6 darts) is rewritten in batch, level after level: each free
triangle becomes its three corner triangles, new vertices at the midpoints.  Level k has 3^k
triangles and 6·3^k darts (level 12: 531 441 triangles, 3.2 M darts); the benchmark asserts
both at every level.

Reported per level: match time and apply time (medians over ``--repeats`` runs from the same
level below, for the levels up to ``--median-upto``; one run above), the darts created per
second, and the ratio to a reference measured in the same run: the same step written by hand
in numpy (topology and midpoints, no rule engine, no cell indexes).  Then the total wall time
from one triangle to the last level (target: under 2 s for level 12 on a 2-core machine) and
the fixed per-batch overhead: one ``apply_rule`` on a one-triangle mesh, one match (target:
under 1 ms).

Run:  python benchmarks/bench_sierpinski.py [--levels 12] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh import from_cells
from gmrules.engine.rewrite.apply import apply_rule, load_rules


def one_triangle() -> GMap:
    return from_cells(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.8, 0.0]]),
                      {"triangle": [[0, 1, 2]]})


def check_level(g: GMap, k: int) -> None:
    faces, darts = g.count_cells("face"), g.n_darts
    assert faces == 3 ** k, f"level {k}: {faces} triangles, expected {3 ** k}"
    assert darts == 6 * 3 ** k, f"level {k}: {darts} darts, expected {6 * 3 ** k}"


def reference_step(a0: np.ndarray, a1: np.ndarray, pos: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Sierpinski level by hand: per-dart arrays in, per-dart arrays out (α2 is free)."""
    n = a0.shape[0]
    e = np.arange(n)
    m0, m1 = e + n, e + 2 * n
    b0 = np.concatenate([m0, e, m1[a1]])
    b1 = np.concatenate([a1, m1, m0])
    mid = (pos + pos[a0]) / 2
    return b0, b1, np.concatenate([pos, mid, mid])


def time_reference(levels: int) -> list[float]:
    """Seconds per level of :func:`reference_step`."""
    g = one_triangle()
    d = g.darts()
    a0, a1 = g.alphas[0, d].astype(np.int64), g.alphas[1, d].astype(np.int64)
    pos = g.dart_values("pos", d)
    out = []
    for _ in range(levels):
        t = time.perf_counter()
        a0, a1, pos = reference_step(a0, a1, pos)
        out.append(time.perf_counter() - t)
    return out


def run(levels: int, repeats: int, median_upto: int) -> None:
    symbols = load_rules("std/topology2d")
    rule = symbols.rules["sierpinski"]
    warm = one_triangle()
    for _ in range(6):  # numba caches, the expression lowering, first-call costs
        apply_rule(warm, rule, symbols)

    ref = time_reference(levels)
    print(f"Sierpinski, {os.cpu_count()} CPUs; medians of {repeats} runs up to level "
          f"{median_upto}")
    print(f"{'level':>5} {'darts':>9} {'matches':>8} {'match ms':>9} {'apply ms':>9} "
          f"{'Mdarts/s':>9} {'ref ms':>8} {'x ref':>6}")
    g = one_triangle()
    for k in range(1, levels + 1):
        runs = repeats if k <= median_upto else 1
        match, apply_, report = [], [], None
        for _ in range(runs):
            h = g.copy()
            report = apply_rule(h, rule, symbols)
            match.append(report.match_ms)
            apply_.append(report.apply_ms)
        g = h
        check_level(g, k)
        m, a = statistics.median(match), statistics.median(apply_)
        rate = report.created / ((m + a) / 1e3) / 1e6
        print(f"{k:>5} {g.n_darts:>9} {report.applied:>8} {m:>9.2f} {a:>9.2f} {rate:>9.2f} "
              f"{ref[k - 1] * 1e3:>8.2f} {(m + a) / (ref[k - 1] * 1e3):>6.1f}")

    g = one_triangle()
    t = time.perf_counter()
    for _ in range(levels):
        apply_rule(g, rule, symbols)
    total = time.perf_counter() - t
    check_level(g, levels)
    print(f"total, one triangle to level {levels}: {total:.3f} s "
          f"({g.n_darts} darts; target for level 12: < 2 s)")

    tiny = [one_triangle() for _ in range(200)]
    times = []
    for h in tiny:
        t = time.perf_counter()
        apply_rule(h, rule, symbols)
        times.append(time.perf_counter() - t)
    print(f"fixed overhead, one batch of one match on one triangle: "
          f"{statistics.median(times) * 1e3:.3f} ms median (target: < 1 ms)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--median-upto", type=int, default=9,
                        help="take medians of --repeats runs up to this level")
    args = parser.parse_args()
    run(args.levels, args.repeats, args.median_upto)


if __name__ == "__main__":
    main()
