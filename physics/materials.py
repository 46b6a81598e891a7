"""Isotropic linear-elastic material constants and spring stiffness from E and ν.

Units: Young's modulus ``E`` in Pa (N/m²), Poisson's ratio ``nu`` dimensionless, lengths in m,
thickness in m, spring stiffness in N/m.

Spring stiffness formulas return one contribution per (element, local edge): gmrules stores
stiffness per face-edge, and the stiffness of a mesh edge is the sum of the contributions of
the faces around it.  Local edge ``c`` of a triangle (quad) joins corner ``c`` to corner
``(c + 1) % 3`` (``% 4``); quad diagonal 0 joins corners 0 and 2, diagonal 1 joins 1 and 3.

Both spring formulas are energy-equivalent under homogeneous strain: for a uniform strain ε
the spring energy ½ Σ k_c (|c| ε_cc)², with ε_cc = ĉᵀ ε ĉ, equals the plane-stress strain energy
½ t A ε : C : ε of the element, exactly for the lattices named in each docstring.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "flechon_quad",
    "lame_parameters",
    "lame_parameters_plane_strain",
    "lame_parameters_plane_stress",
    "plane_stress_matrix",
    "van_gelder_triangle",
    "young_poisson_from_lame",
    "young_poisson_from_lame_2d",
]

ArrayF = npt.NDArray[np.float64]
ArrayI = npt.NDArray[np.integer]


def _check_E_nu(E: float, nu: float, nu_max: float = 0.5) -> None:
    if not np.isfinite(E) or E <= 0.0:
        raise ValueError(f"Young's modulus E must be finite and > 0 Pa, got {E!r}")
    if not (-1.0 < nu < nu_max):
        raise ValueError(f"Poisson's ratio nu must lie in (-1, {nu_max}), got {nu!r}")


def lame_parameters(E: float, nu: float) -> tuple[float, float]:
    """Lamé parameters of a 3D isotropic material.

    λ = Eν / ((1 + ν)(1 − 2ν)),  μ = E / (2(1 + ν))   (any elasticity text, e.g. Sadd §6.2).

    Args:
        E: Young's modulus, Pa.
        nu: Poisson's ratio, in (-1, 0.5).

    Returns:
        ``(lam, mu)`` in Pa.
    """
    _check_E_nu(E, nu)
    return E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu)), E / (2.0 * (1.0 + nu))


def lame_parameters_plane_strain(E: float, nu: float) -> tuple[float, float]:
    """Lamé parameters for plane strain (ε_zz = 0): the 3D ones, ``(lam, mu)`` in Pa."""
    return lame_parameters(E, nu)


def lame_parameters_plane_stress(E: float, nu: float) -> tuple[float, float]:
    """Effective 2D Lamé parameters for plane stress (σ_zz = 0), e.g. thin membranes.

    λ* = Eν / (1 − ν²) = 2λμ / (λ + 2μ),  μ* = μ = E / (2(1 + ν)).

    Args:
        E: Young's modulus, Pa.
        nu: Poisson's ratio, in (-1, 0.5).

    Returns:
        ``(lam, mu)`` in Pa, so that σ = λ* tr(ε) I + 2 μ* ε for in-plane tensors.
    """
    _check_E_nu(E, nu)
    return E * nu / (1.0 - nu * nu), E / (2.0 * (1.0 + nu))


def young_poisson_from_lame(lam: float, mu: float) -> tuple[float, float]:
    """Inverse of :func:`lame_parameters`: E = μ(3λ + 2μ)/(λ + μ), ν = λ / (2(λ + μ))."""
    if mu <= 0.0 or lam + mu <= 0.0:
        raise ValueError(f"need mu > 0 and lam + mu > 0, got lam={lam!r}, mu={mu!r}")
    return mu * (3.0 * lam + 2.0 * mu) / (lam + mu), lam / (2.0 * (lam + mu))


def young_poisson_from_lame_2d(lam: float, mu: float) -> tuple[float, float]:
    """Inverse of :func:`lame_parameters_plane_stress`: E = 4μ(λ+μ)/(λ+2μ), ν = λ/(λ+2μ)."""
    if mu <= 0.0 or lam + mu <= 0.0:
        raise ValueError(f"need mu > 0 and lam + mu > 0, got lam={lam!r}, mu={mu!r}")
    return 4.0 * mu * (lam + mu) / (lam + 2.0 * mu), lam / (lam + 2.0 * mu)


def plane_stress_matrix(E: float, nu: float) -> ArrayF:
    """Plane-stress constitutive matrix in Voigt form, engineering shear strain γ = 2ε_xy.

    D = E/(1 − ν²) [[1, ν, 0], [ν, 1, 0], [0, 0, (1 − ν)/2]]  so (σxx, σyy, σxy) = D (εxx, εyy, γ).

    Returns:
        Array of shape (3, 3), Pa.
    """
    _check_E_nu(E, nu)
    c = E / (1.0 - nu * nu)
    return c * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])


def _cells(cells: npt.ArrayLike, p: ArrayF, k: int, what: str) -> ArrayI:
    c = np.asarray(cells)
    if c.ndim != 2 or c.shape[1] != k or not np.issubdtype(c.dtype, np.integer):
        raise ValueError(f"{what} must be an integer array of shape (n, {k}), got {c.shape}")
    if c.size and (c.min() < 0 or c.max() >= len(p)):
        raise ValueError(f"{what} refers to vertices outside 0..{len(p) - 1}")
    return c


def _points(p: npt.ArrayLike) -> ArrayF:
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ValueError(f"positions must have shape (N, 2) or (N, 3), got {a.shape}")
    return a


def _thickness(thickness: float) -> None:
    if not np.isfinite(thickness) or thickness <= 0.0:
        raise ValueError(f"thickness must be finite and > 0 m, got {thickness!r}")


def _tri_area(a: ArrayF, b: ArrayF) -> ArrayF:
    """Area of triangles spanned by edge vectors a, b of shape (T, 2|3)."""
    if a.shape[1] == 2:
        return 0.5 * np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    return 0.5 * np.linalg.norm(np.cross(a, b), axis=1)


def van_gelder_triangle(
    p: npt.ArrayLike, tri: npt.ArrayLike, E: float, nu: float, thickness: float = 1.0
) -> ArrayF:
    """Per-face spring stiffness on triangle edges after van Gelder (1998).

    Formula implemented (van Gelder, "Approximate simulation of elastic membranes by
    triangulated spring meshes", J. Graphics Tools 3(2), 1998, the area-over-squared-length
    form his abstract calls "the simplest form"): each triangle e contributes

        k_{e,c} = E · t · A_e / |c|²

    to each of its edges c, so that the stiffness of mesh edge c is E t Σ_{e∋c} A_e / |c|².

    Lattice and ν: this form does not depend on ν, and ``nu`` is only validated.  Matching the
    spring energy of a triangle with its plane-stress energy under uniform strain shows that
    the form is exact for **equilateral** triangles and **ν = 1/3** (the Cauchy relation of
    central-force lattices in 2D: λ* = μ = 3E/8): an equilateral lattice then has effective
    E_eff = E and ν_eff = 1/3 whatever ``nu`` is asked.  On other shapes it is approximate
    (van Gelder proves an exact match is impossible in general); on the lattice of unit right
    triangles with parallel diagonals, uniaxial stress along a leg gives E_eff = E but
    ν_eff = 0, G_eff = E/4 (instead of 3E/8) and couples stretch with shear; with alternating
    diagonals a 10 × 10 patch gives E_eff ≈ 1.19 E, ν_eff ≈ 0.20
    (tests/test_physics_materials.py).  Some secondary sources quote the prefactor E/(1 + ν)
    instead of E; on the equilateral lattice at ν = 1/3 that variant gives E_eff = 3E/4, so it
    is not used here.  The seed's eq. 2.20 adds a ν term Eν/(1−ν²)·(a² + b² − c²)/(8A) to
    that prefactor, which restores E_eff = E on equilateral triangles at ν = 1/3
    (``van_gelder_nu`` of rules/std/van_gelder.rules; docs/stiffness.md).

    Args:
        p: Vertex positions, shape (N, 2) or (N, 3), m.
        tri: Vertex indices, shape (T, 3).
        E: Young's modulus, Pa.
        nu: Poisson's ratio in (-1, 0.5); validated, not used (see above).
        thickness: Membrane thickness t, m.

    Returns:
        Stiffness contributions, shape (T, 3), N/m; column c is edge (tri[:, c], tri[:, c+1]).
    """
    _check_E_nu(E, nu)
    _thickness(thickness)
    p = _points(p)
    tri = _cells(tri, p, 3, "tri")
    x0, x1, x2 = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    area = _tri_area(x1 - x0, x2 - x0)
    len2 = np.stack(
        [np.sum((x1 - x0) ** 2, 1), np.sum((x2 - x1) ** 2, 1), np.sum((x0 - x2) ** 2, 1)], 1
    )
    if np.any(area <= 0.0):
        bad = np.flatnonzero(area <= 0.0)[:10]
        raise ValueError(f"degenerate triangles (zero area): {bad.tolist()}")
    # van Gelder 1998, simplest form: k_c = E t Σ_e A_e / |c|²  (per-face term)
    return E * thickness * area[:, None] / len2


def flechon_quad(
    p: npt.ArrayLike, quad: npt.ArrayLike, E: float, nu: float, thickness: float = 1.0
) -> tuple[ArrayF, ArrayF]:
    """Per-face spring stiffness on the edges and both diagonals of rectangular quads.

    In the spirit of Baudet, Beuve, Jaillet, Shariat, Zara ("New mass-spring system
    integrating elasticity parameters in 2D", LIRIS research report RR-LIRIS-2007-003; and
    "Integrating tensile parameters in hexahedral mass-spring system for simulation", 2009;
    Fléchon's thesis): an element of the mesh becomes a mass-spring "brick" whose constants
    reproduce the element's response to uniaxial tensile tests.  The formulas below are
    derived here (the papers' text was not at hand) by matching, under uniform strain, the
    spring energy of a w × h rectangle with 4 edge springs and 2 diagonals to the plane-stress
    energy ½ t w h ε:C:ε in its εxx², εyy² and εxx εyy terms, i.e. both uniaxial stretches:

        k_w = E t (h² − ν w²) / (2 w h (1 − ν²))        edges of length w (local edges 0, 2)
        k_h = E t (w² − ν h²) / (2 w h (1 − ν²))        edges of length h (local edges 1, 3)
        k_d = E t ν (w² + h²) / (2 w h (1 − ν²))        each diagonal

    The lattice of such rectangles then has exactly E_eff = E and ν_eff = ν in both uniaxial
    directions.  Its shear modulus is G_eff = Eν/(1 − ν²) instead of E/(2(1 + ν)), i.e.
    G_eff/G = 2ν/(1 − ν): shear is exact only for ν = 1/3, where the formulas reduce to
    k_w = 3Et(3h² − w²)/(16wh), k_h = 3Et(3w² − h²)/(16wh), k_d = 3Et(w² + h²)/(16wh).

    Lattice and ν restrictions: rectangles (w and h are taken as the means of opposite sides;
    other quads get the formula of that rectangle); 0 < ν < min(w/h, h/w)² for all springs to
    be positive (ν = 0 gives k_d = 0, a lattice with no shear stiffness; ν < 0 is refused).

    Args:
        p: Vertex positions, shape (N, 2) or (N, 3), m.
        quad: Vertex indices in cyclic order, shape (Q, 4).
        E: Young's modulus, Pa.
        nu: Poisson's ratio, see restrictions.
        thickness: Membrane thickness t, m.

    Returns:
        ``(k_edge, k_diag)``: shapes (Q, 4) and (Q, 2), N/m.  Column c of ``k_edge`` is edge
        (quad[:, c], quad[:, c+1]); ``k_diag`` columns are (0, 2) and (1, 3).
    """
    _check_E_nu(E, nu)
    _thickness(thickness)
    if nu < 0.0:
        raise ValueError(f"flechon_quad needs nu >= 0 (diagonal stiffness ∝ nu), got {nu!r}")
    p = _points(p)
    quad = _cells(quad, p, 4, "quad")
    x = p[quad]  # (Q, 4, dim)
    side = np.linalg.norm(np.roll(x, -1, axis=1) - x, axis=2)  # (Q, 4)
    w = 0.5 * (side[:, 0] + side[:, 2])
    h = 0.5 * (side[:, 1] + side[:, 3])
    if np.any(w <= 0.0) or np.any(h <= 0.0):
        raise ValueError("degenerate quads (zero side length)")
    c = E * thickness / (2.0 * w * h * (1.0 - nu * nu))
    # energy equivalence with plane stress (derivation in the docstring)
    k_w = c * (h * h - nu * w * w)
    k_h = c * (w * w - nu * h * h)
    k_d = c * nu * (w * w + h * h)
    if np.any(k_w < 0.0) or np.any(k_h < 0.0):
        ratio = float(np.max(np.maximum(w / h, h / w)))
        raise ValueError(
            f"nu={nu} too large for quads of aspect ratio up to {ratio:.3g}: "
            f"need nu < (h/w)² and nu < (w/h)² = {1.0 / ratio**2:.3g}"
        )
    k_edge = np.stack([k_w, k_h, k_w, k_h], axis=1)
    k_diag = np.stack([k_d, k_d], axis=1)
    return k_edge, k_diag
