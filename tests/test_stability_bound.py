"""The Gershgorin bound on ω_max and the damping rate after rewrites
(``gmrules.engine.run.stability_bound``).

Reference, written here and independent of the derivative kernels the bound sums: the dense
stiffness K = −∂f/∂x and damping C = −∂f/∂v of the scene's force items by central
differences of the force, one column per free degree of freedom (h = 1e-6 m or m/s: the
forces are smooth, so the columns are exact to ~1e-9 relative), and ω_max² = λ_max(A),
A = M^{-1/2} K M^{-1/2} on the free vertices, by numpy's dense ``eigvalsh`` (likewise the
damping rate from C).  The bound must hold (≥ the exact values, less 1e-6 relative for the
differences) and not be vacuous: on the cloth within 1.6× of ω_max and 2× of the damping
rate, on the tet box within 2× of ω_max (measured: 1.13 and 1.32 on the cloth, 1.08–1.46
on the tet box).  The patched row sums equal those a whole computation gives
at the same state to 1e-12 relative (the same sums, in another order).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.run import Runner, RunOptions
from gmrules.engine.run.items import StepItems
from gmrules.engine.run.scene import setup_scene
from gmrules.engine.run.stability import inverse_masses

CLOTH = """gmap 2
use "std/van_gelder"
use "std/mass2d"
use "std/topology2d"
param young = 4.0e4, poisson = 0.3, thickness = 0.0005, kd = 0.002, cv = 0.0002
param density = 0.3, dt = 0.0005
embedding pick : float on <a0> = 0
scene cloth {
    mesh grid(5, 4, size=(1, 0.8), tri="alternate")
    init { rest_state; van_gelder; corner_mass; lump_mass }
    fix v.pos.y > 0.799 and v.pos.x < 0.5
    step {
        force = vec3(gx, gy, gz) * mass
        face_spring
        viscosity
        integrate symplectic_euler
        apply unsew_faces at n0.pick > 0.5
    }
    run 4 steps
}
"""

TETS = """gmap 3
use "std/fem_tet"
use "std/mass3d"
use "std/topology3d"
param young = 1e5, poisson = 0.3, dt = 1e-5, density = 1000
embedding pick : float on PICK = 0

scene box {
    mesh box(2, 2, 1, size=(0.2, 0.2, 0.1), kind="tet")
    init { rest_state; tet_rest; corner_mass; lump_mass }
    fix v.pos.x < 0.001
    step {
        force = vec3(gx, gy, gz) * mass
        tet_linear
        integrate symplectic_euler
        apply RULE at n0.pick > 0.5
    }
    run 4 steps
}
"""


def _runner(tmp_path: Path, text: str, steps: int = 4) -> Runner:
    path = tmp_path / "s.rules"
    path.write_text(text)
    runner = Runner(setup_scene(path), RunOptions(steps=steps, backend="numpy", fuse=False))
    runner.run()
    return runner


def _dense(runner: StepItems, which: str) -> float:
    """λ_max of M^{-1/2} (−∂f/∂which) M^{-1/2} on the free vertices: central differences
    of the force items, then a dense eigvalsh."""
    gmap = runner.gmap
    x0 = np.array(gmap.values(which), dtype=np.float64)
    w = inverse_masses(gmap)
    free = np.flatnonzero(w > 0)
    h = 1e-6

    def force(u: np.ndarray) -> np.ndarray:
        gmap.set_values(which, u)
        for item in runner.plan.force_items:
            runner._probe(item)
        return np.array(gmap.values("force"), dtype=np.float64)[free].ravel()

    cols = []
    for j in free:
        for b in range(3):
            e = np.zeros_like(x0)
            e[j, b] = h
            cols.append(-(force(x0 + e) - force(x0 - e)) / (2 * h))
    gmap.set_values(which, x0)
    k = np.array(cols).T  # (3F, 3F): row = force dof, column = perturbed dof
    s = np.repeat(np.sqrt(w[free]), 3)
    a = s[:, None] * k * s[None, :]
    return float(np.linalg.eigvalsh(0.5 * (a + a.T))[-1])


def _tear(runner: Runner, rng: np.random.Generator, fraction: float) -> None:
    """Mark a random ``fraction`` of the hooks' cells and run the apply item once."""
    gmap = runner.gmap
    pick = gmap.embedding("pick")
    pick.values = (rng.random(pick.values.shape[0]) < fraction).astype(np.float64)
    item = next(i for i in runner.plan.step if i.kind == "apply")
    for test in runner.plan.step:  # the `at` test, a kernel of the step
        if item.selected_by and item.selected_by in test.writes:
            runner.run_item(test)
    runner.run_item(item)
    gmap.embedding("pick").values = np.zeros(gmap.embedding("pick").values.shape[0])


def _check(runner: Runner, omega_factor: float, rate_factor: float) -> None:
    bound = runner.stiffness_bound()
    assert bound is not None
    omega, rate = bound.omega_rate()
    lam = _dense(runner, "pos")
    assert omega ** 2 >= lam * (1 - 1e-6)
    assert omega ** 2 <= omega_factor ** 2 * lam
    c = _dense(runner, "vel")
    assert rate >= c * (1 - 1e-6)
    if c > 0:
        assert rate <= rate_factor * c
    patched = {k: v.copy() for k, v in bound.rows.sums.items()}
    bound.compute()
    for k, v in patched.items():
        np.testing.assert_allclose(v, bound.rows.sums[k], rtol=1e-12, atol=1e-12 * v.max())


@pytest.mark.parametrize("seed", [0, 1])
def test_the_bound_holds_and_is_tight_on_a_torn_cloth(tmp_path: Path, seed: int,
                                                      rerun_path: str) -> None:
    """Patched from the rows the tear may change (``"dirty"``: the event's change) or from
    those reading a touched dart (``"whole"``: the re-run ran every row)."""
    runner = _runner(tmp_path, CLOTH)
    bound = runner.stiffness_bound()
    assert bound is not None
    bound.compute()  # the rows of this state (the run made them at step 0)
    rng = np.random.default_rng(seed)
    v0 = runner.gmap.count_cells("vertex")
    for _ in range(3):
        _tear(runner, rng, 0.25)
        assert (runner.plan.rerun_change is not None) == (rerun_path == "dirty")
        _check(runner, 1.6, 2.0)
    assert runner.gmap.count_cells("vertex") > v0  # tears met and split vertices
    assert runner.report.stability[-1].bound


@pytest.mark.parametrize(("rule", "orbit"), [("unsew_volumes", "<a0,a1>"),
                                             ("tet_1to4", "volume")])
def test_the_bound_holds_on_a_torn_or_split_tet_box(tmp_path: Path, rule: str, orbit: str,
                                                    rerun_path: str) -> None:
    runner = _runner(tmp_path, TETS.replace("RULE", rule).replace("PICK", orbit))
    bound = runner.stiffness_bound()
    assert bound is not None
    bound.compute()
    rng = np.random.default_rng(3)
    v0 = runner.gmap.count_cells("vertex")
    for _ in range(2):
        _tear(runner, rng, 0.3)
        assert (runner.plan.rerun_change is not None) == (rerun_path == "dirty")
        _check(runner, 2.0, 1.0)
    assert runner.gmap.count_cells("vertex") > v0


def test_a_bound_that_proves_dt_skips_the_estimate(tmp_path: Path) -> None:
    runner = _runner(tmp_path, CLOTH)
    before = len(runner.report.stability)
    _tear(runner, np.random.default_rng(0), 0.25)
    est = runner.report.stability[-1]
    assert len(runner.report.stability) == before + 1
    assert est.bound and est.ok and "Gershgorin bound" in est.describe()


def test_an_unstable_dt_after_a_rewrite_still_warns(tmp_path: Path) -> None:
    """dt just below the limit at the start; tearing splits vertices, whose halves carry
    less mass on the same springs: ω_max rises, the bound cannot prove dt, the Lanczos
    estimate is owed (the last one is less than STABILITY_GAP steps old) and, made, finds dt
    above the limit."""
    probe = _runner(tmp_path, CLOTH, steps=1)
    limit = probe.report.stability[0].dt_limit
    assert limit is not None
    warnings: list[str] = []
    path = tmp_path / "s.rules"
    path.write_text(CLOTH.replace("dt = 0.0005", f"dt = {0.98 * limit!r}"))
    runner = Runner(setup_scene(path), RunOptions(steps=1, backend="numpy", fuse=False,
                                                  on_warning=warnings.append))
    runner.run()
    assert not any("above the stability limit" in w for w in warnings)
    _tear(runner, np.random.default_rng(0), 0.6)
    assert runner.stability_due is not None  # owed (the gap), not proven by the bound
    runner.owed_stability(final=True)  # as the end of a run makes it
    assert any("above the stability limit" in w for w in warnings)
    assert not runner.report.stability[-1].bound
