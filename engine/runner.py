"""The time loop: integrators, stability, divergence detection, outputs and checkpoints.

:func:`run_scene` sets a scene up, plans it and runs it; :class:`Runner` does the work and
returns a :class:`RunReport` (library code never prints: warnings go to the report and to
an optional callback).

One step runs the plan's kept step items in order (DESIGN.md §3.3, §4.3):

- a rule or whole assignment runs its kernel on every row;
- ``integrate NAME`` with a built-in integrator (:data:`gmrules.physics.integrators.
  INTEGRATORS`) calls ``step(x, v, t, dt, accel, fixed)`` on ``pos``/``vel``; ``accel(x, v)``
  writes x, v into ``pos``/``vel``, re-runs the force items (the kept items before
  ``integrate``) and returns ``force / mass``, zero on ``fixed`` vertices.  The first stage at
  the step's own state reuses the forces the step has just computed.  Force items must
  therefore *set* ``force`` (``force = ...`` first, then ``+=``), not only accumulate it;
- ``integrate RULE`` (an attribute rule) simply runs that rule;
- ``apply RULE`` rewrites the topology, re-runs the ``init`` items on the touched cells and
  re-estimates the stable time step.

Stability (§4.4): before the run, ω_max is estimated by power iteration on finite-difference
products of the force items (:func:`gmrules.physics.stability.fd_matvec`) at the initial
state, with 1/m on free vertices and 0 on fixed ones; the limit is ``stability_factor /
ω_max`` (:func:`~gmrules.physics.stability.critical_dt`).  A dt above it is a warning;
``dt="auto"`` takes 0.9 of it.  The estimate is redone after every topological change.

Divergence: after every item, the float embeddings it wrote are checked for NaN/Inf (a numba
kernel checks the values it writes as it writes them, so only a failed check costs a scan);
after every step the kinetic energy ``K = ½ Σ m |v|²`` (free vertices) is compared with its
running scale ``S = max(max of K up to ENERGY_WINDOW steps ago, K_floor)``, where
``K_floor = ½ M (L / T)²`` (M total mass, L the diagonal of the initial bounding box, T the
planned simulated time).  ``K > ENERGY_FACTOR · S`` (10⁶) is an energy blow-up: a stable
scheme's energy stays bounded or grows polynomially, while an unstable one multiplies it by
a constant factor per step, so a lag of 10 steps separates them.  Either stops the run with
:class:`~gmrules.engine.errors.DivergenceError` (step, rule, embedding, cells); the state at
the start of the failing step is written as a last frame.

Fusion (``RunOptions.fuse``): consecutive numba items of the step, with a single-stage
integrator right after them, run as one generated function
(:mod:`gmrules.engine.fused_step`), bit for bit the same as running them one by one.  One
step in :data:`TIMED_EVERY` (and the first) still runs them one by one, timed, for the
report's per-rule times.  By default a function never compiled before is compiled by a
worker process (:mod:`gmrules.engine.compile_worker`) while the steps run item by item.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gmrules.engine import bridge
from gmrules.engine.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from gmrules.engine.errors import DivergenceError, SceneError
from gmrules.engine.frames import FrameOutput
from gmrules.engine.fused_step import FusedRun, FusedStep, fused_runs
from gmrules.engine.gmap import GMap
from gmrules.engine.scene import FIXED, SceneSetup, setup_scene
from gmrules.engine.scheduler import PlanItem, build_plan
from gmrules.engine.stability import (
    Stability,
    estimate_stability,
    inverse_masses,
    vertex_arrays,
)
from gmrules.physics.fused import kinetic_energy
from gmrules.physics.integrators import INTEGRATORS

__all__ = ["AUTO_DT_FRACTION", "ENERGY_FACTOR", "ENERGY_WINDOW", "FUSE_MIN_STEPS", "TIMED_EVERY",
           "RuleStats", "RunOptions",
           "RunReport", "Runner", "Stability", "estimate_stability", "run_scene"]

ENERGY_FACTOR = 1e6
"""Kinetic energy above this many times its running scale is a blow-up."""

ENERGY_WINDOW = 10
"""The running scale is the largest kinetic energy at least this many steps old."""

AUTO_DT_FRACTION = 0.9
"""``dt="auto"`` picks this fraction of the estimated stability limit."""

FUSE_MIN_STEPS = 100
"""With ``fuse=None``, a run of this many steps or more runs its step fused."""

TIMED_EVERY = 100
"""A fused run times its items one by one on one step in this many (and on its first)."""

_MAX_CELLS = 8


# ------------------------------------------------------------------------------- report


@dataclass
class RuleStats:
    """Counts and times of one item.

    Attributes:
        rows: rows of its last call (matches for ``apply``).
        calls: number of calls (integrator stages included).
        ms: total wall time, ms.  Calls inside a fused step are not timed one by one: each
            counts as the mean of the item's timed calls (the steps run unfused, one in
            :data:`TIMED_EVERY`).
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


@dataclass
class RunOptions:
    """How to run a scene.

    Attributes:
        steps: total number of steps (default: the scene's ``run N steps``); a resumed run
            continues up to it.
        dt: a time step in s, ``"auto"`` (0.9 of the stability limit) or None (``param dt``).
        backend: ``numba`` or ``numpy``.
        out_dir: folder for outputs (default: the scene file's folder).
        checkpoint: checkpoint file to write every ``checkpoint_every`` steps and at the end.
        checkpoint_every: steps between checkpoints (default: the output's K, else 100).
        resume: checkpoint file to continue from.
        progress: ``progress(steps_done, steps_total)`` after each step.
        on_warning: called with each warning as it happens.
        energy_factor: see :data:`ENERGY_FACTOR`.
        energy_window: see :data:`ENERGY_WINDOW`.
        fuse: run consecutive numba items of the step (and a single-stage integrator
            after them) as one fused function (:mod:`gmrules.engine.fused_step`): True
            (compiled before the first fused step), False, or None: when the run has at
            least :data:`FUSE_MIN_STEPS` steps, with a function not compiled before
            compiled by a worker process while the run goes on item by item.
    """

    steps: int | None = None
    dt: float | str | None = None
    backend: str = "numba"
    out_dir: str | os.PathLike | None = None
    checkpoint: str | os.PathLike | None = None
    checkpoint_every: int | None = None
    resume: str | os.PathLike | None = None
    progress: Callable[[int, int], None] | None = None
    on_warning: Callable[[str], None] | None = None
    energy_factor: float = ENERGY_FACTOR
    energy_window: int = ENERGY_WINDOW
    fuse: bool | None = None


# ---------------------------------------------------------------------------- stability


# ------------------------------------------------------------------------------- runner


class _LastGood:
    """The state at the start of the current step, kept for the last good frame.

    Only what that frame writes is kept: the output's embeddings and ``pos`` (``pos`` and
    ``vel`` without an output), copied into buffers allocated once.  A step that may rewrite
    the topology keeps a whole copy of the G-map instead.  A fused step may keep them itself
    (the loop that first writes them copies them just before): then :meth:`kept_by`
    replaces :meth:`take`.
    """

    def __init__(self, runner: Runner) -> None:
        self.runner = runner
        run = runner.setup.run
        names = {"pos", *(run.write if run is not None and run.path else ("vel",))}
        self.names = tuple(sorted(n for n in names if n in runner.gmap.embeddings))
        self.buffers: dict[str, np.ndarray] = {}
        self.copy: GMap | None = None
        self._fused: FusedStep | None = None

    def take(self) -> None:
        self._fused = None
        g = self.runner.gmap
        if self.runner.plan.has_apply:
            self.copy = g.copy()
            return
        for name in self.names:
            values = g.values(name)
            buf = self.buffers.get(name)
            if buf is None or buf.shape != values.shape:
                buf = self.buffers[name] = np.empty_like(values)
            np.copyto(buf, values)

    def kept_by(self, program: FusedStep) -> None:
        """This step's state is the one ``program`` keeps (its ``keep`` is :attr:`names`)."""
        self._fused = program

    def gmap(self) -> GMap:
        """A G-map holding the kept state (a copy: the live one may hold NaN)."""
        if self.copy is not None:
            return self.copy
        g = self.runner.gmap.copy()
        buffers = self._fused.kept if self._fused is not None else self.buffers
        for name, buf in buffers.items():
            g.set_values(name, buf)
        return g


class Runner:
    """Runs one scene (use :func:`run_scene` unless you need the pieces).

    Args:
        setup: the scene (its G-map is modified in place).
        options: how to run it.
    """

    def __init__(self, setup: SceneSetup, options: RunOptions | None = None) -> None:
        self.setup = setup
        self.opt = options or RunOptions()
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
        self.energy: dict[str, Any] = {"window": [], "lagged_max": 0.0, "floor": 0.0}
        self.output: FrameOutput | None = None
        self._force_fresh = False
        self._ke: float | None = None  # kinetic energy from a fused integrator, this step
        self._resume_state: dict[str, Any] = {}
        self._last_good = _LastGood(self)
        self._segments: list[Any] | None = None
        self._force_run: FusedRun | None = None  # the force items, fused (multi-stage schemes)
        self._keeping: FusedRun | None = None  # the fused run that keeps the last good state
        self._pending = False  # fused functions not ready yet (compiling in the background)
        self._background = False  # compile fused functions in a worker process
        self._timed = True  # this step runs its items one by one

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

    def _count(self, key: str, rows: int, t0: float, applied: int = 0) -> None:
        st = self._stats(key)
        st.rows, st.calls, st.applied = rows, st.calls + 1, st.applied + applied
        st.ms += 1e3 * (time.perf_counter() - t0)

    def _check_finite(self, item_name: str, names: Any) -> None:
        embeddings = self.gmap.embeddings
        for name in names:
            emb = embeddings.get(name)
            if emb is None or emb.type in ("bool", "int"):
                continue
            values = self.gmap.values(name)
            if np.isfinite(values).all():
                continue
            bad = ~np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1)
            if bad.any():
                cells = np.flatnonzero(bad)
                raise self._diverged(f"{name} holds NaN/Inf after {item_name}", item_name,
                                     name, cells)

    # ------------------------------------------------------------------ items

    def run_kernel(self, item: PlanItem, key: str | None = None, check: bool = True) -> None:
        """Run a rule, assignment or integrate-rule item, count it and check its writes."""
        assert item.kernel is not None
        t0 = time.perf_counter()
        rows = item.kernel.run(self.gmap, self.params)
        self._count(key or item.name, rows, t0)
        if check and item.kernel.nonfinite != 0:
            self._check_finite(item.name, item.writes)

    def _accel(self, x0: np.ndarray, v0: np.ndarray) -> Callable[..., np.ndarray]:
        gmap, items = self.gmap, self.plan.force_items
        inv = inverse_masses(gmap)[:, None]

        def accel(x: np.ndarray, v: np.ndarray, t: float) -> np.ndarray:
            if not (self._force_fresh and x is x0 and v is v0):
                gmap.set_values("pos", x)
                gmap.set_values("vel", v)
                if self._force_run is not None and not self._timed:
                    self._run_fused(self._force_run)
                else:
                    for item in items:
                        self.run_kernel(item)
            self._force_fresh = False
            return np.asarray(gmap.values("force"), dtype=np.float64) * inv

        return accel

    def _integrate(self, item: PlanItem) -> None:
        integ = INTEGRATORS[item.name]
        if integ.fused is not None and self._force_fresh and self._fusable():
            self._integrate_fused(item, integ.fused)
            return
        x0 = np.asarray(self.gmap.values("pos"), dtype=np.float64)
        v0 = np.asarray(self.gmap.values("vel"), dtype=np.float64)
        _, fixed = vertex_arrays(self.gmap)
        accel = self._accel(x0, v0)
        t0 = time.perf_counter()
        with np.errstate(all="ignore"):
            x1, v1 = integ.step(x0, v0, self.t, self.dt, accel, fixed)
        self.gmap.set_values("pos", x1)
        self.gmap.set_values("vel", v1)
        self._count(item.name, x1.shape[0], t0)
        self._check_finite(item.name, ("pos", "vel"))

    def _fusable(self) -> bool:
        g = self.gmap
        return all(name in g.embeddings and g.embeddings[name].type == "vec3"
                   for name in ("pos", "vel", "force"))

    def _integrate_fused(self, item: PlanItem, fused: Callable[..., float]) -> None:
        """A single-stage scheme from the forces the step just computed: one in-place pass
        (bit for bit the array version), which also gives the kinetic energy."""
        g = self.gmap
        mass, fixed = vertex_arrays(g)
        t0 = time.perf_counter()
        pos, vel = g.values("pos"), g.values("vel")
        with np.errstate(all="ignore"):
            self._ke = float(fused(pos, vel, g.values("force"), mass, fixed, self.dt))
        self._force_fresh = False
        self._count(item.name, pos.shape[0], t0)
        self._check_finite(item.name, ("pos", "vel"))

    def _apply(self, item: PlanItem) -> None:
        assert item.rule is not None
        node = item.node
        t0 = time.perf_counter()
        rep = bridge.apply_topological(self.gmap, item.rule, self.setup.symbols,
                                       getattr(node, "mode", "all"), getattr(node, "at", None),
                                       self.params)
        applied = int(getattr(rep, "applied", 0))
        self._count(item.name, int(getattr(rep, "matches", 0)), t0, applied)
        if not applied:
            return
        self._force_fresh = False
        touched = getattr(rep, "touched", {}) or {}
        for name, rows in self.plan.rerun_init(self.gmap, self.params, touched).items():
            st = self._stats(f"init:{name}")
            st.rows, st.calls = rows, st.calls + 1
        self._check_finite(item.name, self.gmap.embeddings)
        self._stability_check(self.step)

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
        item.kernel.run(self.gmap, self.params)

    def _stability_check(self, step: int) -> Stability:
        est = estimate_stability(self.plan, self.gmap, self.params, self.dt,
                                 self._probe, step)
        self.report.stability.append(est)
        if not est.ok:
            self.warn(f"dt = {self.dt:.4g} s is above the stability limit at step {step}: "
                      f"{est.describe()}; use a smaller --dt or --dt auto")
        return est

    def _choose_dt(self) -> None:
        want = self.opt.dt
        if isinstance(want, int | float) and not isinstance(want, bool):
            self.params["dt"] = float(want)
        if want == "auto":
            self.dt = self.params.get("dt", 0.0)
            est = estimate_stability(self.plan, self.gmap, self.params, self.dt,
                                     self._probe)
            if est.dt_limit is None or est.dt_limit == 0.0 or not math.isfinite(est.dt_limit):
                raise SceneError(f"--dt auto cannot pick a time step: {est.describe()}")
            self.params["dt"] = AUTO_DT_FRACTION * est.dt_limit
        if "dt" not in self.params:
            if self.plan.integrator is not None:
                raise SceneError("the scene needs a time step: declare 'param dt = ...' or "
                                 "give --dt")
            self.params["dt"] = 0.0
        self.dt = float(self.params["dt"])
        if self.plan.integrator is not None and not (math.isfinite(self.dt) and self.dt > 0):
            raise SceneError(f"dt must be a positive number of seconds, got {self.dt}")

    # ----------------------------------------------------------------- energy

    def _kinetic(self) -> np.ndarray | None:
        if "vel" not in self.gmap.embeddings:
            return None
        mass, fixed = vertex_arrays(self.gmap)
        v = np.asarray(self.gmap.values("vel"), dtype=np.float64)
        if v.ndim != 2 or v.shape[0] != mass.shape[0]:
            return None
        return np.where(fixed, 0.0, 0.5 * mass * np.einsum("ij,ij->i", v, v))

    def _kinetic_total(self) -> float | None:
        """½ Σ m |v|² over the free vertices (J), None without a per-vertex ``vel``."""
        emb = self.gmap.embeddings.get("vel")
        if emb is None:
            return None
        mass, fixed = vertex_arrays(self.gmap)
        v = self.gmap.values("vel")
        if emb.type != "vec3" or v.shape[0] != mass.shape[0]:
            per_vertex = self._kinetic()
            return None if per_vertex is None else float(per_vertex.sum())
        return float(kinetic_energy(v, mass, fixed))

    def _energy_floor(self, total_steps: int) -> float:
        mass, fixed = vertex_arrays(self.gmap)
        pos = np.asarray(self.gmap.values("pos"), dtype=np.float64)
        length = float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0))) if pos.size else 1.0
        duration = max(total_steps, 1) * self.dt if self.dt > 0 else 1.0
        return 0.5 * float(mass[~fixed].sum()) * (max(length, 1e-12) / duration) ** 2

    def _check_energy(self) -> None:
        k = self._ke
        self._ke = None
        if k is None:
            k = self._kinetic_total()
            if k is None:
                return
        e = self.energy
        scale = max(e["lagged_max"], e["floor"])
        if scale > 0 and k > self.opt.energy_factor * scale:
            per_vertex = self._kinetic()
            assert per_vertex is not None
            cells = np.argsort(per_vertex)[::-1][:_MAX_CELLS]
            writer = self._velocity_writer()
            raise self._diverged(f"kinetic energy {k:.4g} J is more than "
                                 f"{self.opt.energy_factor:.0e} times its running scale "
                                 f"{scale:.4g} J (energy blow-up) after {writer}",
                                 writer, "vel", cells)
        e["window"].append(k)
        if len(e["window"]) > self.opt.energy_window:
            e["lagged_max"] = max(e["lagged_max"], e["window"].pop(0))

    # ----------------------------------------------------------------- divergence

    def _diverged(self, what: str, rule: str, embedding: str, cells: np.ndarray
                  ) -> DivergenceError:
        cells = np.asarray(cells)[:_MAX_CELLS]
        hint = ""
        last = self.report.stability[-1] if self.report.stability else None
        if last is not None and not last.ok:
            hint = f"; {last.describe()}: try --dt auto"
        msg = (f"the simulation diverged at step {self.step} (t = {self.t:.4g} s): {what}; "
               f"cells of {embedding}: {cells.tolist()}{hint}")
        return DivergenceError(msg, self.step, rule, embedding, cells)

    def _write_last_good(self, exc: DivergenceError, good: GMap, t: float) -> None:
        try:
            if self.output is not None:
                if self.output.last is not None and self.output.last[0] == t:
                    path = self.output.last[1]
                else:
                    path = self.output.write(t, good)
                self.report.outputs = list(self.output.files)
            else:
                from gmrules.engine.mesh_write import write_mesh

                folder = self._out_folder()
                folder.mkdir(parents=True, exist_ok=True)
                kept = sorted(set(self._last_good.names) - {"pos"})
                path = str(write_mesh(good, folder / f"{self.setup.name}_last_good.vtu",
                                      point_data=kept, cell_data=[]))
                self.report.outputs.append(path)
        except Exception as err:  # the divergence is the error to report; note the failure
            exc.args = (f"{exc.args[0]} (writing the last good state failed: {err})",)
            return
        exc.last_good = path
        exc.args = (f"{exc.args[0]}\nlast good state (step {exc.step}, t = {t:.4g} s) "
                    f"written to {path}",)

    # ---------------------------------------------------------------- outputs

    def _out_folder(self) -> Path:
        return Path(self.opt.out_dir) if self.opt.out_dir is not None else self.setup.folder

    def _open_output(self) -> None:
        run = self.setup.run
        if run is None or run.path is None:
            return
        rel = Path(run.path)
        path = rel if rel.is_absolute() else self._out_folder() / rel
        self.output = FrameOutput(path, tuple(run.write), self.gmap)

    def _write_frame(self) -> None:
        if self.output is not None:
            self.output.write(self.t, self.gmap)
            self.report.outputs = list(self.output.files)

    def _checkpoint(self) -> None:
        if self.opt.checkpoint is None:
            return
        state = {"energy": self.energy, "rng": None,
                 "output": self.output.state() if self.output is not None else None}
        ckpt = Checkpoint(self.gmap, self.step, self.t, self.dt, self.params, self.setup.name,
                          self.setup.source_hash, state)
        path = save_checkpoint(self.opt.checkpoint, ckpt)
        if path not in self.report.checkpoints:
            self.report.checkpoints.append(path)

    # ------------------------------------------------------------------- start

    def _resume(self) -> None:
        assert self.opt.resume is not None
        ckpt = load_checkpoint(self.opt.resume)
        if ckpt.scene != self.setup.name:
            raise SceneError(f"the checkpoint {self.opt.resume} is of scene '{ckpt.scene}', "
                             f"not '{self.setup.name}'")
        if ckpt.source_hash != self.setup.source_hash:
            self.warn(f"the scene's files changed since the checkpoint {self.opt.resume} "
                      "was written")
        changed = sorted(k for k, v in self.setup.params.items()
                         if k != "dt" and k in ckpt.params and ckpt.params[k] != v)
        if changed:
            self.warn(f"parameters {', '.join(changed)} differ from the checkpoint's; "
                      "the checkpoint's values are used")
        self.gmap = self.setup.gmap = ckpt.gmap
        self.params = dict(ckpt.params)
        self.step, self.t, self.dt = ckpt.step, ckpt.t, ckpt.dt
        self.energy = ckpt.state.get("energy", self.energy)
        self._resume_state = ckpt.state

    def _start(self, total: int) -> None:
        if self.opt.resume is not None:
            self._resume()
            self._open_output()
            out_state = self._resume_state.get("output")
            if self.output is not None and out_state:
                self.output.restore(out_state)
            self._stability_check(self.step)
            return
        self._run_init()
        self._choose_dt()
        self._stability_check(0)
        self.energy["floor"] = self._energy_floor(total)
        self._open_output()
        self._write_frame()

    def _run_init(self) -> None:
        for item in self.plan.init:
            self.run_kernel(item, f"init:{item.name}")
        # kernels check what they write; this covers declared defaults and mesh values
        self._check_finite("init", self.gmap.embeddings)

    # --------------------------------------------------------------------- loop

    def _one_step(self) -> None:
        t_good = self.t
        if self._pending:
            self._pending = not self._fused_ready()
        segments = self._segments
        self._timed = segments is None or self._pending or \
            (self.step - self.report.start_step) % TIMED_EVERY == 0
        if self._keeping is not None and not self._timed:
            self._last_good.kept_by(self._keeping.program)
        else:
            self._last_good.take()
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
            self._write_last_good(exc, self._last_good.gmap(), t_good)
            raise
        self.step += 1
        self.t = t_good + self.dt

    def _run_fused(self, seg: FusedRun) -> None:
        ke = seg.program.run(self.gmap, self.params)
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
        for item, bad in zip(seg.items, seg.program.bad, strict=True):
            if bad:
                self._check_finite(item.name, item.writes)
                names = sorted(item.writes)
                raise self._diverged(f"{', '.join(names)} got NaN/Inf values from "
                                     f"{item.name} (overwritten later in the step)",
                                     item.name, names[0], np.empty(0, dtype=np.int64))
        if seg.integrate is not None:
            self._check_finite(seg.integrate.name, ("pos", "vel"))

    def _fuse(self, total: int) -> None:
        fuse = self.opt.fuse
        if fuse is None:
            fuse = total - self.step >= FUSE_MIN_STEPS
        if not (fuse and self.plan.backend == "numba"):
            return
        keep = self._fused_keep()
        segments = fused_runs(self.plan.active, self.gmap, keep)
        runs = [s for s in segments if isinstance(s, FusedRun)]
        if not runs:
            return
        if keep:
            self._keeping = self._keeper(runs, keep)
        self._segments = segments
        forces = self.plan.force_items
        self._force_run = next((s for s in runs if s.integrate is None and s.items == forces
                                and forces), None)
        for seg in runs:
            self.report.fused += seg.describe(lambda o: _orbit_name(self.gmap, o))
        self._background = self.opt.fuse is None
        self._pending = not self._fused_ready()

    def _fused_ready(self) -> bool:
        """Whether every fused function can run (starting or polling background compiles;
        a failed one is a warning, and the step stays unfused)."""
        runs = [s for s in self._segments or () if isinstance(s, FusedRun)]
        states = [s.program.prepare(self.gmap, self.params, self._background) for s in runs]
        ready = all(states)
        failed = next((s.program.failed for s in runs if s.program.failed), None)
        if failed is not None:
            self.warn(f"the fused step could not be compiled ({failed}); the step runs "
                      "item by item")
            self._segments, self._force_run, self._keeping = None, None, None
            return True
        jobs = [s.program.job for s in runs if s.program.job is not None]
        if ready and jobs:
            seconds = max(j.seconds or 0.0 for j in jobs)
            self.report.fused.append(f"compiled in the background in {seconds:.1f} s; fused "
                                     f"from step {self.step}")
        return ready

    def _fused_keep(self) -> tuple[str, ...]:
        """What a fused run may keep for the last good frame: the kept names, unless the
        step rewrites the topology (a whole copy is kept then)."""
        if self.plan.has_apply:
            return ()
        return self._last_good.names

    def _keeper(self, runs: list[FusedRun], keep: tuple[str, ...]) -> FusedRun | None:
        """The fused run that keeps the last good state: one that can, when no item of
        the step outside it writes the kept embeddings."""
        run = next((s for s in runs if s.program.keeps), None)
        if run is None:
            return None
        inside = {id(i) for i in run.all_items}
        outside = [i for i in self.plan.active if id(i) not in inside]
        return None if any(set(keep) & i.writes for i in outside) else run

    def _count_fused(self) -> None:
        """Add the fused calls to the report: each at the mean time of the timed ones."""
        for seg in self._segments or ():
            if not isinstance(seg, FusedRun):
                continue
            calls = seg.program.calls - seg.counted
            seg.counted = seg.program.calls
            for item in seg.all_items:
                st = self._stats(item.name)
                mean = st.ms / st.calls if st.calls else 0.0
                st.calls += calls
                st.ms += calls * mean

    def _velocity_writer(self) -> str:
        for item in reversed(self.plan.active):
            if "vel" in item.writes:
                return item.name
        return "the step"

    def run(self) -> RunReport:
        """Run the scene to the end; returns the report.

        Raises:
            DivergenceError: NaN/Inf or an energy blow-up (the last good frame is written).
            GmrulesError: any problem of the scene.
        """
        t_start = time.perf_counter()
        run = self.setup.run
        total = self.opt.steps if self.opt.steps is not None else (run.steps if run else 0)
        every = run.every if run is not None and run.every else 1
        ck_every = self.opt.checkpoint_every or (run.every if run and run.every else 100)
        self._start(total)
        self.report.start_step = self.step
        self._fuse(total)
        try:
            while self.step < total:
                t0 = time.perf_counter()
                self._one_step()
                self.report.step_ms.append(1e3 * (time.perf_counter() - t0))
                if self.step % every == 0:
                    self._write_frame()
                if self.step % ck_every == 0:
                    self._checkpoint()
                if self.opt.progress is not None:
                    self.opt.progress(self.step, total)
            self._checkpoint()
        finally:
            for seg in self._segments or ():
                if isinstance(seg, FusedRun):
                    seg.program.release()
            self._count_fused()
            r = self.report
            r.steps, r.t, r.dt = self.step, self.t, self.dt
            r.compile_s = self.plan.compile_s + sum(
                s.program.compile_s for s in self._segments or () if isinstance(s, FusedRun))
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
    return Runner(setup, options).run()


# ------------------------------------------------------------------------------ explain


def _orbit_name(gmap: GMap, orbit: tuple[int, ...]) -> str:
    for name in ("vertex", "edge", "face", "volume", "component"):
        try:
            if gmap.orbit_type(name) == tuple(orbit):
                return name
        except ValueError:
            continue
    return "<" + ",".join(f"a{a}" for a in orbit) + ">"


def _names(names: Any) -> str:
    return ", ".join(sorted(names)) or "-"


def _item_line(k: int, item: PlanItem, gmap: GMap) -> str:
    if item.lowered is not None:
        what = f"{item.kind} on {_orbit_name(gmap, item.lowered.orbit)}"
        rows = gmap.count_cells(item.lowered.orbit)
    elif item.kind == "integrate":
        integ = INTEGRATORS[item.name]
        what = f"integrate (built-in, order {integ.order}, {integ.stages} stage(s))"
        rows = gmap.count_cells("vertex")
    elif item.kind == "apply" and item.rule is not None:
        hook = item.rule.hooks[0].orbit if item.rule.hooks else None
        orbit = _hook_orbit(hook, gmap.dim) if hook else ()
        what = f"apply ({getattr(item.node, 'mode', 'all')}) on {_orbit_name(gmap, orbit)}"
        rows = gmap.count_cells(orbit) if orbit else 0
    else:
        what, rows = item.kind, 0
    head = (f"  {k}. {item.name:<18} {what:<28} rows {rows:<7} reads {_names(item.reads)}; "
            f"writes {_names(item.writes)}")
    if item.skipped is not None:
        return f"{head}\n       SKIPPED: {item.skipped}"
    notes = []
    if item.force:
        notes.append("force item (re-run at the integrator's stages)")
    if item.kernel is not None and item.kernel.hoisted:
        notes.append(f"{item.kernel.hoisted} hoisted subexpression(s)")
    if item.why:
        notes.append(f"kept: {item.why}")
    return head + "".join(f"\n       {n}" for n in notes)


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
    runs = [s for s in fused_runs(runner.plan.active, runner.gmap) if isinstance(s, FusedRun)]
    if not runs:
        return ["fused step: nothing to fuse (no numba kernels in the step)"]
    out = [f"fused step ({when}; bit for bit the unfused step):"]
    for k, seg in enumerate(runs, 1):
        names = ", ".join(i.name for i in seg.all_items)
        out.append(f"  run {k}: {names} -> {len(seg.program.groups)} loop(s)")
        out += [f"    {line}" for line in seg.describe(lambda o: _orbit_name(runner.gmap, o))]
    return out


def _hook_orbit(ref: Any, dim: int) -> tuple[int, ...]:
    """Sorted alpha indices of an AST orbit reference (``_`` dropped)."""
    from gmrules.rules import ast

    return tuple(sorted(a for a in ast.resolve_orbit(ref, dim) if a is not None))


def explain(setup: SceneSetup, options: RunOptions | None = None) -> str:
    """The plan of a scene as text (what ``gmrules explain`` prints).

    The init items are run once on the scene's G-map, so that the stability estimate sees
    the masses and stiffnesses they compute; nothing is written.
    """
    runner = Runner(setup, options)
    runner._run_init()
    runner._choose_dt()
    est = runner._stability_check(0)
    plan, gmap = runner.plan, runner.gmap
    counts = ", ".join(f"{c} {n}" for n, c in zip(("vertices", "edges", "faces", "volumes"),
                                                  gmap.n_cells().values(), strict=False))
    lines = [f"scene {setup.name} ({setup.path})",
             f"mesh {setup.mesh}: {gmap.dim}-G-map, {gmap.n_darts} darts, {counts}",
             "params: " + (", ".join(f"{k} = {v:.6g}" for k, v in runner.params.items())
                           or "none"),
             f"back end: {_names({i.kernel.backend for i in plan.init + plan.step if i.kernel})}"]
    if setup.fix:
        lines.append(f"fixed vertices: {int(np.count_nonzero(gmap.values(FIXED)))}")
    lines.append("init (once, then on the cells each rewrite touches):")
    for k, item in enumerate(plan.init, 1):
        lines.append(_item_line(k, item, gmap))
        if plan.has_apply and plan.rerun_reason(item):
            lines.append(f"      not re-run after a rewrite: {plan.rerun_reason(item)}")
    if not plan.init:
        lines.append("  (none)")
    lines.append("step:")
    lines += [_item_line(k, i, gmap) for k, i in enumerate(plan.step, 1)] or ["  (none)"]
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
