"""``gmrules explain``: a scene's plan as text.

For each init and step item: its orbit, rows, reads and writes, and why it was kept or
skipped; the hoisted invariants, the fused loops, the stability estimate and the run.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from gmrules.engine.compile.fused_step import FusedRun, fused_runs
from gmrules.engine.gmap import GMap
from gmrules.engine.run.options import FUSE_MIN_STEPS, RunOptions
from gmrules.engine.run.runner import Runner
from gmrules.engine.run.scene import FIXED, SceneSetup, format_param
from gmrules.engine.run.scheduler import PlanItem
from gmrules.engine.run.solve import resolve_options
from gmrules.physics.integrators import INTEGRATORS
from gmrules.rules import ast
from gmrules.rules.ir import CLOCK

__all__ = ["explain"]


def _names(names: Any) -> str:
    return ", ".join(sorted(names)) or "-"


def _item_line(k: int, item: PlanItem, gmap: GMap) -> str:
    if item.lowered is not None:
        what = f"{item.kind} on {gmap.orbit_name(item.lowered.orbit)}"
        rows = gmap.count_cells(item.lowered.orbit)
    elif item.kind == "integrate":
        integ = INTEGRATORS[item.name]
        what = (f"integrate (built-in, Newton on the Jacobian, order {integ.order})"
                if integ.needs_jacobian else
                f"integrate (built-in, order {integ.order}, {integ.stages} stage(s))")
        rows = gmap.count_cells("vertex")
    elif item.kind == "apply" and item.rule is not None:
        what, rows = _apply_what(item, gmap)
    elif item.parts:
        what, rows = f"apply program ({len(item.parts)} rules, one event)", 0
    else:
        what, rows = item.kind, 0
    head = (f"  {k}. {item.name:<18} {what:<28} rows {rows:<7} reads {_names(item.reads)}; "
            f"writes {_names(item.writes)}")
    if item.skipped is not None:
        return f"{head}\n       SKIPPED: {item.skipped}"
    notes = [f"{k}) {p.name:<16} {_apply_what(p, gmap)[0]}; reads {_names(p.reads)}; writes "
             f"{_names(p.writes)}" for k, p in enumerate(item.parts, 1)]
    if item.parts:
        notes.append("in order, each on the G-map the one before left; then init re-runs "
                     "once on every touched cell and dt is checked once")
    if item.force:
        notes.append("force item (re-run at the integrator's stages)")
    if item.kernel is not None and item.kernel.hoisted:
        notes.append(f"{item.kernel.hoisted} hoisted subexpression(s)")
    clock = sorted(n for n, (_, key) in CLOCK.items()
                   if item.kernel is not None and key in item.kernel.impl.ir.params)
    if clock:
        notes.append(f"reads the clock ({', '.join(clock)}): never hoisted; a force item "
                     "reads the stage time")
    if item.why:
        notes.append(f"kept: {item.why}")
    return head + "".join(f"\n       {n}" for n in notes)


def _options_line(item: PlanItem, params: dict[str, float]) -> str:
    """The options of a Newton integrator (``integrate NAME(key=value)`` over its defaults),
    as a note line; empty for other items."""
    integ = INTEGRATORS.get(item.name) if item.kind == "integrate" else None
    if integ is None or not integ.needs_jacobian:
        return ""
    options = resolve_options(integ, item.node, params)
    return "\n       options: " + ", ".join(f"{k} = {v:g}" for k, v in options.items())

def _apply_what(item: PlanItem, gmap: GMap) -> tuple[str, int]:
    """How one topological rule is applied (mode and hook orbit), and its candidate rows."""
    assert item.rule is not None
    hook = item.rule.hooks[0].orbit if item.rule.hooks else None
    orbit = _hook_orbit(hook, gmap.dim) if hook else ()
    mode = getattr(item.node, "mode", "all")
    at = " at ..." if getattr(item.node, "at", None) is not None and mode == "once" else ""
    return f"apply ({mode}{at}) on {gmap.orbit_name(orbit)}", \
        gmap.count_cells(orbit) if orbit else 0


def _fusion_lines(runner: Runner) -> list[str]:
    """How the step's loops are fused (``explain``)."""
    run = runner.setup.run
    steps = runner.opt.steps if runner.opt.steps is not None else (run.steps if run else 0)
    fuse = runner.opt.fuse
    when = {True: "on", False: "off"}.get(fuse) if fuse is not None else (
        f"auto: {'on' if steps >= FUSE_MIN_STEPS else 'off'} for {steps} steps "
        f"(on from {FUSE_MIN_STEPS})")
    if fuse is False or runner.plan.backend != "numba":
        return [f"fused step: off ({'--fuse off' if fuse is False else 'numpy back end'})"]
    integ = INTEGRATORS.get(runner.plan.integrator or "")
    if integ is not None and integ.needs_jacobian:
        return [f"fused step: off ({integ.name} runs the force items at states of its own)"]
    runs = [s for s in fused_runs(runner.plan.active, runner.gmap) if isinstance(s, FusedRun)]
    if not runs:
        return ["fused step: nothing to fuse (no numba kernels in the step)"]
    out = [f"fused step ({when}; bit for bit the unfused step):"]
    for k, seg in enumerate(runs, 1):
        names = ", ".join(i.name for i in seg.all_items)
        out.append(f"  run {k}: {names} -> {len(seg.program.groups)} loop(s)")
        out += [f"    {line}" for line in seg.describe(runner.gmap.orbit_name)]
    return out


def _hook_orbit(ref: Any, dim: int) -> tuple[int, ...]:
    """Sorted alpha indices of an AST orbit reference (``_`` dropped)."""
    return tuple(sorted(a for a in ast.resolve_orbit(ref, dim) if a is not None))


def explain(setup: SceneSetup, options: RunOptions | None = None) -> str:
    """The plan of a scene as text (what ``gmrules explain`` prints).

    The init items are run once on the scene's G-map, so that the stability estimate sees
    the masses and stiffnesses they compute; nothing is written, so an output path that
    holds a file gmrules did not write is no reason to refuse (``run`` refuses it).
    """
    runner = Runner(setup, replace(options or RunOptions(), overwrite=True))
    runner.run_init()
    runner.choose_dt()
    est = runner.stability_check(0, bound=False)
    plan, gmap = runner.plan, runner.gmap
    counts = ", ".join(f"{c} {n}" for n, c in zip(("vertices", "edges", "faces", "volumes"),
                                                  gmap.n_cells().values(), strict=False))
    lines = [f"scene {setup.name} ({setup.path})",
             f"mesh {setup.mesh}: {gmap.dim}-G-map, {gmap.n_darts} darts, {counts}",
             "params: " + (", ".join(f"{k} = {format_param(v)}" for k, v in runner.params.items())
                           or "none"),
             f"back end: {_names({i.kernel.backend for i in plan.init + plan.step if i.kernel})}"]
    if setup.fix:
        lines.append(f"fixed vertices: {int(np.count_nonzero(gmap.values(FIXED)))}")
    lines.append("init (once, then on the cells each rewrite touches):")
    for k, item in enumerate(plan.init, 1):
        lines.append(_item_line(k, item, gmap))
        if plan.has_apply and plan.rerun_reason(item):
            lines.append(f"      not re-run after a rewrite: {plan.rerun_reason(item)}")
        elif plan.has_apply and plan.rerun_inputs(item):
            lines.append(f"      re-run after a rewrite: {plan.rerun_inputs(item)}")
    if not plan.init:
        lines.append("  (none)")
    lines.append("step:")
    lines += [_item_line(k, i, gmap) + _options_line(i, runner.params)
              for k, i in enumerate(plan.step, 1)] or ["  (none)"]
    lines.append("hoisted (invariant during a step, computed once per topology): "
                 + (_names(plan.hoisted)))
    lines += _fusion_lines(runner)
    lines.append(f"stability: {est.describe()}")
    run = setup.run
    if run is None:
        lines.append("run: none (0 steps)")
    else:
        out = (f", every {run.every or 1} -> {run.path} write {_names(run.write)} "
               "(first frame at t = 0)") if run.path else ", no output"
        lines.append(f"run: {run.steps} steps{out}")
    lines.extend(f"warning: {w}" for w in runner.report.warnings)
    return "\n".join(lines)
