"""One point of a study: a scene run with given parameters, integrator, dt and steps.

:func:`run_point` is what every executor runs (in this process, a pool worker or a Dask
worker: a top-level function of picklable arguments).  It never raises for a problem of
the point itself: a diverged run is a row with ``status = "diverged"`` and the step, any
other failure a row with ``status = "failed"`` and the message, so that one bad point never
ends a sweep.
"""

from __future__ import annotations

import os
import tempfile
import traceback
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from gmrules.engine.errors import DivergenceError
from gmrules.rules.errors import GmrulesError

__all__ = ["Point", "PointResult", "run_point"]


@dataclass(frozen=True)
class Point:
    """What to run.

    Attributes:
        index: the point's number in its study.
        scene_file: the ``.rules`` file.
        scene: the scene's name, or None (the file's only scene).
        params: ``-p`` values of this point (``dt`` excluded).
        integrator: the built-in integrator replacing the scene's, or None (the scene's).
        dt: the time step, s, or None (the scene's ``param dt``).
        steps: steps to run, or None (the scene's ``run N steps``).
        out_dir: where the point writes its outputs; None: it writes no frames (a
            diverging run's last good state goes to a temporary folder, removed after it).
        samples: record positions and velocities at this many evenly spaced steps (the
            last one included; ``steps`` must be a multiple); 0: none.
        threads: numba threads of the run; None: one below the parallel threshold
            (:data:`~gmrules.engine.compile.threads.PARALLEL_MIN_DARTS`), else
            ``thread_cap``.
        thread_cap: the most threads the point may use (the host's cores / the workers).
        backend: ``numba`` or ``numpy``.
        tags: extra columns of the point's row (e.g. which study it belongs to).
        energy_bound: stop the run as diverged when its kinetic energy exceeds this many
            times the runner's energy floor (the energy the start of the run can supply:
            :func:`~gmrules.engine.run.guard.energy_floor`), checked after every step; None:
            only the runner's own guard.  An instability that saturates (large but bounded
            oscillations that never reach NaN nor a 10⁶ jump) is caught so.
    """

    index: int
    scene_file: str
    scene: str | None = None
    params: dict[str, float] = field(default_factory=dict)
    integrator: str | None = None
    dt: float | None = None
    steps: int | None = None
    out_dir: str | None = None
    samples: int = 0
    threads: int | None = None
    thread_cap: int = 1
    backend: str = "numba"
    tags: dict[str, Any] = field(default_factory=dict)
    energy_bound: float | None = None


class EnergyBoundError(Exception):
    """A point's kinetic energy passed its bound (:attr:`Point.energy_bound`)."""

    def __init__(self, step: int, k: float, floor: float, bound: float) -> None:
        self.step = step
        super().__init__(f"kinetic energy {k:.4g} J at step {step} is more than {bound:g} "
                         f"times the {floor:.4g} J the start of the run can supply "
                         "(a bounded instability)")


@dataclass
class PointResult:
    """What a point did.

    Attributes:
        point: the point.
        status: ``ok``, ``diverged`` or ``failed``.
        error: the message of a diverged or failed point, else ``""``.
        diverged_step: the step at which it diverged, or None.
        report: the run's ``--json`` object (partial for a diverged run; None when it
            failed before running).
        x0: positions (N, 3) m at the start (before init), None without samples.
        mass: vertex masses (N,) kg after init, None without samples.
        t: times of the samples (K,), s.
        pos: positions (K, N, 3) m at those times.
        vel: velocities (K, N, 3) m/s at those times.
    """

    point: Point
    status: str = "ok"
    error: str = ""
    diverged_step: int | None = None
    report: dict[str, Any] | None = None
    x0: np.ndarray | None = None
    mass: np.ndarray | None = None
    t: np.ndarray | None = None
    pos: np.ndarray | None = None
    vel: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        """Whether the run reached its last step."""
        return self.status == "ok"

    def row(self) -> dict[str, Any]:
        """The point's row of a table: its settings, status and the report's figures.

        ``step_s`` is the wall time of the steps (frames, checkpoints and compiling
        excluded), s; ``step_s_per_sim_s`` the same per simulated second."""
        p = self.point
        rep = self.report or {}
        solver = rep.get("solver") or {}
        stab = (rep.get("stability") or [{}])[0]
        steps_done = int(rep.get("steps", 0) or 0)
        step_s = float((rep.get("step_ms") or {}).get("total", 0.0)) / 1e3
        sim_t = float(rep.get("t", 0.0) or 0.0)
        row: dict[str, Any] = {"index": p.index, **p.tags, **p.params,
                               "integrator": solver.get("integrator", p.integrator),
                               "dt": rep.get("dt", p.dt), "steps": steps_done,
                               "status": self.status, "diverged_step": self.diverged_step,
                               "error": self.error, "t": sim_t,
                               "wall_s": rep.get("wall_s"), "compile_s": rep.get("compile_s"),
                               "step_s": step_s,
                               "step_s_per_sim_s": step_s / sim_t if sim_t > 0 else None,
                               "force_evaluations": solver.get("force_evaluations"),
                               "linear_solves": solver.get("linear_solves"),
                               "dt_limit": stab.get("dt_limit"),
                               "omega_max": stab.get("omega_max"),
                               "threads": rep.get("threads"), "out_dir": p.out_dir}
        return row

    def as_json(self) -> dict[str, Any]:
        """The point, its row and its report (no arrays): what a sweep saves per point."""
        return {"point": asdict(self.point), "row": self.row(), "report": self.report}


def _setup(point: Point) -> Any:
    from gmrules.engine.run.scene import setup_scene
    from gmrules.engine.run.variants import with_integrator, without_outputs

    overrides = dict(point.params)
    if point.dt is not None:
        overrides["dt"] = float(point.dt)
    setup = setup_scene(point.scene_file, point.scene, overrides)
    if point.integrator is not None:
        setup = with_integrator(setup, point.integrator)
    if point.out_dir is None:
        setup = without_outputs(setup)
    return setup


class _Sampler:
    """The progress callback that records ``pos``/``vel`` every ``stride`` steps."""

    def __init__(self, runner: Any, stride: int, bound: float | None = None) -> None:
        self.runner, self.stride, self.bound = runner, stride, bound
        self.t: list[float] = []
        self.pos: list[np.ndarray] = []
        self.vel: list[np.ndarray] = []
        self.mass: np.ndarray | None = None

    def __call__(self, done: int, total: int) -> None:
        if self.bound is not None:
            self._check_energy(done)
        if self.stride <= 0 or done % self.stride:
            return
        gmap = self.runner.gmap
        if self.mass is None:
            from gmrules.engine.run.stability import vertex_arrays

            mass, fixed = vertex_arrays(gmap)
            self.mass = np.where(fixed, 0.0, mass)
        self.t.append(float(self.runner.t))
        self.pos.append(np.array(gmap.values("pos"), dtype=np.float64))
        vel = gmap.values("vel") if "vel" in gmap.embeddings else np.zeros_like(self.pos[-1])
        self.vel.append(np.array(vel, dtype=np.float64))


    def _check_energy(self, done: int) -> None:
        from gmrules.engine.run.guard import kinetic_total

        assert self.bound is not None
        floor = self.runner.guard.state.get("floor")
        k = kinetic_total(self.runner.gmap)
        if floor and k is not None and k > self.bound * floor:
            raise EnergyBoundError(done - 1, k, floor, self.bound)  # the step just done


def run_point(point: Point) -> PointResult:
    """Run ``point``; never raises for the point's own problems (see the module)."""
    if point.out_dir is not None:
        return _run_point(point, point.out_dir)
    with tempfile.TemporaryDirectory(prefix="gmrules-point-") as tmp:
        return _run_point(point, tmp)


def _run_point(point: Point, out_dir: str) -> PointResult:
    from gmrules.engine.compile.threads import PARALLEL_MIN_DARTS
    from gmrules.engine.run import Runner, RunOptions

    result = PointResult(point)
    runner = None
    try:
        setup = _setup(point)
        threads = point.threads
        if threads is None:
            threads = 1 if setup.gmap.n_darts < PARALLEL_MIN_DARTS else max(1, point.thread_cap)
        os.makedirs(out_dir, exist_ok=True)
        options = RunOptions(steps=point.steps, backend=point.backend, out_dir=out_dir,
                             fuse=True, threads=threads, overwrite=True)
        runner = Runner(setup, options)
        steps = point.steps if point.steps is not None else \
            (setup.run.steps if setup.run is not None else 0)
        stride = steps // point.samples if point.samples and steps else 0
        sampler = _Sampler(runner, stride, point.energy_bound)
        runner.opt.progress = sampler
        if point.samples:
            result.x0 = np.array(setup.gmap.values("pos"), dtype=np.float64)
        runner.run()
        result.report = _report_json(runner)
        if point.samples:
            result.mass, result.t = sampler.mass, np.asarray(sampler.t)
            result.pos, result.vel = np.asarray(sampler.pos), np.asarray(sampler.vel)
    except DivergenceError as exc:
        result.status, result.error, result.diverged_step = "diverged", str(exc), exc.step
        if runner is not None:
            result.report = _report_json(runner)
    except EnergyBoundError as exc:
        result.status, result.error, result.diverged_step = "diverged", str(exc), exc.step
        if runner is not None:
            result.report = _report_json(runner)
    except GmrulesError as exc:
        result.status, result.error = "failed", str(exc)
    except Exception as exc:  # the point's own failure (a solver that did not converge)
        result.status = "failed"
        result.error = f"{type(exc).__name__}: {exc} " \
                       f"({traceback.extract_tb(exc.__traceback__)[-1].name})"
    return result


def _report_json(runner: Any) -> dict[str, Any]:
    """The runner's report as JSON, with the total step time (ms) beside the summary."""
    rep = runner.report
    out = rep.as_json()
    out["step_ms"]["total"] = float(sum(rep.step_ms))
    if not out.get("solver"):
        out["solver"] = {}
    return out

