"""Shared helpers of the finite-element tests of the standard library (fem_hex, fem_quad,
mass_tensor): scenes set up from ``std`` files, kernels on one back end, and independent
numpy references written from the textbook formulas (nothing here reads the G-map's
navigation: elements come from the generators' cell lists, matched to G-map vertices by
position).

Textbook form (Hughes, "The Finite Element Method", §3.5–3.10): with shape functions N_a,
B the strain–displacement matrix (Voigt, engineering shear strains) and D the elasticity
matrix, Ke = Σ_g w_g Bᵀ D B |det J| and the linear force is f = −K u.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup, setup_scene

BACKENDS = ("numba", "numpy")
S3 = 1 / np.sqrt(3.0)  # the 2-point Gauss abscissa

# reference corners of meshio's (VTK's) node orders
HEX_XI = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                   [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=np.float64)
QUAD_XI = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)


def setup(tmp_path: Path, uses: list[str], mesh: str, dim: int, params: str = "") -> SceneSetup:
    """A scene file using ``std/<uses>``, one mesh and no steps, set up."""
    lines = [f"gmap {dim}", *(f'use "std/{u}"' for u in uses)]
    if params:
        lines.append(f"param {params}")
    lines.append(f"scene t {{ mesh {mesh} }}")
    path = tmp_path / "t.rules"
    path.write_text("\n".join(lines) + "\n")
    return setup_scene(path)


def run_rule(s: SceneSetup, name: str, backend: str) -> None:
    """Compile attribute rule ``name`` on ``backend`` and run it once on every row."""
    low = bridge.lower_item(s.symbols.attributes[name], s.symbols)
    kernel = bridge.compile_item(low, backend)
    assert kernel.backend == backend
    kernel.run(s.gmap, s.params)


def vertex_of_point(gmap: GMap, points: np.ndarray) -> np.ndarray:
    """Vertex cell id (K,) of each point (K, 3), matched by position (1e-9)."""
    pos = np.asarray(gmap.values("pos"))
    key = {tuple(np.round(p, 9)): c for c, p in enumerate(pos)}
    return np.array([key[tuple(np.round(p, 9))] for p in points], dtype=np.int64)


def forces(s: SceneSetup, rule: str, backend: str, rest: np.ndarray, pos: np.ndarray
           ) -> np.ndarray:
    """The force (V, 3) (N) of ``rule`` alone with the given rest and current positions."""
    g = s.gmap
    g.set_values("rest", rest)
    g.set_values("pos", pos)
    g.set_values("force", np.zeros_like(pos))
    run_rule(s, rule, backend)
    return np.array(g.values("force"))


def lame(young: float, poisson: float) -> tuple[float, float]:
    """(λ, μ) in Pa."""
    return (young * poisson / ((1 + poisson) * (1 - 2 * poisson)),
            young / (2 * (1 + poisson)))


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation matrix (3, 3)."""
    k = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def qr_q(m: np.ndarray) -> np.ndarray:
    """The Q of m = Q R with a positive diagonal of R (3, 3)."""
    q, r = np.linalg.qr(m)
    return q * np.sign(np.diag(r))[None, :]


# ------------------------------------------------------------------ 3D elasticity (Voigt)


def d_matrix_3d(young: float, poisson: float) -> np.ndarray:
    """Isotropic D (6, 6), strains (xx, yy, zz, γxy, γyz, γxz)."""
    lam, mu = lame(young, poisson)
    d = np.zeros((6, 6))
    d[:3, :3] = lam
    d[np.arange(3), np.arange(3)] += 2 * mu
    d[np.arange(3, 6), np.arange(3, 6)] = mu
    return d


def b_matrix_3d(grad: np.ndarray) -> np.ndarray:
    """B (6, 3n) from the physical shape gradients (n, 3)."""
    n = grad.shape[0]
    b = np.zeros((6, 3 * n))
    for a in range(n):
        bx, by, bz = grad[a]
        b[:, 3 * a:3 * a + 3] = [[bx, 0, 0], [0, by, 0], [0, 0, bz],
                                 [by, bx, 0], [0, bz, by], [bz, 0, bx]]
    return b


def hex_ref_grads(xi: np.ndarray) -> np.ndarray:
    """dN_a/dξ_k (8, 3) of the trilinear hexahedron at reference point xi (3,)."""
    f = 1 + HEX_XI * xi[None, :]  # (8, 3)
    out = np.empty((8, 3))
    for k in range(3):
        others = [m for m in range(3) if m != k]
        out[:, k] = HEX_XI[:, k] * f[:, others[0]] * f[:, others[1]] / 8
    return out


HEX_GAUSS = np.array([[i, j, k] for i in (-S3, S3) for j in (-S3, S3) for k in (-S3, S3)])


def hex_gauss_data(x: np.ndarray) -> list[tuple[np.ndarray, float]]:
    """Per Gauss point of the hexahedron with corners x (8, 3): (dN/dX (8, 3), |det J|)."""
    out = []
    for xi in HEX_GAUSS:
        gr = hex_ref_grads(xi)
        jac = x.T @ gr  # J_ij = Σ_a X_ai dN_a/dξ_j
        out.append((gr @ np.linalg.inv(jac), abs(np.linalg.det(jac))))
    return out


def hex_stiffness(x: np.ndarray, young: float, poisson: float) -> np.ndarray:
    """Ke (24, 24) = Σ_g Bᵀ D B |det J| (2×2×2 Gauss, weights 1)."""
    d = d_matrix_3d(young, poisson)
    ke = np.zeros((24, 24))
    for grad, dv in hex_gauss_data(x):
        b = b_matrix_3d(grad)
        ke += b.T @ d @ b * dv
    return ke


def assemble_forces(points: np.ndarray, cells: np.ndarray, element) -> np.ndarray:
    """The forces (P, 3) of all cells: ``element(cell)`` gives the (k, 3) forces on the k
    corners of ``cell`` (an int array (k,) of point indices), added into ``points``'
    rows (``points`` gives only the shape)."""
    f = np.zeros_like(points)
    for cell in cells:
        np.add.at(f, cell, element(cell))
    return f


def tet_stiffness(x: np.ndarray, young: float, poisson: float) -> np.ndarray:
    """Ke (12, 12) = V Bᵀ D B of the linear tetrahedron with corners x (4, 3)."""
    m = np.column_stack([np.ones(4), x])  # N_a(X) = coefficients of inv(m)
    coef = np.linalg.inv(m)  # column a: (c0, cx, cy, cz) of N_a
    grad = coef[1:, :].T  # (4, 3)
    vol = abs(np.linalg.det(m)) / 6
    b = b_matrix_3d(grad)
    return vol * b.T @ d_matrix_3d(young, poisson) @ b


# ------------------------------------------------------------------ 2D plane stress


def quad_ref_grads(xi: np.ndarray) -> np.ndarray:
    """dN_a/dξ_k (4, 2) of the bilinear quad at reference point xi (2,)."""
    f = 1 + QUAD_XI * xi[None, :]
    return np.stack([QUAD_XI[:, 0] * f[:, 1], QUAD_XI[:, 1] * f[:, 0]], axis=1) / 4


QUAD_GAUSS = np.array([[i, j] for i in (-S3, S3) for j in (-S3, S3)])


def quad_stiffness(x: np.ndarray, young: float, poisson: float, thickness: float
                   ) -> np.ndarray:
    """Plane-stress Ke (8, 8) = Σ_g Bᵀ D B t |det J| of the quad with corners x (4, 2)."""
    d = young / (1 - poisson**2) * np.array([[1, poisson, 0], [poisson, 1, 0],
                                             [0, 0, (1 - poisson) / 2]])
    ke = np.zeros((8, 8))
    for xi in QUAD_GAUSS:
        gr = quad_ref_grads(xi)
        jac = x.T @ gr
        grad = gr @ np.linalg.inv(jac)
        b = np.zeros((3, 8))
        b[0, 0::2], b[1, 1::2] = grad[:, 0], grad[:, 1]
        b[2, 0::2], b[2, 1::2] = grad[:, 1], grad[:, 0]
        ke += b.T @ d @ b * thickness * abs(np.linalg.det(jac))
    return ke


def shuffled(gmap: GMap, names: tuple[str, ...], seed: int
             ) -> tuple[GMap, np.ndarray, np.ndarray]:
    """The same G-map with its darts renumbered at random (so most cells have another
    smallest dart, the representative a rule's row runs at), the vertex embeddings
    ``names`` (vec3) copied: (the new G-map, old vertex id of each new vertex (V,), old
    dart of each new dart (D,))."""
    n = gmap.n_darts
    perm = np.random.default_rng(seed).permutation(n)  # old dart -> new dart
    alphas = np.empty_like(gmap.alphas[:, :n])
    alphas[:, perm] = perm[gmap.alphas[:, :n]]
    new = GMap.from_alphas(alphas)
    inv = np.argsort(perm)  # new dart -> old dart
    old_vertex = gmap.cell_index("vertex").labels[inv[new.cell_index("vertex").reps]]
    for name in names:
        new.add_embedding(name, "vec3", "vertex",
                          values=np.asarray(gmap.values(name))[old_vertex].copy())
    return new, old_vertex.astype(np.int64), inv


def run_rule_on(s: SceneSetup, name: str, backend: str, gmap: GMap) -> None:
    """Compile attribute rule ``name`` of ``s`` and run it once on another G-map."""
    low = bridge.lower_item(s.symbols.attributes[name], s.symbols)
    bridge.compile_item(low, backend).run(gmap, s.params)
