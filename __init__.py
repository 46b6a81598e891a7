"""gmrules: deformable bodies simulated by rules on generalized maps.

The top-level package holds the Python entry point of a run; the rooms are
``gmrules.engine`` (G-maps, meshes, the run), ``gmrules.rules`` (the language),
``gmrules.physics`` and ``gmrules.testing``.  Names are imported on first use, so
``import gmrules`` costs nothing.

Example:
    >>> import gmrules                                            # doctest: +SKIP
    >>> res = gmrules.run_scene("examples/cantilever.rules", steps=200, write=False)
    >>> res.report.steps, res.state["points"].shape               # doctest: +SKIP
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from gmrules.rules.lazy import lazy_exports

if TYPE_CHECKING:
    from gmrules.engine.run.result import RunResult, run_scene, state_of

#: public name -> the module that defines it
_HOMES = dict.fromkeys(["RunResult", "run_scene", "state_of"], "gmrules.engine.run.result")

__all__ = ["RunResult", "run_scene", "state_of"]

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, __all__)
