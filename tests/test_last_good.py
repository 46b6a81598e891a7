"""The state kept at the start of each step for the last good frame."""

from __future__ import annotations

import numpy as np
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.engine.run.last_good import LastGood


def test_whole_copy_is_refreshed_in_place_until_the_topology_changes() -> None:
    g = grid(3, 3, tri="alternate")
    g.add_embedding("vel", "vec3", "vertex")
    kept = LastGood(("pos", "vel"), whole=True)
    kept.take(g)
    first = kept.copy
    g.set_values("vel", np.ones_like(g.values("vel")))
    pos = g.values("pos").copy()
    kept.take(g)  # same topology: the same copy, its kept values refreshed
    assert kept.copy is first
    np.testing.assert_array_equal(kept.gmap(g).values("vel"), 1.0)
    g.set_values("vel", np.full_like(g.values("vel"), 2.0))  # after the start of the step
    np.testing.assert_array_equal(kept.gmap(g).values("vel"), 1.0)
    sewn = int(np.flatnonzero(g.alphas[2] != np.arange(g.size))[0])
    assert apply_rule(g, "unsew_faces", load_rules("std/topology2d"), "at", at=[sewn]).applied
    kept.take(g)  # the topology changed: a new whole copy
    assert kept.copy is not first and kept.copy.version == g.version
    np.testing.assert_array_equal(kept.gmap(g).alphas, g.alphas)
    np.testing.assert_array_equal(kept.gmap(g).values("vel"), g.values("vel"))
    np.testing.assert_array_equal(first.values("pos"), pos)
