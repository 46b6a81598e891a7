"""Variants of a set-up scene: another built-in integrator, no output files.

A study of a scene (``gmrules bench``, ``gmrules run --integrator``) runs the same scene
with the time integrator swapped, or without writing frames; these functions return a new
:class:`~gmrules.engine.run.scene.SceneSetup` whose items say so, so the plan, the report
and the stability estimate all see the integrator actually used.
"""

from __future__ import annotations

import dataclasses

from gmrules.engine.errors import SceneError
from gmrules.engine.run.scene import SceneSetup
from gmrules.physics.integrators import INTEGRATORS
from gmrules.rules import ast

__all__ = ["integrator_of", "with_integrator", "without_outputs"]


def integrator_of(setup: SceneSetup) -> str | None:
    """The built-in integrator the scene's step names (``integrate NAME``), or None."""
    for item in setup.step:
        if isinstance(item, ast.Integrate) and item.name in INTEGRATORS:
            return item.name
    return None


def with_integrator(setup: SceneSetup, name: str) -> SceneSetup:
    """``setup`` with its step's built-in ``integrate`` item replaced by ``integrate name``.

    Raises:
        SceneError: ``name`` is not a registered integrator, or the step has no built-in
            ``integrate`` item to replace.
    """
    if name not in INTEGRATORS:
        known = ", ".join(sorted(INTEGRATORS))
        raise SceneError(f"unknown integrator '{name}' (built-in: {known})")
    if integrator_of(setup) is None:
        raise SceneError(f"scene {setup.name} has no built-in 'integrate' item to replace "
                         f"with {name}")
    step = tuple(dataclasses.replace(i, name=name)
                 if isinstance(i, ast.Integrate) and i.name in INTEGRATORS else i
                 for i in setup.step)
    return dataclasses.replace(setup, step=step)


def without_outputs(setup: SceneSetup) -> SceneSetup:
    """``setup`` whose ``run`` item writes no frames (its step count is kept)."""
    if setup.run is None or setup.run.path is None:
        return setup
    run = dataclasses.replace(setup.run, every=None, path=None, write=())
    return dataclasses.replace(setup, run=run)
