"""Checks of a loaded checkpoint, before any of it is used.

A checkpoint is user data: it may be truncated, bit-flipped or edited by hand.  Every field
of its metadata and every array is checked here (types, shapes, dtypes, ranges, the G-map
conditions of :func:`~gmrules.engine.gmap.validity.first_violation`, finite floats), so that
nothing later indexes out of bounds or reads a missing key.  Each check raises
:class:`CheckpointDataError` with what is wrong; the loader turns it into
:class:`~gmrules.engine.errors.CheckpointError`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gmrules.engine.gmap.embedding import TYPE_SHAPES
from gmrules.engine.gmap.validity import first_violation

__all__ = ["CheckpointDataError", "check_alphas", "check_energy_state", "check_meta",
           "check_output_state",
           "check_values"]

MAX_DIM = 3
"""The largest G-map dimension a checkpoint may hold."""


class CheckpointDataError(ValueError):
    """What is wrong with a checkpoint (the message, without the path)."""


def _need(ok: bool, problem: str) -> None:
    if not ok:
        raise CheckpointDataError(problem)


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def check_meta(meta: Any, fmt: int) -> None:
    """Check the metadata's keys and the type and range of each value (``fmt``: the
    checkpoint format this version reads)."""
    _need(isinstance(meta, dict), "its metadata is not a JSON object")
    _need(meta.get("format") == fmt,
          f"checkpoint format {meta.get('format')!r} is not {fmt} (written by another "
          "version of gmrules?)")
    fields = {"scene": str, "source_hash": str, "step": int, "t": float, "dt": float,
              "params": dict, "embeddings": dict, "dim": int, "topology_version": int,
              "state": dict}
    for key, kind in fields.items():
        _need(key in meta, f"its metadata has no '{key}'")
        value = meta[key]
        ok = {int: _is_int, float: _is_number}.get(kind, lambda v, k=kind: isinstance(v, k))
        _need(ok(value), f"metadata '{key}' is {value!r}, not a "
                         f"{'finite number' if kind is float else kind.__name__}")
    _need(meta["step"] >= 0, f"step {meta['step']} is negative")
    _need(meta["t"] >= 0, f"time t = {meta['t']!r} s is negative")
    # dt = 0 is what a scene without an integrator runs at; the runner refuses it for one
    # that integrates
    _need(meta["dt"] >= 0, f"time step dt = {meta['dt']!r} s is negative")
    _need(1 <= meta["dim"] <= MAX_DIM, f"dimension {meta['dim']} is not 1, 2 or 3")
    _need(meta["topology_version"] >= 0, "its topology version is negative")
    for name, value in meta["params"].items():
        vector = isinstance(value, list) and len(value) == 3 and all(map(_is_number, value))
        _need(_is_number(value) or vector,
              f"parameter {name} = {value!r} is not a finite number or vec3")
    for name, info in meta["embeddings"].items():
        _check_embedding_info(name, info, meta["dim"])


def _check_embedding_info(name: str, info: Any, dim: int) -> None:
    _need(isinstance(info, dict) and {"type", "orbit", "default"} <= set(info),
          f"embedding {name}: its metadata needs 'type', 'orbit' and 'default'")
    _need(info["type"] in TYPE_SHAPES,
          f"embedding {name}: type {info['type']!r} is not one of {', '.join(TYPE_SHAPES)}")
    orbit = info["orbit"]
    _need(isinstance(orbit, list) and all(_is_int(a) and 0 <= a <= dim for a in orbit)
          and len(set(orbit)) == len(orbit),
          f"embedding {name}: orbit {orbit!r} is not a list of distinct alphas 0..{dim}")
    shape = TYPE_SHAPES[info["type"]][1]
    try:
        default = np.asarray(info["default"], dtype=np.float64)
    except (TypeError, ValueError):
        raise CheckpointDataError(f"embedding {name}: default {info['default']!r} is not a "
                                "number or an array of numbers") from None
    _need(default.shape in ((), shape) and bool(np.isfinite(default).all()),
          f"embedding {name}: default {info['default']!r} does not fit {info['type']}")


def check_alphas(alphas: np.ndarray, alive: np.ndarray, dim: int) -> None:
    """Check the G-map arrays: ``alphas`` integer (dim+1, size) within [0, size),
    ``alive`` bool (size,), and the G-map conditions on the live darts."""
    _need(alphas.dtype.kind in "iu" and alphas.ndim == 2,
          f"'alphas' is {alphas.dtype} of shape {alphas.shape}, not a 2-D integer array")
    _need(alphas.shape[0] == dim + 1,
          f"'alphas' has {alphas.shape[0]} rows for a {dim}-G-map (needs {dim + 1})")
    size = alphas.shape[1]
    _need(alive.dtype == np.bool_ and alive.shape == (size,),
          f"'alive' is {alive.dtype} of shape {alive.shape}, not bool ({size},)")
    bad = np.flatnonzero(((alphas < 0) | (alphas >= size)).any(axis=0))
    _need(bad.size == 0, f"alphas point outside the map at darts {bad[:8].tolist()}")
    found = first_violation(alphas.astype(np.int64), alive, np.flatnonzero(alive))
    if found is not None:
        what, darts = found
        raise CheckpointDataError(f"invalid G-map: {what} at darts {darts[:8].tolist()}")


def check_values(name: str, values: np.ndarray, type_: str, cells: int) -> None:
    """Check one embedding's values: dtype and shape (cells, *item shape) of ``type_``,
    finite floats."""
    dtype, shape = TYPE_SHAPES[type_]
    _need(values.dtype == dtype and values.shape == (cells, *shape),
          f"embedding {name}: values are {values.dtype} {values.shape}, expected {dtype} "
          f"{(cells, *shape)} ({type_} on {cells} cells)")
    if dtype.kind == "f":
        bad = np.flatnonzero(~np.isfinite(values.reshape(cells, -1)).all(axis=1))
        _need(bad.size == 0, f"embedding {name}: NaN/Inf at cells {bad[:8].tolist()}")


def check_output_state(state: Any) -> None:
    """Check the output series part of the runner's state (None: the run had no output)."""
    if state is None:
        return
    _need(isinstance(state, dict), "state 'output' is not an object")
    _need(_is_int(state.get("frames")) and state["frames"] >= 0,
          "state 'output' has no count of frames")
    _need(_str_list(state.get("files")), "state 'output' has no list of files")
    last = state.get("last")
    _need(last is None or (isinstance(last, list) and len(last) == 2 and _is_number(last[0])
                           and isinstance(last[1], str)), "state 'output' 'last' is garbled")
    _need(state.get("path") is None or isinstance(state["path"], str),
          "state 'output' 'path' is not a path")
    series = state.get("series")
    if series is None:
        return
    _need(isinstance(series, dict) and _str_list(series.get("entries"))
          and _str_list(series.get("paths")) and isinstance(series.get("times"), list)
          and all(_is_number(t) for t in series["times"])
          and (series.get("body_end") is None
               or (_is_int(series["body_end"]) and series["body_end"] >= 0)),
          "state 'output' 'series' is garbled")


def _str_list(x: Any) -> bool:
    return isinstance(x, list) and all(isinstance(s, str) for s in x)


def check_energy_state(state: Mapping[str, Any]) -> None:
    """Check the divergence guard's state (see :class:`~gmrules.engine.run.guard.
    EnergyGuard`)."""
    _need(isinstance(state, dict), "state 'energy' is not an object")
    window = state.get("window")
    _need(isinstance(window, list) and all(_is_number(k) and k >= 0 for k in window),
          "state 'energy' 'window' is not a list of energies")
    for key in ("lagged_max", "floor", "k0"):
        value = state.get(key)
        _need(value is None or (_is_number(value) and value >= 0),
              f"state 'energy' '{key}' = {value!r} is not an energy >= 0")
