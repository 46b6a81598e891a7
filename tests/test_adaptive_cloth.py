"""``examples/adaptive_cloth.rules``: a cloth draped over a bar, refined where it bends and
coarsened where it relaxes.

A small version (an 8 × 8 grid, adapting every 20 steps, no air drag, 700 steps = 0.35 s)
runs step by step with, after every step:

- the G-map valid and no NaN/Inf in any float embedding (``run_checked``);
- the total mass (kg) the initial one to 1e-12 relative;
- no triangle degenerate: each one's area at least 5 % of its rest area (a membrane in 3D
  has no sign of area: a triangle turned over passes through zero area first);
- the internal forces summing to zero (linear momentum conserved by them across every
  split and collapse): |Σ force − g Σ mass| ≤ 1e-9 · Σ |force| on the steps whose forces
  were computed on the mesh the check sees (no rewrite at their end);
- refinement near the bar (more vertices within 0.1 m of it at rest than at the start)
  and coarsening (collapses applied, the vertex count falling between two events).

The default run is in ``test_examples.py`` (5 steps) and timed in the README.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.testing.scenes import run_checked

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "adaptive_cloth.rules"
SMALL = {"n": 8, "adapt_every": 20, "cv": 0.0}  # no air drag: an external force
G = np.array([0.0, 0.0, -9.81])


def _areas(g: GMap, name: str) -> np.ndarray:
    d = g.one_dart_per_cell("face")
    vid = g.cell_index("vertex").labels
    x = np.asarray(g.values(name), dtype=np.float64)
    a, b, c = x[vid[d]], x[vid[g.alpha(d, 0)]], x[vid[g.alpha(d, 1, 0)]]
    return np.linalg.norm(np.cross(b - a, c - a), axis=1) / 2


def test_the_small_adaptive_cloth_step_by_step() -> None:
    seen: dict[str, list[float]] = {"mass": [], "near": [], "vertices": []}

    def check(g: GMap, step: int) -> None:
        mass = np.asarray(g.values("mass"), dtype=np.float64)
        seen["mass"].append(float(mass.sum()))
        m0 = seen["mass"][0]
        assert abs(mass.sum() - m0) <= 1e-12 * m0, (step, mass.sum(), m0)
        ratio = _areas(g, "pos") / _areas(g, "rest")
        assert ratio.min() >= 0.05, (step, ratio.min())
        if step >= 2 and (step - 1) % SMALL["adapt_every"] != 0:
            force = np.asarray(g.values("force"), dtype=np.float64)
            internal = force.sum(axis=0) - G * mass.sum()
            scale = np.linalg.norm(force, axis=1).sum()
            assert np.linalg.norm(internal) <= 1e-9 * scale, (step, internal, scale)
        rest = np.asarray(g.values("rest"))
        seen["near"].append(float(np.sum(np.abs(rest[:, 1] - 0.5) < 0.1)))
        seen["vertices"].append(float(g.count_cells("vertex")))

    run = run_checked(EXAMPLE, "refine_edge_tri", check, steps=700, backend="numba",
                      overrides=SMALL)
    assert run.steps == 700
    report = run.runner.report.rules
    collapsed = sum(report[r].applied for r in
                    ("collapse_edge_tri", "collapse_edge_tri_boundary",
                     "collapse_edge_tri_mixed") if r in report)
    assert collapsed > 0
    near, vertices = np.array(seen["near"]), np.array(seen["vertices"])
    assert near.max() > near[0]  # refined where it bends, along the bar
    assert np.any(np.diff(vertices) < 0)  # coarsened where it relaxed
