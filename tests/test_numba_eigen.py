"""``eigvalsh``, ``eigh`` and ``polar`` on the numba back end (unrolled Jacobi sweeps,
:mod:`gmrules.rules.spectral`) against LAPACK through numpy, and against the numpy back end.

References are written here from the definitions: eigenvalues ascending from
``np.linalg.eigvalsh``; eigenvectors from ``np.linalg.eigh`` with each column's largest
component made positive; the polar rotation from the SVD, U diag(1, 1, sign) Vᵀ with
det = +1.  Tolerances (relative to the largest entry of m, ``s``):

- eigenvalues: 1e-14 s (measured: 3.0e-15 s, rules/spectral.py);
- eigenvectors of well separated eigenvalues (relative gap ≥ 1e-3): 1e-11 (the eigenvector
  condition number is s / gap); any eigenvectors: V diag(w) Vᵀ = m and Vᵀ V = I to 1e-14;
- polar: 1e-14 for rotations and stretched rotations, 1e-13 for reflections, 1e-12 for
  random F, for σ3 / σ1 = 1e-6 and for rank 2 (σ3 = 0: u3 = u1 × u2 never divides by σ3);
  1e-7 when σ2 and σ3 are both small (σ = 1, 1e-4, 5e-5: the rotation in the (u2, u3)
  plane is then known to ε σ1 / (σ2 + σ3) at best, and the mᵀm route squares that ratio);
  rank 1: R is a rotation taking b to a (1e-12).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from gmrules.engine.compile.threads import run_threads
from gmrules.engine.run import bridge
from gmrules.engine.run.scene import SceneSetup, setup_scene

N = 30 * 30  # vertices of grid(29, 29)

TEXT = """gmap 2
embedding pos : vec3 on vertex
embedding m : mat3 on vertex = 0
embedding w : vec3 on vertex = 0
embedding V : mat3 on vertex = 0
embedding R : mat3 on vertex = 0
attribute spectrum(v: vertex) { v.w = eigvalsh(v.m) }
attribute vectors(v: vertex) { v.V = eigh(v.m) }
attribute rotation(v: vertex) { v.R = polar(v.m) }
scene s { mesh grid(29, 29) }
"""

RULES = {"spectrum": "w", "vectors": "V", "rotation": "R"}


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> SceneSetup:
    path = tmp_path_factory.mktemp("eig") / "eig.rules"
    path.write_text(TEXT)
    return setup_scene(path)


@pytest.fixture(scope="module", autouse=True)
def serial() -> Iterator[None]:
    """Serial loops, as a run on a small mesh compiles them (several times faster)."""
    with run_threads(1):
        yield


@pytest.fixture(scope="module")
def kernels(setup: SceneSetup, serial: None) -> dict[tuple[str, str], bridge.ItemKernel]:
    out = {}
    for rule in RULES:
        low = bridge.lower_item(setup.symbols.attributes[rule], setup.symbols)
        for backend in ("numba", "numpy"):
            out[rule, backend] = bridge.compile_item(low, backend)
            assert out[rule, backend].backend == backend
    return out


def _run(setup: SceneSetup, kernels: dict, m: np.ndarray, backend: str
         ) -> dict[str, np.ndarray]:
    """eigvalsh, eigh, polar of each matrix of m (k ≤ N, 3, 3) on ``backend``."""
    full = np.tile(np.eye(3), (N, 1, 1))
    full[: len(m)] = m
    setup.gmap.set_values("m", full)
    for rule in RULES:
        kernels[rule, backend].run(setup.gmap, setup.params)
    return {e: np.asarray(setup.gmap.values(e))[: len(m)].copy() for e in RULES.values()}


def _signed(v: np.ndarray) -> np.ndarray:
    """Columns of v (k, 3, 3) with their largest-magnitude component positive."""
    k = np.argmax(np.abs(v), axis=1)
    big = np.take_along_axis(v, k[:, None, :], axis=1)
    return v * np.where(big < 0, -1.0, 1.0)


def _rotations(rng: np.random.Generator, k: int) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((k, 3, 3)))
    q *= np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1
    return q


def _with_spectrum(rng: np.random.Generator, w: np.ndarray) -> np.ndarray:
    q = _rotations(rng, len(w))
    return np.einsum("nij,nj,nkj->nik", q, w, q)


def _polar_ref(f: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(f)
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, 2] *= -1
    return u @ vt


def _symmetric_cases(rng: np.random.Generator) -> dict[str, np.ndarray]:
    a = rng.standard_normal((200, 3, 3))
    sym = (a + a.transpose(0, 2, 1)) / 2
    scale = 10.0 ** rng.uniform(-6, 6, 200)
    u = rng.standard_normal((40, 3))
    return {
        "random": sym,
        "scaled": sym * scale[:, None, None],
        "double": _with_spectrum(rng, np.repeat([[2.0, 2.0, -1.0]], 40, axis=0)),
        "close": _with_spectrum(rng, np.repeat([[1.0, 1.0 + 1e-9, 3.0]], 40, axis=0)),
        "triple": _with_spectrum(rng, np.repeat([[0.7, 0.7, 0.7]], 10, axis=0)),
        "rank1": np.einsum("ni,nj->nij", u, u),
        "special": np.stack([np.eye(3), np.zeros((3, 3)), np.diag([3.0, -1.0, 2.0]),
                             np.ones((3, 3)), np.diag([1e-300, 1.0, 1e300])]),
    }


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_eigenvalues_and_vectors(setup, kernels, backend: str) -> None:
    rng = np.random.default_rng(7)
    for name, m in _symmetric_cases(rng).items():
        got = _run(setup, kernels, m, backend)
        s = np.abs(m).max(axis=(1, 2))[:, None]
        want = np.linalg.eigvalsh(m)
        assert np.all(np.abs(got["w"] - want) <= 1e-14 * s), name
        v, w = got["V"], got["w"]
        ok = s[:, 0] < 1e200                       # the 1e±300 case: only its eigenvalues
        recon = np.einsum("nij,nj,nkj->nik", v, w, v)
        assert np.all(np.abs(recon - m)[ok] <= 1e-14 * s[ok, :, None]), name
        np.testing.assert_allclose(v.transpose(0, 2, 1) @ v, np.broadcast_to(np.eye(3), v.shape),
                                   rtol=0, atol=1e-14, err_msg=name)
        assert np.all(_signed(v) == v), name       # the sign convention, exactly
        gap = np.min(np.diff(want, axis=1), axis=1) / np.maximum(s[:, 0], 1e-300)
        far = (gap >= 1e-3) & ok
        want_v = _signed(np.linalg.eigh(m)[1])
        np.testing.assert_allclose(v[far], want_v[far], rtol=0, atol=1e-11, err_msg=name)


def test_eigh_reads_the_lower_triangle(setup, kernels) -> None:
    rng = np.random.default_rng(3)
    m = rng.standard_normal((50, 3, 3))
    lower = np.tril(m) + np.tril(m, -1).transpose(0, 2, 1)
    for backend in ("numba", "numpy"):
        got = _run(setup, kernels, m, backend)
        np.testing.assert_allclose(got["w"], np.linalg.eigvalsh(lower), rtol=0, atol=1e-13)


def _polar_cases(rng: np.random.Generator) -> dict[str, tuple[np.ndarray, float]]:
    f = rng.standard_normal((200, 3, 3))
    q = _rotations(rng, 60)
    sv = np.repeat([[3.0, 1.0, 1e-6]], 40, axis=0)
    near = np.einsum("nij,nj,nkj->nik", _rotations(rng, 40), sv, _rotations(rng, 40))
    refl = q[:40] @ np.diag([1.0, 1.0, -1.0]) @ np.diag([2.0, 1.5, 0.5])
    return {
        "random": (f, 1e-12),
        "rotations": (q, 1e-14),
        "reflected": (refl, 1e-13),
        "near_singular": (near, 1e-12),
        "rank2": (near * np.array([1.0, 1.0, 0.0]), 1e-12),
        "two_small": (np.einsum("nij,nj,nkj->nik", _rotations(rng, 40),
                                np.repeat([[1.0, 1e-4, 5e-5]], 40, axis=0),
                                _rotations(rng, 40)), 1e-7),
        "stretch": (q[:20] @ np.diag([1.1, 0.9, 0.95]), 1e-14),
        "identity": (np.eye(3)[None], 0.0),
        "zero": (np.zeros((1, 3, 3)), 0.0),
    }


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_polar(setup, kernels, backend: str) -> None:
    rng = np.random.default_rng(11)
    for name, (f, tol) in _polar_cases(rng).items():
        if name == "rank2":  # σ3 = 0: R is still unique (the sign makes det R = +1)
            f = f @ _rotations(rng, len(f))
        r = _run(setup, kernels, f, backend)["R"]
        np.testing.assert_allclose(r, _polar_ref(f), rtol=0, atol=tol, err_msg=name)
        assert np.allclose(np.linalg.det(r), 1.0, atol=1e-13), name


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_polar_of_rank_one(setup, kernels, backend: str) -> None:
    """F = a bᵀ: R is any rotation taking b/|b| to a/|a|; S = Rᵀ F is then symmetric."""
    rng = np.random.default_rng(5)
    a, b = rng.standard_normal((2, 40, 3))
    f = np.einsum("ni,nj->nij", a, b)
    r = _run(setup, kernels, f, backend)["R"]
    np.testing.assert_allclose(r.transpose(0, 2, 1) @ r, np.broadcast_to(np.eye(3), r.shape),
                               atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-13)
    bn = b / np.linalg.norm(b, axis=1, keepdims=True)
    an = a / np.linalg.norm(a, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", r, bn), an, atol=1e-12)


def test_back_ends_agree(setup, kernels) -> None:
    rng = np.random.default_rng(13)
    a = rng.standard_normal((300, 3, 3))
    sym = a + a.transpose(0, 2, 1)
    for m in (sym, a):
        num = _run(setup, kernels, m, "numba")
        ref = _run(setup, kernels, m, "numpy")
        np.testing.assert_allclose(num["w"], ref["w"], rtol=0, atol=1e-13)
        np.testing.assert_allclose(num["R"], ref["R"], rtol=0, atol=1e-11)
    w = np.linalg.eigvalsh(sym)
    far = np.min(np.diff(w, axis=1), axis=1) / np.abs(sym).max(axis=(1, 2)) >= 1e-3
    np.testing.assert_allclose(_run(setup, kernels, sym, "numba")["V"][far],
                               _run(setup, kernels, sym, "numpy")["V"][far], rtol=0, atol=1e-11)


def test_expansions_are_straight_line(kernels) -> None:
    """No loop inside the row: the spectral expansions add no ``for`` or ``while``."""
    for rule in RULES:
        src = kernels[rule, "numba"].impl.source or ""
        body = src.split("for i in prange", 1)[1]
        assert "while" not in body and body.count("for ") == 0, rule

