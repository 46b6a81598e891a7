"""``gmrules convert IN OUT``: a mesh from one format to another, Jerboa's JBA included.

IN is a mesh file (any format meshio reads, or a Jerboa ``.jba`` G-map) or a generator spec;
OUT's suffix names the format written::

    $ gmrules convert part.msh part.jba        # cells -> G-map: darts, alphas, pos
    $ gmrules convert part.jba part.vtu        # G-map -> faces / volumes as meshio cells

A ``.jba`` OUT holds every embedding of the G-map on its orbit.  A meshio OUT holds the
vertex embeddings as point data and those of the top cells (edges, faces or volumes) as cell
data; any other embedding is left out with a warning that names it.  OUT is checked before
any work (its format, and that it is missing or a file gmrules wrote, unless
``--overwrite``).
"""

from __future__ import annotations

import argparse
import warnings

from gmrules.engine.cli.memory import add_memory_argument, budget_of
from gmrules.engine.errors import MeshWarning

__all__ = ["HELP", "configure", "run"]

HELP = "convert a mesh between formats: Jerboa .jba G-maps and the formats meshio reads/writes"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules convert``."""
    parser.add_argument("input", metavar="IN",
                        help="a mesh file (.jba, or any format meshio reads) or a generator "
                             "spec such as grid:4x4:tri")
    parser.add_argument("output", metavar="OUT",
                        help="the file to write: .jba, or a format meshio writes (.vtu, .msh)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace OUT even if it is not a file gmrules wrote")
    add_memory_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Read IN, write OUT, print one line describing what was written."""
    from gmrules.engine.mesh import load_mesh
    from gmrules.engine.mesh.files import check_target
    from gmrules.engine.mesh.formats import check_output_path
    from gmrules.engine.mesh.jba import is_jba
    from gmrules.engine.mesh.write import write_mesh

    out = check_output_path(args.output, "OUT", series=False)
    check_target(out, "OUT", args.overwrite)
    gmap = load_mesh(args.input, budget_of(args))
    if not is_jba(out):
        top = gmap.orbit_type(("edge", "face", "volume")[gmap.dim - 1])
        kept = (gmap.orbit_type("vertex"), top)
        left = sorted(n for n, e in gmap.embeddings.items() if e.orbit not in kept)
        if left:
            warnings.warn(MeshWarning(
                f"{out}: embeddings on orbits other than vertices and top cells are not "
                f"written: {', '.join(left)}", "not-written", []), stacklevel=2)
    write_mesh(gmap, out, overwrite=args.overwrite)
    cells = ", ".join(f"#{i}-cells={c}" for i, c in gmap.n_cells().items())
    print(f"{out}: {gmap.dim}-G-map, #Darts={gmap.n_darts}, {cells}, "
          f"embeddings: {', '.join(sorted(gmap.embeddings)) or 'none'}")
    return 0
