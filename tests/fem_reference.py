"""Independent numpy finite elements for the tests of ``std/fem_tet`` and ``std/fem_tri``.

Written from the formulas of the references (not from the rules): stacked 3×3 (tets) or
3×2 (triangles, the textbook membrane formulation) deformation gradients, first
Piola–Kirchhoff stresses, and corner forces scattered with ``np.add.at``.  Cells come from
the generators' cell lists, never from the G-map.
"""

from __future__ import annotations

import numpy as np

__all__ = ["lame", "membrane_forces", "stress", "tet_forces"]


def lame(young: float, poisson: float) -> tuple[float, float]:
    """(μ, λ) in Pa of Young's modulus E (Pa) and Poisson's ratio ν."""
    return young / (2 * (1 + poisson)), young * poisson / ((1 + poisson) * (1 - 2 * poisson))


def _qr_rotation(f: np.ndarray) -> np.ndarray:
    """Q of F = Q R with a positive diagonal of R (LAPACK's QR, signs fixed)."""
    q, r = np.linalg.qr(f)
    return q * np.sign(np.diagonal(r, axis1=-2, axis2=-1))[..., None, :]


def _polar(f: np.ndarray) -> np.ndarray:
    """Rotation of the polar decomposition (SVD, the smallest direction flipped if needed)."""
    u, _, vt = np.linalg.svd(f)
    u[np.linalg.det(u @ vt) < 0, :, -1] *= -1
    return u @ vt


def _sym(a: np.ndarray) -> np.ndarray:
    return (a + np.swapaxes(a, -1, -2)) / 2


def _tr(a: np.ndarray) -> np.ndarray:
    return np.trace(a, axis1=-2, axis2=-1)[..., None, None]


def stress(model: str, f: np.ndarray, mu: float, lam: float) -> np.ndarray:
    """P (n, d, d) of F (n, d, d) for a square d×d F (d = 3, or 2 for plane stress with the
    plane-stress λ*): ``linear``, ``corot_qr``, ``corot_polar``, ``stvk``, ``snh``."""
    d = f.shape[-1]
    eye = np.eye(d)
    if model == "linear":
        eps = _sym(f) - eye
        return 2 * mu * eps + lam * _tr(eps) * eye
    if model in ("corot_qr", "corot_polar"):
        r = _qr_rotation(f) if model == "corot_qr" else _polar(f)
        eps = _sym(np.swapaxes(r, -1, -2) @ f) - eye
        return r @ (2 * mu * eps + lam * _tr(eps) * eye)
    if model == "stvk":
        e = (np.swapaxes(f, -1, -2) @ f - eye) / 2
        return f @ (2 * mu * e + lam * _tr(e) * eye)
    if model == "snh":
        # Smith, de Goes & Kim 2018, Eq. 14 in d dimensions: Ψ = μ'/2 (I_C - d)
        # + λ'/2 (J - α)² - μ'/2 log(I_C + 1); P(I) = 0 gives α = 1 + d μ' / ((d + 1) λ'),
        # and matching the linearisation at rest to Hooke's law μ, λ gives
        # μ' = (d + 1)/d μ, λ' = λ + μ' (d/(d + 1) - 2/(d + 1)²)
        mu_s = (d + 1) / d * mu
        lam_s = lam + mu_s * (d / (d + 1) - 2 / (d + 1) ** 2)
        alpha = 1 + d * mu_s / ((d + 1) * lam_s)
        j = np.linalg.det(f)[..., None, None]
        ic = _tr(np.swapaxes(f, -1, -2) @ f)
        cof = j * np.swapaxes(np.linalg.inv(f), -1, -2)
        return mu_s * (1 - 1 / (ic + 1)) * f + lam_s * (j - alpha) * cof
    raise ValueError(model)


def tet_forces(model: str, rest: np.ndarray, pos: np.ndarray, tets: np.ndarray,
               young: float, poisson: float) -> np.ndarray:
    """Vertex forces (N, (n, 3)) of P1 tetrahedra ``tets`` (T, 4) at positions ``pos`` (n, 3)
    with rest positions ``rest`` (n, 3): f_i = -∂(V Ψ(F))/∂x_i = -V P Dm⁻ᵀ (columns)."""
    mu, lam = lame(young, poisson)
    dm = np.swapaxes(rest[tets[:, 1:]] - rest[tets[:, :1]], 1, 2)
    ds = np.swapaxes(pos[tets[:, 1:]] - pos[tets[:, :1]], 1, 2)
    dminv = np.linalg.inv(dm)
    vol = np.abs(np.linalg.det(dm)) / 6
    h = -vol[:, None, None] * stress(model, ds @ dminv, mu, lam) @ np.swapaxes(dminv, 1, 2)
    out = np.zeros_like(pos)
    for c in range(3):
        np.add.at(out, tets[:, c + 1], h[:, :, c])
    np.add.at(out, tets[:, 0], -h.sum(axis=2))
    return out


def membrane_forces(model: str, rest: np.ndarray, pos: np.ndarray, tris: np.ndarray,
                    young: float, poisson: float, thickness: float,
                    frame_axis: bool = False) -> np.ndarray:
    """Vertex forces (N, (n, 3)) of plane-stress membrane triangles (T, 3), the textbook
    3×2 formulation: rest edges in an orthonormal frame of the rest triangle, D (2×2);
    F = [x1 - x0, x2 - x0] D⁻¹ (3×2); forces -A t P D⁻ᵀ with P (3×2) the derivative of the
    plane-stress energy density: linear strain of the displacement's tangential part
    ε = sym(Tᵀ F) - I (T the rest frame), co-rotational ε = sym(Rᵀ F) - I with R (3×2) the
    first two columns of Gram–Schmidt on F or F C^(-1/2), Green–Lagrange E = (FᵀF - I)/2,
    and the 2D stable neo-Hookean energy of J = √det(FᵀF), I_C = tr(FᵀF).  The rest frame's
    first axis is the first edge, or with ``frame_axis`` the projection of the world axis
    least aligned with the normal (what the QR rotation depends on)."""
    mu, lam3 = lame(young, poisson)
    lam = 2 * lam3 * mu / (lam3 + 2 * mu)               # plane stress λ*
    x0 = rest[tris[:, 0]]
    e1r, e2r = rest[tris[:, 1]] - x0, rest[tris[:, 2]] - x0
    nrm = np.cross(e1r, e2r)
    area = np.linalg.norm(nrm, axis=1) / 2
    n0 = nrm / (2 * area[:, None])
    if frame_axis:   # the world axis least aligned with the normal, projected on the plane
        ax = np.eye(3)[np.argmin(np.abs(n0), axis=1)]
        t1 = ax - np.sum(ax * n0, axis=1, keepdims=True) * n0
    else:            # along the first edge
        t1 = e1r
    t1 = t1 / np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n0, t1)
    frame = np.stack([t1, t2], axis=2)                  # (T, 3, 2): T
    d = np.swapaxes(frame, 1, 2) @ np.stack([e1r, e2r], axis=2)   # (T, 2, 2)
    dinv = np.linalg.inv(d)
    ds = np.stack([pos[tris[:, 1]] - pos[tris[:, 0]], pos[tris[:, 2]] - pos[tris[:, 0]]], 2)
    f = ds @ dinv                                       # (T, 3, 2)
    eye = np.eye(2)
    ft = np.swapaxes(f, 1, 2)
    if model == "linear":
        eps = _sym(np.swapaxes(frame, 1, 2) @ f) - eye
        p = frame @ (2 * mu * eps + lam * _tr(eps) * eye)
    elif model in ("corot_qr", "corot_polar"):
        if model == "corot_qr":
            r = _qr_rotation(f)                          # reduced QR: (T, 3, 2)
        else:
            w, v = np.linalg.eigh(ft @ f)
            r = f @ v @ (v / np.sqrt(w)[:, None, :]).transpose(0, 2, 1)
        eps = _sym(np.swapaxes(r, 1, 2) @ f) - eye
        p = r @ (2 * mu * eps + lam * _tr(eps) * eye)
    elif model == "stvk":
        e = (ft @ f - eye) / 2
        p = f @ (2 * mu * e + lam * _tr(e) * eye)
    elif model == "snh":
        mu_s = 3 / 2 * mu
        lam_s = lam + mu_s * (2 / 3 - 2 / 9)
        alpha = 1 + 2 * mu_s / (3 * lam_s)
        c = ft @ f
        j = np.sqrt(np.linalg.det(c))[:, None, None]
        ic = _tr(c)
        djdf = j * f @ np.linalg.inv(c)                 # ∂√det(FᵀF)/∂F
        p = mu_s * (1 - 1 / (ic + 1)) * f + lam_s * (j - alpha) * djdf
    else:
        raise ValueError(model)
    h = -(thickness * area)[:, None, None] * p @ np.swapaxes(dinv, 1, 2)   # (T, 3, 2)
    out = np.zeros_like(pos)
    for c in range(2):
        np.add.at(out, tris[:, c + 1], h[:, :, c])
    np.add.at(out, tris[:, 0], -h.sum(axis=2))
    return out
