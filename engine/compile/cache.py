"""The on-disk kernel cache: its folder, and numba cache entries that cannot be read.

Generated sources live in ``$GMRULES_CACHE`` (default ``~/.cache/gmrules/kernels``) and
numba keeps their machine code beside them, in ``__pycache__/<module>.<func>-<line>.py*.nbi``
(the index) and ``.nbc`` (the code).  A file cut short (a full disk, a killed process)
makes numba raise ``UnpicklingError`` or ``EOFError`` on every later load; :func:`compile_cached`
deletes such an entry, compiles again and records one line for the run's warnings
(:func:`take_repairs`).
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gmrules.engine.errors import CacheError

__all__ = ["CORRUPT", "cache_folder", "compile_cached", "ensure_folder", "take_repairs"]

CORRUPT = (pickle.UnpicklingError, EOFError)
"""What numba raises when an index or code file of its cache is cut short or garbled."""

_REPAIRED: list[str] = []


def cache_folder() -> Path:
    """Where generated kernels live: ``$GMRULES_CACHE`` or ``~/.cache/gmrules/kernels``."""
    env = os.environ.get("GMRULES_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "gmrules" / "kernels"


def ensure_folder() -> Path:
    """:func:`cache_folder`, created if needed (again if it was deleted meanwhile).

    Raises:
        CacheError: the path (or a parent) is a file, or the folder cannot be written.
    """
    folder = cache_folder()
    hint = "set GMRULES_CACHE to a folder you can write (or unset it for ~/.cache/gmrules)"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise CacheError(f"kernel cache {folder}: not a folder (a file is in the way); "
                         f"{hint}", str(folder)) from None
    except OSError as exc:
        raise CacheError(f"kernel cache {folder}: cannot create it ({exc.strerror}); {hint}",
                         str(folder)) from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CacheError(f"kernel cache {folder}: not writable; {hint}", str(folder))
    return folder


def _entries(source: Path, func: str) -> list[Path]:
    """numba's cache files of ``func`` in the module generated from ``source``."""
    pycache = source.parent / "__pycache__"
    return sorted(pycache.glob(f"{source.stem}.{func}-*.nb[ic]"))


def compile_cached(fn: Any, types: Sequence[Any], source: Path, func: str) -> None:
    """``fn.compile(types)`` for the numba dispatcher ``fn`` of ``func`` in ``source``;
    a cache entry numba cannot read is deleted, recorded (:func:`take_repairs`) and the
    function compiled afresh."""
    try:
        fn.compile(tuple(types))
        return
    except CORRUPT as exc:
        reason = f"{type(exc).__name__}: {exc}"
    removed = []
    for path in _entries(source, func):
        try:
            path.unlink()
            removed.append(path.name)
        except FileNotFoundError:  # another run removed it first
            pass
    _REPAIRED.append(f"{source.parent / '__pycache__'}: {', '.join(removed) or func} "
                     f"({reason})")
    fn.compile(tuple(types))


def take_repairs() -> list[str]:
    """The corrupt cache entries deleted since the last call (and forget them)."""
    out = list(_REPAIRED)
    _REPAIRED.clear()
    return out
