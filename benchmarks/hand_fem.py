"""Hand-written references for the FEM benchmark (``bench_fem.py``): what a user would write
without gmrules (the tests have their own numpy references, ``tests/fem_reference.py``).

- :func:`corot_step`: one symplectic Euler step of co-rotational P1 tetrahedra (rotation by
  Gram–Schmidt on the columns of F, Nesme et al. 2005), scalar-coded numba: a parallel loop
  over tetrahedra writes each tet's four corner forces into a buffer, a parallel loop over
  vertices sums its corners (race-free, as a careful numba user writes it), then integrates.
- :func:`corot_step_numpy`: the same step in whole-array numpy (batched 3×3 products, the
  Gram–Schmidt rotation on all tets at once, one ``np.bincount`` scatter of the corner
  forces; no Python loop over tets or vertices).
- :func:`skfem_static`: the static P1 solution of linear elasticity with scikit-fem
  (assembly, condensation of the fixed vertices, sparse direct solve).

Units: SI (m, kg, s, Pa, N).  Arrays: ``pos`` (N, 3) m, ``tets`` (T, 4) vertex indices,
``dminv`` (T, 3, 3) 1/m, ``vol`` (T,) m³.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["corner_csr", "corot_forces", "corot_forces_numpy", "corot_step", "corot_step_numpy",
           "rest_data", "scatter_index", "skfem_static"]


def rest_data(pos: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dm⁻¹ (T, 3, 3) and the rest volume V (T,) of every tetrahedron, Dm = [x1−x0, x2−x0,
    x3−x0] as columns."""
    x = pos[tets]
    dm = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]], axis=2)
    return np.linalg.inv(dm), np.abs(np.linalg.det(dm)) / 6.0


def corner_csr(tets: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's corners: ``(offsets (N+1,), slots (4T,))``, slot = 4 t + corner."""
    flat = tets.ravel()
    slots = np.argsort(flat, kind="stable").astype(np.int64)
    off = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=n), out=off[1:])
    return off, slots


@numba.njit(parallel=True, fastmath=False, cache=True)
def _corner_forces(pos, tets, dminv, vol, mu, lam, buf):  # pragma: no cover - numba
    for t in numba.prange(tets.shape[0]):
        a, b, c, d = tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3]
        e = np.empty((3, 3))
        for k in range(3):
            e[k, 0] = pos[b, k] - pos[a, k]
            e[k, 1] = pos[c, k] - pos[a, k]
            e[k, 2] = pos[d, k] - pos[a, k]
        f = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                f[i, j] = e[i, 0] * dminv[t, 0, j] + e[i, 1] * dminv[t, 1, j] \
                    + e[i, 2] * dminv[t, 2, j]
        # Gram–Schmidt on the columns of F: R = Q of F = Q R, positive diagonal.
        r = np.empty((3, 3))
        n0 = np.sqrt(f[0, 0] ** 2 + f[1, 0] ** 2 + f[2, 0] ** 2)
        for k in range(3):
            r[k, 0] = f[k, 0] / n0
        p = r[0, 0] * f[0, 1] + r[1, 0] * f[1, 1] + r[2, 0] * f[2, 1]
        for k in range(3):
            r[k, 1] = f[k, 1] - p * r[k, 0]
        n1 = np.sqrt(r[0, 1] ** 2 + r[1, 1] ** 2 + r[2, 1] ** 2)
        for k in range(3):
            r[k, 1] /= n1
        r[0, 2] = r[1, 0] * r[2, 1] - r[2, 0] * r[1, 1]
        r[1, 2] = r[2, 0] * r[0, 1] - r[0, 0] * r[2, 1]
        r[2, 2] = r[0, 0] * r[1, 1] - r[1, 0] * r[0, 1]
        # ε = sym(Rᵀ F) − I, σ = 2 μ ε + λ tr ε I, P = R σ
        s = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                s[i, j] = r[0, i] * f[0, j] + r[1, i] * f[1, j] + r[2, i] * f[2, j]
        tr = s[0, 0] + s[1, 1] + s[2, 2] - 3.0
        sig = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                sig[i, j] = mu * (s[i, j] + s[j, i]) - (2.0 * mu if i == j else 0.0)
            sig[i, i] += lam * tr
        pk = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                pk[i, j] = r[i, 0] * sig[0, j] + r[i, 1] * sig[1, j] + r[i, 2] * sig[2, j]
        # H = −V P Dm⁻ᵀ: column j is the force on corner j + 1
        for k in range(3):
            acc0 = 0.0
            for j in range(3):
                h = -vol[t] * (pk[k, 0] * dminv[t, j, 0] + pk[k, 1] * dminv[t, j, 1]
                               + pk[k, 2] * dminv[t, j, 2])
                buf[t, j + 1, k] = h
                acc0 -= h
            buf[t, 0, k] = acc0


@numba.njit(parallel=True, cache=True)
def _gather_integrate(buf, off, slots, pos, vel, mass, fixed, gravity, dt):  # pragma: no cover
    flat = buf.reshape(-1, 3)
    for v in numba.prange(pos.shape[0]):
        if fixed[v]:
            continue
        fx = mass[v] * gravity[0]
        fy = mass[v] * gravity[1]
        fz = mass[v] * gravity[2]
        for s in range(off[v], off[v + 1]):
            fx += flat[slots[s], 0]
            fy += flat[slots[s], 1]
            fz += flat[slots[s], 2]
        inv = dt / mass[v]
        vel[v, 0] += fx * inv
        vel[v, 1] += fy * inv
        vel[v, 2] += fz * inv
        pos[v, 0] += dt * vel[v, 0]
        pos[v, 1] += dt * vel[v, 1]
        pos[v, 2] += dt * vel[v, 2]


def corot_step(pos: np.ndarray, vel: np.ndarray, mass: np.ndarray, fixed: np.ndarray,
               tets: np.ndarray, dminv: np.ndarray, vol: np.ndarray, csr: tuple, mu: float,
               lam: float, gravity: np.ndarray, dt: float, buf: np.ndarray) -> None:
    """One symplectic Euler step in place (``buf`` (T, 4, 3) is scratch)."""
    _corner_forces(pos, tets, dminv, vol, mu, lam, buf)
    _gather_integrate(buf, csr[0], csr[1], pos, vel, mass, fixed, gravity, dt)


def corot_forces(pos: np.ndarray, tets: np.ndarray, dminv: np.ndarray, vol: np.ndarray,
                 mu: float, lam: float) -> np.ndarray:
    """The elastic forces (N, 3) N of the co-rotational tets (for checking agreement)."""
    buf = np.empty((tets.shape[0], 4, 3))
    _corner_forces(pos, tets, dminv, vol, mu, lam, buf)
    out = np.zeros_like(pos)
    np.add.at(out, tets.ravel(), buf.reshape(-1, 3))
    return out


def scatter_index(tets: np.ndarray) -> np.ndarray:
    """The flat force slot ``3 v + k`` (4T·3,) of every corner's component k, in the order
    of ``corner forces (T, 4, 3)``.ravel(): the index of :func:`corot_forces_numpy`'s
    single ``np.bincount``."""
    return (3 * tets[:, :, None] + np.arange(3)).ravel()


def corot_forces_numpy(pos: np.ndarray, tets: np.ndarray, dminv: np.ndarray, vol: np.ndarray,
                       mu: float, lam: float, index: np.ndarray | None = None) -> np.ndarray:
    """The elastic forces (N, 3) N of the co-rotational tets, whole-array numpy: the
    formulas of ``_corner_forces`` (F = Ds Dm⁻¹, R by Gram–Schmidt on F's columns,
    ε = sym(Rᵀ F) − I, σ = 2 μ ε + λ tr ε I, H = −V R σ Dm⁻ᵀ) on all tets at once.

    ``index``: :func:`scatter_index` of ``tets`` (computed here when None).
    """
    x = pos[tets]                                     # (T, 4, 3)
    ds = np.swapaxes(x[:, 1:] - x[:, :1], 1, 2)       # columns x_j − x_0
    f = ds @ dminv                                    # (T, 3, 3)
    r0 = f[:, :, 0] / np.linalg.norm(f[:, :, 0], axis=1)[:, None]
    r1 = f[:, :, 1] - np.einsum("tk,tk->t", r0, f[:, :, 1])[:, None] * r0
    r1 /= np.linalg.norm(r1, axis=1)[:, None]
    rot = np.stack([r0, r1, np.cross(r0, r1)], axis=2)
    s = np.swapaxes(rot, 1, 2) @ f                    # Rᵀ F
    tr = np.trace(s, axis1=1, axis2=2) - 3.0
    eye = np.eye(3)
    sig = mu * (s + np.swapaxes(s, 1, 2)) - 2.0 * mu * eye + (lam * tr)[:, None, None] * eye
    h = -vol[:, None, None] * ((rot @ sig) @ np.swapaxes(dminv, 1, 2))  # column j: corner j+1
    corners = np.concatenate([-h.sum(axis=2)[:, None, :], np.swapaxes(h, 1, 2)], axis=1)
    if index is None:
        index = scatter_index(tets)
    return np.bincount(index, corners.ravel(), minlength=pos.size).reshape(pos.shape)


def corot_step_numpy(pos: np.ndarray, vel: np.ndarray, mass: np.ndarray, fixed: np.ndarray,
                     tets: np.ndarray, dminv: np.ndarray, vol: np.ndarray, mu: float,
                     lam: float, gravity: np.ndarray, dt: float,
                     index: np.ndarray | None = None) -> None:
    """One symplectic Euler step in place, whole-array numpy (the step of
    :func:`corot_step`; ``index`` as in :func:`corot_forces_numpy`)."""
    force = corot_forces_numpy(pos, tets, dminv, vol, mu, lam, index)
    force += mass[:, None] * gravity
    free = ~fixed
    vel[free] += force[free] * (dt / mass[free])[:, None]
    pos[free] += dt * vel[free]


def skfem_static(pos: np.ndarray, tets: np.ndarray, young: float, poisson: float,
                 body: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """The displacement (N, 3) m of linear P1 elasticity under the body force density
    ``body`` (3,) N/m³, with the vertices of ``fixed`` (N,) bool clamped (scikit-fem)."""
    from skfem import Basis, ElementTetP1, ElementVector, LinearForm, MeshTet, asm, condense
    from skfem import solve as fem_solve
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    mesh = MeshTet(np.ascontiguousarray(pos.T), np.ascontiguousarray(tets.T))
    basis = Basis(mesh, ElementVector(ElementTetP1()))
    lam, mu = lame_parameters(young, poisson)
    stiffness = asm(linear_elasticity(lam, mu), basis)

    @LinearForm
    def load(v, _):
        return body[0] * v.value[0] + body[1] * v.value[1] + body[2] * v.value[2]

    rhs = asm(load, basis)
    dofs = basis.nodal_dofs[:, fixed].ravel()
    u = fem_solve(*condense(stiffness, rhs, D=dofs))
    return u[basis.nodal_dofs].T.copy()
