"""The fusion state of a run: which parts of the step run as fused functions, and when.

A step whose integrator solves with the Jacobian (``static``, ``implicit_euler``) is not
fused.  Consecutive numba items of the step, with a single-stage integrator right after them, run
as one generated function (:mod:`gmrules.engine.compile.fused_step`), bit for bit the same
as running them one by one.  One step in
:data:`~gmrules.engine.run.options.TIMED_EVERY` (and the first) still runs them one by one,
timed, for the report's per-rule times; the fused calls are timed as a whole and split
among their items as an estimate (:meth:`Fusion.count`).  Under ``fuse=None`` a function
never compiled before is compiled by a worker process
(:mod:`gmrules.engine.compile.worker`) while the steps run item by item.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from gmrules.engine.compile.fused_step import FusedRun, fused_runs
from gmrules.engine.gmap import GMap
from gmrules.engine.run.options import FUSE_MIN_STEPS
from gmrules.engine.run.report import RuleStats
from gmrules.engine.run.scheduler import Plan
from gmrules.physics.integrators import INTEGRATORS

__all__ = ["Fusion"]


class Fusion:
    """Which parts of a run's step are fused, and whether their functions are ready.

    Attributes:
        segments: the step as fused runs and single items, in order; None when the step
            runs item by item.
        force_run: the force items, fused (multi-stage integrators evaluate them there).
        keeping: the fused run that keeps the last good state, if one can.
        pending: some fused function is not compiled yet (compiling in the background).
        background: compile fused functions in a worker process.
    """

    def __init__(self) -> None:
        self.segments: list[Any] | None = None
        self.force_run: FusedRun | None = None
        self.keeping: FusedRun | None = None
        self.pending = False
        self.background = False

    @property
    def runs(self) -> list[FusedRun]:
        """The fused runs of the step."""
        return [s for s in self.segments or () if isinstance(s, FusedRun)]

    def setup(self, fuse: bool | None, steps_left: int, plan: Plan, gmap: GMap,
              keep: tuple[str, ...]) -> list[str]:
        """Decide what to fuse for a run with ``steps_left`` steps to go (``fuse`` as in
        :attr:`~gmrules.engine.run.options.RunOptions.fuse`); ``keep`` is what a fused run
        may keep for the last good frame.  Returns the report's lines for the fused loops."""
        background = fuse is None
        if fuse is None:
            fuse = steps_left >= FUSE_MIN_STEPS
        if not (fuse and plan.backend == "numba") or _solves(plan):
            return []
        segments = fused_runs(plan.active, gmap, keep)
        runs = [s for s in segments if isinstance(s, FusedRun)]
        if not runs:
            return []
        if keep:
            self.keeping = _keeper(runs, keep, plan)
        self.segments = segments
        forces = plan.force_items
        self.force_run = next((s for s in runs if s.integrate is None and s.items == forces
                               and forces), None)
        self.background = background
        lines: list[str] = []
        for seg in runs:
            lines += seg.describe(gmap.orbit_name)
        return lines

    def ready(self, gmap: GMap, params: dict[str, float], warn: Callable[[str], None]
              ) -> tuple[bool, float | None]:
        """Whether every fused function can run (starting or polling background compiles;
        a failed one is a warning, and the step stays unfused), and the seconds the
        background compile took when it has just finished.  While a worker runs this
        costs one system call (the step's arguments are not gathered again)."""
        runs = self.runs
        if any(s.program.job is not None and not s.program.job.done() for s in runs):
            return False, None
        states = [s.program.prepare(gmap, params, self.background) for s in runs]
        ready = all(states)
        failed = next((s.program.failed for s in runs if s.program.failed), None)
        if failed is not None:
            warn(f"the fused step could not be compiled ({failed}); the step runs item by "
                 "item")
            self.segments, self.force_run, self.keeping = None, None, None
            return True, None
        jobs = [s.program.job for s in runs if s.program.job is not None]
        if ready and jobs:
            return True, max(j.seconds or 0.0 for j in jobs)
        return ready, None

    def count(self, stats: Callable[[str], RuleStats]) -> tuple[float, int]:
        """Add the fused calls to the report: the measured time of each fused run, split
        among its items in proportion to their timed means (an estimate; equal shares
        when none was timed).  Returns the measured ms and calls added."""
        total_ms, total_calls = 0.0, 0
        for seg in self.runs:
            calls = seg.program.calls - seg.counted
            ms = 1e3 * (seg.program.seconds - seg.counted_s)
            seg.counted, seg.counted_s = seg.program.calls, seg.program.seconds
            items = [stats(item.name) for item in seg.all_items]
            means = [st.mean_ms for st in items]
            weight = sum(means)
            for st, mean in zip(items, means, strict=True):
                st.calls += calls
                st.est_calls += calls
                st.est_ms += ms * (mean / weight if weight > 0 else 1 / len(items))
            total_ms, total_calls = total_ms + ms, total_calls + calls
        return total_ms, total_calls

    def release(self) -> None:
        """Let the fused functions go (background compiles finish on their own)."""
        for seg in self.runs:
            seg.program.release()

    @property
    def compile_s(self) -> float:
        """Seconds spent compiling the fused functions."""
        return sum(s.program.compile_s for s in self.runs)


def _solves(plan: Plan) -> bool:
    """Whether the step's integrator solves with the Jacobian (never fused: it runs the
    force items at states of its own)."""
    integ = INTEGRATORS.get(plan.integrator or "")
    return integ is not None and integ.needs_jacobian


def _keeper(runs: list[FusedRun], keep: tuple[str, ...], plan: Plan) -> FusedRun | None:
    """The fused run that keeps the last good state: one that can, when no item of the step
    outside it writes the kept embeddings."""
    run = next((s for s in runs if s.program.keeps), None)
    if run is None:
        return None
    inside = {id(i) for i in run.all_items}
    outside = [i for i in plan.active if id(i) not in inside]
    return None if any(set(keep) & i.writes for i in outside) else run
