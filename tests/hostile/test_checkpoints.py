"""Corrupt and hand-edited checkpoints: every one is ``gmrules: error: checkpoint P: ...``
and exit 1, never a traceback, a KeyError or a crash in the cell index."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from gmrules.engine.errors import CheckpointError
from gmrules.engine.run import RunOptions, run_scene
from gmrules.engine.run.checkpoint import load_checkpoint


@pytest.fixture
def good(scene, tmp_path: Path) -> Path:
    """A checkpoint of the oscillator after 10 steps."""
    path = tmp_path / "good.npz"
    run_scene(scene(), options=RunOptions(backend="numpy", steps=10, checkpoint=path))
    return path


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def _save(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    np.savez(path, **arrays)
    return path


def _edit_meta(edit: Callable[[dict], object]) -> Callable[[dict[str, np.ndarray]], None]:
    def apply(arrays: dict[str, np.ndarray]) -> None:
        meta = json.loads(str(arrays["meta"]))
        edit(meta)
        arrays["meta"] = np.array(json.dumps(meta))
    return apply


def _set(arrays: dict[str, np.ndarray], key: str, value: np.ndarray) -> None:
    arrays[key] = value


EDITS: dict[str, Callable[[dict[str, np.ndarray]], None]] = {
    "alpha out of range": lambda a: a["alphas"].__setitem__((0, 0), 10**6),
    "alpha negative": lambda a: a["alphas"].__setitem__((1, 1), -5),
    "alpha not an involution": lambda a: a["alphas"].__setitem__((0, 0), 2),
    "alphas float": lambda a: _set(a, "alphas", a["alphas"].astype(np.float64)),
    "alphas 1-D": lambda a: _set(a, "alphas", a["alphas"].ravel()),
    "alphas extra row": lambda a: _set(a, "alphas", np.vstack([a["alphas"]] * 2)),
    "alive too short": lambda a: _set(a, "alive", a["alive"][:-1]),
    "alive as int": lambda a: _set(a, "alive", a["alive"].astype(np.int8) * 3),
    "alive all dead but a few": lambda a: a["alive"].__setitem__(0, False),
    "no alphas": lambda a: a.pop("alphas"),
    "no meta": lambda a: a.pop("meta"),
    "no embedding array": lambda a: a.pop("emb.vel"),
    "extra embedding array": lambda a: _set(a, "emb.ghost", np.zeros(2)),
    "NaN position": lambda a: a["emb.pos"].__setitem__((0, 0), np.nan),
    "Inf velocity": lambda a: a["emb.vel"].__setitem__((1, 2), np.inf),
    "wrong number of cells": lambda a: _set(a, "emb.pos", np.zeros((7, 3))),
    "wrong item shape": lambda a: _set(a, "emb.vel", np.zeros((2, 2))),
    "wrong dtype": lambda a: _set(a, "emb.mass", a["emb.mass"].astype(np.float32)),
    "meta not JSON": lambda a: _set(a, "meta", np.array("{not json")),
    "meta a list": lambda a: _set(a, "meta", np.array("[1, 2]")),
    "meta numeric": lambda a: _set(a, "meta", np.arange(3)),
    "dt negative": _edit_meta(lambda m: m.update(dt=-1e-3)),
    "dt NaN": _edit_meta(lambda m: m.update(dt=float("nan"))),
    "dt a string": _edit_meta(lambda m: m.update(dt="2e-3")),
    "step negative": _edit_meta(lambda m: m.update(step=-3)),
    "step float": _edit_meta(lambda m: m.update(step=2.5)),
    "t infinite": _edit_meta(lambda m: m.update(t=float("inf"))),
    "dim 7": _edit_meta(lambda m: m.update(dim=7)),
    "dim 2 for a 1-map": _edit_meta(lambda m: m.update(dim=2)),
    "format 2": _edit_meta(lambda m: m.update(format=2)),
    "param a string": _edit_meta(lambda m: m["params"].update(k="stiff")),
    "unknown type": _edit_meta(lambda m: m["embeddings"]["vel"].update(type="quat")),
    "orbit out of range": _edit_meta(lambda m: m["embeddings"]["vel"].update(orbit=[5])),
    "orbit repeated": _edit_meta(lambda m: m["embeddings"]["vel"].update(orbit=[1, 1])),
    "default wrong shape": _edit_meta(lambda m: m["embeddings"]["vel"].update(default=[1])),
    "no embedding info": _edit_meta(lambda m: m["embeddings"]["vel"].pop("orbit")),
    "energy garbled": _edit_meta(lambda m: m["state"].update(energy={"window": "x"})),
    "output garbled": _edit_meta(lambda m: m["state"].update(output={"frames": "many"})),
    "series garbled": _edit_meta(lambda m: m["state"]["output"].update(series={"a": 1})),
    **{f"no {key}": _edit_meta(lambda m, key=key: m.pop(key))
       for key in ("scene", "source_hash", "step", "t", "dt", "params", "embeddings", "dim",
                   "topology_version", "state")},
}


@pytest.mark.parametrize("edit", EDITS, ids=list(EDITS))
def test_edited_checkpoints_are_refused(good: Path, tmp_path: Path, edit: str) -> None:
    arrays = _arrays(good)
    EDITS[edit](arrays)
    bad = _save(tmp_path / "bad.npz", arrays)
    with pytest.raises(CheckpointError) as info:
        load_checkpoint(bad)
    assert str(info.value).startswith(f"checkpoint {bad}: ")
    assert info.value.path == str(bad)


def test_a_zero_time_step_is_refused_for_a_scene_that_integrates(good: Path, scene,
                                                                   tmp_path: Path) -> None:
    """dt = 0 is a valid checkpoint of a scene without an integrator (a rewrite-only scene
    runs at dt = 0), but resuming an integrating scene from it is an error."""
    arrays = _arrays(good)
    _edit_meta(lambda m: m.update(dt=0.0))(arrays)
    bad = _save(tmp_path / "bad.npz", arrays)
    assert load_checkpoint(bad).dt == 0.0
    with pytest.raises(CheckpointError, match=r"dt = 0\.0 s is not > 0, and the scene "
                                              "integrates") as info:
        run_scene(scene(), options=RunOptions(backend="numpy", steps=20, resume=bad))
    assert info.value.path == str(bad)


def _damaged(good: Path) -> dict[str, bytes]:
    raw = good.read_bytes()
    cases = {"empty": b"", "one byte": raw[:1], "text": b"hello, world\n" * 10,
             "a .npy": _npy(), "pickle": b"\x80\x04\x95" + raw[3:40]}
    for frac in (0.1, 0.5, 0.9, 0.99):
        cases[f"truncated at {frac}"] = raw[:int(len(raw) * frac)]
    for frac in (0.05, 0.3, 0.6, 0.97):  # one flipped bit: the zip CRC or headers catch it
        i = int(len(raw) * frac)
        cases[f"bit flipped at {frac}"] = raw[:i] + bytes([raw[i] ^ 0x10]) + raw[i + 1:]
    return cases


def _npy() -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.zeros(3))
    return buf.getvalue()


def test_damaged_checkpoints_are_refused(good: Path, tmp_path: Path) -> None:
    for name, data in _damaged(good).items():
        bad = tmp_path / "bad.npz"
        bad.write_bytes(data)
        try:
            load_checkpoint(bad)
        except CheckpointError as exc:
            assert str(exc).startswith(f"checkpoint {bad}: "), name
        else:  # a flip in a value may leave a valid checkpoint: then it must load whole
            assert name.startswith("bit flipped"), name


def test_a_checkpoint_with_bad_alphas_is_an_error_at_the_cli(good: Path, scene, cli,
                                                              tmp_path: Path) -> None:
    arrays = _arrays(good)
    arrays["alphas"][0, 0] = 10**6  # used to crash compute_cell_index (exit 139)
    bad = _save(tmp_path / "edited.npz", arrays)
    code, _, err = cli("run", scene(), "--resume", bad)
    assert code == 1
    assert err.startswith(f"gmrules: error: checkpoint {bad}: alphas point outside the map")
    code, _, err = cli("run", scene(), "--resume", tmp_path)
    assert code == 1 and f"checkpoint {tmp_path}: is a folder" in err


def test_a_zip_that_is_not_a_checkpoint(tmp_path: Path) -> None:
    bad = tmp_path / "other.npz"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("meta.npy", b"garbage")
    with pytest.raises(CheckpointError, match="not a gmrules checkpoint"):
        load_checkpoint(bad)


def test_an_unknown_compression_method_is_a_damaged_checkpoint(good: Path, tmp_path: Path
                                                               ) -> None:
    """zipfile raises NotImplementedError for a compression method it does not know (a
    damaged header field): a clear error, not a traceback."""
    data = bytearray(good.read_bytes())
    for sig, field in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):
        at = data.find(sig)
        while at >= 0:
            data[at + field:at + field + 2] = (99).to_bytes(2, "little")
            at = data.find(sig, at + 4)
    bad = tmp_path / "method.npz"
    bad.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="damaged"):
        load_checkpoint(bad)
