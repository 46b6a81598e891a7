"""The force Jacobians the compiler derives (engine/run/derived_jacobian.py).

Every check compares ∂force/∂pos and ∂force/∂vel, assembled as CSR (3N, 3N), with central
finite differences of the force items themselves (step h = 1e-6 m or m/s): the largest
entry error must be below 1e-6 times the largest entry (relative tolerance 1e-6; the finite
differences are good to about 1e-9 relative here, round-off over h plus h² times the third
derivative).  States are random perturbations of the rest mesh, so no branch of a ``max`` or
an ``if`` sits within h of its switch.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.run import bridge
from gmrules.engine.run.derived_jacobian import DerivedJacobian, derived_jacobian
from gmrules.engine.run.items import StepItems
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.scene import setup_scene
from gmrules.physics.integrators import INTEGRATORS
from gmrules.rules import check_jacobian
from gmrules.rules.builtins import BUILTINS
from gmrules.rules.check import check_text
from gmrules.rules.check_jacobian import JACOBIAN_INTEGRATORS
from gmrules.rules.derivatives import differentiable, no_derivative

H = 1e-6
RTOL = 1e-6


def state(tmp_path: Path, text: str, backend: str = "numba",
          overrides: dict[str, float] | None = None) -> StepItems:
    """The scene of ``text``, its init items run."""
    path = tmp_path / "scene.rules"
    path.write_text(text, encoding="utf-8")
    st = StepItems(setup_scene(path, overrides=overrides), RunOptions(backend=backend))
    for item in st.plan.init:
        st.run_kernel(item)
    return st


def perturbed(st: StepItems, seed: int = 0, dx: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.array(st.gmap.values("pos"), dtype=np.float64)
    return x + dx * rng.standard_normal(x.shape), 0.3 * rng.standard_normal(x.shape)


def finite_differences(prov: DerivedJacobian, x: np.ndarray, v: np.ndarray, wrt: str
                       ) -> np.ndarray:
    """Central differences of the force, dense (3N, 3N)."""
    n = x.size
    out = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = H
        e = e.reshape(x.shape)
        if wrt == "pos":
            plus, minus = prov.force(x + e, v), prov.force(x - e, v)
        else:
            plus, minus = prov.force(x, v + e), prov.force(x, v - e)
        out[:, j] = ((plus - minus) / (2 * H)).ravel()
    return out


def assert_matches_fd(st: StepItems, seed: int = 0, dx: float = 0.02,
                      nonzero: tuple[bool, bool] = (True, True)) -> None:
    """The derived Jacobians at a random state agree with finite differences; ``nonzero``
    says whether dfdx, dfdv must be nonzero (so that the comparison means something)."""
    x, v = perturbed(st, seed, dx)
    prov = derived_jacobian(st)
    prov(*perturbed(st, seed + 100, dx))  # a first call elsewhere: buffers are reused
    jac = prov(x, v)
    n = x.shape[0]
    np.testing.assert_array_equal(jac.force, prov.force(x, v))
    for wrt, matrix, must in (("pos", jac.dfdx, nonzero[0]), ("vel", jac.dfdv, nonzero[1])):
        assert matrix.shape == (3 * n, 3 * n)
        fd = finite_differences(prov, x, v, wrt)
        scale = np.abs(fd).max()
        assert (scale > 0) == must, (wrt, scale)
        err = np.abs(matrix.toarray() - fd).max()
        assert err <= RTOL * scale, (wrt, err, scale)  # 0 for a force that ignores wrt


GRID = """gmap 2
use "std/{lib}"
{extra}
scene s {{
    mesh grid(3, 3)
    init {{ rest_state; {init} }}
    step {{ force = vec3(gx, gy, gz) * mass; {rules}; integrate implicit_euler }}
}}
"""


def test_mass_spring_spring_and_viscosity(tmp_path: Path) -> None:
    st = state(tmp_path, GRID.format(lib="mass_spring", extra="", init="edge_springs",
                                     rules="spring; viscosity"),
               overrides={"kd": 0.7, "cv": 0.3, "ea": 20.0})
    assert_matches_fd(st)


ONE_SPRING = """gmap 1
use "std/mass_spring"
scene s {
    mesh polyline(1, length=1)
    init { rest_state; edge_springs_constant }
    step { force = vec3(gx, gy, gz) * mass; spring; integrate implicit_euler }
}
"""


def test_one_spring_against_its_formula(tmp_path: Path) -> None:
    """f0 = (ks (L - l0) + kd (v1 - v0)·u) u with u = (x1 - x0)/L: at rest velocities,
    ∂f0/∂x1 = ks [(1 - l0/L)(I - u uᵀ) + u uᵀ] = K, ∂f0/∂v1 = kd u uᵀ = C, and the whole
    matrices are [[-K, K], [K, -K]] and [[-C, C], [C, -C]] (l0 = 1 m)."""
    ks, kd = 40.0, 0.25
    st = state(tmp_path, ONE_SPRING, overrides={"ks": ks, "kd": kd})
    x = np.array([[0.1, -0.2, 0.05], [1.3, 0.4, -0.3]])
    d = x[1] - x[0]
    length = np.linalg.norm(d)
    u = d / length
    uu = np.outer(u, u)
    k = ks * ((1 - 1.0 / length) * (np.eye(3) - uu) + uu)
    c = kd * uu
    jac = derived_jacobian(st)(x, np.zeros_like(x))
    np.testing.assert_allclose(jac.dfdx.toarray(), np.block([[-k, k], [k, -k]]), rtol=1e-12,
                               atol=1e-12)
    np.testing.assert_allclose(jac.dfdv.toarray(), np.block([[-c, c], [c, -c]]), rtol=1e-12,
                               atol=1e-15)


FACE_REST = """attribute face_rest(e: <a0>) {
    e.lf = norm(e.a0.rest - e.rest)
    e.kf = 40 + 10 * e.rest.x
}"""


def test_face_spring(tmp_path: Path) -> None:
    st = state(tmp_path, GRID.format(lib="face_springs", extra=FACE_REST, init="face_rest",
                                     rules="face_spring"), overrides={"kd": 0.4})
    assert_matches_fd(st)


def test_provot_shear_and_bend(tmp_path: Path) -> None:
    st = state(tmp_path, GRID.format(lib="provot", extra="", init="edge_springs",
                                     rules="spring; shear; bend"), overrides={"kd": 0.2})
    assert_matches_fd(st)


TET_PRELUDE = """gmap 3
use "std/mass_spring"
param young = 1e5, poisson = 0.3
embedding dminv : mat3 on volume new default
embedding vol : float on volume new default

attribute tet_rest(t: volume) {
    let x0 = t.rest
    let dm = transpose(mat3(t.a0.rest - x0, t.a1.a0.rest - x0, t.a2.a1.a0.rest - x0))
    t.dminv = inv(dm)
    t.vol = abs(det(dm)) / 6
}
"""

# /tmp/try/tet.rules: a linear tet written by a user
TET_LINEAR = """
attribute tet(t: volume) {
    let x0 = t.pos
    let ds = transpose(mat3(t.a0.pos - x0, t.a1.a0.pos - x0, t.a2.a1.a0.pos - x0))
    let F = mul(ds, t.dminv)
    let eps = (F + transpose(F)) / 2 - I3
    let mu = young / (2 * (1 + poisson))
    let lam = young * poisson / ((1 + poisson) * (1 - 2 * poisson))
    let P = 2 * mu * eps + lam * trace(eps) * I3
    let H = -t.vol * mul(P, transpose(t.dminv))
    let h0 = mul(H, vec3(1, 0, 0))
    let h1 = mul(H, vec3(0, 1, 0))
    let h2 = mul(H, vec3(0, 0, 1))
    t.a0.force += h0
    t.a1.a0.force += h1
    t.a2.a1.a0.force += h2
    t.force -= h0 + h1 + h2
}
"""

# St Venant-Kirchhoff: E = (FᵀF - I)/2, P = F (2 μ E + λ tr(E) I)
TET_STVK = TET_LINEAR.replace(
    "let eps = (F + transpose(F)) / 2 - I3",
    "let eps = (mul(transpose(F), F) - I3) / 2").replace(
    "let P = 2 * mu * eps + lam * trace(eps) * I3",
    "let P = mul(F, 2 * mu * eps + lam * trace(eps) * I3)")

TET_SCENE = """
scene beam {
    mesh box(2, 1, 1, size=(0.2, 0.1, 0.1), kind="tet")
    init { rest_state; tet_rest }
    step { force = vec3(gx, gy, gz) * mass; tet; integrate implicit_euler }
}
"""


@pytest.mark.parametrize("law", ["linear", pytest.param("stvk", marks=pytest.mark.slow)])
def test_tets(tmp_path: Path, law: str) -> None:
    rule = TET_LINEAR if law == "linear" else TET_STVK
    st = state(tmp_path, TET_PRELUDE + rule + TET_SCENE)
    assert_matches_fd(st, dx=0.005, nonzero=(True, False))


def test_linear_tet_is_the_stiffness_of_linear_elasticity(tmp_path: Path) -> None:
    """At rest, the linear tet's ∂f/∂x is constant, symmetric, and has the rigid
    translations in its null space."""
    st = state(tmp_path, TET_PRELUDE + TET_LINEAR + TET_SCENE)
    x = np.array(st.gmap.values("pos"))
    k = derived_jacobian(st)(x, np.zeros_like(x)).dfdx.toarray()
    assert np.abs(k - k.T).max() <= 1e-9 * np.abs(k).max()
    for a in range(3):
        shift = np.zeros_like(x)
        shift[:, a] = 1.0
        assert np.abs(k @ shift.ravel()).max() <= 1e-9 * np.abs(k).max()


BRANCHES = """gmap 2
use "std/mass_spring"
param kc = 300.0, ground = 0.45
attribute contact(v: vertex) {
    let depth = max(ground - v.pos.y, 0)
    let side = if(v.pos.x > 0.5, 1.0, -2.0)
    v.force += vec3(side * kc * depth * v.vel.x, kc * depth * depth, 0)
    v.force += clamp(v.vel, -0.1, 0.1) * abs(v.pos.x - 0.5)
}
attribute lift(v: vertex) when v.pos.x + 0.2 * v.vel.y > 0.5 {
    v.force += vec3(0, 2, 0) * v.pos.y * v.pos.y
}
scene s {
    mesh grid(3, 3)
    init { rest_state }
    step { force = vec3(gx, gy, gz) * mass; contact; lift; integrate implicit_euler }
}
"""


def test_if_and_max_take_the_branch(tmp_path: Path) -> None:
    """``max``, ``if``, ``clamp``, ``abs`` and a guard that reads pos and vel."""
    st = state(tmp_path, BRANCHES)
    assert_matches_fd(st, seed=3, dx=0.05)


WHOLE = """gmap 2
use "std/mass_spring"
param c = 3.0
scene s {{
    mesh grid(2, 2)
    init {{ rest_state; edge_springs }}
    step {{ {step}; integrate implicit_euler }}
}}
"""


def test_whole_assignments(tmp_path: Path) -> None:
    st = state(tmp_path, WHOLE.format(step="force = vec3(gx, gy, gz) * mass"))
    x, v = perturbed(st)
    jac = derived_jacobian(st)(x, v)
    assert jac.dfdx.nnz == 0 and jac.dfdv.nnz == 0
    st = state(tmp_path, WHOLE.format(step="force = -c * pos"))
    jac = derived_jacobian(st)(x, v)
    np.testing.assert_array_equal(jac.dfdx.toarray(), -3.0 * np.eye(x.size))
    assert jac.dfdv.nnz == 0


def test_a_later_assignment_replaces_the_earlier_forces(tmp_path: Path) -> None:
    """``force = -c * pos`` after the springs overwrites their forces: only -c I is left
    (the springs' blocks are dropped)."""
    st = state(tmp_path, WHOLE.format(step="spring; force = -c * pos + vel"))
    x, v = perturbed(st)
    jac = derived_jacobian(st)(x, v)
    np.testing.assert_array_equal(jac.dfdx.toarray(), -3.0 * np.eye(x.size))
    np.testing.assert_array_equal(jac.dfdv.toarray(), np.eye(x.size))
    assert_matches_fd(st)


def test_pattern_is_rebuilt_after_a_topological_change(tmp_path: Path) -> None:
    text = GRID.format(lib="face_springs", extra=FACE_REST + '\nuse "std/topology2d"',
                       init="face_rest", rules="face_spring")
    st = state(tmp_path, text, overrides={"kd": 0.4})
    x, v = perturbed(st)
    prov = derived_jacobian(st)
    before = prov(x, v)
    prov(x + 0.01, v)
    assert prov.builds == 2  # dfdx and dfdv, once
    rule = st.setup.symbols.rules["unsew_faces"]
    rep = bridge.apply_topological(st.gmap, rule, st.setup.symbols, "all", None, st.params)
    assert rep.applied > 0
    n = st.gmap.count_cells("vertex")
    assert n > x.shape[0]  # the faces came apart: vertices split
    x2, v2 = perturbed(st, seed=1)
    after = prov(x2, v2)
    assert prov.builds == 4  # rebuilt after the rewrite
    assert after.dfdx.shape == (3 * n, 3 * n) and after.dfdx.nnz != before.dfdx.nnz
    for wrt, matrix in (("pos", after.dfdx), ("vel", after.dfdv)):
        fd = finite_differences(prov, x2, v2, wrt)
        assert np.abs(matrix.toarray() - fd).max() <= RTOL * np.abs(fd).max()


def test_both_back_ends_give_the_same_jacobian(tmp_path: Path) -> None:
    text = GRID.format(lib="provot", extra="", init="edge_springs",
                       rules="spring; shear; bend; viscosity")
    got = []
    for backend in ("numba", "numpy"):
        st = state(tmp_path, text, backend, overrides={"kd": 0.3, "cv": 0.1})
        x, v = perturbed(st)
        got.append(derived_jacobian(st)(x, v))
    a, b = got
    np.testing.assert_allclose(a.force, b.force, rtol=1e-12, atol=1e-12)
    for m, n in ((a.dfdx, b.dfdx), (a.dfdv, b.dfdv)):
        np.testing.assert_array_equal(m.indptr, n.indptr)
        np.testing.assert_array_equal(m.indices, n.indices)
        np.testing.assert_allclose(m.data, n.data, rtol=1e-12, atol=1e-12)


CHAINS = """embedding st : float on edge new default
embedding strain : float on edge new default
embedding F : mat3 on edge new default
attribute stretch(e: edge) {
    e.st = norm(e.a0.pos - e.pos)
    e.F = outer(e.a0.pos - e.pos, e.a0.vel - e.vel) + I3
}
attribute shown(e: edge) when e.st > 0.1 {
    e.strain = e.st - 1
    e.force += 0.5 * e.strain * (e.a0.pos - e.pos)
}
attribute pull(e: edge) {
    e.force += e.st * mul(e.F, e.a0.pos - e.pos)
    e.a0.force -= 2 * e.st * (e.a0.pos - e.pos)
}
attribute halve(v: vertex) { v.force += -0.5 * v.force + 0.1 * norm(v.force) * v.vel }
"""


def test_values_passed_between_force_items(tmp_path: Path) -> None:
    """A float and a mat3 computed by one force item from pos and vel and read by the next,
    and a force item that reads the force the earlier ones wrote."""
    for step in ("force = -c * pos; stretch; shown; pull; halve",
                 "stretch; pull; halve; force = -c * pos + norm(vel) * vel; halve"):
        text = WHOLE.format(step=step)  # the second: '=' drops what came before it
        st = state(tmp_path, text.replace("scene s", CHAINS + "scene s"))
        prov = derived_jacobian(st)
        assert prov.chained
        # strain, which no later item reads, has no kernels (its guarded '=' is no matter)
        assert not any(t == "strain" for p in prov.parts for t, _ in p.programs)
        assert_matches_fd(st, dx=0.05)


# ------------------------------------------------------------------------- the check


BAD = """gmap 3
use "std/mass_spring"
attribute twist(t: volume) {
    let m = outer(t.a0.pos - t.pos, t.a0.pos - t.pos)
    t.force += mul(eigh(m), vec3(1, 0, 0))
}
scene s {
    mesh box(1, 1, 1, kind="tet")
    init { rest_state }
    step { force = vec3(gx, gy, gz) * mass; twist; integrate INTEGRATOR }
}
"""


def test_a_builtin_without_derivative_is_a_check_error(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    """Every built-in has a derivative today (eigh's too, through its unrolled Jacobi
    sweeps): one without is simulated."""
    monkeypatch.setattr(check_jacobian, "no_derivative", lambda: frozenset({"eigh"}))
    found = [d for d in check_text(BAD.replace("INTEGRATOR", "implicit_euler"), "bad.rules")
             if d.severity == "error"]
    assert [d.code for d in found] == ["E-no-derivative"]
    d = found[0]
    assert (d.line, d.col) == (5, 20)
    text = d.format()
    assert text.startswith("bad.rules:5:20: error: eigh() has no derivative, and 'integrate "
                           "implicit_euler' needs the Jacobian of the force of twist")
    assert "^^^^^^^" in text and "hint: integrate with an explicit integrator" in text


def test_a_reduction_of_pos_is_a_check_error() -> None:
    text = BAD.replace("mul(eigh(m), vec3(1, 0, 0))", "mean(t.<a0,a1,a2>.pos) - t.pos")
    found = [d for d in check_text(text.replace("INTEGRATOR", "implicit_euler"), "bad.rules")
             if d.severity == "error"]
    assert [(d.code, d.line, d.col) for d in found] == [("E-no-derivative", 5, 16)]
    assert found[0].message.startswith("mean() of pos over an orbit has no derivative")


def test_an_explicit_integrator_needs_no_derivative() -> None:
    found = check_text(BAD.replace("INTEGRATOR", "symplectic_euler"), "bad.rules")
    assert not [d for d in found if d.severity == "error"]


def test_the_checker_knows_the_jacobian_integrators() -> None:
    assert set(JACOBIAN_INTEGRATORS) == {n for n, i in INTEGRATORS.items() if i.needs_jacobian}


def test_differentiable_builtins() -> None:
    """A built-in without a numba expansion has no derivative (none today); every one made
    of elementary operations has one, the unrolled Jacobi sweeps of eigh included (probing
    them once inlined every tangent's text and ran out of memory), and polar and eigvalsh
    by their own tangent rules."""
    no_numba = {n for n, b in BUILTINS.items() if all(e is None for e in b.expand)}
    assert no_derivative() == no_numba
    for name in ("norm", "normalize", "inv", "det", "qr_rotation", "atan2", "clamp", "abs",
                 "mul", "cross", "sqrt", "exp", "log", "acos", "eigh", "eigvalsh", "polar"):
        assert differentiable(name), name


FEM_TET = """gmap 3
use "std/fem_tet"
scene s {{
    mesh box(1, 1, 1, kind="tet")
    init {{ rest_state; tet_rest }}
    step {{ force = vec3(gx, gy, gz) * mass; {rule}; integrate implicit_euler }}
}}
"""


@pytest.mark.parametrize("rule", [
    "tet_corotational", "tet_stvk", "tet_neohookean", "tet_corotational_polar"])
@pytest.mark.parametrize("dx", [0.0, 0.05], ids=["at-rest", "deformed"])
def test_the_std_tet_models_against_finite_differences(tmp_path: Path, rule: str,
                                                       dx: float) -> None:
    """The std/fem_tet models' stiffness, through qr_rotation, polar (its tangent rule, at
    rest on F = I where every singular value is repeated), Green strain and the neo-Hookean
    log term."""
    st = state(tmp_path, FEM_TET.format(rule=rule), overrides={"young": 1e3, "poisson": 0.3})
    x0 = np.array(st.gmap.values("pos"), dtype=np.float64)
    x = x0 + dx * np.random.default_rng(3).standard_normal(x0.shape)
    v = np.zeros_like(x)
    prov = derived_jacobian(st)
    jac = prov(x, v)
    assert np.isfinite(jac.dfdx.data).all()
    fd = finite_differences(prov, x, v, "pos")
    err = np.abs(jac.dfdx.toarray() - fd).max()
    assert err <= RTOL * np.abs(fd).max(), (err, np.abs(fd).max())
