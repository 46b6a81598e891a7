"""What a run did: per-item counts and times, outputs, stability estimates, warnings.

A run returns a :class:`RunReport` (library code never prints); ``gmrules run --report``
prints :meth:`RunReport.format` and ``--json`` prints :meth:`RunReport.as_json`.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from typing import Any

from gmrules.engine.run.stability import Stability

__all__ = ["RuleStats", "RunReport"]


@dataclass
class RuleStats:
    """Counts and times of one item.

    Attributes:
        rows: rows of its last call (matches for ``apply``).
        calls: number of calls (integrator stages included).
        ms: total wall time, ms.  Calls inside a fused step are not timed one by one: each
            counts as the mean of the item's timed calls (the steps run unfused, one in
            :data:`~gmrules.engine.run.options.TIMED_EVERY`).
        applied: matches rewritten (``apply`` only).
    """

    rows: int = 0
    calls: int = 0
    ms: float = 0.0
    applied: int = 0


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

    def step_ms_summary(self) -> dict[str, float]:
        """``{"median", "min", "max"}`` of the step times, ms (zeros for no step)."""
        if not self.step_ms:
            return {"median": 0.0, "min": 0.0, "max": 0.0}
        return {"median": statistics.median(self.step_ms), "min": min(self.step_ms),
                "max": max(self.step_ms)}

    def as_json(self) -> dict[str, Any]:
        """The object ``gmrules run --json`` prints."""
        return {
            "steps": self.steps,
            "dt": self.dt,
            "wall_s": self.wall_s,
            "compile_s": self.compile_s,
            "step_ms": self.step_ms_summary(),
            "rules": {k: {"rows": v.rows, "calls": v.calls, "ms": v.ms}
                      for k, v in self.rules.items()},
            "skipped": dict(self.skipped),
            "hoisted": list(self.hoisted),
            "outputs": list(self.outputs),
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
        lines.append(f"  {'rule':<{width}}  {'rows':>8}  {'calls':>7}  {'ms':>10}")
        for name, st in self.rules.items():
            extra = f"  applied {st.applied}" if st.applied else ""
            lines.append(f"  {name:<{width}}  {st.rows:>8}  {st.calls:>7}  {st.ms:>10.3f}{extra}")
        for name, why in self.skipped.items():
            lines.append(f"  skipped {name}: {why}")
        if self.hoisted:
            lines.append(f"  hoisted (invariant): {', '.join(self.hoisted)}")
        lines.extend(f"  fused {line}" for line in self.fused)
        for st in self.stability:
            lines.append(f"  stability at step {st.step}: {st.describe()}")
        lines.extend(f"  output {p}" for p in self.outputs)
        lines.extend(f"  checkpoint {p}" for p in self.checkpoints)
        return "\n".join(lines)
