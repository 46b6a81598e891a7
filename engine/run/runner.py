"""The time loop: start or resume, steps, frames, checkpoints, and the energy check.

:func:`run_scene` sets a scene up, plans it and runs it; :class:`Runner` does the work and
returns a :class:`~gmrules.engine.run.report.RunReport` (library code never prints:
warnings go to the report and to an optional callback).  Each step runs the plan's items
(:mod:`~gmrules.engine.run.items`), fused where it can (:mod:`~gmrules.engine.run.fusing`).

Before the run the stable time step is estimated (:mod:`~gmrules.engine.run.stability`,
DESIGN.md §4.4); after each step the divergence guard (:mod:`~gmrules.engine.run.guard`)
checks the kinetic energy.  A divergence writes the state at the start of the failing step
(:mod:`~gmrules.engine.run.last_good`) as a last frame (:mod:`~gmrules.engine.run.outputs`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping

import numpy as np
from gmrules.engine.compile.cache import take_removals, take_repairs
from gmrules.engine.compile.fused_step import FusedRun
from gmrules.engine.compile.threads import choose_threads, run_threads
from gmrules.engine.errors import CheckpointError, DivergenceError
from gmrules.engine.run.guard import MAX_CELLS, energy_floor, kinetic, kinetic_total
from gmrules.engine.run.items import StepItems
from gmrules.engine.run.options import TIMED_EVERY, RunOptions
from gmrules.engine.run.outputs import resume
from gmrules.engine.run.report import RunReport
from gmrules.engine.run.scene import FIXED, init_then_fix, setup_scene
from gmrules.engine.run.stability import choose_dt, vertex_arrays
from gmrules.physics.integrators import INTEGRATORS

__all__ = ["Runner", "run_scene"]


class Runner(StepItems):
    """Runs one scene (use :func:`run_scene` unless you need the pieces).

    Args:
        setup: the scene (its G-map is modified in place).
        options: how to run it.
    """

    def choose_dt(self) -> None:
        """Set :attr:`dt` (``--dt``, ``param dt`` or ``auto``)."""
        self.dt = choose_dt(self.opt.dt, self.plan, self.gmap, self.params, self._probe)

    def _check_energy(self) -> None:
        k = self._ke
        self._ke = None
        if k is None:
            k = kinetic_total(self.gmap)
            if k is None:
                return
        if self.guard.needs_floor:
            self.guard.raise_floor(energy_floor(self.gmap, self.guard.state["k0"]))
        scale = self.guard.check(k)
        if scale is None:
            return
        per_vertex = kinetic(self.gmap)
        assert per_vertex is not None
        cells = np.argsort(per_vertex)[::-1][:MAX_CELLS]
        writer = self._velocity_writer()
        raise self._diverged(f"kinetic energy {k:.4g} J is more than "
                             f"{self.guard.factor:.0e} times its running scale "
                             f"{scale:.4g} J (energy blow-up) after {writer}",
                             writer, "vel", cells)

    def _velocity_writer(self) -> str:
        for item in reversed(self.plan.active):
            if "vel" in item.writes:
                return item.name
        return "the step"

    # ------------------------------------------------------------------- start

    def _start(self, total: int) -> None:
        if self.opt.resume is not None:
            ckpt = resume(self.opt.resume, self.setup, self.opt, total, self.warn)
            ckpt.gmap.memory_budget = self.setup.gmap.memory_budget  # --max-memory
            if self.plan.integrator is not None and not ckpt.dt > 0:
                raise CheckpointError(str(self.opt.resume), f"time step dt = {ckpt.dt!r} s "
                                      "is not > 0, and the scene integrates")
            self.gmap = self.setup.gmap = ckpt.gmap
            self.params = dict(ckpt.params)
            self.step, self.t, self.dt = ckpt.step, ckpt.t, ckpt.dt
            self.guard.restore(ckpt.state.get("energy", self.guard.state),
                               kinetic_total(self.gmap))
            self.outputs.open(self.gmap, ckpt.state.get("output"))
            self.stability_check(self.step)
            return
        self.run_init()
        self._warn_massless()
        self.choose_dt()
        self.stability_check(0)
        self.guard.start(kinetic_total(self.gmap))
        self.outputs.open(self.gmap)
        self.outputs.write_frame(self.t, self.gmap)

    def _warn_massless(self) -> None:
        """Warn when an integrator will leave free vertices still: mass ≤ 0 after init (a
        Jacobian-based one moves them: their forces are balanced, not divided by m)."""
        integ = INTEGRATORS.get(self.plan.integrator or "")
        if not any(i.kind == "integrate" for i in self.plan.step) \
                or "mass" not in self.gmap.embeddings \
                or (integ is not None and integ.needs_jacobian):
            return
        mass, fixed = vertex_arrays(self.gmap)
        bad = np.flatnonzero((mass <= 0) & ~fixed)
        if bad.size:
            more = f" ({bad.size} in all)" if bad.size > MAX_CELLS else ""
            self.warn(f"vertices {bad[:MAX_CELLS].tolist()}{more} have a mass <= 0 after init "
                      "and are not fixed: the integrator does not move them; give every "
                      "vertex a positive mass (or fix it)")

    def run_init(self) -> None:
        """Run the init items once, on every row (a ``fix`` item that reads what they
        write is evaluated after them: :func:`init_then_fix`)."""
        readers = [i.name for i in self.plan.init if FIXED in i.reads]
        writes = set().union(*(i.writes for i in self.plan.init))
        warning = init_then_fix(self.setup, self.params, writes, readers, self._init_items)
        if warning:
            self.warn(warning)

    def _init_items(self) -> None:
        for item in self.plan.init:
            self.run_kernel(item, f"init:{item.name}")
        # kernels check what they write; this covers declared defaults and mesh values
        self._check_finite("init", self.gmap.embeddings)

    def _checkpoint(self) -> None:
        self.outputs.checkpoint(self.gmap, self.step, self.t, self.dt, self.params,
                                self.guard.state)

    # --------------------------------------------------------------------- loop

    def _one_step(self) -> None:
        t_good = self.t
        fusion = self.fusion
        if fusion.pending:
            fusion.pending = not self._fused_ready()
        segments = fusion.segments
        self._timed = segments is None or fusion.pending or \
            (self.step - self.report.start_step) % TIMED_EVERY == 0
        if fusion.keeping is not None and not self._timed:
            self._last_good.kept_by(fusion.keeping.program, self.gmap)
        else:
            self._last_good.take(self.gmap)
        try:
            if self._timed:
                for item in self.plan.active:
                    self.run_item(item)
            else:
                for seg in segments:
                    if isinstance(seg, FusedRun):
                        self._run_fused(seg)
                    else:
                        self.run_item(seg)
            self._check_energy()
        except DivergenceError as exc:
            self.outputs.write_last_good(exc, self._last_good.gmap(self.gmap), t_good,
                                         self._last_good.names)
            raise
        self.step += 1
        self.t = t_good + self.dt
        self.owed_stability()

    def _fuse(self, total: int) -> None:
        # a step that rewrites the topology keeps a whole copy too (see LastGood)
        keep = self._last_good.names
        self.report.fused += self.fusion.setup(self.opt.fuse, total - self.step, self.plan,
                                               self.gmap, keep)
        if self.fusion.segments is not None:
            self.fusion.pending = not self._fused_ready()

    def _fused_ready(self) -> bool:
        ready, seconds = self.fusion.ready(self.gmap, self.kernel_params(), self.warn)
        if seconds is not None:
            self.report.fused.append(f"compiled in the background in {seconds:.1f} s; fused "
                                     f"from step {self.step}")
        return ready

    def run(self) -> RunReport:
        """Run the scene to the end; returns the report.

        Raises:
            DivergenceError: NaN/Inf or an energy blow-up (the last good frame is written).
            ThreadsError: ``threads`` outside 1..the available cores.
            GmrulesError: any problem of the scene.
        """
        t_start = time.perf_counter()
        threads = choose_threads(self.gmap.n_darts, self.opt.threads)
        with run_threads(threads):
            self.report.threads = threads
            return self._run(t_start)

    def _solver(self) -> dict[str, object]:
        """The report's solver statistics (what the built-in integrator records)."""
        item = next((i for i in self.plan.active if i.kind == "integrate"
                     and i.name in INTEGRATORS), None)
        if item is None:
            return {}
        integ = INTEGRATORS[item.name]
        forces = self.plan.force_items
        evaluations = self.report.rules[forces[0].name].calls \
            if forces and forces[0].name in self.report.rules else 0
        out: dict[str, object] = {"integrator": integ.name, "order": integ.order,
                                  "stages": integ.stages, "force_evaluations": evaluations}
        if self.jacobian_step is not None:
            out.update(self.jacobian_step.totals.as_dict())
        return out

    def _cache_repairs(self) -> None:
        """One warning for the corrupt cache entries deleted since the last call, and one for
    the untrusted ones."""
        repaired = take_repairs()
        if repaired:
            self.warn(f"deleted {len(repaired)} corrupt kernel cache entr"
                      f"{'y' if len(repaired) == 1 else 'ies'} and compiled again: "
                      f"{'; '.join(repaired)}")
        removed = take_removals()
        if removed:
            self.warn(f"deleted {len(removed)} untrusted kernel cache file"
                      f"{'' if len(removed) == 1 else 's'} before loading (numba would "
                      f"unpickle them) and compiled again: {'; '.join(removed)}")

    def _run(self, t_start: float) -> RunReport:
        run = self.setup.run
        total = self.opt.steps if self.opt.steps is not None else (run.steps if run else 0)
        every = run.every if run is not None and run.every else 1
        ck_every = self.opt.checkpoint_every or (run.every if run and run.every else 100)
        take_repairs()  # a run reports only its own
        take_removals()
        self.outputs.lock(self.warn)
        try:
            self._start(total)
            self.report.start_step = self.step
            self._fuse(total)
            while self.step < total:
                t0 = time.perf_counter()
                self._one_step()
                self.report.step_ms.append(1e3 * (time.perf_counter() - t0))
                if self.step % every == 0:
                    self.outputs.write_frame(self.t, self.gmap)
                if self.step % ck_every == 0:
                    self._checkpoint()
                if self.opt.progress is not None:
                    self.opt.progress(self.step, total)
            self.owed_stability(final=True)
            self._checkpoint()
        finally:
            self.outputs.close()
            self._cache_repairs()
            self.fusion.release()
            fused_ms, fused_calls = self.fusion.count(self._stats)
            r = self.report
            r.fused_ms, r.fused_calls = r.fused_ms + fused_ms, r.fused_calls + fused_calls
            r.solver = self._solver()
            r.steps, r.t, r.dt = self.step, self.t, self.dt
            r.params = dict(self.params)
            r.compile_s = self.plan.compile_s + self.fusion.compile_s
            r.wall_s = time.perf_counter() - t_start
        return self.report


def run_scene(path: str | os.PathLike, scene: str | None = None,
              overrides: Mapping[str, float] | None = None,
              options: RunOptions | None = None) -> RunReport:
    """Set up, plan and run a scene.

    Args:
        path: the `.rules` file.
        scene: the scene's name (when the file has several).
        overrides: parameter values (``-p``); a float ``options.dt`` replaces ``dt``.
        options: how to run.

    Returns:
        the run's report.
    """
    setup = setup_scene(path, scene, overrides)
    options = options or RunOptions()
    if overrides and not options.overrides:
        options.overrides = dict(overrides)
    return Runner(setup, options).run()
