"""The peers benchmark's models written in NVIDIA Warp, run on the CPU (``bench_peers.py``).

Optional: ``pip install warp-lang``; not a dependency of gmrules.  The same models as the
hand-written references, in float64 (``wp.vec3d``, ``wp.mat33d``) so that the positions
agree with gmrules to rounding:

- :class:`Cloth`: ``cloth_reference``'s Provot cloth (one thread per spring, Hooke plus
  Voigt damping along the spring, ``wp.atomic_add`` into the vertex forces; gravity and
  ambient viscosity; symplectic Euler on the free vertices);
- :class:`Beam`: ``hand_fem``'s co-rotational P1 tetrahedra (one thread per tet, R by
  Gram–Schmidt on the columns of F, the four corner forces ``wp.atomic_add``-ed; gravity;
  symplectic Euler).

Warp's CPU launches run serially (one thread); the kernels are compiled (or loaded from
Warp's kernel cache, ``$GMRULES_CACHE/warp`` when that is set) by :func:`load`.
Units: SI; arrays as in ``cloth_reference.ClothModel`` and ``hand_fem``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import warp as wp

DEVICE = "cpu"
wp.config.log_level = wp.LOG_WARNING  # no start-up banner, no per-module load lines
if os.environ.get("GMRULES_CACHE"):
    wp.config.kernel_cache_dir = str(Path(os.environ["GMRULES_CACHE"]) / "warp")
wp.init()


def version() -> str:
    """Warp's version string."""
    return str(wp.__version__)


# ----------------------------------------------------------------------------- cloth


@wp.kernel
def _cloth_base(v: wp.array(dtype=wp.vec3d), m: wp.array(dtype=wp.float64),
                g: wp.vec3d, cv: wp.float64, force: wp.array(dtype=wp.vec3d)):
    p = wp.tid()
    force[p] = g * m[p] - cv * v[p]


@wp.kernel
def _cloth_springs(x: wp.array(dtype=wp.vec3d), v: wp.array(dtype=wp.vec3d),
                   i: wp.array(dtype=wp.int64), j: wp.array(dtype=wp.int64),
                   k: wp.array(dtype=wp.float64), l0: wp.array(dtype=wp.float64),
                   kd: wp.array(dtype=wp.float64), force: wp.array(dtype=wp.vec3d)):
    s = wp.tid()
    a = i[s]
    b = j[s]
    d = x[b] - x[a]
    L = wp.length(d)
    u = d * (wp.float64(1.0) / wp.max(L, wp.float64(1e-12)))
    f = (k[s] * (L - l0[s]) + kd[s] * wp.dot(v[b] - v[a], u)) * u
    wp.atomic_add(force, a, f)
    wp.atomic_sub(force, b, f)


@wp.kernel
def _integrate(x: wp.array(dtype=wp.vec3d), v: wp.array(dtype=wp.vec3d),
               m: wp.array(dtype=wp.float64), fixed: wp.array(dtype=wp.int32),
               force: wp.array(dtype=wp.vec3d), dt: wp.float64):
    p = wp.tid()
    if fixed[p] != 0:
        return
    v[p] = v[p] + force[p] * (dt / m[p])
    x[p] = x[p] + dt * v[p]


def _vec(a: np.ndarray) -> wp.array:
    return wp.array(np.ascontiguousarray(a, dtype=np.float64), dtype=wp.vec3d, device=DEVICE)


def _arr(a: np.ndarray, dtype: object) -> wp.array:
    return wp.array(np.ascontiguousarray(a), dtype=dtype, device=DEVICE)


class Cloth:
    """The Provot cloth of a ``cloth_reference.ClothModel`` (copied in: the model's arrays
    are not stepped)."""

    def __init__(self, model: object) -> None:
        m = model
        self.n, self.springs = m.x.shape[0], m.i.size  # type: ignore[attr-defined]
        self.x, self.v = _vec(m.x), _vec(m.v)  # type: ignore[attr-defined]
        self.m = _arr(m.m.astype(np.float64), wp.float64)  # type: ignore[attr-defined]
        self.fixed = _arr(m.fixed.astype(np.int32), wp.int32)  # type: ignore[attr-defined]
        self.i = _arr(m.i.astype(np.int64), wp.int64)  # type: ignore[attr-defined]
        self.j = _arr(m.j.astype(np.int64), wp.int64)  # type: ignore[attr-defined]
        self.k = _arr(m.k.astype(np.float64), wp.float64)  # type: ignore[attr-defined]
        self.l0 = _arr(m.l0.astype(np.float64), wp.float64)  # type: ignore[attr-defined]
        self.kd = _arr(m.kd.astype(np.float64), wp.float64)  # type: ignore[attr-defined]
        self.g = wp.vec3d(*(float(c) for c in m.g))  # type: ignore[attr-defined]
        self.cv = float(m.cv)  # type: ignore[attr-defined]
        self.force = wp.zeros(self.n, dtype=wp.vec3d, device=DEVICE)

    def step(self, dt: float) -> None:
        """One symplectic Euler step of ``dt`` s."""
        wp.launch(_cloth_base, dim=self.n, inputs=[self.v, self.m, self.g, self.cv, self.force],
                  device=DEVICE)
        wp.launch(_cloth_springs, dim=self.springs,
                  inputs=[self.x, self.v, self.i, self.j, self.k, self.l0, self.kd,
                          self.force], device=DEVICE)
        wp.launch(_integrate, dim=self.n,
                  inputs=[self.x, self.v, self.m, self.fixed, self.force, dt], device=DEVICE)
        wp.synchronize_device(DEVICE)

    def positions(self) -> np.ndarray:
        """The positions (N, 3) m."""
        return self.x.numpy().astype(np.float64)


# ----------------------------------------------------------------------------- beam


@wp.kernel
def _beam_base(m: wp.array(dtype=wp.float64), g: wp.vec3d, force: wp.array(dtype=wp.vec3d)):
    p = wp.tid()
    force[p] = g * m[p]


@wp.kernel
def _corot(x: wp.array(dtype=wp.vec3d), tets: wp.array2d(dtype=wp.int64),
           dminv: wp.array(dtype=wp.mat33d), vol: wp.array(dtype=wp.float64),
           mu: wp.float64, lam: wp.float64, force: wp.array(dtype=wp.vec3d)):
    t = wp.tid()
    a = tets[t, 0]
    b = tets[t, 1]
    c = tets[t, 2]
    d = tets[t, 3]
    f = wp.matrix_from_cols(x[b] - x[a], x[c] - x[a], x[d] - x[a]) @ dminv[t]
    ft = wp.transpose(f)  # rows of ft are F's columns
    r0 = ft[0] / wp.length(ft[0])
    r1 = ft[1] - wp.dot(r0, ft[1]) * r0
    r1 = r1 / wp.length(r1)
    rot = wp.matrix_from_cols(r0, r1, wp.cross(r0, r1))
    s = wp.transpose(rot) @ f
    eye = wp.identity(n=3, dtype=wp.float64)
    tr = s[0, 0] + s[1, 1] + s[2, 2] - wp.float64(3.0)
    sig = mu * (s + wp.transpose(s)) - wp.float64(2.0) * mu * eye + lam * tr * eye
    h = wp.transpose(-vol[t] * (rot @ sig) @ wp.transpose(dminv[t]))  # row j: corner j+1
    wp.atomic_add(force, a, -(h[0] + h[1] + h[2]))
    wp.atomic_add(force, b, h[0])
    wp.atomic_add(force, c, h[1])
    wp.atomic_add(force, d, h[2])


class Beam:
    """Co-rotational P1 tets (``hand_fem``'s model) from the arrays of ``bench_fem.Hand``:
    pos, vel (N, 3), mass (N,), fixed (N,) bool, tets (T, 4), dminv (T, 3, 3), vol (T,),
    Lamé μ, λ (Pa), gravity (3,) m/s², dt (s)."""

    def __init__(self, pos: np.ndarray, vel: np.ndarray, mass: np.ndarray, fixed: np.ndarray,
                 tets: np.ndarray, dminv: np.ndarray, vol: np.ndarray, mu: float, lam: float,
                 gravity: np.ndarray, dt: float) -> None:
        self.n, self.tets_n = pos.shape[0], tets.shape[0]
        self.x, self.v = _vec(pos), _vec(vel)
        self.m = _arr(mass.astype(np.float64), wp.float64)
        self.fixed = _arr(fixed.astype(np.int32), wp.int32)
        self.tets = _arr(tets.astype(np.int64), wp.int64)
        self.dminv = _arr(dminv.astype(np.float64), wp.mat33d)
        self.vol = _arr(vol.astype(np.float64), wp.float64)
        self.mu, self.lam, self.dt = float(mu), float(lam), float(dt)
        self.g = wp.vec3d(*(float(c) for c in gravity))
        self.force = wp.zeros(self.n, dtype=wp.vec3d, device=DEVICE)

    def step(self) -> None:
        """One symplectic Euler step."""
        wp.launch(_beam_base, dim=self.n, inputs=[self.m, self.g, self.force], device=DEVICE)
        wp.launch(_corot, dim=self.tets_n,
                  inputs=[self.x, self.tets, self.dminv, self.vol, self.mu, self.lam,
                          self.force], device=DEVICE)
        wp.launch(_integrate, dim=self.n,
                  inputs=[self.x, self.v, self.m, self.fixed, self.force, self.dt],
                  device=DEVICE)
        wp.synchronize_device(DEVICE)

    def positions(self) -> np.ndarray:
        """The positions (N, 3) m."""
        return self.x.numpy().astype(np.float64)


def load() -> float:
    """Compile (or load from the cache) this module's kernels; returns the seconds taken."""
    import time

    t0 = time.perf_counter()
    wp.load_module(device=DEVICE)
    return time.perf_counter() - t0
