"""Compiling a generated function in another process, so that a run goes on meanwhile.

numba compiles on the thread that asks, holding the GIL for seconds.  A fused step
(:mod:`gmrules.engine.compile.fused_step`) is compiled instead by ``python -m
gmrules.engine.compile.worker SOURCE FUNC TYPES``: the worker reads the generated file
once, checks its hash and validates its text, executes that text (:func:`_read_checked`),
compiles ``FUNC`` for the argument types described by the JSON text ``TYPES`` and lets
numba's on-disk cache (``cache=True``) keep the machine code; the run loads it from there
when the worker is done.  A marker file beside the source records the types compiled, so a
later run loads the function at once.

The worker runs at the lowest priority (niceness :data:`NICENESS`), so that it takes only
cycles nobody else wants, and it ends itself after :data:`MAX_SECONDS` (``SIGALRM``, armed
by :data:`BOOT` before anything is imported) whatever happens.  A run that ends first
leaves it to finish within that bound, so that the next run finds the function compiled:
no worker outlives its run by more than :data:`MAX_SECONDS`, and none runs above the
lowest priority once its run is over.

Argument types are described without pickles: ``["array", dtype, ndim]`` (C-contiguous,
writeable), ``["int"]``, ``["float"]`` or ``["bool"]``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np
from gmrules.engine.compile.trust import make_private

__all__ = ["BOOT", "MAX_SECONDS", "NICENESS", "BackgroundCompile", "compiled_before",
           "compiling_elsewhere", "describe", "main", "mark_compiled"]

NICENESS = 19
"""The worker's niceness: the lowest priority."""

MAX_SECONDS = 120
"""A worker ends itself this long after it started, done or not, s."""

BOOT = ("import runpy, signal, sys\n"
        "if hasattr(signal, 'alarm'):\n"
        "    signal.alarm(int(sys.argv[1]))\n"
        "del sys.argv[1]\n"
        "runpy.run_module('gmrules.engine.compile.worker', run_name='__main__', alter_sys=True)")
"""``python -c BOOT MAX_S SOURCE FUNC TYPES``: the alarm first, then :func:`main`."""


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


def _pid_file(source: Path, func: str) -> Path:
    return source.with_name(f"{source.stem}.{func}.pid")


def compiling_elsewhere(source: Path, func: str) -> bool:
    """Whether a live worker (another run's) is compiling ``func`` of ``source``: then a
    run waits for it instead of starting one more."""
    try:
        pid = int(_pid_file(source, func).read_text())
        os.kill(pid, 0)
    except (OSError, ValueError):
        return False
    return pid != os.getpid()


def compiled_before(source: Path, func: str, types: list[list[Any]]) -> bool:
    """Whether ``func`` of ``source`` was compiled for ``types`` (so numba's cache has it)."""
    try:
        return json.loads(_marker(source, func).read_text()) == types
    except (OSError, ValueError):
        return False


def mark_compiled(source: Path, func: str, types: list[list[Any]]) -> bool:
    """Record that ``func`` of ``source`` is compiled for ``types`` (atomic write); returns
    False when the marker cannot be written (the cache folder was deleted meanwhile): the
    next run then compiles again, nothing worse."""
    marker = _marker(source, func)
    tmp = marker.with_name(f".{marker.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(types))
        tmp.replace(marker)
    except OSError:
        return False
    return True


class BackgroundCompile:
    """A worker process compiling ``func`` of the generated file ``source``.

    Args:
        source: the generated file (see :func:`gmrules.engine.compile.backend_numba.source_path`).
        func: the function's name in it.
        types: :func:`describe` of its arguments.
        max_s: the worker ends itself after this many seconds (default
            :data:`MAX_SECONDS`).

    While the worker runs, the caller's parallel loops use one thread fewer (when there
    are several), so that none of their threads waits for a core the worker holds: a
    parallel loop is as slow as its slowest thread.

    Attributes:
        started: ``time.perf_counter()`` at the start.
        seconds: how long the worker took, once done.
    """

    def __init__(self, source: Path, func: str, types: list[list[Any]],
                 max_s: float | None = None) -> None:
        self.source, self.func, self.types = source, func, types
        self.log = source.with_name(f"{source.stem}.{func}.log")
        self.started = time.perf_counter()
        self.seconds: float | None = None
        make_private(self.log.parent)  # (the cache may have been removed: 0700 again)
        with self.log.open("w") as log:
            self._proc = subprocess.Popen(  # -P: no module from the working folder
                [sys.executable, "-P", "-c", BOOT, str(max(1, round(max_s or MAX_SECONDS))),
                 str(source), func, json.dumps(types)],
                stdin=subprocess.DEVNULL, stdout=log, stderr=log)
        _lower_priority(self._proc.pid)
        with contextlib.suppress(OSError):
            _pid_file(source, func).write_text(str(self._proc.pid))
        self._threads = numba.get_num_threads()
        numba.set_num_threads(max(1, self._threads - 1))

    @property
    def pid(self) -> int:
        """The worker's process id."""
        return self._proc.pid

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
        code = self._proc.returncode
        if code == -signal.SIGALRM:
            return f"the worker ran out of its time (see {self.log})"
        try:
            lines = [ln for ln in self.log.read_text().splitlines() if ln.strip()]
        except OSError:
            return (f"exit status {code}; its log {self.log} is gone (was the kernel cache "
                    "removed during the run?)")
        return lines[-1] if lines else f"exit status {code}"

    def stop(self) -> None:
        """End the worker now (if it still runs) and give the caller its threads back."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        self.done()

    def release(self) -> None:
        """Give the caller its threads back and let a running worker finish on its own: it
        fills the disk cache, so the next run of the scene is fused from the start."""
        if not self.done():
            numba.set_num_threads(self._threads)


def _lower_priority(pid: int) -> None:
    """Give process ``pid`` the lowest priority (where the platform lets us)."""
    with contextlib.suppress(AttributeError, OSError):  # not POSIX, or the process ended
        os.setpriority(os.PRIO_PROCESS, pid, NICENESS)


def _read_checked(path: Path) -> str | None:
    """The generated source in ``path``, read once, its hash checked against its name and
    its text validated; None (after saying why on stderr, the worker's log) otherwise."""
    from gmrules.engine.compile.backend_numba import source_digest, validate_source

    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        print(f"{path}: {why} (the kernel cache was removed during the run; the "
              "next run compiles again)", file=sys.stderr)
        return None
    if path.name != f"gmk_{source_digest(text)}.py":
        print(f"{path}: its text does not match the hash in its name (changed after it was "
              "written); not loaded", file=sys.stderr)
        return None
    try:
        validate_source(text)
    except AssertionError as exc:
        print(f"{path}: not generated code ({exc}); not loaded", file=sys.stderr)
        return None
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gmrules.engine.compile.worker SOURCE FUNC TYPES`` (started through
    :data:`BOOT`, which bounds its time).  The source is read once and checked
    (:func:`_read_checked`); the code run is compiled from those very bytes."""
    from gmrules.engine.compile.backend_numba import load_source
    from gmrules.engine.compile.cache import compile_cached, take_removals

    source, func, spec = argv if argv is not None else sys.argv[1:]
    path = Path(source)
    types = json.loads(spec)
    text = _read_checked(path)
    if text is None:
        return 1
    fn = load_source(text, func)
    compile_cached(fn, [numba.typeof(_example(t)) for t in types], path, func)
    for removed in take_removals():
        print(f"deleted an untrusted kernel cache file: {removed}", file=sys.stderr)
    mark_compiled(path, func, types)
    with contextlib.suppress(OSError):
        _pid_file(path, func).unlink()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
