"""Linear momentum across a topological event.

A rewrite that keeps the total mass can still move momentum between vertices: an edge flip
re-lumps the masses of the four vertices of its two triangles (two lose a share, two gain
one) and keeps each vertex's velocity, so Σ m v changes by O(Δm · Δv) on a moving body.
Internal events must not create momentum, so after the event (the rules, then the init
re-run on the touched cells) the momentum it moved is given back to the touched free
vertices as one uniform velocity change::

    Δv = (P_before − P_after) / Σ_touched m        (m/s; P = Σ_free m v, kg·m/s)

Only touched vertices change; the total momentum is then exact to rounding, and the kinetic
energy changes by O(|Δv|²).

This is done only for what re-lumping alone moves: an event that creates no vertex
(it may merge vertices: a collapse), keeps the total mass, and whose rules set no ``vel``
other than a copy of a matched vertex's own (``q.vel = n1.vel``: the merged vertex keeps
one of the velocities; :func:`sets_velocity`).  An event that creates vertices must give
them the velocity of the mass they take (std rules interpolate it, and conserve momentum on
their own; a rule that gets it wrong is then caught by
:func:`gmrules.testing.assert_conserves`, not hidden); one that sets velocities means it
(a rule that stops what it touches); one that removes material takes that material's
momentum away, which is not known here.  Scenes without a per-vertex ``vel`` (vec3) and
``mass`` are left alone.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.run.stability import vertex_arrays
from gmrules.rules import ast

__all__ = ["MASS_RTOL", "Momentum", "give_back", "momentum", "sets_velocity"]

MASS_RTOL = 1e-12
"""The total mass counts as unchanged by an event within this relative difference."""


@dataclass(frozen=True)
class Momentum:
    """The free vertices' total momentum (3,) kg·m/s and mass (kg), and the vertex count."""

    p: np.ndarray
    mass: float
    vertices: int


def _arrays(gmap: GMap) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(vel (N, 3) m/s, mass (N,) kg, free (N,) bool), or None without vec3 vel and mass."""
    vel = gmap.embeddings.get("vel")
    if vel is None or vel.type != "vec3" or "mass" not in gmap.embeddings:
        return None
    mass, fixed = vertex_arrays(gmap)
    v = gmap.values("vel")
    if v.shape[0] != mass.shape[0]:
        return None
    return v, mass, ~fixed


def sets_velocity(rules: Iterable[ast.Rule | None]) -> bool:
    """Whether a rule sets ``vel`` to anything but a matched node's own (``q.vel = n1.vel``)."""
    for rule in rules:
        for a in rule.assigns if rule is not None else ():
            v = a.value
            copy = isinstance(v, ast.Attr) and v.name == "vel" and isinstance(v.base, ast.Name)
            if a.embedding == "vel" and not copy:
                return True
    return False


def momentum(gmap: GMap) -> Momentum | None:
    """Σ m v and Σ m over the free vertices, or None (see the module docstring)."""
    arrays = _arrays(gmap)
    if arrays is None:
        return None
    v, mass, free = arrays
    m = np.where(free, mass, 0.0)
    return Momentum(m @ v, float(m.sum()), int(mass.shape[0]))


def give_back(gmap: GMap, before: Momentum | None, touched: np.ndarray) -> None:
    """Give the touched free vertices the momentum an event moved (module docstring).

    Args:
        gmap: the G-map after the event and the init re-run (its ``vel`` is changed).
        before: :func:`momentum` before the event (None: nothing to give back, as for an
            event whose rules set ``vel``).
        touched: bool (gmap.size,), the darts of the touched cells.
    """
    arrays = _arrays(gmap)
    if before is None or arrays is None:
        return
    v, mass, free = arrays
    if mass.shape[0] > before.vertices:
        return
    m = np.where(free, mass, 0.0)
    total = float(m.sum())
    if abs(total - before.mass) > MASS_RTOL * max(abs(before.mass), 1e-300):
        return
    labels = gmap.cell_index("vertex").labels[: touched.size]
    hit = np.zeros(mass.shape[0], dtype=bool)
    hit[labels[touched & (labels >= 0)]] = True
    hit &= free & (mass > 0)
    share = float(mass[hit].sum())
    if share <= 0:
        return
    dv = (before.p - m @ v) / share
    if not np.any(dv):
        return
    v = v.copy()
    v[hit] += dv
    gmap.set_values("vel", v)
