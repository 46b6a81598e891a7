"""Checkpoints: exact round trip, atomic writes, resume bit-for-bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.errors import SceneError
from gmrules.engine.run import RunOptions, run_scene
from gmrules.engine.run.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from gmrules.engine.run.scene import setup_scene

CLOTH = """use "std/mass_spring"
param dt = 2e-3
scene cloth {
    mesh grid(4, 4, size=(1, 1))
    init { rest_state; edge_springs_constant }
    fix v.pos.y > 0.999
    step {
        force = vec3(gx, gy, gz) * mass
        spring
        integrate rk4
    }
    run 20 steps every 5 -> "out/cloth.pvd" write vel
}
"""


@pytest.fixture
def cloth(tmp_path: Path) -> Path:
    path = tmp_path / "cloth.rules"
    path.write_text(CLOTH)
    return path


def test_round_trip_is_exact(cloth: Path, tmp_path: Path) -> None:
    setup = setup_scene(cloth)
    g = setup.gmap
    g.set_values("vel", np.random.default_rng(1).standard_normal((g.count_cells("vertex"), 3)))
    path = save_checkpoint(tmp_path / "c.npz", Checkpoint(g, 7, 0.014, 2e-3, setup.params,
                                                          "cloth", "abc", {"x": [1.5]}))
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp left
    back = load_checkpoint(path)
    assert (back.step, back.t, back.dt, back.scene, back.state) == (7, 0.014, 2e-3, "cloth",
                                                                    {"x": [1.5]})
    assert back.params == setup.params
    assert np.array_equal(back.gmap.alphas, g.alphas) and back.gmap.is_valid()
    for name, emb in g.embeddings.items():
        other = back.gmap.embedding(name)
        assert (other.type, other.orbit) == (emb.type, emb.orbit)
        assert np.array_equal(other.values, g.values(name)), name


def test_not_a_checkpoint(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    np.savez(bad, x=np.zeros(2))
    with pytest.raises(SceneError, match="not a gmrules checkpoint"):
        load_checkpoint(bad)
    with pytest.raises(SceneError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.npz")


def test_resume_is_bit_for_bit(cloth: Path, tmp_path: Path) -> None:
    whole = run_scene(cloth, options=RunOptions(backend="numpy", out_dir=tmp_path / "a",
                                                checkpoint=tmp_path / "a.npz"))
    first = run_scene(cloth, options=RunOptions(steps=10, backend="numpy",
                                                out_dir=tmp_path / "b",
                                                checkpoint=tmp_path / "b.npz"))
    assert first.steps == 10 and load_checkpoint(tmp_path / "b.npz").step == 10
    second = run_scene(cloth, options=RunOptions(backend="numpy", out_dir=tmp_path / "b",
                                                 resume=tmp_path / "b.npz",
                                                 checkpoint=tmp_path / "b.npz"))
    assert (second.start_step, second.steps) == (10, 20)
    assert second.t == whole.t
    a, b = load_checkpoint(tmp_path / "a.npz"), load_checkpoint(tmp_path / "b.npz")
    for name in ("pos", "vel", "force"):
        assert np.array_equal(a.gmap.values(name), b.gmap.values(name)), name
    # the resumed run extended the same series: same frames, same index
    frames_a = sorted(p.name for p in (tmp_path / "a" / "out").iterdir())
    frames_b = sorted(p.name for p in (tmp_path / "b" / "out").iterdir())
    assert frames_a == frames_b and len(frames_a) == 5 + 1
    assert (tmp_path / "a" / "out" / "cloth.pvd").read_text() == \
        (tmp_path / "b" / "out" / "cloth.pvd").read_text()
