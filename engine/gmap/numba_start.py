"""numba's start, without the BLAS probe that imports scipy.linalg.

The first numba function that a process compiles or loads from the cache initialises numba's
CPU target, which imports ``numba.np.arraymath``; that module checks at import that a BLAS
exists for ``np.dot`` by importing ``scipy.linalg.cython_blas``, i.e. all of
``scipy.linalg`` (0.1 s on an idle 2-core machine, 0.25 s under load: a sixth of the main
job's warm start).  gmrules' kernels are scalar code and never call BLAS.

:func:`start` imports ``numba.np.arraymath`` while ``scipy.linalg`` is marked as not
importable, so the probe finds no BLAS and numba's one use of that answer (``np.correlate``
and ``np.convolve`` of floats use a plain loop instead of ``np.dot``) changes; the mark is
removed at once, so ``np.dot`` and ``np.linalg`` in numba code, and ``scipy.linalg`` itself,
import and work as usual when first used.  Nothing happens when ``scipy.linalg`` or numba's
CPU target is already loaded.
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["start"]

_ARRAYMATH = "numba.np.arraymath"
_LINALG = "scipy.linalg"


def start() -> None:
    """Import numba's array maths without importing scipy.linalg (see the module docstring)."""
    if _ARRAYMATH in sys.modules or _LINALG in sys.modules:
        return
    sys.modules[_LINALG] = None  # type: ignore[assignment]  # "import scipy.linalg" fails
    try:
        importlib.import_module(_ARRAYMATH)
    finally:
        if sys.modules.get(_LINALG, 0) is None:
            del sys.modules[_LINALG]
