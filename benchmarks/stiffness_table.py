"""Effective Young's modulus and Poisson's ratio of the standard library's stiffness formulas.

Each case is a scene of the standard library on a generated lattice: its init items set the
springs from E and ν, its force items are the engine's compiled kernels.  The stiffness
matrix K = −∂f/∂x of the patch at rest is assembled by central finite differences of the
engine's forces (graph colouring: every vertex of one colour is perturbed at once, so a few
dozen force evaluations give the whole sparse K).  A uniaxial stretch is then solved
directly: u_x = ε x prescribed on the vertices of the first and last column (rollers: their
lateral motion is free), one vertex pinned laterally against the rigid motions, every other
vertex free (free lateral boundaries).  The results:

    E_eff = σ/ε   with σ the total reaction on the last column over the cross-section
                  (H t in 2D, H D in 3D),
    ν_eff = −ε_y/ε_x   with ε_x, ε_y the slopes of u_x and u_y fitted (least squares) on the
                  vertices of the patch's central half, away from the boundaries.

Patches are finite (not periodic): on the Bravais lattices with face-owned springs the
affine solution is exact and the size does not matter; on alternating diagonals and on
Provot's edge-owned springs the boundaries leave an O(1/n) trace, which the table's
convergence column shows (the change from n/2 to n cells).

Run: ``python benchmarks/stiffness_table.py`` (writes docs/stiffness.md; ``--n`` and
``--n3`` set the patch sizes, ``--print`` prints instead of writing).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
E, T = 1000.0, 1.0e-3  # Pa, m
EPS = 1e-6  # applied strain
NUS = (0.1, 0.25, 1.0 / 3.0, 0.45)


@dataclass(frozen=True)
class Lattice:
    """A generated patch: ``mesh(n)`` the scene's mesh text for n cells per side."""

    name: str
    dim: int
    kind: str  # grid tri kind ("quad" for squares) or "hex"
    column: float = 1.0  # spacing of the columns of points (m)

    def mesh(self, n: int) -> str:
        if self.dim == 3:
            return f"box({n}, {n}, {n}, size=({float(n)}, {float(n)}, {float(n)}))"
        if self.kind == "quad":
            return f"grid({n}, {n}, size=({n * self.column}, {float(n)}))"
        b = math.sqrt(3.0) / 2 if self.kind == "staggered" else 1.0
        return f'grid({n}, {n}, size=({float(n)}, {n * b!r}), tri="{self.kind}")'

    @property
    def row(self) -> float:
        """Spacing of the rows of points (m); columns are 1 m apart."""
        return math.sqrt(3.0) / 2 if self.kind == "staggered" else 1.0


EQUILATERAL = Lattice("equilateral triangles", 2, "staggered")
RIGHT = Lattice("right triangles", 2, "right")
ALTERNATE = Lattice("alternating diagonals", 2, "alternate")
SQUARES = Lattice("squares", 2, "quad")
RECTANGLES = Lattice("2 × 1 rectangles", 2, "quad", column=2.0)
CUBES = Lattice("cubes", 3, "hex")


@dataclass(frozen=True)
class Formula:
    """A stiffness formula: the std file, its init and force items, extra params."""

    name: str
    lib: str
    init: tuple[str, ...]
    forces: tuple[str, ...]
    lattices: tuple[Lattice, ...]
    reach: int = 1  # grid cells a spring spans (colouring)
    uses_nu: bool = True


TRI = (EQUILATERAL, RIGHT, ALTERNATE)
FORMULAS = (
    Formula("van Gelder, ν-free (`van_gelder`)", "van_gelder", ("van_gelder",),
            ("face_spring",), TRI, uses_nu=False),
    Formula("van Gelder with ν, seed eq. 2.20 (`van_gelder_nu`)", "van_gelder",
            ("van_gelder_nu",), ("face_spring",), TRI),
    Formula("Fléchon as printed, seed eq. 2.21–2.22 (`flechon_seed`, `flechon_seed_shear`)",
            "flechon", ("flechon_seed",), ("face_spring", "flechon_seed_shear"),
            (SQUARES, RECTANGLES)),
    Formula("Baudet-style (`flechon`, `flechon_diagonals`)", "flechon", ("flechon",),
            ("face_spring", "flechon_diagonals"), (SQUARES, RECTANGLES)),
    Formula("Fléchon 3D, inner diagonals (`flechon3d_edges`, `flechon3d_inner`)", "flechon3d",
            ("flechon3d_edges",), ("volume_edge_spring", "flechon3d_inner"), (CUBES,)),
    Formula("Fléchon 3D, face diagonals (`flechon3d_edges_facediag`, `flechon3d_face`)",
            "flechon3d", ("flechon3d_edges_facediag",), ("volume_edge_spring", "flechon3d_face"),
            (CUBES,)),
)
PROVOT = Formula("Provot (`spring`, `shear`, `bend`; ks = 100, k_shear = 50, k_bend = 5 N/m)",
                 "provot", ("edge_springs_constant",), ("spring", "shear", "bend"), (SQUARES,),
                 reach=2, uses_nu=False)


def _scene(formula: Formula, lattice: Lattice, n: int, nu: float, folder: Path,
           backend: str = "numba"):
    """The set-up scene, its parameters and the compiled force kernels."""
    from gmrules.engine.run import bridge
    from gmrules.engine.run.scene import setup_scene

    params = [f"young = {E!r}", f"poisson = {nu!r}"]
    if lattice.dim == 2 and formula.lib != "provot":
        params.append(f"thickness = {T!r}")
    text = (f'gmap {lattice.dim}\nuse "std/{formula.lib}"\n'
            + "".join(f"param {p}\n" for p in params if formula.lib != "provot")
            + f"scene t {{ mesh {lattice.mesh(n)} }}\n")
    path = folder / "case.rules"
    path.write_text(text)
    setup = setup_scene(path)

    def kernel(name: str):
        low = bridge.lower_item(setup.symbols.attributes[name], setup.symbols)
        return bridge.compile_item(low, backend)

    for name in ("rest_state", *formula.init):
        kernel(name).run(setup.gmap, setup.params)
    return setup, [kernel(name) for name in formula.forces]


def _grid_index(x: np.ndarray, lattice: Lattice) -> np.ndarray:
    """Integer lattice coordinates (N, dim) of the vertices at rest."""
    if lattice.dim == 3:
        return np.rint(x).astype(np.int64)
    j = np.rint(x[:, 1] / lattice.row).astype(np.int64)
    shift = 0.5 * (j % 2) if lattice.kind == "staggered" else 0.0
    return np.stack([np.rint(x[:, 0] / lattice.column - shift).astype(np.int64), j], axis=1)


def stiffness(setup, kernels, lattice: Lattice, reach: int, h: float = 1e-6):
    """K = −∂f/∂x (3N × 3N, CSR, N/m) at the rest state by coloured central differences."""
    import scipy.sparse as sp

    g = setup.gmap
    x0 = np.asarray(g.values("rest"), dtype=np.float64).copy()
    n = len(x0)

    def force(x: np.ndarray) -> np.ndarray:
        g.set_values("pos", x)
        g.set_values("force", np.zeros_like(x))
        for k in kernels:
            k.run(g, setup.params)
        return np.asarray(g.values("force"), dtype=np.float64).copy()

    idx = _grid_index(x0, lattice)
    m = 2 * reach + 1
    lo = idx.min(axis=0)
    shape = idx.max(axis=0) - lo + 1
    node = -np.ones(shape, dtype=np.int64)
    node[tuple((idx - lo).T)] = np.arange(n)
    colour = np.ravel_multi_index(tuple((idx % m).T), (m,) * lattice.dim)
    rows, cols, vals = [], [], []
    for c in range(m ** lattice.dim):
        cm = np.array(np.unravel_index(c, (m,) * lattice.dim))
        off = (cm[None, :] - idx) % m
        off[off > reach] -= m  # the colour-c vertex within `reach` of each vertex
        src = idx + off - lo
        ok = np.all((src >= 0) & (src < shape), axis=1)
        a = np.full(n, -1)
        a[ok] = node[tuple(src[ok].T)]
        ok &= a >= 0
        for comp in range(3):
            p = np.zeros_like(x0)
            p[colour == c, comp] = h
            df = -(force(x0 + p) - force(x0 - p)) / (2 * h)
            b = np.flatnonzero(ok)
            for rc in range(3):
                rows.append(3 * b + rc)
                cols.append(3 * a[b] + comp)
                vals.append(df[b, rc])
    g.set_values("pos", x0)
    K = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * n, 3 * n)).tocsr()
    return K, x0


def uniaxial(K, x0: np.ndarray, lattice: Lattice, eps: float = EPS) -> tuple[float, float]:
    """(E_eff · thickness-or-1, ν_eff) of the stretch along x described in the module doc."""
    import scipy.sparse.linalg as spla

    dim = lattice.dim
    n = len(x0)
    dofs = (3 * np.arange(n)[:, None] + np.arange(dim)[None]).ravel()
    K = K[dofs][:, dofs].tocsc()
    idx = _grid_index(x0, lattice)
    left, right = idx[:, 0] == idx[:, 0].min(), idx[:, 0] == idx[:, 0].max()
    ends = np.flatnonzero(left | right)
    corner = np.flatnonzero(left & np.all(idx[:, 1:] == idx[:, 1:].min(axis=0), axis=1))[0]
    pres = [dim * ends, [dim * corner + c for c in range(1, dim)]]
    u_pres = [eps * x0[ends, 0], np.zeros(dim - 1)]
    if dim == 3:  # rotation about x: pin u_z of the corner at the far end of y
        far = np.flatnonzero(left & (idx[:, 1] == idx[:, 1].max()) & (idx[:, 2] == idx[:, 2].min()))
        pres.append([dim * far[0] + 2])
        u_pres.append([0.0])
    pres_a, u_p = np.concatenate(pres).astype(np.int64), np.concatenate(u_pres)
    free = np.setdiff1d(np.arange(K.shape[0]), pres_a)
    u = np.zeros(K.shape[0])
    u[pres_a] = u_p
    u[free] = spla.spsolve(K[free][:, free], -K[free][:, pres_a] @ u_p)
    f = (K @ u).reshape(n, dim)
    u = u.reshape(n, dim)
    span = x0.max(axis=0) - x0.min(axis=0)
    area = span[1] if dim == 2 else span[1] * span[2]
    sigma = f[right, 0].sum() / area
    rel = (x0 - x0.min(axis=0)) / np.where(span > 0, span, 1.0)
    mid = np.all((rel[:, :dim] > 0.25 - 1e-9) & (rel[:, :dim] < 0.75 + 1e-9), axis=1)
    A = np.column_stack([np.ones(mid.sum()), x0[mid, :dim]])
    slope = np.linalg.lstsq(A, u[mid], rcond=None)[0][1:]  # slope[a, b] = ∂u_b/∂x_a
    lateral = np.mean([slope[c, c] for c in range(1, dim)])
    return sigma / eps, -lateral / slope[0, 0]


def measure(formula: Formula, lattice: Lattice, n: int, nu: float,
            backend: str = "numba") -> tuple[float, float]:
    """(E_eff / E, ν_eff) of ``formula`` on an n-cell ``lattice`` (Provot: E_eff t / ks)."""
    with tempfile.TemporaryDirectory() as tmp:
        setup, kernels = _scene(formula, lattice, n, nu, Path(tmp), backend)
        K, x0 = stiffness(setup, kernels, lattice, formula.reach)
    e_eff, nu_eff = uniaxial(K, x0, lattice)
    if formula.lib == "provot":
        return e_eff / 100.0, nu_eff
    return e_eff / (E * (T if lattice.dim == 2 else 1.0)), nu_eff


def patch_modes(formula: Formula, lattice: Lattice, nu: float, n: int = 4) -> str:
    """"" when the free n-cell patch's K (all in-plane DOFs, or all three in 3D) is positive
    semi-definite with only the rigid zero modes (3 in 2D, 6 in 3D); " †" when it has a
    negative eigenvalue (a stationary state, not a stable one); " ‡" when it has more zero
    modes than the rigid ones (a mechanism)."""
    with tempfile.TemporaryDirectory() as tmp:
        setup, kernels = _scene(formula, lattice, n, nu, Path(tmp))
        K, x0 = stiffness(setup, kernels, lattice, formula.reach)
    dim = lattice.dim
    dofs = (3 * np.arange(len(x0))[:, None] + np.arange(dim)[None]).ravel()
    ev = np.linalg.eigvalsh(K[dofs][:, dofs].toarray())
    tol = 1e-8 * ev.max()
    if ev.min() < -tol:
        return " †"
    return " ‡" if np.sum(ev < tol) > (3 if dim == 2 else 6) else ""


# --------------------------------------------------------- analytic values (docs)


def analytic(formula: Formula, lattice: Lattice, nu: float) -> tuple[float, float] | None:
    """The closed forms of docs/stiffness.md, where there is one: (E_eff / E, ν_eff)."""
    G = 1.0 / (2 * (1 + nu))
    if formula.init == ("van_gelder",) and lattice in (EQUILATERAL, RIGHT):
        return 1.0, (1 / 3 if lattice is EQUILATERAL else 0.0)
    if formula.init == ("van_gelder_nu",) and lattice is EQUILATERAL:
        return 1 / (1 + nu) + 2 * nu / (3 * (1 - nu * nu)), 1 / 3
    if formula.init == ("flechon",):
        return 1.0, nu
    if formula.init == ("flechon_seed",):
        c11 = 1 + nu * G
        return c11 - G * G / c11, G / c11
    if formula.lib == "flechon3d":
        c11 = 1 + 2 * nu * G
        return c11 - 2 * G * G / (c11 + G), G / (c11 + G)
    if formula.lib == "provot":
        c11, c12 = 170.0, 50.0  # ks + k_shear + 4 k_bend, k_shear (N/m)
        return (c11 - c12 * c12 / c11) / 100.0, c12 / c11
    return None


def _fmt(x: float) -> str:
    return f"{round(x, 4) + 0.0:.4f}" if np.isfinite(x) else "—"


def table(n: int, n3: int) -> tuple[str, str, float]:
    """The rows of docs/stiffness.md (measured at n and n/2 cells): the E/ν table, the
    Provot row, and the largest gap between a measured cell and its closed form."""
    nus = " | ".join(f"ν = {nu:.3g}" for nu in NUS)
    head = f"| formula | lattice | {nus} | change n/2→n |"
    lines = [head, "|" + "---|" * (len(NUS) + 3)]
    worst_analytic = 0.0
    for f in FORMULAS:
        for lat in f.lattices:
            size = n3 if lat.dim == 3 else n
            cells, change = [], 0.0
            for nu in (NUS if f.uses_nu else NUS[:1]):
                e, v = measure(f, lat, size, nu)
                e2, v2 = measure(f, lat, size // 2, nu)
                change = max(change, abs(e - e2), abs(v - v2))
                ref = analytic(f, lat, nu)
                if ref is not None:
                    worst_analytic = max(worst_analytic, abs(e - ref[0]), abs(v - ref[1]))
                cells.append(f"{_fmt(e)} / {_fmt(v)}{patch_modes(f, lat, nu)}")
            if not f.uses_nu:
                cells = cells * len(NUS)
            cube = f"×{size}" if lat.dim == 3 else ""
            lines.append(f"| {f.name} | {lat.name} ({size}×{size}{cube}) | "
                         + " | ".join(cells) + f" | {change:.1e} |")
    e, v = measure(PROVOT, SQUARES, n, 0.0)
    e2, v2 = measure(PROVOT, SQUARES, n // 2, 0.0)
    provot = (f"| {PROVOT.name} | squares ({n}×{n}) | E_eff t / ks = {_fmt(e)}, ν_eff = {_fmt(v)}"
              f" | {max(abs(e - e2), abs(v - v2)):.1e} |")
    return "\n".join(lines), provot, worst_analytic


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=32, help="cells per side of the 2D patches")
    ap.add_argument("--n3", type=int, default=8, help="cells per side of the 3D patches")
    ap.add_argument("--print", action="store_true", help="print, do not write docs/stiffness.md")
    args = ap.parse_args(argv)
    body, provot, worst = table(args.n, args.n3)
    out = TEMPLATE.format(n=args.n, n3=args.n3, table=body, provot=provot, worst=f"{worst:.1e}")
    if args.print:
        print(out)
    else:
        (ROOT / "docs" / "stiffness.md").write_text(out)
        print(f"wrote docs/stiffness.md (largest gap to a closed form: {worst:.1e})")
    return 0


TEMPLATE_TEXT = """# Effective E and ν of the standard library's stiffness formulas

Measured by `benchmarks/stiffness_table.py`; regenerate with

```
python benchmarks/stiffness_table.py --n {n} --n3 {n3}   # the defaults
```

Each cell is **E_eff / E  /  ν_eff** for the Poisson's ratio ν asked of the formula (E = 1000 Pa,
t = 1 mm; a ν-free formula gives the same cell in every column).  Method: the engine's own
init and force kernels (numba) on a generated patch of {n} × {n} cells in 2D ({n3} × {n3} ×
{n3} cubes in 3D), unit spacing; the stiffness matrix K = −∂f/∂x at rest by central finite
differences of the engine's forces (h = 1e-6 m, vertices perturbed a colour at a time); a
uniaxial stretch ε = 1e-6 along x with rollers on the first and last columns (u_x = ε x
prescribed, lateral motion free), free lateral boundaries, one vertex pinned against the rigid
motions, solved directly (`scipy.sparse.linalg.spsolve`).  E_eff = σ/ε with σ the total
reaction on the last column over the cross-section; ν_eff = −ε_y/ε_x with both strains fitted
on the vertices of the patch's central half (in 3D the mean of ε_y and ε_z).  The patches are
finite, not periodic; the last column is the largest change of any cell between n/2 and n
cells: on Bravais lattices with face- or volume-owned springs the affine solution is exact and
it is round-off, on alternating diagonals and on Provot's edge-owned springs it is the
boundaries' trace.  The largest gap between a measured cell and its closed form below is
{worst}.

{table}

† the patch's stiffness matrix has a negative eigenvalue: some springs are negative and the
measured state is a stationary point, not a stable equilibrium (a dynamic run diverges).
‡ the patch has a zero-energy mode besides the rigid motions (a mechanism; a spring is 0).
Both are checked on a free 4 × 4 patch (2 × 2 × 2 in 3D) by a dense eigen-decomposition.

Provot's springs are not set from E and ν; his three stiffnesses (std/provot defaults) on unit
squares give, in N/m per ks:

| formula | lattice | effective | change n/2→n |
|---|---|---|---|
{provot}

(The closed form of the infinite lattice, C11 t = ks + k_shear + 4 k_bend = 170 N/m and
C12 t = k_shear = 50 N/m, gives E_eff t / ks = 1.553 and ν_eff = 0.294; boundary edges keep
their whole ks, so a finite patch is stiffer by O(1/n).)

## Closed forms

A central-force spring lattice under uniform strain has the stiffness constants of its springs'
energy ½ Σ k (|c| ε_cc)² per unit area (volume), which obey the Cauchy relation C12 = C66
(C44 in 3D).  Uniaxial stress then gives E_eff = C11 − C12²/C11, ν_eff = C12/C11 in 2D and
E_eff = C11 − 2 C12²/(C11 + C12), ν_eff = C12/(C11 + C12) on cubes.  G = E/(2(1+ν)).

| formula | lattice | E_eff / E | ν_eff |
|---|---|---|---|
| van Gelder ν-free | equilateral | 1 | 1/3 |
| van Gelder ν-free | right triangles | 1 | 0 |
| van Gelder with ν (eq. 2.20) | equilateral | 1/(1+ν) + 2ν/(3(1−ν²)) | 1/3 |
| Baudet-style `flechon` | squares (and w × h rectangles) | 1 | ν |
| Fléchon as printed (eq. 2.21–2.22) | squares, rectangles | C11 − G²/C11, C11 = E + νG | G/C11 |
| Fléchon 3D (both sets) | cubes | C11 − 2G²/(C11 + G), C11 = E + 2νG | G/(C11 + G) |

On 2 × 1 rectangles the closed forms still hold, although springs are negative there:
Fléchon's x-edges get E t ((3ν+2) − 4)/(8(1+ν)) < 0 per face for every ν < 2/3, and the
Baudet-style x-edges E t (1 − 4ν)/(4(1−ν²)) for ν > 1/4 (the limit ν < (h/w)² of
`physics.materials.flechon_quad`); such a patch is not stable (†).

The alternating-diagonal lattice has no closed form here (it is not a Bravais lattice: the
vertices relax non-affinely).  On right triangles with parallel diagonals a stretch along x
shears the lattice; ν_eff = 0 is the free-boundary value.

## The seed's formulas, as printed, and what they do

*van Gelder with ν (seed eq. 2.20)*, `std/van_gelder`'s `van_gelder_nu`.  As printed, the
sum is written over "j = 1..n" with terms in i (the sum over the triangles of the edge),
|c²| stands for |c|², and k comes out in Pa: it is multiplied by the thickness t, like the
ν-free form.  Since (a² + b² − c²)/(8A) = cot γ / 2 (γ the angle opposite c), the ν term
vanishes on a hypotenuse and is negative on an edge facing an obtuse angle.  It reduces to
the ν-free E t A/c² only on equilateral triangles at ν = 1/3.  Springs cannot change the
lattice's ν_eff = 1/3 on equilateral triangles; the ν term only changes E_eff.

*Fléchon's elongation and shear (seed eq. 2.21–2.22)*, `std/flechon`'s `flechon_seed` and
`flechon_seed_shear`.  Per face, an edge of length h whose face's other side is l gets
E t (l²(3ν+2) − h²)/(4 l h (1+ν)) and each diagonal E t (l² + h²)/(4 l h (1+ν)) (again
multiplied by t).  On a lattice of l × h rectangles (x-edges of length l, y spacing h) the
diagonals (length d, d² = l² + h²) give C12 = C66 = 2 k_d l² h²/(d² l h) = G, and the
x-edges, with two faces each, C11 = k_x l/h + 2 k_d l³/(d² h) = E(3ν+2)/(2(1+ν)) = E + νG:
the formulas make the shear modulus exact and give σxx = E εxx when the lateral strain is
*imposed* as εyy = −ν εxx (C11 − ν C12 = E).  They are not a typo; under free lateral
contraction, the table's uniaxial test, they give E_eff and ν_eff exact only at ν = 1/3.
The Baudet-style `flechon` that shipped before matches C11 = E/(1−ν²), C12 = Eν/(1−ν²)
instead (E_eff = E, ν_eff = ν exactly) and has G_eff = Eν/(1−ν²).

*Fléchon 3D*, `std/flechon3d`.  The seed says 3D formulas exist but prints none; the file
derives them by the same criterion on cubes of side a (C44 = G, C11 = E + 2νG).  Inner
diagonals (4 per cube, length a√3, each owned by its cube) give C12 = C44 = 4 k_d/(3a); the
edges (12 per cube, each shared by 4 cubes, a share k_e each) give C11 − C12 = 4 k_e / a.
Hence k_d = 3aE/(8(1+ν)), k_e = aE(4ν+1)/(8(1+ν)).  With face diagonals instead (2 per face
of each cube, a face shared by 2 cubes), C12 = C44 = 2 k_f/a and C11 − C12 = 4 k_e/a + 2k_f/a,
hence k_f = aE/(4(1+ν)) and k_e = aEν/(2(1+ν)).  Both sets are exact for ν = 1/4.  The
inner-diagonal set has three zero-energy modes (‡) on any patch: u_x = δ (−1)^(j+k) (and its
two rotations), columns of vertices along x sliding against their neighbours, which
stretches no edge and no inner diagonal to first order (a diagonal joins corners whose j + k
have the same parity).  The face diagonals of the other set resist it; the seed allows both
sets together ("de façon non exclusive"), which any convex mix of the two sets' stiffnesses
does without changing the lattice constants.
"""
TEMPLATE = TEMPLATE_TEXT

if __name__ == "__main__":
    sys.exit(main())
