"""The reference a bench compares its runs with, and how positions are compared.

``auto``: the same scene and mesh run with RK4 at dt_ref = min(finest dt, RK4's stability
limit) / :data:`REFERENCE_DIVISOR` (the limit from the runner's ω_max estimate,
:mod:`gmrules.engine.run.stability`).  A named reference scene (a finer mesh, another
model) is run the same way, with RK4 when its step has a built-in integrator.

Positions are compared vertex by vertex at the same times.  The reference's vertices are
matched to the run's by their *initial* positions: each vertex of the run must have a
reference vertex at the same place (within :data:`MATCH_TOL` of the mesh's size), as
nested meshes have (``polyline(20)`` inside ``polyline(40)``, ``grid(10, 10)`` inside
``grid(20, 20)``); no interpolation is done, and a reference without such vertices is
refused.  The same mesh matches itself one to one.
"""

from __future__ import annotations

import math

import numpy as np
from gmrules.engine.errors import StudyError

__all__ = ["MATCH_TOL", "REFERENCE_DIVISOR", "match_vertices", "reference_dt", "steps_for"]

REFERENCE_DIVISOR = 64
"""dt_ref = min(finest dt, RK4's limit) / this."""

MATCH_TOL = 1e-9
"""Initial positions match when closer than this times the mesh's bounding-box diagonal."""


def reference_dt(finest_dt: float, rk4_limit: float | None) -> float:
    """dt_ref, s: min(finest dt, RK4's limit when finite and > 0) / REFERENCE_DIVISOR."""
    limit = rk4_limit if rk4_limit is not None and math.isfinite(rk4_limit) \
        and rk4_limit > 0 else math.inf
    return min(finest_dt, limit) / REFERENCE_DIVISOR


def steps_for(t_end: float, dt: float, frames: int) -> int:
    """Steps reaching ``t_end`` (s) with a step of at most ``dt`` (s), a multiple of
    ``frames`` so that every frame falls on a step (the run's dt is ``t_end / steps``)."""
    return frames * max(1, math.ceil(t_end / (dt * frames) - 1e-9))


def match_vertices(x0: np.ndarray, x0_ref: np.ndarray) -> np.ndarray:
    """For each vertex of a run, the reference vertex at its initial place.

    Args:
        x0: initial positions of the run (N, 3), m.
        x0_ref: initial positions of the reference (M, 3), m.

    Returns:
        int array (N,) of reference vertex ids.

    Raises:
        StudyError: a vertex without a reference vertex at its place.
    """
    scale = float(np.linalg.norm(np.ptp(x0_ref, axis=0))) or 1.0
    tol = MATCH_TOL * scale
    if x0.shape == x0_ref.shape and np.all(np.abs(x0 - x0_ref) <= tol):
        return np.arange(x0.shape[0])
    from scipy.spatial import cKDTree  # here: scipy costs start-up time

    dist, idx = cKDTree(x0_ref).query(x0)
    bad = np.flatnonzero(dist > tol)
    if bad.size:
        raise StudyError(f"the reference mesh has no vertex at the initial place of vertex "
                         f"{int(bad[0])} ({bad.size} vertices unmatched)",
                         hint="a finer reference must contain the run's vertices (nested "
                              "meshes, e.g. -p n=20 against n=40); positions are compared "
                              "at matching vertices, not interpolated")
    return idx.astype(np.int64)
