"""The stability re-estimate after a rewrite starts from the previous estimate's vectors
(:class:`gmrules.engine.run.stability.WarmStart`, :func:`gmrules.physics.stability.lanczos`)
and agrees with a converged cold estimate, also when the rewrite changes ω_max a lot."""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.rewrite.apply import apply_rule
from gmrules.engine.run import stability as st
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.runner import Runner, setup_scene
from gmrules.physics.springs import spring_stiffness_matvec
from gmrules.physics.stability import lanczos, power_iteration

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

#: a cold power iteration run to convergence, the reference
converged = functools.partial(power_iteration, iters=100_000, tol=1e-12)


def _chain(n: int, stiff: int | None = None, factor: float = 1.0):
    """A chain of n unit masses and unit springs at rest, spring ``stiff`` ``factor`` times
    stiffer, vertex 0 fixed: (matvec, inv_mass)."""
    x = np.zeros((n, 3))
    x[:, 0] = np.arange(n)
    i, j = np.arange(n - 1), np.arange(1, n)
    k = np.ones(n - 1)
    if stiff is not None:
        k[stiff] = factor
    w = np.ones(n)
    w[0] = 0.0
    return spring_stiffness_matvec(x, i, j, k, np.ones(n - 1)), w


def test_lanczos_is_never_below_the_power_iteration_with_the_same_products() -> None:
    matvec, w = _chain(40)
    for k in (1, 3, 10, 30):
        a = lanczos(matvec, w, 40, k, tol=0.0, rng=5)
        b = power_iteration(matvec, w, 40, k, tol=0.0, rng=5)
        assert a.iterations == b.iterations == k
        assert a.omega >= b.omega * (1 - 1e-12)
    exact = converged(matvec, w, 40).omega
    assert lanczos(matvec, w, 40, 120, tol=1e-12).omega <= exact * (1 + 1e-9)


@pytest.mark.parametrize("reach", [60, 10])
def test_warm_start_finds_a_new_stiff_spring_elsewhere(reach: int) -> None:
    """A 100 times stiffer spring near the end of the chain makes a new, localised top
    mode (ω_max seven times higher).  From the old top vector, or from its first ``reach``
    vertices only (a start 20 products cannot carry to the stiff spring), the noise mixed
    into the start finds it, and the estimate agrees with a converged cold one."""
    before = lanczos(*_chain(60), 60, 60, tol=1e-10)
    start = before.vector.copy()
    start[reach:] = 0.0
    matvec, w = _chain(60, stiff=50, factor=100.0)
    warm = lanczos(matvec, w, 60, 20, start=start)
    cold = converged(matvec, w, 60)
    assert cold.omega > 4 * before.omega  # a substantial change
    assert warm.converged and warm.iterations < 20
    assert abs(warm.omega - cold.omega) <= 1e-6 * cold.omega
    if reach < 60:  # without the noise, the local start misses the stiff spring
        assert lanczos(matvec, w, 60, 20, start=start, mix=0.0).omega < 0.5 * cold.omega


def _cloth(tmp_path: Path) -> Runner:
    setup = setup_scene(EXAMPLES / "tearing_cloth.rules", overrides={"n": 8})
    runner = Runner(setup, RunOptions(out_dir=tmp_path, fuse=False))
    runner.run_init()
    runner.choose_dt()
    return runner


def _estimate(runner: Runner, warm: st.WarmStart | None) -> st.Stability:
    return st.estimate_stability(runner.plan, runner.gmap, runner.params, runner.dt,
                                 runner._probe, 0, warm)


@pytest.mark.parametrize("stiffen", [1.0, 30.0])
def test_warm_re_estimate_after_a_tear_agrees_with_a_converged_cold_one(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, stiffen: float) -> None:
    """Tear the small cloth along a row of edges (vertices split), re-run the init items on
    the touched cells as the runner does, optionally stiffen the springs there 30 times
    (ω_max more than doubles), then re-estimate from the previous vectors."""
    runner = _cloth(tmp_path)
    g = runner.gmap
    warm = st.WarmStart()
    first = _estimate(runner, warm)
    pos = g.dart_values("pos", g.darts())
    row = g.darts()[np.abs(pos[:, 1] - 0.5) < 1e-9]
    report = apply_rule(g, "unsew_faces", runner.setup.symbols, "at", at=row, anchor="match")
    assert report.applied > 0 and g.count_cells("vertex") > 81
    runner.plan.rerun_init(g, runner.params, report.touched)
    edges = report.touched[(0,)]
    kf = g.values("kf").copy()
    kf[edges] *= stiffen
    g.set_values("kf", kf)
    again = _estimate(runner, warm)
    assert max(warm.iterations.values()) < 20
    _converged_cold(monkeypatch)
    cold = _estimate(runner, None)
    if stiffen > 1:
        assert cold.omega_max > 2 * first.omega_max
    assert again.omega_max == pytest.approx(cold.omega_max, rel=1e-5)
    assert again.damping == pytest.approx(cold.damping, rel=1e-5)


def _converged_cold(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make the runner's cold estimates converged power iterations (the reference)."""
    def cold_or_warm(matvec, inv_mass, n, iters, start=None, mix=0.1):
        if start is None:
            return converged(matvec, inv_mass, n)
        return lanczos(matvec, inv_mass, n, iters, start=start, mix=mix)

    monkeypatch.setattr(st, "lanczos", cold_or_warm)


def test_cold_estimate_is_within_1e_4_of_the_converged_one(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """The cold estimate (Lanczos, at most COLD_ITERS products from seeded noise) against
    converged power iterations, on the small cloth: ω_max and the damping rate."""
    runner = _cloth(tmp_path)
    quick = _estimate(runner, None)
    _converged_cold(monkeypatch)
    exact = _estimate(runner, None)
    assert quick.omega_max <= exact.omega_max * (1 + 1e-9)  # a lower bound
    assert quick.omega_max == pytest.approx(exact.omega_max, rel=1e-4)
    assert quick.damping == pytest.approx(exact.damping, rel=1e-4)


def test_lanczos_gives_nan_not_an_error_on_non_finite_products() -> None:
    """A force item that writes NaN makes the estimate NaN (the runner then reports
    non-finite values) instead of a LinAlgError from the tridiagonal eigensolver."""
    def matvec(u: np.ndarray) -> np.ndarray:
        return np.full_like(u, np.nan)

    for start in (None, np.ones((4, 3))):
        res = lanczos(matvec, np.ones(4), 4, 10, start=start)
        assert math.isnan(res.omega) and not res.converged
