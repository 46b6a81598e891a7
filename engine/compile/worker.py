"""Compiling a generated function in another process, so that a run goes on meanwhile.

numba compiles on the thread that asks, holding the GIL for seconds.  A fused step
(:mod:`gmrules.engine.compile.fused_step`) is compiled instead by ``python -m
gmrules.engine.compile.worker SOURCE FUNC TYPES``: the worker imports the generated file,
compiles ``FUNC`` for the argument types described by the JSON text ``TYPES`` and lets
numba's on-disk cache (``cache=True``) keep the machine code; the run loads it from there
when the worker is done.  A run that ends first leaves the worker to finish, so that the
next run finds the function compiled.  A marker file beside the source records the types
compiled, so a later run loads the function at once.

Argument types are described without pickles: ``["array", dtype, ndim]`` (C-contiguous,
writeable), ``["int"]``, ``["float"]`` or ``["bool"]``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np

__all__ = ["BackgroundCompile", "compiled_before", "describe", "main", "mark_compiled"]


def describe(args: Sequence[Any]) -> list[list[Any]]:
    """A JSON-able description of each argument's numba type."""
    out: list[list[Any]] = []
    for a in args:
        if isinstance(a, np.ndarray):
            if not (a.flags.c_contiguous and a.flags.writeable):
                raise ValueError("only C-contiguous, writeable arrays are described")
            out.append(["array", a.dtype.str, a.ndim])
        elif isinstance(a, bool | np.bool_):
            out.append(["bool"])
        elif isinstance(a, int | np.integer):
            out.append(["int"])
        elif isinstance(a, float | np.floating):
            out.append(["float"])
        else:
            raise ValueError(f"cannot describe an argument of type {type(a).__name__}")
    return out


def _example(desc: Sequence[Any]) -> Any:
    kind = desc[0]
    if kind == "array":
        return np.zeros((1,) * int(desc[2]), dtype=np.dtype(str(desc[1])))
    return {"int": 0, "float": 0.0, "bool": False}[kind]


def _marker(source: Path, func: str) -> Path:
    return source.with_name(f"{source.stem}.{func}.compiled.json")


def compiled_before(source: Path, func: str, types: list[list[Any]]) -> bool:
    """Whether ``func`` of ``source`` was compiled for ``types`` (so numba's cache has it)."""
    try:
        return json.loads(_marker(source, func).read_text()) == types
    except (OSError, ValueError):
        return False


def mark_compiled(source: Path, func: str, types: list[list[Any]]) -> None:
    """Record that ``func`` of ``source`` is compiled for ``types`` (atomic write)."""
    marker = _marker(source, func)
    tmp = marker.with_name(f".{marker.name}.{id(types)}.tmp")
    tmp.write_text(json.dumps(types))
    tmp.replace(marker)


class BackgroundCompile:
    """A worker process compiling ``func`` of the generated file ``source``.

    Args:
        source: the generated file (see :func:`gmrules.engine.compile.backend_numba.source_path`).
        func: the function's name in it.
        types: :func:`describe` of its arguments.

    While the worker runs, the caller's parallel loops use one thread fewer (when there
    are several), so that none of their threads waits for a core the worker holds: a
    parallel loop is as slow as its slowest thread.

    Attributes:
        started: ``time.perf_counter()`` at the start.
        seconds: how long the worker took, once done.
    """

    def __init__(self, source: Path, func: str, types: list[list[Any]]) -> None:
        self.source, self.func, self.types = source, func, types
        self.log = source.with_name(f"{source.stem}.{func}.log")
        self.started = time.perf_counter()
        self.seconds: float | None = None
        with self.log.open("w") as log:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "gmrules.engine.compile.worker", str(source), func,
                 json.dumps(types)], stdin=subprocess.DEVNULL, stdout=log, stderr=log)
        self._threads = numba.get_num_threads()
        numba.set_num_threads(max(1, self._threads - 1))

    def done(self) -> bool:
        """Whether the worker has finished (successfully or not)."""
        if self._proc.poll() is None:
            return False
        if self.seconds is None:
            self.seconds = time.perf_counter() - self.started
            numba.set_num_threads(self._threads)
        return True

    def ok(self) -> bool:
        """Whether it finished and compiled the function."""
        return self.done() and self._proc.returncode == 0

    def wait(self) -> bool:
        """Wait for the worker; returns :meth:`ok`."""
        self._proc.wait()
        return self.ok()

    def error(self) -> str:
        """The last line the worker printed (for a warning), or its exit status."""
        try:
            lines = [ln for ln in self.log.read_text().splitlines() if ln.strip()]
        except OSError:
            lines = []
        return lines[-1] if lines else f"exit status {self._proc.returncode}"

    def release(self) -> None:
        """Give the caller its threads back and let a running worker finish on its own: it
        fills the disk cache, so the next run of the scene is fused from the start."""
        if not self.done():
            numba.set_num_threads(self._threads)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gmrules.engine.compile.worker SOURCE FUNC TYPES``."""
    from gmrules.engine.compile.backend_numba import load_source
    from gmrules.engine.compile.cache import compile_cached

    source, func, spec = (argv if argv is not None else sys.argv[1:])
    path = Path(source)
    types = json.loads(spec)
    fn = load_source(path.read_text(), func)
    compile_cached(fn, [numba.typeof(_example(t)) for t in types], path, func)
    mark_compiled(path, func, types)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
