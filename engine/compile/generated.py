"""Generated code: the check that it is only generated code, and its execution.

This is the one module of gmrules that executes Python text, and the only text it executes
is what :func:`validate_source` accepted: code generated from the checked IR, with no user
identifier and no name outside an allow list (so a ``.rules`` file can never run Python).
:func:`execute` runs the code compiled from the validated string itself, never a file read
again, so a file swapped after the check cannot run.
"""

from __future__ import annotations

import io
import keyword
import re
import sys
import tokenize
import types
from pathlib import Path

__all__ = ["execute", "validate_source"]

_ALLOWED = frozenset({
    "math", "np", "numpy", "as", "njit", "prange", "numba", "kernel", "range", "float", "int",
    "abs",
    "import", "from", "def", "return", "for", "in", "if", "else", "and", "or", "not", "pass",
    "True", "False", "parallel", "fastmath", "cache", "error_model", "nogil", "shape", "sqrt",
    "exp", "log", "sin", "cos", "tan", "floor", "acos", "asin", "atan", "atan2", "inf", "nan",
    "n", "mask", "prm", "i", "j", "c", "q", "s", "s0", "s1",
    # a fused step (gmrules.engine.compile.fused_step) and the integrator rows it imports
    "step", "bad", "ke", "dt", "integ", "gmrules", "physics", "fused", "symplectic_euler_row",
    "explicit_euler_row",
    # a derivative kernel's blocks (gmrules.engine.compile.backend_derivative), of some rows
    "jac", "rows", "row",
})
_GENERATED = re.compile(
    r"(?:(?:t|c|v|h|ro|ri|o|k|kf|ks|u|w|a|b)[0-9]+|n|mask|prm|j|q|s|s0|s1)(?:_[0-9]+)?")


def validate_source(src: str) -> None:
    """Check that every identifier of generated source is a template word or a generated
    name (``t12``, ``v3``...), so no user text can have slipped in.

    Raises:
        AssertionError: on any other identifier or on a string literal outside the header.
    """
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.NAME:
            ok = tok.string in _ALLOWED or _GENERATED.fullmatch(tok.string)
            if not ok and not (keyword.iskeyword(tok.string) and tok.string in _ALLOWED):
                raise AssertionError(f"unexpected identifier {tok.string!r} in generated code")
        elif tok.type == tokenize.STRING and tok.string != '"numpy"':
            raise AssertionError("unexpected string literal in generated code")


def execute(src: str, path: Path, name: str) -> types.ModuleType:
    """The module ``name`` (registered in ``sys.modules``) made by running ``src`` after
    :func:`validate_source`; its code's file name is ``path`` (where numba's ``cache=True``
    keys its machine code: that file's path and modification time), but ``path`` is not
    read.

    Raises:
        AssertionError: ``src`` is not generated code.
    """
    validate_source(src)
    code = compile(src, str(path), "exec", dont_inherit=True)
    mod = types.ModuleType(name)
    mod.__file__ = str(path)
    sys.modules[name] = mod
    exec(code, mod.__dict__)  # the validated text itself, not the file
    return mod
