"""The Jacobians of ``polar`` and ``eigvalsh`` by their own tangent rules
(rules/spectral_tangents.py), std/fem_tet's polar co-rotational tets in implicit and static
solves, and the rotation chosen by ``param corot_polar``.

Tolerances.  Derived Jacobians against the finite-difference provider
(engine/run/fd_jacobian.py, central differences with h = ε^(1/3) (1 + max |x|) ≈ 1e-5 m):
1e-6 of the largest entry; the differences are good to about h² |f‴| / |f′| + ε |f| / h
(measured: 7e-10 to 5e-8 relative, the largest on inverted tets and eigvalsh, where
Richardson-extrapolated differences agree with the derived Jacobian to 1e-9: the provider's
own truncation).  The closed-form tangent is exact for the computed R, itself within 1e-13
of the SVD's (tests/test_numba_eigen.py).  Static answers: polar and QR co-rotational tets
are both linear elasticity to first order in the displacement gradient, so they differ from
each other and from tet_linear by O(|∇u|) relatively: at a tip sag of 5.6e-5 of the length,
tolerance 1e-3 (measured: 1.2e-5 against QR, 2.8e-5 against tet_linear).
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.compile.backend_derivative import DerivativeProgram
from gmrules.engine.compile.fused_step import FusedRun
from gmrules.engine.compile.threads import run_threads
from gmrules.engine.run import Runner, RunOptions, bridge
from gmrules.engine.run.derived_jacobian import derived_jacobian
from gmrules.engine.run.fd_jacobian import FDJacobian, vertex_pattern
from gmrules.engine.run.items import StepItems
from gmrules.engine.run.scene import setup_scene

RTOL = 1e-6


@pytest.fixture(scope="module", autouse=True)
def serial() -> Iterator[None]:
    """Serial loops, as a run on a small mesh compiles them (several times faster)."""
    with run_threads(1):
        yield


def _polar(f: np.ndarray) -> np.ndarray:
    """The rotation of f = R S by the SVD, det R = +1."""
    u, _, vt = np.linalg.svd(f)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    return u @ d @ vt


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def test_the_tangent_of_the_polar_factor() -> None:
    """dR = R [w]×, w = (tr(S) I - S)⁻¹ vee(Rᵀ dF - dFᵀ R), against central differences of
    the SVD's polar factor (h = 1e-6, good to about 1e-8 relative on these matrices), det F
    of both signs."""
    rng = np.random.default_rng(0)
    for k in range(200):
        f = np.eye(3) + 0.5 * rng.standard_normal((3, 3)) if k % 2 else \
            rng.standard_normal((3, 3))
        df = rng.standard_normal((3, 3))
        r = _polar(f)
        s = r.T @ f
        m = r.T @ df - df.T @ r
        w = np.linalg.solve(np.trace(s) * np.eye(3) - s, [m[2, 1], m[0, 2], m[1, 0]])
        h = 1e-6
        fd = (_polar(f + h * df) - _polar(f - h * df)) / (2 * h)
        assert np.abs(r @ _skew(w) - fd).max() <= 1e-6 * np.abs(fd).max()


SCENE = """gmap 3
use "std/fem_tet"
param young = 1e3, poisson = 0.3
{extra}
scene s {{
    mesh box(2, 1, 1, size=(0.2, 0.1, 0.1), kind="tet")
    init {{ rest_state; tet_rest }}
    step {{ force = vec3(gx, gy, gz) * mass; {rule}; integrate implicit_euler }}
}}
"""


SHEET = """gmap 2
use "std/fem_tri"
param young = 1e3, poisson = 0.3, thickness = 0.01
{extra}
scene s {{
    mesh grid(3, 2, size=(0.3, 0.2))
    init {{ rest_state; tri_rest }}
    step {{ force = vec3(gx, gy, gz) * mass; {rule}; integrate implicit_euler }}
}}
"""


def _state(tmp_path: Path, rule: str, extra: str = "", scene: str = SCENE, **params: float
           ) -> StepItems:
    path = tmp_path / "scene.rules"
    path.write_text(scene.format(rule=rule, extra=extra), encoding="utf-8")
    st = StepItems(setup_scene(path, overrides=params), RunOptions())
    for item in st.plan.init:
        st.run_kernel(item)
    return st


def _against_fd(st: StepItems, x: np.ndarray) -> float:
    """The largest entry error of the derived ∂f/∂x at x over the largest FD entry."""
    prov = derived_jacobian(st)
    v = np.zeros_like(x)
    kernels = [i.kernel.impl for i in st.plan.force_items]
    fd = FDJacobian(prov.force, vertex_pattern(st.gmap, kernels), reads_vel=False)(x, v)
    got = prov(x, v).dfdx.toarray()
    ref = fd.dfdx.toarray()
    assert np.isfinite(got).all() and np.abs(ref).max() > 0
    return float(np.abs(got - ref).max() / np.abs(ref).max())


STATES = {  # the box's rest points -> a state: F of each tet is about the matrix
    "stretched": np.diag([1.3, 1.0, 0.8]),
    "rotated": np.array([[0.36, -0.48, 0.8], [0.8, 0.6, 0.0], [-0.48, 0.64, 0.6]])
    @ np.diag([1.1, 0.9, 1.0]),
    "inverted": np.diag([1.3, 1.0, -0.6]),  # det F < 0: R = U diag(1, 1, -1) Vᵀ
}


@pytest.mark.parametrize("name", list(STATES))
def test_polar_corotational_against_the_fd_provider(tmp_path: Path, name: str) -> None:
    st = _state(tmp_path, "tet_corotational_polar")
    x0 = np.array(st.gmap.values("pos"), dtype=np.float64)
    x = x0 @ STATES[name].T + 0.005 * np.random.default_rng(1).standard_normal(x0.shape)
    assert _against_fd(st, x) <= RTOL


EIG = """attribute principal(t: volume) {
    let x0 = t.pos
    let F = mul(transpose(mat3(t.a0.pos - x0, t.a1.a0.pos - x0, t.a2.a1.a0.pos - x0)),
                t.dminv)
    let lam = eigvalsh(mul(transpose(F), F))
    t.a0.force += young * t.vol * (lam - vec3(1, 1, 1))
    t.force += young * t.vol * lam.z * vec3(lam.x, 1, lam.y)
}"""


def test_eigvalsh_against_the_fd_provider(tmp_path: Path) -> None:
    """Distinct eigenvalues of FᵀF (a stretched state): dλ_i = v_iᵀ dA v_i."""
    st = _state(tmp_path, "principal", EIG)
    x0 = np.array(st.gmap.values("pos"), dtype=np.float64)
    x = x0 @ STATES["stretched"].T + 0.005 * np.random.default_rng(2).standard_normal(x0.shape)
    assert _against_fd(st, x) <= RTOL


def _program(tmp_path: Path, rule: str) -> DerivativeProgram:
    path = tmp_path / "size.rules"
    path.write_text(SCENE.format(rule=rule, extra=""), encoding="utf-8")
    setup = setup_scene(path)
    low = bridge.lower_item(setup.symbols.attributes[rule], setup.symbols)
    return DerivativeProgram(low.ir, "pos")


def test_the_polar_derivative_kernel_is_small(tmp_path: Path) -> None:
    """Through the Jacobi sweeps the kernel had 5,261 lines (435 kB) and its compile did not
    finish in 10 minutes; with the tangent rule it has 2,063 lines (96 kB), 1.2 times the
    lines of the same rule with qr_rotation (1,725 before tet_corotational read
    corot_polar), whose compile takes seconds."""
    polar = _program(tmp_path, "tet_corotational_polar").source
    assert polar is not None
    assert polar.count("\n") <= 2200 and len(polar) <= 110_000


def test_the_polar_derivative_kernel_compiles_in_bounded_time(tmp_path: Path) -> None:
    """The first call compiles it (or loads it from the cache): well under the 10 minutes
    the differentiated sweeps ran (about 20 s cold on a loaded 2-core machine)."""
    st = _state(tmp_path, "tet_corotational_polar")
    prov = derived_jacobian(st)
    x = np.array(st.gmap.values("pos"), dtype=np.float64)
    prov(x, np.zeros_like(x))
    (prog,) = [p for part in prov.parts for p in part.programs.values() if p.source]
    assert 0 < prog.compile_s < 180


BEAM = """gmap 3
use "std/fem_tet"
param young = 1e5, poisson = 0.3, load = 1.0, dt = 0.01
attribute tip(v: vertex) when v.rest.x > 0.799 {{ v.force += vec3(0, -load, 0) }}
scene beam {{
    mesh box(4, 2, 2, size=(0.8, 0.2, 0.2), kind="tet")
    init {{ rest_state; tet_rest }}
    fix v.pos.x < 0.001
    step {{ force = vec3(0, 0, 0); {rule}; tip; integrate {integrator} }}
    run {steps} steps
}}
"""


def _run(tmp_path: Path, rule: str, integrator: str = "static(tol=1e-12)", steps: int = 1,
         **params: float) -> Runner:
    path = tmp_path / f"{rule}_{integrator[:6]}.rules"
    path.write_text(BEAM.format(rule=rule, integrator=integrator, steps=steps),
                    encoding="utf-8")
    runner = Runner(setup_scene(path, overrides=params), RunOptions())
    runner.run()
    return runner


def _displacement(runner: Runner) -> np.ndarray:
    return np.asarray(runner.gmap.values("pos")) - np.asarray(runner.gmap.values("rest"))


def test_newton_converges_quadratically_on_a_bent_polar_cantilever(tmp_path: Path) -> None:
    """A tip load of 9 N bends the beam by 5.6 % of its length (constant-strain tets are stiff):
    the residuals fall quadratically once Newton is close (read from 0.1 of the first
    residual down to 1e-13: the full first step, which the natural monotonicity test
    accepts, raises the residual ten times), so the derived Jacobian is the force's."""
    polar = _run(tmp_path, "tet_corotational_polar", "static(tol=1e-11)")
    assert -_displacement(polar)[:, 1].min() > 0.04
    r = np.array(polar.jacobian_step.totals.last_residuals)
    r = r / r[0]
    assert r[-1] <= 1e-10, r
    pairs = [(a, b) for a, b in itertools.pairwise(r) if a < 0.1 and b > 1e-13]
    assert len(pairs) >= 2, r
    assert all(math.log(b) / math.log(a) >= 1.8 for a, b in pairs[-2:]), r


def test_a_small_load_gives_the_linear_answer(tmp_path: Path) -> None:
    """A tip load of 9 mN (sag 5.6e-5 of the length): the polar co-rotational static answer
    is the QR one's and tet_linear's within 1e-3 (both differ from linear by O(|∇u|))."""
    polar = _run(tmp_path, "tet_corotational_polar", load=1e-3)
    r = polar.jacobian_step.totals.last_residuals
    assert r[-1] <= 1e-8 * r[0], r  # round-off: about 7e-12 N of the 3e-3 N load
    u = _displacement(polar)
    assert 4e-5 < -u[:, 1].min() / 0.8 < 8e-5
    for other in ("tet_corotational", "tet_linear"):
        w = _displacement(_run(tmp_path, other, load=1e-3))
        assert np.linalg.norm(u - w) <= 1e-3 * np.linalg.norm(w), other


def test_implicit_euler_steps_of_the_polar_cantilever(tmp_path: Path) -> None:
    """Three implicit steps converge, and follow the QR beam's within 1e-3 (small load)."""
    polar = _run(tmp_path, "tet_corotational_polar", "implicit_euler(tol=1e-10)", 3,
                 load=1e-3)
    qr = _run(tmp_path, "tet_corotational", "implicit_euler(tol=1e-10)", 3, load=1e-3)
    assert polar.report.solver["iterations"] >= 3
    u, w = _displacement(polar), _displacement(qr)
    assert np.linalg.norm(u) > 0
    assert np.linalg.norm(u - w) <= 1e-3 * np.linalg.norm(w)


# ---------------------------------------------------------------- param corot_polar


def _forces(tmp_path: Path, rule: str, f: np.ndarray, backend: str, **params: float
            ) -> np.ndarray:
    path = tmp_path / "forces.rules"
    tri = rule.startswith("tri")
    path.write_text((SHEET if tri else SCENE).format(rule=rule, extra=""), encoding="utf-8")
    setup = setup_scene(path, overrides=params)
    for name in ("rest_state", "tri_rest" if tri else "tet_rest", rule):
        if name == rule:
            x = np.asarray(setup.gmap.values("pos"))
            setup.gmap.set_values("pos", x @ f.T)
        low = bridge.lower_item(setup.symbols.attributes[name], setup.symbols)
        bridge.compile_item(low, backend).run(setup.gmap, setup.params)
    return np.asarray(setup.gmap.values("force"))


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("kind", ["tet", "tri"])
def test_corot_polar_picks_the_rotation(tmp_path: Path, kind: str, backend: str) -> None:
    """On a sheared box or sheet (F = I + 0.4 e_x e_yᵀ, where QR and polar rotations differ)
    the forces of tet_corotational (tri_corotational) are tet_corotational_polar's with
    corot_polar = 1 and differ from them with the default 0 (then, as before, the QR
    rotation's: checked against the reference implementation in tests/test_std_fem_tet.py
    and test_std_fem_tri.py)."""
    shear = np.eye(3)
    shear[0, 1] = 0.4
    qr = _forces(tmp_path, f"{kind}_corotational", shear, backend)
    switched = _forces(tmp_path, f"{kind}_corotational", shear, backend, corot_polar=1)
    polar = _forces(tmp_path, f"{kind}_corotational_polar", shear, backend)
    scale = np.abs(polar).max()
    np.testing.assert_allclose(switched, polar, rtol=0, atol=1e-12 * scale)
    assert np.abs(qr - polar).max() > 0.01 * scale


def test_corot_polar_jacobian(tmp_path: Path) -> None:
    """The Jacobian of tet_corotational with corot_polar = 1 (its numba kernel runs the
    polar branch only) against the FD provider."""
    st = _state(tmp_path, "tet_corotational", corot_polar=1)
    x0 = np.array(st.gmap.values("pos"), dtype=np.float64)
    x = x0 @ STATES["rotated"].T + 0.005 * np.random.default_rng(4).standard_normal(x0.shape)
    assert _against_fd(st, x) <= RTOL


@pytest.mark.parametrize("rule", ["tri_corotational_polar", "tri_corotational"])
def test_polar_membranes_against_the_fd_provider(tmp_path: Path, rule: str) -> None:
    """std/fem_tri's polar membrane (and tri_corotational with corot_polar = 1), the sheet
    rotated, stretched and moved out of its plane."""
    st = _state(tmp_path, rule, scene=SHEET, corot_polar=1)
    x0 = np.array(st.gmap.values("pos"), dtype=np.float64)
    f = STATES["rotated"] @ np.diag([1.2, 0.9, 1.0])
    x = x0 @ f.T + 0.01 * np.random.default_rng(5).standard_normal(x0.shape)
    assert _against_fd(st, x) <= RTOL


UNIFORM = """gmap 2
use "std/mass_spring"
param c = 1.0
attribute pick(v: vertex) {
    let active = c > 0.5
    let inner = if(c > 1.5, 3 * v.pos, 2 * v.pos)
    v.force += if(active, inner * v.pos.x, vec3(1, 2, 3))
}
scene s {
    mesh grid(2, 1)
    init { rest_state }
    step { force = vec3(0, 0, 0); pick; integrate implicit_euler }
}
"""


@pytest.mark.parametrize(("c", "factor"), [(0.0, 0.0), (1.0, 2.0), (2.0, 3.0)])
def test_an_if_on_parameters_is_a_branch(tmp_path: Path, c: float, factor: float) -> None:
    """``if`` on a parameter (directly or through a let, nested): the numba kernel and its
    derivative kernel hold an ``if``/``else`` statement; the force is k x x_x with
    k = factor (0: the constant branch, no tangent), its Jacobian
    ∂(k x x_x)/∂x = k (x_x I + x e_xᵀ), and the numpy back end agrees."""
    path = tmp_path / "pick.rules"
    path.write_text(UNIFORM, encoding="utf-8")
    setup = setup_scene(path, overrides={"c": c})
    low = bridge.lower_item(setup.symbols.attributes["pick"], setup.symbols)
    prog = DerivativeProgram(low.ir, "pos")
    assert prog.source is not None
    assert len(re.findall(r"^ +if t[0-9]+:$", prog.source, flags=re.MULTILINE)) == 2
    forces = []
    for backend in ("numba", "numpy"):
        setup.gmap.set_values("force", np.zeros_like(np.asarray(setup.gmap.values("pos"))))
        bridge.compile_item(low, backend).run(setup.gmap, setup.params)
        forces.append(np.asarray(setup.gmap.values("force")))
    x = np.asarray(setup.gmap.values("pos"))
    want = factor * x * x[:, :1] if factor else np.tile([1.0, 2.0, 3.0], (len(x), 1))
    np.testing.assert_allclose(forces[0], want, rtol=1e-15)
    np.testing.assert_array_equal(forces[0], forces[1])
    st = _state(tmp_path, "pick", scene=UNIFORM.replace("{", "{{").replace("}", "}}"), c=c)
    x = x + 0.1 * np.random.default_rng(6).standard_normal(x.shape)
    jac = derived_jacobian(st)(x, np.zeros_like(x)).dfdx.toarray()
    for i in range(len(x)):
        block = jac[3 * i:3 * i + 3, 3 * i:3 * i + 3]
        ref = factor * (x[i, 0] * np.eye(3) + np.outer(x[i], [1.0, 0, 0]))
        np.testing.assert_allclose(block, ref, rtol=1e-14, atol=1e-14)


FUSED = """gmap 3
use "std/fem_tet"
param young = 1e4, poisson = 0.3, dt = 1e-4
scene beam {
    mesh box(4, 2, 2, size=(0.8, 0.2, 0.2), kind="tet")
    init { rest_state; tet_rest }
    fix v.pos.x < 0.001
    step { force = vec3(gx, gy, gz) * mass; tet_corotational; integrate symplectic_euler }
}
"""


@pytest.mark.parametrize("corot_polar", [0.0, 1.0])
def test_a_fused_step_with_the_branch_equals_the_unfused_run(tmp_path: Path,
                                                            corot_polar: float) -> None:
    """120 steps of tet_corotational fused (one generated function holding the if/else of
    corot_polar) and one by one: bit for bit the same positions."""
    path = tmp_path / "fused.rules"
    path.write_text(FUSED, encoding="utf-8")
    runs = []
    for fuse in (True, False):
        runner = Runner(setup_scene(path, overrides={"corot_polar": corot_polar}),
                        RunOptions(steps=120, fuse=fuse))
        runner.run()
        runs.append(np.asarray(runner.gmap.values("pos")))
        fused = sum(s.program.calls for s in runner.fusion.segments or ()
                    if isinstance(s, FusedRun))
        assert fused >= 118 if fuse else fused == 0
    assert np.abs(runs[0] - np.asarray(runner.gmap.values("rest"))).max() > 1e-4
    np.testing.assert_array_equal(runs[0], runs[1])
