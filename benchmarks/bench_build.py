"""Benchmark: building the 3-G-map of a ~100,000-tetrahedron box and its cell indexes.

Run: ``python benchmarks/bench_build.py [--spec box:40x25x20:tet5] [--repeat 5]``

Times (median of ``--repeat`` runs) are printed with ratios against meshio's own read of
the same ``.vtu`` file, measured in the same run.  Numba functions are compiled (or loaded
from their cache) before anything is timed.  Not a test: pytest does not collect this folder.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from collections.abc import Callable

import meshio
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.build import from_meshio
from gmrules.engine.mesh.generators import box_cells, from_spec
from gmrules.engine.mesh.write import to_meshio


def median_time(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeat`` runs."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def all_indexes(g: GMap) -> None:
    """Compute the vertex, edge, face and volume indexes from scratch."""
    g._indexes.clear()  # fresh each run: no cached index
    for name in ("vertex", "edge", "face", "volume"):
        g.cell_index(name)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print darts, medians and ratios."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="box:40x25x20:tet5", help="generator spec (tets)")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    from_spec("box:2x2x2:tet5").cell_index("edge")  # compile / load numba kernels
    g = from_spec(args.spec)
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "box.vtu")
        points, cells = box_cells(*[int(x) for x in args.spec.split(":")[1].split("x")],
                                  kind="tet", tets_per_hex=5 if args.spec.endswith("tet5") else 6)
        meshio.write(path, meshio.Mesh(points, list(cells.items())))
        mesh = meshio.read(path)
        t_read = median_time(lambda: meshio.read(path), args.repeat)
    t_build = median_time(lambda: from_meshio(mesh), args.repeat)
    t_index = median_time(lambda: all_indexes(g), args.repeat)
    t_write = median_time(lambda: to_meshio(g), args.repeat)
    n_tets = sum(len(c.data) for c in mesh.cells)
    print(f"mesh: {args.spec}: {n_tets} tetrahedra, {len(mesh.points)} points, "
          f"{g.n_darts} darts; median of {args.repeat}")
    print(f"meshio.read (.vtu)        {t_read:8.3f} s   1.00 x")
    print(f"from_meshio (3-G-map)     {t_build:8.3f} s  {t_build / t_read:5.2f} x  (target < 2 s)")
    print(f"4 cell indexes            {t_index:8.3f} s  {t_index / t_read:5.2f} x  (target < 1 s)")
    print(f"to_meshio (G-map -> mesh) {t_write:8.3f} s  {t_write / t_read:5.2f} x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
