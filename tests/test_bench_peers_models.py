"""The whole-array numpy co-rotational step of ``benchmarks/hand_fem.py`` (the numpy peer
of ``benchmarks/bench_peers.py``), and the optional Warp and Taichi peers.

``corot_forces_numpy`` (Gram–Schmidt written out, one ``np.bincount``) is compared with
``fem_reference.tet_forces("corot_qr")`` (LAPACK's QR with its signs fixed, ``np.add.at``)
on a randomly deformed box of tets, generator's cell lists: 1e-12 of the largest force (the
same arithmetic in another order).  A rigid rotation of the rest shape gives forces below
1e-12 E h² (the rotation is factored out).  One ``corot_step_numpy`` step is compared with
symplectic Euler written here from its formula.  The Warp and Taichi peers (skipped when
not installed; slow: they compile) step a small cloth and beam like the numpy references,
to 1e-12 of the displacement.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from bench_modules import bench_module
from fem_reference import lame, tet_forces
from gmrules.engine.mesh.generators import box_cells

E, NU = 1.0e6, 0.3
SIZE = (0.6, 0.45, 0.3)
H = 0.15  # the box's hex edge (m)


@pytest.fixture(scope="module")
def box() -> tuple[np.ndarray, np.ndarray]:
    """Rest points (n, 3) m and positively oriented tets (T, 4) of a 4×3×2 box."""
    points, cells = box_cells(4, 3, 2, SIZE, "tet")
    return np.asarray(points, dtype=np.float64), np.asarray(cells["tetra"], dtype=np.int64)


def test_numpy_forces_match_the_qr_reference(box) -> None:
    hand = bench_module("hand_fem")
    rest, tets = box
    x = rest + np.random.default_rng(3).normal(scale=0.1 * H, size=rest.shape)
    dminv, vol = hand.rest_data(rest, tets)
    mu, lam = lame(E, NU)
    got = hand.corot_forces_numpy(x, tets, dminv, vol, mu, lam)
    want = tet_forces("corot_qr", rest, x, tets, E, NU)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_numpy_forces_vanish_under_a_rigid_rotation(box) -> None:
    hand = bench_module("hand_fem")
    rest, tets = box
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ \
        np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    x = rest @ rot.T + np.array([0.3, -0.2, 1.0])
    dminv, vol = hand.rest_data(rest, tets)
    f = hand.corot_forces_numpy(x, tets, dminv, vol, *lame(E, NU))
    assert np.abs(f).max() <= 1e-12 * E * H**2


def test_numpy_step_is_symplectic_euler(box) -> None:
    hand = bench_module("hand_fem")
    rest, tets = box
    rng = np.random.default_rng(5)
    x = rest + rng.normal(scale=0.05 * H, size=rest.shape)
    v = rng.normal(size=rest.shape)
    mass = rng.uniform(0.5, 2.0, size=rest.shape[0])
    fixed = rest[:, 0] < 1e-9
    gravity, dt = np.array([0.0, -9.81, 0.0]), 1e-4
    dminv, vol = hand.rest_data(rest, tets)
    # symplectic Euler from its formula: v' = v + dt (f(x) + m g) / m, x' = x + dt v'
    a = (tet_forces("corot_qr", rest, x, tets, E, NU) + mass[:, None] * gravity) / mass[:, None]
    v_want = np.where(fixed[:, None], v, v + dt * a)
    x_want = np.where(fixed[:, None], x, x + dt * v_want)
    pos, vel = x.copy(), v.copy()
    hand.corot_step_numpy(pos, vel, mass, fixed, tets, dminv, vol, *lame(E, NU), gravity, dt)
    np.testing.assert_allclose(vel, v_want, rtol=0, atol=1e-12 * np.abs(v_want).max())
    np.testing.assert_allclose(pos, x_want, rtol=0, atol=1e-12 * np.abs(x_want - x).max())


PEERS = [pytest.param(name, marks=pytest.mark.skipif(
    importlib.util.find_spec(package) is None, reason=f"{package} not installed"))
    for name, package in (("peers_warp", "warp"), ("peers_taichi", "taichi"))]


@pytest.mark.slow
@pytest.mark.parametrize("peer", PEERS)
def test_peer_cloth_and_beam_step_like_the_numpy_references(peer: str, box) -> None:
    mod = bench_module(peer)
    if hasattr(mod, "init"):
        mod.init(1)
    ref = bench_module("cloth_reference")
    h = 0.1
    grid = np.stack(np.meshgrid(np.arange(6) * h, np.arange(5) * h, indexing="ij"), -1)
    pos = np.concatenate([grid.reshape(-1, 2), np.zeros((30, 1))], axis=1)
    params = {"ks": 50.0, "k_shear": 10.0, "k_bend": 1.0, "kd": 0.002, "cv": 1e-4,
              "gx": 0.0, "gy": -9.81, "gz": 0.0}
    model = ref.build_model(pos, np.full(30, 1e-3), pos[:, 1] > 0.35, h, params)
    peer_cloth, numpy_cloth = mod.Cloth(model), ref.NumpyCloth(model)
    for _ in range(50):
        peer_cloth.step(1e-3)
        numpy_cloth.step(1e-3)
    disp = np.abs(model.x - pos).max()
    assert disp > 1e-4
    assert np.abs(peer_cloth.positions() - model.x).max() <= 1e-12 * disp

    hand = bench_module("hand_fem")
    rest, tets = box
    dminv, vol = hand.rest_data(rest, tets)
    mass, fixed = np.full(rest.shape[0], 0.5), rest[:, 0] < 1e-9
    gravity, dt, (mu, lam) = np.array([0.0, -9.81, 0.0]), 1e-4, lame(E, NU)
    beam = mod.Beam(rest, np.zeros_like(rest), mass, fixed, tets, dminv, vol, mu, lam,
                    gravity, dt)
    x, v = rest.copy(), np.zeros_like(rest)
    for _ in range(50):
        beam.step()
        hand.corot_step_numpy(x, v, mass, fixed, tets, dminv, vol, mu, lam, gravity, dt)
    disp = np.abs(x - rest).max()
    assert disp > 1e-5
    assert np.abs(beam.positions() - x).max() <= 1e-12 * disp
