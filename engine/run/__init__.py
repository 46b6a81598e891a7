"""The run room: a scene set up, planned and stepped through time.

:mod:`~.scene` resolves a scene's mesh, parameters and fixed vertices; :mod:`~.scheduler`
plans its items (what runs, what is skipped or hoisted); :mod:`~.bridge` lowers and compiles
them; :mod:`~.runner` is the time loop, :mod:`~.items` runs a step's items, and around them
are the stable time step (:mod:`~.stability`), the divergence guard (:mod:`~.guard`), the
files (:mod:`~.outputs`, :mod:`~.frames`, :mod:`~.checkpoint`), the last good state
(:mod:`~.last_good`), fused steps (:mod:`~.fusing`) and ``explain`` (:mod:`~.plan_text`).

The names below are imported from their modules when first used (PEP 562), so that a
command imports only the modules it needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from gmrules.rules.lazy import lazy_exports

if TYPE_CHECKING:
    from gmrules.engine.run.options import RunOptions
    from gmrules.engine.run.plan_text import explain
    from gmrules.engine.run.report import RuleStats, RunReport
    from gmrules.engine.run.runner import Runner, run_scene
    from gmrules.engine.run.scene import SceneSetup, setup_scene

#: public name -> the module that defines it
_HOMES = {
    "explain": "gmrules.engine.run.plan_text",
    "RunOptions": "gmrules.engine.run.options",
    "RuleStats": "gmrules.engine.run.report",
    "RunReport": "gmrules.engine.run.report",
    "Runner": "gmrules.engine.run.runner",
    "run_scene": "gmrules.engine.run.runner",
    "SceneSetup": "gmrules.engine.run.scene",
    "setup_scene": "gmrules.engine.run.scene",
}

__all__ = ["RuleStats", "RunOptions", "RunReport", "Runner", "SceneSetup", "explain",
           "run_scene", "setup_scene"]


__getattr__, __dir__ = lazy_exports(__name__, _HOMES, __all__)
