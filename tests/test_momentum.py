"""The momentum a topological event's re-lumping moves, given back to the touched vertices
(``gmrules.engine.run.momentum``): exact total, only touched free vertices change, and the
cases it leaves alone (mass changed, vertices created, velocities set by the rule)."""

from __future__ import annotations

import numpy as np
from gmrules.engine.mesh.generators import grid
from gmrules.engine.run.momentum import give_back, momentum, sets_velocity
from gmrules.rules.parser import parse
from gmrules.rules.symbols import collect


def _cloth(seed: int = 0):
    g = grid(3, 3)
    n = g.count_cells("vertex")
    rng = np.random.default_rng(seed)
    g.add_embedding("mass", "float", "vertex", values=rng.uniform(0.5, 1.5, n))
    g.add_embedding("vel", "vec3", "vertex", values=rng.normal(size=(n, 3)))
    fixed = np.zeros(n, dtype=bool)
    fixed[0] = True
    g.add_embedding("fixed", "bool", "vertex", values=fixed)
    return g


def _touched(g, vertices: list[int]) -> np.ndarray:
    labels = g.cell_index("vertex").labels[: g.size]
    return np.isin(labels, vertices) & g.alive[: g.size].astype(bool)


def test_a_relumping_that_moved_momentum_is_given_back_to_the_touched_vertices() -> None:
    g = _cloth()
    before = momentum(g)
    mass = g.values("mass").copy()
    mass[[5, 6]] += 0.1  # re-lumping: 5 and 6 gain what 9 and 10 lose
    mass[[9, 10]] -= 0.1
    g.set_values("mass", mass)
    v0 = g.values("vel").copy()
    touched = [0, 5, 6, 9, 10]  # vertex 0 is fixed: it does not take any
    give_back(g, before, _touched(g, touched))
    after = momentum(g)
    np.testing.assert_allclose(after.p, before.p, rtol=0, atol=1e-13)
    v = g.values("vel")
    moved = np.flatnonzero(np.any(v != v0, axis=1))
    assert moved.tolist() == [5, 6, 9, 10]
    dv = v[moved] - v0[moved]
    np.testing.assert_allclose(dv, np.broadcast_to(dv[0], dv.shape), rtol=1e-12)


def test_what_it_leaves_alone() -> None:
    """A changed total mass (a removal), or more vertices than before (a creation)."""
    g = _cloth()
    before = momentum(g)
    mass = g.values("mass").copy()
    mass[5] *= 2
    g.set_values("mass", mass)
    v0 = g.values("vel").copy()
    give_back(g, before, _touched(g, [5]))
    assert np.array_equal(g.values("vel"), v0)
    fewer = type(before)(before.p + 1.0, float(mass[~g.values("fixed")].sum()),
                         before.vertices - 1)
    give_back(g, fewer, _touched(g, [5]))
    assert np.array_equal(g.values("vel"), v0)


RULES = """gmap 2
embedding pos : vec3 on vertex
embedding vel : vec3 on vertex = 0 new interpolate
rule keep(n0: <a0>) { left { n0 -a2- n1:<a0> } right { n0 -a2- n1 } n0.vel = n1.vel }
rule stop(n0: <a0>) { left { n0 -a2- n1:<a0> } right { n0 -a2- n1 } n0.vel = vec3(0, 0, 0) }
rule none(n0: <a0>) { left { n0 -a2- n1:<a0> } right { n0 -a2- n1 } }
"""


def test_a_rule_that_sets_velocities_means_it() -> None:
    """Copying a matched vertex's own velocity (a merge keeping one) is not setting one."""
    rules = collect([parse(RULES)]).rules
    assert not sets_velocity([rules["keep"], rules["none"], None])
    assert sets_velocity([rules["none"], rules["stop"]])
