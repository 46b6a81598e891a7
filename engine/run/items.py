"""One step's items, run and checked: kernels, integrators, rewrites, fused runs.

:class:`StepItems` holds a run's state (G-map, parameters, plan, report, time) and runs the
plan's items on it (DESIGN.md §3.3, §4.3):

- a rule or whole assignment runs its kernel on every row;
- ``integrate NAME`` with a built-in integrator (:data:`gmrules.physics.integrators.
  INTEGRATORS`) calls ``step(x, v, t, dt, accel, fixed)`` on ``pos``/``vel``; ``accel(x, v)``
  writes x, v into ``pos``/``vel``, re-runs the force items (the kept items before
  ``integrate``) and returns ``force / mass``, zero on ``fixed`` vertices.  The first stage at
  the step's own state reuses the forces the step has just computed.  Force items must
  therefore *set* ``force`` (``force = ...`` first, then ``+=``), not only accumulate it;
- ``integrate static`` and ``integrate implicit_euler`` (integrators that ``needs_jacobian``)
  solve with the Jacobian of the force items (:mod:`~gmrules.engine.run.solve`);
- ``integrate RULE`` (an attribute rule) simply runs that rule;
- ``apply RULE`` rewrites the topology, re-runs the ``init`` items on the touched cells,
  gives the touched vertices back the momentum the event moved
  (:mod:`~gmrules.engine.run.momentum`) and re-estimates the stable time step;
- a fused run (:mod:`~gmrules.engine.run.fusing`) runs several of them as one function.

Every item's float writes are checked for NaN/Inf (:mod:`~gmrules.engine.run.guard`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from gmrules.engine.compile.backend_derivative import DERIVATIVE_ERRORS
from gmrules.engine.compile.dirty import Change
from gmrules.engine.compile.fused_step import FusedRun
from gmrules.engine.errors import DivergenceError
from gmrules.engine.rewrite.apply import selection_may_match
from gmrules.engine.run import bridge
from gmrules.engine.run import options as run_options
from gmrules.engine.run.fusing import Fusion
from gmrules.engine.run.guard import EnergyGuard, divergence_error, nonfinite
from gmrules.engine.run.integrate import fusable, integrate_arrays, integrate_in_place
from gmrules.engine.run.last_good import LastGood
from gmrules.engine.run.momentum import give_back, momentum, sets_velocity
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.outputs import Outputs
from gmrules.engine.run.report import RuleStats, RunReport
from gmrules.engine.run.scene import SceneSetup
from gmrules.engine.run.scheduler import (
    PlanItem,
    build_plan,
    event_change,
    touched_darts,
    valued_darts,
)
from gmrules.engine.run.solve import JacobianStep
from gmrules.engine.run.stability import Stability, WarmStart, estimate_stability, inverse_masses
from gmrules.engine.run.stability_bound import StiffnessBound, stiffness_bound
from gmrules.physics.integrators import INTEGRATORS
from gmrules.rules.ir import CLOCK

__all__ = ["StepItems"]


class StepItems:
    """A run's state, and its step items run on it (the runner adds the time loop:
    :class:`~gmrules.engine.run.runner.Runner`).

    Args:
        setup: the scene (its G-map is modified in place).
        options: how to run it.
    """

    def __init__(self, setup: SceneSetup, options: RunOptions | None = None) -> None:
        self.setup = setup
        self.opt = options or RunOptions()
        self.outputs = Outputs(setup, self.opt)  # checks the paths before any work
        self.gmap = setup.gmap
        self.params = dict(setup.params)
        self.plan = build_plan(setup, self.opt.backend)
        backends = {i.kernel.backend for i in self.plan.init + self.plan.step if i.kernel}
        self.report = RunReport(setup.name, backend=", ".join(sorted(backends)) or "-",
                                skipped=self.plan.skipped, hoisted=self.plan.hoisted,
                                compile_s=self.plan.compile_s)
        self.step = 0
        self.t = 0.0
        self.dt = 0.0
        self.guard = EnergyGuard(self.opt.energy_factor, self.opt.energy_window)
        self.outputs.report = self.report
        self.fusion = Fusion()
        self._force_fresh = False
        self._ke: float | None = None  # kinetic energy from a fused integrator, this step
        self._last_good = LastGood(self._kept_names(), self.plan.has_apply)
        self._timed = True  # this step runs its items one by one
        self._no_match_settled: set[int] = set()  # warned, or known to match
        self._warm = WarmStart()  # the last stability estimate's vectors
        self._bound: StiffnessBound | None = None  # the Gershgorin bound, once made
        self._bound_made = False
        self.stability_due: int | None = None  # the step at which a rewrite's estimate is owed
        self._counted_s = 0.0  # time counted in the report by items, s
        self.jacobian_step: JacobianStep | None = None  # a Jacobian-based integrator's
        self._stage_t: float | None = None  # an integrator's stage time, while it asks

    def kernel_params(self) -> dict[str, float]:
        """The values kernels and expressions read: the scene's parameters and the clock
        (``t``: the time at the step's start, s, or the stage time an integrator evaluates
        the forces at; ``step``: the steps done before this one)."""
        t = self.t if self._stage_t is None else self._stage_t
        return {**self.params, CLOCK["t"][1]: t, CLOCK["step"][1]: float(self.step)}

    def _kept_names(self) -> tuple[str, ...]:
        """The embeddings the last good frame writes: the output's and ``pos``, ``pos`` and
        ``vel`` without an output (a run's output is never a ``.jba`` file, which would
        hold them all)."""
        run = self.setup.run
        names = {"pos", *(run.write if run is not None and run.path else ("vel",))}
        return tuple(sorted(n for n in names if n in self.gmap.embeddings))

    # ---------------------------------------------------------------- bookkeeping

    def warn(self, message: str) -> None:
        """Record a warning (and pass it to ``on_warning``)."""
        self.report.warnings.append(message)
        if self.opt.on_warning is not None:
            self.opt.on_warning(message)

    def _stats(self, key: str) -> RuleStats:
        st = self.report.rules.get(key)
        if st is None:
            st = self.report.rules[key] = RuleStats()
        return st

    def _inner_s(self) -> float:
        """Seconds counted so far by items and fused runs (compile times included)."""
        return self._counted_s + sum(s.program.seconds for s in self.fusion.runs)

    def _count(self, key: str, rows: int, t0: float, applied: int = 0,
               inner0: float | None = None, exclude_s: float = 0.0) -> None:
        """Count a call that started at ``t0``, less ``exclude_s`` seconds; with ``inner0``
        (:meth:`_inner_s` at ``t0``), the items it ran inside are left out of its time, so
        that no time is counted twice."""
        elapsed = time.perf_counter() - t0 - exclude_s
        if inner0 is not None:
            elapsed -= self._inner_s() - inner0
        st = self._stats(key)
        st.rows, st.calls, st.applied = rows, st.calls + 1, st.applied + applied
        st.ms += 1e3 * elapsed
        self._counted_s += elapsed + exclude_s

    def _check_finite(self, item_name: str, names: object, darts: np.ndarray | None = None
                      ) -> None:
        found = nonfinite(self.gmap, names, darts)
        if found is not None:
            name, cells = found
            raise self._diverged(f"{name} holds NaN/Inf after {item_name}", item_name, name,
                                 cells)

    def _diverged(self, what: str, rule: str, embedding: str, cells: np.ndarray
                  ) -> DivergenceError:
        last = self.report.stability[-1] if self.report.stability else None
        return divergence_error(what, rule, embedding, cells, self.step, self.t, last)

    # ------------------------------------------------------------------ items

    def run_kernel(self, item: PlanItem, key: str | None = None, check: bool = True) -> None:
        """Run a rule, assignment or integrate-rule item, count it and check its writes
        (its compile time, on a first run, is the report's ``compile_s``, not the item's)."""
        assert item.kernel is not None
        compile0 = item.kernel.compile_s
        t0 = time.perf_counter()
        rows = item.kernel.run(self.gmap, self.kernel_params())
        self._count(key or item.name, rows, t0, exclude_s=item.kernel.compile_s - compile0)
        if check and item.kernel.nonfinite != 0:
            self._check_finite(item.name, item.writes)

    def _accel(self, x0: np.ndarray, v0: np.ndarray) -> Callable[..., np.ndarray]:
        gmap, items = self.gmap, self.plan.force_items
        inv = inverse_masses(gmap)[:, None]

        def accel(x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
            if not (self._force_fresh and x is x0 and v is v0):
                gmap.set_values("pos", x)
                gmap.set_values("vel", v)
                self._stage_t = float(t)  # force items read the stage time as t
                try:
                    if self.fusion.force_run is not None and not self._timed:
                        self._run_fused(self.fusion.force_run)
                    else:
                        for item in items:
                            self.run_kernel(item)
                finally:
                    self._stage_t = None
            self._force_fresh = False
            return np.asarray(gmap.values("force"), dtype=np.float64) * inv

        return accel

    def _integrate(self, item: PlanItem) -> None:
        integ = INTEGRATORS[item.name]
        inner0 = self._inner_s()
        t0 = time.perf_counter()
        if integ.needs_jacobian:
            if self.jacobian_step is None:
                self.jacobian_step = JacobianStep(integ, item, self.plan.force_items,
                                                  self.run_kernel)
            rows = self.jacobian_step.run(self.gmap, self.kernel_params(), self.step, self.t,
                                          self.dt)
            self._force_fresh = False
        elif integ.fused is not None and self._force_fresh and fusable(self.gmap):
            # the forces of this very state: one in-place pass, which gives the energy too
            self._ke = integrate_in_place(self.gmap, integ.fused, self.dt)
            self._force_fresh = False
            rows = self.gmap.values("pos").shape[0]
        else:
            rows = integrate_arrays(self.gmap, integ, self.t, self.dt, self._accel)
        self._count(item.name, rows, t0, inner0=inner0)
        self._check_finite(item.name, ("pos", "vel"))

    def _apply(self, item: PlanItem) -> None:
        """One topological event: the item's rules in order (one for ``apply r``, each of
        ``apply { r1; r2 }``), each counted under its own name and seeing the G-map the one
        before left; then the init items re-run once on the union of the touched cells, and
        the stable time step is estimated again."""
        dirty: np.ndarray | None = None
        valued: dict[str, np.ndarray] = {}  # embedding -> its darts whose value changed
        version = self.gmap.version
        snap = not sets_velocity(p.rule for p in item.applies)
        before = None  # the momentum before the first rewrite: taken only if one may come
        hoisted: list[tuple[Any, Any]] | None = None  # the step kernels' hoisted values
        for part in item.applies:
            tested = dirty is None
            if self._skipped(part, tested):
                continue
            if snap and tested and before is None:
                before = momentum(self.gmap)
            if hoisted is None:
                hoisted = self._hoist_tokens()
            rep = self._apply_one(part, tested)
            if rep is None:
                continue
            dirty = _merged(touched_darts(self.gmap, rep.touched), dirty)
            for name, cells in rep.valued.items():
                valued[name] = _merged(valued_darts(self.gmap, name, cells), valued.get(name))
        if dirty is None:
            return
        self._force_fresh = False
        params = self.kernel_params()
        change = event_change(self.gmap, version, valued)
        for name, rows in self.plan.rerun_init(self.gmap, params, dirty, change).items():
            st = self._stats(f"init:{name}")
            st.rows, st.calls = rows, st.calls + 1
        dirtied = self.plan.rerun_darts  # None: every row ran again
        for kernel, token in (hoisted or ()) if dirtied is not None else ():
            kernel.patch_hoisted(self.gmap, params, dirtied, token)
        give_back(self.gmap, before, dirty)
        # every value was finite before (init and step writes are checked): the rewrite
        # and the re-runs changed the cells holding a dirty dart only
        self._check_finite(item.name, self.gmap.embeddings, dirtied)
        self._stability_after_rewrite(dirty, self.plan.rerun_change)

    def _hoist_tokens(self) -> list[tuple[Any, Any]]:
        """(kernel, :meth:`~gmrules.engine.compile.kernels.Kernel.hoist_token`) of every
        step kernel whose hoisted values are current: patched after the rewrite instead of
        computed again on every row."""
        params = self.kernel_params()
        kernels = {id(i.kernel.impl): i.kernel.impl for i in self.plan.active
                   if i.kernel is not None and i.kernel.hoisted}
        tokens = [(k, k.hoist_token(self.gmap, params)) for k in kernels.values()]
        return [(k, t) for k, t in tokens if t is not None]

    def _skipped(self, part: PlanItem, tested: bool) -> bool:
        """Count the rule as called and True when the step's test of its ``at`` (valid:
        ``tested``) selected nothing, or only candidates known not to match at this
        topology, so that the rewriter would do nothing (once the rule's "matched nothing"
        check is settled: :meth:`_warn_no_match`)."""
        assert part.rule is not None
        if not (part.selected_by and tested) or (
                part.rule.guard is None and id(part) not in self._no_match_settled):
            return False
        selected = self.gmap.values(part.selected_by)
        if selected.any() and selection_may_match(self.gmap, part.rule, selected):
            return False
        self._count(part.name, 0, time.perf_counter())
        return True

    def _stability_after_rewrite(self, dirty: np.ndarray, change: Change | None = None
                                 ) -> None:
        """Bound the stable time step on the rows the rewrite touched (``dirty``: bool
        (darts,); or the rows ``change`` may change, when given:
        :mod:`~gmrules.engine.run.stability_bound`); when the bound does not prove
        dt stable, re-estimate it now, or owe the estimate until the last one is
        :data:`~gmrules.engine.run.options.STABILITY_GAP` steps old (see there)."""
        est = self._bounded(dirty, change)
        if est is not None and est.ok:
            done = self.report.stability
            if done and done[-1].step == self.step and done[-1].bound:
                done.pop()  # one entry per step: the state after its last rewrite
            done.append(est)
            self.stability_due = None
            return
        done = self.report.stability
        last = done[-1].step if done else None
        if last is None or self.step - last >= run_options.STABILITY_GAP:
            self.stability_due = None
            self.stability_check(self.step)
        elif self.stability_due is None:
            self.stability_due = last + run_options.STABILITY_GAP

    def _bounded(self, dirty: np.ndarray, change: Change | None = None) -> Stability | None:
        """The Gershgorin bound patched after a rewrite (``dirty``: bool (darts,); ``change``:
        what it changed, or None), or None (no bound, or a derivative kernel that does not
        compile: then none from now on)."""
        bound = self.stiffness_bound()
        if bound is None or self.plan.integrator is None:
            return None
        try:
            inv = bound.patch(dirty, change)
        except DERIVATIVE_ERRORS:
            self._bound = None
            return None
        return bound.stability(self.plan.integrator, self.dt, self.step, inv)

    def owed_stability(self, final: bool = False) -> None:
        """Make the estimate a rewrite owes, when it is due (or, with ``final``, at all)."""
        due = self.stability_due
        if due is not None and (final or self.step >= due):
            self.stability_due = None
            self.stability_check(self.step)

    def _apply_one(self, part: PlanItem, tested: bool = True) -> Any:
        """Apply one rule and count it; its ``ApplyReport`` (the cells it touched and
        valued), or None when it rewrote nothing.  ``tested``: the step's test of its ``at``
        holds for the G-map as it is (no earlier rule of the program rewrote it)."""
        assert part.rule is not None
        node = part.node
        t0 = time.perf_counter()
        selected = self.gmap.values(part.selected_by) if part.selected_by and tested \
            else None
        rep = bridge.apply_topological(self.gmap, part.rule, self.setup.symbols,
                                       getattr(node, "mode", "all"), getattr(node, "at", None),
                                       self.kernel_params(), selected)
        applied = int(getattr(rep, "applied", 0))
        self._count(part.name, int(getattr(rep, "matches", 0)), t0, applied)
        if not applied:
            self._warn_no_match(part, rep)
            return None
        return rep

    def _warn_no_match(self, item: PlanItem, rep: object) -> None:
        """Warn, once per item, when the left graph of an unguarded rule matches nowhere:
        the step does nothing, every time, for a reason the rule's shape gives.  When only
        the candidates ``at`` selected were matched (``ApplyReport.tried``), the whole
        G-map is matched once, at the item's first call without a rewrite."""
        rule = item.rule
        if rule is None or rule.guard is not None or id(item) in self._no_match_settled:
            return
        left = int(getattr(rep, "left_matched", 1))
        if getattr(rep, "tried", 0) < getattr(rep, "candidates", 0):
            left = bridge.left_graph_matches(self.gmap, rule)
            self._no_match_settled.add(id(item))
        if left:
            return
        self._no_match_settled.add(id(item))
        loops = sorted({(a.alpha, x.name) for c in rule.left.chains
                        for a, x, y in zip(c.arcs, c.nodes, c.nodes[1:], strict=False)
                        if x.name == y.name})
        why = (f": its left graph needs every dart of {loops[0][1]} a{loops[0][0]}-free "
               f"({loops[0][1]} -a{loops[0][0]}- {loops[0][1]}) and no candidate is (unsew "
               "it first)" if loops else ": no cell has the shape of its left graph")
        self.warn(f"apply {rule.name} matched nothing at step {self.step}{why}")

    def run_item(self, item: PlanItem) -> None:
        """Run one kept step item."""
        if item.kind == "integrate":
            self._integrate(item)
        elif item.kind == "apply":
            self._apply(item)
        else:
            self.run_kernel(item)
            if item.force:
                self._force_fresh = True

    # -------------------------------------------------------------- stability

    def _probe(self, item: PlanItem) -> None:
        """Run a force item for the stability estimate (not counted in the report)."""
        assert item.kernel is not None
        item.kernel.run(self.gmap, self.kernel_params())

    def stiffness_bound(self) -> StiffnessBound | None:
        """The Gershgorin bound of a rewriting scene with an explicit integrator (made on
        first use), or None."""
        if not self._bound_made:
            self._bound_made = True
            integ = self.plan.integrator
            explicit = integ is not None and not INTEGRATORS[integ].needs_jacobian
            self._bound = stiffness_bound(self) if explicit and self.plan.has_apply else None
        return self._bound

    def stability_check(self, step: int, bound: bool = True) -> Stability:
        """Estimate the stable time step (Lanczos) and warn when dt is above the limit; with
        ``bound``, also recompute the Gershgorin bound's row sums of a rewriting scene, which
        later rewrites patch."""
        est = estimate_stability(self.plan, self.gmap, self.params, self.dt,
                                 self._probe, step, self._warm)
        rows = self.stiffness_bound() if bound else None
        if rows is not None:
            try:
                rows.compute()
            except DERIVATIVE_ERRORS:  # a derivative kernel that does not compile: no bound
                self._bound = None
        self.report.stability.append(est)
        if not est.ok:
            self.warn(f"dt = {self.dt:.4g} s is above the stability limit at step {step}: "
                      f"{est.describe()}; use a smaller --dt or --dt auto")
        return est

    def _run_fused(self, seg: FusedRun) -> None:
        ke = seg.program.run(self.gmap, self.kernel_params())
        if seg.program.bad.any() or not math.isfinite(ke):
            self._fused_divergence(seg)
        if seg.integrate is not None:
            self._ke = ke
            self._force_fresh = False
        else:
            self._force_fresh = True

    def _fused_divergence(self, seg: FusedRun) -> None:
        """Name the first item of a fused run that wrote NaN/Inf, as the unfused run does
        (a value a later item of the step overwrote is reported without cells)."""
        bad = seg.program.bad
        for item, count in zip(seg.items, bad, strict=False):
            self._fused_bad(item, count)
        if seg.integrate is not None:
            self._check_finite(seg.integrate.name, ("pos", "vel"))
        for item, count in zip(seg.after, bad[len(seg.items):], strict=True):
            self._fused_bad(item, count)

    def _fused_bad(self, item: PlanItem, bad: int) -> None:
        """Raise for a fused item that wrote ``bad`` (> 0) NaN/Inf values."""
        if bad:
            self._check_finite(item.name, item.writes)
            names = sorted(item.writes)
            raise self._diverged(f"{', '.join(names)} got NaN/Inf values from "
                                 f"{item.name} (overwritten later in the step)",
                                 item.name, names[0], np.empty(0, dtype=np.int64))


def _merged(mask: np.ndarray, before: np.ndarray | None) -> np.ndarray:
    """``mask`` (bool (darts,)) or'ed with ``before`` (bool, of an earlier, smaller or
    equal size of the G-map: the darts a later rewrite added are not in it)."""
    if before is not None:
        n = min(mask.size, before.size)
        mask[:n] |= before[:n]
    return mask
