"""The energy blow-up test does not depend on the run's length: fast initial velocities and
very long planned runs are stable runs, while a real blow-up is still caught."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.errors import DivergenceError
from gmrules.engine.run import RunOptions, run_scene
from gmrules.engine.run.checkpoint import load_checkpoint
from gmrules.engine.run.guard import ENERGY_STATE_VERSION, EnergyGuard, energy_floor
from gmrules.engine.run.scene import setup_scene

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

THROWN = """gmap 1
use "std/mass_spring"
use "std/mass1d"
param ks = 500.0, kd = 0.05, cv = 0.0001
param line_density = 0.05
param dt = 1e-5
attribute throw(v: vertex) { v.vel = vec3(20, 0, 5) }
scene thrown {
    mesh polyline(20, length=0.01)
    init { rest_state; edge_springs_constant; segment_mass; lump_mass; throw }
    step {
        force = vec3(gx, gy, gz) * mass
        spring
        viscosity
        integrate symplectic_euler
    }
    run 20000 steps
}
"""


class StopRunError(Exception):
    """Ends a run early from its progress callback."""


def _stop_at(n: int):
    def progress(done: int, total: int) -> None:
        if done >= n:
            raise StopRunError(done)
    return progress


def _runs_to(path: Path, stop: int, **options) -> int:
    with pytest.raises(StopRunError) as info:
        run_scene(path, options=RunOptions(backend="numpy", progress=_stop_at(stop),
                                           **options))
    return info.value.args[0]


def test_a_fast_small_rope_is_not_a_blow_up(tmp_path: Path) -> None:
    path = tmp_path / "thrown.rules"
    path.write_text(THROWN)
    assert _runs_to(path, 60) == 60  # 20,000 steps planned: used to diverge at step 0-4
    assert _runs_to(path, 60, steps=10**8) == 60


def test_a_very_long_run_of_the_rope_example() -> None:
    assert _runs_to(EXAMPLES / "rope.rules", 40, steps=100_000_000) == 40


def test_the_floor_does_not_depend_on_the_run_length(tmp_path: Path) -> None:
    path = tmp_path / "thrown.rules"
    path.write_text(THROWN)
    reports = []
    for steps in (10**3, 10**8):
        ck = tmp_path / f"c{steps}.npz"
        with pytest.raises(StopRunError):
            run_scene(path, options=RunOptions(backend="numpy", steps=steps, checkpoint=ck,
                                               checkpoint_every=5, progress=_stop_at(6)))
        reports.append(load_checkpoint(ck).state["energy"])
    assert reports[0]["floor"] == reports[1]["floor"] > 0
    assert reports[0]["version"] == ENERGY_STATE_VERSION


def test_the_floor_counts_initial_velocities_and_forces(tmp_path: Path) -> None:
    path = tmp_path / "thrown.rules"
    path.write_text(THROWN)
    g = setup_scene(path).gmap
    assert energy_floor(g, 2.0) == 2.0  # no force yet: the initial kinetic energy
    g.set_values("force", np.tile([0.0, 0.0, -1.0], (g.count_cells("vertex"), 1)))
    free = g.count_cells("vertex")  # the thrown rope has no fixed vertex
    assert energy_floor(g, 2.0) == pytest.approx(2.0 + 0.01 * free)


def test_a_real_blow_up_is_still_caught(tmp_path: Path) -> None:
    path = tmp_path / "thrown.rules"
    path.write_text(THROWN.replace("param dt = 1e-5", "param dt = 2e-3"))
    with pytest.raises(DivergenceError, match="diverged"):
        run_scene(path, options=RunOptions(backend="numpy", steps=10**8))


def test_a_version_1_energy_state_gets_a_new_floor() -> None:
    guard = EnergyGuard()
    guard.restore({"window": [1.0] * 3, "lagged_max": 0.0, "floor": 1e-30}, k_now=5.0)
    assert guard.needs_floor and guard.state["k0"] == 5.0
    assert guard.state["window"] == [1.0] * 3
    current = {"version": ENERGY_STATE_VERSION, "window": [], "lagged_max": 2.0, "k0": 1.0,
               "floor": 3.0}
    guard.restore(current, k_now=5.0)
    assert guard.state == current and not guard.needs_floor


RAMPED = """gmap 3
use "std/fem_tet"
use "std/mass3d"

param young = 1e6, poisson = 0.3, density = 1000, cv = 0.5
param ramp = 0.001
param dt = 0.0002

scene ramped {
    mesh box(4, 2, 2, size=(0.5, 0.2, 0.2), kind="tet")
    init { rest_state; tet_rest; corner_mass; lump_mass }
    fix v.pos.x < 0.001
    step {
        force = vec3(gx, gy, gz) * mass * (t / ramp)
        tet_corotational
        viscosity
        integrate symplectic_euler
    }
    run 30 steps
}
"""


def test_a_load_ramped_from_zero_is_not_a_blow_up(tmp_path: Path) -> None:
    """The weight grows from 0 at t = 0: the first step's forces are 0, so a floor taken
    from them alone was ~1e-10 J and the beam's first motion (1e-4 J at step 3) a "blow-up".
    The floor is the largest of the first ENERGY_WINDOW steps' (the load at step 10 here),
    and the run goes on; its kinetic energy stays far below that floor."""
    path = tmp_path / "ramped.rules"
    path.write_text(RAMPED)
    report = run_scene(path, options=RunOptions(steps=30))
    assert report.steps == 30 and report.diverged is None


def test_the_floor_is_the_largest_of_the_first_window_steps() -> None:
    guard = EnergyGuard(window=3)
    guard.start(0.0)
    for floor in (1e-10, 5.0, 2.0):
        assert guard.needs_floor
        guard.raise_floor(floor)
    assert not guard.needs_floor and guard.state["floor"] == 5.0
    assert guard.check(4e6) is None and guard.check(6e6) == 5.0
