"""``gmrules run`` and ``gmrules explain``: run a scene, or print its plan.

::

    gmrules run SCENE.rules [--scene NAME] [--steps N] [--dt DT|auto] [-p k=v]...
                [--backend numba|numpy] [--out DIR] [--checkpoint P [--checkpoint-every K]]
                [--resume P] [--overwrite] [--threads N] [--report] [--json]
                [--integrator NAME | --integrator auto --tol TOL] [--quiet] [--preview]
    gmrules explain SCENE.rules [--scene NAME] [--dt DT|auto] [-p k=v]... [--backend ...]

``run`` shows a progress bar on stderr when stderr is a terminal (steps, simulated time,
steps/s, ETA, rewrites: :mod:`gmrules.engine.cli.progress`; none with ``--quiet`` or
``--json``), prints warnings (a dt above the stability limit) on stderr as ``gmrules:
warning: ...``, and ends with a one-line summary, the ``--report`` table, or ONE JSON
object (``--json``,
:meth:`~gmrules.engine.run.report.RunReport.as_json`: counts, times, warnings, stability
estimates, fused loops, solver statistics, outputs).  When compiling took more than
:data:`SHOW_COMPILE_S` seconds, the summary says so.  A diverging run exits 1 with the
message (step, rule, cells, where the last good state went); with ``--json`` it still
prints its JSON object, whose ``"diverged"`` holds the same details.

``--integrator NAME`` replaces the scene's built-in integrator; ``--integrator auto --tol
TOL`` lets a short pilot bench (:mod:`gmrules.engine.study.pilot`) choose the integrator and
dt that reach a position error of TOL (m) with the fewest force evaluations, keeping the
run's final time; the choice is printed on stderr.

``--preview`` writes ``preview.gif`` beside the ``.pvd`` series at the end of the run (a few
frames, small: :func:`gmrules.engine.study.render.preview_gif`); the summary says where,
``--json`` holds it as ``"preview"``.

``explain`` lives in :mod:`gmrules.engine.cli.explain` (one module per sub-command) and
shares the scene arguments defined here (:func:`add_scene_arguments`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from gmrules.engine.cli.memory import add_memory_argument, budget_of
from gmrules.engine.cli.progress import ProgressBar, TqdmBar, progress_bar
from gmrules.engine.errors import DivergenceError

if TYPE_CHECKING:  # the run room is imported when a command runs (gmrules --help is quick)
    from gmrules.engine.run import Runner
    from gmrules.engine.run.report import RunReport
    from gmrules.engine.run.scene import SceneSetup

__all__ = ["HELP", "ProgressBar", "add_scene_arguments", "configure", "overrides_of", "run"]

HELP = "run a scene: time steps, outputs, checkpoints, a report"

SHOW_COMPILE_S = 1.0
"""The summary line names the compile time when it is longer than this, s."""


def _dt(text: str) -> float | str:
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds or 'auto', got "
                                         f"{text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"dt must be > 0, got {text}")
    return value


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text}")
    return value


def add_scene_arguments(parser: argparse.ArgumentParser, fuse: bool = True) -> None:
    """The arguments ``run``, ``explain`` and ``compile`` share: the file, --scene, --dt, -p,
    --backend and (with ``fuse``) --fuse."""
    parser.add_argument("scene_file", metavar="SCENE", help="the .rules file holding the scene")
    parser.add_argument("--scene", metavar="NAME", help="the scene to use (when the file has "
                                                        "several)")
    parser.add_argument("--dt", type=_dt, metavar="DT|auto",
                        help="time step in s (like -p dt=DT), or 'auto': 0.9 of the "
                             "estimated stability limit")
    parser.add_argument("-p", dest="params", action="append", default=[], metavar="NAME=VALUE",
                        help="override a param (repeatable)")
    parser.add_argument("--backend", choices=("numba", "numpy"), default="numba",
                        help="kernel back end (default: numba)")
    if not fuse:
        return
    parser.add_argument("--fuse", choices=("auto", "on", "off"), default="auto",
                        help="run consecutive numba items of the step as one fused function: "
                             "on, off, or auto (default: when the run has 100 steps or more)")


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the arguments of ``gmrules run``."""
    add_scene_arguments(parser)
    parser.add_argument("--steps", type=_positive, metavar="N",
                        help="total number of steps (default: the scene's run N steps)")
    parser.add_argument("--out", metavar="DIR",
                        help="write outputs under DIR instead of beside the scene file")
    parser.add_argument("--format", choices=("xdmf", "pvd"),  # run.options.FORMATS
                        help="write the output series as .xdmf or .pvd, whatever the suffix "
                             "of the scene's run ... -> path")
    parser.add_argument("--checkpoint", metavar="PATH",
                        help="save the complete state to PATH (.npz) periodically and at "
                             "the end")
    parser.add_argument("--checkpoint-every", type=_positive, metavar="K",
                        help="steps between checkpoints (default: the output's every K, "
                             "else 100)")
    parser.add_argument("--resume", metavar="PATH", help="continue a run from a checkpoint")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace output and checkpoint files that gmrules did not write, "
                             "and take over the lock of a series another run seems to hold")
    threads_argument(parser)
    parser.add_argument("--integrator", metavar="NAME|auto",
                        help="replace the scene's built-in integrator; auto (with --tol): "
                             "a short pilot bench picks the integrator and dt")
    parser.add_argument("--tol", type=float, metavar="TOL",
                        help="--integrator auto: the position error to reach, m")
    parser.add_argument("--report", action="store_true", help="print per-rule counts and times")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress bar (it is shown only when stderr is a terminal, "
                             "and never with --json)")
    parser.add_argument("--preview", action="store_true",
                        help="at the end, write preview.gif beside the .pvd series: a few "
                             "frames, small (matplotlib: pip install 'gmrules[plot]')")
    add_memory_argument(parser)


def threads_argument(parser: argparse.ArgumentParser) -> None:
    """``--threads N`` (checked against the available cores when the run starts)."""
    parser.add_argument("--threads", type=_positive, metavar="N",
                        help="threads of the numba loops (1 to the cores available; default:"
                             " 1 for small meshes, else all)")


def overrides_of(args: argparse.Namespace) -> dict[str, float]:
    """Parameter overrides from ``-p`` and a numeric ``--dt``."""
    from gmrules.engine.run.scene import parse_overrides

    overrides = parse_overrides(args.params)
    if isinstance(args.dt, float):
        overrides["dt"] = args.dt
    return overrides


def fuse_option(args: argparse.Namespace) -> bool | None:
    """``RunOptions.fuse`` from ``--fuse``."""
    return {"on": True, "off": False}.get(getattr(args, "fuse", "auto"))


def _warn(message: str) -> None:
    print(f"gmrules: warning: {message}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Run the scene and print the summary, the report or the JSON object."""
    from gmrules.engine.run import Runner, RunOptions
    from gmrules.engine.run.scene import parse_overrides, setup_scene

    setup = setup_scene(args.scene_file, args.scene, overrides_of(args), budget_of(args))
    if args.preview:
        _check_preview(setup)
    if args.integrator is not None:
        setup = _integrator(args, setup)
    runner: Runner | None = None
    bar = progress_bar(sys.stderr, lambda: _status(runner), args.quiet, args.json)
    options = RunOptions(steps=args.steps, dt=args.dt,
                         backend=args.backend, out_dir=args.out, checkpoint=args.checkpoint,
                         checkpoint_every=args.checkpoint_every, resume=args.resume,
                         progress=bar, on_warning=_warn if bar is None else _warn_on(bar),
                         fuse=fuse_option(args),
                         overwrite=args.overwrite, overrides=parse_overrides(args.params),
                         threads=args.threads, format=args.format)
    runner = Runner(setup, options)
    try:
        report = runner.run()
    except DivergenceError as exc:
        if not args.json:
            raise
        _diverged_json(runner.report, exc)
        raise
    finally:
        if bar is not None:
            bar.close()
    preview = _preview(args, report.outputs) if args.preview else None
    if args.json:
        data = report.as_json()
        if preview is not None:
            data["preview"] = preview[0]
        print(json.dumps(data))
    elif args.report:
        print(report.format())
    else:
        files = f", {len(report.outputs)} file(s) written" if report.outputs else ""
        compiled = f" (compiling {report.compile_s:.1f} s)" \
            if report.compile_s > SHOW_COMPILE_S else ""
        print(f"scene {report.scene}: {report.steps} steps, t = {report.t:.4g} s, "
              f"dt = {report.dt:.4g} s, {report.wall_s:.2f} s{compiled}{files}")
        print(_where(report.outputs))
        if preview is not None:
            print(f"preview: {preview[0]} ({preview[1]} frames, {preview[2]:.1f} s)")
    return 0


def _status(runner: Runner | None) -> tuple[float, int]:
    """The simulated time and the rewrites so far (the matches rewritten), for the bar."""
    if runner is None:
        return float("nan"), 0
    return float(runner.t), sum(st.applied for st in runner.report.rules.values())


def _warn_on(bar: ProgressBar | TqdmBar) -> Callable[[str], None]:
    def warn(message: str) -> None:
        bar.write(f"gmrules: warning: {message}")

    return warn


def _check_preview(setup: SceneSetup) -> None:
    """``--preview`` needs matplotlib and a ``.pvd`` series: checked before the run."""
    from gmrules.engine.errors import StudyError
    from gmrules.engine.study.render import need_matplotlib

    need_matplotlib()
    path = setup.run.path if setup.run is not None else None
    if path is None or not str(path).lower().endswith(".pvd"):
        raise StudyError("--preview draws the frames of a .pvd series, and this scene's run "
                         f"writes {'none' if path is None else repr(str(path))}",
                         hint="write the frames to a .pvd (run ... -> \"out/NAME.pvd\")")


def _preview(args: argparse.Namespace, outputs: list[str]) -> tuple[str, int, float] | None:
    """Write ``preview.gif`` beside the series; ``(path, frames, seconds)``."""
    from gmrules.engine.study.render import preview_gif

    series = next((p for p in outputs if p.lower().endswith(".pvd")), None)
    if series is None:
        return None
    t0 = time.perf_counter()
    path, frames = preview_gif(series, args.overwrite)
    return path, frames, time.perf_counter() - t0


def _integrator(args: argparse.Namespace, setup: SceneSetup) -> SceneSetup:
    """``--integrator NAME``, or ``auto``: the pilot's choice, whose dt replaces ``--dt``
    and whose step count keeps the run's final time."""
    from gmrules.engine.errors import StudyError
    from gmrules.engine.run.variants import with_integrator

    if args.integrator != "auto":
        if args.tol is not None:
            raise StudyError("--tol goes with --integrator auto",
                             hint="drop --tol, or write --integrator auto")
        return with_integrator(setup, args.integrator)
    if args.tol is None:
        raise StudyError("--integrator auto needs --tol TOL (the position error to reach, m)")
    if args.resume is not None:
        raise StudyError("--integrator auto cannot resume a run", hint="name the integrator "
                         "and --dt the run was started with")
    from gmrules.engine.study.pilot import choose

    steps = args.steps if args.steps is not None else \
        (setup.run.steps if setup.run is not None else 0)
    dt = setup.params.get("dt")
    if not steps or not dt:
        raise StudyError("--integrator auto needs the run's length: --steps and a dt")
    t_end = steps * dt
    choice = choose(args.scene_file, args.scene, parse_overrides_of(args), args.tol, t_end)
    args.steps = max(1, math.ceil(t_end / choice.dt - 1e-9))
    args.dt = setup.params["dt"] = t_end / args.steps  # the run's own final time
    print(f"gmrules: --integrator auto: {choice.integrator} at dt = {args.dt:.4g} s "
          f"({args.steps} steps; pilot of {len(choice.rows)} runs: error "
          f"{choice.row['frames_max']:.3g} m, {choice.row['evals_per_sim_s']:.4g} force "
          "evaluations per simulated second)", file=sys.stderr)
    return with_integrator(setup, choice.integrator)


def parse_overrides_of(args: argparse.Namespace) -> dict[str, float]:
    """The ``-p`` values (without ``--dt``)."""
    from gmrules.engine.run.scene import parse_overrides

    return parse_overrides(args.params)


def _diverged_json(report: RunReport, exc: DivergenceError) -> None:
    """Print the JSON object of a run that diverged (``main`` then prints the error)."""
    cells = [] if exc.cells is None else [int(c) for c in exc.cells]
    report.set_diverged(exc.step, exc.t, exc.rule, exc.embedding, cells, str(exc),
                        exc.last_good)
    print(json.dumps(report.as_json()))


def _where(outputs: list[str]) -> str:
    """Where the output is and how to open it."""
    if not outputs:
        return "no output (the scene's run has no '-> \"path\"')"
    index = [p for p in outputs if p.lower().endswith((".pvd", ".xdmf", ".xmf"))]
    main = os.path.abspath(index[0] if index else outputs[-1])
    return (f"output: {main}\n"
            "open it in ParaView: File > Open, pick that file, Apply, then Play "
            "(or: paraview " + shlex.quote(main) + ")")
