"""``gmrules info MESH [--json]``: what a mesh becomes as a G-map.

MESH is a mesh file (a Jerboa ``.jba`` G-map, or a format meshio reads) or a generator spec
(``grid:30x30``, ``grid:30x30:tri``, ``box:10x4x4:tet``, ``line:10``).  The text output
follows CGAL's ``display_characteristics``::

    $ gmrules info grid:3x2
    grid:3x2: 2-G-map
    #Darts=48, #0-cells=12, #1-cells=17, #2-cells=6, #ccs=1
    free darts: a0=0, a1=0, a2=20
    Euler characteristic: 1
    valid: yes

``--json`` prints one object with exactly the keys ``dimension``, ``darts``, ``cells``
(``"0"``..``"n"`` -> count), ``components``, ``free_darts`` (alpha index -> count),
``euler`` and ``valid``.

A mesh whose G-map would not fit in memory (``--max-memory SIZE``, else the available
memory) is refused before it is built, with the estimate in the message.
"""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

from gmrules.engine.cli.memory import add_memory_argument, budget_of
from gmrules.engine.errors import InvalidGMapError

if TYPE_CHECKING:
    from gmrules.engine.gmap import GMap

__all__ = ["HELP", "configure", "format_text", "run", "summarize"]

HELP = "describe a mesh file or generator spec as a G-map (cells, free darts, Euler, validity)"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules info``."""
    parser.add_argument(
        "mesh", metavar="MESH",
        help="a mesh file (a Jerboa .jba G-map, or any format meshio reads) or a generator "
             "spec such as grid:30x30, "
             "grid:30x30:tri, box:10x4x4:tet, line:10",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_memory_argument(parser)


def summarize(gmap: GMap) -> dict[str, Any]:
    """The characteristics of a G-map, as the JSON object ``gmrules info --json`` prints."""
    return {
        "dimension": gmap.dim,
        "darts": gmap.n_darts,
        "cells": {str(i): c for i, c in gmap.n_cells().items()},
        "components": gmap.n_components(),
        "free_darts": {str(i): c for i, c in gmap.free_darts().items()},
        "euler": gmap.euler_characteristic(),
        "valid": gmap.is_valid(),
    }


def _orbit_name(gmap: GMap, orbit: tuple[int, ...]) -> str:
    """``vertex`` for a cell orbit, ``<a0,a1>`` otherwise."""
    from gmrules.engine.gmap import CELL_ORBITS

    for name, cell in CELL_ORBITS[gmap.dim].items():
        if cell == orbit:
            return name
    return "<" + ",".join(f"a{a}" for a in orbit) + ">"


def _validity(gmap: GMap) -> str:
    try:
        gmap.is_valid(raise_=True)
    except InvalidGMapError as exc:
        return f"no ({exc})"
    return "yes"


def format_text(gmap: GMap, source: str) -> str:
    """The text report of ``gmrules info`` (CGAL's ``#Darts=…, #0-cells=…, #ccs=…`` shape)."""
    s = summarize(gmap)
    cells = ", ".join(f"#{i}-cells={c}" for i, c in s["cells"].items())
    free = ", ".join(f"a{i}={c}" for i, c in s["free_darts"].items())
    lines = [
        f"{source}: {gmap.dim}-G-map",
        f"#Darts={s['darts']}, {cells}, #ccs={s['components']}",
        f"free darts: {free}",
        f"Euler characteristic: {s['euler']}",
        f"valid: {_validity(gmap)}",
    ]
    for name in sorted(gmap.embeddings):
        emb = gmap.embeddings[name]
        lines.append(f"embedding {name}: {emb.type} on {_orbit_name(gmap, emb.orbit)}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Load MESH and print its characteristics."""
    from gmrules.engine.mesh import load_mesh  # heavy (meshio): only when the command runs

    gmap = load_mesh(args.mesh, budget_of(args))
    if args.json:
        print(json.dumps(summarize(gmap), indent=2))
    else:
        print(format_text(gmap, args.mesh))
    return 0
