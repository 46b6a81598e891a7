"""Built-in integrators on a G-map's ``pos``/``vel`` (:data:`gmrules.physics.integrators.
INTEGRATORS`): the whole-array step of any scheme, and the in-place pass of a single-stage
one."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.run.stability import vertex_arrays
from gmrules.physics.integrators import Integrator

__all__ = ["fusable", "integrate_arrays", "integrate_in_place"]

Accel = Callable[[np.ndarray, np.ndarray, float], np.ndarray]


def fusable(gmap: GMap) -> bool:
    """Whether ``pos``, ``vel`` and ``force`` are vec3 embeddings (the in-place pass)."""
    return all(name in gmap.embeddings and gmap.embeddings[name].type == "vec3"
               for name in ("pos", "vel", "force"))


def integrate_arrays(gmap: GMap, integ: Integrator, t: float, dt: float,
                     make_accel: Callable[[np.ndarray, np.ndarray], Accel]) -> int:
    """One step of ``integ`` at time ``t`` (s) with step ``dt`` (s).

    Args:
        make_accel: ``make_accel(x0, v0)`` gives ``accel(x, v, t)``, the accelerations
            (m/s², array (vertices, 3)) at a stage's state; ``x0``, ``v0`` are the arrays
            of the step's own state.

    Returns:
        the number of vertices.
    """
    x0 = np.asarray(gmap.values("pos"), dtype=np.float64)
    v0 = np.asarray(gmap.values("vel"), dtype=np.float64)
    _, fixed = vertex_arrays(gmap)
    accel = make_accel(x0, v0)
    with np.errstate(all="ignore"):
        x1, v1 = integ.step(x0, v0, t, dt, accel, fixed)
    gmap.set_values("pos", x1)
    gmap.set_values("vel", v1)
    return x1.shape[0]


def integrate_in_place(gmap: GMap, fused: Callable[..., float], dt: float) -> float:
    """A single-stage scheme from the forces already in ``force``: one in-place pass (bit
    for bit the array version); returns the kinetic energy after it (J)."""
    mass, fixed = vertex_arrays(gmap)
    with np.errstate(all="ignore"):
        return float(fused(gmap.values("pos"), gmap.values("vel"), gmap.values("force"), mass,
                           fixed, dt))
