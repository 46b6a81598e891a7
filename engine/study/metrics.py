"""Errors against a reference, and the Pareto front of cost against error.

Errors (m) are the Euclidean distances between a run's vertex positions and the matched
reference vertices' (:func:`~gmrules.engine.study.reference.match_vertices`), at the same
times: ``final_max``/``final_rms`` at the final time, ``frames_max``/``frames_rms`` over
every sampled frame.  ``energy_error`` is max over frames of |K − K_ref| / max K_ref, K the
kinetic energy ½ Σ m |v|² (J) of the free vertices: the rules declare forces, not
potentials, so the total energy is not available; the kinetic energy's departure from the
reference's is what a scheme's numerical damping or gain shows.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["COSTS", "ERRORS", "errors", "pareto", "pick"]

ERRORS = ("frames_max", "frames_rms", "final_max", "final_rms", "energy_error")
"""The error columns of a bench row."""

COSTS = {"wall": "step_s_per_sim_s", "evals": "evals_per_sim_s"}
"""``--cost`` -> its column: wall time of the steps per simulated second (compile,
frames excluded), or force evaluations per simulated second (deterministic)."""


def errors(pos: np.ndarray, vel: np.ndarray, mass: np.ndarray, ref_pos: np.ndarray,
           ref_vel: np.ndarray, ref_mass: np.ndarray, idx: np.ndarray) -> dict[str, float]:
    """The error columns of a run.

    Args:
        pos, vel: the run's samples (K, N, 3), m and m/s; mass (N,) kg (0 for fixed).
        ref_pos, ref_vel: the reference's samples at the same times (K, M, 3); ref_mass (M,).
        idx: (N,) the reference vertex of each run vertex.
    """
    d = np.linalg.norm(pos - ref_pos[:, idx], axis=2)  # (K, N)
    k = 0.5 * np.einsum("n,kni->k", mass, vel * vel)
    k_ref = 0.5 * np.einsum("m,kmi->k", ref_mass, ref_vel * ref_vel)
    scale = float(np.max(k_ref)) if k_ref.size else 0.0
    # the reference's energy is that of its own mesh; on a nested finer mesh it differs
    # by the mesh, which is part of what the comparison shows
    energy = float(np.max(np.abs(k - k_ref))) / scale if scale > 0 else math.nan
    return {"final_max": float(d[-1].max()), "final_rms": float(np.sqrt(np.mean(d[-1] ** 2))),
            "frames_max": float(d.max()), "frames_rms": float(np.sqrt(np.mean(d ** 2))),
            "energy_error": energy}


def _usable(row: dict[str, Any], cost: str, error: str) -> bool:
    c, e = row.get(cost), row.get(error)
    return row.get("status") == "ok" and isinstance(c, int | float) and \
        isinstance(e, int | float) and math.isfinite(c) and math.isfinite(e) and c > 0


def pareto(rows: Sequence[dict[str, Any]], cost: str, error: str) -> list[dict[str, Any]]:
    """The rows no other row beats on both cost and error (finished rows only), cheapest
    first."""
    usable = sorted((r for r in rows if _usable(r, cost, error)),
                    key=lambda r: (r[cost], r[error]))
    front: list[dict[str, Any]] = []
    best = math.inf
    for r in usable:
        if r[error] < best:
            front.append(r)
            best = r[error]
    return front


def pick(rows: Sequence[dict[str, Any]], tol: float, cost: str, error: str
         ) -> dict[str, Any] | None:
    """The cheapest finished row whose error is ≤ ``tol``, or None."""
    ok = [r for r in rows if _usable(r, cost, error) and r[error] <= tol]
    return min(ok, key=lambda r: r[cost]) if ok else None
