"""The whole copy of the last good state: ``GMap.copy(live=True)`` against the tight copy.

A step that may rewrite the topology keeps, after each topology change, a whole copy of
the G-map as its last good state (``engine/run/last_good.py``).  That copy was
``copy(tight=True)`` (every dart below the high-water mark, dead ones included, the cell
indexes dropped); it is now ``copy(live=True)`` (the live darts only, renumbered, the
embeddings' cell indexes carried across).  :func:`tight_copy` below is the former, as it was
(commit e188051), so that both are timed in the same run.  Three G-maps:

a. **torn cloth** (no dead dart: the live copy must cost what the tight one does):
   ``examples/tearing_cloth.rules`` at ``-p n=100`` (120 000 darts) and ``-p
   tear_strain=0.02``, run by the :class:`Runner` until ``unsew_faces`` has torn (the
   runner's G-map after its last step, every embedding and index as the run left them);
b. **cloth, a third of its triangles removed**: the same cloth before its run, 6 667 of its
   20 000 triangles removed (whole faces, drawn at random, seed 0): 40 000 dead darts;
c. **cut plate by removal**: ``examples/cut_plate.rules`` with its header's removal variant
   (``cut_touch; apply { cut_free; cut_remove }``), run ``--plate-steps`` steps (the blade's
   edge then at 0.05 - 0.4 ms × steps m): the tets it touched are removed.

For each: ``--pairs`` pairs of blocks of ``--block`` copies, tight then live or live then
tight (alternating), the ratio live / tight per pair, median [min, max]; each copy's time
is its block's mean.  Then, once per pair, what writing a frame of each copy first asks for
that the tight copy dropped: the vertex and top cell counts (cell indexes), timed on a
fresh copy of each.

Run:  python benchmarks/bench_last_good.py [--pairs 21] [--block 20] [--plate-steps 100]

Not a test: pytest never collects it (it lives outside ``tests/``).

Output, ``python benchmarks/bench_last_good.py`` on commit f51c242, 2026-12-15 18:20 UTC,
2-core machine shared with other users' test suites (load average 2.3-2.6: the medians of
the ratios count, not the extremes)::

    a. torn cloth (n = 100): 120000 darts, 0 dead, 15 embeddings, 8.1 MiB
       tight copy 0.407 ms [0.398, 1.007]; live copy 0.427 ms [0.421, 0.951]
       live / tight: 1.052× [0.672, 1.439]
       a frame's cell counts: tight 1.994 ms [1.903, 6.105], live 0.006 ms [0.005, 0.010]
    b. cloth, a third of its triangles removed: 120000 darts, 40002 dead, 14 embeddings, 7.6 MiB
       tight copy 0.387 ms [0.379, 0.392]; live copy 1.476 ms [1.456, 1.564]
       live / tight: 3.812× [3.742, 4.075]
       a frame's cell counts: tight 2.109 ms [2.024, 2.229], live 0.007 ms [0.006, 0.012]
    c. cut plate by removal, 100 steps: 57600 darts, 2160 dead, 17 embeddings, 2.6 MiB
       tight copy 0.098 ms [0.093, 0.104]; live copy 0.802 ms [0.792, 0.856]
       live / tight: 8.283× [7.622, 9.075]
       a frame's cell counts: tight 1.464 ms [1.398, 1.577], live 0.005 ms [0.004, 0.006]

Two runs of the same copy code before (commit 31b7fb2, 18:07 UTC at load 2.8-3.3 and 18:08
at 4.0): a. 1.052× [1.014, 2.144] and 1.021× [0.528, 2.045]; b. 3.678× and 3.932×; c.
10.974× and 9.880×.  Without dead darts the live copy is the tight copy plus a count of the
live darts (9 µs, ``timeit``) and the cell indexes kept (about 9 µs of Python): 2-5 % of a
0.41 ms copy, a constant 18 µs; the spread of one run's pairs is wider (101 interleaved
pairs of 20 copies: median 1.037×, quartiles 0.848-1.168).  With dead darts it gathers: the
alphas of the live darts and their new numbers (0.17 + 0.31 ms on the plate's 4 × 55 440,
the second an int32 -> intp gather of a 3-G-map's scattered α3 links), and each labels array
once (0.03 ms per orbit type), where the tight copy only copies memory; a numba pass fusing
the two alpha gathers measured 0.13 ms on the plate instead of 0.44, not taken (0.3 ms once
per topology change).  In exchange the copy holds no dead darts and keeps the embeddings'
cell indexes, so the last good frame's vertex and top cell counts cost nothing (1.4-2 ms on
the tight copy, which computed them again).
"""

from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.embedding import Embedding
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.scene import setup_scene

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TOP = {2: "face", 3: "volume"}


def tight_copy(g: GMap) -> GMap:
    """``GMap.copy(tight=True)`` as it was before ``copy(live=True)`` replaced it: the darts
    below the high-water mark, dead ones included; the cell indexes dropped (built again
    when asked for); the embeddings' labels shared."""
    n = max(g.size, 1)
    c = GMap.__new__(GMap)
    c.dim = g.dim
    c._alpha = g._alpha[:, :n].copy()
    c._alive = g._alive[:n].copy()
    c._size = g._size
    c.version = g.version
    c._indexes = {}
    c._changes = dict(g._changes)
    c.memory_budget = g.memory_budget
    c.embeddings = {
        k: Embedding(e.name, e.type, e.orbit, e.default, e.values.copy(), e.labels, e.version)
        for k, e in g.embeddings.items()
    }
    return c


def live_copy(g: GMap) -> GMap:
    return g.copy(live=True)


def torn_cloth() -> GMap:
    """The tearing cloth at n = 100 after its first tears (see the module's docstring)."""
    scene = setup_scene(EXAMPLES / "tearing_cloth.rules",
                        overrides={"n": 100.0, "tear_strain": 0.02})
    with tempfile.TemporaryDirectory() as out:
        runner = Runner(scene, RunOptions(steps=60, fuse=False, out_dir=Path(out)))
        runner.run()
    assert runner.report.rules["unsew_faces"].applied > 0, "nothing tore"
    return runner.gmap


def holed_cloth(fraction: float = 1 / 3) -> GMap:
    """The n = 100 cloth before its run, ``fraction`` of its triangles removed."""
    g = setup_scene(EXAMPLES / "tearing_cloth.rules", overrides={"n": 100.0}).gmap
    reps = g.one_dart_per_cell("face")
    rng = np.random.default_rng(0)
    gone = rng.choice(reps.size, size=round(fraction * reps.size), replace=False)
    g.remove_darts(g.darts_of_orbit(reps[gone], "face"))
    for name in g.embeddings:  # as a rewrite leaves them: at the new topology
        g.values(name)
    return g


def cut_plate(steps: int) -> GMap:
    """The cut plate's removal variant after ``steps`` steps."""
    text = (EXAMPLES / "cut_plate.rules").read_text()
    text, n = re.subn(r"snap_check\n\s*apply \{[^}]*\}",
                      "cut_touch\n        apply { cut_free; cut_remove }", text)
    assert n == 1, "the cut plate's step changed: update the removal variant"
    with tempfile.TemporaryDirectory() as out:
        path = Path(out) / "cut_plate.rules"
        path.write_text(text)
        runner = Runner(setup_scene(path), RunOptions(steps=steps, fuse=False,
                                                      out_dir=Path(out)))
        runner.run()
    assert runner.report.rules["cut_remove"].applied > 0, "nothing removed"
    return runner.gmap


def block(copy: Callable[[GMap], GMap], g: GMap, n: int) -> float:
    """Mean seconds of one ``copy(g)`` over ``n`` calls."""
    t0 = time.perf_counter()
    for _ in range(n):
        copy(g)
    return (time.perf_counter() - t0) / n


def first_frame_asks(copy: Callable[[GMap], GMap], g: GMap) -> float:
    """Seconds of the vertex and top cell counts on a fresh copy (a frame's first needs)."""
    c = copy(g)
    t0 = time.perf_counter()
    c.count_cells("vertex")
    c.count_cells(TOP[c.dim])
    return time.perf_counter() - t0


def med(xs: list[float], scale: float = 1.0, unit: str = "×") -> str:
    return (f"{scale * statistics.median(xs):.3f}{unit} "
            f"[{scale * min(xs):.3f}, {scale * max(xs):.3f}]")


def compare(name: str, g: GMap, pairs: int, n: int) -> None:
    """Interleaved blocks of both copies of ``g``; prints the medians and ratios."""
    want = g.copy()
    want.compact()
    np.testing.assert_array_equal(live_copy(g).alphas, want.alphas)
    block(tight_copy, g, n), block(live_copy, g, n)  # warm-up
    tight, live, asks_t, asks_l = [], [], [], []
    for k in range(pairs):
        order = [(tight_copy, tight), (live_copy, live)]
        for copy, out in order if k % 2 == 0 else order[::-1]:
            out.append(block(copy, g, n))
        asks_t.append(first_frame_asks(tight_copy, g))
        asks_l.append(first_frame_asks(live_copy, g))
    ratios = [b / a for a, b in zip(tight, live, strict=True)]
    mb = g.nbytes / 2**20
    print(f"{name}: {g.size} darts, {g.size - g.n_darts} dead, {len(g.embeddings)} "
          f"embeddings, {mb:.1f} MiB")
    print(f"   tight copy {med(tight, 1e3, ' ms')}; live copy {med(live, 1e3, ' ms')}")
    print(f"   live / tight: {med(ratios)}")
    print(f"   a frame's cell counts: tight {med(asks_t, 1e3, ' ms')}, "
          f"live {med(asks_l, 1e3, ' ms')}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", type=int, default=21)
    ap.add_argument("--block", type=int, default=20)
    ap.add_argument("--plate-steps", type=int, default=100)
    args = ap.parse_args()
    compare("a. torn cloth (n = 100)", torn_cloth(), args.pairs, args.block)
    compare("b. cloth, a third of its triangles removed", holed_cloth(), args.pairs,
            args.block)
    compare(f"c. cut plate by removal, {args.plate_steps} steps", cut_plate(args.plate_steps),
            args.pairs, args.block)


if __name__ == "__main__":
    main()
