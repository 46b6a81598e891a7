"""Time integrators for second-order systems x'' = a(x, v, t) on arrays.

Every stepper has the signature ``step(x, v, t, dt, accel, fixed=None) -> (x_new, v_new)``
where ``x`` (m) and ``v`` (m/s) have shape (N, 3), ``t`` and ``dt`` are in s, ``accel(x, v,
t)`` returns accelerations of shape (N, 3) in m/s², and ``fixed`` is an optional boolean mask
of shape (N,): fixed vertices keep their position and velocity (they are also frozen inside
the stages of multi-stage schemes).  Inputs are never modified.

Schemes that solve with the forces' Jacobian (``static``, ``implicit_euler``) have no such
``step``: their :attr:`Integrator.solve` is ``solve(x, v, t, dt, system, **options) -> (x_new,
v_new, stats)`` on a :class:`gmrules.physics.solvers.System` (forces, Jacobian, masses,
fixed vertices), with the keyword options of :attr:`Integrator.options`.

:data:`INTEGRATORS` maps names to :class:`Integrator` records (meshio-style registry; add
your own with :func:`register_integrator`).  ``stability_factor`` is the largest stable
ω·dt for the undamped oscillator x'' = −ω² x, so dt_crit = stability_factor / ω_max; 0 means
no dt is stable (the scheme's stability region misses the imaginary axis).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from gmrules.physics.fused import explicit_euler_inplace, symplectic_euler_inplace
from gmrules.physics.solvers import DIRECT_MAX, MAXITER, TOL, backward_euler, static_solve

__all__ = [
    "INTEGRATORS",
    "Accel",
    "Integrator",
    "explicit_euler",
    "register_integrator",
    "rk2",
    "rk4",
    "symplectic_euler",
    "velocity_verlet",
]

ArrayF = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_] | None
Accel = Callable[[ArrayF, ArrayF, float], ArrayF]
Step = Callable[..., tuple[ArrayF, ArrayF]]


def _free(fixed: Mask, n: int) -> npt.NDArray[np.float64] | None:
    """Column of 1.0 for free and 0.0 for fixed vertices, or None when nothing is fixed."""
    if fixed is None:
        return None
    m = np.asarray(fixed, dtype=bool)
    if m.shape != (n,):
        raise ValueError(f"fixed must be a boolean mask of shape ({n},), got {m.shape}")
    return (~m).astype(np.float64)[:, None]


def _rates(
    x: ArrayF, v: ArrayF, t: float, accel: Accel, free: ArrayF | None
) -> tuple[ArrayF, ArrayF]:
    """(dx/dt, dv/dt) = (v, a) with fixed rows zeroed."""
    a = np.asarray(accel(x, v, t), dtype=np.float64)
    if a.shape != x.shape:
        raise ValueError(f"accel returned shape {a.shape}, expected {x.shape}")
    if free is None:
        return v, a
    return v * free, a * free


def _check(x: ArrayF, v: ArrayF, dt: float) -> tuple[ArrayF, ArrayF]:
    x = np.asarray(x, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if x.shape != v.shape:
        raise ValueError(f"x and v must have the same shape, got {x.shape} and {v.shape}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"time step dt must be finite and > 0 s, got {dt!r}")
    return x, v


def explicit_euler(
    x: ArrayF, v: ArrayF, t: float, dt: float, accel: Accel, fixed: Mask = None
) -> tuple[ArrayF, ArrayF]:
    """Forward Euler: x' = x + dt v, v' = v + dt a(x, v, t).  Order 1, 1 evaluation."""
    x, v = _check(x, v, dt)
    dx, dv = _rates(x, v, t, accel, _free(fixed, len(x)))
    return x + dt * dx, v + dt * dv


def symplectic_euler(
    x: ArrayF, v: ArrayF, t: float, dt: float, accel: Accel, fixed: Mask = None
) -> tuple[ArrayF, ArrayF]:
    """Semi-implicit (symplectic) Euler: v' = v + dt a(x, v, t), x' = x + dt v'.  Order 1."""
    x, v = _check(x, v, dt)
    free = _free(fixed, len(x))
    _, dv = _rates(x, v, t, accel, free)
    v1 = v + dt * dv
    return x + dt * (v1 if free is None else v1 * free), v1


def velocity_verlet(
    x: ArrayF, v: ArrayF, t: float, dt: float, accel: Accel, fixed: Mask = None
) -> tuple[ArrayF, ArrayF]:
    """Velocity (Störmer–)Verlet.  Order 2, 2 evaluations (this stepper keeps no state).

    x' = x + dt v + ½ dt² a0;  a1 = a(x', v + dt a0, t + dt);  v' = v + ½ dt (a0 + a1)
    (Hairer, Lubich, Wanner, "Geometric numerical integration", 2006, eq. I.1.17).  Forces
    that do not depend on v make this the symplectic Störmer–Verlet scheme; for
    velocity-dependent forces (damping) a1 uses the Euler predictor v + dt a0, whose O(dt²)
    error keeps the scheme of order 2 (the half-step velocity would make it order 1).
    """
    x, v = _check(x, v, dt)
    free = _free(fixed, len(x))
    dx, a0 = _rates(x, v, t, accel, free)
    x1 = x + dt * dx + 0.5 * dt * dt * a0
    _, a1 = _rates(x1, v + dt * a0, t + dt, accel, free)
    return x1, v + 0.5 * dt * (a0 + a1)


def rk2(
    x: ArrayF, v: ArrayF, t: float, dt: float, accel: Accel, fixed: Mask = None
) -> tuple[ArrayF, ArrayF]:
    """Explicit midpoint rule (RK2): y' = y + dt F(y + ½ dt F(y, t), t + ½ dt).  Order 2."""
    x, v = _check(x, v, dt)
    free = _free(fixed, len(x))
    k1x, k1v = _rates(x, v, t, accel, free)
    k2x, k2v = _rates(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v, t + 0.5 * dt, accel, free)
    return x + dt * k2x, v + dt * k2v


def rk4(
    x: ArrayF, v: ArrayF, t: float, dt: float, accel: Accel, fixed: Mask = None
) -> tuple[ArrayF, ArrayF]:
    """Classical 4-stage Runge–Kutta on (x, v).  Order 4."""
    x, v = _check(x, v, dt)
    free = _free(fixed, len(x))
    h = 0.5 * dt
    k1x, k1v = _rates(x, v, t, accel, free)
    k2x, k2v = _rates(x + h * k1x, v + h * k1v, t + h, accel, free)
    k3x, k3v = _rates(x + h * k2x, v + h * k2v, t + h, accel, free)
    k4x, k4v = _rates(x + dt * k3x, v + dt * k3v, t + dt, accel, free)
    return (
        x + dt / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x),
        v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v),
    )


@dataclass(frozen=True)
class Integrator:
    """A registered time integrator.

    Attributes:
        name: Registry key, as written after ``integrate`` in a scene.
        step: ``step(x, v, t, dt, accel, fixed=None) -> (x, v)``; None for a scheme that
            solves with the Jacobian (``solve``).
        order: Global order of accuracy (0: no time accuracy, the static solve).
        stages: Calls to ``accel`` per step (Newton iterations vary: 0 for ``solve``).
        stability_factor: Largest stable ω dt for x'' = −ω² x (0: none is stable).
        fused: for a single-stage scheme, ``fused(x, v, f, m, fixed, dt) -> kinetic energy``
            updating x and v in place from the force f at the start of the step
            (:mod:`gmrules.physics.fused`); None otherwise.
        solve: ``solve(x, v, t, dt, system, **options) -> (x, v, stats)`` for a scheme that
            needs the forces' Jacobian (:mod:`gmrules.physics.solvers`); None otherwise.
        options: the keyword options of ``solve`` and their defaults (``integrate
            NAME(key=value, ...)`` in a scene).
        polynomial: for a Runge–Kutta scheme, the coefficients of its stability polynomial
            R(z) (constant first: one step multiplies u' = λu by R(λ dt)), from which the
            damped limit is computed (:mod:`gmrules.physics.rk_limit`); empty otherwise.
    """

    name: str
    step: Step | None
    order: int
    stages: int
    stability_factor: float
    fused: Callable[..., float] | None = None
    solve: Callable[..., tuple[ArrayF, ArrayF, Any]] | None = None
    options: Mapping[str, float] = field(default_factory=dict)
    polynomial: tuple[float, ...] = ()

    @property
    def needs_jacobian(self) -> bool:
        """Whether the scheme solves with the Jacobian of the forces (``solve``)."""
        return self.solve is not None


INTEGRATORS: dict[str, Integrator] = {}


def register_integrator(integrator: Integrator, replace: bool = False) -> Integrator:
    """Add ``integrator`` to :data:`INTEGRATORS`; refuses to overwrite unless ``replace``."""
    if integrator.name in INTEGRATORS and not replace:
        raise ValueError(f"an integrator named {integrator.name!r} is already registered")
    INTEGRATORS[integrator.name] = integrator
    return integrator


# Stability factors on x'' = −ω² x (z = i ω dt on the imaginary axis):
#   explicit Euler |1 + z| > 1 and RK2 |1 + z + z²/2| = sqrt(1 + (ωdt)⁴/4) > 1 for all ωdt > 0;
#   symplectic Euler and Verlet: |trace| of the step matrix, |2 − (ωdt)²| ≤ 2 ⇔ ωdt ≤ 2;
#   RK4: |1 + z + z²/2 + z³/6 + z⁴/24| ≤ 1 on the imaginary axis ⇔ ωdt ≤ 2√2;
#   implicit Euler: |1/(1 − z)| ≤ 1 on the whole imaginary axis (no limit: factor inf);
#   the static solve has no time step to limit (factor inf).
_NEWTON = {"tol": TOL, "maxiter": MAXITER}
for _integ in (
    Integrator("explicit_euler", explicit_euler, 1, 1, 0.0, explicit_euler_inplace,
               polynomial=(1.0, 1.0)),
    Integrator("symplectic_euler", symplectic_euler, 1, 1, 2.0, symplectic_euler_inplace),
    Integrator("verlet", velocity_verlet, 2, 2, 2.0),
    Integrator("rk2", rk2, 2, 2, 0.0, polynomial=(1.0, 1.0, 0.5)),
    Integrator("rk4", rk4, 4, 4, 2.0 * math.sqrt(2.0),
               polynomial=(1.0, 1.0, 0.5, 1.0 / 6.0, 1.0 / 24.0)),
    Integrator("implicit_euler", None, 1, 0, math.inf, solve=backward_euler,
               options={**_NEWTON, "direct_max": DIRECT_MAX}),
    Integrator("static", None, 0, 0, math.inf, solve=static_solve, options=dict(_NEWTON)),
):
    register_integrator(_integ)
del _integ
