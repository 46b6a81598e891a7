"""The peers benchmark's models written in Taichi, run on the CPU (``bench_peers.py``).

Optional: ``pip install taichi``; not a dependency of gmrules.  The same models as the
hand-written references, in float64 fields (``default_fp=ti.f64``; int32 indices, as
Taichi indexes fields) so that the positions agree with gmrules to rounding:

- :class:`Cloth`: ``cloth_reference``'s Provot cloth (a parallel loop over springs, Hooke
  plus Voigt damping along the spring, atomic ``+=`` into the vertex forces; gravity and
  ambient viscosity; symplectic Euler on the free vertices);
- :class:`Beam`: ``hand_fem``'s co-rotational P1 tetrahedra (a parallel loop over tets, R
  by Gram–Schmidt on the columns of F, the four corner forces added atomically; gravity;
  symplectic Euler).

:func:`init` starts Taichi once per process on the CPU with a given thread count (Taichi
cannot change it afterwards); kernels compile at their first call (or load from Taichi's
offline cache, ``$GMRULES_CACHE/taichi`` when that is set).  Units: SI; arrays as in
``cloth_reference.ClothModel`` and ``hand_fem``.
"""

# No `from __future__ import annotations`: Taichi reads the kernels' annotations as types.

import os
from pathlib import Path

import numpy as np
import taichi as ti

_started: list[int] = []


def version() -> str:
    """Taichi's version string."""
    return ".".join(map(str, ti.__version__))


def init(threads: int) -> None:
    """Start Taichi on the CPU with ``threads`` threads, float64 (once per process)."""
    if _started:
        return
    cache = os.environ.get("GMRULES_CACHE")
    extra = {"offline_cache_file_path": str(Path(cache) / "taichi")} if cache else {}
    ti.init(arch=ti.cpu, default_fp=ti.f64, cpu_max_num_threads=threads, offline_cache=True,
            log_level=ti.WARN, **extra)
    _started.append(threads)


def threads() -> int:
    """The thread count Taichi was started with (0 before :func:`init`)."""
    return _started[0] if _started else 0


def _vec(a: np.ndarray) -> ti.Field:
    f = ti.Vector.field(3, dtype=ti.f64, shape=a.shape[0])
    f.from_numpy(np.ascontiguousarray(a, dtype=np.float64))
    return f


def _scalar(a: np.ndarray, dtype: object) -> ti.Field:
    f = ti.field(dtype=dtype, shape=a.shape)
    f.from_numpy(np.ascontiguousarray(a))
    return f


@ti.data_oriented
class Cloth:
    """The Provot cloth of a ``cloth_reference.ClothModel`` (copied in: the model's arrays
    are not stepped)."""

    def __init__(self, model: object) -> None:
        m = model
        self.x, self.v = _vec(m.x), _vec(m.v)  # type: ignore[attr-defined]
        self.m = _scalar(m.m.astype(np.float64), ti.f64)  # type: ignore[attr-defined]
        self.fixed = _scalar(m.fixed.astype(np.int32), ti.i32)  # type: ignore[attr-defined]
        self.i = _scalar(m.i.astype(np.int32), ti.i32)  # type: ignore[attr-defined]
        self.j = _scalar(m.j.astype(np.int32), ti.i32)  # type: ignore[attr-defined]
        self.k = _scalar(m.k.astype(np.float64), ti.f64)  # type: ignore[attr-defined]
        self.l0 = _scalar(m.l0.astype(np.float64), ti.f64)  # type: ignore[attr-defined]
        self.kd = _scalar(m.kd.astype(np.float64), ti.f64)  # type: ignore[attr-defined]
        self.g = ti.Vector([float(c) for c in m.g], dt=ti.f64)  # type: ignore[attr-defined]
        self.cv = float(m.cv)  # type: ignore[attr-defined]
        self.force = ti.Vector.field(3, dtype=ti.f64, shape=m.x.shape[0])  # type: ignore[attr-defined]

    @ti.kernel
    def _step(self, dt: ti.f64):
        for p in self.x:
            self.force[p] = self.g * self.m[p] - self.cv * self.v[p]
        for s in self.i:
            a, b = self.i[s], self.j[s]
            d = self.x[b] - self.x[a]
            L = d.norm()
            u = d * (1.0 / ti.max(L, 1e-12))
            f = (self.k[s] * (L - self.l0[s]) + self.kd[s] * (self.v[b] - self.v[a]).dot(u)) * u
            self.force[a] += f
            self.force[b] -= f
        for p in self.x:
            if self.fixed[p] == 0:
                self.v[p] += self.force[p] * (dt / self.m[p])
                self.x[p] += dt * self.v[p]

    def step(self, dt: float) -> None:
        """One symplectic Euler step of ``dt`` s."""
        self._step(dt)
        ti.sync()

    def positions(self) -> np.ndarray:
        """The positions (N, 3) m."""
        return self.x.to_numpy().astype(np.float64)


@ti.data_oriented
class Beam:
    """Co-rotational P1 tets (``hand_fem``'s model) from the arrays of ``bench_fem.Hand``:
    pos, vel (N, 3), mass (N,), fixed (N,) bool, tets (T, 4), dminv (T, 3, 3), vol (T,),
    Lamé μ, λ (Pa), gravity (3,) m/s², dt (s)."""

    def __init__(self, pos: np.ndarray, vel: np.ndarray, mass: np.ndarray, fixed: np.ndarray,
                 tets: np.ndarray, dminv: np.ndarray, vol: np.ndarray, mu: float, lam: float,
                 gravity: np.ndarray, dt: float) -> None:
        self.x, self.v = _vec(pos), _vec(vel)
        self.m = _scalar(mass.astype(np.float64), ti.f64)
        self.fixed = _scalar(fixed.astype(np.int32), ti.i32)
        self.tets = _scalar(tets.astype(np.int32), ti.i32)
        self.dminv = ti.Matrix.field(3, 3, dtype=ti.f64, shape=tets.shape[0])
        self.dminv.from_numpy(np.ascontiguousarray(dminv, dtype=np.float64))
        self.vol = _scalar(vol.astype(np.float64), ti.f64)
        self.mu, self.lam, self.dt = float(mu), float(lam), float(dt)
        self.g = ti.Vector([float(c) for c in gravity], dt=ti.f64)
        self.force = ti.Vector.field(3, dtype=ti.f64, shape=pos.shape[0])

    @ti.kernel
    def _step(self, dt: ti.f64, mu: ti.f64, lam: ti.f64):
        for p in self.x:
            self.force[p] = self.g * self.m[p]
        for t in self.vol:
            a, b, c, d = self.tets[t, 0], self.tets[t, 1], self.tets[t, 2], self.tets[t, 3]
            f = ti.Matrix.cols([self.x[b] - self.x[a], self.x[c] - self.x[a],
                                self.x[d] - self.x[a]]) @ self.dminv[t]
            c0 = ti.Vector([f[0, 0], f[1, 0], f[2, 0]])
            c1 = ti.Vector([f[0, 1], f[1, 1], f[2, 1]])
            r0 = c0 / c0.norm()
            r1 = c1 - r0.dot(c1) * r0
            r1 = r1 / r1.norm()
            rot = ti.Matrix.cols([r0, r1, r0.cross(r1)])
            s = rot.transpose() @ f
            eye = ti.Matrix.identity(ti.f64, 3)
            tr = s.trace() - 3.0
            sig = mu * (s + s.transpose()) - 2.0 * mu * eye + lam * tr * eye
            h = -self.vol[t] * (rot @ sig) @ self.dminv[t].transpose()  # column j: corner j+1
            h1 = ti.Vector([h[0, 0], h[1, 0], h[2, 0]])
            h2 = ti.Vector([h[0, 1], h[1, 1], h[2, 1]])
            h3 = ti.Vector([h[0, 2], h[1, 2], h[2, 2]])
            self.force[a] += -(h1 + h2 + h3)
            self.force[b] += h1
            self.force[c] += h2
            self.force[d] += h3
        for p in self.x:
            if self.fixed[p] == 0:
                self.v[p] += self.force[p] * (dt / self.m[p])
                self.x[p] += dt * self.v[p]

    def step(self) -> None:
        """One symplectic Euler step."""
        self._step(self.dt, self.mu, self.lam)
        ti.sync()

    def positions(self) -> np.ndarray:
        """The positions (N, 3) m."""
        return self.x.to_numpy().astype(np.float64)
