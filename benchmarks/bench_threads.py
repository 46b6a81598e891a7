"""Benchmark: step time against mesh size, serial against parallel loops, quiet and busy.

A parallel loop waits for its slowest thread, so on a machine whose cores are busy a small
problem runs far slower in parallel than serially.  This script runs the Provot cloth of
``bench_cloth.py`` (``n × n`` vertices, the step fused) through the runner's API at several
sizes, with ``threads=1`` (serial loops) and with every core (parallel loops), interleaved,
first as the machine is, then with one CPU-bound competing process running (as a compile
worker would be).  It prints the median step time of each, the darts and springs of each
size, the sizes at which parallel wins in each condition and the range of the ratio: what
:data:`gmrules.engine.compile.threads.PARALLEL_MIN_DARTS` is chosen from.

Run:  python benchmarks/bench_threads.py [--sizes 20,40,70,100,160,250] [--steps 60]
      [--repeats 3] [--quick]

Not a test: pytest never collects it (it lives outside ``tests/``).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from gmrules.engine.compile.threads import PARALLEL_MIN_DARTS, available_cores
from gmrules.engine.run import Runner, RunOptions

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cloth import _setup  # the same scene as bench_cloth

SPIN = "while True: pass"


@contextmanager
def competing(processes: int) -> Iterator[None]:
    """``processes`` CPU-bound Python processes running inside the block."""
    procs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(processes)]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
            p.wait()


def step_ms(folder: Path, n: int, threads: int, steps: int) -> tuple[float, int, int]:
    """Median step time (ms) of ``steps`` fused steps of the ``n × n`` cloth on ``threads``
    threads, with its darts and its rows of the stretch springs."""
    setup = _setup(folder, n)
    darts = setup.gmap.n_darts
    report = Runner(setup, RunOptions(steps=steps, fuse=True, threads=threads,
                                      out_dir=folder)).run()
    return statistics.median(report.step_ms[1:]), darts, report.rules["spring"].rows


def measure(sizes: list[int], steps: int, repeats: int, busy: bool
            ) -> dict[int, dict[str, float | int]]:
    """Per size: median step ms serial and parallel (repeats interleaved), darts, springs."""
    cores = available_cores()
    out: dict[int, dict[str, float | int]] = {}
    with tempfile.TemporaryDirectory() as tmp, competing(1 if busy else 0):
        folder = Path(tmp)
        for n in sizes:
            step_ms(folder, n, 1, 3)  # compile both variants before timing
            step_ms(folder, n, cores, 3)
            serial, parallel = [], []
            for _ in range(repeats):
                s, darts, springs = step_ms(folder, n, 1, steps)
                p, _, _ = step_ms(folder, n, cores, steps)
                serial.append(s)
                parallel.append(p)
            out[n] = {"darts": darts, "springs": springs, "serial": statistics.median(serial),
                      "parallel": statistics.median(parallel)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="20,40,70,100,160,250")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="two sizes, few steps")
    args = ap.parse_args(argv)
    sizes = [20, 70] if args.quick else [int(s) for s in args.sizes.split(",")]
    steps, repeats = (20, 1) if args.quick else (args.steps, args.repeats)
    cores = available_cores()
    if cores < 2:
        print("one core: there is no parallel variant to compare")
        return 0
    print(f"{cores} cores; median step ms of {steps} fused steps, median of {repeats} "
          f"interleaved runs; PARALLEL_MIN_DARTS = {PARALLEL_MIN_DARTS}")
    wins: dict[bool, dict[int, dict[str, float | int]]] = {}
    for busy in (False, True):
        label = "with a competing CPU-bound process" if busy else "as the machine is"
        print(f"\n{label}:\n  {'n':>5} {'darts':>9} {'springs':>9} {'serial':>9} "
              f"{'parallel':>9} {'par/ser':>8}")
        rows = measure(sizes, steps, repeats, busy)
        for n, r in rows.items():
            print(f"  {n:>5} {r['darts']:>9} {r['springs']:>9} {r['serial']:>9.3f} "
                  f"{r['parallel']:>9.3f} {r['parallel'] / r['serial']:>8.2f}")
        wins[busy] = rows
    for busy, rows in wins.items():
        faster = [int(r["darts"]) for r in rows.values() if r["parallel"] < r["serial"]]
        worst = max(r["parallel"] / r["serial"] for r in rows.values())
        best = min(r["parallel"] / r["serial"] for r in rows.values())
        print(f"{'busy' if busy else 'as is'}: parallel faster at {faster} darts; "
              f"parallel/serial from {best:.2f} to {worst:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
