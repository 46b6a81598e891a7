"""How many threads a run's numba loops use, and whether generated loops are parallel.

A parallel loop waits for its slowest thread: on a busy machine a small problem's step
goes from a fraction of a millisecond to tens of milliseconds when one of its threads waits
for a core (``benchmarks/bench_threads.py`` measures it).  So a run whose G-map has fewer
than :data:`PARALLEL_MIN_DARTS` darts runs on one thread, and its generated kernels and
fused steps are compiled as serial loops (which also compile several times faster than
parallel ones).  ``--threads N`` sets the count explicitly.

The choice is made once, when the run starts (a run whose topology grows keeps it).  A
kernel compiled outside a run follows numba's current thread count
(:func:`parallel_loops`).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import numba
from gmrules.engine.errors import ThreadsError

__all__ = ["PARALLEL_MIN_DARTS", "available_cores", "check_threads", "choose_threads",
           "parallel_loops", "run_threads"]

PARALLEL_MIN_DARTS = 50_000
"""Below this many darts a run is serial.

Chosen from ``benchmarks/bench_threads.py`` (Provot cloth, fused step, 2 cores, quiet and
with one competing process): at 38,000 darts two threads were no faster than one on a
quiet machine (0.285 against 0.288 ms), at 78,000 darts twice as fast (0.32 against
0.62 ms); whenever a core was taken, 10 to 110 times slower (78,000 darts: 48-70 ms
parallel, 0.67 ms serial).  So below 50,000 darts, where parallel loops gain nothing even
on free cores, runs are serial and never collapse; above, they are parallel as
hand-written numba would be (the 100x100 cloth of ``benchmarks/bench_cloth.py`` has 78,000
darts), and ``--threads 1`` keeps a run serial on a busy machine."""


def available_cores() -> int:
    """The cores this process may run on (its affinity mask; numba's own limit too)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, numba.config.NUMBA_NUM_THREADS))


def check_threads(n: int) -> int:
    """``n`` when 1 ≤ n ≤ :func:`available_cores`.

    Raises:
        ThreadsError: otherwise.
    """
    cores = available_cores()
    if not 1 <= n <= cores:
        raise ThreadsError(n, cores)
    return n


def choose_threads(darts: int, requested: int | None = None) -> int:
    """The thread count of a run on a G-map of ``darts`` darts: ``requested`` (checked),
    else 1 below :data:`PARALLEL_MIN_DARTS`, else every available core."""
    if requested is not None:
        return check_threads(requested)
    return 1 if darts < PARALLEL_MIN_DARTS else available_cores()


def parallel_loops() -> bool:
    """Whether a kernel compiled now gets parallel loops (numba uses several threads)."""
    return numba.get_num_threads() > 1


@contextmanager
def run_threads(n: int) -> Iterator[int]:
    """numba's thread count set to ``n`` inside the block, restored after it."""
    before = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield n
    finally:
        numba.set_num_threads(before)
