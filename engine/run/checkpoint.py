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
``os.replace``, so a crash leaves the previous checkpoint intact.  Floats round-trip
exactly (binary arrays; JSON floats are written with ``repr`` precision), which is what makes
a resumed run bit-for-bit equal to an uninterrupted one.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from gmrules.engine.errors import SceneError
from gmrules.engine.gmap import GMap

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


def save_checkpoint(path: str | os.PathLike, ckpt: Checkpoint) -> str:
    """Write a checkpoint atomically; returns the path written.

    Raises:
        OSError: if the folder cannot be written.
    """
    path = os.fspath(path)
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
            "params": {k: float(v) for k, v in ckpt.params.items()}, "embeddings": embs,
            "dim": g.dim, "topology_version": g.version, "state": ckpt.state}
    arrays["meta"] = np.array(json.dumps(meta))
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".ckpt.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        SceneError: a file that is not a gmrules checkpoint (or of another format).
        OSError: a missing or unreadable file.
    """
    path = os.fspath(path)
    if not Path(path).exists():
        raise SceneError(f"no checkpoint at {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            alphas, alive = data["alphas"], data["alive"]
            values = {k[4:]: data[k] for k in data.files if k.startswith("emb.")}
    except (ValueError, KeyError, OSError) as exc:
        raise SceneError(f"{path} is not a gmrules checkpoint ({exc})") from None
    if meta.get("format") != FORMAT:
        raise SceneError(f"{path}: checkpoint format {meta.get('format')} is not {FORMAT}")
    g = GMap.from_alphas(alphas, alive)
    for name, info in meta["embeddings"].items():
        g.add_embedding(name, info["type"], tuple(info["orbit"]), info["default"],
                        values[name])
    g.version = int(meta["topology_version"])
    for name in g.embeddings:  # re-align labels with the restored version number
        emb = g.embeddings[name]
        index = g.cell_index(emb.orbit)
        emb.labels, emb.version = index.labels, index.version
    return Checkpoint(g, int(meta["step"]), float(meta["t"]), float(meta["dt"]),
                      dict(meta["params"]), str(meta["scene"]), str(meta["source_hash"]),
                      dict(meta["state"]))
