"""``gmrules apply FILE.rules RULE MESH [-n ROUNDS] -o OUT``: rewrite a mesh with one rule.

RULE (a topological rule of FILE.rules or of the files it uses; ``std/topology2d`` names a
file of the standard library) is applied in batch ROUNDS times to MESH (a mesh file or a
generator spec such as ``grid:4x4:tri``), and the result is written to OUT with meshio::

    $ gmrules apply std/topology2d sierpinski tri.vtu -n 3 -o out.vtu
    round 1: sierpinski: 1 applied (1 matches of 1 candidates), +12 -0 darts, ...
    ...
    out.vtu: #Darts=162, #0-cells=81, #1-cells=81, #2-cells=27, #ccs=27

``gmrules info --json OUT`` then describes the result.  OUT is checked before any work (its
format, and that it is missing or a file gmrules wrote, unless ``--overwrite``).

Before each round, the memory the round needs is estimated from the darts it would create
(``--max-memory SIZE``, else the available memory, is the limit).  A round that would not
fit is not started: OUT gets the mesh of the last round that did, and the command exits 1
with the estimate and the number of rounds done.
"""

from __future__ import annotations

import argparse

from gmrules.engine.cli.memory import add_memory_argument, budget_of
from gmrules.engine.errors import MemoryBudgetError, SceneError

__all__ = ["HELP", "configure", "run"]

HELP = "apply a topological rule in batch to a mesh and write the result"


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules apply``."""
    parser.add_argument("rules", metavar="FILE.rules",
                        help="the rules file (std/NAME for the standard library)")
    parser.add_argument("rule", metavar="RULE", help="the topological rule to apply")
    parser.add_argument("mesh", metavar="MESH",
                        help="a mesh file (.jba, or one meshio reads) or a generator spec "
                             "(grid:4x4:tri)")
    parser.add_argument("-n", "--rounds", type=int, default=1, metavar="ROUNDS",
                        help="apply the rule this many times, each in one batch (default 1)")
    parser.add_argument("-o", "--output", required=True, metavar="OUT",
                        help="the mesh file to write (format from the extension; .jba: a "
                             "Jerboa G-map)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace OUT even if it is not a file gmrules wrote")
    add_memory_argument(parser)


def run(args: argparse.Namespace) -> int:
    """Load, apply ``rounds`` times, write, print one line per round and a summary."""
    from gmrules.engine.mesh import load_mesh
    from gmrules.engine.mesh.files import check_target
    from gmrules.engine.mesh.formats import check_output_path
    from gmrules.engine.mesh.write import write_mesh
    from gmrules.engine.rewrite.apply import apply_rule, load_rules

    if args.rounds < 0:
        raise SceneError(f"-n takes a count of rounds >= 0, not {args.rounds}")
    out = check_output_path(args.output, "-o", series=False)  # before any work
    check_target(out, "-o", args.overwrite)
    symbols = load_rules(args.rules)
    if args.rule not in symbols.rules:
        known = ", ".join(sorted(symbols.rules)) or "none"
        raise SceneError(f"{args.rules} has no topological rule '{args.rule}' "
                         f"(rules: {known})")
    budget = budget_of(args)
    gmap = load_mesh(args.mesh, budget)
    if gmap.dim != symbols.dim:
        raise SceneError(f"{args.rules} is for {symbols.dim}-G-maps but {args.mesh} is a "
                         f"{gmap.dim}-G-map")
    rule = symbols.rules[args.rule]
    refused = None
    for k in range(1, args.rounds + 1):
        try:
            report = apply_rule(gmap, rule, symbols, budget=budget)
        except MemoryBudgetError as exc:
            refused = (k, exc)
            break
        print(f"round {k}: {report.summary()}")
    write_mesh(gmap, out, overwrite=args.overwrite)
    cells = ", ".join(f"#{i}-cells={c}" for i, c in gmap.n_cells().items())
    print(f"{args.output}: #Darts={gmap.n_darts}, {cells}, #ccs={gmap.n_components()}")
    if refused is not None:
        k, exc = refused
        raise MemoryBudgetError(f"round {k} of {args.rounds} not started: {exc}; "
                                f"{args.output} holds the mesh after round {k - 1}",
                                exc.what, exc.darts, exc.needed, exc.budget)
    return 0
