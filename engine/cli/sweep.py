"""``gmrules sweep``: a scene over the Cartesian product of parameter values.

::

    gmrules sweep SCENE.rules -p k=1e2,1e3,1e4 -p damping=0.01,0.1 [--scene NAME]
                  [--steps N] [--dt DT] [--integrator NAME] [--out DIR] [--resume]
                  [--workers N] [--dask ADDRESS|local] [--threads N] [--backend ...]

Points run in a process pool (``--workers``, default: the cores), or on a Dask cluster
(``--dask tcp://host:8786``, or ``--dask local`` for a ``LocalCluster`` on this machine;
``pip install 'gmrules[dask]'``).  Each point writes under ``OUT/NNNN-name=value.../`` and
the table of every point goes to ``OUT/sweep.csv`` and ``OUT/sweep.json``
(:mod:`gmrules.engine.study.sweep`).  A line is printed as each point finishes; a failed
or diverged point is a row with its error, and the command exits 0 when the sweep itself
ran.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from gmrules.engine.cli.run import threads_argument

__all__ = ["HELP", "add_pool_arguments", "configure", "executor_of", "progress_line", "run"]

HELP = "run a scene over the product of parameter values, in a process pool or on Dask"


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return value


def add_pool_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers``, ``--dask``, ``--threads``, ``--backend``, ``--out``."""
    parser.add_argument("--workers", type=_positive_int, metavar="N",
                        help="processes (default: the available cores; 1 runs the points "
                             "in this process)")
    parser.add_argument("--dask", metavar="ADDRESS",
                        help="run on the Dask scheduler at ADDRESS (tcp://host:8786), or "
                             "'local' for a LocalCluster of --workers processes")
    threads_argument(parser)
    parser.add_argument("--backend", choices=("numba", "numpy"), default="numba",
                        help="kernel back end (default: numba)")
    parser.add_argument("--out", metavar="DIR", help="folder of the tables and points")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules sweep``."""
    parser.add_argument("scene_file", metavar="SCENE", help="the .rules file holding the scene")
    parser.add_argument("--scene", metavar="NAME", help="the scene to use")
    parser.add_argument("-p", dest="params", action="append", default=[],
                        metavar="NAME=VALUES", help="a parameter's values: a,b,c or lo:hi:n "
                                                    "(log-spaced); repeatable")
    parser.add_argument("--steps", type=_positive_int, metavar="N", help="steps per point")
    parser.add_argument("--dt", metavar="DT", help="time step of every point, s")
    parser.add_argument("--integrator", metavar="NAME",
                        help="replace the scene's integrator")
    parser.add_argument("--resume", action="store_true",
                        help="skip the points whose folder holds a finished point.json")
    add_pool_arguments(parser)


def executor_of(args: argparse.Namespace) -> Any:
    """The :class:`~gmrules.engine.study.pool.Executor` of ``--workers`` and ``--dask``
    (``--threads`` is checked here, before any point starts)."""
    from gmrules.engine.compile.threads import check_threads
    from gmrules.engine.study.pool import Executor

    if args.threads is not None:
        check_threads(args.threads)

    return Executor(workers=args.workers, dask=args.dask)


def progress_line(done: int, total: int, row: dict[str, Any]) -> None:
    """One line on stderr as a point finishes."""
    status = row.get("status")
    extra = f" at step {row.get('diverged_step')}" if status == "diverged" else \
        f": {row.get('error')}" if status == "failed" else ""
    step_s = row.get("step_s")
    took = f", {step_s:.3g} s" if isinstance(step_s, float) else ""
    index = row.get("index")
    what = "reference" if row.get("role") == "reference" else f"point {index}"
    print(f"[{done}/{total}] {what} {status}{extra}{took}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Run the sweep and print where its table is."""
    from gmrules.engine.study.axes import integrators_of, parse_axes, parse_values
    from gmrules.engine.study.point import Point
    from gmrules.engine.study.sweep import run_sweep, sweep_points

    axes = parse_axes(args.params)
    if not axes:
        from gmrules.engine.errors import StudyError

        raise StudyError("a sweep needs at least one -p NAME=VALUES",
                         hint="e.g. -p k=1e2,1e3,1e4")
    dt = parse_values(args.dt, "--dt", positive=True)[0] if args.dt else None
    integ = integrators_of(args.integrator)[0] if args.integrator else None
    _check_params(args.scene_file, args.scene, axes)
    out = Path(args.out or f"sweep-{Path(args.scene_file).stem}")
    base = Point(0, args.scene_file, args.scene, integrator=integ, dt=dt, steps=args.steps,
                 threads=args.threads, backend=args.backend)
    points = sweep_points(args.scene_file, args.scene, axes, out, base)
    result = run_sweep(points, out, executor_of(args), args.resume, progress_line)
    bad = sum(1 for r in result.rows if r.get("status") != "ok")
    skipped = f", {result.skipped} already done" if result.skipped else ""
    print(f"{len(result.rows)} point(s){skipped}, {bad} failed or diverged; table: "
          f"{', '.join(result.files)}")
    return 0


def _check_params(scene_file: str, scene: str | None, axes: dict[str, list[float]]) -> None:
    """Set the scene up once with the first values: unknown names and bad files fail here,
    before any point starts."""
    from gmrules.engine.run.scene import setup_scene

    setup_scene(scene_file, scene, {k: v[0] for k, v in axes.items()})
