"""A rigorous upper bound on ω_max and the damping rate, patched on the rows a rewrite touched.

The stable time step of an explicit integrator is limited by ω_max² = λ_max(M⁻¹K),
K = −∂f/∂x, and by the damping rate c = λ_max(M⁻¹C), C = −∂f/∂v (:mod:`.stability`).
Restricted to the free vertices (``inv_mass`` w > 0; a fixed vertex neither moves nor
counts), both matrices are W K and W C with W = diag(w), and by Gershgorin's theorem every
eigenvalue λ of a matrix B satisfies |λ| ≤ max_r Σ_c |B_rc| (the largest absolute row sum,
‖B‖_∞).  Row r = 3 i + a of W K is w_i times row r of K, so

    ω_max² ≤ max_{i free, a} w_i G_x[i, a],   c ≤ max_{i free, a} w_i G_v[i, a],

with G[i, a] = Σ_{j free, b} |K_{3i+a, 3j+b}| (N/m; N·s/m for C).  K is the sum of the
blocks the force rules' derivative kernels write (:mod:`gmrules.engine.compile.
backend_derivative`: per rule row, store s and read vertex k, a 3×3 block of ∂force/∂pos);
by the triangle inequality |Σ blocks| ≤ Σ |blocks|, so G is bounded by summing the absolute
entries of every block into its written vertex's row, reads of fixed vertices left out — no
matrix is assembled, and blocks that a later ``=`` store overwrites, if any, only make the
bound larger.  The bound needs no eigenvalue iteration and holds for any force rule whose
Jacobian is derived without chains (:class:`~gmrules.engine.run.derived_jacobian.
DerivedJacobian`; with chains, or rules without derivatives, there is no bound and the run
falls back to the finite-difference Lanczos estimate).  It is looser than the estimate (on
the tearing cloth at ``-p n=100``, ω bound / ω_max ≈ 1.14, c bound / c ≈ 1.43; the
symplectic Euler limit for the bounds is 0.71 ms where the estimate's is 0.86 ms, and
dt = 0.5 ms), so it decides
only one way: when the integrator's limit for the bounded ω and c is above dt, dt is proven
stable; otherwise the Lanczos estimate decides.

A rewrite changes only some rows: :meth:`StiffnessBound.patch` recomputes G on the vertices
written by a force rule's rows that read a dirty dart (the rows the init re-run would run,
:func:`gmrules.engine.compile.dirty.dirty_rows`) from every row writing them, and takes the
other vertices' G from the last computation through the darts (a vertex keeps the row sums
of the old vertex of any of its darts; their rows are unchanged: no dirty row writes them).
The patch costs the derivative kernels on those rows only.  Like the estimate, the bound is
one of a state: the untouched rows are those of the last whole computation (made with every
Lanczos estimate of a scene that rewrites), the touched ones those of now.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from gmrules.engine.compile.backend_derivative import DERIVATIVE_ERRORS, abs_row_sums
from gmrules.engine.compile.dirty import Change, changed_rows, dirty_rows, writers
from gmrules.engine.compile.reach import orbit_closure
from gmrules.engine.compile.topology import RowsTopology
from gmrules.engine.errors import SceneError
from gmrules.engine.run.derived_jacobian import DerivedJacobian
from gmrules.engine.run.stability import Stability, inverse_masses
from gmrules.physics.stability import critical_dt

if TYPE_CHECKING:
    from gmrules.engine.compile.backend_derivative import DerivativeProgram
    from gmrules.engine.run.derived_jacobian import RunState, _Part

__all__ = ["BoundRows", "StiffnessBound", "stiffness_bound"]

WRT = ("pos", "vel")
"""The inputs bounded: ``pos`` (K, for ω_max²) and ``vel`` (C, for the damping rate)."""


@dataclass
class BoundRows:
    """The row sums of the last computation, to patch from.

    Attributes:
        labels: int array (darts,): dart -> vertex id when the sums were computed.
        sums: ``"pos"``/``"vel"`` -> float array (N, 3): G[i, a] = Σ |entries| of row
            3 i + a of ∂force/∂wrt over the free vertices' columns (N/m, N·s/m).
    """

    labels: np.ndarray | None = None
    sums: dict[str, np.ndarray] = field(default_factory=dict)


class StiffnessBound:
    """The Gershgorin bound of a run's force items (see the module's docstring).

    Args:
        state: the run's state (``gmap``, ``params``, ``plan``; ``kernel_params()`` if it
            has one).
        jacobian: the derived Jacobian of its force items (not chained).
    """

    def __init__(self, state: RunState, jacobian: DerivedJacobian) -> None:
        self.state = state
        self.jacobian = jacobian
        self.rows = BoundRows()
        self._out: dict[int, np.ndarray] = {}  # a program's blocks of every row

    def _params(self) -> dict[str, float]:
        kp = getattr(self.state, "kernel_params", None)
        return kp() if callable(kp) else self.state.params

    def _programs(self) -> list[tuple[_Part, DerivativeProgram]]:
        return [(part, prog) for part in self.jacobian.parts
                for (target, wrt), prog in part.programs.items()
                if target == "force" and wrt in WRT and prog.cells]

    def _add(self, out: np.ndarray, part: _Part, prog: DerivativeProgram, free: np.ndarray,
             rows: RowsTopology | None, only: np.ndarray | None) -> None:
        """Add |blocks| of the rows gathered in ``rows`` (every row: None) into ``out``
        (N, 3), reads of fixed vertices left out; with ``only`` (bool (N,)), into those
        written vertices only."""
        gmap = self.state.gmap
        if rows is None:
            key = id(prog)
            jac = prog.run(part.kernel, gmap, self._params(), self._out.get(key))
            self._out[key] = jac  # (n, S, T, K, M), reused by the next whole computation
            targets, reads = prog.cell_ids(part.kernel.topology(gmap))  # (S, n), (K, n)
        else:
            jac = prog.run(part.kernel, gmap, self._params(), None, rows.rows, rows)
            targets, reads = prog.cell_ids_at(rows, rows.rows)
        admit = np.ones(out.shape[0], dtype=bool) if only is None else only
        abs_row_sums(jac, np.ascontiguousarray(targets), np.ascontiguousarray(reads), free,
                     admit, out)

    def compute(self) -> np.ndarray:
        """Row sums from every row of every force item, at the current state; returns the
        inverse masses they were taken with (float (N,), 1/kg)."""
        gmap = self.state.gmap
        n = gmap.count_cells("vertex")
        inv = inverse_masses(gmap)
        free = inv > 0
        sums = {w: np.zeros((n, 3)) for w in WRT}
        for part, prog in self._programs():
            self._add(sums[prog.wrt], part, prog, free, None, None)
        self.rows = BoundRows(gmap.cell_index("vertex").labels.copy(), sums)
        return inv

    def patch(self, dirty: np.ndarray, change: Change | None = None) -> np.ndarray:
        """Row sums after a rewrite (``dirty``: bool (darts,)): recomputed on the touched
        vertices, taken from the last computation elsewhere (a whole computation when there
        is none).  The touched vertices are those with a dirty dart and those a force row
        writes that reads a dirty dart or a touched vertex; given what the event changed
        (``change``, the cells the init re-runs wrote among its values), those with a
        relinked dart (their writers changed) and those written by a force row whose blocks
        may have changed (:func:`~gmrules.engine.compile.dirty.changed_rows`).  The rows
        are found from the darts (:func:`~gmrules.engine.compile.dirty.dirty_rows`,
        :func:`~gmrules.engine.compile.dirty.writers`) and gathered alone: the patch costs
        the touched region, not the mesh.  Returns the inverse masses the sums were taken
        with (float (N,), 1/kg; :meth:`stability` reads them)."""
        old = self.rows
        if old.labels is None:
            return self.compute()
        gmap = self.state.gmap
        index = gmap.cell_index("vertex")
        vertex = gmap.orbit_type("vertex")
        n = index.count
        touched = np.zeros(n, dtype=bool)
        if change is not None:
            touched[index.labels[change.relinked(gmap, vertex)]] = True
        else:
            m = min(dirty.size, gmap.size)
            held = orbit_closure(gmap, np.flatnonzero(dirty[:m] & gmap.alive[:m]), vertex)
            touched[index.labels[held]] = True
        groups: dict[int, tuple[_Part, list[DerivativeProgram]]] = {}
        for part, prog in self._programs():
            groups.setdefault(id(part), (part, []))[1].append(prog)
        topos: dict[int, RowsTopology] = {}
        for key, (part, progs) in groups.items():  # rows whose blocks may have changed
            k = part.kernel.ir
            rows = (changed_rows(k, gmap, {e: o for e, _, o in k.embeddings}, change)
                    if change is not None else dirty_rows(k, gmap, held))
            topo = topos[key] = RowsTopology(gmap, k, rows)
            touched[progs[0].cell_ids_at(topo, topo.rows)[0].ravel()] = True
        # an untouched vertex has the darts it had (none of them was rewritten)
        reps = index.reps.astype(np.int64)
        inside = reps < old.labels.size
        was = np.full(n, -1, dtype=np.int64)
        was[inside] = old.labels[reps[inside]]
        keep = ~touched
        if np.any(keep & (was < 0)):
            return self.compute()
        src = np.where(keep, was, 0)
        hit = np.flatnonzero(touched)
        sums = {}
        for w in WRT:  # np.take: a fancy index of rows costs six times more
            prev = old.sums.get(w)
            sums[w] = out = (np.take(prev, src, axis=0) if prev is not None and prev.size
                             else np.zeros((n, 3)))
            out[hit] = 0.0
        inv = inverse_masses(gmap)
        free = inv > 0
        seeds = index.reps[hit]
        for key, (part, progs) in groups.items():  # every row writing a touched vertex
            k = part.kernel.ir
            stores = [k.stores[i] for i in progs[0].stores]
            topo = topos[key]  # its rows write touched vertices: writers already
            topo.fill(writers(k, gmap, stores, vertex, seeds))
            if topo.rows.size:
                for prog in progs:
                    self._add(sums[prog.wrt], part, prog, free, topo, touched)
        self.rows = BoundRows(index.labels.copy(), sums)
        return inv

    def omega_rate(self, inv: np.ndarray | None = None) -> tuple[float, float]:
        """(bound on ω_max in rad/s, bound on the damping rate in 1/s) from the row sums
        (``inv``: the inverse masses, float (N,), 1/kg; taken from the G-map when None).
        w_i ≥ 0, so the largest w_i G[i, a] is the largest w_i max_a G[i, a]."""
        w = inverse_masses(self.state.gmap) if inv is None else inv
        top = {k: float(np.max(np.maximum(np.maximum(s[:, 0], s[:, 1]), s[:, 2]) * w,
                               initial=0.0))  # a max over the short axis is slow in numpy
               for k, s in self.rows.sums.items()}
        return math.sqrt(top.get("pos", 0.0)), top.get("vel", 0.0)

    def stability(self, integrator: str, dt: float, step: int,
                  inv: np.ndarray | None = None) -> Stability | None:
        """The :class:`Stability` of the bound (``bound`` set), or None when its values are
        not finite (``inv``: as in :meth:`omega_rate`)."""
        omega, rate = self.omega_rate(inv)
        if not (math.isfinite(omega) and math.isfinite(rate)):
            return None
        return Stability(integrator, omega, critical_dt(omega, integrator, rate), dt, step,
                         damping=rate, bound=True)


def stiffness_bound(state: RunState) -> StiffnessBound | None:
    """The bound of a run's force items, or None where there is none: no force item, a rule
    without a derived Jacobian, or force items that read values computed by earlier ones
    (chains)."""
    if not state.plan.force_items:
        return None
    try:
        jac = DerivedJacobian(state)
    except (SceneError, *DERIVATIVE_ERRORS):
        return None
    return None if jac.chained else StiffnessBound(state, jac)
