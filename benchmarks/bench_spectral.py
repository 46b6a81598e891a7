"""Benchmark: the spectral built-ins on the numba back end (unrolled Jacobi sweeps,
``gmrules.rules.spectral``) against the numpy back end (LAPACK through ``np.linalg``).

One kernel per built-in (``eigvalsh``, ``eigh``, ``polar``) over the vertices of a grid,
each matrix random; the kernels run serially (one thread), as a small run's would.  Prints
the compile time of each numba kernel (a fresh cache folder) and the time per matrix of both
back ends, measured in the same run, and their ratio.

Run:  python benchmarks/bench_spectral.py [--side 300] [--repeats 5]

Not a test: pytest never collects it (it lives outside ``tests/``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from gmrules.engine.compile.threads import run_threads
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import setup_scene

TEXT = """gmap 2
embedding pos : vec3 on vertex
embedding m : mat3 on vertex = 0
embedding w : vec3 on vertex = 0
embedding V : mat3 on vertex = 0
embedding R : mat3 on vertex = 0
attribute spectrum(v: vertex) {{ v.w = eigvalsh(v.m) }}
attribute vectors(v: vertex) {{ v.V = eigh(v.m) }}
attribute rotation(v: vertex) {{ v.R = polar(v.m) }}
scene s {{ mesh grid({side}, {side}) }}
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["GMRULES_CACHE"] = str(Path(tmp) / "cache")
        path = Path(tmp) / "spectral.rules"
        path.write_text(TEXT.format(side=args.side))
        setup = setup_scene(path)
        n = setup.gmap.count_cells("vertex")
        a = np.random.default_rng(0).standard_normal((n, 3, 3))
        setup.gmap.set_values("m", a + a.transpose(0, 2, 1))
        print(f"{n} matrices, one thread, best of {args.repeats}")
        with run_threads(1):
            for rule in ("spectrum", "vectors", "rotation"):
                low = bridge.lower_item(setup.symbols.attributes[rule], setup.symbols)
                times = {}
                for backend in ("numba", "numpy"):
                    kernel = bridge.compile_item(low, backend)
                    t = time.perf_counter()
                    kernel.run(setup.gmap, setup.params)
                    first = time.perf_counter() - t
                    best = min(_timed(kernel, setup) for _ in range(args.repeats))
                    times[backend] = best
                    if backend == "numba":
                        print(f"{rule:9s} numba compile {first:.2f} s")
                print(f"{rule:9s} numba {times['numba'] / n * 1e9:7.0f} ns/matrix, numpy "
                      f"{times['numpy'] / n * 1e9:7.0f} ns/matrix, numpy/numba "
                      f"{times['numpy'] / times['numba']:.1f}")


def _timed(kernel: bridge.ItemKernel, setup) -> float:
    t = time.perf_counter()
    kernel.run(setup.gmap, setup.params)
    return time.perf_counter() - t


if __name__ == "__main__":
    main()
