"""``gmrules run --integrator auto --tol TOL``: a short pilot bench picks the integrator and dt.

The pilot is kept short three ways: it runs only the first :data:`PILOT_FRACTION` of the
run's simulated time, but at least :data:`PILOT_MIN_STEPS` steps of its largest dt (an
instability needs steps to show; never more than the run itself); its dt grid
is :data:`PILOT_DTS` values, spaced by √2, from 0.9 × the largest explicit limit of the
integrators (the runner's ω_max estimate) down; and its reference is RK4 at the finest dt
/ :data:`PILOT_REFERENCE_DIVISOR` (not /64: RK4's error there is already 8⁴ ≈ 4000 times
below its own at the finest dt).  Since the pilot's horizon is shorter than the run's, the
choice must meet TOL × :data:`PILOT_SAFETY` on the pilot.  The cost is force evaluations
per simulated second (deterministic; see :data:`~gmrules.engine.study.metrics.COSTS`), the
error ``frames_max``.  A dt above its integrator's limit (the runner's estimate) is never
chosen, even when the pilot did not see it diverge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from gmrules.engine.errors import StudyError
from gmrules.engine.study.bench import BenchSpec, horizon, run_bench
from gmrules.engine.study.metrics import pick
from gmrules.engine.study.point import Point, run_point
from gmrules.engine.study.pool import Executor

__all__ = ["PILOT_INTEGRATORS", "Choice", "choose"]

PILOT_FRACTION = 0.1
PILOT_MIN_STEPS = 100
PILOT_DTS = 9
PILOT_REFERENCE_DIVISOR = 8
PILOT_SAFETY = 0.5
PILOT_FRAMES = 5
PILOT_INTEGRATORS = ("symplectic_euler", "verlet", "rk4", "implicit_euler")
"""The integrators the pilot tries (those of them that are registered)."""


@dataclass
class Choice:
    """The pilot's pick.

    Attributes:
        integrator: the integrator.
        dt: its time step, s (a dt of the pilot's grid).
        row: its pilot row (error, costs).
        rows: every pilot row.
    """

    integrator: str
    dt: float
    row: dict[str, Any]
    rows: list[dict[str, Any]]


def _largest_limit(scene_file: str, scene: str | None, params: dict[str, float],
                   integrators: list[str]) -> float:
    limits = []
    for name in integrators:
        res = run_point(Point(0, scene_file, scene, params, name, steps=0))
        lim = res.row()["dt_limit"]
        if isinstance(lim, float) and math.isfinite(lim) and lim > 0:
            limits.append(lim)
    if not limits:
        raise StudyError("--integrator auto needs a stability estimate of the scene, and "
                         "there is none", hint="name an integrator and a --dt")
    return max(limits)


def _within_limit(row: dict[str, Any]) -> bool:
    lim = row.get("dt_limit")
    return lim is None or row["dt"] <= lim


def choose(scene_file: str, scene: str | None, params: dict[str, float], tol: float,
           t_end: float | None = None, integrators: list[str] | None = None,
           executor: Executor | None = None) -> Choice:
    """Pick the integrator and dt of the scene for a position error ≤ ``tol`` (m).

    Args:
        params: ``-p`` values.
        t_end: the run's final time, s (None: the scene's run).

    Raises:
        StudyError: no pilot point meets the tolerance.
    """
    from gmrules.physics.integrators import INTEGRATORS

    if not (math.isfinite(tol) and tol > 0):
        raise StudyError(f"--tol must be > 0 m, got {tol}")
    names = [n for n in (integrators or PILOT_INTEGRATORS) if n in INTEGRATORS]
    total, _ = horizon(scene_file, scene, params, t_end)
    hi = 0.9 * _largest_limit(scene_file, scene, params, names)
    dts = [hi * 2.0 ** (-k / 2) for k in range(PILOT_DTS)]
    t_pilot = min(total, max(PILOT_FRACTION * total, PILOT_MIN_STEPS * hi))
    spec = BenchSpec(scene_file, scene, names, dts, {k: [v] for k, v in params.items()},
                     t_end=t_pilot, frames=PILOT_FRAMES,
                     reference_dt=min(dts) / PILOT_REFERENCE_DIVISOR)
    rows = run_bench(spec, executor).rows
    best = pick([r for r in rows if _within_limit(r)], tol * PILOT_SAFETY,
                "evals_per_sim_s", "frames_max")
    if best is None:
        finest = min((r["frames_max"] for r in rows if r["frames_max"] is not None),
                     default=math.nan)
        raise StudyError(f"no integrator reached --tol {tol:g} m on the pilot (its smallest "
                         f"error was {finest:.3g} m at dt = {min(dts):.3g} s)",
                         hint="loosen --tol, or name an integrator and a --dt")
    return Choice(best["integrator"], float(best["dt_asked"]), best, rows)

