"""A finished run for Python users: its report and its final state as numpy arrays.

:func:`run_scene` (``gmrules.run_scene``) sets a scene up, runs it and returns a
:class:`RunResult`; its :attr:`RunResult.state` holds what an output frame holds, in the same
order (points in ``point_id`` order, cells in ``cell_id`` order), so that a result compares
with the input mesh or a reference solution point by point.

Example:
    >>> import gmrules                                            # doctest: +SKIP
    >>> res = gmrules.run_scene("examples/cantilever.rules", steps=200, write=False)
    >>> tip = res.state["points"][:, 0].argmax()                  # the free end
    >>> res.state["points"][tip] - res.initial["points"][tip]     # its displacement (m)
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from gmrules.engine.gmap import GMap
from gmrules.engine.run.options import RunOptions
from gmrules.engine.run.report import RunReport
from gmrules.rules.outputs import output_place

__all__ = ["RunResult", "run_scene", "state_of"]


def state_of(gmap: GMap) -> dict[str, Any]:
    """What an output frame of ``gmap`` holds, as numpy arrays (new cells get their ids).

    Returns:
        ``points`` (N, 3) m; ``cells``: {meshio cell type: int (C, k) point indices};
        ``edges`` (E, 2) when an embedding is placed on edges; and each embedding but
        ``pos`` by name: (N, ...) on points, (C, ...) on the top cells (the blocks of
        ``cells`` one after the other), (E, ...) on edges, where
        :func:`~gmrules.rules.outputs.output_place` puts it (a mean over the place's darts
        for the orbits inside or across it); ``mat3`` values as (., 3, 3).
    """
    from gmrules.engine.mesh.write import to_meshio

    names = [n for n in gmap.embeddings if n != "pos"]
    mesh = to_meshio(gmap, point_data=[], cell_data=[], data=names)
    blocks = list(mesh.cells)
    has_edges = gmap.dim > 1 and bool(blocks) and blocks[-1].type == "line" and any(
        output_place(gmap.embeddings[n].orbit, gmap.dim) == "edge" for n in names)
    top = blocks[:-1] if has_edges else blocks
    state: dict[str, Any] = {"points": np.asarray(mesh.points),
                             "cells": {b.type: np.asarray(b.data) for b in top}}
    if has_edges:
        state["edges"] = np.asarray(blocks[-1].data)
    for n in names:
        emb = gmap.embeddings[n]
        if n in mesh.point_data:
            vals = np.asarray(mesh.point_data[n])
        elif output_place(emb.orbit, gmap.dim) == "edge" and has_edges:
            vals = np.asarray(mesh.cell_data[n][-1])
        else:
            parts = mesh.cell_data[n][:len(top)]
            vals = np.concatenate(parts) if parts else np.zeros(0)
        state[n] = vals.reshape(len(vals), 3, 3) if emb.type == "mat3" else vals
    return state


@dataclass
class RunResult:
    """A finished run.

    Attributes:
        report: the :class:`~gmrules.engine.run.report.RunReport` (per-rule counts and
            times, outputs, warnings).
        gmap: the final G-map (the run's own; changing it changes :attr:`state`).
        initial: :func:`state_of` the G-map before the run: the scene's mesh with the
            declared defaults, before ``init`` (to measure displacements against).
    """

    report: RunReport
    gmap: GMap
    initial: dict[str, Any] = field(default_factory=dict)

    @cached_property
    def state(self) -> dict[str, Any]:
        """:func:`state_of` the final G-map (computed once)."""
        return state_of(self.gmap)

    def _repr_html_(self) -> str:
        return self.report._repr_html_()


def run_scene(path: str | os.PathLike, scene: str | None = None, *, steps: int | None = None,
              params: Mapping[str, float] | None = None,
              out_dir: str | os.PathLike | None = None, write: bool = True,
              options: RunOptions | None = None) -> RunResult:
    """Set up, run and return a scene (``gmrules.run_scene``).

    Args:
        path: the ``.rules`` file.
        scene: the scene's name (when the file has several).
        steps: the number of steps (default: the scene's ``run N steps``).
        params: parameter values (as ``-p``).
        out_dir: where the output files go (as ``--out``; default: beside the scene).
        write: False: write no frames (the scene's ``run ... -> path`` is ignored).
        options: the other :class:`~gmrules.engine.run.options.RunOptions` (``steps`` and
            ``out_dir`` above replace theirs when given).

    Returns:
        the report, the final G-map and its arrays (:attr:`RunResult.state`), and the
        arrays before the run (:attr:`RunResult.initial`).

    Raises:
        GmrulesError: any problem of the scene; DivergenceError when it diverges.

    Example:
        >>> import gmrules                                         # doctest: +SKIP
        >>> res = gmrules.run_scene("examples/rope.rules", steps=100, write=False)
        >>> res.report.steps, res.state["points"].shape
        (100, (21, 3))
    """
    from gmrules.engine.run.runner import Runner
    from gmrules.engine.run.scene import setup_scene
    from gmrules.engine.run.variants import without_outputs

    setup = setup_scene(path, scene, params)
    if not write:
        setup = without_outputs(setup)
    opt = options or RunOptions()
    if steps is not None:
        opt.steps = steps
    if out_dir is not None:
        opt.out_dir = out_dir
    if params and not opt.overrides:
        opt.overrides = dict(params)
    initial = state_of(setup.gmap)
    runner = Runner(setup, opt)
    report = runner.run()
    return RunResult(report, runner.gmap, initial)

