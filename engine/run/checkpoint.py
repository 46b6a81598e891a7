"""Checkpoints: the complete state of a run in one ``.npz`` file, written atomically.

Layout (numpy ``.npz``, no pickles):

- ``alphas`` int32 (n+1, size) and ``alive`` bool (size,): the G-map;
- ``emb.<name>``: the values of each embedding, aligned with its cell ids (cells are numbered
  by smallest dart, so the ids are the same after loading);
- ``meta``: a JSON string with ``format`` (1), ``scene``, ``source_hash``, ``step`` (steps
  done), ``t`` (s), ``dt`` (s), ``params``, ``embeddings`` (name -> type, orbit, default),
  ``topology_version`` and ``state`` (the runner's own state: energy history, frames written,
  random generator state if any).

The file is written to a temporary file in the same folder and moved into place with
``os.replace`` (:func:`~gmrules.engine.mesh.files.atomic_write`), so a crash leaves the
previous checkpoint intact; loading checks every field and array before any is used.  Floats
round-trip exactly (binary arrays; JSON floats are written with ``repr`` precision), which is
what makes a resumed run bit-for-bit equal to an uninterrupted one.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gmrules.engine.errors import CheckpointError
from gmrules.engine.gmap import GMap
from gmrules.engine.mesh.files import atomic_write, describe_os_error, no_nul
from gmrules.engine.run.checkpoint_check import (
    CheckpointDataError,
    check_alphas,
    check_energy_state,
    check_meta,
    check_output_state,
    check_values,
)

__all__ = ["FORMAT", "Checkpoint", "load_checkpoint", "save_checkpoint"]

FORMAT = 1
"""Version of the checkpoint layout."""


@dataclass
class Checkpoint:
    """A saved run.

    Attributes:
        gmap: the G-map with every embedding.
        step: number of steps done.
        t: simulated time, s.
        dt: time step, s.
        params: parameter values.
        scene: scene name.
        source_hash: hash of the program's sources when it was saved.
        state: the runner's extra state (JSON-compatible).
    """

    gmap: GMap
    step: int
    t: float
    dt: float
    params: dict[str, float]
    scene: str
    source_hash: str = ""
    state: dict[str, Any] = field(default_factory=dict)


def _param_json(value: Any) -> Any:
    """A parameter's value in the metadata: a number, or a list of a vec3's 3 numbers."""
    return [float(c) for c in value] if isinstance(value, tuple | list) else float(value)


def _param_of_json(value: Any) -> Any:
    return tuple(float(c) for c in value) if isinstance(value, list) else float(value)


def save_checkpoint(path: str | os.PathLike, ckpt: Checkpoint, overwrite: bool = False) -> str:
    """Write a checkpoint atomically; returns the path written.

    An existing file at ``path`` is replaced only if it is a checkpoint or another file
    gmrules wrote, or with ``overwrite``; never a folder or a device.

    Raises:
        OutputError: ``path`` is a folder, a device or a foreign file.
        CheckpointError: the file cannot be written (full disk, no permission).
    """
    path = no_nul(path, "checkpoint")
    g = ckpt.gmap
    arrays: dict[str, np.ndarray] = {"alphas": g.alphas.copy(), "alive": g.alive.copy()}
    embs: dict[str, Any] = {}
    for name in g.embeddings:
        emb = g.embedding(name)
        arrays[f"emb.{name}"] = emb.values
        embs[name] = {"type": emb.type, "orbit": list(emb.orbit),
                      "default": np.asarray(emb.default).tolist()}
    meta = {"format": FORMAT, "scene": ckpt.scene, "source_hash": ckpt.source_hash,
            "step": int(ckpt.step), "t": float(ckpt.t), "dt": float(ckpt.dt),
            "params": {k: _param_json(v) for k, v in ckpt.params.items()}, "embeddings": embs,
            "dim": g.dim, "topology_version": g.version, "state": ckpt.state}
    arrays["meta"] = np.array(json.dumps(meta))

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        atomic_write(path, write, "checkpoint", overwrite)
    except OSError as exc:
        exc.filename = exc.filename or path
        raise CheckpointError(path, "cannot write it: " + describe_os_error(
            exc, "choose another --checkpoint path")) from exc
    return path


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`, checking every field and
    array (:mod:`~gmrules.engine.run.checkpoint_check`) before it is used.

    Raises:
        CheckpointError: a missing, unreadable, corrupt or edited file, or another format.
    """
    path = no_nul(path, "checkpoint")
    if not Path(path).exists():
        raise CheckpointError(path, "no checkpoint there (no such file); check the path")
    if Path(path).is_dir():
        raise CheckpointError(path, "is a folder; give the checkpoint file (.npz)")
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise CheckpointDataError("not a gmrules checkpoint (a single array, not .npz)")
        with loaded as data:
            names = set(data.files)
            missing = sorted({"meta", "alphas", "alive"} - names)
            if missing:
                raise CheckpointDataError(f"not a gmrules checkpoint (no {', '.join(missing)})")
            meta = json.loads(str(data["meta"]))
            check_meta(meta, FORMAT)
            alphas, alive = data["alphas"], data["alive"]
            values = {k[4:]: data[k] for k in names if k.startswith("emb.")}
        return _build(meta, alphas, alive, values)
    except CheckpointDataError as exc:
        raise CheckpointError(path, str(exc)) from None
    except (OSError, EOFError, ValueError, TypeError, KeyError, zipfile.BadZipFile,
            zlib.error, NotImplementedError) as exc:  # NotImplementedError: a member's
        # compression method damaged into one zipfile does not know
        raise CheckpointError(path, f"not a gmrules checkpoint, or a damaged one "
                                    f"({type(exc).__name__}: {exc}); write it again with "
                                    "--checkpoint") from None


def _build(meta: dict[str, Any], alphas: np.ndarray, alive: np.ndarray,
           values: dict[str, np.ndarray]) -> Checkpoint:
    """The checkpoint of checked ``meta`` and the arrays, checked here before use."""
    check_alphas(alphas, alive, meta["dim"])
    embeddings = meta["embeddings"]
    if set(values) != set(embeddings):
        raise CheckpointDataError(f"its arrays ({', '.join(sorted(values))}) are not its "
                                f"embeddings ({', '.join(sorted(embeddings))})")
    state = meta["state"]
    check_output_state(state.get("output"))
    if "energy" in state:
        check_energy_state(state["energy"])
    g = GMap.from_alphas(alphas.astype(np.int32), alive)
    for name, info in embeddings.items():
        orbit = g.orbit_type(tuple(info["orbit"]))
        check_values(name, values[name], info["type"], g.cell_index(orbit).count)
        g.add_embedding(name, info["type"], orbit, info["default"], values[name])
    g.version = int(meta["topology_version"])
    for name in g.embeddings:  # re-align labels with the restored version number
        emb = g.embeddings[name]
        index = g.cell_index(emb.orbit)
        emb.labels, emb.version = index.labels, index.version
    return Checkpoint(g, meta["step"], float(meta["t"]), float(meta["dt"]),
                      {k: _param_of_json(v) for k, v in meta["params"].items()}, meta["scene"],
                      meta["source_hash"], dict(state))
