"""Shared fixtures and the hypothesis profile.

The ``ci`` profile (50 examples, no deadline: numba compiles on first use) is loaded unless
``HYPOTHESIS_PROFILE`` names another one (``dev``: 10 examples, ``thorough``: 500).
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
import pytest
from gmrules.engine.gmap import GMap
from hypothesis import settings

settings.register_profile("ci", max_examples=50, deadline=None)
settings.register_profile("dev", max_examples=10, deadline=None)
settings.register_profile("thorough", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def make_polygons(sides: list[int], dim: int = 2) -> GMap:
    """Disjoint polygons, one face each, none sewn by α2.

    Face ``f`` with ``k`` sides has darts ``s..s+2k-1`` (``s`` the darts before it): edge
    ``e`` is darts ``s+2e, s+2e+1`` (α0), and α1 joins ``s+2e+1`` to ``s+2(e+1 mod k)``.
    """
    g = GMap(dim)
    for k in sides:
        d = g.add_darts(2 * k)
        g.link_alpha(d[0::2], d[1::2], 0)
        g.link_alpha(d[1::2], np.roll(d[0::2], -1), 1)
    return g


@pytest.fixture
def polygons() -> Callable[..., GMap]:
    """Factory: ``polygons([4, 3])`` is a quad (darts 0..7) and a triangle (darts 8..13)."""
    return make_polygons


@pytest.fixture
def two_quads() -> GMap:
    """Two quads sewn along one edge: darts 0..7 and 8..15, edge (0, 1) sewn to (9, 8)."""
    g = make_polygons([4, 4])
    g.sew(0, 9, 2)
    return g


@pytest.fixture(params=["dirty", "whole"])
def rerun_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Both ways a rewrite re-runs the derived init items (``scheduler.WHOLE_RERUN``): on
    the rows that read a dirty dart (``"dirty"``, what a small event on a large mesh does)
    or on every row (``"whole"``, what a small mesh does)."""
    from gmrules.engine.run import scheduler

    monkeypatch.setattr(scheduler, "WHOLE_RERUN", 1.0 if request.param == "dirty" else 0.0)
    return str(request.param)


@pytest.fixture
def dirty_rerun(monkeypatch: pytest.MonkeyPatch) -> None:
    """Re-runs after a rewrite on the dirty rows only, whatever the mesh's size."""
    from gmrules.engine.run import scheduler

    monkeypatch.setattr(scheduler, "WHOLE_RERUN", 1.0)
