"""Running many points: in this process, in a process pool, or on a Dask cluster.

:func:`run_points` takes the points and an :class:`Executor` description and yields each
:class:`~gmrules.engine.study.point.PointResult` as it finishes (so a caller can show
progress and save each one).  Before the points start, the scene's kernels are compiled
into the cache once (what ``gmrules compile`` does), so workers load them instead of each
compiling its own; on a Dask cluster this runs once on every worker (their hosts may not
share a cache).

Threads: a point runs ``cores // workers`` numba threads at most (one below the
parallel threshold, see :mod:`gmrules.engine.compile.threads`), so the workers of one host
never ask for more threads than it has cores.  On a Dask cluster the count is taken on the
worker, from its host's cores and the threads of every worker the scheduler lists on that
host.
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from gmrules.engine.errors import StudyError
from gmrules.engine.study.point import Point, PointResult, run_point

__all__ = ["Executor", "compile_scene", "run_points"]

DASK_TIMEOUT_S = 5
"""Seconds to wait for a Dask scheduler to answer."""


@dataclass(frozen=True)
class Executor:
    """Where points run.

    Attributes:
        workers: processes (1: this process); None: every available core.
        dask: None (local), ``"local"`` (a ``LocalCluster`` of ``workers`` processes on
            127.0.0.1) or a scheduler address such as ``tcp://host:8786``.
    """

    workers: int | None = None
    dask: str | None = None


def compile_scene(point: Point) -> float:
    """Compile the kernels and the fused step of ``point``'s scene into the cache (one
    step, outputs in a temporary folder); returns the compile time, s (0 when the point
    cannot even be set up: its own run will report why)."""
    with tempfile.TemporaryDirectory(prefix="gmrules-compile-") as tmp:
        res = run_point(dataclasses.replace(point, steps=1, out_dir=tmp, samples=0))
    return float((res.report or {}).get("compile_s") or 0.0)


def _compile_all(points: Sequence[Point], run: Any = compile_scene) -> None:
    """Compile (or load and call once) per distinct (integrator, backend, thread setting,
    scene) of the points."""
    seen: set[tuple[Any, ...]] = set()
    for p in points:
        key = (p.integrator, p.backend, p.threads, p.scene_file, p.scene)
        if key not in seen:
            seen.add(key)
            run(p)


def run_points(points: Sequence[Point], executor: Executor | None = None
               ) -> Iterator[PointResult]:
    """Run ``points``; yields each result as it finishes (in no fixed order).

    Raises:
        StudyError: ``--dask`` without dask installed, or a scheduler that cannot be
            reached.
    """
    from gmrules.engine.compile.threads import available_cores

    executor = executor or Executor()
    if not points:
        return
    cores = available_cores()
    workers = executor.workers or cores
    if executor.dask is not None:
        yield from _dask(points, executor.dask, workers)
        return
    workers = min(workers, len(points))
    cap = max(1, cores // workers)
    points = [dataclasses.replace(p, thread_cap=cap) for p in points]
    _compile_all(points)
    if workers <= 1:
        for p in points:
            yield run_point(p)
        return
    yield from _pool(points, workers)


def _pool(points: Sequence[Point], workers: int) -> Iterator[PointResult]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: numba's threading layer must not be inherited by fork from a parent that used it
    context = multiprocessing.get_context("spawn")
    # each worker first runs one step of each kind of point: it loads the cached kernels
    # and makes their first calls there, not in the first point it times
    with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                             initializer=_compile_all, initargs=(list(points),)) as pool:
        futures = [pool.submit(run_point, p) for p in points]
        for fut in as_completed(futures):
            yield fut.result()


def _client(address: str, workers: int) -> Any:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise StudyError("--dask needs dask.distributed, which is not installed",
                         hint="pip install 'gmrules[dask]'") from None
    if address == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        return Client(cluster)
    try:
        return Client(address, timeout=DASK_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise StudyError(f"--dask {address}: cannot reach a Dask scheduler there ({exc})",
                         hint="start one with 'dask scheduler' and 'dask worker ADDRESS', "
                              "or use --dask local") from None


def host_threads(info: dict[str, Any]) -> dict[str, int]:
    """Host -> the worker threads the scheduler lists on it (``Client.scheduler_info()``)."""
    from urllib.parse import urlparse

    out: dict[str, int] = {}
    for address, worker in info.get("workers", {}).items():
        host = urlparse(address).hostname or address
        out[host] = out.get(host, 0) + int(worker.get("nthreads", 1))
    return out


def _on_worker(point: Point, hosts: dict[str, int]) -> PointResult:
    """A point on a Dask worker, with its host's share of the cores."""
    from urllib.parse import urlparse

    from dask.distributed import get_worker
    from gmrules.engine.compile.threads import available_cores

    host = urlparse(get_worker().address).hostname or ""
    cap = max(1, available_cores() // max(1, hosts.get(host, 1)))
    return run_point(dataclasses.replace(point, thread_cap=cap))




def _dask(points: Sequence[Point], address: str, workers: int) -> Iterator[PointResult]:
    from dask.distributed import as_completed

    _compile_all(points)  # this host's cache first (a LocalCluster's workers share it)
    client = _client(address, workers)
    cluster = client.cluster if address == "local" else None
    try:
        hosts = host_threads(client.scheduler_info())
        client.run(_compile_all, list(points))  # each worker's cache, and first calls
        futures = [client.submit(_on_worker, p, hosts, pure=False) for p in points]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
