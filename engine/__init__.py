"""The gmrules engine: G-maps, mesh I/O, rewriting, kernels, the time loop and the CLI.

The engine is in rooms (see ARCHITECTURE.md), each a subpackage that imports only the rooms
below it: ``gmap`` ← ``mesh``; ``gmap`` ← ``compile`` ← ``rewrite`` ← ``run`` ← ``cli``.
The names below are the public API; each is imported from its room when first used, so
``import gmrules.engine`` stays cheap.

Example:
    >>> from gmrules.engine import grid
    >>> g = grid(3, 2)
    >>> g
    GMap(dim=2, #Darts=48, #0-cells=12, #1-cells=17, #2-cells=6, #ccs=1)
    >>> g.euler_characteristic()
    1
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from gmrules.rules.lazy import lazy_exports

if TYPE_CHECKING:
    from gmrules.engine.compile.kernels import (
        Kernel,
        KernelError,
        KernelStats,
        build_kernel,
        evaluate,
    )
    from gmrules.engine.errors import (
        DivergenceError,
        GmrulesError,
        InvalidGMapError,
        MatchError,
        MeshError,
        SceneError,
        SewError,
    )
    from gmrules.engine.gmap import CELL_ORBITS, CellIndex, Embedding, GMap
    from gmrules.engine.mesh import (
        MeshBuild,
        TimeSeriesWriter,
        box,
        from_cells,
        from_meshio,
        from_spec,
        grid,
        load_mesh,
        polyline,
        read_mesh,
        to_meshio,
        write_mesh,
    )
    from gmrules.engine.rewrite.apply import ApplyReport, apply_named, apply_rule, load_rules
    from gmrules.engine.run.options import RunOptions
    from gmrules.engine.run.plan_text import explain
    from gmrules.engine.run.report import RunReport
    from gmrules.engine.run.runner import Runner, run_scene
    from gmrules.engine.run.scene import SceneSetup, setup_scene

#: public name -> the module that defines it
_HOMES = {
    **dict.fromkeys(["Kernel", "KernelError", "KernelStats", "build_kernel", "evaluate"],
                    "gmrules.engine.compile.kernels"),
    **dict.fromkeys(["DivergenceError", "GmrulesError", "InvalidGMapError",
                     "MatchError", "MeshError", "SceneError", "SewError"],
                    "gmrules.engine.errors"),
    **dict.fromkeys(["CELL_ORBITS", "CellIndex", "Embedding", "GMap"], "gmrules.engine.gmap"),
    **dict.fromkeys(["MeshBuild", "TimeSeriesWriter", "box", "from_cells", "from_meshio",
                     "from_spec", "grid", "load_mesh", "polyline", "read_mesh", "to_meshio",
                     "write_mesh"], "gmrules.engine.mesh"),
    **dict.fromkeys(["ApplyReport", "apply_named", "apply_rule", "load_rules"],
                    "gmrules.engine.rewrite.apply"),
    "explain": "gmrules.engine.run.plan_text",
    "RunOptions": "gmrules.engine.run.options",
    "RunReport": "gmrules.engine.run.report",
    **dict.fromkeys(["Runner", "run_scene"], "gmrules.engine.run.runner"),
    **dict.fromkeys(["SceneSetup", "setup_scene"], "gmrules.engine.run.scene"),
}

__all__ = [
    "CELL_ORBITS",
    "ApplyReport",
    "CellIndex",
    "DivergenceError",
    "Embedding",
    "GMap",
    "GmrulesError",
    "InvalidGMapError",
    "Kernel",
    "KernelError",
    "KernelStats",
    "MatchError",
    "MeshBuild",
    "MeshError",
    "RunOptions",
    "RunReport",
    "Runner",
    "SceneError",
    "SceneSetup",
    "SewError",
    "TimeSeriesWriter",
    "apply_named",
    "apply_rule",
    "box",
    "build_kernel",
    "evaluate",
    "explain",
    "from_cells",
    "from_meshio",
    "from_spec",
    "grid",
    "load_mesh",
    "load_rules",
    "polyline",
    "read_mesh",
    "run_scene",
    "setup_scene",
    "to_meshio",
    "write_mesh",
]


__getattr__, __dir__ = lazy_exports(__name__, _HOMES, __all__)
