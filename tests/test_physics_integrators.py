"""Integrators on a mass on a spring: period, convergence orders, energy, stability limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gmrules.physics.integrators import INTEGRATORS, Integrator, register_integrator

M, K = 1.0, 4.0 * math.pi**2  # kg, N/m: ω = 2π rad/s, period 1 s
OMEGA = math.sqrt(K / M)
NAMES = ["explicit_euler", "symplectic_euler", "verlet", "rk2", "rk4"]


def oscillator(c=0.0):
    def accel(x, v, t):
        return -(K * x + c * v) / M

    return accel


def exact(t, c=0.0, x0=1.0):
    """Damped oscillator x'' = −ω² x − (c/m) x', x(0) = x0, v(0) = 0 (underdamped): (x, v)."""
    g = c / (2 * M)
    wd = math.sqrt(OMEGA**2 - g * g)
    env = x0 * math.exp(-g * t)
    x = env * (math.cos(wd * t) + g / wd * math.sin(wd * t))
    v = -env * OMEGA**2 / wd * math.sin(wd * t)
    return x, v


def simulate(name, dt, steps, c=0.0, x0=1.0):
    step = INTEGRATORS[name].step
    accel = oscillator(c)
    x = np.array([[x0, 0.0, 0.0]])
    v = np.zeros_like(x)
    xs = np.empty(steps + 1)
    vs = np.empty(steps + 1)
    xs[0], vs[0] = x[0, 0], 0.0
    for n in range(steps):
        x, v = step(x, v, n * dt, dt, accel)
        xs[n + 1], vs[n + 1] = x[0, 0], v[0, 0]
    return xs, vs


def energy(xs, vs):
    return 0.5 * K * xs**2 + 0.5 * M * vs**2


def test_registry():
    assert set(NAMES) <= set(INTEGRATORS)
    orders = {n: INTEGRATORS[n].order for n in NAMES}
    assert orders == {"explicit_euler": 1, "symplectic_euler": 1, "verlet": 2, "rk2": 2, "rk4": 4}
    assert INTEGRATORS["symplectic_euler"].stability_factor == 2.0
    assert INTEGRATORS["verlet"].stability_factor == 2.0
    assert INTEGRATORS["rk4"].stability_factor == pytest.approx(2 * math.sqrt(2))
    assert not INTEGRATORS["explicit_euler"].stability_factor
    assert not INTEGRATORS["rk2"].stability_factor
    with pytest.raises(ValueError, match="already registered"):
        register_integrator(Integrator("rk4", INTEGRATORS["rk4"].step, 4, 4, 2.8))


@pytest.mark.parametrize("name", NAMES)
def test_stages_count_accel_calls(name):
    calls = []

    def accel(x, v, t):
        calls.append(t)
        return -x

    INTEGRATORS[name].step(np.ones((2, 3)), np.zeros((2, 3)), 0.0, 0.1, accel)
    assert len(calls) == INTEGRATORS[name].stages


def test_period_matches_analytic():
    dt = 1e-3
    xs, _ = simulate("verlet", dt, 3500)
    t = np.arange(len(xs)) * dt
    up = np.flatnonzero((xs[:-1] < 0) & (xs[1:] >= 0))  # upward zero crossings
    tc = t[up] - xs[up] * dt / (xs[up + 1] - xs[up])
    period = np.diff(tc).mean()
    assert period == pytest.approx(2 * math.pi * math.sqrt(M / K), rel=1e-5)


DT_SERIES = {
    "explicit_euler": [1 / 800, 1 / 1600, 1 / 3200],
    "symplectic_euler": [1 / 200, 1 / 400, 1 / 800],
    "verlet": [1 / 100, 1 / 200, 1 / 400],
    "rk2": [1 / 100, 1 / 200, 1 / 400],
    "rk4": [1 / 25, 1 / 50, 1 / 100],
}


T_END = 0.6  # s; not a whole period, where the phase error of some schemes cancels


def observed_order(name, c):
    errs = []
    for dt in DT_SERIES[name]:
        steps = round(T_END / dt)
        xs, vs = simulate(name, dt, steps, c)
        xe, ve = exact(T_END, c)
        errs.append(math.hypot(xs[-1] - xe, (vs[-1] - ve) / OMEGA))  # error of the state
    return np.polyfit(np.log(DT_SERIES[name]), np.log(errs), 1)[0]


@pytest.mark.parametrize("c", [0.0, 0.8], ids=["undamped", "damped"])
@pytest.mark.parametrize("name", NAMES)
def test_convergence_order(name, c):
    assert observed_order(name, c) == pytest.approx(INTEGRATORS[name].order, abs=0.2)


@pytest.mark.parametrize("name", ["symplectic_euler", "verlet"])
def test_symplectic_energy_over_10000_steps(name):
    dt = 0.002  # ω dt = 0.0126, far below the limit 2
    xs, vs = simulate(name, dt, 10_000)
    e = energy(xs, vs)
    assert np.abs(e / e[0] - 1.0).max() < 0.01


@pytest.mark.parametrize("name", ["symplectic_euler", "verlet", "rk4"])
def test_stability_limit(name):
    limit = INTEGRATORS[name].stability_factor / OMEGA
    xs, _ = simulate(name, 0.9 * limit, 2000)
    assert np.abs(xs).max() < 10.0  # bounded below the limit
    xs, _ = simulate(name, 1.1 * limit, 200)
    assert not np.all(np.isfinite(xs)) or np.abs(xs).max() > 1e6  # blows up above it


@pytest.mark.parametrize("name", ["explicit_euler", "rk2"])
def test_unconditionally_unstable_on_undamped_oscillator(name):
    xs, vs = simulate(name, 0.05 / OMEGA, 20_000)  # a tiny step: energy still grows
    e = energy(xs, vs)
    assert e[-1] > e[0] * (1 + 1e-6)
    assert np.all(np.diff(e) > 0)


@pytest.mark.parametrize("name", NAMES)
def test_fixed_vertices_frozen_in_all_stages(name):
    """Vertex 0 is a fixed anchor of a spring; vertex 1 must move as a lone oscillator."""

    def accel2(x, v, t):
        f = -K * (x[1] - x[0])
        return np.stack([-f, f]) / M

    step = INTEGRATORS[name].step
    x = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    v = np.array([[0.5, 0, 0], [0.0, 0, 0]])  # a nonzero velocity on the fixed vertex
    y = np.array([[1.0, 0, 0]])
    w = np.zeros_like(y)
    fixed = np.array([True, False])
    for n in range(50):
        x, v = step(x, v, n * 0.01, 0.01, accel2, fixed=fixed)
        y, w = step(y, w, n * 0.01, 0.01, oscillator())
    np.testing.assert_array_equal(x[0], [0.0, 0, 0])
    np.testing.assert_array_equal(v[0], [0.5, 0, 0])
    np.testing.assert_allclose(x[1], y[0], rtol=1e-12, atol=1e-14)


def test_bad_arguments():
    step = INTEGRATORS["rk4"].step
    x = np.zeros((2, 3))
    with pytest.raises(ValueError, match="dt"):
        step(x, x, 0.0, 0.0, lambda x, v, t: x)
    with pytest.raises(ValueError, match="fixed"):
        step(x, x, 0.0, 0.1, lambda x, v, t: x, fixed=np.array([True]))
    with pytest.raises(ValueError, match="accel returned"):
        step(x, x, 0.0, 0.1, lambda x, v, t: x[:1])


def test_jacobian_schemes_are_registered_with_a_solve_and_no_step():
    """static and implicit_euler solve with the Jacobian (tests/test_solvers.py)."""
    for name in ("static", "implicit_euler"):
        integ = INTEGRATORS[name]
        assert integ.needs_jacobian and integ.step is None and integ.fused is None
        assert integ.stability_factor == math.inf and {"tol", "maxiter"} <= set(integ.options)
    assert not any(INTEGRATORS[n].needs_jacobian for n in NAMES)
