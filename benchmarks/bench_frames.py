"""Benchmark: writing one VTU frame with gmrules' writer (engine/mesh/vtu.py, zlib level 1)
against meshio's VTU writer (zlib level 6), on the same meshio mesh, interleaved.

For each size: a triangle cloth of n × n squares with moving positions and velocities (as a
simulation frame has), written ``--repeats`` times by each writer in turn; prints the median
time per frame of each, their ratio, and the file sizes.

Run:  python benchmarks/bench_frames.py [--sizes 24,100,316] [--repeats 30]

Not a test: pytest never collects it (it lives outside ``tests/``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

import meshio
import numpy as np
from gmrules.engine.mesh.generators import grid
from gmrules.engine.mesh.vtu import write_vtu
from gmrules.engine.mesh.write import to_meshio


def frame(n: int) -> meshio.Mesh:
    """A simulation-like frame: a sagging, vibrating cloth of n × n squares."""
    g = grid(n, n, tri="alternate")
    rng = np.random.default_rng(0)
    pos = g.values("pos").copy()
    pos[:, 2] = 0.1 * np.sin(3 * pos[:, 0]) * pos[:, 1] + 1e-4 * rng.normal(size=len(pos))
    g.set_values("pos", pos)
    g.add_embedding("vel", "vec3", g.orbit_type("vertex"))
    g.set_values("vel", rng.normal(size=(len(pos), 3)))
    return to_meshio(g)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="24,100,316")
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(dir=".") as folder:  # the disk frames go to
        run(folder, [int(n) for n in args.sizes.split(",")], args.repeats)


def run(folder: str, sizes: list[int], repeats: int) -> None:
    """Print one line per size (see the module docstring)."""
    print(f"{'n':>5} {'points':>8} {'gmrules ms':>11} {'meshio ms':>10} {'ratio':>6} "
          f"{'gmrules KiB':>12} {'meshio KiB':>11}")
    for n in sizes:
        mesh = frame(n)
        times: dict[str, list[float]] = {"ours": [], "meshio": []}
        for k in range(repeats):  # a new file each time, as a run's frames are
            ours = os.path.join(folder, f"a{n}_{k}.vtu")
            theirs = os.path.join(folder, f"b{n}_{k}.vtu")
            t0 = time.perf_counter()
            write_vtu(ours, mesh)
            t1 = time.perf_counter()
            meshio.vtu.write(theirs, mesh)
            t2 = time.perf_counter()
            times["ours"].append(t1 - t0)
            times["meshio"].append(t2 - t1)
        a, b = statistics.median(times["ours"]), statistics.median(times["meshio"])
        print(f"{n:>5} {len(mesh.points):>8} {a * 1e3:>11.3f} {b * 1e3:>10.3f} {a / b:>6.2f} "
              f"{os.path.getsize(ours) / 1024:>12.1f} {os.path.getsize(theirs) / 1024:>11.1f}")


if __name__ == "__main__":
    main()
