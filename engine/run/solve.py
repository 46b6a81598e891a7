"""The step of a Jacobian-based integrator (``integrate static``, ``integrate implicit_euler``).

:class:`JacobianStep` wires a scheme of :mod:`gmrules.physics.solvers` to a run: the forces
of a state are the step's force items run there (``pos``/``vel`` written, the items run,
``force`` read), their Jacobian comes from a
:data:`~gmrules.engine.run.jacobian.JacobianProvider` chosen in :func:`provider_for` (the one
place that chooses it), the options come from ``integrate NAME(key=value)`` over the
integrator's defaults, and a failed solve becomes a
:class:`~gmrules.engine.errors.SolverError` (a divergence: the runner writes the state at
the start of the step).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gmrules.engine.errors import SceneError, SolverError
from gmrules.engine.gmap import GMap
from gmrules.engine.run.derived_jacobian import DerivedJacobian
from gmrules.engine.run.jacobian import JacobianProvider
from gmrules.engine.run.scheduler import PlanItem
from gmrules.engine.run.stability import vertex_arrays
from gmrules.physics.integrators import Integrator
from gmrules.physics.solvers import SolveError, SolveStats, System
from gmrules.rules import ast

__all__ = ["JacobianStep", "SolverTotals", "provider_for", "resolve_options"]

Force = Callable[[np.ndarray, np.ndarray], np.ndarray]

HINTS = {
    "singular": "fix some vertices (fix v.pos.x < ...) so that no rigid motion is free, and "
                "check that every free vertex is held by a force item",
    "no-free": "every vertex is fixed: loosen the fix condition",
    "not-converged": "raise maxiter or tol (integrate NAME(maxiter=100)), or use a smaller "
                     "dt (implicit_euler) or smaller load steps (static)",
    "diverged": "the load may have no equilibrium near the start (beyond the structure's "
                "limit); use smaller load steps or a smaller dt",
    "nonfinite": "a force item gives NaN/Inf near this state",
}
"""The hint of each :attr:`gmrules.physics.solvers.SolveError.reason`."""


@dataclass
class _RunView:
    """What the derived provider reads of a run: its G-map and live parameters."""

    gmap: GMap
    params: dict[str, float]


def provider_for(gmap: GMap, items: Sequence[PlanItem], force: Force,
                 params: dict[str, float]) -> JacobianProvider:
    """The Jacobian provider of the step's force ``items`` on ``gmap``: the compiler's
    (:mod:`gmrules.engine.run.derived_jacobian`, forward-mode derivatives of the force
    kernels), which follows topology changes itself.  ``force`` (the items run at a state)
    is what :class:`~gmrules.engine.run.fd_jacobian.FDJacobian`, the finite-difference
    reference, would take; ``params`` is the run's live parameter dict.

    Raises:
        SceneError: a force item whose Jacobian cannot be derived (names it and why).
    """
    del force  # the derived provider runs the force kernels itself
    return DerivedJacobian(_RunView(gmap, params), items)


def resolve_options(integ: Integrator, node: Any, params: dict[str, float]
                    ) -> dict[str, Any]:
    """The solver's keyword options: its defaults, then ``integrate NAME(key=value)``
    (numbers or parameters).

    Raises:
        SceneError: an unknown option, or a parameter value out of range.
    """
    out: dict[str, Any] = dict(integ.options)
    options = node.options if isinstance(node, ast.Integrate) else ()
    for key, expr in options:
        if key not in out:
            raise SceneError(f"integrate {integ.name}: no option '{key}' (its options are "
                             f"{', '.join(out) or 'none'})")
        value = params.get(expr.id) if isinstance(expr, ast.Name) else \
            getattr(expr, "value", None)
        value = float(value) if isinstance(value, int | float) else math.nan
        if key == "tol":
            ok = 0 < value < 1
        else:
            ok = value.is_integer() and value >= (1 if key == "maxiter" else 0)
        if not ok:
            raise SceneError(f"integrate {integ.name}: option {key} = {value:g} is out of "
                             "range (tol: between 0 and 1; maxiter: an integer >= 1; "
                             "direct_max: an integer >= 0)")
        out[key] = value if key == "tol" else int(value)
    return out


@dataclass
class SolverTotals:
    """The solver statistics of a run (the report's ``solver``).

    Attributes:
        iterations: Newton iterations, all steps.
        linear_solves: linear systems solved, all steps.
        residual: the last step's final residual norm (N static, N·s implicit).
        max_iterations: the most Newton iterations of one step.
        methods: the linear solvers used.
        last_residuals: the residual norms of the last step's iterates, the start first.
    """

    iterations: int = 0
    linear_solves: int = 0
    residual: float = 0.0
    max_iterations: int = 0
    methods: set[str] = field(default_factory=set)
    last_residuals: list[float] = field(default_factory=list)

    def add(self, stats: SolveStats) -> None:
        """Count one step's solve."""
        self.iterations += stats.iterations
        self.linear_solves += stats.linear_solves
        self.residual = stats.residual
        self.last_residuals = list(stats.residuals)
        self.max_iterations = max(self.max_iterations, stats.iterations)
        if stats.method:
            self.methods.add(stats.method)

    def as_dict(self) -> dict[str, Any]:
        """The report's entries."""
        return {"iterations": self.iterations, "residual": self.residual,
                "linear_solves": self.linear_solves,
                "max_iterations_per_step": self.max_iterations,
                "linear_solver": "+".join(sorted(self.methods)) or "-"}


class JacobianStep:
    """Runs one Jacobian-based integrator item of a run.

    Args:
        integ: the integrator (``needs_jacobian``).
        item: its plan item (its node holds the options).
        force_items: the step's force items.
        run_kernel: runs one force item (the run's, so that calls are counted and checked).
    """

    def __init__(self, integ: Integrator, item: PlanItem, force_items: Sequence[PlanItem],
                 run_kernel: Callable[[PlanItem], None]) -> None:
        self.integ = integ
        self.item = item
        self.items = list(force_items)
        self.run_kernel = run_kernel
        self.totals = SolverTotals()
        self._provider: JacobianProvider | None = None
        self._built_for: GMap | None = None

    def _force(self, gmap: GMap) -> Force:
        has_vel = "vel" in gmap.embeddings

        def force(x: np.ndarray, v: np.ndarray) -> np.ndarray:
            gmap.set_values("pos", x)
            if has_vel:
                gmap.set_values("vel", v)
            for item in self.items:
                self.run_kernel(item)
            return np.array(gmap.values("force"), dtype=np.float64)
        return force

    def provider(self, gmap: GMap, params: dict[str, float]) -> JacobianProvider:
        """The provider of this G-map (it follows the rewrites of the topology itself)."""
        if self._provider is None or self._built_for is not gmap:
            self._provider = provider_for(gmap, self.items, self._force(gmap), params)
            self._built_for = gmap  # the provider rebuilds its pattern after a rewrite
        view = getattr(self._provider, "state", None)
        if isinstance(view, _RunView):
            view.params = params  # this step's values, the clock's included
        return self._provider

    def run(self, gmap: GMap, params: dict[str, float], step: int, t: float, dt: float
            ) -> int:
        """One step on ``gmap``'s ``pos``/``vel``; returns the number of vertices.

        Raises:
            SolverError: the solve failed (its reason, residuals and a hint).
        """
        assert self.integ.solve is not None
        options = resolve_options(self.integ, self.item.node, params)
        mass, fixed = vertex_arrays(gmap)
        x0 = np.array(gmap.values("pos"), dtype=np.float64)
        v0 = self._velocities(gmap, x0)
        system = System(self._force(gmap), self.provider(gmap, params), mass, fixed)
        try:
            with np.errstate(all="ignore"):
                x1, v1, stats = self.integ.solve(x0, v0, t, dt, system, **options)
        except SolveError as exc:
            self._force(gmap)(x0, v0)  # the state (and forces) at the start of the step
            self.totals.add(exc.stats)
            raise self._error(exc, options, fixed, step, t) from None
        self.totals.add(stats)
        system.force(x1, v1)  # ``force`` at the solution: reactions on fixed vertices
        return x1.shape[0]

    def _velocities(self, gmap: GMap, x0: np.ndarray) -> np.ndarray:
        """The velocities (N, 3) m/s; zero without a ``vel`` embedding, which only the
        static solve (order 0) may lack."""
        if "vel" in gmap.embeddings:
            return np.array(gmap.values("vel"), dtype=np.float64)
        if self.integ.order > 0:
            raise SceneError(f"integrate {self.integ.name} needs velocities: declare "
                             "'embedding vel : vec3 on vertex = 0' (std/mass_spring does)")
        return np.zeros_like(x0)

    def _error(self, exc: SolveError, options: dict[str, Any], fixed: np.ndarray,
               step: int, t: float) -> SolverError:
        stats = exc.stats
        residuals = ", ".join(f"{r:.3g}" for r in stats.residuals[-6:]) or "none"
        hint = HINTS.get(exc.reason, "")
        if exc.reason == "singular" and not fixed.any():
            hint = "nothing is fixed, so rigid motions are free: " + hint
        msg = (f"integrate {self.integ.name} failed at step {step} (t = {t:.4g} s): {exc} "
               f"(Newton iterations {stats.iterations}, tol {options.get('tol', 0):g}, "
               f"last residuals {residuals}); hint: {hint}")
        return SolverError(msg, step, self.integ.name, exc.reason, stats.iterations,
                           stats.residual, t=t)
