"""``gmrules explain SCENE.rules``: print a scene's plan.

Each init and step item with its kind, orbit, row count, reads and writes; which step items
are skipped and why (nobody reads what they write), which are force items re-run at the
integrator's stages, what is hoisted, how the step's loops are fused; the stability estimate
(ω_max, the integrator's limit, dt); the run and its output.  The init items run once so
that the estimate sees the masses they compute; nothing is written.
"""

from __future__ import annotations

import argparse

from gmrules.engine.cli.run import add_scene_arguments, fuse_option, overrides_of

__all__ = ["HELP", "configure", "run"]

HELP = ("print a scene's plan: items, rows, reads/writes, what is skipped or hoisted and why, "
        "the stability estimate")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules explain``."""
    add_scene_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Print the plan."""
    from gmrules.engine.run import RunOptions, explain
    from gmrules.engine.run.scene import setup_scene

    setup = setup_scene(args.scene_file, args.scene, overrides_of(args))
    options = RunOptions(dt="auto" if args.dt == "auto" else None, backend=args.backend,
                         fuse=fuse_option(args))
    print(explain(setup, options))
    return 0
