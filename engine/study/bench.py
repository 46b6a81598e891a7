"""``gmrules bench``: work–precision tables of a scene (SciML's ``WorkPrecisionSet``).

Every combination of the ``-p`` axes, integrator and time step is run to the same final
time T (``t_end``, default: the scene's ``run N steps`` × its ``param dt``) with ``frames``
evenly spaced samples of the positions.  Each point's step count is a multiple of
``frames`` (:func:`~gmrules.engine.study.reference.steps_for`), so its dt is
``T / steps``, at most the dt asked for (the table has both, ``dt`` and ``dt_asked``).
Each combination of the axes has its reference (:mod:`~gmrules.engine.study.reference`),
sampled at the same times; the errors and costs are :mod:`~gmrules.engine.study.metrics`'s.
A point that diverges is a row (``status = diverged``, the step), never the end.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from gmrules.engine.errors import StudyError
from gmrules.engine.study.axes import product
from gmrules.engine.study.metrics import COSTS, errors, pareto
from gmrules.engine.study.point import Point, PointResult, run_point
from gmrules.engine.study.pool import Executor, run_points
from gmrules.engine.study.reference import match_vertices, reference_dt, steps_for

__all__ = ["BenchResult", "BenchSpec", "horizon", "run_bench"]


@dataclass
class BenchSpec:
    """What to bench.

    Attributes:
        scene_file, scene: the scene.
        integrators: registered integrator names.
        dts: time steps asked for, s.
        axes: ``-p`` name -> values (resolution, stiffness, ...).
        t_end: final time, s (None: the scene's run).
        frames: position samples per run (the last at ``t_end``).
        reference: ``"auto"`` or a ``.rules`` file.
        reference_params: ``-p`` values of the reference only (e.g. a finer mesh).
        reference_dt: the reference's dt, s (None: see :mod:`~.reference`).
        backend, threads: as for ``gmrules run``.
    """

    scene_file: str
    scene: str | None = None
    integrators: list[str] = field(default_factory=lambda: ["symplectic_euler"])
    dts: list[float] = field(default_factory=list)
    axes: dict[str, list[float]] = field(default_factory=dict)
    t_end: float | None = None
    frames: int = 10
    reference: str = "auto"
    reference_params: dict[str, float] = field(default_factory=dict)
    reference_dt: float | None = None
    backend: str = "numba"
    threads: int | None = None


@dataclass
class BenchResult:
    """A finished bench.

    Attributes:
        rows: one row per point (settings, status, errors, costs).
        references: the reference runs' rows, one per combination of the axes.
        t_end: the final time, s.
    """

    rows: list[dict[str, Any]]
    references: list[dict[str, Any]]
    t_end: float

    def front(self, cost: str, error: str) -> list[dict[str, Any]]:
        """The Pareto front of each combination of the axes, concatenated."""
        out: list[dict[str, Any]] = []
        for combo in dict.fromkeys(r["combo"] for r in self.rows):
            out += pareto([r for r in self.rows if r["combo"] == combo], cost, error)
        return out


def horizon(scene_file: str, scene: str | None, params: dict[str, float],
            t_end: float | None) -> tuple[float, float]:
    """(T, the scene's dt), s.

    Raises:
        StudyError: no ``t_end``, and the scene has no ``run N steps`` or no ``param dt``.
    """
    from gmrules.engine.run.scene import setup_scene

    setup = setup_scene(scene_file, scene, params)
    dt = setup.params.get("dt")
    if t_end is not None:
        if not (math.isfinite(t_end) and t_end > 0):
            raise StudyError(f"--t-end must be > 0 s, got {t_end}")
        return t_end, dt if dt else math.nan
    if setup.run is None or not dt:
        raise StudyError(f"scene {setup.name} has no 'run N steps' and 'param dt' to take "
                         "the final time from", hint="give --t-end SECONDS")
    return setup.run.steps * dt, dt


def _probe_limit(point: Point) -> float | None:
    """RK4's stable dt from the runner's estimate at the start of ``point``'s scene, s."""
    res = run_point(dataclasses.replace(point, integrator="rk4", steps=0, samples=0,
                                        out_dir=None))
    if res.status == "failed":
        raise StudyError(f"the reference cannot run: {res.error}")
    return res.row()["dt_limit"]


def _reference(spec: BenchSpec, k: int, combo: dict[str, float], t_end: float,
               integrates: bool) -> Point:
    params = {**combo, **spec.reference_params}
    scene_file = spec.scene_file if spec.reference == "auto" else spec.reference
    scene = spec.scene if spec.reference == "auto" else None
    base = Point(-1 - k, scene_file, scene, params, "rk4" if integrates else None,
                 dt=min(spec.dts), backend=spec.backend, threads=spec.threads)
    dt_ref = spec.reference_dt or reference_dt(min(spec.dts), _probe_limit(base))
    steps = steps_for(t_end, dt_ref, spec.frames)
    return dataclasses.replace(base, dt=t_end / steps, steps=steps, samples=spec.frames,
                               tags={"combo": k, "role": "reference"})


def bench_points(spec: BenchSpec, t_end: float) -> tuple[list[Point], list[Point]]:
    """(the references, the points) of ``spec``."""
    from gmrules.engine.run.scene import setup_scene
    from gmrules.engine.run.variants import integrator_of

    if not spec.dts:
        raise StudyError("no time step to bench", hint="give --dt, e.g. 1e-4:1e-2:8")
    refs, points = [], []
    for k, combo in enumerate(product(spec.axes)):
        integrates = integrator_of(setup_scene(spec.scene_file, spec.scene, combo)) is not None
        if not integrates:
            raise StudyError("the scene's step has no built-in 'integrate' item to bench",
                             hint="bench compares the integrators of physics/integrators.py")
        refs.append(_reference(spec, k, combo, t_end, integrates))
        for integ in spec.integrators:
            for dt in sorted(spec.dts):
                steps = steps_for(t_end, dt, spec.frames)
                points.append(Point(len(points), spec.scene_file, spec.scene, dict(combo),
                                    integ, t_end / steps, steps, None, spec.frames,
                                    spec.threads, backend=spec.backend,
                                    tags={"combo": k, "dt_asked": dt}))
    return refs, points


def _row(res: PointResult, ref: PointResult | None) -> dict[str, Any]:
    row = res.row()
    t = row.get("t") or 0.0
    evals = row.get("force_evaluations")
    row["evals_per_sim_s"] = evals / t if evals is not None and t > 0 else None
    for name in ("frames_max", "frames_rms", "final_max", "final_rms", "energy_error"):
        row[name] = None
    if res.ok and ref is not None and ref.ok and res.pos is not None and ref.pos is not None \
            and res.pos.shape[0] == ref.pos.shape[0]:
        assert res.x0 is not None and ref.x0 is not None
        idx = match_vertices(res.x0, ref.x0)
        row.update(errors(res.pos, res.vel, res.mass, ref.pos, ref.vel, ref.mass, idx))
    return row


def run_bench(spec: BenchSpec, executor: Executor | None = None,
              progress: Callable[[int, int, dict[str, Any]], None] | None = None
              ) -> BenchResult:
    """Run the references and the points; returns their rows with errors and costs.

    Raises:
        StudyError: see :func:`horizon` and :func:`bench_points`; a reference that fails
            or diverges.
    """
    first = product(spec.axes)[0] if spec.axes else {}
    t_end, _ = horizon(spec.scene_file, spec.scene, first, spec.t_end)
    refs, points = bench_points(spec, t_end)
    results: dict[int, PointResult] = {}
    total = len(refs) + len(points)
    for res in run_points([*refs, *points], executor):
        results[res.point.index] = res
        if progress is not None:
            progress(len(results), total, res.row())
    for ref in refs:
        got = results[ref.index]
        if not got.ok:
            raise StudyError(f"the reference run (rk4, dt = {ref.dt:.3g} s) did not finish: "
                             f"{got.error}", hint="give a smaller --reference-dt")
    ref_of = {r.tags["combo"]: results[r.index] for r in refs}
    rows = [_row(results[p.index], ref_of[p.tags["combo"]]) for p in points]
    return BenchResult(rows, [results[r.index].row() for r in refs], t_end)


def cost_column(name: str) -> str:
    """The column of ``--cost NAME``."""
    if name not in COSTS:
        raise StudyError(f"unknown cost '{name}'", hint=f"one of {', '.join(COSTS)}")
    return COSTS[name]
