"""What a run did: per-item counts and times, outputs, stability estimates, warnings.

A run returns a :class:`RunReport` (library code never prints); ``gmrules run --report``
prints :meth:`RunReport.format` and ``--json`` prints :meth:`RunReport.as_json`.
"""

from __future__ import annotations

import html
import math
import statistics
from dataclasses import dataclass, field
from typing import Any

from gmrules.engine.run.stability import Stability

__all__ = ["RuleStats", "RunReport"]


@dataclass
class RuleStats:
    """Counts and times of one item.

    Attributes:
        rows: rows of its last call (for ``apply``: its ``ApplyReport.matches``, the
            candidates ``at`` selected that matched and whose guard held).
        calls: number of calls (integrator stages included).
        ms: measured wall time of the calls timed one by one, ms.
        applied: matches rewritten (``apply`` only).
        est_calls: of ``calls``, those run inside a fused step, which are not timed one by
            one (the steps run unfused, one in
            :data:`~gmrules.engine.run.options.TIMED_EVERY`, are).
        est_ms: their estimated share of the fused step's measured time, ms: split among
            its items in proportion to their timed means.
    """

    rows: int = 0
    calls: int = 0
    ms: float = 0.0
    applied: int = 0
    est_calls: int = 0
    est_ms: float = 0.0

    @property
    def total_ms(self) -> float:
        """Measured plus estimated time, ms."""
        return self.ms + self.est_ms

    @property
    def mean_ms(self) -> float:
        """Mean time of the calls timed one by one, ms (0 when none was)."""
        timed = self.calls - self.est_calls
        return self.ms / timed if timed > 0 else 0.0

    def as_json(self) -> dict[str, Any]:
        """``rows``, ``calls``, ``ms`` (measured + estimated), ``ms_measured``,
        ``ms_estimated`` (whether ``ms`` holds an estimate) and ``applied``."""
        return {"rows": self.rows, "calls": self.calls, "ms": self.total_ms,
                "ms_measured": self.ms, "ms_estimated": self.est_calls > 0,
                "applied": self.applied}


@dataclass
class RunReport:
    """What a run did.

    Attributes:
        scene: scene name.
        steps: steps done in total (a resumed run counts the steps before it).
        start_step: the step the run started at (0, or the checkpoint's).
        dt: time step, s.
        t: simulated time at the end, s.
        wall_s: wall time of the whole run, s.
        compile_s: kernel compile time, s.
        step_ms: wall time of each step of this run, ms.
        rules: item name -> counts and times (init items as ``init:NAME``).
        skipped: skipped step item -> reason.
        hoisted: invariant embeddings read by kept step items.
        outputs: files written (frames and indexes).
        checkpoints: checkpoint files written.
        stability: estimates (the first, then one per topological change).
        warnings: warnings, in order.
        backend: the kernels' back end.
        fused: the fused step's loops, one line each (empty when the step is not fused).
        threads: numba's thread count during the run.
        fused_ms: measured wall time inside the fused functions, ms (their items' shares
            are the estimates of :attr:`RuleStats.est_ms`).
        fused_calls: calls of the fused functions.
        solver: the time integrator's statistics: ``integrator``, ``order``, ``stages``
            (force evaluations per step) and ``force_evaluations`` (in all); empty
            without a built-in integrator.  A Jacobian-based one (``static``,
            ``implicit_euler``) adds ``iterations`` (Newton, all steps), ``residual`` (the
            last step's final residual norm), ``linear_solves`` (all steps),
            ``max_iterations_per_step`` and ``linear_solver`` (``direct``, ``cg``...).
        diverged: what stopped a diverging run (see :meth:`set_diverged`), else None.
        params: the parameter values the run used (a vec3 parameter as three numbers).
    """

    scene: str
    steps: int = 0
    start_step: int = 0
    dt: float = 0.0
    t: float = 0.0
    wall_s: float = 0.0
    compile_s: float = 0.0
    step_ms: list[float] = field(default_factory=list)
    rules: dict[str, RuleStats] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    hoisted: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    checkpoints: list[str] = field(default_factory=list)
    stability: list[Stability] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    backend: str = "numba"
    fused: list[str] = field(default_factory=list)
    threads: int = 1
    fused_ms: float = 0.0
    fused_calls: int = 0
    solver: dict[str, Any] = field(default_factory=dict)
    diverged: dict[str, Any] | None = None
    params: dict[str, Any] = field(default_factory=dict)

    def step_ms_summary(self) -> dict[str, float]:
        """``{"median", "min", "max"}`` of the step times, ms (zeros for no step)."""
        if not self.step_ms:
            return {"median": 0.0, "min": 0.0, "max": 0.0}
        return {"median": statistics.median(self.step_ms), "min": min(self.step_ms),
                "max": max(self.step_ms)}

    def set_diverged(self, step: int, t: float | None, rule: str | None,
                     embedding: str | None, cells: list[int], message: str,
                     last_good: str | None) -> None:
        """Record a divergence (the fields of
        :class:`~gmrules.engine.errors.DivergenceError`; ``t`` in s)."""
        self.diverged = {"step": step, "t": t, "rule": rule, "embedding": embedding,
                         "cells": cells, "message": message, "last_good": last_good}

    def as_json(self) -> dict[str, Any]:
        """The object ``gmrules run --json`` prints: everything :meth:`format` shows
        (non-finite numbers become null, so that the text is strict JSON)."""
        return {
            "scene": self.scene,
            "steps": self.steps,
            "start_step": self.start_step,
            "dt": self.dt,
            "t": self.t,
            "wall_s": self.wall_s,
            "compile_s": self.compile_s,
            "backend": self.backend,
            "threads": self.threads,
            "step_ms": self.step_ms_summary(),
            "rules": {k: v.as_json() for k, v in self.rules.items()},
            "skipped": dict(self.skipped),
            "hoisted": list(self.hoisted),
            "fused": list(self.fused),
            "fused_ms": self.fused_ms,
            "fused_calls": self.fused_calls,
            "stability": [_stability_json(st) for st in self.stability],
            "solver": {k: _finite(v) for k, v in self.solver.items()},
            "warnings": list(self.warnings),
            "outputs": list(self.outputs),
            "checkpoints": list(self.checkpoints),
            "params": {k: list(v) if isinstance(v, tuple) else v
                       for k, v in self.params.items()},
            "diverged": None if self.diverged is None else
            {k: _finite(v) for k, v in self.diverged.items()},
        }

    def format(self) -> str:
        """The text ``gmrules run --report`` prints."""
        s = self.step_ms_summary()
        lines = [f"scene {self.scene}: {self.steps - self.start_step} steps "
                 f"(to step {self.steps}), dt = {self.dt:.4g} s, t = {self.t:.4g} s",
                 f"wall {self.wall_s:.3f} s, compile {self.compile_s:.3f} s, step ms median "
                 f"{s['median']:.3f} (min {s['min']:.3f}, max {s['max']:.3f}), back end "
                 f"{self.backend}"]
        width = max((len(k) for k in self.rules), default=4)
        lines.append(f"  {'rule':<{width}}  {'rows':>8}  {'calls':>7}  {'ms':>11}")
        for name, st in self.rules.items():
            extra = f"  applied {st.applied}" if st.applied else ""
            ms = f"{'~' if st.est_calls else ''}{st.total_ms:.3f}"
            lines.append(f"  {name:<{width}}  {st.rows:>8}  {st.calls:>7}  {ms:>11}{extra}")
        if any(st.est_calls for st in self.rules.values()):
            lines.append(f"  ~ estimated: the fused loops took {self.fused_ms:.3f} ms (measured) "
                         f"in {self.fused_calls} calls, split among their rules in proportion "
                         "to the rules' times on the steps run one by one")
        for name, why in self.skipped.items():
            lines.append(f"  skipped {name}: {why}")
        if self.hoisted:
            lines.append(f"  hoisted (invariant): {', '.join(self.hoisted)}")
        lines.extend(f"  fused {line}" for line in self.fused)
        if self.solver:
            lines.append("  solver: " + ", ".join(
                f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                for k, v in self.solver.items()))
        for st in self.stability:
            lines.append(f"  stability at step {st.step}: {st.describe()}")
        lines.extend(f"  output {p}" for p in self.outputs)
        lines.extend(f"  checkpoint {p}" for p in self.checkpoints)
        return "\n".join(lines)


    def _repr_html_(self) -> str:
        """A notebook's view: the summary of :meth:`format`, the per-rule table, outputs
        and warnings."""
        e = html.escape
        s = self.step_ms_summary()
        head = (f"<p>scene {e(self.scene)}: {self.steps - self.start_step} steps (to step "
                f"{self.steps}), dt = {self.dt:.4g} s, t = {self.t:.4g} s; wall "
                f"{self.wall_s:.3f} s, compile {self.compile_s:.3f} s, step ms median "
                f"{s['median']:.3f}</p>")
        rows = ["<tr><th>rule</th><th>rows</th><th>calls</th><th>ms</th><th>applied</th></tr>"]
        for name, st in self.rules.items():
            ms = f"{'~' if st.est_calls else ''}{st.total_ms:.3f}"
            rows.append(f"<tr><td>{e(name)}</td><td>{st.rows}</td><td>{st.calls}</td>"
                        f"<td>{ms}</td><td>{st.applied}</td></tr>")
        items = [f"<li>output {e(p)}</li>" for p in self.outputs]
        items += [f"<li>warning: {e(w)}</li>" for w in self.warnings]
        return (f"<div>{head}<table>{''.join(rows)}</table>"
                + (f"<ul>{''.join(items)}</ul>" if items else "") + "</div>")


def _finite(x: Any) -> Any:
    """``x``, or None for a float NaN or ±Inf (JSON has no such numbers)."""
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _stability_json(st: Stability) -> dict[str, Any]:
    """One stability estimate as JSON (what its text line says, and the line)."""
    return {"step": st.step, "integrator": st.integrator, "omega_max": _finite(st.omega_max),
            "damping": _finite(st.damping), "dt_limit": _finite(st.dt_limit), "dt": st.dt,
            "ok": st.ok, "note": st.note, "text": st.describe()}
