"""Stability maps: the observed outcome of each (parameters, integrator, dt) beside the
limit the runner predicts from its ω_max estimate (:mod:`gmrules.engine.run.stability`).

Each grid point runs ``steps`` steps at its dt.  It *diverges* when, within those steps,
the runner's guard stops it (NaN/Inf, or a 10⁶ kinetic-energy jump:
:mod:`gmrules.engine.run.guard`), or its kinetic energy passes :data:`ENERGY_BOUND` times
the energy the start of the run can supply (the guard's floor K0 + L Σ |F|: a stable run of
a scene whose forces do no more work than that stays below 1×).  The second catches the
instabilities that saturate: on the rope, RK4 just above its limit oscillates at tens of
m/s without ever reaching NaN or a 10⁶ jump.

The **observed critical dt** of a (parameters, integrator) pair is found by bisection:
between the largest grid dt that stays stable below the smallest grid dt that diverges,
the geometric midpoint is run and replaces the bound it falls on, until the bounds are
within ``rel`` of each other (1 %); the observed critical dt is the smallest dt found to
diverge within ``steps`` steps.  A pair whose grid never diverges (implicit Euler)
or never stays stable has no observed value.  The **predicted** dt is the
``dt_limit`` of the runner's estimate at step 0 (the same for every dt).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from gmrules.engine.study.axes import product
from gmrules.engine.study.point import Point, PointResult
from gmrules.engine.study.pool import Executor, run_points

__all__ = ["MapResult", "run_map"]

BISECT_REL = 0.01
"""Bisection stops when the bounds are within this relative distance."""

ENERGY_BOUND = 4.0
"""A map's run diverges when its kinetic energy passes this many times the guard's floor."""


@dataclass
class MapResult:
    """A stability map.

    Attributes:
        rows: one row per grid point (``stage = "grid"``) and per bisection run
            (``stage = "bisect"``).
        critical: one row per (parameters, integrator): ``predicted``, ``observed`` (s or
            None), ``ratio`` = observed / predicted, ``stable_below`` (the largest dt seen
            stable under the observed one) and ``note``.
    """

    rows: list[dict[str, Any]]
    critical: list[dict[str, Any]]

    def ratios(self) -> dict[str, dict[str, float]]:
        """Integrator -> ``min``, ``max`` of observed / predicted over the parameters."""
        out: dict[str, list[float]] = {}
        for c in self.critical:
            if c["ratio"] is not None:
                out.setdefault(c["integrator"], []).append(c["ratio"])
        return {k: {"min": min(v), "max": max(v)} for k, v in out.items()}


def _key(p: Point) -> tuple[Any, ...]:
    return (tuple(sorted(p.params.items())), p.integrator)


def run_map(scene_file: str, scene: str | None, integrators: list[str], dts: list[float],
            axes: dict[str, list[float]], steps: int, executor: Executor | None = None,
            progress: Callable[[int, int, dict[str, Any]], None] | None = None,
            rel: float = BISECT_REL, backend: str = "numba") -> MapResult:
    """Run the grid, then the bisections of every pair (one round of all pairs at a time,
    so that the executor runs them side by side)."""
    combos = product(axes)
    points = [Point(0, scene_file, scene, dict(c), integ, dt, steps, backend=backend,
                    tags={"stage": "grid"}, energy_bound=ENERGY_BOUND)
              for c in combos for integ in integrators for dt in sorted(dts)]
    points = [dataclasses.replace(p, index=k) for k, p in enumerate(points)]
    done: list[PointResult] = []
    for res in run_points(points, executor):
        done.append(res)
        if progress is not None:
            progress(len(done), len(points), res.row())
    bounds: dict[tuple[Any, ...], dict[str, Any]] = {}
    for res in done:
        b = bounds.setdefault(_key(res.point), {"point": res.point, "stable": [],
                                                "diverged": [], "predicted": None})
        _outcome(b, res)
        b["predicted"] = b["predicted"] or res.row()["dt_limit"]
    rows = [r.row() for r in sorted(done, key=lambda r: r.point.index)]
    rows += _bisect(bounds, rel, len(points), executor, progress)
    return MapResult(rows, [_critical(b) for b in bounds.values()])


def _outcome(b: dict[str, Any], res: PointResult) -> None:
    """File ``res``'s dt under stable or diverged (a failed run is neither)."""
    if res.status == "diverged":
        b["diverged"].append(res.point.dt)
    elif res.ok:
        b["stable"].append(res.point.dt)


def _bracket(b: dict[str, Any]) -> tuple[float, float] | None:
    if not b["diverged"]:
        return None
    hi = min(b["diverged"])
    below = [d for d in b["stable"] if d < hi]
    return (max(below), hi) if below else None


def _bisect(bounds: dict[tuple[Any, ...], dict[str, Any]], rel: float, start: int,
            executor: Executor | None,
            progress: Callable[[int, int, dict[str, Any]], None] | None = None
            ) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    index = start
    while True:
        todo = []
        for key, b in bounds.items():
            br = _bracket(b)
            if br is None or br[1] <= br[0] * (1.0 + rel):
                continue
            mid = math.sqrt(br[0] * br[1])
            todo.append(dataclasses.replace(b["point"], index=index, dt=mid,
                                            tags={"stage": "bisect", "key": str(key)}))
            index += 1
        if not todo:
            return rows
        by_key = {str(_key(p)): _key(p) for p in todo}
        for res in run_points(todo, executor):
            _outcome(bounds[by_key[str(_key(res.point))]], res)
            row = res.row()
            row.pop("key", None)
            rows.append(row)
            if progress is not None:  # the bisection's total is not known in advance
                progress(start + len(rows), index, row)


def _critical(b: dict[str, Any]) -> dict[str, Any]:
    p: Point = b["point"]
    predicted = b["predicted"]
    br = _bracket(b)
    observed = br[1] if br else None
    if observed is None:
        note = "never diverged on the grid" if not b["diverged"] else \
            "diverged at every dt of the grid"
    else:
        note = ""
    ratio = observed / predicted if observed is not None and predicted else None
    return {**p.params, "integrator": p.integrator, "predicted": predicted,
            "observed": observed, "ratio": ratio,
            "stable_below": br[0] if br else None, "note": note}
