"""Checks of a body whose mesh changes while it runs (fracture, cutting, division), for
:func:`gmrules.testing.scenes.run_checked`: its elements' orientation, and one check that the
total mass stays that of step 0 (to 1e-12 relative), no element is inverted, and records the
number of connected components."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from gmrules.engine.gmap import GMap

__all__ = ["orientation", "steady_body"]


def orientation(g: GMap) -> np.ndarray:
    """Per top cell, det [x1-x0, x2-x0, (x3-x0 | n)] at ``pos`` times the same at ``rest``
    (from each cell's representative dart): > 0 where the element is not inverted."""
    top = "volume" if g.dim == 3 else "face"
    d = g.one_dart_per_cell(top)
    corners = [d, g.alpha(d, 0), g.alpha(d, 1, 0)] + ([g.alpha(d, 2, 1, 0)] if g.dim == 3
                                                     else [])
    vid = g.cell_index("vertex").labels
    out = np.ones(d.size)
    for name in ("pos", "rest"):
        x = np.asarray(g.values(name))[[vid[c] for c in corners]]
        e1, e2 = x[1] - x[0], x[2] - x[0]
        if g.dim == 3:
            out *= np.einsum("ij,ij->i", np.cross(e1, e2), x[3] - x[0])
        else:
            out *= np.cross(e1, e2)[:, 2]
    return out


def steady_body(state: dict) -> Callable[[GMap, int], None]:
    """A check for ``run_checked``: Σ mass equal to its first value (``state["mass"]``) to
    1e-12 relative and every element upright after every step; the number of components
    after each step in ``state["history"]`` (after init first), its first and last values
    in ``state["first"]`` and ``state["components"]``."""

    def check(g: GMap, step: int) -> None:
        mass = float(np.asarray(g.values("mass")).sum())
        state.setdefault("mass", mass)
        assert abs(mass - state["mass"]) <= 1e-12 * state["mass"], (step, mass)
        assert np.all(orientation(g) > 0), f"an inverted element after step {step}"
        n = g.n_components()
        state.setdefault("first", n)
        state["components"] = n
        state.setdefault("history", []).append(n)

    return check
