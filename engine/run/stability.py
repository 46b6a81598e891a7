"""Stable time steps of a scene's explicit integrator (DESIGN.md §4.4).

:func:`estimate_stability` measures the highest angular frequency ω_max and the highest
damping rate of the step's force items by power iteration on finite-difference products
(no knowledge of the force rules is needed, only that they read ``pos``/``vel`` and write
``force``), and compares the time step with the integrator's limit
(:func:`gmrules.physics.stability.critical_dt`).  The runner redoes it after every
topological change, starting from the previous estimate's vectors mapped to the new vertices
(:class:`WarmStart`, a Lanczos iteration: :func:`gmrules.physics.stability.lanczos`), when
the Gershgorin bound of :mod:`gmrules.engine.run.stability_bound` on the rows the rewrite
touched does not prove the time step stable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from gmrules.engine.errors import SceneError
from gmrules.engine.gmap import GMap
from gmrules.engine.run.scene import FIXED
from gmrules.engine.run.scheduler import Plan, PlanItem
from gmrules.physics.integrators import INTEGRATORS
from gmrules.physics.stability import critical_dt, fd_matvec, lanczos

__all__ = ["AUTO_DT_FRACTION", "Stability", "WarmStart", "choose_dt", "estimate_stability",
           "inverse_masses", "vertex_arrays"]

AUTO_DT_FRACTION = 0.9
"""``dt="auto"`` picks this fraction of the estimated stability limit."""

STATIC = "static"
"""The integrator whose steps are load steps: dt only advances the clock."""

STATIC_DT = 1.0
"""The time step (s) of a static scene that declares none (one load step per second)."""

WARM_ITERS = 20
"""Most products of a warm-started estimate (Lanczos from the previous vectors)."""

COLD_ITERS = 30
"""Most products of a cold estimate (Lanczos from seeded noise).  Lanczos is never below the
power iteration with as many products (its Krylov space holds every power iterate), and on
the tearing cloth 30 products land within 1e-4 of ω_max where 50 power iterations were
0.7 % short (``tests/test_stability_warm.py``)."""

WARM_MIX = 0.1
"""Weight of the seeded noise added to a warm start (both unit vectors)."""


@dataclass
class Stability:
    """A stable-time-step estimate.

    Attributes:
        integrator: the built-in integrator, or None.
        omega_max: estimated highest angular frequency, rad/s (None: not estimated).
        dt_limit: the integrator's limit for ω_max and the damping rate, s (inf when both
            are 0; 0 for schemes with no stable step on undamped oscillations).
        dt: the time step in use, s.
        step: the step at which it was estimated.
        note: why there is no estimate, if so.
        damping: estimated highest damping rate, 1/s.
        bound: True when ``omega_max`` and ``damping`` are upper bounds (Gershgorin,
            :mod:`gmrules.engine.run.stability_bound`), not estimates: ``dt_limit`` is then
            a lower bound on the limit.
    """

    integrator: str | None
    omega_max: float | None
    dt_limit: float | None
    dt: float
    step: int = 0
    note: str = ""
    damping: float = 0.0
    bound: bool = False

    @property
    def ok(self) -> bool:
        """Whether dt is within the limit (True when there is no estimate)."""
        return self.dt_limit is None or self.dt <= self.dt_limit

    def describe(self) -> str:
        """One line for ``explain`` and warnings."""
        if self.omega_max is None:
            return f"no stability estimate: {self.note}"
        limit = "none (unconditionally unstable without damping)" if self.dt_limit == 0 \
            else f"{self.dt_limit:.4g} s"
        verdict = "ok" if self.ok else "ABOVE THE LIMIT"
        rel = "≤" if self.bound else "≈"
        damped = f", damping rate {rel} {self.damping:.4g} 1/s" if self.damping > 0 else ""
        how = " (Gershgorin bound)" if self.bound else ""
        limit = f"≥ {limit}" if self.bound and self.dt_limit != 0 else limit
        return (f"ω_max {rel} {self.omega_max:.4g} rad/s{damped}{how}, {self.integrator} "
                f"limit {limit}, dt = {self.dt:.4g} s: {verdict}")


@dataclass
class WarmStart:
    """The power-iteration vectors of the last estimate, to start the next one from.

    After a rewrite they are mapped to the new vertices through the darts: a vertex takes
    the component of the old vertex of any of its darts (a split vertex's parts both take
    the old one's), a vertex of new darts only gets zero.  The start only speeds the
    iteration up: it stops on the same convergence test, and noise is mixed in
    (:func:`gmrules.physics.stability.lanczos`).

    Attributes:
        labels: int array (darts,): dart -> vertex id when the vectors were computed.
        vectors: ``"pos"``/``"vel"`` -> float array (N, 3), unit, per vertex.
        iterations: ``"pos"``/``"vel"`` -> products used by the last estimate.
    """

    labels: np.ndarray | None = None
    vectors: dict[str, np.ndarray] = field(default_factory=dict)
    iterations: dict[str, int] = field(default_factory=dict)

    def start(self, gmap: GMap, which: str) -> np.ndarray | None:
        """The vector of ``which`` mapped to the current vertices (N, 3), or None."""
        vec = self.vectors.get(which)
        if vec is None or self.labels is None:
            return None
        now = gmap.cell_index("vertex").labels
        m = min(now.size, self.labels.size)
        old, new = self.labels[:m], now[:m]
        ok = (old >= 0) & (new >= 0) & (old < vec.shape[0])
        out = np.zeros((gmap.count_cells("vertex"), 3))
        out[new[ok]] = vec[old[ok]]
        return out

    def keep(self, gmap: GMap, vectors: dict[str, np.ndarray],
             iterations: dict[str, int]) -> None:
        """Remember an estimate's vectors, with the current dart -> vertex labels."""
        self.labels = gmap.cell_index("vertex").labels.copy()
        self.vectors, self.iterations = vectors, iterations


def vertex_arrays(gmap: GMap) -> tuple[np.ndarray, np.ndarray]:
    """(mass (N,), fixed (N,)) with mass 1 where no ``mass`` embedding exists."""
    n = gmap.count_cells("vertex")
    mass = np.asarray(gmap.values("mass"), dtype=np.float64) if "mass" in gmap.embeddings \
        else np.ones(n)
    fixed = np.asarray(gmap.values(FIXED), dtype=bool) if FIXED in gmap.embeddings \
        else np.zeros(n, dtype=bool)
    return mass, fixed


def inverse_masses(gmap: GMap) -> np.ndarray:
    """1/m per vertex, (N,) 1/kg: 0 for fixed vertices and where m ≤ 0 (no acceleration)."""
    mass, fixed = vertex_arrays(gmap)
    return np.where((mass > 0) & ~fixed, 1.0 / np.where(mass > 0, mass, 1.0), 0.0)


def estimate_stability(plan: Plan, gmap: GMap, params: dict[str, float], dt: float,
                       run_item: Callable[[PlanItem], None], step: int = 0,
                       warm: WarmStart | None = None) -> Stability:
    """Estimate ω_max and the damping rate of the force items at the current state, and the
    integrator's limit.

    Both come from power iterations on finite-difference products of the force items (so
    they hold for user-written forces): ω_max² = λ_max(M⁻¹ K) with K = −∂f/∂x, and the
    damping rate c = λ_max(M⁻¹ C) with C = −∂f/∂v (Voigt damping, viscosity).  The state is
    restored exactly afterwards (every embedding the force items write, ``pos`` and ``vel``).

    Args:
        plan: the plan (its force items and integrator).
        gmap: the G-map.
        params: parameter values.
        dt: the time step in use, s.
        run_item: runs one force item (the runner's, so times are counted).
        step: the step number, for the report.
        warm: start from (and update) the vectors of the previous estimate, e.g. after a
            rewrite; None: a cold start from seeded noise.
    """
    name = plan.integrator
    if name is None:
        note = "the step has no built-in integrator"
        return Stability(None, None, None, dt, step, note)
    if INTEGRATORS[name].needs_jacobian:
        what = "a static solve has no time step" if name == STATIC else \
            f"{name} is stable at any time step"
        return Stability(name, None, None, dt, step, f"{what} (solved with the Jacobian)")
    items = plan.force_items
    inv_mass = inverse_masses(gmap)
    if not items or not np.any(inv_mass > 0):
        return Stability(name, 0.0, critical_dt(0.0, name), dt, step)
    state = set().union(*(i.writes for i in items)) | {"pos", "vel"}
    saved = {n: gmap.values(n).copy() for n in state if n in gmap.embeddings}

    def force_of(which: str) -> Callable[[np.ndarray], np.ndarray]:
        def force_fn(u: np.ndarray) -> np.ndarray:
            gmap.set_values(which, u)
            for item in items:
                run_item(item)
            return np.asarray(gmap.values("force"), dtype=np.float64).copy()
        return force_fn

    vectors: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}

    def estimate(which: str) -> float:
        matvec = fd_matvec(force_of(which), saved[which].astype(np.float64))
        start = warm.start(gmap, which) if warm is not None else None
        res = (lanczos(matvec, inv_mass, inv_mass.size, COLD_ITERS) if start is None else
               lanczos(matvec, inv_mass, inv_mass.size, WARM_ITERS, start=start, mix=WARM_MIX))
        vectors[which], counts[which] = res.vector, res.iterations
        return res.omega

    try:
        with np.errstate(all="ignore"):
            omega = estimate("pos")
            rate = estimate("vel") ** 2 if "vel" in saved else 0.0
    finally:
        for n, values in saved.items():
            gmap.embedding(n).values = values
    if warm is not None:
        warm.keep(gmap, vectors, counts)
    if not (math.isfinite(omega) and math.isfinite(rate)):
        return Stability(name, None, None, dt, step, "the force items gave non-finite values")
    return Stability(name, omega, critical_dt(omega, name, rate), dt, step, damping=rate)


def choose_dt(want: float | str | None, plan: Plan, gmap: GMap, params: dict[str, float],
              probe: Callable[[PlanItem], None]) -> float:
    """The run's time step (s), also stored as ``params["dt"]``.

    Args:
        want: ``--dt``: seconds, ``"auto"`` (:data:`AUTO_DT_FRACTION` of the estimated
            limit) or None (``param dt``).
        plan, gmap, params, probe: as for :func:`estimate_stability`.

    A static scene needs no time step: without one (or with ``"auto"``) its steps are
    :data:`STATIC_DT` apart.

    Raises:
        SceneError: no time step for a scene that integrates, a time step that is not a
            positive number, or ``"auto"`` without an estimate (``implicit_euler``: any
            step is stable, so there is nothing to pick).
    """
    if isinstance(want, int | float) and not isinstance(want, bool):
        params["dt"] = float(want)
    if plan.integrator == STATIC and (want == "auto" or "dt" not in params):
        params["dt"], want = STATIC_DT, None
    elif want == "auto" and plan.integrator is not None and \
            INTEGRATORS[plan.integrator].needs_jacobian:
        raise SceneError(f"--dt auto cannot pick a time step: {plan.integrator} is stable at "
                         "any time step; give one (--dt SECONDS or param dt), chosen for "
                         "accuracy")
    if want == "auto":
        est = estimate_stability(plan, gmap, params, params.get("dt", 0.0), probe)
        if est.dt_limit is None or est.dt_limit == 0.0 or not math.isfinite(est.dt_limit):
            raise SceneError(f"--dt auto cannot pick a time step: {est.describe()}")
        params["dt"] = AUTO_DT_FRACTION * est.dt_limit
    if "dt" not in params:
        if plan.integrator is not None:
            raise SceneError("the scene needs a time step: declare 'param dt = ...' or "
                             "give --dt")
        params["dt"] = 0.0
    dt = float(params["dt"])
    if plan.integrator is not None and not (math.isfinite(dt) and dt > 0):
        raise SceneError(f"dt must be a positive number of seconds, got {dt}")
    return dt
