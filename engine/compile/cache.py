"""The on-disk kernel cache: its folder, what may be loaded from it, and entries that cannot
be read.

Generated sources live in ``$GMRULES_CACHE`` (default ``~/.cache/gmrules/kernels``) and
numba keeps their machine code beside them, in ``__pycache__/<module>.<func>-<line>.py*.nbi``
(the index) and ``.nbc`` (the code).  A file cut short (a full disk, a killed process)
makes numba raise ``UnpicklingError`` or ``EOFError`` on every later load; :func:`compile_cached`
deletes such an entry, compiles again and records one line for the run's warnings
(:func:`take_repairs`).

Trust.  numba *unpickles* its cache files, and unpickling runs code, so nothing is loaded
from a place another user can write (the rules are in :mod:`gmrules.engine.compile.trust`):

* :func:`ensure_folder` creates the folder, its missing parents and ``__pycache__`` with
  mode 0700, then refuses (:class:`~gmrules.engine.errors.CacheError`, naming the path, what
  is wrong and what to do) a folder not owned by the user or writable by group or others,
  and a folder above it that someone else could use to replace it.  A refusal, not a run
  without the cache: a shared folder is a mistake to fix once (``chmod 700`` or another
  ``GMRULES_CACHE``), and the worker of a fused step needs the disk cache.
* :func:`compile_cached` checks the folder numba itself caches the function in (it differs
  from ``__pycache__`` when ``NUMBA_CACHE_DIR`` is set) and deletes, before numba reads them,
  the function's ``.nbi``/``.nbc`` files that are links, not the user's or writable by
  group or others (recorded, :func:`take_removals`); the files numba wrote are then made
  0600, so that a umask of 002 does not make the next run distrust them.

Audit of every load from disk (what protects it):

* generated ``gmk_*.py``: never imported through the path.
  :func:`~gmrules.engine.compile.backend_numba.load_source` validates the text in memory and
  executes the code compiled from exactly those bytes; the file is only numba's key (path and
  modification time).  The worker reads it once and checks the SHA-256 in its name before
  validating and executing that text.  Python writes and reads no ``.pyc`` for it.
* numba ``.nbi``/``.nbc`` of generated code: the trusted folder and the file checks above.
* the package's own ``@njit(cache=True)`` functions (``gmap/orbits.py``,
  ``rewrite/matcher.py``, ``physics/fused.py``): numba caches them in the package's
  ``__pycache__`` when it can write there, else in ``~/.cache/numba``.  Whoever can write the
  package's folder can edit its ``.py`` files too, so that adds no risk beyond the install
  itself; a ``NUMBA_CACHE_DIR`` is checked like the kernel cache
  (:func:`check_numba_cache_dir`, at every scene's set-up).
* the fused step's worker: started with ``python -P``, so a ``numpy.py`` in the run's
  working folder is never imported; its markers (``*.compiled.json``, JSON lists of types)
  and ``*.pid`` (an integer, used only for ``os.kill(pid, 0)``) only decide whether to
  compile here or wait: a forged one makes a run compile or wait, never load code.
* checkpoints: ``np.load(allow_pickle=False)`` and JSON metadata, every field checked
  (:mod:`gmrules.engine.run.checkpoint_check`): data only.
* ``.rules`` files: parsed by lark without its grammar cache (:mod:`gmrules.rules.parser`).
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from gmrules.engine.compile.trust import (
    ancestor_problem,
    ancestors,
    file_problem,
    folder_problem,
    make_private,
)
from gmrules.engine.errors import CacheError

__all__ = ["CORRUPT", "cache_folder", "check_folder", "check_numba_cache_dir",
           "compile_cached", "ensure_folder", "numba_folder", "take_removals", "take_repairs"]

CORRUPT = (pickle.UnpicklingError, EOFError)
"""What numba raises when an index or code file of its cache is cut short or garbled."""

_REPAIRED: list[str] = []
_REMOVED: list[str] = []
_HINT = "set GMRULES_CACHE to a folder you can write (or unset it for ~/.cache/gmrules)"


def cache_folder() -> Path:
    """Where generated kernels live: ``$GMRULES_CACHE`` or ``~/.cache/gmrules/kernels``."""
    env = os.environ.get("GMRULES_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "gmrules" / "kernels"


def _own_parents() -> list[Path]:
    """The folders above the cache that are gmrules's own (the default's ``gmrules``)."""
    return [] if os.environ.get("GMRULES_CACHE") else [cache_folder().parent]


def _make(folder: Path, what: str, hint: str) -> list[Path]:
    """:func:`make_private`, its failures as :class:`CacheError`."""
    try:
        made = make_private(folder)
        if not folder.is_dir():
            raise FileExistsError(folder)
    except (FileExistsError, NotADirectoryError):
        raise CacheError(f"{what} {folder}: not a folder (a file is in the way); {hint}",
                         str(folder)) from None
    except OSError as exc:
        raise CacheError(f"{what} {folder}: cannot create it ({exc.strerror}); {hint}",
                         str(folder)) from None
    return made


def _fix(path: Path, problem: str, env: str) -> str:
    if problem.startswith("writable"):
        return (f"run 'chmod 700 {path}' (and empty it if others may have written there), "
                f"or set {env} to a folder of your own")
    return f"set {env} to a folder of your own"


def check_folder(folder: Path, private: Iterable[Path], what: str = "kernel cache",
                 env: str = "GMRULES_CACHE") -> None:
    """Refuse ``folder`` unless it and ``private`` are the user's own and writable by nobody
    else, and no folder above them lets another user replace them.

    Raises:
        CacheError: naming the path, what is wrong and what to do.
    """
    if not hasattr(os, "getuid"):  # not POSIX: no owners to check
        return
    uid = os.getuid()
    strict = list(dict.fromkeys([folder, *private]))
    try:
        for path in strict:
            problem = folder_problem(path, uid)
            if problem is not None:
                raise CacheError(f"{what} {folder}: {path} is {problem}, so others could "
                                 f"plant code in it; {_fix(path, problem, env)}", str(path))
        for path in ancestors(folder, strict):
            problem = ancestor_problem(path, uid)
            if problem is not None:
                raise CacheError(f"{what} {folder}: the folder above it {path} is {problem}; "
                                 f"set {env} to a folder of your own", str(path))
    except OSError as exc:
        raise CacheError(f"{what} {folder}: cannot check it ({exc.strerror}); {_HINT}",
                         str(folder)) from None


def ensure_folder() -> Path:
    """:func:`cache_folder`, created if needed (again if it was deleted meanwhile) with
    mode 0700, ``__pycache__`` included, and checked (:func:`check_folder`).

    Raises:
        CacheError: the path (or a parent) is a file, the folder cannot be written, or
            another user could write into it.
    """
    folder = cache_folder()
    made = _make(folder, "kernel cache", _HINT)
    pycache = folder / "__pycache__"
    _make(pycache, "kernel cache", _HINT)
    check_folder(folder, [*made, *_own_parents(), pycache])
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CacheError(f"kernel cache {folder}: not writable; {_HINT}", str(folder))
    return folder


def check_numba_cache_dir() -> None:
    """Check ``$NUMBA_CACHE_DIR`` (where numba then caches every function, the package's
    own included) like the kernel cache, creating it with mode 0700 when missing.

    Raises:
        CacheError: another user could write into it.
    """
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        folder = Path(env)
        hint = "unset NUMBA_CACHE_DIR or set it to a folder of your own"
        made = _make(folder, "numba cache (NUMBA_CACHE_DIR)", hint)
        check_folder(folder, made, "numba cache (NUMBA_CACHE_DIR)", "NUMBA_CACHE_DIR")


def numba_folder(fn: Any, source: Path) -> Path:
    """The folder numba caches the dispatcher ``fn`` (generated from ``source``) in."""
    path = getattr(getattr(fn, "_cache", None), "cache_path", None)
    return Path(path) if path else source.parent / "__pycache__"


def _entries(folder: Path, source: Path, func: str) -> list[Path]:
    """numba's cache files of ``func`` in the module generated from ``source``."""
    return sorted(folder.glob(f"{source.stem}.{func}-*.nb[ic]"))


def _trusted_entries(fn: Any, source: Path, func: str) -> Path:
    """Check numba's folder for ``fn`` and delete the entries of ``func`` it must not
    load (recorded for :func:`take_removals`); returns the folder."""
    folder = numba_folder(fn, source)
    if folder != source.parent / "__pycache__":  # NUMBA_CACHE_DIR or a numba fallback
        made = _make(folder, "numba cache", "unset NUMBA_CACHE_DIR")
        check_folder(folder, [folder, *made], "numba cache", "NUMBA_CACHE_DIR")
    if not hasattr(os, "getuid"):
        return folder
    uid = os.getuid()
    for path in _entries(folder, source, func):
        problem = file_problem(path, uid)
        if problem is not None:
            _unlink(path)
            _REMOVED.append(f"{path} ({problem})")
    return folder


def _unlink(path: Path) -> bool:
    try:
        path.unlink()
    except FileNotFoundError:  # another run removed it first
        return False
    return True


def _private(paths: Sequence[Path]) -> None:
    """Make the cache files numba wrote readable by the user only (mode 0600)."""
    for path in paths:
        try:
            if os.lstat(path).st_mode & 0o077:
                os.chmod(path, 0o600, follow_symlinks=False)
        except (OSError, NotImplementedError):  # gone meanwhile, or no lchmod: checked later
            pass


def compile_cached(fn: Any, types: Sequence[Any], source: Path, func: str) -> None:
    """``fn.compile(types)`` for the numba dispatcher ``fn`` of ``func`` in ``source``,
    after deleting its cache entries that cannot be trusted; a cache entry numba cannot read
    is deleted, recorded (:func:`take_repairs`) and the function compiled afresh.

    Raises:
        CacheError: numba's folder for ``fn`` is not one to load code from.
    """
    folder = _trusted_entries(fn, source, func)
    try:
        fn.compile(tuple(types))
    except CORRUPT as exc:
        reason = f"{type(exc).__name__}: {exc}"
        removed = [p.name for p in _entries(folder, source, func) if _unlink(p)]
        _REPAIRED.append(f"{folder}: {', '.join(removed) or func} ({reason})")
        fn.compile(tuple(types))
    _private(_entries(folder, source, func))


def take_repairs() -> list[str]:
    """The corrupt cache entries deleted since the last call (and forget them)."""
    out = list(_REPAIRED)
    _REPAIRED.clear()
    return out


def take_removals() -> list[str]:
    """The untrusted cache files deleted since the last call, each with why (and forget
    them)."""
    out = list(_REMOVED)
    _REMOVED.clear()
    return out
