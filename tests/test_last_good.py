"""The state kept at the start of each step for the last good frame."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import meshio
import numpy as np
import pytest
from gmrules.engine.errors import DivergenceError
from gmrules.engine.mesh.generators import grid
from gmrules.engine.rewrite.apply import apply_rule, load_rules
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.last_good import LastGood
from gmrules.engine.run.scene import setup_scene

TEARING = Path(__file__).resolve().parents[1] / "examples" / "tearing_cloth.rules"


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


def test_a_fused_rewriting_step_copies_the_gmap_only_after_a_topology_change() -> None:
    g = grid(3, 3, tri="alternate")
    g.add_embedding("vel", "vec3", "vertex")
    kept = LastGood(("pos", "vel"), whole=True)
    program = SimpleNamespace(kept={"pos": g.values("pos").copy(),
                                    "vel": np.full_like(g.values("vel"), 3.0)})
    kept.kept_by(program, g)  # type: ignore[arg-type]
    first = kept.copy
    assert first is not None
    kept.kept_by(program, g)  # type: ignore[arg-type]
    assert kept.copy is first  # nothing rewritten: nothing copied
    np.testing.assert_array_equal(kept.gmap(g).values("vel"), 3.0)  # the fused run's
    sewn = int(np.flatnonzero(g.alphas[2] != np.arange(g.size))[0])
    assert apply_rule(g, "unsew_faces", load_rules("std/topology2d"), "at", at=[sewn]).applied
    assert kept.gmap(g) is first  # a rewrite within the step: the step's start topology
    program.kept = {"pos": g.values("pos").copy(), "vel": g.values("vel").copy()}
    kept.kept_by(program, g)  # type: ignore[arg-type]
    assert kept.copy is not first and kept.copy.version == g.version
    np.testing.assert_array_equal(kept.gmap(g).alphas, g.alphas)


@pytest.mark.parametrize("fuse", [True, False])
def test_a_run_diverging_after_tears_writes_the_state_at_the_start_of_its_step(
        tmp_path: Path, fuse: bool) -> None:
    """The tearing cloth at 6 × 6 with dt = 20 ms (about 1.2 times its limit) tears along
    every interior edge within a few steps and blows up at step 14: the last good frame is
    the state a run stopped before that step ends with (its points and velocities, exactly,
    in the frame writer's order)."""
    over = {"n": 6.0, "tear_strain": 0.05, "dt": 0.02}
    runner = Runner(setup_scene(TEARING, overrides=over),
                    RunOptions(steps=400, fuse=fuse, out_dir=tmp_path / "a"))
    with pytest.raises(DivergenceError) as info:
        runner.run()
    err = info.value
    assert err.last_good is not None and err.step > 2
    assert runner.report.rules["unsew_faces"].applied > 0
    last = meshio.read(err.last_good)
    again = Runner(setup_scene(TEARING, overrides=over),
                   RunOptions(steps=err.step, fuse=fuse, out_dir=tmp_path / "b"))
    again.run()
    assert last.points.shape[0] == again.gmap.count_cells("vertex") > 49  # split vertices
    pos, vel = again.gmap.values("pos"), again.gmap.values("vel")
    mine, theirs = np.lexsort(last.points.T), np.lexsort(pos.T)  # the writer's point order
    assert np.array_equal(last.points[mine], pos[theirs])
    assert np.array_equal(last.point_data["vel"][mine], vel[theirs])
