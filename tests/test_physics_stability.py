"""ω_max estimates: power iteration vs dense/sparse eigensolvers, FD vs analytic stiffness,
Gershgorin-style bound, critical dt."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from gmrules.physics.integrators import INTEGRATORS
from gmrules.physics.springs import (
    eval_springs,
    spring_jacobian_blocks,
    spring_stiffness_matrix,
    spring_stiffness_matvec,
)
from gmrules.physics.stability import (
    critical_dt,
    fd_matvec,
    omega_max_power_iteration,
    spring_omega_bound,
)


def network(n=20, s=60, seed=3):
    """Random network of stretched springs (l0 ≤ L, so K is PSD), random masses, 2 fixed."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, (n, 3))
    i = rng.integers(0, n, s)
    j = (i + rng.integers(1, n, s)) % n
    L = np.linalg.norm(x[j] - x[i], axis=1)
    l0 = L * rng.uniform(0.7, 1.0, s)
    k = rng.uniform(10.0, 100.0, s)
    m = rng.uniform(0.5, 2.0, n)
    inv_mass = 1.0 / m
    inv_mass[:2] = 0.0
    return x, i, j, k, l0, inv_mass


def true_omega(x, i, j, k, l0, inv_mass):
    K = spring_stiffness_matrix(spring_jacobian_blocks(x, i, j, k, l0), i, j, len(x)).toarray()
    s = np.repeat(np.sqrt(inv_mass), 3)
    lam = np.linalg.eigvalsh(s[:, None] * K * s[None, :])
    return math.sqrt(lam[-1]), K, s


def test_power_iteration_matches_dense_and_eigsh():
    x, i, j, k, l0, w = network()
    omega, K, s = true_omega(x, i, j, k, l0, w)
    B = sp.csr_matrix(s[:, None] * K * s[None, :])
    lam_eigsh = spla.eigsh(B, k=1, which="LA", return_eigenvectors=False)[0]
    assert math.sqrt(lam_eigsh) == pytest.approx(omega, rel=1e-8)
    est = omega_max_power_iteration(
        spring_stiffness_matvec(x, i, j, k, l0), w, len(x), iters=3000, tol=1e-12
    )
    assert est == pytest.approx(omega, rel=1e-4)
    assert est <= omega * (1 + 1e-12)  # a Rayleigh quotient: never above the truth
    # the default budget is already within a few percent
    quick = omega_max_power_iteration(spring_stiffness_matvec(x, i, j, k, l0), w, len(x))
    assert quick == pytest.approx(omega, rel=0.05)


def test_fd_matvec_agrees_with_analytic():
    x, i, j, k, l0, w = network()

    def force(y):
        return eval_springs(y, np.zeros_like(y), i, j, k, l0, 0.0)

    rng = np.random.default_rng(5)
    u = rng.standard_normal(x.shape)
    Ku = spring_stiffness_matvec(x, i, j, k, l0)(u)
    np.testing.assert_allclose(fd_matvec(force, x)(u), Ku, rtol=1e-6, atol=1e-6 * np.abs(Ku).max())
    a = omega_max_power_iteration(spring_stiffness_matvec(x, i, j, k, l0), w, len(x), 300, 0, 7)
    b = omega_max_power_iteration(fd_matvec(force, x), w, len(x), 300, 0, 7)
    assert b == pytest.approx(a, rel=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_bound_is_above_truth(seed):
    x, i, j, k, l0, w = network(seed=seed)
    omega, _, _ = true_omega(x, i, j, k, l0, w)
    assert spring_omega_bound(i, j, k, w, x, l0) >= omega
    assert spring_omega_bound(i, j, k, w) >= omega  # l0 ≤ L here, so ‖K_s‖ = k_s
    # also with compressed springs (negative transverse stiffness, bounded by |1 − l0/L|)
    l0c = l0 * 3.0
    Kc = spring_stiffness_matrix(spring_jacobian_blocks(x, i, j, k, l0c), i, j, len(x)).toarray()
    s = np.repeat(np.sqrt(w), 3)
    lam = np.abs(np.linalg.eigvalsh(s[:, None] * Kc * s[None, :])).max()
    assert spring_omega_bound(i, j, k, w, x, l0c) >= math.sqrt(lam)


def test_bound_tight_on_long_chain():
    n = 200
    x = np.column_stack([np.arange(n), np.zeros(n), np.zeros(n)]).astype(float)
    i, j = np.arange(n - 1), np.arange(1, n)
    w = np.ones(n)
    omega = omega_max_power_iteration(spring_stiffness_matvec(x, i, j, 5.0, 1.0), w, n, 3000, 1e-12)
    bound = spring_omega_bound(i, j, 5.0, w)
    assert bound == pytest.approx(math.sqrt(4 * 5.0), rel=1e-12)
    assert omega <= bound <= 1.01 * omega


def test_critical_dt():
    assert critical_dt(10.0, "symplectic_euler") == pytest.approx(0.2)
    assert critical_dt(10.0, "verlet") == pytest.approx(0.2)
    assert critical_dt(10.0, "rk4") == pytest.approx(2 * math.sqrt(2) / 10)
    assert critical_dt(10.0, "explicit_euler") == 0.0
    assert critical_dt(0.0, "verlet") == math.inf
    with pytest.raises(ValueError, match="unknown integrator"):
        critical_dt(1.0, "leapfrog2")
    with pytest.raises(ValueError):
        critical_dt(-1.0, "verlet")


@pytest.mark.parametrize("factor, stable", [(0.95, True), (1.1, False)])
def test_critical_dt_predicts_network_blow_up(factor, stable):
    """Symplectic Euler on the random network, linearised at rest (l0 = L)."""
    x, i, j, k, _, w = network()
    l0 = np.linalg.norm(x[j] - x[i], axis=1)
    omega = omega_max_power_iteration(
        spring_stiffness_matvec(x, i, j, k, l0), w, len(x), iters=3000, tol=1e-12
    )
    dt = factor * critical_dt(omega, "symplectic_euler")
    fixed = w == 0.0
    rng = np.random.default_rng(0)
    y = x + 1e-6 * rng.standard_normal(x.shape) * ~fixed[:, None]
    v = np.zeros_like(x)

    def accel(y, v, t):
        return eval_springs(y, v, i, j, k, l0, 0.0) * w[:, None]

    step = INTEGRATORS["symplectic_euler"].step
    for n in range(60):  # unstable modes grow ≥ ~2× per step at 1.1× the limit
        y, v = step(y, v, n * dt, dt, accel, fixed)
    amp = np.abs(y - x).max()
    assert (amp < 1e-4) == stable


def _spectral_radius_symplectic(omega: float, c: float, dt: float) -> float:
    step = np.array([[1.0 - omega**2 * dt**2 - 0.0, dt * (1.0 - c * dt)],
                     [-(omega**2) * dt, 1.0 - c * dt]])
    return float(np.max(np.abs(np.linalg.eigvals(step))))


@pytest.mark.parametrize(("omega", "c"), [(6.0, 0.0), (6.0, 5.0), (6.0, 40.0), (0.0, 3.0),
                                          (100.0, 1.0)])
def test_damped_limit_is_sharp_for_symplectic_euler(omega: float, c: float) -> None:
    from gmrules.physics.stability import critical_dt

    dt = critical_dt(omega, "symplectic_euler", damping=c)
    assert _spectral_radius_symplectic(omega, c, 0.99 * dt) <= 1.0 + 1e-12
    assert _spectral_radius_symplectic(omega, c, 1.02 * dt) > 1.0


def test_damping_only_lowers_the_limit() -> None:
    from gmrules.physics.stability import critical_dt

    assert critical_dt(10.0, "verlet", damping=0.0) == pytest.approx(0.2)
    assert critical_dt(10.0, "verlet", damping=5.0) < 0.2
    assert critical_dt(10.0, "explicit_euler", damping=5.0) == 0.0
    with pytest.raises(ValueError):
        critical_dt(10.0, "verlet", damping=-1.0)


def _step_radius(name: str, omega: float, c: float, dt: float) -> float:
    """Spectral radius of one step of the registered integrator ``name`` (its own code) on
    x'' = −ω² x − c x': the step is linear, so its matrix is its action on (x, v) = e1, e2."""
    from gmrules.physics.integrators import INTEGRATORS

    step = INTEGRATORS[name].step

    def accel(x, v, t):
        return -omega**2 * x - c * v

    cols = []
    for x0, v0 in ((1.0, 0.0), (0.0, 1.0)):
        x, v = step(np.array([[x0, 0.0, 0.0]]), np.array([[v0, 0.0, 0.0]]), 0.0, dt, accel)
        cols.append([x[0, 0], v[0, 0]])
    return float(np.max(np.abs(np.linalg.eigvals(np.array(cols).T))))


@pytest.mark.parametrize(("omega", "c"), [(10.0, 3.0), (10.0, 10.0), (10.0, 50.0),
                                          (10.0, 0.1), (0.0, 4.0)])
def test_damped_rk4_limit_holds_for_every_mode_below_the_maxima(omega: float, c: float
                                                                ) -> None:
    """critical_dt(ω_max, rk4, c_max) is stable for every mode (ω ≤ ω_max, c ≤ c_max) by
    RK4's own step, and 1 % more is unstable for one of them (the bound is sharp)."""
    from gmrules.physics.stability import critical_dt

    dt = critical_dt(omega, "rk4", damping=c)
    modes = [(w, d) for w in np.linspace(0.0, omega, 41) for d in np.linspace(0.0, c, 41)]
    assert max(_step_radius("rk4", w, d, 0.999 * dt) for w, d in modes) <= 1.0 + 1e-9
    assert max(_step_radius("rk4", w, d, 1.01 * dt) for w, d in modes) > 1.0 + 1e-9


def test_damped_rk4_limit_beats_the_scaled_symplectic_form() -> None:
    """With damping c = 0.3 ω the top mode alone allows ω dt = 2.96 on RK4; the bound over
    every mode below the maxima is the undamped 2√2 (the undamped mode at ω_max), where the
    symplectic-Euler-shaped formula used before gave 2.44 (14 % short)."""
    from gmrules.physics.rk_limit import mode_limit
    from gmrules.physics.stability import critical_dt

    rk4 = (1.0, 1.0, 0.5, 1.0 / 6.0, 1.0 / 24.0)
    assert mode_limit(rk4, np.array([0.3]))[0] == pytest.approx(2.9595, abs=2e-3)
    assert _step_radius("rk4", 1.0, 0.3, 2.95) <= 1.0 + 1e-12
    assert _step_radius("rk4", 1.0, 0.3, 2.97) > 1.0
    assert critical_dt(1.0, "rk4", damping=0.3) == pytest.approx(2 * math.sqrt(2), rel=1e-9)
