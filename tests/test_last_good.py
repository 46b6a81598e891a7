"""The state kept at the start of each step for the last good frame.

A rewriting step keeps a whole copy of the G-map (``GMap.copy(live=True)``: its live darts
only, ``tests/test_gmap_live_copy.py``), refreshed in place while the topology is the same
(same version and as many live darts), with dead darts too; runs that diverge after tears
and after removals write the state a run stopped before that step ends with."""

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
from gmrules.testing.strategies import assert_gmaps_equal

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


def _holed_grid() -> tuple:
    """A 4 × 3 grid of triangles with a ``vel`` embedding (distinct values), its face 7
    removed: the vertex count stays 20 but the vertex ids of 42 darts change (ids follow
    the smallest dart).  The embeddings are left at the topology before the removal."""
    g = grid(4, 3, tri="alternate")
    vel = np.arange(3.0 * g.count_cells("vertex")).reshape(-1, 3)
    g.add_embedding("vel", "vec3", "vertex", values=vel)
    before = g.cell_index("vertex").labels.copy()
    g.remove_darts(g.darts_of_orbit(g.one_dart_per_cell("face")[7], "face"))
    darts = g.darts()
    assert g.n_darts < g.size and g.count_cells("vertex") == 20
    assert np.any(before[darts] != g.cell_index("vertex").labels[darts])
    return g, darts


def test_a_whole_copy_holds_the_live_darts_and_is_refreshed_in_place() -> None:
    """With dead darts, the kept copy is the live G-map compacted (alphas, every
    embedding's value at each dart); a take at the same topology refreshes its values in
    place (the copy has fewer darts than the G-map's high-water mark: same topology all the
    same), and its values are seen from the same darts as the G-map's, although the take
    that made it found the embeddings at the topology before the removal."""
    g, darts = _holed_grid()
    kept = LastGood(("pos", "vel"), whole=True)
    kept.take(g)
    first = kept.copy
    assert first is not None and first.size == first.n_darts == g.n_darts < g.size
    kept.take(g)  # the same topology: refreshed in place
    assert kept.copy is first
    assert set(first.embeddings) == {"pos", "vel"} < set(g.embeddings)  # the names only
    assert_gmaps_equal(first, g.copy(embeddings=("pos", "vel")), up_to_compaction=True)
    g.set_values("vel", -g.values("vel"))
    kept.take(g)
    assert kept.copy is first
    np.testing.assert_array_equal(first.dart_values("vel", first.darts()),
                                  g.dart_values("vel", darts))


def test_a_fused_step_with_dead_darts_copies_only_after_a_topology_change() -> None:
    g, _ = _holed_grid()
    kept = LastGood(("pos", "vel"), whole=True)
    program = SimpleNamespace(kept={"pos": g.values("pos").copy(),
                                    "vel": np.full_like(g.values("vel"), 3.0)})
    kept.kept_by(program, g)  # type: ignore[arg-type]
    first = kept.copy
    kept.kept_by(program, g)  # type: ignore[arg-type]
    assert first is not None and kept.copy is first and first.size == g.n_darts
    np.testing.assert_array_equal(kept.gmap(g).values("vel"), 3.0)


REMOVAL = """gmap 2
use "std/fem_tri"
use "std/mass2d"
use "std/cut2d"
param young = 1e5, poisson = 0.3, density = 1000, thickness = 0.01
param dt = 0.1
param blade_point = vec3(0.45, 0.25, 0), blade_n = vec3(1, 0, 0)
param blade_dir = vec3(0, -1, 0), blade_speed = 0.5
attribute moving(v: vertex) {
    v.vel = vec3(0.5 * (v.pos.x - 0.4), 0.1, 0)
}
scene block {
    mesh grid(8, 2, size=(0.8, 0.2), tri="alternate")
    init { rest_state; tri_rest; corner_mass; lump_mass; moving }
    step {
        force = vec3(0, 0, 0)
        tri_corotational
        integrate symplectic_euler
        blade_tool
        cut_touch
        apply { cut_free; cut_remove }
    }
    run 400 steps
}
"""


@pytest.mark.parametrize("fuse", [True, False])
def test_a_run_diverging_after_removals_writes_only_the_live_state_at_its_step(
        tmp_path: Path, fuse: bool) -> None:
    """A free 0.8 × 0.2 m membrane (8 × 2 squares in triangles, std/fem_tri) pulled apart,
    cut by removal (std/cut2d) with a blade coming down at x = 0.45 m, at dt = 0.1 s (1.3
    times symplectic Euler's limit, 0.076 s): the triangles the blade touches are removed
    in the first steps, and the run blows up at step 14.  Its last good frame and kept copy
    hold only live darts and are the state a run stopped before that step ends with (the
    kept embeddings at each dart, exactly; the frame's points and velocities in the
    writer's order, its triangles the live ones)."""
    path = tmp_path / "block.rules"
    path.write_text(REMOVAL)
    runner = Runner(setup_scene(path), RunOptions(steps=400, fuse=fuse, out_dir=tmp_path / "a"))
    with pytest.raises(DivergenceError) as info:
        runner.run()
    err = info.value
    assert err.last_good is not None and err.step > 2
    assert runner.report.rules["cut_remove"].applied > 0
    again = Runner(setup_scene(path), RunOptions(steps=err.step, fuse=fuse,
                                                 out_dir=tmp_path / "b"))
    again.run()
    g = again.gmap
    assert g.n_darts < g.size  # the removed triangles' darts are dead
    kept = runner._last_good.gmap(runner.gmap)
    assert kept.size == kept.n_darts == g.n_darts
    assert_gmaps_equal(kept, g, up_to_compaction=True, embeddings=False)
    for name in runner._last_good.names:
        np.testing.assert_array_equal(kept.dart_values(name, kept.darts()),
                                      g.dart_values(name, g.darts()))
    last = meshio.read(err.last_good)
    assert last.points.shape[0] == g.count_cells("vertex")
    assert sum(len(c.data) for c in last.cells) == g.count_cells("face") < 32
    pos, vel = g.values("pos"), g.values("vel")
    mine, theirs = np.lexsort(last.points.T), np.lexsort(pos.T)  # the writer's point order
    assert np.array_equal(last.points[mine], pos[theirs])
    assert np.array_equal(last.point_data["vel"][mine], vel[theirs])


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



def test_the_kept_copy_holds_the_embeddings_the_last_good_frame_writes_only(
        tmp_path: Path) -> None:
    """The removal membrane of the test above with a series output writing ``vel``: the
    kept copy of its rewriting step holds ``pos`` and ``vel``, not the G-map's other
    embeddings (rest state, masses, stiffness: the frame does not write them)."""
    path = tmp_path / "block.rules"
    path.write_text(REMOVAL.replace("run 400 steps",
                                    'run 400 steps every 100 -> "out/block.pvd" write vel'))
    runner = Runner(setup_scene(path), RunOptions(steps=400, out_dir=tmp_path))
    with pytest.raises(DivergenceError) as info:
        runner.run()
    kept = runner._last_good.gmap(runner.gmap)
    assert set(kept.embeddings) == {"pos", "vel"} < set(runner.gmap.embeddings)
    frame = meshio.read(info.value.last_good)
    assert set(frame.point_data) >= {"vel"}
    assert frame.points.shape[0] == kept.count_cells("vertex")
