"""The grid of a study: value lists and ranges from the command line.

A value list is ``a,b,c`` (numbers), a single number, or a log-spaced range ``lo:hi:n``
(``n`` values from ``lo`` to ``hi`` inclusive, equal ratios; ``lo`` and ``hi`` > 0).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence

import numpy as np
from gmrules.engine.errors import StudyError
from gmrules.physics.integrators import INTEGRATORS

__all__ = ["integrators_of", "parse_axes", "parse_values", "product"]

MAX_POINTS = 100_000
"""A grid with more points than this is refused (a typo in a range, most likely)."""


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise StudyError(f"{what}: '{text}' is not a number",
                         hint="write a list a,b,c or a range lo:hi:n, e.g. 1e-4:1e-2:8"
                         ) from None
    if not math.isfinite(value):
        raise StudyError(f"{what}: {text} is not finite")
    return value


def parse_values(text: str, what: str, positive: bool = False) -> list[float]:
    """The values of ``a,b,c``, ``x`` or ``lo:hi:n`` (log-spaced), in the order written.

    Raises:
        StudyError: a value that is not a number, a range whose ends are not > 0 or whose
            count is not an integer ≥ 1, ``lo > hi``, or (``positive``) a value ≤ 0.
    """
    text = text.strip()
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise StudyError(f"{what}: a range is lo:hi:n, got '{text}'",
                             hint="e.g. 1e-4:1e-2:8 (8 log-spaced values)")
        lo, hi = _number(parts[0], what), _number(parts[1], what)
        try:
            n = int(parts[2])
        except ValueError:
            n = 0
        if n < 1:
            raise StudyError(f"{what}: the count of '{text}' must be an integer >= 1")
        if not (lo > 0 and hi > 0):
            raise StudyError(f"{what}: a log-spaced range needs lo > 0 and hi > 0, got "
                             f"'{text}'", hint="use a list a,b,c for values <= 0")
        if lo > hi:
            raise StudyError(f"{what}: lo > hi in '{text}'", hint=f"write {parts[1]}:"
                             f"{parts[0]}:{parts[2]}")
        if n == 1 or lo == hi:
            return [lo] * (1 if lo == hi else n)
        return [float(v) for v in np.geomspace(lo, hi, n)]
    values = [_number(t, what) for t in text.split(",") if t.strip()]
    if not values:
        raise StudyError(f"{what}: no value given")
    if positive and any(v <= 0 for v in values):
        raise StudyError(f"{what}: values must be > 0, got '{text}'")
    return values


def parse_axes(items: Sequence[str]) -> dict[str, list[float]]:
    """``["k=1e2,1e3", "n=10"]`` -> ``{"k": [100.0, 1000.0], "n": [10.0]}``.

    Raises:
        StudyError: an item without ``=``, a name given twice, or bad values.
    """
    axes: dict[str, list[float]] = {}
    for item in items:
        name, eq, text = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise StudyError(f"-p expects name=values, got '{item}'",
                             hint="e.g. -p k=1e2,1e3 or -p ks=1e2:1e5:7")
        if name in axes:
            raise StudyError(f"-p {name} is given twice", hint="list its values once: "
                             f"-p {name}=a,b,c")
        axes[name] = parse_values(text, f"-p {name}")
    return axes


def integrators_of(text: str | Iterable[str]) -> list[str]:
    """The integrator names of ``a,b,c`` (or a list), checked against the registry.

    Raises:
        StudyError: an unknown name (the message lists the registered ones).
    """
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text)
             if n.strip()]
    if not names:
        raise StudyError("no integrator given")
    for name in names:
        if name not in INTEGRATORS:
            raise StudyError(f"unknown integrator '{name}'",
                             hint=f"built-in: {', '.join(sorted(INTEGRATORS))}")
    return list(dict.fromkeys(names))


def product(axes: dict[str, list[float]]) -> list[dict[str, float]]:
    """The Cartesian product of the axes, the last axis varying fastest.

    Raises:
        StudyError: more than :data:`MAX_POINTS` points.
    """
    count = math.prod(len(v) for v in axes.values())
    if count > MAX_POINTS:
        raise StudyError(f"the grid has {count} points, more than {MAX_POINTS}")
    names = list(axes)
    return [dict(zip(names, combo, strict=True)) for combo in
            itertools.product(*(axes[n] for n in names))]
