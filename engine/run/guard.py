"""The divergence guard: NaN/Inf in what an item wrote, and kinetic-energy blow-ups.

After every item, the float embeddings it wrote are checked for NaN/Inf (a numba kernel
checks the values it writes as it writes them, so only a failed check costs a scan with
:func:`nonfinite`).  After every step the kinetic energy ``K = ½ Σ m |v|²`` (free vertices)
is compared with its running scale ``S = max(max of K up to ENERGY_WINDOW steps ago,
K_floor)``: the growth of K over a window of steps.  ``K_floor = K0 + L max Σ |F|`` is the
energy the start of the run can supply whatever its length: the initial kinetic energy K0
(initial velocities) plus the work the forces of the first ENERGY_WINDOW steps (springs,
gravity, any ``force``; the largest of them) can do over L, the diagonal of the bounding
box (free vertices).  Not the first step's alone: a load ramped from zero (``force = m g t /
ramp``) or a body pulled by moving fixed vertices has no force at step 0, and its first
motion would be a thousandfold "blow-up" of a zero floor.
``K > ENERGY_FACTOR · S`` (10⁶) is an energy blow-up: a stable scheme's energy stays
bounded or grows polynomially, while an unstable one multiplies it by a constant factor per
step, so a lag of 10 steps separates them.  Neither the window nor the floor depends on the
number of steps planned.
Either stops the run with :class:`~gmrules.engine.errors.DivergenceError` (step, rule,
embedding, cells; see :func:`divergence_error`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gmrules.engine.errors import DivergenceError
from gmrules.engine.gmap import GMap
from gmrules.engine.gmap.sets import distinct
from gmrules.engine.run.stability import Stability, vertex_arrays
from gmrules.physics.fused import kinetic_energy

__all__ = ["ENERGY_FACTOR", "ENERGY_STATE_VERSION", "ENERGY_WINDOW", "MAX_CELLS", "EnergyGuard",
           "divergence_error", "energy_floor", "kinetic", "kinetic_total", "nonfinite"]

ENERGY_FACTOR = 1e6
"""Kinetic energy above this many times its running scale is a blow-up."""

ENERGY_WINDOW = 10
"""The running scale is the largest kinetic energy at least this many steps old."""

MAX_CELLS = 8
"""A divergence message names at most this many cells."""


def nonfinite(gmap: GMap, names: Any, darts: np.ndarray | None = None
              ) -> tuple[str, np.ndarray] | None:
    """The first float embedding of ``names`` holding NaN/Inf, with its bad cells
    (ascending ids); with ``darts`` (alive darts, int array), in the cells holding one of
    them only (after a rewrite: the only cells whose values it may have changed)."""
    embeddings = gmap.embeddings
    held: dict[int, np.ndarray] = {}  # labels array -> the cells of ``darts`` (repeats)
    for name in names:
        emb = embeddings.get(name)
        if emb is None or emb.type in ("bool", "int"):
            continue
        values = gmap.values(name)
        cells = None
        if darts is not None:
            labels = gmap.embedding(name).labels
            cells = held.get(id(labels))
            if cells is None:
                cells = held[id(labels)] = labels[darts]
            values = np.take(values, cells, axis=0)
        if np.isfinite(values).all():
            continue
        bad = np.flatnonzero(~np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1))
        if bad.size:
            return name, bad if cells is None else distinct(cells[bad])
    return None


def divergence_error(what: str, rule: str, embedding: str, cells: np.ndarray, step: int,
                     t: float, stability: Stability | None) -> DivergenceError:
    """The error that stops a diverging run at ``step`` (``t`` in s); ``stability`` is the
    latest estimate, whose advice is added when dt is above its limit."""
    cells = np.asarray(cells)[:MAX_CELLS]
    hint = ""
    if stability is not None and not stability.ok:
        hint = f"; {stability.describe()}: try --dt auto"
    msg = (f"the simulation diverged at step {step} (t = {t:.4g} s): {what}; "
           f"cells of {embedding}: {cells.tolist()}{hint}")
    return DivergenceError(msg, step, rule, embedding, cells, t=t)


def kinetic(gmap: GMap) -> np.ndarray | None:
    """½ m |v|² per vertex (J, array (vertices,); 0 on fixed ones), None without ``vel``."""
    if "vel" not in gmap.embeddings:
        return None
    mass, fixed = vertex_arrays(gmap)
    v = np.asarray(gmap.values("vel"), dtype=np.float64)
    if v.ndim != 2 or v.shape[0] != mass.shape[0]:
        return None
    return np.where(fixed, 0.0, 0.5 * mass * np.einsum("ij,ij->i", v, v))


def kinetic_total(gmap: GMap) -> float | None:
    """½ Σ m |v|² over the free vertices (J), None without a per-vertex ``vel``."""
    emb = gmap.embeddings.get("vel")
    if emb is None:
        return None
    mass, fixed = vertex_arrays(gmap)
    v = gmap.values("vel")
    if emb.type != "vec3" or v.shape[0] != mass.shape[0]:
        per_vertex = kinetic(gmap)
        return None if per_vertex is None else float(per_vertex.sum())
    return float(kinetic_energy(v, mass, fixed))


def energy_floor(gmap: GMap, k0: float) -> float:
    """``K_floor = K0 + L Σ |F|`` (J): ``k0`` (J) plus the work (J) the current per-vertex
    ``force`` (N, vec3, free vertices; none without one) can do over the diagonal L (m) of
    the bounding box of ``pos``; independent of the run's length."""
    _, fixed = vertex_arrays(gmap)
    pos = np.asarray(gmap.values("pos"), dtype=np.float64)
    length = float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0))) if pos.size else 0.0
    emb = gmap.embeddings.get("force")
    work = 0.0
    if emb is not None and emb.type == "vec3" and emb.orbit == gmap.orbit_type("vertex"):
        force = np.asarray(gmap.values("force"), dtype=np.float64)
        if force.shape[0] == fixed.shape[0]:
            work = length * float(np.linalg.norm(force[~fixed], axis=1).sum())
    return float(k0) + (work if np.isfinite(work) else 0.0)


ENERGY_STATE_VERSION = 2
"""Version of :attr:`EnergyGuard.state` (1: a floor from the planned run length)."""


class EnergyGuard:
    """The running scale of the kinetic energy (its :attr:`state` goes into checkpoints:
    ``version``, ``window`` (J, the last energies), ``lagged_max`` (J), ``k0`` (J, the
    kinetic energy at the start), ``floor`` (J, None until the first step sets it) and
    ``floor_steps`` (how many steps' forces raised it)).

    Args:
        factor: see :data:`ENERGY_FACTOR`.
        window: see :data:`ENERGY_WINDOW`.
    """

    def __init__(self, factor: float = ENERGY_FACTOR, window: int = ENERGY_WINDOW) -> None:
        self.factor = factor
        self.window = window
        self.state: dict[str, Any] = {"version": ENERGY_STATE_VERSION, "window": [],
                                      "lagged_max": 0.0, "k0": 0.0, "floor": None,
                                      "floor_steps": 0}

    def start(self, k0: float | None) -> None:
        """Record the kinetic energy ``k0`` (J) at the start of the run."""
        self.state["k0"] = float(k0 or 0.0)

    def restore(self, state: dict[str, Any], k_now: float | None) -> None:
        """Continue from a checkpoint's state; a version 1 state (whose floor shrank with
        the run's length) gets its floor again from the energy ``k_now`` (J) at resume."""
        self.state = dict(state)
        if self.state.get("version") != ENERGY_STATE_VERSION:
            self.state.update(version=ENERGY_STATE_VERSION, floor=None, floor_steps=0,
                              k0=float(k_now or 0.0))

    @property
    def needs_floor(self) -> bool:
        """Whether this step's forces still raise the floor (the first :attr:`window` steps;
        a checkpoint from before ``floor_steps`` existed has its floor)."""
        e = self.state
        return e.get("floor") is None or e.get("floor_steps", self.window) < self.window

    def raise_floor(self, floor: float) -> None:
        """Take ``floor`` (J, :func:`energy_floor` of this step) if it is higher."""
        e = self.state
        e["floor"] = max(e.get("floor") or 0.0, floor)
        e["floor_steps"] = e.get("floor_steps", 0) + 1

    def check(self, k: float) -> float | None:
        """Record this step's energy ``k`` (J); the running scale (J) if ``k`` is a blow-up."""
        e = self.state
        scale = max(e["lagged_max"], e["floor"] or 0.0)
        if scale > 0 and k > self.factor * scale:
            return scale
        e["window"].append(k)
        if len(e["window"]) > self.window:
            e["lagged_max"] = max(e["lagged_max"], e["window"].pop(0))
        return None
